//! `twip bench --transport`: twip's realtime pipeline, then the same four stages as a bare
//! chain over each transport, then one hop of each over a payload sweep. One table, ratios
//! from the same run.

use crate::bench::{BenchDir, catch_stop_signals, twip_exe, write_json};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use twip_bench::Transport;
use twip_bench::transports::{
    MAX_PAYLOAD, SWEEP_RATE_HZ, SWEEP_SECONDS, TransportBench, TransportFigures, fmt_size,
    pipeline_sizes,
};
use twip_figures::transports::chain_name;
use twip_launcher::summary::fmt_ns;
use twip_rt::latency::LatencySummary;

const HOP_NAMES: [&str; 3] = [
    "sensor→estimator",
    "estimator→controller",
    "controller→motor",
];

/// What `twip bench --transport` was asked: the bench, checked, and where its results go.
#[derive(Debug)]
pub struct TransportArgs {
    pub bench: TransportBench,
    json: Option<PathBuf>,
    svg: Option<PathBuf>,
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
            bench: TransportBench {
                realtime_file: realtime_file.to_path_buf(),
                rate_hz,
                transports,
                seconds,
                payloads,
                spin_us,
                chains_only: false,
            },
            json,
            svg,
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

fn ratio(a: u64, b: u64) -> String {
    if b == 0 {
        "—".into()
    } else {
        format!("{:.2}×", a as f64 / b as f64)
    }
}

/// `twip bench --transport`: measures, prints the tables, draws and writes what was asked.
pub fn bench_transports(a: &TransportArgs) -> Result<(), String> {
    catch_stop_signals();
    let dir = BenchDir::new()?;
    let mut progress = Progress {
        total: a.bench.steps(),
        done: 0,
        start: std::time::Instant::now(),
        tty: std::io::stderr().is_terminal(),
    };
    let figures = twip_bench::transports::measure(&a.bench, &twip_exe()?, &dir.0, &mut |what| {
        progress.step(what)
    })?;
    progress.finish();
    print_tables(&figures);
    if let Some(path) = &a.svg {
        twip_figures::transports::draw(path, &figures)?;
        println!("  plots: {}", path.display());
    }
    if let Some(path) = &a.json {
        write_json(path, &figures)?;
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
        print_hops(f);
    }
    if !f.sweep.is_empty() {
        print_sweep(f);
    }
}

/// Per chain: each hop's latency, the source's late wake-ups, what was lost.
fn print_hops(f: &TransportFigures) {
    println!("  per hop, p50 / p99 (hop: the sender's stamp to the receipt, wake-up included):");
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

/// The payload sweep: one hop per transport and size.
fn print_sweep(f: &TransportFigures) {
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
}
