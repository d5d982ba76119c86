//! The harvest sequence driving LX-16A bytes: the companion's runner, arms and bus against
//! the servo emulator on a pseudo-terminal, on a simulated clock shared by both ends.

use avoharvest::config::Config;
use avoharvest::harvest::runner::{self, Surroundings};
use avoharvest::harvest::sequence::{Outcome, Sequence, SequenceConfig};
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::{ArmId, Joints};
use avoharvest::plan::{BimanualPlan, Correction, Planner, PlannerConfig};
use avoharvest::servo::arms::{ArmActuator, ServoArms};
use avoharvest::servo::map::ServoMap;
use avoharvest::servo::ServoBus;
use avoharvest::time::{Clock, SimClock, Timestamp};
use avoharvest_sitl::arms::ToolStops;
use avoharvest_sitl::bench::world::Readout;
use avoharvest_sitl::servos::{serve, ServoHandle, SyncedBus};
use nalgebra::UnitQuaternion;
use std::sync::Arc;
use std::time::Duration;

/// The world around the arms in this test: the planner to correct the moves in with, an abort after a given
/// number of looks, a hover steady from a given time, and a clock that moves 10 ms a look.
struct Around<'a> {
    planner: &'a Planner<'a>,
    clock: SimClock,
    looks: usize,
    abort_after: Option<usize>,
    steady_at: Timestamp,
}

impl Surroundings for Around<'_> {
    fn stop_reason(&mut self) -> Option<String> {
        self.looks += 1;
        self.abort_after
            .filter(|n| self.looks > *n)
            .map(|_| "operator abort".to_string())
    }
    fn unsteady(&mut self) -> Option<String> {
        (self.clock.now() < self.steady_at).then(|| "hover 0.040 m from its hold point".into())
    }
    fn correct(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        // The vehicle stands still here: the fruit is where it was planned.
        let (fruit, peduncle) = (plan.gripper.staging_mm, plan.peduncle_mm);
        self.planner
            .correct(
                arm,
                plan,
                &fruit,
                &peduncle,
                &UnitQuaternion::identity(),
                standing,
            )
            .map_err(|e| e.to_string())
    }
    fn touch_up(
        &mut self,
        arm: ArmId,
        _plan: &BimanualPlan,
        from: &Correction,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        // Still standing: the arm is re-staged where it stages already.
        self.planner
            .touch_up(
                arm,
                from,
                &from.staging_mm,
                &from.staging_mm,
                &UnitQuaternion::identity(),
                standing,
            )
            .map_err(|e| e.to_string())
    }
    fn pace(&mut self) {
        self.clock.advance(Duration::from_millis(10));
    }
}

/// What a harvest on the bus left: its outcome, each joint's read-back against its stowed
/// angle (deg), and how long after the harvest was begun the first step started (s).
struct Harvest {
    outcome: Outcome,
    joints: Vec<(f64, f64)>,
    first_step_s: Option<f64>,
}

/// A harvest aborted after `abort_after` looks, if given, the hover steady `steady_after_s`
/// after it began (infinite: never).
fn harvest(abort_after: Option<usize>, steady_after_s: f64) -> Harvest {
    let v = avoharvest::load_validated(None, None).unwrap();
    let cfg: Config = v.config.clone();
    let clock = SimClock::new(Timestamp::from_unix_us(1_800_000_000_000_000));
    let map = ServoMap::new(cfg.servos.map.clone(), "servos").unwrap();
    let servos = ServoHandle::new(&map.all_ids(), Arc::new(clock.clone()));
    let pty = serve(servos.clone(), None).unwrap();
    let bus = ServoBus::open(&pty.path().display().to_string(), cfg.servos.baud).unwrap();
    // A peduncle between the jaw's pads and a fruit in the iris, which stop them short as the
    // physics does in the bench: a tool that closes its whole stroke closed on nothing.
    let seq_cfg = SequenceConfig::default();
    Readout::new(
        servos.clone(),
        map.clone(),
        seq_cfg.fingers_closed_deg,
        seq_cfg.jaw_closed_deg,
    )
    .obstruct(ToolStops {
        jaw: true,
        fingers: true,
    });
    let mut arms = ServoArms::new(SyncedBus(bus), map);
    // The servos power up at their centres; the arms are put in their stowed pose first.
    let home = [
        v.robot.arm(ArmId::Gripper).home(),
        v.robot.arm(ArmId::Fixer).home(),
    ];
    arms.move_arm(ArmId::Gripper, &home[0], 1000).unwrap();
    arms.move_arm(ArmId::Fixer, &home[1], 1000).unwrap();
    clock.advance(Duration::from_millis(1500));
    let mounting = Mounting::new(&cfg.mounting);
    let planner =
        Planner::new(&v.robot, &v.workspace, &mounting, PlannerConfig::default()).unwrap();
    let fruit = v.workspace.best_visible().unwrap();
    let plan = planner
        .plan(&fruit, &UnitQuaternion::identity(), home)
        .unwrap();
    let begun = clock.now();
    let mut seq = Sequence::new(plan, seq_cfg, begun).unwrap();
    let mut around = Around {
        planner: &planner,
        clock: clock.clone(),
        looks: 0,
        abort_after,
        steady_at: if steady_after_s.is_finite() {
            begun.offset_secs(steady_after_s)
        } else {
            Timestamp::from_unix_us(u64::MAX)
        },
    };
    let outcome = runner::run(&mut seq, &mut arms, &clock, &mut around);
    // Where the emulated servos really are, joint by joint, against the stowed pose.
    let mut errors = Vec::new();
    for arm in [ArmId::Gripper, ArmId::Fixer] {
        let q = arms.read_arm(arm).unwrap();
        for (a, h) in q.iter().zip(
            home[match arm {
                ArmId::Gripper => 0,
                ArmId::Fixer => 1,
            }]
            .iter(),
        ) {
            errors.push((a.to_degrees(), h.to_degrees()));
        }
    }
    // The log's first line is the sequence's creation; the next, its first step.
    let first_step_s = seq.log().get(1).map(|(t, _)| t.secs_since(begun));
    Harvest {
        outcome,
        joints: errors,
        first_step_s,
    }
}

#[test]
fn a_whole_harvest_runs_over_the_emulated_bus_and_both_arms_end_stowed() {
    let h = harvest(None, 0.0);
    assert_eq!(h.outcome, Outcome::Completed);
    assert!(
        h.first_step_s.is_some_and(|t| t < 0.05),
        "{:?}",
        h.first_step_s
    );
    for (got, home) in h.joints {
        // Half a servo unit of rounding (0.12 deg) plus the joint tolerance.
        assert!((got - home).abs() < 2.0, "{got} vs home {home}");
    }
}

#[test]
fn an_abort_mid_harvest_over_the_bus_stows_both_arms() {
    // 250 looks at 10 ms: the fixer is on its way in.
    let h = harvest(Some(250), 0.0);
    match h.outcome {
        Outcome::Aborted { reason, stowed } => {
            assert!(stowed, "{reason}");
            assert_eq!(reason, "operator abort");
        }
        o => panic!("{o:?}"),
    }
    for (got, home) in h.joints {
        assert!((got - home).abs() < 2.0, "{got} vs home {home}");
    }
}

#[test]
fn the_arms_go_out_only_once_the_hover_is_steady() {
    let h = harvest(None, 1.0);
    assert_eq!(h.outcome, Outcome::Completed);
    let first = h.first_step_s.unwrap();
    assert!((1.0..1.05).contains(&first), "first step {first} s in");
}

#[test]
fn a_hover_never_steady_ends_the_harvest_before_an_arm_moves() {
    let h = harvest(None, f64::INFINITY);
    match &h.outcome {
        Outcome::Aborted { reason, stowed } => {
            assert!(stowed, "{reason}");
            assert_eq!(
                reason,
                "hover 0.040 m from its hold point, still so after 3.0 s"
            );
        }
        o => panic!("{o:?}"),
    }
    // Aborted at the wait's end, and no arm left home.
    let first = h.first_step_s.unwrap();
    assert!((3.0..3.05).contains(&first), "abort {first} s in");
    for (got, home) in h.joints {
        assert!((got - home).abs() < 2.0, "{got} vs home {home}");
    }
}
