//! A point-mass multicopter with the limits of a heavy quadrotor (DJI M350 class, 11.4 kg with
//! the arms): a cascaded position -> velocity -> acceleration controller, tilt from the
//! commanded acceleration, rate-limited yaw, and wind as a seeded Ornstein-Uhlenbeck
//! acceleration disturbance that makes a hovering vehicle drift a few centimetres.

use nalgebra::Vector3;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const G: f64 = 9.81;

/// Limits and gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Horizontal speed limit (m/s).
    pub max_speed_xy: f64,
    /// Climb/descent speed limit (m/s).
    pub max_speed_z: f64,
    /// Acceleration limit (m/s^2).
    pub max_accel: f64,
    /// Yaw rate limit (rad/s).
    pub max_yaw_rate: f64,
    /// Position error -> velocity gain (1/s).
    pub kp: f64,
    /// Velocity error -> acceleration gain (1/s).
    pub kv: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_speed_xy: 3.0,
            max_speed_z: 1.5,
            max_accel: 3.0,
            max_yaw_rate: 1.0,
            kp: 1.5,
            kv: 5.0,
        }
    }
}

/// The vehicle's true state (local NED, z down).
#[derive(Debug, Clone)]
pub struct Multicopter {
    /// Position (m).
    pub pos: Vector3<f64>,
    /// Velocity (m/s).
    pub vel: Vector3<f64>,
    /// Roll (rad).
    pub roll: f64,
    /// Pitch (rad).
    pub pitch: f64,
    /// Yaw (rad).
    pub yaw: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Body rates (rad/s) from the last step, roll and pitch.
    pub rates: (f64, f64),
    limits: Limits,
    wind: Vector3<f64>,
    gust_sigma: f64,
    rng: StdRng,
}

impl Multicopter {
    /// On the ground at the origin; `gust_sigma` (m/s^2) sets the wind disturbance.
    pub fn new(limits: Limits, gust_sigma: f64, seed: u64) -> Self {
        Self {
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
            yaw_rate: 0.0,
            rates: (0.0, 0.0),
            limits,
            wind: Vector3::zeros(),
            gust_sigma,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// True when resting on the ground (z = 0 is the ground, NED).
    pub fn on_ground(&self) -> bool {
        self.pos.z >= -1e-3 && self.vel.z.abs() < 0.05
    }

    /// Advances `dt` seconds. `target` is a position and yaw to fly to; `None` on the ground
    /// means stay there, in the air it means hold the current velocity at zero.
    pub fn step(&mut self, dt: f64, target: Option<(Vector3<f64>, f64)>, airborne: bool) {
        if !airborne {
            self.vel = Vector3::zeros();
            self.pos.z = 0.0;
            self.roll = 0.0;
            self.pitch = 0.0;
            self.rates = (0.0, 0.0);
            return;
        }
        let l = self.limits;
        let v_des = match target {
            Some((p, _)) => {
                let e = p - self.pos;
                let mut v = e * l.kp;
                let h = v.xy().norm();
                if h > l.max_speed_xy {
                    v.x *= l.max_speed_xy / h;
                    v.y *= l.max_speed_xy / h;
                }
                v.z = v.z.clamp(-l.max_speed_z, l.max_speed_z);
                v
            }
            None => Vector3::zeros(),
        };
        let mut a = (v_des - self.vel) * l.kv;
        let n = a.norm();
        if n > l.max_accel {
            a *= l.max_accel / n;
        }
        // Wind: mean-reverting gusts (time constant 2 s).
        let tau = 2.0;
        let noise = Vector3::new(self.gauss(), self.gauss(), 0.3 * self.gauss());
        self.wind += -self.wind / tau * dt + noise * (self.gust_sigma * (2.0 * dt / tau).sqrt());
        self.vel += (a + self.wind) * dt;
        self.pos += self.vel * dt;
        if self.pos.z > 0.0 {
            self.pos.z = 0.0;
            self.vel.z = self.vel.z.min(0.0);
        }
        // The vehicle tilts to produce the commanded horizontal acceleration.
        let (s, c) = self.yaw.sin_cos();
        let fwd = c * a.x + s * a.y;
        let right = -s * a.x + c * a.y;
        let (roll, pitch) = ((right / G).atan(), (-fwd / G).atan());
        self.rates = ((roll - self.roll) / dt, (pitch - self.pitch) / dt);
        self.roll = roll;
        self.pitch = pitch;
        if let Some((_, yaw)) = target {
            let mut e = yaw - self.yaw;
            e = (e + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            self.yaw_rate = (2.0 * e).clamp(-l.max_yaw_rate, l.max_yaw_rate);
        } else {
            self.yaw_rate = 0.0;
        }
        self.yaw = (self.yaw + self.yaw_rate * dt + std::f64::consts::PI)
            .rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
    }

    fn gauss(&mut self) -> f64 {
        // Box-Muller.
        let u1: f64 = self.rng.random_range(1e-12..1.0);
        let u2: f64 = self.rng.random_range(0.0..1.0);
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flies_to_a_target_and_respects_the_speed_limit() {
        let mut m = Multicopter::new(Limits::default(), 0.0, 1);
        m.pos.z = -5.0;
        let target = Vector3::new(10.0, 0.0, -5.0);
        let mut vmax: f64 = 0.0;
        for _ in 0..2000 {
            m.step(0.01, Some((target, 0.5)), true);
            vmax = vmax.max(m.vel.xy().norm());
        }
        assert!((m.pos - target).norm() < 0.02, "{:?}", m.pos);
        assert!(vmax <= 3.0 + 1e-9);
        assert!((m.yaw - 0.5).abs() < 1e-3);
    }

    #[test]
    fn wind_makes_a_hover_drift_a_little() {
        let mut m = Multicopter::new(Limits::default(), 0.3, 7);
        m.pos.z = -5.0;
        let hold = m.pos;
        let mut worst: f64 = 0.0;
        for _ in 0..3000 {
            m.step(0.01, Some((hold, 0.0)), true);
            worst = worst.max((m.pos - hold).norm());
        }
        assert!(worst > 0.005 && worst < 0.5, "drift {worst}");
    }
}
