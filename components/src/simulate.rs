//! Headless truth simulation (`twip simulate`): a launch's roles run in one process in the
//! lockstep order of the pipeline — plant (with the plan's unmodelled effects) → sensor →
//! estimator → control law (+ excitation) → motor output → plant — using the same pure role
//! implementations the component processes run, and every cycle becomes a run-log row.
//! In one process there is nothing to lose and no wake-up to wait for: a 60 s log takes well
//! under a second, which the diagnosis self-check needs for its many cases.

use crate::controller::{Excitation, SafetyEnvelope};
use crate::motor::TorqueToVoltage;
use crate::plan::{Implementation, Plan};
use crate::plant::PlantSimulator;
use crate::sensor::{SensorAcquisition, SimulatedImuEncoder};
use crate::{Error, Result};
use twip_interfaces::{PlantState, SensorReading, StateEstimate};
use twip_model::runlog::LogRow;
use twip_model::sensors;

/// What a run needs that its launch file does not say.
pub fn check(plan: &Plan) -> Result<()> {
    if plan.launch.run.duration_s.is_none() {
        return Err(Error::Config(format!(
            "{}: a headless simulation needs run.duration_s (or --duration)",
            plan.launch_file
        )));
    }
    if plan.launch.sensor.executable.is_some()
        || plan.launch.estimator.executable.is_some()
        || plan.launch.controller.executable.is_some()
        || plan.launch.motor.executable.is_some()
        || plan.launch.plant.executable.is_some()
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
    check(plan)?;
    let dt = plan.period_s();
    let steps =
        (plan.launch.run.duration_s.unwrap_or(0.0) * plan.launch.run.rate_hz).round() as u64;
    let p = &plan.params;
    let mut plant = PlantSimulator::with_effects(p, &plan.launch.plant, dt, &plan.effects);
    if plan.launch.sensor.implementation != Implementation::Mock {
        return Err(Error::Config(
            "the real sensor needs hardware drivers".into(),
        ));
    }
    let mut sensor = SimulatedImuEncoder::new(
        p.clone(),
        plan.launch.run.seed,
        plan.launch.sensor.noise_scale,
    )
    .with_gyro_bias(plan.effects.gyro_bias.map(|g| g.bias).unwrap_or(0.0));
    let mut estimator = crate::estimator::node::build_estimator(plan);
    let mut law = crate::controller::node::build_law(plan)?;
    let c = &plan.launch.controller;
    let mut envelope = SafetyEnvelope::new(c.torque_limit_nm, c.fall_cutoff_rad, c.rearm_below_rad);
    let excitation = c
        .excitation
        .as_ref()
        .map(|x| Excitation::new(x, plan.launch.run.seed));
    let convert = TorqueToVoltage::new(p, c.torque_limit_nm);
    let mut rows = Vec::with_capacity(steps as usize);
    let mut last_torque = 0.0;
    for k in 0..steps {
        let t = k as f64 * dt;
        let mut truth = PlantState::default();
        plant.fill(&mut truth);
        truth.header.cycle = k;
        let mut reading = SensorReading::default();
        sensor.acquire(&truth, &mut reading);
        let mut est = StateEstimate::default();
        let ok = estimator.estimate(&reading, last_torque, Some(&truth), &mut est);
        let exc = excitation.as_ref().map(|e| e.at(t)).unwrap_or(0.0);
        let (o, rearmed) = envelope.apply(&est.x, !ok, || law.torque(t, &est.x) + exc);
        if rearmed {
            law.reset();
        }
        last_torque = o.torque_nm;
        let (v, _, bad) = convert.convert(o.torque_nm);
        let v = if bad || !o.armed { 0.0 } else { v };
        let s = &p.sensors;
        rows.push(LogRow {
            t,
            voltage: v,
            tilt: sensors::tilt_from_accel(s, reading.accel_x_v, reading.accel_y_v),
            tilt_rate: sensors::rate_from_gyro(s, reading.gyro_v),
            encoder_angle: 0.5
                * (sensors::angle_from_counts(s, reading.encoder_counts[0])
                    + sensors::angle_from_counts(s, reading.encoder_counts[1])),
            torque_cmd: Some(o.torque_nm),
            battery_voltage: None,
        });
        plant.step([v, v]);
    }
    Ok(rows)
}
