//! A component's context: its node in the launch's prefix, its identity (role, instance,
//! source), its ports, its status, the stop requests and the launcher's life.

use super::*;

/// One component instance: its node inside the launch's prefix, its plan, its identity and
/// its status, lifecycle and stop ports.
pub struct Context<S: IoxService = ipc::Service> {
    pub plan: Plan,
    pub role: Role,
    pub instance: u32,
    /// `role.source_id(instance)`: stamped on every sample this instance publishes.
    pub source: u32,
    pub node: Node<S>,
    pub(crate) status: Output<S, ComponentStatus>,
    pub(crate) lifecycle: Notifier<S>,
    pub(crate) board: Reader<S, u32>,
    pub(crate) stop: Option<StopPort<S>>,
    /// The launcher's process: every component ends with its launch, even one whose parent
    /// is not the launcher (behind a wrapper script, or started by hand).
    pub(crate) launcher: Option<PidFd>,
}

/// The listener of stop requests (`topics::STOP_EVENT`, `EventId(source id)`), to wait on.
pub struct StopPort<S: IoxService> {
    pub listener: Listener<S>,
    pub(crate) source: u32,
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
        if !graph::node(self.role).publishes(topic.name) {
            return Err(Error::Undeclared {
                role: self.role,
                port: "a publisher",
                topic: topic.name,
            });
        }
        make_output(&self.node, topic, self.source)
    }

    /// Refuses a subscription the graph does not declare for this role.
    pub(crate) fn check_subscription(&self, topic: &'static str) -> Result<()> {
        if graph::node(self.role).may_subscribe(topic) {
            Ok(())
        } else {
            Err(Error::Undeclared {
                role: self.role,
                port: "a subscriber",
                topic,
            })
        }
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

    pub(crate) fn receiver<T: WireSample>(
        &self,
        topic: Topic<T>,
        depth: usize,
    ) -> Result<Receiver<S, T>> {
        self.check_subscription(topic.name)?;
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

    pub(crate) fn latest_with_buffer<T: WireSample>(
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

/// The stop conditions a periodic loop checks after each sleep, without blocking: SIGINT or
/// SIGTERM, a stop event for this instance, or the launcher gone. One `ppoll` with a zero
/// timeout, no allocation.
#[derive(Debug)]
pub struct StopCheck {
    pub(crate) waiter: FdWaiter,
    pub(crate) stop_bit: u32,
    pub(crate) launcher_bit: Option<u32>,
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
