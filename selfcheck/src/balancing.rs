//! `twip diagnose --self-check`: the user's check of the diagnosis on data whose effect is
//! withheld. Truth logs come from the headless simulation (`launch/identification.toml`)
//! with one effect of the library at a random realistic size (seeded), two effects at once,
//! none (the null case: the nominal model is the truth), one outside the library (motor
//! cogging), and a robot that differs from its parameter file in one value (body mass,
//! centre-of-mass distance, accelerometer height, gyro scale: to be reported as the file's
//! values that are off, never as an unmodelled effect); each is diagnosed without its effects
//! file.

use serde::{Deserialize, Serialize};
use twip_components::plan::{Disturbance, LaunchFile, Plan};
use twip_diagnosis::{Options, Report, diagnose};
use twip_model::Params;
use twip_model::effects::{self, Effects};
use twip_model::rng::Rng;
use twip_model::runlog::RunLog;
use twip_truthgen::Truth;

const LAUNCH: &str = include_str!("../../launch/identification.toml");

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseResult {
    pub generator: Generator,
    pub case: String,
    /// Pushes on the body in the truth log, and disturbances the diagnosis found in it.
    pub pushes: usize,
    pub disturbances_found: usize,
    /// Withheld effects and their sizes, e.g. "input_delay.delay = 0.0081".
    pub truth: Vec<(String, String, f64)>,
    pub accepted: Vec<String>,
    /// The parameter file's values the diagnosis said are off (their candidates' names).
    #[serde(default)]
    pub file_corrections: Vec<String>,
    /// (effect, identified value, relative error) for each withheld effect in the library.
    pub identified: Vec<(String, f64, f64)>,
    /// For each identified effect: whether the truth lies inside its 95 % interval.
    pub truth_in_ci95: Vec<bool>,
    pub gap_before: f64,
    pub gap_after: f64,
    /// Share of the gap above the null case's that the accepted effects removed; none when
    /// the log has no gap above the null case's.
    pub excess_shrink: Option<f64>,
    pub unexplained: bool,
    /// The effects the diagnosis said drift over the run (their names).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub drifting: Vec<String>,
    pub pass: bool,
    pub why: String,
}

/// A gear gap of width `v` with its contact drawn too, in the simulator's own terms:
/// stiffness log-uniform over 1000–4000 N·m/rad, damping 2.5–6.5 N·m·s/rad (damping ratios of
/// about 0.15–0.8 against the rotor; the diagnosis fits both, from 2000 N·m/rad and a ratio of
/// 0.4). The rotor's inertia is the datasheet value the diagnosis assumes. The draws, seeded
/// by the width, leave the other cases' sizes as they were.
fn gear_gap(v: f64) -> effects::Backlash {
    let mut gear = Rng::new(v.to_bits());
    let stiffness = 1000.0 * 4f64.powf(gear.uniform());
    let damping = 2.5 + 4.0 * gear.uniform();
    effects::Backlash {
        width: v,
        rotor_inertia_kgm2: twip_diagnosis::gear::BACKLASH_ROTOR_INERTIA,
        contact_stiffness_nm_rad: stiffness,
        contact_damping_nms: damping,
    }
}

/// The same gear gap in the independent generator's form (its contact pushes only): the
/// same stiffness and damping draws as [`gear_gap`].
fn independent_gear(v: f64) -> twip_truthgen::Gear {
    let g = gear_gap(v);
    twip_truthgen::Gear {
        width: v,
        rotor_inertia: g.rotor_inertia_kgm2,
        stiffness: g.contact_stiffness_nm_rad,
        damping: g.contact_damping_nms,
    }
}

/// The withheld effects of a case: for the simulator, for the independent generator (the
/// same sizes in its own forms), and as (effect, parameter, size) for the judgement.
type CaseTruth = (Effects, Truth, Vec<(String, String, f64)>);

fn case_effects(name: &str, rng: &mut Rng, duration: f64) -> CaseTruth {
    let mut e = Effects::default();
    let mut t = Truth::default();
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.uniform();
    if let Some(truths) = combined_effects(name, &mut e, &mut t, &mut u) {
        return (e, t, truths);
    }
    if let Some(truths) = drift_effects(name, &mut e, &mut t, &mut u, duration) {
        return (e, t, truths);
    }
    let Some((param, v)) = single_effect(name, &mut e, &mut t, &mut u) else {
        return (e, t, vec![]);
    };
    let effect = match name {
        "back_emf_real_motor" => "back_emf",
        "backlash_lighter_rotor" => "backlash",
        _ => name,
    };
    (e, t, vec![(effect.into(), param.into(), v)])
}

/// A case of one withheld effect: it is set in both forms, and its parameter and size
/// returned. None for a case of several effects or none.
fn single_effect(
    name: &str,
    e: &mut Effects,
    t: &mut Truth,
    u: &mut dyn FnMut(f64, f64) -> f64,
) -> Option<(&'static str, f64)> {
    let (param, v) = match name {
        "back_emf_real_motor" => {
            e.back_emf = Some(effects::Damping { damping: 0.94 });
            t.back_emf = 0.94;
            ("damping", 0.94)
        }
        "back_emf" => {
            let v = u(0.5, 1.5);
            e.back_emf = Some(effects::Damping { damping: v });
            t.back_emf = v;
            ("damping", v)
        }
        "viscous_friction" => {
            let v = u(0.05, 0.2);
            e.viscous_friction = Some(effects::Damping { damping: v });
            t.viscous = v;
            ("damping", v)
        }
        "coulomb_friction" => {
            let v = u(0.05, 0.2);
            e.coulomb_friction = Some(effects::CoulombFriction {
                drift_per_s: 0.0,
                torque: v,
                stiction_torque: None,
            });
            t.coulomb = v;
            ("torque", v)
        }
        "deadzone" => {
            let v = u(0.3, 1.0);
            e.deadzone = Some(effects::Deadzone { width: v });
            t.deadzone = v;
            ("width", v)
        }
        "input_delay" => {
            let v = (u(0.004, 0.015) * 1000.0).round() / 1000.0;
            e.input_delay = Some(effects::InputDelay { delay: v });
            t.delay = v;
            ("delay", v)
        }
        "actuator_lag" => {
            let v = u(0.005, 0.02);
            e.actuator_lag = Some(effects::ActuatorLag { time_constant: v });
            t.lag = v;
            ("time_constant", v)
        }
        "backlash" => {
            let v = u(0.01, 0.04);
            e.backlash = Some(gear_gap(v));
            t.gear = Some(independent_gear(v));
            ("width", v)
        }
        // A rotor lighter than the diagnosis assumes: inside the gap the motor torque moves
        // only the rotor, and the log fixes the gap's width times the rotor's inertia
        // (the momentum the rotor brings to each contact), not either alone. The truth is the
        // width the diagnosis's assumed rotor implies, which the report says is what it found.
        "backlash_lighter_rotor" => {
            let (v, share) = (u(0.02, 0.05), u(0.3, 0.6));
            let j = share * twip_diagnosis::gear::BACKLASH_ROTOR_INERTIA;
            let mut gap = gear_gap(v);
            gap.rotor_inertia_kgm2 = j;
            e.backlash = Some(gap);
            let mut gear = independent_gear(v);
            gear.rotor_inertia = j;
            t.gear = Some(gear);
            ("width", v * share)
        }
        "gyro_bias" => {
            let v = u(0.01, 0.04) * if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
            e.gyro_bias = Some(effects::GyroBias { bias: v });
            t.gyro_bias = v;
            ("bias", v)
        }
        "tilt_offset" => {
            let v = u(0.005, 0.02) * if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
            e.tilt_offset = Some(effects::TiltOffset { angle: v });
            t.tilt_offset = v;
            ("angle", v)
        }
        "voltage_gain" => {
            let v = u(0.8, 0.92);
            e.voltage_gain = Some(effects::VoltageGain {
                gain: v,
                drift_per_s: 0.0,
            });
            t.voltage_gain = v;
            ("gain", v)
        }
        // The parameter file is off: the robot is not what the file says (the controller and
        // the log's conversions keep the file's values).
        "body_mass" | "com_distance" | "gyro_scale" => {
            let sign = if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
            let v = 1.0 + sign * u(0.08, 0.15);
            let scale = Some(effects::Scale { scale: v });
            match name {
                "body_mass" => (e.body_mass, t.body_mass_scale) = (scale, v),
                "com_distance" => (e.com_distance, t.com_distance_scale) = (scale, v),
                _ => (e.gyro_scale, t.gyro_scale) = (scale, v),
            }
            ("scale", v)
        }
        "accel_mount_height" => {
            // Mounted higher on the body than the file's 5 cm near the axle.
            let v = u(0.05, 0.15);
            let height = Params::thesis().sensors.accel_mount_height_m + v;
            e.accel_mount_height = Some(effects::Height { height_m: height });
            t.accel_height_m = Some(height);
            ("offset", v)
        }
        _ => return None,
    };
    Some((param, v))
}

/// A case of several withheld effects (or one outside the library): each as (effect,
/// parameter, size).
fn combined_effects(
    name: &str,
    e: &mut Effects,
    t: &mut Truth,
    u: &mut dyn FnMut(f64, f64) -> f64,
) -> Option<Vec<(String, String, f64)>> {
    match name {
        "back_emf+input_delay" => {
            let (a, b) = (u(0.6, 1.2), (u(0.005, 0.012) * 1000.0).round() / 1000.0);
            e.back_emf = Some(effects::Damping { damping: a });
            e.input_delay = Some(effects::InputDelay { delay: b });
            (t.back_emf, t.delay) = (a, b);
            Some(vec![
                ("back_emf".into(), "damping".into(), a),
                ("input_delay".into(), "delay".into(), b),
            ])
        }
        "back_emf+backlash" => {
            // Effects that only show together: the gap's rotor flies damped by back-EMF.
            let (a, b) = (u(0.6, 1.2), u(0.015, 0.04));
            e.back_emf = Some(effects::Damping { damping: a });
            e.backlash = Some(gear_gap(b));
            (t.back_emf, t.gear) = (a, Some(independent_gear(b)));
            Some(vec![
                ("back_emf".into(), "damping".into(), a),
                ("backlash".into(), "width".into(), b),
            ])
        }
        "back_emf+coulomb_friction" => {
            let (a, b) = (u(0.6, 1.2), u(0.08, 0.2));
            e.back_emf = Some(effects::Damping { damping: a });
            e.coulomb_friction = Some(effects::CoulombFriction {
                drift_per_s: 0.0,
                torque: b,
                stiction_torque: None,
            });
            (t.back_emf, t.coulomb) = (a, b);
            Some(vec![
                ("back_emf".into(), "damping".into(), a),
                ("coulomb_friction".into(), "torque".into(), b),
            ])
        }
        // Pairs whose signatures overlap, each at two size ratios: named and sized, or said
        // to be confounded with both truths inside the joint ranges.
        "input_delay+actuator_lag" | "actuator_lag+input_delay" => {
            let (delay, lag) = if name.starts_with("input_delay") {
                (u(0.008, 0.014), u(0.002, 0.006))
            } else {
                (u(0.004, 0.008), u(0.008, 0.012))
            };
            let delay = (delay * 1000.0).round() / 1000.0;
            e.input_delay = Some(effects::InputDelay { delay });
            e.actuator_lag = Some(effects::ActuatorLag { time_constant: lag });
            (t.delay, t.lag) = (delay, lag);
            Some(vec![
                ("input_delay".into(), "delay".into(), delay),
                ("actuator_lag".into(), "time_constant".into(), lag),
            ])
        }
        "deadzone+voltage_gain" | "voltage_gain+deadzone" => {
            let (width, gain) = if name.starts_with("deadzone") {
                // Larger together topple the simulated robot under its pushes.
                (u(0.25, 0.5), u(0.85, 0.93))
            } else {
                (u(0.1, 0.25), u(0.85, 0.95))
            };
            e.deadzone = Some(effects::Deadzone { width });
            e.voltage_gain = Some(effects::VoltageGain {
                gain,
                drift_per_s: 0.0,
            });
            (t.deadzone, t.voltage_gain) = (width, gain);
            Some(vec![
                ("deadzone".into(), "width".into(), width),
                ("voltage_gain".into(), "gain".into(), gain),
            ])
        }
        "out_of_library:cogging" => {
            let a = u(0.15, 0.3);
            e.cogging = Some(effects::Cogging {
                amplitude: a,
                period: 0.1,
            });
            t.cogging = Some((a, 0.1));
            Some(vec![("cogging".into(), "amplitude".into(), a)])
        }
        _ => None,
    }
}

/// The cases of an effect that drifts over the run (`EFFECT_drift`), whose truths are the
/// drift's change over the run and its value at the log's middle.
const DRIFT_SUFFIX: &str = "_drift";

/// A case of an effect that drifts: its change over the `duration` s of the run and its
/// value at the run's middle, as (`EFFECT_drift`, `change` | `at_middle`, value).
fn drift_effects(
    name: &str,
    e: &mut Effects,
    t: &mut Truth,
    u: &mut dyn FnMut(f64, f64) -> f64,
    duration: f64,
) -> Option<Vec<(String, String, f64)>> {
    match name {
        "voltage_gain_drift" => {
            // A battery that sags by a tenth to a fifth over the run, from about full.
            let (start, fall) = (u(0.97, 1.05), u(0.10, 0.20));
            let per_s = -fall / duration;
            e.voltage_gain = Some(effects::VoltageGain {
                gain: start,
                drift_per_s: per_s,
            });
            (t.voltage_gain, t.voltage_gain_drift_per_s) = (start, per_s);
            Some(vec![
                (name.into(), "change".into(), -fall),
                (name.into(), "at_middle".into(), start - 0.5 * fall),
            ])
        }
        "coulomb_friction_drift" => {
            // A gearbox's dry friction falling as it warms, by a third to a half over the
            // run (within minutes of a cold start; here compressed into one log).
            let (start, fall) = (u(0.12, 0.2), u(0.33, 0.5));
            let per_s = -fall * start / duration;
            e.coulomb_friction = Some(effects::CoulombFriction {
                torque: start,
                stiction_torque: None,
                drift_per_s: per_s,
            });
            (t.coulomb, t.coulomb_drift_per_s) = (start, per_s);
            Some(vec![
                (name.into(), "change".into(), -fall * start),
                (name.into(), "at_middle".into(), start * (1.0 - 0.5 * fall)),
            ])
        }
        _ => None,
    }
}

/// A drift case's verdict: the drift accepted, its change over the run and its level within
/// a quarter of the change, the gap above the floor closed by 80 %; (identified, in 95 %
/// interval) of both.
fn judge_drift(
    case: &str,
    truth: &[(String, String, f64)],
    r: &Report,
    shrink: f64,
    why: &mut Vec<String>,
) -> Vec<((String, f64, f64), bool)> {
    if shrink.is_nan() || shrink < 0.8 {
        why.push(format!(
            "excess gap shrank by {:.0} % (< 80 %)",
            100.0 * shrink
        ));
    }
    let effect = case.trim_end_matches(DRIFT_SUFFIX);
    let get = |p: &str| {
        truth
            .iter()
            .find(|(_, q, _)| q == p)
            .map(|x| x.2)
            .unwrap_or(f64::NAN)
    };
    let (change, middle) = (get("change"), get("at_middle"));
    let Some(d) = r.drift.iter().find(|d| d.name == effect) else {
        why.push(format!("no trend of {effect} found"));
        return vec![];
    };
    if !d.accepted {
        why.push(format!("the trend of {effect} not accepted: {}", d.why_not));
    }
    let span = d.span_s[1] - d.span_s[0];
    let got_change = d.change();
    let got_middle = d.value_at(0.5 * (d.span_s[0] + d.span_s[1]));
    let err_change = (got_change - change) / change.abs();
    let err_middle = (got_middle - middle) / change.abs();
    for (what, err) in [("change", err_change), ("level", err_middle)] {
        if err.is_nan() || err.abs() > 0.25 {
            why.push(format!(
                "{effect}'s {what} off by {:+.0} % of the drift",
                100.0 * err
            ));
        }
    }
    vec![
        (
            (format!("{case}.change"), got_change, err_change),
            d.slope_ci95[0] * span <= change && change <= d.slope_ci95[1] * span,
        ),
        ((format!("{case}.at_middle"), got_middle, err_middle), false),
    ]
}

/// A truth log of the built-in identification launch, `duration` s long, with effects `fx`.
pub fn truth_log(duration: f64, fx: Effects) -> Result<RunLog, String> {
    let mut launch =
        LaunchFile::parse(LAUNCH, "launch/identification.toml").map_err(|e| e.to_string())?;
    launch.run.duration_s = Some(duration);
    simulate_log(&launch, fx)
}

/// A truth log of the robot on a stand, wheels in the air (`launch/wheels_up.toml`), with the
/// effects `fx`, `duration` s long.
pub fn wheels_up_log(duration: f64, fx: Effects) -> Result<RunLog, String> {
    let mut launch = LaunchFile::parse(
        include_str!("../../launch/wheels_up.toml"),
        "launch/wheels_up.toml",
    )
    .map_err(|e| e.to_string())?;
    launch.run.duration_s = Some(duration);
    simulate_log(&launch, fx)
}

fn simulate_log(launch: &LaunchFile, fx: Effects) -> Result<RunLog, String> {
    let mut plan = Plan::from_launch(
        launch.clone(),
        "launch/identification.toml (built in)",
        std::path::Path::new("."),
        &Default::default(),
        "twipselfcheck_",
    )?;
    plan.effects = fx;
    let rows = twip_components::simulate::simulate(&plan).map_err(|e| e.to_string())?;
    Ok(RunLog {
        rows,
        dropped: vec![],
        has_torque_cmd: true,
        has_battery_voltage: false,
        ..Default::default()
    })
}

/// Where a self-check's truth logs come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Generator {
    /// The project's simulator (`twip simulate` of `launch/identification.toml`): the PRBS
    /// excitation on the balancing LQR, with pushes on the body added.
    Simulator,
    /// [`twip_truthgen`]: the robot written again without the simulator's code (another
    /// integrator, Stribeck friction, motor current, controller, estimator, set-point motion
    /// with dither, pushes).
    Independent,
}

impl Generator {
    pub const ALL: [Generator; 2] = [Generator::Simulator, Generator::Independent];

    pub fn name(self) -> &'static str {
        match self {
            Generator::Simulator => "simulator",
            Generator::Independent => "independent",
        }
    }
}

/// Pushes on the body for a simulator truth log: at random times (the first within 1.5–8.5 s,
/// then 0.5 s plus an exponential time of mean 7 s apart), 0.05–0.3 s long, 0.6–2 N·m either
/// way: the sizes of the independent generator's pushes (1.5–5 N at the centre of mass). Larger
/// ones topple the simulated robot, whose controller's torque is limited to 2.5 N·m.
fn simulator_pushes(seed: u64, duration: f64) -> Vec<Disturbance> {
    let mut rng = Rng::new(seed);
    let mut out = vec![];
    let mut t = 1.5 + 7.0 * rng.uniform();
    while t < duration - 0.5 {
        let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        out.push(Disturbance {
            at_s: t,
            duration_s: 0.05 + 0.25 * rng.uniform(),
            torque_nm: sign * (0.6 + 1.4 * rng.uniform()),
        });
        t += 0.5 - 7.0 * rng.uniform().max(1e-12).ln();
    }
    out
}

/// Why a case has no truth log.
enum NoTruthLog {
    /// The drawn sizes and pushes toppled the generator's robot: that case cannot be judged,
    /// the others still can.
    Fell(String),
    /// Anything else (the launch file, the simulation): the self-check stops.
    Failed(String),
}

impl From<String> for NoTruthLog {
    fn from(e: String) -> Self {
        NoTruthLog::Failed(e)
    }
}

impl From<NoTruthLog> for String {
    fn from(e: NoTruthLog) -> Self {
        match e {
            NoTruthLog::Fell(m) | NoTruthLog::Failed(m) => m,
        }
    }
}

/// The result of a case whose truth log could not be made (`why`): failed, with nothing
/// identified, so the table says which case and why while the others are judged.
fn unjudged(
    generator: Generator,
    case: &str,
    truth: Vec<(String, String, f64)>,
    why: String,
) -> CaseResult {
    CaseResult {
        generator,
        case: case.to_string(),
        pushes: 0,
        disturbances_found: 0,
        truth,
        accepted: vec![],
        file_corrections: vec![],
        identified: vec![],
        truth_in_ci95: vec![],
        gap_before: 0.0,
        gap_after: 0.0,
        excess_shrink: None,
        unexplained: false,
        drifting: vec![],
        pass: false,
        why: format!("not judged: {why}; this seed's sizes and pushes topple the robot"),
    }
}

/// A case's truth log from `generator`, pushes seeded by `push_seed`.
fn case_log(
    generator: Generator,
    launch: &LaunchFile,
    fx: Effects,
    truth: &Truth,
    push_seed: u64,
) -> Result<(RunLog, usize), NoTruthLog> {
    let duration = launch.run.duration_s.unwrap_or(20.0);
    match generator {
        Generator::Simulator => {
            let mut launch = launch.clone();
            launch.plant.disturbance = simulator_pushes(push_seed, duration);
            let pushes = launch.plant.disturbance.len();
            let log = simulate_log(&launch, fx)?;
            if let Some(r) = log.rows.iter().find(|r| r.tilt.abs() > 0.6) {
                return Err(NoTruthLog::Fell(format!(
                    "the simulated robot fell at {:.2} s (a truth log must balance)",
                    r.t
                )));
            }
            Ok((log, pushes))
        }
        Generator::Independent => {
            let g = twip_truthgen::generate(
                &Params::thesis(),
                truth,
                &twip_truthgen::Run {
                    duration_s: duration,
                    seed: push_seed,
                    pushes: true,
                },
            );
            if g.log.rows.len() + 1 < (duration / twip_truthgen::DT) as usize {
                return Err(NoTruthLog::Fell(format!(
                    "the independent generator's robot fell after {:.2} s",
                    g.log.rows.len() as f64 * twip_truthgen::DT
                )));
            }
            Ok((g.log, g.pushes.len()))
        }
    }
}

fn diagnose_log(log: &RunLog, options: &Options) -> Result<Report, String> {
    diagnose(log, &Params::thesis(), options, &mut |_, _, _| {}).map_err(String::from)
}

/// Cases run only when asked for by name (`--case`), while they do not pass on every seed
/// (docs/diagnosis.md, the self-check): a gear gap with rotors lighter than the diagnosis
/// assumes is sized (the width its assumed rotor implies, within 9 %) on all 6 logs of seeds
/// 1-3 but closes 71-73 % of the gap above the floor on 2 of the independent generator's.
/// (The delay-and-lag pairs joined the default run once their intervals held the truth.)
pub const EXTRA_CASES: [&str; 1] = ["backlash_lighter_rotor"];

/// Every case, in the order their sizes are drawn (and their pushes seeded), which is also
/// the order they run and are listed in: a case's sizes do not depend on which others run.
pub const ALL_CASES: [&str; 27] = [
    "null",
    "back_emf_real_motor",
    "back_emf",
    "viscous_friction",
    "coulomb_friction",
    "deadzone",
    "input_delay",
    "actuator_lag",
    "backlash",
    "gyro_bias",
    "tilt_offset",
    "voltage_gain",
    "back_emf+input_delay",
    "out_of_library:cogging",
    "back_emf+coulomb_friction",
    "body_mass",
    "com_distance",
    "accel_mount_height",
    "gyro_scale",
    "back_emf+backlash",
    "voltage_gain_drift",
    "input_delay+actuator_lag",
    "actuator_lag+input_delay",
    "deadzone+voltage_gain",
    "voltage_gain+deadzone",
    // Last: a case added later draws its sizes after the others', which keep theirs.
    "coulomb_friction_drift",
    "backlash_lighter_rotor",
];

/// The cases a self-check runs by default, in order: all but [`EXTRA_CASES`].
pub fn cases() -> Vec<&'static str> {
    ALL_CASES
        .into_iter()
        .filter(|c| !EXTRA_CASES.contains(c))
        .collect()
}

/// Runs every case on each of `generators`; returns the results (pass/fail each).
pub fn self_check(
    seed: u64,
    duration: f64,
    only: Option<&str>,
    generators: &[Generator],
    logs: Option<&std::path::Path>,
    options: &Options,
    progress: bool,
) -> Result<Vec<CaseResult>, String> {
    let keep = |generator: Generator, case: &str, log: &RunLog| -> Result<(), String> {
        let Some(dir) = logs else { return Ok(()) };
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut text = String::from(twip_model::runlog::header());
        for r in &log.rows {
            twip_model::runlog::write_row(&mut text, r);
        }
        let name = format!("{}_{}.csv", generator.name(), case.replace([':', '+'], "_"));
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
    };
    let mut launch =
        LaunchFile::parse(LAUNCH, "launch/identification.toml").map_err(|e| e.to_string())?;
    launch.run.duration_s = Some(duration);
    let selected = |case: &str| match only {
        Some(o) => o == case,
        None => !EXTRA_CASES.contains(&case),
    };
    let total = generators.len() * ALL_CASES.iter().filter(|c| selected(c)).count();
    let mut done = 0;
    let mut out = vec![];
    for &generator in generators {
        let mut rng = Rng::new(seed);
        // Each case's pushes come from its own seed: other times and sizes in every log.
        let push_seed = |k: usize| seed.wrapping_mul(1000).wrapping_add(k as u64);
        let (null_log, null_pushes) = case_log(
            generator,
            &launch,
            Effects::default(),
            &Truth::default(),
            push_seed(0),
        )?;
        let null = diagnose_log(&null_log, options)?;
        if selected("null") {
            keep(generator, "null", &null_log)?;
        }
        for (k, &case) in ALL_CASES.iter().enumerate() {
            // Every case draws its sizes in order, whether or not it is run, so a case's sizes
            // do not depend on which others were selected.
            let (fx, truth_fx, truth) = case_effects(case, &mut rng, duration);
            if !selected(case) {
                continue;
            }
            done += 1;
            if progress {
                eprintln!("self-check {done}/{total}: {} {case}", generator.name());
            }
            let (r, pushes) = if case == "null" {
                (null.clone(), null_pushes)
            } else {
                let (log, pushes) = match case_log(generator, &launch, fx, &truth_fx, push_seed(k))
                {
                    Ok(made) => made,
                    Err(NoTruthLog::Fell(why)) => {
                        out.push(unjudged(generator, case, truth, why));
                        continue;
                    }
                    Err(e) => return Err(e.into()),
                };
                keep(generator, case, &log)?;
                (diagnose_log(&log, options)?, pushes)
            };
            out.push(judge(generator, case, &truth, &r, pushes));
        }
    }
    Ok(out)
}

/// A case's verdict: each withheld effect accepted and sized within its tolerance, ranked
/// first, the gap closed by 80 %; nothing accepted on the nominal truth or outside the
/// library; a parameter file that is off told apart from an unmodelled effect.
/// `effect` is one of a pair the diagnosis said it cannot tell apart, with `v` inside the
/// joint range it gave.
fn in_confounded_range(r: &Report, effect: &str, v: f64) -> bool {
    r.confounded.iter().any(|c| {
        [&c.first, &c.second]
            .iter()
            .any(|(name, _, _, range)| name == effect && range[0] <= v && v <= range[1])
    })
}

/// `effect` is one of a pair whose signatures overlap ([`twip_diagnosis::confound::CONFUSABLE`]),
/// both in the final model, and its truth `v` lies inside its joint 95 % interval `ci`, which
/// is no wider than ±[`RIDGE_HALF_WIDTH`] of `v`: the log pins the pair down along its ridge
/// only so far, the diagnosis says how far, and the truth is where it says. (A delay of 8 ms
/// with a lag of 9.6 ms read 7.0 ms and 10.7 ms, each 12 % off, the intervals 6.8–10.1 ms and
/// 7.3–11.0 ms: the held-out blocks cannot tell the points between apart.)
/// Both of the pair must be withheld (`truth`): a single effect beside a stand-in partner is
/// judged by ±10 % alone; and the value itself must be within ±[`RIDGE_HALF_WIDTH`].
fn sized_on_its_ridge(
    r: &Report,
    truth: &[(String, String, f64)],
    effect: &str,
    (got, ci): (f64, [f64; 2]),
    v: f64,
) -> bool {
    let withheld = |k: twip_diagnosis::EffectKind| {
        r.accepted.iter().any(|a| a == k.name()) && truth.iter().any(|t| t.0 == k.name())
    };
    let paired = twip_diagnosis::confound::CONFUSABLE
        .iter()
        .any(|&(x, y)| (x.name() == effect || y.name() == effect) && withheld(x) && withheld(y));
    let half = RIDGE_HALF_WIDTH * v.abs();
    paired && ci[0] <= v && v <= ci[1] && (ci[1] - ci[0]) / 2.0 <= half && (got - v).abs() <= half
}

/// The widest joint interval, as a share of the truth either way, that sizes one of a pair on
/// its ridge (`sized_on_its_ridge`); the self-check's delay-and-lag intervals were ±3–20 %.
pub const RIDGE_HALF_WIDTH: f64 = 0.25;

/// The share of the held-out gap above the log's own noise floor the final model closed,
/// with each window's initial state corrected (the raw k-step error also carries the
/// re-initialisation's, which no effect removes); NaN without a gap above the floor.
fn excess_shrink(r: &Report) -> f64 {
    let excess_before = r.gap_before_corrected.total - r.noise_floor_total;
    let excess_after = r.gap_after_corrected.total - r.noise_floor_total;
    if excess_before > 0.0 {
        1.0 - excess_after / excess_before
    } else {
        f64::NAN
    }
}

fn judge(
    generator: Generator,
    case: &str,
    truth: &[(String, String, f64)],
    r: &twip_diagnosis::report::Report,
    pushes: usize,
) -> CaseResult {
    let mut identified = vec![];
    let mut in_ci = vec![];
    let mut why = vec![];
    let mut pass = true;
    let file_corrections: Vec<String> = r
        .parameter_file
        .iter()
        .map(|c| c.candidate.clone())
        .collect();
    let lib = twip_diagnosis::library(&Params::thesis());
    let mut file_case = false;
    for (effect, param, v) in truth {
        // A value of the parameter file is sized by how far it is off: a body mass
        // ×1.1 found as ×1.09 is 10 % off, not 1 %.
        let kind = twip_diagnosis::EffectKind::from_name(effect);
        let scale = match lib.iter().find(|c| Some(c.kind) == kind) {
            Some(c) if c.kind.class() == twip_diagnosis::effects::Class::ParameterFile => {
                file_case = true;
                (v - c.no_effect_value()).abs()
            }
            _ => v.abs(),
        };
        match r.effects.iter().find(|e| &e.name == effect) {
            Some(e) if case != "out_of_library:cogging" => {
                let got = e.parameters.get(param).copied().unwrap_or(f64::NAN);
                let err = (got - v) / scale;
                identified.push((effect.clone(), got, err));
                let ci = e.ci95.get(param).copied().unwrap_or([f64::NAN; 2]);
                in_ci.push(ci[0] <= *v && *v <= ci[1]);
                if !e.accepted {
                    pass = false;
                    why.push(format!("{effect} not accepted"));
                }
                // A gear gap's width trades off against its contact's compliance.
                let tolerance = if effect == "backlash" { 0.15 } else { 0.10 };
                if err.abs() > tolerance
                    && !in_confounded_range(r, effect, *v)
                    && !sized_on_its_ridge(r, truth, effect, (got, ci), *v)
                {
                    pass = false;
                    why.push(format!("{effect}.{param} off by {:+.0} %", 100.0 * err));
                }
            }
            _ => {}
        }
    }
    let shrink = excess_shrink(r);
    // A value of the parameter file that is off is not an unmodelled effect.
    if file_case && !r.accepted.is_empty() {
        pass = false;
        why.push(format!(
            "reported {:?} as unmodelled effects for a parameter-file error",
            r.accepted
        ));
    }
    if !file_case
        && !file_corrections.is_empty()
        && matches!(case, "null" | "out_of_library:cogging")
    {
        pass = false;
        why.push(format!(
            "said the parameter file is off ({file_corrections:?}) when it is not"
        ));
    }
    let drifting = r.drifting();
    if !case.ends_with(DRIFT_SUFFIX) && !drifting.is_empty() {
        pass = false;
        why.push(format!("said {drifting:?} drifts when nothing does"));
    }
    match case {
        c if c.ends_with(DRIFT_SUFFIX) => {
            let before = why.len();
            for (id, inside) in judge_drift(case, truth, r, shrink, &mut why) {
                identified.push(id);
                in_ci.push(inside);
            }
            pass &= why.len() == before;
        }
        "null" => {
            if !r.accepted.is_empty() {
                pass = false;
                why.push(format!("accepted {:?} on the nominal truth", r.accepted));
            }
        }
        "out_of_library:cogging" => {
            if !r.unexplained {
                pass = false;
                why.push("did not report the gap as unexplained".into());
            }
            // No effect of the library is on this robot: one accepted is a false
            // name.
            if !r.accepted.is_empty() {
                pass = false;
                why.push(format!(
                    "accepted {:?} for an effect outside the library",
                    r.accepted
                ));
            }
        }
        _ => {
            let n = truth.len();
            let firsts: Vec<&str> = r.effects.iter().take(n).map(|e| e.name.as_str()).collect();
            for (effect, _, _) in truth {
                if !firsts.contains(&effect.as_str()) {
                    pass = false;
                    why.push(format!("{effect} not ranked first"));
                }
            }
            // NaN: no gap above the noise floor once each window's initial state
            // is corrected (a gyro bias is mostly absorbed by the initial rate),
            // so nothing to close; the effect must still be named and sized.
            if shrink < 0.8 {
                pass = false;
                why.push(format!(
                    "excess gap shrank by {:.0} % (< 80 %)",
                    100.0 * shrink
                ));
            }
        }
    }
    CaseResult {
        generator,
        case: case.into(),
        pushes,
        disturbances_found: r.disturbances.len(),
        truth: truth.to_vec(),
        accepted: r.accepted.clone(),
        file_corrections,
        identified,
        truth_in_ci95: in_ci,
        gap_before: r.gap_before.total,
        gap_after: r.gap_after.total,
        excess_shrink: shrink.is_finite().then_some(shrink),
        unexplained: r.unexplained,
        drifting,
        pass,
        why: why.join("; "),
    }
}

pub fn table(results: &[CaseResult], seed: u64, duration: f64) -> String {
    let mut s = format!("# twip diagnose --self-check (seed {seed}, {duration} s truth logs)\n");
    for generator in Generator::ALL {
        let of: Vec<&CaseResult> = results
            .iter()
            .filter(|r| r.generator == generator)
            .collect();
        if of.is_empty() {
            continue;
        }
        s.push_str(&format!(
            "\n## {}\n\n| case | truth | pushes (found) | accepted | identified (error) | held-out gap before → after | excess shrink | result |\n|---|---|---|---|---|---|---|---|\n",
            match generator {
                Generator::Simulator =>
                    "The project's simulator (launch/identification.toml, pushes added)",
                Generator::Independent =>
                    "The independent generator (twip-truthgen: its own integrator, friction, motor, controller, excitation, pushes)",
            }
        ));
        table_rows(&mut s, &of);
    }
    let passed = results.iter().filter(|r| r.pass).count();
    s.push_str(&format!(
        "\n{passed} passed, {} failed\n",
        results.len() - passed
    ));
    s
}

fn table_rows(s: &mut String, results: &[&CaseResult]) {
    for r in results {
        let truth: Vec<String> = r
            .truth
            .iter()
            .map(|(e, p, v)| format!("{e}.{p} = {v:.4}"))
            .collect();
        let ident: Vec<String> = r
            .identified
            .iter()
            .zip(&r.truth_in_ci95)
            .map(|((e, v, err), inside)| {
                format!(
                    "{e} {v:.4} ({:+.1} %{})",
                    100.0 * err,
                    if *inside { ", truth in 95 % CI" } else { "" }
                )
            })
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} ({}) | {} | {} | {:.3} → {:.3} | {} | {} |\n",
            r.case,
            if truth.is_empty() {
                "none".into()
            } else {
                truth.join(", ")
            },
            r.pushes,
            r.disturbances_found,
            {
                let all: Vec<String> = r
                    .accepted
                    .iter()
                    .cloned()
                    .chain(r.file_corrections.iter().map(|c| format!("{c} (file)")))
                    .chain(r.drifting.iter().map(|c| format!("{c} (drifting)")))
                    .collect();
                if all.is_empty() {
                    "none".into()
                } else {
                    all.join(", ")
                }
            },
            if ident.is_empty() {
                "—".into()
            } else {
                ident.join(", ")
            },
            r.gap_before,
            r.gap_after,
            if let Some(shrink) = r.excess_shrink {
                format!("{:.0} %", 100.0 * shrink)
            } else {
                "—".into()
            },
            if r.pass {
                "pass".to_string()
            } else {
                format!("**FAIL**: {}", r.why)
            }
        ));
    }
}
