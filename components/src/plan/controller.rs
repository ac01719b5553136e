//! The controller's section: which law, its settings, the safety envelope, the script of the
//! mock and the identification excitation.

use super::*;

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
#[serde(default, deny_unknown_fields)]
pub struct LqrConfig {
    pub state: FeedbackState,
    /// Bryson's rule (the default weights): the largest acceptable
    /// [θ1 (rad), θ1' (rad/s), θ2 (rad), θ2' (rad/s)]; Q = diag(1/max²) on the chosen state.
    pub max_state: [f64; 4],
    /// Bryson's rule for the input: R = 1/max_torque², N·m.
    pub max_torque_nm: f64,
    /// Explicit Q (n×n for the chosen state), replacing Bryson's rule.
    pub q: Option<Vec<Vec<f64>>>,
    /// Explicit R (> 0), replacing Bryson's rule.
    pub r: Option<f64>,
    pub design_model: DesignModel,
    /// A continuous model entered directly (n×n and n for the chosen state), as the thesis's
    /// LabVIEW front end allowed; replaces the design model.
    pub a: Option<Vec<Vec<f64>>>,
    pub b: Option<Vec<f64>>,
}

impl Default for LqrConfig {
    fn default() -> Self {
        LqrConfig {
            state: FeedbackState::Full,
            max_state: [1.0, 1.0, 0.05, 0.5],
            max_torque_nm: 2.5,
            q: None,
            r: None,
            design_model: DesignModel::Thesis,
            a: None,
            b: None,
        }
    }
}

/// Pole placement (Ackermann, on the discretised model: continuous poles p map to e^{p·dt}).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolePlacementConfig {
    pub state: FeedbackState,
    /// Continuous closed-loop poles as [re, im] pairs, 1/s; complex ones in conjugate pairs.
    /// Default, the thesis's §5.2 design: the unstable pole (+5.02) to −100, the slow one
    /// (−0.0029, a 340 s time constant) to −10, the stable −5.02 left where it is.
    pub poles: Vec<[f64; 2]>,
    pub design_model: DesignModel,
}

impl Default for PolePlacementConfig {
    fn default() -> Self {
        PolePlacementConfig {
            state: FeedbackState::Balance,
            poles: vec![[-100.0, 0.0], [-10.0, 0.0], [-5.021, 0.0]],
            design_model: DesignModel::Thesis,
        }
    }
}

/// PID on θ2: C(s) = kp + ki/s + kd·s/(1 + s/ωf), ωf = 2π·derivative_cutoff_hz. Defaults:
/// the thesis's 17 000 (s² + 16 s + 128)/s (§4.4), i.e. kd = 17 000, kp = 272 000,
/// ki = 2 176 000.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PidConfig {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Cutoff of the derivative's low-pass, Hz (the ideal derivative is not realisable).
    pub derivative_cutoff_hz: f64,
}

impl Default for PidConfig {
    fn default() -> Self {
        PidConfig {
            kp: 17_000.0 * 16.0,
            ki: 17_000.0 * 128.0,
            kd: 17_000.0,
            derivative_cutoff_hz: 100.0,
        }
    }
}

/// Lead-lag on θ2: C(s) = gain·(1 + lead_zero_s·s)(1 + lag_zero_s·s) / (s·(1 + lead_pole_s·s)).
/// Defaults: the thesis's 3300 (1 + 0.062 s)(1 + 370 s)/(s (1 + 0.02 s)) (§4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeadLagConfig {
    pub gain: f64,
    pub lead_zero_s: f64,
    pub lag_zero_s: f64,
    pub lead_pole_s: f64,
}

impl Default for LeadLagConfig {
    fn default() -> Self {
        LeadLagConfig {
            gain: 3300.0,
            lead_zero_s: 0.062,
            lag_zero_s: 370.0,
            lead_pole_s: 0.02,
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
#[serde(default, deny_unknown_fields)]
pub struct ScriptConfig {
    pub kind: ScriptKind,
    /// Step height or chirp amplitude, N·m.
    pub amplitude_nm: f64,
    /// Step time, or chirp start, s.
    pub start_s: f64,
    /// Chirp start and end frequency, Hz, swept linearly over `sweep_s`.
    pub f0_hz: f64,
    pub f1_hz: f64,
    pub sweep_s: f64,
    /// CSV profile with a header `t,torque_nm` (s, N·m), held piecewise constant; relative to
    /// the launch file.
    pub file: Option<PathBuf>,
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
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    #[serde(default)]
    pub rt: RtConfig,
    pub law: LawKind,
    /// |τ| limit, N·m (the thesis: ±2.5 N·m, "the corresponding ±6 V").
    pub torque_limit_nm: f64,
    /// |θ2| beyond which the robot has fallen: zero torque, disarmed, rad.
    pub fall_cutoff_rad: f64,
    /// Re-arm once |θ2| is back below this, rad (hysteresis).
    pub rearm_below_rad: f64,
    /// The pick-up check (a balancing law's): wheels that spin up with the body still mean
    /// the robot is held off the ground: 0 V until it stands upright and still.
    pub pick_up_check: bool,
    /// Bumpless transfer when this controller takes over from another (a swap): its first
    /// command continues the previous one, and the difference decays with this time
    /// constant, s.
    pub takeover_s: f64,
    pub lqr: LqrConfig,
    pub pole_placement: PolePlacementConfig,
    pub pid: PidConfig,
    pub lead_lag: LeadLagConfig,
    pub manual: ManualConfig,
    pub transfer_function: TransferFunctionConfig,
    pub script: ScriptConfig,
    /// An identification signal added to the command of any law (none by default).
    pub excitation: Option<ExcitationConfig>,
    /// How a law that drives shapes the set-point's speed (with a `[setpoint]` only).
    pub drive: DriveLimits,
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

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            law: LawKind::Lqr,
            torque_limit_nm: 2.5,
            fall_cutoff_rad: 0.6,
            rearm_below_rad: 0.05,
            pick_up_check: true,
            takeover_s: 0.05,
            lqr: LqrConfig::default(),
            pole_placement: PolePlacementConfig::default(),
            pid: PidConfig::default(),
            lead_lag: LeadLagConfig::default(),
            manual: ManualConfig::default(),
            transfer_function: TransferFunctionConfig::default(),
            script: ScriptConfig::default(),
            excitation: None,
            drive: DriveLimits::default(),
        }
    }
}
role_section!(ControllerConfig);

/// The limits a driving set-point is shaped by (`[controller.drive]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveLimits {
    /// Top forward speed, m/s; none: the speed at which the motors' back-EMF leaves
    /// `balance_torque_share` of the torque limit for balancing.
    pub max_speed_m_s: Option<f64>,
    /// Forward acceleration limit, m/s² (also limited by `max_lean_rad`).
    pub max_accel_m_s2: f64,
    /// Forward jerk limit, m/s³ (also limited by `max_lean_rate_rad_s`).
    pub max_jerk_m_s3: f64,
    /// The largest steady lean the reference may ask for, rad: the acceleration limit is at
    /// most the one whose lean this is.
    pub max_lean_rad: f64,
    /// How fast the reference's lean may change, rad/s: the jerk limit is at most the one
    /// whose lean changes this fast. A lean the body is asked to take faster than it can (it
    /// must first roll back to tip forward) kicks the torque far past its limit.
    pub max_lean_rate_rad_s: f64,
    /// The share of the torque limit kept for balancing at top speed (when the top speed
    /// is derived).
    pub balance_torque_share: f64,
    /// Top yaw rate, rad/s; none: the rate at which the motors' back-EMF takes
    /// `yaw_torque_share` of the torque limit as turning torque.
    pub max_yaw_rate_rad_s: Option<f64>,
    /// The share of the torque limit a steady turn at the derived top yaw rate takes.
    pub yaw_torque_share: f64,
    /// Yaw acceleration and jerk limits, rad/s², rad/s³.
    pub max_yaw_accel_rad_s2: f64,
    pub max_yaw_jerk_rad_s3: f64,
    /// The heading loop's bandwidth, rad/s (critically damped, on the yaw model with its
    /// motors).
    pub yaw_bandwidth_rad_s: f64,
}

impl Default for DriveLimits {
    fn default() -> Self {
        DriveLimits {
            max_speed_m_s: None,
            max_accel_m_s2: 0.5,
            max_jerk_m_s3: 1.0,
            // A tenth of the envelope's default re-arm band's tilt range: recoverable by far.
            max_lean_rad: 0.05,
            max_lean_rate_rad_s: 0.2,
            balance_torque_share: 0.5,
            max_yaw_rate_rad_s: None,
            // Forward at top speed takes half, a turn at top yaw rate a quarter: a quarter is
            // left for balancing, and balancing comes first (a turn yields its torque).
            yaw_torque_share: 0.25,
            max_yaw_accel_rad_s2: 1.0,
            max_yaw_jerk_rad_s3: 5.0,
            // A fifth of the tracker's 40 rad/s, and a few times the yaw's own 1/0.35 s.
            yaw_bandwidth_rad_s: 8.0,
        }
    }
}
