//! A two-state Kalman filter of the tilt and the gyro's bias: the gyro drives the prediction,
//! the accelerometer's tilt corrects it, trusted less the further its specific force is from
//! 1 g (then it feels motion as well as gravity).

use super::measured::{Measurement, WheelOdometry};
use super::{Estimate, StateEstimator};
use nalgebra::{Matrix2, Vector2};
use twip_interfaces::{PlantState, StateEstimate};

/// The noise a [`TiltBiasKalmanFilter`] assumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltBiasNoise {
    /// 1σ of one gyro sample, rad/s.
    pub gyro_std_rad_s: f64,
    /// 1σ of the accelerometer tilt at 1 g, rad: its noise plus the motion it cannot tell
    /// from gravity.
    pub accel_tilt_std_rad: f64,
    /// The departure of |specific force| from 1 g that doubles the tilt's standard deviation
    /// (its variance grows with the square of the departure), g.
    pub trust_band_g: f64,
    /// The bias's random walk, rad/s per √s, and its 1σ at the start, rad/s.
    pub bias_walk_rad_s_sqrt_s: f64,
    pub bias_initial_std_rad_s: f64,
}

/// x = [θ2, b]: θ2 ← θ2 + (ω − b)·dt, b a random walk; z = θ_accel.
#[derive(Debug, Clone)]
pub struct TiltBiasKalmanFilter {
    noise: TiltBiasNoise,
    dt: f64,
    x: Vector2<f64>,
    p: Matrix2<f64>,
    initialised: bool,
    rate: f64,
    wheel: WheelOdometry,
}

impl TiltBiasKalmanFilter {
    pub fn new(noise: TiltBiasNoise, dt: f64, wheel: WheelOdometry) -> Self {
        TiltBiasKalmanFilter {
            noise,
            dt,
            x: Vector2::zeros(),
            p: Matrix2::identity(),
            initialised: false,
            rate: 0.0,
            wheel,
        }
    }

    fn start(&mut self, tilt: f64, bias: f64, bias_variance: f64) {
        self.x = Vector2::new(tilt, bias);
        let a = self.noise.accel_tilt_std_rad;
        self.p = Matrix2::new(a * a, 0.0, 0.0, bias_variance);
        self.initialised = true;
    }
}

impl StateEstimator for TiltBiasKalmanFilter {
    fn estimate(
        &mut self,
        m: &Measurement,
        _applied_torque: f64,
        _truth: Option<&PlantState>,
        out: &mut Estimate,
    ) -> bool {
        let n = self.noise;
        if !self.initialised {
            if !m.tilt_rad.is_finite() {
                return false;
            }
            self.start(m.tilt_rad, 0.0, n.bias_initial_std_rad_s.powi(2));
        } else {
            // Prediction; with the gyro out, the last rate is held and trusted less.
            let dt = self.dt;
            let (omega, omega_var) = if m.rate_rad_s.is_finite() {
                (m.rate_rad_s, n.gyro_std_rad_s.powi(2))
            } else {
                (self.rate + self.x[1], 100.0 * n.gyro_std_rad_s.powi(2))
            };
            self.x[0] += (omega - self.x[1]) * dt;
            let f = Matrix2::new(1.0, -dt, 0.0, 1.0);
            let q = Matrix2::new(
                omega_var * dt * dt,
                0.0,
                0.0,
                n.bias_walk_rad_s_sqrt_s.powi(2) * dt,
            );
            self.p = f * self.p * f.transpose() + q;
            out.innovation = [f64::NAN; 3];
            out.nis = 0.0;
            out.measurements_used = 0;
            if m.tilt_rad.is_finite() {
                let departure = (m.specific_force_g - 1.0) / n.trust_band_g;
                let r = n.accel_tilt_std_rad.powi(2) * (1.0 + departure * departure);
                let y = m.tilt_rad - self.x[0];
                let s = self.p[(0, 0)] + r;
                let k = self.p.column(0) / s;
                self.x += k * y;
                // Joseph form: P ← (I − kh)·P·(I − kh)ᵀ + k·r·kᵀ, h = [1, 0].
                let i_kh = Matrix2::new(1.0 - k[0], 0.0, -k[1], 1.0);
                self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * r;
                out.innovation[0] = y;
                out.nis = y * y / s;
                out.measurements_used = 1;
            }
        }
        if m.rate_rad_s.is_finite() {
            self.rate = m.rate_rad_s - self.x[1];
        }
        if !(self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())) {
            self.initialised = false;
            return false;
        }
        let (theta1, theta1_rate) = self.wheel.update(m.relative_rad, self.x[0], self.rate);
        out.x = [theta1, theta1_rate, self.x[0], self.rate];
        out.variance[2] = self.p[(0, 0)];
        out.gyro_bias = self.x[1];
        out.gyro_bias_variance = self.p[(1, 1)];
        out.x.iter().all(|v| v.is_finite())
    }

    fn take_over(&mut self, previous: &StateEstimate) {
        let bias = if previous.gyro_bias_rad_s.is_finite() {
            previous.gyro_bias_rad_s
        } else {
            0.0
        };
        let var = previous.gyro_bias_variance;
        let var = if var.is_finite() && var > 0.0 {
            var
        } else {
            self.noise.bias_initial_std_rad_s.powi(2)
        };
        if !self.initialised {
            self.start(previous.x[2], bias, var);
        } else {
            self.x[0] = previous.x[2];
        }
        self.rate = previous.x[3];
        self.wheel.take_over(previous.x[1] - previous.x[3]);
    }
}
