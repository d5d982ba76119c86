//! The harvest runner's [`Surroundings`] on a flying vehicle: stops come from the link's
//! safety state (link loss, pilot takeover, low battery, operator abort) and the hover guard;
//! each arm's move in is corrected from the link's latest pose estimate; time passes in real
//! time.
//!
//! The fruit and its peduncle are fixed in local NED where perception put them (at the pose
//! estimated for the frame's capture) until the fixer's jaw closes on the peduncle; from then
//! the fruit hangs from the jaw ([`Target::in_arm_frame`]). A correction re-expresses them in the arm
//! frame at the latest pose, so the arms follow the vehicle's attitude and drift; the fixer's
//! at the pose the vehicle's velocity will have brought it to when the jaw closes, and once
//! more, touched up from its staging pose, just before the jaw closes.

use nalgebra::{Point3, Vector3};
use std::time::Duration;

use crate::estimate::state::VehiclePose;
use crate::harvest::guard::HoverGuard;
use crate::harvest::runner::Surroundings;
use crate::link::LinkHandle;
use crate::model::frames::Mounting;
use crate::model::robot::{ArmId, Joints, Robot};
use crate::plan::{BimanualPlan, Correction, Planner};

/// How often the runner looks at the sequence (s).
pub const LOOK_S: f64 = 0.01;

/// The chosen fruit where perception put it (at the pose estimated for the frame's capture).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Its centre (local NED, m).
    pub fruit_ned: Point3<f64>,
    /// Its peduncle grasp point (local NED, m).
    pub peduncle_ned: Point3<f64>,
}

impl Target {
    /// The centre and the grasp point in the arm frame (mm) at `pose`, for `arm`'s correction,
    /// with the fixer standing at `fixer`.
    ///
    /// The fixer moves in first, while the fruit hangs still in the world: it is where
    /// perception put it. The gripper moves in only after the jaw closed on the peduncle (a
    /// [`crate::harvest::sequence::Sequence`] refuses plans that stage it first), and a held
    /// peduncle moves with the jaw, which the fixer holds still in the arm frame, however the
    /// vehicle drifts: the grasp point is where the jaw stands and the centre hangs below it
    /// by perception's offset between the two, a world vector (the fruit hangs under gravity).
    pub fn in_arm_frame(
        &self,
        robot: &Robot,
        mounting: &Mounting,
        pose: &VehiclePose,
        arm: ArmId,
        fixer: &Joints,
    ) -> (Point3<f64>, Point3<f64>) {
        let (fruit, peduncle) = match arm {
            ArmId::Fixer => (self.fruit_ned, self.peduncle_ned),
            ArmId::Gripper => {
                let jaw_mm = robot.arm(ArmId::Fixer).fk(fixer).translation.vector;
                let jaw_ned = mounting.to_ned(pose, &Point3::from(jaw_mm / 1000.0));
                (jaw_ned + (self.fruit_ned - self.peduncle_ned), jaw_ned)
            }
        };
        (
            mounting.to_arm(pose, &fruit) * 1000.0,
            mounting.to_arm(pose, &peduncle) * 1000.0,
        )
    }

    /// `arm`'s move in of `plan`, corrected ([`Planner::correct`]) for this fruit as it is at
    /// `pose` ([`Target::in_arm_frame`]), the arms standing at `standing` (gripper, fixer).
    ///
    /// The fixer's is refused unless the gripper could then come in too: once the jaw holds,
    /// the fruit hangs from it, fixed in the arm frame however the vehicle moves, so a fixer
    /// that grasped where the gripper cannot reach would wait for nothing. Checked here, the
    /// refusal comes while the fruit still hangs free and the vehicle's hover can bring it
    /// back ([`crate::harvest::sequence::SequenceConfig::reach_wait_s`]).
    pub fn correct(
        &self,
        planner: &Planner<'_>,
        mounting: &Mounting,
        pose: &VehiclePose,
        arm: ArmId,
        plan: &BimanualPlan,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let fixer = &standing[ArmId::Fixer as usize];
        let (fruit_mm, peduncle_mm) =
            self.in_arm_frame(planner.robot(), mounting, pose, arm, fixer);
        let c = planner
            .correct(arm, plan, &fruit_mm, &peduncle_mm, &pose.attitude, standing)
            .map_err(|e| e.to_string())?;
        if arm == ArmId::Fixer {
            self.gripper_follows(planner, mounting, pose, plan, standing, &c)?;
        }
        Ok(c)
    }

    /// Refuses a fixer staging `c` (from `standing`) unless the gripper could then correct
    /// its move in of `plan` to the fruit hanging from the jaw there.
    fn gripper_follows(
        &self,
        planner: &Planner<'_>,
        mounting: &Mounting,
        pose: &VehiclePose,
        plan: &BimanualPlan,
        standing: [Joints; 2],
        c: &Correction,
    ) -> Result<(), String> {
        let mut held = standing;
        held[ArmId::Fixer as usize] = c.staging;
        self.correct(planner, mounting, pose, ArmId::Gripper, plan, held)
            .map(|_| ())
            .map_err(|e| {
                format!("the gripper could not then reach the fruit hanging from the jaw: {e}")
            })
    }

    /// As [`Target::correct`] on a vehicle moving at `vel_mps` (local NED) from `pose`: the
    /// fixer's move in aims where the grasp point will be in the arm frame when the jaw has
    /// closed, the move's time and the jaw's closing time (the planner's `fixer_close_s`)
    /// after `pose`. The peduncle hangs still in the world while the vehicle drifts on. The
    /// gripper needs no lead: the fruit it aims at hangs from the jaw, which moves with the
    /// vehicle.
    #[allow(clippy::too_many_arguments)]
    pub fn correct_moving(
        &self,
        planner: &Planner<'_>,
        mounting: &Mounting,
        pose: &VehiclePose,
        vel_mps: &Vector3<f64>,
        arm: ArmId,
        plan: &BimanualPlan,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let at = |p: &VehiclePose| self.correct(planner, mounting, p, arm, plan, standing);
        led(planner, arm, pose, vel_mps, at)
    }

    /// `arm`, standing at the staging pose of its correction `from`, re-staged
    /// ([`Planner::touch_up`]) on this fruit as it is at `pose` on a vehicle moving at
    /// `vel_mps`, led as [`Target::correct_moving`] leads (the touch-up's own time and the
    /// jaw's closing ahead). Made at the staging pose, it sees the drift and tilt of the move
    /// in itself, which a lead from before the move could only extrapolate. Refused, as the
    /// fixer's correction is, where the gripper could not then reach the fruit of `plan`
    /// hanging from the jaw.
    #[allow(clippy::too_many_arguments)]
    pub fn touch_up_moving(
        &self,
        planner: &Planner<'_>,
        mounting: &Mounting,
        pose: &VehiclePose,
        vel_mps: &Vector3<f64>,
        arm: ArmId,
        plan: &BimanualPlan,
        from: &Correction,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let robot = planner.robot();
        let fixer = &standing[ArmId::Fixer as usize];
        let at = |p: &VehiclePose| {
            let (fruit_mm, peduncle_mm) = self.in_arm_frame(robot, mounting, p, arm, fixer);
            let c = planner
                .touch_up(arm, from, &fruit_mm, &peduncle_mm, &p.attitude, standing)
                .map_err(|e| e.to_string())?;
            if arm == ArmId::Fixer {
                self.gripper_follows(planner, mounting, p, plan, standing, &c)?;
            }
            Ok(c)
        };
        led(planner, arm, pose, vel_mps, at)
    }
}

/// `at(pose)`, then, for the fixer on a moving vehicle, `at` the pose `vel_mps` brings the
/// vehicle to when the move `at` gives has run and the jaw has closed (`planner`'s
/// `fixer_close_s`). The lead depends on the move, the move on the lead: twice brings them
/// together (to well under a millimetre at hover speeds).
fn led(
    planner: &Planner<'_>,
    arm: ArmId,
    pose: &VehiclePose,
    vel_mps: &Vector3<f64>,
    at: impl Fn(&VehiclePose) -> Result<Correction, String>,
) -> Result<Correction, String> {
    let close_s = planner.config().pauses.fixer_close_s;
    let mut c = at(pose)?;
    if arm != ArmId::Fixer || *vel_mps == Vector3::zeros() {
        return Ok(c);
    }
    for _ in 0..2 {
        c = at(&pose.ahead(vel_mps, c.stage.duration_s() + close_s))?;
    }
    Ok(c)
}

/// The vehicle's pose brought up to now and its velocity (local NED, m/s), for a correction
/// to lead from: the newest position sample carried forward at its velocity (when the
/// telemetry lags more than the link extrapolates, the pose at that sample), zero velocity
/// without one. In flight and on the hovering bench alike.
pub fn pose_and_velocity(link: &LinkHandle) -> Result<(VehiclePose, Vector3<f64>), String> {
    let pose = link
        .pose_at(link.now())
        .or_else(|e| match link.latest_position() {
            Some(p) => link.pose_at(p.t),
            None => Err(e),
        })
        .map_err(|e| format!("no vehicle pose: {e}"))?;
    let (vel, since_s) = link.latest_position().map_or((Vector3::zeros(), 0.0), |p| {
        (p.vel_mps, link.now().secs_since(p.t).max(0.0))
    });
    Ok((pose.ahead(&vel, since_s), vel))
}

/// A harvest in flight.
pub struct Aloft<'a> {
    link: &'a LinkHandle,
    planner: &'a Planner<'a>,
    mounting: &'a Mounting,
    target: Target,
    guard: HoverGuard,
    stops_seen: u64,
    /// Why the harvest stopped, once it did.
    stopped: Option<Stopped>,
}

/// What stopped a harvest in flight.
#[derive(Debug, Clone, PartialEq)]
pub enum Stopped {
    /// The link's stop rule fired (its reason in words): the mission cannot go on.
    Link(String),
    /// The vehicle drifted beyond the hover guard's tolerance (m): the fruit may be tried again.
    Drift(f64),
}

impl<'a> Aloft<'a> {
    /// A harvest of `target`, guarded by `guard`; link stops count from `stops_seen` (read
    /// before the harvest was chosen).
    pub fn new(
        link: &'a LinkHandle,
        planner: &'a Planner<'a>,
        mounting: &'a Mounting,
        target: Target,
        guard: HoverGuard,
        stops_seen: u64,
    ) -> Self {
        Self {
            link,
            planner,
            mounting,
            target,
            guard,
            stops_seen,
            stopped: None,
        }
    }

    /// Why the harvest was stopped, if it was.
    pub fn stopped(&self) -> Option<&Stopped> {
        self.stopped.as_ref()
    }
}

impl Surroundings for Aloft<'_> {
    fn stop_reason(&mut self) -> Option<String> {
        let safety = self.link.safety();
        if safety.stopped_since(self.stops_seen) {
            let why = safety
                .last_stop
                .map_or_else(|| "link stop".to_string(), |s| s.reason.to_string());
            self.stopped = Some(Stopped::Link(why.clone()));
            return Some(why);
        }
        let p = self.link.latest_position()?;
        let drift = self.guard.check(&p.ned_m)?;
        self.stopped = Some(Stopped::Drift(drift));
        Some(format!(
            "hover drift {drift:.3} m over the guard's tolerance"
        ))
    }

    fn unsteady(&mut self) -> Option<String> {
        let p = self.link.latest_position();
        self.guard.unsteady(p.as_ref().map(|p| &p.ned_m))
    }

    fn correct(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let (pose, vel) = pose_and_velocity(self.link)?;
        let (planner, mounting) = (self.planner, self.mounting);
        self.target
            .correct_moving(planner, mounting, &pose, &vel, arm, plan, standing)
    }

    fn touch_up(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        from: &Correction,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let (pose, vel) = pose_and_velocity(self.link)?;
        let (planner, mounting) = (self.planner, self.mounting);
        let t = &self.target;
        t.touch_up_moving(planner, mounting, &pose, &vel, arm, plan, from, standing)
    }

    fn pace(&mut self) {
        std::thread::sleep(Duration::from_secs_f64(LOOK_S));
    }
}
