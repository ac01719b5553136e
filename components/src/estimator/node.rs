//! Estimator process: wakes on each sensor reading of the active sensor, publishes the state
//! estimate.

use super::{EstimatorReport, EstimatorStage};
use crate::Result;
use crate::plan::Clock;
use crate::runtime::{
    Context, Emit, FinalReport, InputStats, LOCKSTEP_SIDE_WAIT, Latest, Reactor, run_reactor,
};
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
    lockstep: bool,
}

impl<S: Service> Reactor for EstimatorNode<S> {
    type In = SensorReading;
    type Out = StateEstimate;
    type Figures = EstimatorReport;
    const TAKES_OVER: bool = true;

    fn process(&mut self, reading: &SensorReading, out: &mut StateEstimate) -> Emit {
        // The command of the previous cycle: it was sent before the plant stepped to this
        // reading's cycle. Realtime takes the newest; lockstep waits for that very one, so a
        // run repeats bit for bit however loaded the machine is.
        let cycle = reading.header.cycle;
        let tau = match (self.lockstep, cycle) {
            (true, 0) => None,
            (true, k) => self
                .torque
                .for_cycle_waiting(k - 1, LOCKSTEP_SIDE_WAIT)
                .map(|c| c.torque_nm)
                .or_else(|| self.torque.update().map(|c| c.torque_nm)),
            (false, _) => self.torque.update().map(|c| c.torque_nm),
        }
        .unwrap_or(0.0);
        let lockstep = self.lockstep;
        let truth = self.truth.as_mut().and_then(|t| {
            if lockstep {
                t.for_cycle_waiting(cycle, LOCKSTEP_SIDE_WAIT).copied()
            } else {
                t.for_cycle(cycle).copied()
            }
        });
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

    fn figures(&self) -> EstimatorReport {
        EstimatorReport {
            estimator: self.stage.figures(),
        }
    }

    fn side_inputs(&self) -> InputStats {
        let mut s = self.torque.stats();
        if let Some(t) = &self.truth {
            s.merge(&t.stats());
        }
        s
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport<EstimatorReport>>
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
        lockstep: ctx.plan.clock() == Clock::Lockstep,
    };
    run_reactor(
        ctx,
        topics::SENSOR_READING,
        Some(topics::STATE_ESTIMATE),
        node,
    )
}
