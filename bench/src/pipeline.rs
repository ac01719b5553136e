//! `twip bench`'s measurement: the sensor→motor latency of a realtime launch and the speed of
//! lockstep launches, each a real launch (a child `twip launch` with its own iceoryx2
//! prefix), so the figures are those a user gets. Latencies are percentiles over every
//! control cycle; the lockstep speed is simulated seconds per wall-clock second.

use crate::launches::run_launch;
use serde::Serialize;
use std::path::Path;
use twip_launcher::summary::Outcome;
use twip_rt::latency::LatencySummary;
use twip_rt::probe::ProbeFigures;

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
    /// The machine's own wake-up jitter at the loop's rate ([`twip_rt::probe`]): a bare
    /// thread alone before the realtime run, and the same beside it (from the launch's start
    /// to its end; not run when a Ctrl-C came during the first).
    pub probe_alone: ProbeFigures,
    pub probe_beside: ProbeFigures,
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
    // The machine's own jitter at the loop's rate, alone first and then beside the run.
    let period_ns = launch_period_ns(realtime_file)?;
    let probe_s = seconds.min(PROBE_ALONE_S);
    step(&format!(
        "probe: a bare thread waking every {:.3} ms for {probe_s} s …",
        period_ns as f64 * 1e-6
    ));
    // On a thread of its own: the probe sets its thread's timer slack to 1 ns, and the
    // launches below are children of this thread, which would inherit it (a shipped launch
    // keeps the default in every thread but its periodic ones).
    let probe_alone = std::thread::scope(|sc| {
        sc.spawn(|| twip_rt::probe::probe(period_ns, probe_s, &stop_requested))
            .join()
            .expect("probe thread")
    });
    if stop_requested() {
        return Ok(PipelineFigures {
            interrupted: vec![format!(
                "stopped during the machine's probe at {:.1} s of {probe_s} s: the realtime run and {runs} lockstep runs not run",
                probe_alone.seconds
            )],
            realtime_seconds: 0.0,
            realtime_rate_hz: 1e9 / period_ns as f64,
            realtime_sensor_to_motor: LatencySummary::default(),
            realtime_per_stage: vec![],
            realtime_overruns: 0,
            realtime_late_commands: 0,
            realtime_missed_deadlines: 0,
            lockstep_runs: 0,
            lockstep_real_time_factor: vec![],
            lockstep_cycles_per_s_median: f64::NAN,
            probe_alone,
            probe_beside: ProbeFigures::default(),
        });
    }
    step(&format!(
        "realtime: {seconds} s of {} (the probe beside it) …",
        realtime_file.display()
    ));
    // Beside the launch from its start (its processes' start-up included) to its end.
    let launch_ended = std::sync::atomic::AtomicBool::new(false);
    let (rt, probe_beside) = std::thread::scope(|sc| {
        let beside = sc.spawn(|| {
            let stop =
                || stop_requested() || launch_ended.load(std::sync::atomic::Ordering::Relaxed);
            twip_rt::probe::probe(period_ns, seconds + PROBE_START_UP_S, &stop)
        });
        let rt = run_launch(
            exe,
            realtime_file,
            &["--duration", &secs, "--clock", "realtime"],
            &dir.join("rt.json"),
        );
        launch_ended.store(true, std::sync::atomic::Ordering::Relaxed);
        (rt, beside.join().expect("probe thread"))
    });
    let rt = rt?;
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
        probe_alone,
        probe_beside,
    })
}

/// The probes' lines of the bench's report: what a thread that does nothing but wake up
/// meets on this machine, alone and beside the run.
pub fn probe_lines(f: &PipelineFigures) -> Vec<String> {
    use twip_launcher::summary::fmt_ns;
    [("alone", &f.probe_alone), ("beside", &f.probe_beside)]
        .into_iter()
        .map(|(when, p)| {
            if p.period_ns == 0 {
                return format!("this machine, a bare thread {when}: not run");
            }
            format!(
                "this machine, a bare thread waking every {:.3} ms, {when} ({:.1} s): wake-up p50 {}  p99 {}  p99.9 {}  max {}  (n = {}); over half a period {}, a period skipped {}",
                p.period_ns as f64 * 1e-6,
                p.seconds,
                fmt_ns(p.wakeup.p50_ns),
                fmt_ns(p.wakeup.p99_ns),
                fmt_ns(p.wakeup.p999_ns),
                fmt_ns(p.wakeup.max_ns),
                p.wakeup.count,
                p.late_half_period,
                p.overruns
            )
        })
        .collect()
}

/// Seconds the probe runs alone before the realtime run (at most: no longer than the run).
pub const PROBE_ALONE_S: f64 = 5.0;

/// Seconds the probe beside the realtime run may run beyond the run's own, for the launch's
/// start-up and end (it stops when the launch ends).
const PROBE_START_UP_S: f64 = 30.0;

/// The period of the launch file at `path`, ns (its `[run] rate_hz`).
fn launch_period_ns(path: &Path) -> Result<u64, String> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{shown}: {e}"))?;
    let lf = twip_components::plan::LaunchFile::parse(&text, &shown).map_err(|e| e.to_string())?;
    Ok((1e9 / lf.run.rate_hz).round() as u64)
}
