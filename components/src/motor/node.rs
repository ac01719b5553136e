//! Motor-output process: wakes on each torque command, publishes the motor voltages; 0 V when
//! commands stop (watchdog) and when it is told to stop.

use super::{MotorDriver, MotorWatchdog, SimulatedMotorDriver, TorqueToVoltage};
use crate::plan::Implementation;
use crate::runtime::{Context, Emit, FinalReport, Stage, run_stage};
use crate::{Error, Result};
use twip_interfaces::{FLAG_FAULT, MotorVoltage, TorqueCommand, topics};

struct MotorStage<D: MotorDriver> {
    driver: D,
    convert: TorqueToVoltage,
    watchdog: MotorWatchdog,
    watchdog_periods: u32,
    faults: u64,
}

impl<D: MotorDriver> MotorStage<D> {
    fn zero(&mut self, out: &mut MotorVoltage) {
        self.driver.disable();
        out.voltage_v = [0.0, 0.0];
    }
}

impl<D: MotorDriver> Stage for MotorStage<D> {
    type In = TorqueCommand;
    type Out = MotorVoltage;

    fn process(&mut self, cmd: &TorqueCommand, out: &mut MotorVoltage) -> Emit {
        self.watchdog.feed();
        let (v, clamped, bad) = self.convert.convert(cmd.torque_nm);
        // A disarmed controller (fallen robot) means 0 V, whatever torque it sent.
        if bad || cmd.header.flags & FLAG_FAULT != 0 || cmd.armed == 0 {
            if bad {
                self.faults += 1;
            }
            out.header.flags |= FLAG_FAULT;
            self.zero(out);
        } else {
            self.driver.apply([v, v]);
            out.voltage_v = [v, v];
            out.clamped = clamped as u32;
        }
        Emit::Publish
    }

    fn on_deadline(&mut self, out: &mut MotorVoltage) -> Emit {
        self.watchdog.expire();
        out.watchdog = 1;
        self.zero(out);
        Emit::Publish
    }

    fn on_stop(&mut self, out: &mut MotorVoltage) -> Emit {
        self.zero(out);
        Emit::Publish
    }

    fn report(&self, r: &mut FinalReport) {
        r.watchdog_trips = Some(self.watchdog.trips);
    }

    fn faults(&self) -> u64 {
        self.faults
    }

    fn deadline_periods(&self) -> u32 {
        self.watchdog_periods
    }
}

pub fn run(ctx: Context) -> Result<()> {
    let cfg = &ctx.plan.launch.motor;
    if cfg.implementation != Implementation::Mock {
        return Err(Error::Config(
            "the real motor output needs hardware drivers twip does not have yet".into(),
        ));
    }
    let stage = MotorStage {
        driver: SimulatedMotorDriver::default(),
        convert: TorqueToVoltage::new(&ctx.plan.params, ctx.plan.launch.controller.torque_limit_nm),
        watchdog: MotorWatchdog::default(),
        watchdog_periods: cfg.watchdog_periods,
        faults: 0,
    };
    run_stage(
        ctx,
        topics::TORQUE_COMMAND,
        Some(topics::MOTOR_VOLTAGE),
        stage,
    )
}
