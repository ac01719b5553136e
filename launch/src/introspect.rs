//! Looking at a running launch, in the idiom of `ros2 node list` / `iox2 service list`:
//! `twip ps` (launches and their components, from the launcher), `twip topics` (services,
//! types, ports, rates), `twip echo TOPIC` (decoded samples in physical units), `twip hz TOPIC`
//! (rate and period jitter), and `twip swap` (the client of the launcher's control service).
//! Topics, types and decoders come from the one registry in `twip-interfaces`.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde_json::Value;
use std::time::{Duration, Instant};
use twip_components::plan::{Implementation, LawKind, SwapConfig, parse_set};
use twip_components::runtime::{open_event, open_pubsub};
use twip_interfaces::{Role, Topic, TopicVisitor, WireSample, source_name, topics};
use twip_launcher::control::{self, Request};
use twip_launcher::stale::{self, LaunchInfo};
use twip_rt::clock::monotonic_ns;
use twip_rt::resources::iceoryx_config;
use twip_rt::waiter::PidFd;

/// The launch a command acts on: the one named, or the only one running.
pub fn pick_launch(id: Option<u32>) -> Result<LaunchInfo, String> {
    let live = stale::live_launches();
    match id {
        Some(pid) => live.into_iter().find(|l| l.pid == pid).ok_or_else(|| {
            format!("no running twip launch has launcher PID {pid} (see `twip ps`)")
        }),
        None => match live.len() {
            0 => Err("no twip launch is running (start one with `twip launch`)".into()),
            1 => Ok(live.into_iter().next().expect("one")),
            _ => Err(format!(
                "{} launches are running ({}): choose one with --launch PID",
                live.len(),
                live.iter()
                    .map(|l| format!("{} {}", l.pid, l.launch_file))
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
        },
    }
}

// ---- twip swap ----

pub struct SwapArgs {
    pub role: String,
    pub implementation: Option<String>,
    pub law: Option<String>,
    pub set: Vec<String>,
    pub warmup_s: f64,
    pub launch: Option<u32>,
    pub json: bool,
}

/// Exit codes: 0 swapped, 1 refused by the launcher, 2 bad arguments or no launch.
pub fn swap(a: &SwapArgs) -> Result<bool, String> {
    let role = Role::from_name(&a.role).ok_or_else(|| {
        format!(
            "unknown role `{}`; swappable: sensor, estimator, controller",
            a.role
        )
    })?;
    let (implementation, executable) = match a.implementation.as_deref() {
        None => (None, None),
        Some("mock") => (Some(Implementation::Mock), None),
        Some("real") => (Some(Implementation::Real), None),
        Some(path) => {
            let p = std::path::Path::new(path);
            if !p.is_file() {
                return Err(format!(
                    "--impl `{path}`: neither `mock`, `real` nor an executable file"
                ));
            }
            (
                None,
                Some(p.canonicalize().map_err(|e| format!("{path}: {e}"))?),
            )
        }
    };
    let law = match a.law.as_deref() {
        None => None,
        Some(n) => Some(LawKind::from_name(n).ok_or_else(|| {
            format!(
                "unknown law `{n}`; allowed: {}",
                LawKind::ALL.map(|l| l.name()).join(", ")
            )
        })?),
    };
    let mut set = toml::Table::new();
    for s in &a.set {
        for (k, v) in parse_set(s)? {
            set.insert(k, v);
        }
    }
    if !(a.warmup_s.is_finite() && a.warmup_s > 0.0) {
        return Err(format!("--warmup must be > 0 s, got {}", a.warmup_s));
    }
    let spec = SwapConfig {
        at_s: 0.0,
        role,
        implementation,
        law,
        executable,
        args: vec![],
        set,
        warmup_s: a.warmup_s,
    };
    let launch = pick_launch(a.launch)?;
    let started = Instant::now();
    let r = control::ask(
        &launch.prefix,
        &Request::Swap(spec),
        Duration::from_secs(60),
    )?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "ok": r.ok, "error": r.error, "swap": r.body,
                "round_trip_ms": started.elapsed().as_secs_f64() * 1e3,
            }))
            .expect("values serialise")
        );
    } else if r.ok {
        let b = &r.body;
        println!(
            "swapped {}: {} → {} at cycle {} (ready after {:.0} ms{})",
            a.role,
            b["from"].as_str().unwrap_or("?"),
            b["to"].as_str().unwrap_or("?"),
            b["switch_cycle"],
            b["ready_ms"].as_f64().unwrap_or(f64::NAN),
            match b["switch_ms"].as_f64() {
                Some(ms) => format!(", switched {ms:.0} ms after the request"),
                None => ", the lockstep loop held meanwhile".into(),
            }
        );
    } else {
        eprintln!(
            "twip swap: refused, nothing changed: {}",
            r.error.as_deref().unwrap_or("no reason given")
        );
    }
    Ok(r.ok)
}

// ---- twip ps ----

pub fn ps(launch: Option<u32>, json: bool) -> Result<(), String> {
    let launches = match launch {
        Some(_) => vec![pick_launch(launch)?],
        None => stale::live_launches(),
    };
    let mut all = vec![];
    let mut unanswered = 0;
    for l in &launches {
        let body = match control::ask(&l.prefix, &Request::Ps, Duration::from_secs(5)) {
            Ok(r) if r.ok => r.body,
            Ok(r) => {
                unanswered += 1;
                serde_json::json!({ "pid": l.pid, "launch_file": l.launch_file, "error": r.error })
            }
            Err(e) => {
                unanswered += 1;
                serde_json::json!({ "pid": l.pid, "launch_file": l.launch_file, "error": e })
            }
        };
        all.push(body);
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&all).expect("values serialise")
        );
        return answered(unanswered);
    }
    if all.is_empty() {
        println!("no twip launch is running");
        return Ok(());
    }
    for b in &all {
        println!(
            "launch {}  {}  {} clock at {} Hz  up {:.1} s  simulated {:.2} s",
            b["pid"],
            b["launch_file"].as_str().unwrap_or("?"),
            b["clock"].as_str().unwrap_or("?"),
            b["rate_hz"],
            b["uptime_s"].as_f64().unwrap_or(0.0),
            b["sim_time_s"].as_f64().unwrap_or(0.0),
        );
        if let Some(e) = b["error"].as_str() {
            println!("  (its launcher did not answer: {e})");
            continue;
        }
        println!(
            "  {:<14} {:<24} {:>8} {:<9} {:<8} {:>9} {:>8} {:>8}  NOTES",
            "SOURCE", "IMPLEMENTATION", "PID", "STATE", "ACTIVE", "RATE Hz", "MISSED", "RESTARTS",
        );
        for c in b["components"].as_array().into_iter().flatten() {
            let active = c["active"].as_bool().unwrap_or(false);
            let mut notes = vec![];
            if let Some(i) = c["intruder"].as_str() {
                notes.push(format!(
                    "ignoring {} ({} samples)",
                    i, c["intruder_samples"]
                ));
            }
            if c["managed"] == false {
                notes.push("INTRUDER: not started by the launcher, its outputs are ignored".into());
            }
            println!(
                "  {:<14} {:<24} {:>8} {:<9} {:<8} {:>9} {:>8} {:>8}  {}",
                c["source"].as_str().unwrap_or("?"),
                c["implementation"].as_str().unwrap_or("?"),
                c["pid"].to_string(),
                c["state"].as_str().unwrap_or("?"),
                if active { "active" } else { "standby" },
                c["rate_hz"]
                    .as_f64()
                    .map(|r| format!("{r:.1}"))
                    .unwrap_or_else(|| "-".into()),
                c["missed_deadlines"]
                    .as_u64()
                    .map(|v| v.to_string())
                    .unwrap_or("-".into()),
                c["restarts"],
                notes.join("; ")
            );
        }
        if let Some(s) = b["swap_in_progress"].as_object() {
            println!(
                "  swap of the {} in progress: {}",
                s["role"].as_str().unwrap_or("?"),
                s["phase"].as_str().unwrap_or("?")
            );
        }
    }
    answered(unanswered)
}

fn answered(unanswered: usize) -> Result<(), String> {
    match unanswered {
        0 => Ok(()),
        n => Err(format!("{n} launcher(s) did not answer")),
    }
}

// ---- subscriptions by topic name ----

fn node_in(launch: &LaunchInfo) -> Result<Node<ipc::Service>, String> {
    let cfg = iceoryx_config(&launch.prefix).map_err(|e| e.to_string())?;
    NodeBuilder::new()
        .name(&NodeName::new("twip-cli").map_err(|e| format!("{e:?}"))?)
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(|e| format!("joining the launch {}: {e:?}", launch.pid))
}

fn unknown_topic(name: &str) -> String {
    format!(
        "unknown topic `{name}`; the topics are: {}",
        topics::NAMES.join(", ")
    )
}

/// A decoded sample: its header fields first, then the payload's, in physical units (the
/// units are in the field names).
fn decode<T: WireSample>(s: &T) -> Value {
    serde_json::to_value(s).expect("samples serialise")
}

/// A field's value with five decimals, or in exponent form where five decimals would show
/// nothing (a variance of 1e-7 rad²) or too much.
fn number(f: f64) -> String {
    if f == 0.0 || (1e-3..1e6).contains(&f.abs()) {
        format!("{f:+.5}")
    } else {
        format!("{f:+.4e}")
    }
}

fn human(v: &Value) -> String {
    let mut parts = vec![];
    let h = &v["header"];
    parts.push(format!(
        "cycle {} from {}",
        h["cycle"],
        source_name(h["source"].as_u64().unwrap_or(0) as u32)
    ));
    if let Some(obj) = v.as_object() {
        for (k, x) in obj {
            if k == "header" || k.starts_with('_') {
                continue;
            }
            let shown = match x {
                Value::Number(n) if n.is_f64() => number(n.as_f64().unwrap_or(0.0)),
                Value::Array(a) => format!(
                    "[{}]",
                    a.iter()
                        .map(|e| match e.as_f64() {
                            Some(f) if e.is_f64() => number(f),
                            _ => e.to_string(),
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                Value::Null => "NaN".into(),
                other => other.to_string(),
            };
            parts.push(format!("{k} {shown}"));
        }
    }
    parts.join("  ")
}

struct Echo<'a> {
    node: &'a Node<ipc::Service>,
    launcher: u32,
    count: Option<u64>,
    json: bool,
    result: Result<(), String>,
}

impl TopicVisitor for Echo<'_> {
    fn visit<T: WireSample>(&mut self, topic: Topic<T>) {
        self.result = echo_topic(self.node, self.launcher, topic, self.count, self.json);
    }
}

/// Subscribes to a topic and calls `on_wake` with the subscriber after every wake-up (a
/// sample's notification, or `timeout`), until it returns false or Ctrl-C.
fn tap<T: WireSample>(
    node: &Node<ipc::Service>,
    launcher: u32,
    topic: Topic<T>,
    depth: usize,
    mut timeout: impl FnMut() -> Duration,
    mut on_wake: impl FnMut(&Subscriber<ipc::Service, T, ()>) -> bool,
) -> Result<(), String> {
    let sub = open_pubsub(node, topic)
        .map_err(|e| e.to_string())?
        .subscriber_builder()
        .buffer_size(depth)
        .create()
        .map_err(|e| format!("subscribing to {}: {e:?}", topic.name))?;
    let listener = open_event(node, topic.name)
        .map_err(|e| e.to_string())?
        .listener_builder()
        .create()
        .map_err(|e| format!("listening to {}: {e:?}", topic.name))?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| format!("{e:?}"))?;
    let _g = waitset
        .attach_notification(&listener)
        .map_err(|e| format!("{e:?}"))?;
    // Ends with the launch.
    let gone = PidFd::open(launcher);
    let _g2 = match &gone {
        Some(fd) => Some(
            waitset
                .attach_notification(fd)
                .map_err(|e| format!("{e:?}"))?,
        ),
        None => None,
    };
    loop {
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout())
            .map_err(|e| format!("{e:?}"))?;
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            return Ok(());
        }
        if gone
            .as_ref()
            .is_none_or(|fd| fd.wait_exited(Duration::ZERO))
        {
            eprintln!("the launch {launcher} has ended");
            return Ok(());
        }
        let _ = listener.try_wait(|_| {});
        if !on_wake(&sub) {
            return Ok(());
        }
    }
}

fn echo_topic<T: WireSample>(
    node: &Node<ipc::Service>,
    launcher: u32,
    topic: Topic<T>,
    count: Option<u64>,
    json: bool,
) -> Result<(), String> {
    let mut n = 0u64;
    tap(
        node,
        launcher,
        topic,
        64,
        || Duration::from_secs(1),
        |sub| {
            while let Ok(Some(s)) = sub.receive() {
                let v = decode(&*s);
                if json {
                    println!("{v}");
                } else {
                    println!("{}", human(&v));
                }
                n += 1;
                if count.is_some_and(|c| n >= c) {
                    return false;
                }
            }
            true
        },
    )
}

pub fn echo(
    topic: &str,
    launch: Option<u32>,
    count: Option<u64>,
    json: bool,
) -> Result<(), String> {
    if !topics::NAMES.contains(&topic) {
        return Err(unknown_topic(topic));
    }
    let l = pick_launch(launch)?;
    let node = node_in(&l)?;
    let mut e = Echo {
        node: &node,
        launcher: l.pid,
        count,
        json,
        result: Ok(()),
    };
    twip_interfaces::with_topic(topic, &mut e);
    e.result
}

/// Inter-sample periods of one source, from its publish stamps (so the figures are the
/// publisher's pacing, not this tool's wake-ups).
#[derive(Default)]
struct Periods {
    last_stamp: Option<u64>,
    periods_ns: Vec<u64>,
}

struct Hz<'a> {
    node: &'a Node<ipc::Service>,
    launcher: u32,
    window: Duration,
    reports: Option<u64>,
    json: bool,
    result: Result<(), String>,
}

impl TopicVisitor for Hz<'_> {
    fn visit<T: WireSample>(&mut self, topic: Topic<T>) {
        self.result = hz_topic(
            self.node,
            self.launcher,
            topic,
            self.window,
            self.reports,
            self.json,
        );
    }
}

fn hz_topic<T: WireSample>(
    node: &Node<ipc::Service>,
    launcher: u32,
    topic: Topic<T>,
    window: Duration,
    reports: Option<u64>,
    json: bool,
) -> Result<(), String> {
    let mut per_source: std::collections::BTreeMap<u32, Periods> = Default::default();
    let window_end = std::cell::Cell::new(monotonic_ns() + window.as_nanos() as u64);
    let mut printed = 0u64;
    let left = || Duration::from_nanos(window_end.get().saturating_sub(monotonic_ns()));
    tap(node, launcher, topic, 256, left, |sub| {
        while let Ok(Some(s)) = sub.receive() {
            let h = *WireSample::header(&*s);
            let p = per_source.entry(h.source).or_default();
            if let Some(last) = p.last_stamp
                && h.stamp_ns > last
            {
                p.periods_ns.push(h.stamp_ns - last);
            }
            p.last_stamp = Some(h.stamp_ns);
        }
        if monotonic_ns() < window_end.get() {
            return true;
        }
        window_end.set(monotonic_ns() + window.as_nanos() as u64);
        print_periods(topic.name, window, &mut per_source, json);
        printed += 1;
        reports.is_none_or(|r| printed < r)
    })
}

/// One report of `twip hz`: per source, rate and period percentiles over the window.
fn print_periods(
    topic: &str,
    window: Duration,
    per_source: &mut std::collections::BTreeMap<u32, Periods>,
    json: bool,
) {
    let mut rows = vec![];
    for (src, p) in per_source.iter_mut() {
        let mut v = std::mem::take(&mut p.periods_ns);
        if v.is_empty() {
            continue;
        }
        v.sort_unstable();
        let n = v.len() as f64;
        let mean = v.iter().sum::<u64>() as f64 / n;
        let sd = (v.iter().map(|x| (*x as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        let q = |f: f64| v[((n - 1.0) * f).round() as usize] as f64 * 1e-6;
        rows.push(serde_json::json!({
            "topic": topic,
            "source": source_name(*src),
            "rate_hz": 1e9 / mean,
            "samples": v.len(),
            "period_ms": { "mean": mean * 1e-6, "sd": sd * 1e-6, "min": q(0.0), "p50": q(0.5), "p99": q(0.99), "max": q(1.0) },
        }));
    }
    if rows.is_empty() && !json {
        println!(
            "{topic}: no samples in the last {:.1} s",
            window.as_secs_f64()
        );
    }
    for r in &rows {
        if json {
            println!("{r}");
        } else {
            let p = &r["period_ms"];
            println!(
                "{} from {}: {:.1} Hz over {} samples; period mean {:.3} ms sd {:.3} ms, min {:.3} p50 {:.3} p99 {:.3} max {:.3} ms",
                topic,
                r["source"].as_str().unwrap_or("?"),
                r["rate_hz"].as_f64().unwrap_or(0.0),
                r["samples"],
                p["mean"].as_f64().unwrap_or(0.0),
                p["sd"].as_f64().unwrap_or(0.0),
                p["min"].as_f64().unwrap_or(0.0),
                p["p50"].as_f64().unwrap_or(0.0),
                p["p99"].as_f64().unwrap_or(0.0),
                p["max"].as_f64().unwrap_or(0.0),
            );
        }
    }
}

pub fn hz(
    topic: &str,
    launch: Option<u32>,
    window_s: f64,
    reports: Option<u64>,
    json: bool,
) -> Result<(), String> {
    if !topics::NAMES.contains(&topic) {
        return Err(unknown_topic(topic));
    }
    if !(window_s.is_finite() && window_s > 0.0) {
        return Err(format!("--window must be > 0 s, got {window_s}"));
    }
    let l = pick_launch(launch)?;
    let node = node_in(&l)?;
    let mut h = Hz {
        node: &node,
        launcher: l.pid,
        window: secs(window_s),
        reports,
        json,
        result: Ok(()),
    };
    twip_interfaces::with_topic(topic, &mut h);
    h.result
}

// ---- twip topics ----

struct Topics<'a> {
    node: &'a Node<ipc::Service>,
    rows: Vec<Value>,
    error: Option<String>,
}

impl TopicVisitor for Topics<'_> {
    fn visit<T: WireSample>(&mut self, topic: Topic<T>) {
        match open_pubsub(self.node, topic) {
            Ok(f) => {
                use iceoryx2::service::port_factory::PortFactory;
                let d = f.dynamic_config();
                self.rows.push(serde_json::json!({
                    "topic": topic.name,
                    // SAFETY: the type name of our own payload type, a static string.
                    "type": unsafe { <T as ZeroCopySend>::type_name() },
                    "bytes": core::mem::size_of::<T>(),
                    "arbitrated": topic.id != 0,
                    "publishers": d.number_of_publishers(),
                    "subscribers": d.number_of_subscribers(),
                    "about": topic.about,
                }));
            }
            Err(e) => self.error = Some(e.to_string()),
        }
    }
}

/// Drains a subscription: (samples, distinct sources).
type Counter = Box<dyn FnMut() -> (u64, u32)>;

struct Rates<'a> {
    node: &'a Node<ipc::Service>,
    counters: Vec<(String, Counter)>,
}

impl TopicVisitor for Rates<'_> {
    fn visit<T: WireSample>(&mut self, topic: Topic<T>) {
        let Ok(f) = open_pubsub(self.node, topic) else {
            return;
        };
        let Ok(sub) = f.subscriber_builder().buffer_size(256).create() else {
            return;
        };
        self.counters.push((
            topic.name.into(),
            Box::new(move || {
                let (mut n, mut sources) = (0u64, std::collections::BTreeSet::new());
                while let Ok(Some(s)) = sub.receive() {
                    n += 1;
                    sources.insert(WireSample::header(&*s).source);
                }
                (n, sources.len() as u32)
            }),
        ));
    }
}

pub fn topics_cmd(launch: Option<u32>, window_s: f64, json: bool) -> Result<(), String> {
    let l = pick_launch(launch)?;
    let node = node_in(&l)?;
    let mut t = Topics {
        node: &node,
        rows: vec![],
        error: None,
    };
    twip_interfaces::for_each_topic(&mut t);
    if let Some(e) = t.error {
        return Err(e);
    }
    // Rates: count what arrives over a short window (the subscribers are this tool's own).
    let mut r = Rates {
        node: &node,
        counters: vec![],
    };
    twip_interfaces::for_each_topic(&mut r);
    // What the subscribers hold already arrived before the window: drained and not counted
    // (it read 1 017 Hz of a 1 kHz topic), and the rate is over the time between the first
    // and the last drain, not the nominal window.
    for (_, c) in r.counters.iter_mut() {
        c();
    }
    let start = Instant::now();
    let until = start + secs(window_s);
    let mut counts: Vec<(u64, u32)> = vec![(0, 0); r.counters.len()];
    let mut last = start;
    while last < until {
        std::thread::sleep(Duration::from_millis(20).min(until - last));
        for (i, (_, c)) in r.counters.iter_mut().enumerate() {
            let (n, s) = c();
            counts[i].0 += n;
            counts[i].1 = counts[i].1.max(s);
        }
        last = Instant::now();
    }
    let window_s = (last - start).as_secs_f64();
    for row in t.rows.iter_mut() {
        if let Some(i) = r
            .counters
            .iter()
            .position(|(n, _)| row["topic"] == n.as_str())
        {
            row["rate_hz"] = serde_json::json!(counts[i].0 as f64 / window_s);
            row["sources_seen"] = serde_json::json!(counts[i].1);
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&t.rows).expect("values serialise")
        );
        return Ok(());
    }
    println!("launch {}  {}", l.pid, l.launch_file);
    println!(
        "  {:<22} {:<22} {:>6} {:>5} {:>5} {:>9}  FROM → TO",
        "TOPIC", "TYPE", "BYTES", "PUBS", "SUBS", "RATE Hz"
    );
    for row in &t.rows {
        println!(
            "  {:<22} {:<22} {:>6} {:>5} {:>5} {:>9.1}  {}",
            row["topic"].as_str().unwrap_or("?"),
            row["type"].as_str().unwrap_or("?"),
            row["bytes"].to_string(),
            row["publishers"].to_string(),
            row["subscribers"].to_string(),
            row["rate_hz"].as_f64().unwrap_or(0.0),
            row["about"].as_str().unwrap_or("")
        );
    }
    println!(
        "  (rates over {window_s:.1} s, every publisher counted; port counts before this tool subscribed)"
    );
    Ok(())
}

/// Seconds as a Duration, saturating (a value validated upstream never needs it, and a panic
/// in the launcher would leave a launch without its summary).
fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(Duration::from_secs(u32::MAX as u64))
}

#[cfg(test)]
mod tests {
    use super::number;

    #[test]
    fn small_and_large_values_keep_their_digits() {
        assert_eq!(number(0.0), "+0.00000");
        assert_eq!(number(-0.01386), "-0.01386");
        assert_eq!(number(2.3e-6), "+2.3000e-6");
        assert_eq!(number(4.5e7), "+4.5000e7");
    }
}
