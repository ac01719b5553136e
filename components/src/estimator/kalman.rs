//! The full-state Kalman filter on the linearised model, optionally with the gyro's bias as a
//! fifth state.

use super::measured::Measurement;
use super::{Estimate, StateEstimator};
use nalgebra::{Matrix4, Matrix5, RowVector4, RowVector5, Vector4, Vector5};
use twip_interfaces::{PlantState, StateEstimate};
use twip_model::dynamics::PlantModel;
use twip_model::linear::LinearModel;
use twip_model::params::Params;

/// The noise a [`FullStateKalmanFilter`] assumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FullStateNoise {
    /// 1σ of unmodelled torque on the wheels and on the body, N·m.
    pub process_noise_torque_nm: f64,
    /// 1σ of the accelerometer's tilt once the sensor point's modelled acceleration is
    /// accounted for, rad (its noise: [`super::derived_accel_tilt_std`]).
    pub accel_tilt_std_rad: f64,
    /// 1σ of one gyro sample, rad/s.
    pub gyro_std_rad_s: f64,
    /// 1σ of the encoder angle, rad (a pulse's uniform quantisation error: q/√12).
    pub encoder_std_rad: f64,
    /// Estimate the gyro's bias: its random walk, rad/s per √s, and its 1σ at the start, rad/s.
    pub bias: Option<(f64, f64)>,
}

/// Kalman filter on the linearised model, x = [θ1, θ1', θ2, θ2', b].
///
/// Prediction with the torque commanded in the previous cycle; process noise is an unmodelled
/// torque on the wheels and on the body. Measurements, each taken in on its own (their noises
/// are independent, so one after the other equals all at once) and left out when faulty:
/// - the accelerometer's tilt, modelled as the sensor feels it: θ2 − (r·θ1'' + h·θ2'')/g, the
///   accelerations from the linear model (a forward wheel acceleration reads as a backward
///   lean, so the filter need not treat it as noise);
/// - the gyro, θ2' + b;
/// - the encoders' mean, θ1 − θ2.
///
/// Without bias estimation the fifth state stays 0 with zero variance. All matrices are
/// fixed-size: no allocation per cycle.
#[derive(Debug, Clone)]
pub struct FullStateKalmanFilter {
    ad: Matrix5<f64>,
    bd: Vector5<f64>,
    q: Matrix5<f64>,
    h: [RowVector5<f64>; 3],
    /// Feed-through of the torque into each measurement.
    d: [f64; 3],
    r: [f64; 3],
    /// θ2'' = a2·x + b2·u, for the published body acceleration.
    a2: RowVector4<f64>,
    b2: f64,
    x: Vector5<f64>,
    p: Matrix5<f64>,
    noise: FullStateNoise,
    initialised: bool,
}

impl FullStateKalmanFilter {
    /// `with_back_emf`: predict with the motors' back-EMF damping (the robot as built).
    pub fn new(params: &Params, dt: f64, noise: FullStateNoise, with_back_emf: bool) -> Self {
        let plant = if with_back_emf {
            PlantModel::with_motors(params)
        } else {
            PlantModel::design(params)
        };
        let lin = LinearModel::upright(&plant);
        let model = lin.discretize(dt);
        let body = lin.body_disturbance(&plant).discretize(dt).bd;
        let s2 = noise.process_noise_torque_nm.powi(2);
        let q4: Matrix4<f64> = (model.bd * model.bd.transpose() + body * body.transpose()) * s2
            + Matrix4::identity() * 1e-12;
        let mut ad = Matrix5::identity();
        ad.fixed_view_mut::<4, 4>(0, 0).copy_from(&model.ad);
        let mut bd = Vector5::zeros();
        bd.fixed_rows_mut::<4>(0).copy_from(&model.bd);
        let mut q = Matrix5::zeros();
        q.fixed_view_mut::<4, 4>(0, 0).copy_from(&q4);
        if let Some((walk, _)) = noise.bias {
            q[(4, 4)] = walk * walk * dt;
        }
        let (r_w, h_s, g) = (
            params.body.wheel_radius_m,
            params.sensors.accel_mount_height_m,
            params.body.gravity_m_s2,
        );
        let a1 = lin.a.row(1);
        let a2 = lin.a.row(3).into_owned();
        let accel = RowVector4::new(0.0, 0.0, 1.0, 0.0) - (a1 * r_w + a2 * h_s) / g;
        let h = [
            RowVector5::new(accel[0], accel[1], accel[2], accel[3], 0.0),
            RowVector5::new(0.0, 0.0, 0.0, 1.0, 1.0),
            RowVector5::new(1.0, 0.0, -1.0, 0.0, 0.0),
        ];
        let d = [-(lin.b[1] * r_w + lin.b[3] * h_s) / g, 0.0, 0.0];
        let r = [
            // Floors: a parameter file with no noise at all must not make a singular update.
            noise.accel_tilt_std_rad.powi(2).max(1e-10),
            noise.gyro_std_rad_s.powi(2).max(1e-10),
            noise.encoder_std_rad.powi(2).max(1e-12),
        ];
        FullStateKalmanFilter {
            ad,
            bd,
            q,
            h,
            d,
            r,
            a2,
            b2: lin.b[3],
            x: Vector5::zeros(),
            p: Matrix5::identity(),
            noise,
            initialised: false,
        }
    }

    pub fn state(&self) -> &Vector5<f64> {
        &self.x
    }

    fn initial_covariance(&self, bias_variance: f64) -> Matrix5<f64> {
        Matrix5::from_diagonal(&Vector5::new(
            1e-4,
            1e-2,
            self.r[0].max(1e-6),
            1e-2,
            if self.noise.bias.is_some() {
                bias_variance
            } else {
                0.0
            },
        ))
    }

    fn bias_initial_variance(&self) -> f64 {
        self.noise.bias.map(|(_, s)| s * s).unwrap_or(0.0)
    }
}

impl StateEstimator for FullStateKalmanFilter {
    fn estimate(
        &mut self,
        m: &Measurement,
        applied_torque: f64,
        _truth: Option<&PlantState>,
        out: &mut Estimate,
    ) -> bool {
        let u = if applied_torque.is_finite() {
            applied_torque
        } else {
            0.0
        };
        let z = [m.tilt_rad, m.rate_rad_s, m.relative_rad];
        out.innovation = [f64::NAN; 3];
        out.nis = 0.0;
        out.measurements_used = 0;
        if !self.initialised {
            if !(m.tilt_rad.is_finite() && m.relative_rad.is_finite()) {
                return false;
            }
            let rate = if m.rate_rad_s.is_finite() {
                m.rate_rad_s
            } else {
                0.0
            };
            self.x = Vector5::new(m.relative_rad + m.tilt_rad, 0.0, m.tilt_rad, rate, 0.0);
            self.p = self.initial_covariance(self.bias_initial_variance());
            self.initialised = true;
        } else {
            self.x = self.ad * self.x + self.bd * u;
            self.p = self.ad * self.p * self.ad.transpose() + self.q;
            for (i, z) in z.into_iter().enumerate() {
                if !z.is_finite() {
                    continue;
                }
                let h = &self.h[i];
                let y = z - (h * self.x)[0] - self.d[i] * u;
                let ph = self.p * h.transpose();
                let s = (h * ph)[0] + self.r[i];
                if !(s.is_finite() && s > 0.0) {
                    continue;
                }
                let k = ph / s;
                self.x += k * y;
                // Joseph form keeps P symmetric positive definite.
                let i_kh = Matrix5::identity() - k * h;
                self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * self.r[i];
                out.innovation[i] = y;
                out.nis += y * y / s;
                out.measurements_used += 1;
            }
        }
        if !(self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())) {
            // Never carry a non-finite estimate forward: start over from the next reading.
            self.initialised = false;
            return false;
        }
        out.x = [self.x[0], self.x[1], self.x[2], self.x[3]];
        out.variance = [
            self.p[(0, 0)],
            self.p[(1, 1)],
            self.p[(2, 2)],
            self.p[(3, 3)],
        ];
        let x4 = Vector4::new(self.x[0], self.x[1], self.x[2], self.x[3]);
        out.theta2_accel = (self.a2 * x4)[0] + self.b2 * u;
        if self.noise.bias.is_some() {
            out.gyro_bias = self.x[4];
            out.gyro_bias_variance = self.p[(4, 4)];
        }
        true
    }

    fn take_over(&mut self, previous: &StateEstimate) {
        let bias = if self.noise.bias.is_some() && previous.gyro_bias_rad_s.is_finite() {
            previous.gyro_bias_rad_s
        } else {
            0.0
        };
        let [a, b, c, d] = previous.x;
        self.x = Vector5::new(a, b, c, d, bias);
        if !self.initialised {
            // No covariance of its own yet: the previous filter's, or this filter's start.
            let v = previous.variance;
            let bias_var = match previous.gyro_bias_variance {
                s if s.is_finite() && s > 0.0 => s,
                _ => self.bias_initial_variance(),
            };
            self.p = if v.iter().all(|v| v.is_finite() && *v > 0.0) {
                let mut p = self.initial_covariance(bias_var);
                for (i, v) in v.iter().enumerate() {
                    p[(i, i)] = *v;
                }
                p
            } else {
                self.initial_covariance(bias_var)
            };
            self.initialised = true;
        }
    }
}
