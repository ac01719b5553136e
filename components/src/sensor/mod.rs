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
mod stage;

pub use mock::SimulatedImuEncoder;
pub use stage::{SensorInProcess, SensorStage};

/// The sensor as this crate runs it.
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Sensor,
    process: |ctx, rt| crate::runtime::finish(node::run(ctx), rt),
    in_process: Some(|plan| Ok(Box::new(SensorInProcess::from_plan(plan)?))),
};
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
