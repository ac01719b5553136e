//! A periodic source: a role that starts each cycle itself on its own clock (the real
//! sensor on a robot).

use super::*;

/// A role that starts each cycle itself, on its own clock: the sensor on a robot (nothing
/// upstream wakes it; it reads its devices every period and the loop follows).
pub trait Source {
    type Out: WireSample;
    /// Fills the output of `cycle` (its header's cycle, origin and flags are set).
    fn produce(&mut self, cycle: u64, out: &mut Self::Out) -> Emit;
    /// Role-specific fields of the final report.
    /// This role's own figures in the final report.
    type Figures: Serialize + Default;
    fn figures(&self) -> Self::Figures {
        Self::Figures::default()
    }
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
) -> Result<FinalReport<Src::Figures>>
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
    let own = Some(ctx.board_entry(graph::output(ctx.role).id)?);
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
    Ok(FinalReport {
        role: role.name().to_string(),
        instance: ctx.instance,
        pid: std::process::id(),
        cycles: cycle,
        missed_deadlines: schedule.overruns,
        faults: src.faults(),
        latency: total.summary(),
        steady_allocations: allocations.figures(),
        cpu_s: Some(process_cpu_s()),
        seq_gaps: 0,
        intruders: vec![],
        activations: vec![],
        rt: None,
        cycle_breakdown: None,
        figures: src.figures(),
    })
}
