//! Collision checking along whole trajectories, both arms on one clock.
//!
//! The bound: on a straight joint-space segment a point of the arm moves at most
//! `D = sum_i |dq_i| * rho_i`, where `rho_i` bounds the distance of the point from joint
//! `i`'s axis. Per part: link `k` (joint origin `k` to `k + 1`) moves with joints `0..=k`
//! only, and its points lie no farther from joint `i`'s axis than the link lengths from `i`
//! out to `k` (which DH fixes) plus its radius; the end-effector's, than all the lengths from
//! `i` out plus its radius.
//! So over a time interval every point of part `k` stays within `D_k / 2` of where it is at
//! the interval's middle: each part inflated by its own `D_k / 2` at the middle time contains
//! everything it sweeps. (One bound for the whole arm, the tip's, inflated the first link,
//! which hardly moves, into the mounting column beside it: half of a plan's intervals were
//! halvings for that.) Each interval is checked that way (both arms, against the chassis and
//! each other); intervals start with `max_k D_k <= step_mm` and are halved where the inflated
//! check touches something, until `max_k D_k <= floor_mm`, where a remaining touch counts as
//! a collision. Nothing between samples is missed, and the check is conservative by at most
//! `floor_mm / 2`.
//!
//! Every shape is inflated by `clearance_mm` on top: an arm never follows its planned path
//! exactly (servo positions are whole units of 0.24 deg, real servos lag and flex), and a
//! path the check let graze the landing gear touches it once the servos are a unit off.

use std::ops::Range;

use crate::model::collision::ArmShape;
use crate::model::robot::{ArmId, Joints, Robot, MAX_JOINTS};
use crate::plan::trajectory::{lerp, Trajectory};

/// What a trajectory touches, and when.
#[derive(Debug, Clone, PartialEq)]
pub struct Hit {
    /// Time on the checked clock (s).
    pub t_s: f64,
    /// What touches what.
    pub what: Contact,
}

/// The two things in contact.
#[derive(Debug, Clone, PartialEq)]
pub enum Contact {
    /// An arm and a named chassis shape.
    Chassis(ArmId, String),
    /// The two arms.
    Arms,
}

impl std::fmt::Display for Contact {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Contact::Chassis(arm, shape) => {
                write!(f, "the {} arm touches chassis shape '{shape}'", arm.name())
            }
            Contact::Arms => write!(f, "the gripper and fixer arms touch"),
        }
    }
}

/// Lever-arm bounds of one arm: `[part][joint]` (mm), links first, the end-effector last.
type Levers = [[f64; MAX_JOINTS]; MAX_JOINTS + 1];

/// The swept-volume checker for one robot.
#[derive(Debug, Clone)]
pub(crate) struct Sweep<'a> {
    robot: &'a Robot,
    /// Per arm: lever arm bound `rho_i` (mm) of each part about each joint's axis.
    rho: [Levers; 2],
    step_mm: f64,
    floor_mm: f64,
    /// Kept between each arm and everything else (mm).
    clearance_mm: f64,
}

impl<'a> Sweep<'a> {
    pub(crate) fn new(robot: &'a Robot, step_mm: f64, floor_mm: f64, clearance_mm: f64) -> Self {
        let rho = ArmId::ALL.map(|id| {
            let arm = robot.arm(id);
            // Joint origins are a fixed distance apart whatever the angles (DH), so any pose
            // gives the link lengths.
            let pts = arm.joint_points(&arm.home());
            let len: Vec<f64> = pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
            let n = len.len();
            let radii = arm.link_radii_mm();
            let mut rho = [[0.0; MAX_JOINTS]; MAX_JOINTS + 1];
            for (k, part) in rho.iter_mut().enumerate().take(n + 1) {
                // Link k ends at joint origin k + 1; the end-effector sits on the last one.
                let (last, radius) = if k < n {
                    (k, radii[k])
                } else {
                    (n - 1, arm.end_effector_radius_mm())
                };
                for (i, r) in part.iter_mut().enumerate().take(last + 1) {
                    *r = len[i..=last].iter().sum::<f64>() + radius;
                }
            }
            rho
        });
        Self {
            robot,
            rho,
            step_mm,
            floor_mm,
            clearance_mm,
        }
    }

    /// Motion bound `D_k` (mm) of each part of arm `id` between two configurations.
    fn part_motion_mm(&self, id: ArmId, a: &[f64], b: &[f64]) -> [f64; MAX_JOINTS + 1] {
        self.rho[id as usize].map(|part| {
            a.iter()
                .zip(b)
                .zip(part)
                .map(|((x, y), r)| (x - y).abs() * r)
                .sum()
        })
    }

    /// Motion bound `D` (mm) of arm `id` between two configurations: the largest of its parts'.
    pub(crate) fn motion_mm(&self, id: ArmId, a: &[f64], b: &[f64]) -> f64 {
        self.part_motion_mm(id, a, b)
            .into_iter()
            .fold(0.0, f64::max)
    }

    /// Arm `id` at `mid`, the middle of the straight joint path `a` -> `b` (the caller halves
    /// the path there too), each part inflated by half its motion bound and the clearance: it
    /// contains all the arm sweeps on the way. With the largest part's bound.
    fn swept(&self, id: ArmId, a: &Joints, mid: &Joints, b: &Joints) -> (ArmShape, f64) {
        let d = self.part_motion_mm(id, a, b);
        let margins = d.map(|dk| dk / 2.0 + self.clearance_mm);
        let shape = self.robot.arm(id).inflated_parts(mid, &margins);
        (shape, d.into_iter().fold(0.0, f64::max))
    }

    /// Arm `id` at `q` with every part inflated by `margin_mm` and the clearance.
    pub(crate) fn shape(&self, id: ArmId, q: &[f64], margin_mm: f64) -> ArmShape {
        self.robot
            .arm(id)
            .inflated_shape(q, margin_mm + self.clearance_mm)
    }

    /// The chassis shape arm `id` at `q` comes within the clearance of, if any.
    pub(crate) fn chassis_near(&self, id: ArmId, q: &[f64]) -> Option<&'a str> {
        self.robot
            .collision
            .arm_vs_chassis(&self.shape(id, q, 0.0))
            .map(|o| o.name.as_str())
    }

    /// What the two arms, shaped `shapes[arm]`, touch: the chassis for the arms flagged in
    /// `chassis` (gripper first), then each other.
    fn touch(&self, shapes: [&ArmShape; 2], chassis: [bool; 2]) -> Option<Contact> {
        for id in ArmId::ALL {
            if chassis[id as usize] {
                if let Some(o) = self.robot.collision.arm_vs_chassis(shapes[id as usize]) {
                    return Some(Contact::Chassis(id, o.name.clone()));
                }
            }
        }
        self.robot
            .collision
            .arm_vs_arm(shapes[0], shapes[1])
            .then_some(Contact::Arms)
    }

    /// True when arm `id` clears the chassis all along the straight joint path `a` -> `b`
    /// (the other arm ignored), with the same bound as [`Sweep::check`].
    pub(crate) fn clear_alone(&self, id: ArmId, a: &Joints, b: &Joints) -> bool {
        let d = self.motion_mm(id, a, b);
        let n = (d / self.step_mm).ceil().max(1.0) as usize;
        let hits = |s: &ArmShape| self.robot.collision.arm_vs_chassis(s).is_some();
        if hits(&self.shape(id, a, 0.0)) || hits(&self.shape(id, b, 0.0)) {
            return false;
        }
        let mut stack: Vec<(Joints, Joints)> = (0..n)
            .map(|k| {
                let (s0, s1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
                (lerp(a, b, s0), lerp(a, b, s1))
            })
            .collect();
        while let Some((x, y)) = stack.pop() {
            let m = lerp(&x, &y, 0.5);
            let (shape, d) = self.swept(id, &x, &m, &y);
            if !hits(&shape) {
                continue;
            }
            if d <= self.floor_mm {
                return false;
            }
            stack.push((x, m));
            stack.push((m, y));
        }
        true
    }

    /// Checks the gripper following `g` from time `g_start` and the fixer following `f` from
    /// `f_start` (s, one clock; each holds its end points outside its own span) against the
    /// chassis and each other over the whole span of both. `known[arm]` is a span of that
    /// arm's own time already proven clear of the chassis (a precomputed way out of the
    /// stowed pose): only the arms are checked against each other there.
    pub(crate) fn check(
        &self,
        g: &Trajectory,
        g_start: f64,
        f: &Trajectory,
        f_start: f64,
        known: [Range<f64>; 2],
    ) -> Result<(), Hit> {
        let known = [
            (known[0].start + g_start)..(known[0].end + g_start),
            (known[1].start + f_start)..(known[1].end + f_start),
        ];
        // Every waypoint exactly: a standing arm is then never checked against the chassis again.
        for (id, traj, start) in [(ArmId::Gripper, g, g_start), (ArmId::Fixer, f, f_start)] {
            for (t, q) in &traj.points {
                if let Some(o) = self.chassis_near(id, q) {
                    return Err(Hit {
                        t_s: start + t,
                        what: Contact::Chassis(id, o.to_string()),
                    });
                }
            }
        }
        let mut times: Vec<f64> = g
            .points
            .iter()
            .map(|p| p.0 + g_start)
            .chain(f.points.iter().map(|p| p.0 + f_start))
            .collect();
        times.sort_by(f64::total_cmp);
        times.dedup();
        let at = |t: f64| (g.at(t - g_start), f.at(t - f_start));
        let still = [(ArmId::Gripper, g), (ArmId::Fixer, f)]
            .map(|(id, tr)| (tr.points.len() == 1).then(|| self.shape(id, &tr.first(), 0.0)));
        if times.len() == 1 {
            // Nothing moves: the arms as they stand (each trajectory's points all coincide).
            let (qg, qf) = at(times[0]);
            let sg = self.shape(ArmId::Gripper, &qg, 0.0);
            let sf = self.shape(ArmId::Fixer, &qf, 0.0);
            return match self.touch([&sg, &sf], [false; 2]) {
                Some(what) => Err(Hit {
                    t_s: times[0],
                    what,
                }),
                None => Ok(()),
            };
        }
        for w in times.windows(2) {
            let (t0, t1) = (w[0], w[1]);
            let (g0, f0) = at(t0);
            let (g1, f1) = at(t1);
            let d = self.motion_mm(ArmId::Gripper, &g0, &g1).max(self.motion_mm(
                ArmId::Fixer,
                &f0,
                &f1,
            ));
            let n = (d / self.step_mm).ceil().max(1.0) as usize;
            for k in 0..n {
                let (s0, s1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
                self.interval(
                    &known,
                    &still,
                    [t0 + s0 * (t1 - t0), t0 + s1 * (t1 - t0)],
                    [lerp(&g0, &g1, s0), lerp(&g0, &g1, s1)],
                    [lerp(&f0, &f1, s0), lerp(&f0, &f1, s1)],
                    [false; 2],
                )?;
            }
        }
        Ok(())
    }

    /// One interval on which both arms move linearly: inflated check at the middle, halved
    /// on a touch (see the module docs). `passed[arm]`: an enclosing interval found that arm
    /// clear of the chassis, which holds for its halves as well: every point of the arm at a
    /// half's middle pose is within a quarter of the interval's motion bound of where it is at
    /// the interval's middle, and the half is inflated by a quarter where the interval is by a
    /// half, so the half's inflated arm lies inside the interval's.
    fn interval(
        &self,
        known: &[Range<f64>; 2],
        still: &[Option<ArmShape>; 2],
        t: [f64; 2],
        g: [Joints; 2],
        f: [Joints; 2],
        passed: [bool; 2],
    ) -> Result<(), Hit> {
        let (gm, fm) = (lerp(&g[0], &g[1], 0.5), lerp(&f[0], &f[1], 0.5));
        // The moving arms' shapes are built in place (a standing arm's is given).
        let (built_g, built_f);
        let (sg, dg) = match &still[0] {
            Some(s) => (s, 0.0),
            None => {
                let (s, d) = self.swept(ArmId::Gripper, &g[0], &gm, &g[1]);
                built_g = s;
                (&built_g, d)
            }
        };
        let (sf, df) = match &still[1] {
            Some(s) => (s, 0.0),
            None => {
                let (s, d) = self.swept(ArmId::Fixer, &f[0], &fm, &f[1]);
                built_f = s;
                (&built_f, d)
            }
        };
        let unknown = |k: &Range<f64>| !(k.start <= t[0] && t[1] <= k.end);
        let chassis = [
            dg > 0.0 && unknown(&known[0]) && !passed[0],
            df > 0.0 && unknown(&known[1]) && !passed[1],
        ];
        let Some(what) = self.touch([sg, sf], chassis) else {
            return Ok(());
        };
        let tm = 0.5 * (t[0] + t[1]);
        if dg.max(df) <= self.floor_mm {
            return Err(Hit { t_s: tm, what });
        }
        // The tests run before the one that touched passed (see `touch` for the order).
        let passed = [
            passed[0] || chassis[0] && !matches!(what, Contact::Chassis(ArmId::Gripper, _)),
            passed[1] || chassis[1] && what == Contact::Arms,
        ];
        self.interval(known, still, [t[0], tm], [g[0], gm], [f[0], fm], passed)?;
        self.interval(known, still, [tm, t[1]], [gm, g[1]], [fm, f[1]], passed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use nalgebra::{center, Point3};

    #[test]
    fn each_parts_motion_bound_covers_the_path_its_points_travel() {
        let robot = Robot::from_config(&Config::builtin().unwrap(), "builtin").unwrap();
        let sweep = Sweep::new(&robot, 16.0, 0.5, 0.0);
        // A fixed spread of joint pairs over the limits (no randomness needed).
        for k in 0..200 {
            let s = |i: usize| ((k * 7 + i * 13) % 19) as f64 / 18.0 * 3.0 - 1.5;
            for id in ArmId::ALL {
                let arm = robot.arm(id);
                let n = arm.dof();
                let a = Joints::from_slice(&(0..n).map(s).collect::<Vec<_>>()).unwrap();
                let b = Joints::from_slice(&(0..n).map(|i| s(i + 5)).collect::<Vec<_>>()).unwrap();
                let bound = sweep.part_motion_mm(id, &a, &b);
                // Each joint origin and each link's middle, along the path in 64 steps.
                let poses: Vec<Vec<Point3<f64>>> = (0..=64)
                    .map(|t| {
                        let p = arm.joint_points(&lerp(&a, &b, f64::from(t) / 64.0));
                        let mids: Vec<_> = p.windows(2).map(|w| center(&w[0], &w[1])).collect();
                        p.into_iter().chain(mids).collect()
                    })
                    .collect();
                let travel = |j: usize| -> f64 {
                    poses.windows(2).map(|w| (w[1][j] - w[0][j]).norm()).sum()
                };
                for (part, d) in bound.iter().enumerate().take(n) {
                    // Link `part`: its two ends and its middle.
                    for j in [part, part + 1, n + 1 + part] {
                        assert!(travel(j) <= d + 1e-6, "{id:?} link {part}: {a:?} {b:?}");
                    }
                }
                assert!(travel(n) <= bound[n] + 1e-6, "{id:?} tip: {a:?} {b:?}");
                assert_eq!(
                    sweep.motion_mm(id, &a, &b),
                    bound.into_iter().fold(0.0, f64::max)
                );
            }
        }
        // The first link of an arm swinging about its first joint moves less than its tip.
        let arm = robot.arm(ArmId::Gripper);
        let home = arm.home();
        let mut swung = home.to_vec();
        swung[0] += 0.5;
        let d = sweep.part_motion_mm(ArmId::Gripper, &home, &swung);
        assert!(d[0] < 0.5 * d[arm.dof()], "{d:?}");
    }

    #[test]
    fn a_collision_between_clear_ends_is_caught() {
        let robot = Robot::from_config(&Config::builtin().unwrap(), "builtin").unwrap();
        let sweep = Sweep::new(&robot, 16.0, 0.5, 0.0);
        let d = f64::to_radians;
        // Gripper swung left (clear), its elbow swept from one side of the rear-left
        // landing-gear leg to the other: clear at both ends, not in between.
        let a = Joints::from([d(-90.0), d(90.0), 0.0]);
        let b = (-90..=90)
            .step_by(5)
            .map(|x| Joints::from([d(-90.0), d(f64::from(x)), 0.0]))
            .find(|b| {
                robot.chassis_hit(ArmId::Gripper, b).is_none()
                    && (0..=100).any(|k| {
                        let q = lerp(&a, b, f64::from(k) / 100.0);
                        robot.chassis_hit(ArmId::Gripper, &q).is_some()
                    })
            })
            .expect("a move across a leg between clear ends");
        assert!(robot.chassis_hit(ArmId::Gripper, &a).is_none());
        let g = Trajectory::timed(&[a, b], 1.0, 0.0);
        let f = Trajectory::hold(robot.arm(ArmId::Fixer).home());
        let hit = sweep
            .check(&g, 0.0, &f, 0.0, [0.0..0.0, 0.0..0.0])
            .unwrap_err();
        assert!(
            matches!(hit.what, Contact::Chassis(ArmId::Gripper, _)),
            "{hit:?}"
        );
        assert!(hit.t_s > 0.0 && hit.t_s < g.duration_s(), "{hit:?}");
        // The roadmap's chassis-only test agrees.
        assert!(!sweep.clear_alone(ArmId::Gripper, &a, &b));
    }
    #[test]
    fn a_path_that_grazes_the_landing_gear_is_refused_with_a_clearance() {
        let robot = Robot::from_config(&Config::builtin().unwrap(), "builtin").unwrap();
        let d = f64::to_radians;
        // From the stowed fixer towards a pose the demo's servos reached (0.2 mm into the
        // front-left leg): the end is where the straight path comes 1 mm from the leg.
        let home = robot.arm(ArmId::Fixer).home();
        let inside = Joints::from([d(-37.5), d(-67.4), d(-45.1), d(-14.9)]);
        assert!(robot.chassis_hit(ArmId::Fixer, &inside).is_some());
        let near = |q: &Joints, m: f64| {
            let shape = robot.arm(ArmId::Fixer).inflated_shape(q, m);
            robot.collision.arm_vs_chassis(&shape).is_some()
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..40 {
            let s = 0.5 * (lo + hi);
            if near(&lerp(&home, &inside, s), 1.0) {
                hi = s;
            } else {
                lo = s;
            }
        }
        let end = lerp(&home, &inside, lo);
        assert!(near(&end, 1.01) && !near(&end, 0.99));
        let f = Trajectory::timed(&[home, end], 1.0, 0.0);
        let g = Trajectory::hold(robot.arm(ArmId::Gripper).home());
        let free = [0.0..0.0, 0.0..0.0];
        // Without a clearance the path is clear (by 1 mm, more than the check's 0.25 mm
        // conservatism); with 2 mm it is refused, naming the leg.
        let bare = Sweep::new(&robot, 16.0, 0.5, 0.0);
        assert_eq!(bare.check(&g, 0.0, &f, 0.0, free.clone()), Ok(()));
        let kept = Sweep::new(&robot, 16.0, 0.5, 2.0);
        let hit = kept.check(&g, 0.0, &f, 0.0, free).unwrap_err();
        assert!(
            matches!(&hit.what, Contact::Chassis(ArmId::Fixer, leg) if leg.contains("gear_leg")),
            "{hit:?}"
        );
    }
}
