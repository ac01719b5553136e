//! The report: its types (serialised as the `--json` output), its Markdown form, and the
//! series behind its figures.

use crate::Options;
use crate::effects::{EffectParams, library};
use crate::predictor::Predictor;
use crate::prepared::{Prepared, window_starts};
use crate::rigid::ErrorSums;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use twip_model::Params;
use twip_model::runlog::RunLog;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Gap {
    pub tilt: f64,
    pub tilt_rate: f64,
    pub encoder_angle: f64,
    pub total: f64,
}

impl Gap {
    pub(crate) fn of(s: &ErrorSums, std: &[f64; 3]) -> Gap {
        let n = s.nrmse(std);
        Gap {
            tilt: n[0],
            tilt_rate: n[1],
            encoder_angle: n[2],
            total: s.total(std),
        }
    }
}

crate::significance::ranked!(EffectResult);

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EffectResult {
    pub name: String,
    /// An unmodelled effect, or a value of the parameter file that is off.
    #[serde(default)]
    pub class: crate::effects::Class,
    pub accepted: bool,
    /// Position in the ranking: accepted effects first, then by held-out gain (1 = best).
    pub rank: usize,
    /// The parameter that sizes the effect (the others, if any, are its form's).
    pub parameter: String,
    pub parameters: BTreeMap<String, f64>,
    pub units: BTreeMap<String, String>,
    pub ci95: BTreeMap<String, [f64; 2]>,
    /// Held-out total NRMSE removed by adding this effect (to those accepted before it).
    pub heldout_gain: f64,
    /// Whether that gain is significant across held-out blocks (99 %).
    pub significant: bool,
    /// The parameter sits on a bound of its physical range: the effect would need a value the
    /// library does not allow (e.g. damping too large for viscous friction).
    pub at_bound: bool,
}

impl EffectResult {
    /// The sizing parameter's name, value, unit and 95 % interval.
    pub fn main(&self) -> (&str, f64, &str, [f64; 2]) {
        let p = self.parameter.as_str();
        (
            p,
            self.parameters.get(p).copied().unwrap_or(f64::NAN),
            self.units.get(p).map(String::as_str).unwrap_or(""),
            self.ci95.get(p).copied().unwrap_or([f64::NAN; 2]),
        )
    }

    /// The form's parameters, "name = value unit, …" (empty without any).
    pub fn shape_text(&self) -> String {
        self.parameters
            .iter()
            .filter(|(k, _)| **k != self.parameter)
            .map(|(k, v)| {
                let unit = self.units.get(k).map(String::as_str).unwrap_or("");
                format!("{k} = {v:.4} {unit}").trim_end().to_string()
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A value of the parameter file that the log says is off.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FileCorrection {
    /// The candidate that found it (`body_mass`, …).
    pub candidate: String,
    /// The file's key, `section.key`.
    pub key: String,
    pub unit: String,
    pub file_value: f64,
    /// The value the log says the robot has, and its 95 % interval.
    pub log_value: f64,
    pub ci95: [f64; 2],
}

impl FileCorrection {
    /// The correction of an accepted parameter-file candidate's result `r` for file `p`.
    pub(crate) fn of(r: &EffectResult, p: &Params) -> Option<FileCorrection> {
        let kind = crate::effects::EffectKind::from_name(&r.name)?;
        let (_, x, _, ci) = r.main();
        let (key, unit, file, actual) = kind.file_entry(p, x)?;
        let (_, _, _, lo) = kind.file_entry(p, ci[0])?;
        let (_, _, _, hi) = kind.file_entry(p, ci[1])?;
        Some(FileCorrection {
            candidate: r.name.clone(),
            key: key.into(),
            unit: unit.into(),
            file_value: file,
            log_value: actual,
            ci95: [lo.min(hi), lo.max(hi)],
        })
    }

    /// "body.body_mass_kg = 3.5 kg in the file; the log says 3.85 kg (95 % interval …)".
    pub fn summary(&self) -> String {
        format!(
            "`{}` = {} {u} in the file; the log says {:.4} {u} (95 % interval {:.4}…{:.4}; {:+.1} %)",
            self.key,
            self.file_value,
            self.log_value,
            self.ci95[0],
            self.ci95[1],
            100.0 * (self.log_value / self.file_value - 1.0),
            u = self.unit
        )
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Regime {
    pub regime: String,
    pub windows: usize,
    pub nrmse_total: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Window {
    pub start_s: f64,
    pub end_s: f64,
    pub nrmse_total: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Band {
    pub band_hz: [f64; 2],
    /// Share of the nominal tilt-rate residual's power in this band.
    pub power_share: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    /// The fall the log ended in, cut off before the diagnosis ([`crate::usable`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall: Option<crate::usable::Fall>,
    /// The parameter file's physical values fitted first, when the nominal model was far off
    /// ([`crate::physical`]); empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub physical: Vec<crate::physical::PhysicalValue>,
    /// The diagnosis is of the file with those values (its final model was materially
    /// better than the file's own).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub physical_accepted: bool,
    /// Corrected held-out NRMSE: the file's nominal, the fitted file's nominal, the file's
    /// final model, the fitted file's final model.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub physical_gaps: Vec<f64>,
    /// How the log's time stamps were read: jitter put on the grid, missing rows filled
    /// ([`crate::usable::regular`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_base: Option<crate::usable::TimeBase>,
    /// Another run's model on this log (`--given`): (its report's path, what it does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub carried_over: Option<(String, CarriedOver)>,
    /// Effects whose value trends over the run ([`crate::drift`]): every significant trend,
    /// the accepted one (at most one) part of the final model and its gaps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub drift: Vec<crate::drift::Drift>,
    /// Pairs of effects the log cannot tell apart ([`crate::confound`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub confounded: Vec<Confounded>,
    /// The parameter file's supply, V (what a deadzone is judged against).
    #[serde(default, skip_serializing)]
    pub supply_v: f64,
    /// The rotors' inertia at the wheel the backlash candidate had, kg·m², and whether the
    /// parameter file stated it (else it was assumed): what a gap's width rests on.
    #[serde(default, skip_serializing)]
    pub rotor_inertia: (f64, bool),
    pub rows_used: usize,
    pub rows_dropped: usize,
    pub dropped: Vec<String>,
    pub dt_s: f64,
    pub horizon_s: f64,
    pub split: String,
    pub gap_before: Gap,
    pub gap_after: Gap,
    /// The same with each held-out window's initial state corrected by least squares on the
    /// window (multiple shooting): the model's own error plus measurement noise, without the
    /// re-initialisation's. The verdict compares this with the noise floor.
    pub gap_before_corrected: Gap,
    pub gap_after_corrected: Gap,
    /// A substantial gap remains that no candidate explains.
    pub unexplained: bool,
    pub unexplained_reason: String,
    /// Noise floor of the NRMSE: each signal's measurement noise (model-free, from second
    /// differences of the log) over its standard deviation, averaged like the total: what a
    /// perfect model with perfect initial states would leave.
    pub noise_floor_total: f64,
    pub effects: Vec<EffectResult>,
    /// The accepted unmodelled effects (the parameter file's values that are off are in
    /// `parameter_file`).
    pub accepted: Vec<String>,
    /// Values of the parameter file the log says are off: accepted candidates of the
    /// parameter-file class, in the file's terms.
    #[serde(default)]
    pub parameter_file: Vec<FileCorrection>,
    /// Effects whose every step was a significant gain but which together removed too
    /// little of a gap that stays unexplained to be taken as on the robot (see
    /// `significance::STAND_IN_SHARE`): not accepted.
    #[serde(default)]
    pub stand_ins: Vec<String>,
    /// Effects known before this log (from a drive report), part of the nominal model:
    /// (effect, parameter, value).
    #[serde(default)]
    pub known: Vec<(String, String, f64)>,
    /// Sparse disturbances found in the log (pushes, bumps): part of where the gap lies,
    /// left out of the fit and the tests (see [`crate::disturbance`]).
    pub disturbances: Vec<crate::disturbance::Disturbance>,
    /// Their windows were left out of the fit and the tests (not with `keep_disturbances`).
    pub disturbances_left_out: bool,
    pub regimes: Vec<Regime>,
    pub worst_windows: Vec<Window>,
    pub bands: Vec<Band>,
    /// Residual tests of the final model, and of the nominal model (for comparison: what
    /// the tests see of the gap before).
    pub residuals: ResidualTests,
    pub residuals_nominal: ResidualTests,
    pub notes: Vec<String>,
}

/// Two effects the log cannot tell apart ([`crate::confound`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Confounded {
    /// (effect, parameter, value at the best profile point, the range of the values the
    /// held-out blocks do not reject), the first one accepted.
    pub first: (String, String, f64, [f64; 2]),
    pub second: (String, String, f64, [f64; 2]),
    /// The profile: (first's value re-fitted, second's value held, held-out NRMSE).
    pub profile: Vec<(f64, f64, f64)>,
    /// Both are in the final model (else the second was fitted only for this check).
    pub both_accepted: bool,
}

impl Confounded {
    pub fn describe(&self) -> String {
        let (a, ap, av, ac) = &self.first;
        let (b, bp, bv, bc) = &self.second;
        format!(
            "`{a}` and `{b}` are confounded on this log: with {b}.{bp} held anywhere in [{:.5}, {:.5}] and {a} re-fitted ({a}.{ap} then in [{:.5}, {:.5}]), the held-out blocks cannot tell the pair from the best one ({a}.{ap} = {av:.5}, {b}.{bp} = {bv:.5}); {}",
            bc[0],
            bc[1],
            ac[0],
            ac[1],
            if self.both_accepted {
                "both are in the final model, their intervals span these ranges".to_string()
            } else {
                format!(
                    "the selection took {a} alone, and its interval spans that range: what is {a} here may be partly {b}"
                )
            }
        )
    }
}

/// Cross-run validation ([`crate::carry`]): what another run's model does on this log's held-out blocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarriedOver {
    /// What was carried: `key = value` of the physical values, `effect.parameter = value` of
    /// the accepted effects and corrections.
    pub carried: Vec<String>,
    /// Corrected held-out NRMSE of this log: the parameter file's nominal model, the other
    /// run's model, and the noise floor.
    pub gap_nominal: f64,
    pub gap_given: f64,
    pub noise_floor: f64,
    /// The share of this log's gap above the noise floor the other run's model removes
    /// (negative: it makes this log worse).
    pub removed: f64,
}

impl CarriedOver {
    pub fn describe(&self, from: &str) -> String {
        format!(
            "the model of {from} ({}) on this log's held-out blocks: corrected NRMSE {:.4} against the parameter file's {:.4} (noise floor {:.4}): it removes {:.0} % of this log's gap above the noise floor",
            if self.carried.is_empty() {
                "nothing accepted".to_string()
            } else {
                self.carried.join(", ")
            },
            self.gap_given,
            self.gap_nominal,
            self.noise_floor,
            100.0 * self.removed
        )
    }
}

/// Is what remains noise? Residual: the tilt-rate prediction error halfway through the
/// horizon after the window's initial-state correction, one per window, a window every
/// fifth of a horizon. A model that has captured the dynamics leaves measurement noise:
/// uncorrelated from one residual to the next, and with the voltage at the window start.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResidualTests {
    pub samples: usize,
    /// Spacing of the residuals, s.
    pub spacing_s: f64,
    /// Autocorrelation at lags 1…`RESIDUAL_LAGS` spacings.
    pub autocorrelation: Vec<f64>,
    /// Ljung–Box statistic of those lags, and its 99 % quantile (χ² with as many degrees of
    /// freedom as lags).
    pub ljung_box: f64,
    pub ljung_box_99: f64,
    /// Cross-correlation with the voltage at the window start, lags 0…`RESIDUAL_LAGS`, both
    /// prewhitened by the voltage's AR(2) filter.
    pub input_crosscorrelation: Vec<f64>,
    /// n·Σ cross-correlation² (χ² with lags + 1 degrees of freedom if independent) and its
    /// 99 % quantile.
    pub input_statistic: f64,
    pub input_statistic_99: f64,
    /// The Ljung–Box statistic is below its 99 % quantile.
    pub white: bool,
    /// The input statistic is below its 99 % quantile.
    pub independent_of_input: bool,
}

/// Lags of the residual tests (in residual spacings).
pub const RESIDUAL_LAGS: usize = 10;

/// A Markdown summary of a report.
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    s.push_str("# twip diagnose\n\n");
    s.push_str(&format!(
        "{} rows at {:.1} ms ({} dropped); horizon {:.0} ms; {}.\n\n",
        r.rows_used,
        r.dt_s * 1e3,
        r.rows_dropped,
        r.horizon_s * 1e3,
        r.split
    ));
    if let Some(b) = &r.time_base {
        s.push_str(&format!("**Time base**: {}.\n\n", b.describe(r.dt_s)));
    }
    if let Some(f) = &r.fall {
        s.push_str(&format!("**Fall**: {}.\n\n", f.describe()));
    }
    s.push_str(&physical_section(r));
    if let Some((from, c)) = &r.carried_over {
        s.push_str(&format!("**Carried over**: {}.\n\n", c.describe(from)));
    }
    if !r.known.is_empty() {
        s.push_str(&format!(
            "Known before this log (the drive report's effects, in the nominal model and not candidates): {}.\n\n",
            r.known
                .iter()
                .map(|(n, k, v)| format!("{n}.{k} = {v:.5}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    s.push_str(
        "| held-out NRMSE | tilt | tilt_rate | encoder_angle | total |\n|---|---|---|---|---|\n",
    );
    for (name, g) in [
        ("nominal model", &r.gap_before),
        ("with accepted effects", &r.gap_after),
        ("nominal, initial states corrected", &r.gap_before_corrected),
        ("accepted, initial states corrected", &r.gap_after_corrected),
    ] {
        s.push_str(&format!(
            "| {name} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            g.tilt, g.tilt_rate, g.encoder_angle, g.total
        ));
    }
    s.push_str(&format!(
        "\nnoise floor (measurement noise, from second differences): {:.4}\n\n",
        r.noise_floor_total
    ));
    // The file's values that are off first: what a user fixes before anything else.
    if !r.parameter_file.is_empty() {
        s.push_str("**Your parameter file is off** (not unmodelled effects: the model has these, at other values):\n\n");
        for c in &r.parameter_file {
            s.push_str(&format!("- {}\n", c.summary()));
        }
        s.push('\n');
    }
    s.push_str(&effects_table(r));
    s.push_str(&drift_section(r));
    for c in &r.confounded {
        s.push_str(&format!("\n**Confounded**: {}.\n", c.describe()));
    }
    s.push_str(&format!(
        "\n**{}**: {}\n",
        if r.unexplained {
            "Unexplained gap"
        } else {
            "Explained"
        },
        r.unexplained_reason
    ));
    for (which, t) in [
        ("the nominal model", &r.residuals_nominal),
        ("the final model", &r.residuals),
    ] {
        s.push_str(&format!(
        "\nResiduals of {which} (tilt rate halfway through the horizon, initial state corrected, {} samples {:.0} ms apart): {} (Ljung–Box {:.1} vs {:.1} at 99 %, lags 1–{}), {} (n·Σr² {:.1} vs {:.1} at 99 %, lags 0–{}).\n",
        t.samples,
        t.spacing_s * 1e3,
        if t.white {
            "white"
        } else {
            "NOT white (structure remains)"
        },
        t.ljung_box,
        t.ljung_box_99,
        RESIDUAL_LAGS,
        if t.independent_of_input {
            "uncorrelated with the input"
        } else {
            "CORRELATED with the input"
        },
        t.input_statistic,
        t.input_statistic_99,
        RESIDUAL_LAGS,
    ));
    }
    s.push_str(&where_the_gap_lies(r));
    if !r.dropped.is_empty() {
        s.push_str("\nDropped rows:\n\n");
        for d in &r.dropped {
            s.push_str(&format!("- {d}\n"));
        }
    }
    for n in r.notes.iter().filter(|n| !n.is_empty()) {
        s.push_str(&format!("\n_{n}_\n"));
    }
    s
}

/// The effects that drift over the run, when a trend was found.
fn drift_section(r: &Report) -> String {
    let mut s = String::new();
    for d in &r.drift {
        if d.accepted {
            s.push_str(&format!(
                "\n**Drift**: {}. The final model has it drifting (the gaps above are with it); a constant value is no measurement of this effect. Values per identification block: {}.\n",
                d.describe(),
                d.blocks
                    .iter()
                    .map(|(t, v)| format!("{v:.4} at {t:.1} s"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        } else {
            s.push_str(&format!(
                "\n**A trend, not accepted**: {}: {}.\n",
                d.describe(),
                d.why_not
            ));
        }
    }
    s
}

/// The parameter file's physical values fitted first, when they were.
fn physical_section(r: &Report) -> String {
    let mut s = String::new();
    if r.physical.is_empty() {
        return s;
    }
    let g = |k: usize| r.physical_gaps.get(k).copied().unwrap_or(f64::NAN);
    s.push_str(&format!(
        "**The parameter file is far off** (the nominal model's corrected held-out NRMSE {:.4} is over {:.0}× the noise floor {:.4}): its physical values, fitted first (those the held-out blocks ask to change), make it {:.4}; with the effects below, {:.4} against {:.4} from the file as written. {}\n\n",
        g(0),
        crate::physical::GROSS_GAP_RATIO,
        r.noise_floor_total,
        g(1),
        g(3),
        g(2),
        if r.physical_accepted {
            "The diagnosis below is of the file with these values."
        } else {
            "Not kept (no material gain over the file's own diagnosis): the diagnosis below is of the file as written."
        }
    ));
    for line in crate::physical::describe(&r.physical) {
        s.push_str(&format!("- {line}\n"));
    }
    s.push('\n');
    s
}

/// A deadzone accepted beyond this share of the supply is named implausible.
pub const IMPLAUSIBLE_DEADZONE_SHARE: f64 = 0.1;

/// The table of every candidate: rank, acceptance, value, interval, gain, significance.
fn effects_table(r: &Report) -> String {
    let mut s = String::new();
    s.push_str("| rank | effect | accepted | parameter | 95 % interval | held-out gain | significant |\n|---|---|---|---|---|---|---|\n");
    for e in &r.effects {
        let (p, v, unit, ci) = e.main();
        let shape = e.shape_text();
        s.push_str(&format!(
            "| {} | {}{} | {} | {p} = {v:.5} {unit}{} | [{:.5}, {:.5}] | {:+.4} | {}{} |\n",
            e.rank,
            e.name,
            if e.class == crate::effects::Class::ParameterFile {
                " (parameter file)"
            } else {
                ""
            },
            if e.accepted {
                "**yes**"
            } else if r.stand_ins.contains(&e.name) {
                "no (stand-in)"
            } else {
                "no"
            },
            if shape.is_empty() {
                String::new()
            } else {
                format!(" ({shape})")
            },
            ci[0],
            ci[1],
            e.heldout_gain,
            if e.significant { "yes" } else { "no" },
            if e.at_bound { " (at its bound)" } else { "" }
        ));
    }
    for e in r
        .effects
        .iter()
        .filter(|e| e.accepted && e.name == "deadzone")
    {
        let v = e.parameters.get(&e.parameter).copied().unwrap_or(0.0);
        let supply = r.supply_v;
        if supply > 0.0 && v > IMPLAUSIBLE_DEADZONE_SHARE * supply {
            s.push_str(&format!(
                "\n**Implausible**: a deadzone of {v:.2} V is {:.0} % of the {supply:.1} V supply, where a motor driver's is a fraction of a volt: at this robot's wheel speeds a torque constant that is off, back-EMF or the gearbox's friction reads like one. Check the parameter file's motor constants first (a stall test gives Kt and R, a free-running test Ke).\n",
                100.0 * v / supply
            ));
        }
    }
    for e in r
        .effects
        .iter()
        .filter(|e| e.accepted && e.name == "backlash")
    {
        s.push_str(&gap_width_rests_on_the_rotor(e, r.rotor_inertia));
    }
    for e in r.effects.iter().filter(|e| e.accepted && e.at_bound) {
        let v = e.parameters.get(&e.parameter).copied().unwrap_or(f64::NAN);
        s.push_str(&format!(
            "\n**At a bound**: `{}` = {v:.5} {} sits at an end of the range searched: the log asks for more than that effect can physically be, so it most likely stands in for something the model lacks (or the parameter file is off); its interval is no measurement of it.\n",
            e.name,
            e.units.get(&e.parameter).map(String::as_str).unwrap_or(""),
        ));
    }
    s
}

/// An accepted gear gap's caveat: inside the gap the motor torque moves only the rotors, and
/// the log fixes the width times their inertia `j` (the momentum they bring to each contact),
/// not either alone (the self-check's `backlash_lighter_rotor`: rotors of 0.3–0.6 × the
/// assumed inertia, the width found × that share within 9 % on both generators).
fn gap_width_rests_on_the_rotor(e: &EffectResult, (j, stated): (f64, bool)) -> String {
    let w = e.parameters.get(&e.parameter).copied().unwrap_or(f64::NAN);
    let ci = e.ci95.get(&e.parameter).copied().unwrap_or([f64::NAN; 2]);
    let which = if stated {
        format!(
            "With the parameter file's {j} kg·m² (`[motor] reflected_rotor_inertia_kgm2`) the width is {w:.5} rad."
        )
    } else {
        format!(
            "The parameter file states no `[motor] reflected_rotor_inertia_kgm2`: the width above assumes {j} kg·m². With your motors' value J (each rotor's inertia × the gear ratio², both motors) the width is {:.3e} / J rad; state J in the file to have it fitted with it.",
            w * j
        )
    };
    format!(
        "\n**A gear gap's width rests on the rotors' inertia**: inside the gap the motor torque moves only the rotors, and the log fixes the width times their inertia at the wheel, {:.3e} rad·kg·m² (95 % {:.3e}…{:.3e}), not either alone. {which}\n",
        w * j,
        ci[0] * j,
        ci[1] * j,
    )
}

/// Where the nominal gap lies: disturbances, regimes, bands, the worst windows.
fn where_the_gap_lies(r: &Report) -> String {
    let mut s = String::new();
    s.push_str("\nWhere the nominal gap lies:\n\n");
    for d in &r.disturbances {
        s.push_str(&format!(
            "- a disturbance {}\n",
            d.summary(r.disturbances_left_out)
        ));
    }
    for g in &r.regimes {
        s.push_str(&format!(
            "- {}: NRMSE {:.4} ({} windows)\n",
            g.regime, g.nrmse_total, g.windows
        ));
    }
    for b in &r.bands {
        s.push_str(&format!(
            "- tilt-rate residual {:.1}–{:.1} Hz: {:.1} % of its power\n",
            b.band_hz[0],
            b.band_hz[1],
            100.0 * b.power_share
        ));
    }
    for w in &r.worst_windows {
        s.push_str(&format!(
            "- worst window {:.3}–{:.3} s: NRMSE {:.4}\n",
            w.start_s, w.end_s, w.nrmse_total
        ));
    }
    s
}

/// Series behind the report's figures.
#[derive(Debug, Clone, Default)]
pub struct PlotData {
    /// Worst windows of the nominal model: (t, measured tilt rate, predicted before, after).
    pub windows: Vec<Vec<(f64, f64, f64, f64)>>,
    /// (t, tilt-rate residual halfway through the horizon) before and after.
    pub residual_before: Vec<(f64, f64)>,
    pub residual_after: Vec<(f64, f64)>,
    /// (|θ1' − θ2'| at the window start, window NRMSE) before and after.
    pub speed_before: Vec<(f64, f64)>,
    pub speed_after: Vec<(f64, f64)>,
    /// (t, external generalised force E, N·m) every 10 ms: what the disturbances are found in
    /// (see [`crate::disturbance`]).
    pub external_torque: Vec<(f64, f64)>,
}

/// The accepted effects of a report as predictor parameters.
pub fn accepted_params(r: &Report, p: &Params) -> EffectParams {
    let mut e = known_params(r, p);
    for c in library(p) {
        if let Some(res) = r.effects.iter().find(|x| x.name == c.name() && x.accepted)
            && let Some(v) = res.parameters.get(c.parameter)
        {
            (c.set)(&mut e, *v);
            for s in c.shape {
                if let Some(v) = res.parameters.get(s.parameter) {
                    (s.set)(&mut e, *v);
                }
            }
        }
    }
    e
}

/// The effects a report took as known (its nominal model's), as predictor parameters.
pub fn known_params(r: &Report, p: &Params) -> EffectParams {
    let mut e = EffectParams::default();
    for c in library(p) {
        if let Some((_, _, v)) = r
            .known
            .iter()
            .find(|(n, k, _)| n == c.name() && k == c.parameter)
        {
            (c.set)(&mut e, *v);
        }
    }
    crate::effects::nominal_effects(p, &e)
}

impl Report {
    /// The parameter file `p` its effects were fitted against: with the physical values put
    /// in where the diagnosis kept them ([`crate::physical`]), else `p`.
    pub fn fitted_params(&self, p: &Params) -> Params {
        if self.physical_accepted {
            crate::physical::applied(&self.physical, p)
        } else {
            p.clone()
        }
    }

    /// The names of the effects that drift in the final model (at most one).
    pub fn drifting(&self) -> Vec<String> {
        self.drift
            .iter()
            .filter(|d| d.accepted)
            .map(|d| d.name.clone())
            .collect()
    }
}

/// Recomputes the series of the figures for a diagnosed log.
pub fn plot_data(log: &RunLog, params: &Params, o: &Options, r: &Report) -> PlotData {
    let params = &r.fitted_params(params);
    let (log, _, _) = crate::usable::usable(log, o.fall_cutoff_rad);
    let mut d = Prepared::new(&log, params);
    if o.keep_disturbances {
        d.keep_disturbances();
    }
    let pred = Predictor::new(&d, params);
    let h = ((o.horizon_s / d.dt).round() as usize).max(2);
    let after = accepted_params(r, params);
    let nominal = known_params(r, params);
    let mut p = PlotData::default();
    let stride = (d.len() / 2000).max(h / 5).max(1);
    let mut buf_b = Vec::with_capacity(h);
    let mut buf_a = Vec::with_capacity(h);
    for i in window_starts(&d, 0, d.len(), stride, h) {
        buf_b.clear();
        buf_a.clear();
        let sb = pred.window(&nominal, i, h, Some(&mut buf_b));
        let sa = pred.window(&after, i, h, Some(&mut buf_a));
        let k = (h / 2)
            .min(buf_b.len().saturating_sub(1))
            .min(buf_a.len().saturating_sub(1));
        if buf_b.is_empty() || buf_a.is_empty() {
            continue;
        }
        p.residual_before.push((d.t[i + k + 1], buf_b[k][1]));
        p.residual_after.push((d.t[i + k + 1], buf_a[k][1]));
        let rel = (d.x0[i][1] - d.x0[i][3]).abs();
        p.speed_before.push((rel, sb.total(&d.std)));
        p.speed_after.push((rel, sa.total(&d.std)));
    }
    let every = ((0.01 / d.dt).round() as usize).max(1);
    p.external_torque = (0..d.len())
        .step_by(every)
        .map(|k| (d.t[k], d.external_torque[k]))
        .collect();
    for w in r.worst_windows.iter().take(3) {
        let i = d.t.partition_point(|&t| t < w.start_s);
        if i + 1 >= d.len() {
            continue;
        }
        buf_b.clear();
        buf_a.clear();
        pred.window(&nominal, i, h, Some(&mut buf_b));
        pred.window(&after, i, h, Some(&mut buf_a));
        let series = buf_b
            .iter()
            .zip(&buf_a)
            .enumerate()
            .map(|(j, (b, a))| {
                let y = d.y[i + j + 1][1];
                (d.t[i + j + 1], y, y - b[1], y - a[1])
            })
            .collect();
        p.windows.push(series);
    }
    p
}
