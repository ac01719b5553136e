//! Launch files: the typed configuration of a run, per role, and its validation.
//!
//! A launch file is TOML. Every table and field is known (`deny_unknown_fields`): a misspelt
//! role or field is an error naming the file, the line and the allowed values, and nothing
//! starts. The launcher resolves a launch file into a [`Plan`] (parameters loaded, CLI
//! overrides applied, per-launch iceoryx2 prefix chosen) and hands the plan to every component
//! process as a JSON file.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use twip_interfaces::Role;
use twip_model::Params;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    pub run: RunConfig,
    #[serde(default)]
    pub sensor: SensorConfig,
    #[serde(default)]
    pub estimator: EstimatorConfig,
    #[serde(default)]
    pub controller: ControllerConfig,
    #[serde(default)]
    pub motor: MotorConfig,
    #[serde(default)]
    pub plant: PlantConfig,
    #[serde(default)]
    pub recorder: RecorderConfig,
    /// Swaps at fixed simulated times (`[[swap]]`), in time order.
    #[serde(default)]
    pub swap: Vec<SwapConfig>,
}

/// A component swap: a new instance of `role` with its section changed as given replaces the
/// running one, make before break (it starts, warms up on the live inputs for `warmup_s`, then
/// the consumers switch to it at the cycle of `at_s`, and the old instance exits). The same
/// fields as `twip swap` takes on the command line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapConfig {
    /// Simulated time of the switch, s (scheduled swaps only; `twip swap` switches as soon as
    /// the new instance is warm).
    #[serde(default)]
    pub at_s: f64,
    /// sensor, estimator or controller.
    pub role: Role,
    #[serde(default)]
    pub implementation: Option<Implementation>,
    /// The controller's law (controller only).
    #[serde(default)]
    pub law: Option<LawKind>,
    /// An external program for the role instead of a built-in.
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// Fields of the role's section to change, as in the launch file (dotted keys for its
    /// sub-tables: `"lqr.max_torque_nm" = 2.0`).
    #[serde(default)]
    pub set: toml::Table,
    /// How long the new instance runs on the live inputs before the switch, s.
    #[serde(default = "default_warmup")]
    pub warmup_s: f64,
}

fn default_warmup() -> f64 {
    0.1
}

/// The roles a swap can replace while the loop runs.
pub const SWAPPABLE: [Role; 3] = [Role::Sensor, Role::Estimator, Role::Controller];

/// Why a role cannot be swapped, for the refusal.
pub fn not_swappable_reason(role: Role) -> Option<&'static str> {
    match role {
        Role::Motor => Some(
            "the motor output is the safety end of the loop (the one process that drives the H-bridges, and the one that puts 0 V on them): it is not swapped while running; stop the launch to change it",
        ),
        Role::Plant => Some(
            "the plant simulator is the robot and the clock of the loop: replacing it would lose the robot's state",
        ),
        Role::Recorder => Some("the recorder writes one log per launch; it is not swapped"),
        _ => None,
    }
}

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
#[serde(deny_unknown_fields)]
pub struct SupervisionConfig {
    #[serde(default)]
    pub on_failure: FailurePolicy,
    /// Restarts allowed over the whole launch; one more death stops the run.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Wait before a restart, s; doubled for each restarted instance in a row that dies
    /// before it becomes ready (a crash loop, up to 64×), back to this once one is ready.
    #[serde(default = "default_backoff")]
    pub backoff_s: f64,
    /// How long a new instance may take to report ready, s.
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_s: f64,
}

/// The longest wait a launch file may ask for (a backoff, a ready timeout, a warm-up), s.
pub const MAX_WAIT_S: f64 = 3600.0;

fn default_max_restarts() -> u32 {
    3
}
fn default_backoff() -> f64 {
    0.05
}
fn default_ready_timeout() -> f64 {
    15.0
}

impl Default for SupervisionConfig {
    fn default() -> Self {
        SupervisionConfig {
            on_failure: FailurePolicy::StopAll,
            max_restarts: default_max_restarts(),
            backoff_s: default_backoff(),
            ready_timeout_s: default_ready_timeout(),
        }
    }
}

/// Writes every control cycle to a run log (see `twip_model::runlog` for the format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderConfig {
    /// Only `real` exists.
    #[serde(default = "real")]
    pub implementation: Implementation,
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    #[serde(default)]
    pub supervision: SupervisionConfig,
    /// The CSV file to write, relative to the launch file; none = no recorder.
    #[serde(default)]
    pub file: Option<PathBuf>,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        RecorderConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            file: None,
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
/// | sensor | the robot's ADC and encoders (no driver yet: refused) | `SimulatedImuEncoder` |
/// | estimator | `TiltKalmanFilter` | `TruthPassthrough` (the simulator's true state) |
/// | controller | the `law` (`StateFeedbackLaw`, `TransferFunctionLaw`) | `ScriptedTorque` |
/// | motor | the robot's H-bridges (no driver yet: refused) | `SimulatedMotorDriver` |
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
}

macro_rules! role_section {
    ($t:ty) => {
        impl RoleSection for $t {
            fn implementation(&self) -> Implementation {
                self.implementation
            }
            fn executable(&self) -> Option<&Path> {
                self.executable.as_deref()
            }
            fn args(&self) -> &[String] {
                &self.args
            }
            fn supervision(&self) -> &SupervisionConfig {
                &self.supervision
            }
        }
    };
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    #[serde(default = "mock")]
    pub implementation: Implementation,
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    #[serde(default)]
    pub supervision: SupervisionConfig,
    /// Multiplies the parameter file's sensor noise (0 = noiseless readings).
    #[serde(default = "one")]
    pub noise_scale: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            noise_scale: 1.0,
        }
    }
}
role_section!(SensorConfig);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    #[serde(default = "real")]
    pub implementation: Implementation,
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    #[serde(default)]
    pub supervision: SupervisionConfig,
    /// Process noise of the Kalman filter: 1σ of unmodelled torque on each body, N·m.
    #[serde(default = "default_process_noise")]
    pub process_noise_torque_nm: f64,
    /// 1σ of the accelerometer tilt, rad: sensor noise plus the wheel acceleration the
    /// accelerometer cannot tell from gravity.
    #[serde(default = "default_accel_tilt_std")]
    pub accel_tilt_std_rad: f64,
    /// The model the filter predicts with. Default `with_motors`: the estimator should know
    /// the robot as built (back-EMF); the controller may still be designed as the thesis did.
    #[serde(default = "with_motors")]
    pub design_model: DesignModel,
}

fn with_motors() -> DesignModel {
    DesignModel::WithMotors
}

fn default_process_noise() -> f64 {
    0.2
}
fn default_accel_tilt_std() -> f64 {
    0.02
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            process_noise_torque_nm: default_process_noise(),
            accel_tilt_std_rad: default_accel_tilt_std(),
            design_model: DesignModel::WithMotors,
        }
    }
}
role_section!(EstimatorConfig);

/// Which control law the real controller runs: the launch file's `law`. (The laws themselves
/// implement the trait [`crate::controller::ControlLaw`].) Sign convention (tested): state feedback is
/// τ = −K·x; a transfer-function law is τ = C(s)·θ2 (a forward lean drives the wheels forward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawKind {
    Lqr,
    PolePlacement,
    Pid,
    LeadLag,
    Manual,
    TransferFunction,
}

impl LawKind {
    pub const ALL: [LawKind; 6] = [
        LawKind::Lqr,
        LawKind::PolePlacement,
        LawKind::Pid,
        LawKind::LeadLag,
        LawKind::Manual,
        LawKind::TransferFunction,
    ];

    pub fn name(self) -> &'static str {
        match self {
            LawKind::Lqr => "lqr",
            LawKind::PolePlacement => "pole_placement",
            LawKind::Pid => "pid",
            LawKind::LeadLag => "lead_lag",
            LawKind::Manual => "manual",
            LawKind::TransferFunction => "transfer_function",
        }
    }

    pub fn from_name(n: &str) -> Option<LawKind> {
        Self::ALL.into_iter().find(|l| l.name() == n)
    }
}

/// Which linear model a state-feedback law is designed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignModel {
    /// As the thesis designed: torque input, bearing loss b only (no back-EMF).
    Thesis,
    /// Including the motors' back-EMF damping under voltage drive.
    WithMotors,
}

/// The state a state-feedback law measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedbackState {
    /// [θ1, θ1', θ2, θ2'].
    Full,
    /// [θ1', θ2, θ2']: balancing only, the wheel position is free (the thesis's §5 design).
    Balance,
}

impl FeedbackState {
    pub fn set(self) -> twip_model::feedback::StateSet {
        match self {
            FeedbackState::Full => twip_model::feedback::StateSet::Full,
            FeedbackState::Balance => twip_model::feedback::StateSet::Balance,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqrConfig {
    #[serde(default = "full")]
    pub state: FeedbackState,
    /// Bryson's rule (the default weights): the largest acceptable
    /// [θ1 (rad), θ1' (rad/s), θ2 (rad), θ2' (rad/s)]; Q = diag(1/max²) on the chosen state.
    #[serde(default = "default_max_state")]
    pub max_state: [f64; 4],
    /// Bryson's rule for the input: R = 1/max_torque², N·m.
    #[serde(default = "default_torque_limit")]
    pub max_torque_nm: f64,
    /// Explicit Q (n×n for the chosen state), replacing Bryson's rule.
    #[serde(default)]
    pub q: Option<Vec<Vec<f64>>>,
    /// Explicit R (> 0), replacing Bryson's rule.
    #[serde(default)]
    pub r: Option<f64>,
    #[serde(default = "default_design_model")]
    pub design_model: DesignModel,
    /// A continuous model entered directly (n×n and n for the chosen state), as the thesis's
    /// LabVIEW front end allowed; replaces the design model.
    #[serde(default)]
    pub a: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub b: Option<Vec<f64>>,
}

fn full() -> FeedbackState {
    FeedbackState::Full
}
fn balance() -> FeedbackState {
    FeedbackState::Balance
}
fn default_max_state() -> [f64; 4] {
    [1.0, 1.0, 0.05, 0.5]
}
fn default_design_model() -> DesignModel {
    DesignModel::Thesis
}

impl Default for LqrConfig {
    fn default() -> Self {
        LqrConfig {
            state: FeedbackState::Full,
            max_state: default_max_state(),
            max_torque_nm: default_torque_limit(),
            q: None,
            r: None,
            design_model: default_design_model(),
            a: None,
            b: None,
        }
    }
}

/// Pole placement (Ackermann, on the discretised model: continuous poles p map to e^{p·dt}).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolePlacementConfig {
    #[serde(default = "balance")]
    pub state: FeedbackState,
    /// Continuous closed-loop poles as [re, im] pairs, 1/s; complex ones in conjugate pairs.
    /// Default, the thesis's §5.2 design: the unstable pole (+5.02) to −100, the slow one
    /// (−0.0029, a 340 s time constant) to −10, the stable −5.02 left where it is.
    #[serde(default = "default_poles")]
    pub poles: Vec<[f64; 2]>,
    #[serde(default = "default_design_model")]
    pub design_model: DesignModel,
}

fn default_poles() -> Vec<[f64; 2]> {
    vec![[-100.0, 0.0], [-10.0, 0.0], [-5.021, 0.0]]
}

impl Default for PolePlacementConfig {
    fn default() -> Self {
        PolePlacementConfig {
            state: FeedbackState::Balance,
            poles: default_poles(),
            design_model: default_design_model(),
        }
    }
}

/// PID on θ2: C(s) = kp + ki/s + kd·s/(1 + s/ωf), ωf = 2π·derivative_cutoff_hz. Defaults:
/// the thesis's 17 000 (s² + 16 s + 128)/s (§4.4), i.e. kd = 17 000, kp = 272 000,
/// ki = 2 176 000.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    #[serde(default = "default_kp")]
    pub kp: f64,
    #[serde(default = "default_ki")]
    pub ki: f64,
    #[serde(default = "default_kd")]
    pub kd: f64,
    /// Cutoff of the derivative's low-pass, Hz (the ideal derivative is not realisable).
    #[serde(default = "default_d_cutoff")]
    pub derivative_cutoff_hz: f64,
}

fn default_kp() -> f64 {
    17_000.0 * 16.0
}
fn default_ki() -> f64 {
    17_000.0 * 128.0
}
fn default_kd() -> f64 {
    17_000.0
}
fn default_d_cutoff() -> f64 {
    100.0
}

impl Default for PidConfig {
    fn default() -> Self {
        PidConfig {
            kp: default_kp(),
            ki: default_ki(),
            kd: default_kd(),
            derivative_cutoff_hz: default_d_cutoff(),
        }
    }
}

/// Lead-lag on θ2: C(s) = gain·(1 + lead_zero_s·s)(1 + lag_zero_s·s) / (s·(1 + lead_pole_s·s)).
/// Defaults: the thesis's 3300 (1 + 0.062 s)(1 + 370 s)/(s (1 + 0.02 s)) (§4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeadLagConfig {
    #[serde(default = "default_ll_gain")]
    pub gain: f64,
    #[serde(default = "default_lead_zero")]
    pub lead_zero_s: f64,
    #[serde(default = "default_lag_zero")]
    pub lag_zero_s: f64,
    #[serde(default = "default_lead_pole")]
    pub lead_pole_s: f64,
}

fn default_ll_gain() -> f64 {
    3300.0
}
fn default_lead_zero() -> f64 {
    0.062
}
fn default_lag_zero() -> f64 {
    370.0
}
fn default_lead_pole() -> f64 {
    0.02
}

impl Default for LeadLagConfig {
    fn default() -> Self {
        LeadLagConfig {
            gain: default_ll_gain(),
            lead_zero_s: default_lead_zero(),
            lag_zero_s: default_lag_zero(),
            lead_pole_s: default_lead_pole(),
        }
    }
}

/// User-entered state-feedback gains τ = −K·x on [θ1, θ1', θ2, θ2'] (the thesis's "user
/// input" mode).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManualConfig {
    pub gains: [f64; 4],
}

impl Default for ManualConfig {
    fn default() -> Self {
        // The default LQR's gains, rounded: a sensible starting point to edit.
        ManualConfig {
            gains: [-2.47, -4.32, -92.9, -17.4],
        }
    }
}

/// A continuous transfer function on θ2, τ = C(s)·θ2; coefficients in descending powers of s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct TransferFunctionConfig {
    pub num: Vec<f64>,
    pub den: Vec<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScriptKind {
    Zero,
    Step,
    Chirp,
    Csv,
}

/// The mock control law: a scripted torque, ignoring the state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptConfig {
    #[serde(default = "default_script")]
    pub kind: ScriptKind,
    /// Step height or chirp amplitude, N·m.
    #[serde(default)]
    pub amplitude_nm: f64,
    /// Step time, or chirp start, s.
    #[serde(default)]
    pub start_s: f64,
    /// Chirp start and end frequency, Hz, swept linearly over `sweep_s`.
    #[serde(default = "default_f0")]
    pub f0_hz: f64,
    #[serde(default = "default_f1")]
    pub f1_hz: f64,
    #[serde(default = "default_sweep")]
    pub sweep_s: f64,
    /// CSV profile with a header `t,torque_nm` (s, N·m), held piecewise constant; relative to
    /// the launch file.
    #[serde(default)]
    pub file: Option<PathBuf>,
}

fn default_script() -> ScriptKind {
    ScriptKind::Zero
}
fn default_f0() -> f64 {
    0.5
}
fn default_f1() -> f64 {
    20.0
}
fn default_sweep() -> f64 {
    10.0
}

impl Default for ScriptConfig {
    fn default() -> Self {
        ScriptConfig {
            kind: ScriptKind::Zero,
            amplitude_nm: 0.0,
            start_s: 0.0,
            f0_hz: default_f0(),
            f1_hz: default_f1(),
            sweep_s: default_sweep(),
            file: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    #[serde(default = "real")]
    pub implementation: Implementation,
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    #[serde(default)]
    pub supervision: SupervisionConfig,
    #[serde(default = "default_law")]
    pub law: LawKind,
    /// |τ| limit, N·m (the thesis: ±2.5 N·m, "the corresponding ±6 V").
    #[serde(default = "default_torque_limit")]
    pub torque_limit_nm: f64,
    /// |θ2| beyond which the robot has fallen: zero torque, disarmed, rad.
    #[serde(default = "default_fall_cutoff")]
    pub fall_cutoff_rad: f64,
    /// Re-arm once |θ2| is back below this, rad (hysteresis).
    #[serde(default = "default_rearm")]
    pub rearm_below_rad: f64,
    /// Bumpless transfer when this controller takes over from another (a swap): its first
    /// command continues the previous one, and the difference decays with this time
    /// constant, s.
    #[serde(default = "default_takeover")]
    pub takeover_s: f64,
    #[serde(default)]
    pub lqr: LqrConfig,
    #[serde(default)]
    pub pole_placement: PolePlacementConfig,
    #[serde(default)]
    pub pid: PidConfig,
    #[serde(default)]
    pub lead_lag: LeadLagConfig,
    #[serde(default)]
    pub manual: ManualConfig,
    #[serde(default)]
    pub transfer_function: TransferFunctionConfig,
    #[serde(default)]
    pub script: ScriptConfig,
    /// An identification signal added to the command of any law (none by default).
    #[serde(default)]
    pub excitation: Option<ExcitationConfig>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    #[default]
    Prbs,
    Chirp,
}

/// A small PRBS or chirp torque added to the control command, for identification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    #[serde(default)]
    pub kind: ExcitationKind,
    /// ±amplitude of the PRBS, amplitude of the chirp, N·m.
    pub amplitude_nm: f64,
    /// PRBS: shortest constant interval, s.
    #[serde(default = "default_bit")]
    pub bit_s: f64,
    /// Chirp: start and end frequency, Hz, swept linearly over `sweep_s` and repeated.
    #[serde(default = "default_f0")]
    pub f0_hz: f64,
    #[serde(default = "default_f1")]
    pub f1_hz: f64,
    #[serde(default = "default_sweep")]
    pub sweep_s: f64,
    #[serde(default)]
    pub start_s: f64,
}

fn default_bit() -> f64 {
    0.02
}

impl Default for ExcitationConfig {
    fn default() -> Self {
        ExcitationConfig {
            kind: ExcitationKind::Prbs,
            amplitude_nm: 0.0,
            bit_s: default_bit(),
            f0_hz: default_f0(),
            f1_hz: default_f1(),
            sweep_s: default_sweep(),
            start_s: 0.0,
        }
    }
}

fn default_law() -> LawKind {
    LawKind::Lqr
}
fn default_torque_limit() -> f64 {
    2.5
}
fn default_fall_cutoff() -> f64 {
    0.6
}
fn default_rearm() -> f64 {
    0.05
}
fn default_takeover() -> f64 {
    0.05
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            law: LawKind::Lqr,
            torque_limit_nm: default_torque_limit(),
            fall_cutoff_rad: default_fall_cutoff(),
            rearm_below_rad: default_rearm(),
            takeover_s: default_takeover(),
            lqr: LqrConfig::default(),
            pole_placement: PolePlacementConfig::default(),
            pid: PidConfig::default(),
            lead_lag: LeadLagConfig::default(),
            manual: ManualConfig::default(),
            transfer_function: TransferFunctionConfig::default(),
            script: ScriptConfig::default(),
            excitation: None,
        }
    }
}
role_section!(ControllerConfig);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorConfig {
    #[serde(default = "mock")]
    pub implementation: Implementation,
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    #[serde(default)]
    pub supervision: SupervisionConfig,
    /// 0 V when no fresh command arrived within this many control periods.
    #[serde(default = "default_watchdog")]
    pub watchdog_periods: u32,
}

fn default_watchdog() -> u32 {
    3
}

impl Default for MotorConfig {
    fn default() -> Self {
        MotorConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            watchdog_periods: default_watchdog(),
        }
    }
}
role_section!(MotorConfig);

/// A push: a torque pulse on the body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Start, s of simulated time.
    pub at_s: f64,
    pub duration_s: f64,
    /// Torque on the body, N·m (positive pushes it forward).
    pub torque_nm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Only `mock` exists: the plant simulator is the desktop stand-in for the robot itself.
    #[serde(default = "mock")]
    pub implementation: Implementation,
    #[serde(default)]
    pub executable: Option<PathBuf>,
    #[serde(default)]
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    #[serde(default)]
    pub supervision: SupervisionConfig,
    /// Initial [θ1, θ1', θ2, θ2'] (rad, rad/s, rad, rad/s).
    #[serde(default = "default_initial_state")]
    pub initial_state: [f64; 4],
    /// Model the motors' back-EMF (the robot as built). false = the thesis's design model.
    #[serde(default = "yes")]
    pub back_emf: bool,
    /// RK4 substeps per control period.
    #[serde(default = "one_u32")]
    pub substeps: u32,
    /// |θ2| below which the robot counts as settled after a push, rad.
    #[serde(default = "default_settle")]
    pub settle_band_rad: f64,
    #[serde(default)]
    pub disturbance: Vec<Disturbance>,
}

fn default_initial_state() -> [f64; 4] {
    [0.0, 0.0, 0.02, 0.0]
}
fn default_settle() -> f64 {
    0.01
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            initial_state: default_initial_state(),
            back_emf: true,
            substeps: 1,
            settle_band_rad: default_settle(),
            disturbance: vec![],
        }
    }
}
role_section!(PlantConfig);
role_section!(RecorderConfig);

fn mock() -> Implementation {
    Implementation::Mock
}
fn real() -> Implementation {
    Implementation::Real
}
fn one() -> f64 {
    1.0
}
fn one_u32() -> u32 {
    1
}
fn yes() -> bool {
    true
}

/// A fully resolved run, as every component process receives it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The launch file this plan came from (for messages).
    pub launch_file: String,
    /// Directory relative paths in the launch file are resolved against.
    pub base_dir: PathBuf,
    /// iceoryx2 resource prefix of this launch: no other launch sees its services.
    pub prefix: String,
    pub launch: LaunchFile,
    pub params: Params,
    /// Unmodelled effects the plant and sensor simulate (`--effects FILE`; none by default).
    #[serde(default)]
    pub effects: twip_model::effects::Effects,
}

impl Plan {
    pub fn period_s(&self) -> f64 {
        1.0 / self.launch.run.rate_hz
    }
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.launch.run.rate_hz).round() as u64
    }
    pub fn clock(&self) -> Clock {
        self.launch.run.clock
    }

    pub fn section(&self, role: Role) -> &dyn RoleSection {
        match role {
            Role::Sensor => &self.launch.sensor,
            Role::Estimator => &self.launch.estimator,
            Role::Controller => &self.launch.controller,
            Role::Motor => &self.launch.motor,
            Role::Plant => &self.launch.plant,
            Role::Recorder => &self.launch.recorder,
        }
    }

    /// Whether the launch runs this role (the recorder only when it has a file).
    pub fn has_role(&self, role: Role) -> bool {
        role != Role::Recorder || self.launch.recorder.file.is_some()
    }

    pub fn resolve_path(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).expect("a plan always serialises");
        std::fs::write(path, json).map_err(|e| Error::io(path, e))
    }

    pub fn read(path: &Path) -> Result<Plan> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        serde_json::from_str(&text).map_err(|e| Error::Config(format!("{}: {e}", path.display())))
    }
}

/// Merges `set` into `into`: sub-tables recursively, anything else replaced; a key with dots
/// (`"lqr.max_torque_nm"`) is a path into sub-tables.
fn merge_table(into: &mut toml::Table, set: &toml::Table) {
    for (k, v) in set {
        let mut path: Vec<&str> = k.split('.').map(str::trim).collect();
        let last = path.pop().unwrap_or_default();
        let mut t = &mut *into;
        for p in path {
            let e = t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !e.is_table() {
                *e = toml::Value::Table(toml::Table::new());
            }
            t = e.as_table_mut().expect("just made a table");
        }
        match (t.get_mut(last), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge_table(a, b),
            _ => {
                t.insert(last.to_string(), v.clone());
            }
        }
    }
}

/// Parses `KEY=VALUE` as the launch file would read `KEY = VALUE` (a bare word that is not
/// TOML is taken as a string: `law=pid`).
pub fn parse_set(arg: &str) -> std::result::Result<toml::Table, String> {
    let (k, v) = arg
        .split_once('=')
        .ok_or_else(|| format!("`{arg}`: expected KEY=VALUE (e.g. lqr.max_torque_nm=2.0)"))?;
    let (k, v) = (k.trim(), v.trim());
    if k.is_empty() {
        return Err(format!("`{arg}`: the key is empty"));
    }
    let value: toml::Value = match toml::from_str::<toml::Table>(&format!("x = {v}")) {
        Ok(mut t) => t.remove("x").expect("parsed one key"),
        Err(_) => toml::Value::String(v.to_string()),
    };
    let mut t = toml::Table::new();
    t.insert(k.to_string(), value);
    Ok(t)
}

fn section_table<T: Serialize>(section: &T) -> toml::Table {
    toml::Table::try_from(section).expect("a role section always serialises")
}

fn from_table<T: serde::de::DeserializeOwned>(
    role: Role,
    t: toml::Table,
) -> std::result::Result<T, String> {
    T::deserialize(toml::Value::Table(t)).map_err(|e| {
        format!(
            "[{}]: {}",
            role.name(),
            e.to_string().trim().replace('\n', " ")
        )
    })
}

impl Plan {
    /// The plan a swap's new instance runs: this plan with the role's section changed as the
    /// swap says, validated like a launch file (and, for a controller, its law designed), so a
    /// bad swap is refused before anything starts.
    pub fn with_swap(&self, sw: &SwapConfig) -> std::result::Result<Plan, String> {
        if let Some(why) = not_swappable_reason(sw.role) {
            return Err(format!(
                "{} cannot be swapped: {why}; swappable: sensor, estimator, controller",
                sw.role.name()
            ));
        }
        let mut t = match sw.role {
            Role::Sensor => section_table(&self.launch.sensor),
            Role::Estimator => section_table(&self.launch.estimator),
            _ => section_table(&self.launch.controller),
        };
        if let Some(i) = sw.implementation {
            t.insert("implementation".into(), i.name().into());
        }
        if let Some(l) = sw.law {
            if sw.role != Role::Controller {
                return Err(format!(
                    "--law is the controller's; {} has no law",
                    sw.role.name()
                ));
            }
            t.insert("law".into(), l.name().into());
            // A law names the real controller.
            if sw.implementation.is_none() {
                t.insert("implementation".into(), "real".into());
            }
        }
        match &sw.executable {
            Some(exe) => {
                t.insert("executable".into(), exe.display().to_string().into());
                t.insert(
                    "args".into(),
                    toml::Value::Array(sw.args.iter().map(|a| a.as_str().into()).collect()),
                );
            }
            None if sw.implementation.is_some() || sw.law.is_some() => {
                // A built-in replaces an external program.
                t.remove("executable");
                t.insert("args".into(), toml::Value::Array(vec![]));
            }
            None => {}
        }
        merge_table(&mut t, &sw.set);
        let mut plan = self.clone();
        match sw.role {
            Role::Sensor => plan.launch.sensor = from_table(sw.role, t)?,
            Role::Estimator => plan.launch.estimator = from_table(sw.role, t)?,
            _ => plan.launch.controller = from_table(sw.role, t)?,
        }
        plan.launch.validate().map_err(|problems| {
            problems
                .iter()
                .map(|p| format!("{}: {}", p.field(), p.message))
                .collect::<Vec<_>>()
                .join("; ")
        })?;
        if let Some(exe) = plan.section(sw.role).executable() {
            let path = plan.resolve_path(exe);
            if !path.is_file() {
                return Err(format!("executable `{}` does not exist", path.display()));
            }
        }
        if sw.role == Role::Controller && plan.launch.controller.executable.is_none() {
            crate::controller::build_law(&plan).map_err(|e| match e {
                Error::Model(m) => format!(
                    "[controller.{}]: {m}{}",
                    plan.launch.controller.law.name(),
                    crate::controller::rate_note(&plan).unwrap_or_default()
                ),
                other => other.to_string(),
            })?;
        }
        Ok(plan)
    }

    /// One line on what provides a role in this plan: `real (lqr)`, `mock`, `exe PATH`.
    pub fn describe_role(&self, role: Role) -> String {
        let sec = self.section(role);
        if let Some(exe) = sec.executable() {
            return format!("exe {}", exe.display());
        }
        match (role, sec.implementation()) {
            (Role::Controller, Implementation::Real) => {
                format!("real ({})", self.launch.controller.law.name())
            }
            (Role::Estimator, Implementation::Real) => "real (kalman)".into(),
            (_, i) => i.name().into(),
        }
    }

    /// Cycle k of simulated time t.
    pub fn cycle_at(&self, t_s: f64) -> u64 {
        (t_s * self.launch.run.rate_hz).round().max(0.0) as u64
    }

    /// Cycles of a duration, at least 1.
    pub fn cycles_of(&self, d_s: f64) -> u64 {
        ((d_s * self.launch.run.rate_hz).round() as u64).max(1)
    }
}

/// One thing wrong with a launch file: where (table keys, and for an array of tables the
/// entry's index: `["plant", "disturbance", "1", "torque_nm"]`) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub path: Vec<String>,
    pub message: String,
}

impl Problem {
    pub fn at(path: Vec<&str>, message: String) -> Problem {
        Problem {
            path: path.into_iter().map(String::from).collect(),
            message,
        }
    }

    /// `plant.disturbance[1].torque_nm`.
    pub fn field(&self) -> String {
        let mut out = String::new();
        for seg in &self.path {
            if seg.parse::<usize>().is_ok() {
                out.push_str(&format!("[{seg}]"));
            } else {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(seg);
            }
        }
        out
    }

    /// Every problem on a line of its own: `FILE, line N, field `F`: why` (the line found in
    /// `text` when it is given).
    pub fn report(problems: &[Problem], file: &str, text: Option<&str>) -> String {
        problems
            .iter()
            .map(|p| {
                let line = text.and_then(|t| twip_model::toml_line_of(t, &p.path));
                match line {
                    Some(l) => format!("{file}, line {l}, field `{}`: {}", p.field(), p.message),
                    None => format!("{file}, field `{}`: {}", p.field(), p.message),
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl LaunchFile {
    /// Parses and validates launch-file text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<LaunchFile> {
        let lf: LaunchFile = toml::from_str(text)
            .map_err(|e| Error::Model(twip_model::toml_error(file, text, &e)))?;
        lf.validate()
            .map_err(|problems| Error::Config(Problem::report(&problems, file, Some(text))))?;
        Ok(lf)
    }

    /// Physically impossible or unsupported settings, as (field path, reason).
    pub fn validate(&self) -> std::result::Result<(), Vec<Problem>> {
        let mut bad = vec![];
        let r = &self.run;
        let rate_ok = r.rate_hz.is_finite() && r.rate_hz > 0.0 && r.rate_hz <= 100_000.0;
        if !rate_ok {
            bad.push(Problem::at(
                vec!["run", "rate_hz"],
                format!("must be in (0, 100000] Hz, got {}", r.rate_hz),
            ));
        }
        if let Some(d) = r.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            bad.push(Problem::at(
                vec!["run", "duration_s"],
                format!("must be a positive number of seconds, got {d}"),
            ));
        }
        // Roles whose `real` implementation needs hardware drivers twip does not have yet.
        let hardware = [
            (
                self.sensor.implementation,
                self.sensor.executable.is_some(),
                "sensor",
                "sensor acquisition from the robot's IMU and encoders",
            ),
            (
                self.motor.implementation,
                self.motor.executable.is_some(),
                "motor",
                "motor output to the robot's H-bridges",
            ),
        ];
        for (imp, external, role, what) in hardware {
            if imp == Implementation::Real && !external {
                bad.push(Problem::at(
                    vec![role, "implementation"],
                    format!(
                        "`real` {what} needs Linux hardware drivers that twip does not have yet; \
                         allowed here: \"mock\" (the desktop stand-in), or `executable = \"PATH\"` \
                         for a program of your own that speaks the same services"
                    ),
                ));
            }
        }
        if self.recorder.implementation != Implementation::Real {
            bad.push(Problem::at(
                vec!["recorder", "implementation"],
                "the recorder exists only as \"real\"".into(),
            ));
        }
        if self.plant.implementation == Implementation::Real {
            bad.push(Problem::at(
                vec!["plant", "implementation"],
                "the plant simulator exists only as \"mock\" (on the robot there is no plant \
                 process: the robot is the plant)"
                    .into(),
            ));
        }
        if self.sensor.noise_scale < 0.0 || !self.sensor.noise_scale.is_finite() {
            bad.push(Problem::at(
                vec!["sensor", "noise_scale"],
                "must be ≥ 0".into(),
            ));
        }
        let e = &self.estimator;
        for (f, v) in [
            ("process_noise_torque_nm", e.process_noise_torque_nm),
            ("accel_tilt_std_rad", e.accel_tilt_std_rad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bad.push(Problem::at(
                    vec!["estimator", f],
                    format!("must be > 0, got {v}"),
                ));
            }
        }
        let c = &self.controller;
        for (f, v) in [
            ("torque_limit_nm", c.torque_limit_nm),
            ("fall_cutoff_rad", c.fall_cutoff_rad),
            ("rearm_below_rad", c.rearm_below_rad),
            ("takeover_s", c.takeover_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bad.push(Problem::at(
                    vec!["controller", f],
                    format!("must be > 0, got {v}"),
                ));
            }
        }
        if c.rearm_below_rad >= c.fall_cutoff_rad {
            bad.push(Problem::at(
                vec!["controller", "rearm_below_rad"],
                format!(
                    "must be below fall_cutoff_rad ({}) for the hysteresis to work, got {}",
                    c.fall_cutoff_rad, c.rearm_below_rad
                ),
            ));
        }
        if c.lqr.max_state.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            bad.push(Problem::at(
                vec!["controller", "lqr", "max_state"],
                "every entry must be > 0 (Bryson's rule divides by it)".into(),
            ));
        }
        if !(c.lqr.max_torque_nm.is_finite() && c.lqr.max_torque_nm > 0.0) {
            bad.push(Problem::at(
                vec!["controller", "lqr", "max_torque_nm"],
                "must be > 0".into(),
            ));
        }
        if c.implementation == Implementation::Mock
            && c.script.kind == ScriptKind::Csv
            && c.script.file.is_none()
        {
            bad.push(Problem::at(
                vec!["controller", "script", "file"],
                "kind = \"csv\" needs file = \"PATH\" (header t,torque_nm)".into(),
            ));
        }
        if let Some(x) = &c.excitation {
            for (f, v) in [
                ("amplitude_nm", x.amplitude_nm),
                ("bit_s", x.bit_s),
                ("sweep_s", x.sweep_s),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    bad.push(Problem::at(
                        vec!["controller", "excitation", f],
                        format!("must be > 0, got {v}"),
                    ));
                }
            }
        }
        if self.motor.watchdog_periods == 0 {
            bad.push(Problem::at(
                vec!["motor", "watchdog_periods"],
                "must be at least 1".into(),
            ));
        }
        let p = &self.plant;
        if p.initial_state.iter().any(|v| !v.is_finite()) {
            bad.push(Problem::at(
                vec!["plant", "initial_state"],
                "must be finite".into(),
            ));
        }
        if p.substeps == 0 {
            bad.push(Problem::at(
                vec!["plant", "substeps"],
                "must be at least 1".into(),
            ));
        }
        for (i, d) in p.disturbance.iter().enumerate() {
            let idx = i.to_string();
            for (f, v, ok) in [
                ("at_s", d.at_s, d.at_s.is_finite() && d.at_s >= 0.0),
                (
                    "duration_s",
                    d.duration_s,
                    d.duration_s.is_finite() && d.duration_s > 0.0,
                ),
                ("torque_nm", d.torque_nm, d.torque_nm.is_finite()),
            ] {
                if !ok {
                    bad.push(Problem::at(
                        vec!["plant", "disturbance", &idx, f],
                        format!(
                            "push {} of [[plant.disturbance]] needs at_s ≥ 0, duration_s > 0 and a finite torque_nm; {f} is {v}",
                            i + 1
                        ),
                    ));
                }
            }
        }
        for role in Role::START_ORDER {
            let sup = match role {
                Role::Sensor => &self.sensor.supervision,
                Role::Estimator => &self.estimator.supervision,
                Role::Controller => &self.controller.supervision,
                Role::Motor => &self.motor.supervision,
                Role::Plant => &self.plant.supervision,
                Role::Recorder => &self.recorder.supervision,
            };
            let field = |f: &'static str| vec![role.name(), "supervision", f];
            if !(sup.backoff_s.is_finite() && (0.0..=MAX_WAIT_S).contains(&sup.backoff_s)) {
                bad.push(Problem::at(
                    field("backoff_s"),
                    format!("must be 0…{MAX_WAIT_S} s, got {}", sup.backoff_s),
                ));
            }
            if !(sup.ready_timeout_s.is_finite()
                && sup.ready_timeout_s > 0.0
                && sup.ready_timeout_s <= MAX_WAIT_S)
            {
                bad.push(Problem::at(
                    field("ready_timeout_s"),
                    format!(
                        "must be in (0, {MAX_WAIT_S}] s, got {}",
                        sup.ready_timeout_s
                    ),
                ));
            }
            let allowed: &[FailurePolicy] = match role {
                // The motor output is the safety end: without it nothing may run. The plant is
                // the robot itself.
                Role::Motor | Role::Plant => &[FailurePolicy::StopAll],
                Role::Recorder => &[FailurePolicy::StopAll, FailurePolicy::Ignore],
                _ => &[
                    FailurePolicy::StopAll,
                    FailurePolicy::Restart,
                    FailurePolicy::Ignore,
                ],
            };
            if !allowed.contains(&sup.on_failure) {
                let names: Vec<&str> = allowed.iter().map(|p| p.name()).collect();
                let why = match role {
                    Role::Motor => {
                        "the motor output dying always stops the run: it is the safety end"
                    }
                    Role::Plant => "the plant is the robot and the clock of the loop",
                    _ => "a lost log cannot be restarted into the same file",
                };
                bad.push(Problem::at(
                    field("on_failure"),
                    format!(
                        "`{}` is not allowed for the {} ({why}); allowed: {}",
                        sup.on_failure.name(),
                        role.name(),
                        names.join(", ")
                    ),
                ));
            }
        }
        let mut previous_switch: Option<u64> = None;
        for (i, sw) in self.swap.iter().enumerate() {
            let idx = i.to_string();
            if let Some(why) = not_swappable_reason(sw.role) {
                bad.push(Problem::at(
                    vec!["swap", &idx, "role"],
                    format!(
                        "{} cannot be swapped: {why}; swappable: sensor, estimator, controller",
                        sw.role.name()
                    ),
                ));
            }
            if sw.law.is_some() && sw.role != Role::Controller {
                bad.push(Problem::at(
                    vec!["swap", &idx, "law"],
                    "only a controller has a law".into(),
                ));
            }
            if !(sw.warmup_s.is_finite() && sw.warmup_s > 0.0 && sw.warmup_s <= MAX_WAIT_S) {
                bad.push(Problem::at(
                    vec!["swap", &idx, "warmup_s"],
                    format!("must be in (0, {MAX_WAIT_S}] s, got {}", sw.warmup_s),
                ));
            }
            if !(sw.at_s.is_finite() && sw.at_s >= 0.0) {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!("must be ≥ 0 s, got {}", sw.at_s),
                ));
            }
            // Timing needs a valid rate, switch time and warm-up (each refused above if not).
            let timing_ok = rate_ok
                && sw.at_s.is_finite()
                && sw.at_s >= 0.0
                && sw.warmup_s.is_finite()
                && sw.warmup_s > 0.0;
            let k = (sw.at_s * r.rate_hz).round() as u64;
            let w = ((sw.warmup_s * r.rate_hz).round() as u64).max(1);
            if timing_ok && k < w + 1 {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!(
                        "a swap at {} s leaves no room for its {} s warm-up after the start; \
                         the earliest is {} s",
                        sw.at_s,
                        sw.warmup_s,
                        (w + 1) as f64 / r.rate_hz
                    ),
                ));
            } else if timing_ok
                && let Some(p) = previous_switch
                && k - w <= p
            {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!(
                        "swaps must be in time order, each warm-up ({} s) starting after the \
                         previous switch: the swap at {} s overlaps the one before it",
                        sw.warmup_s, sw.at_s
                    ),
                ));
            }
            if let Some(d) = r.duration_s
                && sw.at_s >= d
            {
                bad.push(Problem::at(
                    vec!["swap", &idx, "at_s"],
                    format!("{} s is not before the end of the run ({d} s)", sw.at_s),
                ));
            }
            previous_switch = Some(k);
        }
        if bad.is_empty() { Ok(()) } else { Err(bad) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "[run]\nclock = \"lockstep\"\n";

    #[test]
    fn minimal_launch_file_gets_desktop_defaults() {
        let lf = LaunchFile::parse(MINIMAL, "x.toml").unwrap();
        assert_eq!(lf.run.rate_hz, 1000.0);
        assert_eq!(lf.sensor.implementation, Implementation::Mock);
        assert_eq!(lf.estimator.implementation, Implementation::Real);
        assert_eq!(lf.motor.watchdog_periods, 3);
    }

    /// `launch/reference.toml` is the documentation of every field: loading it gives exactly
    /// the defaults, and every field of the defaults is written in it (commented out where it
    /// has no value by default), in its table.
    #[test]
    fn reference_launch_file_shows_every_field_with_its_default() {
        let text = include_str!("../../launch/reference.toml");
        let reference = LaunchFile::parse(text, "reference.toml").unwrap();
        let defaults = LaunchFile::parse("[run]\nclock = \"realtime\"\n", "x.toml").unwrap();
        assert_eq!(reference, defaults);
        // (table, key) of every `key =` line, commented or not, and every `[[table]]` header.
        let mut table = String::new();
        let mut written = std::collections::BTreeSet::new();
        for line in text.lines() {
            let l = line.trim_start_matches('#').trim();
            if let Some(h) = l.strip_prefix("[[").and_then(|h| h.split_once("]]")) {
                written.insert(h.0.to_string());
                if !line.starts_with('#') {
                    table = h.0.to_string();
                }
            } else if let Some(h) = l.strip_prefix('[').and_then(|h| h.split_once(']'))
                && !line.starts_with('#')
            {
                table = h.0.to_string();
            } else if let Some((key, _)) = l.split_once('=')
                && key
                    .trim()
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_')
            {
                written.insert(format!("{table}.{}", key.trim()));
            }
        }
        fn paths(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
            match v {
                serde_json::Value::Object(m) => {
                    for (k, x) in m {
                        let p = if at.is_empty() {
                            k.clone()
                        } else {
                            format!("{at}.{k}")
                        };
                        paths(x, p, out);
                    }
                }
                _ => out.push(at),
            }
        }
        let mut all = vec![];
        paths(
            &serde_json::to_value(&defaults).unwrap(),
            String::new(),
            &mut all,
        );
        let missing: Vec<&String> = all.iter().filter(|p| !written.contains(*p)).collect();
        assert!(
            missing.is_empty(),
            "not in launch/reference.toml: {missing:?}"
        );
        assert!(all.len() > 90, "{}", all.len());
    }

    #[test]
    fn unknown_role_names_file_line_and_allowed_values() {
        let text = format!("{MINIMAL}\n[sensr]\nimplementation = \"mock\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(msg.contains("x.toml, line 4"), "{msg}");
        assert!(msg.contains("sensr") && msg.contains("estimator"), "{msg}");
    }

    #[test]
    fn unknown_implementation_lists_the_allowed_ones() {
        let text = format!("{MINIMAL}[controller]\nimplementation = \"fancy\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("line 4") && msg.contains("`real`") && msg.contains("`mock`"),
            "{msg}"
        );
    }

    #[test]
    fn real_sensor_is_a_clear_error_not_a_fallback() {
        let text = format!("{MINIMAL}[sensor]\nimplementation = \"real\"\n");
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("line 4") && msg.contains("sensor.implementation"),
            "{msg}"
        );
        assert!(msg.contains("hardware drivers"), "{msg}");
    }

    fn plan_of(text: &str) -> Plan {
        Plan {
            launch_file: "x.toml".into(),
            base_dir: ".".into(),
            prefix: "twiptest_".into(),
            launch: LaunchFile::parse(text, "x.toml").unwrap(),
            params: Params::thesis(),
            effects: Default::default(),
        }
    }

    fn swap(role: Role) -> SwapConfig {
        SwapConfig {
            at_s: 0.0,
            role,
            implementation: None,
            law: None,
            executable: None,
            args: vec![],
            set: toml::Table::new(),
            warmup_s: 0.1,
        }
    }

    #[test]
    fn a_swap_changes_only_what_it_names_and_refuses_what_cannot_be() {
        let plan = plan_of(MINIMAL);
        let mut sw = swap(Role::Controller);
        sw.law = Some(LawKind::PolePlacement);
        sw.set = parse_set("torque_limit_nm=2.0").unwrap();
        merge_table(
            &mut sw.set,
            &parse_set("pole_placement.poles=[[-50.0, 0.0], [-10.0, 0.0], [-5.021, 0.0]]").unwrap(),
        );
        let p = plan.with_swap(&sw).unwrap();
        assert_eq!(p.launch.controller.law, LawKind::PolePlacement);
        assert_eq!(p.launch.controller.torque_limit_nm, 2.0);
        assert_eq!(p.launch.controller.pole_placement.poles[0], [-50.0, 0.0]);
        assert_eq!(
            p.launch.estimator, plan.launch.estimator,
            "other roles untouched"
        );
        assert_eq!(p.describe_role(Role::Controller), "real (pole_placement)");
        // An unknown key names itself and the allowed ones.
        let mut bad = swap(Role::Controller);
        bad.set = parse_set("lqr.max_torq=2").unwrap();
        let e = plan.with_swap(&bad).unwrap_err();
        assert!(e.contains("max_torq") && e.contains("max_torque_nm"), "{e}");
        // A value the launch file would refuse is refused the same way.
        let mut bad = swap(Role::Controller);
        bad.set = parse_set("torque_limit_nm=-1").unwrap();
        let e = plan.with_swap(&bad).unwrap_err();
        assert!(e.contains("controller.torque_limit_nm"), "{e}");
        // A law that cannot be designed.
        let mut bad = swap(Role::Controller);
        bad.law = Some(LawKind::PolePlacement);
        bad.set = parse_set("pole_placement.poles=[[1.0, 0.0]]").unwrap();
        assert!(plan.with_swap(&bad).unwrap_err().contains("pole_placement"));
        // Roles that are not swapped while running.
        for r in [Role::Motor, Role::Plant, Role::Recorder] {
            let e = plan.with_swap(&swap(r)).unwrap_err();
            assert!(e.contains("cannot be swapped"), "{e}");
        }
        let mut bad = swap(Role::Estimator);
        bad.law = Some(LawKind::Pid);
        assert!(plan.with_swap(&bad).unwrap_err().contains("no law"));
        // A bare word is a string.
        assert_eq!(parse_set("law=pid").unwrap()["law"].as_str(), Some("pid"));
        assert!(parse_set("nokey").is_err());
    }

    /// Every problem of a file is reported at once, each on its line; a push's problem names
    /// that push (its index and line), not the last one, and no Rust struct.
    #[test]
    fn validation_reports_every_problem_with_its_own_line() {
        let text = format!(
            "{MINIMAL}rate_hz = -1.0\n[controller]\ntorque_limit_nm = 0.0\n\
             [[plant.disturbance]]\nat_s = 1.0\nduration_s = 0.1\ntorque_nm = 1.0\n\
             [[plant.disturbance]]\nat_s = 2.0\nduration_s = -0.1\ntorque_nm = 1.0\n\
             [[plant.disturbance]]\nat_s = 3.0\nduration_s = 0.1\ntorque_nm = 1.0\n"
        );
        let msg = LaunchFile::parse(&text, "x.toml").unwrap_err().to_string();
        let lines: Vec<&str> = msg.lines().collect();
        assert_eq!(lines.len(), 3, "{msg}");
        assert!(
            lines[0].starts_with("x.toml, line 3, field `run.rate_hz`"),
            "{msg}"
        );
        assert!(
            lines[1].starts_with("x.toml, line 5, field `controller.torque_limit_nm`"),
            "{msg}"
        );
        assert!(
            lines[2].starts_with("x.toml, line 12, field `plant.disturbance[1].duration_s`")
                && lines[2].contains("push 2")
                && !lines[2].contains("Disturbance {"),
            "{msg}"
        );
    }

    #[test]
    fn scheduled_swaps_are_checked_for_order_and_room() {
        let ok = format!(
            "{MINIMAL}duration_s = 5.0\n[[swap]]\nat_s = 1.0\nrole = \"controller\"\nlaw = \"pole_placement\"\n[[swap]]\nat_s = 2.0\nrole = \"estimator\"\nimplementation = \"mock\"\n"
        );
        let lf = LaunchFile::parse(&ok, "x.toml").unwrap();
        assert_eq!(lf.swap.len(), 2);
        let early = format!("{MINIMAL}[[swap]]\nat_s = 0.05\nrole = \"controller\"\n");
        let msg = LaunchFile::parse(&early, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("swap[0].at_s") && msg.contains("warm-up"),
            "{msg}"
        );
        let out_of_order = format!(
            "{MINIMAL}[[swap]]\nat_s = 2.0\nrole = \"controller\"\n[[swap]]\nat_s = 1.0\nrole = \"controller\"\n"
        );
        let msg = LaunchFile::parse(&out_of_order, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("time order"), "{msg}");
        let motor = format!("{MINIMAL}[[swap]]\nat_s = 1.0\nrole = \"motor\"\n");
        let msg = LaunchFile::parse(&motor, "x.toml").unwrap_err().to_string();
        assert!(msg.contains("safety end"), "{msg}");
        let restart_motor = format!("{MINIMAL}[motor.supervision]\non_failure = \"restart\"\n");
        let msg = LaunchFile::parse(&restart_motor, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("motor.supervision.on_failure") && msg.contains("stop_all"),
            "{msg}"
        );
    }

    #[test]
    fn zero_rate_names_the_parameter() {
        let text = "[run]\nclock = \"realtime\"\nrate_hz = 0\n";
        let msg = LaunchFile::parse(text, "x.toml").unwrap_err().to_string();
        assert!(
            msg.contains("line 3") && msg.contains("run.rate_hz"),
            "{msg}"
        );
    }
}
