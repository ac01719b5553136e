//! `twip bench`: the latency and speed figures of the pipeline on this machine.
//!
//! Each measurement is a real launch (a child `twip launch` with its own iceoryx2 prefix), so
//! the figures are those a user gets. Latencies are percentiles over every control cycle;
//! the lockstep speed is simulated seconds per wall-clock second over several runs.

use crate::summary::fmt_ns;
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Debug, Serialize)]
struct Figures {
    realtime_seconds: f64,
    realtime_sensor_to_motor: Value,
    realtime_per_stage: Vec<Value>,
    realtime_overruns: u64,
    realtime_late_commands: u64,
    lockstep_runs: usize,
    lockstep_real_time_factor: Vec<f64>,
    lockstep_cycles_per_s_median: f64,
}

fn run_launch(file: &Path, extra: &[&str], json: &Path) -> Result<Value, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let out = Command::new(exe)
        .arg("launch")
        .arg(file)
        .args(["--quiet", "--summary-json"])
        .arg(json)
        .args(extra)
        .output()
        .map_err(|e| format!("starting twip launch: {e}"))?;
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

pub fn bench(
    realtime_file: &Path,
    lockstep_file: &Path,
    seconds: f64,
    runs: usize,
    json: Option<&PathBuf>,
) -> Result<(), String> {
    let dir = std::env::temp_dir().join(format!("twip-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let secs = format!("{seconds}");
    eprintln!("realtime: {seconds} s of {} …", realtime_file.display());
    let rt = run_launch(
        realtime_file,
        &["--duration", &secs, "--clock", "realtime"],
        &dir.join("rt.json"),
    )?;
    let mut factors = vec![];
    let mut cps = vec![];
    for i in 0..runs {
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
        let f = s["real_time_factor"].as_f64().unwrap_or(0.0);
        factors.push(f);
        let wall = s["wall_time_s"].as_f64().unwrap_or(f64::NAN);
        cps.push(s["cycles"].as_f64().unwrap_or(0.0) / wall);
    }
    let _ = std::fs::remove_dir_all(&dir);
    factors.sort_by(f64::total_cmp);
    cps.sort_by(f64::total_cmp);
    let median = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        }
    };

    let lat = rt["latency_sensor_to_motor"].clone();
    let ns = |v: &Value, k: &str| v[k].as_u64().unwrap_or(0);
    println!(
        "twip bench ({} cores)",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0)
    );
    println!(
        "  realtime {seconds} s at {} Hz: sensor→motor p50 {}  p99 {}  p99.9 {}  max {}  (n = {})",
        rt["rate_hz"],
        fmt_ns(ns(&lat, "p50_ns")),
        fmt_ns(ns(&lat, "p99_ns")),
        fmt_ns(ns(&lat, "p999_ns")),
        fmt_ns(ns(&lat, "max_ns")),
        ns(&lat, "count")
    );
    let stages: Vec<Value> = rt["components"]
        .as_array()
        .map(|a| {
            a.iter()
                .rev()
                .filter(|c| ns(&c["latency"], "count") > 0)
                .cloned()
                .collect()
        })
        .unwrap_or_default();
    for c in &stages {
        let l = &c["latency"];
        println!(
            "    since the reading, at {:<10} p50 {}  p99 {}  p99.9 {}",
            c["role"].as_str().unwrap_or("?"),
            fmt_ns(ns(l, "p50_ns")),
            fmt_ns(ns(l, "p99_ns")),
            fmt_ns(ns(l, "p999_ns"))
        );
    }
    println!(
        "    overruns {}  late commands {}  missed deadlines {}",
        rt["overruns"], rt["late_commands"], rt["missed_deadlines"]
    );
    println!(
        "  lockstep × real time over {runs} runs: min {:.1}  median {:.1}  max {:.1}  ({:.0} cycles/s median)",
        factors.first().copied().unwrap_or(f64::NAN),
        median(&factors),
        factors.last().copied().unwrap_or(f64::NAN),
        median(&cps)
    );
    if let Some(path) = json {
        let figures = Figures {
            realtime_seconds: seconds,
            realtime_sensor_to_motor: lat,
            realtime_per_stage: stages,
            realtime_overruns: rt["overruns"].as_u64().unwrap_or(0),
            realtime_late_commands: rt["late_commands"].as_u64().unwrap_or(0),
            lockstep_runs: runs,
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
    for (name, fx) in cases {
        eprintln!("diagnosis: {name} …");
        let log = crate::selfcheck::truth_log(seconds, fx)?;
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
            case: name.into(),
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
