//! The one source of wire truth for twip.
//!
//! Every sample that crosses iceoryx2 shared memory is defined here: `#[repr(C)]`, fixed size, no
//! pointers, `ZeroCopySend` with an explicit `#[type_name]` so that every process (built-in or an
//! external executable built against this crate) agrees on the payload type. Units are SI and
//! named in the field names (`_rad`, `_rad_s`, `_nm`, `_v`, `_ns`).
//!
//! Every sample starts with a [`Header`]: `seq` (per publisher), `cycle` (the control cycle it
//! belongs to), `stamp_ns` (when it was published) and `origin_ns` (when the sensor reading it
//! descends from was taken), both CLOCK_MONOTONIC, so end-to-end latency can be measured at any
//! stage as `stamp_ns - origin_ns`.

use core::marker::PhantomData;
use iceoryx2::prelude::ZeroCopySend;

/// Common prefix of every sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
pub struct Header {
    /// Sequence number of this publisher's samples, starting at 1; a gap means lost samples.
    pub seq: u64,
    /// Control cycle k this sample belongs to: the plant step whose true state the sensor read.
    pub cycle: u64,
    /// CLOCK_MONOTONIC time this sample was published, in ns.
    pub stamp_ns: u64,
    /// CLOCK_MONOTONIC time of the sensor reading this sample descends from, in ns.
    pub origin_ns: u64,
    /// Identifier of the publishing component instance (see [`Role::source_id`]), so that a
    /// consumer can tell which source is active when several publish on one service.
    pub source: u32,
    /// Bit set of `FLAG_*` values.
    pub flags: u32,
}

/// The sample carries a fault: its values must not be used to drive an actuator.
pub const FLAG_FAULT: u32 = 1 << 0;
/// The last sample of a stopping component.
pub const FLAG_FINAL: u32 = 1 << 1;

/// Access to the header of any wire sample.
pub trait WireSample: ZeroCopySend + Copy + Default + core::fmt::Debug + 'static {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! wire_sample {
    ($t:ty) => {
        impl WireSample for $t {
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    };
}

/// True state of the simulated robot, published by the plant simulator once per step.
/// State convention (see `../shared/thesis/NOTES.md`): θ1 absolute wheel angle (positive rolling
/// forward), θ2 body tilt from vertical (positive leaning forward).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::PlantState")]
pub struct PlantState {
    pub header: Header,
    /// Simulated time of this state, in ns since the start of the run.
    pub sim_time_ns: u64,
    pub theta1_rad: f64,
    pub theta1_rate_rad_s: f64,
    pub theta2_rad: f64,
    pub theta2_rate_rad_s: f64,
    /// Accelerations at this state (for the accelerometer model), rad/s².
    pub theta1_accel_rad_s2: f64,
    pub theta2_accel_rad_s2: f64,
    /// Voltage applied to the left/right motor during the step that led here, V.
    pub applied_voltage_v: [f64; 2],
    /// Total motor torque on the wheels during that step (after back-EMF), N·m.
    pub motor_torque_nm: f64,
    /// External disturbance torque on the body during that step, N·m.
    pub disturbance_torque_nm: f64,
}
wire_sample!(PlantState);

/// Raw readings as the thesis hardware produces them (Appendix A.3): analog voltages of the
/// two-axis accelerometer and the gyro, and the two motor encoders' counts.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::SensorReading")]
pub struct SensorReading {
    pub header: Header,
    /// Accelerometer x axis (perpendicular to the body), V.
    pub accel_x_v: f64,
    /// Accelerometer y axis (along the body), V.
    pub accel_y_v: f64,
    /// Gyro (body pitch rate), V.
    pub gyro_v: f64,
    /// Encoder counts of the left and right motor: wheel angle relative to the body, θ1 − θ2.
    pub encoder_counts: [i64; 2],
}
wire_sample!(SensorReading);

/// Estimated state x = [θ1, θ1', θ2, θ2'] (rad, rad/s, rad, rad/s).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::StateEstimate")]
pub struct StateEstimate {
    pub header: Header,
    pub x: [f64; 4],
    /// Diagonal of the estimate's covariance (same units squared); zero for a perfect estimator.
    pub variance: [f64; 4],
    /// Tilt as measured by the accelerometer alone, rad (diagnostics).
    pub measured_tilt_rad: f64,
}
wire_sample!(StateEstimate);

/// Torque command of the control law, total over both wheels, N·m (positive drives the wheels
/// forward and, as reaction, the body backward).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::TorqueCommand")]
pub struct TorqueCommand {
    pub header: Header,
    pub torque_nm: f64,
    /// Torque before the limit was applied, N·m.
    pub unlimited_torque_nm: f64,
    /// 1 while the controller is armed; 0 after a fall cutoff until it re-arms.
    pub armed: u32,
    /// 1 when the torque limit clipped this command.
    pub saturated: u32,
}
wire_sample!(TorqueCommand);

/// Voltage the motor output role drives each motor with, V.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::MotorVoltage")]
pub struct MotorVoltage {
    pub header: Header,
    /// Left, right motor voltage, V, within ± the supply.
    pub voltage_v: [f64; 2],
    /// 1 when the watchdog forced 0 V because no fresh command arrived in time.
    pub watchdog: u32,
    /// 1 when the supply limit clipped this command.
    pub clamped: u32,
}
wire_sample!(MotorVoltage);

/// The recorder has written the row of `header.cycle`. In lockstep the plant waits for it, so
/// a recorded lockstep run loses no cycle however loaded the machine is.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::RecordAck")]
pub struct RecordAck {
    pub header: Header,
}
wire_sample!(RecordAck);

/// Periodic (≈10 Hz) health of one component, for the launcher's live status line.
/// Fields that do not apply to a role are NaN.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("twip::ComponentStatus")]
pub struct ComponentStatus {
    pub header: Header,
    /// [`Role`] as u32.
    pub role: u32,
    pub pid: u32,
    /// Samples processed (plant: steps taken).
    pub cycles: u64,
    /// Inputs that did not arrive within their deadline (plant: late motor commands and
    /// overrun steps).
    pub missed_deadlines: u64,
    /// Samples lost on the way in (gaps in `seq`).
    pub seq_gaps: u64,
    /// Samples rejected or replaced because they were not finite or flagged faulty.
    pub faults: u64,
    /// Latency of this component's outputs since the sensor reading, over the last status
    /// period, ns.
    pub latency_p50_ns: u64,
    pub latency_p99_ns: u64,
    pub latency_max_ns: u64,
    /// Simulated time, s (plant only).
    pub sim_time_s: f64,
    /// Latest tilt, rad (plant: true; estimator: estimated).
    pub tilt_rad: f64,
    /// Latest torque, N·m (controller: commanded; plant: applied by the motors).
    pub torque_nm: f64,
}
wire_sample!(ComponentStatus);

/// The five roles of the balancing loop, and the optional recorder.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    Motor = 1,
    Controller = 2,
    Estimator = 3,
    Sensor = 4,
    Plant = 5,
    /// Writes every control cycle to a run log (present only when asked for).
    Recorder = 6,
}

impl Role {
    /// Start order: downstream first, so every subscriber exists before its publisher's first
    /// sample; the plant (the clock of the loop) last.
    /// The recorder first, so it sees every cycle.
    pub const START_ORDER: [Role; 6] = [
        Role::Recorder,
        Role::Motor,
        Role::Controller,
        Role::Estimator,
        Role::Sensor,
        Role::Plant,
    ];
    /// Stop order: motor output first, so the motors are at 0 V before anything else stops;
    /// the recorder last, so it writes everything.
    pub const STOP_ORDER: [Role; 6] = [
        Role::Motor,
        Role::Controller,
        Role::Estimator,
        Role::Sensor,
        Role::Plant,
        Role::Recorder,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Role::Motor => "motor",
            Role::Controller => "controller",
            Role::Estimator => "estimator",
            Role::Sensor => "sensor",
            Role::Plant => "plant",
            Role::Recorder => "recorder",
        }
    }

    pub fn from_name(name: &str) -> Option<Role> {
        Self::START_ORDER.into_iter().find(|r| r.name() == name)
    }

    pub fn from_u32(v: u32) -> Option<Role> {
        Self::START_ORDER.into_iter().find(|r| *r as u32 == v)
    }

    /// Source id of the default (first) instance of this role: role × 256 + instance.
    pub fn source_id(self, instance: u32) -> u32 {
        (self as u32) << 8 | (instance & 0xff)
    }
}

/// A publish-subscribe service and its payload type. Each one is paired with an event service
/// of the same name that is notified after every sample, so consumers can sleep until input
/// arrives instead of polling.
#[derive(Debug)]
pub struct Topic<T> {
    pub name: &'static str,
    _payload: PhantomData<T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    pub const fn new(name: &'static str) -> Self {
        Self {
            name,
            _payload: PhantomData,
        }
    }
}

/// Service names. All live inside the per-launch iceoryx2 prefix, so two launches never see
/// each other's services.
pub mod topics {
    use super::*;
    /// Plant simulator → mock sensor, mock estimator, launcher.
    pub const PLANT_STATE: Topic<PlantState> = Topic::new("twip/plant/state");
    /// Sensor acquisition → estimator.
    pub const SENSOR_READING: Topic<SensorReading> = Topic::new("twip/sensor/reading");
    /// Estimator → control law.
    pub const STATE_ESTIMATE: Topic<StateEstimate> = Topic::new("twip/estimator/state");
    /// Control law → motor output (and the estimator, as the input of its prediction).
    pub const TORQUE_COMMAND: Topic<TorqueCommand> = Topic::new("twip/control/torque");
    /// Motor output → plant simulator (on the robot: to the H-bridges).
    pub const MOTOR_VOLTAGE: Topic<MotorVoltage> = Topic::new("twip/motor/voltage");
    /// Every component → launcher.
    pub const STATUS: Topic<ComponentStatus> = Topic::new("twip/status");
    /// Recorder → plant simulator (lockstep pacing).
    pub const RECORD_ACK: Topic<RecordAck> = Topic::new("twip/recorder/ack");
    /// Event-only service: a component notifies `EventId(role as usize)` once all its ports are
    /// open, so the launcher knows when to start the next one.
    pub const LIFECYCLE_EVENT: &str = "twip/lifecycle";
}

/// Service limits every process must agree on (iceoryx2 refuses to open a service with
/// incompatible settings). Sized for later issues: several publishers per service for runtime
/// swaps, one launcher and a recorder as extra subscribers.
pub mod limits {
    pub const MAX_PUBLISHERS: usize = 8;
    pub const MAX_SUBSCRIBERS: usize = 8;
    pub const MAX_NODES: usize = 16;
    /// Deep enough that no sample is overwritten during a scheduling stall of a few cycles.
    pub const SUBSCRIBER_BUFFER: usize = 32;
    /// The deepest a subscriber may ask for (the recorder: ≈ 40 ms of lag in lockstep).
    pub const SUBSCRIBER_MAX_BUFFER: usize = 256;
    pub const MAX_NOTIFIERS: usize = 16;
    pub const MAX_LISTENERS: usize = 16;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_round_trip_and_source_ids_are_distinct() {
        for r in Role::START_ORDER {
            assert_eq!(Role::from_name(r.name()), Some(r));
            assert_eq!(Role::from_u32(r as u32), Some(r));
        }
        let ids: std::collections::HashSet<u32> =
            Role::START_ORDER.iter().map(|r| r.source_id(0)).collect();
        assert_eq!(ids.len(), 6);
        assert_eq!(Role::START_ORDER.last(), Some(&Role::Plant));
        assert_eq!(Role::STOP_ORDER[0], Role::Motor);
    }

    #[test]
    fn samples_have_fixed_c_layout() {
        // Header: 4 × u64 + 2 × u32 = 40 bytes, 8-aligned; a change here breaks external peers.
        assert_eq!(core::mem::size_of::<Header>(), 40);
        assert_eq!(core::mem::size_of::<TorqueCommand>(), 40 + 16 + 8);
        assert_eq!(core::mem::align_of::<PlantState>(), 8);
    }
}
