//! The control law: state estimate → torque command.
//!
//! Real: [`LqrLaw`], discrete LQR on x = [θ1, θ1', θ2, θ2']. Mock: [`ScriptedTorque`], a
//! scripted command (zero, step, chirp or a CSV profile) that ignores the state. Every law runs
//! inside the same [`SafetyEnvelope`]: torque limit, fall cutoff with hysteresis, zero torque
//! on a faulty or non-finite estimate.
//!
//! Sign convention: τ > 0 drives the wheels forward; the body feels −τ. A forward lean
//! (θ2 > 0) is caught by driving the wheels forward under it, so the LQR gain on θ2 is
//! negative in τ = −K·x (K[2] < 0) — see the test `leaning_forward_drives_forward`.

mod lqr;
pub mod node;
mod safety;
mod script;

pub use lqr::LqrLaw;
pub use safety::{SafetyEnvelope, SafetyOutcome};
pub use script::ScriptedTorque;

pub trait ControlLaw {
    /// Torque on the wheels, N·m, for state x at time t_s (s since the start of the run).
    fn torque(&mut self, t_s: f64, x: &[f64; 4]) -> f64;
    /// The envelope re-armed after a fall: forget any internal state.
    fn reset(&mut self) {}
}
