//! Driving (issue 30): a scripted set-point drives the robot over iceoryx2, the controller
//! tracks it, and a set-point that falls silent stops the robot (the dead-man rule).

mod common;

use common::*;
use std::path::{Path, PathBuf};

/// A lockstep launch of `duration_s` whose robot starts upright at rest and is told to drive
/// at 5 cm/s from the start, with `setpoint` more lines of its `[setpoint]`.
fn standing_at_5_cm_s(dir: &Path, name: &str, duration_s: f64, setpoint: &str) -> PathBuf {
    let file = dir.join(name);
    std::fs::write(
        &file,
        format!(
            "[run]\nclock = \"lockstep\"\nduration_s = {duration_s}\n\
             [plant]\ninitial_state = [0.0, 0.0, 0.0, 0.0]\n\
             [setpoint]\nscript = [[0.0, 0.05, 0.0]]\n{setpoint}"
        ),
    )
    .unwrap();
    file
}

#[test]
fn the_robot_drives_its_scripted_path_repeatably_and_as_the_headless_run_does() {
    let dir = scratch("drive");
    let file = Path::new("launch/drive.toml");
    let rec = dir.join("recorded.csv");
    let (out, a) = launch(file, &["--record", rec.to_str().unwrap()], &dir, "a");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(a.outcome, Outcome::Completed, "{a:#?}");
    assert_eq!(a.cycles, Some(16_000));
    // 6 s forward at 5 cm/s, 4 s back at 3 cm/s: 0.30 − 0.12 m.
    let end = a.final_position_m.unwrap();
    assert!((end - 0.18).abs() < 0.005, "ended {end} m from its start");
    let d = a.drive.expect("the controller drove");
    assert_eq!(d.deadman_stops, 0, "{d:?}");
    assert!((d.max_reference_speed_m_s - 0.05).abs() < 1e-9, "{d:?}");
    // Never leaned far, never fell, never clamped past the envelope.
    assert!(a.max_abs_tilt_rad.unwrap() < 0.06, "{a:#?}");
    assert!(a.max_abs_torque_nm.unwrap() < 2.5, "{a:#?}");
    assert_eq!((a.seq_gaps, a.faults), (0, 0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("0.181 m from its start"), "{stdout}");
    // Straight: the heading loop holds the heading at 0 (the two encoders agree).
    let t = a.tracking.expect("the tracking figures");
    let end = t.end.clone().expect("the plant turns when it drives");
    assert_eq!((end.heading_rad, end.position_m[1]), (0.0, 0.0), "{end:?}");
    // Twins: the heading loop needed no torque difference to go straight.
    assert_eq!(t.twin_imbalance, Some(0.0), "{t:?}");
    assert!(!stdout.contains("wheels disagree"), "{stdout}");
    assert!(t.rms_speed_error_m_s.unwrap() < 0.005, "{t:?}");
    // The same file again: the same trajectory (the set-point is on the plant's clock).
    let (out, b) = launch(file, &[], &dir, "b");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(a.trajectory_digest, b.trajectory_digest);
    // And the headless simulation runs the same roles the same way.
    let sim = dir.join("simulated.csv");
    let out = twip()
        .args(["simulate", "launch/drive.toml", "--out"])
        .arg(&sim)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let (r, s) = (
        std::fs::read_to_string(&rec).unwrap(),
        std::fs::read_to_string(&sim).unwrap(),
    );
    assert_eq!(r.lines().count(), 16_001);
    assert!(r == s, "recorded and simulated logs differ");
}

#[test]
fn a_set_point_that_falls_silent_stops_the_robot_and_the_summary_says_when() {
    let dir = scratch("deadman");
    let file = standing_at_5_cm_s(
        &dir,
        "silent.toml",
        9.0,
        "valid_for_s = 0.5\nsilent_after_s = 4.0\n",
    );
    let (out, s) = launch(&file, &[], &dir, "silent");
    // Stopping by the dead-man rule is the robot doing its job: the run completes.
    assert!(out.status.success(), "{}", text(&out));
    let d = s.drive.expect("the controller drove");
    assert_eq!(d.deadman_stops, 1, "{d:?}");
    // The last command was of 3.999 s; it held 0.5 s.
    let at = d.first_deadman_stop_s.unwrap();
    assert!((at - 4.5).abs() < 0.0015, "stopped at {at} s");
    // Stale from cycle 4500 to the end (the answer to the plant's final state may or may not
    // be computed before the stop reaches the controller: one cycle either way).
    assert!((4500..=4502).contains(&d.stale_cycles), "{d:?}");
    // It drove until the stop and then came to rest there (the shaper's ramp down is under
    // a second at these limits): nowhere near the 0.45 m of 9 s at 5 cm/s.
    let end = s.final_position_m.unwrap();
    assert!(
        end > 0.05 * 4.0 && end < 0.05 * 5.5,
        "ended {end} m from its start"
    );
    assert!(s.fell_at_s.is_none());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("dead-man stops 1 (the first at 4.50 s"),
        "{stdout}"
    );
}

#[test]
fn a_launch_that_cannot_drive_is_refused_with_why() {
    let dir = scratch("drive_refused");
    let write = |name: &str, body: &str| {
        let f = dir.join(name);
        std::fs::write(
            &f,
            format!("[run]\nclock = \"lockstep\"\nduration_s = 1.0\n{body}"),
        )
        .unwrap();
        f
    };
    // A law on the tilt alone cannot hold a spot.
    let pid = write(
        "pid.toml",
        "[controller]\nlaw = \"pid\"\n[setpoint]\nscript = [[0.0, 0.05, 0.0]]\n",
    );
    // A robot on a stand goes nowhere.
    let stand = write(
        "stand.toml",
        "[plant]\nwheels_up = true\n[setpoint]\nscript = [[0.0, 0.05, 0.4]]\n",
    );
    // Unequal motors are the turning plant's.
    let unequal = write("unequal.toml", "[plant]\nmotor_scale = [1.0, 0.9]\n");
    let crossed = write("crossed.toml", "[plant]\ncrossed_motors = true\n");
    // The relay of the teleop plays no script.
    let teleop = write(
        "teleop.toml",
        "[setpoint]\nimplementation = \"real\"\nscript = [[0.0, 0.05, 0.0]]\n",
    );
    // A swap to a law that cannot drive, refused before anything starts (not by a
    // controller that exits at its start-up when the swap comes).
    let swap_pp = write(
        "swap_pp.toml",
        "[setpoint]\nscript = [[0.0, 0.05, 0.0]]\n\
         [[swap]]\nat_s = 0.5\nrole = \"controller\"\nlaw = \"pole_placement\"\n",
    );
    for (f, want) in [
        (&pid, "law = \"pid\" cannot"),
        (&swap_pp, "[[swap]] #1"),
        (&swap_pp, "cannot drive"),
        (&stand, "plant.wheels_up"),
        (&stand, "goes nowhere"),
        (&unequal, "plant.motor_scale"),
        (&crossed, "plant.crossed_motors"),
        (&teleop, "setpoint.script"),
        (&teleop, "choose one"),
    ] {
        let out = twip().arg("launch").arg(f).output().unwrap();
        assert!(!out.status.success());
        let err = text(&out);
        assert!(err.contains(want), "{}: {err}", f.display());
        assert!(
            err.contains(f.file_name().unwrap().to_str().unwrap()),
            "{err}"
        );
    } // Faster than the robot can go: it runs, and says at what speed it holds.
    let fast = write("fast.toml", "[setpoint]\nscript = [[0.0, 0.3, 0.0]]\n");
    let out = twip().arg("launch").arg(&fast).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("asks for 0.3 m/s") && err.contains("the speed is held at 0.081 m/s"),
        "{err}"
    );
}

#[test]
fn swaps_while_driving_are_bumpless_and_a_new_set_point_takes_over() {
    let dir = scratch("drive_swaps");
    let file = dir.join("swaps.toml");
    let base = std::fs::read_to_string("launch/drive.toml").unwrap();
    std::fs::write(
        &file,
        format!(
            "{base}\n[[swap]]\nat_s = 4.0\nrole = \"controller\"\n\
             set = {{ lqr = {{ max_state = [0.5, 1.0, 0.05, 0.5] }} }}\n\
             [[swap]]\nat_s = 8.0\nrole = \"setpoint\"\nset = {{ script = [[0.0, 0.02, 0.0]] }}\n"
        ),
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "swaps");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.swaps.len(), 2, "{s:#?}");
    assert!(s.swaps.iter().all(|w| w.refused.is_none()), "{s:#?}");
    // The new controller starts its reference where the robot is, at its speed: no drive
    // back to the origin, no step (a reference restarted at 0 would ask for metres).
    let c = &s.swaps[0];
    assert!(c.torque_step_nm.unwrap() < 0.01, "{c:?}");
    assert!(c.max_torque_step_after_nm.unwrap() < 0.1, "{c:?}");
    // Forward 0.30 m until 7 s, then at 2 cm/s from the new set-point's 8 s to 16 s.
    let end = s.final_position_m.unwrap();
    assert!(end > 0.43 && end < 0.47, "ended {end} m from its start");
    assert_eq!(s.drive.unwrap().deadman_stops, 0);
}

#[test]
fn a_killed_set_point_stops_the_robot_and_the_run_goes_on() {
    let dir = scratch("drive_killed");
    let file = standing_at_5_cm_s(&dir, "killed.toml", 30.0, "");
    let run = Running::start(&file, &[], &dir, "killed");
    // All six running: the set-point among them.
    run.wait_running(6);
    kill9(run.active_pid("setpoint"));
    let (out, s) = run.finish();
    // By default the set-point's death is ignored: the loop is safe without it.
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.cycles, Some(30_000));
    assert!(s.restarts.is_empty(), "{s:#?}");
    let d = s.drive.expect("the controller drove");
    assert_eq!(d.deadman_stops, 1, "{d:?}");
    // It stopped within a ramp of the stop (0.05 m/s for at most the 0.5 s validity and
    // the ramp down), not at the 1.5 m of 30 s at 5 cm/s.
    let at = d.first_deadman_stop_s.unwrap();
    let end = s.final_position_m.unwrap();
    assert!(at < 29.0, "stopped at {at} s");
    assert!(
        end < 0.05 * at + 0.05,
        "ended {end} m from its start, stopped at {at} s"
    );
    assert!(
        s.fell_at_s.is_none() && s.max_abs_tilt_rad.unwrap() < 0.06,
        "{s:#?}"
    );
}

/// A pseudo-terminal whose slave end is a child's terminal (what a person's terminal is to
/// `twip teleop`): keys are written to the master, the screen read from it.
struct Pty {
    master: std::fs::File,
    screen: String,
}

impl Pty {
    fn open() -> (Pty, std::fs::File) {
        use std::os::fd::FromRawFd;
        let (mut master, mut slave) = (0, 0);
        // SAFETY: openpty(3) fills two descriptors this test then owns.
        let r = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
        // SAFETY: fresh descriptors, each owned once.
        let (master, slave) = unsafe {
            (
                std::fs::File::from_raw_fd(master),
                std::fs::File::from_raw_fd(slave),
            )
        };
        (
            Pty {
                master,
                screen: String::new(),
            },
            slave,
        )
    }

    fn keys(&mut self, keys: &str) {
        use std::io::Write;
        self.master.write_all(keys.as_bytes()).unwrap();
    }

    /// Reads the screen until it shows `what` (at most 20 s).
    fn wait_for(&mut self, what: &str) {
        use std::io::Read;
        use std::os::fd::AsRawFd;
        let until = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while !self.screen.contains(what) {
            assert!(
                std::time::Instant::now() < until,
                "the teleop never showed {what:?}: {}",
                self.screen
            );
            let mut fd = libc::pollfd {
                fd: self.master.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: poll(2) on one descriptor this test owns.
            if unsafe { libc::poll(&mut fd, 1, 100) } > 0 {
                let mut buf = [0u8; 4096];
                match self.master.read(&mut buf) {
                    Ok(n) if n > 0 => self.screen.push_str(&String::from_utf8_lossy(&buf[..n])),
                    _ => std::thread::sleep(std::time::Duration::from_millis(10)),
                }
            }
        }
    }
}

#[test]
fn the_keyboard_teleop_drives_the_robot_and_stopping_it_stops_the_robot() {
    let dir = scratch("drive_teleop");
    // Lockstep, long enough for the steps below on a loaded machine; ended by SIGINT. The
    // teleop lives in real time (the relay ages its commands by the wall clock), so what is
    // asserted holds for any timing: it drove, it stopped once, it never fell.
    let file = dir.join("teleop.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 3000.0\n\
         [plant]\ninitial_state = [0.0, 0.0, 0.0, 0.0]\n\
         [setpoint]\nimplementation = \"real\"\n",
    )
    .unwrap();
    let run = Running::start(&file, &[], &dir, "teleop");
    run.wait_running(6);
    let (mut pty, slave) = Pty::open();
    let mut teleop = twip()
        .args(["teleop", "--launch", &run.pid().to_string()])
        .stdin(slave.try_clone().unwrap())
        .stdout(slave.try_clone().unwrap())
        .stderr(slave)
        .spawn()
        .unwrap();
    pty.wait_for("space stop");
    pty.keys("ww");
    pty.wait_for("forward +0.040 m/s");
    // A key that does nothing says what the keys are, and changes nothing.
    pty.keys("x");
    pty.wait_for("unknown key 'x'; the keys are");
    // Driving for a while (about 1 s of wall time, several of simulated time), then the
    // teleop dies: its last command expires 0.5 s later and the robot stops.
    std::thread::sleep(std::time::Duration::from_millis(1000));
    kill9(teleop.id());
    teleop.wait().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    // SAFETY: kill(2) on this test's launcher: Ctrl-C.
    unsafe { libc::kill(run.pid() as i32, libc::SIGINT) };
    let (out, s) = run.finish();
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Interrupted, "{s:#?}");
    let sp = s.setpoint.expect("the set-point reported");
    assert!(sp.received_from_outside >= 10, "{sp:?}");
    assert_eq!(sp.link_losses, 1, "{sp:?}");
    assert!((sp.max_abs_forward_m_s - 0.04).abs() < 1e-12, "{sp:?}");
    let d = s.drive.expect("the controller drove");
    assert_eq!(d.deadman_stops, 1, "{d:?}");
    assert!(d.first_deadman_stop_s.is_some(), "{d:?}");
    let end = s.final_position_m.unwrap();
    assert!(end > 0.01, "ended {end} m from its start: it never drove");
    assert!(
        s.fell_at_s.is_none() && s.max_abs_tilt_rad.unwrap() < 0.06,
        "{s:#?}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("link lost 1 time"), "{stdout}");
}

#[test]
fn the_teleop_refuses_a_pipe_for_a_terminal_and_options_that_would_stop_the_robot() {
    for (args, want) in [
        (&["teleop"][..], "reads keys from a terminal"),
        (&["teleop", "--rate", "1"][..], "fewer than two commands"),
    ] {
        let out = twip()
            .args(args)
            .stdin(std::process::Stdio::null())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert!(text(&out).contains(want), "{}", text(&out));
    }
}

#[test]
fn the_robot_drives_a_figure_eight_and_ends_where_it_started() {
    let dir = scratch("figure_eight");
    let (out, s) = launch(Path::new("launch/figure_eight.toml"), &[], &dir, "eight");
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        s.fell_at_s.is_none() && s.max_abs_tilt_rad.unwrap() < 0.06,
        "{s:#?}"
    );
    let d = s.drive.expect("the controller drove");
    assert!((d.max_reference_yaw_rate_rad_s - 0.3).abs() < 1e-9, "{d:?}");
    let t = s.tracking.expect("the tracking figures");
    // On its reference all along: heading within 2 cm of arc at the 0.2 m radius.
    assert!(t.max_heading_error_rad < 0.02, "{t:?}");
    assert!(t.rms_yaw_rate_error_rad_s.unwrap() < 0.02, "{t:?}");
    assert!(t.rms_speed_error_m_s.unwrap() < 0.005, "{t:?}");
    // Two circles of 0.2 m each way: the path closes where it started, within 2 cm, having
    // gone 0.4 m to each side of it.
    let end = t.end.clone().expect("the plant turns");
    assert!(end.distance_from_start_m < 0.02, "{end:?}");
    let path = s.path.expect("the path");
    let widest = path
        .path_m
        .iter()
        .map(|p| p[1])
        .fold(0.0f64, |m, y| m.max(y.abs()));
    assert!(widest > 0.35 && widest < 0.45, "{widest}");
    // A point every 50 ms over the 48 s.
    assert_eq!(path.path_m.len(), 961);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("tracking  RMS error"), "{stdout}");
}

#[test]
fn spinning_on_the_spot_turns_in_place_though_one_motor_is_weaker() {
    let dir = scratch("spin");
    let file = dir.join("spin.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 8.0\n\
         [plant]\ninitial_state = [0.0, 0.0, 0.0, 0.0]\nmotor_scale = [1.0, 0.8]\n\
         [setpoint]\nscript = [[0.5, 0.0, 0.3], [5.5, 0.0, 0.0]]\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "spin");
    assert!(out.status.success(), "{}", text(&out));
    let end = s.tracking.unwrap().end.unwrap();
    // 5 s at 0.3 rad/s, shaped: about 1.5 rad, and nowhere else than where it stood: the
    // heading loop makes up for the right motor's fifth less torque.
    assert!((end.heading_rad - 1.5).abs() < 0.1, "{end:?}");
    assert!(end.distance_from_start_m < 0.005, "{end:?}");
}

#[test]
fn wheels_that_disagree_going_straight_are_named() {
    let dir = scratch("twins");
    let file = dir.join("twins.toml");
    let base = std::fs::read_to_string("launch/drive.toml").unwrap();
    // The right motor's constants a fifth below the file's.
    let base = base.replace(
        "initial_state = [0.0, 0.0, 0.0, 0.0]",
        "initial_state = [0.0, 0.0, 0.0, 0.0]\nmotor_scale = [1.0, 0.8]",
    );
    std::fs::write(&file, base).unwrap();
    let (out, s) = launch(&file, &[], &dir, "twins");
    assert!(out.status.success(), "{}", text(&out));
    let t = s.tracking.unwrap();
    // Kept straight by the heading loop, at the price of a torque difference, named.
    let end = t.end.clone().unwrap();
    assert!(
        end.position_m[1].abs() < 0.005 && end.heading_rad.abs() < 0.01,
        "{end:?}"
    );
    let rho = t.twin_imbalance.unwrap();
    assert!(rho.abs() > 0.05, "{t:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("the wheels disagree going straight"),
        "{stdout}"
    );
}

/// A robot whose motors' leads are crossed (the left driver on the right motor): its heading
/// loop is positive feedback. The sign check names it before half a turn, the robot stops
/// turning and driving and balances on, and the run exits 5; wired right, the same script
/// exits 0 (the spin test above).
#[test]
fn crossed_motors_are_caught_and_the_robot_stops_and_balances() {
    let dir = scratch("crossed");
    let file = dir.join("crossed.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 8.0\n\
         [plant]\ninitial_state = [0.0, 0.0, 0.0, 0.0]\ncrossed_motors = true\n\
         [setpoint]\nscript = [[0.5, 0.03, 0.3], [5.5, 0.0, 0.0]]\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "crossed");
    assert_eq!(out.status.code(), Some(5), "{}", text(&out));
    assert_eq!(s.exit_code, 5);
    let at = s.heading_ran_away_at_s.expect("the sign check fired");
    assert!(at > 0.5 && at < 2.0, "{at}");
    assert!(s.fell_at_s.is_none(), "it balanced on: {s:?}");
    let end = s.tracking.as_ref().unwrap().end.clone().unwrap();
    // Caught within half a turn of its start, and it stopped there (the 5 s at 0.3 rad/s
    // would have turned it 1.5 rad, the 5 s at 3 cm/s taken it 15 cm).
    assert!(end.heading_rad.abs() < 0.8, "{end:?}");
    assert!(end.distance_from_start_m < 0.05, "{end:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("HEADING RAN AWAY at"), "{stdout}");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("left and right are crossed"),
        "{}",
        text(&out)
    );
}

/// Picked up (issue 30, item 5): a hand holds the balancing robot off the ground from 3 s to
/// 6 s. The law's wheel-speed feedback races the wheels under the still body; the pick-up
/// check cuts them to 0 V, re-arms once they are still with the body upright, and the robot
/// set down balances on. Without the check the robot is set down with its wheels racing and
/// falls.
#[test]
fn a_robot_picked_up_stops_its_wheels_and_balances_when_set_down() {
    let dir = scratch("picked_up");
    let write = |name: &str, check: bool| {
        let f = dir.join(name);
        std::fs::write(
            &f,
            format!(
                "[run]\nclock = \"lockstep\"\nduration_s = 10.0\n\
                 [controller]\npick_up_check = {check}\n\
                 [plant]\ninitial_state = [0.0, 0.0, 0.02, 0.0]\n\
                 [[plant.pick_up]]\nat_s = 3.0\nduration_s = 3.0\n"
            ),
        )
        .unwrap();
        f
    };
    let (out, s) = launch(&write("checked.toml", true), &[], &dir, "checked");
    assert!(out.status.success(), "{}", text(&out));
    assert!(s.fell_at_s.is_none(), "{s:?}");
    let p = s.pick_up.expect("a balancing law has the check");
    assert_eq!(p.events, 1, "{p:?}");
    let at = p.first_at_s.unwrap();
    assert!(at > 3.0 && at < 5.0, "{at}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("picked up 1 time(s)"), "{stdout}");
    let (out, s) = launch(&write("unchecked.toml", false), &[], &dir, "unchecked");
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(s.fell_at_s.unwrap() > 6.0, "{s:?}");
    assert!(s.pick_up.is_none());
}
