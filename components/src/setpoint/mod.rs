//! The set-point role: where the robot is told to go, as a velocity command with a validity
//! ([`twip_interfaces::VelocityCommand`]). The controller drives toward the newest command
//! still valid and stops (comes to rest and balances) when there is none: the dead-man rule.
//!
//! Mock: [`ScriptedPath`], a list of `[t_s, forward_m_s, yaw_rate_rad_s]` rows from the launch
//! file, each held until the next, on the simulator's clock. Real: the teleop (keyboard,
//! gamepad) is not built yet; a launch that asks for it is refused with that.

mod mock;
pub mod node;

pub use mock::ScriptedPath;
use serde::{Deserialize, Serialize};

/// The set-point's own figures in its final report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SetpointFigures {
    /// Commands published.
    pub commands: u64,
    /// The fastest forward speed commanded, m/s.
    pub max_abs_forward_m_s: f64,
}
