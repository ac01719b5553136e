use super::{Estimate, Measurement, StateEstimator};
use twip_interfaces::PlantState;

/// The perfect estimator of desktop runs: the simulator's true state.
#[derive(Debug, Default, Clone)]
pub struct TruthPassthrough;

impl StateEstimator for TruthPassthrough {
    fn needs_truth(&self) -> bool {
        true
    }

    fn estimate(
        &mut self,
        _m: &Measurement,
        _applied_torque: f64,
        truth: Option<&PlantState>,
        out: &mut Estimate,
    ) -> bool {
        match truth {
            Some(t) => {
                out.x = [
                    t.theta1_rad,
                    t.theta1_rate_rad_s,
                    t.theta2_rad,
                    t.theta2_rate_rad_s,
                ];
                out.variance = [0.0; 4];
                out.theta2_accel = t.theta2_accel_rad_s2;
                out.x.iter().all(|v| v.is_finite())
            }
            None => false,
        }
    }
}
