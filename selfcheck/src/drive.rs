//! `twip diagnose --self-check --drive-cases`: the drive diagnosis checked on truth logs of an
//! independently written drive (`twip_truthgen::drive`: its own integrator, smooth friction,
//! exact delay, its own PD loop and moves), with each effect of the drive library withheld at
//! a random realistic size (seeded), Coulomb friction with the offset, the EMPS-like triple
//! (viscous and Coulomb friction with an offset), Coulomb friction with a static part (the
//! generator's smooth Stribeck curve; the truth is its peak over the Coulomb level), none,
//! and the parameter file's inertia or gain off. The drive is the EMPS benchmark's (`launch/drives/emps.toml`). Then the same on
//! the project's simulator: the robot's wheels on a stand (`launch/wheels_up.toml`), with the
//! simulator's own effects.

use serde::Serialize;
use twip_diagnosis::drive::{DriveOptions, DriveReport, diagnose_drive};
use twip_model::drive::DriveParams;
use twip_model::effects::{self, Effects};
use twip_model::rng::Rng;
use twip_truthgen::drive::{DriveRun, DriveTruth, generate_drive};

/// The drive the truth logs are made of: the EMPS benchmark's file.
pub const DRIVE_FILE: &str = include_str!("../../launch/drives/emps.toml");

pub const DRIVE_CASES: [&str; 11] = [
    "null",
    "viscous_friction",
    "coulomb_friction+force_offset",
    "viscous_friction+coulomb_friction+force_offset",
    "deadzone",
    "input_delay",
    "actuator_lag",
    "gain",
    "inertia",
    "viscous_friction+input_delay",
    "coulomb_friction+static_friction",
];

/// The robot's wheels on a stand in the project's simulator (`launch/wheels_up.toml`, the
/// parameter file `launch/drives/thesis_wheels.toml`): the motors' back-EMF is always there
/// (a viscous damping of count·Kt·Ke/R plus the bearing's), and each case adds an effect of
/// the simulator's own library in its own form (Karnopp's stick–slip, the actuator chain's
/// delay in whole control periods).
pub const WHEELS_UP_CASES: [&str; 7] = [
    "motors",
    "viscous_friction",
    "coulomb_friction",
    "deadzone",
    "input_delay",
    "actuator_lag",
    "voltage_gain",
];

/// The wheels' drive file, for the simulator's cases.
pub const WHEELS_FILE: &str = include_str!("../../launch/drives/thesis_wheels.toml");

/// Which generator made a drive case's log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriveGenerator {
    /// twip-truthgen's drive (the EMPS drive's file).
    Independent,
    /// The project's simulator, the robot on a stand.
    Simulator,
}

/// The simulator's effects of a wheels-up case, and what the drive diagnosis should find.
fn wheels_up_truth(case: &str, rng: &mut Rng) -> (Effects, Vec<(String, f64)>) {
    let p = twip_model::Params::thesis();
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    // Sizes a drive characterisation of this robot can see: its encoder has 1000 lines read
    // without ×4 decoding (6.3 mrad, 1.8 mrad of quantisation noise), and its wheels' inertia
    // is large (0.32 kg·m²). Below 0.1 N·m of Coulomb friction or a 6 ms delay, a 20 s log
    // shows nothing significant (measured: 0.064 and 0.074 N·m, 4 ms were not found).
    let (viscous, coulomb, deadzone) = (u(0.05, 0.2), u(0.1, 0.3), u(0.3, 1.0));
    let delay = (u(0.006, 0.015) * 1000.0).round() / 1000.0;
    let (lag, gain) = (
        u(0.01, 0.05),
        if u(0.0, 1.0) < 0.5 {
            u(0.85, 0.92)
        } else {
            u(1.08, 1.15)
        },
    );
    let motors = twip_diagnosis::motor_back_emf(&p) + p.body.bearing_damping_nms;
    let mut e = Effects::default();
    let mut named = vec![("viscous_friction".to_string(), motors)];
    match case {
        "viscous_friction" => {
            e.viscous_friction = Some(effects::Damping { damping: viscous });
            named[0].1 += viscous;
        }
        "coulomb_friction" => {
            // Without the simulator's default breakaway (1.3×): the stand's torque chirp
            // stops the wheels only at its reversals, for a few encoder counts, so a
            // breakaway is within the noise here (with 1.6×, seeds 1–3: static friction not
            // found, the error after Coulomb at the floor, Coulomb +1 to +12 %). The
            // independent drive's case `coulomb_friction+static_friction` checks it.
            e.coulomb_friction = Some(effects::CoulombFriction {
                drift_per_s: 0.0,
                torque: coulomb,
                stiction_torque: Some(coulomb),
            });
            named.push(("coulomb_friction".to_string(), coulomb));
        }
        "deadzone" => {
            e.deadzone = Some(effects::Deadzone { width: deadzone });
            named.push(("deadzone".to_string(), deadzone));
        }
        "input_delay" => {
            e.input_delay = Some(effects::InputDelay { delay });
            named.push(("input_delay".to_string(), delay));
        }
        "actuator_lag" => {
            e.actuator_lag = Some(effects::ActuatorLag { time_constant: lag });
            named.push(("actuator_lag".to_string(), lag));
        }
        "voltage_gain" => {
            // The supply ×g: the drive's torque per volt ×g, read as the inertia ×1/g and the
            // damping in the file's torque units (÷g).
            e.voltage_gain = Some(effects::VoltageGain {
                gain,
                drift_per_s: 0.0,
            });
            named[0].1 /= gain;
            named.push(("inertia".to_string(), 1.0 / gain));
        }
        _ => {}
    }
    (e, named)
}

#[derive(Debug, Clone, Serialize)]
pub struct DriveCaseResult {
    pub generator: DriveGenerator,
    pub case: String,
    /// (candidate, truth) per withheld effect.
    pub truth: Vec<(String, f64)>,
    pub accepted: Vec<String>,
    /// (candidate, value) of everything accepted, effects and the file's values.
    pub values: Vec<(String, f64)>,
    /// The parameter file's values the diagnosis said are off.
    pub file_corrections: Vec<String>,
    /// (candidate, identified, relative error).
    pub identified: Vec<(String, f64, f64)>,
    pub rms_before: f64,
    pub rms_after: f64,
    /// Share of the held-out error above the noise floor that the accepted effects
    /// removed.
    pub shrink: f64,
    pub pass: bool,
    pub why: String,
}

/// Each case's withheld effects, sizes drawn from `rng` in case order (a case's sizes do not
/// depend on which others run).
fn truth_of(case: &str, rng: &mut Rng) -> (DriveTruth, Vec<(String, f64)>) {
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    let viscous = u(100.0, 300.0);
    let coulomb = u(10.0, 30.0);
    let offset = u(2.0, 6.0) * if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
    let deadzone = u(0.1, 0.4);
    let delay = u(0.002, 0.015);
    let lag = u(0.005, 0.03);
    let off = |x: f64| {
        if x < 0.5 {
            0.85 + 0.14 * x
        } else {
            1.08 + 0.14 * (x - 0.5)
        }
    };
    let gain = off(u(0.0, 1.0));
    let inertia = off(u(0.0, 1.0));
    // Breakaway 1.3–2× the Coulomb level (drawn last: the other sizes stay as they were).
    let static_ratio = u(1.3, 2.0);
    let mut t = DriveTruth::default();
    let mut named = vec![];
    for part in case.split('+') {
        match part {
            "viscous_friction" => {
                t.viscous = viscous;
                named.push(("viscous_friction".to_string(), viscous));
            }
            "coulomb_friction" => {
                t.coulomb = coulomb;
                named.push(("coulomb_friction".to_string(), coulomb));
            }
            "static_friction" => {
                t.static_ratio = static_ratio;
                named.push((
                    "static_friction".to_string(),
                    coulomb * twip_truthgen::drive::breakaway_excess(static_ratio),
                ));
            }
            "force_offset" => {
                t.offset = offset;
                named.push(("force_offset".to_string(), offset));
            }
            "deadzone" => {
                t.deadzone = deadzone;
                named.push(("deadzone".to_string(), deadzone));
            }
            "input_delay" => {
                t.delay = delay;
                named.push(("input_delay".to_string(), delay));
            }
            "actuator_lag" => {
                t.lag = lag;
                named.push(("actuator_lag".to_string(), lag));
            }
            "gain" => {
                // Only inertia over gain shows: a gain ×g reads as an inertia ×1/g.
                t.gain_scale = gain;
                named.push(("inertia".to_string(), 1.0 / gain));
            }
            "inertia" => {
                t.inertia_scale = inertia;
                named.push(("inertia".to_string(), inertia));
            }
            _ => {}
        }
    }
    (t, named)
}

/// Runs the drive cases (all, or `only`) with sizes of `seed`, `duration` s each.
pub fn drive_self_check(
    seed: u64,
    duration: f64,
    only: Option<&str>,
    logs: Option<&std::path::Path>,
    progress: bool,
) -> Result<Vec<DriveCaseResult>, String> {
    if let Some(o) = only
        && !DRIVE_CASES.contains(&o)
        && !WHEELS_UP_CASES.contains(&o)
    {
        return Err(format!(
            "unknown drive self-check case `{o}`; allowed: {} (independent drive), {} (the simulator's wheels)",
            DRIVE_CASES.join(", "),
            WHEELS_UP_CASES.join(", ")
        ));
    }
    let params = DriveParams::from_toml_str(DRIVE_FILE, "launch/drives/emps.toml")
        .map_err(|e| e.to_string())?;
    let mut out = vec![];
    for (k, case) in DRIVE_CASES.iter().enumerate() {
        // Each case its own draws: the same sizes whichever cases run.
        let mut rng = Rng::new(seed.wrapping_mul(7919).wrapping_add(k as u64));
        let (truth, named) = truth_of(case, &mut rng);
        if only.is_some_and(|o| o != *case) {
            continue;
        }
        if progress {
            eprintln!("drive self-check: {case} …");
        }
        let log = generate_drive(
            &params,
            &truth,
            &DriveRun {
                duration_s: duration,
                seed: seed.wrapping_mul(31).wrapping_add(k as u64),
                ..Default::default()
            },
        );
        if let Some(dir) = logs {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let path = dir.join(format!("drive_{}.csv", case.replace('+', "_")));
            std::fs::write(&path, drive_csv(&log))
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        let r = diagnose_drive(&log, &params, &DriveOptions::default(), &mut |_, _, _| {})?;
        out.push(judge(DriveGenerator::Independent, case, &named, &r));
    }
    let wheels = DriveParams::from_toml_str(WHEELS_FILE, "launch/drives/thesis_wheels.toml")
        .map_err(|e| e.to_string())?;
    for (k, case) in WHEELS_UP_CASES.iter().enumerate() {
        let mut rng = Rng::new(seed.wrapping_mul(7927).wrapping_add(k as u64));
        let (fx, named) = wheels_up_truth(case, &mut rng);
        if only.is_some_and(|o| o != *case) {
            continue;
        }
        if progress {
            eprintln!("drive self-check (simulator, wheels up): {case} …");
        }
        let run = crate::balancing::wheels_up_log(duration, fx)?;
        let log = twip_model::drivelog::DriveLog {
            t: run.rows.iter().map(|r| r.t).collect(),
            voltage: run.rows.iter().map(|r| r.voltage).collect(),
            position: run.rows.iter().map(|r| r.encoder_angle).collect(),
            delimiter: ',',
            ..Default::default()
        };
        if let Some(dir) = logs {
            let path = dir.join(format!("wheels_up_{case}.csv"));
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            std::fs::write(&path, drive_csv(&log))
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        let r = diagnose_drive(&log, &wheels, &DriveOptions::default(), &mut |_, _, _| {})?;
        out.push(judge(DriveGenerator::Simulator, case, &named, &r));
    }
    Ok(out)
}

/// A drive log as CSV (t, voltage, position, reference), full precision.
pub fn drive_csv(log: &twip_model::drivelog::DriveLog) -> String {
    let mut s = String::from("t,voltage,position,reference\n");
    for k in 0..log.len() {
        let r = log
            .reference
            .as_ref()
            .map_or(String::new(), |r| r[k].to_string());
        s.push_str(&format!(
            "{},{},{},{r}\n",
            log.t[k], log.voltage[k], log.position[k]
        ));
    }
    s
}

/// Pass: every withheld effect accepted (the parameter file's under "your parameter file is
/// off") and nothing else, each within 10 % (the offset within 10 % or 0.5 N; the file's
/// inertia within 10 % of how far it is off), and the
/// held-out error above the noise floor reduced by at least 80 %; the null case accepts
/// nothing.
fn judge(
    generator: DriveGenerator,
    case: &str,
    named: &[(String, f64)],
    r: &DriveReport,
) -> DriveCaseResult {
    let file_corrections: Vec<String> = r
        .effects
        .iter()
        .filter(|e| e.accepted && e.class == twip_diagnosis::effects::Class::ParameterFile)
        .map(|e| e.name.clone())
        .collect();
    let mut found: Vec<String> = r.accepted.clone();
    found.extend(file_corrections.iter().cloned());
    found.sort();
    let mut want: Vec<String> = named.iter().map(|(n, _)| n.clone()).collect();
    want.sort();
    // The error of a scale (the file's inertia) is of how far it is off: ×1.02 found for
    // ×1.10 misses 80 % of it.
    let identified: Vec<(String, f64, f64)> = named
        .iter()
        .filter_map(|(n, truth)| {
            let e = r.effects.iter().find(|e| &e.name == n && e.accepted)?;
            let err = if n == "inertia" {
                (e.value - 1.0) / (truth - 1.0) - 1.0
            } else {
                e.value / truth - 1.0
            };
            Some((n.clone(), e.value, err))
        })
        .collect();
    let shrink = (r.rms_nominal - r.rms_after) / (r.rms_nominal - r.noise_floor).max(1e-300);
    let mut why = vec![];
    if found != want {
        why.push(format!("accepted {found:?}, withheld {want:?}"));
    }
    for (n, v, err) in &identified {
        let truth = named
            .iter()
            .find(|(m, _)| m == n)
            .map_or(f64::NAN, |(_, t)| *t);
        let ok = err.abs() < 0.1 || (n == "force_offset" && (v - truth).abs() < 0.5);
        if !ok {
            why.push(format!("{n} off by {:+.1} %", 100.0 * err));
        }
    }
    if !named.is_empty() && shrink < 0.8 {
        why.push(format!(
            "held-out error shrank by {:.0} % (< 80 %)",
            100.0 * shrink
        ));
    }
    DriveCaseResult {
        generator,
        case: case.to_string(),
        truth: named.to_vec(),
        accepted: r.accepted.clone(),
        values: r
            .effects
            .iter()
            .filter(|e| e.accepted)
            .map(|e| (e.name.clone(), e.value))
            .collect(),
        file_corrections,
        identified,
        rms_before: r.rms_nominal,
        rms_after: r.rms_after,
        shrink,
        pass: why.is_empty(),
        why: if why.is_empty() {
            "pass".into()
        } else {
            why.join("; ")
        },
    }
}

/// The results as a Markdown table.
pub fn drive_table(results: &[DriveCaseResult], seed: u64, duration: f64) -> String {
    let mut s = format!(
        "# twip diagnose --self-check --drive-cases (seed {seed}, {duration} s truth logs)\n\nindependent: twip-truthgen's drive, the EMPS drive's file (m); simulator: the robot's wheels on a stand in the project's simulator, launch/drives/thesis_wheels.toml (rad)\n\n| generator | case | truth | accepted | identified (error) | held-out RMS before → after | shrink | result |\n|---|---|---|---|---|---|---|---|\n"
    );
    for r in results {
        let mut accepted: Vec<String> = r.accepted.clone();
        accepted.extend(r.file_corrections.iter().map(|f| format!("{f} (file)")));
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.3e} → {:.3e} | {:.0} % | {} |\n",
            match r.generator {
                DriveGenerator::Independent => "independent",
                DriveGenerator::Simulator => "simulator",
            },
            r.case,
            if r.truth.is_empty() {
                "—".to_string()
            } else {
                r.truth
                    .iter()
                    .map(|(n, v)| format!("{n} = {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
            if accepted.is_empty() {
                "none".to_string()
            } else {
                accepted.join(", ")
            },
            if r.identified.is_empty() {
                "—".to_string()
            } else {
                r.identified
                    .iter()
                    .map(|(n, v, e)| format!("{n} {v:.4} ({:+.1} %)", 100.0 * e))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
            r.rms_before,
            r.rms_after,
            100.0 * r.shrink,
            if r.pass {
                "pass".to_string()
            } else {
                format!("**FAIL**: {}", r.why)
            }
        ));
    }
    let passed = results.iter().filter(|r| r.pass).count();
    s.push_str(&format!(
        "\n{passed} passed, {} failed\n",
        results.len() - passed
    ));
    s
}
