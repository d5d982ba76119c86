//! YAML configuration: the robot's geometry and the settings of every subsystem.
//!
//! [`Config::load`] parses and validates a file; every problem is reported with the file, the
//! key (a dotted path) and what to change, all problems at once. [`Config::builtin`] is
//! `config/default.yaml`, compiled in.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

use crate::kinematics::{FIXER_ALPHA_PATTERN, GRIPPER_ALPHA_PATTERN};

/// The default configuration, as shipped in `config/default.yaml`.
pub const DEFAULT_YAML: &str = include_str!("../config/default.yaml");

/// Name used for the built-in configuration in messages.
pub const BUILTIN_NAME: &str = "<built-in config/default.yaml>";

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The two arms.
    pub arms: ArmsConfig,
    /// Obstacles of the UAV itself, in the arm base frame.
    pub chassis: ChassisConfig,
    /// The RGB-D camera.
    pub camera: CameraConfig,
    /// Arm base frame -> UAV body FRD frame.
    pub mounting: FrameConfig,
    /// Task-feasible workspace analysis.
    pub workspace: WorkspaceConfig,
    /// The flight-controller link.
    pub link: LinkConfig,
}

/// The flight-controller link and the ground-station side of the companion.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// Connection string: serial:PORT:BAUD, udpin:, udpout:, tcpout:, tcpin:HOST:PORT.
    pub fc: String,
    /// System id used until the autopilot's heartbeat is heard (then the autopilot's).
    pub system_id: u8,
    /// The companion's component id (MAV_COMP_ID_ONBOARD_COMPUTER = 191).
    pub component_id: u8,
    /// Link lost after this long without an autopilot heartbeat (s).
    pub heartbeat_timeout_s: f64,
    /// Telemetry rates requested from the autopilot.
    pub stream_rates_hz: StreamRates,
    /// Position setpoints per second while the companion is in control.
    pub setpoint_rate_hz: f64,
    /// Ground-station system ids whose commands are accepted.
    pub gcs_system_ids: Vec<u8>,
    /// Folder for `.tlog` files (one per run); none = no log.
    #[serde(default)]
    pub tlog_dir: Option<String>,
    /// Where operator-set parameters are kept; none = defaults every start.
    #[serde(default)]
    pub params_file: Option<String>,
    /// MAVLink 2 message signing; none = unsigned.
    #[serde(default)]
    pub signing: Option<SigningSettings>,
}

/// MAVLink 2 signing of the companion's link.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SigningSettings {
    /// File holding the 32-byte secret key as 64 hex digits (the same key as the GCS's).
    pub key_file: String,
    /// Refuse operator commands and parameter changes that are not signed with the key.
    pub require_signed_commands: bool,
}

/// Requested telemetry rates (Hz).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StreamRates {
    /// ATTITUDE.
    pub attitude: f64,
    /// LOCAL_POSITION_NED.
    pub local_position: f64,
    /// GLOBAL_POSITION_INT.
    pub global_position: f64,
    /// SYS_STATUS.
    pub sys_status: f64,
    /// EXTENDED_SYS_STATE.
    pub extended_sys_state: f64,
}

/// Both arms and how they cooperate.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ArmsConfig {
    /// The 3-DoF arm that grasps and twists the fruit.
    pub gripper: ArmConfig,
    /// The 4-DoF arm that holds the peduncle.
    pub fixer: ArmConfig,
    /// Peduncle grasp point above the fruit centre (mm, against gravity); paper: 100 mm.
    pub peduncle_offset_mm: f64,
    /// Weight of "jaws approach the peduncle horizontally" in the fixer's IK.
    pub fixer_approach_weight: f64,
    /// Weight of the smallest joint-limit margin (rad) in the fixer's IK.
    pub fixer_margin_weight: f64,
    /// Samples of the fixer's first joint before refinement (redundancy resolution).
    pub fixer_yaw_samples: usize,
}

/// One arm: DH table, limits, collision radii and its stowed pose.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Position of the first joint's frame in the arm base frame (mm); the paper's `Trans_z(±l)`.
    pub base_mm: [f64; 3],
    /// DH rows, first joint first.
    pub links: Vec<DhRowConfig>,
    /// Radius of the sphere around the staging point that stands for the end-effector (mm).
    pub end_effector_radius_mm: f64,
    /// Stowed ("home") joint angles (deg); must be within limits and collision-free.
    pub home_deg: Vec<f64>,
}

/// One DH row: `A = Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DhRowConfig {
    /// Link length (mm).
    pub a_mm: f64,
    /// Link offset (mm).
    pub d_mm: f64,
    /// Link twist (deg).
    pub alpha_deg: f64,
    /// Joint range `[min, max]` (deg).
    pub limits_deg: [f64; 2],
    /// Radius of the capsule around the link for collision checks (mm).
    pub radius_mm: f64,
}

/// The UAV's own obstacles.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ChassisConfig {
    /// Named simple shapes in the arm base frame.
    pub shapes: Vec<ShapeConfig>,
}

/// A named obstacle.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeConfig {
    /// Shown in messages ("collides with landing_gear_left").
    pub name: String,
    /// The geometry.
    #[serde(flatten)]
    pub geometry: ShapeGeometry,
}

/// Obstacle geometry, in millimetres in the arm base frame.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ShapeGeometry {
    /// An oriented box.
    Cuboid {
        /// Centre (mm).
        center_mm: [f64; 3],
        /// Half sizes along the box axes (mm).
        half_extents_mm: [f64; 3],
        /// Box orientation as roll, pitch, yaw (deg, applied yaw-pitch-roll); zero by default.
        #[serde(default)]
        rpy_deg: [f64; 3],
    },
    /// A segment swept by a sphere.
    Capsule {
        /// One end of the axis (mm).
        a_mm: [f64; 3],
        /// The other end of the axis (mm).
        b_mm: [f64; 3],
        /// Radius (mm).
        radius_mm: f64,
    },
}

/// Colour camera model and placement.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Pinhole intrinsics of the colour stream (depth is aligned to it).
    pub intrinsics: IntrinsicsConfig,
    /// Range in which depth is trusted, `[min, max]` (m).
    pub depth_range_m: [f64; 2],
    /// Camera optical frame (x right, y down, z forward) -> arm base frame: `P_arm = t + R P_cam`.
    pub extrinsics: FrameConfig,
}

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsConfig {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

/// A rigid transform `P_parent = translation + R P_child`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FrameConfig {
    /// Translation (m).
    pub translation_m: [f64; 3],
    /// Product of these steps, left to right (empty = identity).
    #[serde(default, with = "serde_yaml::with::singleton_map_recursive")]
    pub rotation: Vec<RotationStep>,
}

/// One factor of a rotation.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RotationStep {
    /// Rotation about x (deg).
    RotXDeg(f64),
    /// Rotation about y (deg).
    RotYDeg(f64),
    /// Rotation about z (deg).
    RotZDeg(f64),
    /// A rotation matrix, row-major; must be orthonormal with determinant +1.
    Matrix([[f64; 3]; 3]),
}

/// Workspace analysis settings.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceConfig {
    /// Voxel edge (mm).
    pub resolution_mm: f64,
    /// Minimum task-feasible volume the camera must see for the geometry to be accepted (L).
    pub min_visible_l: f64,
}

/// A configuration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// YAML syntax, an unknown key, a missing key or a value of the wrong type.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// 1-based line (0 when unknown).
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        /// What serde_yaml said, which includes the key path.
        message: String,
    },
    /// Values that parse but cannot work.
    #[error("{file}: {} invalid setting(s):{}", problems.len(), list(problems))]
    Invalid {
        /// The file.
        file: String,
        /// Every problem found.
        problems: Vec<Problem>,
    },
}

fn list(problems: &[Problem]) -> String {
    problems.iter().map(|p| format!("\n  - {p}")).collect()
}

/// One invalid setting.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Dotted key path, e.g. `arms.gripper.links[2].a_mm`.
    pub key: String,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

impl ConfigError {
    /// Wraps problems found after parsing (e.g. by the robot model) into an error for `file`.
    pub fn invalid(file: &str, problems: Vec<Problem>) -> Self {
        ConfigError::Invalid {
            file: file.to_string(),
            problems,
        }
    }
}

impl Config {
    /// The compiled-in default configuration.
    pub fn builtin() -> Result<Self, ConfigError> {
        Self::from_yaml(DEFAULT_YAML, BUILTIN_NAME)
    }

    /// Reads, parses and validates a YAML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: file.clone(),
            source,
        })?;
        Self::from_yaml(&text, &file)
    }

    /// Parses and validates YAML text; `file` names it in messages.
    pub fn from_yaml(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: Config = serde_yaml::from_str(text).map_err(|e| {
            let (line, column) = e.location().map_or((0, 0), |l| (l.line(), l.column()));
            ConfigError::Syntax {
                file: file.to_string(),
                line,
                column,
                message: e.to_string(),
            }
        })?;
        let problems = cfg.validate();
        if problems.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::invalid(file, problems))
        }
    }

    /// Every problem with the values (empty when the configuration is usable).
    pub fn validate(&self) -> Vec<Problem> {
        let mut v = Validator::default();
        let a = &self.arms;
        validate_arm(
            &mut v,
            "arms.gripper",
            &a.gripper,
            &GRIPPER_ALPHA_PATTERN,
            &[0, 1],
        );
        validate_arm(
            &mut v,
            "arms.fixer",
            &a.fixer,
            &FIXER_ALPHA_PATTERN,
            &[0, 1, 2, 3],
        );
        v.positive(
            "arms.peduncle_offset_mm",
            a.peduncle_offset_mm,
            "the paper uses 100",
        );
        v.non_negative("arms.fixer_approach_weight", a.fixer_approach_weight);
        v.non_negative("arms.fixer_margin_weight", a.fixer_margin_weight);
        if a.fixer_approach_weight + a.fixer_margin_weight <= 0.0 {
            v.problem(
                "arms.fixer_margin_weight",
                "at least one fixer IK weight must be > 0",
            );
        }
        if !(8..=3600).contains(&a.fixer_yaw_samples) {
            v.problem(
                "arms.fixer_yaw_samples",
                format!(
                    "must be in 8..=3600 (got {}); 61 samples = 3 deg steps",
                    a.fixer_yaw_samples
                ),
            );
        }

        let mut names = std::collections::HashSet::new();
        for (i, s) in self.chassis.shapes.iter().enumerate() {
            let key = format!("chassis.shapes[{i}]");
            if s.name.trim().is_empty() {
                v.problem(format!("{key}.name"), "give the shape a name for messages");
            } else if !names.insert(s.name.as_str()) {
                v.problem(
                    format!("{key}.name"),
                    format!("'{}' is used twice; names must be unique", s.name),
                );
            }
            match &s.geometry {
                ShapeGeometry::Cuboid {
                    center_mm,
                    half_extents_mm,
                    rpy_deg,
                } => {
                    v.finite3(&format!("{key}.cuboid.center_mm"), center_mm);
                    v.finite3(&format!("{key}.cuboid.rpy_deg"), rpy_deg);
                    for (j, h) in half_extents_mm.iter().enumerate() {
                        v.positive(
                            &format!("{key}.cuboid.half_extents_mm[{j}]"),
                            *h,
                            "half sizes in mm",
                        );
                    }
                }
                ShapeGeometry::Capsule {
                    a_mm,
                    b_mm,
                    radius_mm,
                } => {
                    v.finite3(&format!("{key}.capsule.a_mm"), a_mm);
                    v.finite3(&format!("{key}.capsule.b_mm"), b_mm);
                    v.positive(
                        &format!("{key}.capsule.radius_mm"),
                        *radius_mm,
                        "radius in mm",
                    );
                }
            }
        }

        let c = &self.camera;
        let k = &c.intrinsics;
        if k.width == 0 || k.height == 0 {
            v.problem("camera.intrinsics", "width and height must be > 0 pixels");
        }
        v.positive(
            "camera.intrinsics.fx",
            k.fx,
            "focal length in pixels, ~615 for a D435 at 640x480",
        );
        v.positive(
            "camera.intrinsics.fy",
            k.fy,
            "focal length in pixels, ~615 for a D435 at 640x480",
        );
        if !(k.cx > 0.0 && k.cx < f64::from(k.width)) {
            v.problem(
                "camera.intrinsics.cx",
                format!("must lie inside the image (0, {}) px", k.width),
            );
        }
        if !(k.cy > 0.0 && k.cy < f64::from(k.height)) {
            v.problem(
                "camera.intrinsics.cy",
                format!("must lie inside the image (0, {}) px", k.height),
            );
        }
        let [dmin, dmax] = c.depth_range_m;
        if !(dmin > 0.0 && dmax > dmin && dmax.is_finite()) {
            v.problem(
                "camera.depth_range_m",
                format!("needs 0 < min < max in metres (got [{dmin}, {dmax}])"),
            );
        }
        validate_frame(&mut v, "camera.extrinsics", &c.extrinsics);
        validate_frame(&mut v, "mounting", &self.mounting);

        let w = &self.workspace;
        if !(2.0..=100.0).contains(&w.resolution_mm) {
            v.problem(
                "workspace.resolution_mm",
                format!(
                    "must be in [2, 100] mm (got {}); 10 mm is the default",
                    w.resolution_mm
                ),
            );
        }
        v.non_negative("workspace.min_visible_l", w.min_visible_l);
        validate_link(&mut v, &self.link);
        v.problems
    }
}

fn validate_arm(v: &mut Validator, key: &str, arm: &ArmConfig, alphas: &[f64], zero_d: &[usize]) {
    v.finite3(&format!("{key}.base_mm"), &arm.base_mm);
    if arm.links.len() != alphas.len() {
        v.problem(
            format!("{key}.links"),
            format!(
                "needs exactly {} DH rows (got {})",
                alphas.len(),
                arm.links.len()
            ),
        );
        return;
    }
    for (i, l) in arm.links.iter().enumerate() {
        let lk = format!("{key}.links[{i}]");
        v.positive(&format!("{lk}.a_mm"), l.a_mm, "link length in mm");
        if !l.d_mm.is_finite() {
            v.problem(format!("{lk}.d_mm"), "must be a finite number of mm");
        } else if zero_d.contains(&i) && l.d_mm != 0.0 {
            v.problem(
                format!("{lk}.d_mm"),
                format!(
                    "the closed-form IK for this arm needs d = 0 here (got {})",
                    l.d_mm
                ),
            );
        }
        let want = alphas[i].to_degrees();
        if (l.alpha_deg - want).abs() > 1e-9 {
            v.problem(
                format!("{lk}.alpha_deg"),
                format!("the closed-form IK for this arm is derived for alpha = {want} deg here (got {})", l.alpha_deg),
            );
        }
        let [lo, hi] = l.limits_deg;
        if !(lo.is_finite() && hi.is_finite() && lo < hi && lo >= -180.0 && hi <= 180.0) {
            v.problem(
                format!("{lk}.limits_deg"),
                format!("needs -180 <= min < max <= 180 deg (got [{lo}, {hi}]); the paper uses [-90, 90]"),
            );
        }
        v.positive(
            &format!("{lk}.radius_mm"),
            l.radius_mm,
            "capsule radius in mm",
        );
    }
    v.positive(
        &format!("{key}.end_effector_radius_mm"),
        arm.end_effector_radius_mm,
        "sphere radius in mm",
    );
    if arm.home_deg.len() != arm.links.len() {
        v.problem(
            format!("{key}.home_deg"),
            format!(
                "needs one angle per joint ({}), got {}",
                arm.links.len(),
                arm.home_deg.len()
            ),
        );
    } else {
        for (i, (h, l)) in arm.home_deg.iter().zip(&arm.links).enumerate() {
            let [lo, hi] = l.limits_deg;
            if !(*h >= lo && *h <= hi) {
                v.problem(
                    format!("{key}.home_deg[{i}]"),
                    format!("{h} deg is outside the joint's limits [{lo}, {hi}]"),
                );
            }
        }
    }
}

fn validate_link(v: &mut Validator, l: &LinkConfig) {
    if let Err(e) = l.fc.parse::<crate::link::address::LinkAddress>() {
        v.problem("link.fc", e.to_string());
    }
    if l.system_id == 0 {
        v.problem("link.system_id", "must be 1..=255 (0 is broadcast)");
    }
    if l.component_id == 0 || l.component_id == 1 {
        v.problem(
            "link.component_id",
            format!(
                "{} is broadcast or the autopilot; the companion uses 191",
                l.component_id
            ),
        );
    }
    if !(0.5..=30.0).contains(&l.heartbeat_timeout_s) {
        v.problem(
            "link.heartbeat_timeout_s",
            format!(
                "must be in [0.5, 30] s (got {}); 3 s is usual",
                l.heartbeat_timeout_s
            ),
        );
    }
    let r = &l.stream_rates_hz;
    if !(r.attitude >= 50.0 && r.attitude <= 400.0) {
        v.problem(
            "link.stream_rates_hz.attitude",
            format!(
                "must be in [50, 400] Hz (got {}): pose interpolation at capture time needs it",
                r.attitude
            ),
        );
    }
    if !(r.local_position >= 20.0 && r.local_position <= 200.0) {
        v.problem(
            "link.stream_rates_hz.local_position",
            format!("must be in [20, 200] Hz (got {})", r.local_position),
        );
    }
    for (k, x) in [
        ("global_position", r.global_position),
        ("sys_status", r.sys_status),
        ("extended_sys_state", r.extended_sys_state),
    ] {
        if !(x > 0.0 && x <= 100.0) {
            v.problem(
                format!("link.stream_rates_hz.{k}"),
                format!("must be in (0, 100] Hz (got {x})"),
            );
        }
    }
    if !(10.0..=50.0).contains(&l.setpoint_rate_hz) {
        v.problem(
            "link.setpoint_rate_hz",
            format!(
                "must be in [10, 50] Hz (got {}); offboard control needs >= 10 Hz",
                l.setpoint_rate_hz
            ),
        );
    }
    if l.gcs_system_ids.is_empty() || l.gcs_system_ids.contains(&0) {
        v.problem("link.gcs_system_ids", "list the ground stations' system ids (1..=255), e.g. [255] for QGroundControl and MAVProxy");
    }
}

fn validate_frame(v: &mut Validator, key: &str, f: &FrameConfig) {
    v.finite3(&format!("{key}.translation_m"), &f.translation_m);
    for (i, step) in f.rotation.iter().enumerate() {
        let sk = format!("{key}.rotation[{i}]");
        match step {
            RotationStep::RotXDeg(a) | RotationStep::RotYDeg(a) | RotationStep::RotZDeg(a) => {
                if !a.is_finite() {
                    v.problem(sk, "angle must be a finite number of degrees");
                }
            }
            RotationStep::Matrix(m) => {
                let r = Matrix3::from_fn(|i, j| m[i][j]);
                let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
                if !(ortho < 1e-6 && (r.determinant() - 1.0).abs() < 1e-6) {
                    v.problem(
                        format!("{sk}.matrix"),
                        "must be a rotation (orthonormal rows, determinant +1); check for a typo or a mirrored axis",
                    );
                }
            }
        }
    }
}

#[derive(Default)]
struct Validator {
    problems: Vec<Problem>,
}

impl Validator {
    fn problem(&mut self, key: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            key: key.into(),
            message: message.into(),
        });
    }
    fn positive(&mut self, key: &str, x: f64, hint: &str) {
        if !(x > 0.0 && x.is_finite()) {
            self.problem(key, format!("must be > 0 (got {x}); {hint}"));
        }
    }
    fn non_negative(&mut self, key: &str, x: f64) {
        if !(x >= 0.0 && x.is_finite()) {
            self.problem(key, format!("must be >= 0 (got {x})"));
        }
    }
    fn finite3(&mut self, key: &str, x: &[f64; 3]) {
        if !x.iter().all(|c| c.is_finite()) {
            self.problem(key, "every component must be a finite number");
        }
    }
}

impl FrameConfig {
    /// The rotation matrix (product of the steps, left to right).
    pub fn rotation_matrix(&self) -> Rotation3<f64> {
        self.rotation.iter().fold(Rotation3::identity(), |acc, s| {
            acc * match s {
                RotationStep::RotXDeg(a) => {
                    Rotation3::from_axis_angle(&Vector3::x_axis(), a.to_radians())
                }
                RotationStep::RotYDeg(a) => {
                    Rotation3::from_axis_angle(&Vector3::y_axis(), a.to_radians())
                }
                RotationStep::RotZDeg(a) => {
                    Rotation3::from_axis_angle(&Vector3::z_axis(), a.to_radians())
                }
                RotationStep::Matrix(m) => {
                    Rotation3::from_matrix_unchecked(Matrix3::from_fn(|i, j| m[i][j]))
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_config_is_valid() {
        let c = Config::builtin().expect("default config must load");
        assert_eq!(c.arms.gripper.links.len(), 3);
        assert_eq!(c.arms.fixer.links.len(), 4);
    }

    #[test]
    fn rotation_steps_compose_left_to_right() {
        let f = FrameConfig {
            translation_m: [0.0; 3],
            rotation: vec![
                RotationStep::RotYDeg(-15.0),
                RotationStep::Matrix([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
            ],
        };
        let r = f.rotation_matrix();
        // Camera forward (z) maps to arm forward, pitched 15 deg down (+z0 is down).
        let fwd = r * Vector3::z();
        assert!((fwd.x - 15f64.to_radians().cos()).abs() < 1e-12);
        assert!((fwd.z - 15f64.to_radians().sin()).abs() < 1e-12);
        assert!(fwd.y.abs() < 1e-12);
    }

    #[test]
    fn syntax_errors_carry_line_and_column() {
        let e = Config::from_yaml("arms: [1, 2\n", "x.yaml").unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("x.yaml:"), "{s}");
        match e {
            ConfigError::Syntax { line, column, .. } => assert!(line >= 1 && column >= 1),
            other => panic!("expected syntax error, got {other}"),
        }
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_path() {
        let text = DEFAULT_YAML.replace("peduncle_offset_mm:", "peduncle_ofset_mm:");
        let s = Config::from_yaml(&text, "x.yaml").unwrap_err().to_string();
        assert!(s.contains("peduncle_ofset_mm"), "{s}");
        assert!(s.contains("arms"), "{s}");
    }

    #[test]
    fn every_invalid_value_is_listed_with_its_key() {
        let mut c = Config::builtin().unwrap();
        c.arms.gripper.links[2].a_mm = -1.0;
        c.arms.fixer.home_deg[1] = 120.0;
        c.camera.depth_range_m = [0.5, 0.1];
        c.camera.extrinsics.rotation = vec![RotationStep::Matrix([
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, -1.0],
        ])];
        let keys: Vec<String> = c.validate().into_iter().map(|p| p.key).collect();
        for k in [
            "arms.gripper.links[2].a_mm",
            "arms.fixer.home_deg[1]",
            "camera.depth_range_m",
            "camera.extrinsics.rotation[0].matrix",
        ] {
            assert!(keys.iter().any(|x| x == k), "missing {k} in {keys:?}");
        }
    }

    #[test]
    fn unsupported_dh_structure_is_refused() {
        let mut c = Config::builtin().unwrap();
        c.arms.fixer.links[1].alpha_deg = -90.0;
        c.arms.gripper.links.pop();
        let p = c.validate();
        assert!(
            p.iter().any(|p| p.key == "arms.fixer.links[1].alpha_deg"),
            "{p:?}"
        );
        assert!(p.iter().any(|p| p.key == "arms.gripper.links"), "{p:?}");
    }
}
