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
/// number of looks, and a clock that moves 10 ms a look.
struct Around<'a> {
    planner: &'a Planner<'a>,
    clock: SimClock,
    looks: usize,
    abort_after: Option<usize>,
}

impl Surroundings for Around<'_> {
    fn stop_reason(&mut self) -> Option<String> {
        self.looks += 1;
        self.abort_after
            .filter(|n| self.looks > *n)
            .map(|_| "operator abort".to_string())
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

fn harvest(abort_after: Option<usize>) -> (Outcome, Vec<(f64, f64)>) {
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
    let mut seq = Sequence::new(plan, seq_cfg, clock.now()).unwrap();
    let mut around = Around {
        planner: &planner,
        clock: clock.clone(),
        looks: 0,
        abort_after,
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
    (outcome, errors)
}

#[test]
fn a_whole_harvest_runs_over_the_emulated_bus_and_both_arms_end_stowed() {
    let (outcome, joints) = harvest(None);
    assert_eq!(outcome, Outcome::Completed);
    for (got, home) in joints {
        // Half a servo unit of rounding (0.12 deg) plus the joint tolerance.
        assert!((got - home).abs() < 2.0, "{got} vs home {home}");
    }
}

#[test]
fn an_abort_mid_harvest_over_the_bus_stows_both_arms() {
    // 250 looks at 10 ms: the fixer is on its way in.
    let (outcome, joints) = harvest(Some(250));
    match outcome {
        Outcome::Aborted { reason, stowed } => {
            assert!(stowed, "{reason}");
            assert_eq!(reason, "operator abort");
        }
        o => panic!("{o:?}"),
    }
    for (got, home) in joints {
        assert!((got - home).abs() < 2.0, "{got} vs home {home}");
    }
}
