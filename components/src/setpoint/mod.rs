//! The set-point role: where the robot is told to go, as a velocity command with a validity
//! ([`twip_interfaces::VelocityCommand`]). The controller drives toward the newest command
//! still valid and stops (comes to rest and balances) when there is none: the dead-man rule.
//!
//! Mock: [`ScriptedPath`], a list of `[t_s, forward_m_s, yaw_rate_rad_s]` rows from the launch
//! file, each held until the next, on the simulator's clock. Real: [`TeleopRelay`], the gate
//! that relays the commands sent from outside the launch on [`twip_interfaces::topics::TELEOP`]
//! (`twip teleop` in a terminal, whose keys [`TeleopState`] maps; a station later) while
//! each holds, by the link's clock.

mod mock;
pub mod node;
mod relay;
mod stage;

/// The set-point as this crate runs it.
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Setpoint,
    process: |ctx, rt| crate::runtime::finish(node::run(ctx), rt),
    in_process: Some(|plan| Ok(Box::new(ScriptedPath::new(&plan.launch.setpoint)))),
};
mod teleop;

pub use mock::ScriptedPath;
pub use relay::{RelayCounts, TeleopRelay};
use serde::{Deserialize, Serialize};
pub use teleop::{TELEOP_KEYS, TeleopAction, TeleopConfig, TeleopKey, TeleopState};

/// The set-point's own figures in its final report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SetpointFigures {
    /// Commands published.
    pub commands: u64,
    /// The fastest forward speed commanded, m/s.
    pub max_abs_forward_m_s: f64,
    /// The relay (real): commands received from outside the launch.
    #[serde(default)]
    pub received_from_outside: u64,
    /// The relay: times the outside commands stopped holding (the teleop quit, froze or lost
    /// its link).
    #[serde(default)]
    pub link_losses: u64,
}
