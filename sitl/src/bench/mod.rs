//! The harvest bench: the paper's static-UAV experiments (Sec. V-A/B: a fruit in front of the
//! arms; perceive, plan both arms, fixer holds, gripper engulfs and twists, both arms home),
//! repeated over seeded branches and judged by the simulator's own physics.
//!
//! In: a validated configuration, the companion's perception [`Pipeline`], a [`Vehicle`] and
//! [`BenchConfig`]. Out: a [`TrialReport`] per trial (handed over as each ends) and the
//! [`BenchReport`].
//!
//! Per trial: a seeded scene is placed, in front of where the vehicle holds (hovering: its hold
//! point, level; the wind pushes it about that), so that one of its fruits (the one nearest
//! the scene's own camera among those no longer than the iris is sent for,
//! `arms.fruit_max_mm`, as the mission's choice has it; the next when that one will not show)
//! hangs at a random point of the task-feasible set the camera sees, at least the planner's
//! reposition depth inside it, then moved towards the middle of where the full plan holds by
//! up to the hover margin ([`avoharvest::plan::Planner::centre`], the fixer grasping the
//! fruit's own stem; where the mission's repositioning brings a fruit), where its stem is in
//! sight at the fixer's grasp height (100 mm above the fruit) and the 20 mm below it (in the
//! picture and not behind a leaf or branch: [`world::stem_in_sight`]), and where the planner
//! plans in full, with at least [`MIN_VISIBLE`] of the fruit in view: a human setting up the
//! bench would do no less. The stem condition matters: seen, the fixer grasps it where
//! perception found it (on the bench it held 19 of 19 times); unseen, only by the paper's
//! "100 mm straight up", which the orchard's tilted fruit and leaning stems defeat about two
//! times in three (the mission moves to see a stem, and skips a fruit whose stem it never
//! sees). From the arms' working distance the camera, pitched 15° down, sees the grasp height
//! only for the lower part of the task-feasible set.
//!
//! Then the companion's code does the rest, unchanged: the camera renders a frame from the
//! vehicle's true pose, perception locates the fruit, the closest one the planner can harvest
//! and not measured too long for the iris is chosen (each fruit fixed in the world at the pose
//! the companion estimates for the frame's capture time, and planned from where the vehicle
//! holds, as the mission plans), and the
//! harvest sequence runs through the runner over LX-16A bytes to emulated servos on a
//! pseudo-terminal. The physics ([`crate::arms`]) steps at every look of the runner from the
//! servos' true positions and the vehicle's true pose, and says what happened.
//!
//! Each fruit passed over says why in the trial's result (measured too long, or the planner's
//! refusal); the chosen fruit's stem search says why it found no stem. With
//! [`BenchConfig::frames`] each trial's frame and detection overlay are kept for replay.
//!
//! A trial is a success when a fruit reaches the deposit. The cycle runs from the target
//! chosen to the sequence's end (arms home). The staging error is the hand's staging point to
//! the true fruit centre when the fingers close.

pub mod world;

use anyhow::{Context, Result};
use avoharvest::estimate::state::VehiclePose;
use avoharvest::harvest::aloft::Target;
use avoharvest::harvest::guard::HoverGuard;
use avoharvest::harvest::runner;
use avoharvest::harvest::sequence::{self, Sequence, SequenceConfig};
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::{ArmId, Joints};
use avoharvest::perception::fruits::Fruit;
use avoharvest::perception::pipeline::Pipeline;
use avoharvest::plan::{Planner, PlannerConfig};
use avoharvest::servo::arms::{ArmActuator, ServoArms};
use avoharvest::servo::map::ServoMap;
use avoharvest::servo::{ServoBus, ServoPort};
use avoharvest::time::{SimClock, Timestamp};
use avoharvest::Validated;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::arms::{HangingFruit, HarvestPhysics, Outcome};
use crate::camera::camera_in_scene;
use crate::flight;
use crate::orchard::{render, Scene};
use crate::servos::{serve, ServoHandle, SyncedBus};
use world::{place_tree, stem_in_sight, Around, Judge, Readout, Vehicle};

/// Share of the placed fruit that must be in view for the bench to be set up.
pub const MIN_VISIBLE: f64 = 0.6;
/// Where the stem must be in sight for the bench to be set up: at the fixer's grasp height and
/// this far below it (m), the stretch a stem line is fitted to (the stem search wants 20 mm of
/// it at least).
const STEM_SIGHT_BELOW_GRASP_M: [f64; 3] = [0.0, 0.01, 0.02];
/// Scenes tried per trial before the bench gives up on it.
const SCENES_PER_TRIAL: u64 = 5;
/// Seed step between a trial's scenes: far above any trial count, so no two trials share one.
const OTHER_SCENE_STRIDE: u64 = 1_000_003;
/// Placements tried per fruit before the bench tries the next.
const PLACEMENT_TRIES: usize = 60;
/// Time given to the arms to reach their stowed pose from the servos' power-up centre (ms).
const STOW_MS: u16 = 1000;
/// Altitude of the bench's vehicle (m): tree height for the orchard's fruit.
pub const ALTITUDE_M: f64 = 3.0;
/// Time the hovering vehicle is given to settle after the take-off's climb (s).
const SETTLE_S: f64 = 3.0;

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Base seed: trial `i` uses scene seed `seed * 1000 + i`.
    pub seed: u64,
    /// Number of trials.
    pub trials: usize,
    /// Avocados per scene.
    pub fruits: usize,
    /// The planner's settings.
    pub planner: PlannerConfig,
    /// The sequence's settings (its `compensate` switches attitude and drift compensation).
    pub sequence: SequenceConfig,
    /// Where to keep each trial's frame and detection overlay (`trial-NNN/`), if anywhere.
    pub frames: Option<PathBuf>,
}

/// How one trial went.
#[derive(Debug, Clone, Serialize)]
pub struct TrialReport {
    /// Trial index.
    pub trial: usize,
    /// The scene's seed.
    pub scene_seed: u64,
    /// Fruits the detector located in the frame.
    pub located: usize,
    /// How far the companion's estimate of the vehicle's pose at the frame's capture was
    /// from the truth: `[position (mm), attitude (deg)]`.
    pub capture_pose_error: [f64; 2],
    /// Where perception put the chosen fruit (arm frame at the pose the vehicle holds, mm), if
    /// one was chosen.
    pub target_arm_mm: Option<[f64; 3]>,
    /// Perception saw the chosen fruit's stem (else the fixer aimed by the paper's rule).
    pub peduncle_seen: bool,
    /// Why the chosen fruit's stem was not seen, in the stem search's words.
    pub stem_search: Option<String>,
    /// A fruit reached the deposit.
    pub harvested: bool,
    /// What happened, in words: the physics' verdict on the fruit the hand closed on, or why
    /// nothing was attempted.
    pub result: String,
    /// The sequence's outcome, if it ran.
    pub sequence: Option<String>,
    /// Whether the fixer's jaw held a peduncle when it closed.
    pub fixer_held: Option<bool>,
    /// Hand staging point to the true fruit centre when the fingers closed (mm).
    pub staging_error_mm: Option<f64>,
    /// That error along the hand's axis and across it, and the room the fruit's silhouette
    /// left across it (mm): `[axial, lateral, slack]`.
    pub staging_split_mm: Option<[f64; 3]>,
    /// The fixer's jaw to the peduncle when it closed (mm).
    pub fixer_error_mm: Option<f64>,
    /// Target chosen to arms home (s).
    pub cycle_s: Option<f64>,
    /// Safety violations, described.
    pub violations: Vec<String>,
}

/// Median and 95th percentile.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Spread {
    /// Median.
    pub median: f64,
    /// 95th percentile (nearest rank).
    pub p95: f64,
}

/// The whole bench.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Trials run.
    pub trials: usize,
    /// Trials that harvested a fruit.
    pub harvested: usize,
    /// `harvested / trials`.
    pub success_rate: f64,
    /// Share of the fixer's closings that held the peduncle.
    pub fixer_success_rate: f64,
    /// Mean cycle over the trials that ran a sequence (s).
    pub mean_cycle_s: f64,
    /// Staging errors over the fingers' closings (mm).
    pub staging_error_mm: Spread,
    /// Safety violations over all trials.
    pub safety_violations: usize,
    /// The vehicle hovered on the mock autopilot (else it was held still).
    pub hover: bool,
    /// Attitude and drift compensation was on.
    pub compensation: bool,
    /// The base seed.
    pub seed: u64,
    /// Every trial.
    pub per_trial: Vec<TrialReport>,
}

/// The `q`-quantile of `v` by nearest rank (`NaN` when empty).
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len());
    s[rank - 1]
}

impl BenchReport {
    /// The totals over `per_trial`.
    pub fn new(per_trial: Vec<TrialReport>, hover: bool, compensation: bool, seed: u64) -> Self {
        let n = per_trial.len();
        let harvested = per_trial.iter().filter(|t| t.harvested).count();
        let held: Vec<bool> = per_trial.iter().filter_map(|t| t.fixer_held).collect();
        let cycles: Vec<f64> = per_trial.iter().filter_map(|t| t.cycle_s).collect();
        let errors: Vec<f64> = per_trial
            .iter()
            .filter_map(|t| t.staging_error_mm)
            .collect();
        let ratio = |a: usize, b: usize| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        Self {
            trials: n,
            harvested,
            success_rate: ratio(harvested, n),
            fixer_success_rate: ratio(held.iter().filter(|h| **h).count(), held.len()),
            mean_cycle_s: cycles.iter().sum::<f64>() / cycles.len().max(1) as f64,
            staging_error_mm: Spread {
                median: quantile(&errors, 0.5),
                p95: quantile(&errors, 0.95),
            },
            safety_violations: per_trial.iter().map(|t| t.violations.len()).sum(),
            hover,
            compensation,
            seed,
            per_trial,
        }
    }
}

/// Everything that stays from trial to trial.
struct Rig<'a> {
    v: &'a Validated,
    pipeline: &'a Pipeline,
    vehicle: &'a Vehicle,
    cfg: &'a BenchConfig,
    mounting: Mounting,
    planner: Planner<'a>,
    arms: ServoArms<Box<dyn ServoPort>>,
    /// Where the gripper drops the fruit (arm frame, mm).
    deposit_mm: Point3<f64>,
    /// Candidate places for the bench's fruit.
    targets: Vec<Point3<f64>>,
}

/// The bench with the vehicle held still, level, at [`ALTITUDE_M`], on a simulated clock
/// (deterministic for a seed).
pub fn still(
    v: &Validated,
    pipeline: &Pipeline,
    cfg: &BenchConfig,
    progress: impl FnMut(&TrialReport),
) -> Result<BenchReport> {
    let vehicle = Vehicle::Still {
        pose: VehiclePose {
            attitude: UnitQuaternion::identity(),
            ned_m: Vector3::new(0.0, 0.0, -ALTITUDE_M),
        },
        // Any fixed start: the simulated time only has to move forward from it.
        clock: SimClock::new(Timestamp::from_unix_us(1_800_000_000_000_000)),
    };
    run(v, pipeline, &vehicle, cfg, progress)
}

/// The bench with the vehicle hovering on the mock autopilot in its wind (`wind_seed`), in
/// real time: take-off, the companion takes control, the trials, then it lands. `say` gets
/// the flight's steps.
pub async fn hovering(
    v: Validated,
    pipeline: Pipeline,
    cfg: BenchConfig,
    wind_seed: u64,
    say: impl Fn(&str),
    progress: impl FnMut(&TrialReport) + Send + 'static,
) -> Result<BenchReport> {
    let clock = avoharvest::time::system_clock();
    let air = flight::launch(&v.config, clock, ALTITUDE_M, wind_seed, None, None, &say).await?;
    tokio::time::sleep(Duration::from_secs_f64(SETTLE_S)).await;
    let vehicle = Vehicle::Hovering {
        mock: air.mock.clone(),
        link: air.link.clone(),
        hold_ned_m: air.here,
    };
    // The runner and the bus block: off the async runtime, which keeps flying meanwhile.
    let report =
        tokio::task::spawn_blocking(move || run(&v, &pipeline, &vehicle, &cfg, progress)).await;
    flight::land(&air, &say).await?;
    report.context("the bench thread")?
}

/// Runs the bench on `vehicle`, handing each trial's report to `progress` as it ends.
pub fn run(
    v: &Validated,
    pipeline: &Pipeline,
    vehicle: &Vehicle,
    cfg: &BenchConfig,
    mut progress: impl FnMut(&TrialReport),
) -> Result<BenchReport> {
    let map = ServoMap::new(v.config.servos.map.clone(), "servos").map_err(|p| {
        anyhow::anyhow!(
            "servo map: {}",
            p.iter()
                .map(|(k, m)| format!("{k}: {m}"))
                .collect::<Vec<_>>()
                .join("; ")
        )
    })?;
    let clock = vehicle.clock();
    let servos = ServoHandle::new(&map.all_ids(), clock.clone());
    let pty = serve(servos.clone(), None).context("starting the servo emulator")?;
    let bus = ServoBus::open(&pty.path().display().to_string(), v.config.servos.baud)
        .context("opening the emulated servo bus")?;
    let port: Box<dyn ServoPort> = match vehicle {
        Vehicle::Still { .. } => Box::new(SyncedBus(bus)),
        Vehicle::Hovering { .. } => Box::new(bus),
    };
    let mut arms = ServoArms::new(port, map.clone());
    // The servos power up at their centres: stow both arms before the first trial.
    for id in ArmId::ALL {
        arms.move_arm(id, &v.robot.arm(id).home(), STOW_MS)
            .with_context(|| format!("stowing the {}", id.name()))?;
    }
    let settle = Duration::from_millis(u64::from(STOW_MS) + 500);
    vehicle.wait(settle);
    let mounting = Mounting::new(&v.config.mounting);
    let planner = Planner::new(&v.robot, &v.workspace, &mounting, cfg.planner.clone())?;
    let deposit_rad: Vec<f64> = cfg
        .planner
        .deposit_deg
        .iter()
        .map(|d| d.to_radians())
        .collect();
    let deposit = v.robot.arm(ArmId::Gripper).fk(&deposit_rad);
    // Where the fruit and its stem's grasp point are both in view: without the stem the fixer
    // can only aim by the paper's rule (see the module docs).
    let stem_in_view = |p: &Point3<f64>| {
        pipeline
            .camera
            .sees_arm_point(&(v.robot.peduncle_point(p) / 1000.0))
    };
    let targets: Vec<Point3<f64>> = v
        .workspace
        .visible_task_points(cfg.planner.reposition_depth_mm)
        .into_iter()
        .filter(|p| stem_in_view(p))
        .collect();
    anyhow::ensure!(
        !targets.is_empty(),
        "no visible task-feasible point {} mm inside the set with its stem in view: nowhere \
         to put the bench's fruit",
        cfg.planner.reposition_depth_mm
    );
    let mut rig = Rig {
        v,
        pipeline,
        vehicle,
        cfg,
        mounting,
        planner,
        arms,
        deposit_mm: Point3::from(deposit.translation.vector),
        targets,
    };
    let mut readout = Readout::new(
        servos,
        map,
        cfg.sequence.fingers_closed_deg,
        cfg.sequence.jaw_closed_deg,
    );
    let mut reports = Vec::with_capacity(cfg.trials);
    for i in 0..cfg.trials {
        let (report, back) = rig.trial(i, readout)?;
        readout = back;
        progress(&report);
        reports.push(report);
    }
    drop(pty);
    Ok(BenchReport::new(
        reports,
        matches!(vehicle, Vehicle::Hovering { .. }),
        cfg.sequence.compensate,
        cfg.seed,
    ))
}

impl Rig<'_> {
    /// Sets up trial `i` and runs it; the servo readout comes back for the next.
    fn trial(&mut self, i: usize, readout: Readout) -> Result<(TrialReport, Readout)> {
        // A branch with no fruit to set up is swapped for another, as a person would: the
        // next seeds in a series of their own (the first is the trial's as it always was).
        let first_seed = self.cfg.seed.wrapping_mul(1000).wrapping_add(i as u64);
        let mut placed = None;
        for k in 0..SCENES_PER_TRIAL {
            let seed = first_seed.wrapping_add(k * OTHER_SCENE_STRIDE);
            let scene = Scene::generate(seed, self.cfg.fruits);
            if let Some(tree) = self.place(&scene, seed) {
                placed = Some((seed, scene, tree));
                break;
            }
        }
        let mut report = TrialReport {
            trial: i,
            scene_seed: first_seed,
            located: 0,
            capture_pose_error: [0.0; 2],
            target_arm_mm: None,
            peduncle_seen: false,
            stem_search: None,
            harvested: false,
            result: String::new(),
            sequence: None,
            fixer_held: None,
            staging_error_mm: None,
            staging_split_mm: None,
            fixer_error_mm: None,
            cycle_s: None,
            violations: Vec::new(),
        };
        let Some((scene_seed, scene, tree)) = placed else {
            report.result = format!(
                "bench not set up: in {SCENES_PER_TRIAL} scenes no fruit the iris is sent for \
                 showed with its stem"
            );
            return Ok((report, readout));
        };
        report.scene_seed = scene_seed;
        let fruits = scene
            .fruits
            .iter()
            .map(|f| HangingFruit::from_scene(f, &tree))
            .collect();
        let physics = HarvestPhysics::new(
            self.v.robot.clone(),
            self.mounting,
            fruits,
            self.deposit_mm,
            scene_seed,
        );
        let mut judge = Judge::new(physics, readout);
        let clock = self.vehicle.clock();
        judge.step(clock.now(), self.vehicle)?;

        // The companion's part, as on the drone: a frame, perception, the closest fruit the
        // planner can harvest at the pose estimated for the frame's capture.
        let capture = clock.now();
        let (truth, _) = self.vehicle.truth();
        let cam = camera_in_scene(&self.pipeline.camera, &self.mounting, &truth, &tree);
        let k = &self.pipeline.camera.intrinsics;
        let rendered = render(&scene, k, &cam);
        // Kept as `render` writes it (with the truth) before stamping takes the frame over.
        let kept = self
            .cfg
            .frames
            .as_ref()
            .map(|d| d.join(format!("trial-{i:03}")));
        if let Some(dir) = &kept {
            crate::frames::write_frame(dir, &rendered, k)?;
        }
        let frame = crate::camera::stamped(rendered, k, i as u32, capture);
        let est = self.vehicle.estimate_at(capture)?;
        // The stem hangs against gravity: searched along up at the capture's attitude.
        let up = self.planner.up_arm(&est.attitude);
        let perceived = self.pipeline.run_up(&frame, &up).context("perception")?;
        report.located = perceived.located.fruits.len();
        report.capture_pose_error = [
            (est.ned_m - truth.ned_m).norm() * 1000.0,
            est.attitude.angle_to(&truth.attitude).to_degrees(),
        ];
        if let Some(dir) = &kept {
            save_overlay(
                &dir.join("overlay.png"),
                &frame.color,
                self.pipeline,
                &perceived,
            )?;
        }
        let homes = self.v.robot.homes();
        // Planned, as the mission plans, from where the vehicle holds: each fruit fixed in the
        // world at the capture's pose and seen from the held one (the sequence corrects every
        // move in from the latest pose).
        let held = self.vehicle.held();
        let from_held = |arm_m: &Point3<f64>| {
            self.mounting
                .to_arm(&held, &self.mounting.to_ned(&est, arm_m))
                * 1000.0
        };
        // Closest first, as the mission picks, but those seen whole before those partly out of
        // sight (their centre is the less sure: see `Fruit::partly_hidden`); each fruit passed
        // over says why.
        let mut order: Vec<&Fruit> = perceived.located.fruits.iter().collect();
        order.sort_by_key(|f| f.partly_hidden());
        let mut passed = Vec::new();
        let chosen = order.into_iter().find_map(|f| {
            if f.longest_mm() > self.v.robot.fruit_max_mm {
                passed.push(format!("{:.0} mm long", f.longest_mm()));
                return None;
            }
            let mm = from_held(&f.position_arm_m);
            // The fixer grasps the stem where perception saw it, else by the fruit's shape.
            let ped = from_held(&f.grasp_arm_m());
            match self.planner.plan_grasp(&mm, &ped, &held.attitude, homes) {
                Ok(p) => Some((f, mm, p)),
                Err(e) => {
                    passed.push(format!("not feasible: {e}"));
                    None
                }
            }
        });
        let Some((fruit, held_mm, plan)) = chosen else {
            report.result = format!(
                "no target: {} fruit located, none the planner can harvest that fits the iris \
                 ({})",
                report.located,
                passed.join("; ")
            );
            return Ok((report, judge.into_readout()));
        };
        report.target_arm_mm = Some(held_mm.coords.into());
        report.peduncle_seen = fruit.peduncle_arm_m.is_some();
        report.stem_search = fruit.peduncle.as_ref().err().map(ToString::to_string);

        let chosen_at = clock.now();
        let mut seq = Sequence::new(plan, self.cfg.sequence.clone(), chosen_at)?;
        let guard = match self.vehicle {
            Vehicle::Hovering {
                link, hold_ned_m, ..
            } => Some((
                HoverGuard::new(*hold_ned_m, link.param("AVO_HOVER_TOL")),
                link.safety().stops,
            )),
            Vehicle::Still { .. } => None,
        };
        let mut around = Around {
            vehicle: self.vehicle,
            judge: &mut judge,
            planner: &self.planner,
            mounting: &self.mounting,
            target: Target {
                fruit_ned: self.mounting.to_ned(&est, &fruit.position_arm_m),
                peduncle_ned: self.mounting.to_ned(&est, &fruit.grasp_arm_m()),
            },
            guard,
            error: None,
        };
        let outcome = runner::run(&mut seq, &mut self.arms, clock.as_ref(), &mut around);
        let world_error = around.error.take();
        report.cycle_s = Some(clock.now().secs_since(chosen_at));
        judge.step(clock.now(), self.vehicle)?;
        report.sequence = Some(match &outcome {
            sequence::Outcome::Completed => "completed".to_string(),
            sequence::Outcome::Failed { why, stowed } => {
                format!("failed ({why}); stowed: {stowed}")
            }
            sequence::Outcome::Aborted { reason, stowed } => {
                format!("aborted ({reason}); stowed: {stowed}")
            }
        });
        if let Some(e) = world_error {
            anyhow::bail!("trial {i}: {e}");
        }
        self.judge_trial(&judge.physics, seq.log(), &mut report);
        Ok((report, judge.into_readout()))
    }

    /// Places the tree so one of the scene's fruit the iris is sent for hangs at a random place
    /// the planner plans in full and the camera sees, with its stem in sight; `None` when no
    /// try showed one. The one nearest the scene's own camera is tried first, then the others
    /// in that order: a person setting up the bench would take another fruit of the branch
    /// when one would not show.
    fn place(&self, scene: &Scene, seed: u64) -> Option<nalgebra::Isometry3<f64>> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut anchors: Vec<&crate::orchard::Fruit> = scene
            .fruits
            .iter()
            .filter(|f| (f.half_top + f.half_bottom) * 1000.0 <= self.v.robot.fruit_max_mm)
            .collect();
        anchors.sort_by(|a, b| a.center.z.total_cmp(&b.center.z));
        // The branch is set up in front of where the vehicle holds, as a person would (and as
        // the mission's reposition puts a fruit), not where a gust has pushed it this moment.
        let here = self.vehicle.held();
        let homes = self.v.robot.homes();
        for anchor in anchors.iter().map(|f| f.id) {
            if let Some(tree) = self.place_fruit(scene, anchor, &here, homes, &mut rng) {
                return Some(tree);
            }
        }
        None
    }

    /// Up to [`PLACEMENT_TRIES`] random places for fruit `anchor`: the first the planner plans
    /// in full where the camera sees the fruit and its stem.
    fn place_fruit(
        &self,
        scene: &Scene,
        anchor: usize,
        here: &VehiclePose,
        homes: [Joints; 2],
        rng: &mut StdRng,
    ) -> Option<nalgebra::Isometry3<f64>> {
        let grasp_m = self.v.robot.peduncle_offset_mm / 1000.0;
        for _ in 0..PLACEMENT_TRIES {
            let p = self.targets[rng.random_range(0..self.targets.len())];
            // Where the fixer grasps this fruit's stem: the same offset from its centre
            // wherever the tree is put (placing only moves it).
            let tree = place_tree(scene, anchor, &p, &self.mounting, here);
            let hanging = HangingFruit::from_scene(&scene.fruits[anchor], &tree);
            let grasp_ned = hanging.peduncle_at_height(grasp_m);
            let stem = self.mounting.to_arm(here, &grasp_ned) * 1000.0 - p;
            if self
                .planner
                .plan_grasp(&p, &(p + stem), &here.attitude, homes)
                .is_err()
            {
                continue;
            }
            // Moved inside where the arms reach, as the mission's reposition moves a fruit.
            let camera = &self.pipeline.camera;
            let p = self
                .planner
                .centre(&p, &(p + stem), &here.attitude, homes, |c| {
                    camera.sees_arm_point(&(c / 1000.0))
                        && camera.sees_arm_point(&((c + stem) / 1000.0))
                });
            let tree = place_tree(scene, anchor, &p, &self.mounting, here);
            let cam = camera_in_scene(&self.pipeline.camera, &self.mounting, here, &tree);
            let frame = render(scene, &self.pipeline.camera.intrinsics, &cam);
            let shown = frame
                .truth
                .iter()
                .any(|t| t.id == anchor && t.visible_fraction >= MIN_VISIBLE);
            if !shown {
                continue;
            }
            let fruit = HangingFruit::from_scene(&scene.fruits[anchor], &tree);
            let stem_shown = STEM_SIGHT_BELOW_GRASP_M.iter().all(|below| {
                stem_in_sight(
                    &fruit,
                    grasp_m - below,
                    &tree,
                    &cam,
                    &self.pipeline.camera,
                    &frame,
                )
            });
            if stem_shown {
                return Some(tree);
            }
        }
        None
    }

    /// The physics' verdict into the report.
    fn judge_trial(
        &self,
        physics: &HarvestPhysics,
        steps: &[(Timestamp, String)],
        report: &mut TrialReport,
    ) {
        let outcomes = physics.outcomes();
        report.harvested = outcomes.iter().any(|(_, o)| *o == Outcome::Harvested);
        let closing = physics.hand_closings().first();
        report.staging_error_mm = closing.map(|c| c.error_mm).filter(|e| e.is_finite());
        report.staging_split_mm = closing
            .filter(|c| c.error_mm.is_finite())
            .map(|c| [c.axial_mm, c.lateral_mm, c.slack_mm]);
        let jaw = physics.jaw_closings().first();
        report.fixer_held = jaw.map(|c| c.held);
        report.fixer_error_mm = jaw.map(|c| c.error_mm).filter(|e| e.is_finite());
        report.result = match closing.and_then(|c| c.fruit) {
            Some(id) => {
                let o = outcomes.iter().find(|(f, _)| *f == id).map(|(_, o)| *o);
                format!("fruit {id}: {o:?}")
            }
            None if closing.is_some() => "the hand closed on nothing".into(),
            None => "the hand never closed".into(),
        };
        // Each with the sequence's step at its onset: where to look.
        report.violations = physics
            .violations()
            .iter()
            .map(|v| {
                let step = steps
                    .iter()
                    .rev()
                    .find(|(t, _)| *t <= v.t)
                    .map_or("before the sequence", |(_, s)| s.as_str());
                format!("{:?} during '{step}'", v.kind)
            })
            .collect();
    }
}

/// Writes `overlay.png` beside a kept trial frame: what perception made of it.
fn save_overlay(
    path: &Path,
    color: &[u8],
    pipeline: &Pipeline,
    perceived: &avoharvest::perception::pipeline::Perceived,
) -> Result<()> {
    avoharvest::perception::overlay::draw(
        color,
        &pipeline.camera,
        &perceived.instances,
        &perceived.located.fruits,
    )?
    .save(path)
    .with_context(|| format!("writing {}", path.display()))
}
