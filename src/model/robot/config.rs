//! The robot's section of the configuration: the two arms (`arms`) and the UAV's own
//! obstacles (`chassis`), with their validation. [`super::Robot::from_config`] turns them
//! into the model.

use serde::{Deserialize, Serialize};

use crate::config::Validator;
use crate::model::kinematics::{FIXER_ALPHA_PATTERN, GRIPPER_ALPHA_PATTERN};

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
    /// The longest fruit the gripper is sent for (mm, its largest measured size): at most the
    /// iris opening (twice the gripper's `end_effector_radius_mm`). 100 mm when absent (files
    /// written before it existed).
    #[serde(default = "default_fruit_max_mm")]
    pub fruit_max_mm: f64,
    /// Weight of "jaws approach the peduncle horizontally" in the fixer's IK.
    pub fixer_approach_weight: f64,
    /// Weight of the smallest joint-limit margin (rad) in the fixer's IK.
    pub fixer_margin_weight: f64,
    /// Samples of the fixer's first joint before refinement (redundancy resolution).
    pub fixer_yaw_samples: usize,
}

/// The longest fruit a 110 mm iris is sent for, with a few millimetres of aim each side (mm).
fn default_fruit_max_mm() -> f64 {
    100.0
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

impl ArmsConfig {
    /// Records every problem of the section mounted at `key` (`arms`).
    pub(crate) fn validate(&self, v: &mut Validator, key: &str) {
        self.gripper.validate(
            v,
            &format!("{key}.gripper"),
            &GRIPPER_ALPHA_PATTERN,
            &[0, 1],
        );
        self.fixer.validate(
            v,
            &format!("{key}.fixer"),
            &FIXER_ALPHA_PATTERN,
            &[0, 1, 2, 3],
        );
        v.positive(
            &format!("{key}.peduncle_offset_mm"),
            self.peduncle_offset_mm,
            "the paper uses 100",
        );
        let opening = 2.0 * self.gripper.end_effector_radius_mm;
        if !(self.fruit_max_mm > 0.0 && self.fruit_max_mm <= opening) {
            v.problem(
                format!("{key}.fruit_max_mm"),
                format!(
                    "must be above 0 and at most the iris opening, twice \
                     {key}.gripper.end_effector_radius_mm ({opening:.0} mm; got {}): the \
                     longest fruit the gripper is sent for; 100 fits a 110 mm iris",
                    self.fruit_max_mm
                ),
            );
        }
        v.non_negative(
            &format!("{key}.fixer_approach_weight"),
            self.fixer_approach_weight,
        );
        v.non_negative(
            &format!("{key}.fixer_margin_weight"),
            self.fixer_margin_weight,
        );
        if self.fixer_approach_weight + self.fixer_margin_weight <= 0.0 {
            v.problem(
                format!("{key}.fixer_margin_weight"),
                "at least one fixer IK weight must be > 0",
            );
        }
        if !(8..=3600).contains(&self.fixer_yaw_samples) {
            v.problem(
                format!("{key}.fixer_yaw_samples"),
                format!(
                    "must be in 8..=3600 (got {}); 61 samples = 3 deg steps",
                    self.fixer_yaw_samples
                ),
            );
        }
    }
}

impl ArmConfig {
    /// The closed-form IK fixes the DH structure: `alphas` (rad) per row and which rows need
    /// `d = 0`.
    fn validate(&self, v: &mut Validator, key: &str, alphas: &[f64], zero_d: &[usize]) {
        v.finite3(&format!("{key}.base_mm"), &self.base_mm);
        if self.links.len() != alphas.len() {
            v.problem(
                format!("{key}.links"),
                format!(
                    "needs exactly {} DH rows (got {})",
                    alphas.len(),
                    self.links.len()
                ),
            );
            return;
        }
        for (i, l) in self.links.iter().enumerate() {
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
            self.end_effector_radius_mm,
            "sphere radius in mm",
        );
        if self.home_deg.len() != self.links.len() {
            v.problem(
                format!("{key}.home_deg"),
                format!(
                    "needs one angle per joint ({}), got {}",
                    self.links.len(),
                    self.home_deg.len()
                ),
            );
        } else {
            for (i, (h, l)) in self.home_deg.iter().zip(&self.links).enumerate() {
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
}

impl ChassisConfig {
    /// Records every problem of the section mounted at `key` (`chassis`).
    pub(crate) fn validate(&self, v: &mut Validator, key: &str) {
        let mut names = std::collections::HashSet::new();
        for (i, s) in self.shapes.iter().enumerate() {
            let key = format!("{key}.shapes[{i}]");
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
    }
}

#[cfg(test)]
mod tests {
    use crate::config::Config;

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

    #[test]
    fn a_longest_fruit_beyond_the_iris_opening_is_refused() {
        let mut c = Config::builtin().unwrap();
        for (max, ok) in [(100.0, true), (110.0, true), (111.0, false), (0.0, false)] {
            c.arms.fruit_max_mm = max;
            let p = c.validate();
            let named = p.iter().find(|p| p.key == "arms.fruit_max_mm");
            assert_eq!(named.is_none(), ok, "{max}: {p:?}");
            if let Some(p) = named {
                assert!(p.message.contains("110 mm"), "{}", p.message);
            }
        }
    }

    #[test]
    fn a_file_without_the_longest_fruit_gets_100_mm() {
        let text = crate::config::DEFAULT_YAML.replacen("  fruit_max_mm: 100\n", "", 1);
        assert_ne!(text, crate::config::DEFAULT_YAML);
        let c = Config::from_yaml(&text, "old.yaml").unwrap();
        assert_eq!(c.arms.fruit_max_mm, 100.0);
    }

    #[test]
    fn duplicate_and_empty_shape_names_are_refused() {
        let mut c = Config::builtin().unwrap();
        c.chassis.shapes[1].name = c.chassis.shapes[0].name.clone();
        c.chassis.shapes[2].name = " ".into();
        let keys: Vec<String> = c.validate().into_iter().map(|p| p.key).collect();
        assert_eq!(keys, ["chassis.shapes[1].name", "chassis.shapes[2].name"]);
    }
}
