//! `twip bench --transport`: twip's realtime pipeline, then the same four stages as a bare
//! chain over each transport, then one hop of each over a payload sweep. One table, ratios
//! from the same run.

use crate::bench::{catch_stop_signals, run_launch, stop_requested};
use plotters::prelude::*;
use serde::Serialize;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use twip_bench::{ChainResult, ChainSpec, Transport};
use twip_interfaces::{SensorReading, StateEstimate, TorqueCommand};
use twip_launcher::summary::{Outcome, fmt_ns};
use twip_rt::latency::LatencySummary;

/// The sweep's rate and length per point (at most --seconds): 100 Hz leaves a socket time to
/// copy 4 MiB twice.
const SWEEP_RATE_HZ: f64 = 100.0;
const SWEEP_SECONDS: f64 = 2.0;
/// The largest sweep payload: a camera frame (measured up to here).
const MAX_PAYLOAD: usize = 4 << 20;

/// The hops of twip's pipeline and their sample sizes.
fn pipeline_sizes() -> Vec<usize> {
    vec![
        size_of::<SensorReading>(),
        size_of::<StateEstimate>(),
        size_of::<TorqueCommand>(),
    ]
}

const HOP_NAMES: [&str; 3] = [
    "sensor→estimator",
    "estimator→controller",
    "controller→motor",
];

#[derive(Debug)]
pub struct TransportArgs {
    realtime_file: PathBuf,
    rate_hz: f64,
    transports: Vec<Transport>,
    seconds: f64,
    payloads: Vec<usize>,
    spin_us: u64,
    json: Option<PathBuf>,
    svg: Option<PathBuf>,
    /// Skip twip's own pipeline (the bare chains and the sweep only).
    pub chains_only: bool,
}

/// A size as given: bytes, or with K/M for KiB/MiB.
fn parse_size(s: &str) -> Result<usize, String> {
    let t = s.trim();
    let (num, mul) = match t.chars().last() {
        Some('K' | 'k') => (&t[..t.len() - 1], 1usize << 10),
        Some('M' | 'm') => (&t[..t.len() - 1], 1 << 20),
        _ => (t, 1),
    };
    let n: usize = num
        .parse()
        .map_err(|_| format!("--payloads: `{s}` is not a size (bytes, or with K or M)"))?;
    let v = n
        .checked_mul(mul)
        .ok_or_else(|| format!("--payloads: `{s}` is too large"))?;
    if !(64..=MAX_PAYLOAD).contains(&v) {
        return Err(format!(
            "--payloads: {s} is outside 64 B to {} MiB",
            MAX_PAYLOAD >> 20
        ));
    }
    Ok(v)
}

/// Seconds of a benchmark run: positive, finite, at most an hour.
pub fn check_seconds(seconds: f64) -> Result<(), String> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
        return Err(format!(
            "--seconds {seconds}: a benchmark run lasts more than 0 and at most 3600 s"
        ));
    }
    Ok(())
}

impl TransportArgs {
    pub fn parse(
        realtime_file: &Path,
        list: &str,
        seconds: f64,
        payloads: &str,
        spin_us: u64,
        json: Option<PathBuf>,
        svg: Option<PathBuf>,
    ) -> Result<TransportArgs, String> {
        check_seconds(seconds)?;
        if seconds < 0.5 {
            return Err(format!(
                "--seconds {seconds}: a transport comparison needs at least 0.5 s per run"
            ));
        }
        let text = std::fs::read_to_string(realtime_file)
            .map_err(|e| format!("{}: {e}", realtime_file.display()))?;
        let launch =
            twip_components::plan::LaunchFile::parse(&text, &realtime_file.display().to_string())
                .map_err(|e| e.to_string())?;
        let rate_hz = launch.run.rate_hz;
        let transports = if list.trim() == "all" {
            Transport::ALL.to_vec()
        } else {
            let mut v = vec![];
            for name in list.split(',') {
                let t = Transport::parse(name.trim()).map_err(|e| format!("--transport: {e}"))?;
                if !v.contains(&t) {
                    v.push(t);
                }
            }
            v
        };
        if spin_us > 1_000_000 {
            return Err(format!("--spin-us {spin_us}: at most 1 000 000 (1 s)"));
        }
        let payloads = if payloads.trim() == "none" {
            vec![]
        } else {
            payloads
                .split(',')
                .map(parse_size)
                .collect::<Result<Vec<_>, _>>()?
        };
        // The Unix chain's sockets live in the run directory: sun_path holds 107 bytes.
        let longest = std::env::temp_dir()
            .join(format!("twip-bench-{}/chain00/hop2.sock", u32::MAX))
            .as_os_str()
            .len();
        if transports.contains(&Transport::Unix) && longest > 107 {
            return Err(format!(
                "TMPDIR {}: too long for a Unix socket's path ({longest} of at most 107 bytes); \
                 set a shorter TMPDIR or leave out the unix transport",
                std::env::temp_dir().display()
            ));
        }
        for (flag, p) in [("--json", &json), ("--svg", &svg)] {
            if let Some(p) = p {
                crate::args::check_output(flag, p)?;
            }
        }
        Ok(TransportArgs {
            realtime_file: realtime_file.to_path_buf(),
            rate_hz,
            transports,
            seconds,
            payloads,
            spin_us,
            json,
            svg,
            chains_only: false,
        })
    }
}

/// The steps of the bench, for its progress bar.
struct Progress {
    total: usize,
    done: usize,
    start: std::time::Instant,
    tty: bool,
}

impl Progress {
    fn step(&mut self, what: &str) {
        let width = 24;
        let filled = width * self.done / self.total.max(1);
        let elapsed = self.start.elapsed().as_secs_f64();
        let eta = if self.done > 0 {
            format!(
                ", ~{:.0} s left",
                elapsed / self.done as f64 * (self.total - self.done) as f64
            )
        } else {
            String::new()
        };
        let line = format!(
            "[{}{}] {}/{} {what} ({elapsed:.0} s{eta})",
            "#".repeat(filled),
            "-".repeat(width - filled),
            self.done + 1,
            self.total
        );
        twip_launcher::summary::status_line(self.tty, &line);
        self.done += 1;
    }

    fn finish(&self) {
        if self.tty {
            eprintln!();
        }
    }
}

#[derive(Debug, Serialize)]
struct PipelineRow {
    launch_file: String,
    seconds: f64,
    end_to_end: LatencySummary,
    /// Since the reading, at each stage's output.
    per_stage: Vec<(String, LatencySummary)>,
    seq_gaps: u64,
    missed_deadlines: u64,
    /// Plant steps that started more than a period late.
    overruns: u64,
    /// CPU time of each component per second of the run.
    cpu_cores: Vec<(String, f64)>,
}

#[derive(Debug, Serialize)]
struct SweepPoint {
    transport: Transport,
    payload_bytes: usize,
    /// Why it was not run (a UDP datagram's limit), if so.
    #[serde(skip_serializing_if = "Option::is_none")]
    not_possible: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    result: Option<ChainResult>,
}

#[derive(Debug, Serialize)]
struct TransportFigures {
    cores: usize,
    rate_hz: f64,
    seconds: f64,
    spin_us: u64,
    interrupted: Vec<String>,
    twip_pipeline: Option<PipelineRow>,
    /// The summary's line: each stage's p50 wake-up, work, publish and the biggest.
    twip_cycle_breakdown: Option<String>,
    chains: Vec<ChainResult>,
    sweep: Vec<SweepPoint>,
}

fn ratio(a: u64, b: u64) -> String {
    if b == 0 {
        "—".into()
    } else {
        format!("{:.2}×", a as f64 / b as f64)
    }
}

fn fmt_size(b: usize) -> String {
    if b >= 1 << 20 && b.is_multiple_of(1 << 20) {
        format!("{} MiB", b >> 20)
    } else if b >= 1 << 10 && b.is_multiple_of(1 << 10) {
        format!("{} KiB", b >> 10)
    } else {
        format!("{b} B")
    }
}

pub fn bench_transports(a: &TransportArgs) -> Result<(), String> {
    catch_stop_signals();
    let dir = std::env::temp_dir().join(format!("twip-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let result = measure(a, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn measure(a: &TransportArgs, dir: &Path) -> Result<(), String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let sweep_transports: Vec<Transport> = a
        .transports
        .iter()
        .copied()
        .filter(|t| *t != Transport::Iox2Poll)
        .collect();
    let mut progress = Progress {
        total: usize::from(!a.chains_only)
            + a.transports.len()
            + a.payloads.len() * sweep_transports.len(),
        done: 0,
        start: std::time::Instant::now(),
        tty: std::io::stderr().is_terminal(),
    };
    let mut cut = vec![];
    let secs = format!("{}", a.seconds);

    // twip's own pipeline first: the harness, the real components, the plant beside them.
    let mut pipeline = None;
    let mut breakdown = None;
    if !a.chains_only {
        progress.step(&format!("twip pipeline, {} s realtime", a.seconds));
        let s = run_launch(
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
        if s.outcome == Outcome::Interrupted || stop_requested() {
            cut.push("the twip pipeline's run".to_string());
        }
    }

    let mut chains = vec![];
    for (i, &t) in a.transports.iter().enumerate() {
        if stop_requested() {
            cut.push(format!(
                "{} of {} chains",
                a.transports.len() - i,
                a.transports.len()
            ));
            break;
        }
        progress.step(&format!("{} chain, {} s", t.name(), a.seconds));
        let spec = ChainSpec {
            transport: t,
            sizes: pipeline_sizes(),
            rate_hz: a.rate_hz,
            seconds: a.seconds,
            warmup_s: 0.0,
            spin_us: a.spin_us,
        };
        let r = twip_bench::chain::run(
            &exe,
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
            if stop_requested() {
                cut.push("the rest of the payload sweep".into());
                break 'sweep;
            }
            progress.step(&format!("{} sweep, {}", t.name(), fmt_size(p)));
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
            let r = twip_bench::chain::run(
                &exe,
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
    progress.finish();

    let figures = TransportFigures {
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
    };
    print_tables(&figures);
    if let Some(path) = &a.svg {
        draw(path, &figures)?;
        println!("  plots: {}", path.display());
    }
    if let Some(path) = &a.json {
        let text = serde_json::to_string_pretty(&figures).expect("figures serialise");
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

fn row(name: &str, l: &LatencySummary, lost: &str, cpu: f64, base: u64) -> String {
    format!(
        "  {name:<24} {:>9} {:>9} {:>9} {:>9} {:>9}  {lost:>8}  {cpu:>5.2}  {:>7}",
        fmt_ns(l.p50_ns),
        fmt_ns(l.p90_ns),
        fmt_ns(l.p99_ns),
        fmt_ns(l.p999_ns),
        fmt_ns(l.max_ns),
        ratio(l.p50_ns, base)
    )
}

fn chain_name(r: &ChainResult) -> String {
    match r.spec.transport {
        Transport::Iox2Poll => format!("iox2-poll (spin {} µs)", r.spec.spin_us),
        t => t.name().to_string(),
    }
}

fn print_tables(f: &TransportFigures) {
    let sizes = pipeline_sizes();
    println!(
        "twip bench --transport ({} cores, {} Hz, {} s per run; payloads {} B per hop, as twip's)",
        f.cores,
        f.rate_hz,
        f.seconds,
        sizes
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(" / ")
    );
    if !f.interrupted.is_empty() {
        println!(
            "  INTERRUPTED: not complete: {}; the figures below are what ran",
            f.interrupted.join("; ")
        );
    }
    let base = f
        .chains
        .iter()
        .find(|c| c.spec.transport == Transport::Iox2Event)
        .map_or(0, |c| c.end_to_end.summary.p50_ns);
    println!(
        "  sensor wake-up → motor        p50       p90       p99     p99.9       max      lost  cores  p50 vs iox2-event"
    );
    if let Some(p) = &f.twip_pipeline {
        let cpu: f64 = p.cpu_cores.iter().map(|(_, c)| c).sum();
        println!(
            "{}",
            row(
                "twip pipeline",
                &p.end_to_end,
                &p.seq_gaps.to_string(),
                cpu,
                base
            )
        );
    }
    for c in &f.chains {
        println!(
            "{}",
            row(
                &chain_name(c),
                &c.end_to_end.summary,
                &c.lost.to_string(),
                c.cpu_cores,
                base
            )
        );
    }
    if let Some(p) = &f.twip_pipeline {
        println!(
            "  twip pipeline: {} missed deadlines, {} overruns (plant steps > 1 period late); since the reading, at {}",
            p.missed_deadlines,
            p.overruns,
            p.per_stage
                .iter()
                .map(|(r, l)| format!("{r} p50 {}", fmt_ns(l.p50_ns)))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(line) = &f.twip_cycle_breakdown {
        println!(
            "  twip pipeline{}",
            line.trim_start().trim_start_matches("cycle")
        );
    }
    if !f.chains.is_empty() {
        println!(
            "  per hop, p50 / p99 (hop: the sender's stamp to the receipt, wake-up included):"
        );
        for c in &f.chains {
            let hops: Vec<String> = c
                .hops
                .iter()
                .enumerate()
                .map(|(i, h)| {
                    format!(
                        "{} {} / {}",
                        HOP_NAMES.get(i).copied().unwrap_or("hop"),
                        fmt_ns(h.summary.p50_ns),
                        fmt_ns(h.summary.p99_ns)
                    )
                })
                .collect();
            println!("    {:<24} {}", chain_name(c), hops.join(", "));
        }
        // The machine's share of missed deadlines: a chain without twip's code whose source
        // woke more than a period late.
        println!(
            "  source woke more than a period late (no twip code in it): {}",
            f.chains
                .iter()
                .map(|c| format!(
                    "{} {}",
                    chain_name(c),
                    c.stages.first().map_or(0, |s| s.late_wakeups)
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
        for c in &f.chains {
            if c.lost > 0 || c.corrupt > 0 {
                println!(
                    "    {}: {} of {} samples lost ({}), {} corrupt",
                    chain_name(c),
                    c.lost,
                    c.sent,
                    c.spec.transport.loss_mechanism(),
                    c.corrupt
                );
            }
        }
    }
    if !f.sweep.is_empty() {
        println!(
            "  payload sweep, one hop at {} Hz for {} s: p50 / p99 of the sender's stamp to the receipt",
            SWEEP_RATE_HZ.min(f.rate_hz),
            SWEEP_SECONDS.min(f.seconds)
        );
        let transports: Vec<Transport> = {
            let mut v = vec![];
            for p in &f.sweep {
                if !v.contains(&p.transport) {
                    v.push(p.transport);
                }
            }
            v
        };
        print!("    {:>9}", "payload");
        for t in &transports {
            print!("  {:>21}", t.name());
        }
        println!();
        let mut sizes: Vec<usize> = f.sweep.iter().map(|p| p.payload_bytes).collect();
        sizes.dedup();
        for s in sizes {
            print!("    {:>9}", fmt_size(s));
            for t in &transports {
                let cell = f
                    .sweep
                    .iter()
                    .find(|p| p.payload_bytes == s && p.transport == *t)
                    .map(|p| match (&p.result, &p.not_possible) {
                        (Some(r), _) => {
                            let h = r.hops.first().map(|h| h.summary).unwrap_or_default();
                            let lost = if r.lost > 0 {
                                format!(" ({} lost)", r.lost)
                            } else {
                                String::new()
                            };
                            format!("{} / {}{lost}", fmt_ns(h.p50_ns), fmt_ns(h.p99_ns))
                        }
                        (None, Some(_)) => "too large".to_string(),
                        (None, None) => "—".to_string(),
                    })
                    .unwrap_or_else(|| "—".into());
                print!("  {cell:>21}");
            }
            println!();
        }
        if f.sweep.iter().any(|p| p.not_possible.is_some()) {
            println!(
                "    too large: a UDP datagram carries at most {} B",
                twip_bench::link::UDP_MAX_PAYLOAD
            );
        }
    }
}

fn color(t: Transport) -> RGBColor {
    match t {
        Transport::Iox2Event => RGBColor(31, 119, 180),
        Transport::Iox2Poll => RGBColor(44, 160, 44),
        Transport::Unix => RGBColor(255, 127, 14),
        Transport::Udp => RGBColor(214, 39, 40),
    }
}

/// An axis label of a latency in µs: "50 µs", "1 ms".
fn fmt_us(us: f64) -> String {
    if us >= 1000.0 {
        format!("{} ms", us / 1000.0)
    } else {
        format!("{us} µs")
    }
}

/// An axis label of a size at a power of ten: "100 B", "10 kB", "1 MB".
fn fmt_decimal_bytes(b: f64) -> String {
    if b >= 1e6 {
        format!("{} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{} kB", b / 1e3)
    } else {
        format!("{b} B")
    }
}

/// A named, coloured line of (latency µs, quantile nines).
type Curve = (String, RGBColor, Vec<(f64, f64)>);

/// "Nines" of a quantile: 0 at the median's 0.0, 1 at p90, 2 at p99, 3 at p99.9.
fn nines(q: f64) -> f64 {
    (-(1.0 - q).max(1e-5).log10()).max(0.0)
}

fn draw(path: &Path, f: &TransportFigures) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let root = SVGBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (left, right) = root.split_horizontally(620);

    // Left: end-to-end latency distributions, log latency against the quantile's nines.
    let mut lo = f64::MAX;
    let mut hi: f64 = 1.0;
    let mut curves: Vec<Curve> = vec![];
    for c in &f.chains {
        let pts: Vec<(f64, f64)> = c
            .end_to_end
            .curve
            .iter()
            .map(|&(q, ns)| ((ns.max(100) as f64) / 1e3, nines(q).min(4.0)))
            .collect();
        curves.push((chain_name(c), color(c.spec.transport), pts));
    }
    if let Some(p) = &f.twip_pipeline {
        let l = &p.end_to_end;
        let pts = [
            (l.p50_ns, 0.5),
            (l.p90_ns, 0.9),
            (l.p99_ns, 0.99),
            (l.p999_ns, 0.999),
            (l.max_ns, 1.0),
        ]
        .iter()
        .map(|&(ns, q)| ((ns.max(100) as f64) / 1e3, nines(q).min(4.0)))
        .collect();
        curves.push(("twip pipeline".into(), BLACK, pts));
    }
    for (_, _, pts) in &curves {
        for &(x, _) in pts {
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    if lo == f64::MAX {
        lo = 1.0;
    }
    let mut chart = ChartBuilder::on(&left)
        .caption(
            "sensor wake-up → motor: latency distribution",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((lo * 0.8..hi * 1.25).log_scale(), 0.0..4.2)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("latency (log)")
        .y_desc("quantile")
        .x_label_formatter(&|x: &f64| fmt_us(*x))
        .y_label_formatter(&|y: &f64| match y.round() as i64 {
            0 => "min".into(),
            1 => "p90".into(),
            2 => "p99".into(),
            3 => "p99.9".into(),
            4 => "max".into(),
            _ => String::new(),
        })
        .y_labels(5)
        .draw()
        .map_err(|x| e(&x))?;
    for (name, col, pts) in &curves {
        let col = *col;
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;

    // Right: the payload sweep, p50 against size, log-log.
    let points: Vec<(Transport, f64, f64)> = f
        .sweep
        .iter()
        .filter_map(|p| {
            let r = p.result.as_ref()?;
            let h = r.hops.first()?;
            Some((
                p.transport,
                p.payload_bytes as f64,
                (h.summary.p50_ns.max(100) as f64) / 1e3,
            ))
        })
        .collect();
    if !points.is_empty() {
        let (x0, x1) = points
            .iter()
            .fold((f64::MAX, 0f64), |(a, b), p| (a.min(p.1), b.max(p.1)));
        let (y0, y1) = points
            .iter()
            .fold((f64::MAX, 0f64), |(a, b), p| (a.min(p.2), b.max(p.2)));
        let mut chart = ChartBuilder::on(&right)
            .caption("payload sweep: one hop, p50", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(
                (x0 * 0.7..x1 * 1.4).log_scale(),
                (y0 * 0.7..y1 * 1.4).log_scale(),
            )
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("payload (bytes, log)")
            .y_desc("p50 (log)")
            .x_label_formatter(&|x: &f64| fmt_decimal_bytes(*x))
            .y_label_formatter(&|y: &f64| fmt_us(*y))
            .draw()
            .map_err(|x| e(&x))?;
        let mut transports: Vec<Transport> = vec![];
        for p in &points {
            if !transports.contains(&p.0) {
                transports.push(p.0);
            }
        }
        for t in transports {
            let col = color(t);
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| p.0 == t)
                .map(|p| (p.1, p.2))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(t.name())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
                .map_err(|x| e(&x))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_their_units_and_limits() {
        assert_eq!(parse_size("64").unwrap(), 64);
        assert_eq!(parse_size("16K").unwrap(), 16 << 10);
        assert_eq!(parse_size(" 4M").unwrap(), 4 << 20);
        assert!(parse_size("63").unwrap_err().contains("outside"));
        assert!(parse_size("5M").unwrap_err().contains("outside"));
        assert!(parse_size("1G").unwrap_err().contains("not a size"));
    }

    #[test]
    fn the_quantile_scale_puts_p99_at_two() {
        assert!((nines(0.99) - 2.0).abs() < 1e-9);
        assert_eq!(nines(0.0), 0.0);
        assert!((nines(1.0) - 5.0).abs() < 1e-9);
    }
}
