//! Vehicle state history: time-stamped attitude and local-NED position, interpolated at any
//! recent time (SPEC "Frames and clocks": the pose at an image's capture time is interpolated,
//! never "latest"). Attitude and position arrive as separate streams (ATTITUDE,
//! LOCAL_POSITION_NED) at different rates, so each has its own buffer.
//!
//! Times are [`Timestamp`]s on the companion's clock ([`crate::time`]); see
//! [`super::boot_clock`] for how the autopilot's `time_boot_ms` is mapped onto it, so a
//! frame's capture time indexes this history directly. Pure data structure: no I/O, no
//! clock reads.

use nalgebra::{UnitQuaternion, Vector3};
use std::collections::VecDeque;

use crate::time::Timestamp;

/// Why a state query or update failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StateError {
    /// Nothing has been received yet.
    #[error("no {0} samples yet")]
    Empty(&'static str),
    /// The time is older than the buffer holds.
    #[error("{what} at t = {t} s is older than the history (oldest {oldest} s)")]
    TooOld {
        /// Which stream.
        what: &'static str,
        /// Requested time.
        t: Timestamp,
        /// Oldest sample.
        oldest: Timestamp,
    },
    /// The time is later than the newest sample by more than the allowed extrapolation.
    #[error("{what} at t = {t} s is {ahead_ms:.1} ms after the newest sample")]
    InFuture {
        /// Which stream.
        what: &'static str,
        /// Requested time.
        t: Timestamp,
        /// How far past the newest sample (ms).
        ahead_ms: f64,
    },
    /// The history cannot be read (its writer panicked while holding it): no pose is
    /// better than a wrong one.
    #[error("the vehicle state history is unavailable")]
    Unavailable,
    /// A sample went back in time or had a non-finite value; it was dropped.
    #[error("{what} sample rejected: {why}")]
    BadSample {
        /// Which stream.
        what: &'static str,
        /// What was wrong.
        why: &'static str,
    },
}

/// Attitude at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSample {
    /// Companion time.
    pub t: Timestamp,
    /// Body FRD -> local NED rotation.
    pub q: UnitQuaternion<f64>,
}

impl AttitudeSample {
    /// From ATTITUDE's roll, pitch, yaw (rad, aerospace Z-Y-X order).
    pub fn from_euler(t: Timestamp, roll: f64, pitch: f64, yaw: f64) -> Self {
        Self {
            t,
            q: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        }
    }
}

/// Position and velocity at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionSample {
    /// Companion time.
    pub t: Timestamp,
    /// Position in local NED (m).
    pub ned_m: Vector3<f64>,
    /// Velocity in local NED (m/s).
    pub vel_mps: Vector3<f64>,
}

/// The vehicle's pose at one instant, interpolated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehiclePose {
    /// Body FRD -> local NED rotation.
    pub attitude: UnitQuaternion<f64>,
    /// Body origin in local NED (m).
    pub ned_m: Vector3<f64>,
}

impl VehiclePose {
    /// The pose `dt_s` later for a vehicle moving on at `vel_mps` (local NED), its attitude
    /// held: over the second an arm takes to move in, a hovering vehicle's drift carries it
    /// centimetres, its attitude a fraction of a degree.
    pub fn ahead(&self, vel_mps: &Vector3<f64>, dt_s: f64) -> Self {
        Self {
            attitude: self.attitude,
            ned_m: self.ned_m + vel_mps * dt_s,
        }
    }
}

/// Something that can be interpolated between two samples.
trait Sample: Copy {
    const NAME: &'static str;
    fn time(&self) -> Timestamp;
    fn finite(&self) -> bool;
    fn lerp(&self, other: &Self, s: f64) -> Self;
}

impl Sample for AttitudeSample {
    const NAME: &'static str = "attitude";
    fn time(&self) -> Timestamp {
        self.t
    }
    fn finite(&self) -> bool {
        self.q.coords.iter().all(|c| c.is_finite())
    }
    fn lerp(&self, o: &Self, s: f64) -> Self {
        Self {
            t: self.t.offset_secs(o.t.secs_since(self.t) * s),
            // Shortest-arc spherical interpolation; identical orientations need no slerp.
            q: self.q.try_slerp(&o.q, s, 1e-12).unwrap_or(self.q),
        }
    }
}

impl Sample for PositionSample {
    const NAME: &'static str = "position";
    fn time(&self) -> Timestamp {
        self.t
    }
    fn finite(&self) -> bool {
        self.ned_m
            .iter()
            .chain(self.vel_mps.iter())
            .all(|c| c.is_finite())
    }
    fn lerp(&self, o: &Self, s: f64) -> Self {
        Self {
            t: self.t.offset_secs(o.t.secs_since(self.t) * s),
            ned_m: self.ned_m.lerp(&o.ned_m, s),
            vel_mps: self.vel_mps.lerp(&o.vel_mps, s),
        }
    }
}

/// A time-ordered buffer that forgets samples older than its horizon.
#[derive(Debug, Clone)]
struct History<S> {
    buf: VecDeque<S>,
    horizon_s: f64,
}

impl<S: Sample> History<S> {
    fn new(horizon_s: f64) -> Self {
        Self {
            buf: VecDeque::new(),
            horizon_s,
        }
    }

    fn push(&mut self, s: S) -> Result<(), StateError> {
        if !s.finite() {
            return Err(StateError::BadSample {
                what: S::NAME,
                why: "non-finite value",
            });
        }
        if self.buf.back().is_some_and(|b| s.time() <= b.time()) {
            return Err(StateError::BadSample {
                what: S::NAME,
                why: "timestamp not after the previous sample",
            });
        }
        self.buf.push_back(s);
        while self
            .buf
            .front()
            .is_some_and(|f| s.time().secs_since(f.time()) > self.horizon_s)
        {
            self.buf.pop_front();
        }
        Ok(())
    }

    /// Interpolated sample at `t`; up to `max_extrapolation_s` past the newest sample the
    /// newest is held (no extrapolation of motion).
    fn at(&self, t: Timestamp, max_extrapolation_s: f64) -> Result<S, StateError> {
        let (first, last) = match (self.buf.front(), self.buf.back()) {
            (Some(f), Some(l)) => (*f, *l),
            _ => return Err(StateError::Empty(S::NAME)),
        };
        if t < first.time() {
            return Err(StateError::TooOld {
                what: S::NAME,
                t,
                oldest: first.time(),
            });
        }
        if t >= last.time() {
            let ahead = t.secs_since(last.time());
            return if ahead <= max_extrapolation_s {
                Ok(last)
            } else {
                Err(StateError::InFuture {
                    what: S::NAME,
                    t,
                    ahead_ms: ahead * 1e3,
                })
            };
        }
        // First sample after t; the buffer is sorted.
        let i = self.buf.partition_point(|s| s.time() <= t);
        let (a, b) = (self.buf[i - 1], self.buf[i]);
        Ok(a.lerp(&b, t.secs_since(a.time()) / b.time().secs_since(a.time())))
    }
}

/// Attitude and position histories of the vehicle.
#[derive(Debug, Clone)]
pub struct VehicleState {
    attitude: History<AttitudeSample>,
    position: History<PositionSample>,
    max_extrapolation_s: f64,
}

impl VehicleState {
    /// Keeps `horizon_s` of history; a query may be up to `max_extrapolation_s` past the newest
    /// sample (the newest value is held), beyond that it fails.
    pub fn new(horizon_s: f64, max_extrapolation_s: f64) -> Self {
        Self {
            attitude: History::new(horizon_s),
            position: History::new(horizon_s),
            max_extrapolation_s,
        }
    }

    /// Adds an attitude sample (from ATTITUDE).
    pub fn push_attitude(&mut self, s: AttitudeSample) -> Result<(), StateError> {
        self.attitude.push(s)
    }

    /// Adds a position sample (from LOCAL_POSITION_NED).
    pub fn push_position(&mut self, s: PositionSample) -> Result<(), StateError> {
        self.position.push(s)
    }

    /// Attitude at `t` (slerp between the neighbouring samples).
    pub fn attitude_at(&self, t: Timestamp) -> Result<AttitudeSample, StateError> {
        self.attitude.at(t, self.max_extrapolation_s)
    }

    /// Position and velocity at `t` (linear between the neighbouring samples).
    pub fn position_at(&self, t: Timestamp) -> Result<PositionSample, StateError> {
        self.position.at(t, self.max_extrapolation_s)
    }

    /// The newest position sample.
    pub fn latest_position(&self) -> Option<PositionSample> {
        self.position.buf.back().copied()
    }

    /// The full pose at `t`.
    pub fn pose_at(&self, t: Timestamp) -> Result<VehiclePose, StateError> {
        Ok(VehiclePose {
            attitude: self.attitude_at(t)?.q,
            ned_m: self.position_at(t)?.ned_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ts(s: f64) -> Timestamp {
        Timestamp::from_secs_f64(s)
    }

    fn pos(t: f64, n: f64) -> PositionSample {
        PositionSample {
            t: ts(t),
            ned_m: Vector3::new(n, 0.0, -2.0),
            vel_mps: Vector3::new(1.0, 0.0, 0.0),
        }
    }

    #[test]
    fn attitude_is_slerped_between_samples() {
        let mut s = VehicleState::new(5.0, 0.05);
        s.push_attitude(AttitudeSample::from_euler(ts(0.0), 0.0, 0.0, 0.0))
            .unwrap();
        s.push_attitude(AttitudeSample::from_euler(ts(0.1), 0.0, 0.0, 0.2))
            .unwrap();
        let a = s.attitude_at(ts(0.025)).unwrap();
        let (r, p, y) = a.q.euler_angles();
        assert!((y - 0.05).abs() < 1e-12 && r.abs() < 1e-12 && p.abs() < 1e-12);
    }

    #[test]
    fn slerp_takes_the_short_way_across_plus_minus_pi() {
        let mut s = VehicleState::new(5.0, 0.05);
        s.push_attitude(AttitudeSample::from_euler(ts(0.0), 0.0, 0.0, 3.1))
            .unwrap();
        s.push_attitude(AttitudeSample::from_euler(ts(1.0), 0.0, 0.0, -3.1))
            .unwrap();
        let (_, _, y) = s.attitude_at(ts(0.5)).unwrap().q.euler_angles();
        assert!((y.abs() - std::f64::consts::PI).abs() < 1e-9, "yaw {y}");
    }

    #[test]
    fn position_is_linear_and_bounded_in_time() {
        let mut s = VehicleState::new(1.0, 0.05);
        for i in 0..30 {
            s.push_position(pos(i as f64 * 0.1, i as f64)).unwrap();
        }
        let p = s.position_at(ts(2.25)).unwrap();
        assert!((p.ned_m.x - 22.5).abs() < 1e-9);
        // Older than the 1 s horizon.
        assert!(matches!(
            s.position_at(ts(1.0)),
            Err(StateError::TooOld { .. })
        ));
        // Holding the newest value within 50 ms, refusing beyond.
        assert_eq!(s.position_at(ts(2.93)).unwrap().ned_m.x, 29.0);
        assert!(matches!(
            s.position_at(ts(3.0)),
            Err(StateError::InFuture { .. })
        ));
    }

    #[test]
    fn bad_samples_are_rejected_and_the_history_kept() {
        let mut s = VehicleState::new(5.0, 0.05);
        assert!(matches!(
            s.pose_at(ts(0.0)),
            Err(StateError::Empty("attitude"))
        ));
        s.push_position(pos(1.0, 1.0)).unwrap();
        assert!(s.push_position(pos(0.5, 9.0)).is_err());
        assert!(s.push_position(pos(2.0, f64::NAN)).is_err());
        assert_eq!(s.position_at(ts(1.0)).unwrap().ned_m.x, 1.0);
    }
}
