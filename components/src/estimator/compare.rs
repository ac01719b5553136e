//! Every estimator on the same readings, scored against the truth: what `twip bench
//! --estimators` reports and the tests assert. Pure: a stream of cycles in, scores out.

use super::{CHI2_95, EstimatorStage};
use crate::plan::{EstimatorKind, Implementation, Plan};
use twip_interfaces::{SensorReading, StateEstimate};

/// One cycle to estimate: the readings, the estimator's input, and what was true.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialCycle {
    pub reading: SensorReading,
    /// The torque commanded in the previous cycle, N·m.
    pub applied_torque_nm: f64,
    /// True [θ1, θ1', θ2, θ2'].
    pub state: [f64; 4],
    /// The gyro's true bias, rad/s.
    pub gyro_bias_rad_s: f64,
}

/// What one estimator made of a trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Scorecard {
    /// `raw_accelerometer` (the accelerometer's tilt and the raw gyro), or an estimator kind.
    pub estimator: String,
    pub rms_tilt_rad: f64,
    pub rms_tilt_rate_rad_s: f64,
    pub max_tilt_error_rad: f64,
    /// |estimated − true bias| / |true bias| at 5 s (bias estimators, with a bias).
    pub bias_error_at_5s: Option<f64>,
    /// Mean normalised squared error of the tilt and of the tilt rate, e²/σ² (1 for a
    /// consistent filter; Kalman filters only).
    pub nees_tilt: Option<f64>,
    pub nees_tilt_rate: Option<f64>,
    /// Mean normalised innovation squared over the mean number of measurements used
    /// (1 for a consistent filter; Kalman filters only).
    pub nis_per_measurement: Option<f64>,
    /// Share of cycles whose tilt error lies within the filter's own 95 % bound
    /// (e²/σ² < 3.84, the χ²(1) quantile), and whose NIS lies below the χ² 95 % quantile of
    /// its degrees of freedom: 0.95 for a consistent filter.
    pub tilt_within_95: Option<f64>,
    pub nis_within_95: Option<f64>,
    /// Estimates flagged faulty.
    pub faulty_estimates: u64,
}

/// Cycles before this are left out of the scores (every estimator's start-up), s.
pub const SETTLE_S: f64 = 0.5;

/// Scores the raw accelerometer and every estimator kind on `cycles` (the plan gives the
/// robot, the rate and every estimator setting but the kind).
pub fn compare(plan: &Plan, cycles: &[TrialCycle]) -> Vec<Scorecard> {
    compare_traced(plan, cycles, false).0
}

/// [`compare`], and with `trace` every cycle's tilt error of each scorecard's estimator, rad.
pub fn compare_traced(
    plan: &Plan,
    cycles: &[TrialCycle],
    trace: bool,
) -> (Vec<Scorecard>, Vec<Vec<f64>>) {
    let mut traces: Vec<Vec<f64>> = vec![];
    let mut raw_trace = vec![];
    let dt = plan.period_s();
    let settle = (SETTLE_S / dt).round() as usize;
    let at_5s = (5.0 / dt).round() as usize;
    let mut out = vec![];
    let mut raw = Accumulator::default();
    for (i, kind) in EstimatorKind::ALL.into_iter().enumerate() {
        let mut p = plan.clone();
        p.launch.estimator.implementation = Implementation::Real;
        p.launch.estimator.kind = kind;
        let mut stage = EstimatorStage::from_plan(&p);
        let mut acc = Accumulator::default();
        let mut bias_error = None;
        let mut tilt_trace = vec![];
        for (k, c) in cycles.iter().enumerate() {
            let mut est = StateEstimate::default();
            est.header.cycle = k as u64;
            stage.estimate(&c.reading, c.applied_torque_nm, None, &mut est);
            if trace {
                tilt_trace.push(est.x[2] - c.state[2]);
                if i == 0 {
                    raw_trace.push(est.measured_tilt_rad - c.state[2]);
                }
            }
            if k == at_5s && est.gyro_bias_variance.is_finite() && c.gyro_bias_rad_s != 0.0 {
                bias_error =
                    Some(((est.gyro_bias_rad_s - c.gyro_bias_rad_s) / c.gyro_bias_rad_s).abs());
            }
            if k < settle {
                continue;
            }
            acc.add(&est, c);
            if i == 0 {
                let rate =
                    twip_model::sensors::rate_from_gyro(&plan.params.sensors, c.reading.gyro_v);
                let mut r = StateEstimate {
                    measured_tilt_rad: est.measured_tilt_rad,
                    ..Default::default()
                };
                r.x[2] = est.measured_tilt_rad;
                r.x[3] = rate;
                r.variance = [f64::NAN; 4];
                r.nis = f64::NAN;
                raw.add(&r, c);
            }
        }
        if i == 0 {
            out.push(raw.card("raw_accelerometer".into(), None));
            traces.push(std::mem::take(&mut raw_trace));
        }
        out.push(acc.card(kind.name().into(), bias_error));
        traces.push(tilt_trace);
    }
    if !trace {
        traces.clear();
    }
    (out, traces)
}

#[derive(Default)]
struct Accumulator {
    n: usize,
    tilt2: f64,
    rate2: f64,
    max_tilt: f64,
    nees: [(f64, usize); 2],
    nis: (f64, f64, usize),
    tilt_in: usize,
    nis_in: usize,
    faulty: u64,
}

impl Accumulator {
    fn add(&mut self, e: &StateEstimate, c: &TrialCycle) {
        if e.header.flags & twip_interfaces::FLAG_FAULT != 0 {
            self.faulty += 1;
        }
        let et = e.x[2] - c.state[2];
        let er = e.x[3] - c.state[3];
        self.n += 1;
        self.tilt2 += et * et;
        self.rate2 += er * er;
        self.max_tilt = self.max_tilt.max(et.abs());
        for (j, (err, var)) in [(et, e.variance[2]), (er, e.variance[3])]
            .into_iter()
            .enumerate()
        {
            if var.is_finite() && var > 0.0 {
                let nees = err * err / var;
                self.nees[j].0 += nees;
                self.nees[j].1 += 1;
                if j == 0 && nees < CHI2_95[0] {
                    self.tilt_in += 1;
                }
            }
        }
        if e.nis.is_finite() && e.measurements_used > 0 {
            self.nis.0 += e.nis;
            self.nis.1 += e.measurements_used as f64;
            self.nis.2 += 1;
            if e.nis < CHI2_95[(e.measurements_used as usize).min(3) - 1] {
                self.nis_in += 1;
            }
        }
    }

    fn card(&self, estimator: String, bias_error_at_5s: Option<f64>) -> Scorecard {
        let n = self.n.max(1) as f64;
        let mean = |(s, k): (f64, usize)| (k > 0).then(|| s / k as f64);
        Scorecard {
            estimator,
            rms_tilt_rad: (self.tilt2 / n).sqrt(),
            rms_tilt_rate_rad_s: (self.rate2 / n).sqrt(),
            max_tilt_error_rad: self.max_tilt,
            bias_error_at_5s,
            nees_tilt: mean(self.nees[0]),
            nees_tilt_rate: mean(self.nees[1]),
            nis_per_measurement: (self.nis.2 > 0).then(|| self.nis.0 / self.nis.1),
            tilt_within_95: (self.nees[0].1 > 0)
                .then(|| self.tilt_in as f64 / self.nees[0].1 as f64),
            nis_within_95: (self.nis.2 > 0).then(|| self.nis_in as f64 / self.nis.2 as f64),
            faulty_estimates: self.faulty,
        }
    }
}

/// The cycles of a headless run of `plan` (its controller closing the loop through its own
/// estimator), as a trial for [`compare`].
pub fn trial_of_simulation(plan: &Plan) -> crate::Result<Vec<TrialCycle>> {
    let mut cycles = vec![];
    crate::simulate::simulate_with(plan, |c| {
        cycles.push(TrialCycle {
            reading: *c.reading,
            applied_torque_nm: c.applied_torque_nm,
            state: [
                c.truth.theta1_rad,
                c.truth.theta1_rate_rad_s,
                c.truth.theta2_rad,
                c.truth.theta2_rate_rad_s,
            ],
            gyro_bias_rad_s: c.gyro_bias_rad_s,
        })
    })?;
    Ok(cycles)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A 12 s headless run through two pushes and a PRBS torque, with a gyro bias.
    pub(crate) fn plan(seed: u64, extra: &str) -> Plan {
        let text = format!(
            "[run]\nclock = \"lockstep\"\nduration_s = 12.0\nseed = {seed}\n\
             [sensor]\ngyro_bias_rad_s = 0.05\n\
             [controller.excitation]\nkind = \"prbs\"\namplitude_nm = 0.5\nbit_s = 0.05\n\
             [[plant.disturbance]]\nat_s = 3.0\nduration_s = 0.1\ntorque_nm = 1.5\n\
             [[plant.disturbance]]\nat_s = 8.0\nduration_s = 0.2\ntorque_nm = -1.0\n{extra}"
        );
        Plan::resolve_text(
            &text,
            "trial.toml",
            std::path::Path::new("."),
            &Default::default(),
            "t",
        )
        .unwrap()
    }

    fn card<'a>(cards: &'a [Scorecard], name: &str) -> &'a Scorecard {
        cards.iter().find(|c| c.estimator == name).unwrap()
    }

    /// Through pushes and a PRBS torque, three seeds: the full-state filters at most a third
    /// of the raw accelerometer's RMS tilt error (the one with a bias state also with a
    /// 0.05 rad/s gyro bias), and both bias estimators within 10 % of the bias at 5 s.
    #[test]
    fn the_full_state_filters_beat_the_raw_accelerometer_threefold() {
        for seed in 1..=3 {
            let mut p = plan(seed, "");
            p.launch.sensor.gyro_bias_rad_s = 0.0;
            let cards = compare(&p, &trial_of_simulation(&p).unwrap());
            let raw = card(&cards, "raw_accelerometer").rms_tilt_rad;
            for name in ["full_state_kalman", "full_state_bias_kalman"] {
                let c = card(&cards, name);
                assert!(
                    c.rms_tilt_rad <= raw / 3.0,
                    "seed {seed} {name}: {c:?} raw {raw}"
                );
                assert_eq!(c.faulty_estimates, 0);
            }
            let p = plan(seed, "");
            let cards = compare(&p, &trial_of_simulation(&p).unwrap());
            let raw = card(&cards, "raw_accelerometer").rms_tilt_rad;
            let c = card(&cards, "full_state_bias_kalman");
            assert!(c.rms_tilt_rad <= raw / 3.0, "seed {seed} with bias: {c:?}");
            for name in ["full_state_bias_kalman", "tilt_bias_kalman"] {
                let e = card(&cards, name).bias_error_at_5s.unwrap();
                assert!(
                    e < 0.1,
                    "seed {seed} {name}: bias off by {:.1} %",
                    e * 100.0
                );
            }
            // Without a bias state the bias goes into the tilt: the reason for the state.
            let plain = card(&cards, "full_state_kalman");
            assert!(plain.rms_tilt_rad > raw, "{plain:?}");
        }
    }

    /// With the sensor model's true noise and nothing unmodelled (no push, no bias), the
    /// full-state filters are consistent: the NIS per measurement is ≈ 1 and lies within its
    /// χ² 95 % bound in ≈ 95 % of cycles; the tilt error lies within the filter's own 95 %
    /// bound in most cycles (the encoders' quantisation error is not white at rest, which the
    /// filter assumes: measured 87–91 %).
    #[test]
    fn the_kalman_filters_are_consistent_with_the_true_noise() {
        for seed in 1..=3 {
            let mut p = plan(seed, "");
            p.launch.sensor.gyro_bias_rad_s = 0.0;
            p.launch.plant.disturbance.clear();
            p.launch.controller.excitation = None;
            let cards = compare(&p, &trial_of_simulation(&p).unwrap());
            for name in ["full_state_kalman", "full_state_bias_kalman"] {
                let c = card(&cards, name);
                let nis = c.nis_per_measurement.unwrap();
                assert!((0.6..1.4).contains(&nis), "seed {seed} {name}: {c:?}");
                assert!(c.nis_within_95.unwrap() > 0.93, "seed {seed} {name}: {c:?}");
                assert!(c.tilt_within_95.unwrap() > 0.8, "seed {seed} {name}: {c:?}");
                let nees = c.nees_tilt.unwrap();
                assert!((0.3..3.0).contains(&nees), "seed {seed} {name}: {c:?}");
            }
        }
    }
}
