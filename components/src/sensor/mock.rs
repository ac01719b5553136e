use super::SensorAcquisition;
use twip_interfaces::{PlantState, SensorReading};
use twip_model::params::Params;
use twip_model::rng::Rng;
use twip_model::sensors;

/// The desktop sensor: true state → accelerometer (gravity plus the sensor point's own
/// acceleration), gyro and encoder readings, with Gaussian noise and ADC quantisation.
/// Deterministic for a seed.
#[derive(Debug, Clone)]
pub struct SimulatedImuEncoder {
    params: Params,
    rng: Rng,
    noise_scale: f64,
    gyro_bias: f64,
}

impl SimulatedImuEncoder {
    pub fn new(params: Params, seed: u64, noise_scale: f64) -> Self {
        SimulatedImuEncoder {
            params,
            rng: Rng::new(seed ^ 0x5E45_0000),
            noise_scale,
            gyro_bias: 0.0,
        }
    }

    /// The sensors of `plan`'s robot as they are (their height and scale, their gyro bias),
    /// not as the parameter file says.
    pub fn from_plan(plan: &crate::plan::Plan) -> Self {
        SimulatedImuEncoder::new(
            plan.effects.actual_params(&plan.params),
            plan.launch.run.seed,
            plan.launch.sensor.noise_scale,
        )
        .with_gyro_bias(plan.effects.gyro_bias.map(|g| g.bias).unwrap_or(0.0))
    }

    /// A gyro that reads `bias` rad/s when at rest (an unmodelled effect).
    pub fn with_gyro_bias(mut self, bias: f64) -> Self {
        self.gyro_bias = bias;
        self
    }
}

impl SensorAcquisition for SimulatedImuEncoder {
    fn acquire(&mut self, t: &PlantState, out: &mut SensorReading) {
        let s = &self.params.sensors;
        let f = sensors::specific_force_g(
            s,
            self.params.body.gravity_m_s2,
            self.params.body.wheel_radius_m,
            t.theta1_accel_rad_s2,
            t.theta2_rad,
            t.theta2_rate_rad_s,
            t.theta2_accel_rad_s2,
        );
        let (vx, vy) = sensors::accel_volts(s, f);
        let k = self.noise_scale;
        out.accel_x_v = sensors::quantize(s, vx + k * s.accel_noise_v * self.rng.gaussian());
        out.accel_y_v = sensors::quantize(s, vy + k * s.accel_noise_v * self.rng.gaussian());
        let g = sensors::gyro_volts(s, t.theta2_rate_rad_s + self.gyro_bias);
        out.gyro_v = sensors::quantize(s, g + k * s.gyro_noise_v * self.rng.gaussian());
        let counts = sensors::encoder_counts(s, t.theta1_rad - t.theta2_rad);
        out.encoder_counts = [counts, counts];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noiseless_readings_convert_back_to_the_true_state() {
        let p = Params::thesis();
        let mut s = SimulatedImuEncoder::new(p.clone(), 1, 0.0);
        let t = PlantState {
            theta1_rad: 1.0,
            theta2_rad: 0.1,
            theta2_rate_rad_s: -0.4,
            ..Default::default()
        };
        let mut r = SensorReading::default();
        s.acquire(&t, &mut r);
        let tilt = sensors::tilt_from_accel(&p.sensors, r.accel_x_v, r.accel_y_v);
        // Quantisation of 0.3 mV on 312 mV/g: about 1 mrad.
        assert!((tilt - 0.1).abs() < 2e-3, "tilt {tilt}");
        let rate = sensors::rate_from_gyro(&p.sensors, r.gyro_v);
        assert!((rate + 0.4).abs() < 1e-3, "rate {rate}");
        let rel = sensors::angle_from_counts(&p.sensors, r.encoder_counts[0]);
        assert!((rel - 0.9).abs() < 0.0064);
    }

    #[test]
    fn same_seed_same_noise() {
        let p = Params::thesis();
        let t = PlantState::default();
        let mut a = SimulatedImuEncoder::new(p.clone(), 9, 1.0);
        let mut b = SimulatedImuEncoder::new(p, 9, 1.0);
        let (mut ra, mut rb) = (SensorReading::default(), SensorReading::default());
        for _ in 0..10 {
            a.acquire(&t, &mut ra);
            b.acquire(&t, &mut rb);
            assert_eq!(ra, rb);
        }
        assert_ne!(ra.gyro_v, 2.5, "noise is on");
    }
}
