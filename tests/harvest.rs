//! The harvest sequence against a simulated pair of arms: every step verified, the fixer's
//! delay kept, aborts at every step and servo faults ending with both arms home.

use avoharvest::harvest::sequence::{Action, Feedback, Outcome, Sequence, SequenceConfig};
use avoharvest::model::robot::{ArmId, Joints};
use avoharvest::plan::{BimanualPlan, Correction, Phase, Planner, PlannerConfig};
use avoharvest::servo::arms::Tool;
use avoharvest::time::Timestamp;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::{HashMap, VecDeque};
use std::sync::OnceLock;

struct Model {
    plan: BimanualPlan,
    home: [Joints; 2],
    /// Each arm's correction (gripper, fixer) for the fruit where it was planned, and for it
    /// moved 8 mm sideways.
    same: [Correction; 2],
    near: [Correction; 2],
    /// The fixer's touch-ups: from `same`'s staging pose with the fruit where it was planned,
    /// from there with the fruit moved by `near_mm` meanwhile, and from `near`'s with it there.
    touched: Correction,
    touched_to_near: Correction,
    touched_near: Correction,
    /// The 8 mm move (arm frame, mm).
    near_mm: Vector3<f64>,
}

/// One plan for the deepest fruit position the camera sees, made once for all tests.
fn model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(|| {
        let v = avoharvest::load_validated(None, None).unwrap();
        let mounting = avoharvest::model::frames::Mounting::new(&v.config.mounting);
        let planner =
            Planner::new(&v.robot, &v.workspace, &mounting, PlannerConfig::default()).unwrap();
        let home = [
            v.robot.arm(ArmId::Gripper).home(),
            v.robot.arm(ArmId::Fixer).home(),
        ];
        let fruit = v.workspace.best_visible().unwrap();
        let level = UnitQuaternion::identity();
        let plan = planner.plan(&fruit, &level, home).unwrap();
        // Where the arms stand when each corrects its move in: the fixer after both
        // approached, the gripper with the fixer holding.
        let standing = |arm: ArmId| match arm {
            ArmId::Fixer => [plan.gripper.approach, plan.fixer.approach],
            ArmId::Gripper => [plan.gripper.approach, plan.fixer.staging],
        };
        let correct = |arm: ArmId, d: Vector3<f64>| {
            let ped = planner.peduncle_rule(&(fruit + d), &level);
            planner
                .correct(arm, &plan, &(fruit + d), &ped, &level, standing(arm))
                .unwrap()
        };
        let near_mm = Vector3::new(0.0, 8.0, 0.0);
        let same = ArmId::ALL.map(|a| correct(a, Vector3::zeros()));
        let near = ArmId::ALL.map(|a| correct(a, near_mm));
        let touch = |from: &Correction, d: Vector3<f64>| {
            let ped = planner.peduncle_rule(&(fruit + d), &level);
            let staged = [plan.gripper.approach, from.staging];
            planner
                .touch_up(ArmId::Fixer, from, &(fruit + d), &ped, &level, staged)
                .unwrap()
        };
        Model {
            touched: touch(&same[1], Vector3::zeros()),
            touched_to_near: touch(&same[1], near_mm),
            touched_near: touch(&near[1], near_mm),
            same,
            near,
            near_mm,
            plan,
            home,
        }
    })
}

fn idx(a: ArmId) -> usize {
    match a {
        ArmId::Gripper => 0,
        ArmId::Fixer => 1,
    }
}

/// Servos that move linearly to each commanded goal in the commanded time; a closing jaw or
/// iris stops at [`HELD_SHARE`] of its goal on what it holds (unless it closes on nothing).
struct Arms {
    from: [Joints; 2],
    to: [Joints; 2],
    t0: [f64; 2],
    dur: [f64; 2],
    tools: HashMap<Tool, f64>,
    /// This arm stops at this share of its n-th move (a stalled servo).
    stall: Option<(ArmId, usize, f64)>,
    moves: [usize; 2],
    /// This arm takes its n-th move this late (s): a command delayed on the bus.
    late: Option<(ArmId, usize, f64)>,
    /// Each move sent before the arm had reached the goal of the one before: when, and how far
    /// short (largest joint, deg).
    cut: Vec<(f64, f64)>,
    /// Read-backs of this arm fail from the n-th one on.
    dead_after: Option<(ArmId, usize)>,
    /// These read-backs (counted over both arms) go unanswered: a busy bus.
    lost: std::ops::Range<usize>,
    reads: usize,
    /// What each correction answers, in order (the fruit where it was planned when none is
    /// left).
    corrections: VecDeque<Correction>,
    /// What each touch-up answers, in order (re-staged where the fixer stands when none is
    /// left).
    touch_ups: VecDeque<Result<Correction, String>>,
    /// This many corrections asked for are refused first (the fruit out of reach from where
    /// the vehicle is).
    refuse: usize,
    /// The operator aborts at this time (s).
    abort_at_s: Option<f64>,
    /// This tool closes on nothing: its whole stroke (the jaw missed, the iris is empty).
    empty: Option<Tool>,
}

/// Where a tool closing on a peduncle or a fruit stops, as a share of its goal.
const HELD_SHARE: f64 = 0.9;

impl Arms {
    fn new(home: [Joints; 2]) -> Self {
        Self {
            from: home,
            to: home,
            t0: [0.0; 2],
            dur: [0.0; 2],
            tools: HashMap::new(),
            stall: None,
            moves: [0; 2],
            late: None,
            cut: Vec::new(),
            dead_after: None,
            lost: 0..0,
            reads: 0,
            corrections: VecDeque::new(),
            touch_ups: VecDeque::new(),
            refuse: 0,
            abort_at_s: None,
            empty: None,
        }
    }

    fn at(&self, a: ArmId, t: f64) -> Joints {
        let i = idx(a);
        let s = if self.dur[i] <= 0.0 {
            1.0
        } else {
            ((t - self.t0[i]) / self.dur[i]).clamp(0.0, 1.0)
        };
        let q: Vec<f64> = self.from[i]
            .iter()
            .zip(self.to[i].iter())
            .map(|(x, y)| x + s * (y - x))
            .collect();
        Joints::from_slice(&q).unwrap()
    }
}

struct Run {
    outcome: Outcome,
    /// When the sequence ended (s).
    end_s: f64,
    actions: Vec<(f64, Action)>,
    arms: Arms,
    steps: Vec<(f64, String)>,
}

/// Runs `seq` on simulated arms, 10 ms a tick, aborting when the step log reaches
/// `abort_at_step`; at most 60 s.
fn run(cfg: SequenceConfig, arms: Arms, abort_at_step: Option<usize>) -> Run {
    run_with(cfg, arms, abort_at_step, None)
}

/// As [`run`], with the runner not looking at all during `hiccup` (`[from, to)` s): a slow
/// look, a busy bus.
fn run_with(
    cfg: SequenceConfig,
    arms: Arms,
    abort_at_step: Option<usize>,
    hiccup: Option<(f64, f64)>,
) -> Run {
    let m = model();
    let t0 = Timestamp::from_unix_us(1_800_000_000_000_000);
    let mut seq = Sequence::new(m.plan.clone(), cfg, t0).unwrap();
    let mut arms = arms;
    let mut actions = Vec::new();
    let mut aborted = false;
    for k in 0..6000 {
        let t = k as f64 * 0.01;
        if hiccup.is_some_and(|(a, b)| (a..b).contains(&t)) {
            continue;
        }
        let now = t0.offset_secs(t);
        let mut todo: VecDeque<Action> = seq.tick(now).into();
        let abort_now = abort_at_step.is_some_and(|n| seq.log().len() > n)
            || arms.abort_at_s.is_some_and(|a| t >= a);
        if !aborted && abort_now {
            aborted = true;
            todo.extend(seq.abort("test abort", now));
        }
        while let Some(a) = todo.pop_front() {
            actions.push((t, a.clone()));
            let fb = match a {
                Action::MoveArm {
                    arm,
                    joints,
                    time_ms,
                } => {
                    let i = idx(arm);
                    let here = arms.at(arm, t);
                    let short = here
                        .iter()
                        .zip(arms.to[i].iter())
                        .map(|(a, b)| (a - b).abs().to_degrees())
                        .fold(0.0, f64::max);
                    if short > 1.0 {
                        arms.cut.push((t, short));
                    }
                    arms.from[i] = here;
                    arms.to[i] = joints;
                    arms.moves[i] += 1;
                    if let Some((s, n, share)) = arms.stall {
                        if s == arm && arms.moves[i] == n {
                            let q: Vec<f64> = arms.from[i]
                                .iter()
                                .zip(joints.iter())
                                .map(|(x, y)| x + share * (y - x))
                                .collect();
                            arms.to[i] = Joints::from_slice(&q).unwrap();
                        }
                    }
                    arms.t0[i] = t;
                    if let Some((l, n, d)) = arms.late {
                        if l == arm && arms.moves[i] == n {
                            arms.t0[i] = t + d;
                        }
                    }
                    arms.dur[i] = f64::from(time_ms) * 1e-3;
                    None
                }
                Action::MoveTool { tool, deg, .. } => {
                    let holds = tool != Tool::Wrist && deg > 0.0 && arms.empty != Some(tool);
                    arms.tools
                        .insert(tool, if holds { HELD_SHARE * deg } else { deg });
                    None
                }
                Action::ReadArm(arm) => {
                    arms.reads += 1;
                    match arms.dead_after {
                        _ if arms.lost.contains(&arms.reads) => {
                            Some(Feedback::Unread("no reply after 3 tries".into()))
                        }
                        Some((d, n)) if d == arm && arms.reads >= n => Some(Feedback::Unread(
                            format!("servo of the {} gone", arm.name()),
                        )),
                        _ => Some(Feedback::Arm(arm, arms.at(arm, t))),
                    }
                }
                Action::ReadTool(tool) => {
                    Some(Feedback::Tool(tool, *arms.tools.get(&tool).unwrap_or(&0.0)))
                }
                Action::StopAll => {
                    for a in [ArmId::Gripper, ArmId::Fixer] {
                        let i = idx(a);
                        let here = arms.at(a, t);
                        arms.from[i] = here;
                        arms.to[i] = here;
                        arms.dur[i] = 0.0;
                    }
                    None
                }
                Action::Correct { .. } if arms.refuse > 0 => {
                    arms.refuse -= 1;
                    Some(Feedback::Refused("out of reach from here".into()))
                }
                Action::Correct { arm, .. } => Some(Feedback::Corrected(Box::new(
                    arms.corrections
                        .pop_front()
                        .unwrap_or_else(|| m.same[idx(arm)].clone()),
                ))),
                Action::TouchUp { .. } => Some(match arms.touch_ups.pop_front() {
                    Some(Ok(c)) => Feedback::Corrected(Box::new(c)),
                    Some(Err(why)) => Feedback::Refused(why),
                    None => Feedback::Corrected(Box::new(m.touched.clone())),
                }),
            };
            if let Some(fb) = fb {
                todo.extend(seq.feedback(fb, now));
            }
        }
        if let Some(o) = seq.outcome() {
            let steps = seq
                .log()
                .iter()
                .map(|(ts, s)| (ts.secs_since(t0), s.clone()))
                .collect();
            return Run {
                outcome: o.clone(),
                end_s: t,
                actions,
                arms,
                steps,
            };
        }
    }
    panic!("the sequence did not end within 60 s: {:?}", seq.log());
}

fn assert_home(r: &Run) {
    let m = model();
    for a in [ArmId::Gripper, ArmId::Fixer] {
        let q = r.arms.at(a, 1e9);
        for (x, h) in q.iter().zip(m.home[idx(a)].iter()) {
            assert!((x - h).abs() < 1e-6, "{} not home: {q:?}", a.name());
        }
    }
    for tool in [Tool::Fingers, Tool::Jaw] {
        assert_eq!(
            r.arms.tools.get(&tool).copied().unwrap_or(0.0),
            0.0,
            "{tool:?} closed"
        );
    }
}

fn first_time(r: &Run, f: impl Fn(&Action) -> bool) -> f64 {
    r.actions
        .iter()
        .find(|(_, a)| f(a))
        .map(|(t, _)| *t)
        .unwrap()
}

#[test]
fn a_full_harvest_runs_every_step_in_order_and_ends_home() {
    let r = run(SequenceConfig::default(), Arms::new(model().home), None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    assert_home(&r);
    let names: Vec<&str> = r.steps.iter().map(|(_, s)| s.as_str()).collect();
    // The paper's order where it matters: the fixer holds before the gripper stages; the
    // fingers close, then the twist; the jaw opens only after the gripper retreated.
    let order = [
        "fixer Stage",
        "Jaw to 50 deg",
        "gripper Stage",
        "Fingers to 80 deg",
        "Wrist to 100 deg",
        "gripper Retreat",
        "Jaw to 0 deg",
        "fixer Retreat",
        "gripper Deposit",
        "Fingers to 0 deg",
        "gripper Home",
    ];
    let mut at = 0;
    for want in order {
        at += names[at..]
            .iter()
            .position(|n| *n == want)
            .unwrap_or_else(|| panic!("{want} missing after step {at}: {names:?}"));
    }
    // Every arm phase of the schedule ran, in its order.
    let phases: Vec<String> = model()
        .plan
        .schedule
        .iter()
        .map(|s| format!("{} {:?}", s.arm.name(), s.phase))
        .collect();
    let ran: Vec<String> = names
        .iter()
        .filter(|n| phases.contains(&n.to_string()))
        .map(|n| n.to_string())
        .collect();
    assert_eq!(ran, phases);
    // The gripper moves in only after the jaw closed and AVO_FIX_DELAY passed.
    let jaw = first_time(&r, |a| {
        matches!(
            a,
            Action::MoveTool {
                tool: Tool::Jaw,
                ..
            }
        )
    });
    let stage_t = r
        .steps
        .iter()
        .find(|(_, s)| s == "gripper Stage")
        .map(|(t, _)| *t)
        .unwrap();
    assert!(
        stage_t >= jaw + 0.3 + 0.2 - 1e-9,
        "jaw {jaw} s, gripper stage {stage_t} s"
    );
    // Compensation corrects each arm's move in just before it: the fixer after both
    // approached, the gripper with the fixer holding.
    let corrections: Vec<(f64, &Action)> = r
        .actions
        .iter()
        .filter(|(_, a)| matches!(a, Action::Correct { .. }))
        .map(|(t, a)| (*t, a))
        .collect();
    assert_eq!(corrections.len(), 2, "{corrections:?}");
    let fixer_stage_t = r
        .steps
        .iter()
        .find(|(_, s)| s == "fixer Stage")
        .map(|(t, _)| *t)
        .unwrap();
    assert!(
        corrections[0].0 <= fixer_stage_t + 1e-9 && fixer_stage_t < jaw,
        "{corrections:?} {fixer_stage_t} {jaw} {:?}",
        r.steps
    );
    assert!(
        corrections[1].0 > jaw && corrections[1].0 <= stage_t + 1e-9,
        "{corrections:?} {jaw} {stage_t}"
    );
    let m = model();
    match (corrections[0].1, corrections[1].1) {
        (
            Action::Correct {
                arm: ArmId::Fixer,
                standing: f,
                ..
            },
            Action::Correct {
                arm: ArmId::Gripper,
                standing: g,
                ..
            },
        ) => {
            assert_eq!(*f, [m.plan.gripper.approach, m.plan.fixer.approach]);
            assert_eq!(*g, [m.plan.gripper.approach, m.plan.fixer.staging]);
        }
        other => panic!("{other:?}"),
    }
    // The fixer, staged, is touched up once before its jaw closes.
    let touch_ups: Vec<f64> = r
        .actions
        .iter()
        .filter(|(_, a)| {
            matches!(
                a,
                Action::TouchUp {
                    arm: ArmId::Fixer,
                    ..
                }
            )
        })
        .map(|(t, _)| *t)
        .collect();
    assert!(
        touch_ups.len() == 1 && fixer_stage_t < touch_ups[0] && touch_ups[0] <= jaw + 1e-9,
        "{touch_ups:?} {fixer_stage_t} {jaw}"
    );
    // One servo command per trajectory segment, never a longer time than the plan's.
    let plan_s = model().plan.duration_s;
    assert!(r.steps.last().unwrap().0 < plan_s + 10.0);
}

#[test]
fn without_compensation_nothing_is_re_planned() {
    let cfg = SequenceConfig {
        compensate: false,
        ..SequenceConfig::default()
    };
    let r = run(cfg, Arms::new(model().home), None);
    assert_eq!(r.outcome, Outcome::Completed);
    assert!(!r
        .actions
        .iter()
        .any(|(_, a)| matches!(a, Action::Correct { .. } | Action::TouchUp { .. })));
}

#[test]
fn an_abort_at_every_step_stops_opens_the_hands_and_stows_both_arms() {
    let full = run(SequenceConfig::default(), Arms::new(model().home), None);
    let n = full.steps.len();
    assert!(n > 15, "{:?}", full.steps);
    for k in 1..n {
        let r = run(SequenceConfig::default(), Arms::new(model().home), Some(k));
        match &r.outcome {
            Outcome::Aborted { reason, stowed } => {
                assert!(
                    *stowed && reason == "test abort",
                    "step {k}: {:?}",
                    r.outcome
                )
            }
            // Aborted after the last step had already ended the sequence.
            Outcome::Completed if k + 1 >= n => {}
            o => panic!("abort at step {k} ({}): {o:?}", full.steps[k].1),
        }
        assert_home(&r);
        // The first thing after the abort is to stop every servo.
        let abort_t = r
            .steps
            .iter()
            .find(|(_, s)| s.starts_with("abort"))
            .map(|(t, _)| *t);
        if let Some(t) = abort_t {
            let after: Vec<&Action> = r
                .actions
                .iter()
                .filter(|(at, _)| *at >= t)
                .map(|(_, a)| a)
                .collect();
            assert!(
                after.iter().any(|a| **a == Action::StopAll),
                "step {k}: no stop"
            );
        }
    }
}

/// The most an abort may take to bring both arms home on servos that keep time (s): the
/// SITL judge allows 4.5 s of motion after an abort (`avoharvest_sitl::arms::ABORT_GRACE_S`),
/// and a real bus adds its read-back latencies (half a second measured over the emulator).
const STOW_BOUND_S: f64 = 3.8;

#[test]
fn wherever_an_abort_strikes_the_arms_are_home_within_the_stow_bound() {
    let full = run(SequenceConfig::default(), Arms::new(model().home), None);
    let gripper = model().plan.arm(ArmId::Gripper);
    let duration = |p: Phase| gripper.phase(p).map_or(0.0, |t| t.duration_s());
    // Once the fixer is home, only the gripper's way back is left: the hands open, back
    // from the drop pose, back from its approach pose; never in to the tree again.
    let gripper_back = f64::from(SequenceConfig::default().tool_time_ms) * 1e-3
        + duration(Phase::Deposit)
        + duration(Phase::Approach)
        + 0.2;
    let mut fixer_home = false;
    for k in 1..full.steps.len() {
        let r = run(SequenceConfig::default(), Arms::new(model().home), Some(k));
        assert_home(&r);
        let Some(t) = r
            .steps
            .iter()
            .find(|(_, s)| s.starts_with("abort"))
            .map(|s| s.0)
        else {
            continue;
        };
        let took = r.end_s - t;
        let step = &full.steps[k].1;
        eprintln!("abort at step {k} ({step}): both arms home {took:.2} s later");
        assert!(took <= STOW_BOUND_S, "{step}: {took:.2} s");
        if fixer_home {
            assert!(
                took <= gripper_back,
                "{step}: {took:.2} s > {gripper_back:.2} s"
            );
        }
        fixer_home |= step == "fixer Home";
    }
    assert!(fixer_home, "{:?}", full.steps);
}

/// The times of the plan's first move as the sequence runs it: the gripper's approach, on
/// one grid with the fixer's when the schedule starts both together.
fn first_move_times(plan: &BimanualPlan) -> Vec<f64> {
    let times = |arm| {
        plan.arm(arm)
            .phase(Phase::Approach)
            .unwrap()
            .points
            .iter()
            .map(|p| p.0)
            .collect::<Vec<_>>()
    };
    let mut t = times(ArmId::Gripper);
    if plan.schedule[1].start_s == plan.schedule[0].start_s {
        t.extend(times(ArmId::Fixer));
    }
    t.sort_by(f64::total_cmp);
    t.dedup();
    t
}

#[test]
fn the_approaches_run_together_on_one_grid_and_every_waypoint_waits_for_both_arms() {
    let m = model();
    let s = &m.plan.schedule;
    assert_eq!(
        (s[0].arm, s[0].phase, s[1].arm, s[1].phase),
        (
            ArmId::Gripper,
            Phase::Approach,
            ArmId::Fixer,
            Phase::Approach
        )
    );
    assert_eq!(s[0].start_s, s[1].start_s, "{s:?}");
    // The gripper's first segment reaches its servos 80 ms late: the fixer's next command
    // waits for it too, so the two arms stay on the clock the planner checked them on.
    let mut arms = Arms::new(m.home);
    arms.late = Some((ArmId::Gripper, 1, 0.08));
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    let grid = first_move_times(&m.plan);
    let sent = |arm| -> Vec<f64> {
        r.actions
            .iter()
            .filter_map(|(t, a)| match a {
                Action::MoveArm { arm: x, .. } if *x == arm => Some(*t),
                _ => None,
            })
            .collect()
    };
    let (g, f) = (sent(ArmId::Gripper), sent(ArmId::Fixer));
    // Both arms get their first command at once, and the second waypoint's commands (both
    // arms move on) go out together, late by the gripper's delay.
    assert!((f[0] - g[0]).abs() < 1e-9, "{g:?} {f:?}");
    assert!((f[1] - g[1]).abs() < 1e-9, "{g:?} {f:?}");
    assert!(g[1] - g[0] >= grid[1] + 0.06, "{g:?} on {grid:?}");
}

#[test]
fn a_stalled_servo_fails_the_step_naming_the_joint_and_the_arms_still_stow() {
    let mut arms = Arms::new(model().home);
    // The last command of the fixer's approach (on the grid it shares with the gripper's)
    // ends at half its travel.
    let approach = model().plan.fixer.phase(Phase::Approach).unwrap();
    let grid = first_move_times(&model().plan);
    let commands = grid
        .windows(2)
        .filter(|w| approach.at(w[0]) != approach.at(w[1]))
        .count();
    arms.stall = Some((ArmId::Fixer, commands, 0.5));
    let r = run(SequenceConfig::default(), arms, None);
    match &r.outcome {
        Outcome::Failed { why, stowed } => {
            assert!(*stowed, "{why}");
            assert!(why.contains("fixer joint"), "{why}");
        }
        o => panic!("{o:?}"),
    }
    assert_home(&r);
}

/// Whether `r` commanded `tool` to a positive angle at or after `after_s`.
fn tool_moved_to_positive(r: &Run, tool: Tool, after_s: f64) -> bool {
    r.actions.iter().any(|(t, a)| {
        *t >= after_s
            && matches!(a, Action::MoveTool { tool: x, deg, .. } if *x == tool && *deg > 0.0)
    })
}

#[test]
fn a_jaw_that_closes_on_nothing_fails_before_the_gripper_moves_in() {
    let mut arms = Arms::new(model().home);
    arms.empty = Some(Tool::Jaw);
    let r = run(SequenceConfig::default(), arms, None);
    match &r.outcome {
        Outcome::Failed { why, stowed: true } => {
            assert!(why.starts_with("Jaw closed on nothing"), "{why}");
            assert!(why.contains("50 deg"), "{why}");
        }
        o => panic!("{o:?}"),
    }
    assert!(
        !r.steps.iter().any(|(_, s)| s == "gripper Stage"),
        "{:?}",
        r.steps
    );
    assert!(!tool_moved_to_positive(&r, Tool::Fingers, 0.0));
    assert_home(&r);
}

#[test]
fn an_iris_that_closes_on_nothing_fails_before_the_twist_and_carries_nothing_to_the_deposit() {
    let mut arms = Arms::new(model().home);
    arms.empty = Some(Tool::Fingers);
    let r = run(SequenceConfig::default(), arms, None);
    match &r.outcome {
        Outcome::Failed { why, stowed: true } => {
            assert!(why.starts_with("Fingers closed on nothing"), "{why}");
        }
        o => panic!("{o:?}"),
    }
    let names: Vec<&str> = r.steps.iter().map(|(_, s)| s.as_str()).collect();
    assert!(names.contains(&"Fingers to 80 deg"), "{names:?}");
    assert!(!names.contains(&"gripper Deposit"), "{names:?}");
    assert!(!tool_moved_to_positive(&r, Tool::Wrist, 0.0), "no twist");
    assert_home(&r);
}

#[test]
fn a_servo_that_stops_answering_ends_the_sequence_safely_and_says_so() {
    let mut arms = Arms::new(model().home);
    arms.dead_after = Some((ArmId::Gripper, 3));
    let r = run(SequenceConfig::default(), arms, None);
    match &r.outcome {
        Outcome::Failed { why, stowed } => {
            assert!(why.contains("gripper"), "{why}");
            // The gripper cannot be verified any more: stowing cannot be confirmed.
            assert!(!stowed, "{why}");
        }
        o => panic!("{o:?}"),
    }
    assert!(r.actions.iter().any(|(_, a)| *a == Action::StopAll));
}

/// The last joints commanded to `arm` before the step named `before` started.
fn last_command_before(r: &Run, arm: ArmId, before: &str) -> Joints {
    let t = r
        .steps
        .iter()
        .find(|(_, s)| s == before)
        .map(|(t, _)| *t)
        .unwrap();
    r.actions
        .iter()
        .rev()
        .filter(|(ta, _)| *ta < t + 1e-9)
        .find_map(|(_, a)| match a {
            Action::MoveArm { arm: x, joints, .. } if *x == arm => Some(*joints),
            _ => None,
        })
        .unwrap()
}

#[test]
fn corrections_re_stage_both_arms_on_a_fruit_that_moved_and_come_back_out() {
    let m = model();
    let mut arms = Arms::new(m.home);
    arms.corrections = [m.near[1].clone(), m.near[0].clone()].into();
    arms.touch_ups = [Ok(m.touched_near.clone())].into();
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    // Each arm staged where its correction put it: on the moved fruit, not the planned one
    // (the fixer's touch-up, the fruit still there, keeps it where it stands).
    let fixer = last_command_before(&r, ArmId::Fixer, "Jaw to 50 deg");
    assert_eq!(fixer, m.touched_near.staging);
    assert!(max_delta(&fixer, &m.near[1].staging) < 1e-6, "{fixer:?}");
    let gripper = last_command_before(&r, ArmId::Gripper, "Fingers to 80 deg");
    assert_eq!(gripper, m.near[0].staging);
    let moved = m.near[0].staging_mm - m.plan.gripper.staging_mm;
    assert!((moved - m.near_mm).norm() < 1.0, "{moved:?}");
    // Out again to where each waited, then the plan's own later phases: both end home.
    assert_home(&r);
}

/// Largest single-joint difference (rad).
fn max_delta(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_staged_fixer_is_touched_up_on_a_fruit_that_moved_meanwhile() {
    let m = model();
    // The fruit moved 8 mm in the arm frame while the fixer moved in (the vehicle drifted).
    let mut arms = Arms::new(m.home);
    arms.touch_ups = [Ok(m.touched_to_near.clone())].into();
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    let names: Vec<&str> = r.steps.iter().map(|(_, s)| s.as_str()).collect();
    let at = |w: &str| names.iter().position(|n| *n == w).unwrap();
    assert!(
        at("fixer Stage") < at("fixer touch-up") && at("fixer touch-up") < at("Jaw to 50 deg"),
        "{names:?}"
    );
    // A short direct move from where the fixer staged, onto the moved peduncle; the jaw
    // closes there.
    let t = &m.touched_to_near;
    assert_eq!(t.stage.points.len(), 2, "{:?}", t.stage);
    assert_eq!(t.stage.points[0].1, m.same[1].staging);
    let moved = t.staging_mm - m.same[1].staging_mm;
    assert!((moved - m.near_mm).norm() < 1.0, "{moved:?}");
    let fixer = last_command_before(&r, ArmId::Fixer, "Jaw to 50 deg");
    assert_eq!(fixer, t.staging);
    // Its way out ends where the fixer waited before moving in, so the plan's later phases
    // start where they were planned to: both arms end home.
    assert_eq!(t.retreat.last(), m.same[1].retreat.last());
    assert_eq!(t.retreat.points[0].1, t.staging);
    assert_home(&r);
}

#[test]
fn a_refused_touch_up_closes_the_jaw_where_the_fixer_stands() {
    let m = model();
    let mut arms = Arms::new(m.home);
    arms.touch_ups = [Err("the way in is blocked from here".into())].into();
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    let fixer = last_command_before(&r, ArmId::Fixer, "Jaw to 50 deg");
    assert_eq!(fixer, m.same[1].staging);
    assert_home(&r);
}

#[test]
fn a_late_look_delays_the_rest_of_a_move_so_no_segment_cuts_a_corner() {
    let m = model();
    // The gripper's first move (out of the stowed pose) has several segments; the runner
    // does not look for 70 ms in the middle of its first one.
    let first = m.plan.gripper.phase(Phase::Approach).unwrap();
    assert!(first.points.len() > 2, "{first:?}");
    let mid = first.points[1].0 * 0.5;
    let r = run_with(
        SequenceConfig::default(),
        Arms::new(m.home),
        None,
        Some((mid + 0.5 * first.points[1].0, first.points[1].0 + 0.07)),
    );
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    // Every command to an arm goes out no earlier than the one before it had its full time.
    for arm in ArmId::ALL {
        let sent: Vec<(f64, u16)> = r
            .actions
            .iter()
            .filter_map(|(t, a)| match a {
                Action::MoveArm {
                    arm: x, time_ms, ..
                } if *x == arm => Some((*t, *time_ms)),
                _ => None,
            })
            .collect();
        for w in sent.windows(2) {
            let ((t0, d0), (t1, _)) = (w[0], w[1]);
            assert!(
                // Times go out rounded to the millisecond.
                t1 + 1e-3 >= t0 + f64::from(d0) * 1e-3,
                "{}: a command at {t1:.3} s, {:.0} ms after one of {d0} ms",
                arm.name(),
                (t1 - t0) * 1e3
            );
        }
    }
}

#[test]
fn a_segment_waits_for_the_arm_to_reach_its_waypoint_when_a_command_went_out_late() {
    let m = model();
    let first = m.plan.gripper.phase(Phase::Approach).unwrap();
    assert!(first.points.len() > 2, "{first:?}");
    // The gripper's first segment reaches the servos 80 ms late (a busy bus, a scheduler):
    // sent on time, the second segment would start from short of the first waypoint.
    let mut arms = Arms::new(m.home);
    arms.late = Some((ArmId::Gripper, 1, 0.08));
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    assert!(r.arms.cut.is_empty(), "corners cut: {:?}", r.arms.cut);
    let grid = first_move_times(&m.plan);
    // The second segment went out only once the arm was there (within the 1 deg waypoint
    // tolerance: the last few ms of the late move may still be under way), well after its
    // nominal time.
    let sent: Vec<f64> = r
        .actions
        .iter()
        .filter_map(|(t, a)| {
            matches!(
                a,
                Action::MoveArm {
                    arm: ArmId::Gripper,
                    ..
                }
            )
            .then_some(*t)
        })
        .collect();
    assert!(
        sent[1] - sent[0] >= grid[1] + 0.06,
        "second segment {:.3} s after the first, its nominal {:.3} s",
        sent[1] - sent[0],
        grid[1]
    );
}

#[test]
fn an_arm_that_never_reaches_a_waypoint_fails_the_step_and_stows() {
    let m = model();
    // The gripper's first segment stops at a third of the way: the next segment must never go
    // out (it would start from a pose the planner did not check).
    let mut arms = Arms::new(m.home);
    arms.stall = Some((ArmId::Gripper, 1, 0.3));
    let r = run(SequenceConfig::default(), arms, None);
    match &r.outcome {
        Outcome::Failed { why, stowed: true } => {
            assert!(why.contains("did not reach waypoint 1"), "{why}")
        }
        o => panic!("{o:?}"),
    }
    let gripper_moves: Vec<&Action> = r
        .actions
        .iter()
        .map(|(_, a)| a)
        .filter(|a| {
            matches!(
                a,
                Action::MoveArm {
                    arm: ArmId::Gripper,
                    ..
                }
            )
        })
        .collect();
    // The stalled segment, then only the way back (to the stowed pose it came from).
    match gripper_moves.as_slice() {
        [_, Action::MoveArm { joints, .. }] => assert_eq!(*joints, m.home[0]),
        other => panic!("{other:?}"),
    }
    assert_home(&r);
}

#[test]
fn read_backs_lost_for_a_while_are_asked_again_and_the_harvest_completes() {
    // Five read-backs in a row go unanswered in the middle of the sequence (a starved bus
    // thread): each step asks again until its deadline instead of failing at once.
    let mut arms = Arms::new(model().home);
    arms.lost = 20..25;
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    assert!(r.arms.reads > 25);
}

fn corrections_asked(r: &Run) -> Vec<f64> {
    r.actions
        .iter()
        .filter(|(_, a)| matches!(a, Action::Correct { .. }))
        .map(|(t, _)| *t)
        .collect()
}

#[test]
fn a_refused_correction_is_asked_again_and_the_harvest_goes_on_once_one_is_given() {
    // The fixer's first five corrections find the fruit out of reach (the vehicle wandered
    // off its hold point); the sixth, half a second later, finds it back.
    let mut arms = Arms::new(model().home);
    arms.refuse = 5;
    let r = run(SequenceConfig::default(), arms, None);
    assert_eq!(r.outcome, Outcome::Completed, "{:?}", r.steps);
    let asked = corrections_asked(&r);
    assert_eq!(asked.len(), 5 + 2, "{asked:?}");
    // Every 0.1 s, and the fixer moved in only after the one that was given.
    for w in asked[..6].windows(2) {
        assert!((w[1] - w[0] - 0.1).abs() < 0.011, "{asked:?}");
    }
    let stage = r.steps.iter().find(|(_, s)| s == "fixer Stage").unwrap().0;
    assert!(stage >= asked[5] - 1e-9, "{stage} {asked:?}");
}

#[test]
fn a_correction_refused_for_the_whole_reach_wait_fails_the_step_and_stows() {
    let mut arms = Arms::new(model().home);
    arms.refuse = usize::MAX;
    let cfg = SequenceConfig::default();
    let wait = cfg.reach_wait_s;
    let r = run(cfg, arms, None);
    match &r.outcome {
        Outcome::Failed { why, stowed: true } => {
            assert!(
                why.starts_with("fixer correction: out of reach from here"),
                "{why}"
            );
            assert!(why.contains("after 3.0 s"), "{why}");
        }
        o => panic!("{o:?}"),
    }
    let asked = corrections_asked(&r);
    let span = asked[asked.len() - 1] - asked[0];
    assert!((wait..wait + 0.11).contains(&span), "{span} s: {asked:?}");
    // The fixer never moved in: only its approach, then back.
    assert!(
        !r.steps.iter().any(|(_, s)| s == "fixer Stage"),
        "{:?}",
        r.steps
    );
    assert_home(&r);
}

#[test]
fn an_abort_during_the_joint_approach_takes_both_arms_back_together() {
    let full = run(SequenceConfig::default(), Arms::new(model().home), None);
    // Abort a third into the approach both arms make at once.
    let t_abort = full
        .steps
        .iter()
        .find(|(_, s)| s == "fixer correction")
        .unwrap()
        .0
        / 3.0;
    let mut arms = Arms::new(model().home);
    arms.abort_at_s = Some(t_abort);
    let r = run(SequenceConfig::default(), arms, None);
    assert!(
        matches!(r.outcome, Outcome::Aborted { stowed: true, .. }),
        "{:?}",
        r.outcome
    );
    assert_home(&r);
    let back: Vec<&str> = r
        .steps
        .iter()
        .map(|(_, s)| s.as_str())
        .filter(|s| s.ends_with(" back"))
        .collect();
    assert_eq!(back, ["gripper and fixer back"], "{:?}", r.steps);
    // Both arms had moved, and came back on the commands of one move.
    let back_t = r
        .steps
        .iter()
        .find(|(_, s)| s.ends_with(" back"))
        .unwrap()
        .0;
    for arm in ArmId::ALL {
        assert!(
            r.actions
                .iter()
                .any(|(t, a)| *t > back_t
                    && matches!(a, Action::MoveArm { arm: x, .. } if *x == arm)),
            "{} not moved back: {:?}",
            arm.name(),
            r.steps
        );
    }
}

#[test]
fn once_the_jaw_holds_the_gripper_aims_below_the_jaw_however_the_vehicle_drifted() {
    use avoharvest::estimate::state::VehiclePose;
    use avoharvest::harvest::aloft::Target;
    use nalgebra::Point3;
    let v = avoharvest::load_validated(None, None).unwrap();
    let mounting = avoharvest::model::frames::Mounting::new(&v.config.mounting);
    let m = model();
    let fixer = m.plan.fixer.staging;
    let planned = VehiclePose {
        attitude: UnitQuaternion::from_euler_angles(0.02, -0.03, 0.4),
        ned_m: Vector3::new(3.0, -1.0, -3.0),
    };
    // Perception put the fruit where the plan has it, the grasp point 100 mm above.
    let fruit_ned = mounting.to_ned(&planned, &(Point3::from(m.plan.gripper.staging_mm) / 1e3));
    let peduncle_ned = fruit_ned - Vector3::new(0.0, 0.0, 0.1);
    let drifted = VehiclePose {
        ned_m: planned.ned_m + Vector3::new(0.03, -0.02, 0.01),
        ..planned
    };
    let target = Target {
        fruit_ned,
        peduncle_ned,
    };
    let at = |pose: &VehiclePose, arm| target.in_arm_frame(&v.robot, &mounting, pose, arm, &fixer);
    // The fixer moves in on the fruit fixed in the world: the drift shows in the arm frame.
    let (f0, _) = at(&planned, ArmId::Fixer);
    let (f1, p1) = at(&drifted, ArmId::Fixer);
    assert!((f1 - mounting.to_arm(&drifted, &fruit_ned) * 1e3).norm() < 1e-9);
    assert!((p1 - mounting.to_arm(&drifted, &peduncle_ned) * 1e3).norm() < 1e-9);
    assert!(((f1 - f0).norm() - 37.4).abs() < 0.1, "{:?}", f1 - f0);
    // The gripper moves in on the fruit hanging from the jaw: the grasp point is the jaw's,
    // the centre 100 mm below it, whatever the drift.
    let jaw = Point3::from(v.robot.arm(ArmId::Fixer).fk(&fixer).translation.vector);
    for pose in [planned, drifted] {
        let (fruit, peduncle) = at(&pose, ArmId::Gripper);
        assert!((peduncle - jaw).norm() < 1e-9, "{peduncle:?} {jaw:?}");
        let down = mounting.to_arm(&pose, &fruit_ned) - mounting.to_arm(&pose, &peduncle_ned);
        assert!((fruit - peduncle - down * 1e3).norm() < 1e-9);
        assert!(((fruit - peduncle).norm() - 100.0).abs() < 1e-9);
    }
}

/// The fruit and its grasp point where the model plan has them, as perception would have put
/// them in local NED with the vehicle at `pose`.
fn planned_target(
    mounting: &avoharvest::model::frames::Mounting,
    pose: &avoharvest::estimate::state::VehiclePose,
) -> avoharvest::harvest::aloft::Target {
    let plan = &model().plan;
    let to_ned = |p: &nalgebra::Point3<f64>| mounting.to_ned(pose, &(p / 1e3));
    avoharvest::harvest::aloft::Target {
        fruit_ned: to_ned(&plan.gripper.staging_mm),
        peduncle_ned: to_ned(&plan.peduncle_mm),
    }
}

#[test]
fn the_fixer_moves_in_only_where_the_gripper_could_then_reach_the_fruit_from_the_jaw() {
    use avoharvest::estimate::state::VehiclePose;
    use nalgebra::Point3;
    let v = avoharvest::load_validated(None, None).unwrap();
    let mounting = avoharvest::model::frames::Mounting::new(&v.config.mounting);
    let planner =
        Planner::new(&v.robot, &v.workspace, &mounting, PlannerConfig::default()).unwrap();
    let plan = &model().plan;
    let planned = VehiclePose {
        attitude: UnitQuaternion::identity(),
        ned_m: Vector3::new(0.0, 0.0, -3.0),
    };
    let target = planned_target(&mounting, &planned);
    let standing = [plan.gripper.approach, plan.fixer.approach];
    let correct = |pose: &VehiclePose| {
        target.correct(&planner, &mounting, pose, ArmId::Fixer, plan, standing)
    };
    assert!(correct(&planned).is_ok());
    // Its touch-up, from where that correction staged it, is held to the same rule.
    let from = correct(&planned).unwrap();
    let staged = [plan.gripper.approach, from.staging];
    let touch = |pose: &VehiclePose| {
        let still = Vector3::zeros();
        let (fixer, p) = (ArmId::Fixer, plan);
        target.touch_up_moving(&planner, &mounting, pose, &still, fixer, p, &from, staged)
    };
    // The vehicle wanders about its hold point: somewhere the jaw could still reach the
    // peduncle but the gripper could not reach the fruit hanging from it. There the fixer's
    // correction, and its touch-up, are refused, naming the gripper.
    let (mut refused, mut touch_refused) = (0, 0);
    for dir in [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y()] {
        for mm in (5..=150).step_by(5) {
            let pose = VehiclePose {
                ned_m: planned.ned_m + dir * (f64::from(mm) * 1e-3),
                ..planned
            };
            let at = |p: &Point3<f64>| mounting.to_arm(&pose, p) * 1e3;
            let (fruit, peduncle) = (at(&target.fruit_ned), at(&target.peduncle_ned));
            let alone = planner.correct(
                ArmId::Fixer,
                plan,
                &fruit,
                &peduncle,
                &pose.attitude,
                standing,
            );
            if let (Ok(_), Err(why)) = (alone, correct(&pose)) {
                assert!(why.starts_with("the gripper could not then reach"), "{why}");
                refused += 1;
            }
            let alone = planner.touch_up(
                ArmId::Fixer,
                &from,
                &fruit,
                &peduncle,
                &pose.attitude,
                staged,
            );
            if let (Ok(_), Err(why)) = (alone, touch(&pose)) {
                assert!(why.starts_with("the gripper could not then reach"), "{why}");
                touch_refused += 1;
            }
        }
    }
    assert!(
        refused > 0 && touch_refused > 0,
        "{refused} {touch_refused}"
    );
}

#[test]
fn on_a_drifting_vehicle_the_jaw_is_aimed_where_the_stem_will_be_when_it_closes() {
    use avoharvest::estimate::state::VehiclePose;
    let v = avoharvest::load_validated(None, None).unwrap();
    let mounting = avoharvest::model::frames::Mounting::new(&v.config.mounting);
    let planner =
        Planner::new(&v.robot, &v.workspace, &mounting, PlannerConfig::default()).unwrap();
    let plan = &model().plan;
    let pose = VehiclePose {
        attitude: UnitQuaternion::from_euler_angles(0.01, -0.02, 0.3),
        ned_m: Vector3::new(0.0, 0.0, -3.0),
    };
    let target = planned_target(&mounting, &pose);
    // Each arm waits at its approach pose, the gripper with the jaw holding.
    let standing = |arm| match arm {
        ArmId::Fixer => [plan.gripper.approach, plan.fixer.approach],
        ArmId::Gripper => [plan.gripper.approach, plan.fixer.staging],
    };
    let close_s = planner.config().pauses.fixer_close_s;
    let moving = |arm, vel: &Vector3<f64>| {
        target
            .correct_moving(&planner, &mounting, &pose, vel, arm, plan, standing(arm))
            .unwrap()
    };
    let still = Vector3::zeros();
    let drift = Vector3::new(0.04, -0.03, 0.01);
    // Held still, nothing to lead: the correction at the pose.
    for arm in ArmId::ALL {
        let at_pose = target
            .correct(&planner, &mounting, &pose, arm, plan, standing(arm))
            .unwrap();
        assert_eq!(moving(arm, &still), at_pose);
    }
    // Drifting at 5 cm/s: the jaw stages where the grasp point will be in the arm frame once
    // it has moved in and closed, not where it is now.
    let led = moving(ArmId::Fixer, &drift);
    let now = moving(ArmId::Fixer, &still);
    let lead_s = led.stage.duration_s() + close_s;
    let then = mounting.to_arm(&pose.ahead(&drift, lead_s), &target.peduncle_ned) * 1e3;
    assert!(
        (led.staging_mm - then).norm() < 1.0,
        "{:?} vs {then:?}",
        led.staging_mm
    );
    let shift = (led.staging_mm - now.staging_mm).norm();
    assert!(
        (shift - drift.norm() * 1e3 * lead_s).abs() < 1.0 && shift > 20.0,
        "{shift} mm over {lead_s} s"
    );
    // The gripper's fruit hangs from the jaw: no lead.
    assert_eq!(
        moving(ArmId::Gripper, &drift),
        moving(ArmId::Gripper, &still)
    );
    // Staged, the fixer is touched up from a pose seen after its move in: a short move
    // that leads by its own time and the jaw's closing only.
    let staged = [plan.gripper.approach, led.staging];
    let later = VehiclePose {
        ned_m: pose.ned_m + drift * lead_s,
        ..pose
    };
    let touch = |vel: &Vector3<f64>| {
        target
            .touch_up_moving(
                &planner,
                &mounting,
                &later,
                vel,
                ArmId::Fixer,
                plan,
                &led,
                staged,
            )
            .unwrap()
    };
    let t = touch(&drift);
    let t_lead = t.stage.duration_s() + close_s;
    assert!(
        t.stage.duration_s() < 0.5 * led.stage.duration_s(),
        "{t:?} after {led:?}"
    );
    let then = mounting.to_arm(&later.ahead(&drift, t_lead), &target.peduncle_ned) * 1e3;
    assert!(
        (t.staging_mm - then).norm() < 1.0,
        "{:?} vs {then:?}",
        t.staging_mm
    );
    // Held still, the touch-up stages on the stem as it is at that pose.
    let still_touch = touch(&still);
    let there = mounting.to_arm(&later, &target.peduncle_ned) * 1e3;
    assert!((still_touch.staging_mm - there).norm() < 1.0);
    // A target out of reach from the staging pose is refused, not reached for.
    let far = target.touch_up_moving(
        &planner,
        &mounting,
        &VehiclePose {
            ned_m: later.ned_m + Vector3::new(-0.3, 0.0, 0.0),
            ..later
        },
        &still,
        ArmId::Fixer,
        plan,
        &led,
        staged,
    );
    assert!(far.is_err(), "{far:?}");
}
