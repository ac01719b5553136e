//! Estimator process: wakes on each sensor reading of the active sensor, publishes the state
//! estimate.

use super::EstimatorStage;
use crate::Result;
use crate::runtime::{Context, Emit, FinalReport, InputStats, Latest, Stage, run_stage};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{
    ComponentStatus, PlantState, SensorReading, StateEstimate, TorqueCommand, topics,
};

struct EstimatorNode<S: Service> {
    stage: EstimatorStage,
    torque: Latest<S, TorqueCommand>,
    truth: Option<Latest<S, PlantState>>,
}

impl<S: Service> Stage for EstimatorNode<S> {
    type In = SensorReading;
    type Out = StateEstimate;
    const TAKES_OVER: bool = true;

    fn process(&mut self, reading: &SensorReading, out: &mut StateEstimate) -> Emit {
        // The command of the previous cycle is the newest one: it was sent before the plant
        // stepped to this reading's cycle.
        let tau = self.torque.update().map(|c| c.torque_nm).unwrap_or(0.0);
        let cycle = reading.header.cycle;
        let truth = self
            .truth
            .as_mut()
            .and_then(|t| t.for_cycle(cycle).copied());
        self.stage.estimate(reading, tau, truth.as_ref(), out);
        Emit::Publish
    }

    fn on_activate(&mut self, cycle: u64, previous: Option<&StateEstimate>) {
        if let Some(p) = previous {
            self.stage.take_over(cycle, p);
        }
    }

    fn status(&self, s: &mut ComponentStatus) {
        s.tilt_rad = self.stage.last_tilt;
    }

    fn faults(&self) -> u64 {
        self.stage.faults
    }

    fn side_inputs(&self) -> InputStats {
        let mut s = self.torque.stats();
        if let Some(t) = &self.truth {
            s.merge(&t.stats());
        }
        s
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport>
where
    Listener<S>: SynchronousMultiplexing,
{
    let stage = EstimatorStage::from_plan(&ctx.plan);
    let truth = if stage.needs_truth() {
        Some(ctx.latest(topics::PLANT_STATE)?)
    } else {
        None
    };
    let node = EstimatorNode {
        stage,
        torque: ctx.latest(topics::TORQUE_COMMAND)?,
        truth,
    };
    run_stage(
        ctx,
        topics::SENSOR_READING,
        Some(topics::STATE_ESTIMATE),
        node,
    )
}
