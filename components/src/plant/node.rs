//! Plant-simulator process: the clock of the desktop loop.
//!
//! realtime: steps every period against absolute deadlines (no drift), applying the newest
//! motor voltage of the active motor output; a command that is not the current cycle's counts
//! as late.
//! lockstep: publishes state k, waits for the motor voltage of cycle k, steps; as fast as the
//! pipeline allows and repeatable bit for bit. Before a scheduled swap it holds at the gate
//! (see `twip_interfaces::GATE_KEY`) until the launcher has the new instance ready.

use super::devices::EmulatedDevices;
use super::{MAX_LATE_CYCLES, PlantFigures, PlantSimulator};
use crate::plan::Clock;
use crate::runtime::{
    Context, FinalReport, Input, LOCKSTEP_SIDE_WAIT, LOCKSTEP_STALL, Output, Receiver,
    STATUS_PERIOD, StopCheck, clear_wakeups, status_template,
};
use crate::{Error, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::reader::EntryHandle;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use std::time::Duration;
use twip_interfaces::{
    ActiveSource, FLAG_FINAL, GATE_HOLD_EVENT, GATE_KEY, MotorVoltage, PlantState, Role,
    WireSample, topics,
};
use twip_rt::clock::{PeriodicSchedule, monotonic_ns};
use twip_rt::waiter::{FdWaiter, Wake, spin_for_input};

/// A lockstep run that has waited this long for one motor command gives up.
const LOCKSTEP_GIVE_UP: Duration = Duration::from_secs(30);
struct Loop<S: Service> {
    sim: PlantSimulator,
    state_out: Output<S, PlantState>,
    volt_in: Receiver<S, MotorVoltage>,
    voltage: [f64; 2],
    voltage_cycle: Option<u64>,
    late: u64,
    late_cycles: Vec<u64>,
    overruns: u64,
    next_status_ns: u64,
    final_step: Option<u64>,
    /// Realtime: apply 0 V when the newest voltage is more than this many cycles old — the
    /// simulated H-bridge's own loss-of-command cut-off, so a motor-output process that dies
    /// (or whose last 0 V sample is lost as it exits) cannot leave a voltage applied.
    actuator_timeout_cycles: u64,
    /// The robot's devices, when the real drivers run in the loop (`emulate_devices`).
    devices: Option<EmulatedDevices>,
}

impl<S: Service> Loop<S> {
    fn publish_state(&mut self) {
        let mut s = PlantState::default();
        self.sim.fill(&mut s);
        s.header.cycle = self.sim.step_index();
        if self.final_step == Some(self.sim.step_index()) {
            // The last state of the run: downstream stops expecting input after it.
            s.header.flags |= FLAG_FINAL;
        }
        if let Some(d) = self.devices.as_mut() {
            // Before the sample wakes the sensor: it reads what this state makes it read.
            d.write_sensors(&s);
        }
        self.state_out.publish(&mut s);
    }

    /// Takes every queued voltage of the active motor output; returns true if the one of
    /// `cycle` is among them.
    fn take_voltages(&mut self, cycle: u64) -> bool {
        let mut got = false;
        let (voltage, voltage_cycle) = (&mut self.voltage, &mut self.voltage_cycle);
        self.volt_in.drain(|v| {
            *voltage = v.voltage_v;
            *voltage_cycle = Some(v.header.cycle);
            got |= v.header.cycle == cycle;
        });
        got
    }

    fn late(&mut self, cycle: u64) {
        self.late += 1;
        if self.late_cycles.len() < MAX_LATE_CYCLES {
            self.late_cycles.push(cycle);
        }
    }

    fn step(&mut self) {
        if let Some(d) = self.devices.as_mut() {
            // The motor sample says the cycle's command is out; the bridges say what it is.
            self.voltage = d.motor_voltages();
        }
        self.sim.step(self.voltage);
    }

    fn status(&mut self, ctx: &mut Context<S>) {
        let now = monotonic_ns();
        if now < self.next_status_ns {
            return;
        }
        self.next_status_ns = now + STATUS_PERIOD.as_nanos() as u64;
        let mut s = PlantState::default();
        self.sim.fill(&mut s);
        let inputs = self.volt_in.stats();
        let mut st = status_template(Role::Plant);
        st.cycles = self.sim.step_index();
        st.last_cycle = self.sim.step_index();
        st.missed_deadlines = self.late + self.overruns;
        st.seq_gaps = inputs.seq_gaps;
        st.intruder_samples = inputs.intruder_samples;
        st.intruder_source = inputs.last_intruder;
        st.sim_time_s = self.sim.time_s();
        st.tilt_rad = s.theta2_rad;
        st.torque_nm = s.motor_torque_nm;
        st.speed_m_s = self.sim.ground_speed_m_s();
        st.yaw_rate_rad_s = self.sim.heading_and_position().0[1];
        st.active = 1;
        ctx.publish_status(&mut st);
    }
}

/// The lockstep gate: state k may be published only while k ≤ the gate's cycle.
struct Gate<S: Service> {
    entry: EntryHandle<S, u32, ActiveSource>,
    listener: Listener<S>,
}

impl<S: Service> Gate<S> {
    fn open_for(&self, cycle: u64) -> bool {
        cycle <= self.entry.get().switch_cycle
    }

    /// The launcher's count of requests to publish the current state again.
    fn resync(&self) -> u32 {
        self.entry.get().before
    }
}

/// One topic whose swap's new instance the lockstep loop waits for during its warm-up.
trait Watch {
    /// The newest cycle the source published, after draining what arrived.
    fn newest(&mut self, source: u32) -> Option<u64>;
    /// Sleeps until the topic's next sample (or the timeout).
    fn wait(&self, timeout: Duration);
}

struct TopicWatch<S: Service, T: WireSample> {
    sub: iceoryx2::port::subscriber::Subscriber<S, T, ()>,
    listener: Listener<S>,
    newest: Vec<(u32, u64)>,
}

impl<S: Service + 'static, T: WireSample> Watch for TopicWatch<S, T> {
    fn newest(&mut self, source: u32) -> Option<u64> {
        while let Ok(Some(s)) = self.sub.receive() {
            let h = *WireSample::header(&*s);
            match self.newest.iter_mut().find(|(src, _)| *src == h.source) {
                Some(e) => e.1 = e.1.max(h.cycle),
                None => self.newest.push((h.source, h.cycle)),
            }
        }
        self.newest.iter().find(|(s, _)| *s == source).map(|e| e.1)
    }

    fn wait(&self, timeout: Duration) {
        let _ = self.listener.timed_wait(|_| {}, timeout);
    }
}

/// Lockstep: while a swap's new instance warms up on the live inputs, the loop steps only once
/// that instance has answered the cycle too. Nobody else waits for it, and a standby that fell
/// behind would drop inputs: a stateful law's warm-up (a PID's integrator) would then differ
/// from run to run. Watches exist only during a warm-up: a subscriber costs every publish of
/// its topic a queue push.
struct WarmupBarrier<S: Service> {
    /// Per swappable topic: its id, its arbitration, and its watch while a warm-up runs.
    topics: Vec<WatchedTopic<S>>,
    late_logged: bool,
}

type WatchedTopic<S> = (
    u32,
    EntryHandle<S, u32, ActiveSource>,
    Option<Box<dyn Watch>>,
);

impl<S: Service + 'static> WarmupBarrier<S>
where
    Listener<S>: SynchronousMultiplexing,
{
    fn new(ctx: &Context<S>) -> Result<Self> {
        let mut topics = vec![];
        for id in [
            topics::SENSOR_READING.id,
            topics::STATE_ESTIMATE.id,
            topics::TORQUE_COMMAND.id,
        ] {
            topics.push((id, ctx.board_entry(id)?, None));
        }
        Ok(WarmupBarrier {
            topics,
            late_logged: false,
        })
    }

    /// The standby of a topic warming up at cycle k, if any.
    fn warming(a: &ActiveSource, k: u64) -> Option<u32> {
        (a.before != a.after && a.switch_cycle != u64::MAX && k < a.switch_cycle).then_some(a.after)
    }

    /// Opens a watch where a warm-up has begun, drops it where none is going on; called
    /// before state k is published, so a watch sees the standby's answer to it.
    fn update(&mut self, ctx: &Context<S>, k: u64) -> Result<()> {
        for (id, entry, watch) in &mut self.topics {
            let warming = Self::warming(&entry.get(), k).is_some();
            match (warming, watch.is_some()) {
                (true, false) => *watch = Some(open_watch(ctx, *id)?),
                (false, true) => *watch = None,
                _ => {}
            }
        }
        Ok(())
    }

    /// Waits (at most `timeout` in all) until every warming standby has answered cycle k.
    fn wait_for(&mut self, k: u64, timeout: Duration) {
        let until = std::time::Instant::now() + timeout;
        for (_, entry, watch) in &mut self.topics {
            let (Some(standby), Some(w)) = (Self::warming(&entry.get(), k), watch.as_mut()) else {
                continue;
            };
            while w.newest(standby).is_none_or(|c| c < k) {
                let left = until.saturating_duration_since(std::time::Instant::now());
                if left.is_zero() {
                    if !self.late_logged {
                        self.late_logged = true;
                        tracing::warn!(
                            "plant: {} did not answer cycle {k} of its warm-up in {timeout:?}; \
                             going on without it",
                            twip_interfaces::source_name(standby)
                        );
                    }
                    break;
                }
                w.wait(left);
            }
        }
    }
}

fn open_watch<S: Service + 'static>(ctx: &Context<S>, id: u32) -> Result<Box<dyn Watch>>
where
    Listener<S>: SynchronousMultiplexing,
{
    fn make<S: Service + 'static, T: WireSample>(
        ctx: &Context<S>,
        topic: twip_interfaces::Topic<T>,
    ) -> Result<Box<dyn Watch>> {
        ctx.check_subscription(topic.name)?;
        let sub = crate::runtime::open_pubsub(&ctx.node, topic)?
            .subscriber_builder()
            .buffer_size(twip_interfaces::limits::SUBSCRIBER_MAX_BUFFER)
            .create()
            .map_err(|e| Error::Ipc(format!("watching {}: {e:?}", topic.name)))?;
        let listener = crate::runtime::open_event(&ctx.node, topic.name)?
            .listener_builder()
            .create()
            .map_err(|e| Error::Ipc(format!("watching {}: {e:?}", topic.name)))?;
        Ok(Box::new(TopicWatch {
            sub,
            listener,
            newest: Vec::with_capacity(4),
        }))
    }
    match id {
        x if x == topics::SENSOR_READING.id => make(ctx, topics::SENSOR_READING),
        x if x == topics::STATE_ESTIMATE.id => make(ctx, topics::STATE_ESTIMATE),
        _ => make(ctx, topics::TORQUE_COMMAND),
    }
}

/// What the plant's loop waits on besides its clock: the motor's voltages, the recorder's
/// acks, the arbitration gate, the launcher's life and the stop requests, in one wait.
struct Waits<S: Service> {
    volt_listener: Listener<S>,
    ack_listener: Option<Listener<S>>,
    ack_rx: Option<Receiver<S, twip_interfaces::RecordAck>>,
    gate: Option<Gate<S>>,
    barrier: Option<WarmupBarrier<S>>,
    waiter: FdWaiter,
    volt_bit: u32,
    ack_bit: Option<u32>,
    gate_bit: Option<u32>,
    launcher_bit: Option<u32>,
    stop_bit: u32,
    launcher: Option<twip_rt::waiter::PidFd>,
    stop_port: crate::runtime::StopPort<S>,
}

pub fn run<S: Service + 'static>(mut ctx: Context<S>) -> Result<FinalReport<PlantFigures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let plan = ctx.plan.clone();
    let steps = plan
        .launch
        .run
        .duration_s
        .map(|d| (d * plan.launch.run.rate_hz).round() as u64);
    let Input {
        listener: volt_listener,
        rx: volt_in,
    } = ctx.subscriber(topics::MOTOR_VOLTAGE)?;
    let mut lp = Loop {
        sim: PlantSimulator::for_plan(&plan)?,
        state_out: ctx.publisher(topics::PLANT_STATE)?,
        volt_in,
        voltage: [0.0, 0.0],
        voltage_cycle: None,
        late: 0,
        late_cycles: Vec::with_capacity(MAX_LATE_CYCLES),
        overruns: 0,
        next_status_ns: 0,
        final_step: steps,
        actuator_timeout_cycles: plan.launch.motor.watchdog_periods as u64,
        devices: if plan.launch.plant.emulate_devices {
            Some(EmulatedDevices::open(&plan)?)
        } else {
            None
        },
    };
    let mut waits = open_waits(&mut ctx, volt_listener)?;
    ctx.ready()?;
    let mut allocations = twip_rt::allocations::SteadyStateWatch::default();
    match plan.clock() {
        Clock::Realtime => run_realtime(&mut lp, &mut ctx, &waits, &mut allocations, steps)?,
        Clock::Lockstep => run_lockstep(&mut lp, &mut ctx, &mut waits, &mut allocations, steps)?,
    }
    Ok(final_report(&ctx, lp, &allocations))
}

/// Opens what the loop waits on (see [`Waits`]).
fn open_waits<S: Service + 'static>(
    ctx: &mut Context<S>,
    volt_listener: Listener<S>,
) -> Result<Waits<S>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let plan = ctx.plan.clone();
    // With a recorder in lockstep, step k also waits for the row of cycle k to be written.
    let (ack_listener, ack_rx) = if plan.has_role(Role::Recorder) && plan.clock() == Clock::Lockstep
    {
        let Input { listener, rx } = ctx.subscriber(topics::RECORD_ACK)?;
        (Some(listener), Some(rx))
    } else {
        (None, None)
    };
    let gate = match plan.clock() {
        Clock::Lockstep => Some(Gate {
            entry: ctx.board_entry(GATE_KEY)?,
            listener: crate::runtime::open_event(&ctx.node, topics::ARBITRATION)?
                .listener_builder()
                .create()
                .map_err(|e| Error::Ipc(format!("listening to the arbitration board: {e:?}")))?,
        }),
        Clock::Realtime => None,
    };
    let barrier = match plan.clock() {
        Clock::Lockstep => Some(WarmupBarrier::new(ctx)?),
        Clock::Realtime => None,
    };
    // One wait on the motor's voltage, the recorder's acks, the arbitration gate, the
    // launcher's life and the stop requests (lockstep; realtime checks the last two only).
    let mut waiter = FdWaiter::default();
    let volt_bit = waiter.add(&volt_listener)?;
    let ack_bit = ack_listener.as_ref().map(|l| waiter.add(l)).transpose()?;
    let gate_bit = gate.as_ref().map(|g| waiter.add(&g.listener)).transpose()?;
    let launcher = ctx.take_launcher_watch();
    let launcher_bit = launcher.as_ref().map(|l| waiter.add(l)).transpose()?;
    let stop_port = ctx.take_stop_port()?;
    let stop_bit = waiter.add(&stop_port.listener)?;
    Ok(Waits {
        volt_listener,
        ack_listener,
        ack_rx,
        gate,
        barrier,
        waiter,
        volt_bit,
        ack_bit,
        gate_bit,
        launcher_bit,
        stop_bit,
        launcher,
        stop_port,
    })
}

/// Realtime: a step every period against absolute deadlines, with the newest voltage.
fn run_realtime<S: Service + 'static>(
    lp: &mut Loop<S>,
    ctx: &mut Context<S>,
    waits: &Waits<S>,
    allocations: &mut twip_rt::allocations::SteadyStateWatch,
    steps: Option<u64>,
) -> Result<()>
where
    Listener<S>: SynchronousMultiplexing,
{
    let done = |lp: &Loop<S>| steps.is_some_and(|n| lp.sim.step_index() >= n);
    let mut stop_signal = false;
    lp.publish_state();
    let mut stop_check = StopCheck::new(&waits.stop_port, waits.launcher.as_ref())?;
    let mut schedule = PeriodicSchedule::start(ctx.plan.period_ns());
    while !done(lp) && !stop_signal {
        schedule.sleep();
        // Signals and queued wake-ups, without blocking.
        stop_signal = stop_check.now(&waits.stop_port, waits.launcher.as_ref())?;
        clear_wakeups(&waits.volt_listener);
        let k = lp.sim.step_index();
        if !lp.take_voltages(k) && lp.voltage_cycle != Some(k) {
            lp.late(k);
        }
        if lp
            .voltage_cycle
            .is_some_and(|c| c + lp.actuator_timeout_cycles < k)
        {
            lp.voltage = [0.0, 0.0];
        }
        lp.step();
        lp.publish_state();
        allocations.cycle_done(k);
        // More than a whole period behind: an overrun, counted, and re-anchored instead of
        // bursting steps to catch up.
        schedule.advance();
        lp.overruns = schedule.overruns;
        lp.status(ctx);
    }
    Ok(())
}

/// Lockstep: publish state k, wait for the voltage of cycle k (and the recorder's row),
/// step; hold at the gate while the launcher starts a swap's instance.
fn run_lockstep<S: Service + 'static>(
    lp: &mut Loop<S>,
    ctx: &mut Context<S>,
    w: &mut Waits<S>,
    allocations: &mut twip_rt::allocations::SteadyStateWatch,
    steps: Option<u64>,
) -> Result<()>
where
    Listener<S>: SynchronousMultiplexing,
{
    let done = |lp: &Loop<S>| steps.is_some_and(|n| lp.sim.step_index() >= n);
    let mut stop_signal = false;
    let mut acked: Option<u64> = None;
    let spin_ns = ctx.plan.section(Role::Plant).rt().spin_us as u64 * 1000;
    let mut waited = Duration::ZERO;
    let mut published = false;
    let mut holding = false;
    let mut resync_seen = w.gate.as_ref().map(|g| g.resync()).unwrap_or(0);
    while !done(lp) && !stop_signal {
        let k = lp.sim.step_index();
        let gate_open = w.gate.as_ref().is_none_or(|g| g.open_for(k));
        if !published && gate_open {
            if let Some(b) = w.barrier.as_mut() {
                b.update(ctx, k)?;
            }
            lp.publish_state();
            published = true;
            holding = false;
        }
        if !published && !holding {
            // The launcher starts a swap's new instance now, with the pipeline quiet, so it
            // sees every input from this cycle on: the same on every run. The status first: it
            // tells the launcher the cycle of the hold.
            holding = true;
            lp.next_status_ns = 0;
            lp.status(ctx);
            ctx.notify_lifecycle(GATE_HOLD_EVENT)?;
        }
        if let (Some(l), Some(rx)) = (&w.ack_listener, w.ack_rx.as_mut()) {
            clear_wakeups(l);
            rx.drain(|s| acked = Some(s.header.cycle));
        }
        let recorded = w.ack_rx.is_none() || acked.is_some_and(|c| c >= k);
        let commanded = published && (lp.take_voltages(k) || lp.voltage_cycle == Some(k));
        if commanded && recorded {
            waited = Duration::ZERO;
            if let Some(b) = w.barrier.as_mut() {
                b.wait_for(k, LOCKSTEP_SIDE_WAIT);
            }
            lp.step();
            allocations.cycle_done(k);
            published = false;
            lp.status(ctx);
            continue;
        }
        let mut woke = false;
        let mut stop = false;
        let mut board_changed = false;

        if spin_ns > 0 {
            spin_for_input(|| lp.volt_in.has_samples(), spin_ns);
        }
        // Wakes for the status too: the launcher takes a silent plant for hung.
        let r = w.waiter.wait(STATUS_PERIOD.as_nanos() as u64)?;
        if let Wake::Ready(bits) = r {
            let has = |b: Option<u32>| b.is_some_and(|b| bits & b != 0);
            woke |= bits & w.volt_bit != 0 || has(w.ack_bit);
            board_changed |= has(w.gate_bit);
            stop |= bits & w.stop_bit != 0 || has(w.launcher_bit);
        }
        lp.status(ctx);
        woke |= board_changed;
        let resync = w.gate.as_ref().map(|g| g.resync()).unwrap_or(resync_seen);
        if board_changed && resync != resync_seen {
            resync_seen = resync;
            if published {
                // A restarted component became active while the loop stood still: the state
                // it needs was published before it existed. Publish it again.
                tracing::info!(
                    "plant: publishing the state of cycle {k} again for a restarted component"
                );
                lp.publish_state();
            }
        }
        clear_wakeups(&w.volt_listener);
        if let Some(g) = &w.gate {
            clear_wakeups(&g.listener);
        }
        match r {
            // Interrupted is any other EINTR (a debugger, SIGSTOP then SIGCONT): no stop.
            Wake::TerminationRequested => stop_signal = true,
            _ if stop
                && (w.stop_port.requested()
                    || w.launcher
                        .as_ref()
                        .is_some_and(|l| l.wait_exited(Duration::ZERO))) =>
            {
                stop_signal = true
            }
            _ => {
                if !woke && !holding {
                    let before = waited;
                    waited += STATUS_PERIOD;
                    if waited.as_millis() / LOCKSTEP_STALL.as_millis()
                        > before.as_millis() / LOCKSTEP_STALL.as_millis()
                    {
                        tracing::warn!(
                            "plant: waiting {waited:?} for the motor command of cycle {k}"
                        );
                    }
                    if waited >= LOCKSTEP_GIVE_UP {
                        return Err(Error::Runtime(format!(
                            "lockstep stalled: no motor command for cycle {k} in {waited:?}"
                        )));
                    }
                }
            }
        }
    }
    if done(lp) && !published {
        // The last state of the run (FLAG_FINAL), past any gate.
        lp.publish_state();
    }
    Ok(())
}

/// The plant's final report: the trajectory's figures and the loop's counters.
fn final_report<S: Service>(
    ctx: &Context<S>,
    lp: Loop<S>,
    allocations: &twip_rt::allocations::SteadyStateWatch,
) -> FinalReport<PlantFigures> {
    let inputs = lp.volt_in.stats();
    let mut plant = lp.sim.report();
    plant.late_commands = lp.late;
    plant.late_cycles = lp.late_cycles;
    plant.overruns = lp.overruns;
    let device_errors = lp
        .devices
        .as_ref()
        .map_or(0, |d| d.write_errors + d.read_errors);
    FinalReport {
        faults: device_errors,
        role: ctx.role.name().into(),
        instance: ctx.instance,
        pid: std::process::id(),
        cycles: lp.sim.step_index(),
        missed_deadlines: lp.late + lp.overruns,
        seq_gaps: inputs.seq_gaps,
        intruders: crate::runtime::intruder_reports(&inputs),
        steady_allocations: allocations.figures(),
        cpu_s: Some(twip_rt::clock::process_cpu_s()),
        activations: vec![],
        latency: Default::default(),
        rt: None,
        cycle_breakdown: None,
        figures: PlantFigures { plant },
    }
}
