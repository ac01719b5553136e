//! The estimator role as every executor runs it: the estimator of the plan inside the
//! sensor fault checks, the per-state toggles and the go-safe rule.

use super::*;
use crate::simulate::{Board, InProcess, Tick};
use twip_interfaces::{SENSOR_ENCODER_LEFT, SENSOR_ENCODER_RIGHT, topics};

/// The estimator role, as every executor runs it. Pure.
pub struct EstimatorStage {
    estimator: Box<dyn StateEstimator + Send>,
    detector: SensorFaultDetector,
    path: ThesisSignalPath,
    toggles: MeasuredToggles,
    sensors: SensorParams,
    go_safe_after: u32,
    bad_in_a_row: u32,
    /// Set once a sensor failed for `go_safe_after` readings in a row; never cleared.
    gone_safe: bool,
    /// Estimates flagged faulty.
    pub faults: u64,
    /// Faulty channels seen, summed over readings.
    pub sensor_faults: u64,
    pub last_tilt: f64,
    last_good: [f64; 4],
    kind: &'static str,
    faulty_per_channel: [u64; 5],
    went_safe: Option<(u64, u32)>,
    /// Σ NIS, Σ measurements used, cycles with a NIS, cycles within the 95 % bound.
    nis: (f64, f64, u64, u64),
    heading: HeadingTracker,
}

impl EstimatorStage {
    pub fn from_plan(plan: &Plan) -> Self {
        let cfg = &plan.launch.estimator;
        let dt = plan.period_s();
        let estimator: Box<dyn StateEstimator + Send> = match cfg.implementation {
            Implementation::Real => build_estimator(cfg, &plan.params, dt),
            Implementation::Mock => Box::new(TruthPassthrough),
        };
        let s = &plan.params.sensors;
        let sensor = &plan.launch.sensor;
        // A noiseless simulated sensor repeats its readings at rest: no frozen check there
        // (the mock's readings, or the devices the simulator emulates for the real driver).
        let simulated =
            sensor.implementation == Implementation::Mock || plan.launch.plant.emulate_devices;
        let noiseless = simulated
            && (sensor.noise_scale == 0.0 || s.accel_noise_v == 0.0 || s.gyro_noise_v == 0.0);
        let f = &cfg.faults;
        let limits = FaultLimits {
            supply_v: s.supply_v,
            rail_margin_v: f.rail_margin_v,
            max_counts_per_period: (f.max_wheel_speed_rad_s * dt / core::f64::consts::TAU
                * s.encoder_pulses_per_rev as f64)
                .ceil()
                .max(1.0) as i64,
            frozen_after: if noiseless { 0 } else { f.frozen_after },
        };
        EstimatorStage {
            estimator,
            detector: SensorFaultDetector::new(limits),
            path: signal_path(cfg, dt),
            toggles: cfg.measured.clone(),
            sensors: s.clone(),
            go_safe_after: f.go_safe_after,
            bad_in_a_row: 0,
            gone_safe: false,
            faults: 0,
            sensor_faults: 0,
            last_tilt: f64::NAN,
            last_good: [0.0; 4],
            kind: match cfg.implementation {
                Implementation::Real => cfg.kind.name(),
                Implementation::Mock => "truth",
            },
            faulty_per_channel: [0; 5],
            went_safe: None,
            nis: (0.0, 0.0, 0, 0),
            heading: HeadingTracker::new(&plan.params, dt),
        }
    }

    /// The run's figures so far.
    pub fn figures(&self) -> EstimatorFigures {
        let (sum, dof, n, within) = self.nis;
        EstimatorFigures {
            kind: self.kind.into(),
            faulty_readings: CHANNEL_NAMES
                .iter()
                .zip(self.faulty_per_channel)
                .filter(|(_, n)| *n > 0)
                .map(|(c, n)| (c.to_string(), n))
                .collect(),
            went_safe_at_cycle: self.went_safe.map(|(k, _)| k),
            went_safe_channels: self
                .went_safe
                .map(|(_, b)| channel_names(b))
                .unwrap_or_default(),
            nis_per_measurement: (n > 0).then(|| sum / dof),
            nis_within_95: (n > 0).then(|| within as f64 / n as f64),
        }
    }

    pub fn needs_truth(&self) -> bool {
        self.estimator.needs_truth()
    }

    /// Whether a sensor failure has made this stage flag every estimate faulty.
    pub fn gone_safe(&self) -> bool {
        self.gone_safe
    }

    /// One cycle. The estimate is flagged `FLAG_FAULT` when none could be made, or for good
    /// once a sensor failed `go_safe_after` readings in a row; its state is then the last
    /// good one (or zeros), never NaN.
    pub fn estimate(
        &mut self,
        reading: &SensorReading,
        applied_torque: f64,
        truth: Option<&PlantState>,
        out: &mut StateEstimate,
    ) {
        // A driver that flags its sample (the real sensor: a rail, a jump, a read error; it
        // holds the last good values) does not say which channel: none is believed.
        let flagged = reading.header.flags & FLAG_FAULT != 0;
        let faulty = self.detector.check(reading) | if flagged { ALL_CHANNELS } else { 0 };
        let (yaw, rate) = self.heading.update(
            encoder_angle(&self.sensors, reading, faulty, 0),
            encoder_angle(&self.sensors, reading, faulty, 1),
        );
        let mut m = Measurement::convert(&self.sensors, reading, faulty);
        // One encoder alone reads its own wheel, θ1 ∓ k·ψ − θ2: the mean wheel is that
        // wheel plus the heading's share (0 on a robot that has not turned).
        let offset = self.heading.wheel_offset_rad();
        if offset != 0.0 {
            let (left, right) = (
                faulty & SENSOR_ENCODER_LEFT == 0,
                faulty & SENSOR_ENCODER_RIGHT == 0,
            );
            match (left, right) {
                (true, false) => m.relative_rad += offset,
                (false, true) => m.relative_rad -= offset,
                _ => {}
            }
        }
        let measured = self.path.update(&m);
        let mut e = Estimate::EMPTY;
        let made = self.estimator.estimate(&m, applied_torque, truth, &mut e);
        let t = &self.toggles;
        for (i, on) in [t.theta1, t.theta1_rate, t.theta2, t.theta2_rate]
            .into_iter()
            .enumerate()
        {
            if on && measured.x[i].is_finite() {
                e.x[i] = measured.x[i];
            }
        }
        if t.theta2_accel || !e.theta2_accel.is_finite() {
            e.theta2_accel = measured.theta2_accel;
        }
        if faulty != 0 {
            self.sensor_faults += u64::from(faulty.count_ones());
            for (i, n) in self.faulty_per_channel.iter_mut().enumerate() {
                *n += u64::from(faulty >> i & 1);
            }
            self.bad_in_a_row = self.bad_in_a_row.saturating_add(1);
            if self.bad_in_a_row > self.go_safe_after && !self.gone_safe {
                self.gone_safe = true;
                self.went_safe = Some((reading.header.cycle, faulty));
            }
        } else {
            self.bad_in_a_row = 0;
        }
        let usable = made && e.x.iter().all(|v| v.is_finite());
        if usable {
            self.last_good = e.x;
        }
        out.x = if usable { e.x } else { self.last_good };
        out.variance = e.variance;
        out.measured_tilt_rad = m.tilt_rad;
        out.theta2_accel_rad_s2 = if e.theta2_accel.is_finite() {
            e.theta2_accel
        } else {
            0.0
        };
        out.gyro_bias_rad_s = e.gyro_bias;
        out.gyro_bias_variance = e.gyro_bias_variance;
        out.innovation = e.innovation;
        out.nis = e.nis;
        out.measurements_used = e.measurements_used;
        // Consistency up to a failure only: past it the robot falls beyond any linear model.
        if e.nis.is_finite() && e.measurements_used > 0 && !self.gone_safe {
            let m = e.measurements_used.min(3) as usize;
            self.nis.0 += e.nis;
            self.nis.1 += m as f64;
            self.nis.2 += 1;
            self.nis.3 += u64::from(e.nis < CHI2_95[m - 1]);
        }
        out.sensor_faults = self.sensor_faults;
        out.faulty_sensors = faulty;
        if !usable || self.gone_safe {
            self.faults += 1;
            out.header.flags |= FLAG_FAULT;
        }
        if self.gone_safe {
            out.header.flags |= FLAG_SAFE_STOP;
        }
        self.last_tilt = out.x[2];
        // The truth's heading for a perfect estimator, as its state is the truth's.
        (out.yaw_rad, out.yaw_rate_rad_s) = match truth {
            Some(t) if self.estimator.needs_truth() => (t.yaw_rad, t.yaw_rate_rad_s),
            _ => (yaw, rate),
        };
    }

    /// Continue from the replaced estimator's estimate, if it is of the cycle just before
    /// `cycle` and usable (after an outage this estimator starts from its own state).
    pub fn take_over(&mut self, cycle: u64, previous: &StateEstimate) {
        // Safe for good means for good: a swap or a restart does not fix the sensor.
        if previous.header.flags & FLAG_SAFE_STOP != 0 && !self.gone_safe {
            self.gone_safe = true;
            self.went_safe = Some((cycle, previous.faulty_sensors));
        }
        let usable =
            previous.header.flags & FLAG_FAULT == 0 && previous.x.iter().all(|v| v.is_finite());
        if previous.header.cycle + 1 == cycle && usable {
            self.estimator.take_over(previous);
            self.last_good = previous.x;
            self.heading
                .take_over(previous.yaw_rad, previous.yaw_rate_rad_s);
        }
    }
}

/// Encoder `i`'s angle against the body, rad; NaN when its channel is faulty.
fn encoder_angle(s: &SensorParams, r: &SensorReading, faulty: u32, i: usize) -> f64 {
    let bit = [SENSOR_ENCODER_LEFT, SENSOR_ENCODER_RIGHT][i];
    if faulty & bit == 0 {
        twip_model::sensors::angle_from_counts(s, r.encoder_counts[i])
    } else {
        f64::NAN
    }
}

/// The estimator in one process: the reading of the cycle, the torque of the cycle before (the
/// one the wheels got while it was read), and the plant's state for the truth pass-through.
impl InProcess for EstimatorStage {
    fn cycle(&mut self, tick: Tick, board: &mut Board) {
        let Some(reading) = board.get(topics::SENSOR_READING).copied() else {
            return;
        };
        let applied = board
            .get(topics::TORQUE_COMMAND)
            .map_or(0.0, |c| c.torque_nm);
        let truth = board.get(topics::PLANT_STATE).copied();
        let mut est: StateEstimate = tick.sample();
        self.estimate(&reading, applied, truth.as_ref(), &mut est);
        board.put(topics::STATE_ESTIMATE, est);
    }
}
