//! `twip bench --estimators`: every estimator on the same readings, against the truth, on
//! two generators (the project's simulator, closing the loop through its full-state filter;
//! and the independent generator, with its own integrator, motor, friction, controller,
//! set-point motion and pushes), with and without a gyro bias, over several seeds.

use std::path::Path;
use std::path::PathBuf;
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

/// The tilt error over time of every estimator: rows without and with a gyro bias, columns
/// the two generators (seed 1).
pub fn write_svg(path: &std::path::Path, traces: &[TrialTrace]) -> Result<(), String> {
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| format!("{}: {x}", path.display());
    let root = SVGBackend::new(path, (1400, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let root = root
        .titled(
            "Tilt estimate − truth (mrad), seed 1: every estimator on the same readings (`measured` tilts as the raw accelerometer)",
            ("sans-serif", 22),
        )
        .map_err(|x| e(&x))?;
    let colors = [
        RGBColor(150, 150, 150),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(214, 39, 40),
    ];
    const LIMIT_MRAD: f64 = 40.0;
    for (area, t) in root.split_evenly((2, 2)).iter().zip(traces) {
        let t1 = t.tilt_errors.first().map_or(1, |v| v.len()) as f64 * t.dt;
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{}, gyro bias {} rad/s",
                    if t.generator == "simulator" {
                        "the simulator"
                    } else {
                        "the independent generator"
                    },
                    t.gyro_bias_rad_s
                ),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t1, -LIMIT_MRAD..LIMIT_MRAD)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("tilt error (mrad, clipped at ±40)")
            .draw()
            .map_err(|x| e(&x))?;
        for (i, (name, err)) in t.names.iter().zip(&t.tilt_errors).enumerate() {
            // The thesis's path measures the tilt with the raw accelerometer: the same line.
            if name == "measured" {
                continue;
            }
            let color = colors[i % colors.len()];
            // Every 4th cycle: the figure stays light, a push (≥ 50 ms) stays visible.
            let points = err
                .iter()
                .enumerate()
                .step_by(4)
                .map(|(k, v)| (k as f64 * t.dt, (v * 1e3).clamp(-LIMIT_MRAD, LIMIT_MRAD)));
            let style = if i == 0 {
                color.mix(0.35).stroke_width(1)
            } else {
                color.stroke_width(2)
            };
            chart
                .draw_series(LineSeries::new(points, style))
                .map_err(|x| e(&x))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))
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

/// `twip bench --estimators`.
pub fn bench_estimators(
    seconds: f64,
    seeds: usize,
    json: Option<&PathBuf>,
    svg: Option<&PathBuf>,
) -> Result<(), String> {
    let t = std::time::Instant::now();
    let trials = run_trials(seconds, seeds as u64, true)?;
    println!(
        "twip bench --estimators: {seconds} s at 1 kHz through pushes, seeds 1–{seeds} ({:.1} s)",
        t.elapsed().as_secs_f64()
    );
    for generator in ["simulator", "independent"] {
        for bias in [0.0, BIAS_RAD_S] {
            println!(
                "\n{generator} ({}), gyro bias {bias} rad/s:\n",
                if generator == "simulator" {
                    "the loop closed by the full-state filter, PRBS torque"
                } else {
                    "its own controller and complementary filter, set-point motion, dither"
                }
            );
            print!("{}", table(&trials, generator, bias));
        }
    }
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&trials).map_err(|e| e.to_string())?;
        std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if let Some(path) = svg {
        write_svg(path, &traces(seconds)?)?;
        println!("\nwrote {}", path.display());
    }
    Ok(())
}
