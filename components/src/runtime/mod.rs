//! The runtime harness every component shares: iceoryx2 node in the launch's prefix, typed
//! ports (each publish-subscribe service paired with an event service), arbitration of every
//! consumed topic, the event-driven stage loop with input deadlines, status reports, shutdown
//! on SIGINT/SIGTERM or a stop event, tracing.
//!
//! A role's node file holds only what that role does: it implements [`Reactor`] (one triggering
//! input, one output) and calls [`run_reactor`]. The harness is generic over the iceoryx2 service
//! type: processes use `ipc::Service`; the unit tests below run whole stages in one process
//! over `local::Service`.
//!
//! Arbitration: the launcher writes, per topic, which source consumers act on
//! ([`ActiveSource`] on the blackboard [`topics::ARBITRATION`]). Every receiver here judges each
//! sample by its header's `source` and `cycle`: the active source's samples are taken; those of
//! the other party of a swap (the replaced instance, or its replacement warming up) are
//! dropped; anything else is an intruder, dropped and counted by source, so that a component
//! started by hand can never co-drive the motors.

use crate::plan::{Clock, Plan};
use crate::{Error, Result};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::{EntryHandle, Reader};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::writer::{EntryHandleMut, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::Service as IoxService;
use serde::{Deserialize, Serialize};
use std::time::Duration;
use twip_interfaces::{
    ActiveSource, ComponentStatus, EVENT_ID_MAX, FLAG_FINAL, FLAG_STANDBY, GATE_KEY, Header, Role,
    Topic, Verdict, WireSample, graph, limits, source_name, topics,
};
use twip_rt::clock::{PeriodicSchedule, monotonic_ns, process_cpu_s};
use twip_rt::latency::{LatencyHistogram, LatencySummary};
use twip_rt::resources::{iceoryx_config, launcher_of};
use twip_rt::waiter::{FdWaiter, PidFd, Wake, spin_for_input};

mod board;
mod context;
mod ports;
mod reactor;
mod report;
mod rt_settings;
mod source;
#[cfg(test)]
mod tests;

pub use board::*;
pub use context::*;
pub use ports::*;
pub use reactor::*;
pub use report::*;
pub use rt_settings::*;
pub use source::*;

/// Quiet iceoryx2 unless asked (IOX2_LOG_LEVEL), and tracing to stderr (RUST_LOG, default
/// `warn` for everyone and `info` for twip).
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Error);
    let filter = tracing_subscriber_filter();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

fn tracing_subscriber_filter() -> tracing_subscriber::EnvFilter {
    tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,twip=info"))
}

/// How long a lockstep stage waits for a side input's sample of the cycle it needs.
pub const LOCKSTEP_SIDE_WAIT: Duration = Duration::from_millis(200);

/// A replaced instance leaves this many cycles after its switch.
pub const RETIRE_AFTER_CYCLES: u64 = 50;

/// In lockstep, an input missing for this long means the pipeline has stalled.
pub const LOCKSTEP_STALL: Duration = Duration::from_secs(2);

/// Period of the status reports to the launcher.
pub const STATUS_PERIOD: Duration = Duration::from_millis(100);
