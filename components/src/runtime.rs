//! The runtime harness every component shares: iceoryx2 node in the launch's prefix, typed
//! ports (each publish-subscribe service paired with an event service), arbitration of every
//! consumed topic, the event-driven stage loop with input deadlines, status reports, shutdown
//! on SIGINT/SIGTERM or a stop event, tracing.
//!
//! A role's node file holds only what that role does: it implements [`Stage`] (one triggering
//! input, one output) and calls [`run_stage`]. The harness is generic over the iceoryx2 service
//! type: processes use `ipc::Service`; the unit tests below run whole stages in one process
//! over `local::Service`.
//!
//! Arbitration: the launcher writes, per topic, which source consumers act on
//! ([`ActiveSource`] on the blackboard [`topics::ARBITRATION`]). Every receiver here judges each
//! sample by its header's `source` and `cycle`: the active source's samples are taken; those of
//! the other party of a swap (the replaced instance, or its replacement warming up) are
//! dropped; anything else is an intruder, dropped and counted by source, so that a component
//! started by hand can never co-drive the motors.

use crate::plan::{Clock, Plan};
use crate::{Error, Result};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::Service as IoxService;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use twip_interfaces::{
    ARBITRATED_TOPICS, ActiveSource, ComponentStatus, EVENT_ID_MAX, FLAG_FINAL, FLAG_STANDBY,
    GATE_KEY, Header, Role, Topic, Verdict, WireSample, limits, output_topic_id, source_name,
    topics,
};
use twip_rt::clock::{PeriodicSchedule, monotonic_ns, process_cpu_s};
use twip_rt::latency::{LatencyHistogram, LatencySummary};
use twip_rt::resources::{iceoryx_config, launcher_of};
use twip_rt::waiter::{FdWaiter, PidFd, Wake, spin_for_input};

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
pub struct Output<S: IoxService, T: WireSample> {
    publisher: Publisher<S, T, ()>,
    notifier: Notifier<S>,
    seq: u64,
    source: u32,
    name: &'static str,
    /// Send failures (logged once each kind; counted).
    pub send_errors: u64,
}

impl<S: IoxService, T: WireSample> Output<S, T> {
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

/// Counts lost samples from the `seq` of up to 8 sources at a time (the oldest is forgotten
/// when a ninth appears, as after many restarts), without allocating.
#[derive(Debug, Default, Clone)]
struct SeqTracker {
    last: [(u32, u64); 8],
    used: usize,
    next_evict: usize,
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
        } else {
            self.last[self.next_evict] = (source, seq);
            self.next_evict = (self.next_evict + 1) % self.last.len();
        }
    }
}

/// How one input fared: lost samples, and what arbitration dropped.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct InputStats {
    pub seq_gaps: u64,
    /// Samples of the other party of a swap (the replaced instance after the switch, its
    /// replacement before it): dropped silently.
    pub superseded: u64,
    /// Samples of sources nobody made active.
    pub intruder_samples: u64,
    /// Up to 4 intruding sources and their sample counts.
    pub intruders: [(u32, u64); 4],
    pub last_intruder: u32,
}

impl InputStats {
    fn add_intruder(&mut self, source: u32) {
        self.add_intruders(source, 1);
    }

    fn add_intruders(&mut self, source: u32, n: u64) {
        self.intruder_samples += n;
        self.last_intruder = source;
        // Past four distinct intruders only the total grows.
        if let Some(slot) = self
            .intruders
            .iter_mut()
            .find(|s| s.0 == source || s.1 == 0)
        {
            *slot = (source, slot.1 + n);
        }
    }

    /// Adds another input's figures to these.
    pub fn merge(&mut self, other: &InputStats) {
        self.seq_gaps += other.seq_gaps;
        self.superseded += other.superseded;
        let last = self.last_intruder;
        for &(source, n) in other.intruders.iter().filter(|s| s.1 > 0) {
            self.add_intruders(source, n);
        }
        self.last_intruder = if other.last_intruder != 0 {
            other.last_intruder
        } else {
            last
        };
    }
}

/// The consumer's side of one topic's arbitration.
pub struct Arbiter<S: IoxService> {
    entry: Option<EntryHandle<S, u32, ActiveSource>>,
}

impl<S: IoxService> Arbiter<S> {
    /// Every source counts (the status topic).
    pub fn open() -> Self {
        Arbiter { entry: None }
    }

    pub fn judge(&self, h: &Header) -> Verdict {
        match &self.entry {
            Some(e) => e.get().judge(h.source, h.cycle),
            None => Verdict::Accept,
        }
    }

    pub fn current(&self) -> Option<ActiveSource> {
        self.entry.as_ref().map(|e| *e.get())
    }
}

/// The receiving half of a subscription: hands out the samples of the active source in order,
/// counts `seq` gaps and what arbitration dropped.
pub struct Receiver<S: IoxService, T: WireSample> {
    subscriber: Subscriber<S, T, ()>,
    arbiter: Arbiter<S>,
    seq: SeqTracker,
    stats: InputStats,
    name: &'static str,
    pub receive_errors: u64,
}

impl<S: IoxService, T: WireSample> Receiver<S, T> {
    fn new(subscriber: Subscriber<S, T, ()>, arbiter: Arbiter<S>, name: &'static str) -> Self {
        Receiver {
            subscriber,
            arbiter,
            seq: SeqTracker::default(),
            stats: InputStats::default(),
            name,
            receive_errors: 0,
        }
    }

    /// Next queued sample of the active source, copied out of shared memory (samples are small
    /// and fixed-size); other sources' samples on the way are dropped and counted.
    /// Whether a sample is waiting (shared memory only, no syscall).
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    pub fn try_next(&mut self) -> Option<T> {
        loop {
            let s: T = match self.subscriber.receive() {
                Ok(Some(sample)) => *sample,
                Ok(None) => return None,
                Err(e) => {
                    self.receive_errors += 1;
                    if self.receive_errors == 1 {
                        tracing::warn!("receiving on `{}` failed: {e:?}", self.name);
                    }
                    return None;
                }
            };
            let h = *s.header();
            match self.arbiter.judge(&h) {
                Verdict::Accept => {
                    self.seq.observe(h.source, h.seq);
                    return Some(s);
                }
                Verdict::Superseded => {
                    // Not a loss to count: a standby or retiring instance is waited for by
                    // nobody and may fall behind and burst (its queue then overflows).
                    self.stats.superseded += 1;
                }
                Verdict::Intruder => {
                    if self.stats.intruder_samples == 0 {
                        tracing::warn!(
                            "`{}`: ignoring samples of {} (nobody made it active: started by hand?)",
                            self.name,
                            source_name(h.source)
                        );
                    }
                    self.stats.add_intruder(h.source);
                }
            }
        }
    }

    /// Hands every queued sample of the active source, in order, to `f`.
    pub fn drain(&mut self, mut f: impl FnMut(&T)) -> usize {
        let mut n = 0;
        while let Some(s) = self.try_next() {
            n += 1;
            f(&s);
        }
        n
    }

    pub fn stats(&self) -> InputStats {
        InputStats {
            seq_gaps: self.seq.gaps,
            ..self.stats
        }
    }

    pub fn seq_gaps(&self) -> u64 {
        self.seq.gaps
    }
}

/// A subscription plus the listener of its paired event service, which can be waited on
/// ([`FdWaiter`]; iceoryx2 subscribers cannot be waited on directly).
pub struct Input<S: IoxService, T: WireSample> {
    pub listener: Listener<S>,
    pub rx: Receiver<S, T>,
}

/// Clears the listener's pending wake-ups (they only say "something arrived").
pub fn clear_wakeups<S: IoxService>(listener: &Listener<S>) {
    let _ = listener.try_wait(|_| {});
}

/// A subscriber read for its newest value only, without waking on it (a side input).
pub struct Latest<S: IoxService, T: WireSample> {
    rx: Receiver<S, T>,
    value: Option<T>,
    /// Lockstep: the listener of its event, to wait for the sample of a given cycle.
    listener: Option<Listener<S>>,
}

impl<S: IoxService, T: WireSample> Latest<S, T> {
    /// Drains the queue and returns the newest sample of the active source.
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

    /// Lockstep: the sample of `cycle`, waiting up to `timeout` for it. The sample a stage
    /// needs was published before the stage's own input, but delivery to several subscribers
    /// is one after the other: a publisher preempted between two deliveries would leave this
    /// queue behind the trigger, and "the newest" would be the previous cycle's, a different
    /// trajectory on a loaded machine. None if it does not come (its publisher died).
    pub fn for_cycle_waiting(&mut self, cycle: u64, timeout: Duration) -> Option<&T> {
        let until = std::time::Instant::now() + timeout;
        loop {
            if self.for_cycle(cycle).is_some()
                || self
                    .value
                    .as_ref()
                    .is_some_and(|v| v.header().cycle > cycle)
            {
                break;
            }
            let Some(l) = &self.listener else { break };
            let left = until.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                break;
            }
            let _ = l.timed_wait(|_| {}, left);
        }
        self.value.as_ref().filter(|v| v.header().cycle == cycle)
    }

    pub fn stats(&self) -> InputStats {
        self.rx.stats()
    }
}

/// How long a lockstep stage waits for a side input's sample of the cycle it needs.
pub const LOCKSTEP_SIDE_WAIT: Duration = Duration::from_millis(200);

/// One component instance: its node inside the launch's prefix, its plan, its identity and
/// its status, lifecycle and stop ports.
pub struct Context<S: IoxService = ipc::Service> {
    pub plan: Plan,
    pub role: Role,
    pub instance: u32,
    /// `role.source_id(instance)`: stamped on every sample this instance publishes.
    pub source: u32,
    pub node: Node<S>,
    status: Output<S, ComponentStatus>,
    lifecycle: Notifier<S>,
    board: Reader<S, u32>,
    stop: Option<StopPort<S>>,
    /// The launcher's process: every component ends with its launch, even one whose parent
    /// is not the launcher (behind a wrapper script, or started by hand).
    launcher: Option<PidFd>,
}

/// The listener of stop requests (`topics::STOP_EVENT`, `EventId(source id)`), to wait on.
pub struct StopPort<S: IoxService> {
    pub listener: Listener<S>,
    source: u32,
}

impl<S: IoxService> StopPort<S> {
    /// Drains the listener: true if this instance was asked to stop.
    pub fn requested(&self) -> bool {
        let mut me = false;
        let _ = self
            .listener
            .try_wait(|a| me |= a.id.as_value() == self.source as usize);
        me
    }
}

impl<S: IoxService> Context<S> {
    /// Opens the node `twip-ROLE-INSTANCE` in the plan's prefix and the launch's arbitration
    /// board (the launcher creates it before it starts anything).
    pub fn new(plan: Plan, role: Role, instance: u32) -> Result<Self> {
        if instance > twip_interfaces::MAX_INSTANCE {
            return Err(Error::Config(format!(
                "instance {instance} of {} is out of range (0…{})",
                role.name(),
                twip_interfaces::MAX_INSTANCE
            )));
        }
        let cfg = iceoryx_config(&plan.prefix).map_err(Error::Ipc)?;
        let node_name = node_name(role, instance);
        // Two processes with one identity would both be accepted as the active source.
        let mut twin = None;
        let _ = Node::<S>::list(&cfg, |state| {
            if let NodeState::Alive(view) = &state
                && let Some(d) = view.details()
                && d.name().as_str() == node_name
            {
                twin = Some(d.process_id().value());
            }
            CallbackProgression::Continue
        });
        if let Some(pid) = twin {
            return Err(Error::Config(format!(
                "{} already runs in this launch (PID {pid}); a component started by hand \
                 takes an unmanaged number (leave out --instance), and `twip swap` replaces a \
                 running one",
                source_name(role.source_id(instance))
            )));
        }
        let node = NodeBuilder::new()
            .name(&NodeName::new(&node_name).map_err(ipc("node name", &node_name))?)
            .config(&cfg)
            .create::<S>()
            .map_err(ipc("creating node", &node_name))?;
        let source = role.source_id(instance);
        let status = make_output(&node, topics::STATUS, source)?;
        let lifecycle = open_event(&node, topics::LIFECYCLE_EVENT)?
            .notifier_builder()
            .create()
            .map_err(ipc("creating notifier", topics::LIFECYCLE_EVENT))?;
        let stop = open_event(&node, topics::STOP_EVENT)?
            .listener_builder()
            .create()
            .map_err(ipc("creating listener", topics::STOP_EVENT))?;
        let board = open_board_reader(&node, &plan.prefix)?;
        let launcher = launcher_of(&plan.prefix).and_then(PidFd::open);
        Ok(Context {
            plan,
            role,
            instance,
            source,
            node,
            status,
            lifecycle,
            board,
            stop: Some(StopPort {
                listener: stop,
                source,
            }),
            launcher,
        })
    }

    pub fn publisher<T: WireSample>(&self, topic: Topic<T>) -> Result<Output<S, T>> {
        make_output(&self.node, topic, self.source)
    }

    /// The consumer's view of a topic's arbitration (topic id 0: every source counts).
    pub fn arbiter(&self, topic_id: u32) -> Result<Arbiter<S>> {
        if topic_id == 0 {
            return Ok(Arbiter::open());
        }
        let entry = self.board.entry::<ActiveSource>(&topic_id).map_err(ipc(
            "reading the arbitration of topic",
            &topic_id.to_string(),
        ))?;
        Ok(Arbiter { entry: Some(entry) })
    }

    pub fn subscriber<T: WireSample>(&self, topic: Topic<T>) -> Result<Input<S, T>> {
        self.subscriber_with_buffer(topic, limits::SUBSCRIBER_BUFFER)
    }

    pub fn subscriber_with_buffer<T: WireSample>(
        &self,
        topic: Topic<T>,
        depth: usize,
    ) -> Result<Input<S, T>> {
        let rx = self.receiver(topic, depth)?;
        let listener = open_event(&self.node, topic.name)?
            .listener_builder()
            .create()
            .map_err(ipc("creating listener", topic.name))?;
        Ok(Input { listener, rx })
    }

    fn receiver<T: WireSample>(&self, topic: Topic<T>, depth: usize) -> Result<Receiver<S, T>> {
        let subscriber = open_pubsub(&self.node, topic)?
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(ipc("creating subscriber", topic.name))?;
        Ok(Receiver::new(
            subscriber,
            self.arbiter(topic.id)?,
            topic.name,
        ))
    }

    pub fn latest<T: WireSample>(&self, topic: Topic<T>) -> Result<Latest<S, T>> {
        self.latest_with_buffer(topic, limits::SUBSCRIBER_BUFFER)
    }

    /// A side input with the deepest buffer the services allow, for a consumer (the
    /// recorder) that may fall behind the loop for a while without losing a cycle.
    pub fn latest_deep<T: WireSample>(&self, topic: Topic<T>) -> Result<Latest<S, T>> {
        self.latest_with_buffer(topic, limits::SUBSCRIBER_MAX_BUFFER)
    }

    fn latest_with_buffer<T: WireSample>(
        &self,
        topic: Topic<T>,
        depth: usize,
    ) -> Result<Latest<S, T>> {
        // Lockstep waits for a side input's sample of the cycle it needs; realtime takes the
        // newest and never waits (and a listener costs every notify of the topic a syscall).
        let listener = match self.plan.clock() {
            Clock::Lockstep => Some(
                open_event(&self.node, topic.name)?
                    .listener_builder()
                    .create()
                    .map_err(ipc("creating listener", topic.name))?,
            ),
            Clock::Realtime => None,
        };
        Ok(Latest {
            rx: self.receiver(topic, depth)?,
            value: None,
            listener,
        })
    }

    /// Tells the launcher that every port of this instance is open: `EventId(source id)`.
    pub fn ready(&self) -> Result<()> {
        self.lifecycle
            .notify_with_custom_event_id(EventId::new(self.source as usize))
            .map_err(ipc("notifying", topics::LIFECYCLE_EVENT))?;
        Ok(())
    }

    /// Notifies the lifecycle service with another event id (the lockstep gate).
    pub fn notify_lifecycle(&self, id: usize) -> Result<()> {
        self.lifecycle
            .notify_with_custom_event_id(EventId::new(id))
            .map_err(ipc("notifying", topics::LIFECYCLE_EVENT))?;
        Ok(())
    }

    pub fn publish_status(&mut self, status: &mut ComponentStatus) {
        status.role = self.role as u32;
        status.instance = self.instance;
        status.pid = std::process::id();
        self.status.publish(status);
    }

    /// The pidfd of the launch's launcher, to wait on (once).
    pub fn take_launcher_watch(&mut self) -> Option<PidFd> {
        self.launcher.take()
    }

    /// The stop port of this instance (once: the loop that waits owns it).
    pub fn take_stop_port(&mut self) -> Result<StopPort<S>> {
        self.stop
            .take()
            .ok_or_else(|| Error::Runtime("the stop port was taken twice".into()))
    }

    /// The arbitration board's value under a key (a topic id or [`GATE_KEY`]).
    pub fn board_value(&self, key: u32) -> Result<ActiveSource> {
        let entry = self
            .board
            .entry::<ActiveSource>(&key)
            .map_err(ipc("reading the arbitration board key", &key.to_string()))?;
        Ok(*entry.get())
    }

    /// A handle on the board's value under a key, read without a syscall.
    pub fn board_entry(&self, key: u32) -> Result<EntryHandle<S, u32, ActiveSource>> {
        self.board
            .entry::<ActiveSource>(&key)
            .map_err(ipc("reading the arbitration board key", &key.to_string()))
    }

    /// How long an input may be missing before it counts as a missed deadline. In lockstep
    /// simulated time stands still while an input is missing, so the deadline only detects a
    /// stalled pipeline (and is logged, not acted on).
    pub fn input_deadline(&self, periods: f64) -> Duration {
        match self.plan.clock() {
            Clock::Realtime => {
                Duration::from_nanos((self.plan.period_ns() as f64 * periods).round() as u64)
            }
            Clock::Lockstep => LOCKSTEP_STALL,
        }
    }
}

/// The iceoryx2 node name of an instance: `twip-ROLE-INSTANCE`.
pub fn node_name(role: Role, instance: u32) -> String {
    format!("twip-{}-{instance}", role.name())
}

/// Where a stage's cycle goes, each a distribution over the published cycles.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CycleBreakdown {
    /// The upstream's publish stamp to this stage holding the sample: the hop, with the
    /// upstream's send and notify, this process's wake-up and the read.
    pub wake: LatencySummary,
    /// Holding the sample to stamping the output: the role's own work (and the harness's).
    pub work: LatencySummary,
    /// Stamping the output to having sent and notified it (loan, send, notify).
    pub publish: LatencySummary,
}

/// Three histograms for [`CycleBreakdown`], fed in the cycle without allocating.
#[derive(Debug, Default)]
struct CycleTimer {
    wake: LatencyHistogram,
    work: LatencyHistogram,
    publish: LatencyHistogram,
}

impl CycleTimer {
    fn record(&mut self, upstream_stamp: u64, received: u64, stamp: u64, sent: u64) {
        // A sample of another clock (none stamped, or replayed) says nothing about the hop.
        if upstream_stamp != 0 && upstream_stamp <= received {
            self.wake.record(received - upstream_stamp);
        }
        self.work.record(stamp.saturating_sub(received));
        self.publish.record(sent.saturating_sub(stamp));
    }

    fn figures(&self) -> Option<CycleBreakdown> {
        (self.work.count() > 0).then(|| CycleBreakdown {
            wake: self.wake.summary(),
            work: self.work.summary(),
            publish: self.publish.summary(),
        })
    }
}

/// The stop conditions a periodic loop checks after each sleep, without blocking: SIGINT or
/// SIGTERM, a stop event for this instance, or the launcher gone. One `ppoll` with a zero
/// timeout, no allocation.
#[derive(Debug)]
pub struct StopCheck {
    waiter: FdWaiter,
    stop_bit: u32,
    launcher_bit: Option<u32>,
}

impl StopCheck {
    pub fn new<S: IoxService>(stop_port: &StopPort<S>, launcher: Option<&PidFd>) -> Result<Self>
    where
        Listener<S>: FileDescriptorBased,
    {
        let mut waiter = FdWaiter::default();
        let stop_bit = waiter.add(&stop_port.listener)?;
        let launcher_bit = launcher.map(|l| waiter.add(l)).transpose()?;
        Ok(StopCheck {
            waiter,
            stop_bit,
            launcher_bit,
        })
    }

    pub fn now<S: IoxService>(
        &mut self,
        stop_port: &StopPort<S>,
        launcher: Option<&PidFd>,
    ) -> Result<bool> {
        Ok(match self.waiter.wait(0)? {
            Wake::TerminationRequested => true,
            Wake::Ready(bits) => {
                (bits & self.stop_bit != 0 && stop_port.requested())
                    || (self.launcher_bit.is_some_and(|b| bits & b != 0)
                        && launcher.is_some_and(|l| l.wait_exited(Duration::ZERO)))
            }
            Wake::TimedOut | Wake::Interrupted => false,
        })
    }
}

/// A replaced instance leaves this many cycles after its switch.
pub const RETIRE_AFTER_CYCLES: u64 = 50;

/// In lockstep, an input missing for this long means the pipeline has stalled.
pub const LOCKSTEP_STALL: Duration = Duration::from_secs(2);
/// Period of the status reports to the launcher.
pub const STATUS_PERIOD: Duration = Duration::from_millis(100);

/// Opens (or creates) a topic's publish-subscribe service with the limits every process
/// agrees on.
pub fn open_pubsub<S: IoxService, T: WireSample>(
    node: &Node<S>,
    topic: Topic<T>,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>> {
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
pub fn open_event<S: IoxService>(
    node: &Node<S>,
    name: &'static str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>> {
    let sname = ServiceName::new(name).map_err(ipc("service name", name))?;
    // Only the lifecycle and stop services carry source ids as event ids; a larger maximum
    // costs every listener of the service memory and drain time.
    let id_max = if name == topics::LIFECYCLE_EVENT || name == topics::STOP_EVENT {
        EVENT_ID_MAX
    } else {
        255
    };
    node.service_builder(&sname)
        .event()
        .max_notifiers(limits::MAX_NOTIFIERS)
        .max_listeners(limits::MAX_LISTENERS)
        .max_nodes(limits::MAX_NODES)
        .event_id_max_value(id_max)
        .open_or_create()
        .map_err(ipc("opening event service", name))
}

fn make_output<S: IoxService, T: WireSample>(
    node: &Node<S>,
    topic: Topic<T>,
    source: u32,
) -> Result<Output<S, T>> {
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

fn board_name() -> Result<ServiceName> {
    ServiceName::new(topics::ARBITRATION).map_err(ipc("service name", topics::ARBITRATION))
}

fn open_board_reader<S: IoxService>(node: &Node<S>, prefix: &str) -> Result<Reader<S, u32>> {
    let board = node
        .service_builder(&board_name()?)
        .blackboard_opener::<u32>()
        .max_readers(limits::MAX_BOARD_READERS)
        .max_nodes(limits::MAX_NODES)
        .open()
        .map_err(|e| {
            Error::Ipc(format!(
                "no arbitration board `{}` in the launch prefix `{prefix}` ({e:?}): is its \
                 launcher running? Components join a running launch; start one with `twip launch`",
                topics::ARBITRATION
            ))
        })?;
    board
        .reader_builder()
        .create()
        .map_err(ipc("creating a reader of", topics::ARBITRATION))
}

/// The writing side of the arbitration board: only the launcher (and tests) hold one.
pub struct BoardWriter<S: IoxService> {
    _writer: Writer<S, u32>,
    entries: Vec<(u32, EntryHandleMut<S, u32, ActiveSource>)>,
    values: Vec<(u32, ActiveSource)>,
    notifier: Notifier<S>,
    _factory: iceoryx2::service::port_factory::blackboard::PortFactory<S, u32>,
}

impl<S: IoxService> BoardWriter<S> {
    /// Creates the board with every arbitrated topic's initial source (`initial(topic id)`) and
    /// the lockstep gate open through `gate`.
    pub fn create(
        node: &Node<S>,
        initial: impl Fn(u32) -> ActiveSource,
        gate: u64,
    ) -> Result<Self> {
        let mut creator = node
            .service_builder(&board_name()?)
            .blackboard_creator::<u32>()
            .max_readers(limits::MAX_BOARD_READERS)
            .max_nodes(limits::MAX_NODES);
        let mut values = vec![];
        for id in ARBITRATED_TOPICS {
            let v = initial(id);
            creator = creator.add::<ActiveSource>(id, v);
            values.push((id, v));
        }
        let g = ActiveSource {
            switch_cycle: gate,
            ..Default::default()
        };
        creator = creator.add::<ActiveSource>(GATE_KEY, g);
        values.push((GATE_KEY, g));
        let factory = creator
            .create()
            .map_err(ipc("creating the arbitration board", topics::ARBITRATION))?;
        let writer = factory
            .writer_builder()
            .create()
            .map_err(ipc("creating the writer of", topics::ARBITRATION))?;
        let mut entries = vec![];
        for (id, _) in &values {
            entries.push((
                *id,
                writer
                    .entry::<ActiveSource>(id)
                    .map_err(ipc("opening the board entry", &id.to_string()))?,
            ));
        }
        let notifier = open_event(node, topics::ARBITRATION)?
            .notifier_builder()
            .create()
            .map_err(ipc("creating notifier", topics::ARBITRATION))?;
        Ok(BoardWriter {
            _writer: writer,
            entries,
            values,
            notifier,
            _factory: factory,
        })
    }

    /// Writes a key's value (its generation is counted here) and notifies the board's event.
    /// A topic's party that the new value drops becomes its `retired` one, so that its
    /// samples still on the way are not taken for an intruder's.
    pub fn set(&mut self, key: u32, mut value: ActiveSource) {
        let Some(i) = self.values.iter().position(|(k, _)| *k == key) else {
            tracing::error!("arbitration board has no key {key}");
            return;
        };
        let old = self.values[i].1;
        if key != GATE_KEY && value.retired == 0 {
            let parties = [value.before, value.after];
            value.retired = [old.before, old.after, old.retired]
                .into_iter()
                .find(|s| *s != 0 && !parties.contains(s))
                .unwrap_or(0);
        }
        value.generation = old.generation + 1;
        self.values[i].1 = value;
        self.entries[i].1.update_with_copy(value);
        let _ = self.notifier.notify();
    }

    pub fn get(&self, key: u32) -> ActiveSource {
        self.values
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| *v)
            .unwrap_or_default()
    }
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
    /// The stage continues the work of the instance it replaces (`on_activate` gets that
    /// instance's last output): the controller (bumpless transfer) and the estimator.
    const TAKES_OVER: bool = false;

    fn process(&mut self, input: &Self::In, out: &mut Self::Out) -> Emit;
    /// The input missed its deadline (realtime only; in lockstep time stands still).
    fn on_deadline(&mut self, _out: &mut Self::Out) -> Emit {
        Emit::Skip
    }
    /// The component is stopping; a last sample may be sent (motor output: 0 V).
    fn on_stop(&mut self, _out: &mut Self::Out) -> Emit {
        Emit::Skip
    }
    /// This instance has just become the active source of its output, from `cycle` on;
    /// `previous` is the newest output of the source it replaces (when `TAKES_OVER`). Called
    /// before the input of `cycle` is processed.
    fn on_activate(&mut self, _cycle: u64, _previous: Option<&Self::Out>) {}
    /// Role-specific fields of the periodic status.
    fn status(&self, _s: &mut ComponentStatus) {}
    /// Role-specific fields of the final report.
    fn report(&self, _r: &mut FinalReport) {}
    /// Inputs rejected as faulty so far.
    fn faults(&self) -> u64 {
        0
    }
    /// Figures of the side inputs (added to the trigger input's).
    fn side_inputs(&self) -> InputStats {
        InputStats::default()
    }
    /// Deadline override, in control periods (e.g. the motor watchdog's).
    fn deadline_periods(&self) -> f64 {
        Self::DEADLINE_PERIODS as f64
    }
}

/// Printed by every component on stdout at exit, as one line `TWIP_FINAL {json}`: the
/// launcher's summary is built from these (a sample sent just before a publisher's process
/// exits is not reliably received, so the final word goes through the pipe).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FinalReport {
    pub role: String,
    #[serde(default)]
    pub instance: u32,
    pub pid: u32,
    pub cycles: u64,
    pub missed_deadlines: u64,
    pub seq_gaps: u64,
    pub faults: u64,
    /// Input samples of sources nobody made active, ignored.
    #[serde(default)]
    pub intruders: Vec<IntruderReport>,
    /// Cycles at which this instance became the active source of its output (none for the
    /// instance a launch starts with).
    #[serde(default)]
    pub activations: Vec<u64>,
    /// Latency of this component's outputs since the sensor reading.
    pub latency: LatencySummary,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantReport>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_abs_torque_nm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disarm_events: Option<u64>,
    /// Controller: the bumpless-transfer offset its takeover started with, N·m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub takeover_offset_nm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub watchdog_trips: Option<u64>,
    /// Motor output: what its driver did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_driver: Option<MotorDriverFigures>,
    /// Estimator: its sensor faults and consistency.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<crate::estimator::EstimatorFigures>,
    /// The real-time settings in effect (None when the role asked for none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rt: Option<RtInEffect>,
    /// Heap allocations after the warm-up (None where they are not counted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steady_allocations: Option<twip_rt::allocations::SteadyAllocations>,
    /// CPU time (user + system) of the process over its life, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_s: Option<f64>,
    /// Where a stage's cycle goes (None for the plant and a periodic source).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle_breakdown: Option<CycleBreakdown>,
    /// The real sensor: each encoder's counter (`counterN/countM`), and whether it ever
    /// changed during the run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub encoders: Vec<(String, bool)>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded_rows: Option<u64>,
    /// Motor output: the largest |τ| of the commands it acted on (the active controller's),
    /// N·m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_abs_torque_taken_nm: Option<f64>,
    /// Motor output: fall cut-offs among the commands it acted on, and the first one's cycle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall_cutoffs: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_fall_cutoff_cycle: Option<u64>,
    /// Motor output: every change of the torque command's source it acted on.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub source_changes: Vec<SourceChange>,
    /// Motor output: the torque across every switch of an upstream source.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switch_steps: Vec<crate::motor::SwitchStep>,
    /// Motor output: |Δτ| per cycle outside switches, N·m: p50, p99, max.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_steps_nm: Option<[f64; 3]>,
    /// Motor output: per outage of commands, the time from the last command to the
    /// watchdog's 0 V sample, in control periods (its own record): p50, max, and how many
    /// were later than `watchdog_periods`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub watchdog_periods: Option<WatchdogFigures>,
    /// Motor output: every outage of at least [`LONG_OUTAGE_PERIODS`] (a death upstream, a
    /// restart), with the time to its 0 V.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub long_outages: Vec<Outage>,
}

/// What the motor output's driver did in a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorDriverFigures {
    /// `mock` or `pwm_sysfs`.
    pub driver: String,
    /// Commands and 0 V it failed to apply.
    pub errors: u64,
    /// H-bridges: duty values written (computed, in a dry run) and the largest, ns.
    pub duty_writes: u64,
    pub max_duty_ns: u64,
    pub dry_run: bool,
    /// H-bridges with `supply_adc`: the lowest and highest supply measured, V, and the
    /// readings not trusted (a rail, an error, outside half to 1.5× the nominal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supply_v: Option<(f64, f64)>,
    #[serde(default)]
    pub supply_faults: u64,
}

/// What a process got of its `[ROLE.rt]` settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RtInEffect {
    /// SCHED_FIFO priority asked for, and whether it is in effect.
    pub priority: Option<u8>,
    pub priority_in_effect: bool,
    pub lock_memory: bool,
    pub memory_locked: bool,
    pub cpu: Option<usize>,
    pub pinned: bool,
    /// Spin before blocking on the input, µs (0: none).
    #[serde(default)]
    pub spin_us: u32,
}

impl RtInEffect {
    /// One line: what was asked and what is in effect.
    pub fn describe(&self) -> String {
        let mut parts = vec![];
        if let Some(p) = self.priority {
            parts.push(if self.priority_in_effect {
                format!("SCHED_FIFO {p}")
            } else {
                format!("SCHED_FIFO {p} NOT in effect")
            });
        }
        if self.lock_memory {
            parts.push(if self.memory_locked {
                "memory locked".to_string()
            } else {
                "memory NOT locked".to_string()
            });
        }
        if let Some(c) = self.cpu {
            parts.push(if self.pinned {
                format!("CPU {c}")
            } else {
                format!("CPU {c} NOT pinned")
            });
        }
        if self.spin_us > 0 {
            parts.push(format!("spin {} µs", self.spin_us));
        }
        parts.join(", ")
    }
}

/// Applies `rt` to this process (every thread it starts later inherits it): SCHED_FIFO,
/// mlockall, CPU affinity. What is not permitted is a warning naming the role and what to
/// change; the run goes on without it. `None` when nothing was asked.
pub fn apply_rt(who: &str, rt: &crate::plan::RtConfig) -> Option<RtInEffect> {
    if rt.priority.is_none() && !rt.lock_memory && rt.cpu.is_none() && rt.spin_us == 0 {
        return None;
    }
    let mut got = RtInEffect {
        priority: rt.priority,
        lock_memory: rt.lock_memory,
        cpu: rt.cpu,
        spin_us: rt.spin_us,
        ..Default::default()
    };
    let os_error = std::io::Error::last_os_error;
    if rt.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            got.memory_locked = true;
        } else {
            tracing::warn!(
                "{who}: rt.lock_memory: mlockall failed ({}): needs CAP_IPC_LOCK or a larger `ulimit -l`; running with pageable memory",
                os_error()
            );
        }
    }
    if let Some(cpu) = rt.cpu {
        // SAFETY: cpu_set_t is plain data; CPU_SET writes within it for cpu < CPU_SETSIZE.
        let ok = cpu < libc::CPU_SETSIZE as usize
            && unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
            };
        if ok {
            got.pinned = true;
        } else {
            tracing::warn!(
                "{who}: rt.cpu = {cpu}: cannot pin to it ({}; this machine has {} CPUs, numbered from 0); running unpinned",
                os_error(),
                std::thread::available_parallelism().map_or(0, |n| n.get())
            );
        }
    }
    if let Some(p) = rt.priority {
        let param = libc::sched_param {
            sched_priority: p as libc::c_int,
        };
        // SAFETY: sched_setscheduler on this process with a valid param.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            got.priority_in_effect = true;
        } else {
            tracing::warn!(
                "{who}: rt.priority = {p}: SCHED_FIFO not permitted ({}): needs root, CAP_SYS_NICE or an rtprio limit (`ulimit -r`, /etc/security/limits.conf); running at normal priority",
                os_error()
            );
        }
    }
    Some(got)
}

/// The motor output's watchdog, over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WatchdogFigures {
    pub p50: f64,
    pub max: f64,
    /// Trips whose 0 V came later than `watchdog_periods` after the last command.
    pub late: u64,
}

/// An outage of commands at the motor output.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    /// The cycle of the last command before it.
    pub last_cycle: u64,
    /// Last command → 0 V published, control periods.
    pub zero_volts_after_periods: f64,
    /// Last command → the next command, control periods.
    pub length_periods: f64,
}

/// An outage this long is a component gone, not a hiccup, control periods.
pub const LONG_OUTAGE_PERIODS: f64 = 20.0;

/// An ignored source and how many of its samples were ignored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IntruderReport {
    pub source: String,
    pub source_id: u32,
    pub samples: u64,
}

/// A change of the source of the commands the motor output acted on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SourceChange {
    pub cycle: u64,
    pub from: String,
    pub to: String,
    /// |τ(k) − τ(k−1)| across the change, N·m.
    pub torque_step_nm: f64,
    /// Cycles between the previous source's last command and the new source's first.
    pub gap_cycles: u64,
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
    /// The first cycles whose command was late (at most [`MAX_LATE_CYCLES`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub late_cycles: Vec<u64>,
    /// The slowest recovery: time after the end of a push until |θ2| stayed inside the settle
    /// band, s; none if a push never settled (or there was no push).
    pub settle_time_s: Option<f64>,
    /// Largest |θ2| after any push began, rad.
    pub max_abs_tilt_after_push_rad: Option<f64>,
    /// Every push that has ended, in time order.
    pub pushes: Vec<PushRecovery>,
    /// When |θ2| first went past the controller's fall cut-off (the robot fell), s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fell_at_s: Option<f64>,
    /// FNV-1a over the bits of every state: equal digests, identical trajectories.
    pub trajectory_digest: String,
}

/// How many late cycles a plant report lists.
pub const MAX_LATE_CYCLES: usize = 4096;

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

/// A status sample with the fields that do not apply set to NaN.
pub fn status_template(role: Role) -> ComponentStatus {
    ComponentStatus {
        role: role as u32,
        sim_time_s: f64::NAN,
        tilt_rad: f64::NAN,
        torque_nm: f64::NAN,
        ..Default::default()
    }
}

fn intruder_reports(stats: &InputStats) -> Vec<IntruderReport> {
    stats
        .intruders
        .iter()
        .filter(|s| s.1 > 0)
        .map(|&(source, samples)| IntruderReport {
            source: source_name(source),
            source_id: source,
            samples,
        })
        .collect()
}

/// Runs a stage until SIGINT/SIGTERM or a stop event for this instance: wake on input (or
/// its deadline, or the status tick), process every sample of the active source, publish,
/// report. Returns the final report (a process prints it with [`print_final`]).
///
/// The input deadline is kept here, from the last *accepted* sample, not by the wait:
/// samples of a standby instance or an intruder wake this stage too, and must not feed the
/// watchdog.
pub fn run_stage<S: IoxService, St: Stage>(
    mut ctx: Context<S>,
    input_topic: Topic<St::In>,
    output_topic: Option<Topic<St::Out>>,
    mut stage: St,
) -> Result<FinalReport>
where
    Listener<S>: SynchronousMultiplexing,
{
    let Input { listener, mut rx } = ctx.subscriber_with_buffer(input_topic, St::INPUT_BUFFER)?;
    // A sink (the recorder) publishes nothing.
    let mut output = output_topic.map(|t| ctx.publisher(t)).transpose()?;
    // Whether this instance is the active source of its output, cycle by cycle.
    let own = match output_topic_id(ctx.role) {
        Some(id) => Some(ctx.board_entry(id)?),
        None => None,
    };
    // The output topic read back, for the replaced instance's last output at a takeover;
    // only for an instance that starts on standby (a swap's or restart's), since every sample
    // to one more subscriber costs the publisher a queue push.
    let starts_standby = own
        .as_ref()
        .is_some_and(|e| e.get().active_for(0) != ctx.source);
    let mut drop_previous = false;
    let mut previous = match output_topic {
        Some(t) if St::TAKES_OVER && starts_standby => Some(ctx.latest(t)?),
        _ => None,
    };
    let clock = ctx.plan.clock();
    let deadline = ctx.input_deadline(stage.deadline_periods()).as_nanos() as u64;
    let status_period = STATUS_PERIOD.as_nanos() as u64;
    // The input, the stop requests and the launcher's life in one wait; its timeout is the
    // input deadline (realtime: the watchdog's; lockstep: only a stall warning) or the status
    // tick, whichever comes first.
    let mut waiter = FdWaiter::default();
    let input_bit = waiter.add(&listener)?;
    let stop_port = ctx.take_stop_port()?;
    let stop_bit = waiter.add(&stop_port.listener)?;
    let launcher = ctx.take_launcher_watch();
    let launcher_bit = launcher.as_ref().map(|l| waiter.add(l)).transpose()?;
    ctx.ready()?;

    let mut total = LatencyHistogram::new();
    let mut window = LatencyHistogram::new();
    let mut allocations = twip_rt::allocations::SteadyStateWatch::default();
    let mut cycles = 0u64;
    let mut missed = 0u64;
    let mut stalled = false;
    let mut last_cycle = 0u64;
    let mut was_active: Option<bool> = None;
    // Inputs seen since this instance was replaced.
    let mut retiring = 0u64;
    let mut input_stats_at_retirement: Option<InputStats> = None;
    let mut activations = vec![];
    // Set once an input carried FLAG_FINAL: the run is over upstream, so a missing input is
    // no longer a missed deadline.
    let mut upstream_done = false;
    let role = ctx.role;
    let me = ctx.source;
    let now = monotonic_ns();
    let mut deadline_at = now + deadline;
    let mut next_status = now + status_period;

    let emit = |out: &mut St::Out,
                output: &mut Option<Output<S, St::Out>>,
                total: &mut LatencyHistogram,
                window: &mut LatencyHistogram|
     -> Option<u64> {
        let output = output.as_mut()?;
        let stamp = output.publish(out);
        let origin = out.header().origin_ns;
        if origin != 0 && stamp >= origin {
            total.record(stamp - origin);
            window.record(stamp - origin);
        }
        Some(stamp)
    };
    let mut breakdown = CycleTimer::default();
    let is_active = |cycle: u64| own.as_ref().is_none_or(|e| e.get().active_for(cycle) == me);

    let spin_ns = ctx.plan.section(role).rt().spin_us as u64 * 1000;
    loop {
        if spin_ns > 0 {
            spin_for_input(|| rx.has_samples(), spin_ns);
        }
        let now = monotonic_ns();
        let wake_at = deadline_at.min(next_status);
        let (stop, orphaned) = match waiter.wait(wake_at.saturating_sub(now)) {
            Ok(Wake::TerminationRequested) => break,
            // Any other EINTR is no stop: wait again.
            Ok(Wake::Interrupted) => continue,
            Ok(Wake::Ready(bits)) => (
                bits & stop_bit != 0,
                launcher_bit.is_some_and(|b| bits & b != 0),
            ),
            Ok(Wake::TimedOut) => (false, false),
            Err(e) => {
                tracing::error!("{}: waiting for input failed: {e}", role.name());
                break;
            }
        };
        if (stop && stop_port.requested()) || orphaned {
            if orphaned {
                tracing::warn!("{}: the launcher is gone; stopping", source_name(me));
            }
            break;
        }
        let _ = input_bit;
        clear_wakeups(&listener);
        let mut got = false;
        let mut retired = false;
        while !retired && let Some(sample) = rx.try_next() {
            let received = monotonic_ns();
            let sample = &sample;
            got = true;
            cycles += 1;
            let h_in = *sample.header();
            last_cycle = h_in.cycle;
            let active = is_active(h_in.cycle);
            if !active && was_active == Some(true) {
                // Replaced (a swap's switch cycle has come): this instance's work is done.
                // It leaves a little after the switch, at the lowest priority, so that its
                // teardown (ports, shared memory) does not compete with the loop's cycle at
                // the switch itself (measured: 10 of 20 realtime switch cycles were late when
                // it left at once).
                if retiring == 0 {
                    // What it lost after this is no loss to the loop: nobody waits for it.
                    input_stats_at_retirement = Some(merged(&rx.stats(), &stage.side_inputs()));
                }
                retiring += 1;
                if retiring >= RETIRE_AFTER_CYCLES {
                    // SAFETY: setpriority on this process only.
                    unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 19) };
                    retired = true;
                    continue;
                }
            }
            if active && was_active == Some(false) && retiring == 0 {
                activations.push(h_in.cycle);
                // The replaced instance's output of the cycle before (lockstep: waited for, so
                // that a swap repeats bit for bit), else its newest.
                let prev = previous.as_mut().and_then(|p| {
                    let k = h_in.cycle.checked_sub(1)?;
                    match clock {
                        Clock::Lockstep => p.for_cycle_waiting(k, LOCKSTEP_SIDE_WAIT).copied(),
                        // Not the newest: the replaced instance may already have answered
                        // this very cycle.
                        Clock::Realtime => p.for_cycle(k).copied(),
                    }
                    .or_else(|| p.update().copied())
                });
                stage.on_activate(h_in.cycle, prev.as_ref());
                // Read once; every sample to it costs its publisher a queue push. Dropped at
                // the next status tick, not in the switch cycle (a port's removal is work).
                drop_previous = true;
            }
            if retiring == 0 {
                was_active = Some(active);
            }
            let mut out = St::Out::default();
            {
                let h_out = out.header_mut();
                h_out.cycle = h_in.cycle;
                h_out.flags |= h_in.flags & FLAG_FINAL;
                if !active {
                    h_out.flags |= FLAG_STANDBY;
                }
                upstream_done |= h_in.flags & FLAG_FINAL != 0;
                h_out.origin_ns = if St::ORIGINATES {
                    monotonic_ns()
                } else {
                    h_in.origin_ns
                };
            }
            if stage.process(sample, &mut out) == Emit::Publish
                && let Some(stamp) = emit(&mut out, &mut output, &mut total, &mut window)
            {
                breakdown.record(h_in.stamp_ns, received, stamp, monotonic_ns());
            }
            allocations.cycle_done(h_in.cycle);
        }
        if retired {
            break;
        }
        let now = monotonic_ns();
        if got {
            stalled = false;
            deadline_at = now + deadline;
        } else if now >= deadline_at {
            deadline_at = now + deadline;
            if !upstream_done {
                match clock {
                    Clock::Realtime => {
                        if cycles > 0 {
                            missed += 1;
                        }
                        // Belongs to the last cycle seen; no sensor reading behind it (origin 0).
                        let mut out = St::Out::default();
                        out.header_mut().cycle = last_cycle;
                        if !is_active(last_cycle) {
                            out.header_mut().flags |= FLAG_STANDBY;
                        }
                        if stage.on_deadline(&mut out) == Emit::Publish {
                            let _ = emit(&mut out, &mut output, &mut total, &mut window);
                        }
                    }
                    Clock::Lockstep => {
                        if cycles > 0 && !stalled {
                            stalled = true;
                            tracing::warn!(
                                "{}: no `{}` for {:?}: is the pipeline stalled?",
                                source_name(me),
                                input_topic.name,
                                Duration::from_nanos(deadline)
                            );
                        }
                    }
                }
            }
        }
        if now >= next_status {
            next_status = now + status_period;
            if drop_previous {
                previous = None;
                drop_previous = false;
            }
            let inputs = merged(&rx.stats(), &stage.side_inputs());
            let mut s = status_template(role);
            s.cycles = cycles;
            s.missed_deadlines = missed;
            s.seq_gaps = inputs.seq_gaps;
            s.faults = stage.faults();
            s.latency_p50_ns = window.quantile(0.5);
            s.latency_p99_ns = window.quantile(0.99);
            s.latency_max_ns = window.quantile(1.0);
            s.active = is_active(last_cycle) as u32;
            s.intruder_samples = inputs.intruder_samples;
            s.intruder_source = inputs.last_intruder;
            s.last_cycle = last_cycle;
            window.clear();
            stage.status(&mut s);
            ctx.publish_status(&mut s);
        }
    }

    let mut out = St::Out::default();
    if stage.on_stop(&mut out) == Emit::Publish
        && let Some(output) = output.as_mut()
    {
        out.header_mut().flags |= FLAG_FINAL;
        if !is_active(last_cycle) {
            out.header_mut().flags |= FLAG_STANDBY;
        }
        out.header_mut().cycle = last_cycle;
        output.publish(&mut out);
    }
    let inputs =
        input_stats_at_retirement.unwrap_or_else(|| merged(&rx.stats(), &stage.side_inputs()));
    let mut report = FinalReport {
        role: role.name().to_string(),
        instance: ctx.instance,
        pid: std::process::id(),
        cycles,
        missed_deadlines: missed,
        seq_gaps: inputs.seq_gaps,
        faults: stage.faults(),
        intruders: intruder_reports(&inputs),
        activations,
        latency: total.summary(),
        steady_allocations: allocations.figures(),
        cpu_s: Some(process_cpu_s()),
        cycle_breakdown: breakdown.figures(),
        ..Default::default()
    };
    stage.report(&mut report);
    Ok(report)
}

/// A role that starts each cycle itself, on its own clock: the sensor on a robot (nothing
/// upstream wakes it; it reads its devices every period and the loop follows).
pub trait Source {
    type Out: WireSample;
    /// Fills the output of `cycle` (its header's cycle, origin and flags are set).
    fn produce(&mut self, cycle: u64, out: &mut Self::Out) -> Emit;
    /// Role-specific fields of the final report.
    fn report(&self, _r: &mut FinalReport) {}
    /// Outputs flagged faulty so far.
    fn faults(&self) -> u64 {
        0
    }
}

/// Runs a periodic source until SIGINT/SIGTERM or a stop event: every period (absolute
/// deadlines, [`PeriodicSchedule`]) one output, its `origin_ns` the time it was produced (the
/// cycle's start for everything downstream). Realtime only: in lockstep the plant simulator
/// is the clock. It does not end the run by itself: on the desktop the plant's duration
/// does, on the robot the launcher's clock (`duration_s` from when every component was
/// ready), and the launcher stops it with the others.
pub fn run_source<S: IoxService, Src: Source>(
    mut ctx: Context<S>,
    output_topic: Topic<Src::Out>,
    mut src: Src,
) -> Result<FinalReport>
where
    Listener<S>: SynchronousMultiplexing,
{
    if ctx.plan.clock() != Clock::Realtime {
        return Err(Error::Config(format!(
            "{}: a periodic source (the real {}) keeps its own time and runs with clock = \"realtime\"; the lockstep clock is the plant simulator's",
            ctx.plan.launch_file,
            ctx.role.name()
        )));
    }
    let mut output = ctx.publisher(output_topic)?;
    let own = match output_topic_id(ctx.role) {
        Some(id) => Some(ctx.board_entry(id)?),
        None => None,
    };
    let me = ctx.source;
    let role = ctx.role;
    let is_active = |cycle: u64| own.as_ref().is_none_or(|e| e.get().active_for(cycle) == me);
    let stop_port = ctx.take_stop_port()?;
    let launcher = ctx.take_launcher_watch();
    let mut stop_check = StopCheck::new(&stop_port, launcher.as_ref())?;
    ctx.ready()?;
    let status_period = STATUS_PERIOD.as_nanos() as u64;
    let mut next_status = monotonic_ns() + status_period;
    let mut total = LatencyHistogram::new();
    let mut allocations = twip_rt::allocations::SteadyStateWatch::default();
    let mut window = LatencyHistogram::new();
    let mut schedule = PeriodicSchedule::start(ctx.plan.period_ns());
    let mut cycle = 0u64;
    loop {
        schedule.sleep();
        match stop_check.now(&stop_port, launcher.as_ref()) {
            Ok(false) => {}
            Ok(true) => break,
            Err(e) => {
                tracing::error!("{}: waiting failed: {e}", source_name(me));
                break;
            }
        }
        let mut out = Src::Out::default();
        {
            let h = out.header_mut();
            h.cycle = cycle;
            h.origin_ns = monotonic_ns();
            if !is_active(cycle) {
                h.flags |= FLAG_STANDBY;
            }
        }
        if src.produce(cycle, &mut out) == Emit::Publish {
            let stamp = output.publish(&mut out);
            let origin = out.header().origin_ns;
            if stamp >= origin {
                total.record(stamp - origin);
                window.record(stamp - origin);
            }
        }
        allocations.cycle_done(cycle);
        cycle += 1;
        schedule.advance();
        let now = monotonic_ns();
        if now >= next_status {
            next_status = now + status_period;
            let mut st = status_template(role);
            st.cycles = cycle;
            st.last_cycle = cycle.saturating_sub(1);
            st.missed_deadlines = schedule.overruns;
            st.faults = src.faults();
            st.latency_p50_ns = window.quantile(0.5);
            st.latency_p99_ns = window.quantile(0.99);
            st.latency_max_ns = window.quantile(1.0);
            st.active = is_active(cycle) as u32;
            window.clear();
            ctx.publish_status(&mut st);
        }
    }
    // The last sample, flagged final: downstream knows the run is over upstream, and a
    // missing input from here on is no missed deadline.
    let mut out = Src::Out::default();
    {
        let h = out.header_mut();
        h.cycle = cycle;
        h.origin_ns = monotonic_ns();
        h.flags |= FLAG_FINAL;
        if !is_active(cycle) {
            h.flags |= FLAG_STANDBY;
        }
    }
    if src.produce(cycle, &mut out) == Emit::Publish {
        output.publish(&mut out);
    }
    let cycle = cycle + 1;
    let mut report = FinalReport {
        role: role.name().to_string(),
        instance: ctx.instance,
        pid: std::process::id(),
        cycles: cycle,
        missed_deadlines: schedule.overruns,
        faults: src.faults(),
        latency: total.summary(),
        steady_allocations: allocations.figures(),
        cpu_s: Some(process_cpu_s()),
        ..Default::default()
    };
    src.report(&mut report);
    Ok(report)
}

fn merged(a: &InputStats, b: &InputStats) -> InputStats {
    let mut m = *a;
    m.merge(b);
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::service::local;
    use twip_interfaces::{MotorVoltage, TorqueCommand};

    /// A pipe's two ends, owned (closed when dropped).
    fn pipe() -> (FileDescriptor, FileDescriptor) {
        let mut fds = [0i32; 2];
        // SAFETY: pipe2 fills the two descriptors we own.
        assert_eq!(unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) }, 0);
        (
            FileDescriptor::new(fds[0]).unwrap(),
            FileDescriptor::new(fds[1]).unwrap(),
        )
    }

    #[test]
    fn the_waiter_names_what_is_readable_and_times_out_in_nanoseconds() {
        let (a_read, a_write) = pipe();
        let (b_read, b_write) = pipe();
        let mut w = FdWaiter::default();
        let a = w.add(&a_read).unwrap();
        let b = w.add(&b_read).unwrap();
        assert_eq!((a, b), (1, 2));
        // Nothing readable: the timeout, not rounded up to a millisecond.
        let t0 = monotonic_ns();
        assert_eq!(w.wait(300_000).unwrap(), Wake::TimedOut);
        let waited = monotonic_ns() - t0;
        assert!(waited >= 300_000, "returned after {waited} ns");
        // SAFETY: one byte to a pipe we own.
        assert_eq!(
            unsafe { libc::write(a_write.native_handle(), [1u8].as_ptr().cast(), 1) },
            1
        );
        assert_eq!(w.wait(1_000_000_000).unwrap(), Wake::Ready(a));
        // Level-triggered: still readable until read.
        assert_eq!(w.wait(0).unwrap(), Wake::Ready(a));
        // A closed writer is readable too (end of file): its owner finds out.
        drop(b_write);
        assert_eq!(w.wait(0).unwrap(), Wake::Ready(a | b));
    }

    #[test]
    fn the_waiter_refuses_a_ninth_descriptor() {
        let pipes: Vec<_> = (0..9).map(|_| pipe()).collect();
        let mut w = FdWaiter::default();
        for (r, _) in &pipes[..8] {
            w.add(r).unwrap();
        }
        assert!(w.add(&pipes[8].0).is_err());
    }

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
        // More sources than slots: the oldest is forgotten, nothing breaks.
        for src in 100..120 {
            t.observe(src, 1);
        }
        assert_eq!(t.gaps, 4);
    }

    #[test]
    fn config_carries_the_launch_prefix() {
        let cfg = iceoryx_config("twip_123_").unwrap();
        assert_eq!(cfg.global.prefix.as_bytes(), b"twip_123_");
        assert!(iceoryx_config("bad/prefix").is_err());
    }

    #[test]
    fn intruder_statistics_merge() {
        let mut a = InputStats::default();
        a.add_intruder(10);
        a.add_intruder(10);
        let mut b = InputStats::default();
        b.add_intruder(10);
        b.add_intruder(18);
        b.add_intruder(18);
        b.add_intruder(18);
        a.merge(&b);
        assert_eq!(a.intruder_samples, 6);
        assert_eq!(a.intruders[0], (10, 3));
        assert_eq!(a.intruders[1], (18, 3));
    }

    // ---- the harness in one process, over the local service ----

    /// A unique prefix per test (tests run in parallel, in threads and processes).
    fn test_plan(tag: &str, clock: &str) -> Plan {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let text = format!("[run]\nclock = \"{clock}\"\n");
        Plan {
            launch_file: format!("{tag}.toml"),
            base_dir: ".".into(),
            prefix: format!("twipunit{}x{n}_", std::process::id()),
            launch: crate::plan::LaunchFile::parse(&text, "unit.toml").unwrap(),
            params: twip_model::Params::thesis(),
            effects: Default::default(),
            run_dir: None,
        }
    }

    /// What the tests play: the launcher's board and the motor output's neighbours.
    struct Harness {
        node: Node<local::Service>,
        board: BoardWriter<local::Service>,
        plan: Plan,
    }

    impl Harness {
        fn new(tag: &str, clock: &str) -> Harness {
            let plan = test_plan(tag, clock);
            let node = NodeBuilder::new()
                .config(&iceoryx_config(&plan.prefix).unwrap())
                .create::<local::Service>()
                .unwrap();
            let board = BoardWriter::create(
                &node,
                |id| {
                    let role = [
                        Role::Plant,
                        Role::Sensor,
                        Role::Estimator,
                        Role::Controller,
                        Role::Motor,
                        Role::Recorder,
                    ][id as usize - 1];
                    ActiveSource::only(role.source_id(0))
                },
                u64::MAX,
            )
            .unwrap();
            Harness { node, board, plan }
        }

        /// Runs the real motor stage in a thread of this process.
        fn spawn_motor(&self) -> std::thread::JoinHandle<FinalReport> {
            let plan = self.plan.clone();
            std::thread::spawn(move || {
                let ctx = Context::<local::Service>::new(plan.clone(), Role::Motor, 0).unwrap();
                let stage = crate::motor::MotorStage::from_plan(&plan).unwrap();
                run_stage(
                    ctx,
                    topics::TORQUE_COMMAND,
                    Some(topics::MOTOR_VOLTAGE),
                    crate::motor::node::MotorNode::<local::Service>::new(
                        stage,
                        plan.period_ns(),
                        vec![],
                    ),
                )
                .unwrap()
            })
        }

        fn lifecycle(&self) -> Listener<local::Service> {
            open_event(&self.node, topics::LIFECYCLE_EVENT)
                .unwrap()
                .listener_builder()
                .create()
                .unwrap()
        }

        fn wait_ready(&self, l: &Listener<local::Service>, source: u32) {
            let mut ready = false;
            while !ready {
                let _ = l.timed_wait(
                    |a| ready |= a.id.as_value() == source as usize,
                    Duration::from_secs(5),
                );
            }
        }

        fn stop(&self, source: u32) {
            open_event(&self.node, topics::STOP_EVENT)
                .unwrap()
                .notifier_builder()
                .create()
                .unwrap()
                .notify_with_custom_event_id(EventId::new(source as usize))
                .unwrap();
        }
    }

    /// A hand-made publisher of torque commands under any source id.
    fn torque_publisher(h: &Harness, source: u32) -> Output<local::Service, TorqueCommand> {
        make_output(&h.node, topics::TORQUE_COMMAND, source).unwrap()
    }

    fn command(cycle: u64, torque: f64) -> TorqueCommand {
        let mut c = TorqueCommand {
            torque_nm: torque,
            armed: 1,
            ..Default::default()
        };
        c.header.cycle = cycle;
        c.header.origin_ns = monotonic_ns();
        c
    }

    fn voltages(rx: &mut Receiver<local::Service, MotorVoltage>, n: usize) -> Vec<MotorVoltage> {
        let mut got = vec![];
        let until = std::time::Instant::now() + Duration::from_secs(10);
        while got.len() < n && std::time::Instant::now() < until {
            while let Some(v) = rx.try_next() {
                got.push(v);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        got
    }

    fn voltage_receiver(h: &Harness) -> Receiver<local::Service, MotorVoltage> {
        let sub = open_pubsub(&h.node, topics::MOTOR_VOLTAGE)
            .unwrap()
            .subscriber_builder()
            .buffer_size(64)
            .create()
            .unwrap();
        Receiver::new(sub, Arbiter::open(), "test")
    }

    #[test]
    fn the_motor_acts_only_on_the_active_source_and_names_the_intruder() {
        let h = Harness::new("arbitration", "lockstep");
        let lifecycle = h.lifecycle();
        let mut volts = voltage_receiver(&h);
        let motor = h.spawn_motor();
        let motor_src = Role::Motor.source_id(0);
        h.wait_ready(&lifecycle, motor_src);
        let mut active = torque_publisher(&h, Role::Controller.source_id(0));
        let intruder_src = Role::Controller.source_id(200);
        let mut intruder = torque_publisher(&h, intruder_src);
        for k in 0..5 {
            intruder.publish(&mut command(k, -2.0));
            active.publish(&mut command(k, 1.0));
        }
        let got = voltages(&mut volts, 5);
        assert_eq!(got.len(), 5, "{got:?}");
        for (k, v) in got.iter().enumerate() {
            assert_eq!(v.header.cycle, k as u64);
            assert!(
                v.voltage_v[0] > 0.0,
                "only the active +1 N·m command: {v:?}"
            );
            assert_eq!(v.header.source, motor_src);
        }
        h.stop(motor_src);
        let report = motor.join().unwrap();
        assert_eq!(report.cycles, 5);
        assert_eq!(report.intruders.len(), 1, "{report:?}");
        assert_eq!(report.intruders[0].source, "controller#200");
        assert_eq!(report.intruders[0].samples, 5);
    }

    #[test]
    fn a_swap_switches_every_consumer_at_the_same_cycle() {
        let mut h = Harness::new("swap", "lockstep");
        let lifecycle = h.lifecycle();
        let mut volts = voltage_receiver(&h);
        let motor = h.spawn_motor();
        h.wait_ready(&lifecycle, Role::Motor.source_id(0));
        let (old, new) = (Role::Controller.source_id(0), Role::Controller.source_id(1));
        let mut a = torque_publisher(&h, old);
        let mut b = torque_publisher(&h, new);
        h.board.set(
            topics::TORQUE_COMMAND.id,
            ActiveSource::switching(old, new, 3),
        );
        // Both publish every cycle; the motor must take the old one before cycle 3 and the
        // new one from it on, whatever order they arrive in.
        for k in 0..6 {
            b.publish(&mut command(k, -1.0));
            a.publish(&mut command(k, 1.0));
        }
        let got = voltages(&mut volts, 6);
        let signs: Vec<f64> = got.iter().map(|v| v.voltage_v[0].signum()).collect();
        assert_eq!(signs, vec![1.0, 1.0, 1.0, -1.0, -1.0, -1.0], "{got:?}");
        // The next swap names a third instance; the retired one's late samples are not an
        // intruder's.
        let third = Role::Controller.source_id(2);
        h.board.set(
            topics::TORQUE_COMMAND.id,
            ActiveSource::switching(new, third, u64::MAX),
        );
        assert_eq!(h.board.get(topics::TORQUE_COMMAND.id).retired, old);
        a.publish(&mut command(6, 1.0));
        b.publish(&mut command(6, -1.0));
        assert_eq!(voltages(&mut volts, 1).len(), 1);
        h.stop(Role::Motor.source_id(0));
        let r = motor.join().unwrap();
        assert!(r.intruders.is_empty(), "a swap's parties are not intruders");
        assert_eq!(r.source_changes.len(), 1, "{r:?}");
        assert_eq!(r.source_changes[0].cycle, 3);
        assert_eq!(r.source_changes[0].to, "controller#1");
        assert!((r.source_changes[0].torque_step_nm - 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_watchdog_counts_from_the_last_accepted_command_not_from_any_wakeup() {
        // Realtime: an intruder that keeps publishing must not keep the motors driven once
        // the active controller has gone quiet.
        let h = Harness::new("watchdog", "realtime");
        let lifecycle = h.lifecycle();
        let mut volts = voltage_receiver(&h);
        let motor = h.spawn_motor();
        h.wait_ready(&lifecycle, Role::Motor.source_id(0));
        let mut active = torque_publisher(&h, Role::Controller.source_id(0));
        let mut intruder = torque_publisher(&h, Role::Controller.source_id(130));
        active.publish(&mut command(0, 1.0));
        // 30 periods of intruder traffic only.
        for k in 1..30 {
            intruder.publish(&mut command(k, 2.0));
            std::thread::sleep(Duration::from_millis(1));
        }
        let got = voltages(&mut volts, 6);
        h.stop(Role::Motor.source_id(0));
        let r = motor.join().unwrap();
        // Before the first command the watchdog already holds 0 V (the resting state).
        let first = got
            .iter()
            .position(|v| v.watchdog == 0)
            .unwrap_or_else(|| panic!("the command never drove the motors: {got:?}"));
        assert!(got[first].voltage_v[0] > 0.0, "{got:?}");
        let after = &got[first + 1..];
        assert!(
            after.iter().any(|v| v.watchdog == 1),
            "no watchdog 0 V: {got:?}"
        );
        assert!(
            after.iter().all(|v| v.voltage_v == [0.0, 0.0]),
            "after the active command only 0 V, whatever the intruder sends: {got:?}"
        );
        assert_eq!(r.watchdog_trips, Some(1));
        assert!(r.intruders[0].samples >= 1);
    }

    #[test]
    fn a_stop_event_ends_the_stage_with_zero_volts_and_a_report() {
        let h = Harness::new("stop", "lockstep");
        let lifecycle = h.lifecycle();
        let mut volts = voltage_receiver(&h);
        let motor = h.spawn_motor();
        h.wait_ready(&lifecycle, Role::Motor.source_id(0));
        let mut active = torque_publisher(&h, Role::Controller.source_id(0));
        active.publish(&mut command(0, 1.0));
        let _ = voltages(&mut volts, 1);
        // A stop for another instance is not for this one.
        h.stop(Role::Motor.source_id(1));
        active.publish(&mut command(1, 1.0));
        let second = voltages(&mut volts, 1);
        assert_eq!(second.len(), 1, "still running after someone else's stop");
        h.stop(Role::Motor.source_id(0));
        let r = motor.join().unwrap();
        assert_eq!(r.cycles, 2);
        let last = voltages(&mut volts, 1);
        assert_eq!(last.len(), 1);
        assert_eq!(last[0].voltage_v, [0.0, 0.0]);
        assert_ne!(last[0].header.flags & FLAG_FINAL, 0);
    }
}
