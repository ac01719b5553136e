//! Sensor acquisition: produce what the thesis hardware produces (accelerometer x/y and gyro
//! voltages, encoder counts), once per control cycle.
//!
//! Real: reading the robot's ADC and encoders needs Linux hardware drivers (a later issue);
//! asking for it in a launch file is an error. Mock: [`SimulatedImuEncoder`] computes the
//! readings from the simulator's true state.

mod mock;
pub mod node;

pub use mock::SimulatedImuEncoder;
use twip_interfaces::{PlantState, SensorReading};

pub trait SensorAcquisition {
    /// Fills `out` with the readings of one cycle. `truth` is the simulator's state the mock
    /// reads; a hardware driver ignores it.
    fn acquire(&mut self, truth: &PlantState, out: &mut SensorReading);
}
