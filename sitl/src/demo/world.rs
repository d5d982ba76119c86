//! One simulated world for a whole mission: the mock autopilot's vehicle, a seeded tree at each
//! station of the mission, the emulated servos as the physics sees them, and the arm and
//! fruit physics, stepped on a thread of its own in real time. The camera renders from it
//! ([`World::view`]); harvested and dropped fruit leave the rendered tree.

use anyhow::{Context, Result};
use avoharvest::estimate::state::VehiclePose;
use avoharvest::mission::file::Station;
use avoharvest::model::camera::Camera;
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::Robot;
use avoharvest::time::{SharedClock, Timestamp};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use crate::arms::{
    tree_to_ned, HangingFruit, HarvestPhysics, Outcome, StepInput, STOW_TOLERANCE_RAD,
};
use crate::autopilot::AutopilotHandle;
use crate::bench::world::Readout;
use crate::camera::{camera_in_scene, View};
use crate::orchard::Scene;

/// How often the physics is stepped (s): the harvest runner's look period.
pub const STEP_S: f64 = 0.01;
/// Depth of the nearest fruit behind a scene's own camera (m): where its canopy face is (the
/// orchard places fruit 0.25-0.9 m ahead of it).
const CANOPY_FACE_M: f64 = 0.25;
/// Scene ids are offset by this per station, so one physics holds every tree's fruit.
pub const IDS_PER_TREE: usize = 1000;

/// How the simulator's physics left a fruit, in three classes (the figures' colours).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Brought to the deposit.
    Harvested,
    /// Something closed on it and it is not at the deposit (missed, dropped, still hanging).
    Failed,
    /// Nothing closed on it.
    Untouched,
}

/// A true fruit of the world, as the physics ended it, seen by the companion or not.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorldFruit {
    /// The physics' id: `station * IDS_PER_TREE + scene id`.
    pub id: usize,
    /// Station index.
    pub station: usize,
    /// Its centre hanging at rest on the tree (local NED, m).
    pub ned_m: [f64; 3],
    /// Its class.
    pub verdict: Verdict,
    /// The outcome in a few words, e.g. `fixer missed (23 mm)`.
    pub outcome: String,
}

/// A fruit's physics id in a log line, `none` when nothing was near.
fn name(fruit: Option<usize>) -> String {
    fruit.map_or_else(|| "none".into(), |i| i.to_string())
}

/// Jaw closings, hand closings and slips so far.
fn closings(p: &HarvestPhysics) -> (usize, usize, usize) {
    let slips = p.jaw_closings().iter().filter(|j| j.slipped).count();
    (p.jaw_closings().len(), p.hand_closings().len(), slips)
}

/// The class and a few words for `o`: short enough to label a fruit in a figure.
pub fn describe(o: &Outcome) -> (Verdict, String) {
    match o {
        Outcome::Untouched => (Verdict::Untouched, "untouched".into()),
        Outcome::Harvested => (Verdict::Harvested, "harvested".into()),
        Outcome::Dropped => (Verdict::Failed, "dropped".into()),
        Outcome::InHand { detached: true } => (Verdict::Failed, "in hand, detached".into()),
        Outcome::InHand { detached: false } => (Verdict::Failed, "in hand, on the tree".into()),
        Outcome::NotCaptured { error_mm } => {
            (Verdict::Failed, format!("not captured ({error_mm:.0} mm)"))
        }
        Outcome::TwistFailed => (Verdict::Failed, "twist failed".into()),
        Outcome::FixerMissed { error_mm } => {
            (Verdict::Failed, format!("fixer missed ({error_mm:.0} mm)"))
        }
    }
}

/// A tree standing at a station.
struct Tree {
    /// Scene -> local NED.
    placement: Isometry3<f64>,
    /// The scene as the camera draws it (harvested fruit removed).
    scene: Arc<Scene>,
}

/// The world of one mission.
pub struct World {
    mock: AutopilotHandle,
    camera: Camera,
    mounting: Mounting,
    trees: Mutex<Vec<Tree>>,
    physics: Mutex<HarvestPhysics>,
    readout: Readout,
    robot: Robot,
    /// The arms' joints at each violation's onset, in words.
    violation_arms: Mutex<Vec<String>>,
    /// The first error of the world itself (a servo missing from the emulated bus).
    error: Mutex<Option<String>>,
}

/// Where a station's tree stands: the scene's own camera `CANOPY_FACE_M` short of the canopy
/// face, at the height of the companion's camera when the vehicle hovers at the station.
pub fn tree_placement(st: &Station, camera: &Camera, mounting: &Mounting) -> Isometry3<f64> {
    let level = VehiclePose {
        attitude: UnitQuaternion::identity(),
        ned_m: Vector3::zeros(),
    };
    let cam = mounting.to_ned(&level, &Point3::from(camera.cam_to_arm.translation.vector));
    let h = st.heading_rad();
    let forward = Vector3::new(h.cos(), h.sin(), 0.0);
    let [n, e] = st.tree_ne_m;
    let origin = Vector3::new(n, e, -st.altitude_m + cam.z) - forward * CANOPY_FACE_M;
    tree_to_ned(origin, h)
}

impl World {
    /// A world with one tree per station (scene seed `seed * 100 + station`, `fruits` each),
    /// the vehicle of `mock`, the servos seen through `readout`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        mock: AutopilotHandle,
        robot: Robot,
        camera: Camera,
        mounting: Mounting,
        stations: &[Station],
        seed: u64,
        fruits: usize,
        deposit_mm: Point3<f64>,
        readout: Readout,
    ) -> Self {
        let mut trees = Vec::new();
        let mut hanging = Vec::new();
        for (i, st) in stations.iter().enumerate() {
            let scene = Scene::generate(seed.wrapping_mul(100).wrapping_add(i as u64), fruits);
            let placement = tree_placement(st, &camera, &mounting);
            hanging.extend(scene.fruits.iter().map(|f| HangingFruit {
                id: i * IDS_PER_TREE + f.id,
                ..HangingFruit::from_scene(f, &placement)
            }));
            trees.push(Tree {
                placement,
                scene: Arc::new(scene),
            });
        }
        let physics = HarvestPhysics::new(robot.clone(), mounting, hanging, deposit_mm, seed);
        Self {
            mock,
            camera,
            mounting,
            trees: Mutex::new(trees),
            physics: Mutex::new(physics),
            readout,
            robot,
            violation_arms: Mutex::new(Vec::new()),
            error: Mutex::new(None),
        }
    }

    /// The vehicle's true pose and velocity now.
    pub fn truth(&self) -> (VehiclePose, Vector3<f64>) {
        let s = self.mock.state();
        let [r, p, y] = s.rpy_rad;
        let pose = VehiclePose {
            attitude: UnitQuaternion::from_euler_angles(r, p, y),
            ned_m: s.pos,
        };
        (pose, s.vel)
    }

    /// What the camera sees now: the nearest tree, from the vehicle's true pose.
    pub fn view(&self) -> (Arc<Scene>, Isometry3<f64>) {
        let (pose, _) = self.truth();
        let trees = self.trees.lock().unwrap_or_else(PoisonError::into_inner);
        let nearest = trees.iter().min_by(|a, b| {
            let d = |t: &Tree| (t.placement.translation.vector - pose.ned_m).norm();
            d(a).total_cmp(&d(b))
        });
        match nearest {
            Some(t) => (
                t.scene.clone(),
                camera_in_scene(&self.camera, &self.mounting, &pose, &t.placement),
            ),
            // A mission has at least one station: an empty world only in a broken setup.
            None => (Arc::new(Scene::generate(0, 0)), Isometry3::identity()),
        }
    }

    /// The camera's [`View`] of this world.
    pub fn camera_view(self: &Arc<Self>) -> View {
        let w = self.clone();
        Arc::new(move || w.view())
    }

    /// Steps the physics to `t` and takes fruit that left the tree out of the drawn scenes.
    pub fn step(&self, t: Timestamp) {
        let Some(arms) = self.readout.arms() else {
            let mut e = self.error.lock().unwrap_or_else(PoisonError::into_inner);
            e.get_or_insert_with(|| "a configured servo is missing from the emulated bus".into());
            return;
        };
        let (pose, velocity_ned_mps) = self.truth();
        let mut physics = self.physics.lock().unwrap_or_else(PoisonError::into_inner);
        let before = physics.violations().len();
        let (jaws, hands, slipped) = closings(&physics);
        physics.step(&StepInput {
            t,
            pose,
            velocity_ned_mps,
            arms,
        });
        self.readout.obstruct(physics.tool_stops());
        // What the world judged, as it happened: why an attempt fails is read here.
        let (jaws_now, hands_now, slipped_now) = closings(&physics);
        if let Some(j) = physics.jaw_closings().last().filter(|_| jaws_now > jaws) {
            tracing::info!(
                "world: jaw closed {:.0} mm from the nearest peduncle (fruit {}): {}",
                j.error_mm,
                name(j.fruit),
                if j.held { "holds" } else { "missed" }
            );
        }
        if slipped_now > slipped {
            tracing::info!("world: the peduncle slipped out of the jaw (carried too far)");
        }
        if let Some(h) = physics.hand_closings().last().filter(|_| hands_now > hands) {
            tracing::info!(
                "world: fingers closed {:.0} mm from fruit {} ({:.0} mm along the hand, \
                 {:.0} mm across, {:.0} mm slack): {}",
                h.error_mm,
                name(h.fruit),
                h.axial_mm,
                h.lateral_mm,
                h.slack_mm,
                if h.captured { "captured" } else { "missed" }
            );
        }
        if physics.violations().len() > before {
            // Where the arms truly were: what a reader of the violation needs first.
            let deg = |q: &avoharvest::model::robot::Joints| {
                q.iter()
                    .map(|a| format!("{:.1}", a.to_degrees()))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let at = format!(
                "gripper [{}] deg, fixer [{}] deg",
                deg(&arms.gripper),
                deg(&arms.fixer)
            );
            tracing::warn!(
                "world: safety violation {:?} with the arms at {at}",
                physics.violations().last()
            );
            self.violation_arms
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .push(at);
        }
        let gone: Vec<usize> = physics
            .outcomes()
            .into_iter()
            .filter(|(_, o)| matches!(o, Outcome::Harvested | Outcome::Dropped))
            .map(|(id, _)| id)
            .collect();
        drop(physics);
        let mut trees = self.trees.lock().unwrap_or_else(PoisonError::into_inner);
        for id in gone {
            let (tree, fruit) = (id / IDS_PER_TREE, id % IDS_PER_TREE);
            if let Some(t) = trees.get_mut(tree) {
                if !t.scene.is_harvested(fruit) {
                    Arc::make_mut(&mut t.scene).mark_harvested(fruit);
                }
            }
        }
    }

    /// Steps the physics every [`STEP_S`] on `clock` until `stop` is set.
    pub fn spawn_stepper(
        self: &Arc<Self>,
        clock: SharedClock,
        stop: Arc<AtomicBool>,
    ) -> Result<std::thread::JoinHandle<()>> {
        let w = self.clone();
        std::thread::Builder::new()
            .name("sitl-world".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    w.step(clock.now());
                    std::thread::sleep(Duration::from_secs_f64(STEP_S));
                }
            })
            .context("starting the world's physics thread")
    }

    /// The physics, read under its lock.
    pub fn physics<T>(&self, f: impl FnOnce(&HarvestPhysics) -> T) -> T {
        f(&self.physics.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// Every fruit of the world with its outcome so far, in the physics' order.
    pub fn fruits(&self) -> Vec<WorldFruit> {
        self.physics(|p| {
            let outcomes = p.outcomes();
            p.rest_centers_ned()
                .into_iter()
                .filter_map(|(id, c)| {
                    let o = outcomes.iter().find(|(i, _)| *i == id)?.1;
                    let (verdict, outcome) = describe(&o);
                    Some(WorldFruit {
                        id,
                        station: id / IDS_PER_TREE,
                        ned_m: [c.x, c.y, c.z],
                        verdict,
                        outcome,
                    })
                })
                .collect()
        })
    }

    /// From `t` on the arms must stow and then stand still (an abort or a link loss).
    pub fn abort_at(&self, t: Timestamp) {
        self.physics
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .abort_at(t);
    }

    /// Both arms within the physics' stow tolerance of their stowed pose, as the servos
    /// really are (false when a servo is missing).
    pub fn stowed(&self) -> bool {
        let Some(arms) = self.readout.arms() else {
            return false;
        };
        let homes = self.robot.homes();
        let near = |q: &avoharvest::model::robot::Joints,
                    home: &avoharvest::model::robot::Joints| {
            q.iter()
                .zip(home.iter())
                .all(|(a, b)| (a - b).abs() <= STOW_TOLERANCE_RAD)
        };
        near(&arms.gripper, &homes[0]) && near(&arms.fixer, &homes[1])
    }

    /// The arms' joints at each violation's onset, in order, in words.
    pub fn violation_arms(&self) -> Vec<String> {
        self.violation_arms
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// The world's own first error, if any.
    pub fn error(&self) -> Option<String> {
        self.error
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}
