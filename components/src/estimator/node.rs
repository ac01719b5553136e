//! Estimator process: wakes on each sensor reading, publishes the state estimate.

use super::{StateEstimator, TiltKalmanFilter, TruthPassthrough};
use crate::Result;
use crate::plan::Implementation;
use crate::runtime::{Context, Emit, Latest, Stage, run_stage};
use twip_interfaces::{
    FLAG_FAULT, PlantState, SensorReading, StateEstimate, TorqueCommand, topics,
};

struct EstimatorStage {
    estimator: Box<dyn StateEstimator>,
    torque: Latest<TorqueCommand>,
    truth: Option<Latest<PlantState>>,
    faults: u64,
    last_tilt: f64,
}

impl Stage for EstimatorStage {
    type In = SensorReading;
    type Out = StateEstimate;

    fn process(&mut self, reading: &SensorReading, out: &mut StateEstimate) -> Emit {
        // The command of the previous cycle is the newest one: it was sent before the plant
        // stepped to this reading's cycle.
        let tau = self.torque.update().map(|c| c.torque_nm).unwrap_or(0.0);
        let cycle = reading.header.cycle;
        let truth = self
            .truth
            .as_mut()
            .and_then(|t| t.for_cycle(cycle).copied());
        let ok = self.estimator.estimate(reading, tau, truth.as_ref(), out);
        if !ok {
            self.faults += 1;
            out.header.flags |= FLAG_FAULT;
        }
        self.last_tilt = out.x[2];
        Emit::Publish
    }

    fn status(&self, s: &mut twip_interfaces::ComponentStatus) {
        s.tilt_rad = self.last_tilt;
    }

    fn faults(&self) -> u64 {
        self.faults
    }

    fn side_gaps(&self) -> u64 {
        self.torque.seq_gaps()
    }
}

/// The estimator a plan asks for.
pub fn build_estimator(plan: &crate::plan::Plan) -> Box<dyn StateEstimator> {
    let cfg = &plan.launch.estimator;
    match cfg.implementation {
        Implementation::Real => Box::new(TiltKalmanFilter::new(
            &plan.params,
            plan.period_s(),
            cfg.process_noise_torque_nm,
            cfg.accel_tilt_std_rad,
            cfg.design_model == crate::plan::DesignModel::WithMotors,
        )),
        Implementation::Mock => Box::new(TruthPassthrough),
    }
}

pub fn run(ctx: Context) -> Result<()> {
    let estimator = build_estimator(&ctx.plan);
    let truth = if estimator.needs_truth() {
        Some(ctx.latest(topics::PLANT_STATE)?)
    } else {
        None
    };
    let stage = EstimatorStage {
        estimator,
        torque: ctx.latest(topics::TORQUE_COMMAND)?,
        truth,
        faults: 0,
        last_tilt: f64::NAN,
    };
    run_stage(
        ctx,
        topics::SENSOR_READING,
        Some(topics::STATE_ESTIMATE),
        stage,
    )
}
