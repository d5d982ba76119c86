//! The bimanual harvest sequence as a pure state machine (SPEC "Facts from the paper"): both
//! arms approach (together where the plan says so); the fixer stages on the peduncle and
//! closes; after `AVO_FIX_DELAY` the gripper stages on the fruit, closes its iris and twists
//! the wrist; the gripper retreats with the fruit, the fixer lets go and backs out, the
//! gripper drops the fruit, and both go home (together where the plan says so). With
//! compensation on, each arm's move in is corrected from the latest vehicle pose first, and
//! the fixer, once staged, is touched up once more from the pose then, just before its jaw
//! closes (a short move; refused, the jaw closes where the arm stands). A move of both arms
//! is one [`crate::harvest::moves::Move`]: both arms meet each waypoint before either goes
//! on, so they keep the clock the planner checked them on.
//!
//! In: a [`BimanualPlan`], the time ([`Sequence::tick`]), what the runner observed
//! ([`Feedback`]: read-backs, a corrected move, a servo error) and aborts. Out: [`Action`]s for
//! the runner (one servo command per trajectory segment, read-backs, stop, corrections) and, at the
//! end, an [`Outcome`]. Nothing here touches a servo or reads a clock, so every step and every
//! abort is tested by feeding inputs.
//!
//! Every step is verified by read-back: an arm phase ends when the joints are within
//! `joint_tolerance_deg` of the phase's end, a tool step when the tool is in its accepted
//! range. Fingers and jaw closing on something stop short of their full closure (the servo
//! stalls against what it grips): a closing is verified anywhere past `close_accept` of the
//! stroke and short of its end by more than `tool_tolerance_deg`; one that reads back its
//! whole stroke closed on nothing (the jaw missed the peduncle, the fruit is not in the iris)
//! and fails at once, before the gripper goes in for a fruit that is not held or the arms
//! carry an empty hand to the deposit. A step that is not verified within
//! `settle_s` after its nominal end fails, naming the arm or tool and the joint. Inside a
//! phase, no segment goes out before the arm is read back within `waypoint_tolerance_deg` of
//! the waypoint it starts from: a servo that took its command late would otherwise cut the
//! corner between two waypoints the planner checked, and that corner may touch the chassis.
//! A read-back that goes unanswered is asked again until the step's deadline.
//!
//! Abort and failure are handled the same safe way: stop every servo, open the hands, then
//! undo the arm moves made so far in reverse order, each along the path it came (the planner
//! checked every phase against the other arm as it stood then, so unwinding last-in,
//! first-out stays on checked paths), until both arms are home. Stretches that left both
//! arms where they were before (a move in and back out) are not undone: an arm that has
//! retreated from the tree does not go back in to come out.

use std::collections::VecDeque;

use crate::harvest::moves::{unwinding, Move};
use crate::model::robot::{ArmId, Joints};
use crate::plan::{BimanualPlan, Correction, Phase, Trajectory};
use crate::servo::arms::Tool;
use crate::time::Timestamp;

/// How often a read-back is asked for while a step waits to be verified (s).
const POLL_S: f64 = 0.05;
/// How often a moving arm is read back while the next segment waits for it to reach its
/// waypoint (s): a segment's own time is a few hundred ms.
const WAYPOINT_POLL_S: f64 = 0.01;

/// A correction is answered within this (s): the planner takes about a millisecond.
const CORRECTION_ANSWER_S: f64 = 1.0;

/// A refused correction is asked again after this (s): a hovering vehicle moves a few
/// millimetres in it.
const RECORRECT_S: f64 = 0.1;

/// End-effector strokes and the checks of the sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceConfig {
    /// Fixer closes this long before the gripper moves in (s; `AVO_FIX_DELAY`, paper 0.2 s).
    pub fix_delay_s: f64,
    /// The jaw closed (deg of its servo stroke).
    pub jaw_closed_deg: f64,
    /// The iris closed (deg).
    pub fingers_closed_deg: f64,
    /// The wrist twist that detaches the fruit (deg).
    pub twist_deg: f64,
    /// Time of one tool motion (ms).
    pub tool_time_ms: u16,
    /// A closing tool counts as closed past this share of its stroke (it stops on the
    /// peduncle or the fruit).
    pub close_accept: f64,
    /// An arm phase is reached when every joint is this close (deg).
    pub joint_tolerance_deg: f64,
    /// Inside a phase, the next segment goes out once every joint is this close to the
    /// waypoint it starts from (deg).
    pub waypoint_tolerance_deg: f64,
    /// A tool step is reached when the tool is this close to an opening or twist goal (deg).
    pub tool_tolerance_deg: f64,
    /// Time allowed after a step's nominal end for its read-back to agree (s).
    pub settle_s: f64,
    /// A correction the planner refuses (the fruit out of reach, or the way in blocked, from
    /// where the vehicle is now) is asked again for this long before the step fails (s): a
    /// hovering vehicle wanders a few centimetres about its hold point and comes back.
    pub reach_wait_s: f64,
    /// Before the first arm moves, the hover is waited for this long at most to be steady
    /// (within [`crate::harvest::guard::STEADY_SHARE`] of the hover tolerance of its hold
    /// point); then the harvest is aborted before anything moved (s).
    pub steady_wait_s: f64,
    /// Correct each arm's move in from the latest vehicle pose just before it moves in
    /// (attitude and drift compensation; off only to measure what it gives).
    pub compensate: bool,
}

impl Default for SequenceConfig {
    fn default() -> Self {
        Self {
            fix_delay_s: 0.2,
            jaw_closed_deg: 50.0,
            fingers_closed_deg: 80.0,
            twist_deg: 100.0,
            tool_time_ms: 300,
            close_accept: 0.5,
            joint_tolerance_deg: 2.0,
            waypoint_tolerance_deg: 1.0,
            tool_tolerance_deg: 3.0,
            settle_s: 0.6,
            reach_wait_s: 3.0,
            steady_wait_s: 3.0,
            compensate: true,
        }
    }
}

/// What the runner must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Move `arm` to `joints` in `time_ms` (one trajectory segment).
    MoveArm {
        /// Which arm.
        arm: ArmId,
        /// Where to (rad).
        joints: Joints,
        /// In this time (ms).
        time_ms: u16,
    },
    /// Move a tool to `deg` in `time_ms`.
    MoveTool {
        /// Which tool.
        tool: Tool,
        /// Where to (deg).
        deg: f64,
        /// In this time (ms).
        time_ms: u16,
    },
    /// Read `arm`'s joints back; answer with [`Feedback::Arm`].
    ReadArm(ArmId),
    /// Read a tool back; answer with [`Feedback::Tool`].
    ReadTool(Tool),
    /// Stop every servo where it is.
    StopAll,
    /// Re-express the fruit in the arm frame with the latest vehicle pose and correct `arm`'s
    /// move in ([`crate::plan::Planner::correct`]); answer with [`Feedback::Corrected`] or
    /// [`Feedback::Refused`].
    Correct {
        /// The arm about to move in.
        arm: ArmId,
        /// The plan being run.
        plan: Box<BimanualPlan>,
        /// Where the arms stand (gripper, fixer): the ends of the moves verified so far.
        standing: [Joints; 2],
    },
    /// Re-express the fruit with the latest vehicle pose once more, `arm` standing at the
    /// staging pose of its correction `from`, and re-stage it there
    /// ([`crate::plan::Planner::touch_up`]); answer with [`Feedback::Corrected`] or
    /// [`Feedback::Refused`] (the tool then closes where the arm stands).
    TouchUp {
        /// The arm about to close its tool.
        arm: ArmId,
        /// The plan being run.
        plan: Box<BimanualPlan>,
        /// Its correction, whose staging pose it stands at.
        from: Box<Correction>,
        /// Where the arms stand (gripper, fixer).
        standing: [Joints; 2],
    },
}

/// What the runner observed.
#[derive(Debug, Clone, PartialEq)]
pub enum Feedback {
    /// The joints of an arm (rad).
    Arm(ArmId, Joints),
    /// A tool's angle (deg).
    Tool(Tool, f64),
    /// An arm's move in, corrected from the latest vehicle pose.
    Corrected(Box<Correction>),
    /// No corrected move in from where the vehicle is now (why, in words): asked again until
    /// [`SequenceConfig::reach_wait_s`] has passed, then the step fails with this reason.
    Refused(String),
    /// A read-back got no usable answer (the bus's own retries spent): the step keeps asking
    /// until its deadline, then fails with this reason. A busy bus or a noisy line loses a
    /// reply now and then; only a servo that stays silent ends the harvest.
    Unread(String),
    /// An action failed (a command the bus refused): the sequence fails safe.
    Error(String),
}

/// A plan the sequence cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SequenceError {
    /// The schedule stages the gripper before (or without) the fixer holding the peduncle.
    #[error("the plan stages the gripper before the fixer holds the peduncle")]
    FixerLast,
    /// The schedule moves both arms at once in a phase with a tool step (only approaches and
    /// the way home may run together).
    #[error("the plan moves both arms at once where a tool step comes between them")]
    Together,
}

/// How a sequence ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every step verified; both arms home.
    Completed,
    /// A step failed; the arms were stowed (or `stowed` says they could not be).
    Failed {
        /// The step and why.
        why: String,
        /// Both arms reached home afterwards.
        stowed: bool,
    },
    /// Aborted from outside (operator, link, hover guard, battery); arms stowed.
    Aborted {
        /// Why.
        reason: String,
        /// Both arms reached home afterwards.
        stowed: bool,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Op {
    /// One arm's phase, or both arms' phases that the plan runs together.
    Arms(Vec<(ArmId, Phase)>),
    /// Stowing: run back along a move made before.
    Undo(Move),
    Tool {
        tool: Tool,
        deg: f64,
        closing: bool,
    },
    Wait(f64),
    /// Correct this arm's move in, from where it waits.
    Correct(ArmId),
    /// Re-stage this arm, standing at its corrected staging pose, just before its tool closes.
    TouchUp(ArmId),
    /// Open these tools at once, then read each back open ([`Op::Opened`]).
    Release(Vec<Tool>),
    /// A tool commanded open (by a release or when the stow began), read back until it is
    /// open or the deadline passes (no new command, no new tool time).
    Opened(Tool, Timestamp),
}

impl Op {
    /// What the log says when it starts: one entry per phase, a joint move too, so the log
    /// reads as the schedule.
    fn log_lines(&self) -> Vec<String> {
        let line = match self {
            Op::Arms(v) => {
                return v
                    .iter()
                    .map(|(a, p)| format!("{} {p:?}", a.name()))
                    .collect();
            }
            Op::Undo(m) => format!("{} back", m.arms()),
            Op::Tool { tool, deg, .. } => format!("{tool:?} to {deg:.0} deg"),
            Op::Wait(s) => format!("wait {s:.2} s"),
            Op::Correct(a) => format!("{} correction", a.name()),
            Op::TouchUp(a) => format!("{} touch-up", a.name()),
            Op::Opened(tool, _) => format!("{tool:?} open"),
            Op::Release(tools) => {
                return tools
                    .iter()
                    .map(|tool| format!("{tool:?} to 0 deg"))
                    .collect();
            }
        };
        vec![line]
    }
}

/// A [`Move`] being sent segment by segment, then verified.
#[derive(Debug, Clone)]
struct Motion {
    mv: Move,
    /// When the move's time 0 was (moved later when a segment went out late).
    started: Timestamp,
    /// Index of the next point to command.
    next: usize,
    /// Each part's arm was read back at the waypoint the next segment starts from.
    at_waypoint: Vec<bool>,
    /// When the next read-back may be asked for, while waiting for that.
    next_poll: Timestamp,
}

#[derive(Debug, Clone)]
enum State {
    /// Start the op at the head of the queue.
    Next,
    Moving(Motion),
    /// The arms of a move read back until each is at its goal (`true` once it was).
    VerifyArm {
        goals: Vec<(ArmId, Joints, bool)>,
        deadline: Timestamp,
        next_poll: Timestamp,
    },
    VerifyTool {
        tool: Tool,
        accept: (f64, f64),
        /// A closing's goal (deg): read back there, the tool closed on nothing.
        closing_to: Option<f64>,
        deadline: Timestamp,
        next_poll: Timestamp,
    },
    Waiting(Timestamp),
    /// A correction asked for: its answer is due by `answer_by`; refusals are asked again
    /// until `give_up_at`.
    Correcting {
        arm: ArmId,
        answer_by: Timestamp,
        give_up_at: Timestamp,
    },
    /// A touch-up asked for: its answer is due by `answer_by`.
    TouchingUp {
        arm: ArmId,
        answer_by: Timestamp,
    },
    /// A refused correction, asked again at `at`.
    Recorrect {
        arm: ArmId,
        at: Timestamp,
        give_up_at: Timestamp,
    },
    Finished,
}

#[derive(Debug, Clone, PartialEq)]
enum Ending {
    Failed(String),
    Aborted(String),
}

/// One harvest, step by step. See the module documentation.
#[derive(Debug, Clone)]
pub struct Sequence {
    cfg: SequenceConfig,
    plan: BimanualPlan,
    ops: VecDeque<Op>,
    state: State,
    /// Each arm's corrected moves in and back out (gripper, fixer).
    corrected: [Option<Correction>; 2],
    /// Where the arms stood when the plan was made (gripper, fixer).
    start: [Joints; 2],
    /// Arm moves made so far (the part actually run), for unwinding.
    done: Vec<Move>,
    /// Set once an abort or a failure turned the sequence into stowing.
    ending: Option<Ending>,
    /// Stowing itself failed, and why.
    stow_failed: Option<String>,
    /// Why the latest read-back went unanswered, until one is answered.
    unread: Option<String>,
    outcome: Option<Outcome>,
    /// Every step started, with its time (for the report).
    log: Vec<(Timestamp, String)>,
}

fn max_error_deg(a: &[f64], b: &[f64]) -> (usize, f64) {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs().to_degrees())
        .enumerate()
        .fold(
            (0, 0.0),
            |best, (i, e)| if e > best.1 { (i, e) } else { best },
        )
}

impl Sequence {
    /// The sequence for `plan`, starting at `now`; the first actions come from
    /// [`Sequence::tick`]. The arm phases run in the plan's schedule order (the planner
    /// checked each against the other arm as it stands then), with the tool steps between
    /// them; a schedule that stages the gripper before the fixer holds is refused.
    pub fn new(
        plan: BimanualPlan,
        cfg: SequenceConfig,
        now: Timestamp,
    ) -> Result<Self, SequenceError> {
        let pos = |arm, phase| {
            plan.schedule
                .iter()
                .position(|s| s.arm == arm && s.phase == phase)
        };
        match (
            pos(ArmId::Fixer, Phase::Stage),
            pos(ArmId::Gripper, Phase::Stage),
        ) {
            (Some(f), Some(g)) if f < g => {}
            _ => return Err(SequenceError::FixerLast),
        }
        let close = |tool, deg| Op::Tool {
            tool,
            deg,
            closing: true,
        };
        let open = |tool, deg| Op::Tool {
            tool,
            deg,
            closing: false,
        };
        let start = ArmId::ALL.map(|a| {
            let p = plan.arm(a);
            p.to_staging.points.first().map_or(p.approach, |(_, q)| *q)
        });
        let mut ops = VecDeque::new();
        let mut steps = plan.schedule.iter().peekable();
        while let Some(step) = steps.next() {
            let arm = |step: &crate::plan::Step| Op::Arms(vec![(step.arm, step.phase)]);
            if let Some(with) = steps.next_if(|n| n.arm != step.arm && n.start_s == step.start_s) {
                // Both arms at once, as the planner checked them: moves with no tool step.
                let plain = |p| matches!(p, Phase::Approach | Phase::Home);
                if !plain(step.phase) || !plain(with.phase) {
                    return Err(SequenceError::Together);
                }
                ops.push_back(Op::Arms(vec![
                    (step.arm, step.phase),
                    (with.arm, with.phase),
                ]));
                continue;
            }
            match (step.arm, step.phase) {
                (ArmId::Gripper, Phase::Stage) => {
                    // The fixer has held for AVO_FIX_DELAY; then the gripper moves in from
                    // where the vehicle is now.
                    ops.push_back(Op::Wait(cfg.fix_delay_s));
                    if cfg.compensate {
                        ops.push_back(Op::Correct(ArmId::Gripper));
                    }
                    ops.push_back(arm(step));
                    ops.push_back(close(Tool::Fingers, cfg.fingers_closed_deg));
                    ops.push_back(open(Tool::Wrist, cfg.twist_deg));
                }
                (ArmId::Fixer, Phase::Stage) => {
                    // The fruit hangs still in the world while the vehicle moves: the fixer
                    // too moves in from where the vehicle is now, and is re-staged once
                    // more from there before the jaw closes (the vehicle drifted and tilted
                    // meanwhile; the jaw holds within 16 mm of the stem).
                    if cfg.compensate {
                        ops.push_back(Op::Correct(ArmId::Fixer));
                    }
                    ops.push_back(arm(step));
                    if cfg.compensate {
                        ops.push_back(Op::TouchUp(ArmId::Fixer));
                    }
                    ops.push_back(close(Tool::Jaw, cfg.jaw_closed_deg));
                }
                (ArmId::Fixer, Phase::Retreat) => {
                    ops.push_back(open(Tool::Jaw, 0.0));
                    ops.push_back(arm(step));
                }
                (ArmId::Gripper, Phase::Deposit) => {
                    ops.push_back(arm(step));
                    // The fruit drops as the iris opens; the wrist untwists meanwhile.
                    ops.push_back(Op::Release(vec![Tool::Fingers, Tool::Wrist]));
                }
                _ => ops.push_back(arm(step)),
            }
        }
        Ok(Self {
            cfg,
            plan,
            ops,
            state: State::Next,
            corrected: [None, None],
            start,
            done: Vec::new(),
            ending: None,
            stow_failed: None,
            unread: None,
            outcome: None,
            log: vec![(now, "start".into())],
        })
    }

    /// Its settings.
    pub fn config(&self) -> &SequenceConfig {
        &self.cfg
    }

    /// The outcome, once the sequence has ended.
    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    /// Every step started so far, with its time.
    pub fn log(&self) -> &[(Timestamp, String)] {
        &self.log
    }

    /// Why stowing failed, when it did (the outcome then says `stowed: false`).
    pub fn stow_failure(&self) -> Option<&str> {
        self.stow_failed.as_deref()
    }

    /// Advances time: sends due segments, polls read-backs, ends waits.
    pub fn tick(&mut self, now: Timestamp) -> Vec<Action> {
        let mut out = Vec::new();
        // A step may finish at once (a zero-length move): keep going while state changes.
        for _ in 0..64 {
            let before = std::mem::discriminant(&self.state);
            self.advance(now, &mut out);
            if std::mem::discriminant(&self.state) == before {
                break;
            }
        }
        out
    }

    /// Takes what the runner observed.
    pub fn feedback(&mut self, fb: Feedback, now: Timestamp) -> Vec<Action> {
        let mut out = Vec::new();
        if matches!(fb, Feedback::Arm(..) | Feedback::Tool(..)) {
            self.unread = None;
        }
        match (fb, self.state.clone()) {
            (Feedback::Unread(why), _) => self.unread = Some(why),
            (Feedback::Error(why), _) => {
                let step = self.current_step();
                self.fail(format!("{step}: {why}"), now, &mut out);
            }
            (
                Feedback::Arm(arm, q),
                State::VerifyArm {
                    mut goals,
                    deadline,
                    next_poll,
                },
            ) if goals.iter().any(|g| g.0 == arm) => {
                let k = goals.iter().position(|g| g.0 == arm).unwrap_or_default();
                let goal = goals[k].1;
                let (i, err) = max_error_deg(&q, &goal);
                if err <= self.cfg.joint_tolerance_deg {
                    goals[k].2 = true;
                    self.state = if goals.iter().all(|g| g.2) {
                        State::Next
                    } else {
                        State::VerifyArm {
                            goals,
                            deadline,
                            next_poll,
                        }
                    };
                } else if now >= deadline {
                    let why = format!(
                        "{} joint {} at {:.1} deg, {:.1} deg from its goal {:.1} deg",
                        arm.name(),
                        i + 1,
                        q[i].to_degrees(),
                        err,
                        goal[i].to_degrees()
                    );
                    self.fail(why, now, &mut out);
                }
            }
            (
                Feedback::Tool(tool, deg),
                State::VerifyTool {
                    tool: t,
                    accept,
                    closing_to,
                    deadline,
                    ..
                },
            ) if tool == t => {
                let tol = self.cfg.tool_tolerance_deg;
                if let Some(goal) = closing_to.filter(|goal| (deg - goal).abs() <= tol) {
                    let why = format!(
                        "{tool:?} closed on nothing: read back at {deg:.1} deg, its whole \
                         stroke to {goal:.0} deg (a held peduncle or fruit stops it short)"
                    );
                    self.fail(why, now, &mut out);
                } else if (accept.0..=accept.1).contains(&deg) {
                    self.state = State::Next;
                } else if now >= deadline {
                    let why = format!(
                        "{tool:?} at {deg:.1} deg, outside [{:.1}, {:.1}] deg",
                        accept.0, accept.1
                    );
                    self.fail(why, now, &mut out);
                }
            }
            (Feedback::Arm(arm, q), State::Moving(mut m))
                if m.next > 1 && m.mv.parts.iter().any(|(a, _)| *a == arm) =>
            {
                let k =
                    m.mv.parts
                        .iter()
                        .position(|(a, _)| *a == arm)
                        .unwrap_or_default();
                let waypoint = &m.mv.parts[k].1.points[m.next - 1].1;
                if max_error_deg(&q, waypoint).1 <= self.cfg.waypoint_tolerance_deg {
                    let late_s = now.secs_since(m.started.offset_secs(m.mv.time(m.next - 1)));
                    if late_s > 0.02 {
                        // Worth knowing on a real bus: how late the servos follow.
                        tracing::debug!(
                            "{} reached waypoint {} {:.0} ms late",
                            arm.name(),
                            m.next - 1,
                            late_s * 1e3
                        );
                    }
                    m.at_waypoint[k] = true;
                    self.state = State::Moving(m);
                }
            }
            (Feedback::Corrected(c), State::Correcting { arm, .. }) => {
                self.corrected[arm as usize] = Some(*c);
                self.state = State::Next;
            }
            (Feedback::Corrected(c), State::TouchingUp { arm, .. }) => {
                // Its move runs (and is undone) as any arm move; its retreat is the way out.
                let mv = Move::new(vec![(arm, c.stage.clone())]);
                self.corrected[arm as usize] = Some(*c);
                self.start_motion(Some(mv), now);
            }
            (Feedback::Refused(why), State::TouchingUp { arm, .. }) => {
                // Closing where the arm stands is what it would have done without one.
                tracing::debug!(
                    "{} touch-up refused, closing where it stands: {why}",
                    arm.name()
                );
                self.state = State::Next;
            }
            (
                Feedback::Refused(why),
                State::Correcting {
                    arm, give_up_at, ..
                },
            ) => {
                if now >= give_up_at {
                    let waited = self.cfg.reach_wait_s;
                    let why = format!(
                        "{} correction: {why} (still so after {waited:.1} s)",
                        arm.name()
                    );
                    self.fail(why, now, &mut out);
                } else {
                    tracing::debug!("{} correction refused, asking again: {why}", arm.name());
                    self.state = State::Recorrect {
                        arm,
                        at: now.offset_secs(RECORRECT_S),
                        give_up_at,
                    };
                }
            }
            // A late answer to something no longer asked: nothing to do.
            _ => {}
        }
        out.extend(self.tick(now));
        out
    }

    /// Stops everything and stows: the outside (operator, link, guards) says so.
    pub fn abort(&mut self, reason: &str, now: Timestamp) -> Vec<Action> {
        let mut out = Vec::new();
        if self.outcome.is_some() {
            return out;
        }
        // Already stowing after a failure: keep stowing, the failure is the report.
        if self.ending.is_none() {
            self.ending = Some(Ending::Aborted(reason.to_string()));
            self.log.push((now, format!("abort: {reason}")));
            self.begin_stow(now, &mut out);
        }
        out.extend(self.tick(now));
        out
    }

    fn current_step(&self) -> String {
        match &self.state {
            State::Moving(m) => format!("{} move", m.mv.arms()),
            State::VerifyArm { goals, .. } => {
                let names: Vec<&str> = goals.iter().map(|g| g.0.name()).collect();
                format!("{} move", names.join(" and "))
            }
            State::VerifyTool { tool, .. } => format!("{tool:?}"),
            State::Correcting { arm, .. } | State::Recorrect { arm, .. } => {
                format!("{} correction", arm.name())
            }
            State::TouchingUp { arm, .. } => format!("{} touch-up", arm.name()),
            _ => "sequence".into(),
        }
    }

    fn fail(&mut self, why: String, now: Timestamp, out: &mut Vec<Action>) {
        if self.ending.is_some() {
            // Stowing failed too: stop where we are; a person must look.
            self.log.push((now, format!("stowing failed: {why}")));
            self.stow_failed = Some(why);
            out.push(Action::StopAll);
            self.finish();
            return;
        }
        self.log.push((now, format!("failed: {why}")));
        self.ending = Some(Ending::Failed(why));
        self.begin_stow(now, out);
    }

    /// Stop, open the hands, then undo the arm moves made so far, last first ([`unwinding`]).
    fn begin_stow(&mut self, now: Timestamp, out: &mut Vec<Action>) {
        self.unread = None;
        out.push(Action::StopAll);
        if let State::Moving(m) = &self.state {
            // The part of the interrupted move that ran is undone too: at most up to the
            // last waypoint commanded.
            let commanded = m.mv.time(m.next - 1);
            let ran = now.secs_since(m.started).clamp(0.0, commanded);
            self.done.push(m.mv.slice(0.0, ran));
        }
        // Every tool starts opening at once; the hands are then read back open, one after
        // the other but within the same tool time, before any arm moves.
        let by = self.command_open(&[Tool::Wrist, Tool::Fingers, Tool::Jaw], now, out);
        let mut ops = VecDeque::from(vec![
            Op::Opened(Tool::Fingers, by),
            Op::Opened(Tool::Jaw, by),
        ]);
        // Unwinding runs through the same machinery: each undo is a reversed move.
        let done: Vec<Move> = self.done.drain(..).collect();
        let home = ArmId::ALL.map(|a| {
            let p = self.plan.arm(a);
            p.phase(Phase::Home)
                .map_or(self.start[a as usize], Trajectory::last)
        });
        for m in unwinding(self.start, home, &done) {
            ops.push_back(Op::Undo(m));
        }
        self.ops = ops;
        self.state = State::Next;
    }

    /// Commands `tools` open, all at once; by the returned time each must read back open.
    fn command_open(&self, tools: &[Tool], now: Timestamp, out: &mut Vec<Action>) -> Timestamp {
        let t = self.cfg.tool_time_ms;
        out.extend(tools.iter().map(|&tool| Action::MoveTool {
            tool,
            deg: 0.0,
            time_ms: t,
        }));
        now.offset_secs(f64::from(t) * 1e-3 + self.cfg.settle_s)
    }

    fn finish(&mut self) {
        self.state = State::Finished;
        self.outcome = Some(match self.ending.clone() {
            None => Outcome::Completed,
            Some(Ending::Failed(why)) => Outcome::Failed {
                why,
                stowed: self.stow_failed.is_none(),
            },
            Some(Ending::Aborted(reason)) => Outcome::Aborted {
                reason,
                stowed: self.stow_failed.is_none(),
            },
        });
    }

    /// Where the arms stand: the end of each arm's last move run, else where they stood when
    /// the plan was made.
    fn standing(&self) -> [Joints; 2] {
        let mut q = self.start;
        for (arm, t) in self.done.iter().flat_map(|m| &m.parts) {
            q[*arm as usize] = t.last();
        }
        q
    }

    fn trajectory(&self, arm: ArmId, phase: Phase) -> Option<Trajectory> {
        match (phase, &self.corrected[arm as usize]) {
            (Phase::Stage, Some(c)) => Some(c.stage.clone()),
            (Phase::Retreat, Some(c)) => Some(c.retreat.clone()),
            _ => self.plan.arm(arm).phase(phase).cloned(),
        }
    }

    fn advance(&mut self, now: Timestamp, out: &mut Vec<Action>) {
        match self.state.clone() {
            State::Finished => {}
            State::Next => self.start_next(now, out),
            State::Moving(mut m) => {
                while m.next < m.mv.points() {
                    let t_prev = m.mv.time(m.next - 1);
                    let due = m.started.offset_secs(t_prev);
                    if now < due {
                        break;
                    }
                    // The first segment starts where the last step was verified; every later
                    // one waits for every arm of the move to be read back at its starting
                    // waypoint.
                    let behind: Vec<ArmId> =
                        m.mv.parts
                            .iter()
                            .zip(&m.at_waypoint)
                            .filter(|(_, at)| !**at)
                            .map(|((a, _), _)| *a)
                            .collect();
                    if m.next > 1 && !behind.is_empty() {
                        if now > due.offset_secs(self.cfg.settle_s) {
                            let names: Vec<&str> = behind.iter().map(|a| a.name()).collect();
                            let names = names.join(" and ");
                            let why = match self.unread.take() {
                                Some(e) => format!("{names} move: {e}"),
                                None => format!(
                                    "{names} did not reach waypoint {} of {} within {:.1} s of its time",
                                    m.next - 1,
                                    m.mv.points() - 1,
                                    self.cfg.settle_s
                                ),
                            };
                            self.fail(why, now, out);
                            return;
                        }
                        if now >= m.next_poll {
                            out.extend(behind.into_iter().map(Action::ReadArm));
                            m.next_poll = now.offset_secs(WAYPOINT_POLL_S);
                        }
                        break;
                    }
                    // Late (a slow look, a busy bus, a servo that took its command late): the
                    // rest of the move is shifted by the delay, so no segment goes out before
                    // the one before it had its full time.
                    m.started = m.started.offset_secs(now.secs_since(due));
                    let t = m.mv.time(m.next);
                    let time_ms = ((t - t_prev) * 1e3).round().clamp(0.0, 30_000.0) as u16;
                    for (arm, traj) in &m.mv.parts {
                        let (from, to) = (traj.points[m.next - 1].1, traj.points[m.next].1);
                        // An arm of a joint move that holds still here gets no command.
                        if m.mv.parts.len() == 1 || from != to {
                            out.push(Action::MoveArm {
                                arm: *arm,
                                joints: to,
                                time_ms,
                            });
                        }
                    }
                    m.next += 1;
                    m.at_waypoint.iter_mut().for_each(|at| *at = false);
                    m.next_poll = now;
                }
                let end = m.started.offset_secs(m.mv.duration_s());
                if m.next >= m.mv.points() && now >= end {
                    if self.ending.is_none() {
                        self.done.push(m.mv.clone());
                    }
                    out.extend(m.mv.parts.iter().map(|(a, _)| Action::ReadArm(*a)));
                    self.state = State::VerifyArm {
                        goals: m
                            .mv
                            .parts
                            .iter()
                            .map(|(a, t)| (*a, t.last(), false))
                            .collect(),
                        deadline: end.offset_secs(self.cfg.settle_s),
                        next_poll: now.offset_secs(POLL_S),
                    };
                } else {
                    self.state = State::Moving(m);
                }
            }
            State::VerifyArm {
                goals,
                deadline,
                next_poll,
            } => {
                let waiting: Vec<ArmId> = goals.iter().filter(|g| !g.2).map(|g| g.0).collect();
                let names: Vec<&str> = waiting.iter().map(|a| a.name()).collect();
                let names = names.join(" and ");
                if now >= next_poll {
                    out.extend(waiting.iter().map(|a| Action::ReadArm(*a)));
                    self.state = State::VerifyArm {
                        goals,
                        deadline,
                        next_poll: now.offset_secs(POLL_S),
                    };
                }
                if now >= deadline {
                    if let Some(e) = self.unread.take() {
                        self.fail(format!("{names} move: {e}"), now, out);
                        return;
                    }
                }
                if now > deadline.offset_secs(2.0 * POLL_S + 1.0) {
                    // No read-back at all: the runner is not answering.
                    self.fail(format!("{names} read-back never came"), now, out);
                }
            }
            State::VerifyTool {
                tool,
                accept,
                closing_to,
                deadline,
                next_poll,
            } => {
                if now >= next_poll {
                    out.push(Action::ReadTool(tool));
                    self.state = State::VerifyTool {
                        tool,
                        accept,
                        closing_to,
                        deadline,
                        next_poll: now.offset_secs(POLL_S),
                    };
                }
                if now >= deadline {
                    if let Some(e) = self.unread.take() {
                        self.fail(format!("{tool:?}: {e}"), now, out);
                        return;
                    }
                }
                if now > deadline.offset_secs(2.0 * POLL_S + 1.0) {
                    self.fail(format!("{tool:?} read-back never came"), now, out);
                }
            }
            State::Waiting(until) => {
                if now >= until {
                    self.state = State::Next;
                }
            }
            State::Correcting { answer_by, .. } => {
                if now >= answer_by {
                    self.fail("correction: no answer".into(), now, out);
                }
            }
            State::TouchingUp { answer_by, .. } => {
                if now >= answer_by {
                    self.fail("touch-up: no answer".into(), now, out);
                }
            }
            State::Recorrect {
                arm,
                at,
                give_up_at,
            } => {
                if now >= at {
                    self.ask_correction(arm, give_up_at, now, out);
                }
            }
        }
    }

    fn start_motion(&mut self, mv: Option<Move>, now: Timestamp) {
        self.state = match mv {
            Some(mv) if mv.points() > 1 => State::Moving(Motion {
                at_waypoint: vec![false; mv.parts.len()],
                mv,
                started: now,
                next: 1,
                next_poll: now,
            }),
            // Nothing to move (a phase these arms have not, or a zero-length undo).
            _ => State::Next,
        };
    }

    fn start_next(&mut self, now: Timestamp, out: &mut Vec<Action>) {
        self.unread = None;
        let Some(op) = self.ops.pop_front() else {
            self.finish();
            return;
        };
        self.log
            .extend(op.log_lines().into_iter().map(|line| (now, line)));
        match op {
            Op::Arms(phases) => {
                let parts: Vec<(ArmId, Trajectory)> = phases
                    .iter()
                    .filter_map(|&(arm, phase)| Some((arm, self.trajectory(arm, phase)?)))
                    .filter(|(_, t)| t.points.len() > 1)
                    .collect();
                let mv = (!parts.is_empty()).then(|| Move::new(parts));
                self.start_motion(mv, now);
            }
            Op::Undo(mv) => self.start_motion(Some(mv), now),
            Op::Tool { tool, deg, closing } => {
                let t = self.cfg.tool_time_ms;
                out.push(Action::MoveTool {
                    tool,
                    deg,
                    time_ms: t,
                });
                let tol = self.cfg.tool_tolerance_deg;
                // Closing, a reading within `tol` of the goal closed on nothing (`closing_to`).
                let accept = if closing {
                    (deg * self.cfg.close_accept, deg - tol)
                } else {
                    (deg - tol, deg + tol)
                };
                let end = now.offset_secs(f64::from(t) * 1e-3);
                self.state = State::VerifyTool {
                    tool,
                    accept,
                    closing_to: closing.then_some(deg),
                    deadline: end.offset_secs(self.cfg.settle_s),
                    next_poll: end,
                };
            }
            Op::Release(tools) => {
                let by = self.command_open(&tools, now, out);
                for &tool in tools.iter().rev() {
                    self.ops.push_front(Op::Opened(tool, by));
                }
            }
            Op::Opened(tool, deadline) => {
                let tol = self.cfg.tool_tolerance_deg;
                self.state = State::VerifyTool {
                    tool,
                    accept: (-tol, tol),
                    closing_to: None,
                    deadline,
                    next_poll: now,
                };
            }
            Op::Wait(s) => self.state = State::Waiting(now.offset_secs(s)),
            Op::Correct(arm) => {
                let give_up_at = now.offset_secs(self.cfg.reach_wait_s);
                self.ask_correction(arm, give_up_at, now, out);
            }
            Op::TouchUp(arm) => match self.corrected[arm as usize].clone() {
                Some(from) => {
                    out.push(Action::TouchUp {
                        arm,
                        plan: Box::new(self.plan.clone()),
                        from: Box::new(from),
                        standing: self.standing(),
                    });
                    self.state = State::TouchingUp {
                        arm,
                        answer_by: now.offset_secs(CORRECTION_ANSWER_S),
                    };
                }
                // Never corrected: nothing to touch up.
                None => self.state = State::Next,
            },
        }
    }

    fn ask_correction(
        &mut self,
        arm: ArmId,
        give_up_at: Timestamp,
        now: Timestamp,
        out: &mut Vec<Action>,
    ) {
        out.push(Action::Correct {
            arm,
            plan: Box::new(self.plan.clone()),
            standing: self.standing(),
        });
        self.state = State::Correcting {
            arm,
            answer_by: now.offset_secs(CORRECTION_ANSWER_S),
            give_up_at,
        };
    }
}
