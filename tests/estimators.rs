//! The estimators and the sensor-fault handling in the five-process loop, lockstep clock.

mod common;

use common::*;
use std::path::{Path, PathBuf};

/// A 6 s lockstep launch with a push at 3 s and `extra` appended.
fn launch_file(dir: &Path, name: &str, duration_s: f64, extra: &str) -> PathBuf {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(
        &file,
        format!(
            "[run]\nclock = \"lockstep\"\nduration_s = {duration_s}\nseed = 3\n\
             [plant]\ninitial_state = [0.0, 0.0, 0.02, 0.0]\n\
             [[plant.disturbance]]\nat_s = 3.0\nduration_s = 0.1\ntorque_nm = 1.5\n{extra}"
        ),
    )
    .unwrap();
    file
}

/// (t, voltage, torque command) of every row of a recorded run log.
fn recorded(csv: &Path) -> Vec<(f64, f64, f64)> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name| header.iter().position(|h| *h == name).unwrap();
    let (t, v, tau) = (col("t"), col("voltage"), col("torque_cmd"));
    lines
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (f[t], f[v], f[tau])
        })
        .collect()
}

#[test]
fn every_estimator_balances_the_robot_through_a_push() {
    let dir = scratch("estimators");
    for kind in [
        "full_state_kalman",
        "full_state_bias_kalman",
        "tilt_bias_kalman",
        "complementary",
        "measured",
    ] {
        let file = launch_file(
            &dir,
            kind,
            6.0,
            &format!("[estimator]\nkind = \"{kind}\"\n"),
        );
        let (out, s) = launch(&file, &[], &dir, kind);
        assert!(out.status.success(), "{kind}: {}", text(&out));
        assert_eq!(s.outcome, Outcome::Completed, "{kind}: {s:#?}");
        assert_eq!(s.faults, 0, "{kind}: {s:#?}");
        let push = &s.pushes[0];
        assert!(push.max_abs_tilt_rad < 0.2, "{kind}: {s:#?}");
        assert!(
            push.settle_time_s.is_some_and(|t| t < 2.5),
            "{kind}: {s:#?}"
        );
    }
}

/// Swapped while it runs: the full-state filter, then the complementary filter, then the
/// tilt + bias filter; the robot stays up through the push between the swaps.
#[test]
fn the_estimator_kind_is_swapped_while_the_loop_runs() {
    let dir = scratch("estimator-swap");
    let file = launch_file(
        &dir,
        "swap",
        6.0,
        "[[swap]]\nat_s = 2.0\nrole = \"estimator\"\nset = { kind = \"complementary\" }\n\
         [[swap]]\nat_s = 4.0\nrole = \"estimator\"\nset = { kind = \"tilt_bias_kalman\" }\n",
    );
    let (out, s) = launch(&file, &[], &dir, "swap");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.swaps.len(), 2, "{s:#?}");
    // The instances really ran the kinds asked for, one after the other.
    let kinds: Vec<String> = s
        .components
        .iter()
        .filter_map(|c| c.estimator.as_ref().map(|e| e.kind.clone()))
        .collect();
    assert_eq!(
        kinds,
        ["full_state_kalman", "complementary", "tilt_bias_kalman"],
        "{s:#?}"
    );
    assert!(s.max_abs_tilt_rad.unwrap() < 0.2, "{s:#?}");
    assert!(s.pushes[0].settle_time_s.is_some(), "{s:#?}");
}

/// Each kind of sensor fault, injected at 2 s: the estimator flags it, and once it has lasted
/// `go_safe_after` readings (or `frozen_after` for a frozen value to show) every command is
/// 0 N·m and every motor voltage 0 V to the end; never a NaN anywhere in the log.
#[test]
fn every_injected_sensor_fault_ends_in_a_safe_controller_and_0_v() {
    let dir = scratch("sensor-faults");
    // The cycle of the reading that goes safe: the fault's first (2000, at 2.0 s) plus the 20
    // ridden out (`go_safe_after`), plus for a frozen value the 199 repeats before it counts.
    for (channel, kind, safe_cycle) in [
        ("gyro", "nan", 2020),
        ("accel_x", "rail_low", 2020),
        ("accel_y", "rail_high", 2020),
        ("gyro", "out_of_range", 2020),
        ("accel_x", "frozen", 2219),
        ("encoder_left", "out_of_range", 2020),
    ] {
        let safe_by_s = safe_cycle as f64 / 1000.0;
        let name = format!("{channel}-{kind}");
        let file = launch_file(
            &dir,
            &name,
            3.0,
            &format!("[[sensor.fault]]\nchannel = \"{channel}\"\nkind = \"{kind}\"\nat_s = 2.0\n"),
        );
        let csv = dir.join(format!("{name}.csv"));
        let (out, s) = launch(&file, &["--record", csv.to_str().unwrap()], &dir, &name);
        // A run that went safe is no success: exit 4, and the first line says so.
        assert_eq!(out.status.code(), Some(4), "{name}: {}", text(&out));
        assert_eq!(s.outcome, Outcome::Completed, "{name}: {s:#?}");
        assert_eq!(s.exit_code, 4, "{name}");
        assert_eq!(s.went_safe_at_s, Some(safe_by_s), "{name}");
        assert!(
            String::from_utf8_lossy(&out.stdout).starts_with(&format!(
                "twip: WENT SAFE at {safe_by_s:.3} s ({channel} failing"
            )),
            "{name}: {}",
            text(&out)
        );
        let estimator = s.components.iter().find(|c| c.role == "estimator").unwrap();
        assert!(estimator.faults > 0, "{name}: {s:#?}");
        // The summary names the channel and when the estimator went safe.
        let figures = estimator.estimator.as_ref().unwrap();
        assert_eq!(figures.went_safe_channels, [channel], "{name}: {figures:?}");
        assert_eq!(figures.went_safe_at_cycle, Some(safe_cycle), "{name}");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("WENT SAFE at"),
            "{name}: {}",
            text(&out)
        );
        let rows = recorded(&csv);
        assert_eq!(rows.len(), 3000, "{name}");
        assert!(
            rows.iter().all(|r| r.1.is_finite() && r.2.is_finite()),
            "{name}: a NaN command"
        );
        // Driving before the fault, at rest once safe.
        assert!(rows.iter().any(|r| r.0 < 2.0 && r.1.abs() > 0.1), "{name}");
        let after: Vec<_> = rows.iter().filter(|r| r.0 >= safe_by_s).collect();
        assert!(
            after.iter().all(|r| r.1 == 0.0 && r.2 == 0.0),
            "{name}: not safe by {safe_by_s} s: {:?}",
            after.iter().find(|r| r.1 != 0.0 || r.2 != 0.0)
        );
    }
}

/// What `twip bench --estimators` reports, on shorter trials: on both generators (the
/// independent one with its own integrator, motor, friction, controller, set-point motion and
/// pushes), three seeds each, the full-state filter at most a third of the raw
/// accelerometer's RMS tilt error, and with a 0.05 rad/s gyro bias the one with a bias state
/// too, its bias within 10 % at 5 s.
#[test]
fn the_full_state_filters_meet_the_goals_on_both_generators() {
    use twip_selfcheck::estimators::{BIAS_RAD_S, run_trials};
    let trials = run_trials(8.0, 3, false).unwrap();
    assert_eq!(trials.len(), 12);
    for t in &trials {
        let card = |name: &str| t.scores.iter().find(|c| c.estimator == name).unwrap();
        let raw = card("raw_accelerometer").rms_tilt_rad;
        let what = format!("{} seed {} bias {}", t.generator, t.seed, t.gyro_bias_rad_s);
        let best = if t.gyro_bias_rad_s == 0.0 {
            card("full_state_kalman")
        } else {
            card("full_state_bias_kalman")
        };
        assert!(
            best.rms_tilt_rad <= raw / 3.0,
            "{what}: {best:?}, raw {raw}"
        );
        if t.gyro_bias_rad_s == BIAS_RAD_S {
            let e = card("full_state_bias_kalman").bias_error_at_5s.unwrap();
            assert!(e < 0.1, "{what}: bias off by {:.1} %", 100.0 * e);
        }
    }
}

/// A fault shorter than `go_safe_after` readings is ridden out: the filter predicts without
/// the channel, nothing is flagged, the robot balances on.
#[test]
fn a_short_sensor_fault_is_ridden_out() {
    let dir = scratch("sensor-glitch");
    let file = launch_file(
        &dir,
        "glitch",
        5.0,
        "[[sensor.fault]]\nchannel = \"gyro\"\nkind = \"nan\"\nat_s = 2.0\nduration_s = 0.0105\n\
         [[sensor.fault]]\nchannel = \"encoder_right\"\nkind = \"out_of_range\"\nat_s = 2.5\nduration_s = 0.0155\n",
    );
    let (out, s) = launch(&file, &[], &dir, "glitch");
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s.outcome, Outcome::Completed, "{s:#?}");
    assert_eq!(s.faults, 0, "{s:#?}");
    let e = s
        .components
        .iter()
        .find_map(|c| c.estimator.clone())
        .unwrap();
    assert_eq!(e.went_safe_at_cycle, None, "{e:?}");
    assert_eq!(
        e.faulty_readings,
        [("gyro".to_string(), 11), ("encoder_right".to_string(), 16)],
        "{e:?}"
    );
    assert!(s.pushes[0].settle_time_s.is_some(), "{s:#?}");
}

/// With the sensor model's true noise and nothing the filter does not model (no push, no
/// bias), the default filter in the five-process loop is consistent: its NIS per measurement
/// is ≈ 1 and lies within its χ² 95 % bound in ≈ 95 % of cycles (its final report, the
/// summary's `estimator` line).
#[test]
fn the_default_filter_is_consistent_in_the_loop() {
    let dir = scratch("estimator-nis");
    let file = dir.join("quiet.toml");
    std::fs::write(
        &file,
        "[run]\nclock = \"lockstep\"\nduration_s = 5.0\nseed = 2\n\
         [plant]\ninitial_state = [0.0, 0.0, 0.02, 0.0]\n",
    )
    .unwrap();
    let (out, s) = launch(&file, &[], &dir, "quiet");
    assert!(out.status.success(), "{}", text(&out));
    let e = s
        .components
        .iter()
        .find_map(|c| c.estimator.clone())
        .unwrap();
    assert_eq!(e.kind, "full_state_kalman");
    assert!(
        e.faulty_readings.is_empty() && e.went_safe_at_cycle.is_none(),
        "{e:?}"
    );
    let nis = e.nis_per_measurement.unwrap();
    assert!((0.6..1.4).contains(&nis), "{e:?}");
    assert!(e.nis_within_95.unwrap() > 0.93, "{e:?}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("NIS per measurement"), "{}", text(&out));
}

/// `twip bench --estimators` end to end: the tables, the JSON of every trial, the figure;
/// bad arguments are exit 2 naming the option.
#[test]
fn the_estimator_bench_writes_its_tables_json_and_figure() {
    let dir = scratch("estimator-bench");
    let (json, svg) = (dir.join("e.json"), dir.join("e.svg"));
    let out = twip()
        .args([
            "bench",
            "--estimators",
            "--seconds",
            "8",
            "--runs",
            "1",
            "--json",
        ])
        .arg(&json)
        .arg("--svg")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        stdout.matches("| full_state_bias_kalman |").count(),
        4,
        "{stdout}"
    );
    let trials: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let trials = trials.as_array().unwrap();
    assert_eq!(trials.len(), 4, "two generators × with and without a bias");
    for t in trials {
        assert_eq!(t["scores"].as_array().unwrap().len(), 6, "{t}");
    }
    let figure = std::fs::read_to_string(&svg).unwrap();
    assert!(figure.starts_with("<svg"), "{}", &figure[..80]);
    for name in [
        "raw_accelerometer",
        "full_state_kalman",
        "complementary",
        "independent generator",
    ] {
        assert!(figure.contains(name), "{name} not in the figure");
    }
    for (args, named) in [
        (vec!["bench", "--estimators", "--seconds", "3"], "--seconds"),
        (vec!["bench", "--svg", "x.svg"], "--svg"),
    ] {
        let out = twip().args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(named),
            "{args:?}: {}",
            text(&out)
        );
    }
}
