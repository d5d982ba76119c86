//! One fruit hanging on its elastic peduncle, in local NED, and what the iris hand and the
//! fixer's jaw need of its geometry: the silhouette's fit in the hand's opening, the nearest
//! peduncle point, the peduncle's torsion and bending springs (equations in [`super`]).

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Vector3};

use crate::orchard::{Fruit, PEDUNCLE_RADIUS_M};

/// The iris hand's clear opening (mm): issue 9, item 7 (the prototype's hand around 7-11 cm
/// fruit).
pub const HAND_OPENING_MM: f64 = 110.0;
/// Length of the fingers along the hand's axis (mm). Estimate: the paper shows slender
/// cylinders spanning the hand's depth but gives no size; 60 mm covers a fruit's broad middle.
pub const FINGER_LENGTH_MM: f64 = 60.0;
/// Gap between the fixer jaw's static and active parts when open (mm). Estimate: the paper
/// gives none; the configuration wraps the jaw in a 30 mm-radius sphere, and 40 mm leaves the
/// 8 mm peduncle a margin like the hand's.
pub const JAW_OPENING_MM: f64 = 40.0;
/// Half the jaw's width along the peduncle (mm): how far from either end the clamp must be.
pub const JAW_HALF_WIDTH_MM: f64 = 5.0;

/// Peduncle shear modulus (Pa). Chosen (see the module docs) for the detachment behaviour; it
/// gives `E` ~0.45 GPa, within the range of green plant stems.
pub const PEDUNCLE_SHEAR_MODULUS_PA: f64 = 1.75e8;
/// Poisson's ratio of the stem tissue (sets `E = 2 (1 + ν) G`).
pub const PEDUNCLE_POISSON: f64 = 0.3;
/// Torsional stiffness of the twig the peduncle hangs from (N·m/rad). Chosen: the twig and
/// the branch turn with a free peduncle; see the module docs.
pub const TWIG_TORSION_NM_PER_RAD: f64 = 0.3;
/// Breaking torque of the abscission zone, `[low, high]` (N·m), uniform per fruit. Chosen
/// below the wrist servo's 1.67 N·m.
pub const BREAKING_TORQUE_NM: [f64; 2] = [0.15, 0.6];
/// Wrist twist that detaches every fruit while the fixer holds (rad): a quarter turn.
pub const TWIST_THRESHOLD_RAD: f64 = std::f64::consts::FRAC_PI_2;
/// Largest twist the wrist can apply (rad): the LX-16A turns ±120° about its centre.
pub const WRIST_STROKE_RAD: f64 = 2.0 * std::f64::consts::FRAC_PI_3;
/// Friction force with which the soft fingers hold a fruit against a pull (N). Estimate:
/// several times the heaviest scene fruit's weight (~3.7 N).
pub const GRIP_FORCE_N: f64 = 15.0;
/// Friction force with which the closed jaw holds the peduncle against a pull along the jaw
/// (N). Estimate: the jaw's servo (~1.67 N·m) on a ~30 mm lever presses ~50 N; a friction
/// coefficient of ~0.2 on a wet green stem leaves ~10 N.
pub const JAW_GRIP_FORCE_N: f64 = 10.0;
/// Lateral stiffness of the fruiting twig the peduncle hangs from (N/m). Chosen: a thin twig
/// that a ~200 g fruit bends ~1 cm, so a 10 N pull moves it 5 cm.
pub const TWIG_BENDING_N_PER_M: f64 = 200.0;

/// In-plane directions sampled for the silhouette fit (1° steps: the fit is exact to
/// ~0.005 mm).
const SILHOUETTE_SAMPLES: usize = 360;

/// Where a tree stands: its scene frame (x right, y down, z forward of the scene's default
/// camera) -> local NED, with the scene origin at `origin_ned_m` and the scene's forward axis
/// along `heading_rad` (0 = north, clockwise).
pub fn tree_to_ned(origin_ned_m: Vector3<f64>, heading_rad: f64) -> Isometry3<f64> {
    let (s, c) = heading_rad.sin_cos();
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        Vector3::new(-s, c, 0.0),
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(c, s, 0.0),
    ]));
    Isometry3::from_parts(Translation3::from(origin_ned_m), r.into())
}

/// One fruit hanging on its peduncle, in local NED, at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct HangingFruit {
    /// Index in the scene.
    pub id: usize,
    /// Centre at rest (NED, m).
    pub center_ned: Point3<f64>,
    /// Fruit frame -> NED; the long axis is the frame's y, pointing to the stem end.
    pub rot_ned: Rotation3<f64>,
    /// Equatorial radius (m).
    pub radius_m: f64,
    /// Half length towards the stem (m).
    pub half_top_m: f64,
    /// Half length away from the stem (m).
    pub half_bottom_m: f64,
    /// Peduncle at the fruit: the stem end (NED, m).
    pub stem_end_ned: Point3<f64>,
    /// Peduncle at the branch (NED, m).
    pub attach_ned: Point3<f64>,
}

fn second_moment_m4() -> f64 {
    std::f64::consts::PI * (2.0 * PEDUNCLE_RADIUS_M).powi(4) / 64.0
}

/// Torsional rigidity `G J` of the peduncle (N·m²/rad).
fn torsional_rigidity() -> f64 {
    PEDUNCLE_SHEAR_MODULUS_PA * 2.0 * second_moment_m4()
}

/// Bending rigidity `E I` of the peduncle (N·m²).
fn bending_rigidity() -> f64 {
    2.0 * (1.0 + PEDUNCLE_POISSON) * PEDUNCLE_SHEAR_MODULUS_PA * second_moment_m4()
}

impl HangingFruit {
    /// An orchard fruit of a tree placed by `tree_to_ned` (scene frame -> NED).
    pub fn from_scene(f: &Fruit, tree_to_ned: &Isometry3<f64>) -> Self {
        let stem_end = f.center + f.rot * Vector3::new(0.0, f.half_top, 0.0);
        Self {
            id: f.id,
            center_ned: tree_to_ned * f.center,
            rot_ned: tree_to_ned.rotation.to_rotation_matrix() * f.rot,
            radius_m: f.radius,
            half_top_m: f.half_top,
            half_bottom_m: f.half_bottom,
            stem_end_ned: tree_to_ned * stem_end,
            attach_ned: tree_to_ned * f.peduncle_top,
        }
    }

    /// Peduncle length from the stem end to the branch (m).
    pub fn peduncle_length_m(&self) -> f64 {
        (self.attach_ned - self.stem_end_ned).norm()
    }

    /// Torsional stiffness at the stem end without the fixer (N·m/rad): peduncle and twig in
    /// series.
    pub fn free_stiffness_nm_per_rad(&self) -> f64 {
        1.0 / (self.peduncle_length_m() / torsional_rigidity() + 1.0 / TWIG_TORSION_NM_PER_RAD)
    }

    /// Torsional stiffness at the stem end with the jaw clamped `clamp_m` above it (N·m/rad).
    pub fn clamped_stiffness_nm_per_rad(clamp_m: f64) -> f64 {
        torsional_rigidity() / clamp_m
    }

    /// Probability that a twist of `twist_rad` detaches this fruit without the fixer holding:
    /// the share of breaking torques below the torque it puts on the stem end.
    pub fn free_detach_probability(&self, twist_rad: f64) -> f64 {
        let tau = self.free_stiffness_nm_per_rad() * twist_rad.abs().min(WRIST_STROKE_RAD);
        let [lo, hi] = BREAKING_TORQUE_NM;
        ((tau - lo) / (hi - lo)).clamp(0.0, 1.0)
    }

    /// How far the closed jaw may carry the peduncle point it holds, `clamp_m` above the stem
    /// end, from where it was at rest before the peduncle slips out of the jaw (m): the jaw's
    /// friction against the peduncle above the clamp (a bending cantilever) and the twig, in
    /// series. Over a hover's drift (a few cm) the jaw holds and the fruit comes with it.
    pub fn clamp_slip_m(&self, clamp_m: f64) -> f64 {
        let above = (self.peduncle_length_m() - clamp_m).max(0.0);
        JAW_GRIP_FORCE_N * (above.powi(3) / (3.0 * bending_rigidity()) + 1.0 / TWIG_BENDING_N_PER_M)
    }

    /// The peduncle point `along` metres from the stem end, at rest (NED).
    pub(super) fn peduncle_point(&self, along: f64) -> Point3<f64> {
        let ab = self.attach_ned - self.stem_end_ned;
        self.stem_end_ned + ab * (along / ab.norm())
    }

    /// How far the hand may displace the still-attached fruit before it is pulled out of the
    /// grip (m): the peduncle's bending spring against the grip force.
    pub fn pull_out_m(&self) -> f64 {
        GRIP_FORCE_N * self.peduncle_length_m().powi(3) / (3.0 * bending_rigidity())
    }

    /// Support function of the egg in NED direction `v` (unit): how far it reaches along `v`
    /// from its centre (m).
    fn support_m(&self, v: &Vector3<f64>) -> f64 {
        let u = self.rot_ned.inverse() * v;
        let half = if u.y > 0.0 {
            self.half_top_m
        } else {
            self.half_bottom_m
        };
        (self.radius_m.powi(2) * (u.x * u.x + u.z * u.z) + (half * u.y).powi(2)).sqrt()
    }

    /// Smallest clearance (mm) between the iris opening and the fruit's silhouette when the
    /// fruit centre is offset by `lateral_mm` (in the iris plane) from a hand with approach
    /// axis `axis`: negative when it does not fit.
    pub(super) fn iris_clearance_mm(&self, axis: &Vector3<f64>, lateral_mm: &Vector3<f64>) -> f64 {
        let n = axis.normalize();
        let b1 = n
            .cross(&Vector3::z())
            .try_normalize(1e-6)
            .unwrap_or_else(|| n.cross(&Vector3::x()).normalize());
        let b2 = n.cross(&b1);
        let reach = (0..SILHOUETTE_SAMPLES)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / SILHOUETTE_SAMPLES as f64;
                let v = b1 * a.cos() + b2 * a.sin();
                self.support_m(&v) * 1000.0 + lateral_mm.dot(&v)
            })
            .fold(f64::NEG_INFINITY, f64::max);
        HAND_OPENING_MM / 2.0 - reach
    }

    /// Lateral slack (mm) of this fruit centred in a hand approaching along `axis`: the
    /// opening's radius minus the silhouette's largest half-width across the hand.
    pub fn lateral_slack_mm(&self, axis: &Vector3<f64>) -> f64 {
        self.iris_clearance_mm(axis, &Vector3::zeros())
    }

    /// The point of the peduncle `height_m` above the fruit's centre (NED, up = -z), or its
    /// end nearest that height when the peduncle does not reach it.
    pub fn peduncle_at_height(&self, height_m: f64) -> Point3<f64> {
        let ab = self.attach_ned - self.stem_end_ned;
        let want_z = self.center_ned.z - height_m;
        let s = if ab.z.abs() < 1e-9 {
            0.0
        } else {
            ((want_z - self.stem_end_ned.z) / ab.z).clamp(0.0, 1.0)
        };
        self.stem_end_ned + ab * s
    }

    /// Nearest point of the peduncle to `p` (NED): distance (m) and distance from the stem
    /// end along the peduncle (m).
    pub fn peduncle_nearest(&self, p: &Point3<f64>) -> (f64, f64) {
        let ab = self.attach_ned - self.stem_end_ned;
        let len = ab.norm();
        let s = ((p - self.stem_end_ned).dot(&ab) / (len * len)).clamp(0.0, 1.0);
        ((self.stem_end_ned + ab * s - p).norm(), s * len)
    }
}
