//! `twip bench`'s measurement: the sensor→motor latency of a realtime launch and the speed of
//! lockstep launches, each a real launch (a child `twip launch` with its own iceoryx2
//! prefix), so the figures are those a user gets. Latencies are percentiles over every
//! control cycle; the lockstep speed is simulated seconds per wall-clock second.

use crate::launches::run_launch;
use serde::Serialize;
use std::path::Path;
use twip_launcher::summary::Outcome;
use twip_rt::latency::LatencySummary;

#[derive(Debug, Serialize)]
pub struct StageLatency {
    pub role: String,
    pub latency: LatencySummary,
    /// Its real-time settings and what of them was in effect (none asked: absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rt: Option<twip_components::runtime::RtInEffect>,
}

/// What `twip bench` measured (also its JSON).
#[derive(Debug, Serialize)]
pub struct PipelineFigures {
    /// What a Ctrl-C cut (empty: everything ran).
    pub interrupted: Vec<String>,
    /// Seconds the realtime run actually ran.
    pub realtime_seconds: f64,
    /// The realtime run's control rate, Hz.
    #[serde(skip)]
    pub realtime_rate_hz: f64,
    pub realtime_sensor_to_motor: LatencySummary,
    pub realtime_per_stage: Vec<StageLatency>,
    pub realtime_overruns: u64,
    pub realtime_late_commands: u64,
    pub realtime_missed_deadlines: u64,
    pub lockstep_runs: usize,
    /// Sorted.
    pub lockstep_real_time_factor: Vec<f64>,
    pub lockstep_cycles_per_s_median: f64,
}

/// A figure the benchmark needs, or an error naming it and the run (never a silent 0).
fn need<T>(v: Option<T>, what: &str, file: &Path) -> Result<T, String> {
    v.ok_or_else(|| format!("the run of {} reported no {what}", file.display()))
}

/// The median of sorted values (NaN for none).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// A realtime launch of `realtime_file` for `seconds`, then `runs` lockstep launches of
/// `lockstep_file`, each `exe launch …` with its summary in `dir`; `step` is told each run as
/// it starts. A Ctrl-C stops the run going on (it reports) and starts no further one.
pub fn measure(
    exe: &Path,
    realtime_file: &Path,
    lockstep_file: &Path,
    seconds: f64,
    runs: usize,
    dir: &Path,
    step: &mut dyn FnMut(&str),
) -> Result<PipelineFigures, String> {
    let stop_requested = twip_rt::signals::termination_requested;
    let secs = format!("{seconds}");
    step(&format!(
        "realtime: {seconds} s of {} …",
        realtime_file.display()
    ));
    let rt = run_launch(
        exe,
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
        step(&format!(
            "lockstep: run {}/{runs} of {} …",
            i + 1,
            lockstep_file.display()
        ));
        let s = run_launch(
            exe,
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
    let lat = need(
        rt.latency_sensor_to_motor,
        "sensor→motor latency",
        realtime_file,
    )?;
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
    Ok(PipelineFigures {
        interrupted: cut,
        realtime_seconds: rt_seconds,
        realtime_rate_hz: rt.rate_hz,
        realtime_sensor_to_motor: lat,
        realtime_per_stage: stages,
        realtime_overruns: need(rt.overruns, "overrun count", realtime_file)?,
        realtime_late_commands: need(rt.late_commands, "late-command count", realtime_file)?,
        realtime_missed_deadlines: rt.missed_deadlines,
        lockstep_runs: factors.len(),
        lockstep_real_time_factor: factors,
        lockstep_cycles_per_s_median: median(&cps),
    })
}
