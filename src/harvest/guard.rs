//! The hover-drift guard: arms work only while the vehicle stays within `AVO_HOVER_TOL` of
//! the point it holds, and begin only once it is steady there. Pure: positions are passed in.

use nalgebra::Vector3;

/// How close to the hover point the vehicle must be for arm work to begin, as a share of the
/// tolerance: begun in a gust's excursion, a harvest would be aborted at once or a moment later.
pub const STEADY_SHARE: f64 = 0.5;

/// Watches the distance from a hover point; raises one alarm per excursion once engaged.
#[derive(Debug, Clone, PartialEq)]
pub struct HoverGuard {
    anchor_ned_m: Vector3<f64>,
    tol_m: f64,
    alarmed: bool,
    engaged: bool,
}

impl HoverGuard {
    /// Guards the hover at `anchor_ned_m` with tolerance `tol_m` (AVO_HOVER_TOL), from the
    /// moment [`HoverGuard::engage`] finds the vehicle steady.
    pub fn new(anchor_ned_m: Vector3<f64>, tol_m: f64) -> Self {
        Self {
            anchor_ned_m,
            tol_m,
            alarmed: false,
            engaged: false,
        }
    }

    /// Engages the guard if `ned_m` is within [`STEADY_SHARE`] of the tolerance; else the
    /// drift (m), and the arms must stay stowed. Once engaged it stays so.
    pub fn engage(&mut self, ned_m: &Vector3<f64>) -> Result<(), f64> {
        let drift = self.drift_m(ned_m);
        if !self.engaged && drift > self.steady_m() {
            return Err(drift);
        }
        self.engaged = true;
        Ok(())
    }

    /// [`HoverGuard::engage`] at `ned_m`, the latest position estimate if there is one, in
    /// words: why the arms must stay stowed, if they must (without a position, nothing can
    /// be guarded).
    pub fn unsteady(&mut self, ned_m: Option<&Vector3<f64>>) -> Option<String> {
        let Some(p) = ned_m else {
            return Some("no position estimate to guard the hover by".into());
        };
        let drift = self.engage(p).err()?;
        Some(format!(
            "hover {drift:.3} m from its hold point, beyond the {:.3} m that lets the arms out",
            self.steady_m()
        ))
    }

    /// Where it engages: the distance from the hover point (m).
    pub fn steady_m(&self) -> f64 {
        self.tol_m * STEADY_SHARE
    }

    /// Distance of `ned_m` from the hover point (m).
    pub fn drift_m(&self, ned_m: &Vector3<f64>) -> f64 {
        (ned_m - self.anchor_ned_m).norm()
    }

    /// Feeds a position; returns the drift when it has just gone beyond the tolerance (once
    /// per excursion: back within tolerance re-arms the alarm). Nothing before it is engaged:
    /// the arms stay stowed until then.
    pub fn check(&mut self, ned_m: &Vector3<f64>) -> Option<f64> {
        if !self.engaged {
            return None;
        }
        let drift = self.drift_m(ned_m);
        if drift > self.tol_m {
            if self.alarmed {
                return None;
            }
            self.alarmed = true;
            Some(drift)
        } else {
            self.alarmed = false;
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_alarm_per_excursion() {
        let mut g = HoverGuard::new(Vector3::new(1.0, 2.0, -5.0), 0.05);
        assert_eq!(g.engage(&Vector3::new(1.0, 2.0, -5.0)), Ok(()));
        assert_eq!(g.check(&Vector3::new(1.03, 2.0, -5.0)), None);
        let d = g.check(&Vector3::new(1.3, 2.0, -5.0)).unwrap();
        assert!((d - 0.3).abs() < 1e-12);
        assert_eq!(g.check(&Vector3::new(1.4, 2.0, -5.0)), None);
        assert_eq!(g.check(&Vector3::new(1.0, 2.0, -5.0)), None);
        assert!(g.check(&Vector3::new(1.0, 2.1, -5.0)).is_some());
    }

    #[test]
    fn engages_only_once_steady_and_guards_nothing_before() {
        let hold = Vector3::new(1.0, 2.0, -5.0);
        let mut g = HoverGuard::new(hold, 0.05);
        assert_eq!(g.steady_m(), 0.025);
        // 6 cm off: beyond the tolerance, yet no alarm, as the arms are still stowed.
        let off = Vector3::new(1.06, 2.0, -5.0);
        assert_eq!(g.check(&off), None);
        let d = g.engage(&off).unwrap_err();
        assert!((d - 0.06).abs() < 1e-12);
        // 3 cm: within the tolerance, not yet steady.
        assert!(g.engage(&Vector3::new(1.0, 2.03, -5.0)).is_err());
        assert_eq!(
            g.unsteady(Some(&off)).as_deref(),
            Some("hover 0.060 m from its hold point, beyond the 0.025 m that lets the arms out")
        );
        assert!(g.unsteady(None).is_some());
        assert_eq!(g.unsteady(Some(&Vector3::new(1.0, 2.02, -5.0))), None);
        // Engaged, it stays so and guards.
        assert_eq!(g.engage(&off), Ok(()));
        assert!(g.check(&off).is_some());
    }
}
