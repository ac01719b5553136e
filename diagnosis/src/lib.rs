//! Sim-to-real gap diagnosis of a run log: how big the nominal model's gap is, where it lies,
//! which unmodelled effect causes it, and how far it shrinks once that effect is added —
//! judged on held-out parts of the log. Pure library code: a log and parameters in, a report
//! out.
//!
//! Method.
//! - Gap: the nominal model's k-step-ahead prediction error (multiple shooting, horizon
//!   [`Options::horizon_s`]) as NRMSE per signal — RMS error over the signal's standard
//!   deviation — and their mean as the total.
//! - Split by time: alternating blocks of [`Options::block_s`]; even blocks identify, odd blocks
//!   are held out. Every window lies inside one block.
//! - Candidates: each effect of the library is fitted alone (bounded, physical parameter; grid
//!   then Brent's method on the identification windows), on top of the effects
//!   accepted so far. The fit's cost weights each signal by its noise (the one-step error)
//!   and projects out the part of each window's error that a better initial state would
//!   remove ([`projection::InitProjection`]): without it, the noise of the re-initialised states
//!   of an unstable model biases every fit towards extra damping, lag and delay; ranked by how much of the held-out gap it removes; the best is accepted
//!   if its held-out gain is significant (paired across held-out blocks, 99 %), then the
//!   remaining candidates are tried again, until none is.
//! - Back-EMF and viscous friction are the same regressor (damping on θ1' − θ2'); they are
//!   told apart by physical bounds: see [`BACK_EMF_RANGE`].
//! - Backlash is a gear gap with its own rotor state and a compliant contact whose stiffness
//!   and damping ratio are fitted with the width; an observer estimates the rotor's place in
//!   the gap at each window start: see [`gear`].

//!
//! The pipeline, one module per stage, each depending only on those before it:
//! [`prepared`] (the log, immutable) → [`effects`] (what the candidates are) → [`rigid`]
//! (the nominal model and the input chain) → [`gear`] (the gap's form and its observer) →
//! [`predictor`] (prediction windows; owns the observer's cache) → [`projection`] (the
//! initial-state correction: the fit's cost) → [`split`] (identification and held-out
//! blocks) → [`fit`] → [`select`] (stepwise selection) → [`confound`] (joint fits of the
//! pairs whose signatures overlap) → [`drift`] (an effect whose value
//! trends over the run, on top of the selection's model) → [`assess`] (significance, residual
//! tests, intervals, where the gap lies, verdict) → [`report`].
//!
//! Beside it, [`yaw`]: a driving log's heading and yaw rate against the turning model
//! (kinematics from the wheel speeds, the yaw lag from the voltage difference).

pub mod assess;
pub mod carry;
pub mod confound;
pub mod disturbance;
pub mod drift;
pub mod drive;
pub mod effects;
pub mod error;
pub mod fit;
pub mod gear;
pub mod physical;
pub mod plausible;
pub mod predictor;
pub mod prepared;
pub mod projection;
pub mod report;
pub mod rigid;
pub mod sandwich;
pub mod select;
pub mod significance;
pub mod split;
pub(crate) mod stepwise;
pub mod usable;
pub(crate) mod verdict;
pub mod yaw;

pub use error::DiagnoseError;

pub use effects::{
    BACK_EMF_RANGE, Candidate, EffectKind, EffectParams, Shape, library, motor_back_emf,
};
pub use report::{
    Band, EffectResult, Gap, PlotData, RESIDUAL_LAGS, Regime, Report, ResidualTests, Window,
    accepted_params, markdown, plot_data,
};
pub use split::min_log_s;

use predictor::Predictor;
use prepared::Prepared;
use twip_model::Params;
use twip_model::runlog::RunLog;

/// 1σ of the initial-state estimates [θ1, θ1', θ2, θ2'] (rad, rad/s): the prior of the
/// initial-state correction in the fit's cost.
pub const X0_STD: [f64; 4] = [0.003, 0.05, 0.003, 0.01];

/// A gap is unexplained when the corrected held-out NRMSE exceeds the noise floor by more
/// than this share of it; or by more than [`UNEXPLAINED_EXCESS_STRUCTURED`] with residuals
/// that are not noise.
pub const UNEXPLAINED_EXCESS: f64 = 0.2;
pub const UNEXPLAINED_EXCESS_STRUCTURED: f64 = 0.05;

#[derive(Debug, Clone)]
pub struct Options {
    /// Prediction horizon, s.
    pub horizon_s: f64,
    /// Length of the alternating identification / held-out blocks, s.
    pub block_s: f64,
    /// Window starts this often while fitting, s (50 samples at 1 kHz; see
    /// [`Options::stride`]).
    pub stride_s: f64,
    /// Stop after accepting this many effects.
    pub max_effects: usize,
    /// Keep the windows that overlap a disturbance in the fit and the tests (they are still
    /// found and reported): to see what leaving them out changes.
    pub keep_disturbances: bool,
    /// Effects known before this log (a drive diagnosis found them, `--drive`): part of the
    /// nominal model, no longer candidates. Default: none.
    pub known: EffectParams,
    /// A tilt past this is a fall, rad: the log is cut where it began ([`usable::cut_fall`]).
    /// The controller's default cut-off.
    pub fall_cutoff_rad: f64,
    /// Fit the parameter file's physical values first when the nominal model is far off
    /// ([`physical`]). Default: yes.
    pub fit_physical: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            horizon_s: 0.25,
            block_s: 1.0,
            stride_s: 0.05,
            max_effects: 3,
            keep_disturbances: false,
            known: EffectParams::default(),
            fall_cutoff_rad: 0.6,
            fit_physical: true,
        }
    }
}

impl Options {
    /// Window starts every this many samples at step `dt`: [`Options::stride_s`], at least 1.
    pub fn stride(&self, dt: f64) -> usize {
        ((self.stride_s / dt).round() as usize).max(1)
    }
}

/// Diagnoses a log against the nominal model of `params`. `progress(done, total, what)` is
/// called while fitting.
pub fn diagnose(
    log: &RunLog,
    params: &Params,
    o: &Options,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Report, DiagnoseError> {
    // Stamps on the period's grid, missing rows filled.
    let (regular, time_base) = usable::regular(log);
    // Units and rate first, on the whole log (a tilt in degrees passes a fall's cut-off at
    // once): a slip there would be fitted as an effect.
    let mut unit_warnings = plausible::check(&regular, params, o)?;
    // A fall is no gap: the log ends where it began (and the warnings are of what is left:
    // the fall's saturated commands are cut with it).
    let (log, fall) = usable::cut_fall(&regular, o.fall_cutoff_rad);
    let log = &*log;
    if fall.is_some()
        && let Ok(w) = plausible::check(log, params, o)
    {
        unit_warnings = w;
    }
    let with_fall = |e: DiagnoseError| match &fall {
        Some(f) => e.with_context(&f.describe()),
        None => e,
    };
    let mut report =
        diagnose_as_given(log, params, o, unit_warnings.clone(), progress).map_err(with_fall)?;
    report.fall = fall.clone();
    report.time_base = time_base.clone();
    let floor = report.noise_floor_total;
    // Only a gross gap that the effects leave unexplained: one they explain is no parameter
    // file error (back-EMF of 0.94 N·m·s/rad on the thesis's file makes 10× the floor, and
    // the physical stage then cost 5 s of a 60 s log's 7 s to be discarded).
    let gross = report.gap_before_corrected.total > physical::GROSS_GAP_RATIO * floor;
    if !(o.fit_physical && gross && report.unexplained) {
        return Ok(report);
    }
    // A gross parameter-file error named first: the file's physical values fitted, and the
    // diagnosis again from them, kept when its final model is materially better (a tenth
    // of what the file's leaves above the noise floor): an unmodelled effect the file's
    // diagnosis found is then no parameter-file error.
    let (fitted, values) = physical_values(log, params, o)?;
    if values.is_empty() {
        // No value the held-out blocks ask to change: the file's diagnosis stands.
        return Ok(report);
    }
    let mut again = diagnose_as_given(log, &fitted, o, unit_warnings, progress)?;
    again.fall = fall;
    again.time_base = time_base;
    let excess = (report.gap_after_corrected.total - floor).max(0.0);
    let accepted =
        again.gap_after_corrected.total < report.gap_after_corrected.total - 0.1 * excess;
    let gaps = [
        report.gap_before_corrected.total,
        again.gap_before_corrected.total,
        report.gap_after_corrected.total,
        again.gap_after_corrected.total,
    ];
    let mut out = if accepted { again } else { report };
    out.physical = values;
    out.physical_accepted = accepted;
    out.physical_gaps = gaps.to_vec();
    Ok(out)
}

/// The parameter file's physical values fitted to the log ([`physical`]).
fn physical_values(
    log: &RunLog,
    params: &Params,
    o: &Options,
) -> Result<(Params, Vec<physical::PhysicalValue>), DiagnoseError> {
    let mut d = Prepared::new(log, params);
    if o.keep_disturbances {
        d.keep_disturbances();
    }
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let sp = split::split(&d, o, horizon, o.stride(d.dt));
    let fit = physical::PhysicalFit {
        d: &d,
        params,
        known: &o.known,
        horizon,
        weights: [0, 1, 2].map(|i| 1.0 / d.noise[i].powi(2).max(1e-18)),
        id: &sp.id,
        heldout_blocks: &sp.heldout_blocks,
        block_len: sp.block_len,
    };
    Ok(fit.fit())
}

/// The diagnosis against the parameter file as it is.
fn diagnose_as_given(
    log: &RunLog,
    params: &Params,
    o: &Options,
    mut unit_warnings: Vec<String>,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Report, DiagnoseError> {
    let mut d = Prepared::new(log, params);
    if o.keep_disturbances {
        d.keep_disturbances();
    }
    let pred = Predictor::new(&d, params);
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let sp = split::split(&d, o, horizon, o.stride(d.dt));
    pred.set_blocks(sp.block_len, sp.block_len.saturating_sub(horizon));
    if sp.id.len() < 20 || sp.heldout_blocks.len() < 3 {
        return Err(DiagnoseError::TooShort(split::too_short(&d, o, &sp)));
    }
    check_signals(&d)?;
    // The nominal model: the parameter file's (with its back-EMF where it says so), with the
    // effects known from elsewhere.
    let nominal = effects::nominal_effects(params, &o.known);

    // Noise floor: each signal's measurement noise, model-free (second differences), as
    // NRMSE. The weights of the fit's cost are its inverse variances.
    let floor = (0..3).map(|i| d.noise[i] / d.std[i]).sum::<f64>() / 3.0;
    let weights = [0, 1, 2].map(|i| 1.0 / d.noise[i].powi(2).max(1e-18));

    let projection = projection::InitProjection::new(params, &d, horizon, weights, X0_STD);
    let (before_sums, _) = split::heldout_sums(&pred, &nominal, &sp, horizon);
    let gap_before = Gap::of(&before_sums, &d.std);
    let lib = candidates(params, &nominal, &o.known);
    let fitter = fit::Fitter::new(&pred, &projection, &lib, &sp.id);
    let mut stepwise =
        select::Balancing::new(fitter, &pred, &lib, &sp, floor, o.max_effects, nominal);
    let mut sel = stepwise.run(params, progress);
    // Joint fits of the pairs whose signatures overlap (see [`confound`]).
    let mut check = confound::Check::new(&projection, &pred, &sp, &mut stepwise.fitter, floor);
    let confounded = check.pairs(&lib, &mut sel.kinds, &mut sel.accepted, &mut sel.results);
    let accepted = sel.accepted;
    // An effect that drifts over the run, on top of the final model (see [`drift`]).
    let drift_search = drift::DriftSearch::new(&projection, &pred, &sp, horizon, floor);
    let (drift, trend) = drift_search.run(&lib, &accepted, progress);
    // The final model's parameters for the windows `w` (their time, with a drift).
    let model_at = |w: &[usize]| match &trend {
        Some(t) => t.params(&accepted, drift_search.time_of(w)),
        None => accepted,
    };
    let (after_sums, _) = split::heldout_sums_by(&pred, &model_at, &sp, horizon);
    let gap_after = Gap::of(&after_sums, &d.std);
    // The verdict compares like with like: the held-out error with each window's initial
    // state corrected (what a right model leaves is then measurement noise) against the
    // measurement-noise floor. The raw k-step error also carries the re-initialisation's
    // error, which grows with gaps in the log and says nothing about the model.
    let all_heldout: Vec<usize> = sp.heldout_blocks.iter().flatten().copied().collect();
    // A gear gap's rotor start is corrected here too, as the bodies' initial state is (see
    // `RotorStart::Corrected`); the fit and the selection keep the observer's, one
    // prediction per window, and so do the residual tests below.
    let assessment = projection.rotor_corrected();
    let corrected =
        |e: &EffectParams| Gap::of(&assessment.cost_and_sums(&pred, e, &all_heldout).1, &d.std);
    let gap_before_corrected = corrected(&nominal);
    let gap_after_corrected = match trend {
        // Each held-out block with the drifting value at its time.
        Some(_) => corrected_by(&assessment, &pred, &sp, &model_at),
        None => corrected(&accepted),
    };
    // The residual tests keep the observer's rotor start: they look at windows every
    // 50 ms over the whole log, and correcting each one's rotor took 2.3 s of a 60 s
    // backlash log's diagnosis. Their whiteness then still sees the misplaced rotor's
    // impacts, which can call a gap fit unexplained when its corrected gap is within
    // 5–20 % above the floor (see `assess::verdict`).
    let residuals = assess::residual_tests_by(
        &projection,
        &pred,
        &|i| model_at(std::slice::from_ref(&i)),
        horizon,
    );
    let residuals_nominal = assess::residual_tests(&projection, &pred, &nominal, horizon);
    let floors: [f64; 3] = [0, 1, 2].map(|i| d.noise[i] / d.std[i]);
    let (unexplained, unexplained_reason) = assess::verdict(
        &gap_before_corrected,
        &gap_after_corrected,
        floor,
        floors,
        &residuals,
        &sel.kinds,
        (&sel.stand_ins, sel.stand_ins_removed),
    );
    let effects = ranked_results(
        sel.results,
        check,
        (&lib, &sel.kinds, &accepted),
        &confounded,
    );
    let (regimes, worst, bands) = assess::where_it_lies(&pred, &nominal, horizon);
    let parameter_file = effects
        .iter()
        .filter(|e| e.accepted && e.class == effects::Class::ParameterFile)
        .filter_map(|e| report::FileCorrection::of(e, params))
        .collect();
    unit_warnings.extend(clipped_note(&d, log, params));
    Ok(Report {
        fall: None,
        physical: vec![],
        physical_accepted: false,
        physical_gaps: vec![],
        carried_over: None,
        time_base: None,
        drift,
        confounded,
        supply_v: params.motor.supply_voltage_v,
        rotor_inertia: effects::rotor_inertia_stated(params),
        rows_used: d.len(),
        rows_dropped: log.dropped.len(),
        dropped: log.dropped.iter().take(20).map(|x| x.to_string()).collect(),
        dt_s: d.dt,
        horizon_s: horizon as f64 * d.dt,
        split: sp.describe(o.block_s),
        gap_before,
        gap_after,
        gap_before_corrected,
        gap_after_corrected,
        unexplained,
        unexplained_reason,
        noise_floor_total: floor,
        effects,
        accepted: sel
            .kinds
            .iter()
            .filter(|k| k.class() == effects::Class::UnmodelledEffect)
            .map(|k| k.name().to_string())
            .collect(),
        parameter_file,
        known: known_list(params, &o.known),
        stand_ins: sel.stand_ins.iter().map(|k| k.name().to_string()).collect(),
        disturbances: disturbance::describe(&d.t, &d.external_torque, d.dt, &d.disturbances),
        disturbances_left_out: !o.keep_disturbances,
        regimes,
        worst_windows: worst,
        bands,
        residuals,
        residuals_nominal,
        notes: notes(unit_warnings, params, &lib),
    })
}

/// Every candidate's result with its 95 % interval (for the model it was last fitted with),
/// ranked; the accepted effects' intervals joint and spanning the ranges of the pairs the
/// log cannot tell apart ([`confound`]) of the final model (`lib`, its kinds, its
/// parameters).
fn ranked_results(
    results: std::collections::BTreeMap<EffectKind, (EffectResult, EffectParams)>,
    check: confound::Check,
    (lib, kinds, accepted): (&[effects::Candidate], &[EffectKind], &EffectParams),
    confounded: &[report::Confounded],
) -> Vec<EffectResult> {
    let mut effects: Vec<EffectResult> = results
        .into_iter()
        .map(|(kind, (mut r, e))| {
            let c = check.fitter.candidate(kind);
            r.ci95.insert(
                c.parameter.to_string(),
                assess::confidence(check.proj, check.pred, check.split, c, &e),
            );
            r
        })
        .collect();
    check.intervals(lib, kinds, accepted, confounded, &mut effects);
    significance::rank(&mut effects);
    effects
}

/// The effects known before the log as (effect, parameter, value).
fn known_list(params: &Params, known: &EffectParams) -> Vec<(String, String, f64)> {
    effects::library(params)
        .iter()
        .filter(|c| (c.get)(known) != (c.get)(&EffectParams::default()))
        .map(|c| {
            (
                c.name().to_string(),
                c.parameter.to_string(),
                (c.get)(known),
            )
        })
        .collect()
}

/// The held-out gap with each window's initial state corrected, each held-out block with
/// the parameters `at(its windows)` (a drifting effect's value at its time).
fn corrected_by(
    assessment: &projection::InitProjection,
    pred: &Predictor,
    sp: &split::Split,
    at: &dyn Fn(&[usize]) -> EffectParams,
) -> Gap {
    let mut sums = rigid::ErrorSums::default();
    for b in &sp.heldout_blocks {
        sums.add(&assessment.cost_and_sums(pred, &at(b), b).1);
    }
    Gap::of(&sums, &pred.d.std)
}

/// The candidates: the library less the effects known before the log; a known damping takes
/// both dampings out (they are the same regressor).
fn candidates(
    params: &Params,
    nominal: &EffectParams,
    known: &EffectParams,
) -> Vec<effects::Candidate> {
    let known_damping = known.back_emf != 0.0 || known.viscous != 0.0;
    library(params)
        .into_iter()
        .filter(|c| {
            (c.get)(nominal) == c.no_effect_value() && !(known_damping && c.kind.is_damping())
        })
        .collect()
}

/// The note on commands beyond the supply, clipped in the prediction.
fn clipped_note(d: &Prepared, log: &RunLog, params: &Params) -> Option<String> {
    (d.clipped_rows > 0).then(|| {
        format!(
            "{} rows ({:.1} %) command more than the supply ({}); the prediction clips them there, as the motor driver does",
            d.clipped_rows,
            100.0 * d.clipped_rows as f64 / d.len() as f64,
            if log.has_battery_voltage {
                "the row's battery_voltage".to_string()
            } else {
                format!("motor.supply_voltage_v = {} V", params.motor.supply_voltage_v)
            }
        )
    })
}

/// A log the diagnosis cannot use: no excitation, or a signal that never moves.
fn check_signals(d: &Prepared) -> Result<(), DiagnoseError> {
    let v_std = {
        let mean = d.v.iter().sum::<f64>() / d.len() as f64;
        (d.v.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt()
    };
    if v_std < 1e-6 {
        return Err(DiagnoseError::NothingToIdentify("the log has no excitation: the voltage is constant, so no effect can be identified (add an identification signal: [controller.excitation])".into()));
    }
    for (name, sd) in ["tilt", "tilt_rate", "encoder_angle"].iter().zip(d.raw_std) {
        if sd < 1e-9 {
            return Err(DiagnoseError::NothingToIdentify(format!(
                "column `{name}` is constant over the whole log (a stuck or disconnected sensor?): nothing can be compared with the model"
            )));
        }
    }
    Ok(())
}

/// The report's notes: the units' warnings, how the dampings are told apart, the intervals'
/// method, and why backlash was not tried if it was not.
fn notes(unit_warnings: Vec<String>, params: &Params, lib: &[effects::Candidate]) -> Vec<String> {
    unit_warnings
        .into_iter()
        .chain([format!(
            "back_emf and viscous_friction are the same regressor (damping on θ1' − θ2'); they are told apart by physical bounds: the motors' back-EMF count·Kt·Ke/R (Kt for a Ke of 0) = {:.3} N·m·s/rad of the parameter file within ×{}…×{} ({:.3}…{:.3}), viscous friction up to {:.3} N·m·s/rad",
            motor_back_emf(params),
            BACK_EMF_RANGE[0],
            BACK_EMF_RANGE[1],
            BACK_EMF_RANGE[0] * motor_back_emf(params),
            BACK_EMF_RANGE[1] * motor_back_emf(params),
            BACK_EMF_RANGE[0] * motor_back_emf(params),
        ),
        "95 % intervals: sandwich estimate on the projected identification cost, one cluster per identification block (Student's t)".into(),
        if lib.iter().any(|c| c.kind == EffectKind::Backlash) {
            String::new()
        } else {
            format!(
                "backlash was not tried: its rotor inertia {} kg·m² ({}) cannot be split off this parameter file's mass matrix (at most {:.4})",
                effects::rotor_inertia(params),
                if params.motor.reflected_rotor_inertia_kgm2.is_some() {
                    "the file's `[motor] reflected_rotor_inertia_kgm2`"
                } else {
                    "assumed: state your motors' as `[motor] reflected_rotor_inertia_kgm2`"
                },
                twip_model::effects::max_rotor_inertia(params)
            )
        }])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prepared::window_starts;
    use twip_model::runlog::LogRow;

    /// A noise-free log of the nominal model itself under a PD balance and a square-wave
    /// excitation, measured the way the predictor measures.
    fn nominal_log(seconds: f64) -> RunLog {
        let p = Params::thesis();
        let dt = 1e-3;
        let mut x = [0.0f64, 0.0, 0.01, 0.0];
        let mut rows = vec![];
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            let exc = if (t * 5.0) as i64 % 2 == 0 { 0.5 } else { -0.5 };
            let tau = (60.0 * x[2] + 10.0 * x[3] + 0.5 * x[1] + exc).clamp(-2.5, 2.5);
            let v = tau / (2.0 * 1.483 / 4.7);
            // Integrated here (RK2, as the predictor does), independently of the predictor.
            let acc = |x: &[f64; 4]| {
                let (s, c) = x[2].sin_cos();
                let h3c = p.h3() * c;
                let det = p.h1() * p.h2() - h3c * h3c;
                let tq = m_drive(&p) * v - p.body.bearing_damping_nms * (x[1] - x[3]);
                let r1 = tq + p.h3() * s * x[3] * x[3];
                let r2 = -tq + p.a() * s;
                (
                    (p.h2() * r1 - h3c * r2) / det,
                    (-h3c * r1 + p.h1() * r2) / det,
                )
            };
            let (a1, a2) = acc(&x);
            let f =
                twip_model::sensors::specific_force_g(&p.sensors, 9.81, 0.061, a1, x[2], x[3], a2);
            rows.push(LogRow {
                t,
                voltage: v,
                tilt: f.0.atan2(f.1),
                tilt_rate: x[3],
                encoder_angle: x[0] - x[2],
                torque_cmd: Some(tau),
                battery_voltage: None,
            });
            let xm = [
                x[0] + 0.5 * dt * x[1],
                x[1] + 0.5 * dt * a1,
                x[2] + 0.5 * dt * x[3],
                x[3] + 0.5 * dt * a2,
            ];
            let (m1, m2) = acc(&xm);
            x = [
                x[0] + dt * xm[1],
                x[1] + dt * m1,
                x[2] + dt * xm[3],
                x[3] + dt * m2,
            ];
        }
        RunLog {
            rows,
            dropped: vec![],
            has_torque_cmd: true,
            has_battery_voltage: false,
            ..Default::default()
        }
    }

    /// The thesis's robot, a 6 s noise-free nominal log of it, and its windows.
    fn nominal_windows() -> (Params, Prepared, Vec<usize>) {
        let p = Params::thesis();
        let d = Prepared::new(&nominal_log(6.0), &p);
        let starts = window_starts(&d, 0, d.len(), 50, 250);
        (p, d, starts)
    }

    fn m_drive(p: &Params) -> f64 {
        p.motor.count as f64 * p.motor.torque_constant_nm_a / p.motor.resistance_ohm
    }

    #[test]
    fn the_true_model_predicts_its_own_log_and_a_wrong_one_does_not() {
        let (p, d, _) = nominal_windows();
        // After the first second: the tilt estimate's filter settles from the log's start.
        let starts = window_starts(&d, 1000, d.len(), 50, 250);
        let pred = Predictor::new(&d, &p);
        let right = pred
            .windows(&EffectParams::default(), &starts, 250)
            .total(&d.std);
        let wrong = EffectParams {
            back_emf: 0.9,
            ..Default::default()
        };
        let bad = pred.windows(&wrong, &starts, 250).total(&d.std);
        // Noise-free, the remaining error is that of the model-free re-initialisation (θ2 from
        // the complementary filter, θ1' from local regressions), which the fit projects out.
        // This log's 5 Hz square-wave torque is the worst case for the tilt estimate's
        // acceleration correction (±90 ms fits smooth its steps): 0.16 here, 0.47 with the
        // first second's windows.
        assert!(
            right < 0.2,
            "nominal NRMSE on its own noise-free log: {right}"
        );
        assert!(
            bad > 1.3 * right,
            "a missing back-EMF must show: {bad} vs {right}"
        );
        // The projected cost (what the fit minimises) sees the truth as clearly better.
        let w = [1.0 / 1e-6, 1.0 / 1e-4, 1.0 / 1e-6];
        let proj = projection::InitProjection::new(&p, &d, 250, w, X0_STD);
        let c_right = proj.cost(&pred, &EffectParams::default(), &starts);
        let c_bad = proj.cost(&pred, &wrong, &starts);
        assert!(c_bad > 2.0 * c_right, "projected cost {c_bad} vs {c_right}");
    }

    /// A parameter file whose torque constant is 3× the robot's (one written at the wrong
    /// shaft) is named first: the physical stage finds the robot's within a few per cent,
    /// and no effect stands in for it.
    #[test]
    fn a_torque_constant_that_is_off_is_named_first() {
        let log = nominal_log(12.0);
        let mut wrong = Params::thesis();
        wrong.motor.torque_constant_nm_a *= 3.0;
        let r = diagnose(&log, &wrong, &Options::default(), &mut |_, _, _| {}).unwrap();
        assert!(r.physical_accepted, "{}", markdown(&r));
        let kt = r
            .physical
            .iter()
            .find(|v| v.key == "motor.torque_constant_nm_a")
            .expect("the torque constant");
        let truth = Params::thesis().motor.torque_constant_nm_a;
        assert!(
            (kt.fitted / truth - 1.0).abs() < 0.05 && kt.identifiable,
            "{kt:?}"
        );
        assert!(
            kt.ci95[0] <= truth * 1.05 && kt.ci95[1] >= truth * 0.95,
            "{kt:?}"
        );
        assert!(
            !r.accepted
                .iter()
                .any(|e| e == "deadzone" || e == "voltage_gain"),
            "{}",
            markdown(&r)
        );
        // The right file: no physical stage.
        let right = diagnose(
            &log,
            &Params::thesis(),
            &Options::default(),
            &mut |_, _, _| {},
        );
        assert!(right.unwrap().physical.is_empty());
    }

    /// A tilt in degrees passes the fall's cut-off at once: the units are checked on the whole
    /// log first, so it is refused as degrees, not cut to one row.
    #[test]
    fn a_tilt_in_degrees_is_a_unit_slip_not_a_fall() {
        let mut log = nominal_log(8.0);
        for r in &mut log.rows {
            r.tilt = r.tilt.to_degrees() + 2.0;
        }
        let e = diagnose(
            &log,
            &Params::thesis(),
            &Options::default(),
            &mut |_, _, _| {},
        );
        assert!(matches!(e, Err(DiagnoseError::Units(_))), "{e:?}");
    }

    #[test]
    fn a_zero_width_gear_gap_tends_to_the_nominal_model_as_its_contact_stiffens() {
        // The gap's rotor drives the wheel through a spring: with no play it is the nominal
        // model's rigid drive plus that spring's resonance, which fades as the spring
        // stiffens; a real gap shows well above either.
        let (p, d, starts) = nominal_windows();
        let pred = Predictor::new(&d, &p);
        let err = |w: f64, k: f64| {
            let e = EffectParams {
                backlash: w,
                backlash_stiffness: k,
                ..Default::default()
            };
            pred.windows(&e, &starts, 250).total(&d.std)
        };
        let none = err(0.0, 0.0);
        let soft = err(1e-9, 2000.0);
        let stiff = err(1e-9, 16000.0);
        let stiffer = err(1e-9, 64000.0);
        assert!(
            soft > stiff && stiff > stiffer && stiffer > none,
            "{soft} > {stiff} > {stiffer} > {none}"
        );
        // The contact pushes and never pulls, so even without play the rotor can bounce off a
        // face (its damping no longer holds it there): the limit is approached, not reached
        // (within 5 % when the contact could pull).
        assert!(stiffer < 1.25 * none, "{stiffer} vs {none}");
        let wide = err(0.03, 2000.0);
        assert!(
            wide > 2.0 * soft,
            "a 0.03 rad gap must show: {wide} vs {soft}"
        );
    }
}
