//! The bimanual planner (paper, Sections II-III; SPEC "Facts from the paper"): where both
//! arms stage for one fruit, and how they get there and back without touching the chassis or
//! each other. Pure: no I/O, no clocks.
//!
//! In: a fruit centre in the arm base frame (mm), the vehicle attitude (body FRD -> NED) and
//! the arms' current joints. Out: a [`BimanualPlan`] (staging and approach poses, timed joint
//! trajectories per arm and phase, one schedule on one clock), or [`NotFeasible`]: why, and
//! the vehicle displacement (body frame, m) that brings the fruit to the nearest of the
//! deepest task-feasible points nearby. Given the camera, [`Planner::stem_view`] finds the
//! move that brings a fruit whose stem is out of view to where the camera sees it too.
//!
//! Geometry: the gripper stages on the fruit centre, the fixer on the peduncle point
//! `peduncle_offset_mm` up *against gravity* (the up direction in the arm frame is
//! `R_arm<-body R_body<-NED (0, 0, -1)`, so a rolled or pitched vehicle moves it). Each arm
//! comes in from an approach pose `standoff_mm` short of its staging point: the gripper along
//! its last link (the iris closes around the fruit rather than sweeping into it), the fixer
//! horizontally onto the peduncle. The final move is sampled along that line.
//!
//! The phases ([`Phase`]) and their order ([`BimanualPlan::schedule`]):
//! 1. gripper [`Phase::Approach`] (current -> its approach pose, short of the fruit: it
//!    touches nothing yet) and fixer [`Phase::Approach`], together (the paper: "both arms
//!    bring their respective end-effectors at their staging pose") where the two moves clear
//!    each other on one clock, else the gripper first, out of the fixer's way;
//! 2. fixer [`Phase::Stage`] (-> peduncle); the sequence closes the jaw and waits
//!    `AVO_FIX_DELAY` (the paper's order: the fixer holds first);
//! 3. gripper [`Phase::Stage`] (-> fruit centre); the sequence closes the fingers and
//!    twists the wrist;
//! 4. gripper [`Phase::Retreat`] (back out to its approach pose, with the fruit);
//! 5. the sequence opens the fixer's jaw; fixer [`Phase::Retreat`];
//! 6. gripper [`Phase::Deposit`] (-> the drop pose; the sequence opens the fingers), then
//!    fixer [`Phase::Home`] and gripper [`Phase::Home`] together (SPEC: "both arms return
//!    home") where they clear each other; where the fixer at its approach pose is in the
//!    gripper's way to the drop pose, the fixer goes home first.
//!
//! Every phase is collision-checked against the other arm as it stands during that phase,
//! and the two that run together against each other on one clock, so a sequence may wait as
//! long as it needs between phases (jaws, read-back) but must not overlap any others. The
//! schedule's pauses are nominal, for the cycle-time estimate only.
//! Each trajectory segment is one servo command: all joints of the arm arrive together.

mod correct;
mod reposition;
mod roadmap;
pub mod sweep;
pub mod trajectory;

use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};

use crate::model::camera::Camera;
use crate::model::frames::Mounting;
use crate::model::kinematics::Unreachable;
use crate::model::robot::{ArmId, Infeasible, Joints, Robot};
use crate::model::workspace::WorkspaceMap;
pub use correct::Correction;
use roadmap::Roadmap;
use sweep::Sweep;
pub use sweep::{Contact, Hit};
pub use trajectory::Trajectory;
use trajectory::{lerp, max_delta};

/// Nominal times of the end-effector actions between phases (s): the cycle-time estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Pauses {
    /// The fixer's jaw closes on the peduncle.
    pub fixer_close_s: f64,
    /// After the fixer holds, before the gripper moves in (AVO_FIX_DELAY; paper: 0.2 s).
    pub fix_delay_s: f64,
    /// The iris closes around the fruit and the wrist twists it off.
    pub grasp_s: f64,
    /// The fixer's jaw opens.
    pub fixer_open_s: f64,
    /// The fingers open over the drop point.
    pub release_s: f64,
}

impl Default for Pauses {
    fn default() -> Self {
        Self {
            fixer_close_s: 0.3,
            fix_delay_s: 0.2,
            grasp_s: 1.0,
            fixer_open_s: 0.3,
            release_s: 0.3,
        }
    }
}

/// Planner settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    /// Joint speed limit (deg/s). LX-16A: 0.16 s per 60 deg at 7.4 V, 0.18 s at 6 V, no load
    /// (Hiwonder/LewanSoul data sheet), i.e. 333-375 deg/s; the arms run at 7 V with the
    /// tandem first joints under load, so the default is about half of that.
    pub joint_speed_deg_s: f64,
    /// Shortest time of any one phase's move (s): short moves are stretched, not jerked.
    pub min_move_s: f64,
    /// How far short of its staging point each arm's approach pose is (mm).
    pub standoff_mm: f64,
    /// Shortest stand-off accepted where the full one is out of reach (mm).
    pub min_standoff_mm: f64,
    /// Spacing of the IK samples along the final straight-in move (mm).
    pub inline_step_mm: f64,
    /// Gripper joints where it drops the fruit (deg).
    pub deposit_deg: Vec<f64>,
    /// Largest motion bound of one collision-checked interval before halving (mm; see
    /// [`sweep`]).
    pub sweep_step_mm: f64,
    /// Motion bound below which a touch of the inflated arm counts as a collision (mm).
    pub sweep_floor_mm: f64,
    /// Kept between each arm and the chassis or the other arm along every path (mm): the
    /// servos follow a path only to within their resolution (0.24 deg a unit).
    pub path_clearance_mm: f64,
    /// Clearance beyond which more does not score better (mm).
    pub clearance_cap_mm: f64,
    /// Score weight of the clearance (per `clearance_cap_mm`).
    pub clearance_weight: f64,
    /// Score weight of the largest joint travel from the current pose (per rad).
    pub travel_weight: f64,
    /// Score weight of the fixer's jaw axis leaving the horizontal (`|approach . up|`).
    pub horizontal_weight: f64,
    /// Fixer staging candidates evaluated in full (clearance, paths) per gripper branch.
    pub candidates: usize,
    /// Nominal end-effector times.
    pub pauses: Pauses,
    /// Radius around the fruit searched for a place to bring it to (mm).
    pub reposition_radius_mm: f64,
    /// Depth into the task-feasible set wanted for that place (mm).
    pub reposition_depth_mm: f64,
    /// That place is then moved, where it can be, this far inside where the full plan holds
    /// along each of the arm frame's axes (mm; 0 = not moved): a hovering vehicle wanders a
    /// few centimetres about its hold point, and the map's depth, of where both arms stage,
    /// does not see where an approach pose or a path runs out ([`Planner::centre`]).
    pub hover_margin_mm: f64,
    /// Longest displacement suggested at once (m); the unbounded one is returned too.
    pub max_step_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            joint_speed_deg_s: 180.0,
            min_move_s: 0.3,
            standoff_mm: 60.0,
            min_standoff_mm: 20.0,
            inline_step_mm: 15.0,
            deposit_deg: vec![60.0, 0.0, 45.0],
            sweep_step_mm: 48.0,
            sweep_floor_mm: 0.5,
            path_clearance_mm: 1.0,
            clearance_cap_mm: 40.0,
            clearance_weight: 1.0,
            travel_weight: 0.3,
            horizontal_weight: 1.0,
            candidates: 6,
            pauses: Pauses::default(),
            reposition_radius_mm: 600.0,
            reposition_depth_mm: 40.0,
            hover_margin_mm: 20.0,
            max_step_m: 1.0,
        }
    }
}

/// A planner setting that cannot work.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("planner setting {key}: {message}")]
pub struct PlannerError {
    /// The [`PlannerConfig`] field.
    pub key: &'static str,
    /// What is wrong and what would do.
    pub message: String,
}

/// One phase of one arm's motion (see the module docs for the order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// From the current pose (through via-points if needed) to the approach pose.
    Approach,
    /// The straight-in move from the approach pose to the staging pose.
    Stage,
    /// Back out from the staging pose to the approach pose.
    Retreat,
    /// Gripper only: from the approach pose to the drop pose.
    Deposit,
    /// To the stowed pose.
    Home,
}

/// One entry of the schedule: an arm runs one phase from `start_s` to `end_s`. Two steps
/// with the same start (one per arm, next to each other) run together: the planner checked
/// them against each other on one clock. Every other step runs with the other arm still.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Which arm moves.
    pub arm: ArmId,
    /// Which of its phases.
    pub phase: Phase,
    /// Nominal start on the plan's clock (s).
    pub start_s: f64,
    /// Nominal end (s).
    pub end_s: f64,
}

/// The plan of one arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPlan {
    /// Joints with the staging point on the target.
    pub staging: Joints,
    /// The staging point, FK of `staging` (mm, arm frame).
    pub staging_mm: Point3<f64>,
    /// Joints of the approach pose.
    pub approach: Joints,
    /// The approach pose's staging point (mm).
    pub approach_mm: Point3<f64>,
    /// Current pose -> approach -> staging ([`Phase::Approach`] then [`Phase::Stage`]).
    pub to_staging: Trajectory,
    /// Staging -> approach -> (drop pose ->) home (the remaining phases).
    pub retreat: Trajectory,
    phases: Vec<(Phase, Trajectory)>,
}

impl ArmPlan {
    /// The motion of one phase, from time 0; `None` for a phase this arm has not (the fixer's
    /// [`Phase::Deposit`]).
    pub fn phase(&self, p: Phase) -> Option<&Trajectory> {
        self.phases.iter().find(|(q, _)| *q == p).map(|(_, t)| t)
    }
}

/// Both arms' plans for one fruit.
#[derive(Debug, Clone, PartialEq)]
pub struct BimanualPlan {
    /// The gripper: staging on the fruit centre.
    pub gripper: ArmPlan,
    /// The fixer: staging on the peduncle.
    pub fixer: ArmPlan,
    /// The peduncle grasp point (mm, arm frame).
    pub peduncle_mm: Point3<f64>,
    /// Up (against gravity) in the arm frame at the planned attitude.
    pub up_arm: Vector3<f64>,
    /// The phases in order on one clock, with the nominal pauses between them.
    pub schedule: Vec<Step>,
    /// Nominal cycle: first move to both arms home (s).
    pub duration_s: f64,
}

impl BimanualPlan {
    /// One arm's plan.
    pub fn arm(&self, id: ArmId) -> &ArmPlan {
        match id {
            ArmId::Gripper => &self.gripper,
            ArmId::Fixer => &self.fixer,
        }
    }
}

/// Why a plan was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Why {
    /// The current joints handed in are not a pose of that arm.
    #[error("current {arm} joints: {1}", arm = .0.name())]
    Current(ArmId, String),
    /// An arm cannot stage at its target (as [`Robot::solve_harvest`] says).
    #[error("{0}")]
    Staging(Infeasible),
    /// No approach pose short of the target on the staging pose's branch.
    #[error("{arm}: no approach pose even {standoff_mm:.0} mm short of its target: {why}", arm = .arm.name())]
    NoApproach {
        /// Which arm.
        arm: ArmId,
        /// The shortest stand-off tried (mm).
        standoff_mm: f64,
        /// What failed.
        why: String,
    },
    /// Every path tried touches something.
    #[error("path collides: {0}")]
    PathCollides(String),
}

/// A refused plan: why, and where to move the vehicle so that the fruit can be harvested.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{reason}")]
pub struct NotFeasible {
    /// Why.
    pub reason: Why,
    /// Vehicle displacement in the body frame (m), bounded to `max_step_m`; zero when
    /// moving cannot help (bad current joints, empty workspace).
    pub reposition_body_m: Vector3<f64>,
    /// The same, unbounded: the whole way.
    pub reposition_unbounded_body_m: Vector3<f64>,
    /// Where the fruit would be in the arm frame after the whole displacement (mm).
    pub reposition_fruit_mm: Option<Point3<f64>>,
}

/// A place to bring a fruit to, and the vehicle's move that brings it there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Vehicle displacement in the body frame (m), bounded to `max_step_m`.
    pub body_m: Vector3<f64>,
    /// The same, unbounded: the whole way.
    pub unbounded_body_m: Vector3<f64>,
    /// Where the fruit is in the arm frame after the whole displacement (mm).
    pub fruit_mm: Point3<f64>,
}

/// Reposition candidates (nearest first) tried for a plan in full before the nearest is
/// taken as it is.
const PLACES_TRIED: usize = 5;

/// Passes [`Planner::centre`] makes at most: each moves the fruit by up to half the hover
/// margin along each axis.
const CENTRING_PASSES: usize = 3;

/// The planner for one robot and its workspace map.
#[derive(Debug, Clone)]
pub struct Planner<'a> {
    robot: &'a Robot,
    map: &'a WorkspaceMap,
    arm_to_body: Rotation3<f64>,
    cfg: PlannerConfig,
    deposit: Joints,
    sweep: Sweep<'a>,
    roadmaps: [Roadmap; 2],
}

/// Roadmap grid values per joint: 22.5 deg steps over [-90, 90] deg.
const ROADMAP_LEVELS: usize = 9;

/// The moves of one plan proven clear so far: (arm, the other arm's standing pose,
/// waypoints). The same move backwards, against the same standing arm, sweeps the same volume,
/// so it needs no check of its own.
#[derive(Debug, Default)]
struct Proven {
    moves: Vec<(ArmId, Joints, Vec<Joints>)>,
}

impl Proven {
    /// True when arm `id` has a proven move along `waypoints` backwards, the other at `other`.
    fn has_reverse(&self, id: ArmId, other: &Joints, waypoints: &[Joints]) -> bool {
        self.moves.iter().any(|(arm, o, w)| {
            *arm == id && o == other && w.len() == waypoints.len() && w.iter().rev().eq(waypoints)
        })
    }
}

/// An IK candidate and its score.
#[derive(Debug, Clone, Copy)]
struct Cand {
    q: Joints,
    score: f64,
}

impl<'a> Planner<'a> {
    /// The robot it plans for.
    pub fn robot(&self) -> &'a Robot {
        self.robot
    }

    /// A planner for `robot` with its workspace `map` (for reposition suggestions) and its
    /// mounting (the attitude is of the body; the plan is in the arm frame). Checks `cfg`:
    /// positive limits and a drop pose within limits, clear of the chassis and the stowed fixer.
    pub fn new(
        robot: &'a Robot,
        map: &'a WorkspaceMap,
        mounting: &Mounting,
        cfg: PlannerConfig,
    ) -> Result<Self, PlannerError> {
        let positive = [
            ("joint_speed_deg_s", cfg.joint_speed_deg_s),
            ("standoff_mm", cfg.standoff_mm),
            ("min_standoff_mm", cfg.min_standoff_mm),
            ("inline_step_mm", cfg.inline_step_mm),
            ("sweep_step_mm", cfg.sweep_step_mm),
            ("sweep_floor_mm", cfg.sweep_floor_mm),
            ("clearance_cap_mm", cfg.clearance_cap_mm),
            ("reposition_radius_mm", cfg.reposition_radius_mm),
            ("max_step_m", cfg.max_step_m),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(PlannerError {
                    key,
                    message: format!("must be a positive number (got {v})"),
                });
            }
        }
        let p = &cfg.pauses;
        let non_negative = [
            ("min_move_s", cfg.min_move_s),
            ("path_clearance_mm", cfg.path_clearance_mm),
            ("clearance_weight", cfg.clearance_weight),
            ("travel_weight", cfg.travel_weight),
            ("horizontal_weight", cfg.horizontal_weight),
            ("reposition_depth_mm", cfg.reposition_depth_mm),
            ("hover_margin_mm", cfg.hover_margin_mm),
            ("pauses", p.fixer_close_s.min(p.fix_delay_s).min(p.grasp_s)),
            ("pauses", p.fixer_open_s.min(p.release_s)),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PlannerError {
                    key,
                    message: format!("must be a finite number >= 0 (got {v})"),
                });
            }
        }
        if cfg.min_standoff_mm > cfg.standoff_mm {
            return Err(PlannerError {
                key: "min_standoff_mm",
                message: format!("must not exceed standoff_mm ({})", cfg.standoff_mm),
            });
        }
        if cfg.candidates == 0 {
            return Err(PlannerError {
                key: "candidates",
                message: "must be at least 1".into(),
            });
        }
        let gripper = robot.arm(ArmId::Gripper);
        let bad_deposit = |message: String| PlannerError {
            key: "deposit_deg",
            message,
        };
        if cfg.deposit_deg.len() != gripper.dof() {
            return Err(bad_deposit(format!(
                "{} angles given; the gripper has {}",
                cfg.deposit_deg.len(),
                gripper.dof()
            )));
        }
        let rad: Vec<f64> = cfg.deposit_deg.iter().map(|d| d.to_radians()).collect();
        let deposit = Joints::from_slice(&rad).map_err(|e| bad_deposit(e.to_string()))?;
        if !gripper.within_limits(&deposit) {
            return Err(bad_deposit("outside the gripper's joint limits".into()));
        }
        let sweep = Sweep::new(
            robot,
            cfg.sweep_step_mm,
            cfg.sweep_floor_mm,
            cfg.path_clearance_mm,
        );
        // Every path starts or ends stowed: the stowed arms must have the clearance.
        for id in ArmId::ALL {
            if let Some(o) = sweep.chassis_near(id, &robot.arm(id).home()) {
                return Err(PlannerError {
                    key: "path_clearance_mm",
                    message: format!(
                        "the stowed {} arm is within {} mm of chassis shape '{o}': lower it",
                        id.name(),
                        cfg.path_clearance_mm
                    ),
                });
            }
        }
        if let Some(o) = robot.chassis_hit(ArmId::Gripper, &deposit) {
            return Err(bad_deposit(format!(
                "the gripper collides with '{o}' there"
            )));
        }
        if let Some(o) = sweep.chassis_near(ArmId::Gripper, &deposit) {
            return Err(bad_deposit(format!(
                "the gripper comes within path_clearance_mm ({} mm) of '{o}' there",
                cfg.path_clearance_mm
            )));
        }
        let stowed_fixer = sweep.shape(ArmId::Fixer, &robot.arm(ArmId::Fixer).home(), 0.0);
        if robot
            .collision
            .arm_vs_arm(&sweep.shape(ArmId::Gripper, &deposit, 0.0), &stowed_fixer)
        {
            return Err(bad_deposit(
                "the gripper comes within path_clearance_mm of the stowed fixer there".into(),
            ));
        }
        let roadmaps = ArmId::ALL.map(|id| Roadmap::build(robot, &sweep, id, ROADMAP_LEVELS));
        Ok(Self {
            robot,
            map,
            arm_to_body: mounting.arm_to_body.rotation,
            sweep,
            roadmaps,
            cfg,
            deposit,
        })
    }

    /// The settings in use.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Up (against gravity) in the arm frame with the body at `attitude` (body FRD -> NED).
    pub fn up_arm(&self, attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
        self.arm_to_body.inverse() * (attitude.inverse() * Vector3::new(0.0, 0.0, -1.0))
    }

    /// Plans both arms for the fruit centred at `fruit_mm` (arm frame) with the vehicle at
    /// `attitude`, from the arms' `current` joints (gripper, fixer). The refusal is boxed:
    /// it is the rare, larger answer.
    pub fn plan(
        &self,
        fruit_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
        current: [Joints; 2],
    ) -> Result<BimanualPlan, Box<NotFeasible>> {
        let ped = self.peduncle_rule(fruit_mm, attitude);
        self.plan_grasp(fruit_mm, &ped, attitude, current)
    }

    /// As [`Planner::plan`], with the fixer's grasp point given (`peduncle_mm`, arm frame:
    /// where perception saw the stem) instead of the paper's rule.
    pub fn plan_grasp(
        &self,
        fruit_mm: &Point3<f64>,
        peduncle_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
        current: [Joints; 2],
    ) -> Result<BimanualPlan, Box<NotFeasible>> {
        let up = self.up_arm(attitude);
        let offset = peduncle_mm - fruit_mm;
        self.plan_here(fruit_mm, peduncle_mm, &up, current)
            .map_err(|reason| Box::new(self.not_feasible(reason, fruit_mm, &offset, &up, current)))
    }

    /// The paper's grasp point on the peduncle: `peduncle_offset_mm` straight up (against
    /// gravity, at `attitude`) from the fruit centre `fruit_mm`.
    pub fn peduncle_rule(
        &self,
        fruit_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
    ) -> Point3<f64> {
        fruit_mm + self.up_arm(attitude) * self.robot.peduncle_offset_mm
    }

    /// Where to bring the fruit centred at `fruit_mm` so that `camera` sees its stem: the
    /// fruit and its grasp point on the stem (`peduncle_mm`, both arm frame) in view, at a
    /// place a reposition would consider and where both arms plan in full. `None` when the
    /// grasp point is in view already or no such place is within the search radius. From the
    /// arms' working distance the camera's field ends below the grasp height over the upper
    /// part of the task-feasible set, and a stem not seen leaves the jaw the fruit's shape to
    /// aim by (README, Peduncle).
    pub fn stem_view(
        &self,
        fruit_mm: &Point3<f64>,
        peduncle_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
        current: [Joints; 2],
        camera: &Camera,
    ) -> Option<Placement> {
        let in_view = |p_mm: &Point3<f64>| camera.sees_arm_point(&(p_mm / 1000.0));
        if in_view(peduncle_mm) {
            return None;
        }
        let up = self.up_arm(attitude);
        let offset = peduncle_mm - fruit_mm;
        let (to, plans) = self.place(fruit_mm, &offset, &up, current, |c| {
            in_view(c) && in_view(&(c + offset))
        })?;
        plans.then(|| self.placement(fruit_mm, to))
    }

    /// The vehicle's move that brings the fruit at `fruit_mm` to `to` (both arm frame, mm).
    pub fn placement(&self, fruit_mm: &Point3<f64>, to: Point3<f64>) -> Placement {
        // The fruit stays put in the world: moving the vehicle by d moves it by -d in the arm frame.
        let d = self.arm_to_body * (fruit_mm - to) * 1e-3;
        Placement {
            body_m: reposition::bounded(d, self.cfg.max_step_m),
            unbounded_body_m: d,
            fruit_mm: to,
        }
    }

    /// The best place for the fruit at `fruit_mm` among the reposition candidates where
    /// `keep` holds: the first where both arms plan in full at `up`, moved inside where they
    /// still do ([`Planner::centre`]; with `true`), else the best-ranked (with `false`). The
    /// map is for level hover and checks staging only.
    fn place(
        &self,
        fruit_mm: &Point3<f64>,
        peduncle_offset: &Vector3<f64>,
        up: &Vector3<f64>,
        current: [Joints; 2],
        keep: impl Fn(&Point3<f64>) -> bool,
    ) -> Option<(Point3<f64>, bool)> {
        let cands: Vec<Point3<f64>> = reposition::candidates(
            self.map,
            fruit_mm,
            self.cfg.reposition_radius_mm,
            self.cfg.reposition_depth_mm,
        )
        .filter(|c| keep(c))
        .take(PLACES_TRIED)
        .collect();
        cands
            .iter()
            // The peduncle moves with its fruit.
            .find(|c| {
                self.plan_here(c, &(*c + peduncle_offset), up, current)
                    .is_ok()
            })
            .map(|c| (self.centred(c, peduncle_offset, up, current, &keep), true))
            .or(cands.first().map(|c| (*c, false)))
    }

    /// A fruit that plans in full at `fruit_mm` (the fixer grasping at `peduncle_mm`, the
    /// vehicle at `attitude`) moved, its grasp point with it, inside where the full plan holds
    /// and `keep` does too, towards the middle of that along each of the arm frame's axes until
    /// `hover_margin_mm` is left each way (or as near it as there is room): a hovering vehicle
    /// wanders a few centimetres about its hold point. Where a reposition brings a fruit, and
    /// where the bench sets one up.
    pub fn centre(
        &self,
        fruit_mm: &Point3<f64>,
        peduncle_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
        current: [Joints; 2],
        keep: impl Fn(&Point3<f64>) -> bool,
    ) -> Point3<f64> {
        let up = self.up_arm(attitude);
        self.centred(fruit_mm, &(peduncle_mm - fruit_mm), &up, current, &keep)
    }

    /// `fruit_mm` (its grasp point at `peduncle_offset` from it) moved towards the middle of
    /// where the full plan holds (and `keep` does) along each of the arm frame's axes, as far
    /// as probes half the hover margin and the whole margin to each side find it, in up to
    /// [`CENTRING_PASSES`] passes; never to where it does not plan. An axis whose both sides
    /// hold the margin stays: the margin is wanted, not more. At the near end of the
    /// gripper's reach, where no approach pose is left short of the fruit, the hovering
    /// bench's fruit set up 40 mm deep in the map were out of reach after a 10 mm drift
    /// towards the tree.
    fn centred(
        &self,
        fruit_mm: &Point3<f64>,
        peduncle_offset: &Vector3<f64>,
        up: &Vector3<f64>,
        current: [Joints; 2],
        keep: &impl Fn(&Point3<f64>) -> bool,
    ) -> Point3<f64> {
        let plans = |p: &Point3<f64>| {
            keep(p)
                && self
                    .plan_here(p, &(p + peduncle_offset), up, current)
                    .is_ok()
        };
        let half = self.cfg.hover_margin_mm / 2.0;
        let mut c = *fruit_mm;
        if half <= 0.0 {
            return c;
        }
        for _ in 0..CENTRING_PASSES {
            let mut shift = Vector3::zeros();
            for axis in 0..3 {
                let e = Vector3::ith(axis, half);
                // Half-margin steps that still plan, each way (0, 1 or 2).
                let room = |dir: f64| {
                    (1..=2)
                        .take_while(|&k| plans(&(c + e * (dir * f64::from(k)))))
                        .count() as f64
                };
                shift += e * ((room(1.0) - room(-1.0)) / 2.0);
            }
            if shift == Vector3::zeros() || !plans(&(c + shift)) {
                break;
            }
            c += shift;
        }
        c
    }

    fn not_feasible(
        &self,
        reason: Why,
        fruit_mm: &Point3<f64>,
        peduncle_offset: &Vector3<f64>,
        up: &Vector3<f64>,
        current: [Joints; 2],
    ) -> NotFeasible {
        let stay = |reason| NotFeasible {
            reason,
            reposition_body_m: Vector3::zeros(),
            reposition_unbounded_body_m: Vector3::zeros(),
            reposition_fruit_mm: None,
        };
        if matches!(reason, Why::Current(..)) || !fruit_mm.iter().all(|v| v.is_finite()) {
            return stay(reason);
        }
        let Some((to, _)) = self.place(fruit_mm, peduncle_offset, up, current, |_| true) else {
            return stay(reason);
        };
        let p = self.placement(fruit_mm, to);
        NotFeasible {
            reason,
            reposition_body_m: p.body_m,
            reposition_unbounded_body_m: p.unbounded_body_m,
            reposition_fruit_mm: Some(p.fruit_mm),
        }
    }

    fn plan_here(
        &self,
        fruit_mm: &Point3<f64>,
        ped: &Point3<f64>,
        up: &Vector3<f64>,
        current: [Joints; 2],
    ) -> Result<BimanualPlan, Why> {
        for id in ArmId::ALL {
            let q = &current[id as usize];
            let arm = self.robot.arm(id);
            if q.len() != arm.dof() {
                return Err(Why::Current(
                    id,
                    format!("{} angles given; the arm has {}", q.len(), arm.dof()),
                ));
            }
            if !q.iter().all(|v| v.is_finite()) || !arm.within_limits(q) {
                return Err(Why::Current(
                    id,
                    format!("{q:?} rad is outside the joint limits"),
                ));
            }
        }
        let grippers = self
            .staging(ArmId::Gripper, fruit_mm, &current[0], up)
            .map_err(|e| Why::Staging(Infeasible::Gripper(e)))?;
        let fixers = self
            .staging(ArmId::Fixer, ped, &current[1], up)
            .map_err(|e| Why::Staging(Infeasible::Fixer(e)))?;
        let mut first_failure = None;
        let mut paired = false;
        for g in &grippers {
            let gshape = self.sweep.shape(ArmId::Gripper, &g.q, 0.0);
            let mut pairs: Vec<Cand> = fixers
                .iter()
                .filter(|f| {
                    let fshape = self.sweep.shape(ArmId::Fixer, &f.q, 0.0);
                    !self.robot.collision.arm_vs_arm(&gshape, &fshape)
                })
                .take(self.cfg.candidates)
                .map(|f| Cand {
                    q: f.q,
                    score: f.score + self.clearance_score(ArmId::Fixer, &f.q, Some(&g.q)),
                })
                .collect();
            paired |= !pairs.is_empty();
            pairs.sort_by(|a, b| b.score.total_cmp(&a.score));
            for f in pairs {
                match self.build(fruit_mm, ped, up, g.q, f.q, current) {
                    Ok(plan) => return Ok(plan),
                    Err(e) => {
                        first_failure.get_or_insert(e);
                    }
                }
            }
        }
        if !paired {
            return Err(Why::Staging(Infeasible::Fixer(Unreachable::Rejected {
                candidates: fixers.len(),
                why: "collides with the gripper arm".into(),
            })));
        }
        Err(first_failure.expect("a pair was tried"))
    }

    /// Chassis-free staging candidates of arm `id` at `target`, best first by the cheap part
    /// of the score (joint-limit margin, travel; the fixer's jaw horizontal; the gripper's
    /// chassis clearance too, as it has at most four).
    fn staging(
        &self,
        id: ArmId,
        target: &Point3<f64>,
        current: &Joints,
        up: &Vector3<f64>,
    ) -> Result<Vec<Cand>, Unreachable> {
        let arm = self.robot.arm(id);
        let all = arm.solutions(target);
        if all.is_empty() {
            // The solver says why (too far, height band, joint limits, ...).
            return Err(arm
                .solve(target, |_| Ok(()))
                .err()
                .unwrap_or(Unreachable::NoSolution));
        }
        let mut why = String::new();
        let mut out: Vec<Cand> = all
            .iter()
            .filter(|q| match self.sweep.chassis_near(id, q) {
                Some(o) => {
                    why = format!("collides with chassis shape '{o}'");
                    false
                }
                None => true,
            })
            .map(|q| {
                let margin = arm.min_margin(q);
                let travel = max_delta(q, current);
                let mut score = margin - self.cfg.travel_weight * travel;
                match id {
                    ArmId::Fixer => {
                        score -= self.cfg.horizontal_weight * arm.approach(q).dot(up).abs()
                    }
                    ArmId::Gripper => score += self.clearance_score(id, q, None),
                }
                Cand { q: *q, score }
            })
            .collect();
        if out.is_empty() {
            return Err(Unreachable::Rejected {
                candidates: all.len(),
                why,
            });
        }
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        Ok(out)
    }

    /// Clearance part of the score: the largest of `cap, cap/2, cap/4` by which arm `id` at
    /// `q` can be inflated and stay clear of the chassis (and of the gripper at `gripper`),
    /// weighted; zero below `cap/4`.
    fn clearance_score(&self, id: ArmId, q: &Joints, gripper: Option<&Joints>) -> f64 {
        let cap = self.cfg.clearance_cap_mm;
        let other = gripper.map(|g| self.sweep.shape(ArmId::Gripper, g, 0.0));
        for m in [cap, cap / 2.0, cap / 4.0] {
            let s = self.sweep.shape(id, q, m);
            let free = self.robot.collision.arm_vs_chassis(&s).is_none()
                && other
                    .as_ref()
                    .is_none_or(|o| !self.robot.collision.arm_vs_arm(o, &s));
            if free {
                return self.cfg.clearance_weight * m / cap;
            }
        }
        0.0
    }

    /// The approach pose of arm `id` staged at `q_stage` on `target`, and the straight-in
    /// move from it: IK samples along the line, approach pose first, staging last. The
    /// stand-off shrinks towards `min_standoff_mm` where the full one is out of reach (the
    /// gripper's reach is a shell about 110 mm thick: backing out along its last link soon
    /// needs more than the elbow's 90 deg).
    fn inline(
        &self,
        id: ArmId,
        q_stage: &Joints,
        target: &Point3<f64>,
        up: &Vector3<f64>,
    ) -> Result<Vec<Joints>, Why> {
        let arm = self.robot.arm(id);
        let (full, min) = (self.cfg.standoff_mm, self.cfg.min_standoff_mm);
        let fail = |why: String| Why::NoApproach {
            arm: id,
            standoff_mm: min,
            why,
        };
        let dir = match id {
            ArmId::Gripper => arm.approach(q_stage),
            ArmId::Fixer => {
                // Horizontal: the jaw's axis without its vertical part, or, for a jaw
                // pointing (nearly) straight up or down, the horizontal line from the base.
                let a = arm.approach(q_stage);
                let h = a - up * a.dot(up);
                if h.norm() > 0.3 {
                    h
                } else {
                    let r = target - Point3::from(arm.base_mm());
                    r - up * r.dot(up)
                }
            }
        };
        let dir = dir
            .try_normalize(1e-9)
            .ok_or_else(|| fail("no horizontal direction to come in along".into()))?;
        let mut why = String::new();
        let mut s = full;
        while s >= min {
            match self.line_in(id, q_stage, target, &dir, s) {
                Ok(qs) => return Ok(qs),
                Err(e) => why = e,
            }
            s *= 0.75;
        }
        Err(fail(why))
    }

    /// IK samples along the straight line `standoff_mm` long into `target` along `dir`, on
    /// `q_stage`'s branch; approach pose first.
    fn line_in(
        &self,
        id: ArmId,
        q_stage: &Joints,
        target: &Point3<f64>,
        dir: &Vector3<f64>,
        standoff_mm: f64,
    ) -> Result<Vec<Joints>, String> {
        let arm = self.robot.arm(id);
        let start = target - dir * standoff_mm;
        let n = (standoff_mm / self.cfg.inline_step_mm).ceil().max(1.0) as usize;
        let mut qs = vec![*q_stage];
        for k in (0..n).rev() {
            let p = start + (target - start) * (k as f64 / n as f64);
            let prev = qs[qs.len() - 1];
            let q = arm.solve_near(&p, &prev).ok_or_else(|| {
                format!("({:.0}, {:.0}, {:.0}) mm is out of reach", p.x, p.y, p.z)
            })?;
            // A jump means the line leaves the staging pose's IK branch.
            if max_delta(&q, &prev) > 0.5 {
                return Err("the line in leaves the staging pose's IK branch".into());
            }
            qs.push(q);
        }
        qs.reverse();
        Ok(qs)
    }

    fn timed(&self, waypoints: &[Joints]) -> Trajectory {
        Trajectory::timed(
            waypoints,
            self.cfg.joint_speed_deg_s.to_radians(),
            self.cfg.min_move_s,
        )
    }

    /// Times `waypoints` of arm `id` and checks them with the other arm standing at `other`
    /// (unless `proven` holds the same move backwards); a clear move joins `proven`.
    fn checked(
        &self,
        id: ArmId,
        phase: Phase,
        waypoints: &[Joints],
        other: &Joints,
        proven: &mut Proven,
    ) -> Result<Trajectory, String> {
        self.checked_known(id, phase, waypoints, other, 0..0, proven)
    }

    /// As [`Planner::checked`], with the segments from waypoint `known.start` to `known.end`
    /// already proven clear of the chassis.
    fn checked_known(
        &self,
        id: ArmId,
        phase: Phase,
        waypoints: &[Joints],
        other: &Joints,
        known: std::ops::Range<usize>,
        proven: &mut Proven,
    ) -> Result<Trajectory, String> {
        let t = self.timed(waypoints);
        if proven.has_reverse(id, other, waypoints) {
            return Ok(t);
        }
        let span = |k: usize| t.points.get(k).map_or(0.0, |p| p.0);
        let known = span(known.start)..span(known.end);
        let o = Trajectory::hold(*other);
        let r = match id {
            ArmId::Gripper => self.sweep.check(&t, 0.0, &o, 0.0, [known, 0.0..0.0]),
            ArmId::Fixer => self.sweep.check(&o, 0.0, &t, 0.0, [0.0..0.0, known]),
        };
        r.map(|()| {
            proven.moves.push((id, *other, waypoints.to_vec()));
            t
        })
        .map_err(|h| {
            format!(
                "{} {phase:?}: {} {:.2} s into the move",
                id.name(),
                h.what,
                h.t_s
            )
        })
    }

    /// A checked move of arm `id` from `from` to `to`: out of or into the stowed pose along
    /// its precomputed way; else straight in joint space; else through one via-point (the
    /// stowed pose; the midpoint with one joint lifted 45 deg either way; the first joint
    /// swung first or last); else along the roadmap. Names what the straight path touches
    /// when all fail.
    fn connect(
        &self,
        id: ArmId,
        phase: Phase,
        from: &Joints,
        to: &Joints,
        other: &Joints,
        proven: &mut Proven,
    ) -> Result<Trajectory, Why> {
        let arm = self.robot.arm(id);
        let home = arm.home();
        // Out of or into the stowed pose: the precomputed way first (a straight move there
        // usually clips the landing gear the arms are folded behind).
        // The way's end (the node nearest all joints zero) is a detour for most targets:
        // the way is left as early as a straight move to the target (or joined as late as
        // one from it) clears, saving up to half a second a move.
        let unstow = self.roadmaps[id as usize].unstow();
        let n = unstow.len();
        // Each way, with the span of its waypoints already proven clear of the chassis.
        let ways: Vec<(Vec<Joints>, std::ops::Range<usize>)> = if *from == home {
            (1..n)
                .map(|k| (unstow[..=k].iter().copied().chain([*to]).collect(), 0..k))
                .collect()
        } else if *to == home {
            (1..n)
                .map(|k| {
                    let back = unstow[..=k].iter().rev().copied();
                    ([*from].into_iter().chain(back).collect(), 1..k + 1)
                })
                .collect()
        } else {
            Vec::new()
        };
        for (way, known) in ways {
            if let Ok(t) = self.checked_known(id, phase, &way, other, known, proven) {
                return Ok(t);
            }
        }
        let straight = match self.checked(id, phase, &[*from, *to], other, proven) {
            Ok(t) => return Ok(t),
            Err(e) => e,
        };
        let mid = lerp(from, to, 0.5);
        let mut vias = vec![home];
        let lift = 45f64.to_radians();
        for j in 1..arm.dof() {
            for sign in [1.0, -1.0] {
                let mut v = mid.to_vec();
                v[j] += sign * lift;
                vias.extend(Joints::from_slice(&v).ok());
            }
        }
        let mut swing_last = to.to_vec();
        swing_last[0] = from[0];
        let mut swing_first = from.to_vec();
        swing_first[0] = to[0];
        vias.extend(Joints::from_slice(&swing_last).ok());
        vias.extend(Joints::from_slice(&swing_first).ok());
        let tried = vias.len();
        for v in vias {
            if v == *from || v == *to || !arm.within_limits(&v) {
                continue;
            }
            if let Ok(t) = self.checked(id, phase, &[*from, v, *to], other, proven) {
                return Ok(t);
            }
        }
        if let Some(route) = self.roadmaps[id as usize].route(&self.sweep, id, from, to) {
            let route = self.shortcut(id, phase, route, other, proven);
            if let Ok(t) = self.checked(id, phase, &route, other, proven) {
                return Ok(t);
            }
        }
        Err(Why::PathCollides(format!(
            "{straight} (and through each of {tried} via-points and the roadmap)"
        )))
    }

    /// Drops the waypoints of `route` that a straight checked move can skip.
    fn shortcut(
        &self,
        id: ArmId,
        phase: Phase,
        route: Vec<Joints>,
        other: &Joints,
        proven: &mut Proven,
    ) -> Vec<Joints> {
        roadmap::smooth(&route, |a, b| {
            self.checked(id, phase, &[*a, *b], other, proven).is_ok()
        })
    }

    /// The gripper's move `g` and the fixer's `f`, each already checked alone, clear each
    /// other when both start at once on one clock.
    fn together(&self, g: &Trajectory, f: &Trajectory) -> bool {
        // Each was proven clear of the chassis alone: only the arms are checked here.
        let known = [0.0..g.duration_s(), 0.0..f.duration_s()];
        self.sweep.check(g, 0.0, f, 0.0, known).is_ok()
    }

    /// Checks the fixed straight-in or back-out move `waypoints`.
    fn fixed(
        &self,
        id: ArmId,
        phase: Phase,
        waypoints: &[Joints],
        other: &Joints,
        proven: &mut Proven,
    ) -> Result<Trajectory, Why> {
        self.checked(id, phase, waypoints, other, proven)
            .map_err(Why::PathCollides)
    }

    fn build(
        &self,
        fruit_mm: &Point3<f64>,
        ped: &Point3<f64>,
        up: &Vector3<f64>,
        g_stage: Joints,
        f_stage: Joints,
        current: [Joints; 2],
    ) -> Result<BimanualPlan, Why> {
        use ArmId::{Fixer, Gripper};
        use Phase::*;
        let g_in = self.inline(Gripper, &g_stage, fruit_mm, up)?;
        let f_in = self.inline(Fixer, &f_stage, ped, up)?;
        let (g_app, f_app) = (g_in[0], f_in[0]);
        let rev = |v: &[Joints]| v.iter().rev().copied().collect::<Vec<_>>();
        let [g_now, f_now] = current;
        let (g_home, f_home) = (self.robot.arm(Gripper).home(), self.robot.arm(Fixer).home());
        // Each against the other arm where it stands meanwhile; the short fixed moves first,
        // as they fail cheapest. The retreats, and the fixer's way home when it started
        // there, are proven moves backwards.
        let mut p = Proven::default();
        let g2 = self.fixed(Gripper, Stage, &g_in, &f_stage, &mut p)?;
        let f2 = self.fixed(Fixer, Stage, &f_in, &g_app, &mut p)?;
        let g1 = self.connect(Gripper, Approach, &g_now, &g_app, &f_now, &mut p)?;
        let f1 = self.connect(Fixer, Approach, &f_now, &f_app, &g_app, &mut p)?;
        let g3 = self.fixed(Gripper, Retreat, &rev(&g_in), &f_stage, &mut p)?;
        let f3 = self.fixed(Fixer, Retreat, &rev(&f_in), &g_app, &mut p)?;
        // The way out: both approaches at once where they clear each other on one clock
        // (the paper brings both arms to staging together), else the gripper first.
        let out_together = self.together(&g1, &f1);
        // The way back: the gripper drops the fruit while the fixer waits at its approach
        // pose, then both go home at once (SPEC: "both arms return home"); else, or where
        // the fixer is in the gripper's way to the drop pose, the fixer first.
        let drop_first = self
            .connect(Gripper, Deposit, &g_app, &self.deposit, &f_app, &mut p)
            .and_then(|g4| {
                let f4 = self.connect(Fixer, Home, &f_app, &f_home, &self.deposit, &mut p)?;
                Ok((g4, f4))
            });
        let (g4, f4, drop_first) = match drop_first {
            Ok((g4, f4)) => (g4, f4, true),
            Err(_) => {
                let f4 = self.connect(Fixer, Home, &f_app, &f_home, &g_app, &mut p)?;
                let g4 = self.connect(Gripper, Deposit, &g_app, &self.deposit, &f_home, &mut p)?;
                (g4, f4, false)
            }
        };
        // Either way the gripper goes home with the fixer home or going there.
        let g5 = self.connect(Gripper, Home, &self.deposit, &g_home, &f_home, &mut p)?;
        let back_together = drop_first && self.together(&g5, &f4);

        let p = &self.cfg.pauses;
        // (arm, phase, motion, pause before it, starts with the step before it)
        let mut order: Vec<(ArmId, Phase, &Trajectory, f64, bool)> = vec![
            (Gripper, Approach, &g1, 0.0, false),
            (Fixer, Approach, &f1, 0.0, out_together),
            (Fixer, Stage, &f2, 0.0, false),
            (Gripper, Stage, &g2, p.fixer_close_s + p.fix_delay_s, false),
            (Gripper, Retreat, &g3, p.grasp_s, false),
            (Fixer, Retreat, &f3, p.fixer_open_s, false),
        ];
        if drop_first {
            order.extend([
                (Gripper, Deposit, &g4, 0.0, false),
                (Fixer, Home, &f4, p.release_s, false),
                (Gripper, Home, &g5, 0.0, back_together),
            ]);
        } else {
            order.extend([
                (Fixer, Home, &f4, 0.0, false),
                (Gripper, Deposit, &g4, 0.0, false),
                (Gripper, Home, &g5, p.release_s, false),
            ]);
        }
        let mut t = 0.0;
        let mut schedule: Vec<Step> = Vec::with_capacity(order.len());
        for (arm, phase, traj, pause, with_previous) in order {
            let start_s = match schedule.last() {
                Some(prev) if with_previous => prev.start_s,
                _ => t + pause,
            };
            let end_s = start_s + traj.duration_s();
            t = t.max(end_s);
            schedule.push(Step {
                arm,
                phase,
                start_s,
                end_s,
            });
        }
        let arm_plan = |id: ArmId, stage: Joints, app: Joints, phases: Vec<(Phase, Trajectory)>| {
            let fk = |q: &Joints| Point3::from(self.robot.arm(id).fk(q).translation.vector);
            let joined = |ps: &[Phase]| {
                let mut it = phases
                    .iter()
                    .filter(|(p, _)| ps.contains(p))
                    .map(|(_, t)| t);
                let first = it.next().cloned().expect("every arm has these phases");
                it.fold(first, |acc, t| acc.then(t))
            };
            ArmPlan {
                staging: stage,
                staging_mm: fk(&stage),
                approach: app,
                approach_mm: fk(&app),
                to_staging: joined(&[Approach, Stage]),
                retreat: joined(&[Retreat, Deposit, Home]),
                phases,
            }
        };
        let gripper = arm_plan(
            Gripper,
            g_stage,
            g_app,
            vec![
                (Approach, g1),
                (Stage, g2),
                (Retreat, g3),
                (Deposit, g4),
                (Home, g5),
            ],
        );
        let fixer = arm_plan(
            Fixer,
            f_stage,
            f_app,
            vec![(Approach, f1), (Stage, f2), (Retreat, f3), (Home, f4)],
        );
        Ok(BimanualPlan {
            gripper,
            fixer,
            peduncle_mm: *ped,
            up_arm: *up,
            schedule,
            duration_s: t,
        })
    }
}
