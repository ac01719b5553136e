//! Bad launch and parameter files: a clear error naming file, line and field; nothing starts.

mod common;

use common::*;

fn run_bad(name: &str, launch: &str) -> String {
    let dir = scratch(name);
    let file = dir.join("bad.toml");
    std::fs::write(&file, launch).unwrap();
    let out = twip().arg("launch").arg(&file).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(err.contains("bad.toml"), "error must name the file: {err}");
    // Nothing started: no component printed a final report.
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("twip:"),
        "{}",
        text(&out)
    );
    err
}

#[test]
fn unknown_role_is_named_with_line_and_allowed_roles() {
    let err = run_bad(
        "role",
        "[run]\nclock = \"lockstep\"\n\n[sensr]\nimplementation = \"mock\"\n",
    );
    assert!(err.contains("line 4"), "{err}");
    assert!(
        err.contains("sensr") && err.contains("sensor") && err.contains("controller"),
        "{err}"
    );
}

#[test]
fn unknown_field_and_implementation_list_the_allowed_values() {
    let err = run_bad(
        "field",
        "[run]\nclock = \"lockstep\"\n[motor]\nwatchdog = 3\n",
    );
    assert!(
        err.contains("line 4") && err.contains("watchdog_periods"),
        "{err}"
    );
    let err = run_bad("impl", "[run]\nclock = \"fast\"\n");
    assert!(
        err.contains("line 2") && err.contains("realtime") && err.contains("lockstep"),
        "{err}"
    );
}

#[test]
fn real_sensor_is_refused_not_silently_mocked() {
    let err = run_bad(
        "real",
        "[run]\nclock = \"lockstep\"\n[sensor]\nimplementation = \"real\"\n",
    );
    // Without its wiring it names what is missing, and it keeps its own time: realtime only.
    assert!(
        err.contains("sensor.iio") && err.contains("[sensor.encoders]"),
        "{err}"
    );
    assert!(
        err.contains("run.clock") && err.contains("realtime"),
        "{err}"
    );
}

#[test]
fn impossible_parameters_are_named() {
    let dir = scratch("params");
    let params =
        twip_model::params::THESIS_PARAMS_TOML.replace("body_mass_kg = 3.5", "body_mass_kg = -1");
    std::fs::write(dir.join("robot.toml"), params).unwrap();
    std::fs::write(
        dir.join("bad.toml"),
        "[run]\nclock = \"lockstep\"\nparams = \"robot.toml\"\n",
    )
    .unwrap();
    let out = twip()
        .arg("launch")
        .arg(dir.join("bad.toml"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("robot.toml") && err.contains("body.body_mass_kg"),
        "{err}"
    );

    let err = run_bad("rate", "[run]\nclock = \"lockstep\"\nrate_hz = 0\n");
    assert!(
        err.contains("line 3") && err.contains("run.rate_hz"),
        "{err}"
    );
}

#[test]
fn missing_launch_file_is_named() {
    let out = twip()
        .args(["launch", "no/such/file.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/file.toml"));
}

#[test]
fn check_prints_the_resolved_plan() {
    let out = twip()
        .args(["check", "launch/desktop.toml"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["launch"]["run"]["rate_hz"], 1000.0);
    assert_eq!(plan["params"]["motor"]["resistance_ohm"], 4.7);
}

#[test]
fn reproduce_json_has_every_claim_computed() {
    let out = twip().args(["reproduce", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let claims: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let claims = claims.as_array().unwrap();
    assert!(claims.len() >= 15);
    for c in claims {
        for key in ["id", "claim", "thesis", "ours", "evidence"] {
            let v = c[key]
                .as_str()
                .unwrap_or_else(|| panic!("{key} missing: {c:#}"));
            assert!(!v.is_empty(), "{key} empty: {c:#}");
        }
        assert!(c["agrees"].is_boolean(), "{c:#}");
    }
}

#[test]
fn design_reports_the_thesis_constants_and_every_law() {
    let out = twip()
        .args(["design", "--law", "all", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let d: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((d["d_kg2m4"].as_f64().unwrap() - 0.185581).abs() < 1e-5);
    let laws: Vec<&str> = d["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["law"].as_str().unwrap())
        .collect();
    for law in ["lqr", "pole_placement", "pid", "lead_lag", "manual"] {
        assert!(laws.contains(&law), "{laws:?}");
    }
    let bad = twip().args(["design", "--law", "fuzzy"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("pole_placement"));
}

#[test]
fn a_bad_controller_design_is_refused_before_anything_starts() {
    let err = run_bad(
        "poles",
        "[run]\nclock = \"lockstep\"\n[controller]\nlaw = \"pole_placement\"\n[controller.pole_placement]\npoles = [[-1.0, 2.0], [-3.0, 0.0], [-4.0, 0.0]]\n",
    );
    assert!(
        err.contains("conjugate") && err.contains("pole_placement"),
        "{err}"
    );
    let err = run_bad(
        "tf",
        "[run]\nclock = \"lockstep\"\n[controller]\nlaw = \"transfer_function\"\n[controller.transfer_function]\nnum = [1.0, 0.0, 0.0]\nden = [1.0, 0.0]\n",
    );
    assert!(err.contains("not proper"), "{err}");
    let err = run_bad(
        "q",
        "[run]\nclock = \"lockstep\"\n[controller.lqr]\nq = [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]\n",
    );
    assert!(err.contains("semi-definite"), "{err}");
    let err = run_bad(
        "r",
        "[run]\nclock = \"lockstep\"\n[controller.lqr]\nr = 0.0\n",
    );
    assert!(err.contains("positive definite"), "{err}");
}

#[test]
fn reproduce_writes_every_figure_as_svg() {
    let dir = scratch("figures");
    let out = twip()
        .args(["reproduce", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    for fig in [
        "fig2-2", "fig2-3", "fig3-2", "fig4-1", "fig4-2", "fig4-3", "fig4-4", "fig4-5", "fig4-6",
        "fig4-7", "fig4-8", "fig4-9", "fig5-1", "fig5-2", "fig5-3", "fig6-1",
    ] {
        let file = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .find(|e| e.file_name().to_string_lossy().starts_with(fig))
            .unwrap_or_else(|| panic!("{fig} missing"));
        let svg = std::fs::read_to_string(file.path()).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{fig}");
        // Axes are labelled with units.
        assert!(
            svg.contains("(s)") || svg.contains("(rad/s)") || svg.contains("(1/s)"),
            "{fig}"
        );
    }
}

#[test]
fn every_command_and_help_help_explain_themselves() {
    let out = twip().args(["help", "--help"]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let out = twip().args(["help", "launch"]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("Usage: twip launch"),
        "{}",
        text(&out)
    );
    let out = twip().args(["help", "lunch"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("launch, simulate"));
}

#[test]
fn options_that_would_be_ignored_are_refused() {
    for args in [
        &["diagnose", "run.csv", "--seed", "3"][..],
        &["diagnose", "run.csv", "--case", "null"],
        &["diagnose", "run.csv", "--self-check"],
        &["diagnose", "--self-check", "--html", "x.html"],
    ] {
        let out = twip().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
    }
    // Options of one bench mode given to another would be ignored: refused.
    for args in [
        &["bench", "--svg", "x.svg"][..],
        &["bench", "--payloads", "64"],
        &["bench", "--spin-us", "5"],
        &["bench", "--chains-only"],
        &["bench", "--transport", "all", "--diagnosis"],
        &["bench", "--transport", "all", "--runs", "3"],
        &[
            "bench",
            "--transport",
            "all",
            "--lockstep-file",
            "launch/lockstep.toml",
        ],
    ] {
        let out = twip().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
    }
    // A missing file is bad input for bench as for every other command.
    let out = twip()
        .args(["bench", "--realtime-file", "no/such.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such.toml"));
}

/// Bad benchmark arguments are refused before anything runs, naming what is wrong.
#[test]
fn bad_bench_arguments_are_refused_before_anything_runs() {
    let dir = scratch("bench_args");
    let nowhere = dir.join("no/such/dir/out.json");
    let nowhere = nowhere.to_str().unwrap();
    for (args, says) in [
        (
            vec!["--transport", "carrier-pigeon"],
            "unknown transport `carrier-pigeon`",
        ),
        (vec!["--transport", "unix,nope"], "unknown transport `nope`"),
        (vec!["--transport", "all", "--seconds", "0"], "--seconds 0"),
        (
            vec!["--transport", "all", "--seconds", "0.1"],
            "at least 0.5 s",
        ),
        (
            vec!["--transport", "all", "--seconds", "1e9"],
            "at most 3600",
        ),
        (
            vec!["--transport", "all", "--payloads", "12"],
            "outside 64 B",
        ),
        (vec!["--transport", "all", "--payloads", "1G"], "not a size"),
        (
            vec!["--transport", "all", "--payloads", "5M"],
            "outside 64 B to 4 MiB",
        ),
        (
            vec!["--transport", "all", "--spin-us", "5000000"],
            "--spin-us",
        ),
        (
            vec!["--transport", "all", "--json", nowhere],
            "does not exist",
        ),
        (
            vec!["--transport", "all", "--svg", nowhere],
            "does not exist",
        ),
        (vec!["--seconds=-3"], "--seconds -3"),
        (vec!["--seconds", "NaN"], "--seconds NaN"),
        (vec!["--runs", "0"], "--runs 0"),
        (vec!["--json", nowhere], "does not exist"),
        (vec!["--diagnosis", "--seconds", "0"], "--seconds 0"),
    ] {
        let out = twip()
            .arg("bench")
            .args(&args)
            .env("TMPDIR", &*dir)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(says),
            "{args:?} should say {says:?}: {}",
            text(&out)
        );
        // Nothing started: no run directory, no output file.
        let left: Vec<_> = std::fs::read_dir(&*dir).unwrap().flatten().collect();
        assert!(left.is_empty(), "{args:?} left {left:?}");
    }
}

#[test]
fn simulate_without_out_never_replaces_a_log() {
    let dir = scratch("simulate_default_out");
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/identification.toml");
    let run = || {
        twip()
            .current_dir(&dir)
            .arg("simulate")
            .arg(&file)
            .args(["--duration", "0.5"])
            .output()
            .unwrap()
    };
    let out = run();
    assert!(out.status.success(), "{}", text(&out));
    std::fs::write(dir.join("run.csv"), "mine\n").unwrap();
    let out = run();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
    assert_eq!(
        std::fs::read_to_string(dir.join("run.csv")).unwrap(),
        "mine\n"
    );
}

#[test]
fn quiet_launch_prints_no_info_lines() {
    let out = twip()
        .args(["launch", "launch/lockstep.toml", "--duration", "0.2", "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("INFO"), "{err}");
    // The summary is still printed.
    assert!(String::from_utf8_lossy(&out.stdout).contains("completed"));
}

#[test]
fn every_allowed_rate_designs_or_names_the_rate_as_the_cause() {
    let dir = scratch("rates");
    let desktop = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/desktop.toml"),
    )
    .unwrap();
    let at = |hz: &str, law: &str| {
        let text: String = desktop
            .lines()
            .map(|l| {
                if l.starts_with("rate_hz =") {
                    format!("rate_hz = {hz}\n")
                } else if l.starts_with("law =") {
                    format!("law = \"{law}\"\n")
                } else if l.starts_with("params =") {
                    // The copy lives elsewhere: the built-in Appendix A parameters.
                    String::new()
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        let file = dir.join(format!("r{hz}_{law}.toml"));
        std::fs::write(&file, text).unwrap();
        twip().arg("check").arg(&file).output().unwrap()
    };
    for law in ["lqr", "pole_placement", "pid"] {
        for hz in ["3000.0", "20000.0", "100000.0"] {
            let out = at(hz, law);
            assert!(out.status.success(), "{law} at {hz} Hz: {}", text(&out));
        }
    }
    let out = at("1.0", "lqr");
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("control rate is the cause") && err.contains("designs from"),
        "{err}"
    );
}

#[test]
fn a_real_motor_output_needs_its_wiring_and_sane_limits() {
    let err = run_bad(
        "motor_nowiring",
        "[run]\nclock = \"lockstep\"\n[motor]\nimplementation = \"real\"\n",
    );
    assert!(
        err.contains("motor.hbridge") && err.contains("The motor output on a robot"),
        "{err}"
    );
    let err = run_bad(
        "motor_limit",
        "[run]\nclock = \"lockstep\"\n[motor]\nimplementation = \"real\"\n[motor.hbridge]\nsupply_v = 12.0\nvoltage_limit_v = 20.0\nslew_v_per_s = 1000.0\n[[motor.hbridge.motors]]\npwm_chip = 0\npwm_channel = 0\ndirection_value_file = \"a\"\n[[motor.hbridge.motors]]\npwm_chip = 0\npwm_channel = 1\ndirection_value_file = \"b\"\n",
    );
    assert!(
        err.contains("motor.hbridge.voltage_limit_v") && err.contains("line 7"),
        "{err}"
    );
    let err = run_bad(
        "motor_mismatch",
        "[run]\nclock = \"lockstep\"\n[motor]\nimplementation = \"mock\"\ndriver = \"pwm_sysfs\"\n",
    );
    assert!(
        err.contains("motor.driver") && err.contains("line 5"),
        "{err}"
    );
}

/// A wiring that names a PWM chip the machine does not have: the motor output refuses to
/// start, saying which chip and what to check; the launch fails, nothing is driven.
#[test]
fn a_missing_pwm_chip_stops_the_launch_with_what_to_check() {
    let dir = scratch("motor_nochip");
    let file = dir.join("hw.toml");
    std::fs::write(
        &file,
        format!(
            "[run]\nclock = \"lockstep\"\nduration_s = 1.0\n[motor]\nimplementation = \"real\"\n[motor.hbridge]\npwm_root = \"{root}\"\nsupply_v = 12.0\nvoltage_limit_v = 12.0\nslew_v_per_s = 1000.0\n[[motor.hbridge.motors]]\npwm_chip = 4\npwm_channel = 0\ndirection_value_file = \"a\"\n[[motor.hbridge.motors]]\npwm_chip = 4\npwm_channel = 1\ndirection_value_file = \"b\"\n",
            root = dir.join("no_pwm").display()
        ),
    )
    .unwrap();
    let out = twip().arg("launch").arg(&file).arg("-q").output().unwrap();
    assert!(!out.status.success(), "{}", text(&out));
    let all = text(&out);
    assert!(
        all.contains("pwmchip4") && all.contains("kernel driver"),
        "{all}"
    );
}

/// The robot (no simulator) keeps real time and reads real sensors; the emulated devices are
/// the real drivers', in lockstep, and never a kernel tree.
#[test]
fn the_robot_and_the_emulated_devices_are_refused_where_they_cannot_work() {
    let err = run_bad(
        "robot",
        "[run]\nclock = \"lockstep\"\n[plant]\nimplementation = \"real\"\n[[plant.disturbance]]\nat_s = 1.0\nduration_s = 0.1\ntorque_nm = 1.0\n",
    );
    for want in [
        "line 2, field `run.clock`",
        "field `sensor.implementation`",
        "field `plant.disturbance`",
        "push the robot by hand",
    ] {
        assert!(err.contains(want), "{want}: {err}");
    }
    let emulated = std::fs::read_to_string("launch/hardware_emulated.toml").unwrap();
    let err = run_bad(
        "emu_clock",
        &emulated.replace("clock = \"lockstep\"", "clock = \"realtime\""),
    );
    assert!(
        err.contains("field `run.clock`") && err.contains("half a write"),
        "{err}"
    );
    // The mock motor output (valid on its own, with a mock plant): the emulation needs the
    // real one.
    let err = run_bad(
        "emu_mock",
        &emulated.replace(
            "implementation = \"real\"\ndriver = \"pwm_sysfs\"",
            "implementation = \"mock\"",
        ),
    );
    assert!(
        err.contains("field `motor.driver`") && err.contains("the emulated bridges are its"),
        "{err}"
    );
    let dir = scratch("emu_sys");
    let file = dir.join("sys.toml");
    std::fs::write(
        &file,
        emulated.replace("$RUN_DIR/devices/pwm", "/sys/class/pwm"),
    )
    .unwrap();
    let out = twip().arg("launch").arg(&file).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/sys/class/pwm") && err.contains("scratch directory"),
        "{err}"
    );
}

#[test]
fn a_real_time_priority_outside_sched_fifo_s_range_is_named() {
    let err = run_bad(
        "rt_priority",
        "[run]\nclock = \"lockstep\"\n[motor.rt]\npriority = 120\n",
    );
    assert!(
        err.contains("line 4, field `motor.rt.priority`") && err.contains("1–99"),
        "{err}"
    );
}

#[test]
fn a_spin_budget_longer_than_a_period_is_named() {
    let err = run_bad(
        "rt_spin",
        "[run]\nclock = \"lockstep\"\n[plant.rt]\nspin_us = 5000\n",
    );
    assert!(
        err.contains("line 4, field `plant.rt.spin_us`") && err.contains("at most 1000 µs"),
        "{err}"
    );
    // Nor longer than a period at the launch's rate.
    let err = run_bad(
        "rt_spin_rate",
        "[run]\nclock = \"lockstep\"\nrate_hz = 2000.0\n[plant.rt]\nspin_us = 600\n",
    );
    assert!(
        err.contains("field `plant.rt.spin_us`") && err.contains("500 µs at 2000 Hz"),
        "{err}"
    );
}
