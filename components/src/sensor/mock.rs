use super::SensorAcquisition;
use crate::plan::{SensorChannel, SensorFaultInjection, SensorFaultKind};
use twip_interfaces::{PlantState, SensorReading};
use twip_model::params::Params;
use twip_model::rng::Rng;
use twip_model::sensors;

/// The desktop sensor: true state → accelerometer (gravity plus the sensor point's own
/// acceleration), gyro and encoder readings, with Gaussian noise, a gyro bias that drifts
/// (a random walk), outputs saturating at the sensors' supply rails, ADC quantisation, and
/// the faults the launch file injects. Deterministic for a seed.
#[derive(Debug, Clone)]
pub struct SimulatedImuEncoder {
    params: Params,
    rng: Rng,
    /// The bias's own generator, so a run without drift draws the same noise as before.
    drift: Rng,
    noise_scale: f64,
    gyro_bias: f64,
    /// Random walk of the bias, rad/s per √s, and the period it is drawn over, s.
    gyro_bias_walk: f64,
    period_s: f64,
    faults: Vec<ActiveFault>,
    /// k = track / (2·radius): a wheel's angle per radian of heading.
    wheel_per_heading: f64,
}

/// An injected fault and, for a frozen channel, the value it holds.
#[derive(Debug, Clone, Copy)]
struct ActiveFault {
    fault: SensorFaultInjection,
    held: Option<f64>,
}

impl SimulatedImuEncoder {
    pub fn new(params: Params, seed: u64, noise_scale: f64) -> Self {
        let wheel_per_heading =
            params.turning_geometry().wheel_track_m / (2.0 * params.body.wheel_radius_m);
        SimulatedImuEncoder {
            wheel_per_heading,
            params,
            rng: Rng::new(seed ^ 0x5E45_0000),
            drift: Rng::new(seed ^ 0xD41F_7000),
            noise_scale,
            gyro_bias: 0.0,
            gyro_bias_walk: 0.0,
            period_s: 1e-3,
            faults: vec![],
        }
    }

    /// The sensors of `plan`'s robot as they are (their height and scale, their gyro bias),
    /// not as the parameter file says, with the launch file's drift and faults.
    pub fn from_plan(plan: &crate::plan::Plan) -> Self {
        let c = &plan.launch.sensor;
        SimulatedImuEncoder::new(
            plan.effects.actual_params(&plan.params),
            plan.launch.run.seed,
            c.noise_scale,
        )
        .with_gyro_bias(plan.effects.gyro_bias.map(|g| g.bias).unwrap_or(0.0) + c.gyro_bias_rad_s)
        .with_gyro_bias_walk(c.gyro_bias_walk_rad_s_sqrt_s, plan.period_s())
        .with_faults(&c.fault)
    }

    /// A gyro that reads `bias` rad/s when at rest (an unmodelled effect).
    pub fn with_gyro_bias(mut self, bias: f64) -> Self {
        self.gyro_bias = bias;
        self
    }

    /// A bias that walks by `walk` rad/s per √s, drawn every `period_s`.
    pub fn with_gyro_bias_walk(mut self, walk: f64, period_s: f64) -> Self {
        self.gyro_bias_walk = walk;
        self.period_s = period_s;
        self
    }

    pub fn with_faults(mut self, faults: &[SensorFaultInjection]) -> Self {
        self.faults = faults
            .iter()
            .map(|&fault| ActiveFault { fault, held: None })
            .collect();
        self
    }

    /// The gyro's bias now, rad/s (the truth a bias estimate is checked against).
    pub fn gyro_bias(&self) -> f64 {
        self.gyro_bias
    }

    /// Overwrites the channels of the faults active at `t`.
    fn inject(&mut self, t: f64, out: &mut SensorReading) {
        let supply = self.params.sensors.supply_v;
        for a in &mut self.faults {
            let f = a.fault;
            let active = t >= f.at_s && f.duration_s.is_none_or(|d| t < f.at_s + d);
            if !active {
                a.held = None;
                continue;
            }
            let value = match f.channel {
                SensorChannel::AccelX => &mut out.accel_x_v,
                SensorChannel::AccelY => &mut out.accel_y_v,
                SensorChannel::Gyro => &mut out.gyro_v,
                SensorChannel::EncoderLeft | SensorChannel::EncoderRight => {
                    let i = (f.channel == SensorChannel::EncoderRight) as usize;
                    // Validation allows only a jump for an encoder.
                    out.encoder_counts[i] = out.encoder_counts[i].wrapping_add(1_000_000);
                    continue;
                }
            };
            *value = match f.kind {
                SensorFaultKind::Nan => f64::NAN,
                SensorFaultKind::RailLow => 0.0,
                SensorFaultKind::RailHigh => supply,
                SensorFaultKind::OutOfRange => 1.5 * supply,
                SensorFaultKind::Frozen => *a.held.get_or_insert(*value),
            };
        }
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
        // A real part's output cannot leave its supply: it saturates at the rails.
        let rails = |v: f64| v.clamp(0.0, s.supply_v);
        out.accel_x_v = sensors::quantize(s, rails(vx + k * s.accel_noise_v * self.rng.gaussian()));
        out.accel_y_v = sensors::quantize(s, rails(vy + k * s.accel_noise_v * self.rng.gaussian()));
        let g = sensors::gyro_volts(s, t.theta2_rate_rad_s + self.gyro_bias);
        out.gyro_v = sensors::quantize(s, rails(g + k * s.gyro_noise_v * self.rng.gaussian()));
        // Each wheel against the body: φ = θ1 ∓ k·ψ (k = track / 2r), so a turn shows as the
        // encoders' difference (ψ = 0 on a planar plant: both read θ1 − θ2).
        let turn = if t.yaw_rad == 0.0 {
            0.0
        } else {
            self.wheel_per_heading * t.yaw_rad
        };
        out.encoder_counts = [
            sensors::encoder_counts(s, t.theta1_rad - turn - t.theta2_rad),
            sensors::encoder_counts(s, t.theta1_rad + turn - t.theta2_rad),
        ];
        if self.gyro_bias_walk > 0.0 {
            self.gyro_bias += self.gyro_bias_walk * self.period_s.sqrt() * self.drift.gaussian();
        }
        if !self.faults.is_empty() {
            self.inject(t.sim_time_ns as f64 * 1e-9, out);
        }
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
