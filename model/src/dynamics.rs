//! Nonlinear equations of motion (Lagrange), the DC motor under voltage drive, and RK4.
//!
//! ```text
//! H1·θ1'' + H3·cosθ2·θ2'' − H3·sinθ2·θ2'² = τ + τ_loss
//! H3·cosθ2·θ1'' + H2·θ2'' − a·sinθ2       = −τ − τ_loss + τ_d
//! τ_loss = b·(θ2' − θ1')
//! ```
//! with τ the motor torque on the wheels and τ_d an external torque on the body (a push).
//! Checked form: see `model/THESIS.md` ([`crate::thesis`]).

use crate::Params;
use nalgebra::{Matrix2, Vector2, Vector4};

/// x = [θ1, θ1', θ2, θ2'].
pub type State = Vector4<f64>;

/// Forces acting during one integration step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Inputs {
    /// Voltage per motor (left, right), V. Only used when the motor model is on.
    pub voltage_v: [f64; 2],
    /// Torque on the wheels when driving by torque directly (motor model off), N·m.
    pub wheel_torque_nm: f64,
    /// External torque on the body, N·m.
    pub disturbance_nm: f64,
}

/// The robot: rigid bodies plus optionally the DC motors under voltage drive.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantModel {
    pub h1: f64,
    pub h2: f64,
    pub h3: f64,
    pub a: f64,
    /// Viscous bearing loss b on θ2' − θ1', N·m·s/rad.
    pub bearing_damping: f64,
    /// None: `Inputs::wheel_torque_nm` is the torque. Some: motors driven by `voltage_v`.
    pub motor: Option<VoltageDrive>,
}

/// DC motors under voltage drive: τ = Σ (Kt/R)·(V_i − Ke·ω_rel), ω_rel = θ1' − θ2'.
/// Armature inductance is neglected (the thesis's "electrical response is fast" assumption).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoltageDrive {
    pub count: u32,
    pub kt: f64,
    pub ke: f64,
    pub resistance: f64,
    pub supply_v: f64,
}

impl VoltageDrive {
    pub fn from_params(p: &Params) -> Self {
        VoltageDrive {
            count: p.motor.count,
            kt: p.motor.torque_constant_nm_a,
            ke: p.motor.back_emf_constant_vs,
            resistance: p.motor.resistance_ohm,
            supply_v: p.motor.supply_voltage_v,
        }
    }

    /// Total torque on the wheels, N·m. Voltages beyond the supply are clamped (an H-bridge
    /// cannot exceed its rail).
    pub fn torque(&self, voltage_v: [f64; 2], rel_rate: f64) -> f64 {
        let n = (self.count as usize).clamp(1, 2);
        voltage_v[..n]
            .iter()
            .map(|v| {
                let v = v.clamp(-self.supply_v, self.supply_v);
                self.kt / self.resistance * (v - self.ke * rel_rate)
            })
            .sum()
    }
}

impl PlantModel {
    /// The thesis's design model: torque input, bearing loss b only, no back-EMF.
    pub fn design(p: &Params) -> Self {
        PlantModel {
            h1: p.h1(),
            h2: p.h2(),
            h3: p.h3(),
            a: p.a(),
            bearing_damping: p.body.bearing_damping_nms,
            motor: None,
        }
    }

    /// The robot as built: voltage-driven motors with their back-EMF, and the bearing loss.
    pub fn with_motors(p: &Params) -> Self {
        PlantModel {
            motor: Some(VoltageDrive::from_params(p)),
            ..Self::design(p)
        }
    }

    /// The same bodies without any loss (for energy checks).
    pub fn lossless(p: &Params) -> Self {
        PlantModel {
            bearing_damping: 0.0,
            ..Self::design(p)
        }
    }

    /// Torque the motors put on the wheels in state x, N·m.
    pub fn wheel_torque(&self, x: &State, u: &Inputs) -> f64 {
        match &self.motor {
            Some(m) => m.torque(u.voltage_v, x[1] - x[3]),
            None => u.wheel_torque_nm,
        }
    }

    /// (θ1'', θ2'') in state x.
    pub fn accelerations(&self, x: &State, u: &Inputs) -> (f64, f64) {
        let (s, c) = x[2].sin_cos();
        let tau = self.wheel_torque(x, u);
        let loss = self.bearing_damping * (x[3] - x[1]);
        let m = Matrix2::new(self.h1, self.h3 * c, self.h3 * c, self.h2);
        let rhs = Vector2::new(
            tau + loss + self.h3 * s * x[3] * x[3],
            -tau - loss + self.a * s + u.disturbance_nm,
        );
        // det = H1·H2 − H3²·cos²θ2 ≥ D > 0: the mass matrix is always invertible.
        let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
        let q1 = (m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1]) / det;
        let q2 = (-m[(1, 0)] * rhs[0] + m[(0, 0)] * rhs[1]) / det;
        (q1, q2)
    }

    /// dx/dt.
    pub fn derivatives(&self, x: &State, u: &Inputs) -> State {
        let (q1, q2) = self.accelerations(x, u);
        State::new(x[1], q1, x[3], q2)
    }

    /// One classical Runge–Kutta step of length dt with inputs held constant (zero-order hold).
    pub fn rk4_step(&self, x: &State, u: &Inputs, dt: f64) -> State {
        let k1 = self.derivatives(x, u);
        let k2 = self.derivatives(&(x + k1 * (dt / 2.0)), u);
        let k3 = self.derivatives(&(x + k2 * (dt / 2.0)), u);
        let k4 = self.derivatives(&(x + k3 * dt), u);
        x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0)
    }

    /// Kinetic plus potential energy, J (potential zero with the centre of mass at axle
    /// height).
    pub fn energy(&self, x: &State) -> f64 {
        let c = x[2].cos();
        0.5 * (self.h1 * x[1] * x[1] + 2.0 * self.h3 * c * x[1] * x[3] + self.h2 * x[3] * x[3])
            + self.a * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn energy_is_conserved_without_losses() {
        let p = Params::thesis();
        let m = PlantModel::lossless(&p);
        // Start tilted 0.3 rad and let it fall through the bottom and swing: a hard case.
        let mut x = State::new(0.0, 0.5, 0.3, -0.2);
        let e0 = m.energy(&x);
        let u = Inputs::default();
        for _ in 0..5_000 {
            x = m.rk4_step(&x, &u, 1e-3);
        }
        let e1 = m.energy(&x);
        assert!(
            x[2].abs() > 0.5,
            "the body should have fallen: θ2 = {}",
            x[2]
        );
        assert!((e1 - e0).abs() < 1e-6 * e0.abs(), "E0 {e0} E1 {e1}");
    }

    #[test]
    fn losses_dissipate_energy() {
        let p = Params::thesis();
        let m = PlantModel::with_motors(&p);
        let mut x = State::new(0.0, 2.0, 0.0, 0.0);
        let e0 = m.energy(&x);
        for _ in 0..100 {
            x = m.rk4_step(&x, &Inputs::default(), 1e-3);
        }
        assert!(m.energy(&x) < e0 - 1e-3);
    }

    #[test]
    fn back_emf_opposes_relative_rotation_and_voltage_drives_forward() {
        let p = Params::thesis();
        let d = VoltageDrive::from_params(&p);
        assert!(d.torque([0.0, 0.0], 1.0) < 0.0);
        let stall = d.torque([6.0, 6.0], 0.0);
        assert!((stall - 2.0 * 1.483 / 4.7 * 6.0).abs() < 1e-9);
        // Clamped at the supply.
        assert_eq!(d.torque([100.0, 100.0], 0.0), d.torque([12.0, 12.0], 0.0));
    }
}
