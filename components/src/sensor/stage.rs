//! The sensor role as every executor runs it.

use super::*;
use crate::plan::{Implementation, Plan};
use crate::simulate::{Board, InProcess, SimulationTruth, Tick};
use crate::{Error, Result};
use twip_interfaces::topics;

/// The sensor role, as every executor runs it: the acquisition the plan names. Pure.
#[derive(Debug, Clone)]
pub struct SensorStage<A: SensorAcquisition = SimulatedImuEncoder>(pub A);

impl SensorStage {
    /// The sensor a plan asks for (the mock, with the plan's gyro bias if it has one); the
    /// real one needs hardware drivers and is refused here, once, for every executor.
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        let cfg = &plan.launch.sensor;
        if cfg.implementation != Implementation::Mock {
            // The real sensor is a periodic source of its own (`node::run`), not a stage an
            // executor steps: refused here, for `twip simulate` and the reproduction.
            return Err(Error::Config(
                "the real sensor (driver \"iio\") reads the robot's devices on its own clock: it runs in `twip launch` with clock = \"realtime\", not in a headless simulation".into(),
            ));
        }
        Ok(SensorStage(SimulatedImuEncoder::from_plan(plan)))
    }
}

impl<A: SensorAcquisition> SensorStage<A> {
    pub fn acquire(&mut self, truth: &PlantState, out: &mut SensorReading) {
        self.0.acquire(truth, out);
    }
}

/// The sensor in one process: samples the plant's state of the cycle.
pub struct SensorInProcess {
    stage: SensorStage,
    /// The simulated gyro's bias when it sampled (before the sample's random walk).
    bias_at_sample: f64,
}

impl SensorInProcess {
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        Ok(SensorInProcess {
            stage: SensorStage::from_plan(plan)?,
            bias_at_sample: 0.0,
        })
    }
}

impl InProcess for SensorInProcess {
    fn cycle(&mut self, tick: Tick, board: &mut Board) {
        let Some(truth) = board.get(topics::PLANT_STATE).copied() else {
            return;
        };
        let mut reading: SensorReading = tick.sample();
        self.bias_at_sample = self.stage.0.gyro_bias();
        self.stage.acquire(&truth, &mut reading);
        board.put(topics::SENSOR_READING, reading);
    }

    fn truth(&self, truth: &mut SimulationTruth) {
        truth.gyro_bias_rad_s = self.bias_at_sample;
    }
}
