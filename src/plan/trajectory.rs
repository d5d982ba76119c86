//! Time-parameterised joint trajectories: straight joint-space segments between waypoints,
//! each segment timed so that the fastest joint runs at the speed limit and all joints
//! arrive together (one LX-16A "move to q in T ms" command per segment).

use crate::model::robot::{Joints, MAX_JOINTS};

/// Timed waypoints of one arm: the arm moves linearly in joint space from each point to the
/// next, all joints arriving together at the next point's time.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// `(t_s, joints)`, times non-decreasing from 0; at least one point.
    pub points: Vec<(f64, Joints)>,
}

/// `a + s (b - a)`, joint by joint.
pub(crate) fn lerp(a: &Joints, b: &Joints, s: f64) -> Joints {
    let mut q = [0.0; MAX_JOINTS];
    for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
        q[i] = x + s * (y - x);
    }
    Joints::from_slice(&q[..a.len()]).expect("an arm has at most MAX_JOINTS joints")
}

/// Largest single-joint change between two configurations (rad).
pub(crate) fn max_delta(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

impl Trajectory {
    /// Standing still at `q`.
    pub fn hold(q: Joints) -> Self {
        Self {
            points: vec![(0.0, q)],
        }
    }

    /// Times `waypoints` (at least one): each segment takes `max |dq| / speed` (rad/s), and
    /// when the whole move is shorter than `min_move_s` every segment is stretched alike.
    pub fn timed(waypoints: &[Joints], speed_rad_s: f64, min_move_s: f64) -> Self {
        let mut points = Vec::with_capacity(waypoints.len());
        let mut t = 0.0;
        for (k, q) in waypoints.iter().enumerate() {
            if k > 0 {
                t += max_delta(&waypoints[k - 1], q) / speed_rad_s;
            }
            points.push((t, *q));
        }
        if t > 0.0 && t < min_move_s {
            let s = min_move_s / t;
            points.iter_mut().for_each(|p| p.0 *= s);
        }
        Self { points }
    }

    /// Total time (s).
    pub fn duration_s(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.0)
    }

    /// Joints at time `t` (s), linearly interpolated; held at the ends outside `[0, duration]`.
    pub fn at(&self, t: f64) -> Joints {
        let pts = &self.points;
        let k = pts.partition_point(|p| p.0 <= t);
        if k == 0 {
            return pts[0].1;
        }
        if k == pts.len() {
            return pts[k - 1].1;
        }
        let (t0, a) = pts[k - 1];
        let (t1, b) = pts[k];
        lerp(&a, &b, (t - t0) / (t1 - t0))
    }

    /// Where the trajectory starts.
    pub fn first(&self) -> Joints {
        self.points[0].1
    }

    /// Where the trajectory ends.
    pub fn last(&self) -> Joints {
        self.points[self.points.len() - 1].1
    }

    /// This trajectory, then `next` (which starts where this one ends) shifted to follow it.
    pub(crate) fn then(mut self, next: &Trajectory) -> Self {
        let t0 = self.duration_s();
        self.points
            .extend(next.points.iter().skip(1).map(|(t, q)| (t0 + t, *q)));
        self
    }

    /// The joints at each of `times` (s, non-decreasing from 0): the same motion when `times`
    /// holds every one of this trajectory's own point times.
    pub fn on_times(&self, times: &[f64]) -> Trajectory {
        Trajectory {
            points: times.iter().map(|&t| (t, self.at(t))).collect(),
        }
    }

    /// The part between `t0` and `t1` (s), restarted at time 0; exact when both are waypoint
    /// times, as phase boundaries are.
    pub fn slice(&self, t0: f64, t1: f64) -> Trajectory {
        let mut points = vec![(0.0, self.at(t0))];
        points.extend(
            self.points
                .iter()
                .filter(|(t, _)| *t > t0 && *t < t1)
                .map(|(t, q)| (t - t0, *q)),
        );
        if t1 > t0 {
            points.push((t1 - t0, self.at(t1)));
        }
        Trajectory { points }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn j(q: [f64; 3]) -> Joints {
        Joints::from(q)
    }

    #[test]
    fn segments_run_the_fastest_joint_at_the_limit_and_arrive_together() {
        let t = Trajectory::timed(
            &[j([0.0; 3]), j([1.0, 0.5, 0.0]), j([1.0, 0.5, -2.0])],
            2.0,
            0.1,
        );
        let times: Vec<f64> = t.points.iter().map(|p| p.0).collect();
        assert_eq!(times, [0.0, 0.5, 1.5]);
        assert_eq!(t.at(0.25), j([0.5, 0.25, 0.0]));
        assert_eq!(t.at(-1.0), j([0.0; 3]));
        assert_eq!(t.at(9.0), j([1.0, 0.5, -2.0]));
    }

    #[test]
    fn short_moves_are_stretched_to_the_minimum_time() {
        let t = Trajectory::timed(&[j([0.0; 3]), j([0.1, 0.0, 0.0])], 1.0, 0.4);
        assert!((t.duration_s() - 0.4).abs() < 1e-12);
        assert_eq!(
            Trajectory::timed(&[j([0.0; 3])], 1.0, 0.4).duration_s(),
            0.0
        );
    }

    #[test]
    fn slices_and_concatenations_round_trip() {
        let a = Trajectory::timed(&[j([0.0; 3]), j([1.0, 0.0, 0.0])], 1.0, 0.0);
        let b = Trajectory::timed(&[j([1.0, 0.0, 0.0]), j([1.0, 2.0, 0.0])], 1.0, 0.0);
        let ab = a.clone().then(&b);
        assert_eq!(ab.duration_s(), 3.0);
        assert_eq!(ab.slice(0.0, 1.0), a);
        assert_eq!(ab.slice(1.0, 3.0), b);
    }
}
