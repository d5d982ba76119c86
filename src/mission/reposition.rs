//! Repositioning: move the vehicle by an offset in bounded steps and wait until it has
//! settled, so the arms work from a still platform.
//!
//! The rule that stops setpoints (link loss, takeover, low battery, abort) is the link's; a
//! reposition only watches for it and gives up ([`RepositionError::ControlLost`]).

use nalgebra::Vector3;
use std::time::Duration;

use crate::link::LinkHandle;
use crate::time::Timestamp;

/// How often the position is sampled while waiting to settle.
const SAMPLE: Duration = Duration::from_millis(50);

/// A finished reposition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reposition {
    /// The offset asked for (m, NED).
    pub requested_m: Vector3<f64>,
    /// The offset flown, after bounding to AVO_STEP_MAX (m, NED).
    pub applied_m: Vector3<f64>,
    /// Target minus settled position (m, NED).
    pub residual_m: Vector3<f64>,
    /// Time from the command to settled (s).
    pub settle_s: f64,
}

/// Why a reposition did not complete.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RepositionError {
    /// The companion is not streaming setpoints (take control first).
    #[error("the companion is not in control")]
    NotInControl,
    /// Control was lost on the way (link loss, pilot takeover, low battery, abort).
    #[error("control was lost during the reposition")]
    ControlLost,
    /// No position estimate.
    #[error("no position estimate from the autopilot")]
    NoPosition,
    /// Not within tolerance and still for the dwell time before the timeout.
    #[error("not settled after {timeout_s} s: {residual_m:.3} m from the target")]
    NotSettled {
        /// Distance left (m).
        residual_m: f64,
        /// The timeout (s).
        timeout_s: f64,
    },
}

/// `offset` shortened to at most `max_step_m`, direction kept.
pub fn bounded_step(offset: Vector3<f64>, max_step_m: f64) -> Vector3<f64> {
    let n = offset.norm();
    if n > max_step_m && n > 0.0 {
        offset * (max_step_m / n)
    } else {
        offset
    }
}

/// How near the canopy a move may take the vehicle: its centre stays `clearance_m` short of
/// the canopy face along the heading (or no nearer than it already is). The sim has no
/// vehicle-leaf contact, and a camera pushed into the leaves sees no depth: a demo flight
/// that went 0.17 m past the face to reach a fruit 0.58 m behind it was blinded there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanopyLimit {
    /// The canopy face: north, east (m, local NED).
    pub face_ne: [f64; 2],
    /// The heading the vehicle faces the tree at (rad).
    pub heading_rad: f64,
    /// How far short of the face the vehicle's centre stays (m; negative: how far in).
    pub clearance_m: f64,
}

impl CanopyLimit {
    /// How far `p` (local NED, m) is past the face along the heading (m; negative: short).
    fn depth_m(&self, p: &Vector3<f64>) -> f64 {
        let (sin, cos) = self.heading_rad.sin_cos();
        (p.x - self.face_ne[0]) * cos + (p.y - self.face_ne[1]) * sin
    }

    /// A move from `from` to `to` (local NED, m) within the limit: `to` drawn back along the
    /// heading to the limit where it goes past it, with how far past it went (m; 0 within).
    pub fn bound(&self, from: &Vector3<f64>, to: &Vector3<f64>) -> (Vector3<f64>, f64) {
        let deepest = (-self.clearance_m).max(self.depth_m(from));
        let past = self.depth_m(to) - deepest;
        if past <= 0.0 {
            return (*to, 0.0);
        }
        let (sin, cos) = self.heading_rad.sin_cos();
        (to - Vector3::new(cos, sin, 0.0) * past, past)
    }
}

/// Decides when the vehicle has settled: within `tol_m` of the target and slower than
/// `speed_mps`, continuously for `dwell_s`. Pure: samples and times are passed in.
#[derive(Debug, Clone, PartialEq)]
pub struct Settle {
    tol_m: f64,
    speed_mps: f64,
    dwell_s: f64,
    still_since: Option<Timestamp>,
}

impl Settle {
    /// A detector with the given thresholds.
    pub fn new(tol_m: f64, speed_mps: f64, dwell_s: f64) -> Self {
        Self {
            tol_m,
            speed_mps,
            dwell_s,
            still_since: None,
        }
    }

    /// Feeds one sample; true once settled.
    pub fn update(&mut self, residual_m: f64, speed_mps: f64, now: Timestamp) -> bool {
        if residual_m <= self.tol_m && speed_mps <= self.speed_mps {
            let since = *self.still_since.get_or_insert(now);
            now.secs_since(since) >= self.dwell_s
        } else {
            self.still_since = None;
            false
        }
    }
}

/// Moves the vehicle by `offset_ned_m`, bounded to AVO_STEP_MAX, and waits until it has
/// settled (AVO_SETTLE_TOL, AVO_SETTLE_SPD, AVO_SETTLE_T). The arms must be stowed before
/// this is called: the vehicle translates.
pub async fn reposition(
    link: &LinkHandle,
    offset_ned_m: Vector3<f64>,
    yaw: f32,
    timeout_s: f64,
) -> Result<Reposition, RepositionError> {
    let p0 = link.latest_position().ok_or(RepositionError::NoPosition)?;
    let applied = bounded_step(offset_ned_m, link.param("AVO_STEP_MAX"));
    let mut r = fly_to(link, p0.ned_m + applied, yaw, timeout_s).await?;
    r.requested_m = offset_ned_m;
    Ok(r)
}

/// Flies to `target_ned_m` facing `yaw` (the autopilot's speed limits pace the way) and waits
/// until settled (AVO_SETTLE_TOL, AVO_SETTLE_SPD, AVO_SETTLE_T): a mission's transit to a
/// station. The arms must be stowed: the vehicle translates.
pub async fn fly_to(
    link: &LinkHandle,
    target_ned_m: Vector3<f64>,
    yaw: f32,
    timeout_s: f64,
) -> Result<Reposition, RepositionError> {
    if !link.safety().in_control {
        return Err(RepositionError::NotInControl);
    }
    let start = link.now();
    let p0 = link.latest_position().ok_or(RepositionError::NoPosition)?;
    let target = target_ned_m;
    let applied = target - p0.ned_m;
    // Read before the request: a stop racing with it is seen, not missed.
    let stops_before = link.safety().stops;
    link.set_target(target, yaw)
        .map_err(|_| RepositionError::ControlLost)?;
    let mut settle = Settle::new(
        link.param("AVO_SETTLE_TOL"),
        link.param("AVO_SETTLE_SPD"),
        link.param("AVO_SETTLE_T"),
    );
    let mut residual = applied;
    let mut sample = tokio::time::interval(SAMPLE);
    while link.now().secs_since(start) < timeout_s {
        sample.tick().await;
        let safety = link.safety();
        if !safety.in_control || safety.stopped_since(stops_before) {
            return Err(RepositionError::ControlLost);
        }
        let Some(p) = link.latest_position() else {
            continue;
        };
        residual = target - p.ned_m;
        let now = link.now();
        if settle.update(residual.norm(), p.vel_mps.norm(), now) {
            return Ok(Reposition {
                requested_m: applied,
                applied_m: applied,
                residual_m: residual,
                settle_s: now.secs_since(start),
            });
        }
    }
    Err(RepositionError::NotSettled {
        residual_m: residual.norm(),
        timeout_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_bounded_and_keep_their_direction() {
        let s = bounded_step(Vector3::new(3.0, 4.0, 0.0), 1.0);
        assert!((s.norm() - 1.0).abs() < 1e-12);
        assert!((s.x / s.y - 0.75).abs() < 1e-12);
        assert_eq!(bounded_step(Vector3::new(0.2, 0.0, 0.0), 1.0).x, 0.2);
        assert_eq!(bounded_step(Vector3::zeros(), 1.0), Vector3::zeros());
    }

    #[test]
    fn moves_stop_short_of_the_canopy_face() {
        // Facing east at a face 8 m east of home, kept 0.1 m short of it.
        let limit = CanopyLimit {
            face_ne: [2.0, 8.0],
            heading_rad: std::f64::consts::FRAC_PI_2,
            clearance_m: 0.1,
        };
        let from = Vector3::new(2.0, 7.1, -3.0);
        // Across the heading and up: untouched.
        let side = Vector3::new(2.5, 7.5, -3.2);
        assert_eq!(limit.bound(&from, &side), (side, 0.0));
        // 0.3 m past the limit: drawn back to it along the heading only.
        let (to, past) = limit.bound(&from, &Vector3::new(2.4, 8.2, -3.1));
        assert!((past - 0.3).abs() < 1e-12, "{past}");
        assert!((to - Vector3::new(2.4, 7.9, -3.1)).norm() < 1e-12, "{to}");
        // Already past it (a short standoff): no deeper, back out freely.
        let near = Vector3::new(2.0, 7.95, -3.0);
        let (to, past) = limit.bound(&near, &Vector3::new(2.0, 8.05, -3.0));
        assert!(
            (past - 0.1).abs() < 1e-12 && (to.y - 7.95).abs() < 1e-12,
            "{to} {past}"
        );
        let back = Vector3::new(2.0, 7.5, -3.0);
        assert_eq!(limit.bound(&near, &back), (back, 0.0));
        // A negative clearance lets the centre in that far.
        let inside = CanopyLimit {
            clearance_m: -0.2,
            ..limit
        };
        let (to, past) = inside.bound(&from, &Vector3::new(2.0, 8.5, -3.0));
        assert!(
            (past - 0.3).abs() < 1e-12 && (to.y - 8.2).abs() < 1e-12,
            "{to} {past}"
        );
    }

    #[test]
    fn settling_needs_the_whole_dwell_within_tolerance_and_still() {
        let t = |s: f64| Timestamp::from_secs_f64(100.0 + s);
        let mut d = Settle::new(0.05, 0.05, 1.0);
        assert!(!d.update(0.04, 0.01, t(0.0)));
        assert!(!d.update(0.04, 0.01, t(0.9)));
        // Moving too fast restarts the dwell.
        assert!(!d.update(0.04, 0.2, t(1.0)));
        assert!(!d.update(0.03, 0.01, t(1.1)));
        assert!(!d.update(0.03, 0.01, t(2.0)));
        assert!(d.update(0.03, 0.01, t(2.1)));
        // Out of tolerance restarts it too.
        assert!(!d.update(0.08, 0.0, t(2.2)));
    }
}
