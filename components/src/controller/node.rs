//! Control-law process: wakes on each state estimate of the active estimator, publishes the
//! torque command.

use super::{ControllerFigures, ControllerStage};
use crate::Result;
use crate::runtime::{Context, Emit, FinalReport, Reactor, run_reactor};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{ComponentStatus, StateEstimate, TorqueCommand, topics};

struct ControllerNode(ControllerStage);

impl Reactor for ControllerNode {
    type In = StateEstimate;
    type Out = TorqueCommand;
    type Figures = ControllerFigures;
    const TAKES_OVER: bool = true;

    fn process(&mut self, est: &StateEstimate, out: &mut TorqueCommand) -> Emit {
        self.0.command(est, out);
        Emit::Publish
    }

    fn on_activate(&mut self, cycle: u64, previous: Option<&TorqueCommand>) {
        if let Some(p) = previous {
            self.0.take_over(cycle, p);
        }
    }

    fn status(&self, s: &mut ComponentStatus) {
        s.torque_nm = self.0.last_torque;
    }

    fn figures(&self) -> ControllerFigures {
        ControllerFigures {
            max_abs_torque_nm: self.0.max_abs_torque,
            disarm_events: self.0.disarm_events(),
            takeover_offset_nm: self.0.takeover_offset_nm,
        }
    }

    fn faults(&self) -> u64 {
        self.0.faults
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport<ControllerFigures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let stage = ControllerStage::from_plan(&ctx.plan)?;
    let what = stage.law().describe();
    if !what.is_empty() {
        tracing::info!("{}: {what}", ctx.plan.launch.controller.law.name());
    }
    run_reactor(
        ctx,
        topics::STATE_ESTIMATE,
        Some(topics::TORQUE_COMMAND),
        ControllerNode(stage),
    )
}
