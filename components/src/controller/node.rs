//! Control-law process: wakes on each state estimate of the active estimator, publishes the
//! torque command; with a set-point, drives toward the newest valid velocity command.

use super::{ControllerFigures, ControllerStage};
use crate::Result;
use crate::plan::Clock;
use crate::runtime::{
    Context, Emit, FinalReport, InputStats, LOCKSTEP_SIDE_WAIT, Latest, Reactor, run_reactor,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{
    ComponentStatus, Role, StateEstimate, TorqueCommand, VelocityCommand, WireSample, topics,
};

struct ControllerNode<S: Service> {
    stage: ControllerStage,
    /// The set-point's commands, when the launch has one.
    setpoints: Option<Latest<S, VelocityCommand>>,
    lockstep: bool,
    /// Lockstep: whether the set-point's command of the last cycle came (so this cycle's is
    /// waited for); true at the start, when its first command is of the first cycle.
    setpoint_alive: bool,
}

impl<S: Service> ControllerNode<S> {
    /// The newest set-point and its age at cycle k. Lockstep: the command of cycle k (the
    /// set-point answers the same plant state as the sensor), waited for from the first
    /// cycle on and as long as each came, so the trajectory never depends on which process
    /// ran first, and a source gone silent (a lost link, a death) costs one wait, not one
    /// per cycle; the age in simulated time. Realtime: the newest arrived, aged by the clock.
    fn set_point(&mut self, est: &StateEstimate) {
        let Some(sp) = &mut self.setpoints else {
            return;
        };
        let k = est.header.cycle;
        let newest = if self.lockstep {
            if self.setpoint_alive {
                // Gone quiet (silent, dead): no more waiting until it speaks again.
                self.setpoint_alive = sp.for_cycle_waiting(k, LOCKSTEP_SIDE_WAIT).is_some();
            } else {
                self.setpoint_alive = sp.for_cycle(k).is_some();
            }
            let period = self.stage.period_s();
            sp.newest()
                .map(|c| (*c, k.saturating_sub(c.header.cycle) as f64 * period))
        } else {
            sp.update().map(|c| {
                let age = est.header.origin_ns.saturating_sub(c.header().stamp_ns);
                (*c, age as f64 * 1e-9)
            })
        };
        self.stage
            .set_point(k, newest.as_ref().map(|(c, age)| (c, *age)));
    }
}

impl<S: Service> Reactor for ControllerNode<S> {
    type In = StateEstimate;
    type Out = TorqueCommand;
    type Figures = ControllerFigures;
    const TAKES_OVER: bool = true;

    fn process(&mut self, est: &StateEstimate, out: &mut TorqueCommand) -> Emit {
        self.set_point(est);
        self.stage.command(est, out);
        Emit::Publish
    }

    fn side_inputs(&self) -> InputStats {
        self.setpoints
            .as_ref()
            .map(|s| s.stats())
            .unwrap_or_default()
    }

    fn on_activate(&mut self, cycle: u64, previous: Option<&TorqueCommand>) {
        if let Some(p) = previous {
            self.stage.take_over(cycle, p);
        }
    }

    fn status(&self, s: &mut ComponentStatus) {
        s.torque_nm = self.stage.last_torque;
    }

    fn figures(&self) -> ControllerFigures {
        let s = &self.stage;
        ControllerFigures {
            max_abs_torque_nm: s.max_abs_torque,
            disarm_events: s.disarm_events(),
            takeover_offset_nm: s.takeover_offset_nm,
            drive: s.tracking().map(|_| s.drive),
            pick_up: s.pick_up().map(|w| super::PickUpFigures {
                events: w.events,
                first_at_s: s.first_pick_up_s,
                max_error_rad_s: w.peak_error_rad_s,
                threshold_rad_s: w.threshold_rad_s(),
            }),
        }
    }

    fn faults(&self) -> u64 {
        self.stage.faults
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
    if let Some(t) = stage.tracking() {
        tracing::info!("controller: {}", t.describe());
    }
    if let Some(y) = stage.yaw_tracking() {
        tracing::info!("controller: {}", y.describe());
    }
    let setpoints = if ctx.plan.has_role(Role::Setpoint) {
        Some(ctx.latest(topics::SETPOINT)?)
    } else {
        None
    };
    let node = ControllerNode {
        stage,
        setpoints,
        lockstep: ctx.plan.clock() == Clock::Lockstep,
        setpoint_alive: true,
    };
    run_reactor(
        ctx,
        topics::STATE_ESTIMATE,
        Some(topics::TORQUE_COMMAND),
        node,
    )
}
