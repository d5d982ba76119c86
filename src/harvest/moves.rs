//! Arm moves as the harvest sequence runs them, and how they are undone.
//!
//! In: the plan's timed trajectories of one arm, or of both arms that the schedule runs
//! together. Out: a [`Move`] on one grid of times (one servo command per arm and segment;
//! both arms meet every waypoint together) and, when the sequence stows, the moves that undo
//! the ones made ([`unwinding`]). Pure: no I/O, no clocks.

use crate::model::robot::{ArmId, Joints};
use crate::plan::Trajectory;

/// Arm motion on one clock: one arm's trajectory, or both arms' that the planner checked
/// together, resampled onto the same point times so that each segment is one command per
/// arm and both arms meet every waypoint before either goes on (a late arm holds the other,
/// keeping them as the planner timed them).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Move {
    /// Each arm's trajectory, all on the same point times.
    pub(crate) parts: Vec<(ArmId, Trajectory)>,
}

impl Move {
    /// `parts` (one per arm) resampled onto the union of their point times.
    pub(crate) fn new(mut parts: Vec<(ArmId, Trajectory)>) -> Self {
        if parts.len() > 1 {
            let mut times: Vec<f64> = parts
                .iter()
                .flat_map(|(_, t)| t.points.iter().map(|p| p.0))
                .collect();
            times.sort_by(f64::total_cmp);
            times.dedup();
            for (_, t) in &mut parts {
                *t = t.on_times(&times);
            }
        }
        Self { parts }
    }

    /// Points per trajectory.
    pub(crate) fn points(&self) -> usize {
        self.parts[0].1.points.len()
    }

    /// The time of point `k` (s).
    pub(crate) fn time(&self, k: usize) -> f64 {
        self.parts[0].1.points[k].0
    }

    /// Total time (s).
    pub(crate) fn duration_s(&self) -> f64 {
        self.parts[0].1.duration_s()
    }

    /// The same poses at the same times, backwards.
    pub(crate) fn reversed(&self) -> Self {
        Self {
            parts: self.parts.iter().map(|(a, t)| (*a, reversed(t))).collect(),
        }
    }

    /// The part between `t0` and `t1` (s), restarted at 0.
    pub(crate) fn slice(&self, t0: f64, t1: f64) -> Self {
        Self {
            parts: self
                .parts
                .iter()
                .map(|(a, t)| (*a, t.slice(t0, t1)))
                .collect(),
        }
    }

    /// The arms' names, for messages.
    pub(crate) fn arms(&self) -> String {
        let names: Vec<&str> = self.parts.iter().map(|(a, _)| a.name()).collect();
        names.join(" and ")
    }
}

fn reversed(t: &Trajectory) -> Trajectory {
    let end = t.duration_s();
    Trajectory {
        points: t.points.iter().rev().map(|(s, q)| (end - s, *q)).collect(),
    }
}

/// Two arm poses this close (rad, every joint) are one: the plan's moves back out end
/// exactly where its moves in began.
const SAME_POSE_RAD: f64 = 1e-6;

/// The moves that bring both arms from where `done` left them back to `start` (gripper,
/// fixer), in order: `done` undone last first, each along the path it came, skipping every
/// stretch that brought both arms back to where they already were before it (a move in and
/// its move back out). An arm at `home` (where the plan's move home ends) counts as back at
/// its start: the start is where it was read back, a servo step or two off home. Each undone
/// move was checked against the other arm standing as it stands now, so the unwinding stays
/// on checked paths; it never goes back in to come out. A move of both arms together is
/// undone together (the same poses at the same times, backwards).
pub(crate) fn unwinding(start: [Joints; 2], home: [Joints; 2], done: &[Move]) -> Vec<Move> {
    let near = |x: &Joints, y: &Joints| {
        x.iter()
            .zip(y.iter())
            .all(|(p, q)| (p - q).abs() <= SAME_POSE_RAD)
    };
    let mut poses = vec![start];
    for m in done {
        let mut q = poses[poses.len() - 1];
        for (arm, t) in &m.parts {
            let a = *arm as usize;
            let end = t.last();
            q[a] = if near(&end, &home[a]) { start[a] } else { end };
        }
        poses.push(q);
    }
    let same = |a: &[Joints; 2], b: &[Joints; 2]| near(&a[0], &b[0]) && near(&a[1], &b[1]);
    let mut undo = Vec::new();
    let mut i = done.len();
    while i > 0 {
        // The earliest time the arms stood as they stand now.
        let j = (0..i).find(|&j| same(&poses[j], &poses[i])).unwrap_or(i);
        if j == 0 {
            break;
        }
        undo.push(done[j - 1].reversed());
        i = j - 1;
    }
    undo
}
