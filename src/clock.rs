//! Mapping the autopilot's boot-time clock onto the companion's monotonic clock.
//!
//! Messages such as ATTITUDE carry `time_boot_ms`, the autopilot's time since boot. The
//! companion stamps each message when it arrives; arrival = sent + transport delay, and the
//! delay is never negative. So for every message `local_rx - boot` is the true clock offset
//! plus that message's delay, and the smallest value over a recent window is the best
//! estimate of the offset (the least-delayed message). Its error is between zero and that
//! message's own delay, which is unknown but is bounded by the spread the estimator reports.
//! The window is short (default 10 s) so that the two clocks' drift (crystals differ by tens of
//! ppm: < 1 ms over 10 s) stays negligible.
//!
//! TIMESYNC round trips give a second, independent estimate: offset = remote time minus the
//! midpoint of the round trip, with an error of at most half the round-trip time.
//!
//! An autopilot reboot makes its clock jump back; the estimator then starts over.
//! Pure: times are passed in, never read.

use std::collections::VecDeque;

/// A clock-offset estimate: `local_s = boot_s + offset_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    /// Local minus autopilot time (s).
    pub offset_s: f64,
    /// Upper bound of the estimate's error (s).
    pub error_bound_s: f64,
}

/// Lower-envelope estimator of the boot-clock offset from stamped arrivals.
#[derive(Debug, Clone)]
pub struct BootClock {
    window_s: f64,
    /// (local arrival s, local - boot s), arrival order.
    samples: VecDeque<(f64, f64)>,
    last_boot_s: Option<f64>,
    resets: u32,
}

impl BootClock {
    /// Keeps arrivals of the last `window_s` seconds.
    pub fn new(window_s: f64) -> Self {
        Self {
            window_s,
            samples: VecDeque::new(),
            last_boot_s: None,
            resets: 0,
        }
    }

    /// Records a message sent at autopilot time `boot_s` that arrived at local time `local_s`.
    pub fn observe(&mut self, boot_s: f64, local_s: f64) {
        if !(boot_s.is_finite() && local_s.is_finite()) {
            return;
        }
        // A clock that runs backwards by more than a second is a reboot, not reordering.
        if self.last_boot_s.is_some_and(|b| boot_s < b - 1.0) {
            self.samples.clear();
            self.resets += 1;
        }
        self.last_boot_s = Some(self.last_boot_s.map_or(boot_s, |b| b.max(boot_s)));
        self.samples.push_back((local_s, local_s - boot_s));
        while self
            .samples
            .front()
            .is_some_and(|s| s.0 < local_s - self.window_s)
        {
            self.samples.pop_front();
        }
    }

    /// How many times the autopilot's clock was seen to restart.
    pub fn resets(&self) -> u32 {
        self.resets
    }

    /// The current estimate; the bound is the spread between the least- and the median-delayed
    /// message in the window (a message's delay above the best one), or `None` before any data.
    pub fn offset(&self) -> Option<Offset> {
        let mut v: Vec<f64> = self.samples.iter().map(|s| s.1).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(Offset {
            offset_s: v[0],
            error_bound_s: v[v.len() / 2] - v[0],
        })
    }

    /// Local time of an autopilot timestamp, with the current estimate.
    pub fn to_local(&self, boot_s: f64) -> Option<f64> {
        self.offset().map(|o| boot_s + o.offset_s)
    }
}

/// Offset from one TIMESYNC round trip: the companion sent at `local_sent_s`, the autopilot
/// stamped `remote_s` (its boot time), the reply arrived at `local_rx_s`.
pub fn timesync_offset(local_sent_s: f64, remote_s: f64, local_rx_s: f64) -> Option<Offset> {
    let rtt = local_rx_s - local_sent_s;
    if !(rtt >= 0.0 && rtt.is_finite() && remote_s.is_finite()) {
        return None;
    }
    Some(Offset {
        offset_s: (local_sent_s + local_rx_s) / 2.0 - remote_s,
        error_bound_s: rtt / 2.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_delayed_message_gives_the_offset() {
        let mut c = BootClock::new(10.0);
        let true_offset = 1000.0;
        // 50 Hz messages with delays cycling 2..=11 ms; one message got through in 1 ms.
        for i in 0..500 {
            let boot = i as f64 * 0.02;
            let delay = if i == 250 {
                0.001
            } else {
                0.002 + (i % 10) as f64 * 0.001
            };
            c.observe(boot, boot + true_offset + delay);
        }
        let o = c.offset().unwrap();
        assert!((o.offset_s - (true_offset + 0.001)).abs() < 1e-9, "{o:?}");
        assert!(o.error_bound_s > 0.003 && o.error_bound_s < 0.01, "{o:?}");
        assert!((c.to_local(5.0).unwrap() - 1005.001).abs() < 1e-9);
    }

    #[test]
    fn a_reboot_restarts_the_estimate() {
        let mut c = BootClock::new(10.0);
        c.observe(100.0, 200.0);
        c.observe(0.5, 200.6);
        assert_eq!(c.resets(), 1);
        assert!((c.offset().unwrap().offset_s - 200.1).abs() < 1e-9);
    }

    #[test]
    fn timesync_uses_the_round_trip_midpoint() {
        let o = timesync_offset(10.0, 3.0, 10.004).unwrap();
        assert!((o.offset_s - 7.002).abs() < 1e-12 && (o.error_bound_s - 0.002).abs() < 1e-12);
        assert_eq!(timesync_offset(10.0, 3.0, 9.0), None);
    }
}
