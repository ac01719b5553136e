//! State estimation: raw readings → x = [θ1, θ1', θ2, θ2'].
//!
//! Real: [`TiltKalmanFilter`], a Kalman filter on the linear model fed with the thesis's
//! conversions of the raw readings. Mock: [`TruthPassthrough`], a perfect estimator that
//! passes the simulator's true state through.

mod kalman;
pub mod node;
mod truth;

pub use kalman::TiltKalmanFilter;
pub use truth::TruthPassthrough;
use twip_interfaces::{PlantState, SensorReading, StateEstimate};

pub trait StateEstimator {
    /// Whether `estimate` needs the simulator's true state (only a desktop mock does).
    fn needs_truth(&self) -> bool {
        false
    }
    /// Estimates the state at the reading's cycle. `applied_torque` is the torque commanded
    /// for the previous cycle (the input of the prediction), `truth` the simulator's state of
    /// this cycle when available. Returns false when the reading was unusable (non-finite):
    /// `out` then holds the prediction and is flagged faulty by the caller.
    fn estimate(
        &mut self,
        reading: &SensorReading,
        applied_torque: f64,
        truth: Option<&PlantState>,
        out: &mut StateEstimate,
    ) -> bool;
}
