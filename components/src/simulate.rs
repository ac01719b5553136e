//! Headless truth simulation (`twip simulate`): a launch's roles run in one process in the
//! lockstep order of the pipeline — plant (with the plan's unmodelled effects) → set-point
//! (when the launch has one) → sensor → estimator → control law (+ excitation) → motor
//! output → plant — using the same pure role
//! implementations the component processes run, and every cycle becomes a run-log row.
//! In one process there is nothing to lose and no wake-up to wait for: a 60 s log takes well
//! under a second, which the diagnosis self-check needs for its many cases.

use crate::controller::ControllerStage;
use crate::estimator::EstimatorStage;
use crate::motor::MotorStage;
use crate::plan::Plan;
use crate::plant::PlantSimulator;
use crate::recorder::log_row;
use crate::sensor::SensorStage;
use crate::setpoint::ScriptedPath;
use crate::{Error, Result};
use twip_interfaces::{
    MotorVoltage, PlantState, Role, SensorReading, StateEstimate, TorqueCommand, VelocityCommand,
    graph,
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

/// The order one cycle runs the roles in, which must be the graph's pipeline order (the
/// observers, which only read the loop, aside: the caller's `each` is the recorder); a test
/// holds it.
pub const CYCLE_ORDER: [Role; 6] = [
    Role::Plant,
    Role::Setpoint,
    Role::Sensor,
    Role::Estimator,
    Role::Controller,
    Role::Motor,
];

/// Runs the plan to its duration, handing every cycle to `each`.
pub fn simulate_with(plan: &Plan, mut each: impl FnMut(&Cycle)) -> Result<()> {
    check(plan)?;
    let dt = plan.period_s();
    let steps =
        (plan.launch.run.duration_s.unwrap_or(0.0) * plan.launch.run.rate_hz).round() as u64;
    let mut plant = PlantSimulator::for_plan(plan)?;
    let mut sensor = SensorStage::from_plan(plan)?;
    let mut estimator = EstimatorStage::from_plan(plan);
    let mut controller = ControllerStage::from_plan(plan)?;
    let mut motor = MotorStage::from_plan(plan)?;
    let path = plan
        .has_role(Role::Setpoint)
        .then(|| ScriptedPath::new(&plan.launch.setpoint));
    // The newest command published (the process's Latest): its age decides the dead-man rule.
    let mut newest_setpoint: Option<VelocityCommand> = None;
    let mut last_torque = 0.0;
    for k in 0..steps {
        // Each sample starts as the harness makes it: default, with the cycle of its input.
        let mut truth = PlantState::default();
        plant.fill(&mut truth);
        truth.header.cycle = k;
        if let Some(path) = &path {
            let mut sp = VelocityCommand::default();
            sp.header.cycle = k;
            if path.fill(k as f64 * dt, &mut sp) {
                newest_setpoint = Some(sp);
            }
            let aged = newest_setpoint.map(|c| (c, (k - c.header.cycle) as f64 * dt));
            controller.set_point(k, aged.as_ref().map(|(c, age)| (c, *age)));
        }
        let mut reading = SensorReading::default();
        reading.header.cycle = k;
        let gyro_bias = sensor.0.gyro_bias();
        sensor.acquire(&truth, &mut reading);
        let mut est = StateEstimate::default();
        est.header.cycle = k;
        estimator.estimate(&reading, last_torque, Some(&truth), &mut est);
        let mut cmd = TorqueCommand::default();
        cmd.header.cycle = k;
        controller.command(&est, &mut cmd);
        let applied = last_torque;
        last_torque = cmd.torque_nm;
        let mut volt = MotorVoltage::default();
        volt.header.cycle = k;
        motor.command(&cmd, &mut volt);
        let row = log_row(
            &plan.params,
            k as f64 * dt,
            &reading,
            cmd.torque_nm,
            volt.voltage_v[0],
        );
        each(&Cycle {
            truth: &truth,
            reading: &reading,
            applied_torque_nm: applied,
            estimate: &est,
            command: &cmd,
            gyro_bias_rad_s: gyro_bias,
            row: &row,
        });
        plant.step(volt.voltage_v);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cycle_runs_the_roles_in_the_graphs_order() {
        let pipeline: Vec<Role> = graph::GRAPH
            .iter()
            .filter(|n| !n.observer)
            .map(|n| n.role)
            .collect();
        assert_eq!(pipeline, CYCLE_ORDER);
        // And each woken role's input is written by a role before it.
        for (i, r) in CYCLE_ORDER.iter().enumerate().skip(1) {
            let input = graph::node(*r).wake.input().unwrap();
            assert!(
                CYCLE_ORDER[..i]
                    .iter()
                    .any(|w| graph::node(*w).publishes(input.name)),
                "{r:?}"
            );
        }
    }
}
