//! Sensor acquisition process: wakes on the plant's true state, publishes raw readings.

use super::{SensorAcquisition, SimulatedImuEncoder};
use crate::plan::Implementation;
use crate::runtime::{Context, Emit, Stage, run_stage};
use crate::{Error, Result};
use twip_interfaces::{PlantState, SensorReading, topics};

struct SensorStage<S: SensorAcquisition>(S);

impl<S: SensorAcquisition> Stage for SensorStage<S> {
    type In = PlantState;
    type Out = SensorReading;
    const ORIGINATES: bool = true;

    fn process(&mut self, truth: &PlantState, out: &mut SensorReading) -> Emit {
        self.0.acquire(truth, out);
        Emit::Publish
    }
}

pub fn run(ctx: Context) -> Result<()> {
    let cfg = &ctx.plan.launch.sensor;
    if cfg.implementation != Implementation::Mock {
        return Err(Error::Config(
            "the real sensor acquisition needs hardware drivers twip does not have yet".into(),
        ));
    }
    let sensor = SimulatedImuEncoder::new(
        ctx.plan.params.clone(),
        ctx.plan.launch.run.seed,
        cfg.noise_scale,
    )
    .with_gyro_bias(ctx.plan.effects.gyro_bias.map(|g| g.bias).unwrap_or(0.0));
    run_stage(
        ctx,
        topics::PLANT_STATE,
        Some(topics::SENSOR_READING),
        SensorStage(sensor),
    )
}
