//! State estimation: raw readings → x = [θ1, θ1', θ2, θ2'].
//!
//! Real: [`TiltKalmanFilter`], a Kalman filter on the linear model fed with the thesis's
//! conversions of the raw readings. Mock: [`TruthPassthrough`], a perfect estimator that
//! passes the simulator's true state through.

mod kalman;
pub mod node;
mod truth;

use crate::plan::{DesignModel, Implementation, Plan};
pub use kalman::TiltKalmanFilter;
pub use truth::TruthPassthrough;
use twip_interfaces::{FLAG_FAULT, PlantState, SensorReading, StateEstimate};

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
    /// Continue from another estimator's estimate of the previous cycle (a swap): the next
    /// estimate starts from it instead of this estimator's own state.
    fn take_over(&mut self, _previous: &StateEstimate) {}
}

/// The estimator role, as every executor runs it: the estimator the plan names, flagging the
/// estimates it could not make. Pure.
pub struct EstimatorStage {
    estimator: Box<dyn StateEstimator>,
    pub faults: u64,
    pub last_tilt: f64,
}

impl EstimatorStage {
    pub fn from_plan(plan: &Plan) -> Self {
        let cfg = &plan.launch.estimator;
        let estimator: Box<dyn StateEstimator> = match cfg.implementation {
            Implementation::Real => Box::new(TiltKalmanFilter::new(
                &plan.params,
                plan.period_s(),
                cfg.process_noise_torque_nm,
                cfg.accel_tilt_std_rad,
                cfg.design_model == DesignModel::WithMotors,
            )),
            Implementation::Mock => Box::new(TruthPassthrough),
        };
        EstimatorStage {
            estimator,
            faults: 0,
            last_tilt: f64::NAN,
        }
    }

    pub fn needs_truth(&self) -> bool {
        self.estimator.needs_truth()
    }

    /// One cycle; an estimate that could not be made is flagged `FLAG_FAULT`.
    pub fn estimate(
        &mut self,
        reading: &SensorReading,
        applied_torque: f64,
        truth: Option<&PlantState>,
        out: &mut StateEstimate,
    ) {
        if !self.estimator.estimate(reading, applied_torque, truth, out) {
            self.faults += 1;
            out.header.flags |= FLAG_FAULT;
        }
        self.last_tilt = out.x[2];
    }

    /// Continue from the replaced estimator's estimate, if it is of the cycle just before
    /// `cycle` and usable (after an outage this estimator starts from its own state).
    pub fn take_over(&mut self, cycle: u64, previous: &StateEstimate) {
        let usable =
            previous.header.flags & FLAG_FAULT == 0 && previous.x.iter().all(|v| v.is_finite());
        if previous.header.cycle + 1 == cycle && usable {
            self.estimator.take_over(previous);
        }
    }
}
