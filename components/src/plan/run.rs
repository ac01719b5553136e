//! The run itself (clock, rate, duration, seed), the supervision every role has, and how a
//! role is provided.

use super::*;

/// What the launcher does when a component exits unexpectedly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FailurePolicy {
    /// Stop the whole launch (motor output first) and report the failure.
    #[default]
    StopAll,
    /// Start a new instance (up to `max_restarts`, waiting `backoff_s`, doubled each time).
    Restart,
    /// Carry on without it.
    Ignore,
}

impl FailurePolicy {
    pub fn name(self) -> &'static str {
        match self {
            FailurePolicy::StopAll => "stop_all",
            FailurePolicy::Restart => "restart",
            FailurePolicy::Ignore => "ignore",
        }
    }
}

/// Supervision of one role (`[ROLE.supervision]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisionConfig {
    pub on_failure: FailurePolicy,
    /// Restarts allowed over the whole launch; one more death stops the run.
    pub max_restarts: u32,
    /// Wait before a restart, s; doubled for each restarted instance in a row that dies
    /// before it becomes ready (a crash loop, up to 64×), back to this once one is ready.
    pub backoff_s: f64,
    /// How long a new instance may take to report ready, s.
    pub ready_timeout_s: f64,
}

/// Real-time settings of one role's process (`[ROLE.rt]`). Each is applied at start, before
/// the component reports ready; one that is not permitted (no CAP_SYS_NICE, a low
/// RLIMIT_MEMLOCK, a CPU that does not exist) is a warning naming it, and the run goes on
/// without it. The final report records what was in effect.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtConfig {
    /// SCHED_FIFO at this priority (1–99); none: the normal scheduler.
    pub priority: Option<u8>,
    /// mlockall: every page resident, so no cycle waits for a page fault.
    pub lock_memory: bool,
    /// Pinned to this CPU; none: wherever the kernel puts it.
    pub cpu: Option<usize>,
    /// Before blocking on its input, spin this long (µs) watching for it, yielding the CPU
    /// between looks: an input that comes within the budget costs no wake-up of a halted
    /// CPU. 0 (the default): block at once. Measured on this 2-core VM (docs/benchmarks.md):
    /// lockstep 12.8× → 17.6× real time at 60 µs on a quiet machine, but 0.4× while two other
    /// CPU-bound processes run (a spinner never sleeps, so the scheduler stops favouring it);
    /// realtime p50 halves at 1000 µs but deadlines are missed four times as often. Opt in
    /// where the machine is yours.
    pub spin_us: u32,
}

/// The longest spin a role may ask for before it blocks, µs (a period at 1 kHz).
pub const MAX_SPIN_US: u32 = 1000;

/// The longest wait a launch file may ask for (a backoff, a ready timeout, a warm-up), s.
pub const MAX_WAIT_S: f64 = 3600.0;

impl Default for SupervisionConfig {
    fn default() -> Self {
        SupervisionConfig {
            on_failure: FailurePolicy::StopAll,
            max_restarts: 3,
            backoff_s: 0.05,
            ready_timeout_s: 15.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The simulator paces the loop at `rate_hz` against absolute deadlines.
    Realtime,
    /// The simulator advances step k only after motor command k arrived: as fast as the
    /// pipeline allows, bit-for-bit repeatable.
    Lockstep,
}

impl Clock {
    pub fn name(self) -> &'static str {
        match self {
            Clock::Realtime => "realtime",
            Clock::Lockstep => "lockstep",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub clock: Clock,
    /// Control rate, Hz: the plant steps, and every stage runs, once per period.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Simulated seconds to run; none = until Ctrl-C.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Parameter file, relative to the launch file; none = the built-in Appendix A file.
    #[serde(default)]
    pub params: Option<PathBuf>,
    /// Seed of every random number (sensor noise); same seed, same run in lockstep.
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_rate() -> f64 {
    1000.0
}
fn default_seed() -> u64 {
    1
}

/// How a role is provided: the launch file's `implementation = "real" | "mock"`, with the
/// same two words in code so that the file and the code name one thing alike. What each is,
/// per role (`Plan::describe_role` says it in a line):
///
/// | role | `Real` | `Mock` |
/// |---|---|---|
/// | sensor | the robot's ADC and encoders (`IioImuCounterEncoders`, driver `iio`, realtime) | `SimulatedImuEncoder` |
/// | estimator | the `kind` of `[estimator]` (`FullStateKalmanFilter`, …) | `TruthPassthrough` (the simulator's true state) |
/// | controller | the `law` (`StateFeedbackLaw`, `TransferFunctionLaw`) | `ScriptedTorque` |
/// | motor | the robot's H-bridges (`HBridgeMotorDriver`, driver `pwm_sysfs`) | `SimulatedMotorDriver` |
/// | plant | — | `PlantSimulator` (the only plant) |
/// | recorder | the CSV run-log writer (the only recorder) | — |
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Implementation {
    /// The role's own implementation, the one for the robot (see the table).
    Real,
    /// The desktop stand-in (see the table).
    Mock,
}

impl Implementation {
    pub fn name(self) -> &'static str {
        match self {
            Implementation::Real => "real",
            Implementation::Mock => "mock",
        }
    }
}

/// What every role section has: which implementation, or an external executable that speaks
/// the same services.
pub trait RoleSection {
    fn implementation(&self) -> Implementation;
    fn executable(&self) -> Option<&Path>;
    fn args(&self) -> &[String];
    fn supervision(&self) -> &SupervisionConfig;
    fn rt(&self) -> &RtConfig;
    /// For a role the graph runs only when asked for ([`Presence::WhenAsked`]): whether this
    /// section asks for it.
    ///
    /// [`Presence::WhenAsked`]: twip_interfaces::graph::Presence::WhenAsked
    fn asked(&self) -> bool {
        true
    }
}
