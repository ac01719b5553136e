//! The runtime harness every component process shares: iceoryx2 node in the launch's prefix,
//! typed ports (each publish-subscribe service paired with an event service), the event-driven
//! stage loop with input deadlines, status reports, shutdown on SIGINT/SIGTERM, tracing.
//!
//! A role's node file holds only what that role does: it implements [`Stage`] (one triggering
//! input, one output) and calls [`run_stage`]. The transport stays behind [`Input`], [`Latest`]
//! and [`Output`], so a later issue can put sockets behind the same interface for comparison.

use crate::latency::{LatencyHistogram, LatencySummary};
use crate::plan::{Clock, Plan};
use crate::{Error, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use twip_interfaces::{ComponentStatus, FLAG_FINAL, Role, Topic, WireSample, limits, topics};

/// CLOCK_MONOTONIC now, ns (the clock of every `stamp_ns` and `origin_ns`; vDSO, no syscall).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// iceoryx2 configuration of one launch: all resources carry the launch's prefix.
pub fn iceoryx_config(prefix: &str) -> Result<Config> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| Error::Ipc(format!("invalid iceoryx2 prefix {prefix:?}: {e:?}")))?;
    Ok(cfg)
}

/// Quiet iceoryx2 unless asked (IOX2_LOG_LEVEL), and tracing to stderr (RUST_LOG, default
/// `warn` for everyone and `info` for twip).
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Error);
    let filter = tracing_subscriber_filter();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

fn tracing_subscriber_filter() -> tracing_subscriber::EnvFilter {
    tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,twip=info"))
}

fn ipc<E: std::fmt::Debug>(what: &str, name: &str) -> impl FnOnce(E) -> Error {
    let msg = format!("{what} `{name}`");
    move |e| Error::Ipc(format!("{msg}: {e:?}"))
}

/// A typed publisher plus the notifier of its paired event service.
pub struct Output<T: WireSample> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    seq: u64,
    source: u32,
    name: &'static str,
    /// Send failures (logged once each kind; counted).
    pub send_errors: u64,
}

impl<T: WireSample> Output<T> {
    /// Stamps (`seq`, `stamp_ns`, `source`), sends and notifies. Returns the stamp.
    pub fn publish(&mut self, sample: &mut T) -> u64 {
        self.seq += 1;
        let stamp = monotonic_ns();
        {
            let h = sample.header_mut();
            h.seq = self.seq;
            h.stamp_ns = stamp;
            h.source = self.source;
        }
        let sent = self
            .publisher
            .loan_uninit()
            .map(|s| s.write_payload(*sample))
            .map_err(|e| format!("{e:?}"))
            .and_then(|s| s.send().map_err(|e| format!("{e:?}")));
        if let Err(e) = sent {
            self.send_errors += 1;
            if self.send_errors == 1 {
                tracing::warn!("publishing on `{}` failed: {e}", self.name);
            }
        }
        if let Err(e) = self.notifier.notify() {
            self.send_errors += 1;
            if self.send_errors == 1 {
                tracing::warn!("notifying `{}` failed: {e:?}", self.name);
            }
        }
        stamp
    }
}

/// Counts lost samples from the `seq` of up to 8 sources, without allocating.
#[derive(Debug, Default, Clone)]
struct SeqTracker {
    last: [(u32, u64); 8],
    used: usize,
    gaps: u64,
}

impl SeqTracker {
    fn observe(&mut self, source: u32, seq: u64) {
        for entry in &mut self.last[..self.used] {
            if entry.0 == source {
                if seq > entry.1 + 1 {
                    self.gaps += seq - entry.1 - 1;
                }
                entry.1 = seq;
                return;
            }
        }
        if self.used < self.last.len() {
            self.last[self.used] = (source, seq);
            self.used += 1;
        }
    }
}

/// The receiving half of a subscription: drains samples in order and counts `seq` gaps.
pub struct Receiver<T: WireSample> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    seq: SeqTracker,
    name: &'static str,
    pub receive_errors: u64,
}

impl<T: WireSample> Receiver<T> {
    fn new(subscriber: Subscriber<ipc::Service, T, ()>, name: &'static str) -> Self {
        Receiver {
            subscriber,
            seq: SeqTracker::default(),
            name,
            receive_errors: 0,
        }
    }

    /// Next queued sample, copied out of shared memory (samples are small and fixed-size).
    pub fn try_next(&mut self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let s: T = *sample;
                self.seq.observe(s.header().source, s.header().seq);
                Some(s)
            }
            Ok(None) => None,
            Err(e) => {
                self.receive_errors += 1;
                if self.receive_errors == 1 {
                    tracing::warn!("receiving on `{}` failed: {e:?}", self.name);
                }
                None
            }
        }
    }

    /// Hands every queued sample, in order, to `f`.
    pub fn drain(&mut self, mut f: impl FnMut(&T)) -> usize {
        let mut n = 0;
        while let Some(s) = self.try_next() {
            n += 1;
            f(&s);
        }
        n
    }

    pub fn seq_gaps(&self) -> u64 {
        self.seq.gaps
    }
}

/// A subscription plus the listener of its paired event service, which can be attached to a
/// WaitSet (iceoryx2 subscribers cannot be waited on directly).
pub struct Input<T: WireSample> {
    pub listener: Listener<ipc::Service>,
    pub rx: Receiver<T>,
}

/// Clears the listener's pending wake-ups (they only say "something arrived").
pub fn clear_wakeups(listener: &Listener<ipc::Service>) {
    let _ = listener.try_wait(|_| {});
}

/// A subscriber read for its newest value only, without waking on it (a side input).
pub struct Latest<T: WireSample> {
    rx: Receiver<T>,
    value: Option<T>,
}

impl<T: WireSample> Latest<T> {
    /// Drains the queue and returns the newest sample.
    pub fn update(&mut self) -> Option<&T> {
        while let Some(s) = self.rx.try_next() {
            self.value = Some(s);
        }
        self.value.as_ref()
    }

    /// Drains the queue up to the sample of `cycle` (later samples stay queued), returning
    /// it if present.
    pub fn for_cycle(&mut self, cycle: u64) -> Option<&T> {
        let reached = |v: &Option<T>| v.as_ref().is_some_and(|v| v.header().cycle >= cycle);
        while !reached(&self.value) {
            match self.rx.try_next() {
                Some(s) => self.value = Some(s),
                None => break,
            }
        }
        self.value.as_ref().filter(|v| v.header().cycle == cycle)
    }

    pub fn seq_gaps(&self) -> u64 {
        self.rx.seq_gaps()
    }
}

/// One component process: its node inside the launch's prefix, its plan and its status port.
pub struct Context {
    pub plan: Plan,
    pub role: Role,
    pub node: Node<ipc::Service>,
    pub source: u32,
    status: Output<ComponentStatus>,
    lifecycle: Notifier<ipc::Service>,
}

impl Context {
    pub fn new(plan: Plan, role: Role) -> Result<Context> {
        let cfg = iceoryx_config(&plan.prefix)?;
        let node_name = format!("twip-{}", role.name());
        let node = NodeBuilder::new()
            .name(&NodeName::new(&node_name).map_err(ipc("node name", &node_name))?)
            .config(&cfg)
            .create::<ipc::Service>()
            .map_err(ipc("creating node", &node_name))?;
        let source = role.source_id(0);
        let status = make_output(&node, topics::STATUS, source)?;
        let lifecycle = open_event(&node, topics::LIFECYCLE_EVENT)?
            .notifier_builder()
            .create()
            .map_err(ipc("creating notifier", topics::LIFECYCLE_EVENT))?;
        Ok(Context {
            plan,
            role,
            node,
            source,
            status,
            lifecycle,
        })
    }

    pub fn publisher<T: WireSample>(&self, topic: Topic<T>) -> Result<Output<T>> {
        make_output(&self.node, topic, self.source)
    }

    pub fn subscriber<T: WireSample>(&self, topic: Topic<T>) -> Result<Input<T>> {
        self.subscriber_with_buffer(topic, limits::SUBSCRIBER_BUFFER)
    }

    pub fn subscriber_with_buffer<T: WireSample>(
        &self,
        topic: Topic<T>,
        depth: usize,
    ) -> Result<Input<T>> {
        let subscriber = open_pubsub(&self.node, topic)?
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(ipc("creating subscriber", topic.name))?;
        let listener = open_event(&self.node, topic.name)?
            .listener_builder()
            .create()
            .map_err(ipc("creating listener", topic.name))?;
        Ok(Input {
            listener,
            rx: Receiver::new(subscriber, topic.name),
        })
    }

    pub fn latest<T: WireSample>(&self, topic: Topic<T>) -> Result<Latest<T>> {
        self.latest_with_buffer(topic, limits::SUBSCRIBER_BUFFER)
    }

    /// A side input with the deepest buffer the services allow, for a consumer (the
    /// recorder) that may fall behind the loop for a while without losing a cycle.
    pub fn latest_deep<T: WireSample>(&self, topic: Topic<T>) -> Result<Latest<T>> {
        self.latest_with_buffer(topic, limits::SUBSCRIBER_MAX_BUFFER)
    }

    fn latest_with_buffer<T: WireSample>(
        &self,
        topic: Topic<T>,
        depth: usize,
    ) -> Result<Latest<T>> {
        let subscriber = open_pubsub(&self.node, topic)?
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(ipc("creating subscriber", topic.name))?;
        Ok(Latest {
            rx: Receiver::new(subscriber, topic.name),
            value: None,
        })
    }

    /// Tells the launcher that every port of this component is open.
    pub fn ready(&self) -> Result<()> {
        self.lifecycle
            .notify_with_custom_event_id(EventId::new(self.role as usize))
            .map_err(ipc("notifying", topics::LIFECYCLE_EVENT))?;
        Ok(())
    }

    pub fn publish_status(&mut self, status: &mut ComponentStatus) {
        status.role = self.role as u32;
        status.pid = std::process::id();
        self.status.publish(status);
    }

    /// How long an input may be missing before it counts as a missed deadline. In lockstep
    /// simulated time stands still while an input is missing, so the deadline only detects a
    /// stalled pipeline (and is logged, not acted on).
    pub fn input_deadline(&self, periods: u32) -> Duration {
        match self.plan.clock() {
            Clock::Realtime => Duration::from_nanos(self.plan.period_ns() * periods as u64),
            Clock::Lockstep => LOCKSTEP_STALL,
        }
    }

    pub fn waitset(&self) -> Result<WaitSet<ipc::Service>> {
        WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| Error::Ipc(format!("creating waitset: {e:?}")))
    }
}

/// In lockstep, an input missing for this long means the pipeline has stalled.
pub const LOCKSTEP_STALL: Duration = Duration::from_secs(2);
/// Period of the status reports to the launcher.
pub const STATUS_PERIOD: Duration = Duration::from_millis(100);

/// Opens (or creates) a topic's publish-subscribe service with the limits every process
/// agrees on.
pub fn open_pubsub<T: WireSample>(
    node: &Node<ipc::Service>,
    topic: Topic<T>,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>> {
    let name = ServiceName::new(topic.name).map_err(ipc("service name", topic.name))?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .max_publishers(limits::MAX_PUBLISHERS)
        .max_subscribers(limits::MAX_SUBSCRIBERS)
        .max_nodes(limits::MAX_NODES)
        .subscriber_max_buffer_size(limits::SUBSCRIBER_MAX_BUFFER)
        .history_size(0)
        .open_or_create()
        .map_err(ipc("opening service", topic.name))
}

/// Opens (or creates) an event service with the limits every process agrees on.
pub fn open_event(
    node: &Node<ipc::Service>,
    name: &'static str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    let sname = ServiceName::new(name).map_err(ipc("service name", name))?;
    node.service_builder(&sname)
        .event()
        .max_notifiers(limits::MAX_NOTIFIERS)
        .max_listeners(limits::MAX_LISTENERS)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(ipc("opening event service", name))
}

fn make_output<T: WireSample>(
    node: &Node<ipc::Service>,
    topic: Topic<T>,
    source: u32,
) -> Result<Output<T>> {
    let publisher = open_pubsub(node, topic)?
        .publisher_builder()
        .create()
        .map_err(ipc("creating publisher", topic.name))?;
    let notifier = open_event(node, topic.name)?
        .notifier_builder()
        .create()
        .map_err(ipc("creating notifier", topic.name))?;
    Ok(Output {
        publisher,
        notifier,
        seq: 0,
        source,
        name: topic.name,
        send_errors: 0,
    })
}

/// What a stage wants done with the output sample it filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Emit {
    Publish,
    Skip,
}

/// One role's logic in the loop: wakes on each sample of `In`, fills an `Out`.
/// Lineage (`cycle`, `origin_ns`) is copied from input to output by the harness.
pub trait Stage {
    type In: WireSample;
    type Out: WireSample;
    /// True for the stage that takes the sensor reading: its outputs' `origin_ns` is the
    /// time it received the input, not the input's own origin.
    const ORIGINATES: bool = false;
    /// Input deadline in control periods (realtime): a missing input is counted, and
    /// `on_deadline` runs.
    const DEADLINE_PERIODS: u32 = 2;
    /// Depth of the triggering input's queue.
    const INPUT_BUFFER: usize = limits::SUBSCRIBER_BUFFER;

    fn process(&mut self, input: &Self::In, out: &mut Self::Out) -> Emit;
    /// The input missed its deadline (realtime only; in lockstep time stands still).
    fn on_deadline(&mut self, _out: &mut Self::Out) -> Emit {
        Emit::Skip
    }
    /// The component is stopping; a last sample may be sent (motor output: 0 V).
    fn on_stop(&mut self, _out: &mut Self::Out) -> Emit {
        Emit::Skip
    }
    /// Role-specific fields of the periodic status.
    fn status(&self, _s: &mut ComponentStatus) {}
    /// Role-specific fields of the final report.
    fn report(&self, _r: &mut FinalReport) {}
    /// Inputs rejected as faulty so far.
    fn faults(&self) -> u64 {
        0
    }
    /// Input gaps of side inputs (added to the trigger input's).
    fn side_gaps(&self) -> u64 {
        0
    }
    /// Deadline override (e.g. the motor watchdog's configurable period count).
    fn deadline_periods(&self) -> u32 {
        Self::DEADLINE_PERIODS
    }
}

/// Printed by every component on stdout at exit, as one line `TWIP_FINAL {json}`: the
/// launcher's summary is built from these (a sample sent just before a publisher's process
/// exits is not reliably received, so the final word goes through the pipe).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FinalReport {
    pub role: String,
    pub pid: u32,
    pub cycles: u64,
    pub missed_deadlines: u64,
    pub seq_gaps: u64,
    pub faults: u64,
    /// Latency of this component's outputs since the sensor reading.
    pub latency: LatencySummary,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantReport>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_abs_torque_nm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disarm_events: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub watchdog_trips: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded_rows: Option<u64>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    pub steps: u64,
    pub sim_time_s: f64,
    pub max_abs_tilt_rad: f64,
    pub rms_tilt_rad: f64,
    pub max_abs_motor_torque_nm: f64,
    /// Steps whose motor command was not the one of that cycle (realtime: late; lockstep:
    /// never).
    pub late_commands: u64,
    /// Realtime steps that started more than a period late.
    pub overruns: u64,
    /// The slowest recovery: time after the end of a push until |θ2| stayed inside the settle
    /// band, s; none if a push never settled (or there was no push).
    pub settle_time_s: Option<f64>,
    /// Largest |θ2| after any push began, rad.
    pub max_abs_tilt_after_push_rad: Option<f64>,
    /// Every push that has ended, in time order.
    pub pushes: Vec<PushRecovery>,
    /// FNV-1a over the bits of every state: equal digests, identical trajectories.
    pub trajectory_digest: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PushRecovery {
    pub at_s: f64,
    /// Largest |θ2| from the push's start until the next push, rad.
    pub max_abs_tilt_rad: f64,
    /// Time after the push ended until |θ2| stayed inside the settle band, s.
    pub settle_time_s: Option<f64>,
}

pub const FINAL_PREFIX: &str = "TWIP_FINAL ";

pub fn print_final(report: &FinalReport) {
    use std::io::Write;
    let line = serde_json::to_string(report).expect("a report always serialises");
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{FINAL_PREFIX}{line}");
    let _ = out.flush();
}

fn status_template(role: Role) -> ComponentStatus {
    ComponentStatus {
        role: role as u32,
        sim_time_s: f64::NAN,
        tilt_rad: f64::NAN,
        torque_nm: f64::NAN,
        ..Default::default()
    }
}

/// Runs a stage until SIGINT/SIGTERM: wake on input (or its deadline, or the status tick),
/// process every received sample, publish, report.
pub fn run_stage<S: Stage>(
    mut ctx: Context,
    input_topic: Topic<S::In>,
    output_topic: Option<Topic<S::Out>>,
    mut stage: S,
) -> Result<()> {
    let Input { listener, mut rx } = ctx.subscriber_with_buffer(input_topic, S::INPUT_BUFFER)?;
    // A sink (the recorder) publishes nothing.
    let mut output = output_topic.map(|t| ctx.publisher(t)).transpose()?;
    let clock = ctx.plan.clock();
    let deadline = ctx.input_deadline(stage.deadline_periods());
    let waitset = ctx.waitset()?;
    let input_guard = waitset
        .attach_deadline(&listener, deadline)
        .map_err(|e| Error::Ipc(format!("attaching {}: {e:?}", input_topic.name)))?;
    let tick = waitset
        .attach_interval(STATUS_PERIOD)
        .map_err(|e| Error::Ipc(format!("attaching status interval: {e:?}")))?;
    ctx.ready()?;

    let mut total = LatencyHistogram::new();
    let mut window = LatencyHistogram::new();
    let mut cycles = 0u64;
    let mut missed = 0u64;
    let mut stalled = false;
    let mut last_cycle = 0u64;
    // Set once an input carried FLAG_FINAL: the run is over upstream, so a missing input is
    // no longer a missed deadline.
    let mut upstream_done = false;
    let role = ctx.role;

    let emit = |out: &mut S::Out,
                output: &mut Option<Output<S::Out>>,
                total: &mut LatencyHistogram,
                window: &mut LatencyHistogram| {
        let Some(output) = output.as_mut() else {
            return;
        };
        let stamp = output.publish(out);
        let origin = out.header().origin_ns;
        if origin != 0 && stamp >= origin {
            total.record(stamp - origin);
            window.record(stamp - origin);
        }
    };

    let result = waitset.wait_and_process(|id| {
        if id.has_event_from(&input_guard) {
            stalled = false;
            clear_wakeups(&listener);
            rx.drain(|sample| {
                cycles += 1;
                last_cycle = sample.header().cycle;
                let mut out = S::Out::default();
                {
                    let (h_in, h_out) = (sample.header(), out.header_mut());
                    h_out.cycle = h_in.cycle;
                    h_out.flags |= h_in.flags & FLAG_FINAL;
                    upstream_done |= h_in.flags & FLAG_FINAL != 0;
                    h_out.origin_ns = if S::ORIGINATES {
                        monotonic_ns()
                    } else {
                        h_in.origin_ns
                    };
                }
                if stage.process(sample, &mut out) == Emit::Publish {
                    emit(&mut out, &mut output, &mut total, &mut window);
                }
            });
        } else if id.has_missed_deadline(&input_guard) && !upstream_done {
            match clock {
                Clock::Realtime => {
                    if cycles > 0 {
                        missed += 1;
                    }
                    // Belongs to the last cycle seen; no sensor reading behind it (origin 0).
                    let mut out = S::Out::default();
                    out.header_mut().cycle = last_cycle;
                    if stage.on_deadline(&mut out) == Emit::Publish {
                        emit(&mut out, &mut output, &mut total, &mut window);
                    }
                }
                Clock::Lockstep => {
                    if cycles > 0 && !stalled {
                        stalled = true;
                        tracing::warn!(
                            "{}: no `{}` for {:?}: is the pipeline stalled?",
                            role.name(),
                            input_topic.name,
                            deadline
                        );
                    }
                }
            }
        } else if id.has_event_from(&tick) {
            let mut s = status_template(role);
            s.cycles = cycles;
            s.missed_deadlines = missed;
            s.seq_gaps = rx.seq_gaps() + stage.side_gaps();
            s.faults = stage.faults();
            s.latency_p50_ns = window.quantile(0.5);
            s.latency_p99_ns = window.quantile(0.99);
            s.latency_max_ns = window.quantile(1.0);
            window.clear();
            stage.status(&mut s);
            ctx.publish_status(&mut s);
        }
        CallbackProgression::Continue
    });
    drop(input_guard);
    drop(tick);
    if let Err(e) = result {
        tracing::error!("{}: waiting for input failed: {e:?}", role.name());
    }

    let mut out = S::Out::default();
    if stage.on_stop(&mut out) == Emit::Publish
        && let Some(output) = output.as_mut()
    {
        out.header_mut().flags |= FLAG_FINAL;
        output.publish(&mut out);
    }
    let mut report = FinalReport {
        role: role.name().to_string(),
        pid: std::process::id(),
        cycles,
        missed_deadlines: missed,
        seq_gaps: rx.seq_gaps() + stage.side_gaps(),
        faults: stage.faults(),
        latency: total.summary(),
        ..Default::default()
    };
    stage.report(&mut report);
    print_final(&report);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_tracker_counts_gaps_per_source() {
        let mut t = SeqTracker::default();
        for s in [1, 2, 3, 5, 9] {
            t.observe(7, s);
        }
        assert_eq!(t.gaps, 1 + 3);
        t.observe(8, 1);
        t.observe(8, 2);
        assert_eq!(t.gaps, 4);
    }

    #[test]
    fn config_carries_the_launch_prefix() {
        let cfg = iceoryx_config("twip_123_").unwrap();
        assert_eq!(cfg.global.prefix.as_bytes(), b"twip_123_");
        assert!(iceoryx_config("bad/prefix").is_err());
    }
}
