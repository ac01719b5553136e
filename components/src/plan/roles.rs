//! The sections of the sensor, estimator, motor, plant, recorder and set-point.

use super::*;

/// Writes every control cycle to a run log (see `twip_model::runlog` for the format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderConfig {
    /// Only `real` exists.
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    #[serde(default)]
    pub rt: RtConfig,
    /// The CSV file to write, relative to the launch file; none = no recorder.
    pub file: Option<PathBuf>,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        RecorderConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            file: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    #[serde(default)]
    pub rt: RtConfig,
    /// Multiplies the parameter file's sensor noise (0 = noiseless readings).
    pub noise_scale: f64,
    /// Which driver: `mock` (readings from the simulator's state) or `iio` (the robot's
    /// analog IMU through an IIO ADC, `[sensor.iio]`, and its encoders through the counter
    /// subsystem, `[sensor.encoders]`). Default: the implementation's (mock → mock,
    /// real → iio).
    pub driver: Option<SensorDriverKind>,
    pub iio: Option<crate::sensor::iio::IioImuConfig>,
    pub encoders: Option<crate::sensor::iio::CounterEncodersConfig>,
    /// The desktop sensor's gyro bias at the start, rad/s (a MEMS gyro reads a few mrad/s
    /// at rest), and its random walk, rad/s per √s (the bias drifts).
    pub gyro_bias_rad_s: f64,
    pub gyro_bias_walk_rad_s_sqrt_s: f64,
    /// Sensor faults the desktop sensor injects (testing the estimator's fault handling).
    pub fault: Vec<SensorFaultInjection>,
}

/// A sensor fault injected into the desktop sensor's readings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFaultInjection {
    pub channel: SensorChannel,
    pub kind: SensorFaultKind,
    /// Start, s of simulated time.
    pub at_s: f64,
    /// How long, s; omitted: to the end of the run.
    pub duration_s: Option<f64>,
}

/// The desktop sensor's channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorChannel {
    AccelX,
    AccelY,
    Gyro,
    EncoderLeft,
    EncoderRight,
}

impl SensorChannel {
    pub fn is_encoder(self) -> bool {
        matches!(
            self,
            SensorChannel::EncoderLeft | SensorChannel::EncoderRight
        )
    }
}

/// How a channel fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorFaultKind {
    /// The driver reads nothing: NaN (analog channels).
    Nan,
    /// Stuck at 0 V (analog channels).
    RailLow,
    /// Stuck at the sensors' supply voltage (analog channels).
    RailHigh,
    /// A reading no part could produce: 1.5 × the supply (analog), a jump of a million
    /// counts (encoders).
    OutOfRange,
    /// The value of the fault's start, held (analog channels: an encoder that stops counting
    /// looks like a wheel standing still).
    Frozen,
}

/// The sensor acquisition's drivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorDriverKind {
    Mock,
    Iio,
}

impl SensorConfig {
    /// The driver this section asks for.
    pub fn driver_kind(&self) -> SensorDriverKind {
        self.driver.unwrap_or(match self.implementation {
            Implementation::Mock => SensorDriverKind::Mock,
            Implementation::Real => SensorDriverKind::Iio,
        })
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            noise_scale: 1.0,
            driver: None,
            iio: None,
            encoders: None,
            gyro_bias_rad_s: 0.0,
            gyro_bias_walk_rad_s_sqrt_s: 0.0,
            fault: vec![],
        }
    }
}
role_section!(SensorConfig);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    #[serde(default)]
    pub rt: RtConfig,
    /// Which estimator the real implementation runs.
    pub kind: EstimatorKind,
    /// Process noise of the full-state Kalman filters: 1σ of unmodelled torque on each body,
    /// N·m.
    pub process_noise_torque_nm: f64,
    /// 1σ of the accelerometer tilt the full-state Kalman filters assume, rad. Omitted: the
    /// parameter file's accelerometer noise over its sensitivity (those filters model the
    /// sensor point's acceleration, so only the noise is left).
    pub accel_tilt_std_rad: Option<f64>,
    /// The model the Kalman filters predict with. Default `with_motors`: the estimator should
    /// know the robot as built (back-EMF); the controller may still be designed as the thesis
    /// did.
    pub design_model: DesignModel,
    /// The thesis's signal path: the Butterworth low-pass on the gyro.
    pub gyro_filter: GyroFilterConfig,
    /// `kind = "complementary"`.
    pub complementary: ComplementaryConfig,
    /// `kind = "tilt_bias_kalman"`.
    pub tilt_bias: TiltBiasConfig,
    /// The gyro bias the bias-estimating filters assume.
    pub gyro_bias: GyroBiasConfig,
    /// Per-state toggles, as on the thesis's front panel: true takes the state from the
    /// thesis's signal path (the raw measurement) instead of the estimator.
    pub measured: MeasuredToggles,
    /// Sensor fault detection and when to tell the controller to go safe.
    pub faults: FaultConfig,
}

/// The estimators of the real implementation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// Kalman filter on the linear model: x = [θ1, θ1', θ2, θ2'] from accelerometer, gyro and
    /// encoders, the commanded torque as input.
    FullStateKalman,
    /// The same with the gyro's bias as a fifth state.
    FullStateBiasKalman,
    /// Two states, tilt and gyro bias: the gyro as input, the accelerometer's tilt as
    /// measurement; θ1, θ1' from the encoders.
    TiltBiasKalman,
    /// The complementary filter: integrated gyro above `complementary.cutoff_hz`,
    /// accelerometer tilt below; θ1, θ1' from the encoders.
    Complementary,
    /// The thesis's signal path alone (every Kalman toggle off): accelerometer tilt, the
    /// Butterworth-filtered gyro, θ1 and θ1' from the encoders.
    Measured,
}

impl EstimatorKind {
    pub const ALL: [EstimatorKind; 5] = [
        EstimatorKind::FullStateKalman,
        EstimatorKind::FullStateBiasKalman,
        EstimatorKind::TiltBiasKalman,
        EstimatorKind::Complementary,
        EstimatorKind::Measured,
    ];

    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::FullStateKalman => "full_state_kalman",
            EstimatorKind::FullStateBiasKalman => "full_state_bias_kalman",
            EstimatorKind::TiltBiasKalman => "tilt_bias_kalman",
            EstimatorKind::Complementary => "complementary",
            EstimatorKind::Measured => "measured",
        }
    }
}

/// The Butterworth low-pass of the thesis's gyro path (§7: "a low-pass Butterworth filter
/// was used"; it gives neither order nor cutoff).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroFilterConfig {
    /// 0 (no filter) to 8.
    pub order: u32,
    /// −3 dB frequency, Hz (at or above half the loop rate: no filter).
    pub cutoff_hz: f64,
    /// The encoders' speed goes through a low-pass of the same order (at least 1) at this
    /// cutoff, Hz.
    pub wheel_speed_cutoff_hz: f64,
}

impl Default for GyroFilterConfig {
    fn default() -> Self {
        GyroFilterConfig {
            order: 2,
            cutoff_hz: 25.0,
            wheel_speed_cutoff_hz: 10.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ComplementaryConfig {
    /// Crossover, Hz: the accelerometer below, the integrated gyro above.
    pub cutoff_hz: f64,
}

impl Default for ComplementaryConfig {
    fn default() -> Self {
        ComplementaryConfig { cutoff_hz: 0.5 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TiltBiasConfig {
    /// 1σ of the accelerometer tilt at 1 g, rad: its noise plus the motion it cannot tell
    /// from gravity (this filter has no model of the motion).
    pub accel_tilt_std_rad: f64,
    /// The departure of |specific force| from 1 g that doubles the tilt's variance, g (it
    /// grows with the departure's square).
    pub trust_band_g: f64,
}

impl Default for TiltBiasConfig {
    fn default() -> Self {
        TiltBiasConfig {
            accel_tilt_std_rad: 0.02,
            trust_band_g: 0.02,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroBiasConfig {
    /// The bias's random walk, rad/s per √s.
    pub walk_rad_s_sqrt_s: f64,
    /// 1σ of the bias at the start, rad/s.
    pub initial_std_rad_s: f64,
}

impl Default for GyroBiasConfig {
    fn default() -> Self {
        GyroBiasConfig {
            walk_rad_s_sqrt_s: 1e-3,
            initial_std_rad_s: 0.1,
        }
    }
}

/// Which states come from the raw measurement (the thesis's signal path) rather than the
/// estimator. A state whose sensor is faulty this cycle comes from the estimator.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeasuredToggles {
    /// θ1: the encoders plus the accelerometer's tilt.
    pub theta1: bool,
    /// θ1': the encoders' filtered speed plus the filtered gyro.
    pub theta1_rate: bool,
    /// θ2: the accelerometer's tilt.
    pub theta2: bool,
    /// θ2': the Butterworth-filtered gyro.
    pub theta2_rate: bool,
    /// θ2'': the difference of the filtered gyro (the full-state filters otherwise give the
    /// model's; the others always measure it).
    pub theta2_accel: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Readings in a row with a faulty channel the filter rides out (predicting without the
    /// channel); on the next one the estimate is flagged faulty for good (the controller then
    /// commands 0 N·m and the motors get 0 V; an instance taking over stays safe; a new
    /// launch clears it). 0: the first faulty reading. At most 100 000.
    pub go_safe_after: u32,
    /// Identical analog samples in a row that count as a frozen sensor (0: no check; else at
    /// least 2). Not applied to a noiseless simulated sensor (`sensor.noise_scale = 0` with
    /// the simulator), whose readings at rest legitimately repeat.
    pub frozen_after: u32,
    /// A voltage within this of 0 V or of the sensors' supply (parameter file,
    /// `sensors.supply_v`) counts as stuck at the rail, V (below a quarter of the supply).
    pub rail_margin_v: f64,
    /// The fastest the wheels turn relative to the body, rad/s: an encoder jumping further
    /// in one period is faulty.
    pub max_wheel_speed_rad_s: f64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            go_safe_after: 20,
            frozen_after: 200,
            rail_margin_v: 0.01,
            max_wheel_speed_rad_s: 100.0,
        }
    }
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            kind: EstimatorKind::FullStateKalman,
            process_noise_torque_nm: 0.2,
            accel_tilt_std_rad: None,
            design_model: DesignModel::WithMotors,
            gyro_filter: GyroFilterConfig::default(),
            complementary: ComplementaryConfig::default(),
            tilt_bias: TiltBiasConfig::default(),
            gyro_bias: GyroBiasConfig::default(),
            measured: MeasuredToggles::default(),
            faults: FaultConfig::default(),
        }
    }
}
role_section!(EstimatorConfig);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorConfig {
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    #[serde(default)]
    pub rt: RtConfig,
    /// 0 V when no fresh command arrived within this many control periods.
    pub watchdog_periods: u32,
    /// Which driver: `mock` (the simulator's) or `pwm_sysfs` (the robot's H-bridges: a sysfs
    /// PWM channel and a direction GPIO per motor, wired in `[motor.hbridge]`). Default: the
    /// implementation's (`mock` → mock, `real` → pwm_sysfs).
    pub driver: Option<MotorDriverKind>,
    /// The H-bridges' wiring and limits (with `driver = "pwm_sysfs"`).
    pub hbridge: Option<crate::motor::hbridge::HBridgeConfig>,
}

/// The motor output's drivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorDriverKind {
    Mock,
    PwmSysfs,
}

impl MotorConfig {
    /// The driver this section asks for.
    pub fn driver_kind(&self) -> MotorDriverKind {
        self.driver.unwrap_or(match self.implementation {
            Implementation::Mock => MotorDriverKind::Mock,
            Implementation::Real => MotorDriverKind::PwmSysfs,
        })
    }
}

impl Default for MotorConfig {
    fn default() -> Self {
        MotorConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            watchdog_periods: 3,
            driver: None,
            hbridge: None,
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

/// The robot picked up: from `at_s` for `duration_s` a hand holds the body where it is (at
/// rest) with the wheels off the ground; then it is set down as it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PickUp {
    pub at_s: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// Only `mock` exists: the plant simulator is the desktop stand-in for the robot itself.
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly.
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    #[serde(default)]
    pub rt: RtConfig,
    /// Initial [θ1, θ1', θ2, θ2'] (rad, rad/s, rad, rad/s).
    pub initial_state: [f64; 4],
    /// Model the motors' back-EMF (the robot as built). false = the thesis's design model.
    pub back_emf: bool,
    /// RK4 substeps per control period.
    pub substeps: u32,
    /// The robot on a stand, wheels in the air (the drive characterisation a builder does
    /// before balancing): the body is held at its initial tilt and the wheels spin on their
    /// own inertia, driven by the motors against their losses. The encoder then logs the
    /// drive (`twip diagnose LOG --model launch/drives/thesis_wheels.toml
    /// --columns position=encoder_angle`).
    pub wheels_up: bool,
    /// Emulate the robot's devices for the real drivers (lockstep only): each cycle the
    /// plant writes the IMU's ADC inputs and the encoder counts into the files the real
    /// sensor (driver "iio") reads, and takes the motor voltages from the PWM and direction
    /// files the real motor output (driver "pwm_sysfs") writes. The files live at the roots
    /// of `[sensor.iio]`, `[sensor.encoders]` and `[motor.hbridge]` (never under /sys or
    /// /dev); the launcher makes them at start.
    pub emulate_devices: bool,
    /// |θ2| below which the robot counts as settled after a push, rad.
    pub settle_band_rad: f64,
    pub disturbance: Vec<Disturbance>,
    /// Times a hand picks the robot up (the controller's pick-up check should cut the motors).
    pub pick_up: Vec<PickUp>,
    /// A robot that turns (a launch with `[setpoint]`): each motor (left, right) as built,
    /// its torque and back-EMF constants against the parameter file's (0.9: a tenth weaker).
    /// The heading loop is what keeps such a robot straight.
    pub motor_scale: [f64; 2],
    /// A robot that turns, wired wrong: the left driver's leads on the right motor and the
    /// right's on the left (to see the heading loop's sign check name it).
    pub crossed_motors: bool,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            initial_state: [0.0, 0.0, 0.02, 0.0],
            back_emf: true,
            substeps: 1,
            wheels_up: false,
            emulate_devices: false,
            settle_band_rad: 0.01,
            disturbance: vec![],
            pick_up: vec![],
            motor_scale: [1.0, 1.0],
            crossed_motors: false,
        }
    }
}
role_section!(PlantConfig);
role_section!(RecorderConfig, asked: |s: &RecorderConfig| s.file.is_some());

/// `[setpoint]`: which set-point source, and how long a command holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SetpointConfig {
    /// `mock`: the scripted path of `script`; `real`: the relay of the commands that
    /// `twip teleop` sends from a terminal (each holds for the teleop's own `--valid-for`).
    pub implementation: Implementation,
    pub executable: Option<PathBuf>,
    pub args: Vec<String>,
    /// What happens when this component exits unexpectedly: by default the run goes on
    /// without it, and the dead-man rule stops the robot, which keeps balancing (a lost
    /// set-point is a lost link, not a fault of the loop).
    pub supervision: SupervisionConfig,
    /// Real-time settings of its process.
    pub rt: RtConfig,
    /// `[t_s, forward_m_s, yaw_rate_rad_s]` rows in time order, each held until the next;
    /// before the first row the robot stands. Empty: no set-point role in the launch.
    pub script: Vec<[f64; 3]>,
    /// How long each scripted command holds after it is published, s: an older one means
    /// stop (a relayed command holds for what its sender gave it).
    pub valid_for_s: f64,
    /// The scripted source falls silent from this time on, s (a lost link: the dead-man
    /// rule's test); none: it publishes to the end.
    pub silent_after_s: Option<f64>,
}

impl Default for SetpointConfig {
    fn default() -> Self {
        SetpointConfig {
            implementation: Implementation::Mock,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig {
                on_failure: FailurePolicy::Ignore,
                ..Default::default()
            },
            rt: RtConfig::default(),
            script: vec![],
            valid_for_s: 0.5,
            silent_after_s: None,
        }
    }
}

// A launch has a set-point role when it scripts a path or asks for a teleop.
role_section!(SetpointConfig, asked: |s: &SetpointConfig| {
    !s.script.is_empty() || s.implementation == Implementation::Real || s.executable.is_some()
});

impl SetpointConfig {
    /// Every problem of the section, with its field.
    pub fn problems(&self) -> Vec<Problem> {
        let mut out = vec![];
        if self.implementation == Implementation::Real && !self.script.is_empty() {
            out.push(Problem::at(
                vec!["setpoint", "script"],
                "implementation = \"real\" relays the commands of `twip teleop`; a script \
                 is played by implementation = \"mock\": choose one"
                    .into(),
            ));
        }
        if self.implementation == Implementation::Real && self.silent_after_s.is_some() {
            out.push(Problem::at(
                vec!["setpoint", "silent_after_s"],
                "is the scripted path's lost link; with implementation = \"real\" stop the \
                 teleop to lose the link"
                    .into(),
            ));
        }
        if !(self.valid_for_s.is_finite() && self.valid_for_s > 0.0) {
            out.push(Problem::at(
                vec!["setpoint", "valid_for_s"],
                format!(
                    "must be a positive number of seconds, got {}",
                    self.valid_for_s
                ),
            ));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, row) in self.script.iter().enumerate() {
            let index = i.to_string();
            let at = || vec!["setpoint", "script", index.as_str()];
            if row.iter().any(|v| !v.is_finite()) {
                out.push(Problem::at(at(), "every value must be finite".into()));
            } else if row[0] < 0.0 || row[0] <= last {
                out.push(Problem::at(
                    at(),
                    format!(
                        "times must be at or after 0 s and increasing, got {} after {last}",
                        row[0]
                    ),
                ));
            }
            last = row[0];
        }
        if let Some(t) = self.silent_after_s
            && !(t.is_finite() && t >= 0.0)
        {
            out.push(Problem::at(
                vec!["setpoint", "silent_after_s"],
                format!("must be a time at or after 0 s, got {t}"),
            ));
        }
        out
    }
}
