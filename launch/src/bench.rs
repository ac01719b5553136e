//! `twip bench`: the latency and speed figures of the pipeline on this machine.
//!
//! Each measurement is a real launch (a child `twip launch` with its own iceoryx2 prefix), so
//! the figures are those a user gets. Latencies are percentiles over every control cycle;
//! the lockstep speed is simulated seconds per wall-clock second over several runs.

use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use twip_launcher::summary::Outcome;
use twip_launcher::summary::{Summary, fmt_ns};
use twip_rt::latency::LatencySummary;

#[derive(Debug, Serialize)]
struct StageLatency {
    role: String,
    latency: LatencySummary,
    /// Its real-time settings and what of them was in effect (none asked: absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    rt: Option<twip_components::runtime::RtInEffect>,
}

#[derive(Debug, Serialize)]
struct Figures {
    /// What a Ctrl-C cut (empty: everything ran).
    interrupted: Vec<String>,
    /// Seconds the realtime run actually ran.
    realtime_seconds: f64,
    realtime_sensor_to_motor: LatencySummary,
    realtime_per_stage: Vec<StageLatency>,
    realtime_overruns: u64,
    realtime_late_commands: u64,
    realtime_missed_deadlines: u64,
    lockstep_runs: usize,
    lockstep_real_time_factor: Vec<f64>,
    lockstep_cycles_per_s_median: f64,
}

/// SIGINT and SIGTERM set twip's termination flag while the bench runs (a terminal's Ctrl-C
/// reaches the child launch too; a signal to the bench alone is passed on to it): the launch
/// going on is stopped (it reports what it measured) and no further one starts.
pub(crate) fn catch_stop_signals() {
    twip_rt::signals::catch_termination();
}

/// Whether the bench was asked to stop.
pub(crate) fn stop_requested() -> bool {
    twip_rt::signals::termination_requested()
}

pub(crate) fn run_launch(file: &Path, extra: &[&str], json: &Path) -> Result<Summary, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut child = Command::new(exe)
        .arg("launch")
        .arg(file)
        .args(["--quiet", "--summary-json"])
        .arg(json)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("starting twip launch: {e}"))?;
    // Its output is read on threads: a full pipe must not stall it while we poll.
    let read = |pipe: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut buf = vec![];
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut buf);
            }
            buf
        })
    };
    let stdout = read(child.stdout.take().map(|p| Box::new(p) as _));
    let stderr = read(child.stderr.take().map(|p| Box::new(p) as _));
    let mut forwarded = false;
    let status = loop {
        if let Some(status) = child.try_wait().map_err(|e| e.to_string())? {
            break status;
        }
        if stop_requested() && !forwarded {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
            forwarded = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let out = std::process::Output {
        status,
        stdout: stdout.join().unwrap_or_default(),
        stderr: stderr.join().unwrap_or_default(),
    };
    if !out.status.success() && stop_requested() {
        return Err(format!(
            "interrupted while {} was starting: nothing measured",
            file.display()
        ));
    }
    if !out.status.success() {
        return Err(format!(
            "twip launch {} failed:\n{}{}",
            file.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let text = std::fs::read_to_string(json).map_err(|e| format!("{}: {e}", json.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", json.display()))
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

/// A figure the benchmark needs, or an error naming it and the run (never a silent 0).
fn need<T>(v: Option<T>, what: &str, file: &Path) -> Result<T, String> {
    v.ok_or_else(|| format!("the run of {} reported no {what}", file.display()))
}

pub fn bench(
    realtime_file: &Path,
    lockstep_file: &Path,
    seconds: f64,
    runs: usize,
    json: Option<&PathBuf>,
) -> Result<(), String> {
    let dir = std::env::temp_dir().join(format!("twip-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let result = measure(realtime_file, lockstep_file, seconds, runs, json, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn measure(
    realtime_file: &Path,
    lockstep_file: &Path,
    seconds: f64,
    runs: usize,
    json: Option<&PathBuf>,
    dir: &Path,
) -> Result<(), String> {
    catch_stop_signals();
    let secs = format!("{seconds}");
    eprintln!("realtime: {seconds} s of {} …", realtime_file.display());
    let rt = run_launch(
        realtime_file,
        &["--duration", &secs, "--clock", "realtime"],
        &dir.join("rt.json"),
    )?;
    // What actually ran: the plant's simulated time (the nominal duration only if it got there).
    let rt_seconds = rt.sim_time_s.unwrap_or(0.0);
    let mut cut = vec![];
    if rt.outcome == Outcome::Interrupted || stop_requested() {
        cut.push(format!(
            "the realtime run stopped at {rt_seconds:.1} s of {seconds} s"
        ));
    }
    let mut factors = vec![];
    let mut cps = vec![];
    for i in 0..runs {
        if stop_requested() {
            cut.push(format!("{} of {runs} lockstep runs not run", runs - i));
            break;
        }
        eprintln!(
            "lockstep: run {}/{runs} of {} …",
            i + 1,
            lockstep_file.display()
        );
        let s = run_launch(
            lockstep_file,
            &["--clock", "lockstep"],
            &dir.join(format!("ls{i}.json")),
        )?;
        if s.outcome == Outcome::Interrupted {
            // A cut run's speed is no figure; neither are those after it.
            cut.push(format!(
                "lockstep run {} stopped, {} of {runs} not run",
                i + 1,
                runs - i
            ));
            break;
        }
        factors.push(need(s.real_time_factor, "real-time factor", lockstep_file)?);
        let cycles = need(s.cycles, "cycle count", lockstep_file)?;
        cps.push(cycles as f64 / s.wall_time_s);
    }
    factors.sort_by(f64::total_cmp);
    cps.sort_by(f64::total_cmp);
    let median = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        }
    };

    let lat = need(
        rt.latency_sensor_to_motor,
        "sensor→motor latency",
        realtime_file,
    )?;
    println!(
        "twip bench ({} cores)",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)
    );
    if !cut.is_empty() {
        println!(
            "  INTERRUPTED: {}; the figures below are what ran",
            cut.join("; ")
        );
    }
    println!(
        "  realtime {rt_seconds:.1} s at {} Hz: sensor→motor p50 {}  p99 {}  p99.9 {}  max {}  (n = {})",
        rt.rate_hz,
        fmt_ns(lat.p50_ns),
        fmt_ns(lat.p99_ns),
        fmt_ns(lat.p999_ns),
        fmt_ns(lat.max_ns),
        lat.count
    );
    let stages: Vec<StageLatency> = rt
        .components
        .iter()
        .rev()
        .filter(|c| c.latency.count > 0)
        .map(|c| StageLatency {
            role: c.role.clone(),
            latency: c.latency,
            rt: c.rt,
        })
        .collect();
    for c in &stages {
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
    let overruns = need(rt.overruns, "overrun count", realtime_file)?;
    let late = need(rt.late_commands, "late-command count", realtime_file)?;
    println!(
        "    overruns {overruns}  late commands {late}  missed deadlines {}",
        rt.missed_deadlines
    );
    if factors.is_empty() {
        println!("  lockstep: no run completed");
    } else {
        println!(
            "  lockstep × real time over {} runs: min {:.1}  median {:.1}  max {:.1}  ({:.0} cycles/s median)",
            factors.len(),
            factors.first().copied().unwrap_or(f64::NAN),
            median(&factors),
            factors.last().copied().unwrap_or(f64::NAN),
            median(&cps)
        );
    }
    if let Some(path) = json {
        let figures = Figures {
            interrupted: cut.clone(),
            realtime_seconds: rt_seconds,
            realtime_sensor_to_motor: lat,
            realtime_per_stage: stages,
            realtime_overruns: overruns,
            realtime_late_commands: late,
            realtime_missed_deadlines: rt.missed_deadlines,
            lockstep_runs: factors.len(),
            lockstep_real_time_factor: factors,
            lockstep_cycles_per_s_median: median(&cps),
        };
        let text = serde_json::to_string_pretty(&figures).expect("figures serialise");
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct DiagnosisFigure {
    case: String,
    log_seconds: f64,
    runs: usize,
    /// Wall time of `diagnose` (the library call, log in memory), s: min, median, max.
    wall_s: [f64; 3],
    accepted: Vec<String>,
    /// (effect, parameter, identified value) of the accepted effects.
    identified: Vec<(String, String, f64)>,
}

/// `twip bench --diagnosis`: the time to diagnose logs of the built-in identification launch
/// (null, back-EMF at the real motors' size, back-EMF and an input delay together, a gear
/// gap: the slowest candidate, whose observer runs over the log for every trial value).
pub fn bench_diagnosis(seconds: f64, runs: usize, json: Option<&PathBuf>) -> Result<(), String> {
    use twip_model::effects::{self, Effects};
    let cases = [
        ("null", Effects::default()),
        (
            "back_emf 0.94",
            Effects {
                back_emf: Some(effects::Damping { damping: 0.94 }),
                ..Default::default()
            },
        ),
        (
            "back_emf 0.8 + input_delay 8 ms",
            Effects {
                back_emf: Some(effects::Damping { damping: 0.8 }),
                input_delay: Some(effects::InputDelay { delay: 0.008 }),
                ..Default::default()
            },
        ),
        (
            "backlash 0.03 rad",
            Effects {
                backlash: Some(effects::Backlash {
                    width: 0.03,
                    rotor_inertia_kgm2: twip_diagnosis::gear::BACKLASH_ROTOR_INERTIA,
                    contact_stiffness_nm_rad: 1500.0,
                    contact_damping_nms: 3.0,
                }),
                ..Default::default()
            },
        ),
    ];
    let params = twip_model::Params::thesis();
    let options = twip_diagnosis::Options::default();
    let mut figures = vec![];
    println!(
        "twip bench --diagnosis ({} cores, {seconds} s logs at 1 kHz, {runs} runs each)",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)
    );
    let mut logs = vec![];
    for (name, fx) in cases {
        logs.push((name.to_string(), twip::selfcheck::truth_log(seconds, fx)?));
    }
    // The independent generator: other excitation (set-point motion), pushes on the body.
    logs.push((
        "independent: back_emf 0.94, pushes".to_string(),
        twip_truthgen::generate(
            &params,
            &twip_truthgen::Truth {
                back_emf: 0.94,
                ..Default::default()
            },
            &twip_truthgen::Run {
                duration_s: seconds,
                seed: 1,
                pushes: true,
            },
        )
        .log,
    ));
    for (name, log) in logs {
        eprintln!("diagnosis: {name} …");
        let mut times = vec![];
        let mut report = None;
        for _ in 0..runs.max(1) {
            let t = std::time::Instant::now();
            let r = twip_diagnosis::diagnose(&log, &params, &options, &mut |_, _, _| {})?;
            times.push(t.elapsed().as_secs_f64());
            report = Some(r);
        }
        times.sort_by(f64::total_cmp);
        let r = report.expect("at least one run");
        let identified: Vec<(String, String, f64)> = r
            .effects
            .iter()
            .filter(|e| e.accepted)
            .flat_map(|e| {
                e.parameters
                    .iter()
                    .map(|(k, v)| (e.name.clone(), k.clone(), *v))
            })
            .collect();
        let wall = [times[0], times[times.len() / 2], times[times.len() - 1]];
        println!(
            "  {name:<32} min {:.2} s  median {:.2} s  max {:.2} s   accepted: {}",
            wall[0],
            wall[1],
            wall[2],
            if identified.is_empty() {
                "none".to_string()
            } else {
                identified
                    .iter()
                    .map(|(e, k, v)| format!("{e}.{k} = {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
        figures.push(DiagnosisFigure {
            case: name,
            log_seconds: seconds,
            runs: times.len(),
            wall_s: wall,
            accepted: r.accepted.clone(),
            identified,
        });
    }
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&figures).expect("figures serialise");
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
