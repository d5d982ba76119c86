//! The SITL arm and fruit physics judged on scripted arm motions: a perfect harvest, a hand
//! off target, the fixer missing, fingers opened early, and each safety violation.

use avoharvest::estimate::state::VehiclePose;
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::{ArmId, Joints, Robot};
use avoharvest::time::Timestamp;
use avoharvest_sitl::arms::*;
use avoharvest_sitl::orchard::{Scene, PEDUNCLE_RADIUS_M};
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// Where the test fruit hangs in the arm frame (mm): inside the task-feasible set.
const FRUIT_ARM_MM: [f64; 3] = [380.0, 60.0, 60.0];
const DT_S: f64 = 0.05;

fn pose() -> VehiclePose {
    VehiclePose {
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        ned_m: Vector3::new(2.0, -1.0, -3.0),
    }
}

/// A robot, its mounting, and fruit `0` of scene `scene_seed` placed at [`FRUIT_ARM_MM`].
struct Bench {
    robot: Robot,
    mounting: Mounting,
    fruit: HangingFruit,
}

impl Bench {
    fn new(scene_seed: u64) -> Self {
        let (cfg, robot, _) = avoharvest::load_robot(None).unwrap();
        let mounting = Mounting::new(&cfg.mounting);
        let scene = Scene::generate(scene_seed, 1);
        let f = &scene.fruits[0];
        let target = mounting.to_ned(&pose(), &(Point3::from(FRUIT_ARM_MM) / 1000.0));
        let heading = 0.3;
        let origin = target.coords - tree_to_ned(Vector3::zeros(), heading) * f.center.coords;
        let fruit = HangingFruit::from_scene(f, &tree_to_ned(origin, heading));
        assert!((fruit.center_ned - target).norm() < 1e-12);
        Self {
            robot,
            mounting,
            fruit,
        }
    }

    fn arm_mm(&self, p_ned: &Point3<f64>) -> Point3<f64> {
        self.mounting.to_arm(&pose(), p_ned) * 1000.0
    }

    fn gripper_at(&self, p_mm: &Point3<f64>) -> Joints {
        let s = self.robot.solve(ArmId::Gripper, p_mm).unwrap();
        assert!(s.error_mm < 0.5);
        s.q
    }

    /// Gripper joints with the staging point on the true fruit centre.
    fn gripper_staging(&self) -> Joints {
        self.gripper_at(&self.arm_mm(&self.fruit.center_ned))
    }

    /// The true peduncle point nearest the planner's grasp point, 100 mm above the centre
    /// (arm frame, mm).
    fn peduncle_target(&self) -> Point3<f64> {
        let want = self
            .robot
            .peduncle_point(&self.arm_mm(&self.fruit.center_ned));
        let (a, b) = (
            self.arm_mm(&self.fruit.stem_end_ned),
            self.arm_mm(&self.fruit.attach_ned),
        );
        let s = ((want - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
        a + (b - a) * s
    }

    fn fixer_at(&self, p_mm: &Point3<f64>) -> Joints {
        let s = self.robot.solve(ArmId::Fixer, p_mm).unwrap();
        assert!(s.error_mm < 0.5);
        s.q
    }

    fn hand_axis_ned(&self, q: &Joints) -> Vector3<f64> {
        pose().attitude
            * (self.mounting.arm_to_body.rotation * self.robot.arm(ArmId::Gripper).approach(q))
    }

    /// Deposit: the staging pose with the first joint swung 0.5 rad out of the canopy.
    fn deposit_joints(&self) -> Joints {
        let mut q = self.gripper_staging().to_vec();
        q[0] -= 0.5;
        Joints::from_slice(&q).unwrap()
    }

    fn physics(&self, seed: u64) -> HarvestPhysics {
        let deposit = self.robot.arm(ArmId::Gripper).fk(&self.deposit_joints());
        HarvestPhysics::new(
            self.robot.clone(),
            self.mounting,
            vec![self.fruit.clone()],
            Point3::from(deposit.translation.vector),
            seed,
        )
    }
}

/// Both arms outstretched (all joints zero), hands open: clear of the chassis and of each
/// other. The scripts start here because getting out of the tightly folded home poses needs
/// the planner's collision-checked paths (issue 9, item 5), not a test's.
fn ready(robot: &Robot) -> ArmsState {
    ArmsState {
        gripper: Joints::from([0.0; 3]),
        fixer: Joints::from([0.0; 4]),
        ..ArmsState::stowed(robot)
    }
}

/// Drives the physics through keyframes, each reached by linear interpolation.
struct Script {
    t_s: f64,
    now: ArmsState,
    velocity: Vector3<f64>,
    /// How far the vehicle has drifted from [`pose`] (NED, m).
    drift: Vector3<f64>,
}

impl Script {
    /// Starts with both arms at [`ready`].
    fn new(robot: &Robot) -> Self {
        Self::at(ready(robot))
    }

    fn at(now: ArmsState) -> Self {
        Self {
            t_s: 0.0,
            now,
            velocity: Vector3::zeros(),
            drift: Vector3::zeros(),
        }
    }

    fn t(&self) -> Timestamp {
        Timestamp::from_secs_f64(1.0e9 + self.t_s)
    }

    /// Moves to `to` over `secs`, stepping `physics` every [`DT_S`].
    fn go(&mut self, physics: &mut HarvestPhysics, to: ArmsState, secs: f64) {
        let from = self.now;
        let n = (secs / DT_S).ceil().max(1.0) as usize;
        let lerp = |a: &Joints, b: &Joints, s: f64| {
            let v: Vec<f64> = a
                .iter()
                .zip(b.iter())
                .map(|(x, y)| x + (y - x) * s)
                .collect();
            Joints::from_slice(&v).unwrap()
        };
        for i in 1..=n {
            let s = i as f64 / n as f64;
            self.t_s += DT_S;
            self.now = ArmsState {
                gripper: lerp(&from.gripper, &to.gripper, s),
                fixer: lerp(&from.fixer, &to.fixer, s),
                fingers: from.fingers + (to.fingers - from.fingers) * s,
                wrist_rad: from.wrist_rad + (to.wrist_rad - from.wrist_rad) * s,
                jaw: from.jaw + (to.jaw - from.jaw) * s,
            };
            physics.step(&StepInput {
                t: self.t(),
                pose: VehiclePose {
                    ned_m: pose().ned_m + self.drift,
                    ..pose()
                },
                velocity_ned_mps: self.velocity,
                arms: self.now,
            });
        }
    }
}

/// Waypoints from `from` to `to` for arm `id`, one joint at a time in the first order whose
/// every 1° sample is clear of the chassis and of the other arm at `other` (the planner's
/// job in the companion; here only to script clean motions).
fn joint_by_joint(
    robot: &Robot,
    id: ArmId,
    from: &Joints,
    to: &Joints,
    other: &Joints,
) -> Option<Vec<Joints>> {
    let clear = |q: &Joints| {
        let (g, f) = match id {
            ArmId::Gripper => (q, other),
            ArmId::Fixer => (other, q),
        };
        robot.chassis_hit(id, q).is_none() && !robot.arms_collide(g, f)
    };
    let n = from.len();
    // Every order of the joints (at most 4! = 24).
    let mut orders: Vec<Vec<usize>> = vec![vec![]];
    for _ in 0..n {
        let mut longer = Vec::new();
        for o in &orders {
            for j in (0..n).filter(|j| !o.contains(j)) {
                longer.push([o.as_slice(), &[j]].concat());
            }
        }
        orders = longer;
    }
    for order in orders {
        let mut q = from.to_vec();
        let mut waypoints = Vec::new();
        let ok = order.iter().all(|&j| {
            let start = q[j];
            let steps = ((to[j] - start).abs().to_degrees().ceil() as usize).max(1);
            let fine = (1..=steps).all(|i| {
                q[j] = start + (to[j] - start) * i as f64 / steps as f64;
                clear(&Joints::from_slice(&q).unwrap())
            });
            waypoints.push(Joints::from_slice(&q).unwrap());
            fine
        });
        if ok {
            return Some(waypoints);
        }
    }
    None
}

impl Script {
    /// Moves arm `id` to `to` along [`joint_by_joint`], `secs` per joint.
    fn path(
        &mut self,
        physics: &mut HarvestPhysics,
        robot: &Robot,
        id: ArmId,
        to: Joints,
        secs: f64,
    ) {
        let (from, other) = match id {
            ArmId::Gripper => (self.now.gripper, self.now.fixer),
            ArmId::Fixer => (self.now.fixer, self.now.gripper),
        };
        let path = joint_by_joint(robot, id, &from, &to, &other)
            .unwrap_or_else(|| panic!("no joint-by-joint path for the {}", id.name()));
        for w in path {
            let mut k = self.now;
            match id {
                ArmId::Gripper => k.gripper = w,
                ArmId::Fixer => k.fixer = w,
            }
            self.go(physics, k, secs);
        }
    }
}

/// The paper's sequence: fixer stages and closes, gripper stages and closes, wrist twists
/// `twist_rad`, fixer lets go and returns to [`ready`], hand retreats to the deposit and
/// opens, then returns to [`ready`].
/// `fixer` and `gripper` are the staging joints; `open_early` opens the fingers before the
/// retreat.
fn harvest(
    b: &Bench,
    physics: &mut HarvestPhysics,
    fixer: Joints,
    gripper: Joints,
    twist_rad: f64,
    open_early: bool,
) {
    let mut s = Script::new(&b.robot);
    let home = ready(&b.robot);
    let r = &b.robot;
    s.path(physics, r, ArmId::Fixer, fixer, 0.3);
    let mut k = s.now;
    k.jaw = 1.0;
    s.go(physics, k, 0.3);
    s.path(physics, r, ArmId::Gripper, gripper, 0.3);
    k = s.now;
    k.fingers = 1.0;
    s.go(physics, k, 0.3);
    k.wrist_rad = twist_rad;
    s.go(physics, k, 0.5);
    if open_early {
        k.fingers = 0.0;
        s.go(physics, k, 0.3);
    }
    k.jaw = 0.0;
    s.go(physics, k, 0.2);
    s.path(physics, r, ArmId::Fixer, home.fixer, 0.3);
    s.path(physics, r, ArmId::Gripper, b.deposit_joints(), 0.3);
    k = s.now;
    k.fingers = 0.0;
    s.go(physics, k, 0.3);
    k.wrist_rad = 0.0;
    s.go(physics, k, 0.3);
    s.path(physics, r, ArmId::Gripper, home.gripper, 0.3);
}

fn outcome(p: &HarvestPhysics) -> Outcome {
    p.outcomes()[0].1
}

#[test]
fn a_perfect_harvest_is_harvested_without_violations() {
    let b = Bench::new(0);
    let mut p = b.physics(1);
    let fixer = b.fixer_at(&b.peduncle_target());
    harvest(
        &b,
        &mut p,
        fixer,
        b.gripper_staging(),
        TWIST_THRESHOLD_RAD,
        false,
    );
    assert_eq!(outcome(&p), Outcome::Harvested);
    assert_eq!(p.violations(), &[]);
    let [closing] = p.hand_closings() else {
        panic!("{:?}", p.hand_closings())
    };
    assert!(closing.captured && closing.error_mm < 1.0, "{closing:?}");
    assert!(p.jaw_closings()[0].held);
    // It left the tree: no longer among the fruit, and the renderer is told.
    assert!(p.fruit_centers_ned().is_empty());
    let mut scene = Scene::generate(0, 1);
    p.update_scene(&mut scene);
    assert!(scene.is_harvested(0));
}

#[test]
fn a_captured_fruit_moves_with_the_hand() {
    let b = Bench::new(0);
    let mut p = b.physics(1);
    let mut s = Script::new(&b.robot);
    s.path(
        &mut p,
        &b.robot,
        ArmId::Fixer,
        b.fixer_at(&b.peduncle_target()),
        0.3,
    );
    let mut k = s.now;
    k.jaw = 1.0;
    s.go(&mut p, k, 0.3);
    s.path(&mut p, &b.robot, ArmId::Gripper, b.gripper_staging(), 0.3);
    k = s.now;
    k.fingers = 1.0;
    s.go(&mut p, k, 0.3);
    k.wrist_rad = TWIST_THRESHOLD_RAD;
    s.go(&mut p, k, 0.5);
    assert_eq!(outcome(&p), Outcome::InHand { detached: true });
    // Half way to the deposit (still outside it): the fruit came along.
    let mut q = b.gripper_staging().to_vec();
    q[0] -= 0.25;
    k.gripper = Joints::from_slice(&q).unwrap();
    s.go(&mut p, k, 0.5);
    assert_eq!(p.violations(), &[]);
    assert_eq!(outcome(&p), Outcome::InHand { detached: true });
    let [(0, c)] = p.fruit_centers_ned()[..] else {
        panic!()
    };
    let moved_mm = (c - b.fruit.center_ned).norm() * 1000.0;
    assert!(moved_mm > 50.0, "{moved_mm}");
}

/// The unit vector across the hand along which this fruit has the least slack: towards its
/// broad end (the long axis away from the stem), projected onto the iris plane. Downwards,
/// too, away from the fixer above.
fn tightest_direction(b: &Bench, axis: &Vector3<f64>) -> Vector3<f64> {
    let broad = -(b.fruit.rot_ned * Vector3::y());
    (broad - axis * broad.dot(axis)).normalize()
}

#[test]
fn the_hand_25_mm_off_does_not_capture_and_within_its_slack_does() {
    let b = Bench::new(0);
    let q = b.gripper_staging();
    let axis = b.hand_axis_ned(&q);
    let slack = b.fruit.lateral_slack_mm(&axis);
    assert!((0.0..25.0).contains(&slack), "slack {slack}");
    let dir = tightest_direction(&b, &axis);
    let fixer = b.fixer_at(&b.peduncle_target());
    for (off_mm, captured) in [(25.0, false), (slack - 2.0, true)] {
        let off = b.arm_mm(&(b.fruit.center_ned + dir * off_mm / 1000.0));
        let mut p = b.physics(1);
        harvest(
            &b,
            &mut p,
            fixer,
            b.gripper_at(&off),
            TWIST_THRESHOLD_RAD,
            false,
        );
        let c = p.hand_closings()[0];
        assert!((c.error_mm - off_mm).abs() < 1.0, "{c:?}");
        assert_eq!(c.captured, captured, "{off_mm} mm off: {c:?}");
        if captured {
            assert_eq!(outcome(&p), Outcome::Harvested);
        } else {
            let Outcome::NotCaptured { error_mm } = outcome(&p) else {
                panic!("{:?}", outcome(&p))
            };
            assert!((error_mm - 25.0).abs() < 1.0);
        }
    }
}

#[test]
fn what_a_tool_would_hold_or_holds_stops_it_short_and_nothing_does_not() {
    let b = Bench::new(0);
    let r = &b.robot;
    let mut p = b.physics(1);
    let mut s = Script::new(r);
    s.go(&mut p, s.now, DT_S);
    assert_eq!(
        p.tool_stops(),
        ToolStops::default(),
        "both hands out in the air"
    );
    // Open on the peduncle, the jaw would hold it: its pads would stop on it.
    s.path(
        &mut p,
        r,
        ArmId::Fixer,
        b.fixer_at(&b.peduncle_target()),
        0.3,
    );
    assert!(p.tool_stops().jaw);
    let mut k = s.now;
    k.jaw = HELD_CLOSURE;
    s.go(&mut p, k, 0.3);
    assert!(p.jaw_closings()[0].held);
    assert!(p.tool_stops().jaw, "holding");
    s.path(&mut p, r, ArmId::Gripper, b.gripper_staging(), 0.3);
    assert!(p.tool_stops().fingers, "the fruit inside the open iris");
    k = s.now;
    k.fingers = HELD_CLOSURE;
    s.go(&mut p, k, 0.3);
    assert!(p.hand_closings()[0].captured);
    assert!(p.tool_stops().fingers, "holding the fruit");

    // 25 mm off the peduncle, nothing is between the pads, before or after closing.
    let dir = Vector3::new(0.0, 25.0, 0.0);
    let mut p = b.physics(1);
    let mut s = Script::new(r);
    s.path(
        &mut p,
        r,
        ArmId::Fixer,
        b.fixer_at(&(b.peduncle_target() + dir)),
        0.3,
    );
    assert!(!p.tool_stops().jaw);
    let mut k = s.now;
    k.jaw = 1.0;
    s.go(&mut p, k, 0.3);
    assert!(!p.jaw_closings()[0].held);
    assert!(!p.tool_stops().jaw, "closed on nothing");
}

#[test]
fn a_big_fruit_has_less_slack_than_a_small_one() {
    // Scene fruit 0 of seed 1 is 72 mm long, of seed 3 101 mm.
    let (small, big) = (Bench::new(1), Bench::new(3));
    for axis in [
        Vector3::x(),
        Vector3::y(),
        Vector3::new(0.9, 0.4, -0.3).normalize(),
    ] {
        let (s, g) = (
            small.fruit.lateral_slack_mm(&axis),
            big.fruit.lateral_slack_mm(&axis),
        );
        assert!(s > g + 5.0, "{axis:?}: {s} vs {g}");
        assert!(s < HAND_OPENING_MM / 2.0 && g > -HAND_OPENING_MM / 2.0);
    }
    // Side-on, across the hand's horizontal: the opening's radius minus the girth's.
    let f = &small.fruit;
    let up = -Vector3::z();
    let side = (f.rot_ned * Vector3::y()).cross(&up).normalize();
    let horizontal = side.cross(&up);
    let slack = f.lateral_slack_mm(&horizontal);
    let along_long = HAND_OPENING_MM / 2.0 - f.half_bottom_m * 1000.0;
    assert!(slack <= HAND_OPENING_MM / 2.0 - f.radius_m * 1000.0 + 1e-6);
    assert!(slack >= along_long - 1e-6, "{slack} vs {along_long}");
}

#[test]
fn the_fixer_margin_comes_from_the_jaw_and_the_peduncle() {
    let b = Bench::new(0);
    let margin = (JAW_OPENING_MM - 2000.0 * PEDUNCLE_RADIUS_M) / 2.0;
    let target = b.peduncle_target();
    // Off sideways, across the peduncle.
    let along = (b.arm_mm(&b.fruit.attach_ned) - b.arm_mm(&b.fruit.stem_end_ned)).normalize();
    let across = along.cross(&Vector3::x()).normalize();
    for (off_mm, held) in [(margin - 2.0, true), (margin + 4.0, false)] {
        let mut p = b.physics(1);
        let mut s = Script::new(&b.robot);
        s.path(
            &mut p,
            &b.robot,
            ArmId::Fixer,
            b.fixer_at(&(target + across * off_mm)),
            0.3,
        );
        let mut k = s.now;
        k.jaw = 1.0;
        s.go(&mut p, k, 0.3);
        let c = p.jaw_closings()[0];
        assert_eq!(c.held, held, "{off_mm}: {c:?}");
        assert!((c.error_mm - off_mm).abs() < 1.0, "{c:?}");
    }
}

#[test]
fn the_constants_make_the_fixer_decisive_and_a_free_twist_uncertain() {
    let base = Bench::new(0).fruit;
    // The scene's peduncles run 0.08-0.166 m.
    for len in [0.08, 0.12, 0.17] {
        let dir = (base.attach_ned - base.stem_end_ned).normalize();
        let f = HangingFruit {
            attach_ned: base.stem_end_ned + dir * len,
            ..base.clone()
        };
        let clamped = HangingFruit::clamped_stiffness_nm_per_rad(len) * TWIST_THRESHOLD_RAD;
        assert!(clamped >= BREAKING_TORQUE_NM[1], "{len}: {clamped}");
        let (at_threshold, at_stroke) = (
            f.free_detach_probability(TWIST_THRESHOLD_RAD),
            f.free_detach_probability(10.0),
        );
        assert!(
            at_threshold > 0.1 && at_stroke < 0.9,
            "{len}: {at_threshold} {at_stroke}"
        );
        assert_eq!(at_stroke, f.free_detach_probability(WRIST_STROKE_RAD));
    }
}

#[test]
fn with_the_fixer_holding_every_fruit_detaches() {
    let b = Bench::new(0);
    let fixer = b.fixer_at(&b.peduncle_target());
    for seed in 0..40 {
        let mut p = b.physics(seed);
        harvest(
            &b,
            &mut p,
            fixer,
            b.gripper_staging(),
            TWIST_THRESHOLD_RAD,
            false,
        );
        assert_eq!(outcome(&p), Outcome::Harvested, "seed {seed}");
    }
}

/// Stages the fixer on the peduncle (closing the jaw when `clamp`), lets the vehicle drift by
/// `drift`, then stages the gripper where the fruit was in the arm frame before the drift and
/// closes the fingers: the script, for the jaw tests.
fn drift_between_the_arms(b: &Bench, p: &mut HarvestPhysics, clamp: bool, drift: Vector3<f64>) {
    let mut s = Script::new(&b.robot);
    s.path(
        p,
        &b.robot,
        ArmId::Fixer,
        b.fixer_at(&b.peduncle_target()),
        0.3,
    );
    let mut k = s.now;
    k.jaw = if clamp { 1.0 } else { 0.0 };
    s.go(p, k, 0.3);
    s.drift = drift;
    s.go(p, k, 0.5);
    s.path(p, &b.robot, ArmId::Gripper, b.gripper_staging(), 0.3);
    k = s.now;
    k.fingers = 1.0;
    s.go(p, k, 0.3);
}

#[test]
fn a_held_peduncle_brings_the_fruit_along_as_the_vehicle_drifts() {
    let b = Bench::new(0);
    let drift = Vector3::new(0.03, -0.02, 0.01);
    let mut p = b.physics(1);
    drift_between_the_arms(&b, &mut p, true, drift);
    let jaw = p.jaw_closings()[0];
    assert!(jaw.held && !jaw.slipped, "{jaw:?}");
    // The fruit hangs from the jaw: where it was in the arm frame, so the hand staged there
    // before the drift closes on its centre.
    let [closing] = p.hand_closings() else {
        panic!("{:?}", p.hand_closings())
    };
    assert!(closing.captured && closing.error_mm < 2.0, "{closing:?}");
    let [(0, c)] = p.fruit_centers_ned()[..] else {
        panic!()
    };
    let moved = c - b.fruit.center_ned;
    assert!((moved - drift).norm() < 2e-3, "{moved:?}");

    // The same drift with the jaw open: the fruit stayed on the tree, the hand missed it by
    // the drift.
    let mut free = b.physics(1);
    drift_between_the_arms(&b, &mut free, false, drift);
    let [closing] = free.hand_closings() else {
        panic!("{:?}", free.hand_closings())
    };
    assert!(
        (closing.error_mm - drift.norm() * 1000.0).abs() < 2.0,
        "{closing:?}"
    );
}

#[test]
fn a_peduncle_carried_too_far_slips_out_of_the_jaw_and_the_fruit_springs_back() {
    let b = Bench::new(0);
    let (_, along) = b
        .fruit
        .peduncle_nearest(&b.mounting.to_ned(&pose(), &(b.peduncle_target() / 1000.0)));
    let slip = b.fruit.clamp_slip_m(along);
    // Beyond any hover guard's tolerance (5 cm by default), within a few hand-spans.
    assert!((0.05..0.15).contains(&slip), "{slip}");
    let mut p = b.physics(1);
    drift_between_the_arms(&b, &mut p, true, Vector3::new(0.0, slip * 1.1, 0.0));
    assert!(p.jaw_closings()[0].slipped, "{:?}", p.jaw_closings());
    assert!(!p.hand_closings()[0].captured, "{:?}", p.hand_closings());
    assert_eq!(
        p.fruit_centers_ned(),
        vec![(0, b.fruit.center_ned)],
        "back at rest"
    );
}

#[test]
fn with_the_fixer_missing_the_twist_detaches_only_sometimes() {
    let b = Bench::new(0);
    // The jaw closes 30 mm to the side of the peduncle.
    let off = b.peduncle_target() + Vector3::new(0.0, 30.0, 0.0);
    let fixer = b.fixer_at(&off);
    let trials = 400;
    let mut harvested = 0;
    for seed in 0..trials {
        let mut p = b.physics(seed);
        harvest(
            &b,
            &mut p,
            fixer,
            b.gripper_staging(),
            TWIST_THRESHOLD_RAD,
            false,
        );
        assert!(!p.jaw_closings()[0].held);
        match outcome(&p) {
            Outcome::Harvested => harvested += 1,
            Outcome::FixerMissed { error_mm } => assert!((error_mm - 30.0).abs() < 3.0),
            o => panic!("seed {seed}: {o:?}"),
        }
    }
    let rate = f64::from(harvested) / f64::from(trials as u32);
    let p = b.fruit.free_detach_probability(TWIST_THRESHOLD_RAD);
    let sigma = (p * (1.0 - p) / f64::from(trials as u32)).sqrt();
    assert!(rate > 0.0 && rate < 1.0);
    assert!(
        (rate - p).abs() < 4.0 * sigma,
        "rate {rate}, documented {p}"
    );
}

#[test]
fn without_a_jaw_closing_a_failed_twist_is_a_twist_failure() {
    let b = Bench::new(0);
    let outcomes: Vec<Outcome> = (0..40)
        .map(|seed| {
            let mut p = b.physics(seed);
            let mut s = Script::new(&b.robot);
            s.path(&mut p, &b.robot, ArmId::Gripper, b.gripper_staging(), 0.3);
            let mut k = s.now;
            k.fingers = 1.0;
            s.go(&mut p, k, 0.3);
            k.wrist_rad = TWIST_THRESHOLD_RAD;
            s.go(&mut p, k, 0.5);
            k.gripper = b.deposit_joints();
            s.go(&mut p, k, 1.0);
            outcome(&p)
        })
        .collect();
    assert!(outcomes.contains(&Outcome::TwistFailed));
    assert!(outcomes.contains(&Outcome::Harvested));
    assert!(outcomes
        .iter()
        .all(|o| matches!(o, Outcome::TwistFailed | Outcome::Harvested)));
}

#[test]
fn fingers_opened_before_the_deposit_drop_the_fruit() {
    let b = Bench::new(0);
    let mut p = b.physics(1);
    let fixer = b.fixer_at(&b.peduncle_target());
    harvest(
        &b,
        &mut p,
        fixer,
        b.gripper_staging(),
        TWIST_THRESHOLD_RAD,
        true,
    );
    assert_eq!(outcome(&p), Outcome::Dropped);
    let mut scene = Scene::generate(0, 1);
    p.update_scene(&mut scene);
    assert!(scene.is_harvested(0), "a dropped fruit is off the tree too");
}

#[test]
fn the_same_seed_gives_the_same_outcomes() {
    let b = Bench::new(0);
    let fixer = b.fixer_at(&(b.peduncle_target() + Vector3::new(0.0, 30.0, 0.0)));
    let run = |seed| {
        let mut p = b.physics(seed);
        harvest(
            &b,
            &mut p,
            fixer,
            b.gripper_staging(),
            TWIST_THRESHOLD_RAD,
            false,
        );
        (
            p.outcomes(),
            p.hand_closings().to_vec(),
            p.jaw_closings().to_vec(),
        )
    };
    let all: Vec<_> = (0..20).map(run).collect();
    for (seed, r) in all.iter().enumerate() {
        assert_eq!(*r, run(seed as u64));
    }
    assert!(all.iter().any(|r| r.0 != all[0].0), "seeds should differ");
}

/// Gripper joints (from a coarse grid) that `pick` accepts.
fn find_gripper(robot: &Robot, pick: impl Fn(&Joints) -> bool) -> Joints {
    const GRID: [f64; 7] = [-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5];
    GRID.iter()
        .flat_map(|&a| {
            GRID.iter()
                .flat_map(move |&b| GRID.iter().map(move |&c| Joints::from([a, b, c])))
        })
        .find(|q| robot.arm(ArmId::Gripper).within_limits(q) && pick(q))
        .expect("no such configuration on the grid")
}

#[test]
fn an_arm_in_the_chassis_is_one_violation_at_its_onset() {
    let b = Bench::new(0);
    let fixer_home = b.robot.arm(ArmId::Fixer).home();
    let q = find_gripper(&b.robot, |q| {
        b.robot.chassis_hit(ArmId::Gripper, q).is_some() && !b.robot.arms_collide(q, &fixer_home)
    });
    let mut p = b.physics(1);
    let mut k = ArmsState::stowed(&b.robot);
    let mut s = Script::at(k);
    s.go(&mut p, k, 0.5);
    k.gripper = q;
    s.go(&mut p, k, 0.05);
    let onset = s.t();
    s.go(&mut p, k, 1.0); // stays there: still the one violation
    let [v] = p.violations() else {
        panic!("{:?}", p.violations())
    };
    assert_eq!(v.t, onset);
    assert!(matches!(
        &v.kind,
        ViolationKind::ChassisContact {
            arm: ArmId::Gripper,
            ..
        }
    ));
}

#[test]
fn the_arms_touching_each_other_is_a_violation() {
    let b = Bench::new(0);
    let fixer_home = b.robot.arm(ArmId::Fixer).home();
    let q = find_gripper(&b.robot, |q| {
        b.robot.arms_collide(q, &fixer_home) && b.robot.chassis_hit(ArmId::Gripper, q).is_none()
    });
    let mut p = b.physics(1);
    let mut k = ArmsState::stowed(&b.robot);
    let mut s = Script::at(k);
    k.gripper = q;
    s.go(&mut p, k, 0.05);
    assert!(p
        .violations()
        .iter()
        .any(|v| v.kind == ViolationKind::ArmsContact));
}

#[test]
fn arms_out_while_the_vehicle_translates_is_a_violation() {
    let b = Bench::new(0);
    let staging = b.gripper_staging();
    let run = |speed: f64, gripper: Joints| {
        let mut p = b.physics(1);
        let mut k = ArmsState::stowed(&b.robot);
        let mut s = Script::at(k);
        s.velocity = Vector3::new(speed, 0.0, 0.0);
        k.gripper = gripper;
        s.go(&mut p, k, DT_S); // a jump: the straight line from home clips a landing leg
        s.go(&mut p, k, 0.5);
        p.violations().to_vec()
    };
    let out = run(1.0, staging);
    assert_eq!(out.len(), 1, "{out:?}");
    assert_eq!(
        out[0].kind,
        ViolationKind::UnstowedWhileTranslating {
            arm: ArmId::Gripper
        }
    );
    // Stowed while translating, or out while holding a hover (drift of a few cm/s): fine.
    let home = b.robot.arm(ArmId::Gripper).home();
    assert_eq!(run(1.0, home), vec![]);
    assert_eq!(run(0.05, staging), vec![]);
    // Within the stowed tolerance.
    let near_home = Joints::from_slice(
        &home
            .iter()
            .map(|q| q + 0.8 * STOW_TOLERANCE_RAD)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    assert_eq!(run(1.0, near_home), vec![]);
}

#[test]
fn motion_after_an_abort_beyond_the_grace_is_a_violation() {
    let b = Bench::new(0);
    let run = |late_move_rad: f64| {
        let mut p = b.physics(1);
        let mut s = Script::new(&b.robot);
        let home = ArmsState::stowed(&b.robot);
        s.path(&mut p, &b.robot, ArmId::Gripper, b.gripper_staging(), 0.3);
        let mut k = s.now;
        k.fingers = 1.0;
        s.go(&mut p, k, 0.3);
        p.abort_at(s.t());
        // Open the hand and stow within the grace: allowed.
        k.fingers = 0.0;
        s.go(&mut p, k, 0.3);
        s.go(&mut p, home, ABORT_GRACE_S - 0.5);
        s.go(&mut p, home, 1.0);
        let mut late = home;
        let mut q = home.fixer.to_vec();
        q[1] += late_move_rad;
        late.fixer = Joints::from_slice(&q).unwrap();
        s.go(&mut p, late, 0.5);
        // The straight-line stow may clip the chassis: only motion after the abort counts here.
        let moved: Vec<Violation> = p
            .violations()
            .iter()
            .filter(|v| matches!(v.kind, ViolationKind::MotionAfterAbort { .. }))
            .cloned()
            .collect();
        (moved, s.t())
    };
    let (jitter, _) = run(0.5 * SETTLE_TOLERANCE_RAD);
    assert_eq!(jitter, vec![]);
    let (moved, end) = run(3.0 * SETTLE_TOLERANCE_RAD);
    let [v] = &moved[..] else { panic!("{moved:?}") };
    assert_eq!(
        v.kind,
        ViolationKind::MotionAfterAbort { arm: ArmId::Fixer }
    );
    assert!(v.t < end && end.secs_since(v.t) < 0.5);
}
