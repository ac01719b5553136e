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

pub mod graph;

use core::marker::PhantomData;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Common prefix of every sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize)]
pub struct Header {
    /// Sequence number of this publisher's samples, starting at 1; a gap means lost samples.
    pub seq: u64,
    /// Control cycle k this sample belongs to: the plant step whose true state the sensor read.
    pub cycle: u64,
    /// CLOCK_MONOTONIC time this sample was published, in ns.
    pub stamp_ns: u64,
    /// CLOCK_MONOTONIC time of the sensor reading this sample descends from, in ns.
    pub origin_ns: u64,
    /// Identifier of the publishing component instance (see [`Role::source_id`]): consumers act
    /// only on the samples of the source the launcher made active (see [`ActiveSource`]).
    pub source: u32,
    /// Bit set of `FLAG_*` values.
    pub flags: u32,
}

/// The sample carries a fault: its values must not be used to drive an actuator.
pub const FLAG_FAULT: u32 = 1 << 0;
/// The last sample of a stopping component.
pub const FLAG_FINAL: u32 = 1 << 1;
/// Published by an instance that is not (yet, or no longer) the active source of its topic:
/// warming up before a swap, or replaced by one. Informational only; consumers decide by the
/// arbitration board, never by this flag.
pub const FLAG_STANDBY: u32 = 1 << 2;
/// The publisher has gone safe for good (an estimator whose sensor failed): with
/// `FLAG_FAULT`; an instance that takes over from it stays safe too.
pub const FLAG_SAFE_STOP: u32 = 1 << 3;

/// Access to the header of any wire sample.
pub trait WireSample:
    ZeroCopySend + Copy + Default + core::fmt::Debug + Serialize + 'static
{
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
/// State convention (see `model/THESIS.md`): θ1 absolute wheel angle (positive rolling
/// forward), θ2 body tilt from vertical (positive leaning forward).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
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
    /// Heading ψ, rad (positive counter-clockwise seen from above), and its rate, rad/s:
    /// 0 on a planar plant.
    pub yaw_rad: f64,
    pub yaw_rate_rad_s: f64,
    /// Where the axle's midpoint is over the ground, m: x along the starting heading, y to
    /// its left (the wheels' rolling integrated along the heading).
    pub position_m: [f64; 2],
}
wire_sample!(PlantState);

/// Raw readings as the thesis hardware produces them (Appendix A.3): analog voltages of the
/// two-axis accelerometer and the gyro, and the two motor encoders' counts.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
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

/// Estimated state x = [θ1, θ1', θ2, θ2'] (rad, rad/s, rad, rad/s), with what a user needs to
/// check the estimator: its covariance, its innovation, the sensors it could not use.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("twip::StateEstimate")]
pub struct StateEstimate {
    pub header: Header,
    pub x: [f64; 4],
    /// Diagonal of the estimate's covariance (same units squared); zero for a perfect
    /// estimator, NaN for a state an estimator does not carry a covariance of.
    pub variance: [f64; 4],
    /// Tilt as measured by the accelerometer alone, rad (diagnostics).
    pub measured_tilt_rad: f64,
    /// Body angular acceleration θ2'', rad/s² (the thesis differentiates the filtered gyro).
    pub theta2_accel_rad_s2: f64,
    /// Estimated gyro bias, rad/s, and its variance (0 and NaN: not estimated).
    pub gyro_bias_rad_s: f64,
    pub gyro_bias_variance: f64,
    /// Innovation of each measurement this cycle: accelerometer tilt (rad), gyro rate (rad/s),
    /// encoder angle (rad); NaN for a measurement not used (faulty, or not a Kalman filter's).
    pub innovation: [f64; 3],
    /// Normalised innovation squared over the measurements used (χ² with as many degrees of
    /// freedom as measurements used, if the filter is consistent); NaN: not a Kalman filter.
    pub nis: f64,
    /// Sensor samples found faulty since the estimator started (every channel counted).
    pub sensor_faults: u64,
    /// `SENSOR_*` bit set of the channels faulty in this cycle's reading.
    pub faulty_sensors: u32,
    /// Measurements used in this cycle's update (for the degrees of freedom of `nis`).
    pub measurements_used: u32,
    /// Heading ψ from the two encoders' difference, rad, and its rate, rad/s (NaN before a
    /// first reading of both; through a faulty encoder, the heading goes on at its last rate).
    pub yaw_rad: f64,
    pub yaw_rate_rad_s: f64,
}

/// Sensor channels, as bits of [`StateEstimate::faulty_sensors`].
pub const SENSOR_ACCEL_X: u32 = 1 << 0;
pub const SENSOR_ACCEL_Y: u32 = 1 << 1;
pub const SENSOR_GYRO: u32 = 1 << 2;
pub const SENSOR_ENCODER_LEFT: u32 = 1 << 3;
pub const SENSOR_ENCODER_RIGHT: u32 = 1 << 4;
wire_sample!(StateEstimate);

/// Torque command of the control law, total over both wheels, N·m (positive drives the wheels
/// forward and, as reaction, the body backward).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("twip::TorqueCommand")]
pub struct TorqueCommand {
    pub header: Header,
    pub torque_nm: f64,
    /// Torque before the limit was applied, N·m.
    pub unlimited_torque_nm: f64,
    /// The turning torque: the right wheel's torque less the left's, N·m (each wheel gets
    /// (torque_nm ± yaw_torque_nm)/2; 0 for a robot that does not turn).
    pub yaw_torque_nm: f64,
    /// 1 while the controller is armed; 0 after a fall cutoff until it re-arms.
    pub armed: u32,
    /// 1 when the torque limit clipped this command.
    pub saturated: u32,
}
wire_sample!(TorqueCommand);

/// Voltage the motor output role drives each motor with, V.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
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

/// Where the robot is told to go: a velocity command with its validity (the dead-man rule:
/// a command older than `valid_for_ns` means stop, and the robot comes to rest and balances).
/// Published by the set-point role (a scripted path, or the relay of `twip teleop`'s
/// commands), and by `twip teleop` on [`topics::TELEOP`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("twip::VelocityCommand")]
pub struct VelocityCommand {
    pub header: Header,
    /// Forward speed over the ground, m/s (positive: the way a forward lean falls).
    pub forward_m_s: f64,
    /// Yaw rate, rad/s (positive: counter-clockwise seen from above).
    pub yaw_rate_rad_s: f64,
    /// How long after it was published this command holds, ns (in lockstep: simulated
    /// time, counted in cycles).
    pub valid_for_ns: u64,
}
wire_sample!(VelocityCommand);

/// The recorder has written the row of `header.cycle`. In lockstep the plant waits for it, so
/// a recorded lockstep run loses no cycle however loaded the machine is.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
#[type_name("twip::RecordAck")]
pub struct RecordAck {
    pub header: Header,
}
wire_sample!(RecordAck);

/// Periodic (≈10 Hz) health of one component instance, for the launcher's live status line
/// and `twip ps`. Fields that do not apply to a role are NaN.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize)]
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
    /// Instance number of this component (see [`Role::source_id`]).
    pub instance: u32,
    /// 1 while this instance is the active source of its output; 0 while it is on standby
    /// (warming up before a swap, or replaced).
    pub active: u32,
    /// Input samples ignored because their source was not a party of the topic's arbitration
    /// (an intruder: a component nobody made active).
    pub intruder_samples: u64,
    /// Source id of the last intruder seen (0: none).
    pub intruder_source: u32,
    /// Keeps the layout free of implicit padding (whose bytes would be uninitialised in
    /// shared memory).
    pub _reserved: u32,
    /// Newest control cycle this instance processed.
    pub last_cycle: u64,
    /// Forward speed over the ground, m/s (plant: true; set-point: commanded).
    pub speed_m_s: f64,
    /// Yaw rate, rad/s (set-point: commanded; NaN where it does not apply).
    pub yaw_rate_rad_s: f64,
}
wire_sample!(ComponentStatus);

/// The layout every peer (built-in, external, another language) relies on, checked when this
/// crate compiles: the size and alignment of every wire type, and the header first in every
/// sample. Each size is the sum of its fields' sizes, so no type has implicit padding. A
/// change here is a change of the wire format.
const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    macro_rules! layout {
        ($t:ty, $size:expr, $align:expr) => {
            assert!(
                size_of::<$t>() == $size,
                concat!("size of ", stringify!($t))
            );
            assert!(
                align_of::<$t>() == $align,
                concat!("alignment of ", stringify!($t))
            );
        };
    }
    // seq, cycle, stamp_ns, origin_ns: u64; source, flags: u32.
    layout!(Header, 4 * 8 + 2 * 4, 8);
    // header, sim_time_ns, 6 × f64, [f64; 2], 4 × f64, [f64; 2].
    layout!(PlantState, 40 + 8 + 6 * 8 + 16 + 4 * 8 + 16, 8);
    // header, 3 × f64, [i64; 2].
    layout!(SensorReading, 40 + 3 * 8 + 16, 8);
    // header, [f64; 4], [f64; 4], 4 × f64, [f64; 3], f64, u64, 2 × u32, 2 × f64.
    layout!(StateEstimate, 40 + 32 + 32 + 4 * 8 + 24 + 8 + 8 + 8 + 16, 8);
    // header, 3 × f64, 2 × u32.
    layout!(TorqueCommand, 40 + 24 + 8, 8);
    // header, [f64; 2], 2 × u32.
    layout!(MotorVoltage, 40 + 16 + 8, 8);
    layout!(RecordAck, 40, 8);
    // header, 2 × f64, u64.
    layout!(VelocityCommand, 40 + 3 * 8, 8);
    // header, role, pid: u32; 7 × u64; 3 × f64; instance, active: u32; intruder_samples: u64;
    // intruder_source, _reserved: u32; last_cycle: u64.
    layout!(
        ComponentStatus,
        40 + 8 + 7 * 8 + 3 * 8 + 8 + 8 + 8 + 8 + 2 * 8,
        8
    );
    // switch_cycle: u64; before, after: u32; generation: u64; retired, _pad: u32.
    layout!(ActiveSource, 8 + 8 + 8 + 8, 8);
    layout!(ControlMessage, 8 + CONTROL_MESSAGE_BYTES, 4);
    assert!(offset_of!(Header, source) == 32 && offset_of!(Header, flags) == 36);
    assert!(offset_of!(PlantState, header) == 0);
    assert!(offset_of!(SensorReading, header) == 0);
    assert!(offset_of!(StateEstimate, header) == 0);
    assert!(offset_of!(TorqueCommand, header) == 0);
    assert!(offset_of!(MotorVoltage, header) == 0);
    assert!(offset_of!(RecordAck, header) == 0);
    assert!(offset_of!(VelocityCommand, header) == 0);
    assert!(offset_of!(ComponentStatus, header) == 0);
    assert!(offset_of!(TorqueCommand, torque_nm) == 40);
    assert!(offset_of!(MotorVoltage, voltage_v) == 40);
};

/// The roles of the balancing loop, and the optional recorder.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Motor = 1,
    Controller = 2,
    Estimator = 3,
    Sensor = 4,
    Plant = 5,
    /// Writes every control cycle to a run log (present only when asked for).
    Recorder = 6,
    /// Where the robot is told to go (present only when asked for). The last role number a
    /// source id's three bits hold: another role needs a wider field (a wire change).
    Setpoint = 7,
}

impl Role {
    /// Its name in launch files, messages and `twip ps` (from [`graph::GRAPH`]).
    pub fn name(self) -> &'static str {
        graph::node(self).name
    }

    pub fn from_name(name: &str) -> Option<Role> {
        graph::GRAPH.iter().find(|n| n.name == name).map(|n| n.role)
    }

    pub fn from_u32(v: u32) -> Option<Role> {
        graph::GRAPH
            .iter()
            .find(|n| n.role as u32 == v)
            .map(|n| n.role)
    }

    /// Source id of an instance of this role: `role + 8 × instance`, instance < 256
    /// ([`MAX_INSTANCE`]). Instance 0 (the one a launch starts first) has the role's own
    /// number. Every sample's header carries its publisher's source id, and a component's ready
    /// notification carries it as its EventId (iceoryx2 event ids are small: the lifecycle
    /// and stop services allow up to [`EVENT_ID_MAX`]).
    pub fn source_id(self, instance: u32) -> u32 {
        debug_assert!(instance <= MAX_INSTANCE);
        self as u32 | ((instance & MAX_INSTANCE) << 3)
    }
}

/// The highest instance number.
pub const MAX_INSTANCE: u32 = 255;
/// Instances started by hand (`twip component` without `--instance`) take a number from here
/// up (from their PID), so that they are never mistaken for an instance the launcher started;
/// the launcher numbers its own instances of a role 0, 1, 2, … below it.
pub const UNMANAGED_INSTANCE_BASE: u32 = 128;
/// Largest EventId on the lifecycle and stop services (every source id fits).
pub const EVENT_ID_MAX: usize = 2047;

/// The role and instance of a source id (see [`Role::source_id`]); None for an id no role has.
pub fn split_source(source: u32) -> Option<(Role, u32)> {
    if source >> 3 > MAX_INSTANCE {
        return None;
    }
    Role::from_u32(source & 7).map(|r| (r, source >> 3))
}

/// `role#instance`, e.g. `controller#2`, for messages and `twip ps`.
pub fn source_name(source: u32) -> String {
    match split_source(source) {
        Some((r, i)) => format!("{}#{i}", r.name()),
        None => format!("unknown source {source:#x}"),
    }
}

/// A publish-subscribe service and its payload type. Each one is paired with an event service
/// of the same name that is notified after every sample, so consumers can sleep until input
/// arrives instead of polling.
#[derive(Debug)]
pub struct Topic<T> {
    pub name: &'static str,
    /// Key of this topic on the arbitration board (0: not arbitrated, every source counts).
    pub id: u32,
    _payload: PhantomData<T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    pub const fn new(name: &'static str, id: u32) -> Self {
        Self {
            name,
            id,
            _payload: PhantomData,
        }
    }
}

/// Something that can be done with every topic of the registry, whatever its payload type
/// (`twip topics`, `twip echo`, `twip hz` use it to subscribe with the right type).
pub trait TopicVisitor {
    fn visit<T: WireSample>(&mut self, topic: Topic<T>);
}

/// Defines the topic constants and the registry in one list, so no second list can drift.
macro_rules! topic_registry {
    ($( $(#[$doc:meta])* $konst:ident : $ty:ty = ($name:literal, $id:literal); )*) => {
        /// Service names. All live inside the per-launch iceoryx2 prefix, so two launches never
        /// see each other's services.
        pub mod topics {
            use super::*;
            $( $(#[$doc])* pub const $konst: Topic<$ty> = Topic::new($name, $id); )*
            /// Event-only service: a component notifies `EventId(source id)` once all its ports
            /// are open, so the launcher knows when to start the next one; the lockstep plant
            /// notifies [`GATE_HOLD_EVENT`] when it waits at the gate.
            pub const LIFECYCLE_EVENT: &str = "twip/lifecycle";
            /// Event-only service: `EventId(source id)` asks that component instance to stop
            /// (as SIGTERM does, for executors without signals).
            pub const STOP_EVENT: &str = "twip/stop";
            /// Blackboard (key u32 = [`Topic::id`], value [`ActiveSource`]) written by the
            /// launcher only, plus an event service of the same name notified after each write.
            pub const ARBITRATION: &str = "twip/arbitration";
            /// Request-response service of the launcher ([`ControlMessage`] both ways, JSON
            /// inside), plus an event service of the same name: `twip swap`, `twip ps`.
            pub const CONTROL: &str = "twip/launcher/control";
            /// Every topic, in pipeline order.
            pub const NAMES: &[&str] = &[$($name),*];
        }
        /// Calls `v.visit(topic)` for every topic of the registry.
        pub fn for_each_topic(v: &mut impl TopicVisitor) {
            $( v.visit(topics::$konst); )*
        }
        /// Calls `v.visit(topic)` for the topic of this name; false if there is none.
        pub fn with_topic(name: &str, v: &mut impl TopicVisitor) -> bool {
            $( if name == $name { v.visit(topics::$konst); return true; } )*
            false
        }
    };
}

topic_registry! {
    /// The simulated robot's true state. Who publishes and reads each topic: [`graph::GRAPH`].
    PLANT_STATE: PlantState = ("twip/plant/state", 1);
    /// The sensors' readings.
    SENSOR_READING: SensorReading = ("twip/sensor/reading", 2);
    /// The state estimate.
    STATE_ESTIMATE: StateEstimate = ("twip/estimator/state", 3);
    /// The control law's torque command.
    TORQUE_COMMAND: TorqueCommand = ("twip/control/torque", 4);
    /// The voltages the motor output applies (on the robot: to the H-bridges).
    MOTOR_VOLTAGE: MotorVoltage = ("twip/motor/voltage", 5);
    /// The recorder's ack of each row written (the lockstep plant's pacing).
    RECORD_ACK: RecordAck = ("twip/recorder/ack", 6);
    /// The velocity the robot is told to drive at.
    SETPOINT: VelocityCommand = ("twip/setpoint/velocity", 7);
    /// Velocity commands from outside the launch (`twip teleop` in a terminal, a station),
    /// which the real set-point checks and relays (not arbitrated: any sender counts, and
    /// only the set-point reads it).
    TELEOP: VelocityCommand = ("twip/setpoint/teleop", 0);
    /// Every component's status (not arbitrated: the launcher hears everyone).
    STATUS: ComponentStatus = ("twip/status", 0);
}

/// Which publisher of a topic consumers act on: `before` for samples of cycles below
/// `switch_cycle`, `after` from it on. A swap sets `before` to the running instance and
/// `after` to its replacement at a cycle boundary in the future, so every consumer of the
/// topic switches at the same cycle, whatever moment it reads the board. A sample of any other
/// source is an intruder: ignored and counted.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize)]
#[type_name("twip::ActiveSource")]
pub struct ActiveSource {
    pub switch_cycle: u64,
    pub before: u32,
    pub after: u32,
    /// Incremented by every write (for `twip ps` and logs).
    pub generation: u64,
    /// The party of the previous swap of this topic, retiring: its samples still in flight
    /// are dropped silently, not reported as an intruder's (0: none).
    pub retired: u32,
    pub _pad: u32,
}

/// What a consumer does with a sample, by its source and cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The active source of this cycle: act on it.
    Accept,
    /// A party of the arbitration, but not for this cycle (the replaced instance after the
    /// switch, or its replacement warming up before it): ignore silently.
    Superseded,
    /// Nobody made this source active: ignore and report it.
    Intruder,
}

impl ActiveSource {
    /// One source for every cycle.
    pub const fn only(source: u32) -> Self {
        ActiveSource::switching(source, source, 0)
    }

    /// `before` until `switch_cycle`, `after` from it on.
    pub const fn switching(before: u32, after: u32, switch_cycle: u64) -> Self {
        ActiveSource {
            switch_cycle,
            before,
            after,
            generation: 0,
            retired: 0,
            _pad: 0,
        }
    }

    pub fn active_for(&self, cycle: u64) -> u32 {
        if cycle >= self.switch_cycle {
            self.after
        } else {
            self.before
        }
    }

    pub fn judge(&self, source: u32, cycle: u64) -> Verdict {
        if source == self.active_for(cycle) {
            Verdict::Accept
        } else if source == self.before
            || source == self.after
            || (self.retired != 0 && source == self.retired)
        {
            Verdict::Superseded
        } else {
            Verdict::Intruder
        }
    }
}

/// Key of the lockstep gate on the arbitration board (not a topic id); its value's
/// `switch_cycle` is the last cycle the lockstep plant may publish before it waits for the
/// launcher (a scheduled swap's new instance must be ready before its warm-up starts), and its
/// `before` counts the launcher's requests to publish the current state again (a restarted
/// component missed it).
pub const GATE_KEY: u32 = 1000;
/// EventId the lockstep plant notifies on the lifecycle service when it waits at the gate.
pub const GATE_HOLD_EVENT: usize = 2040;

/// A request to the launcher or its reply: UTF-8 JSON in a fixed-size buffer (the control
/// plane is rare and small; the data plane stays binary).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("twip::ControlMessage")]
pub struct ControlMessage {
    pub len: u32,
    pub _pad: u32,
    pub bytes: [u8; CONTROL_MESSAGE_BYTES],
}

pub const CONTROL_MESSAGE_BYTES: usize = 16 * 1024 - 8;

impl Default for ControlMessage {
    fn default() -> Self {
        ControlMessage {
            len: 0,
            _pad: 0,
            bytes: [0; CONTROL_MESSAGE_BYTES],
        }
    }
}

impl ControlMessage {
    /// None if the text does not fit.
    pub fn from_text(text: &str) -> Option<Self> {
        let b = text.as_bytes();
        if b.len() > CONTROL_MESSAGE_BYTES {
            return None;
        }
        let mut m = ControlMessage::default();
        m.bytes[..b.len()].copy_from_slice(b);
        m.len = b.len() as u32;
        Some(m)
    }

    pub fn text(&self) -> Result<&str, core::str::Utf8Error> {
        let n = (self.len as usize).min(CONTROL_MESSAGE_BYTES);
        core::str::from_utf8(&self.bytes[..n])
    }
}

/// Service limits every process must agree on (iceoryx2 refuses to open a service with
/// incompatible settings). Several publishers per service for runtime swaps (the replaced
/// instance, its replacement, and room for an intruder to be seen), the launcher and a recorder
/// as extra subscribers.
pub mod limits {
    pub const MAX_PUBLISHERS: usize = 8;
    pub const MAX_SUBSCRIBERS: usize = 12;
    pub const MAX_NODES: usize = 24;
    /// Deep enough that no sample is overwritten during a scheduling stall of a few cycles.
    pub const SUBSCRIBER_BUFFER: usize = 32;
    /// The deepest a subscriber may ask for (the recorder: ≈ 40 ms of lag in lockstep).
    pub const SUBSCRIBER_MAX_BUFFER: usize = 256;
    pub const MAX_NOTIFIERS: usize = 24;
    pub const MAX_LISTENERS: usize = 24;
    /// Readers of the arbitration board (one per component instance, the launcher, tools).
    pub const MAX_BOARD_READERS: usize = 24;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_round_trip_and_source_ids_are_distinct() {
        for r in graph::start_order() {
            assert_eq!(Role::from_name(r.name()), Some(r));
            assert_eq!(Role::from_u32(r as u32), Some(r));
            for i in [0, 1, 7, UNMANAGED_INSTANCE_BASE + 5, MAX_INSTANCE] {
                assert_eq!(split_source(r.source_id(i)), Some((r, i)));
            }
        }
        let ids: std::collections::HashSet<u32> = graph::start_order()
            .iter()
            .flat_map(|r| [r.source_id(0), r.source_id(1)])
            .collect();
        assert_eq!(ids.len(), 14);
        // Instance 0 is the role number (the ready EventId external executables send).
        assert_eq!(Role::Controller.source_id(0), 2);
        assert_eq!(source_name(Role::Controller.source_id(3)), "controller#3");
        assert!(split_source(0).is_none());
        assert!(split_source(GATE_HOLD_EVENT as u32).is_none());
        assert!(Role::Recorder.source_id(MAX_INSTANCE) as usize <= EVENT_ID_MAX);
    }

    #[test]
    fn arbitration_switches_at_the_cycle_boundary() {
        let (old, new) = (Role::Controller.source_id(0), Role::Controller.source_id(1));
        let a = ActiveSource::switching(old, new, 100);
        assert_eq!(a.judge(old, 99), Verdict::Accept);
        assert_eq!(a.judge(new, 99), Verdict::Superseded);
        assert_eq!(a.judge(old, 100), Verdict::Superseded);
        assert_eq!(a.judge(new, 100), Verdict::Accept);
        assert_eq!(
            a.judge(Role::Controller.source_id(9), 100),
            Verdict::Intruder
        );
        assert_eq!(ActiveSource::only(4).judge(4, 0), Verdict::Accept);
        assert_eq!(ActiveSource::only(4).judge(5, 0), Verdict::Intruder);
    }

    #[test]
    fn the_registry_lists_every_topic_once_with_distinct_ids() {
        struct Ids(Vec<(u32, &'static str)>);
        impl TopicVisitor for Ids {
            fn visit<T: WireSample>(&mut self, t: Topic<T>) {
                self.0.push((t.id, t.name));
            }
        }
        let mut ids = Ids(vec![]);
        for_each_topic(&mut ids);
        assert_eq!(ids.0.len(), topics::NAMES.len());
        let arbitrated: Vec<u32> = ids.0.iter().map(|t| t.0).filter(|&i| i != 0).collect();
        // Every topic but the status is a role's output, arbitrated by its id.
        let mut of_roles: Vec<u32> = graph::arbitrated_topics().collect();
        of_roles.sort();
        assert_eq!(arbitrated, of_roles);
        let mut one = Ids(vec![]);
        assert!(with_topic("twip/control/torque", &mut one));
        assert_eq!(one.0, vec![(4, "twip/control/torque")]);
        assert!(!with_topic("twip/nope", &mut one));
    }

    #[test]
    fn control_messages_carry_text_and_refuse_what_does_not_fit() {
        let m = ControlMessage::from_text("{\"ps\":true}").unwrap();
        assert_eq!(m.text().unwrap(), "{\"ps\":true}");
        assert!(ControlMessage::from_text(&"x".repeat(CONTROL_MESSAGE_BYTES + 1)).is_none());
    }
}
