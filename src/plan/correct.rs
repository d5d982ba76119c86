//! Correcting one arm's move in after the vehicle moved: the fruit hangs still in the world,
//! so between the plan and an arm's stage it moves in the arm frame by the vehicle's drift
//! and attitude change. The arm waits at its approach pose; the correction re-stages it on
//! the fruit as it is now, on the same IK branch, along a new straight-in line, and brings it
//! back to where it waited afterwards, so every later phase of the plan still starts where
//! the plan said. Both moves are collision-checked with the other arm standing where it is.

use nalgebra::{Point3, UnitQuaternion};

use super::trajectory::max_delta;
use super::{BimanualPlan, Phase, Planner, Proven, Trajectory, Why};
use crate::model::kinematics::Unreachable;
use crate::model::robot::{ArmId, Infeasible, Joints};

/// A staging candidate this far (largest joint, rad) from the planned staging pose is on
/// another IK branch or posture: not a correction.
const SAME_BRANCH_RAD: f64 = 0.5;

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
        let target = match id {
            ArmId::Gripper => *fruit_mm,
            ArmId::Fixer => *peduncle_mm,
        };
        let planned = &plan.arm(id).staging;
        let other = standing[1 - id as usize];
        let wrap = |e: Unreachable| match id {
            ArmId::Gripper => Why::Staging(Infeasible::Gripper(e)),
            ArmId::Fixer => Why::Staging(Infeasible::Fixer(e)),
        };
        // Travel from the planned staging scores the candidates: the nearest posture first.
        let cands = self.staging(id, &target, planned, &up).map_err(wrap)?;
        let mut first_failure = None;
        for c in cands
            .iter()
            .filter(|c| max_delta(&c.q, planned) <= SAME_BRANCH_RAD)
        {
            let attempt = self.inline(id, &c.q, &target, &up).and_then(|line| {
                let mut path = Vec::with_capacity(line.len() + 1);
                path.push(standing[id as usize]);
                path.extend_from_slice(&line);
                // The retreat is the stage backwards: proven with it.
                let mut proven = Proven::default();
                let stage = self.fixed(id, Phase::Stage, &path, &other, &mut proven)?;
                path.reverse();
                let retreat = self.fixed(id, Phase::Retreat, &path, &other, &mut proven)?;
                Ok((stage, retreat))
            });
            match attempt {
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
