//! The bench's world: where the tree stands, the vehicle (held still or hovering on the mock
//! autopilot), the emulated servos as the physics sees them, and the [`Surroundings`] the
//! companion's harvest runner asks.

use anyhow::{Context, Result};
use avoharvest::estimate::state::VehiclePose;
use avoharvest::harvest::aloft::{pose_and_velocity, Target};
use avoharvest::harvest::guard::HoverGuard;
use avoharvest::harvest::runner::Surroundings;
use avoharvest::link::driver::LinkHandle;
use avoharvest::model::camera::Camera;
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::{ArmId, Joints};
use avoharvest::plan::{BimanualPlan, Correction, Planner};
use avoharvest::servo::map::{Joint, ServoMap};
use avoharvest::time::{Clock, SharedClock, SimClock, Timestamp};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use std::time::Duration;

use crate::arms::{
    tree_to_ned, ArmsState, HangingFruit, HarvestPhysics, StepInput, ToolStops, HELD_CLOSURE,
};
use crate::autopilot::AutopilotHandle;
use crate::orchard::{Frame, Scene, PEDUNCLE_RADIUS_M};
use crate::servos::{Obstacle, ServoHandle};

/// How often the runner looks at the sequence, and the physics is stepped (s).
pub const LOOK_S: f64 = 0.01;

/// The vehicle the arms ride on.
pub enum Vehicle {
    /// Held still at a pose (the paper's static-UAV experiments); time is simulated and moves
    /// only when the runner paces.
    Still {
        /// The pose, known exactly to the companion.
        pose: VehiclePose,
        /// The simulated clock everything runs on.
        clock: SimClock,
    },
    /// Hovering on the mock autopilot in its wind, in real time: the truth comes from the
    /// mock, the companion's estimate from its own link.
    Hovering {
        /// The mock autopilot (truth).
        mock: AutopilotHandle,
        /// The companion's link (estimate, safety state).
        link: LinkHandle,
        /// Where the companion holds the vehicle (NED, m).
        hold_ned_m: Vector3<f64>,
    },
}

impl Vehicle {
    /// The clock everything on this vehicle runs on.
    pub fn clock(&self) -> SharedClock {
        match self {
            Vehicle::Still { clock, .. } => std::sync::Arc::new(clock.clone()),
            Vehicle::Hovering { link, .. } => link.clock().clone(),
        }
    }

    /// The time now on this vehicle's clock (without building a shared handle, as
    /// [`Vehicle::clock`] does: this is asked at every look).
    pub fn now(&self) -> Timestamp {
        match self {
            Vehicle::Still { clock, .. } => clock.now(),
            Vehicle::Hovering { link, .. } => link.now(),
        }
    }

    /// Lets `d` pass: advances the simulated clock, or sleeps in real time.
    pub fn wait(&self, d: Duration) {
        match self {
            Vehicle::Still { clock, .. } => clock.advance(d),
            Vehicle::Hovering { .. } => std::thread::sleep(d),
        }
    }

    /// The true pose and velocity now.
    pub fn truth(&self) -> (VehiclePose, Vector3<f64>) {
        match self {
            Vehicle::Still { pose, .. } => (*pose, Vector3::zeros()),
            Vehicle::Hovering { mock, .. } => {
                let s = mock.state();
                let [r, p, y] = s.rpy_rad;
                let pose = VehiclePose {
                    attitude: UnitQuaternion::from_euler_angles(r, p, y),
                    ned_m: s.pos,
                };
                (pose, s.vel)
            }
        }
    }

    /// The pose the vehicle holds: standing still, its pose; hovering, the companion's hold
    /// point, level, at the heading it flies now. The wind tilts and pushes a hovering vehicle
    /// about that pose, and the mission's reposition puts a fruit deep in the task-feasible
    /// set from there, not from wherever a gust has taken the vehicle at the moment.
    pub fn held(&self) -> VehiclePose {
        match self {
            Vehicle::Still { pose, .. } => *pose,
            Vehicle::Hovering { hold_ned_m, .. } => {
                let (now, _) = self.truth();
                let (_, _, heading) = now.attitude.euler_angles();
                VehiclePose {
                    attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, heading),
                    ned_m: *hold_ned_m,
                }
            }
        }
    }

    /// What the companion believes the pose is now, and the velocity its corrections lead by
    /// ([`pose_and_velocity`]); standing still, the pose itself and no velocity.
    pub fn latest_estimate(&self) -> Result<(VehiclePose, Vector3<f64>)> {
        match self {
            Vehicle::Still { pose, .. } => Ok((*pose, Vector3::zeros())),
            Vehicle::Hovering { link, .. } => pose_and_velocity(link)
                .map_err(anyhow::Error::msg)
                .context("the latest vehicle pose"),
        }
    }

    /// What the companion believes the pose was at `t`.
    pub fn estimate_at(&self, t: Timestamp) -> Result<VehiclePose> {
        match self {
            Vehicle::Still { pose, .. } => Ok(*pose),
            Vehicle::Hovering { link, .. } => link
                .pose_at(t)
                .with_context(|| format!("vehicle pose at {t:?}")),
        }
    }
}

/// The tree placement that puts the scene's fruit `anchor` at `target_arm_mm` (arm frame) with
/// the vehicle at `pose`, the scene's forward axis along the vehicle's heading (the camera
/// looks into the canopy as the scene's own camera does).
pub fn place_tree(
    scene: &Scene,
    anchor: usize,
    target_arm_mm: &Point3<f64>,
    mounting: &Mounting,
    pose: &VehiclePose,
) -> Isometry3<f64> {
    let target = mounting.to_ned(pose, &(target_arm_mm / 1000.0));
    let (_, _, heading) = pose.attitude.euler_angles();
    let rot = tree_to_ned(Vector3::zeros(), heading);
    let origin = target.coords - rot * scene.fruits[anchor].center.coords;
    tree_to_ned(origin, heading)
}

/// Nearer than the stem's front by more than this (mm), a pixel's depth is something in front
/// of it: a leaf or a branch.
const IN_FRONT_OF_STEM_MM: f64 = 15.0;

/// Whether the camera (optical frame -> scene: `cam`) sees `fruit`'s peduncle at `height_m`
/// above the fruit's centre (the fixer's grasp height) in `frame`: in the picture and not
/// behind anything nearer. The tree stands at `tree` (scene -> NED).
pub fn stem_in_sight(
    fruit: &HangingFruit,
    height_m: f64,
    tree: &Isometry3<f64>,
    cam: &Isometry3<f64>,
    camera: &Camera,
    frame: &Frame,
) -> bool {
    stem_pixel(fruit, height_m, tree, cam, camera, frame).is_some_and(|(i, front_mm)| {
        let d = frame.depth_mm[i];
        d > 0 && f64::from(d) >= front_mm - IN_FRONT_OF_STEM_MM
    })
}

/// The pixel (index into `frame`) where the peduncle at `height_m` above `fruit`'s centre
/// projects, and the depth of the stem's front there (mm); `None` outside the picture.
fn stem_pixel(
    fruit: &HangingFruit,
    height_m: f64,
    tree: &Isometry3<f64>,
    cam: &Isometry3<f64>,
    camera: &Camera,
    frame: &Frame,
) -> Option<(usize, f64)> {
    let p_scene = tree.inverse_transform_point(&fruit.peduncle_at_height(height_m));
    let p = cam.inverse_transform_point(&p_scene);
    let (u, v) = camera.project(&p)?;
    let inside =
        (0.0..f64::from(frame.width)).contains(&u) && (0.0..f64::from(frame.height)).contains(&v);
    inside.then(|| {
        (
            v as usize * frame.width as usize + u as usize,
            (p.z - PEDUNCLE_RADIUS_M) * 1000.0,
        )
    })
}

/// The emulated servos as the physics sees them: exact joint angles (not rounded to units),
/// tool closures as shares of the sequence's closing angles.
pub struct Readout {
    servos: ServoHandle,
    map: ServoMap,
    /// The finger angle at which the iris is closed around a fruit (deg): the sequence's.
    fingers_closed_deg: f64,
    /// The jaw angle at which it is closed on a peduncle (deg): the sequence's.
    jaw_closed_deg: f64,
    /// What a held peduncle puts in the way of each jaw servo, and a fruit in the iris in the
    /// fingers' ([`Readout::obstruct`]).
    obstacles: [Vec<(u8, Obstacle)>; 2],
}

impl Readout {
    /// Reads `servos` through `map`; a tool closing to its `*_closed_deg` closes fully.
    pub fn new(
        servos: ServoHandle,
        map: ServoMap,
        fingers_closed_deg: f64,
        jaw_closed_deg: f64,
    ) -> Self {
        // At HELD_CLOSURE of the closing angle, blocking the servo's closing direction.
        let obstacles = [
            (Joint::Jaw, jaw_closed_deg),
            (Joint::Fingers, fingers_closed_deg),
        ]
        .map(|(joint, closed_deg)| {
            let (Ok(open), Ok(held)) = (
                map.targets(joint, 0.0),
                map.targets(joint, HELD_CLOSURE * closed_deg),
            ) else {
                return Vec::new();
            };
            open.into_iter()
                .zip(held)
                .map(|((id, from), (_, at))| {
                    let toward = (f64::from(at) - f64::from(from)).signum();
                    let units = f64::from(at);
                    (id, Obstacle { units, toward })
                })
                .collect()
        });
        Self {
            servos,
            map,
            fingers_closed_deg,
            jaw_closed_deg,
            obstacles,
        }
    }

    /// The angle of `joint` (deg) from its first servo; `None` when the servo is not on the
    /// emulated bus.
    fn deg(&self, joint: Joint) -> Option<f64> {
        let id = *self.map.ids(joint).ok()?.first()?;
        let servo_deg = self.servos.position_deg(id)?;
        self.map.angle_from_servo_deg(joint, id, servo_deg).ok()
    }

    fn joints(&self, n: usize, joint: impl Fn(usize) -> Joint) -> Option<Joints> {
        let q: Option<Vec<f64>> = (0..n)
            .map(|i| self.deg(joint(i)).map(f64::to_radians))
            .collect();
        Joints::from_slice(&q?).ok()
    }

    /// Puts what the physics says stops each tool ([`HarvestPhysics::tool_stops`]) in its
    /// servos' way at [`HELD_CLOSURE`] of the sequence's closing angle, or takes it away.
    pub fn obstruct(&self, stops: ToolStops) {
        for (obstacles, blocked) in self.obstacles.iter().zip([stops.jaw, stops.fingers]) {
            for (id, obstacle) in obstacles {
                self.servos.obstruct(*id, blocked.then_some(*obstacle));
            }
        }
    }

    /// Both arms and their tools now; `None` when a configured servo is missing.
    pub fn arms(&self) -> Option<ArmsState> {
        Some(ArmsState {
            gripper: self.joints(3, Joint::Gripper)?,
            fixer: self.joints(4, Joint::Fixer)?,
            fingers: (self.deg(Joint::Fingers)? / self.fingers_closed_deg).clamp(0.0, 1.0),
            wrist_rad: self.deg(Joint::Wrist)?.to_radians(),
            jaw: (self.deg(Joint::Jaw)? / self.jaw_closed_deg).clamp(0.0, 1.0),
        })
    }
}

/// The physics judging one trial, stepped from the emulated servos and the vehicle's truth.
pub struct Judge {
    /// The physics of this trial's scene.
    pub physics: HarvestPhysics,
    readout: Readout,
}

impl Judge {
    /// Judges with `physics`, seeing the servos through `readout`.
    pub fn new(physics: HarvestPhysics, readout: Readout) -> Self {
        Self { physics, readout }
    }

    /// Steps the physics to `t`.
    pub fn step(&mut self, t: Timestamp, vehicle: &Vehicle) -> Result<()> {
        let arms = self
            .readout
            .arms()
            .context("a configured servo is missing from the emulated bus")?;
        let (pose, velocity_ned_mps) = vehicle.truth();
        self.physics.step(&StepInput {
            t,
            pose,
            velocity_ned_mps,
            arms,
        });
        self.readout.obstruct(self.physics.tool_stops());
        Ok(())
    }

    /// Gives the servo readout back for the next trial.
    pub fn into_readout(self) -> Readout {
        self.readout
    }
}

/// What the runner asks during one trial, answered from the bench's world.
pub struct Around<'a> {
    /// The vehicle.
    pub vehicle: &'a Vehicle,
    /// The physics, stepped at each look.
    pub judge: &'a mut Judge,
    /// The companion's planner.
    pub planner: &'a Planner<'a>,
    /// The arm-to-body mounting.
    pub mounting: &'a Mounting,
    /// The chosen fruit where perception put it.
    pub target: Target,
    /// The hover guard (hovering only) and the safety stops already seen.
    pub guard: Option<(HoverGuard, u64)>,
    /// The first error of the world itself (a missing servo, no vehicle pose).
    pub error: Option<String>,
}

impl Around<'_> {
    /// The vehicle's pose and velocity for a correction, in the runner's error type.
    fn motion(&self) -> Result<(VehiclePose, Vector3<f64>), String> {
        self.vehicle.latest_estimate().map_err(|e| format!("{e:#}"))
    }

    fn why_stop(&mut self) -> Option<String> {
        if let Some(e) = &self.error {
            return Some(format!("bench: {e}"));
        }
        let Vehicle::Hovering { link, .. } = self.vehicle else {
            return None;
        };
        let (guard, stops_seen) = self.guard.as_mut()?;
        let safety = link.safety();
        if safety.stopped_since(*stops_seen) {
            return Some(
                safety
                    .last_stop
                    .map_or_else(|| "link stop".to_string(), |s| s.reason.to_string()),
            );
        }
        let p = link.latest_position()?;
        guard
            .check(&p.ned_m)
            .map(|d| format!("hover drift {d:.3} m over the guard's tolerance"))
    }
}

impl Surroundings for Around<'_> {
    fn stop_reason(&mut self) -> Option<String> {
        let why = self.why_stop()?;
        // From now on the physics expects the arms to stow and then stand still.
        self.judge.physics.abort_at(self.vehicle.now());
        Some(why)
    }

    fn unsteady(&mut self) -> Option<String> {
        // Held still, the vehicle is always steady.
        let Vehicle::Hovering { link, .. } = self.vehicle else {
            return None;
        };
        let (guard, _) = self.guard.as_mut()?;
        let p = link.latest_position();
        guard.unsteady(p.as_ref().map(|p| &p.ned_m))
    }

    fn correct(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let (pose, vel) = self.motion()?;
        let (planner, mounting) = (self.planner, self.mounting);
        self.target
            .correct_moving(planner, mounting, &pose, &vel, arm, plan, standing)
    }

    fn touch_up(
        &mut self,
        arm: ArmId,
        plan: &BimanualPlan,
        from: &Correction,
        standing: [Joints; 2],
    ) -> Result<Correction, String> {
        let (pose, vel) = self.motion()?;
        let (planner, mounting) = (self.planner, self.mounting);
        let t = &self.target;
        t.touch_up_moving(planner, mounting, &pose, &vel, arm, plan, from, standing)
    }

    fn pace(&mut self) {
        self.vehicle.wait(Duration::from_secs_f64(LOOK_S));
        let now = self.vehicle.now();
        if let Err(e) = self.judge.step(now, self.vehicle) {
            self.error.get_or_insert(format!("{e:#}"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::orchard::{camera_pose, render};
    use avoharvest::config::Config;

    #[test]
    fn the_peduncle_at_a_height_lies_on_the_stem_and_stops_at_its_ends() {
        let fruit = HangingFruit {
            id: 0,
            center_ned: Point3::new(0.0, 0.0, -3.0),
            rot_ned: nalgebra::Rotation3::identity(),
            radius_m: 0.03,
            half_top_m: 0.04,
            half_bottom_m: 0.05,
            stem_end_ned: Point3::new(0.0, 0.0, -3.04),
            attach_ned: Point3::new(0.03, 0.0, -3.16),
        };
        let at = |h: f64| fruit.peduncle_at_height(h);
        assert!((at(0.1) - Point3::new(0.015, 0.0, -3.1)).norm() < 1e-12);
        assert_eq!(at(0.5), fruit.attach_ned);
        assert_eq!(at(0.0), fruit.stem_end_ned);
    }

    #[test]
    fn a_stem_in_sight_is_hidden_by_a_leaf_put_in_front_and_unseen_from_behind() {
        let cfg = Config::builtin().unwrap();
        let camera = Camera::new(&cfg.camera);
        let tree = tree_to_ned(Vector3::new(1.0, 2.0, -3.0), 0.4);
        let cam = camera_pose([0.0; 3], [0.0; 3]);
        let (mut seen, mut hidden) = (0, 0);
        for seed in 100..110u64 {
            let scene = Scene::generate(seed, 6);
            let frame = render(&scene, &camera.intrinsics, &cam);
            for f in &scene.fruits {
                let fruit = HangingFruit::from_scene(f, &tree);
                if !stem_in_sight(&fruit, 0.1, &tree, &cam, &camera, &frame) {
                    hidden += 1;
                    continue;
                }
                seen += 1;
                let (i, front_mm) = stem_pixel(&fruit, 0.1, &tree, &cam, &camera, &frame).unwrap();
                // What the camera sees there is the stem (no deeper than its back, 8 mm behind
                // its front, give or take the pixel it rounds to), not what lies behind it.
                let d = f64::from(frame.depth_mm[i]);
                assert!(
                    (front_mm - IN_FRONT_OF_STEM_MM..front_mm + 12.0).contains(&d),
                    "depth {d} mm, stem front {front_mm:.0} mm"
                );
                let mut leafed = frame.clone();
                leafed.depth_mm[i] = (front_mm - 40.0) as u16;
                assert!(!stem_in_sight(&fruit, 0.1, &tree, &cam, &camera, &leafed));
                let behind =
                    cam * UnitQuaternion::from_euler_angles(0.0, std::f64::consts::PI, 0.0);
                assert!(!stem_in_sight(&fruit, 0.1, &tree, &behind, &camera, &frame));
            }
        }
        eprintln!("{seen} stems in sight, {hidden} not");
        assert!(seen >= 10 && hidden >= 5, "{seen} in sight, {hidden} not");
    }
}
