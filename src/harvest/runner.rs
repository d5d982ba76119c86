//! Runs a [`Sequence`] on real arms: the thin loop between the pure state machine and the
//! servo bus. Blocking (the bus is), so it runs on a thread of its own, never on the async
//! runtime.
//!
//! In: the sequence, the arms ([`ArmActuator`]), the clock, a corrector (the fruit
//! re-expressed from the latest vehicle pose), a stop check (the link's safety state, the
//! hover guard, the operator) and a steadiness check before the arms go out. Out: the
//! [`Outcome`], after every action was carried out.

use crate::harvest::sequence::{Action, Feedback, Outcome, Sequence};
use crate::model::robot::{ArmId, Joints};
use crate::plan::{BimanualPlan, Correction};
use crate::servo::arms::ArmActuator;
use crate::time::Clock;

/// What the runner needs from outside the arms.
pub trait Surroundings {
    /// A reason to stop now (abort, link lost, takeover, battery, hover drift), if any.
    fn stop_reason(&mut self) -> Option<String>;
    /// Before the first arm moves: why the arms must not go out yet (the hover too far from
    /// its hold point), if so. Asked until it says nothing, for at most
    /// [`crate::harvest::sequence::SequenceConfig::steady_wait_s`].
    fn unsteady(&mut self) -> Option<String>;
    /// `arm`'s move in of `plan`, corrected for the fruit re-expressed from the latest vehicle
    /// pose, with the arms standing at `standing` (gripper, fixer; see [`Action::Correct`]).
    fn correct(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        standing: [Joints; 2],
    ) -> Result<Correction, String>;
    /// `arm`, standing at the staging pose of its correction `from`, re-staged on the fruit
    /// re-expressed from the latest vehicle pose (see [`Action::TouchUp`]).
    fn touch_up(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        from: &Correction,
        standing: [Joints; 2],
    ) -> Result<Correction, String>;
    /// Lets time pass between two looks at the sequence (sleeps on the real clock; advances
    /// a simulated one).
    fn pace(&mut self);
}

/// Drives `seq` to its end on `arms`; every action is carried out in order and every answer
/// fed back.
pub fn run(
    seq: &mut Sequence,
    arms: &mut impl ArmActuator,
    clock: &dyn Clock,
    around: &mut impl Surroundings,
) -> Outcome {
    // A stop while waiting for a steady hover, or none in time, ends it before anything moved.
    let mut before = wait_steady(seq.config().steady_wait_s, clock, around);
    let mut stopped = before.is_some();
    loop {
        let now = clock.now();
        let mut actions = match before.take() {
            Some(why) => seq.abort(&why, now),
            None => seq.tick(now),
        };
        if !stopped {
            if let Some(why) = around.stop_reason() {
                stopped = true;
                actions.extend(seq.abort(&why, now));
            }
        }
        let mut queue = std::collections::VecDeque::from(actions);
        while let Some(a) = queue.pop_front() {
            if let Some(fb) = carry_out(a, arms, around) {
                queue.extend(seq.feedback(fb, clock.now()));
            }
        }
        if let Some(o) = seq.outcome() {
            return o.clone();
        }
        around.pace();
    }
}

/// Waits until `around` lets the arms out, for at most `wait_s`: `None` when it does, else
/// the reason to end the harvest (a stop meanwhile, or the hover still unsteady).
fn wait_steady(wait_s: f64, clock: &dyn Clock, around: &mut impl Surroundings) -> Option<String> {
    let since = clock.now();
    loop {
        // Begun in a gust's excursion, the harvest would be aborted at once by the hover guard.
        let why = around.unsteady()?;
        if let Some(stop) = around.stop_reason() {
            return Some(stop);
        }
        if clock.now().secs_since(since) >= wait_s {
            return Some(format!("{why}, still so after {wait_s:.1} s"));
        }
        around.pace();
    }
}

fn carry_out(
    a: Action,
    arms: &mut impl ArmActuator,
    around: &mut impl Surroundings,
) -> Option<Feedback> {
    let err = |e: crate::servo::map::MapError| Some(Feedback::Error(e.to_string()));
    match a {
        Action::MoveArm {
            arm,
            joints,
            time_ms,
        } => arms.move_arm(arm, &joints, time_ms).err().and_then(err),
        Action::MoveTool { tool, deg, time_ms } => {
            arms.move_tool(tool, deg, time_ms).err().and_then(err)
        }
        Action::ReadArm(arm) => Some(match arms.read_arm(arm) {
            Ok(q) => Feedback::Arm(arm, q),
            Err(e) => Feedback::Unread(e.to_string()),
        }),
        Action::ReadTool(tool) => Some(match arms.read_tool(tool) {
            Ok(d) => Feedback::Tool(tool, d),
            Err(e) => Feedback::Unread(e.to_string()),
        }),
        Action::StopAll => {
            for e in arms.stop_all() {
                // Stopping is best effort; the servos that did not take it are logged, and
                // the unwinding that follows commands each joint again anyway.
                tracing::error!("{e}");
            }
            None
        }
        Action::Correct {
            arm,
            plan,
            standing,
        } => Some(match around.correct(arm, &plan, standing) {
            Ok(c) => Feedback::Corrected(Box::new(c)),
            Err(e) => Feedback::Refused(e),
        }),
        Action::TouchUp {
            arm,
            plan,
            from,
            standing,
        } => Some(match around.touch_up(arm, &plan, &from, standing) {
            Ok(c) => Feedback::Corrected(Box::new(c)),
            Err(e) => Feedback::Refused(e),
        }),
    }
}
