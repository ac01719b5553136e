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
    assert!(stdout.contains("drive     ended 0.18"), "{stdout}");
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
    // Turning needs the turning plant.
    let yaw = write("yaw.toml", "[setpoint]\nscript = [[0.0, 0.05, 0.4]]\n");
    // The teleop is not built yet.
    let teleop = write("teleop.toml", "[setpoint]\nimplementation = \"real\"\n");
    for (f, want) in [
        (&pid, "law = \"pid\" cannot"),
        (&yaw, "setpoint.script[0]"),
        (&yaw, "turning"),
        (&teleop, "not built yet"),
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
