//! Looking into a running launch from outside, as `twip ps/topics/echo/hz/swap` do: which
//! launch, joining its iceoryx2 prefix, a topic's samples decoded (by its name, through the
//! one registry in `twip-interfaces`), the periods of its publishers, the table of its topics
//! and their rates, the launcher's own answers over the control service. Printing is the
//! CLI's.

use crate::stale::{self, LaunchInfo};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde_json::Value;
use std::time::{Duration, Instant};
use twip_components::runtime::{open_event, open_pubsub};
use twip_interfaces::{Header, Topic, TopicVisitor, WireSample, source_name, topics};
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

/// Joins a launch's iceoryx2 prefix as the node `twip-cli`.
pub fn join(launch: &LaunchInfo) -> Result<Node<ipc::Service>, String> {
    let cfg = iceoryx_config(&launch.prefix).map_err(|e| e.to_string())?;
    NodeBuilder::new()
        .name(&NodeName::new("twip-cli").map_err(|e| format!("{e:?}"))?)
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(|e| format!("joining the launch {}: {e:?}", launch.pid))
}

/// The error of a topic name that is none of the registry's.
pub fn unknown_topic(name: &str) -> String {
    format!(
        "unknown topic `{name}`; the topics are: {}",
        topics::NAMES.join(", ")
    )
}

/// A decoded sample: its header fields first, then the payload's, in physical units (the
/// units are in the field names).
pub fn decode<T: WireSample>(s: &T) -> Value {
    serde_json::to_value(s).expect("samples serialise")
}

/// Why a tap ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TapEnd {
    /// Its caller had what it wanted.
    Done,
    /// Ctrl-C.
    Interrupted,
    /// The launch it looked at ended.
    LaunchEnded,
}

/// Subscribes to a topic and calls `on_wake` with the subscriber after every wake-up (a
/// sample's notification, or `timeout`), until it returns false or Ctrl-C.
pub fn tap<T: WireSample>(
    node: &Node<ipc::Service>,
    launcher: u32,
    topic: Topic<T>,
    depth: usize,
    mut timeout: impl FnMut() -> Duration,
    mut on_wake: impl FnMut(&Subscriber<ipc::Service, T, ()>) -> bool,
) -> Result<TapEnd, String> {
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
            return Ok(TapEnd::Interrupted);
        }
        if gone
            .as_ref()
            .is_none_or(|fd| fd.wait_exited(Duration::ZERO))
        {
            return Ok(TapEnd::LaunchEnded);
        }
        let _ = listener.try_wait(|_| {});
        if !on_wake(&sub) {
            return Ok(TapEnd::Done);
        }
    }
}

/// What a tap hands its caller each wake-up: the samples since the last one, each its header
/// and its decoded form; false ends the tap.
pub type OnSamples<'a> = dyn FnMut(&[(Header, Value)]) -> bool + 'a;

/// Calls `on_wake` with every sample (header and decoded) of the topic `name` that arrived
/// since the last wake-up, until it returns false, Ctrl-C, or the launch ends.
pub fn tap_decoded(
    launch: &LaunchInfo,
    name: &str,
    depth: usize,
    timeout: &mut dyn FnMut() -> Duration,
    on_wake: &mut OnSamples<'_>,
) -> Result<TapEnd, String> {
    if !topics::NAMES.contains(&name) {
        return Err(unknown_topic(name));
    }
    let node = join(launch)?;
    let mut v = Decoded {
        node: &node,
        launcher: launch.pid,
        depth,
        timeout,
        on_wake,
        result: Ok(TapEnd::Done),
    };
    twip_interfaces::with_topic(name, &mut v);
    v.result
}

struct Decoded<'a> {
    node: &'a Node<ipc::Service>,
    launcher: u32,
    depth: usize,
    timeout: &'a mut dyn FnMut() -> Duration,
    on_wake: &'a mut OnSamples<'a>,
    result: Result<TapEnd, String>,
}

impl TopicVisitor for Decoded<'_> {
    fn visit<T: WireSample>(&mut self, topic: Topic<T>) {
        let mut batch = vec![];
        let (timeout, on_wake) = (&mut *self.timeout, &mut *self.on_wake);
        self.result = tap(
            self.node,
            self.launcher,
            topic,
            self.depth,
            timeout,
            |sub| {
                batch.clear();
                while let Ok(Some(s)) = sub.receive() {
                    batch.push((*WireSample::header(&*s), decode(&*s)));
                }
                on_wake(&batch)
            },
        );
    }
}

/// Inter-sample periods of one source, from its publish stamps (so the figures are the
/// publisher's pacing, not this tool's wake-ups).
#[derive(Debug, Default)]
pub struct Periods {
    last_stamp: Option<u64>,
    periods_ns: Vec<u64>,
}

impl Periods {
    /// Takes in a sample's publish stamp.
    pub fn add(&mut self, stamp_ns: u64) {
        if let Some(last) = self.last_stamp
            && stamp_ns > last
        {
            self.periods_ns.push(stamp_ns - last);
        }
        self.last_stamp = Some(stamp_ns);
    }
}

/// One window of `twip hz`: per source, its rate and period percentiles (ms) since the last
/// report, as JSON rows; the periods are then cleared.
pub fn period_report(
    topic: &str,
    per_source: &mut std::collections::BTreeMap<u32, Periods>,
) -> Vec<Value> {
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
    rows
}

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
                    "about": twip_interfaces::graph::describe_topic(topic.name),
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

/// Every topic of a launch: its type, size, ports and what it carries, and its rate (and the
/// sources seen) over `window_s`, counted by subscribers of this tool's own; with the window
/// really measured.
pub fn topic_table(launch: &LaunchInfo, window_s: f64) -> Result<(Vec<Value>, f64), String> {
    let node = join(launch)?;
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
    Ok((t.rows, window_s))
}

/// Seconds as a Duration, saturating (a value validated upstream never needs it, and a panic
/// in the launcher would leave a launch without its summary).
pub fn secs(s: f64) -> Duration {
    Duration::try_from_secs_f64(s.max(0.0)).unwrap_or(Duration::from_secs(u32::MAX as u64))
}
