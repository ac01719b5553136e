//! Sensor acquisition process: wakes on the plant's true state, publishes raw readings.

use super::SensorStage;
use crate::Result;
use crate::runtime::{Context, Emit, FinalReport, Stage, run_stage};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;
use twip_interfaces::{PlantState, SensorReading, topics};

struct SensorNode(SensorStage);

impl Stage for SensorNode {
    type In = PlantState;
    type Out = SensorReading;
    const ORIGINATES: bool = true;

    fn process(&mut self, truth: &PlantState, out: &mut SensorReading) -> Emit {
        self.0.acquire(truth, out);
        Emit::Publish
    }
}

pub fn run<S: Service>(ctx: Context<S>) -> Result<FinalReport>
where
    Listener<S>: SynchronousMultiplexing,
{
    let stage = SensorStage::from_plan(&ctx.plan)?;
    run_stage(
        ctx,
        topics::PLANT_STATE,
        Some(topics::SENSOR_READING),
        SensorNode(stage),
    )
}
