//! `twip bench`: the latency and speed figures of the pipeline on this machine, the time the
//! diagnosis takes, and every estimator on the same readings; the measurements are
//! `twip-bench`'s and `twip-selfcheck`'s, this module prints them.

use std::path::{Path, PathBuf};
use twip_bench::diagnosis::DiagnosisFigure;
use twip_bench::pipeline::{PipelineFigures, median};
use twip_launcher::summary::fmt_ns;
use twip_selfcheck::estimators::{BIAS_RAD_S, run_trials, table, traces};

/// SIGINT and SIGTERM set twip's termination flag while the bench runs (a terminal's Ctrl-C
/// reaches the child launch too; a signal to the bench alone is passed on to it): the launch
/// going on is stopped (it reports what it measured) and no further one starts.
pub(crate) fn catch_stop_signals() {
    twip_rt::signals::catch_termination();
}

/// A scratch directory of this bench (its launches' summaries, the chains' sockets), removed
/// when it goes; named so that `twip clean` removes it after a killed bench.
pub(crate) struct BenchDir(pub PathBuf);

impl BenchDir {
    pub(crate) fn new() -> Result<BenchDir, String> {
        let dir = std::env::temp_dir().join(format!("twip-bench-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        Ok(BenchDir(dir))
    }
}

impl Drop for BenchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The `twip` binary itself, which the benches start as `launch` and `bench-hop`.
pub(crate) fn twip_exe() -> Result<PathBuf, String> {
    std::env::current_exe().map_err(|e| e.to_string())
}

/// Writes `value` as pretty JSON to `path`.
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).expect("figures serialise");
    std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))
}

/// Runs of a benchmark: at least one, at most 1000.
pub fn check_runs(runs: usize) -> Result<(), String> {
    if !(1..=1000).contains(&runs) {
        return Err(format!("--runs {runs}: 1 to 1000"));
    }
    Ok(())
}

/// The arguments every bench mode shares: its seconds, runs and JSON output.
pub fn check_args(seconds: f64, runs: usize, json: Option<&PathBuf>) -> Result<(), String> {
    crate::transports::check_seconds(seconds)?;
    check_runs(runs)?;
    json.map_or(Ok(()), |p| crate::args::check_output("--json", p))
}

/// `twip bench`.
pub fn bench(
    realtime_file: &Path,
    lockstep_file: &Path,
    seconds: f64,
    runs: usize,
    json: Option<&PathBuf>,
) -> Result<(), String> {
    catch_stop_signals();
    let dir = BenchDir::new()?;
    let f = twip_bench::pipeline::measure(
        &twip_exe()?,
        realtime_file,
        lockstep_file,
        seconds,
        runs,
        &dir.0,
        &mut |what| eprintln!("{what}"),
    )?;
    print_pipeline(&f);
    if let Some(path) = json {
        write_json(path, &f)?;
    }
    Ok(())
}

fn print_pipeline(f: &PipelineFigures) {
    println!(
        "twip bench ({} cores)",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)
    );
    if !f.interrupted.is_empty() {
        println!(
            "  INTERRUPTED: {}; the figures below are what ran",
            f.interrupted.join("; ")
        );
    }
    if f.realtime_sensor_to_motor.count == 0 {
        println!("  realtime: not run");
    } else {
        print_realtime(f);
    }
    for line in twip_bench::pipeline::probe_lines(f) {
        println!("  {line}");
    }
    let factors = &f.lockstep_real_time_factor;
    if factors.is_empty() {
        println!("  lockstep: no run completed");
    } else {
        println!(
            "  lockstep × real time over {} runs: min {:.1}  median {:.1}  max {:.1}  ({:.0} cycles/s median)",
            factors.len(),
            factors.first().copied().unwrap_or(f64::NAN),
            median(factors),
            factors.last().copied().unwrap_or(f64::NAN),
            f.lockstep_cycles_per_s_median
        );
    }
}

fn print_realtime(f: &PipelineFigures) {
    println!(
        "  realtime {:.1} s at {} Hz: sensor→motor p50 {}  p99 {}  p99.9 {}  max {}  (n = {})",
        f.realtime_seconds,
        f.realtime_rate_hz,
        fmt_ns(f.realtime_sensor_to_motor.p50_ns),
        fmt_ns(f.realtime_sensor_to_motor.p99_ns),
        fmt_ns(f.realtime_sensor_to_motor.p999_ns),
        fmt_ns(f.realtime_sensor_to_motor.max_ns),
        f.realtime_sensor_to_motor.count
    );
    for c in &f.realtime_per_stage {
        let l = &c.latency;
        println!(
            "    since the reading, at {:<10} p50 {}  p99 {}  p99.9 {}{}",
            c.role,
            fmt_ns(l.p50_ns),
            fmt_ns(l.p99_ns),
            fmt_ns(l.p999_ns),
            c.rt.map(|r| format!("  ({})", r.describe()))
                .unwrap_or_default()
        );
    }
    println!(
        "    overruns {}  late commands {}  missed deadlines {}",
        f.realtime_overruns, f.realtime_late_commands, f.realtime_missed_deadlines
    );
}

/// `twip bench --diagnosis`: the time to diagnose logs of the built-in identification launch
/// (see `twip_bench::diagnosis::measure`) and of the independent generator.
pub fn bench_diagnosis(seconds: f64, runs: usize, json: Option<&PathBuf>) -> Result<(), String> {
    println!(
        "twip bench --diagnosis ({} cores, {seconds} s logs at 1 kHz, {runs} runs each)",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)
    );
    let figures = twip_bench::diagnosis::measure(
        seconds,
        runs,
        &mut |name| eprintln!("diagnosis: {name} …"),
        &mut |f| print_diagnosis(f),
    )?;
    if let Some(path) = json {
        write_json(path, &figures)?;
    }
    Ok(())
}

fn print_diagnosis(f: &DiagnosisFigure) {
    let wall = f.wall_s;
    println!(
        "  {:<32} min {:.2} s  median {:.2} s  max {:.2} s   accepted: {}",
        f.case,
        wall[0],
        wall[1],
        wall[2],
        if f.identified.is_empty() {
            "none".to_string()
        } else {
            f.identified
                .iter()
                .map(|(e, k, v)| format!("{e}.{k} = {v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    );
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
        twip_figures::estimators::write_svg(path, &traces(seconds)?)?;
        println!("\nwrote {}", path.display());
    }
    Ok(())
}
