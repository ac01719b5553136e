//! The sections of the sensor, estimator, motor, plant and recorder.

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
    /// Process noise of the Kalman filter: 1σ of unmodelled torque on each body, N·m.
    pub process_noise_torque_nm: f64,
    /// 1σ of the accelerometer tilt, rad: sensor noise plus the wheel acceleration the
    /// accelerometer cannot tell from gravity.
    pub accel_tilt_std_rad: f64,
    /// The model the filter predicts with. Default `with_motors`: the estimator should know
    /// the robot as built (back-EMF); the controller may still be designed as the thesis did.
    pub design_model: DesignModel,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            implementation: Implementation::Real,
            executable: None,
            args: vec![],
            supervision: SupervisionConfig::default(),
            rt: RtConfig::default(),
            process_noise_torque_nm: 0.2,
            accel_tilt_std_rad: 0.02,
            design_model: DesignModel::WithMotors,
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
        }
    }
}
role_section!(PlantConfig);
role_section!(RecorderConfig);
