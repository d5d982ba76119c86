//! Correcting one arm's move in after the vehicle moved: the fruit hangs still in the world,
//! so between the plan and an arm's stage it moves in the arm frame by the vehicle's drift
//! and attitude change. The arm waits at its approach pose; the correction re-stages it on
//! the fruit as it is now, on the same IK branch, along a new straight-in line, and brings it
//! back to where it waited afterwards, so every later phase of the plan still starts where
//! the plan said. Both moves are collision-checked with the other arm standing where it is.
//! A touch-up does the same from the staging pose itself, just before the tool closes: a
//! short direct move onto the target as it is then, and a way out that rejoins the retreat.

use nalgebra::{Point3, UnitQuaternion};

use super::trajectory::max_delta;
use super::{BimanualPlan, Phase, Planner, Proven, Trajectory, Why};
use crate::model::kinematics::Unreachable;
use crate::model::robot::{ArmId, Infeasible, Joints};

/// A staging candidate this far (largest joint, rad) from the planned staging pose is on
/// another IK branch or posture: not a correction.
const SAME_BRANCH_RAD: f64 = 0.5;

/// Shortest time of a touch-up's move (s). It moves a few millimetres (a degree or two per
/// joint, 10-20 deg/s); the phases' `min_move_s` (0.3 s) would add 0.2 s to the time the
/// vehicle's drift has to be led over before the jaw closes (hovering bench, seed 3, 20
/// trials each: the jaw's error from the stem median 6.4 mm at 0.3 s, 5.0 mm at 0.1 s, 7.6 mm
/// without a touch-up).
const TOUCH_UP_MIN_S: f64 = 0.1;

/// One arm's corrected move in and back out.
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    /// From where the arm waits to its new staging pose (the new approach pose on the way).
    pub stage: Trajectory,
    /// From the new staging pose back to where the arm waited.
    pub retreat: Trajectory,
    /// The new staging joints.
    pub staging: Joints,
    /// The new staging point (mm, arm frame).
    pub staging_mm: Point3<f64>,
}

impl Planner<'_> {
    /// Re-stages arm `id` of `plan` on the fruit now centred at `fruit_mm` with its peduncle
    /// grasp point at `peduncle_mm` (arm frame; [`Planner::peduncle_rule`] where the stem was
    /// not seen) and the vehicle at `attitude`, the arms standing at `standing` (gripper,
    /// fixer): `id` at its approach pose, the other wherever the plan has it meanwhile.
    pub fn correct(
        &self,
        id: ArmId,
        plan: &BimanualPlan,
        fruit_mm: &Point3<f64>,
        peduncle_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
        standing: [Joints; 2],
    ) -> Result<Correction, Why> {
        let up = self.up_arm(attitude);
        let target = Self::target_of(id, fruit_mm, peduncle_mm);
        let other = standing[1 - id as usize];
        self.restage(id, &plan.arm(id).staging, &target, &up, |q| {
            let line = self.inline(id, q, &target, &up)?;
            let mut path = Vec::with_capacity(line.len() + 1);
            path.push(standing[id as usize]);
            path.extend_from_slice(&line);
            // The retreat is the stage backwards: proven with it.
            let mut proven = Proven::default();
            let stage = self.fixed(id, Phase::Stage, &path, &other, &mut proven)?;
            path.reverse();
            let retreat = self.fixed(id, Phase::Retreat, &path, &other, &mut proven)?;
            Ok((stage, retreat))
        })
    }

    /// Re-stages arm `id`, standing at the staging pose of its correction `prev`, on the
    /// target as it is now (arguments as for [`Planner::correct`]): a short direct move from
    /// where it stands to the new staging pose (at least [`TOUCH_UP_MIN_S`], not the phases'
    /// `min_move_s`), and a way back that rejoins `prev`'s retreat after its first point, so
    /// the arm still ends where it waited before it moved in. Made just before a tool closes,
    /// it takes out what the vehicle drifted and tilted during the move in (a second or so)
    /// without backing out for a new approach. Both moves are collision-checked with the other
    /// arm standing where it is.
    pub fn touch_up(
        &self,
        id: ArmId,
        prev: &Correction,
        fruit_mm: &Point3<f64>,
        peduncle_mm: &Point3<f64>,
        attitude: &UnitQuaternion<f64>,
        standing: [Joints; 2],
    ) -> Result<Correction, Why> {
        let up = self.up_arm(attitude);
        let target = Self::target_of(id, fruit_mm, peduncle_mm);
        let other = standing[1 - id as usize];
        self.restage(id, &prev.staging, &target, &up, |q| {
            let mut proven = Proven::default();
            let path = [standing[id as usize], *q];
            self.fixed(id, Phase::Stage, &path, &other, &mut proven)?;
            // Checked against the other arm standing still, so its timing is free to change.
            let speed = self.cfg.joint_speed_deg_s.to_radians();
            let stage = Trajectory::timed(&path, speed, TOUCH_UP_MIN_S);
            let mut back = vec![*q];
            back.extend(prev.retreat.points.iter().skip(1).map(|p| p.1));
            let retreat = self.fixed(id, Phase::Retreat, &back, &other, &mut proven)?;
            Ok((stage, retreat))
        })
    }

    /// What arm `id` stages on: the fruit centre (gripper) or the grasp point (fixer).
    fn target_of(id: ArmId, fruit_mm: &Point3<f64>, peduncle_mm: &Point3<f64>) -> Point3<f64> {
        match id {
            ArmId::Gripper => *fruit_mm,
            ArmId::Fixer => *peduncle_mm,
        }
    }

    /// The first staging pose for `target` on the IK branch of `near` (travel from `near`
    /// scores the candidates: the nearest posture first) for which `moves` finds the way in
    /// and back out.
    fn restage(
        &self,
        id: ArmId,
        near: &Joints,
        target: &Point3<f64>,
        up: &nalgebra::Vector3<f64>,
        moves: impl Fn(&Joints) -> Result<(Trajectory, Trajectory), Why>,
    ) -> Result<Correction, Why> {
        let wrap = |e: Unreachable| match id {
            ArmId::Gripper => Why::Staging(Infeasible::Gripper(e)),
            ArmId::Fixer => Why::Staging(Infeasible::Fixer(e)),
        };
        let cands = self.staging(id, target, near, up).map_err(wrap)?;
        let mut first_failure = None;
        for c in cands
            .iter()
            .filter(|c| max_delta(&c.q, near) <= SAME_BRANCH_RAD)
        {
            match moves(&c.q) {
                Ok((stage, retreat)) => {
                    let fk = self.robot.arm(id).fk(&c.q);
                    return Ok(Correction {
                        stage,
                        retreat,
                        staging: c.q,
                        staging_mm: Point3::from(fk.translation.vector),
                    });
                }
                Err(e) => {
                    first_failure.get_or_insert(e);
                }
            }
        }
        Err(first_failure.unwrap_or_else(|| {
            wrap(Unreachable::Rejected {
                candidates: cands.len(),
                why: "no staging pose on the planned IK branch".into(),
            })
        }))
    }
}
