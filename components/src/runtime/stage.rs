//! The stage loop: one triggering input, one output, deadlines, takeovers at a swap, status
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
) -> Result<FinalReport<St::Figures>>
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
    Ok(FinalReport {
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
        rt: None,
        figures: stage.figures(),
    })
}
