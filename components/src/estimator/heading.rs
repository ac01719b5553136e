//! The heading from the two encoders: ψ = (φ_R − φ_L) / (2·k), k = track / (2·radius). Each
//! encoder reads its wheel against the body, φ − θ2, and the tilt cancels in the
//! difference, so the heading needs no gyro (a yaw gyro would add nothing at the rates a
//! balancing robot turns, and the thesis's IMU has none). Wheel slip is not seen: the heading
//! is the wheels' dead reckoning. Pure: no clock, no I/O.

use twip_model::params::Params;

/// The heading and its rate: the encoders' difference through a critically damped
/// alpha-beta tracker (the fading-memory filter of a constant-rate motion, discount
/// θ = e^(−ω·dt): α = 1 − θ², β = (1 − θ)²), so the rate is the difference's derivative
/// without its quantisation steps. Through a faulty encoder it goes on at its last rate.
#[derive(Debug, Clone)]
pub struct HeadingTracker {
    /// k = track / (2·radius).
    wheel_per_heading: f64,
    alpha: f64,
    beta: f64,
    dt: f64,
    yaw: f64,
    rate: f64,
    started: bool,
}

impl HeadingTracker {
    /// The tracker's bandwidth, rad/s: its rate lags the truth by about 2/ω = 50 ms on a
    /// ramp, beside the yaw's own time constant (0.35 s on the thesis's robot).
    pub const BANDWIDTH_RAD_S: f64 = 40.0;

    pub fn new(params: &Params, dt: f64) -> Self {
        let g = params.turning_geometry();
        let theta = (-Self::BANDWIDTH_RAD_S * dt).exp();
        HeadingTracker {
            wheel_per_heading: g.wheel_track_m / (2.0 * params.body.wheel_radius_m),
            alpha: 1.0 - theta * theta,
            beta: (1.0 - theta) * (1.0 - theta),
            dt,
            yaw: 0.0,
            rate: 0.0,
            started: false,
        }
    }

    /// One reading: the left and right encoders' angles against the body, rad (NaN for a
    /// faulty one). Returns (ψ, ψ'); before a first usable reading, NaN.
    pub fn update(&mut self, left_rad: f64, right_rad: f64) -> (f64, f64) {
        let predicted = self.yaw + self.rate * self.dt;
        let measured = (right_rad - left_rad) / (2.0 * self.wheel_per_heading);
        if !measured.is_finite() {
            if !self.started {
                return (f64::NAN, f64::NAN);
            }
            self.yaw = predicted;
            return (self.yaw, self.rate);
        }
        if !self.started {
            self.started = true;
            self.yaw = measured;
            return (self.yaw, self.rate);
        }
        let residual = measured - predicted;
        self.yaw = predicted + self.alpha * residual;
        self.rate += self.beta / self.dt * residual;
        (self.yaw, self.rate)
    }

    /// k·ψ: how far each wheel's angle is from the mean wheel's (the left behind by it, the
    /// right ahead), rad; 0 before a first reading.
    pub fn wheel_offset_rad(&self) -> f64 {
        if self.started && self.yaw != 0.0 {
            self.wheel_per_heading * self.yaw
        } else {
            0.0
        }
    }

    /// Continues from a replaced estimator's heading rate (a swap: the heading itself is
    /// measured, its rate is filtered state).
    pub fn take_over(&mut self, yaw: f64, rate: f64) {
        if yaw.is_finite() && rate.is_finite() {
            self.yaw = yaw;
            self.rate = rate;
            self.started = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::sensors;

    #[test]
    fn the_encoders_difference_is_the_heading_and_its_rate_follows_a_turn() {
        let p = Params::thesis();
        let dt = 1e-3;
        let mut h = HeadingTracker::new(&p, dt);
        let g = p.turning_geometry();
        let k = g.wheel_track_m / (2.0 * p.body.wheel_radius_m);
        let s = &p.sensors;
        // Turning at 0.8 rad/s while the body rocks (the tilt cancels) and rolls forward.
        let (mut yaw_err, mut rate_err) = (0.0f64, 0.0f64);
        for i in 0..3000 {
            let t = i as f64 * dt;
            let (psi, theta1, tilt) = (0.8 * t, 2.0 * t, 0.05 * (7.0 * t).sin());
            let read =
                |phi: f64| sensors::angle_from_counts(s, sensors::encoder_counts(s, phi - tilt));
            let (yaw, rate) = h.update(read(theta1 - k * psi), read(theta1 + k * psi));
            if t > 0.5 {
                yaw_err = yaw_err.max((yaw - psi).abs());
                rate_err = rate_err.max((rate - 0.8).abs());
            }
        }
        // Within the encoders' quantisation (2π/pulses per wheel, over 2k) and a few % of
        // the rate.
        let step = std::f64::consts::TAU / s.encoder_pulses_per_rev as f64 / (2.0 * k);
        assert!(yaw_err < 2.0 * step, "{yaw_err} vs step {step}");
        assert!(rate_err < 0.05 * 0.8, "{rate_err}");
        // A faulty encoder: the heading goes on at its rate.
        let (before, rate) = (h.yaw, h.rate);
        let (yaw, _) = h.update(f64::NAN, 1.0);
        assert!((yaw - (before + rate * dt)).abs() < 1e-12);
        // Nothing usable yet: NaN, not 0 (the controller holds its yaw loop).
        let mut fresh = HeadingTracker::new(&p, dt);
        assert!(fresh.update(f64::NAN, 0.0).0.is_nan());
    }
}
