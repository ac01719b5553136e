//! Runs one chain: a process per stage (`twip bench-hop`), started sink first so every
//! receiver exists before its sender, then collects what each measured.

use crate::hop::{Distribution, HopConfig, HopResult};
use crate::link::{Endpoint, Transport};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, Stdio};

/// One chain to run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChainSpec {
    pub transport: Transport,
    /// Payload of each hop, bytes (as many as hops; stages = hops + 1).
    pub sizes: Vec<usize>,
    pub rate_hz: f64,
    pub seconds: f64,
    /// Seconds at the start left out of the latencies.
    pub warmup_s: f64,
    /// `iox2-poll`: spin budget of each receiver, µs.
    pub spin_us: u64,
}

impl ChainSpec {
    pub fn samples(&self) -> u64 {
        (self.seconds * self.rate_hz).round().max(1.0) as u64
    }
}

/// What one chain measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChainResult {
    pub spec: ChainSpec,
    /// Samples the source sent (the transport took).
    pub sent: u64,
    /// Samples the sink received.
    pub received: u64,
    /// Sent by the source but never received by the sink, whatever the hop.
    pub lost: u64,
    pub corrupt: u64,
    pub end_to_end: Distribution,
    pub hops: Vec<Distribution>,
    pub work: Vec<Distribution>,
    /// Per stage, source first.
    pub stages: Vec<HopResult>,
    /// CPU time of all stages together per second of the run (1.0: one core busy).
    pub cpu_cores: f64,
    pub interrupted: bool,
}

struct Stage {
    child: Child,
    stdout: BufReader<std::process::ChildStdout>,
    stage: usize,
    /// Its stderr, a file: a pipe read only at the end could fill and stall it.
    stderr: std::path::PathBuf,
}

/// The stages started so far: whatever happens (an error, a panic), none outlives the run.
struct Stages(Vec<Stage>);

impl Drop for Stages {
    fn drop(&mut self) {
        for s in &mut self.0 {
            if s.child.try_wait().ok().flatten().is_none() {
                let _ = s.child.kill();
            }
            let _ = s.child.wait();
        }
    }
}

fn stderr_of(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Runs the chain `spec`, each stage a process of `exe bench-hop` (the `twip` binary), in a
/// run directory `dir` and iceoryx2 prefix `prefix` of its own. SIGINT/SIGTERM (twip's
/// termination flag, [`twip_rt::signals`]) end it early.
pub fn run(exe: &Path, spec: &ChainSpec, prefix: &str, dir: &Path) -> Result<ChainResult, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let stages = spec.sizes.len() + 1;
    let samples = spec.samples();
    let config = |stage: usize, downstream: Option<Endpoint>| HopConfig {
        transport: spec.transport,
        stage,
        stages,
        sizes: spec.sizes.clone(),
        rate_hz: spec.rate_hz,
        samples,
        warmup: (spec.warmup_s * spec.rate_hz) as u64,
        spin_us: spec.spin_us,
        prefix: prefix.to_string(),
        dir: dir.to_path_buf(),
        downstream,
    };
    crate::hop::validate(&config(0, None))?;
    let result = run_stages(exe, spec, dir, &config, stages);
    // iceoryx2 keeps a management file per prefix even after clean exits.
    twip_rt::resources::remove_prefix(prefix);
    result
}

fn run_stages(
    exe: &Path,
    spec: &ChainSpec,
    dir: &Path,
    config: &dyn Fn(usize, Option<Endpoint>) -> HopConfig,
    stages: usize,
) -> Result<ChainResult, String> {
    let mut running = Stages(vec![]);
    let mut downstream = None;
    let started = (|| -> Result<(), String> {
        for stage in (0..stages).rev() {
            let json = serde_json::to_string(&config(stage, downstream.take()))
                .expect("a configuration serialises");
            let stderr = dir.join(format!("stage{stage}.stderr"));
            let err_file =
                std::fs::File::create(&stderr).map_err(|e| format!("{}: {e}", stderr.display()))?;
            let mut child = Command::new(exe)
                .args(["bench-hop", "--config", &json])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(err_file)
                .spawn()
                .map_err(|e| format!("starting {} bench-hop: {e}", exe.display()))?;
            let mut stdout = BufReader::new(child.stdout.take().expect("piped"));
            let mut line = String::new();
            let _ = stdout.read_line(&mut line);
            let endpoint = line
                .strip_prefix("ready ")
                .and_then(|j| serde_json::from_str::<Endpoint>(j.trim()).ok());
            match endpoint {
                Some(e) => downstream = Some(e),
                None => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(format!(
                        "{} stage {stage} did not start: {}{}",
                        spec.transport.name(),
                        line.trim(),
                        stderr_of(&stderr).trim()
                    ));
                }
            }
            running.0.push(Stage {
                child,
                stdout,
                stage,
                stderr,
            });
        }
        Ok(())
    })();
    // An error drops `running`: every stage started is killed and reaped.
    started?;
    // Source first in what follows.
    running.0.reverse();
    let mut results = vec![];
    let mut forwarded = false;
    // Each stage ends by itself after the run (the source's last sample, the others' end
    // markers or idle limit); one still there long after is hung and killed.
    let deadline = std::time::Instant::now()
        + std::time::Duration::from_secs_f64(spec.seconds + 60.0 + 1000.0 / spec.rate_hz);
    for s in &mut running.0 {
        loop {
            if std::time::Instant::now() > deadline {
                return Err(format!(
                    "{} stage {} did not end in time and was killed: {}",
                    spec.transport.name(),
                    s.stage,
                    stderr_of(&s.stderr).trim()
                ));
            }
            if twip_rt::signals::termination_requested() && !forwarded {
                forwarded = true;
                // The source stops and sends its end markers; each stage after it ends on
                // them and reports what it measured up to there.
                // SAFETY: kill(2) on our own child.
                unsafe { libc::kill(s.child.id() as i32, libc::SIGINT) };
            }
            match s.child.try_wait().map_err(|e| e.to_string())? {
                Some(_) => break,
                None => std::thread::sleep(std::time::Duration::from_millis(10)),
            }
        }
        let mut rest = String::new();
        let _ = s.stdout.read_to_string(&mut rest);
        let last = rest.lines().last().unwrap_or("");
        let r: HopResult = serde_json::from_str(last).map_err(|_| {
            format!(
                "{} stage {} reported nothing usable: {}{}",
                spec.transport.name(),
                s.stage,
                rest.trim(),
                stderr_of(&s.stderr).trim()
            )
        })?;
        results.push(r);
    }
    let sink = results.last().cloned().unwrap_or_default();
    let source = results.first().cloned().unwrap_or_default();
    let wall = source.wall_s.max(1e-9);
    Ok(ChainResult {
        spec: spec.clone(),
        sent: source.sent,
        received: sink.received,
        lost: source.sent.saturating_sub(sink.received),
        corrupt: results.iter().map(|r| r.corrupt).sum(),
        end_to_end: sink.end_to_end.clone().unwrap_or_default(),
        hops: sink.hops.clone(),
        work: sink.work.clone(),
        cpu_cores: results.iter().map(|r| r.cpu_s).sum::<f64>() / wall,
        interrupted: twip_rt::signals::termination_requested()
            || results.iter().any(|r| r.interrupted),
        stages: results,
    })
}
