//! Effects that mask each other. Some pairs have overlapping signatures: an input delay and
//! an actuator lag both hold the torque back, a deadzone and a supply gain both take torque
//! from small commands. Forward selection takes whichever explains more first, on its own,
//! and the other's fit on top of it then finds little: a delay of 8 ms with a lag of 10 ms
//! came out as a delay of 16.7 ms and a supply gain of 0.95, with tight intervals.
//!
//! So, after the selection, for each pair of [`CONFUSABLE`] with an accepted member:
//! - the other is **profiled**: held at values across its range, the accepted one re-fitted
//!   at each; the point of least identification cost, every accepted effect re-fitted from
//!   it, replaces the selection's model when it is a significant held-out gain (the
//!   selection's test): both are then named;
//! - the pair is **confounded** when the held-out blocks cannot reject a profile point whose
//!   held value lies more than [`PROFILE_SPREAD`] of its range from the best one's, or a
//!   factor of two from it (and a hundredth of the range): the
//!   report says so, with the ranges of the points not rejected, and the accepted effect's
//!   interval spans its range: never one of them alone with a tight interval;
//! - the accepted effects' intervals are **joint** (the cluster sandwich over all of them at
//!   once, [`crate::sandwich`]), not each with the others held at their values.
//!
//! Not with a gear gap in the model (the gap's observer changes with every step).

use crate::effects::{Candidate, EffectKind, EffectParams};
use crate::fit::Fitter;
use crate::predictor::Predictor;
use crate::projection::InitProjection;
use crate::report::{Confounded, EffectResult};
use crate::sandwich::sandwich;
use crate::significance::{significant_gain, student_t_975};
use crate::split::Split;
use crate::split::held_by;
use std::collections::BTreeMap;

/// Pairs of effects whose signatures overlap.
/// (Back-EMF and viscous friction, the same regressor, are told apart by their bounds; see
/// [`crate::BACK_EMF_RANGE`].)
pub const CONFUSABLE: [(EffectKind, EffectKind); 2] = [
    (EffectKind::InputDelay, EffectKind::ActuatorLag),
    (EffectKind::Deadzone, EffectKind::VoltageGain),
];

/// Values of the profiled effect across its range (intervals, squared spacing).
pub const PROFILE_STEPS: usize = 6;
/// A value of the profiled effect the held-out blocks cannot reject, further than this share
/// of its range from the best one's, makes the pair confounded.
pub const PROFILE_SPREAD: f64 = 0.1;

/// The 95 % interval of a value `x` of candidate `c` with standard error `se` (Student's t
/// with `dof`), clipped to the physical range; a value on a bound keeps that bound as its end.
pub(crate) fn interval(c: &Candidate, x: f64, se: f64, dof: usize) -> [f64; 2] {
    let t = student_t_975(dof);
    let (mut lo, mut hi) = ((x - t * se).max(c.lo), (x + t * se).min(c.hi));
    if c.at_bound(x) {
        if (x - c.lo).abs() < (c.hi - x).abs() {
            lo = c.lo;
        } else {
            hi = c.hi;
        }
    }
    [lo, hi]
}

/// What the check uses: the fit's cost and its fitter, the predictor and the split.
pub(crate) struct Check<'a, 'f> {
    pub(crate) proj: &'a InitProjection,
    pub(crate) pred: &'a Predictor<'a>,
    pub(crate) split: &'a Split,
    pub(crate) fitter: &'f mut Fitter<'a>,
    pub(crate) floor: f64,
}

impl<'a, 'f> Check<'a, 'f> {
    pub(crate) fn new(
        proj: &'a InitProjection,
        pred: &'a Predictor<'a>,
        split: &'a Split,
        fitter: &'f mut Fitter<'a>,
        floor: f64,
    ) -> Self {
        Check {
            proj,
            pred,
            split,
            fitter,
            floor,
        }
    }

    /// The joint sandwich of candidates `cands` at `e` (each at its difference step, shifted
    /// inside its range as the single intervals are), and each one's interval.
    fn joint(&self, cands: &[&Candidate], e: &EffectParams) -> Option<Vec<[f64; 2]>> {
        let x: Vec<f64> = cands.iter().map(|c| (c.get)(e)).collect();
        let steps: Vec<f64> = cands
            .iter()
            .zip(&x)
            .map(|(c, x)| ((c.hi - c.lo) * 1e-3).max(0.02 * x.abs()))
            .collect();
        let centres: Vec<f64> = cands
            .iter()
            .zip(x.iter().zip(&steps))
            .map(|(c, (x, s))| x.clamp(c.lo + s, c.hi - s))
            .collect();
        let costs = |shifts: &[(usize, f64)]| {
            let mut ee = *e;
            for (k, c) in cands.iter().enumerate() {
                let v = centres[k] + shifts.iter().filter(|s| s.0 == k).map(|s| s.1).sum::<f64>();
                (c.set)(&mut ee, v);
            }
            self.proj.window_costs(self.pred, &ee, &self.split.id)
        };
        let s = sandwich(&costs, &steps, &self.split.id, self.split.block_len)?;
        let ci = (0..cands.len())
            .map(|k| match s.se(k) {
                Some(se) => interval(cands[k], x[k], se, s.blocks - 1),
                None => [cands[k].lo, cands[k].hi],
            })
            .collect();
        Some(ci)
    }

    /// Joint fits of the overlapping pairs of the selection's model: for each pair of
    /// [`CONFUSABLE`] with an accepted member, the other profiled ([`Check::profile`]); when
    /// the profile's best point, both re-fitted from it, is a significant held-out gain over
    /// the model's own, the pair's joint fit replaces it (the other accepted too, `kinds`,
    /// `model` and `results` updated). Returns the pairs the log cannot tell apart.
    pub(crate) fn pairs(
        &mut self,
        lib: &[Candidate],
        kinds: &mut Vec<EffectKind>,
        model: &mut EffectParams,
        results: &mut BTreeMap<EffectKind, (EffectResult, EffectParams)>,
    ) -> Vec<Confounded> {
        let mut out = vec![];
        if model.backlash > 0.0 {
            return out;
        }
        let cand = |k: EffectKind| lib.iter().find(|c| c.kind == k);
        for &(x, y) in &CONFUSABLE {
            let (Some(cx), Some(cy)) = (cand(x), cand(y)) else {
                continue;
            };
            let (ax, ay) = (kinds.contains(&x), kinds.contains(&y));
            let (a, b) = match (ax, ay) {
                (true, _) => (cx, cy),
                (false, true) => (cy, cx),
                (false, false) => continue,
            };
            let mut points = self.profile(a, b, model);
            // The point is chosen on the identification blocks, and only tested on the
            // held-out ones: the best of several held-out errors is a biased one.
            let costs: Vec<f64> = points
                .iter()
                .map(|p| self.proj.cost(self.pred, &p.0, &self.split.id))
                .collect();
            let Some(best) = (0..points.len()).min_by(|&i, &j| costs[i].total_cmp(&costs[j]))
            else {
                continue;
            };
            let own = points.len() - 1;
            if best != own && significant_gain(&points[own].1, &points[best].1, self.floor) {
                // Every accepted effect re-fitted with the pair's new start: one that stood
                // in for the pair's misfit (a supply gain beside a delay too long) moves too.
                let mut e = points[best].0;
                let mut all: Vec<EffectKind> = kinds.clone();
                if !all.contains(&b.kind) {
                    all.push(b.kind);
                }
                self.fitter.refit(&mut all, &mut e, 2);
                let held = held_by(self.proj, self.pred, self.split, &|_| e);
                // As the selection: no effect accepted at a bound of its range (it would
                // stand in for something else).
                let inside = !(a.at_bound((a.get)(&e)) || b.at_bound((b.get)(&e)));
                if inside && significant_gain(&points[own].1, &held, self.floor) {
                    let gain = points[own].1.0 - held.0;
                    *model = e;
                    if !kinds.contains(&b.kind) {
                        kinds.push(b.kind);
                    }
                    for c in all.iter().filter_map(|&k| cand(k)) {
                        if let Some((r, fitted)) = results.get_mut(&c.kind) {
                            r.parameters.insert(c.parameter.to_string(), (c.get)(&e));
                            r.accepted = true;
                            r.significant = true;
                            r.at_bound = c.at_bound((c.get)(&e));
                            if c.kind == b.kind {
                                r.heldout_gain = gain;
                            }
                            *fitted = e;
                        }
                    }
                    points.push((e, held));
                }
            }
            if let Some(c) = confounded(a, b, &points, self.floor, kinds.contains(&b.kind)) {
                out.push(c);
            }
        }
        out
    }

    /// The accepted effects' intervals made joint ([`crate::sandwich`] over all of them at
    /// `accepted`), and spanning the ranges of the pairs in `confounded`.
    pub(crate) fn intervals(
        &self,
        lib: &[Candidate],
        kinds: &[EffectKind],
        accepted: &EffectParams,
        confounded: &[Confounded],
        results: &mut [EffectResult],
    ) {
        let chosen: Vec<&Candidate> = kinds
            .iter()
            .filter_map(|&k| lib.iter().find(|c| c.kind == k))
            .collect();
        let mut set = |name: &str, parameter: &str, ci: [f64; 2], hull: bool| {
            if let Some(r) = results.iter_mut().find(|r| r.name == name) {
                let own = r.ci95.get(parameter).copied().unwrap_or(ci);
                let new = if hull {
                    [own[0].min(ci[0]), own[1].max(ci[1])]
                } else {
                    ci
                };
                r.ci95.insert(parameter.to_string(), new);
            }
        };
        if chosen.len() >= 2
            && accepted.backlash == 0.0
            && let Some(ci) = self.joint(&chosen, accepted)
        {
            for (k, c) in chosen.iter().enumerate() {
                set(c.name(), c.parameter, ci[k], false);
            }
        }
        for c in confounded {
            set(&c.first.0, &c.first.1, c.first.3, true);
            if c.both_accepted {
                set(&c.second.0, &c.second.1, c.second.3, true);
            }
        }
    }

    /// Effect `b` held at each of [`PROFILE_STEPS`] + 1 values across its range, `a`
    /// re-fitted at each, and last at its value in `model`: each point's parameters and
    /// held-out error.
    fn profile(
        &mut self,
        a: &Candidate,
        b: &Candidate,
        model: &EffectParams,
    ) -> Vec<(EffectParams, (f64, Vec<f64>))> {
        // Denser towards the range's low end, where a robot's delays, lags and deadzones lie.
        let mut values: Vec<f64> = (0..=PROFILE_STEPS)
            .map(|k| b.lo + (b.hi - b.lo) * (k as f64 / PROFILE_STEPS as f64).powi(2))
            .collect();
        values.push((b.get)(model));
        values
            .iter()
            .map(|&bv| {
                let e = self.fitter.fit(a, &with(model, b, bv));
                let held = held_by(self.proj, self.pred, self.split, &|_| e);
                (e, held)
            })
            .collect()
    }
}

/// The point of least held-out error.
fn argmin(points: &[(EffectParams, (f64, Vec<f64>))]) -> Option<usize> {
    (0..points.len()).min_by(|&i, &j| points[i].1.0.total_cmp(&points[j].1.0))
}

/// The pair is confounded when the held-out blocks cannot reject (the selection's test) a
/// point whose `b` lies more than [`PROFILE_SPREAD`] of its range from the best point's;
/// the joint ranges are those of the points not rejected.
fn confounded(
    a: &Candidate,
    b: &Candidate,
    points: &[(EffectParams, (f64, Vec<f64>))],
    floor: f64,
    both_accepted: bool,
) -> Option<Confounded> {
    let best = &points[argmin(points)?];
    let kept: Vec<&(EffectParams, (f64, Vec<f64>))> = points
        .iter()
        .filter(|p| !significant_gain(&p.1, &best.1, floor))
        .collect();
    // Far: a tenth of the range away, or a factor of two (a lag of 1.4 ms or 5.6 ms where
    // the best has 2.4 ms), at least a hundredth of the range apart.
    let far = kept.iter().any(|p| {
        let (v, w) = ((b.get)(&p.0), (b.get)(&best.0));
        let apart = (v - w).abs();
        apart > PROFILE_SPREAD * (b.hi - b.lo)
            || (apart > 0.01 * (b.hi - b.lo) && v.abs().max(w.abs()) >= 2.0 * v.abs().min(w.abs()))
    });
    if !far {
        return None;
    }
    let hull = |c: &Candidate| {
        kept.iter()
            .fold([f64::INFINITY, f64::NEG_INFINITY], |r, p| {
                [r[0].min((c.get)(&p.0)), r[1].max((c.get)(&p.0))]
            })
    };
    let side = |c: &Candidate| {
        (
            c.name().to_string(),
            c.parameter.to_string(),
            (c.get)(&best.0),
            hull(c),
        )
    };
    Some(Confounded {
        first: side(a),
        second: side(b),
        profile: points
            .iter()
            .map(|p| ((a.get)(&p.0), (b.get)(&p.0), p.1.0))
            .collect(),
        both_accepted,
    })
}

fn with(base: &EffectParams, c: &Candidate, x: f64) -> EffectParams {
    let mut e = *base;
    (c.set)(&mut e, x);
    e
}
