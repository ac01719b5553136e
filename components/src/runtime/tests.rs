//! The harness tested in one process over `local::Service`: whole stages, swaps, deaths.

use super::*;
use iceoryx2::service::local;
use twip_interfaces::{MotorVoltage, TorqueCommand};

/// A pipe's two ends, owned (closed when dropped).
fn pipe() -> (FileDescriptor, FileDescriptor) {
    let mut fds = [0i32; 2];
    // SAFETY: pipe2 fills the two descriptors we own.
    assert_eq!(unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) }, 0);
    (
        FileDescriptor::new(fds[0]).unwrap(),
        FileDescriptor::new(fds[1]).unwrap(),
    )
}

#[test]
fn the_waiter_names_what_is_readable_and_times_out_in_nanoseconds() {
    let (a_read, a_write) = pipe();
    let (b_read, b_write) = pipe();
    let mut w = FdWaiter::default();
    let a = w.add(&a_read).unwrap();
    let b = w.add(&b_read).unwrap();
    assert_eq!((a, b), (1, 2));
    // Nothing readable: the timeout, not rounded up to a millisecond.
    let t0 = monotonic_ns();
    assert_eq!(w.wait(300_000).unwrap(), Wake::TimedOut);
    let waited = monotonic_ns() - t0;
    assert!(waited >= 300_000, "returned after {waited} ns");
    // SAFETY: one byte to a pipe we own.
    assert_eq!(
        unsafe { libc::write(a_write.native_handle(), [1u8].as_ptr().cast(), 1) },
        1
    );
    assert_eq!(w.wait(1_000_000_000).unwrap(), Wake::Ready(a));
    // Level-triggered: still readable until read.
    assert_eq!(w.wait(0).unwrap(), Wake::Ready(a));
    // A closed writer is readable too (end of file): its owner finds out.
    drop(b_write);
    assert_eq!(w.wait(0).unwrap(), Wake::Ready(a | b));
}

#[test]
fn the_waiter_refuses_a_ninth_descriptor() {
    let pipes: Vec<_> = (0..9).map(|_| pipe()).collect();
    let mut w = FdWaiter::default();
    for (r, _) in &pipes[..8] {
        w.add(r).unwrap();
    }
    assert!(w.add(&pipes[8].0).is_err());
}

#[test]
fn seq_tracker_counts_gaps_per_source() {
    let mut t = SeqTracker::default();
    for s in [1, 2, 3, 5, 9] {
        t.observe(7, s);
    }
    assert_eq!(t.gaps, 1 + 3);
    t.observe(8, 1);
    t.observe(8, 2);
    assert_eq!(t.gaps, 4);
    // More sources than slots: the oldest is forgotten, nothing breaks.
    for src in 100..120 {
        t.observe(src, 1);
    }
    assert_eq!(t.gaps, 4);
}

#[test]
fn config_carries_the_launch_prefix() {
    let cfg = iceoryx_config("twip_123_").unwrap();
    assert_eq!(cfg.global.prefix.as_bytes(), b"twip_123_");
    assert!(iceoryx_config("bad/prefix").is_err());
}

#[test]
fn intruder_statistics_merge() {
    let mut a = InputStats::default();
    a.add_intruder(10);
    a.add_intruder(10);
    let mut b = InputStats::default();
    b.add_intruder(10);
    b.add_intruder(18);
    b.add_intruder(18);
    b.add_intruder(18);
    a.merge(&b);
    assert_eq!(a.intruder_samples, 6);
    assert_eq!(a.intruders[0], (10, 3));
    assert_eq!(a.intruders[1], (18, 3));
}

// ---- the harness in one process, over the local service ----

/// A unique prefix per test (tests run in parallel, in threads and processes).
fn test_plan(tag: &str, clock: &str) -> Plan {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let text = format!("[run]\nclock = \"{clock}\"\n");
    Plan {
        launch_file: format!("{tag}.toml"),
        base_dir: ".".into(),
        prefix: format!("twipunit{}x{n}_", std::process::id()),
        launch: crate::plan::LaunchFile::parse(&text, "unit.toml").unwrap(),
        params: twip_model::Params::thesis(),
        effects: Default::default(),
        run_dir: None,
    }
}

/// What the tests play: the launcher's board and the motor output's neighbours.
struct Harness {
    node: Node<local::Service>,
    board: BoardWriter<local::Service>,
    plan: Plan,
}

impl Harness {
    fn new(tag: &str, clock: &str) -> Harness {
        let plan = test_plan(tag, clock);
        let node = NodeBuilder::new()
            .config(&iceoryx_config(&plan.prefix).unwrap())
            .create::<local::Service>()
            .unwrap();
        let board = BoardWriter::create(
            &node,
            |id| {
                // The role whose output the entry arbitrates.
                let role = twip_interfaces::graph::GRAPH
                    .iter()
                    .find(|n| twip_interfaces::graph::output(n.role).id == id)
                    .expect("every board entry is a role's output")
                    .role;
                ActiveSource::only(role.source_id(0))
            },
            u64::MAX,
        )
        .unwrap();
        Harness { node, board, plan }
    }

    /// Runs the real motor stage in a thread of this process.
    fn spawn_motor(&self) -> std::thread::JoinHandle<FinalReport<crate::motor::MotorFigures>> {
        let plan = self.plan.clone();
        std::thread::spawn(move || {
            let ctx = Context::<local::Service>::new(plan.clone(), Role::Motor, 0).unwrap();
            let stage = crate::motor::MotorStage::from_plan(&plan).unwrap();
            run_reactor(
                ctx,
                topics::TORQUE_COMMAND,
                Some(topics::MOTOR_VOLTAGE),
                crate::motor::node::MotorNode::<local::Service>::new(
                    stage,
                    plan.period_ns(),
                    vec![],
                ),
            )
            .unwrap()
        })
    }

    fn lifecycle(&self) -> Listener<local::Service> {
        open_event(&self.node, topics::LIFECYCLE_EVENT)
            .unwrap()
            .listener_builder()
            .create()
            .unwrap()
    }

    fn wait_ready(&self, l: &Listener<local::Service>, source: u32) {
        let mut ready = false;
        while !ready {
            let _ = l.timed_wait(
                |a| ready |= a.id.as_value() == source as usize,
                Duration::from_secs(5),
            );
        }
    }

    fn stop(&self, source: u32) {
        open_event(&self.node, topics::STOP_EVENT)
            .unwrap()
            .notifier_builder()
            .create()
            .unwrap()
            .notify_with_custom_event_id(EventId::new(source as usize))
            .unwrap();
    }
}

/// A hand-made publisher of torque commands under any source id.
fn torque_publisher(h: &Harness, source: u32) -> Output<local::Service, TorqueCommand> {
    make_output(&h.node, topics::TORQUE_COMMAND, source).unwrap()
}

fn command(cycle: u64, torque: f64) -> TorqueCommand {
    let mut c = TorqueCommand {
        torque_nm: torque,
        armed: 1,
        ..Default::default()
    };
    c.header.cycle = cycle;
    c.header.origin_ns = monotonic_ns();
    c
}

fn voltages(rx: &mut Receiver<local::Service, MotorVoltage>, n: usize) -> Vec<MotorVoltage> {
    let mut got = vec![];
    let until = std::time::Instant::now() + Duration::from_secs(10);
    while got.len() < n && std::time::Instant::now() < until {
        while let Some(v) = rx.try_next() {
            got.push(v);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    got
}

fn voltage_receiver(h: &Harness) -> Receiver<local::Service, MotorVoltage> {
    let sub = open_pubsub(&h.node, topics::MOTOR_VOLTAGE)
        .unwrap()
        .subscriber_builder()
        .buffer_size(64)
        .create()
        .unwrap();
    Receiver::new(sub, Arbiter::open(), "test")
}

#[test]
fn the_motor_acts_only_on_the_active_source_and_names_the_intruder() {
    let h = Harness::new("arbitration", "lockstep");
    let lifecycle = h.lifecycle();
    let mut volts = voltage_receiver(&h);
    let motor = h.spawn_motor();
    let motor_src = Role::Motor.source_id(0);
    h.wait_ready(&lifecycle, motor_src);
    let mut active = torque_publisher(&h, Role::Controller.source_id(0));
    let intruder_src = Role::Controller.source_id(200);
    let mut intruder = torque_publisher(&h, intruder_src);
    for k in 0..5 {
        intruder.publish(&mut command(k, -2.0));
        active.publish(&mut command(k, 1.0));
    }
    let got = voltages(&mut volts, 5);
    assert_eq!(got.len(), 5, "{got:?}");
    for (k, v) in got.iter().enumerate() {
        assert_eq!(v.header.cycle, k as u64);
        assert!(
            v.voltage_v[0] > 0.0,
            "only the active +1 N·m command: {v:?}"
        );
        assert_eq!(v.header.source, motor_src);
    }
    h.stop(motor_src);
    let report = motor.join().unwrap();
    assert_eq!(report.cycles, 5);
    assert_eq!(report.intruders.len(), 1, "{report:?}");
    assert_eq!(report.intruders[0].source, "controller#200");
    assert_eq!(report.intruders[0].samples, 5);
}

#[test]
fn a_swap_switches_every_consumer_at_the_same_cycle() {
    let mut h = Harness::new("swap", "lockstep");
    let lifecycle = h.lifecycle();
    let mut volts = voltage_receiver(&h);
    let motor = h.spawn_motor();
    h.wait_ready(&lifecycle, Role::Motor.source_id(0));
    let (old, new) = (Role::Controller.source_id(0), Role::Controller.source_id(1));
    let mut a = torque_publisher(&h, old);
    let mut b = torque_publisher(&h, new);
    h.board.set(
        topics::TORQUE_COMMAND.id,
        ActiveSource::switching(old, new, 3),
    );
    // Both publish every cycle; the motor must take the old one before cycle 3 and the
    // new one from it on, whatever order they arrive in.
    for k in 0..6 {
        b.publish(&mut command(k, -1.0));
        a.publish(&mut command(k, 1.0));
    }
    let got = voltages(&mut volts, 6);
    let signs: Vec<f64> = got.iter().map(|v| v.voltage_v[0].signum()).collect();
    assert_eq!(signs, vec![1.0, 1.0, 1.0, -1.0, -1.0, -1.0], "{got:?}");
    // The next swap names a third instance; the retired one's late samples are not an
    // intruder's.
    let third = Role::Controller.source_id(2);
    h.board.set(
        topics::TORQUE_COMMAND.id,
        ActiveSource::switching(new, third, u64::MAX),
    );
    assert_eq!(h.board.get(topics::TORQUE_COMMAND.id).retired, old);
    a.publish(&mut command(6, 1.0));
    b.publish(&mut command(6, -1.0));
    assert_eq!(voltages(&mut volts, 1).len(), 1);
    h.stop(Role::Motor.source_id(0));
    let r = motor.join().unwrap();
    assert!(r.intruders.is_empty(), "a swap's parties are not intruders");
    assert_eq!(r.figures.source_changes.len(), 1, "{r:?}");
    assert_eq!(r.figures.source_changes[0].cycle, 3);
    assert_eq!(r.figures.source_changes[0].to, "controller#1");
    assert!((r.figures.source_changes[0].torque_step_nm - 2.0).abs() < 1e-12);
}

#[test]
fn the_watchdog_counts_from_the_last_accepted_command_not_from_any_wakeup() {
    // Realtime: an intruder that keeps publishing must not keep the motors driven once
    // the active controller has gone quiet.
    let h = Harness::new("watchdog", "realtime");
    let lifecycle = h.lifecycle();
    let mut volts = voltage_receiver(&h);
    let motor = h.spawn_motor();
    h.wait_ready(&lifecycle, Role::Motor.source_id(0));
    let mut active = torque_publisher(&h, Role::Controller.source_id(0));
    let mut intruder = torque_publisher(&h, Role::Controller.source_id(130));
    active.publish(&mut command(0, 1.0));
    // 30 periods of intruder traffic only.
    for k in 1..30 {
        intruder.publish(&mut command(k, 2.0));
        std::thread::sleep(Duration::from_millis(1));
    }
    let got = voltages(&mut volts, 6);
    h.stop(Role::Motor.source_id(0));
    let r = motor.join().unwrap();
    // Before the first command the watchdog already holds 0 V (the resting state).
    let first = got
        .iter()
        .position(|v| v.watchdog == 0)
        .unwrap_or_else(|| panic!("the command never drove the motors: {got:?}"));
    assert!(got[first].voltage_v[0] > 0.0, "{got:?}");
    let after = &got[first + 1..];
    assert!(
        after.iter().any(|v| v.watchdog == 1),
        "no watchdog 0 V: {got:?}"
    );
    assert!(
        after.iter().all(|v| v.voltage_v == [0.0, 0.0]),
        "after the active command only 0 V, whatever the intruder sends: {got:?}"
    );
    assert_eq!(r.figures.watchdog_trips, 1);
    assert!(r.intruders[0].samples >= 1);
}

#[test]
fn a_stop_event_ends_the_stage_with_zero_volts_and_a_report() {
    let h = Harness::new("stop", "lockstep");
    let lifecycle = h.lifecycle();
    let mut volts = voltage_receiver(&h);
    let motor = h.spawn_motor();
    h.wait_ready(&lifecycle, Role::Motor.source_id(0));
    let mut active = torque_publisher(&h, Role::Controller.source_id(0));
    active.publish(&mut command(0, 1.0));
    let _ = voltages(&mut volts, 1);
    // A stop for another instance is not for this one.
    h.stop(Role::Motor.source_id(1));
    active.publish(&mut command(1, 1.0));
    let second = voltages(&mut volts, 1);
    assert_eq!(second.len(), 1, "still running after someone else's stop");
    h.stop(Role::Motor.source_id(0));
    let r = motor.join().unwrap();
    assert_eq!(r.cycles, 2);
    let last = voltages(&mut volts, 1);
    assert_eq!(last.len(), 1);
    assert_eq!(last[0].voltage_v, [0.0, 0.0]);
    assert_ne!(last[0].header.flags & FLAG_FINAL, 0);
}
