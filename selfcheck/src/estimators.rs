//! `twip bench --estimators`: every estimator on the same readings, against the truth, on
//! two generators (the project's simulator, closing the loop through its full-state filter;
//! and the independent generator, with its own integrator, motor, friction, controller,
//! set-point motion and pushes), with and without a gyro bias, over several seeds.

use std::path::Path;

use twip_components::estimator::compare::{
    Scorecard, TrialCycle, compare, compare_traced, trial_of_simulation,
};
use twip_components::plan::Plan;
use twip_interfaces::SensorReading;
use twip_model::Params;

/// The gyro bias of the biased scenarios, rad/s (≈ 3 °/s: an analog MEMS gyro's zero-rate
/// offset is of this order), and its walk in the simulator, rad/s per √s.
pub const BIAS_RAD_S: f64 = 0.05;
pub const BIAS_WALK: f64 = 2e-4;

/// One trial's scores.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrialScores {
    pub generator: &'static str,
    pub gyro_bias_rad_s: f64,
    pub seed: u64,
    pub scores: Vec<Scorecard>,
}

/// A headless run of the simulator: pushes at seeded times and sizes, a PRBS torque.
pub fn simulator_plan(seconds: f64, seed: u64, bias: f64) -> Result<Plan, String> {
    let mut rng = twip_model::rng::Rng::new(seed ^ 0xE571);
    let mut text = format!(
        "[run]\nclock = \"lockstep\"\nduration_s = {seconds}\nseed = {seed}\n\
         [sensor]\ngyro_bias_rad_s = {bias}\ngyro_bias_walk_rad_s_sqrt_s = {}\n\
         [controller.excitation]\nkind = \"prbs\"\namplitude_nm = 0.5\nbit_s = 0.05\n",
        if bias != 0.0 { BIAS_WALK } else { 0.0 }
    );
    let mut t = 2.0 + 2.0 * rng.uniform();
    while t < seconds - 1.0 {
        let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        text.push_str(&format!(
            "[[plant.disturbance]]\nat_s = {t:.3}\nduration_s = {:.3}\ntorque_nm = {:.3}\n",
            0.05 + 0.15 * rng.uniform(),
            sign * (0.5 + 1.5 * rng.uniform()),
        ));
        t += 3.0 + 3.0 * rng.uniform();
    }
    Ok(Plan::resolve_text(
        &text,
        "bench --estimators",
        Path::new("."),
        &Default::default(),
        "twip_bench_est",
    )?)
}

/// The independent generator's run as a trial, and the plan its estimators run with (its
/// ×4 quadrature encoder: four counts a pulse).
pub fn independent_trial(
    seconds: f64,
    seed: u64,
    bias: f64,
) -> Result<(Plan, Vec<TrialCycle>), String> {
    let params = Params::thesis();
    let m = &params.motor;
    let g = twip_truthgen::generate(
        &params,
        &twip_truthgen::Truth {
            back_emf: m.count as f64 * m.torque_constant_nm_a * m.back_emf_constant_vs
                / m.resistance_ohm,
            gyro_bias: bias,
            ..Default::default()
        },
        &twip_truthgen::Run {
            duration_s: seconds,
            seed,
            pushes: true,
        },
    );
    if (g.raw.len() as f64) < seconds * 999.0 {
        return Err(format!(
            "the independent generator's robot fell after {:.1} s (seed {seed})",
            g.raw.len() as f64 * 1e-3
        ));
    }
    let mut plan = simulator_plan(seconds, seed, 0.0)?;
    plan.params.sensors.encoder_pulses_per_rev *= twip_truthgen::ENCODER_COUNTS_PER_PULSE;
    let cycles = g
        .raw
        .iter()
        .map(|r| TrialCycle {
            reading: SensorReading {
                accel_x_v: r.accel_x_v,
                accel_y_v: r.accel_y_v,
                gyro_v: r.gyro_v,
                encoder_counts: [r.encoder_counts, r.encoder_counts],
                ..Default::default()
            },
            applied_torque_nm: r.previous_torque_nm,
            state: r.state,
            gyro_bias_rad_s: bias,
        })
        .collect();
    Ok((plan, cycles))
}

/// One trial's tilt errors, every cycle, per estimator (for the figure).
pub struct TrialTrace {
    pub generator: &'static str,
    pub gyro_bias_rad_s: f64,
    pub names: Vec<String>,
    pub tilt_errors: Vec<Vec<f64>>,
    pub dt: f64,
}

/// Seed 1 of each generator and bias, traced.
pub fn traces(seconds: f64) -> Result<Vec<TrialTrace>, String> {
    let mut out = vec![];
    for generator in ["simulator", "independent"] {
        for bias in [0.0, BIAS_RAD_S] {
            let (plan, cycles) = if generator == "simulator" {
                let plan = simulator_plan(seconds, 1, bias)?;
                let cycles = trial_of_simulation(&plan).map_err(|e| e.to_string())?;
                (plan, cycles)
            } else {
                independent_trial(seconds, 1, bias)?
            };
            let (cards, tilt_errors) = compare_traced(&plan, &cycles, true);
            out.push(TrialTrace {
                generator,
                gyro_bias_rad_s: bias,
                names: cards.into_iter().map(|c| c.estimator).collect(),
                tilt_errors,
                dt: plan.period_s(),
            });
        }
    }
    Ok(out)
}

/// Every trial: both generators, without and with a bias, seeds 1..=`seeds`.
pub fn run_trials(seconds: f64, seeds: u64, progress: bool) -> Result<Vec<TrialScores>, String> {
    let mut out = vec![];
    for generator in ["simulator", "independent"] {
        for bias in [0.0, BIAS_RAD_S] {
            for seed in 1..=seeds {
                if progress {
                    eprint!("\r{generator}, bias {bias} rad/s, seed {seed} …      ");
                }
                let scores = if generator == "simulator" {
                    let plan = simulator_plan(seconds, seed, bias)?;
                    let cycles = trial_of_simulation(&plan).map_err(|e| e.to_string())?;
                    compare(&plan, &cycles)
                } else {
                    let (plan, cycles) = independent_trial(seconds, seed, bias)?;
                    compare(&plan, &cycles)
                };
                out.push(TrialScores {
                    generator,
                    gyro_bias_rad_s: bias,
                    seed,
                    scores,
                });
            }
        }
    }
    if progress {
        eprintln!("\r{:60}\r", "");
    }
    Ok(out)
}

fn range(v: &[f64], scale: f64, digits: usize) -> String {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min) * scale;
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max) * scale;
    if v.is_empty() {
        "–".into()
    } else if (hi - lo).abs() < 0.5 * 10f64.powi(-(digits as i32)) {
        format!("{lo:.digits$}")
    } else {
        format!("{lo:.digits$}–{hi:.digits$}")
    }
}

/// The table of one generator and bias: per estimator, the range over seeds.
pub fn table(trials: &[TrialScores], generator: &str, bias: f64) -> String {
    let group: Vec<&TrialScores> = trials
        .iter()
        .filter(|t| t.generator == generator && t.gyro_bias_rad_s == bias)
        .collect();
    let Some(first) = group.first() else {
        return String::new();
    };
    let mut s = String::from(
        "| estimator | RMS tilt error, mrad | × raw | RMS tilt-rate error, mrad/s | bias error at 5 s | NIS per measurement |\n|---|---|---|---|---|---|\n",
    );
    for (i, card) in first.scores.iter().enumerate() {
        let col = |f: &dyn Fn(&Scorecard) -> Option<f64>| -> Vec<f64> {
            group.iter().filter_map(|t| f(&t.scores[i])).collect()
        };
        let ratio: Vec<f64> = group
            .iter()
            .map(|t| t.scores[i].rms_tilt_rad / t.scores[0].rms_tilt_rad)
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            card.estimator,
            range(&col(&|c| Some(c.rms_tilt_rad)), 1e3, 2),
            range(&ratio, 1.0, 2),
            range(&col(&|c| Some(c.rms_tilt_rate_rad_s)), 1e3, 1),
            {
                let b = col(&|c| c.bias_error_at_5s);
                if b.is_empty() {
                    "–".into()
                } else {
                    format!("{} %", range(&b, 100.0, 1))
                }
            },
            {
                let n = col(&|c| c.nis_per_measurement);
                if n.is_empty() {
                    "–".into()
                } else {
                    range(&n, 1.0, 2)
                }
            },
        ));
    }
    s
}
