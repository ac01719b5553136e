//! Set-point process. The scripted path wakes on the plant's state in simulation (its time
//! is the plant's cycle, so a lockstep run is deterministic) and keeps its own period on the
//! robot, where there is no plant.

use super::{ScriptedPath, SetpointFigures};
use crate::Result;
use crate::runtime::{Context, Emit, FinalReport, Reactor, Source, run_reactor, run_source};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{PlantState, Role, VelocityCommand, topics};

struct SetpointNode {
    path: ScriptedPath,
    period_s: f64,
    figures: SetpointFigures,
}

impl SetpointNode {
    fn command(&mut self, cycle: u64, out: &mut VelocityCommand) -> Emit {
        if !self.path.fill(cycle as f64 * self.period_s, out) {
            return Emit::Skip;
        }
        self.figures.commands += 1;
        self.figures.max_abs_forward_m_s =
            self.figures.max_abs_forward_m_s.max(out.forward_m_s.abs());
        Emit::Publish
    }
}

impl Reactor for SetpointNode {
    type In = PlantState;
    type Out = VelocityCommand;
    type Figures = SetpointFigures;
    const ORIGINATES: bool = true;

    fn process(&mut self, state: &PlantState, out: &mut VelocityCommand) -> Emit {
        self.command(state.header.cycle, out)
    }

    fn figures(&self) -> SetpointFigures {
        self.figures
    }
}

impl Source for SetpointNode {
    type Out = VelocityCommand;
    type Figures = SetpointFigures;

    fn produce(&mut self, cycle: u64, out: &mut VelocityCommand) -> Emit {
        self.command(cycle, out)
    }

    fn figures(&self) -> SetpointFigures {
        self.figures
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport<SetpointFigures>>
where
    Listener<S>: SynchronousMultiplexing,
{
    let node = SetpointNode {
        path: ScriptedPath::new(&ctx.plan.launch.setpoint),
        period_s: ctx.plan.period_s(),
        figures: SetpointFigures::default(),
    };
    if ctx.plan.has_role(Role::Plant) {
        run_reactor(ctx, topics::PLANT_STATE, Some(topics::SETPOINT), node)
    } else {
        run_source(ctx, topics::SETPOINT, node)
    }
}
