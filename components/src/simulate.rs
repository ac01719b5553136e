//! Headless truth simulation (`twip simulate`): a launch's roles run in one process in the
//! graph's pipeline order (plant with the plan's unmodelled effects → set-point when the launch
//! has one → sensor → estimator → control law + excitation → motor output, and the plant again
//! with that voltage at the next cycle), each through the same pure role implementation the
//! component processes run, and every cycle becomes a run-log row.
//! In one process there is nothing to lose and no wake-up to wait for: a 60 s log takes well
//! under a second, which the diagnosis self-check needs for its many cases.
//!
//! The executor knows no role by name: it runs [`GRAPH`](twip_interfaces::graph::GRAPH)'s
//! roles, each built by its [`crate::RoleRunner`], and they hand their samples on through a
//! [`Board`] keyed by topic. Only the observer's view (the run-log row, [`Cycle`]) names the
//! topics it reads, as the recorder does.

use crate::plan::Plan;
use crate::recorder::log_row;
use crate::{Error, Result};
use std::any::Any;
use twip_interfaces::{
    MotorVoltage, PlantState, Role, SensorReading, StateEstimate, Topic, TorqueCommand, graph,
    topics,
};
use twip_model::runlog::LogRow;

/// What a run needs that its launch file does not say.
pub fn check(plan: &Plan) -> Result<()> {
    if plan.launch.run.duration_s.is_none() {
        return Err(Error::Config(format!(
            "{}: a headless simulation needs run.duration_s (or --duration)",
            plan.launch_file
        )));
    }
    if plan.launch.motor.implementation != crate::plan::Implementation::Mock {
        return Err(Error::Config(format!(
            "{}: a headless simulation drives the simulator only; the real motor output (motor.implementation = \"real\") runs in `twip launch`",
            plan.launch_file
        )));
    }
    // The observers (the recorder) aside: a headless run writes its own log.
    if graph::GRAPH
        .iter()
        .filter(|n| !n.observer)
        .any(|n| plan.section(n.role).executable().is_some())
    {
        return Err(Error::Config(format!(
            "{}: a headless simulation runs the built-in roles only; external executables need `twip launch --record`",
            plan.launch_file
        )));
    }
    Ok(())
}

/// The cycle a role runs in one process, and how long a cycle is.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    pub cycle: u64,
    pub period_s: f64,
}

impl Tick {
    /// The simulated time of this cycle, s.
    pub fn time_s(&self) -> f64 {
        self.cycle as f64 * self.period_s
    }

    /// A fresh sample of this cycle, as the harness starts each one: default, stamped with
    /// the cycle.
    pub fn sample<T: twip_interfaces::WireSample + Default>(&self) -> T {
        let mut s = T::default();
        s.header_mut().cycle = self.cycle;
        s
    }
}

/// The newest sample of each topic, as one process's roles hand them on (the shared memory's
/// place in a headless run). A role reads what it needs and writes its output; nothing here
/// allocates after a topic's first sample.
#[derive(Default)]
pub struct Board {
    samples: Vec<(&'static str, Box<dyn Any>)>,
}

impl Board {
    /// The newest sample of a topic, if one was written.
    pub fn get<T: 'static>(&self, topic: Topic<T>) -> Option<&T> {
        self.samples
            .iter()
            .find(|(name, _)| *name == topic.name)
            .and_then(|(_, s)| s.downcast_ref())
    }

    /// Writes a topic's newest sample.
    pub fn put<T: 'static>(&mut self, topic: Topic<T>, sample: T) {
        match self
            .samples
            .iter_mut()
            .find(|(name, _)| *name == topic.name)
        {
            Some((_, s)) => match s.downcast_mut() {
                Some(old) => *old = sample,
                None => *s = Box::new(sample),
            },
            None => self.samples.push((topic.name, Box::new(sample))),
        }
    }
}

/// What only a simulation knows about a cycle beyond the plant's state, for the observers.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimulationTruth {
    /// The simulated gyro's bias when it sampled this cycle, rad/s.
    pub gyro_bias_rad_s: f64,
}

/// A role run inside one process: each cycle reads the newest samples it needs from the board
/// and writes its output there. Each role implements it in its folder.
pub trait InProcess {
    fn cycle(&mut self, tick: Tick, board: &mut Board);

    /// Adds what only the simulation knows that this role holds.
    fn truth(&self, _truth: &mut SimulationTruth) {}
}

/// Runs the plan to its duration and returns one log row per control cycle.
pub fn simulate(plan: &Plan) -> Result<Vec<LogRow>> {
    let mut rows = vec![];
    simulate_with(plan, |c| rows.push(*c.row))?;
    Ok(rows)
}

/// One control cycle of a headless run, as [`simulate_with`] hands it out.
pub struct Cycle<'a> {
    pub truth: &'a PlantState,
    pub reading: &'a SensorReading,
    /// The torque commanded in the previous cycle (the estimator's input this cycle).
    pub applied_torque_nm: f64,
    pub estimate: &'a StateEstimate,
    pub command: &'a TorqueCommand,
    /// The simulated gyro's bias this cycle, rad/s.
    pub gyro_bias_rad_s: f64,
    pub row: &'a LogRow,
}

/// The roles a headless run of this plan runs, in the graph's pipeline order (the observers,
/// which only read the loop, aside: the caller's `each` is the recorder).
pub fn cycle_roles(plan: &Plan) -> Vec<Role> {
    graph::GRAPH
        .iter()
        .filter(|n| !n.observer && plan.has_role(n.role))
        .map(|n| n.role)
        .collect()
}

/// Runs the plan to its duration, handing every cycle to `each`.
pub fn simulate_with(plan: &Plan, mut each: impl FnMut(&Cycle)) -> Result<()> {
    check(plan)?;
    let roles = cycle_roles(plan);
    if !roles.contains(&Role::Plant) {
        return Err(Error::Config(format!(
            "{}: a headless simulation needs the plant simulator (plant.implementation = \"mock\")",
            plan.launch_file
        )));
    }
    let mut stages = roles
        .iter()
        .map(|r| match crate::runner(*r).in_process {
            Some(build) => build(plan),
            None => Err(Error::Config(format!(
                "{}: the {} has no step in a headless simulation",
                plan.launch_file,
                graph::node(*r).name
            ))),
        })
        .collect::<Result<Vec<_>>>()?;
    let period_s = plan.period_s();
    let steps =
        (plan.launch.run.duration_s.unwrap_or(0.0) * plan.launch.run.rate_hz).round() as u64;
    let mut board = Board::default();
    for cycle in 0..steps {
        let tick = Tick { cycle, period_s };
        // Read before the control law overwrites it: the torque the estimator is given.
        let applied = board
            .get(topics::TORQUE_COMMAND)
            .map_or(0.0, |c| c.torque_nm);
        for s in &mut stages {
            s.cycle(tick, &mut board);
        }
        let mut truth = SimulationTruth::default();
        for s in &stages {
            s.truth(&mut truth);
        }
        let (Some(state), Some(reading), Some(estimate), Some(command), Some(voltage)) = (
            board.get(topics::PLANT_STATE),
            board.get(topics::SENSOR_READING),
            board.get(topics::STATE_ESTIMATE),
            board.get(topics::TORQUE_COMMAND),
            board.get::<MotorVoltage>(topics::MOTOR_VOLTAGE),
        ) else {
            // Not the user's: the graph gives every one of these topics a writer among the
            // loop's roles, so a missing one is a fault of the executor or a role's step.
            let missing: Vec<&str> = [
                (
                    topics::PLANT_STATE.name,
                    board.get(topics::PLANT_STATE).is_some(),
                ),
                (
                    topics::SENSOR_READING.name,
                    board.get(topics::SENSOR_READING).is_some(),
                ),
                (
                    topics::STATE_ESTIMATE.name,
                    board.get(topics::STATE_ESTIMATE).is_some(),
                ),
                (
                    topics::TORQUE_COMMAND.name,
                    board.get(topics::TORQUE_COMMAND).is_some(),
                ),
                (
                    topics::MOTOR_VOLTAGE.name,
                    board.get(topics::MOTOR_VOLTAGE).is_some(),
                ),
            ]
            .into_iter()
            .filter(|(_, has)| !has)
            .map(|(name, _)| name)
            .collect();
            return Err(Error::Runtime(format!(
                "{}: internal fault of the headless executor: no role wrote {} in cycle {cycle} (roles run: {}); please report it",
                plan.launch_file,
                missing.join(", "),
                roles
                    .iter()
                    .map(|r| graph::node(*r).name)
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        };
        let row = log_row(
            &plan.params,
            tick.time_s(),
            reading,
            command.torque_nm,
            voltage.voltage_v[0],
        );
        each(&Cycle {
            truth: state,
            reading,
            applied_torque_nm: applied,
            estimate,
            command,
            gyro_bias_rad_s: truth.gyro_bias_rad_s,
            row: &row,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_role_reads_what_a_role_before_it_wrote() {
        let pipeline: Vec<Role> = graph::GRAPH
            .iter()
            .filter(|n| !n.observer)
            .map(|n| n.role)
            .collect();
        assert_eq!(
            pipeline[0],
            Role::Plant,
            "the clock of the loop starts a cycle"
        );
        for (i, r) in pipeline.iter().enumerate().skip(1) {
            let input = graph::node(*r).wake.input().unwrap();
            assert!(
                pipeline[..i]
                    .iter()
                    .any(|w| graph::node(*w).publishes(input.name)),
                "{r:?}"
            );
        }
    }

    #[test]
    fn every_role_of_the_loop_runs_in_one_process() {
        for n in graph::GRAPH.iter() {
            assert_eq!(crate::runner(n.role).role, n.role);
            assert_eq!(
                crate::runner(n.role).in_process.is_some(),
                !n.observer,
                "{}",
                n.name
            );
        }
    }

    #[test]
    fn the_board_keeps_the_newest_sample_of_each_topic() {
        let mut b = Board::default();
        assert!(b.get(topics::TORQUE_COMMAND).is_none());
        let command = |torque_nm| TorqueCommand {
            torque_nm,
            ..Default::default()
        };
        b.put(topics::TORQUE_COMMAND, command(1.0));
        b.put(topics::TORQUE_COMMAND, command(2.0));
        b.put(topics::PLANT_STATE, PlantState::default());
        assert_eq!(b.get(topics::TORQUE_COMMAND).unwrap().torque_nm, 2.0);
        assert_eq!(b.samples.len(), 2);
    }
}
