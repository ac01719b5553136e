//! The thesis's sensors (§6.3, Table A.3): the forward model (true state → voltages and
//! counts, for the desktop sensor) and the conversions back to physical units (for the
//! estimator).
//!
//! Accelerometer. The thesis prints θ2 = arctan((Vy − 3.5 V)/(Vx − 2.5 V)). That expression is
//! 0/0 standing upright, where both readings equal their printed at-rest values, so it cannot
//! be the intended one. What it means is the angle of gravity in the sensor's x–y plane: with
//! S = 312 mV/g, x reading g·sinθ2 and y (along the body) reading g·cosθ2, and y at 3.5 V when
//! upright (1 g), θ2 = atan2((Vx − 2.5)/S, (Vy − 3.5)/S + 1). S does not cancel, contrary to the
//! thesis's remark, because the +1 g at rest is folded into the 3.5 V.
//!
//! Gyro: θ2' = −(V − 2.5 V)/(0.859437 V/(rad/s)) (the gyro's positive sense is −θ2').
//! Encoders: 1000 pulses per revolution of the wheel relative to the body (θ1 − θ2).

use crate::params::SensorParams;
use core::f64::consts::TAU;

/// Specific force along the sensor axes, in g: (x, y).
pub fn specific_force_g(
    s: &SensorParams,
    gravity: f64,
    wheel_radius: f64,
    theta1_accel: f64,
    theta2: f64,
    theta2_rate: f64,
    theta2_accel: f64,
) -> (f64, f64) {
    let (sn, cs) = theta2.sin_cos();
    specific_force_g_at(
        s,
        gravity,
        wheel_radius,
        theta1_accel,
        (sn, cs),
        theta2_rate,
        theta2_accel,
    )
}

/// [`specific_force_g`] with (sin θ2, cos θ2) given (for callers that have them already).
pub fn specific_force_g_at(
    s: &SensorParams,
    gravity: f64,
    wheel_radius: f64,
    theta1_accel: f64,
    sin_cos: (f64, f64),
    theta2_rate: f64,
    theta2_accel: f64,
) -> (f64, f64) {
    specific_force_g_at_height(
        s.accel_mount_height_m,
        gravity,
        wheel_radius,
        theta1_accel,
        sin_cos,
        theta2_rate,
        theta2_accel,
    )
}

/// [`specific_force_g_at`] for a sensor at height `h` above the axle, m (the diagnosis
/// tries other heights than the parameter file's).
pub fn specific_force_g_at_height(
    h: f64,
    gravity: f64,
    wheel_radius: f64,
    theta1_accel: f64,
    (sn, cs): (f64, f64),
    theta2_rate: f64,
    theta2_accel: f64,
) -> (f64, f64) {
    // Acceleration of the sensor point: axle acceleration r·θ1'' plus the rotation of the
    // body about the axle at height h. World frame: x forward, z up.
    let ax = wheel_radius * theta1_accel + h * (cs * theta2_accel - sn * theta2_rate.powi(2));
    let az = h * (-sn * theta2_accel - cs * theta2_rate.powi(2));
    let (fx, fz) = (ax, az + gravity);
    // Sensor y along the body (sinθ2, cosθ2); sensor x chosen so a forward lean reads
    // positive: (−cosθ2, sinθ2).
    let fy_s = fx * sn + fz * cs;
    let fx_s = -fx * cs + fz * sn;
    (fx_s / gravity, fy_s / gravity)
}

/// Accelerometer voltages (x, y) for a specific force in g.
pub fn accel_volts(s: &SensorParams, f_g: (f64, f64)) -> (f64, f64) {
    let sens = s.accel_sensitivity_v_g;
    (
        s.accel_x_neutral_v + sens * f_g.0,
        s.accel_y_at_rest_v - sens + sens * f_g.1,
    )
}

/// Tilt from accelerometer voltages, rad.
pub fn tilt_from_accel(s: &SensorParams, vx: f64, vy: f64) -> f64 {
    let sens = s.accel_sensitivity_v_g;
    let gx = (vx - s.accel_x_neutral_v) / sens;
    let gy = (vy - s.accel_y_at_rest_v) / sens + 1.0;
    gx.atan2(gy)
}

/// Gyro voltage for a pitch rate, V.
pub fn gyro_volts(s: &SensorParams, theta2_rate: f64) -> f64 {
    s.gyro_neutral_v - s.gyro_sensitivity_v_rad_s * theta2_rate
}

/// Pitch rate from the gyro voltage, rad/s.
pub fn rate_from_gyro(s: &SensorParams, v: f64) -> f64 {
    -(v - s.gyro_neutral_v) / s.gyro_sensitivity_v_rad_s
}

/// Encoder count for a wheel-relative-to-body angle (an incremental encoder counts whole
/// pulses, so the angle is floored).
pub fn encoder_counts(s: &SensorParams, relative_angle: f64) -> i64 {
    (relative_angle / TAU * s.encoder_pulses_per_rev as f64).floor() as i64
}

/// Wheel-relative-to-body angle of an encoder count, rad (centre of the pulse).
pub fn angle_from_counts(s: &SensorParams, counts: i64) -> f64 {
    (counts as f64 + 0.5) * TAU / s.encoder_pulses_per_rev as f64
}

/// Quantises a voltage to the ADC's resolution.
pub fn quantize(s: &SensorParams, v: f64) -> f64 {
    if s.adc_resolution_v > 0.0 {
        (v / s.adc_resolution_v).round() * s.adc_resolution_v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Params;

    #[test]
    fn upright_at_rest_reads_the_thesis_neutral_voltages() {
        let p = Params::thesis();
        let s = &p.sensors;
        let f = specific_force_g(s, 9.81, 0.061, 0.0, 0.0, 0.0, 0.0);
        let (vx, vy) = accel_volts(s, f);
        assert!(
            (vx - 2.5).abs() < 1e-12 && (vy - 3.5).abs() < 1e-12,
            "{vx} {vy}"
        );
        assert!((gyro_volts(s, 0.0) - 2.5).abs() < 1e-12);
    }

    #[test]
    fn conversions_invert_the_forward_model() {
        let p = Params::thesis();
        let s = &p.sensors;
        for tilt in [-0.5, -0.1, 0.0, 0.07, 0.4] {
            let f = specific_force_g(s, 9.81, 0.061, 0.0, tilt, 0.0, 0.0);
            let (vx, vy) = accel_volts(s, f);
            assert!((tilt_from_accel(s, vx, vy) - tilt).abs() < 1e-12);
        }
        for rate in [-2.0, 0.0, 0.3] {
            assert!((rate_from_gyro(s, gyro_volts(s, rate)) - rate).abs() < 1e-12);
        }
        // Positive rate gives a voltage below neutral (thesis: gyro sense is −θ2').
        assert!(gyro_volts(s, 1.0) < 2.5);
        let angle = 1.234;
        let back = angle_from_counts(s, encoder_counts(s, angle));
        assert!((back - angle).abs() <= TAU / 1000.0 / 2.0 + 1e-12);
    }

    #[test]
    fn forward_wheel_acceleration_reads_as_a_backward_lean() {
        let p = Params::thesis();
        let (fx, _) = specific_force_g(&p.sensors, 9.81, 0.061, 10.0, 0.0, 0.0, 0.0);
        assert!(fx < 0.0);
    }
}
