//! The complementary filter hobby robots balance with: the gyro integrated for the fast part
//! of the tilt, the accelerometer for the slow part, crossing over at one cutoff.

use super::measured::{Measurement, WheelOdometry};
use super::{Estimate, StateEstimator};
use twip_interfaces::{PlantState, StateEstimate};

/// θ2 ← α·(θ2 + ω·dt) + (1 − α)·θ_accel with α = τ/(τ + dt), τ = 1/(2π·cutoff); θ2' is the
/// raw gyro; θ1, θ1' from the encoders ([`WheelOdometry`]).
#[derive(Debug, Clone)]
pub struct ComplementaryFilter {
    alpha: f64,
    dt: f64,
    tilt: f64,
    rate: f64,
    wheel: WheelOdometry,
}

impl ComplementaryFilter {
    pub fn new(cutoff_hz: f64, dt: f64, wheel: WheelOdometry) -> Self {
        let tau = 1.0 / (2.0 * core::f64::consts::PI * cutoff_hz);
        ComplementaryFilter {
            alpha: tau / (tau + dt),
            dt,
            tilt: f64::NAN,
            rate: 0.0,
            wheel,
        }
    }
}

impl StateEstimator for ComplementaryFilter {
    fn estimate(
        &mut self,
        m: &Measurement,
        _applied_torque: f64,
        _truth: Option<&PlantState>,
        out: &mut Estimate,
    ) -> bool {
        if m.rate_rad_s.is_finite() {
            self.rate = m.rate_rad_s;
        }
        if self.tilt.is_nan() {
            // Starts on the accelerometer (nothing to estimate before its first reading).
            self.tilt = m.tilt_rad;
        } else {
            let predicted = self.tilt + self.rate * self.dt;
            self.tilt = if m.tilt_rad.is_finite() {
                self.alpha * predicted + (1.0 - self.alpha) * m.tilt_rad
            } else {
                predicted
            };
        }
        let (theta1, theta1_rate) = self.wheel.update(m.relative_rad, self.tilt, self.rate);
        out.x = [theta1, theta1_rate, self.tilt, self.rate];
        out.x.iter().all(|v| v.is_finite())
    }

    fn take_over(&mut self, previous: &StateEstimate) {
        self.tilt = previous.x[2];
        self.rate = previous.x[3];
        self.wheel.take_over(previous.x[1] - previous.x[3]);
    }
}
