//! Set-point process. It wakes on the plant's state in simulation (its time is the plant's
//! cycle, so a scripted lockstep run is deterministic) and keeps its own period on the robot,
//! where there is no plant. The mock plays the launch file's script; the real one relays the
//! commands sent from outside the launch (`twip teleop`), by the wall clock whatever the
//! loop's clock: a person at a keyboard lives in real time.

use super::{ScriptedPath, SetpointFigures, TeleopRelay};
use crate::Result;
use crate::plan::Implementation;
use crate::runtime::{
    Context, Emit, FinalReport, Reactor, Receiver, Source, run_reactor, run_source,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{ComponentStatus, PlantState, Role, VelocityCommand, topics};
use twip_rt::clock::monotonic_ns;

enum Commands<S: Service> {
    Scripted(ScriptedPath),
    Relayed {
        relay: TeleopRelay,
        outside: Box<Receiver<S, VelocityCommand>>,
    },
}

struct SetpointNode<S: Service> {
    commands: Commands<S>,
    /// The command in force (None while there is none: the robot is told nothing).
    last: Option<(f64, f64)>,
    period_s: f64,
    figures: SetpointFigures,
}

impl<S: Service> SetpointNode<S> {
    fn command(&mut self, cycle: u64, out: &mut VelocityCommand) -> Emit {
        let holds = match &mut self.commands {
            Commands::Scripted(path) => path.fill(cycle as f64 * self.period_s, out),
            Commands::Relayed { relay, outside } => {
                let now = monotonic_ns();
                while let Some(c) = outside.try_next() {
                    relay.receive(&c, now);
                }
                let holds = relay.fill(now, out);
                let c = relay.counts;
                self.figures.received_from_outside = c.received;
                self.figures.link_losses = c.link_losses;
                holds
            }
        };
        if !holds {
            self.last = None;
            return Emit::Skip;
        }
        self.last = Some((out.forward_m_s, out.yaw_rate_rad_s));
        self.figures.commands += 1;
        self.figures.max_abs_forward_m_s =
            self.figures.max_abs_forward_m_s.max(out.forward_m_s.abs());
        Emit::Publish
    }
}

impl<S: Service> Reactor for SetpointNode<S> {
    type In = PlantState;
    type Out = VelocityCommand;
    type Figures = SetpointFigures;
    const ORIGINATES: bool = true;

    fn process(&mut self, state: &PlantState, out: &mut VelocityCommand) -> Emit {
        self.command(state.header.cycle, out)
    }

    fn status(&self, s: &mut ComponentStatus) {
        if let Some((forward, yaw)) = self.last {
            s.speed_m_s = forward;
            s.yaw_rate_rad_s = yaw;
        }
    }

    fn figures(&self) -> SetpointFigures {
        self.figures
    }
}

impl<S: Service> Source for SetpointNode<S> {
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
    let cfg = &ctx.plan.launch.setpoint;
    let commands = match cfg.implementation {
        Implementation::Mock => Commands::Scripted(ScriptedPath::new(cfg)),
        Implementation::Real => {
            tracing::info!(
                "setpoint: relaying the commands of `twip teleop` (topic {})",
                topics::TELEOP.name
            );
            Commands::Relayed {
                relay: TeleopRelay::default(),
                outside: Box::new(ctx.receiver(topics::TELEOP, 16)?),
            }
        }
    };
    let node = SetpointNode {
        commands,
        last: None,
        period_s: ctx.plan.period_s(),
        figures: SetpointFigures::default(),
    };
    if ctx.plan.has_role(Role::Plant) {
        run_reactor(ctx, topics::PLANT_STATE, Some(topics::SETPOINT), node)
    } else {
        run_source(ctx, topics::SETPOINT, node)
    }
}
