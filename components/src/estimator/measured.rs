//! The thesis's signal path (§6.3, §7): raw readings converted with its formulas, the gyro
//! through a Butterworth low-pass, θ2'' by differentiating the filtered gyro, θ1 from the
//! encoders plus the tilt. The states it measures feed the per-state toggles of every
//! estimator, and on their own they are the `measured` estimator (the thesis with all its
//! Kalman toggles off).

use super::butterworth::ButterworthLowPass;
use super::{Estimate, StateEstimator};
use twip_interfaces::{
    PlantState, SENSOR_ACCEL_X, SENSOR_ACCEL_Y, SENSOR_ENCODER_LEFT, SENSOR_ENCODER_RIGHT,
    SENSOR_GYRO, SensorReading, StateEstimate,
};
use twip_model::params::SensorParams;
use twip_model::sensors;

/// One reading in physical units. A channel found faulty is NaN here, so no estimator can
/// use it by mistake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Tilt from the accelerometer, atan2 of the specific force in the sensor plane, rad.
    pub tilt_rad: f64,
    /// |specific force| in the sensor plane, g (1 at rest).
    pub specific_force_g: f64,
    /// Pitch rate from the gyro, rad/s.
    pub rate_rad_s: f64,
    /// Wheel angle relative to the body, θ1 − θ2, from the encoders (the mean of those
    /// usable), rad.
    pub relative_rad: f64,
}

impl Measurement {
    /// Converts `r` with the thesis's formulas, leaving out the channels in `faulty`.
    pub fn convert(s: &SensorParams, r: &SensorReading, faulty: u32) -> Measurement {
        let accel_ok = faulty & (SENSOR_ACCEL_X | SENSOR_ACCEL_Y) == 0;
        let (tilt, force) = if accel_ok {
            let sens = s.accel_sensitivity_v_g;
            let gx = (r.accel_x_v - s.accel_x_neutral_v) / sens;
            let gy = (r.accel_y_v - s.accel_y_at_rest_v) / sens + 1.0;
            (
                sensors::tilt_from_accel(s, r.accel_x_v, r.accel_y_v),
                gx.hypot(gy),
            )
        } else {
            (f64::NAN, f64::NAN)
        };
        let rate = if faulty & SENSOR_GYRO == 0 {
            sensors::rate_from_gyro(s, r.gyro_v)
        } else {
            f64::NAN
        };
        let left = faulty & SENSOR_ENCODER_LEFT == 0;
        let right = faulty & SENSOR_ENCODER_RIGHT == 0;
        let angle = |c| sensors::angle_from_counts(s, c);
        let relative = match (left, right) {
            (true, true) => 0.5 * (angle(r.encoder_counts[0]) + angle(r.encoder_counts[1])),
            (true, false) => angle(r.encoder_counts[0]),
            (false, true) => angle(r.encoder_counts[1]),
            (false, false) => f64::NAN,
        };
        Measurement {
            tilt_rad: tilt,
            specific_force_g: force,
            rate_rad_s: rate,
            relative_rad: relative,
        }
    }
}

/// Wheel angle and speed from the encoders and a tilt: θ1 = (θ1 − θ2) + θ2, and
/// θ1' = low-passed d(θ1 − θ2)/dt + θ2' (differentiating the encoder, not the noisy tilt).
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    speed: ButterworthLowPass,
    previous: f64,
    /// Periods since `previous` was read (more than one after an encoder outage).
    periods: f64,
    relative_speed: f64,
    dt: f64,
}

impl WheelOdometry {
    pub fn new(order: u32, cutoff_hz: f64, dt: f64) -> Self {
        WheelOdometry {
            speed: ButterworthLowPass::new(order, cutoff_hz, dt),
            previous: f64::NAN,
            periods: 1.0,
            relative_speed: 0.0,
            dt,
        }
    }

    /// (θ1, θ1') for this cycle's encoder angle and the tilt and tilt rate to add. With the
    /// encoders out, the relative speed holds its last value and θ1 is NaN.
    pub fn update(&mut self, relative: f64, tilt: f64, tilt_rate: f64) -> (f64, f64) {
        if relative.is_finite() {
            if self.previous.is_finite() {
                let speed = (relative - self.previous) / (self.periods * self.dt);
                self.relative_speed = self.speed.step(speed);
            }
            self.previous = relative;
            self.periods = 1.0;
        } else {
            self.periods += 1.0;
        }
        (relative + tilt, self.relative_speed + tilt_rate)
    }

    /// Continue from an estimate (a swap): the speed filter starts settled on its relative
    /// speed (not on the first difference of counts, one count a period being 6 rad/s).
    pub fn take_over(&mut self, relative_speed: f64) {
        if relative_speed.is_finite() {
            self.relative_speed = relative_speed;
            if !self.speed.started() {
                self.speed.step(relative_speed);
            }
        }
    }
}

/// What the thesis's software measured, each state on its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredStates {
    /// [θ1, θ1', θ2, θ2'], rad and rad/s (NaN where its sensor was faulty).
    pub x: [f64; 4],
    /// θ2'', rad/s²: the difference of successive filtered gyro rates.
    pub theta2_accel: f64,
}

/// The signal path that makes [`MeasuredStates`].
#[derive(Debug, Clone)]
pub struct ThesisSignalPath {
    gyro: ButterworthLowPass,
    wheel: WheelOdometry,
    previous_rate: f64,
    dt: f64,
}

impl ThesisSignalPath {
    /// The gyro's Butterworth low-pass (`order`, `cutoff_hz`), and the encoder speed's
    /// (`wheel_cutoff_hz`, same order).
    pub fn new(order: u32, cutoff_hz: f64, wheel_cutoff_hz: f64, dt: f64) -> Self {
        ThesisSignalPath {
            gyro: ButterworthLowPass::new(order, cutoff_hz, dt),
            wheel: WheelOdometry::new(order.max(1), wheel_cutoff_hz, dt),
            previous_rate: f64::NAN,
            dt,
        }
    }

    pub fn update(&mut self, m: &Measurement) -> MeasuredStates {
        let rate_ok = m.rate_rad_s.is_finite();
        let rate = self.gyro.step(m.rate_rad_s);
        let theta2_accel = if rate_ok && self.previous_rate.is_finite() {
            (rate - self.previous_rate) / self.dt
        } else {
            0.0
        };
        if rate_ok {
            self.previous_rate = rate;
        }
        let rate = if rate_ok { rate } else { f64::NAN };
        let (theta1, theta1_rate) = self.wheel.update(m.relative_rad, m.tilt_rad, rate);
        MeasuredStates {
            x: [theta1, theta1_rate, m.tilt_rad, rate],
            theta2_accel,
        }
    }
}

/// The `measured` estimator: the thesis's signal path alone, every Kalman toggle off.
/// A state whose sensor is out holds its last value for the cycle.
#[derive(Debug, Clone)]
pub struct MeasuredEstimator {
    path: ThesisSignalPath,
    last: [f64; 4],
}

impl MeasuredEstimator {
    pub fn new(path: ThesisSignalPath) -> Self {
        MeasuredEstimator {
            path,
            last: [f64::NAN; 4],
        }
    }
}

impl StateEstimator for MeasuredEstimator {
    fn estimate(
        &mut self,
        m: &Measurement,
        _applied_torque: f64,
        _truth: Option<&PlantState>,
        out: &mut Estimate,
    ) -> bool {
        let s = self.path.update(m);
        for (last, v) in self.last.iter_mut().zip(s.x) {
            if v.is_finite() {
                *last = v;
            }
        }
        out.x = self.last;
        out.theta2_accel = s.theta2_accel;
        self.last.iter().all(|v| v.is_finite())
    }

    fn take_over(&mut self, previous: &StateEstimate) {
        self.last = previous.x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::Params;

    #[test]
    fn a_faulty_channel_is_nan_and_one_encoder_is_enough() {
        let p = Params::thesis();
        let s = &p.sensors;
        let c = sensors::encoder_counts(s, 0.5);
        let r = SensorReading {
            accel_x_v: 2.5,
            accel_y_v: 3.5,
            gyro_v: 2.5,
            encoder_counts: [c, 1_000_000],
            ..Default::default()
        };
        let m = Measurement::convert(s, &r, SENSOR_GYRO | SENSOR_ENCODER_RIGHT);
        assert!(m.rate_rad_s.is_nan());
        assert!((m.tilt_rad).abs() < 1e-12 && (m.specific_force_g - 1.0).abs() < 1e-12);
        assert!((m.relative_rad - 0.5).abs() < 0.007, "{}", m.relative_rad);
        let m = Measurement::convert(s, &r, SENSOR_ACCEL_Y);
        assert!(m.tilt_rad.is_nan() && m.rate_rad_s == 0.0);
    }

    #[test]
    fn the_signal_path_differentiates_the_filtered_gyro() {
        let dt = 1e-3;
        let mut path = ThesisSignalPath::new(2, 30.0, 10.0, dt);
        // The body speeding up at 2 rad/s², the wheels still relative to it.
        let mut last = None;
        for k in 0..1000 {
            let rate = 2.0 * k as f64 * dt;
            let m = Measurement {
                tilt_rad: 0.0,
                specific_force_g: 1.0,
                rate_rad_s: rate,
                relative_rad: 0.1,
            };
            last = Some(path.update(&m));
        }
        let s = last.unwrap();
        assert!((s.theta2_accel - 2.0).abs() < 1e-6, "{}", s.theta2_accel);
        // A second-order low-pass lags a ramp by √2/(2π·fc): 2 rad/s² × 7.5 ms.
        let lag = 2.0 * core::f64::consts::SQRT_2 / (2.0 * core::f64::consts::PI * 30.0);
        assert!((s.x[3] - (1.998 - lag)).abs() < 2e-3, "{:?}", s.x);
        // θ1' = relative speed (0) + θ2'.
        assert!((s.x[1] - s.x[3]).abs() < 1e-9);
        assert!((s.x[0] - 0.1).abs() < 1e-12);
    }
}
