//! Sensor acquisition: produce what the thesis hardware produces (accelerometer x/y and gyro
//! voltages, encoder counts), once per control cycle.
//!
//! Real (driver `iio`): [`iio::IioImuCounterEncoders`], an IIO ADC's inputs and the counter
//! subsystem's encoders (faults flagged), read every period by a periodic source of the
//! harness (`runtime::run_source`): on a robot the sensor starts each cycle. Mock:
//! [`SimulatedImuEncoder`] computes the readings from the simulator's true state, woken by
//! the plant's sample.

pub mod calibration;
pub mod iio;
mod mock;
pub mod node;

use crate::plan::{Implementation, Plan};
use crate::{Error, Result};
pub use mock::SimulatedImuEncoder;
use twip_interfaces::{PlantState, SensorReading};

/// The sensor's own figures in its final report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorFigures {
    /// The real sensor: each encoder's counter (`counterN/countM`), and whether it ever
    /// changed during the run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub encoders: Vec<(String, bool)>,
}

pub trait SensorAcquisition {
    /// Fills `out` with the readings of one cycle. `truth` is the simulator's state the mock
    /// reads; a hardware driver ignores it.
    fn acquire(&mut self, truth: &PlantState, out: &mut SensorReading);
}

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
