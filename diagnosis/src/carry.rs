//! Cross-run validation: the model one run's diagnosis found (its report's physical values,
//! accepted effects and parameter-file corrections, `twip diagnose --given REPORT.json`)
//! applied to another run of the same robot, and how much of that run's gap it removes. A real
//! effect carries over between runs; a stand-in fitted to one run's quirks does not.

use crate::effects::EffectParams;
use crate::predictor::Predictor;
use crate::prepared::Prepared;
use crate::report::{CarriedOver, Gap, Report, accepted_params};
use crate::{DiagnoseError, Options, X0_STD, plausible, projection, split, usable};
use twip_model::Params;
use twip_model::runlog::RunLog;

/// The model of report `given` (of another run of this robot, diagnosed against the same
/// parameter file `p`) on `log`'s held-out blocks, against `p`'s nominal model.
pub fn carry_over(
    log: &RunLog,
    p: &Params,
    given: &Report,
    o: &Options,
) -> Result<CarriedOver, DiagnoseError> {
    let (log, _, _) = usable::usable(log, o.fall_cutoff_rad);
    plausible::check(&log, p, o)?;
    let q = given.fitted_params(p);
    let e_given = accepted_params(given, &q);
    let e_nominal = crate::effects::nominal_effects(p, &o.known);
    // Prepared as the other run's diagnosis prepared its log: with its file.
    let mut d = Prepared::new(&log, &q);
    if o.keep_disturbances {
        d.keep_disturbances();
    }
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let sp = split::split(&d, o, horizon, o.stride(d.dt));
    if sp.heldout_blocks.len() < 3 {
        return Err(DiagnoseError::TooShort(split::too_short(&d, o, &sp)));
    }
    let heldout: Vec<usize> = sp.heldout_blocks.iter().flatten().copied().collect();
    let weights = [0, 1, 2].map(|i| 1.0 / d.noise[i].powi(2).max(1e-18));
    let gap = |params: &Params, e: &EffectParams| {
        let pred = Predictor::new(&d, params);
        pred.set_blocks(sp.block_len, sp.block_len.saturating_sub(horizon));
        let proj =
            projection::InitProjection::new(params, &d, horizon, weights, X0_STD).rotor_corrected();
        Gap::of(&proj.cost_and_sums(&pred, e, &heldout).1, &d.std).total
    };
    let floor = (0..3).map(|i| d.noise[i] / d.std[i]).sum::<f64>() / 3.0;
    let gap_nominal = gap(p, &e_nominal);
    let gap_given = gap(&q, &e_given);
    let mut carried: Vec<String> = given
        .physical
        .iter()
        .filter(|_| given.physical_accepted)
        .map(|v| format!("{} = {:.4e}", v.key, v.fitted))
        .collect();
    for e in given.effects.iter().filter(|e| e.accepted) {
        let v = e.parameters.get(&e.parameter).copied().unwrap_or(f64::NAN);
        carried.push(format!("{}.{} = {v:.5}", e.name, e.parameter));
    }
    Ok(CarriedOver {
        carried,
        gap_nominal,
        gap_given,
        noise_floor: floor,
        removed: crate::verdict::Remaining {
            nominal: gap_nominal,
            after: gap_given,
            floor,
        }
        .removed(),
    })
}
