//! The sensor role as every executor runs it.

use super::*;
use crate::plan::{Implementation, Plan};
use crate::{Error, Result};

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
