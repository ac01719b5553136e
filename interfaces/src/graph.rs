//! The loop's topology, declared once: which roles there are, what wakes each one, what it
//! reads and writes, whether it may be swapped or restarted, and when a launch has it. The
//! component processes open only the ports declared here (the harness refuses any other), the
//! launcher starts, stops, swaps and supervises by it, and introspection describes the topics
//! from it. The start and stop orders are derived from the data flow, not written down.
//!
//! Adding a role: a [`Role`] variant, its entry in [`GRAPH`], its folder under
//! `components/src/` (with its `RUNNER`, listed in `twip_components::RUNNERS`), and its
//! section of the launch file.

use crate::{Role, topics};

/// A topic of the graph by name and arbitration id, whatever its payload type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Port {
    pub name: &'static str,
    /// Key on the arbitration board (0: not arbitrated).
    pub id: u32,
}

impl<T> crate::Topic<T> {
    /// This topic as a port of the graph.
    pub const fn port(&self) -> Port {
        Port {
            name: self.name,
            id: self.id,
        }
    }
}

/// What starts a cycle of a role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// A sample on this input (an event-driven stage).
    Input(Port),
    /// Its own period (a periodic source, the clock of the loop).
    Clock,
    /// A sample on this input for the simulated implementation, its own period for the real
    /// one (the sensor: the mock samples the plant's state, the real one reads its devices).
    InputOrClock(Port),
}

impl Wake {
    /// The input that wakes it, if any implementation is woken by one.
    pub fn input(self) -> Option<Port> {
        match self {
            Wake::Input(p) | Wake::InputOrClock(p) => Some(p),
            Wake::Clock => None,
        }
    }
}

/// When a launch runs a role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// In every launch.
    Always,
    /// Off the robot only: on the robot the role is the hardware itself (the plant).
    Simulation,
    /// Only when the launch file asks for it (the recorder, with a file to write).
    WhenAsked,
}

/// One role of the loop.
#[derive(Debug, Clone, Copy)]
pub struct RoleNode {
    pub role: Role,
    /// Its name in launch files, messages and `twip ps`.
    pub name: &'static str,
    pub wake: Wake,
    /// Inputs read when a cycle starts (their latest sample), never waited for.
    pub reads: &'static [Port],
    /// Topics published from outside the launch (a teleop in a terminal, a station) that it
    /// reads: not arbitrated, so the role itself is the gate that checks them.
    pub from_outside: &'static [Port],
    /// Stages' outputs it watches without acting on their samples (who is active, when the
    /// first one comes).
    pub watches: &'static [Port],
    /// What it publishes: the first is its output, the one arbitration switches by.
    pub writes: &'static [Port],
    /// None if `twip swap` may replace it while the loop runs; else why not.
    pub not_swappable: Option<&'static str>,
    /// None if supervision may restart it after a death; else why not.
    pub not_restartable: Option<&'static str>,
    /// Whether its death may be ignored (the run goes on without it).
    pub may_be_ignored: bool,
    /// Whether it only observes the loop (nothing in the loop waits for it outside lockstep):
    /// observers stop last, so they see everything.
    pub observer: bool,
    pub presence: Presence,
}

const PLANT_STATE: Port = topics::PLANT_STATE.port();
const SENSOR_READING: Port = topics::SENSOR_READING.port();
const STATE_ESTIMATE: Port = topics::STATE_ESTIMATE.port();
const TORQUE_COMMAND: Port = topics::TORQUE_COMMAND.port();
const MOTOR_VOLTAGE: Port = topics::MOTOR_VOLTAGE.port();
const RECORD_ACK: Port = topics::RECORD_ACK.port();
const SETPOINT: Port = topics::SETPOINT.port();
const TELEOP: Port = topics::TELEOP.port();

/// The loop, in pipeline order (the order a cycle flows through it).
pub const GRAPH: [RoleNode; 7] = [
    RoleNode {
        role: Role::Plant,
        name: "plant",
        wake: Wake::Clock,
        // The voltages it applies; in lockstep with a recorder, the recorder's ack of each
        // row.
        reads: &[MOTOR_VOLTAGE, RECORD_ACK],
        from_outside: &[],
        // Its warm-up barrier waits for every stage's active source, and a push that waits
        // for a stage's output watches that topic's samples.
        watches: &[SENSOR_READING, STATE_ESTIMATE, TORQUE_COMMAND],
        writes: &[PLANT_STATE],
        not_swappable: Some(
            "the plant simulator is the robot and the clock of the loop: replacing it would lose the robot's state",
        ),
        not_restartable: Some("the plant is the robot and the clock of the loop"),
        may_be_ignored: false,
        observer: false,
        presence: Presence::Simulation,
    },
    RoleNode {
        role: Role::Setpoint,
        name: "setpoint",
        // The scripted path runs on the simulator's clock (its time is the plant's cycle);
        // on the robot its own period. The real one relays `twip teleop`'s commands.
        wake: Wake::InputOrClock(PLANT_STATE),
        reads: &[],
        from_outside: &[TELEOP],
        watches: &[],
        writes: &[SETPOINT],
        not_swappable: None,
        not_restartable: None,
        // Without it the controller's dead-man rule stops the robot, which keeps balancing.
        may_be_ignored: true,
        observer: false,
        presence: Presence::WhenAsked,
    },
    RoleNode {
        role: Role::Sensor,
        name: "sensor",
        wake: Wake::InputOrClock(PLANT_STATE),
        reads: &[],
        from_outside: &[],
        watches: &[],
        writes: &[SENSOR_READING],
        not_swappable: None,
        not_restartable: None,
        may_be_ignored: true,
        observer: false,
        presence: Presence::Always,
    },
    RoleNode {
        role: Role::Estimator,
        name: "estimator",
        wake: Wake::Input(SENSOR_READING),
        // The torque commanded (its prediction's input); the plant's truth for the mock.
        reads: &[TORQUE_COMMAND, PLANT_STATE],
        from_outside: &[],
        watches: &[],
        writes: &[STATE_ESTIMATE],
        not_swappable: None,
        not_restartable: None,
        may_be_ignored: true,
        observer: false,
        presence: Presence::Always,
    },
    RoleNode {
        role: Role::Controller,
        name: "controller",
        wake: Wake::Input(STATE_ESTIMATE),
        // The velocity to drive at, when the launch has a set-point.
        reads: &[SETPOINT],
        from_outside: &[],
        watches: &[],
        writes: &[TORQUE_COMMAND],
        not_swappable: None,
        not_restartable: None,
        may_be_ignored: true,
        observer: false,
        presence: Presence::Always,
    },
    RoleNode {
        role: Role::Motor,
        name: "motor",
        wake: Wake::Input(TORQUE_COMMAND),
        reads: &[],
        from_outside: &[],
        // Its watchdog gives a stage being swapped its warm-up.
        watches: &[SENSOR_READING, STATE_ESTIMATE, TORQUE_COMMAND],
        writes: &[MOTOR_VOLTAGE],
        not_swappable: Some(
            "the motor output is the safety end of the loop (the one process that drives the H-bridges, and the one that puts 0 V on them): it is not swapped while running; stop the launch to change it",
        ),
        not_restartable: Some("the motor output dying always stops the run: it is the safety end"),
        may_be_ignored: false,
        observer: false,
        presence: Presence::Always,
    },
    RoleNode {
        role: Role::Recorder,
        name: "recorder",
        wake: Wake::Input(MOTOR_VOLTAGE),
        reads: &[SENSOR_READING, TORQUE_COMMAND],
        from_outside: &[],
        watches: &[],
        writes: &[RECORD_ACK],
        not_swappable: Some("the recorder writes one log per launch; it is not swapped"),
        not_restartable: Some("a lost log cannot be restarted into the same file"),
        may_be_ignored: true,
        observer: true,
        presence: Presence::WhenAsked,
    },
];

/// The graph's entry of `role`.
pub fn node(role: Role) -> &'static RoleNode {
    GRAPH
        .iter()
        .find(|n| n.role == role)
        .expect("every role has an entry in GRAPH (a test holds it)")
}

/// The start order: every role after the roles its output wakes, so each subscriber exists
/// before its publisher's first sample; the clock of the loop (woken by nothing) last, which
/// breaks the loop's cycle there. The order of [`GRAPH`] breaks ties.
pub fn start_order() -> Vec<Role> {
    let mut order: Vec<Role> = vec![];
    while order.len() < GRAPH.len() {
        let next = GRAPH
            .iter()
            .filter(|n| !order.contains(&n.role))
            .find(|n| {
                // Every role woken by this one's output has started.
                GRAPH.iter().all(|other| {
                    other.role == n.role
                        || order.contains(&other.role)
                        || !other.wake.input().is_some_and(|p| n.writes.contains(&p))
                })
            })
            .or_else(|| GRAPH.iter().find(|n| !order.contains(&n.role)))
            .expect("a role is left");
        order.push(next.role);
    }
    // A clock starts last: it is what makes the others run.
    order.sort_by_key(|r| node(*r).wake == Wake::Clock);
    order
}

/// The stop order: the start order with the observers moved to the end, so the first role to
/// stop is the one nearest the actuators (the motors at 0 V before anything else stops) and
/// the observers see everything; before them the roles whose output wakes no role (a side
/// input only, the set-point): their readers stop first.
pub fn stop_order() -> Vec<Role> {
    let mut order = start_order();
    let wakes_nobody = |r: Role| {
        let out = output(r);
        !GRAPH
            .iter()
            .any(|n| n.wake.input().is_some_and(|p| p.name == out.name))
    };
    order.sort_by_key(|r| (node(*r).observer, wakes_nobody(*r)));
    order
}

/// The topic whose publisher a role is: the one arbitration switches when it is swapped.
pub fn output(role: Role) -> Port {
    node(role).writes[0]
}

/// The roles that publish the topic `name`.
pub fn publishers(name: &str) -> impl Iterator<Item = &'static RoleNode> + '_ {
    GRAPH
        .iter()
        .filter(move |n| n.writes.iter().any(|p| p.name == name))
}

/// The roles woken by, or reading, the topic `name`.
pub fn readers(name: &str) -> impl Iterator<Item = &'static RoleNode> + '_ {
    GRAPH.iter().filter(move |n| n.uses(name))
}

impl RoleNode {
    /// Whether it reads the topic `name` (as what wakes it or as a side input).
    pub fn uses(&self, name: &str) -> bool {
        self.wake.input().is_some_and(|p| p.name == name)
            || self.reads.iter().any(|p| p.name == name)
            || self.from_outside.iter().any(|p| p.name == name)
    }
    /// Whether its process may subscribe to the topic `name`: to act on it, to watch it, or
    /// (its own output) to read the output of the instance it takes over from at a swap.
    pub fn may_subscribe(&self, name: &str) -> bool {
        self.uses(name) || self.watches.iter().any(|p| p.name == name) || self.publishes(name)
    }
    /// Whether it publishes the topic `name`.
    pub fn publishes(&self, name: &str) -> bool {
        self.writes.iter().any(|p| p.name == name)
    }
    /// Whether it watches the arbitration entry `id`.
    pub fn watches_entry(&self, id: u32) -> bool {
        self.watches.iter().any(|p| p.id == id) || self.writes.iter().any(|p| p.id == id)
    }
}

/// `plant → sensor, estimator`: who publishes a topic and who reads it (`twip topics`). Every
/// component also publishes its status, which the launcher and `twip ps` read.
pub fn describe_topic(name: &str) -> String {
    if name == topics::STATUS.name {
        return "every component → launcher, twip ps".into();
    }
    let names = |it: &mut dyn Iterator<Item = &'static RoleNode>| {
        it.map(|n| n.name).collect::<Vec<_>>().join(", ")
    };
    let outside = GRAPH
        .iter()
        .any(|n| n.from_outside.iter().any(|p| p.name == name));
    format!(
        "{} → {}",
        if outside {
            "twip teleop, a station (outside the launch)".to_string()
        } else {
            names(&mut publishers(name))
        },
        names(&mut readers(name))
    )
}

/// The keys of the arbitration board: every role's output.
pub fn arbitrated_topics() -> impl Iterator<Item = u32> {
    GRAPH.iter().map(|n| n.writes[0].id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_role_has_one_entry_and_its_name() {
        for n in &GRAPH {
            assert_eq!(GRAPH.iter().filter(|m| m.role == n.role).count(), 1);
            assert_eq!(n.role.name(), n.name);
            assert_eq!(Role::from_name(n.name), Some(n.role));
        }
    }

    #[test]
    fn the_orders_follow_from_the_data_flow() {
        // Downstream first, the plant (the clock) last; the recorder first as it is woken by
        // the last stage's output, and the set-point, which wakes no one, before it.
        assert_eq!(
            start_order(),
            [
                Role::Setpoint,
                Role::Recorder,
                Role::Motor,
                Role::Controller,
                Role::Estimator,
                Role::Sensor,
                Role::Plant
            ]
        );
        // The motor output first (0 V before anything else stops), the set-point after its
        // reader, the recorder last.
        assert_eq!(
            stop_order(),
            [
                Role::Motor,
                Role::Controller,
                Role::Estimator,
                Role::Sensor,
                Role::Plant,
                Role::Setpoint,
                Role::Recorder
            ]
        );
        // Every role woken by an input starts before that input's publisher.
        let order = start_order();
        let at = |r: Role| order.iter().position(|x| *x == r).unwrap();
        for n in &GRAPH {
            if let Some(p) = n.wake.input() {
                for publisher in publishers(p.name) {
                    assert!(
                        at(n.role) < at(publisher.role),
                        "{} {}",
                        n.name,
                        publisher.name
                    );
                }
            }
        }
    }

    #[test]
    fn every_topic_read_is_published_and_every_output_is_arbitrated() {
        for n in &GRAPH {
            for p in n.wake.input().iter().chain(n.reads).chain(n.watches) {
                assert!(
                    publishers(p.name).count() >= 1,
                    "{} reads {}",
                    n.name,
                    p.name
                );
                assert_ne!(p.id, 0, "{} is arbitrated", p.name);
            }
            assert_ne!(output(n.role).id, 0);
        }
        let mut ids: Vec<u32> = arbitrated_topics().collect();
        ids.sort();
        assert_eq!(ids, [1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(
            describe_topic(topics::TORQUE_COMMAND.name),
            "controller → estimator, motor, recorder"
        );
        // What comes from outside the launch is published by no role and read by one gate.
        for n in &GRAPH {
            for p in n.from_outside {
                assert_eq!(publishers(p.name).count(), 0, "{}", p.name);
                assert_eq!(readers(p.name).count(), 1, "{}", p.name);
                assert_eq!(p.id, 0, "{} is not arbitrated", p.name);
            }
        }
        assert_eq!(
            describe_topic(topics::TELEOP.name),
            "twip teleop, a station (outside the launch) → setpoint"
        );
    }
}
