//! `twip diagnose` on real balancing robots' logs (`../shared/realdata/`, beside the
//! repository; not vendored: no licence is stated): a Pololu Balboa 32U4 and a DTU REGBOT,
//! each read with the documented `--columns` map and a parameter file a user writes from the
//! logs' READMEs (`launch/robots/`). Where the folder is absent, each test says so and passes.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use twip_diagnosis::Report;

const BALBOA_COLUMNS: &str = "t=#1*0.001,voltage=#6,tilt=#3,tilt_rate=#5,encoder_angle=#2";
const REGBOT_COLUMNS: &str = "t=#1,voltage=#8+#9*0.5,tilt=#17,tilt_rate=d(#17),encoder_angle=int(#10+#11)*16.6667,battery_voltage=#18";

/// The real log `robot/file`, or None (and a message) where `../shared/realdata` is absent.
fn real(robot: &str, file: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/realdata")
        .join(robot)
        .join(file);
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "skipped: {} is not here (the real robots' logs sit beside the repository)",
            p.display()
        );
        None
    }
}

fn diagnose(dir: &Path, log: &Path, model: &Path, columns: &str) -> (Report, String) {
    let model = model.to_str().unwrap();
    diagnose_report(dir, log, &["--model", model, "--columns", columns])
}

/// What every report of a real log must hold: no band past the log's Nyquist frequency, a
/// deadzone accepted beyond a tenth of the supply named implausible, an effect accepted at
/// a bound said so, the gap smaller after than before.
fn sound(r: &Report, md: &str) {
    let nyquist = 0.5 / r.dt_s;
    for b in &r.bands {
        assert!(
            b.band_hz[0] < b.band_hz[1] && b.band_hz[1] <= nyquist,
            "{:?}",
            r.bands
        );
    }
    for e in r.effects.iter().filter(|e| e.accepted) {
        if e.at_bound {
            assert!(
                md.contains(&format!("**At a bound**: `{}`", e.name)),
                "{md}"
            );
        }
    }
    assert!(
        r.gap_after_corrected.total < r.gap_before_corrected.total,
        "{md}"
    );
}

#[test]
fn the_balboa_log_is_diagnosed_with_its_fall_cut_and_its_files_back_emf() {
    let Some(log) = real("balboa", "balboa_lqr.txt") else {
        return;
    };
    let dir = scratch("real_balboa");
    let model = Path::new("launch/robots/balboa32u4.toml");
    let (r, md) = diagnose(&dir, &log, model, BALBOA_COLUMNS);
    sound(&r, &md);
    // The fall at the end (the tilt from −0.19 to 1.35 rad, 28 V commanded) is cut.
    let fall = r.fall.as_ref().expect("the fall at the log's end");
    assert!((fall.at_s - 66.82).abs() < 0.05, "{fall:?}");
    assert!(fall.rows_cut > 20 && fall.rows_cut < 60, "{fall:?}");
    assert_eq!(r.rows_used, 4216 - fall.rows_cut);
    assert!((r.dt_s - 0.01).abs() < 1e-4, "{}", r.dt_s);
    // With the back-EMF the file states in the nominal model, and no fall, the nominal
    // model is within 20× the noise floor (209× with back-EMF left out and a Kt = Ke file),
    // and no deadzone stands in for it.
    assert!(
        r.gap_before_corrected.total < 20.0 * r.noise_floor_total,
        "{md}"
    );
    assert!(!r.accepted.iter().any(|e| e == "deadzone"), "{md}");
    // The actuator answers late, and the log cannot say how much of it is a delay and how
    // much a lag: both in the model, said to be confounded, each interval spanning its joint
    // range (docs/real-robots.md).
    let c = r
        .confounded
        .iter()
        .find(|c| c.both_accepted)
        .unwrap_or_else(|| panic!("no confounded pair: {md}"));
    let names = [c.first.0.as_str(), c.second.0.as_str()];
    assert!(
        names.contains(&"input_delay") && names.contains(&"actuator_lag"),
        "{names:?}"
    );
    for (name, _, _, range) in [&c.first, &c.second] {
        let ci = r.effects.iter().find(|e| &e.name == name).unwrap().main().3;
        assert!(range[1] - range[0] > 0.004, "{name} {range:?}");
        assert!(
            ci[0] <= range[0] && range[1] <= ci[1],
            "{name}: {ci:?} vs {range:?}"
        );
    }
    assert!(md.contains("**Confounded**"), "{md}");
}

#[test]
fn a_torque_constant_off_by_a_gear_ratio_is_named_first() {
    let Some(log) = real("balboa", "balboa_lqr.txt") else {
        return;
    };
    let dir = scratch("real_balboa_kt");
    // The file a user writes who takes Kt = Ke at the wheel (0.3085 for 0.04839): torque per
    // volt 6.4× the README's.
    let text = std::fs::read_to_string("launch/robots/balboa32u4.toml").unwrap();
    let wrong = text.replace(
        "torque_constant_nm_a = 0.04839",
        "torque_constant_nm_a = 0.3085 ",
    );
    assert_ne!(wrong, text);
    let model = dir.join("balboa_kt.toml");
    std::fs::write(&model, wrong).unwrap();
    let (r, md) = diagnose(&dir, &log, &model, BALBOA_COLUMNS);
    sound(&r, &md);
    assert!(md.contains("**The parameter file is far off**"), "{md}");
    let kt = r
        .physical
        .iter()
        .find(|v| v.key == "motor.torque_constant_nm_a")
        .expect("the torque constant named");
    assert!(r.physical_accepted, "{md}");
    assert!(kt.fitted < 0.2 * kt.file && !kt.at_bound, "{kt:?}");
    // What the file as written made a 1.2 V deadzone is gone.
    assert!(!r.accepted.iter().any(|e| e == "deadzone"), "{md}");
}

#[test]
fn the_regbot_logs_read_by_position_with_derived_columns() {
    let dir = scratch("real_regbot");
    let model = Path::new("launch/robots/regbot.toml");
    for (file, rows) in [
        ("regbot_balance_rest.txt", 669),
        ("regbot_square_0.8ms.txt", 824),
    ] {
        let Some(log) = real("regbot", file) else {
            return;
        };
        let (r, md) = diagnose(&dir, &log, model, REGBOT_COLUMNS);
        sound(&r, &md);
        assert_eq!(r.rows_used, rows, "{file}");
        assert!((r.dt_s - 0.015).abs() < 1e-4, "{file}");
        assert!(r.fall.is_none(), "{file}");
        // A deadzone of more than a tenth of the supply is named implausible.
        for e in r
            .effects
            .iter()
            .filter(|e| e.accepted && e.name == "deadzone")
        {
            if e.parameters["width"] > 1.23 {
                assert!(md.contains("**Implausible**"), "{md}");
            }
        }
    }
}

/// Cross-run validation on the Balboa's two halves: each half's model, carried to the other
/// (`--given`), removes about as much of that half's gap as its own diagnosis does: the
/// accelerometer's height and the input delay are the robot's, not one run's quirks.
#[test]
fn the_balboa_halves_models_carry_over_to_each_other() {
    let Some(log) = real("balboa", "balboa_lqr.txt") else {
        return;
    };
    let dir = scratch("real_balboa_halves");
    let whole = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = whole.lines().collect();
    let (a, b) = lines.split_at(lines.len() / 2);
    let halves = [dir.join("first.txt"), dir.join("second.txt")];
    std::fs::write(&halves[0], a.join("\n") + "\n").unwrap();
    std::fs::write(&halves[1], b.join("\n") + "\n").unwrap();
    let model = Path::new("launch/robots/balboa32u4.toml");
    let own: Vec<Report> = halves
        .iter()
        .map(|h| diagnose(&dir, h, model, BALBOA_COLUMNS).0)
        .collect();
    for (to, from) in [(1, 0), (0, 1)] {
        let given = dir.join(format!(
            "{}.json",
            halves[from].file_stem().unwrap().to_string_lossy()
        ));
        let json = dir.join(format!("carried_{from}_{to}.json"));
        let out = twip()
            .arg("diagnose")
            .arg(&halves[to])
            .arg("--model")
            .arg(model)
            .args(["--columns", BALBOA_COLUMNS, "--given"])
            .arg(&given)
            .arg("--json")
            .arg(&json)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
        let r: Report = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let (_, c) = r.carried_over.expect("carried over");
        let o = &own[to];
        let own_removed = (o.gap_before_corrected.total - o.gap_after_corrected.total)
            / (o.gap_before_corrected.total - o.noise_floor_total);
        assert!(
            c.removed > 0.3 && c.removed > own_removed - 0.15,
            "{from} → {to}: carried {} own {own_removed}",
            c.removed
        );
    }
}

/// The turning model against the REGBOT driving its square (issue 30): the heading from the
/// two wheel speeds over the published track against the robot's own heading, and the yaw
/// lag that `launch/robots/regbot.toml` implies (its motor constants, track and estimated
/// yaw inertia) against the yaw rate, with the lag fitted on each half checked on the other.
/// The figures are in docs/real-robots.md ("Turning").
#[test]
fn the_regbot_square_turns_as_its_parameter_file_says_within_its_fitted_halves() {
    use twip_diagnosis::yaw::{YawSample, compare_yaw};
    use twip_model::dynamics::PlantModel;
    use twip_model::turning::TurningModel;
    let Some(log) = real("regbot", "regbot_square_0.8ms.txt") else {
        return;
    };
    // Whitespace columns, `%` header lines: time #1, voltages #8 #9, wheel speeds #10 #11,
    // heading #16.
    let text = std::fs::read_to_string(&log).unwrap();
    let samples: Vec<YawSample> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('%'))
        .map(|l| {
            let c: Vec<&str> = l.split_whitespace().collect();
            let f = |i: usize| c[i - 1].parse::<f64>().unwrap();
            YawSample {
                t_s: f(1),
                voltage_v: [f(8), f(9)],
                wheel_speed_m_s: [f(10), f(11)],
                heading_rad: f(16),
            }
        })
        .collect();
    let params = twip_model::Params::load(Path::new("launch/robots/regbot.toml")).unwrap();
    let geometry = params.turning.expect("the file has [turning]");
    let model = TurningModel::new(&params, &geometry, PlantModel::with_motors(&params))
        .unwrap()
        .yaw_linear()
        .unwrap();
    // The file's lag: gain 1.75 rad/s per V (back-EMF and rotor friction), 0.10 s.
    assert!((model.gain_rad_s_per_v - 1.75).abs() < 0.02, "{model:?}");
    assert!((model.time_constant_s - 0.10).abs() < 0.01, "{model:?}");
    let c = compare_yaw(&samples, model, geometry.wheel_track_m).unwrap();
    eprintln!("{c:#?}");
    assert_eq!(c.rows, 824);
    // Four quarter turns; the wheel speeds' heading within 5 % of the robot's own.
    let h = c.heading;
    assert!(h.turned_rad > 4.5 && h.turned_rad < 5.0, "{h:?}");
    assert!(h.final_error_rad.abs() < 0.05 * h.turned_rad, "{h:?}");
    // The file's lag predicts the yaw rate on both halves, far better than nothing.
    for half in 0..2 {
        assert!(
            c.model.rms_rad_s[half] < 0.75 * c.rms_yaw_rate_rad_s[half],
            "half {half}: {c:?}"
        );
    }
    // Each half's fit, carried to the other half, does no better there than the file's
    // model by more than 10 %: what is left is not a wrong gain or inertia.
    for (fit, other) in [(0, 1), (1, 0)] {
        let f = c.fitted[fit];
        assert!(
            f.rms_rad_s[other] > 0.9 * c.model.rms_rad_s[other],
            "the fit of half {fit} on half {other}: {c:?}"
        );
        // And the two halves' gains bracket the file's within ±25 %.
        assert!(
            (f.gain_rad_s_per_v / model.gain_rad_s_per_v - 1.0).abs() < 0.25,
            "{f:?}"
        );
    }
}
