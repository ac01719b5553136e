//! The roles of twip's balancing loop and the runtime harness they share.
//!
//! Each role lives in its own folder: the trait that every implementation of the role
//! satisfies, the real and the mock implementation side by side (pure code, unit-tested without
//! shared memory), the role's stage (`ControllerStage`, `EstimatorStage`, `SensorStage`,
//! `MotorStage`: how the role is put together from its config, the one type every executor
//! runs — the process, `twip simulate`, the reproduction), and `node.rs`, the thin glue that
//! runs it as a process over [`runtime`]. Its `RUNNER` (in its `mod.rs`, listed in
//! [`RUNNERS`]) is what `twip component` and the in-process executor ([`simulate`]) run.
//!
//! | role | real | mock |
//! |---|---|---|
//! | [`sensor`] | [`sensor::iio::IioImuCounterEncoders`] (IIO ADC + counter encoders, a periodic source) | [`sensor::SimulatedImuEncoder`] |
//! | [`estimator`] | [`estimator::FullStateKalmanFilter`] and the others of `[estimator] kind` | [`estimator::TruthPassthrough`] |
//! | [`controller`] | [`controller::StateFeedbackLaw`], [`controller::TransferFunctionLaw`] | [`controller::ScriptedTorque`] |
//! | [`motor`] | [`motor::hbridge::HBridgeMotorDriver`] (sysfs PWM + GPIO direction lines) | [`motor::SimulatedMotorDriver`] |
//! | [`plant`] | — (the robot itself) | [`plant::PlantSimulator`] |

pub mod controller;
pub mod estimator;
pub mod motor;
pub mod plan;
pub mod plant;
pub mod recorder;
pub mod runtime;
pub mod sensor;
pub mod setpoint;
pub mod simulate;
#[cfg(test)]
mod testing;

use std::fmt;
use std::path::Path;
use twip_interfaces::Role;

/// A wait (`ppoll`) that failed: an IPC failure of the loop.
impl From<std::io::Error> for Error {
    fn from(e: std::io::Error) -> Self {
        Error::Ipc(e.to_string())
    }
}

/// The one error type of the components crate.
#[derive(Debug)]
pub enum Error {
    Io {
        path: String,
        message: String,
    },
    /// A launch file or plan problem, already phrased for the user.
    Config(String),
    Model(twip_model::ModelError),
    /// iceoryx2 refused something (service, port, node).
    Ipc(String),
    /// The role failed while running.
    Runtime(String),
    /// A hardware device (a PWM channel, a GPIO line, an ADC) refused or failed: which one,
    /// and what to do about it.
    Device {
        device: String,
        message: String,
    },
    /// A role opened a port the graph (`twip_interfaces::graph::GRAPH`) does not give it: the
    /// topology is declared there, once.
    Undeclared {
        role: Role,
        /// "a publisher" or "a subscriber".
        port: &'static str,
        topic: &'static str,
    },
}

impl Error {
    pub fn io(path: &Path, e: std::io::Error) -> Error {
        Error::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Io { path, message } => write!(f, "{path}: {message}"),
            Error::Config(m) | Error::Ipc(m) | Error::Runtime(m) => write!(f, "{m}"),
            Error::Model(e) => write!(f, "{e}"),
            Error::Device { device, message } => write!(f, "{device}: {message}"),
            Error::Undeclared { role, port, topic } => write!(
                f,
                "the {} opened {port} of {topic}, which the graph does not give it: declare it \
                 in its entry of twip_interfaces::graph::GRAPH (interfaces/src/graph.rs)",
                role.name()
            ),
        }
    }
}

impl std::error::Error for Error {}

impl From<twip_model::ModelError> for Error {
    fn from(e: twip_model::ModelError) -> Self {
        Error::Model(e)
    }
}

pub type Result<T> = std::result::Result<T, Error>;

/// What this crate runs for a role of the graph: its process, and its step when the loop runs
/// in one process (`twip simulate`). Each role's folder declares its own (`RUNNER` in its
/// `mod.rs`); adding a role is its folder, its entry in the graph, its launch-file section,
/// and its line in [`RUNNERS`].
pub struct RoleRunner {
    pub role: Role,
    /// The role's process: runs until the launch stops it and prints its final report (with
    /// what the real-time settings did, applied before any port existed).
    pub process: fn(
        runtime::Context<iceoryx2::prelude::ipc::Service>,
        Option<runtime::RtInEffect>,
    ) -> Result<()>,
    /// The role inside one process; None for an observer (the recorder: a headless run writes
    /// its own log).
    pub in_process: Option<BuildInProcess>,
}

/// Builds a role's step in one process from the plan.
pub type BuildInProcess = fn(&plan::Plan) -> Result<Box<dyn simulate::InProcess>>;

/// Every role's runner (any order: [`runner`] finds a role's; a test holds that every role of
/// the graph has one).
pub const RUNNERS: [RoleRunner; twip_interfaces::graph::GRAPH.len()] = [
    plant::RUNNER,
    setpoint::RUNNER,
    sensor::RUNNER,
    estimator::RUNNER,
    controller::RUNNER,
    motor::RUNNER,
    recorder::RUNNER,
];

/// A role's runner.
pub fn runner(role: Role) -> &'static RoleRunner {
    RUNNERS
        .iter()
        .find(|r| r.role == role)
        .expect("every role of the graph has a runner (a test holds it)")
}

/// Entry point of a built-in component process (`twip component ROLE --plan FILE`): runs
/// the role as instance `instance` of the plan's launch and prints its final report.
pub fn run_component(role: Role, instance: u32, plan: plan::Plan, plan_path: &Path) -> Result<()> {
    runtime::init_logging();
    let prefix = plan.prefix.clone();
    if instance >= twip_interfaces::UNMANAGED_INSTANCE_BASE {
        tracing::warn!(
            "{} joins the launch as an unmanaged instance: it runs on the live inputs, but \
             nothing acts on its outputs (the consumers report it as an intruder); to replace \
             a running component use `twip swap`",
            twip_interfaces::source_name(role.source_id(instance))
        );
    }
    // Before any port exists: locked memory covers the shared memory mapped from here on.
    let rt = runtime::apply_rt(
        &twip_interfaces::source_name(role.source_id(instance)),
        plan.section(role).rt(),
    );
    let ctx = runtime::Context::<iceoryx2::prelude::ipc::Service>::new(plan, role, instance)?;
    (runner(role).process)(ctx, rt)?;
    // The launcher gone (killed: this process got SIGTERM from PR_SET_PDEATHSIG, or saw its
    // pidfd), the last component out removes the launch's leftovers.
    if twip_rt::resources::launcher_of(&prefix)
        .is_some_and(|pid| !twip_rt::resources::launcher_alive(pid))
    {
        twip_rt::resources::orphaned_exit(&prefix, plan_path.parent());
    }
    Ok(())
}
