//! Linearisation at upright and zero-order-hold discretisation, on the full state in fixed
//! 4×4 matrices: the source of every linear model, and what the Kalman filter runs on in the
//! control cycle (no allocation). Design on any state subset, with its controllability test,
//! LQR and pole placement, is [`crate::feedback`], built from this.

use crate::dynamics::PlantModel;
use nalgebra::{Matrix4, SMatrix, Vector4};

/// Continuous linear model dx/dt = A·x + B·τ on x = [θ1, θ1', θ2, θ2'] with input τ, the torque
/// on the wheels.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    pub a: Matrix4<f64>,
    pub b: Vector4<f64>,
}

/// Discrete model `x[k+1] = Ad·x[k] + Bd·τ[k]` (τ held over the period).
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteModel {
    pub ad: Matrix4<f64>,
    pub bd: Vector4<f64>,
    pub dt: f64,
}

impl LinearModel {
    /// Linearises `model` at the upright equilibrium x = 0. The viscous damping on θ2' − θ1' is
    /// the bearing loss plus, if the model has voltage-driven motors, their back-EMF
    /// (count·Kt·Ke/R); the input stays the motor torque τ = count·(Kt/R)·V at zero speed.
    pub fn upright(model: &PlantModel) -> LinearModel {
        let c = model.bearing_damping
            + model
                .motor
                .map(|m| m.count as f64 * m.kt * m.ke / m.resistance)
                .unwrap_or(0.0);
        let (h1, h2, h3, a) = (model.h1, model.h2, model.h3, model.a);
        let d = h1 * h2 - h3 * h3;
        // M0·q'' = [τ + c(θ2' − θ1'), −τ − c(θ2' − θ1') + a·θ2], M0 = [[H1, H3], [H3, H2]].
        // With M0⁻¹ = [[H2, −H3], [−H3, H1]]/D:
        //   θ1'' = ((H2 + H3)(τ + cΔ) − H3·a·θ2)/D,  θ2'' = (−(H1 + H3)(τ + cΔ) + H1·a·θ2)/D.
        let k1 = (h2 + h3) / d;
        let k2 = -(h1 + h3) / d;
        #[rustfmt::skip]
        let a_mat = Matrix4::new(
            0.0, 1.0, 0.0, 0.0,
            0.0, -k1 * c, -h3 * a / d, k1 * c,
            0.0, 0.0, 0.0, 1.0,
            0.0, -k2 * c, h1 * a / d, k2 * c,
        );
        LinearModel {
            a: a_mat,
            b: Vector4::new(0.0, k1, 0.0, k2),
        }
    }

    /// The same dynamics with a torque on the body (a push) as the input: it enters the body's
    /// equation only, so B = M0⁻¹·[0, 1] = [0, −H3/D, 0, H1/D].
    pub fn body_disturbance(&self, model: &PlantModel) -> LinearModel {
        let d = model.h1 * model.h2 - model.h3 * model.h3;
        LinearModel {
            a: self.a,
            b: Vector4::new(0.0, -model.h3 / d, 0.0, model.h1 / d),
        }
    }

    /// Exact zero-order-hold discretisation: exp([[A, B], [0, 0]]·dt) = [[Ad, Bd], [0, 1]].
    pub fn discretize(&self, dt: f64) -> DiscreteModel {
        let mut m = SMatrix::<f64, 5, 5>::zeros();
        m.fixed_view_mut::<4, 4>(0, 0).copy_from(&(self.a * dt));
        m.fixed_view_mut::<4, 1>(0, 4).copy_from(&(self.b * dt));
        let e = m.exp();
        DiscreteModel {
            ad: e.fixed_view::<4, 4>(0, 0).into_owned(),
            bd: e.fixed_view::<4, 1>(0, 4).into_owned(),
            dt,
        }
    }

    /// Eigenvalues (open-loop poles) as (re, im).
    pub fn poles(&self) -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = self
            .a
            .complex_eigenvalues()
            .iter()
            .map(|c| (c.re, c.im))
            .collect();
        v.sort_by(|x, y| y.0.total_cmp(&x.0));
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Params;
    use crate::dynamics::{Inputs, State};

    fn finite_difference_jacobians(model: &PlantModel) -> (Matrix4<f64>, Vector4<f64>) {
        let h = 1e-6;
        let mut a = Matrix4::zeros();
        for j in 0..4 {
            let mut xp = State::zeros();
            let mut xm = State::zeros();
            xp[j] = h;
            xm[j] = -h;
            let col = (model.derivatives(&xp, &Inputs::default())
                - model.derivatives(&xm, &Inputs::default()))
                / (2.0 * h);
            a.set_column(j, &col);
        }
        // Input: torque directly, or for a motor model the torque equivalent of a voltage.
        let (up, um) = match &model.motor {
            Some(m) => {
                let v = h * m.resistance / (m.kt * m.count as f64);
                (
                    Inputs {
                        voltage_v: [v, v],
                        ..Default::default()
                    },
                    Inputs {
                        voltage_v: [-v, -v],
                        ..Default::default()
                    },
                )
            }
            None => (
                Inputs {
                    wheel_torque_nm: h,
                    ..Default::default()
                },
                Inputs {
                    wheel_torque_nm: -h,
                    ..Default::default()
                },
            ),
        };
        let b = (model.derivatives(&State::zeros(), &up) - model.derivatives(&State::zeros(), &um))
            / (2.0 * h);
        (a, b)
    }

    #[test]
    fn linearisation_matches_finite_differences_of_the_nonlinear_model() {
        let p = Params::thesis();
        for model in [PlantModel::design(&p), PlantModel::with_motors(&p)] {
            let lin = LinearModel::upright(&model);
            let (a, b) = finite_difference_jacobians(&model);
            assert!((lin.a - a).abs().max() < 1e-6, "A\n{}\nvs\n{}", lin.a, a);
            assert!((lin.b - b).abs().max() < 1e-6, "B {} vs {}", lin.b, b);
        }
    }

    #[test]
    fn open_loop_poles_match_the_checked_notes() {
        // model/THESIS.md: +5.0182, −5.0210, −0.0029373 and, for the full state, a pole at 0 (θ1).
        let lin = LinearModel::upright(&PlantModel::design(&Params::thesis()));
        let poles = lin.poles();
        let re: Vec<f64> = poles.iter().map(|p| p.0).collect();
        assert!((re[0] - 5.0182).abs() < 1e-3, "{re:?}");
        assert!(re[1].abs() < 1e-9, "{re:?}");
        assert!((re[2] + 0.0029373).abs() < 1e-6, "{re:?}");
        assert!((re[3] + 5.0210).abs() < 1e-3, "{re:?}");
    }

    #[test]
    fn zoh_matches_integration_of_the_linear_model() {
        let lin = LinearModel::upright(&PlantModel::design(&Params::thesis()));
        let dm = lin.discretize(1e-3);
        let x0 = Vector4::new(0.1, -0.2, 0.05, 0.3);
        let tau = 0.7;
        // Fine Euler-free reference: RK4 of the linear ODE with 1000 substeps.
        let f = |x: &Vector4<f64>| lin.a * x + lin.b * tau;
        let mut x = x0;
        let h = 1e-6;
        for _ in 0..1000 {
            let k1 = f(&x);
            let k2 = f(&(x + k1 * (h / 2.0)));
            let k3 = f(&(x + k2 * (h / 2.0)));
            let k4 = f(&(x + k3 * h));
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        let xd = dm.ad * x0 + dm.bd * tau;
        assert!((x - xd).abs().max() < 1e-12, "{x} vs {xd}");
    }
}
