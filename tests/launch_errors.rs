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
    assert!(
        err.contains("line 4") && err.contains("sensor.implementation"),
        "{err}"
    );
    assert!(err.contains("hardware drivers"), "{err}");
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
