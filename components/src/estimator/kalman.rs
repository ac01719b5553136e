use super::StateEstimator;
use nalgebra::{Matrix3, Matrix4, SMatrix, Vector3, Vector4};
use twip_interfaces::{PlantState, SensorReading, StateEstimate};
use twip_model::dynamics::PlantModel;
use twip_model::linear::{DiscreteModel, LinearModel};
use twip_model::params::Params;
use twip_model::sensors;

/// Kalman filter on the linearised design model, x = [θ1, θ1', θ2, θ2'].
///
/// Measurements z = [θ2 from the accelerometer (atan2 of gravity), θ2' from the gyro,
/// θ1 − θ2 from the mean of both encoders]. Prediction with the torque commanded in the
/// previous cycle; process noise is an unmodelled torque on the wheels and on the body.
/// All matrices are fixed-size: no allocation per cycle.
#[derive(Debug, Clone)]
pub struct TiltKalmanFilter {
    model: DiscreteModel,
    q: Matrix4<f64>,
    r: Matrix3<f64>,
    h: SMatrix<f64, 3, 4>,
    x: Vector4<f64>,
    p: Matrix4<f64>,
    initialised: bool,
    params: Params,
}

impl TiltKalmanFilter {
    /// `process_noise_nm`: 1σ of unmodelled torque; `accel_tilt_std`: 1σ of the accelerometer
    /// tilt, rad (noise plus wheel acceleration it mistakes for gravity).
    /// `with_back_emf`: predict with the motors' back-EMF damping (the robot as built).
    pub fn new(
        params: &Params,
        dt: f64,
        process_noise_nm: f64,
        accel_tilt_std: f64,
        with_back_emf: bool,
    ) -> Self {
        let plant = if with_back_emf {
            PlantModel::with_motors(params)
        } else {
            PlantModel::design(params)
        };
        let lin = LinearModel::upright(&plant);
        let model = lin.discretize(dt);
        let body = lin.body_disturbance(&plant).discretize(dt).bd;
        let s2 = process_noise_nm * process_noise_nm;
        let q = (model.bd * model.bd.transpose() + body * body.transpose()) * s2
            + Matrix4::identity() * 1e-12;
        let s = &params.sensors;
        let gyro_std = s.gyro_noise_v / s.gyro_sensitivity_v_rad_s;
        let enc_q = core::f64::consts::TAU / s.encoder_pulses_per_rev as f64;
        let r = Matrix3::from_diagonal(&Vector3::new(
            accel_tilt_std * accel_tilt_std,
            (gyro_std * gyro_std).max(1e-8),
            // Uniform quantisation error of one pulse, averaged over two encoders.
            enc_q * enc_q / 12.0 / 2.0,
        ));
        #[rustfmt::skip]
        let h = SMatrix::<f64, 3, 4>::new(
            0.0, 0.0, 1.0, 0.0,
            0.0, 0.0, 0.0, 1.0,
            1.0, 0.0, -1.0, 0.0,
        );
        TiltKalmanFilter {
            model,
            q,
            r,
            h,
            x: Vector4::zeros(),
            p: Matrix4::identity(),
            initialised: false,
            params: params.clone(),
        }
    }

    /// Converts a raw reading to z = [θ2, θ2', θ1 − θ2] with the thesis's formulas.
    pub fn measurement(&self, r: &SensorReading) -> Vector3<f64> {
        let s = &self.params.sensors;
        let tilt = sensors::tilt_from_accel(s, r.accel_x_v, r.accel_y_v);
        let rate = sensors::rate_from_gyro(s, r.gyro_v);
        let rel = 0.5
            * (sensors::angle_from_counts(s, r.encoder_counts[0])
                + sensors::angle_from_counts(s, r.encoder_counts[1]));
        Vector3::new(tilt, rate, rel)
    }

    pub fn state(&self) -> &Vector4<f64> {
        &self.x
    }
}

impl StateEstimator for TiltKalmanFilter {
    fn estimate(
        &mut self,
        reading: &SensorReading,
        applied_torque: f64,
        _truth: Option<&PlantState>,
        out: &mut StateEstimate,
    ) -> bool {
        let z = self.measurement(reading);
        let usable = z.iter().all(|v| v.is_finite());
        if !self.initialised {
            if !usable {
                return false;
            }
            self.x = Vector4::new(z[2] + z[0], 0.0, z[0], z[1]);
            self.p = Matrix4::from_diagonal(&Vector4::new(1e-4, 1e-2, self.r[(0, 0)], 1e-2));
            self.initialised = true;
        } else {
            let u = if applied_torque.is_finite() {
                applied_torque
            } else {
                0.0
            };
            self.x = self.model.ad * self.x + self.model.bd * u;
            self.p = self.model.ad * self.p * self.model.ad.transpose() + self.q;
            if usable {
                let y = z - self.h * self.x;
                let s = self.h * self.p * self.h.transpose() + self.r;
                if let Some(s_inv) = s.try_inverse() {
                    let k = self.p * self.h.transpose() * s_inv;
                    self.x += k * y;
                    // Joseph form keeps P symmetric positive definite.
                    let i_kh = Matrix4::identity() - k * self.h;
                    self.p = i_kh * self.p * i_kh.transpose() + k * self.r * k.transpose();
                }
            }
        }
        if !(self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())) {
            // Never carry a non-finite estimate forward: start over from the next reading.
            self.initialised = false;
            out.x = [f64::NAN; 4];
            return false;
        }
        out.x = [self.x[0], self.x[1], self.x[2], self.x[3]];
        out.variance = [
            self.p[(0, 0)],
            self.p[(1, 1)],
            self.p[(2, 2)],
            self.p[(3, 3)],
        ];
        out.measured_tilt_rad = z[0];
        usable
    }

    fn take_over(&mut self, previous: &StateEstimate) {
        self.x = Vector4::from(previous.x);
        if !self.initialised {
            // No covariance of its own yet: the previous filter's, or this filter's start.
            let v = previous.variance;
            self.p = if v.iter().all(|v| v.is_finite() && *v > 0.0) {
                Matrix4::from_diagonal(&Vector4::from(v))
            } else {
                Matrix4::from_diagonal(&Vector4::new(1e-4, 1e-2, self.r[(0, 0)], 1e-2))
            };
            self.initialised = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::{SensorAcquisition, SimulatedImuEncoder};
    use twip_model::dynamics::{Inputs, State};

    /// Simulates the robot under a fixed torque profile, senses it with noise, and filters.
    fn run(noise: f64) -> (f64, f64) {
        let p = Params::thesis();
        let dt = 1e-3;
        let plant = PlantModel::with_motors(&p);
        let mut sensor = SimulatedImuEncoder::new(p.clone(), 3, noise);
        let mut kf = TiltKalmanFilter::new(&p, dt, 0.2, 0.02, true);
        let mut x = State::new(0.0, 0.0, 0.01, 0.0);
        let (mut err_tilt, mut err_rate) = (0.0f64, 0.0f64);
        let mut tau = 0.0;
        for k in 0..2000 {
            let (q1, q2) = plant.accelerations(
                &x,
                &Inputs {
                    voltage_v: [tau / 0.631, tau / 0.631],
                    ..Default::default()
                },
            );
            let truth = PlantState {
                theta1_rad: x[0],
                theta1_rate_rad_s: x[1],
                theta2_rad: x[2],
                theta2_rate_rad_s: x[3],
                theta1_accel_rad_s2: q1,
                theta2_accel_rad_s2: q2,
                ..Default::default()
            };
            let mut r = SensorReading::default();
            sensor.acquire(&truth, &mut r);
            let mut est = StateEstimate::default();
            assert!(kf.estimate(&r, tau, None, &mut est));
            if k > 500 {
                err_tilt = err_tilt.max((est.x[2] - x[2]).abs());
                err_rate = err_rate.max((est.x[3] - x[3]).abs());
            }
            // A crude PD keeps the robot near upright for the test.
            tau = (60.0 * x[2] + 10.0 * x[3]).clamp(-2.5, 2.5);
            let v = tau / 0.631;
            x = plant.rk4_step(
                &x,
                &Inputs {
                    voltage_v: [v, v],
                    ..Default::default()
                },
                dt,
            );
        }
        (err_tilt, err_rate)
    }

    #[test]
    fn filter_tracks_tilt_better_than_the_raw_accelerometer() {
        let (tilt, rate) = run(1.0);
        // Raw accelerometer 1σ ≈ 2 mV/312 mV/g ≈ 6 mrad; the filter's worst case stays within
        // a few mrad of the truth.
        assert!(tilt < 0.01, "max tilt error {tilt}");
        assert!(rate < 0.05, "max rate error {rate}");
    }

    #[test]
    fn a_takeover_continues_from_the_previous_estimate() {
        let p = Params::thesis();
        let mut kf = TiltKalmanFilter::new(&p, 1e-3, 0.2, 0.02, true);
        // Upright, the wheels 0.3 rad on from where the encoders started.
        let c = sensors::encoder_counts(&p.sensors, 0.3);
        let upright = SensorReading {
            accel_x_v: 2.5,
            accel_y_v: 3.5,
            gyro_v: 2.5,
            encoder_counts: [c, c],
            ..Default::default()
        };
        let prev = StateEstimate {
            x: [0.3, 0.1, 0.0, 0.0],
            variance: [1e-6; 4],
            ..Default::default()
        };
        kf.take_over(&prev);
        let mut est = StateEstimate::default();
        assert!(kf.estimate(&upright, 0.0, None, &mut est));
        // The wheel speed is not measured directly: it comes from the previous estimate,
        // not from the filter's own zero start.
        assert!((est.x[1] - 0.1).abs() < 0.02, "{:?}", est.x);
        assert!((est.x[0] - 0.3).abs() < 0.01, "{:?}", est.x);
        let mut fresh = TiltKalmanFilter::new(&p, 1e-3, 0.2, 0.02, true);
        fresh.estimate(&upright, 0.0, None, &mut est);
        assert_eq!(est.x[1], 0.0, "a fresh filter starts at rest");
    }

    #[test]
    fn non_finite_reading_is_reported_and_keeps_the_prediction() {
        let p = Params::thesis();
        let mut kf = TiltKalmanFilter::new(&p, 1e-3, 0.2, 0.02, false);
        let good = SensorReading {
            accel_x_v: 2.5,
            accel_y_v: 3.5,
            gyro_v: 2.5,
            ..Default::default()
        };
        let mut est = StateEstimate::default();
        assert!(kf.estimate(&good, 0.0, None, &mut est));
        let bad = SensorReading {
            gyro_v: f64::NAN,
            ..good
        };
        assert!(!kf.estimate(&bad, 0.0, None, &mut est));
        assert!(est.x.iter().all(|v| v.is_finite()));
    }
}
