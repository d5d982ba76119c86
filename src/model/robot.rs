//! The assembled robot model: both arms (one [`Arm`] type each: chain, collision body, stowed
//! pose), the chassis, the camera and "up", built once from a validated [`Config`].
//!
//! The robot section of the configuration (`arms`, `chassis`) and its validation live in
//! [`config`], next to the model they describe.

pub mod config;

use nalgebra::{IsometryMatrix3, Point3, Vector3};

use crate::config::{Config, ConfigError, Problem};
use crate::model::camera::Camera;
use crate::model::collision::{ArmShape, CollisionModel};
use crate::model::kinematics::{
    DhChain, DhLink, FixerIk, FixerPreference, GripperIk, IkSolution, Unreachable,
};
use config::ArmConfig;

/// Which arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArmId {
    /// The 3-DoF arm that grasps and twists the fruit.
    Gripper,
    /// The 4-DoF arm that holds the peduncle.
    Fixer,
}

impl ArmId {
    /// Both arms, gripper first.
    pub const ALL: [ArmId; 2] = [ArmId::Gripper, ArmId::Fixer];

    /// Lower-case name, as on the command line and in configuration keys.
    pub fn name(self) -> &'static str {
        match self {
            ArmId::Gripper => "gripper",
            ArmId::Fixer => "fixer",
        }
    }

    /// Number of joints (the closed-form IK is derived for these chains).
    pub fn dof(self) -> usize {
        match self {
            ArmId::Gripper => 3,
            ArmId::Fixer => 4,
        }
    }

    /// The arm that works beside this one.
    pub fn other(self) -> ArmId {
        match self {
            ArmId::Gripper => ArmId::Fixer,
            ArmId::Fixer => ArmId::Gripper,
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Most joints an arm has (the fixer's four).
pub const MAX_JOINTS: usize = 4;

/// Joint angles of one arm (rad), as many as that arm has joints.
///
/// Why this and not `[f64; N]`: one [`Arm`] type serves both arms (3 and 4 joints), so it
/// needs one joint type for both. Const generics would make the gripper and the fixer two
/// types again (and `robot.arm(id)` impossible); a `Vec` would allocate in the workspace
/// build's inner loop. A fixed-capacity array with a length is `Copy`, never allocates and
/// reads as a slice (it derefs to `[f64]`). The closed-form solvers behind [`Arm`] keep their
/// exact `[f64; N]` types.
#[derive(Clone, Copy)]
pub struct Joints {
    q: [f64; MAX_JOINTS],
    len: u8,
}

/// A joint list longer than any arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{got} joint angles given; an arm has at most {MAX_JOINTS}")]
pub struct TooManyJoints {
    /// How many were given.
    pub got: usize,
}

impl Joints {
    /// Copies up to [`MAX_JOINTS`] angles.
    pub fn from_slice(q: &[f64]) -> Result<Self, TooManyJoints> {
        if q.len() > MAX_JOINTS {
            return Err(TooManyJoints { got: q.len() });
        }
        let mut out = [0.0; MAX_JOINTS];
        out[..q.len()].copy_from_slice(q);
        Ok(Self {
            q: out,
            len: q.len() as u8,
        })
    }
}

impl<const N: usize> From<[f64; N]> for Joints {
    fn from(q: [f64; N]) -> Self {
        const { assert!(N <= MAX_JOINTS, "an arm has at most MAX_JOINTS joints") };
        let mut out = [0.0; MAX_JOINTS];
        out[..N].copy_from_slice(&q);
        Self {
            q: out,
            len: N as u8,
        }
    }
}

impl std::ops::Deref for Joints {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.q[..usize::from(self.len)]
    }
}

impl PartialEq for Joints {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl std::fmt::Debug for Joints {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        (**self).fmt(f)
    }
}

/// A solved configuration of one arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmSolution {
    /// Joint angles (rad).
    pub q: Joints,
    /// Distance between FK(q) and the target (mm).
    pub error_mm: f64,
    /// The preference score the solution won with (higher is better).
    pub score: f64,
}

impl<const N: usize> From<IkSolution<N>> for ArmSolution {
    fn from(s: IkSolution<N>) -> Self {
        Self {
            q: s.q.into(),
            error_mm: s.error_mm,
            score: s.score,
        }
    }
}

/// The arm-specific part: which closed form inverts the chain.
#[derive(Debug, Clone, PartialEq)]
enum Kinematics {
    /// 3 joints, closed-form IK with up to four branches.
    Gripper(GripperIk),
    /// 4 joints, one redundant: sampled first joint, closed form for the rest.
    Fixer(FixerIk),
}

/// The `[f64; N]` a solver needs from a slice the caller says has `N` angles.
///
/// Panics on a length mismatch: joint vectors come from this arm's own solver, home pose or a
/// caller that checked [`Arm::dof`], so a mismatch is a bug, not bad input.
fn fixed<const N: usize>(q: &[f64], arm: ArmId) -> [f64; N] {
    match q.try_into() {
        Ok(a) => a,
        Err(_) => panic!(
            "{} joint angles given to the {} arm, which has {N}",
            q.len(),
            arm.name()
        ),
    }
}

/// One arm: its DH chain and inverse kinematics, its collision body and its stowed pose.
///
/// The same type serves both arms; what differs (3 or 4 joints, closed-form or sampled IK)
/// is inside. Joint vectors are slices of [`Arm::dof`] angles; every method taking one panics
/// when given another length. The servo map (joint <-> LX-16A ids, offsets, directions)
/// belongs here too, built with the rest from the arm's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    id: ArmId,
    kinematics: Kinematics,
    link_radii: Vec<f64>,
    ee_radius_mm: f64,
    home: Joints,
}

fn chain<const N: usize>(cfg: &ArmConfig) -> DhChain<N> {
    DhChain {
        base: Vector3::from(cfg.base_mm),
        links: std::array::from_fn(|i| {
            let l = &cfg.links[i];
            DhLink {
                a: l.a_mm,
                d: l.d_mm,
                alpha: l.alpha_deg.to_radians(),
                min: l.limits_deg[0].to_radians(),
                max: l.limits_deg[1].to_radians(),
            }
        }),
    }
}

/// Dispatches to the arm's chain with the joints as the chain's own array type.
macro_rules! with_chain {
    ($arm:expr, $q:expr, |$c:ident, $a:ident| $body:expr) => {
        match &$arm.kinematics {
            Kinematics::Gripper(ik) => {
                let $c = ik.chain();
                let $a = fixed::<3>($q, $arm.id);
                $body
            }
            Kinematics::Fixer(ik) => {
                let $c = ik.chain();
                let $a = fixed::<4>($q, $arm.id);
                $body
            }
        }
    };
}

impl Arm {
    /// Builds arm `id` from its validated configuration (the DH rows and home pose have one
    /// entry per joint); `fixer` is the redundancy preference, used only by the fixer.
    fn new(id: ArmId, cfg: &ArmConfig, fixer: FixerPreference) -> Self {
        fn home<const N: usize>(cfg: &ArmConfig) -> Joints {
            Joints::from(std::array::from_fn::<f64, N, _>(|i| {
                cfg.home_deg[i].to_radians()
            }))
        }
        let (kinematics, home) = match id {
            ArmId::Gripper => (
                Kinematics::Gripper(GripperIk::new(chain::<3>(cfg))),
                home::<3>(cfg),
            ),
            ArmId::Fixer => (
                Kinematics::Fixer(FixerIk::new(chain::<4>(cfg), fixer)),
                home::<4>(cfg),
            ),
        };
        Self {
            id,
            kinematics,
            link_radii: cfg.links.iter().map(|l| l.radius_mm).collect(),
            ee_radius_mm: cfg.end_effector_radius_mm,
            home,
        }
    }

    /// Which arm this is.
    pub fn id(&self) -> ArmId {
        self.id
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.id.dof()
    }

    /// Stowed ("home") joints (rad).
    pub fn home(&self) -> Joints {
        self.home
    }

    /// Position of the first joint's frame in the arm base frame (mm).
    pub fn base_mm(&self) -> Vector3<f64> {
        match &self.kinematics {
            Kinematics::Gripper(ik) => ik.chain().base,
            Kinematics::Fixer(ik) => ik.chain().base,
        }
    }

    /// Upper bound of the distance from the first joint to any reachable point (mm).
    pub fn max_reach_mm(&self) -> f64 {
        match &self.kinematics {
            Kinematics::Gripper(ik) => ik.chain().max_reach(),
            Kinematics::Fixer(ik) => ik.chain().max_reach(),
        }
    }

    /// Radius of the sphere that stands for the end-effector (mm).
    pub fn end_effector_radius_mm(&self) -> f64 {
        self.ee_radius_mm
    }

    /// The end-effector staging frame at `q`.
    pub fn fk(&self, q: &[f64]) -> IsometryMatrix3<f64> {
        with_chain!(self, q, |c, a| c.fk(&a))
    }

    /// Every link frame `T_0^i`, `i = 1..=dof` (the last is [`Arm::fk`]).
    pub fn frames(&self, q: &[f64]) -> Vec<IsometryMatrix3<f64>> {
        with_chain!(self, q, |c, a| c.frames(&a).to_vec())
    }

    /// The joint origins at `q`, base first: the polyline the collision body wraps.
    pub fn joint_points(&self, q: &[f64]) -> Vec<Point3<f64>> {
        with_chain!(self, q, |c, a| c.joint_points(&a))
    }

    /// True when every joint is within its limits.
    pub fn within_limits(&self, q: &[f64]) -> bool {
        with_chain!(self, q, |c, a| c.within_limits(&a))
    }

    /// The preference score the IK ranks configurations by (higher is better): the smallest
    /// joint-limit margin for the gripper, the stated redundancy preference for the fixer.
    pub fn score(&self, q: &[f64]) -> f64 {
        match &self.kinematics {
            Kinematics::Gripper(ik) => ik.chain().min_margin(&fixed::<3>(q, self.id)),
            Kinematics::Fixer(ik) => ik.score(&fixed::<4>(q, self.id)),
        }
    }

    /// Direction of the last link (the end-effector's approach axis) in the base frame.
    pub fn approach(&self, q: &[f64]) -> Vector3<f64> {
        self.fk(q).rotation * Vector3::x()
    }

    /// Collision shapes of the arm at `q`.
    pub fn shape(&self, q: &[f64]) -> ArmShape {
        self.inflated_shape(q, 0.0)
    }

    /// Collision shapes of the arm at `q` with every part inflated by `margin_mm`.
    pub fn inflated_shape(&self, q: &[f64], margin_mm: f64) -> ArmShape {
        self.inflated_parts(q, &[margin_mm; MAX_JOINTS + 1])
    }

    /// Collision shapes of the arm at `q` with each part inflated by its own margin (mm): link
    /// `k` (from joint origin `k` to `k + 1`) by `margins_mm[k]`, the end-effector by
    /// `margins_mm[dof]` (the swept check's per-part motion bound: links near the base move
    /// less). Built without allocating: the planner builds thousands per plan.
    pub fn inflated_parts(&self, q: &[f64], margins_mm: &[f64; MAX_JOINTS + 1]) -> ArmShape {
        let mut points = [Point3::origin(); MAX_JOINTS + 1];
        let n = with_chain!(self, q, |c, a| {
            points[0] = Point3::from(c.base);
            for (p, f) in points[1..].iter_mut().zip(c.frames(&a)) {
                *p = Point3::from(f.translation.vector);
            }
            a.len()
        });
        let mut radii = [0.0; MAX_JOINTS];
        for ((r, l), m) in radii.iter_mut().zip(&self.link_radii).zip(margins_mm) {
            *r = l + m;
        }
        ArmShape::new(
            &points[..=n],
            &radii[..n],
            self.ee_radius_mm + margins_mm[n],
        )
    }

    /// The best in-limit configuration that `accept` takes (gripper: largest joint-limit
    /// margin; fixer: stated redundancy preference); `accept` says why it refuses one.
    pub fn solve(
        &self,
        target_mm: &Point3<f64>,
        mut accept: impl FnMut(&[f64]) -> Result<(), String>,
    ) -> Result<ArmSolution, Unreachable> {
        match &self.kinematics {
            Kinematics::Gripper(ik) => ik.solve(target_mm, |q| accept(q)).map(Into::into),
            Kinematics::Fixer(ik) => ik.solve(target_mm, |q| accept(q)).map(Into::into),
        }
    }

    /// Smallest joint-limit margin of `q` (rad); negative when outside.
    pub fn min_margin(&self, q: &[f64]) -> f64 {
        with_chain!(self, q, |c, a| c.min_margin(&a))
    }

    /// Radii of the capsules around the links (mm), first link first.
    pub fn link_radii_mm(&self) -> &[f64] {
        &self.link_radii
    }

    /// Every in-limit configuration reaching `target_mm`, collisions ignored (gripper: each
    /// closed-form branch; fixer: both branches at each sampled first joint). Empty when none.
    pub fn solutions(&self, target_mm: &Point3<f64>) -> Vec<Joints> {
        let mut out = Vec::new();
        self.visit(target_mm, |q| {
            // Joints of an arm always fit MAX_JOINTS.
            out.extend(Joints::from_slice(q).ok());
            false
        });
        out
    }

    /// The in-limit configuration reaching `target_mm` closest to `near` in joint space, or
    /// `None`. For the fixer the first joint is held at `near`'s first (the redundancy stays
    /// where it was), falling back to the sampled solutions: small moves stay on one branch.
    pub fn solve_near(&self, target_mm: &Point3<f64>, near: &[f64]) -> Option<Joints> {
        let dist = |q: &[f64]| -> f64 { q.iter().zip(near).map(|(a, b)| (a - b).abs()).sum() };
        let held = match &self.kinematics {
            Kinematics::Fixer(ik) if target_mm.iter().all(|v| v.is_finite()) => ik
                .solve_with_yaw(target_mm, near[0])
                .into_iter()
                .flatten()
                .filter_map(|q| Joints::from_slice(&q).ok())
                .min_by(|a, b| dist(a).total_cmp(&dist(b))),
            _ => None,
        };
        held.or_else(|| {
            self.solutions(target_mm)
                .into_iter()
                .min_by(|a, b| dist(a).total_cmp(&dist(b)))
        })
    }

    /// Offers in-limit configurations reaching `target_mm` to `visit` until it returns true
    /// (gripper: every closed-form branch; fixer: the sampled first joint, no refinement).
    /// Returns whether any in-limit configuration exists.
    fn visit(&self, target_mm: &Point3<f64>, mut visit: impl FnMut(&[f64]) -> bool) -> bool {
        match &self.kinematics {
            Kinematics::Gripper(ik) => match ik.candidates(target_mm) {
                Err(_) => false,
                Ok(c) => {
                    for q in &c {
                        if visit(q) {
                            break;
                        }
                    }
                    true
                }
            },
            Kinematics::Fixer(ik) => !matches!(
                ik.any(target_mm, |q| visit(q)),
                crate::model::kinematics::Reach::Unreachable
            ),
        }
    }
}

/// Outcome of a reachability question (see [`Robot::reach`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reach {
    /// No in-limit configuration reaches the point.
    Unreachable,
    /// In-limit configurations exist, all rejected (they collide).
    Rejected,
    /// A configuration clear of the chassis (and of the partner arm, when asked).
    Free(Joints),
}

/// Both arms' staging configurations for one fruit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarvestPose {
    /// Gripper joints with its staging point at the fruit centre.
    pub gripper: ArmSolution,
    /// Fixer joints with its staging point at the peduncle grasp point.
    pub fixer: ArmSolution,
    /// The peduncle grasp point (mm, arm frame).
    pub peduncle_mm: Point3<f64>,
}

/// Why a fruit position cannot be harvested from where the vehicle is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Infeasible {
    /// The gripper cannot stage at the fruit.
    #[error("gripper: {0}")]
    Gripper(Unreachable),
    /// The fixer cannot stage at the peduncle.
    #[error("fixer: {0}")]
    Fixer(Unreachable),
}

/// The robot model.
#[derive(Debug, Clone)]
pub struct Robot {
    arms: [Arm; 2],
    /// Chassis obstacles.
    pub collision: CollisionModel,
    /// The camera.
    pub camera: Camera,
    /// Peduncle grasp point above the fruit centre (mm).
    pub peduncle_offset_mm: f64,
    /// The longest fruit the gripper is sent for (mm).
    pub fruit_max_mm: f64,
    /// "Up" (against gravity, level hover) in the arm base frame.
    pub up: Vector3<f64>,
}

impl Robot {
    /// Builds the model from a configuration that passed [`Config::validate`]; checks what
    /// needs the model itself (stowed poses collision-free). `file` names it in messages.
    pub fn from_config(cfg: &Config, file: &str) -> Result<Self, ConfigError> {
        let a = &cfg.arms;
        // Up = -z of the body FRD frame (level hover), expressed in the arm frame.
        let up = cfg.mounting.rotation_matrix().inverse() * Vector3::new(0.0, 0.0, -1.0);
        let pref = FixerPreference {
            approach_weight: a.fixer_approach_weight,
            margin_weight: a.fixer_margin_weight,
            up,
            yaw_samples: a.fixer_yaw_samples,
        };
        let robot = Robot {
            arms: [
                Arm::new(ArmId::Gripper, &a.gripper, pref),
                Arm::new(ArmId::Fixer, &a.fixer, pref),
            ],
            collision: CollisionModel::new(&cfg.chassis),
            camera: Camera::new(&cfg.camera),
            peduncle_offset_mm: a.peduncle_offset_mm,
            fruit_max_mm: a.fruit_max_mm,
            up,
        };
        let mut problems = Vec::new();
        for id in ArmId::ALL {
            if let Some(o) = robot.chassis_hit(id, &robot.arm(id).home()) {
                problems.push(Problem {
                    key: format!("arms.{}.home_deg", id.name()),
                    message: format!(
                        "the stowed {} collides with chassis shape '{o}'; choose a collision-free pose",
                        id.name()
                    ),
                });
            }
        }
        if robot.arms_collide(
            &robot.arm(ArmId::Gripper).home(),
            &robot.arm(ArmId::Fixer).home(),
        ) {
            problems.push(Problem {
                key: "arms.fixer.home_deg".into(),
                message: "the stowed arms collide with each other; move one of the home poses"
                    .into(),
            });
        }
        if problems.is_empty() {
            Ok(robot)
        } else {
            Err(ConfigError::invalid(file, problems))
        }
    }

    /// One arm.
    pub fn arm(&self, id: ArmId) -> &Arm {
        &self.arms[id.index()]
    }

    /// Both arms' stowed poses, gripper then fixer (the planner's start when both are home).
    pub fn homes(&self) -> [Joints; 2] {
        [
            self.arm(ArmId::Gripper).home(),
            self.arm(ArmId::Fixer).home(),
        ]
    }

    /// Name of the chassis shape arm `id` touches at `q`, if any.
    pub fn chassis_hit(&self, id: ArmId, q: &[f64]) -> Option<&str> {
        self.collision
            .arm_vs_chassis(&self.arm(id).shape(q))
            .map(|o| o.name.as_str())
    }

    /// True when the arms touch each other with the gripper at `gripper` and the fixer at `fixer`.
    pub fn arms_collide(&self, gripper: &[f64], fixer: &[f64]) -> bool {
        self.collision.arm_vs_arm(
            &self.arm(ArmId::Gripper).shape(gripper),
            &self.arm(ArmId::Fixer).shape(fixer),
        )
    }

    /// Collision-free IK of arm `id` (chassis only; see [`Arm::solve`] for the preference).
    pub fn solve(&self, id: ArmId, target_mm: &Point3<f64>) -> Result<ArmSolution, Unreachable> {
        self.arm(id)
            .solve(target_mm, |q| match self.chassis_hit(id, q) {
                Some(o) => Err(format!("collides with chassis shape '{o}'")),
                None => Ok(()),
            })
    }

    /// Where the fixer grasps the peduncle of a fruit centred at `fruit_mm`.
    pub fn peduncle_point(&self, fruit_mm: &Point3<f64>) -> Point3<f64> {
        fruit_mm + self.up * self.peduncle_offset_mm
    }

    /// Staging configurations of both arms for a fruit: gripper at the fruit, fixer at the
    /// peduncle, neither touching the chassis nor each other.
    pub fn solve_harvest(&self, fruit_mm: &Point3<f64>) -> Result<HarvestPose, Infeasible> {
        let gripper = self
            .solve(ArmId::Gripper, fruit_mm)
            .map_err(Infeasible::Gripper)?;
        let gshape = self.arm(ArmId::Gripper).shape(&gripper.q);
        let ped = self.peduncle_point(fruit_mm);
        let fixer_arm = self.arm(ArmId::Fixer);
        let fixer = fixer_arm
            .solve(&ped, |q| {
                let fshape = fixer_arm.shape(q);
                if let Some(o) = self.collision.arm_vs_chassis(&fshape) {
                    Err(format!("collides with chassis shape '{}'", o.name))
                } else if self.collision.arm_vs_arm(&gshape, &fshape) {
                    Err("collides with the gripper arm".into())
                } else {
                    Ok(())
                }
            })
            .map_err(Infeasible::Fixer)?;
        Ok(HarvestPose {
            gripper,
            fixer,
            peduncle_mm: ped,
        })
    }

    /// Workspace question for one voxel: every in-limit configuration of arm `id` staging at
    /// `p` that is clear of the chassis (for pairing with the other arm), or `None` when no
    /// in-limit configuration reaches `p` at all.
    pub fn free_configs(&self, id: ArmId, p: &Point3<f64>) -> Option<Vec<Joints>> {
        let mut free = Vec::new();
        self.staging(id, p, &[], |q| {
            free.push(q);
            false
        })
        .then_some(free)
    }

    /// Workspace question for one voxel: can arm `id` stage at `p` clear of the chassis and,
    /// when `pair_with` (configurations of the other arm) is not empty, clear of the other arm
    /// in at least one of them? Samples the redundancy only (no refinement): the cheap question.
    pub fn reach(&self, id: ArmId, p: &Point3<f64>, pair_with: &[Joints]) -> Reach {
        let mut found = None;
        let in_limits = self.staging(id, p, pair_with, |q| {
            found = Some(q);
            true
        });
        match (found, in_limits) {
            (Some(q), _) => Reach::Free(q),
            (None, true) => Reach::Rejected,
            (None, false) => Reach::Unreachable,
        }
    }

    /// Offers each collision-free configuration of arm `id` at `p` to `take` until it returns
    /// true; returns whether any in-limit configuration reaches `p`.
    fn staging(
        &self,
        id: ArmId,
        p: &Point3<f64>,
        pair_with: &[Joints],
        mut take: impl FnMut(Joints) -> bool,
    ) -> bool {
        let arm = self.arm(id);
        let other = self.arm(id.other());
        let partners: Vec<ArmShape> = pair_with.iter().map(|q| other.shape(q)).collect();
        // Asked once there is a configuration to check (most voxels are out of reach): an
        // end-effector ball inside the chassis collides whatever the joints, so stop there.
        let mut ball_hit = None;
        arm.visit(p, |q| {
            if *ball_hit.get_or_insert_with(|| {
                self.collision
                    .ball_vs_chassis(p, arm.ee_radius_mm)
                    .is_some()
            }) {
                return true;
            }
            let s = arm.shape(q);
            let free = self.collision.arm_vs_chassis(&s).is_none()
                && (partners.is_empty()
                    || partners.iter().any(|o| !self.collision.arm_vs_arm(o, &s)));
            // Joints of an arm always fit MAX_JOINTS.
            free && Joints::from_slice(q).is_ok_and(&mut take)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> Robot {
        Robot::from_config(&Config::builtin().unwrap(), "builtin").unwrap()
    }

    #[test]
    fn one_arm_type_serves_both_arms() {
        let r = robot();
        for (id, dof) in [(ArmId::Gripper, 3), (ArmId::Fixer, 4)] {
            let arm = r.arm(id);
            assert_eq!((arm.id(), arm.dof(), arm.home().len()), (id, dof, dof));
            assert_eq!(arm.frames(&arm.home()).len(), dof);
            assert_eq!(arm.joint_points(&arm.home()).len(), dof + 1);
            assert_eq!(arm.frames(&arm.home())[dof - 1], arm.fk(&arm.home()));
        }
    }

    #[test]
    fn joints_read_as_slices_and_refuse_too_many() {
        let q = Joints::from([0.1, 0.2, 0.3]);
        assert_eq!(&*q, &[0.1, 0.2, 0.3]);
        assert_eq!(Joints::from_slice(&[0.1, 0.2, 0.3]).unwrap(), q);
        assert_ne!(Joints::from([0.1, 0.2, 0.3, 0.0]), q);
        assert_eq!(
            Joints::from_slice(&[0.0; 5]).unwrap_err(),
            TooManyJoints { got: 5 }
        );
    }

    #[test]
    #[should_panic(expected = "4 joint angles given to the gripper arm, which has 3")]
    fn a_joint_vector_of_the_wrong_arm_is_a_bug() {
        robot().arm(ArmId::Gripper).fk(&[0.0; 4]);
    }

    #[test]
    fn approach_is_the_last_links_direction() {
        let r = robot();
        let q = [0.1, -0.4, 0.3, 0.6];
        let Kinematics::Fixer(ik) = &r.arm(ArmId::Fixer).kinematics else {
            unreachable!()
        };
        assert!((r.arm(ArmId::Fixer).approach(&q) - ik.approach(&q)).norm() < 1e-12);
    }
}
