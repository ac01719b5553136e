//! Motor-output process: wakes on each torque command of the active controller, publishes the
//! motor voltages; 0 V when commands stop (watchdog) and when it is told to stop.

use super::{
    AnyMotorDriver, LONG_OUTAGE_PERIODS, MotorDriverFigures, MotorFigures, MotorStage, Outage,
    TorqueSteps, WatchdogFigures,
};
use crate::Result;
use crate::runtime::{Context, Emit, FinalReport, Reactor, run_reactor};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::reader::EntryHandle;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::ActiveSource;
use twip_interfaces::{MotorVoltage, TorqueCommand, topics};
use twip_rt::clock::monotonic_ns;
use twip_rt::latency::LatencyHistogram;

/// The watchdog fires this fraction of a period before its nominal time, so that the 0 V
/// sample is out within `watchdog_periods` despite the wake-up's own delay.
const WATCHDOG_EARLY_PERIODS: f64 = 0.25;

/// The arbitration entries the motor output watches for switches upstream.
type Watched<S> = Vec<(&'static str, EntryHandle<S, u32, ActiveSource>)>;

pub struct MotorNode<S: Service> {
    stage: MotorStage,
    steps: TorqueSteps,
    watched: Watched<S>,
    period_ns: f64,
    last_command_ns: u64,
    last_cycle: u64,
    /// Per outage (its first trip), last command → the watchdog's 0 V, ns.
    trips: LatencyHistogram,
    late_trips: u64,
    /// The trip of the outage going on: (last cycle, periods to 0 V).
    outage: Option<(u64, f64)>,
    long_outages: Vec<Outage>,
}

/// Capacity of the long-outage record (allocated once).
const MAX_OUTAGES: usize = 256;

impl<S: Service> MotorNode<S> {
    /// `watched`: the topics whose switches to watch the torque across (none in unit tests).
    pub fn new(stage: MotorStage, period_ns: u64, watched: Watched<S>) -> Self {
        MotorNode {
            stage,
            steps: TorqueSteps::new(),
            watched,
            period_ns: period_ns as f64,
            last_command_ns: 0,
            last_cycle: 0,
            trips: LatencyHistogram::new(),
            late_trips: 0,
            outage: None,
            long_outages: Vec::with_capacity(MAX_OUTAGES),
        }
    }
}

impl<S: Service> Reactor for MotorNode<S> {
    type In = TorqueCommand;
    type Out = MotorVoltage;
    type Figures = MotorFigures;

    fn process(&mut self, cmd: &TorqueCommand, out: &mut MotorVoltage) -> Emit {
        let now = monotonic_ns();
        if let Some((last_cycle, zero)) = self.outage.take() {
            let length = (now - self.last_command_ns) as f64 / self.period_ns;
            if length >= LONG_OUTAGE_PERIODS && self.long_outages.len() < MAX_OUTAGES {
                self.long_outages.push(Outage {
                    last_cycle,
                    zero_volts_after_periods: zero,
                    length_periods: length,
                });
            }
        }
        self.last_command_ns = now;
        let k = cmd.header.cycle;
        self.last_cycle = k;
        for (topic, e) in &self.watched {
            let a = e.get();
            if a.switch_cycle == k && a.before != a.after {
                self.steps.switch_at(topic, k);
            }
        }
        self.steps.observe(k, cmd.torque_nm);
        self.stage.command(cmd, out);
        Emit::Publish
    }

    fn on_deadline(&mut self, out: &mut MotorVoltage) -> Emit {
        let first_trip = !self.stage.watchdog.tripped();
        self.stage.watchdog_expired(out);
        if first_trip && self.last_command_ns != 0 {
            // Stamped just before the 0 V sample goes out.
            let ns = monotonic_ns() - self.last_command_ns;
            let periods = ns as f64 / self.period_ns;
            self.trips.record(ns);
            if periods > self.stage.watchdog_periods as f64 {
                self.late_trips += 1;
            }
            self.outage = Some((self.last_cycle, periods));
        }
        Emit::Publish
    }

    fn on_stop(&mut self, out: &mut MotorVoltage) -> Emit {
        self.stage.stop(out);
        Emit::Publish
    }

    fn figures(&self) -> MotorFigures {
        let mut driver = MotorDriverFigures {
            errors: self.stage.driver_errors,
            ..Default::default()
        };
        match self.stage.driver() {
            AnyMotorDriver::Simulated(_) => driver.driver = "mock".into(),
            AnyMotorDriver::HBridge(h) => {
                driver.driver = "pwm_sysfs".into();
                driver.duty_writes = h.duty_writes;
                driver.max_duty_ns = h.max_duty_ns;
                driver.dry_run = h.dry_run();
                if let Some((range, faults)) = h.supply_figures() {
                    driver.supply_v = range;
                    driver.supply_faults = faults;
                }
            }
        }
        let mut long_outages = self.long_outages.clone();
        // One still going on at the end (the run stopped while a component was gone).
        if let Some((last_cycle, zero)) = self.outage {
            long_outages.push(Outage {
                last_cycle,
                zero_volts_after_periods: zero,
                length_periods: (monotonic_ns() - self.last_command_ns) as f64 / self.period_ns,
            });
        }
        let taken = self.stage.taken;
        let (p50, p99, max) = self.steps.normal();
        MotorFigures {
            watchdog_trips: self.stage.watchdog.trips,
            motor_driver: driver,
            max_abs_torque_taken_nm: taken.max_abs_torque_nm,
            fall_cutoffs: taken.fall_cutoffs,
            first_fall_cutoff_cycle: taken.first_fall_cutoff_cycle,
            source_changes: self.stage.source_changes.clone(),
            switch_steps: self.steps.switches.clone(),
            torque_steps_nm: [p50, p99, max],
            watchdog_periods: (self.stage.watchdog.trips > 0).then(|| WatchdogFigures {
                p50: self.trips.quantile(0.5) as f64 / self.period_ns,
                max: self.trips.quantile(1.0) as f64 / self.period_ns,
                late: self.late_trips,
            }),
            long_outages,
        }
    }

    fn faults(&self) -> u64 {
        self.stage.faults
    }

    fn deadline_periods(&self) -> f64 {
        self.stage.watchdog_periods as f64 - WATCHDOG_EARLY_PERIODS
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport<MotorFigures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let watched = [
        (topics::SENSOR_READING.name, topics::SENSOR_READING.id),
        (topics::STATE_ESTIMATE.name, topics::STATE_ESTIMATE.id),
        (topics::TORQUE_COMMAND.name, topics::TORQUE_COMMAND.id),
    ]
    .into_iter()
    .map(|(name, id)| Ok((name, ctx.board_entry(id)?)))
    .collect::<Result<Watched<S>>>()?;
    let node = MotorNode::new(
        MotorStage::from_plan(&ctx.plan)?,
        ctx.plan.period_ns(),
        watched,
    );
    run_reactor(
        ctx,
        topics::TORQUE_COMMAND,
        Some(topics::MOTOR_VOLTAGE),
        node,
    )
}
