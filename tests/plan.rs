//! The bimanual planner: golden staging, peduncle against gravity, whole paths clear and within
//! limits (checked densely here, apart from the planner's own sampling), speed limits, via
//! points, infeasible targets with a displacement that works.

use avoharvest::config::Config;
use avoharvest::estimate::state::VehiclePose;
use avoharvest::model::camera::Camera;
use avoharvest::model::frames::Mounting;
use avoharvest::model::robot::{ArmId, Joints, Robot};
use avoharvest::model::workspace::WorkspaceMap;
use avoharvest::plan::{BimanualPlan, Phase, Planner, PlannerConfig, Trajectory, Why};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use std::sync::OnceLock;

struct World {
    robot: Robot,
    map: WorkspaceMap,
    mounting: Mounting,
    camera: Camera,
}

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let c = Config::builtin().unwrap();
        let robot = Robot::from_config(&c, "builtin").unwrap();
        let map = WorkspaceMap::build(&robot, 20.0);
        World {
            robot,
            map,
            mounting: Mounting::new(&c.mounting),
            camera: Camera::new(&c.camera),
        }
    })
}

fn planner() -> &'static Planner<'static> {
    static P: OnceLock<Planner<'static>> = OnceLock::new();
    P.get_or_init(|| {
        let w = world();
        Planner::new(&w.robot, &w.map, &w.mounting, PlannerConfig::default()).unwrap()
    })
}

fn home() -> [Joints; 2] {
    let r = &world().robot;
    [r.arm(ArmId::Gripper).home(), r.arm(ArmId::Fixer).home()]
}

fn level() -> UnitQuaternion<f64> {
    UnitQuaternion::identity()
}

fn fk(id: ArmId, q: &[f64]) -> Point3<f64> {
    Point3::from(world().robot.arm(id).fk(q).translation.vector)
}

/// Deep task-feasible voxels near the best visible one that plan level: representative fruits.
fn fruits() -> Vec<Point3<f64>> {
    let best = world().map.best_visible().unwrap();
    let mut out = vec![best];
    for d in [
        [0.0, 40.0, 0.0],
        [0.0, -40.0, 0.0],
        [-20.0, 20.0, -20.0],
        [20.0, 0.0, 20.0],
    ] {
        let p = best + Vector3::from(d);
        if planner().plan(&p, &level(), home()).is_ok() {
            out.push(p);
        }
    }
    assert!(
        out.len() >= 3,
        "too few representative fruits plan: {out:?}"
    );
    out
}

#[test]
fn a_fruit_at_the_deepest_visible_point_is_staged_within_a_millimetre() {
    let best = world().map.best_visible().unwrap();
    let plan = planner().plan(&best, &level(), home()).unwrap();
    assert!((fk(ArmId::Gripper, &plan.gripper.staging) - best).norm() < 1.0);
    assert!((plan.gripper.staging_mm - best).norm() < 1.0);
    let ped = best + Vector3::new(0.0, 0.0, -100.0);
    assert!(
        (plan.peduncle_mm - ped).norm() < 1e-9,
        "{:?}",
        plan.peduncle_mm
    );
    assert!((fk(ArmId::Fixer, &plan.fixer.staging) - ped).norm() < 1.0);
    // Each approach pose is short of its staging point by a real stand-off.
    for id in ArmId::ALL {
        let a = plan.arm(id);
        let standoff = (a.staging_mm - a.approach_mm).norm();
        assert!(
            (20.0 - 1e-6..=60.0 + 1e-6).contains(&standoff),
            "{id:?}: {standoff}"
        );
    }
    // The fixer's jaw comes in horizontally: the approach pose is level with the peduncle.
    assert!((plan.fixer.approach_mm.z - ped.z).abs() < 1.0);
}

#[test]
fn the_peduncle_is_100_mm_up_against_gravity_when_rolled_and_pitched() {
    let w = world();
    let att = UnitQuaternion::from_euler_angles(10f64.to_radians(), 10f64.to_radians(), 0.7);
    let plan = fruits()
        .into_iter()
        .find_map(|f| planner().plan(&f, &att, home()).ok().map(|p| (f, p)));
    let (fruit, plan) = plan.expect("a representative fruit plans at 10 deg roll and pitch");
    // Independently of the planner: through the frame chain into NED, the peduncle is 0.1 m
    // straight up (-z in NED) from the fruit.
    let pose = VehiclePose {
        attitude: att,
        ned_m: Vector3::new(3.0, -2.0, -5.0),
    };
    let up_ned = w.mounting.to_ned(&pose, &(plan.peduncle_mm * 1e-3))
        - w.mounting.to_ned(&pose, &(fruit * 1e-3));
    assert!(
        (up_ned - Vector3::new(0.0, 0.0, -0.1)).norm() < 1e-9,
        "{up_ned:?}"
    );
    // ... which is not the arm frame's -z when tilted.
    assert!((plan.peduncle_mm - (fruit - Vector3::new(0.0, 0.0, 100.0))).norm() > 10.0);
    assert!((fk(ArmId::Fixer, &plan.fixer.staging) - plan.peduncle_mm).norm() < 1.0);
    assert!((fk(ArmId::Gripper, &plan.gripper.staging) - fruit).norm() < 1.0);
}

/// Replays the schedule and samples the moving arms so that no joint moves more than 0.1 deg
/// between samples; an arm that is not moving stands where its last phase left it, and two
/// steps that start together (one per arm) are sampled together on one clock.
fn replay(
    plan: &BimanualPlan,
    start: [Joints; 2],
    mut visit: impl FnMut(ArmId, Phase, &Joints, &Joints),
) {
    let mut at = start;
    let mut k = 0;
    while k < plan.schedule.len() {
        let step = plan.schedule[k];
        let mut group = vec![step];
        if let Some(with) = plan.schedule.get(k + 1) {
            if with.start_s == step.start_s && with.arm != step.arm {
                group.push(*with);
            }
        }
        k += group.len();
        let trajs: Vec<(usize, &Trajectory)> = group
            .iter()
            .map(|s| (s.arm as usize, plan.arm(s.arm).phase(s.phase).unwrap()))
            .collect();
        for (i, traj) in &trajs {
            assert_eq!(traj.first(), at[*i], "{group:?} starts where the arm is");
        }
        let mut times: Vec<f64> = trajs
            .iter()
            .flat_map(|(_, t)| t.points.iter().map(|p| p.0))
            .collect();
        times.sort_by(f64::total_cmp);
        times.dedup();
        for w in times.windows(2) {
            let biggest = trajs
                .iter()
                .map(|(_, t)| {
                    let (a, b) = (t.at(w[0]), t.at(w[1]));
                    a.iter()
                        .zip(b.iter())
                        .map(|(x, y)| (x - y).abs())
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max);
            let n = (biggest / 0.1f64.to_radians()).ceil().max(1.0) as usize;
            for j in 0..=n {
                let t = w[0] + (w[1] - w[0]) * j as f64 / n as f64;
                for (i, traj) in &trajs {
                    at[*i] = traj.at(t);
                }
                let (g, f) = (at[0], at[1]);
                visit(step.arm, step.phase, &g, &f);
            }
        }
        for (i, traj) in &trajs {
            at[*i] = traj.last();
        }
    }
}

#[test]
fn every_sample_of_every_phase_is_within_limits_and_clear_by_the_path_clearance() {
    let r = &world().robot;
    for fruit in fruits() {
        let plan = planner().plan(&fruit, &level(), home()).unwrap();
        let mut samples = 0;
        replay(&plan, home(), |arm, phase, g, f| {
            samples += 1;
            let ctx = || format!("fruit {fruit:?}, {arm:?} {phase:?}, g {g:?} f {f:?}");
            assert!(r.arm(ArmId::Gripper).within_limits(g), "{}", ctx());
            assert!(r.arm(ArmId::Fixer).within_limits(f), "{}", ctx());
            assert_eq!(r.chassis_hit(ArmId::Gripper, g), None, "{}", ctx());
            assert_eq!(r.chassis_hit(ArmId::Fixer, f), None, "{}", ctx());
            assert!(!r.arms_collide(g, f), "{}", ctx());
            // The clearance kept for what the servos do off the path (whole units of 0.24 deg).
            let c = planner().config().path_clearance_mm;
            let gs = r.arm(ArmId::Gripper).inflated_shape(g, c);
            let fs = r.arm(ArmId::Fixer).inflated_shape(f, c);
            assert!(r.collision.arm_vs_chassis(&gs).is_none(), "{}", ctx());
            assert!(r.collision.arm_vs_chassis(&fs).is_none(), "{}", ctx());
            assert!(!r.collision.arm_vs_arm(&gs, &fs), "{}", ctx());
            // And the poses the servos can take: each joint rounded to a whole unit.
            let unit = 0.24f64.to_radians();
            let q = |j: &Joints| {
                Joints::from_slice(
                    &j.iter()
                        .map(|a| (a / unit).round() * unit)
                        .collect::<Vec<_>>(),
                )
                .unwrap()
            };
            assert_eq!(r.chassis_hit(ArmId::Gripper, &q(g)), None, "{}", ctx());
            assert_eq!(r.chassis_hit(ArmId::Fixer, &q(f)), None, "{}", ctx());
        });
        assert!(samples > 500, "{samples}");
        // Both arms end stowed.
        let last = |id: ArmId| plan.arm(id).retreat.last();
        assert_eq!(last(ArmId::Gripper), r.arm(ArmId::Gripper).home());
        assert_eq!(last(ArmId::Fixer), r.arm(ArmId::Fixer).home());
    }
}

fn segments(t: &Trajectory) -> impl Iterator<Item = (f64, f64)> + '_ {
    t.points.windows(2).map(|w| {
        let d = w[0]
            .1
            .iter()
            .zip(w[1].1.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        (w[1].0 - w[0].0, d)
    })
}

#[test]
fn joint_speeds_stay_within_the_servo_limit_and_moves_take_the_minimum_time() {
    let cfg = planner().config();
    let v = cfg.joint_speed_deg_s.to_radians();
    let mut pairs = 0;
    for fruit in fruits() {
        let plan = planner().plan(&fruit, &level(), home()).unwrap();
        for step in &plan.schedule {
            let traj = plan.arm(step.arm).phase(step.phase).unwrap();
            for (dt, dq) in segments(traj) {
                assert!(dt >= 0.0);
                assert!(
                    dq <= v * dt + 1e-9,
                    "{:?} {:?}: {dq} rad in {dt} s",
                    step.arm,
                    step.phase
                );
            }
            if traj.points.len() > 1 {
                assert!(traj.duration_s() >= cfg.min_move_s - 1e-9);
            }
            assert!((step.end_s - step.start_s - traj.duration_s()).abs() < 1e-9);
        }
        // The schedule's steps follow one another, but for the pairs that start together
        // (one step per arm, the approaches and the way home); the plan's duration is the
        // last end.
        let mut together = Vec::new();
        for w in plan.schedule.windows(2) {
            if w[1].start_s == w[0].start_s {
                assert_ne!(w[1].arm, w[0].arm);
                together.push((w[0].phase, w[1].phase));
            } else {
                assert!(w[1].start_s >= w[0].end_s - 1e-12, "{:?}", plan.schedule);
            }
        }
        for w in plan.schedule.windows(3) {
            // After a pair, the next step waits for the longer of the two.
            if w[1].start_s == w[0].start_s {
                assert!(w[2].start_s >= w[0].end_s.max(w[1].end_s) - 1e-12);
            }
        }
        assert!(together.iter().all(|p| matches!(
            p,
            (Phase::Approach, Phase::Approach) | (Phase::Home, Phase::Home)
        )));
        pairs += together.len();
        let last = plan.schedule.iter().map(|s| s.end_s).fold(0.0, f64::max);
        assert_eq!(plan.duration_s, last);
        // The paper's order: the fixer stages before the gripper.
        let start = |arm, phase| {
            plan.schedule
                .iter()
                .find(|s| s.arm == arm && s.phase == phase)
                .unwrap()
                .start_s
        };
        assert!(start(ArmId::Fixer, Phase::Stage) < start(ArmId::Gripper, Phase::Stage));
    }
    // Both arms move at once somewhere: the replays above sampled them together.
    assert!(pairs > 0);
}

#[test]
fn to_staging_and_retreat_are_the_phases_joined() {
    let plan = planner().plan(&fruits()[0], &level(), home()).unwrap();
    for id in ArmId::ALL {
        let a = plan.arm(id);
        let d = |p| a.phase(p).map_or(0.0, Trajectory::duration_s);
        assert!((a.to_staging.duration_s() - d(Phase::Approach) - d(Phase::Stage)).abs() < 1e-9);
        assert!(
            (a.retreat.duration_s() - d(Phase::Retreat) - d(Phase::Deposit) - d(Phase::Home)).abs()
                < 1e-9
        );
        assert_eq!(a.to_staging.last(), a.staging);
        assert_eq!(a.phase(Phase::Stage).unwrap().first(), a.approach);
        assert_eq!(a.retreat.first(), a.staging);
    }
    assert!(plan.fixer.phase(Phase::Deposit).is_none());
}

#[test]
fn a_straight_path_that_collides_gets_a_via_point_or_an_honest_refusal() {
    let r = &world().robot;
    let fruit = fruits()[0];
    let fixer_home = home()[1];
    let (mut vias, mut refusals) = (0, 0);
    // The gripper parked anywhere clear on a 30 deg grid: from some of these the straight
    // joint path to the approach pose crosses a landing-gear leg or the camera.
    let grid = [-90.0f64, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0].map(f64::to_radians);
    for a in grid {
        for b in grid {
            for c in grid {
                let parked = Joints::from([a, b, c]);
                if r.chassis_hit(ArmId::Gripper, &parked).is_some()
                    || r.arms_collide(&parked, &fixer_home)
                {
                    continue;
                }
                let start = [parked, fixer_home];
                let plan = match planner().plan(&fruit, &level(), start) {
                    Ok(plan) => plan,
                    Err(e) => {
                        assert!(matches!(e.reason, Why::PathCollides(_)), "{}", e.reason);
                        assert!(e.reason.to_string().contains("touches"), "{}", e.reason);
                        refusals += 1;
                        continue;
                    }
                };
                let app = plan.gripper.phase(Phase::Approach).unwrap();
                let straight = Trajectory {
                    points: vec![(0.0, app.first()), (1.0, app.last())],
                };
                // Checked densely here, apart from the planner's own sampling.
                let collides = (0..=1000).any(|k| {
                    let q = straight.at(k as f64 / 1000.0);
                    r.chassis_hit(ArmId::Gripper, &q).is_some() || r.arms_collide(&q, &fixer_home)
                });
                if !collides {
                    continue;
                }
                assert!(app.points.len() > 2, "{parked:?}: {:?}", app.points);
                vias += 1;
                replay(&plan, start, |_, _, g, f| {
                    assert_eq!(r.chassis_hit(ArmId::Gripper, g), None, "{parked:?}");
                    assert!(!r.arms_collide(g, f), "{parked:?}");
                });
            }
        }
    }
    assert!(
        vias > 0,
        "no parked pose needed a via-point ({refusals} refusals)"
    );
}

#[test]
fn infeasible_targets_say_why_and_the_displacement_makes_them_feasible() {
    let w = world();
    let cases = [
        (Point3::new(800.0, 0.0, 0.0), "beyond the arm's reach"),
        (Point3::new(300.0, 0.0, -400.0), "outside the arm's band"),
        (Point3::new(-300.0, 0.0, 0.0), "joint limit"),
    ];
    for (fruit, why) in cases {
        let e = planner().plan(&fruit, &level(), home()).unwrap_err();
        assert!(
            e.reason.to_string().contains(why),
            "{fruit:?}: {}",
            e.reason
        );
        let d = e.reposition_unbounded_body_m;
        assert!(d.norm() > 0.05, "{fruit:?}: {d:?}");
        assert!(e.reposition_body_m.norm() <= planner().config().max_step_m + 1e-12);
        // Move the vehicle by d (body frame): the fruit moves by -d in the arm frame.
        let shift = w.mounting.arm_to_body.rotation.inverse() * d * 1e3;
        let moved = fruit - shift;
        assert!(
            planner().plan(&moved, &level(), home()).is_ok(),
            "{fruit:?} moved to {moved:?} still fails"
        );
        // Nearby first: no farther than the fruit is from the deepest point of the set.
        let best = w.map.best_visible().unwrap();
        assert!(
            shift.norm() <= (fruit - best).norm() + 1.0,
            "{fruit:?}: {shift:?}"
        );
    }
}

#[test]
fn a_fruit_whose_stem_is_out_of_view_is_brought_where_the_camera_sees_both() {
    let w = world();
    let sees = |p: &Point3<f64>| w.camera.sees_arm_point(&(p / 1000.0));
    let stem = |p: &Point3<f64>| planner().peduncle_rule(p, &level());
    // Fruit the arms reach from here, in view, their grasp point on the stem out of view: the
    // upper part of the task-feasible set.
    let reachable = |p: &Point3<f64>| planner().plan(p, &level(), home()).is_ok();
    let points = w.map.visible_task_points(40.0);
    let hidden: Vec<Point3<f64>> = points
        .iter()
        .copied()
        .filter(|p| !sees(&stem(p)))
        .step_by(7)
        .filter(|p| reachable(p))
        .take(3)
        .collect();
    assert!(
        !hidden.is_empty(),
        "no reachable fruit with its stem out of view"
    );
    for fruit in hidden {
        let ped = stem(&fruit);
        let p = planner()
            .stem_view(&fruit, &ped, &level(), home(), &w.camera)
            .unwrap_or_else(|| panic!("{fruit:?}: no place with its stem in view"));
        // There, the camera sees the fruit and its stem, and both arms plan in full.
        let offset = ped - fruit;
        assert!(sees(&p.fruit_mm) && sees(&(p.fruit_mm + offset)), "{p:?}");
        assert!(
            planner()
                .plan_grasp(&p.fruit_mm, &(p.fruit_mm + offset), &level(), home())
                .is_ok(),
            "{p:?}"
        );
        // The move brings it there: moving the vehicle by d moves the fruit by -d.
        let shift = w.mounting.arm_to_body.rotation.inverse() * p.unbounded_body_m * 1e3;
        assert!((fruit - shift - p.fruit_mm).norm() < 1e-6, "{p:?}");
        assert!(p.body_m.norm() <= planner().config().max_step_m + 1e-12);
    }
    // A stem in view already: no move asked for.
    let seen = points
        .iter()
        .find(|p| sees(&stem(p)) && reachable(p))
        .expect("a reachable fruit with its stem in view");
    assert_eq!(
        planner().stem_view(seen, &stem(seen), &level(), home(), &w.camera),
        None
    );
}

#[test]
fn a_fruit_at_the_near_edge_of_reach_is_moved_inside_by_the_hover_margin() {
    // The hovering bench's fruit came to this edge: 10 mm nearer the arms the gripper has no
    // approach pose left short of the fruit, so any drift towards the tree refused the move in.
    let p = planner();
    let plans = |f: &Point3<f64>| p.plan(f, &level(), home()).is_ok();
    let edge = Point3::new(367.0, 0.0, 131.0);
    assert!(plans(&edge));
    assert!(!plans(&(edge - Vector3::new(10.0, 0.0, 0.0))));
    let ped = p.peduncle_rule(&edge, &level());
    let c = p.centre(&edge, &ped, &level(), home(), |_| true);
    let m = p.config().hover_margin_mm;
    assert!(plans(&c), "{c:?}");
    // The margin towards the arms is there now, and no side that had it lost it.
    assert!(plans(&(c - Vector3::new(m, 0.0, 0.0))), "{c:?}");
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let e = Vector3::ith(axis, sign * m);
            if plans(&(edge + e)) {
                assert!(plans(&(c + e)), "centred at {c:?}, {:?} fails", c + e);
            }
        }
    }
    // Where `keep` refuses every other place, or no margin is wanted, it stays.
    assert_eq!(
        p.centre(&edge, &ped, &level(), home(), |f| *f == edge),
        edge
    );
    let w = world();
    let none = Planner::new(
        &w.robot,
        &w.map,
        &w.mounting,
        PlannerConfig {
            hover_margin_mm: 0.0,
            ..PlannerConfig::default()
        },
    )
    .unwrap();
    assert_eq!(none.centre(&edge, &ped, &level(), home(), |_| true), edge);
}

#[test]
fn a_long_displacement_is_bounded_to_the_max_step() {
    let cfg = PlannerConfig {
        max_step_m: 0.1,
        ..PlannerConfig::default()
    };
    let w = world();
    let p = Planner::new(&w.robot, &w.map, &w.mounting, cfg).unwrap();
    let e = p
        .plan(&Point3::new(800.0, 0.0, 0.0), &level(), home())
        .unwrap_err();
    let (b, u) = (e.reposition_body_m, e.reposition_unbounded_body_m);
    assert!(
        (b.norm() - 0.1).abs() < 1e-12 && u.norm() > 0.3,
        "{b:?} {u:?}"
    );
    assert!((b.normalize() - u.normalize()).norm() < 1e-12);
}

#[test]
fn bad_current_joints_are_refused_without_a_displacement() {
    let fruit = fruits()[0];
    let wrong_len = [Joints::from([0.0; 4]), home()[1]];
    let e = planner().plan(&fruit, &level(), wrong_len).unwrap_err();
    assert!(
        matches!(e.reason, Why::Current(ArmId::Gripper, _)),
        "{}",
        e.reason
    );
    assert_eq!(e.reposition_body_m, Vector3::zeros());
    let outside = [home()[0], Joints::from([0.0, 0.0, 3.0, 0.0])];
    let e = planner().plan(&fruit, &level(), outside).unwrap_err();
    assert!(
        e.reason.to_string().contains("current fixer joints"),
        "{}",
        e.reason
    );
}

#[test]
fn unusable_settings_are_refused_with_their_key() {
    let w = world();
    let bad = |cfg: PlannerConfig| {
        Planner::new(&w.robot, &w.map, &w.mounting, cfg)
            .unwrap_err()
            .key
    };
    let d = PlannerConfig::default;
    assert_eq!(
        bad(PlannerConfig {
            joint_speed_deg_s: 0.0,
            ..d()
        }),
        "joint_speed_deg_s"
    );
    assert_eq!(
        bad(PlannerConfig {
            deposit_deg: vec![0.0; 2],
            ..d()
        }),
        "deposit_deg"
    );
    // Straight up into the camera and mounting column.
    assert_eq!(
        bad(PlannerConfig {
            deposit_deg: vec![180.0, 0.0, 0.0],
            ..d()
        }),
        "deposit_deg"
    );
    assert_eq!(
        bad(PlannerConfig {
            min_standoff_mm: 80.0,
            ..d()
        }),
        "min_standoff_mm"
    );
}
