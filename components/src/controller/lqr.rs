use super::ControlLaw;
use crate::plan::{DesignModel, LqrConfig};
use nalgebra::{RowVector4, Vector4};
use twip_model::ModelError;
use twip_model::dynamics::PlantModel;
use twip_model::linear::LinearModel;
use twip_model::lqr::{bryson, dlqr};
use twip_model::params::Params;

/// τ = −K·x with K from the discrete Riccati equation of the ZOH-discretised design model.
#[derive(Debug, Clone)]
pub struct LqrLaw {
    pub k: RowVector4<f64>,
}

impl LqrLaw {
    pub fn design(params: &Params, cfg: &LqrConfig, dt: f64) -> Result<LqrLaw, ModelError> {
        let model = match cfg.design_model {
            DesignModel::Thesis => PlantModel::design(params),
            DesignModel::WithMotors => PlantModel::with_motors(params),
        };
        let dm = LinearModel::upright(&model).discretize(dt);
        let (q, r) = bryson(cfg.max_state, cfg.max_torque_nm)?;
        let sol = dlqr(&dm, &q, r)?;
        Ok(LqrLaw { k: sol.k })
    }
}

impl ControlLaw for LqrLaw {
    fn torque(&mut self, _t_s: f64, x: &[f64; 4]) -> f64 {
        -(self.k * Vector4::from(*x))[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaning_forward_drives_forward() {
        let mut law = LqrLaw::design(&Params::thesis(), &LqrConfig::default(), 1e-3).unwrap();
        assert!(law.k[2] < 0.0, "K = {}", law.k);
        assert!(law.torque(0.0, &[0.0, 0.0, 0.05, 0.0]) > 0.0);
        assert!(law.torque(0.0, &[0.0, 0.0, 0.0, -0.5]) < 0.0);
    }
}
