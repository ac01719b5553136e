//! The reactor loop (a role woken by its input): one triggering input, one output, deadlines, takeovers at a swap, status
//! reports, where a cycle's time goes, shutdown.

use super::*;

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
pub(crate) struct CycleTimer {
    pub(crate) wake: LatencyHistogram,
    pub(crate) work: LatencyHistogram,
    pub(crate) publish: LatencyHistogram,
}

impl CycleTimer {
    pub(crate) fn record(&mut self, upstream_stamp: u64, received: u64, stamp: u64, sent: u64) {
        // A sample of another clock (none stamped, or replayed) says nothing about the hop.
        if upstream_stamp != 0 && upstream_stamp <= received {
            self.wake.record(received - upstream_stamp);
        }
        self.work.record(stamp.saturating_sub(received));
        self.publish.record(sent.saturating_sub(stamp));
    }

    pub(crate) fn figures(&self) -> Option<CycleBreakdown> {
        (self.work.count() > 0).then(|| CycleBreakdown {
            wake: self.wake.summary(),
            work: self.work.summary(),
            publish: self.publish.summary(),
        })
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
pub trait Reactor {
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
    /// This role's own figures in the final report (its type in its folder).
    type Figures: Serialize + Default;
    fn figures(&self) -> Self::Figures {
        Self::Figures::default()
    }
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

/// A status sample with the fields that do not apply set to NaN.
pub fn status_template(role: Role) -> ComponentStatus {
    ComponentStatus {
        role: role as u32,
        sim_time_s: f64::NAN,
        tilt_rad: f64::NAN,
        torque_nm: f64::NAN,
        speed_m_s: f64::NAN,
        yaw_rate_rad_s: f64::NAN,
        ..Default::default()
    }
}

pub(crate) fn intruder_reports(stats: &InputStats) -> Vec<IntruderReport> {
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

/// Runs a reactor until SIGINT/SIGTERM or a stop event for this instance: wake on input (or
/// its deadline, or the status tick), process every sample of the active source, publish,
/// report. Returns the final report (a process prints it with [`print_final`]).
///
/// The input deadline is kept here, from the last *accepted* sample, not by the wait:
/// samples of a standby instance or an intruder wake this reactor too, and must not feed the
/// watchdog.
pub fn run_reactor<S: IoxService, St: Reactor>(
    mut ctx: Context<S>,
    input_topic: Topic<St::In>,
    output_topic: Option<Topic<St::Out>>,
    stage: St,
) -> Result<FinalReport<St::Figures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let Input { listener, rx } = ctx.subscriber_with_buffer(input_topic, St::INPUT_BUFFER)?;
    // A sink (the recorder) publishes nothing.
    let output = output_topic.map(|t| ctx.publisher(t)).transpose()?;
    // Whether this instance is the active source of its output, cycle by cycle.
    let own = ctx.board_entry(graph::output(ctx.role).id)?;
    // The output topic read back, for the replaced instance's last output at a takeover;
    // only for an instance that starts on standby (a swap's or restart's), since every sample
    // to one more subscriber costs the publisher a queue push.
    let starts_standby = own.get().active_for(0) != ctx.source;
    let previous = match output_topic {
        Some(t) if St::TAKES_OVER && starts_standby => Some(ctx.latest(t)?),
        _ => None,
    };
    // The input, the stop requests and the launcher's life in one wait; its timeout is the
    // input deadline (realtime: the watchdog's; lockstep: only a stall warning) or the status
    // tick, whichever comes first.
    let mut waiter = FdWaiter::default();
    waiter.add(&listener)?;
    let stop_port = ctx.take_stop_port()?;
    let stop_bit = waiter.add(&stop_port.listener)?;
    let launcher = ctx.take_launcher_watch();
    let launcher_bit = launcher.as_ref().map(|l| waiter.add(l)).transpose()?;
    ctx.ready()?;

    let deadline = ctx.input_deadline(stage.deadline_periods()).as_nanos() as u64;
    let now = monotonic_ns();
    let mut lp = ReactorLoop {
        clock: ctx.plan.clock(),
        deadline,
        spin_ns: ctx.plan.section(ctx.role).rt().spin_us as u64 * 1000,
        role: ctx.role,
        me: ctx.source,
        input_name: input_topic.name,
        ctx,
        listener,
        rx,
        output,
        own,
        previous,
        drop_previous: false,
        waiter,
        stop_port,
        stop_bit,
        launcher_bit,
        stage,
        total: LatencyHistogram::new(),
        window: LatencyHistogram::new(),
        allocations: twip_rt::allocations::SteadyStateWatch::default(),
        breakdown: CycleTimer::default(),
        cycles: 0,
        missed: 0,
        stalled: false,
        last_cycle: 0,
        was_active: None,
        retiring: 0,
        input_stats_at_retirement: None,
        activations: vec![],
        upstream_done: false,
        deadline_at: now + deadline,
        next_status: now + STATUS_PERIOD.as_nanos() as u64,
    };
    // Kept alive for the wait (the waiter holds its fd).
    let _launcher = launcher;
    lp.run();
    Ok(lp.finish())
}

/// What one wait of the loop asks for.
enum Next {
    /// Read the inputs (woken by a sample, a timeout or another wake-up).
    Work,
    /// Wait again (a signal that is no stop).
    Again,
    Stop,
}

/// A reactor's loop and its state between cycles.
struct ReactorLoop<S: IoxService, St: Reactor>
where
    Listener<S>: SynchronousMultiplexing,
{
    ctx: Context<S>,
    stage: St,
    listener: Listener<S>,
    rx: Receiver<S, St::In>,
    output: Option<Output<S, St::Out>>,
    /// This instance's output on the arbitration board: is it the active source?
    own: EntryHandle<S, u32, ActiveSource>,
    /// The replaced instance's output, read at a takeover (see [`Reactor::TAKES_OVER`]).
    previous: Option<Latest<S, St::Out>>,
    drop_previous: bool,
    waiter: FdWaiter,
    stop_port: StopPort<S>,
    stop_bit: u32,
    launcher_bit: Option<u32>,
    clock: Clock,
    deadline: u64,
    spin_ns: u64,
    role: Role,
    me: u32,
    input_name: &'static str,
    total: LatencyHistogram,
    window: LatencyHistogram,
    allocations: twip_rt::allocations::SteadyStateWatch,
    breakdown: CycleTimer,
    cycles: u64,
    missed: u64,
    stalled: bool,
    last_cycle: u64,
    was_active: Option<bool>,
    /// Inputs seen since this instance was replaced.
    retiring: u64,
    input_stats_at_retirement: Option<InputStats>,
    activations: Vec<u64>,
    /// Set once an input carried FLAG_FINAL: the run is over upstream, so a missing input is
    /// no longer a missed deadline.
    upstream_done: bool,
    deadline_at: u64,
    next_status: u64,
}

impl<S: IoxService, St: Reactor> ReactorLoop<S, St>
where
    Listener<S>: SynchronousMultiplexing,
{
    fn run(&mut self) {
        loop {
            match self.wait() {
                Next::Stop => break,
                Next::Again => continue,
                Next::Work => {}
            }
            clear_wakeups(&self.listener);
            let mut got = false;
            while let Some(sample) = self.rx.try_next() {
                got = true;
                if self.take(&sample) {
                    return;
                }
            }
            let now = monotonic_ns();
            if got {
                self.stalled = false;
                self.deadline_at = now + self.deadline;
            } else if now >= self.deadline_at {
                self.deadline_at = now + self.deadline;
                if !self.upstream_done {
                    self.input_missing();
                }
            }
            if now >= self.next_status {
                self.next_status = now + STATUS_PERIOD.as_nanos() as u64;
                self.publish_status();
            }
        }
    }

    fn is_active(&self, cycle: u64) -> bool {
        self.own.get().active_for(cycle) == self.me
    }

    /// Waits for an input, a stop, the launcher's end, the deadline or the status tick.
    fn wait(&mut self) -> Next {
        if self.spin_ns > 0 {
            let rx = &self.rx;
            spin_for_input(|| rx.has_samples(), self.spin_ns);
        }
        let now = monotonic_ns();
        let wake_at = self.deadline_at.min(self.next_status);
        let (stop, orphaned) = match self.waiter.wait(wake_at.saturating_sub(now)) {
            Ok(Wake::TerminationRequested) => return Next::Stop,
            // Any other EINTR is no stop: wait again.
            Ok(Wake::Interrupted) => return Next::Again,
            Ok(Wake::Ready(bits)) => (
                bits & self.stop_bit != 0,
                self.launcher_bit.is_some_and(|b| bits & b != 0),
            ),
            Ok(Wake::TimedOut) => (false, false),
            Err(e) => {
                tracing::error!("{}: waiting for input failed: {e}", self.role.name());
                return Next::Stop;
            }
        };
        if (stop && self.stop_port.requested()) || orphaned {
            if orphaned {
                tracing::warn!("{}: the launcher is gone; stopping", source_name(self.me));
            }
            return Next::Stop;
        }
        Next::Work
    }

    /// One input sample: activation or retirement at a swap, the role's work, the output.
    /// True when this instance has retired (replaced, and past its last cycles).
    fn take(&mut self, sample: &St::In) -> bool {
        let received = monotonic_ns();
        self.cycles += 1;
        let h_in = *sample.header();
        self.last_cycle = h_in.cycle;
        let active = self.is_active(h_in.cycle);
        if !active && self.was_active == Some(true) && self.retire() {
            return true;
        }
        if active && self.was_active == Some(false) && self.retiring == 0 {
            self.activate(h_in.cycle);
        }
        if self.retiring == 0 {
            self.was_active = Some(active);
        }
        let mut out = St::Out::default();
        {
            let h_out = out.header_mut();
            h_out.cycle = h_in.cycle;
            h_out.flags |= h_in.flags & FLAG_FINAL;
            if !active {
                h_out.flags |= FLAG_STANDBY;
            }
            self.upstream_done |= h_in.flags & FLAG_FINAL != 0;
            h_out.origin_ns = if St::ORIGINATES {
                monotonic_ns()
            } else {
                h_in.origin_ns
            };
        }
        if self.stage.process(sample, &mut out) == Emit::Publish
            && let Some(stamp) = self.emit(&mut out)
        {
            self.breakdown
                .record(h_in.stamp_ns, received, stamp, monotonic_ns());
        }
        self.allocations.cycle_done(h_in.cycle);
        false
    }

    /// Replaced (a swap's switch cycle has come): this instance's work is done. It leaves a
    /// little after the switch, at the lowest priority, so that its teardown (ports, shared
    /// memory) does not compete with the loop's cycle at the switch itself (measured: 10 of
    /// 20 realtime switch cycles were late when it left at once). True when it leaves.
    fn retire(&mut self) -> bool {
        if self.retiring == 0 {
            // What it lost after this is no loss to the loop: nobody waits for it.
            self.input_stats_at_retirement =
                Some(merged(&self.rx.stats(), &self.stage.side_inputs()));
        }
        self.retiring += 1;
        if self.retiring >= RETIRE_AFTER_CYCLES {
            // SAFETY: setpriority on this process only.
            unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 19) };
            return true;
        }
        false
    }

    /// This instance has become the active source from `cycle` on: it continues from the
    /// replaced instance's output of the cycle before (lockstep: waited for, so that a swap
    /// repeats bit for bit), else its newest.
    fn activate(&mut self, cycle: u64) {
        self.activations.push(cycle);
        let clock = self.clock;
        let prev = self.previous.as_mut().and_then(|p| {
            let k = cycle.checked_sub(1)?;
            match clock {
                Clock::Lockstep => p.for_cycle_waiting(k, LOCKSTEP_SIDE_WAIT).copied(),
                // Not the newest: the replaced instance may already have answered this very
                // cycle.
                Clock::Realtime => p.for_cycle(k).copied(),
            }
            .or_else(|| p.update().copied())
        });
        self.stage.on_activate(cycle, prev.as_ref());
        // Read once; every sample to it costs its publisher a queue push. Dropped at the next
        // status tick, not in the switch cycle (a port's removal is work).
        self.drop_previous = true;
    }

    /// Publishes an output sample and records its latency from the sensor reading behind it.
    fn emit(&mut self, out: &mut St::Out) -> Option<u64> {
        let output = self.output.as_mut()?;
        let stamp = output.publish(out);
        let origin = out.header().origin_ns;
        if origin != 0 && stamp >= origin {
            self.total.record(stamp - origin);
            self.window.record(stamp - origin);
        }
        Some(stamp)
    }

    /// The input missed its deadline: realtime counts it and lets the role act (the motor
    /// output's watchdog); lockstep only warns of a stalled pipeline, once.
    fn input_missing(&mut self) {
        match self.clock {
            Clock::Realtime => {
                if self.cycles > 0 {
                    self.missed += 1;
                }
                // Belongs to the last cycle seen; no sensor reading behind it (origin 0).
                let mut out = St::Out::default();
                out.header_mut().cycle = self.last_cycle;
                if !self.is_active(self.last_cycle) {
                    out.header_mut().flags |= FLAG_STANDBY;
                }
                if self.stage.on_deadline(&mut out) == Emit::Publish {
                    let _ = self.emit(&mut out);
                }
            }
            Clock::Lockstep => {
                if self.cycles > 0 && !self.stalled {
                    self.stalled = true;
                    tracing::warn!(
                        "{}: no `{}` for {:?}: is the pipeline stalled?",
                        source_name(self.me),
                        self.input_name,
                        Duration::from_nanos(self.deadline)
                    );
                }
            }
        }
    }

    /// The periodic status: counters, this window's latency, the role's own fields.
    fn publish_status(&mut self) {
        if self.drop_previous {
            self.previous = None;
            self.drop_previous = false;
        }
        let inputs = merged(&self.rx.stats(), &self.stage.side_inputs());
        let mut s = status_template(self.role);
        s.cycles = self.cycles;
        s.missed_deadlines = self.missed;
        s.seq_gaps = inputs.seq_gaps;
        s.faults = self.stage.faults();
        s.latency_p50_ns = self.window.quantile(0.5);
        s.latency_p99_ns = self.window.quantile(0.99);
        s.latency_max_ns = self.window.quantile(1.0);
        s.active = self.is_active(self.last_cycle) as u32;
        s.intruder_samples = inputs.intruder_samples;
        s.intruder_source = inputs.last_intruder;
        s.last_cycle = self.last_cycle;
        self.window.clear();
        self.stage.status(&mut s);
        self.ctx.publish_status(&mut s);
    }

    /// The last sample (the motor output's 0 V) and the final report.
    fn finish(mut self) -> FinalReport<St::Figures> {
        let mut out = St::Out::default();
        if self.stage.on_stop(&mut out) == Emit::Publish
            && let Some(output) = self.output.as_mut()
        {
            out.header_mut().flags |= FLAG_FINAL;
            if self.own.get().active_for(self.last_cycle) != self.me {
                out.header_mut().flags |= FLAG_STANDBY;
            }
            out.header_mut().cycle = self.last_cycle;
            output.publish(&mut out);
        }
        let inputs = self
            .input_stats_at_retirement
            .unwrap_or_else(|| merged(&self.rx.stats(), &self.stage.side_inputs()));
        FinalReport {
            role: self.role.name().to_string(),
            instance: self.ctx.instance,
            pid: std::process::id(),
            cycles: self.cycles,
            missed_deadlines: self.missed,
            seq_gaps: inputs.seq_gaps,
            faults: self.stage.faults(),
            intruders: intruder_reports(&inputs),
            activations: self.activations,
            latency: self.total.summary(),
            steady_allocations: self.allocations.figures(),
            cpu_s: Some(process_cpu_s()),
            cycle_breakdown: self.breakdown.figures(),
            rt: None,
            figures: self.stage.figures(),
        }
    }
}
