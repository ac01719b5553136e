//! `twip diagnose` on truth logs from `twip simulate` whose effect is withheld from it.

mod common;

use common::*;
use std::path::Path;
use twip_diagnosis::Report;
use twip_selfcheck::balancing::{CaseResult, Generator};

fn simulate(dir: &Path, name: &str, effects: Option<&str>) -> std::path::PathBuf {
    let log = dir.join(format!("{name}.csv"));
    let mut cmd = twip();
    cmd.args(["simulate", "launch/identification.toml", "--out"])
        .arg(&log);
    if let Some(fx) = effects {
        let f = dir.join(format!("{name}.toml"));
        std::fs::write(&f, fx).unwrap();
        cmd.arg("--effects").arg(f);
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    log
}

fn diagnose(dir: &Path, log: &Path) -> Report {
    diagnose_with(dir, log, &[])
}

fn diagnose_with(dir: &Path, log: &Path, extra: &[&str]) -> Report {
    let (report, md) = diagnose_report(dir, log, extra);
    assert!(md.contains("held-out NRMSE"), "{md}");
    report
}

#[test]
fn back_emf_at_the_real_motors_size_is_found_and_closes_the_gap() {
    let dir = scratch("diag_emf");
    let null = diagnose(&dir, &simulate(&dir, "null", None));
    // The nominal model is the truth: nothing to accept, nothing unexplained.
    assert!(null.accepted.is_empty(), "{null:#?}");
    assert!(!null.unexplained, "{null:#?}");

    // ≈ 0.94 N·m·s/rad for two motors (Kt·Ke/R each): what the thesis neglected.
    let emf = diagnose(
        &dir,
        &simulate(&dir, "emf", Some("[back_emf]\ndamping = 0.94\n")),
    );
    let first = &emf.effects[0];
    assert_eq!(first.name, "back_emf", "{emf:#?}");
    assert!(first.accepted);
    assert_eq!(emf.accepted, ["back_emf"]);
    let damping = first.parameters["damping"];
    assert!(
        (damping - 0.94).abs() <= 0.1 * 0.94,
        "damping {damping} not within ±10 % of 0.94"
    );
    let [lo, hi] = first.ci95["damping"];
    assert!(lo < damping && damping < hi);
    // The interval is a real one: it holds the truth and is narrower than ±10 %.
    assert!(lo <= 0.94 && 0.94 <= hi, "truth outside [{lo}, {hi}]");
    assert!(hi - lo < 0.2 * 0.94, "interval [{lo}, {hi}]");
    // The residual tests see the missing back-EMF in the nominal model and nothing after.
    assert!(!emf.residuals_nominal.white, "{emf:#?}");
    assert!(emf.residuals.white, "{emf:#?}");
    assert!(emf.residuals.independent_of_input, "{emf:#?}");
    assert!(emf.residuals.ljung_box < emf.residuals.ljung_box_99);
    assert!(emf.residuals_nominal.ljung_box > emf.residuals_nominal.ljung_box_99);
    // The held-out gap in excess of the null case's shrinks by at least 80 %.
    let floor = null.gap_before.total;
    let before = emf.gap_before.total - floor;
    let after = emf.gap_after.total - floor;
    assert!(before > 0.1, "the effect must open a gap: {before}");
    assert!(after <= 0.2 * before, "excess gap {before} → {after}");
    assert!(!emf.unexplained);
    assert_eq!(first.rank, 1);
    // Every candidate of the library was fitted and ranked once, and each result is whole:
    // a fitted value inside its interval, a finite gain; only back-EMF significant enough
    // to be accepted.
    let mut names: Vec<&str> = emf.effects.iter().map(|e| e.name.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "accel_mount_height",
            "actuator_lag",
            "back_emf",
            "backlash",
            "body_mass",
            "com_distance",
            "coulomb_friction",
            "deadzone",
            "gyro_bias",
            "gyro_scale",
            "input_delay",
            "tilt_offset",
            "viscous_friction",
            "voltage_gain"
        ]
    );
    let mut ranks: Vec<usize> = emf.effects.iter().map(|e| e.rank).collect();
    ranks.sort();
    assert_eq!(ranks, (1..=emf.effects.len()).collect::<Vec<_>>());
    for e in &emf.effects {
        let (p, v, _, [lo, hi]) = e.main();
        assert!(
            v.is_finite() && lo <= v && v <= hi,
            "{}: {p} {v} [{lo}, {hi}]",
            e.name
        );
        assert!(e.heldout_gain.is_finite(), "{e:#?}");
        assert_eq!(e.accepted, e.name == "back_emf", "{e:#?}");
    }
}

#[test]
fn bad_logs_are_named_by_row_and_column_and_usable_rows_kept() {
    let dir = scratch("diag_bad");
    let log = simulate(&dir, "base", None);
    let text_in = std::fs::read_to_string(&log).unwrap();
    // A missing required column: an error naming it.
    let cut: String = text_in
        .lines()
        .map(|l| {
            l.rsplit_once(',')
                .unwrap()
                .0
                .rsplit_once(',')
                .unwrap()
                .0
                .to_string()
                + "\n"
        })
        .collect();
    let f = dir.join("nocol.csv");
    std::fs::write(&f, cut).unwrap();
    let out = twip().arg("diagnose").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`encoder_angle`") && err.contains("nocol.csv"),
        "{err}"
    );
    // NaN cells and a truncated last line: dropped, reported, the rest diagnosed.
    let mut lines: Vec<String> = text_in.lines().map(str::to_string).collect();
    let parts: Vec<&str> = lines[500].split(',').collect();
    lines[500] = format!("{},{},nan,{}", parts[0], parts[1], parts[3..].join(","));
    let mut damaged = lines.join("\n");
    damaged.push_str("\n19.999,0.1,0.0");
    let f = dir.join("damaged.csv");
    std::fs::write(&f, damaged).unwrap();
    let r = diagnose(&dir, &f);
    assert_eq!(r.rows_dropped, 2, "{:#?}", r.dropped);
    let dropped = r.dropped.join("\n");
    assert!(
        dropped.contains("line 501") && dropped.contains("`tilt`"),
        "{dropped}"
    );
    assert!(dropped.contains("truncated last line"), "{dropped}");
    // Too short to identify anything.
    let short: String = text_in
        .lines()
        .take(300)
        .map(|l| format!("{l}\n"))
        .collect();
    let f = dir.join("short.csv");
    std::fs::write(&f, short).unwrap();
    let out = twip().arg("diagnose").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("too short"),
        "{}",
        text(&out)
    );
    // A row missing every 0.2 s: filled in (the command held), and the log diagnosed.
    let holey = |gap: usize| -> String {
        text_in
            .lines()
            .enumerate()
            .filter(|(k, _)| *k == 0 || k % 200 >= gap)
            .map(|(_, l)| format!("{l}\n"))
            .collect()
    };
    let f = dir.join("holey1.csv");
    std::fs::write(&f, holey(1)).unwrap();
    let r = diagnose(&dir, &f);
    assert_eq!(
        r.time_base.as_ref().map(|b| b.filled_rows),
        Some(99),
        "{r:#?}"
    );
    // Long enough, but 10 rows missing every 0.2 s (more than a few rows: a gap): no
    // prediction window fits between two gaps. The error says so rather than calling a
    // 20 s log short.
    let f = dir.join("holey.csv");
    std::fs::write(&f, holey(10)).unwrap();
    let out = twip().arg("diagnose").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("gaps in time") && !err.contains("too short") && !err.contains("  "),
        "{err}"
    );
    // A stuck encoder: every row's encoder_angle the same. Named, not diagnosed.
    let stuck: String = text_in
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k == 0 {
                format!("{l}\n")
            } else {
                let mut cells: Vec<&str> = l.split(',').collect();
                cells[4] = "0.25";
                format!("{}\n", cells.join(","))
            }
        })
        .collect();
    let f = dir.join("stuck.csv");
    std::fs::write(&f, stuck).unwrap();
    let out = twip().arg("diagnose").arg(&f).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("`encoder_angle` is constant"), "{err}");
}

#[test]
fn self_check_cases_pass_on_withheld_effects() {
    let dir = scratch("selfcheck");
    let json = dir.join("selfcheck.json");
    let out = twip()
        .args(["diagnose", "--self-check", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    // Exit 1 if any case fails; the table and the JSON are written either way, so a
    // failure below names the case.
    assert!(
        matches!(out.status.code(), Some(0) | Some(1)),
        "{}",
        text(&out)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| case | truth |"), "{table}");
    let results: Vec<CaseResult> =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    // Both generators, every case, in order.
    for generator in Generator::ALL {
        let cases: Vec<&str> = results
            .iter()
            .filter(|r| r.generator == generator)
            .map(|r| r.case.as_str())
            .collect();
        assert_eq!(cases, twip_selfcheck::balancing::cases(), "{generator:?}");
    }
    // Every truth log has pushes, and the diagnosis finds nearly all of them: not those
    // within 0.5 s of a log's end, nor, on seed 1, those under the independent gear gap's
    // rattle.
    let pushes: usize = results.iter().map(|r| r.pushes).sum();
    let found: usize = results.iter().map(|r| r.disturbances_found).sum();
    assert!(
        found as f64 >= 0.9 * pushes as f64 && found <= pushes + results.len() / 4,
        "{found} disturbances found for {pushes} pushes"
    );
    for r in &results {
        assert!(r.pushes > 0, "{}: no pushes", r.case);
        assert!(
            r.disturbances_found > 0 || r.case == "backlash",
            "{:?} {}: no disturbance found",
            r.generator,
            r.case
        );
        if KNOWN_SHORTFALLS.contains(&(r.generator, r.case.as_str())) {
            // Named, accepted and sized; what fails is the share of the gap it closes
            // (docs/diagnosis.md, "The self-check").
            let (effect, _, _) = &r.truth[0];
            assert_eq!(r.accepted.first(), Some(effect), "{}: {}", r.case, r.why);
            assert!(
                r.identified.iter().all(|(_, _, err)| err.abs() < 0.15),
                "{}: {}",
                r.case,
                r.why
            );
            assert!(
                !r.pass,
                "{:?} {} passes now: take it off KNOWN_SHORTFALLS",
                r.generator, r.case
            );
        } else {
            assert!(r.pass, "{:?} {}: {}", r.generator, r.case, r.why);
        }
        // A battery that sags and a gearbox that warms are drifts (of the effect the case
        // names), and nothing else drifts (a constant supply gain included).
        let drifting: Vec<&str> = r.case.strip_suffix("_drift").into_iter().collect();
        assert_eq!(r.drifting, drifting, "{:?} {}", r.generator, r.case);
    }
}

/// Cases of seed 1 that do not yet meet every target of the self-check (listed in the
/// docs/diagnosis.md): a case that starts passing should leave this list. None since the backlash
/// cases' rotor start is corrected in the assessment and their contact found by a simplex.
const KNOWN_SHORTFALLS: [(Generator, &str); 0] = [];

/// A lag with a delay whose joint fit first lands further along their ridge, beside a supply
/// gain that stood in for the lag fitted alone (seed 1's simulator log of the self-check: 6.0
/// ms with 10.6 ms read 3.2 ms with 14.1 ms and a gain of 1.034): the gain is dropped once
/// the pair is in, and both are sized within the self-check's 10 %.
#[test]
fn a_stand_in_beside_a_delay_and_a_lag_is_dropped_and_both_are_sized() {
    let dir = scratch("diag_ridge");
    let json = dir.join("case.json");
    let out = twip()
        .args(["diagnose", "--self-check", "--seed", "1"])
        .args([
            "--case",
            "actuator_lag+input_delay",
            "--generator",
            "simulator",
        ])
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        matches!(out.status.code(), Some(0) | Some(1)),
        "{}",
        text(&out)
    );
    let results: Vec<CaseResult> =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let [r] = results.as_slice() else {
        panic!("one case: {results:?}");
    };
    assert_eq!(r.accepted, ["actuator_lag", "input_delay"], "{}", r.why);
    assert!(r.pass, "{}", r.why);
}

/// A delay of 12 ms with a lag of 4 ms: forward selection takes the delay alone (13.4 ms), and
/// the pair's joint fit with its steps along the ridge they share splits them: both named,
/// each within 15 % and inside its 95 % interval (which spans the profile's points the
/// held-out blocks do not reject). Before the ridge steps this log read 13.4 ms and 2.4 ms,
/// said to be confounded.
#[test]
fn a_delay_and_a_lag_are_split_along_their_ridge_with_intervals_that_hold_them() {
    let dir = scratch("diag_confound");
    let log = simulate(
        &dir,
        "delay_lag",
        Some("[input_delay]\ndelay = 0.012\n[actuator_lag]\ntime_constant = 0.004\n"),
    );
    let (r, md) = diagnose_report(&dir, &log, &[]);
    for (name, truth) in [("input_delay", 0.012), ("actuator_lag", 0.004)] {
        let e = r
            .effects
            .iter()
            .find(|e| e.name == name && e.accepted)
            .unwrap_or_else(|| panic!("{name} not accepted: {md}"));
        let (_, value, _, ci) = e.main();
        assert!((value / truth - 1.0).abs() < 0.15, "{name} {value}: {md}");
        assert!(ci[0] <= truth && truth <= ci[1], "{name} {ci:?}: {md}");
    }
}

/// A gear gap whose rotors are a quarter of the inertia the backlash candidate assumes: the
/// log fixes the width times the rotors' inertia, so without the parameter file's value the
/// width comes out a quarter (and the report says what it rests on); with it, the width.
#[test]
fn a_gear_gaps_width_is_found_with_the_rotor_inertia_the_parameter_file_states() {
    let dir = scratch("diag_rotor");
    let log = simulate(
        &dir,
        "light_rotor",
        Some("[backlash]\nwidth = 0.03\nrotor_inertia_kgm2 = 0.005\n"),
    );
    let width = |r: &Report, md: &str| {
        let e = r
            .effects
            .iter()
            .find(|e| e.name == "backlash" && e.accepted)
            .unwrap_or_else(|| panic!("backlash not accepted: {md}"));
        e.main().1
    };
    let (r, md) = diagnose_report(&dir, &log, &[]);
    let assumed = width(&r, &md);
    assert!((assumed / 0.0075 - 1.0).abs() < 0.1, "{assumed}: {md}");
    assert!(
        md.contains("states no `[motor] reflected_rotor_inertia_kgm2`"),
        "{md}"
    );
    let params = std::fs::read_to_string("launch/params/thesis.toml").unwrap();
    let stated = params.replacen(
        "[motor]\n",
        "[motor]\nreflected_rotor_inertia_kgm2 = 0.005\n",
        1,
    );
    assert_ne!(stated, params, "no [motor] section in thesis.toml");
    let file = dir.join("stated.toml");
    std::fs::write(&file, stated).unwrap();
    let (r, md) = diagnose_report(&dir, &log, &["--model", file.to_str().unwrap()]);
    let found = width(&r, &md);
    assert!((found / 0.03 - 1.0).abs() < 0.1, "{found}: {md}");
    assert!(md.contains("With the parameter file's 0.005 kg·m²"), "{md}");
}

/// A log long enough whose windows are mostly left out as disturbances (a stiff gear gap's
/// impacts, half the log) is refused saying so, not as "too short".
#[test]
fn a_log_left_with_too_few_windows_by_its_disturbances_says_so() {
    let dir = scratch("diag_disturbed");
    let log = simulate(
        &dir,
        "stiff_gap",
        Some(
            "[backlash]\nwidth = 0.03\ncontact_stiffness_nm_rad = 20000\ncontact_damping_nms = 20\n",
        ),
    );
    let out = twip().arg("diagnose").arg(&log).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}", text(&out));
    assert!(err.contains("disturbances found"), "{err}");
    assert!(err.contains("--keep-disturbances"), "{err}");
    assert!(!err.contains("too short"), "{err}");
}

#[test]
fn a_sagging_battery_is_reported_as_a_drift_with_its_plot() {
    let dir = scratch("diag_drift");
    // A supply that sags from full by 0.8 % a second: 16 % over the 20 s log.
    let log = simulate(
        &dir,
        "sag",
        Some("[voltage_gain]\ngain = 1.0\ndrift_per_s = -0.008\n"),
    );
    let html = dir.join("sag.html");
    let (r, md) = diagnose_report(&dir, &log, &["--html", html.to_str().unwrap()]);
    let d = r
        .drift
        .iter()
        .find(|d| d.accepted)
        .unwrap_or_else(|| panic!("no drift accepted: {md}"));
    assert_eq!(
        (d.name.as_str(), d.parameter.as_str()),
        ("voltage_gain", "gain")
    );
    for t in d.span_s {
        let truth = 1.0 - 0.008 * t;
        assert!((d.value_at(t) - truth).abs() < 0.02, "{t} s: {md}");
    }
    assert!(
        d.slope_ci95[0] < -0.008 && -0.008 < d.slope_ci95[1],
        "{:?}",
        d.slope_ci95
    );
    assert!(d.heldout_drifting < d.heldout_constant, "{md}");
    assert!(md.contains("**Drift**: `voltage_gain.gain` drifts"), "{md}");
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("Drift: <code>voltage_gain.gain</code> over the run"));
    assert!(page.contains("per block") && page.contains("trend"));
}

#[test]
fn a_truth_log_that_falls_fails_its_case_and_the_self_check_goes_on() {
    // Seed 5's back-EMF + Coulomb sizes and pushes topple the simulated robot at 16.35 s:
    // that case is failed with the reason (it stopped the whole self-check before), exit 1.
    // (17.17 s without the pick-up check: chasing its fall upright, the robot raced its
    // wheels under a still body, and the check cut them 0.8 s before the fall came.)
    let dir = scratch("selfcheck_fell");
    let json = dir.join("fell.json");
    let out = twip()
        .args([
            "diagnose",
            "--self-check",
            "--seed",
            "5",
            "--generator",
            "simulator",
        ])
        .args(["--case", "back_emf+coulomb_friction", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let results: Vec<CaseResult> =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(results.len(), 1);
    let r = &results[0];
    assert!(!r.pass && r.why.contains("fell at 16.35 s"), "{}", r.why);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("not judged"),
        "{}",
        text(&out)
    );
}

#[test]
fn a_gearbox_that_warms_is_reported_as_a_drifting_friction() {
    let dir = scratch("diag_friction_drift");
    // Dry friction falling from 0.16 to 0.08 N·m over the 20 s log.
    let log = simulate(
        &dir,
        "warm",
        Some("[coulomb_friction]\ntorque = 0.16\ndrift_per_s = -0.004\n"),
    );
    let (r, md) = diagnose_report(&dir, &log, &[]);
    let d = r
        .drift
        .iter()
        .find(|d| d.accepted)
        .unwrap_or_else(|| panic!("no drift accepted: {md}"));
    assert_eq!(
        (d.name.as_str(), d.parameter.as_str()),
        ("coulomb_friction", "torque")
    );
    assert!(
        d.slope_ci95[0] < -0.004 && -0.004 < d.slope_ci95[1],
        "{:?}",
        d.slope_ci95
    );
    let middle = 0.5 * (d.span_s[0] + d.span_s[1]);
    assert!(
        (d.value_at(middle) - (0.16 - 0.004 * middle)).abs() < 0.01,
        "{md}"
    );
    // Only one drift is modelled, and the others the friction's leaks into are not taken.
    assert_eq!(r.drift.iter().filter(|d| d.accepted).count(), 1, "{md}");
}

#[test]
fn html_report_is_one_self_contained_file_with_figures() {
    let dir = scratch("diag_html");
    let log = simulate(&dir, "emf", Some("[back_emf]\ndamping = 0.94\n"));
    let html = dir.join("report.html");
    let out = twip()
        .arg("diagnose")
        .arg(&log)
        .arg("--html")
        .arg(&html)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.starts_with("<!DOCTYPE html>"));
    // Ranking, worst windows (3), residual over time, spectrum, residual vs speed.
    assert!(
        page.matches("<svg").count() >= 7,
        "{} figures",
        page.matches("<svg").count()
    );
    for part in [
        "Ranking",
        "Worst windows",
        "Residual over time",
        "spectrum",
        "wheel-relative speed",
        "back_emf",
        "Is what remains noise?",
        "Ljung–Box",
    ] {
        assert!(page.contains(part), "missing {part}");
    }
    assert!(
        !page.contains("<script") && !page.contains("src=\"http") && !page.contains("href=\"http")
    );
}

#[test]
fn gaps_in_a_log_are_no_gap_in_the_model_and_ke_zero_still_bounds_the_back_emf() {
    let dir = scratch("diag_edge");
    // The nominal truth with 20 rows dropped every 700: segments of 680 rows re-initialise
    // worse near their ends, which must not read as an unexplained gap.
    let null = simulate(&dir, "null", None);
    let text = std::fs::read_to_string(&null).unwrap();
    let mut lines = text.lines();
    let mut gapped = String::from(lines.next().unwrap());
    gapped.push('\n');
    for (k, l) in lines.enumerate() {
        if k % 700 < 680 {
            gapped.push_str(l);
            gapped.push('\n');
        }
    }
    let gapped_log = dir.join("gapped.csv");
    std::fs::write(&gapped_log, gapped).unwrap();
    let r = diagnose(&dir, &gapped_log);
    assert!(!r.unexplained, "{}", r.unexplained_reason);
    assert!(r.accepted.is_empty(), "{:?}", r.accepted);

    // The encoder stuck, with one jump halfway: a gap in one signal that the average over
    // the three (dominated by the accelerometer's noise) would hide.
    let rows: Vec<&str> = text.lines().collect();
    let mut stuck = format!("{}\n", rows[0]);
    for (k, l) in rows[1..].iter().enumerate() {
        let mut cells: Vec<String> = l.split(',').map(String::from).collect();
        cells[4] = if k < rows.len() / 2 { "0.0" } else { "0.3" }.into();
        stuck.push_str(&cells.join(","));
        stuck.push('\n');
    }
    let stuck_log = dir.join("stuck.csv");
    std::fs::write(&stuck_log, stuck).unwrap();
    let r = diagnose(&dir, &stuck_log);
    assert!(r.unexplained, "{}", r.unexplained_reason);
    let why = &r.unexplained_reason;
    assert!(why.contains("encoder_angle"), "{why}");

    // A parameter file that writes "no back-EMF" as Ke = 0: the back-EMF candidate is still
    // bounded by the motors' Kt (Ke = Kt in SI) and found.
    let params = std::fs::read_to_string("launch/params/thesis.toml").unwrap();
    let no_ke = params.replace("back_emf_constant_vs = 1.483", "back_emf_constant_vs = 0.0");
    assert_ne!(params, no_ke, "the parameter file changed its Ke line");
    let model = dir.join("no_ke.toml");
    std::fs::write(&model, no_ke).unwrap();
    let emf = simulate(&dir, "emf", Some("[back_emf]\ndamping = 0.94\n"));
    let r = diagnose_with(&dir, &emf, &["--model", model.to_str().unwrap()]);
    assert_eq!(r.accepted, ["back_emf"], "{:?}", r.accepted);
    let d = r.effects[0].parameters["damping"];
    assert!((d - 0.94).abs() < 0.094, "{d}");
}

/// A 12 s log of the independent generator (its own physics, controller, set-point motion,
/// pushes) with `truth`, diagnosed with the default parameter file, as a user would.
fn independent(truth: twip_truthgen::Truth, seed: u64) -> (twip_truthgen::Generated, Report) {
    let p = twip_model::Params::thesis();
    let g = twip_truthgen::generate(
        &p,
        &truth,
        &twip_truthgen::Run {
            duration_s: 12.0,
            seed,
            pushes: true,
        },
    );
    assert_eq!(g.log.rows.len(), 12_000, "the generated robot fell");
    let r = twip_diagnosis::diagnose(
        &g.log,
        &p,
        &twip_diagnosis::Options::default(),
        &mut |_, _, _| {},
    )
    .unwrap();
    (g, r)
}

#[test]
fn on_independent_data_pushes_are_found_and_the_null_log_accepts_nothing() {
    let (g, r) = independent(twip_truthgen::Truth::default(), 4);
    assert!(!g.pushes.is_empty());
    // Every push is found (a disturbance overlaps it), with its sign.
    for push in &g.pushes {
        let found = r.disturbances.iter().find(|d| {
            d.start_s < push.at_s + push.duration_s && push.at_s < d.start_s + d.duration_s
        });
        let d = found.unwrap_or_else(|| panic!("{push:?} not found in {:#?}", r.disturbances));
        assert_eq!(
            d.peak_torque_nm.signum(),
            push.peak_force_n.signum(),
            "{d:?}"
        );
    }
    assert!(
        r.disturbances.len() <= g.pushes.len() + 1,
        "{:#?}",
        r.disturbances
    );
    assert!(r.accepted.is_empty(), "{:?}", r.accepted);
    let md = twip_diagnosis::markdown(&r);
    assert!(md.contains("a disturbance at"), "{md}");
}

#[test]
fn on_independent_data_a_withheld_effect_is_named_first_and_sized() {
    // Back-EMF through the motor's current (not a damping term), an exact transport delay,
    // Stribeck friction: each in the generator's own form, among pushes.
    let cases = [
        (
            twip_truthgen::Truth {
                back_emf: 0.94,
                ..Default::default()
            },
            "back_emf",
            "damping",
            0.94,
        ),
        (
            twip_truthgen::Truth {
                delay: 0.008,
                ..Default::default()
            },
            "input_delay",
            "delay",
            0.008,
        ),
        (
            twip_truthgen::Truth {
                coulomb: 0.12,
                ..Default::default()
            },
            "coulomb_friction",
            "torque",
            0.12,
        ),
    ];
    for (truth, name, parameter, size) in cases {
        let (_, r) = independent(truth, 2);
        let first = &r.effects[0];
        assert!(
            first.name == name && first.accepted,
            "{name}: first is {} (accepted {:?})",
            first.name,
            r.accepted
        );
        let got = first.parameters[parameter];
        assert!((got / size - 1.0).abs() < 0.1, "{name}: {got} vs {size}");
    }
}

/// The real data: the EMPS benchmark's estimation log (tests/data/README.md), read through a
/// column map as another logger would name its columns, diagnosed as a drive. Its published
/// reference model: viscous friction 203.5 N·s/m, Coulomb friction 20.39 N, offset −3.16 N.
#[test]
fn the_emps_benchmark_drive_is_diagnosed_as_its_reference_model() {
    let dir = scratch("diag_emps");
    let original = std::fs::read_to_string("tests/data/emps_estimation.csv").unwrap();
    let renamed = original.replacen("t,voltage,position,reference", "time;u;qm_mm;ref", 1);
    // Semicolons and millimetres, as a spreadsheet export might have them.
    let mut csv = String::new();
    for (k, line) in renamed.lines().enumerate() {
        if k == 0 {
            csv.push_str(line);
        } else {
            let c: Vec<&str> = line.split(',').collect();
            let mm = c[2].parse::<f64>().unwrap() * 1e3;
            csv.push_str(&format!("{};{};{mm};{}", c[0], c[1], c[3]));
        }
        csv.push('\n');
    }
    let log = dir.join("emps_mm.csv");
    std::fs::write(&log, csv).unwrap();
    let json = dir.join("emps.json");
    let html = dir.join("emps.html");
    let out = twip()
        .arg("diagnose")
        .arg(&log)
        .args(["--model", "launch/drives/emps.toml"])
        .args([
            "--columns",
            "t=time,voltage=u,position=qm_mm*0.001,reference=ref",
        ])
        .arg("--json")
        .arg(&json)
        .arg("--html")
        .arg(&html)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let md = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(md.contains("position = `qm_mm` × 0.001"), "{md}");
    let r: twip_diagnosis::drive::DriveReport =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let mut accepted = r.accepted.clone();
    accepted.sort();
    assert_eq!(
        accepted,
        ["coulomb_friction", "force_offset", "viscous_friction"],
        "{md}"
    );
    let value = |n: &str| r.effects.iter().find(|e| e.name == n).unwrap().value;
    assert!(
        (value("viscous_friction") / 203.5 - 1.0).abs() < 0.05,
        "{md}"
    );
    assert!(
        (value("coulomb_friction") / 20.39 - 1.0).abs() < 0.05,
        "{md}"
    );
    assert!((value("force_offset") + 3.16).abs() < 0.5, "{md}");
    assert!(r.rms_after < 0.1 * r.rms_nominal, "{md}");
    assert!(r.parameter_file.is_empty(), "{md}");
    // The HTML report: one self-contained page with the tables and figures (losses against
    // velocity, error over time, three worst windows), in millimetres' stead metres.
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.starts_with("<!DOCTYPE html>"));
    assert_eq!(page.matches("<svg").count(), 5, "figures");
    for part in [
        "Ranking",
        "Losses against velocity",
        "Held-out error over time",
        "Worst windows",
        "One half predicts the other",
        "static_friction",
        "velocity (m/s)",
    ] {
        assert!(page.contains(part), "missing {part}");
    }
    assert!(!page.contains("<script") && !page.contains("src=\"http"));
}

#[test]
fn a_drive_log_with_a_wrong_column_map_names_the_column_it_wanted() {
    let out = twip()
        .arg("diagnose")
        .arg("tests/data/emps_estimation.csv")
        .args([
            "--model",
            "launch/drives/emps.toml",
            "--columns",
            "position=pos",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("emps_estimation.csv") && err.contains("`pos`") && err.contains("found"),
        "{err}"
    );
    // A drive log's column map without a drive parameter file is refused, saying why.
    let out = twip()
        .arg("diagnose")
        .arg("tests/data/emps_estimation.csv")
        .args(["--columns", "position=pos"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("drive parameter file"));
}

/// The drive diagnosis's self-check, seed 1: every case of the drive library withheld from
/// truth logs of twip-truthgen's independent drive, and of the simulator's robot on a stand,
/// passes (named, nothing else accepted, sized within 10 %, the held-out error above the
/// noise reduced by 80 %).
#[test]
fn drive_self_check_cases_pass_on_withheld_effects() {
    let dir = scratch("diag_drive_selfcheck");
    let json = dir.join("drive.json");
    let out = twip()
        .args(["diagnose", "--self-check", "--drive-cases", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{}", text(&out));
    let results: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cases =
        twip_selfcheck::drive::DRIVE_CASES.len() + twip_selfcheck::drive::WHEELS_UP_CASES.len();
    assert_eq!(results.len(), cases);
    for r in &results {
        assert_eq!(r["pass"], true, "{table}");
    }
    assert!(
        table.contains(&format!("{cases} passed, 0 failed")),
        "{table}"
    );
    // Both generators, and the simulator's wheels found their motors' back-EMF as a damping.
    let motors = results
        .iter()
        .find(|r| r["generator"] == "simulator" && r["case"] == "motors")
        .unwrap();
    assert_eq!(motors["accepted"][0], "viscous_friction", "{table}");
}

/// The drive's findings feed the balancing diagnosis: the robot with back-EMF and a deadzone,
/// characterised on a stand (launch/wheels_up.toml), then balancing. Started from the drive
/// report, the balancing log has nothing left to explain; without it, the same log is
/// explained by other effects (measured: Coulomb friction, a smaller back-EMF and a gyro
/// scale), so the check is that the known effects take their place.
#[test]
fn a_drive_report_starts_the_balancing_diagnosis_from_what_the_drive_showed() {
    let dir = scratch("diag_drive_feed");
    let fx = dir.join("robot.toml");
    std::fs::write(&fx, "[back_emf]\ndamping = 0.94\n[deadzone]\nwidth = 0.4\n").unwrap();
    let wheels = dir.join("wheels.csv");
    let out = twip()
        .args(["simulate", "launch/wheels_up.toml", "--effects"])
        .arg(&fx)
        .arg("--out")
        .arg(&wheels)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let drive_json = dir.join("drive.json");
    let out = twip()
        .arg("diagnose")
        .arg(&wheels)
        .args([
            "--model",
            "launch/drives/thesis_wheels.toml",
            "--columns",
            "position=encoder_angle",
            "--json",
        ])
        .arg(&drive_json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let balance = simulate(
        &dir,
        "balance",
        Some("[back_emf]\ndamping = 0.94\n[deadzone]\nwidth = 0.4\n"),
    );
    let drive_arg = drive_json.to_string_lossy().to_string();
    let r = diagnose_with(&dir, &balance, &["--drive", &drive_arg]);
    let known = |n: &str| {
        r.known
            .iter()
            .find(|(e, _, _)| e == n)
            .map(|k| k.2)
            .unwrap_or(f64::NAN)
    };
    // Back-EMF: the drive's damping less the file's bearing.
    assert!(
        (known("back_emf") / 0.94 - 1.0).abs() < 0.02,
        "{:?}",
        r.known
    );
    assert!(
        (known("deadzone") / 0.4 - 1.0).abs() < 0.02,
        "{:?}",
        r.known
    );
    assert!(r.accepted.is_empty(), "{:?}", r.accepted);
    assert!(!r.unexplained, "{}", r.unexplained_reason);
    // Without the drive report, the same log's diagnosis names something.
    let alone = diagnose(&dir, &balance);
    assert!(!alone.accepted.is_empty());
    // A report of another kind is refused with what it expected.
    let out = twip()
        .arg("diagnose")
        .arg(&balance)
        .arg("--drive")
        .arg(&wheels)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not a drive report"),
        "{}",
        text(&out)
    );
}

/// A real logger's time base: stamps taken up to ±0.3 ms off a 1 kHz loop's samples, and 5 %
/// of the rows lost at random. Both were refused as hundreds of "gaps in time"; read on the
/// period's grid, with the missing rows filled (the command held), the back-EMF is found as
/// on the clean log, and the report says what it did.
#[test]
fn a_log_whose_stamps_jitter_and_rows_go_missing_is_read_on_its_grid() {
    let dir = scratch("diag_timebase");
    let emf = simulate(&dir, "emf", Some("[back_emf]\ndamping = 0.94\n"));
    let text = std::fs::read_to_string(&emf).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    // splitmix64: independent, reproducible draws in [0, 1).
    let draw = |k: u64| {
        let mut z = k.wrapping_add(1).wrapping_mul(0x9E3779B97F4A7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    for (k, l) in lines.enumerate() {
        if draw(2 * k as u64) < 0.05 {
            continue;
        }
        let (t, rest) = l.split_once(',').unwrap();
        let t: f64 = t.parse().unwrap();
        let jitter = 3e-4 * (2.0 * draw(2 * k as u64 + 1) - 1.0);
        out.push_str(&format!("{},{rest}\n", t + jitter));
    }
    let log = dir.join("jittered.csv");
    std::fs::write(&log, out).unwrap();
    let r = diagnose(&dir, &log);
    let base = r.time_base.as_ref().expect("the time base read");
    assert!(
        base.jitter_rms_s > 1e-4 && base.jitter_max_s < 4e-4,
        "{base:?}"
    );
    let share = base.filled_rows as f64 / (base.rows + base.filled_rows) as f64;
    assert!((share - 0.05).abs() < 0.01, "{base:?}");
    assert_eq!(r.accepted, ["back_emf"], "{:?}", r.accepted);
    let d = r.effects[0].parameters["damping"];
    assert!((d - 0.94).abs() < 0.03, "{d}");
}
