//! Typed ports: a publisher with its event notifier, a subscriber whose every sample is
//! judged by the arbitration board (the active source's taken, a swap's other party dropped,
//! anything else an intruder, counted), sequence-gap counting, and side inputs by cycle.

use super::*;

pub(crate) fn ipc<E: std::fmt::Debug>(what: &str, name: &str) -> impl FnOnce(E) -> Error {
    let msg = format!("{what} `{name}`");
    move |e| Error::Ipc(format!("{msg}: {e:?}"))
}

/// A typed publisher plus the notifier of its paired event service.
pub struct Output<S: IoxService, T: WireSample> {
    pub(crate) publisher: Publisher<S, T, ()>,
    pub(crate) notifier: Notifier<S>,
    pub(crate) seq: u64,
    pub(crate) source: u32,
    pub(crate) name: &'static str,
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
pub(crate) struct SeqTracker {
    pub(crate) last: [(u32, u64); 8],
    pub(crate) used: usize,
    pub(crate) next_evict: usize,
    pub(crate) gaps: u64,
}

impl SeqTracker {
    pub(crate) fn observe(&mut self, source: u32, seq: u64) {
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
    pub(crate) fn add_intruder(&mut self, source: u32) {
        self.add_intruders(source, 1);
    }

    pub(crate) fn add_intruders(&mut self, source: u32, n: u64) {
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
    pub(crate) entry: Option<EntryHandle<S, u32, ActiveSource>>,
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
    pub(crate) subscriber: Subscriber<S, T, ()>,
    pub(crate) arbiter: Arbiter<S>,
    pub(crate) seq: SeqTracker,
    pub(crate) stats: InputStats,
    pub(crate) name: &'static str,
    pub receive_errors: u64,
}

impl<S: IoxService, T: WireSample> Receiver<S, T> {
    pub(crate) fn new(
        subscriber: Subscriber<S, T, ()>,
        arbiter: Arbiter<S>,
        name: &'static str,
    ) -> Self {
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
    pub(crate) rx: Receiver<S, T>,
    pub(crate) value: Option<T>,
    /// Lockstep: the listener of its event, to wait for the sample of a given cycle.
    pub(crate) listener: Option<Listener<S>>,
}

impl<S: IoxService, T: WireSample> Latest<S, T> {
    /// Drains the queue and returns the newest sample of the active source.
    pub fn update(&mut self) -> Option<&T> {
        while let Some(s) = self.rx.try_next() {
            self.value = Some(s);
        }
        self.value.as_ref()
    }

    /// The newest sample read so far (without reading the queue).
    pub fn newest(&self) -> Option<&T> {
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

pub(crate) fn make_output<S: IoxService, T: WireSample>(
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

/// A publisher for a process outside the launch (`twip teleop`, a station's bridge) on a
/// topic the graph lets come from outside ([`graph::RoleNode::from_outside`]); any other topic
/// is refused: what drives the loop is published by its roles. `source` names the sender in
/// the readers' counts ([`twip_interfaces::UNMANAGED_INSTANCE_BASE`] and up for a process
/// started by hand).
pub fn outside_output<S: IoxService, T: WireSample>(
    node: &Node<S>,
    topic: Topic<T>,
    source: u32,
) -> Result<Output<S, T>> {
    if !twip_interfaces::graph::GRAPH
        .iter()
        .any(|n| n.from_outside.iter().any(|p| p.name == topic.name))
    {
        return Err(crate::Error::Undeclared {
            role: twip_interfaces::Role::Setpoint,
            port: "a publisher from outside the launch",
            topic: topic.name,
        });
    }
    make_output(node, topic, source)
}

pub(crate) fn merged(a: &InputStats, b: &InputStats) -> InputStats {
    let mut m = *a;
    m.merge(b);
    m
}
