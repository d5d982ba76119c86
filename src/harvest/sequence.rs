//! The bimanual harvest sequence as a pure state machine (SPEC "Facts from the paper"): the
//! fixer approaches, stages on the peduncle and closes; after `AVO_FIX_DELAY` the gripper
//! approaches, stages on the fruit, closes its iris and twists the wrist; the gripper
//! retreats with the fruit, the fixer lets go and goes home, the gripper deposits the fruit
//! and goes home.
//!
//! In: a [`BimanualPlan`], the time ([`Sequence::tick`]), what the runner observed
//! ([`Feedback`]: read-backs, a corrected move, a servo error) and aborts. Out: [`Action`]s for
//! the runner (one servo command per trajectory segment, read-backs, stop, corrections) and, at the
//! end, an [`Outcome`]. Nothing here touches a servo or reads a clock, so every step and every
//! abort is tested by feeding inputs.
//!
//! Every step is verified by read-back: an arm phase ends when the joints are within
//! `joint_tolerance_deg` of the phase's end, a tool step when the tool is in its accepted
//! range (fingers and jaw closing on something stop short of full closure, so closing accepts
//! anything past `close_accept` of the stroke); a step that is not verified within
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

use crate::model::robot::{ArmId, Joints};
use crate::plan::{BimanualPlan, Correction, Phase, Trajectory};
use crate::servo::arms::Tool;
use crate::time::Timestamp;

/// How often a read-back is asked for while a step waits to be verified (s).
const POLL_S: f64 = 0.05;
/// How often a moving arm is read back while the next segment waits for it to reach its
/// waypoint (s): a segment's own time is a few hundred ms.
const WAYPOINT_POLL_S: f64 = 0.01;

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
    /// [`Feedback::Error`].
    Correct {
        /// The arm about to move in.
        arm: ArmId,
        /// The plan being run.
        plan: Box<BimanualPlan>,
        /// Where the arms stand (gripper, fixer): the ends of the moves verified so far.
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
    /// A read-back got no usable answer (the bus's own retries spent): the step keeps asking
    /// until its deadline, then fails with this reason. A busy bus or a noisy line loses a
    /// reply now and then; only a servo that stays silent ends the harvest.
    Unread(String),
    /// An action failed (a command the bus refused, a correction that found the fruit out of
    /// reach): the sequence fails safe.
    Error(String),
}

/// A plan the sequence cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SequenceError {
    /// The schedule stages the gripper before (or without) the fixer holding the peduncle.
    #[error("the plan stages the gripper before the fixer holds the peduncle")]
    FixerLast,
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
    Arm(ArmId, Phase),
    /// Stowing: run back along a move made before.
    Undo(ArmId, Trajectory),
    Tool {
        tool: Tool,
        deg: f64,
        closing: bool,
    },
    Wait(f64),
    /// Correct this arm's move in, from where it waits.
    Correct(ArmId),
    /// Stowing: a tool commanded open when the stow began, read back until it is open or
    /// the deadline passes (no new command, no new tool time).
    Opened(Tool, Timestamp),
}

impl Op {
    fn name(&self) -> String {
        match self {
            Op::Arm(a, p) => format!("{} {p:?}", a.name()),
            Op::Undo(a, _) => format!("{} back", a.name()),
            Op::Tool { tool, deg, .. } => format!("{tool:?} to {deg:.0} deg"),
            Op::Wait(s) => format!("wait {s:.2} s"),
            Op::Correct(a) => format!("{} correction", a.name()),
            Op::Opened(tool, _) => format!("{tool:?} open"),
        }
    }
}

/// A trajectory being sent segment by segment, then verified.
#[derive(Debug, Clone)]
struct Motion {
    arm: ArmId,
    traj: Trajectory,
    /// When the trajectory's time 0 was (moved later when a segment went out late).
    started: Timestamp,
    /// Index of the next point to command.
    next: usize,
    /// The arm was read back at the waypoint the next segment starts from.
    at_waypoint: bool,
    /// When the next read-back may be asked for, while waiting for that.
    next_poll: Timestamp,
}

#[derive(Debug, Clone)]
enum State {
    /// Start the op at the head of the queue.
    Next,
    Moving(Motion),
    VerifyArm {
        arm: ArmId,
        goal: Joints,
        deadline: Timestamp,
        next_poll: Timestamp,
    },
    VerifyTool {
        tool: Tool,
        accept: (f64, f64),
        deadline: Timestamp,
        next_poll: Timestamp,
    },
    Waiting(Timestamp),
    Correcting(ArmId, Timestamp),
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
    done: Vec<(ArmId, Trajectory)>,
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
/// on checked paths; it never goes back in to come out.
fn unwinding(
    start: [Joints; 2],
    home: [Joints; 2],
    done: &[(ArmId, Trajectory)],
) -> Vec<(ArmId, Trajectory)> {
    let near = |x: &Joints, y: &Joints| {
        x.iter()
            .zip(y.iter())
            .all(|(p, q)| (p - q).abs() <= SAME_POSE_RAD)
    };
    let mut poses = vec![start];
    for (arm, t) in done {
        let a = *arm as usize;
        let mut q = poses[poses.len() - 1];
        let end = t.last();
        q[a] = if near(&end, &home[a]) { start[a] } else { end };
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
        let (arm, t) = &done[j - 1];
        undo.push((*arm, reversed(t)));
        i = j - 1;
    }
    undo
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
        for step in &plan.schedule {
            match (step.arm, step.phase) {
                (ArmId::Gripper, Phase::Stage) => {
                    // The fixer has held for AVO_FIX_DELAY; then the gripper moves in from
                    // where the vehicle is now.
                    ops.push_back(Op::Wait(cfg.fix_delay_s));
                    if cfg.compensate {
                        ops.push_back(Op::Correct(ArmId::Gripper));
                    }
                    ops.push_back(Op::Arm(step.arm, step.phase));
                    ops.push_back(close(Tool::Fingers, cfg.fingers_closed_deg));
                    ops.push_back(open(Tool::Wrist, cfg.twist_deg));
                }
                (ArmId::Fixer, Phase::Stage) => {
                    // The fruit hangs still in the world while the vehicle moves: the fixer
                    // too moves in from where the vehicle is now.
                    if cfg.compensate {
                        ops.push_back(Op::Correct(ArmId::Fixer));
                    }
                    ops.push_back(Op::Arm(step.arm, step.phase));
                    ops.push_back(close(Tool::Jaw, cfg.jaw_closed_deg));
                }
                (ArmId::Fixer, Phase::Retreat) => {
                    ops.push_back(open(Tool::Jaw, 0.0));
                    ops.push_back(Op::Arm(step.arm, step.phase));
                }
                (ArmId::Gripper, Phase::Deposit) => {
                    ops.push_back(Op::Arm(step.arm, step.phase));
                    ops.push_back(open(Tool::Fingers, 0.0));
                    ops.push_back(open(Tool::Wrist, 0.0));
                }
                (arm, phase) => ops.push_back(Op::Arm(arm, phase)),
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
                    arm: a,
                    goal,
                    deadline,
                    ..
                },
            ) if arm == a => {
                let (i, err) = max_error_deg(&q, &goal);
                if err <= self.cfg.joint_tolerance_deg {
                    self.state = State::Next;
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
                    deadline,
                    ..
                },
            ) if tool == t => {
                if (accept.0..=accept.1).contains(&deg) {
                    self.state = State::Next;
                } else if now >= deadline {
                    let why = format!(
                        "{tool:?} at {deg:.1} deg, outside [{:.1}, {:.1}] deg",
                        accept.0, accept.1
                    );
                    self.fail(why, now, &mut out);
                }
            }
            (Feedback::Arm(arm, q), State::Moving(mut m)) if arm == m.arm && m.next > 1 => {
                let waypoint = &m.traj.points[m.next - 1].1;
                if max_error_deg(&q, waypoint).1 <= self.cfg.waypoint_tolerance_deg {
                    let late_s = now.secs_since(m.started.offset_secs(m.traj.points[m.next - 1].0));
                    if late_s > 0.02 {
                        // Worth knowing on a real bus: how late the servos follow.
                        tracing::debug!(
                            "{} reached waypoint {} {:.0} ms late",
                            m.arm.name(),
                            m.next - 1,
                            late_s * 1e3
                        );
                    }
                    m.at_waypoint = true;
                    self.state = State::Moving(m);
                }
            }
            (Feedback::Corrected(c), State::Correcting(arm, _)) => {
                self.corrected[arm as usize] = Some(*c);
                self.state = State::Next;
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
            State::Moving(m) => format!("{} move", m.arm.name()),
            State::VerifyArm { arm, .. } => format!("{} move", arm.name()),
            State::VerifyTool { tool, .. } => format!("{tool:?}"),
            State::Correcting(arm, _) => format!("{} correction", arm.name()),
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
            let commanded = m.traj.points[m.next - 1].0;
            let ran = now.secs_since(m.started).clamp(0.0, commanded);
            let part = m.traj.slice(0.0, ran);
            self.done.push((m.arm, part));
        }
        let t = self.cfg.tool_time_ms;
        // Every tool starts opening at once; the hands are then read back open, one after
        // the other but within the same tool time, before any arm moves.
        let by = now.offset_secs(f64::from(t) * 1e-3 + self.cfg.settle_s);
        let mut ops = VecDeque::from(vec![
            Op::Opened(Tool::Fingers, by),
            Op::Opened(Tool::Jaw, by),
        ]);
        for tool in [Tool::Wrist, Tool::Fingers, Tool::Jaw] {
            out.push(Action::MoveTool {
                tool,
                deg: 0.0,
                time_ms: t,
            });
        }
        // Unwinding runs through the same machinery: each undo is a reversed move.
        let done: Vec<(ArmId, Trajectory)> = self.done.drain(..).collect();
        let home = ArmId::ALL.map(|a| {
            let p = self.plan.arm(a);
            p.phase(Phase::Home)
                .map_or(self.start[a as usize], Trajectory::last)
        });
        for (arm, traj) in unwinding(self.start, home, &done) {
            ops.push_back(Op::Undo(arm, traj));
        }
        self.ops = ops;
        self.state = State::Next;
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
        for (arm, t) in &self.done {
            if let Some((_, end)) = t.points.last() {
                q[*arm as usize] = *end;
            }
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
                while m.next < m.traj.points.len() {
                    let t_prev = m.traj.points[m.next - 1].0;
                    let due = m.started.offset_secs(t_prev);
                    if now < due {
                        break;
                    }
                    // The first segment starts where the last step was verified; every later
                    // one waits for the arm to be read back at its starting waypoint.
                    if m.next > 1 && !m.at_waypoint {
                        if now > due.offset_secs(self.cfg.settle_s) {
                            let why = match self.unread.take() {
                                Some(e) => format!("{} move: {e}", m.arm.name()),
                                None => format!(
                                    "{} did not reach waypoint {} of {} within {:.1} s of its time",
                                    m.arm.name(),
                                    m.next - 1,
                                    m.traj.points.len() - 1,
                                    self.cfg.settle_s
                                ),
                            };
                            self.fail(why, now, out);
                            return;
                        }
                        if now >= m.next_poll {
                            out.push(Action::ReadArm(m.arm));
                            m.next_poll = now.offset_secs(WAYPOINT_POLL_S);
                        }
                        break;
                    }
                    // Late (a slow look, a busy bus, a servo that took its command late): the
                    // rest of the move is shifted by the delay, so no segment goes out before
                    // the one before it had its full time.
                    m.started = m.started.offset_secs(now.secs_since(due));
                    let (t, q) = m.traj.points[m.next];
                    out.push(Action::MoveArm {
                        arm: m.arm,
                        joints: q,
                        time_ms: ((t - t_prev) * 1e3).round().clamp(0.0, 30_000.0) as u16,
                    });
                    m.next += 1;
                    m.at_waypoint = false;
                    m.next_poll = now;
                }
                let end = m.started.offset_secs(m.traj.duration_s());
                if m.next >= m.traj.points.len() && now >= end {
                    if self.ending.is_none() {
                        self.done.push((m.arm, m.traj.clone()));
                    }
                    out.push(Action::ReadArm(m.arm));
                    self.state = State::VerifyArm {
                        arm: m.arm,
                        goal: m.traj.last(),
                        deadline: end.offset_secs(self.cfg.settle_s),
                        next_poll: now.offset_secs(POLL_S),
                    };
                } else {
                    self.state = State::Moving(m);
                }
            }
            State::VerifyArm {
                arm,
                goal,
                deadline,
                next_poll,
            } => {
                if now >= next_poll {
                    out.push(Action::ReadArm(arm));
                    self.state = State::VerifyArm {
                        arm,
                        goal,
                        deadline,
                        next_poll: now.offset_secs(POLL_S),
                    };
                }
                if now >= deadline {
                    if let Some(e) = self.unread.take() {
                        self.fail(format!("{} move: {e}", arm.name()), now, out);
                        return;
                    }
                }
                if now > deadline.offset_secs(2.0 * POLL_S + 1.0) {
                    // No read-back at all: the runner is not answering.
                    self.fail(format!("{} read-back never came", arm.name()), now, out);
                }
            }
            State::VerifyTool {
                tool,
                accept,
                deadline,
                next_poll,
            } => {
                if now >= next_poll {
                    out.push(Action::ReadTool(tool));
                    self.state = State::VerifyTool {
                        tool,
                        accept,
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
            State::Correcting(_, deadline) => {
                if now >= deadline {
                    self.fail("correction: no answer".into(), now, out);
                }
            }
        }
    }

    fn start_motion(&mut self, arm: ArmId, traj: Option<Trajectory>, now: Timestamp) {
        self.state = match traj {
            Some(traj) if traj.points.len() > 1 => State::Moving(Motion {
                arm,
                traj,
                started: now,
                next: 1,
                at_waypoint: false,
                next_poll: now,
            }),
            // Nothing to move (a phase this arm has not, or a zero-length undo).
            _ => State::Next,
        };
    }

    fn start_next(&mut self, now: Timestamp, out: &mut Vec<Action>) {
        self.unread = None;
        let Some(op) = self.ops.pop_front() else {
            self.finish();
            return;
        };
        self.log.push((now, op.name()));
        match op {
            Op::Arm(arm, phase) => {
                let traj = self.trajectory(arm, phase);
                self.start_motion(arm, traj, now);
            }
            Op::Undo(arm, traj) => self.start_motion(arm, Some(traj), now),
            Op::Tool { tool, deg, closing } => {
                let t = self.cfg.tool_time_ms;
                out.push(Action::MoveTool {
                    tool,
                    deg,
                    time_ms: t,
                });
                let tol = self.cfg.tool_tolerance_deg;
                let accept = if closing {
                    (deg * self.cfg.close_accept, deg + tol)
                } else {
                    (deg - tol, deg + tol)
                };
                let end = now.offset_secs(f64::from(t) * 1e-3);
                self.state = State::VerifyTool {
                    tool,
                    accept,
                    deadline: end.offset_secs(self.cfg.settle_s),
                    next_poll: end,
                };
            }
            Op::Opened(tool, deadline) => {
                let tol = self.cfg.tool_tolerance_deg;
                self.state = State::VerifyTool {
                    tool,
                    accept: (-tol, tol),
                    deadline,
                    next_poll: now,
                };
            }
            Op::Wait(s) => self.state = State::Waiting(now.offset_secs(s)),
            Op::Correct(arm) => {
                out.push(Action::Correct {
                    arm,
                    plan: Box::new(self.plan.clone()),
                    standing: self.standing(),
                });
                self.state = State::Correcting(arm, now.offset_secs(1.0));
            }
        }
    }
}
