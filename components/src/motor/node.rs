//! Motor-output process: wakes on each torque command of the active controller, publishes the
//! motor voltages; 0 V when commands stop (watchdog) and when it is told to stop.

use super::MotorStage;
use crate::Result;
use crate::runtime::{Context, Emit, FinalReport, Stage, monotonic_ns, run_stage};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{MotorVoltage, TorqueCommand, topics};

/// The watchdog fires this fraction of a period before its nominal time, so that the 0 V
/// sample is out within `watchdog_periods` despite the wake-up's own delay.
const WATCHDOG_EARLY_PERIODS: f64 = 0.25;

pub struct MotorNode {
    stage: MotorStage,
    period_ns: f64,
    last_command_ns: u64,
    /// The longest time, in periods, from a last command to the watchdog's 0 V.
    max_watchdog_periods: f64,
}

impl MotorNode {
    pub fn new(stage: MotorStage, period_ns: u64) -> Self {
        MotorNode {
            stage,
            period_ns: period_ns as f64,
            last_command_ns: 0,
            max_watchdog_periods: 0.0,
        }
    }
}

impl Stage for MotorNode {
    type In = TorqueCommand;
    type Out = MotorVoltage;

    fn process(&mut self, cmd: &TorqueCommand, out: &mut MotorVoltage) -> Emit {
        self.last_command_ns = monotonic_ns();
        self.stage.command(cmd, out);
        Emit::Publish
    }

    fn on_deadline(&mut self, out: &mut MotorVoltage) -> Emit {
        let first_trip = !self.stage.watchdog.tripped();
        self.stage.watchdog_expired(out);
        if first_trip && self.last_command_ns != 0 {
            let periods = (monotonic_ns() - self.last_command_ns) as f64 / self.period_ns;
            self.max_watchdog_periods = self.max_watchdog_periods.max(periods);
        }
        Emit::Publish
    }

    fn on_stop(&mut self, out: &mut MotorVoltage) -> Emit {
        self.stage.stop(out);
        Emit::Publish
    }

    fn report(&self, r: &mut FinalReport) {
        r.watchdog_trips = Some(self.stage.watchdog.trips);
        r.source_changes = self.stage.source_changes.clone();
        if self.max_watchdog_periods > 0.0 {
            r.max_watchdog_periods = Some(self.max_watchdog_periods);
        }
    }

    fn faults(&self) -> u64 {
        self.stage.faults
    }

    fn deadline_periods(&self) -> f64 {
        self.stage.watchdog_periods as f64 - WATCHDOG_EARLY_PERIODS
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport>
where
    Listener<S>: SynchronousMultiplexing,
{
    let node = MotorNode::new(MotorStage::from_plan(&ctx.plan)?, ctx.plan.period_ns());
    run_stage(
        ctx,
        topics::TORQUE_COMMAND,
        Some(topics::MOTOR_VOLTAGE),
        node,
    )
}
