//! Discrete-time LQR on the full state x = [θ1, θ1', θ2, θ2'] (Bryson's rule, residual check,
//! closed-loop stability); the Riccati solver is [`crate::feedback::dlqr`].

use crate::ModelError;
use crate::linear::DiscreteModel;
use nalgebra::{DMatrix, DVector, Matrix4, RowVector4, Vector4};

/// State-feedback gain τ = −K·x and the Riccati solution P.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrSolution {
    pub k: RowVector4<f64>,
    pub p: Matrix4<f64>,
    /// ‖AᵀPA − P − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q‖∞ / max(1, ‖P‖∞).
    pub residual: f64,
}

/// Bryson's rule: Q = diag(1/x_max²), R = 1/u_max².
pub fn bryson(x_max: [f64; 4], u_max: f64) -> Result<(Matrix4<f64>, f64), ModelError> {
    if x_max
        .iter()
        .chain([u_max].iter())
        .any(|v| !(v.is_finite() && *v > 0.0))
    {
        return Err(ModelError::Numerical(format!(
            "Bryson's rule needs finite maxima > 0, got state {x_max:?} and input {u_max}"
        )));
    }
    let q = Matrix4::from_diagonal(&Vector4::from_iterator(x_max.iter().map(|m| 1.0 / (m * m))));
    Ok((q, 1.0 / (u_max * u_max)))
}

/// Solves the DARE for (Ad, Bd, Q, R) on the full state and returns the optimal gain (the
/// solver itself is [`crate::feedback::dlqr`], for any state dimension).
pub fn dlqr(model: &DiscreteModel, q: &Matrix4<f64>, r: f64) -> Result<LqrSolution, ModelError> {
    let m = crate::feedback::Model {
        a: DMatrix::from_fn(4, 4, |i, j| model.ad[(i, j)]),
        b: DVector::from_fn(4, |i, _| model.bd[i]),
    };
    let qd = DMatrix::from_fn(4, 4, |i, j| q[(i, j)]);
    let (k, p, residual) = crate::feedback::dlqr(&m, &qd, r)?;
    Ok(LqrSolution {
        k: RowVector4::from_fn(|_, j| k[j]),
        p: Matrix4::from_fn(|i, j| p[(i, j)]),
        residual,
    })
}

/// Relative residual of the DARE at P.
pub fn dare_residual(model: &DiscreteModel, q: &Matrix4<f64>, r: f64, p: &Matrix4<f64>) -> f64 {
    let (a, b) = (model.ad, model.bd);
    let s = r + (b.transpose() * p * b)[(0, 0)];
    let pb = a.transpose() * p * b;
    let res = a.transpose() * p * a - p - pb * pb.transpose() / s + q;
    res.abs().max() / p.abs().max().max(1.0)
}

/// Spectral radius of Ad − Bd·K (< 1: the discrete closed loop is stable).
pub fn closed_loop_spectral_radius(model: &DiscreteModel, k: &RowVector4<f64>) -> f64 {
    let acl = model.ad - model.bd * k;
    acl.complex_eigenvalues()
        .iter()
        .map(|c| c.norm())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Params;
    use crate::dynamics::{Inputs, PlantModel, State};
    use crate::linear::LinearModel;

    fn default_lqr() -> (DiscreteModel, LqrSolution) {
        let p = Params::thesis();
        let dm = LinearModel::upright(&PlantModel::design(&p)).discretize(1e-3);
        let (q, r) = bryson([1.0, 5.0, 0.05, 0.5], 2.5).unwrap();
        let sol = dlqr(&dm, &q, r).unwrap();
        (dm, sol)
    }

    #[test]
    fn riccati_residual_is_tiny_and_known_scalar_case_matches() {
        let (_, sol) = default_lqr();
        assert!(sol.residual < 1e-9, "residual {}", sol.residual);
        // Known case: a decoupled system whose first state is a scalar integrator x' = u
        // discretised with dt = 1 (a = 1, b = 1), Q = R = 1: P solves P = P − P²/(1+P) + 1,
        // i.e. P² − P − 1 = 0, P = golden ratio; K = P/(1+P).
        let mut ad = Matrix4::identity() * 0.5;
        ad[(0, 0)] = 1.0;
        // Couple the other states weakly so (A, B) stays controllable.
        ad[(1, 0)] = 1.0;
        ad[(2, 1)] = 1.0;
        ad[(3, 2)] = 1.0;
        let dm = DiscreteModel {
            ad,
            bd: Vector4::new(1.0, 0.0, 0.0, 0.0),
            dt: 1.0,
        };
        let q = Matrix4::from_diagonal(&Vector4::new(1.0, 0.0, 0.0, 0.0));
        let sol = dlqr(&dm, &q, 1.0).unwrap();
        let phi = (1.0 + 5f64.sqrt()) / 2.0;
        assert!((sol.p[(0, 0)] - phi).abs() < 1e-12, "P00 {}", sol.p[(0, 0)]);
        assert!((sol.k[0] - phi / (1.0 + phi)).abs() < 1e-12);
    }

    #[test]
    fn lqr_stabilises_the_linear_model() {
        let (dm, sol) = default_lqr();
        let open = closed_loop_spectral_radius(&dm, &RowVector4::zeros());
        assert!(open > 1.0, "open loop must be unstable: {open}");
        let rho = closed_loop_spectral_radius(&dm, &sol.k);
        assert!(rho < 1.0, "closed-loop spectral radius {rho}");
    }

    #[test]
    fn lqr_designed_on_the_thesis_model_balances_the_nonlinear_robot_with_motors() {
        // Designed without back-EMF (as the thesis did) and applied to the robot as built.
        let (_, sol) = default_lqr();
        let p = Params::thesis();
        let plant = PlantModel::with_motors(&p);
        let gain = p.motor.count as f64 * p.motor.torque_constant_nm_a / p.motor.resistance_ohm;
        // 0.05 rad: from 0.15 rad gravity alone (a·θ2 ≈ 2.1 N·m) nearly uses up the 2.5 N·m limit.
        let mut x = State::new(0.0, 0.0, 0.05, 0.0);
        let mut max_tilt: f64 = 0.0;
        for _ in 0..5_000 {
            let tau = (-(sol.k * x)[0]).clamp(-2.5, 2.5);
            let v = tau / gain;
            x = plant.rk4_step(
                &x,
                &Inputs {
                    voltage_v: [v, v],
                    ..Default::default()
                },
                1e-3,
            );
            max_tilt = max_tilt.max(x[2].abs());
        }
        assert!(max_tilt < 0.06, "max tilt {max_tilt}");
        assert!(x[2].abs() < 1e-3 && x[3].abs() < 1e-2, "final {x}");
    }

    #[test]
    fn bad_weights_are_rejected() {
        let (dm, _) = default_lqr();
        assert!(dlqr(&dm, &Matrix4::identity(), 0.0).is_err());
        assert!(dlqr(&dm, &(-Matrix4::identity()), 1.0).is_err());
        assert!(bryson([1.0, 0.0, 1.0, 1.0], 1.0).is_err());
    }
}
