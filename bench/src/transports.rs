//! `twip bench --transport`'s measurement: twip's realtime pipeline, then the same four
//! stages as a bare chain over each transport, then one hop of each over a payload sweep; the
//! CLI prints the tables and draws the figure from what this returns.

use crate::{ChainResult, ChainSpec, Transport};
use serde::Serialize;
use std::path::{Path, PathBuf};
use twip_interfaces::{SensorReading, StateEstimate, TorqueCommand};
use twip_rt::latency::LatencySummary;

/// The sweep's rate and length per point (at most --seconds): 100 Hz leaves a socket time to
/// copy 4 MiB twice.
pub const SWEEP_RATE_HZ: f64 = 100.0;
pub const SWEEP_SECONDS: f64 = 2.0;
/// The largest sweep payload: a camera frame (measured up to here).
pub const MAX_PAYLOAD: usize = 4 << 20;

/// The hops of twip's pipeline and their sample sizes.
pub fn pipeline_sizes() -> Vec<usize> {
    vec![
        size_of::<SensorReading>(),
        size_of::<StateEstimate>(),
        size_of::<TorqueCommand>(),
    ]
}

/// What to measure (the CLI's arguments, checked).
#[derive(Debug, Clone)]
pub struct TransportBench {
    /// The launch file of twip's own pipeline (its rate is the chains' rate).
    pub realtime_file: PathBuf,
    pub rate_hz: f64,
    pub transports: Vec<Transport>,
    pub seconds: f64,
    /// The sweep's payloads, bytes.
    pub payloads: Vec<usize>,
    pub spin_us: u64,
    /// Skip twip's own pipeline (the bare chains and the sweep only).
    pub chains_only: bool,
}

impl TransportBench {
    /// The transports of the sweep (busy-poll is one hop like event-driven there).
    pub fn sweep_transports(&self) -> Vec<Transport> {
        self.transports
            .iter()
            .copied()
            .filter(|t| *t != Transport::Iox2Poll)
            .collect()
    }

    /// How many steps [`measure`] takes (for a progress bar).
    pub fn steps(&self) -> usize {
        usize::from(!self.chains_only)
            + self.transports.len()
            + self.payloads.len() * self.sweep_transports().len()
    }
}

#[derive(Debug, Serialize)]
pub struct PipelineRow {
    pub launch_file: String,
    pub seconds: f64,
    pub end_to_end: LatencySummary,
    /// Since the reading, at each stage's output.
    pub per_stage: Vec<(String, LatencySummary)>,
    pub seq_gaps: u64,
    pub missed_deadlines: u64,
    /// Plant steps that started more than a period late.
    pub overruns: u64,
    /// CPU time of each component per second of the run.
    pub cpu_cores: Vec<(String, f64)>,
}

#[derive(Debug, Serialize)]
pub struct SweepPoint {
    pub transport: Transport,
    pub payload_bytes: usize,
    /// Why it was not run (a UDP datagram's limit), if so.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_possible: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<ChainResult>,
}

#[derive(Debug, Serialize)]
pub struct TransportFigures {
    pub cores: usize,
    pub rate_hz: f64,
    pub seconds: f64,
    pub spin_us: u64,
    pub interrupted: Vec<String>,
    pub twip_pipeline: Option<PipelineRow>,
    /// The summary's line: each stage's p50 wake-up, work, publish and the biggest.
    pub twip_cycle_breakdown: Option<String>,
    pub chains: Vec<ChainResult>,
    pub sweep: Vec<SweepPoint>,
}

/// A size in bytes as a person reads it: "4 MiB", "32 KiB", "80 B".
pub fn fmt_size(b: usize) -> String {
    if b >= 1 << 20 && b.is_multiple_of(1 << 20) {
        format!("{} MiB", b >> 20)
    } else if b >= 1 << 10 && b.is_multiple_of(1 << 10) {
        format!("{} KiB", b >> 10)
    } else {
        format!("{b} B")
    }
}

/// Runs the bench `a` (twip's pipeline unless `chains_only`, each transport's chain, the payload
/// sweep), the stages as `exe bench-hop` and the pipeline as `exe launch` processes, in the
/// scratch directory `dir`; `step` is told each step as it starts ([`TransportBench::steps`]
/// of them). A Ctrl-C (twip's termination flag) ends it early: what ran is returned, and
/// what was cut is named.
pub fn measure(
    a: &TransportBench,
    exe: &Path,
    dir: &Path,
    step: &mut dyn FnMut(&str),
) -> Result<TransportFigures, String> {
    let sweep_transports = a.sweep_transports();
    let mut cut = vec![];
    let secs = format!("{}", a.seconds);

    // twip's own pipeline first: the harness, the real components, the plant beside them.
    let mut pipeline = None;
    let mut breakdown = None;
    if !a.chains_only {
        step(&format!("twip pipeline, {} s realtime", a.seconds));
        let s = crate::launches::run_launch(
            exe,
            &a.realtime_file,
            &["--duration", &secs, "--clock", "realtime"],
            &dir.join("rt.json"),
        )?;
        pipeline = s.latency_sensor_to_motor.map(|lat| {
            let per_stage = s
                .components
                .iter()
                .rev()
                .filter(|c| c.latency.count > 0)
                .map(|c| (c.role.clone(), c.latency))
                .collect();
            let wall = s.wall_time_s.max(1e-9);
            PipelineRow {
                launch_file: a.realtime_file.display().to_string(),
                seconds: s.sim_time_s.unwrap_or(0.0),
                end_to_end: lat,
                per_stage,
                seq_gaps: s.seq_gaps,
                missed_deadlines: s.missed_deadlines,
                overruns: s.overruns.unwrap_or(0),
                cpu_cores: s
                    .components
                    .iter()
                    .filter_map(|c| c.cpu_s.map(|t| (c.role.clone(), t / wall)))
                    .collect(),
            }
        });
        breakdown = s.cycle_breakdown_line();
        if s.outcome == twip_launcher::Outcome::Interrupted
            || twip_rt::signals::termination_requested()
        {
            cut.push("the twip pipeline's run".to_string());
        }
    }

    let mut chains = vec![];
    for (i, &t) in a.transports.iter().enumerate() {
        if twip_rt::signals::termination_requested() {
            cut.push(format!(
                "{} of {} chains",
                a.transports.len() - i,
                a.transports.len()
            ));
            break;
        }
        step(&format!("{} chain, {} s", t.name(), a.seconds));
        let spec = ChainSpec {
            transport: t,
            sizes: pipeline_sizes(),
            rate_hz: a.rate_hz,
            seconds: a.seconds,
            warmup_s: 0.0,
            spin_us: a.spin_us,
        };
        let r = crate::chain::run(
            exe,
            &spec,
            // Under the launch prefix form `twip<PID>_`: `twip clean` removes what a killed
            // bench leaves.
            &format!("twip{}_bc{i}_", std::process::id()),
            &dir.join(format!("chain{i}")),
        )?;
        if r.interrupted {
            cut.push(format!("the {} chain", t.name()));
        }
        chains.push(r);
    }

    let mut sweep = vec![];
    'sweep: for &p in &a.payloads {
        for &t in &sweep_transports {
            if twip_rt::signals::termination_requested() {
                cut.push("the rest of the payload sweep".into());
                break 'sweep;
            }
            step(&format!("{} sweep, {}", t.name(), fmt_size(p)));
            if let Some(max) = t.max_payload()
                && p > max
            {
                sweep.push(SweepPoint {
                    transport: t,
                    payload_bytes: p,
                    not_possible: Some(format!("a {} datagram carries at most {max} B", t.name())),
                    result: None,
                });
                continue;
            }
            let spec = ChainSpec {
                transport: t,
                sizes: vec![p],
                rate_hz: SWEEP_RATE_HZ.min(a.rate_hz),
                seconds: SWEEP_SECONDS.min(a.seconds),
                warmup_s: 0.0,
                spin_us: a.spin_us,
            };
            let n = sweep.len();
            let r = crate::chain::run(
                exe,
                &spec,
                &format!("twip{}_bs{n}_", std::process::id()),
                &dir.join(format!("sweep{n}")),
            )?;
            if r.interrupted {
                cut.push(format!("the {} sweep at {}", t.name(), fmt_size(p)));
            }
            sweep.push(SweepPoint {
                transport: t,
                payload_bytes: p,
                not_possible: None,
                result: Some(r),
            });
        }
    }
    Ok(TransportFigures {
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        rate_hz: a.rate_hz,
        seconds: a.seconds,
        spin_us: a.spin_us,
        interrupted: cut,
        twip_pipeline: pipeline,
        twip_cycle_breakdown: breakdown,
        chains,
        sweep,
    })
}
