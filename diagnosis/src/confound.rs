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
use crate::sandwich::{Curvature, Ranged, joint_intervals};
use crate::significance::significant_gain;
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

/// What the check uses: the fit's cost and its fitter, the predictor and the split.
pub(crate) struct Check<'a, 'f> {
    pub(crate) proj: &'a InitProjection,
    pub(crate) pred: &'a Predictor<'a>,
    pub(crate) split: &'a Split,
    pub(crate) fitter: &'f mut Fitter<'a>,
    pub(crate) floor: f64,
    /// For each pair with both in the model: (effect, parameter, the range of its values at
    /// the profile's points the held-out blocks do not reject). The intervals span them.
    ranges: Vec<(String, String, [f64; 2])>,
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
            ranges: vec![],
        }
    }

    /// The joint sandwich of candidates `cands` at `e` (each at its difference step, shifted
    /// inside its range as the single intervals are), and each one's interval.
    fn joint(&self, cands: &[&Candidate], e: &EffectParams) -> Option<Vec<[f64; 2]>> {
        let params: Vec<Ranged> = cands.iter().map(|c| Ranged::of(c, (c.get)(e))).collect();
        let costs_at = |at: &[f64]| {
            let mut ee = *e;
            for (c, v) in cands.iter().zip(at) {
                (c.set)(&mut ee, *v);
            }
            self.proj.window_costs(self.pred, &ee, &self.split.id)
        };
        joint_intervals(
            &params,
            Curvature::OfCosts(&costs_at),
            &self.split.id,
            self.split.block_len,
        )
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
                    let (mut e, mut held) = (e, held);
                    for k in self.drop_stand_ins(lib, (a, b), &mut all, &mut e, &mut held) {
                        if let Some((r, _)) = results.get_mut(&k) {
                            r.accepted = false;
                        }
                    }
                    let gain = points[own].1.0 - held.0;
                    *model = e;
                    // The model's effects: the pair's and those it kept (re-labelled, as a
                    // damping can be, by the re-fit).
                    kinds.clone_from(&all);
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
            // Around the model's value of the profiled effect, when it has one: the grid's
            // points are a quarter of the range apart at its middle, too far apart to see a
            // ridge along which both move by a few milliseconds (a delay of 3.2 ms with a lag
            // of 14.1 ms where the log had 6.0 ms and 10.6 ms, the truth's held-out error
            // 0.4 % above the fit's: not rejected, but between two grid points that were).
            points.extend(self.along_ridge(a, b, kinds, model, results));
            if kinds.contains(&a.kind) && kinds.contains(&b.kind) {
                let edges = self.edges(a, b, model, &points);
                points.extend(edges);
                for c in [a, b] {
                    if let Some(range) = kept_range(c, &points, self.floor) {
                        self.ranges
                            .push((c.name().to_string(), c.parameter.to_string(), range));
                    }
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
        // A pair's joint interval: the sandwich's is local (a quadratic at the fit), the
        // ridge along which the pair trades off is not; the profile's points the held-out
        // blocks do not reject are the interval's floor. (Measured on the self-check's
        // delay-and-lag cases, seeds 1-3 on both generators: the sandwich's intervals held the
        // truth for 7 of 24 values, with the profile's ranges 12 of 24.)
        for (name, parameter, range) in &self.ranges {
            set(name, parameter, *range, true);
        }
        for c in confounded {
            set(&c.first.0, &c.first.1, c.first.3, true);
            if c.both_accepted {
                set(&c.second.0, &c.second.1, c.second.3, true);
            }
        }
    }

    /// [`Check::around`] the model's value of `b`; with both of the pair in the model, the
    /// model then moves to the point of least identification cost among them, `results`
    /// updated, and the points around it are fitted again (twice at most). Coordinate passes
    /// stall on the ridge along which a delay and a lag trade off: a delay of 10.2 ms with a
    /// lag of 1.9 ms was re-fitted where the points at a lag of 2.8 and 3.8 ms had a lower
    /// cost and held-out error, the log's being 9.0 ms and 3.1 ms. Returns every point fitted.
    fn along_ridge(
        &mut self,
        a: &Candidate,
        b: &Candidate,
        kinds: &[EffectKind],
        model: &mut EffectParams,
        results: &mut BTreeMap<EffectKind, (EffectResult, EffectParams)>,
    ) -> Vec<(EffectParams, (f64, Vec<f64>))> {
        let both = kinds.contains(&a.kind) && kinds.contains(&b.kind);
        let mut all = vec![];
        for _ in 0..RIDGE_STEPS {
            let near = self.around(a, b, model);
            let own = self.proj.cost(self.pred, model, &self.split.id);
            let best = near
                .iter()
                .map(|p| (self.proj.cost(self.pred, &p.0, &self.split.id), p.0))
                .min_by(|x, y| x.0.total_cmp(&y.0));
            all.extend(near);
            let Some((cost, e)) = best.filter(|(c, _)| both && *c < own) else {
                break;
            };
            if a.at_bound((a.get)(&e)) || b.at_bound((b.get)(&e)) || cost >= own {
                break;
            }
            *model = e;
            for c in [a, b] {
                if let Some((r, fitted)) = results.get_mut(&c.kind) {
                    r.parameters.insert(c.parameter.to_string(), (c.get)(&e));
                    r.at_bound = false;
                    *fitted = e;
                }
            }
        }
        all
    }

    /// Effects other than the pair `(a, b)` among `all`, at the pair's joint fit `e` (held-out
    /// error `held`), that the joint fit made unnecessary: each taken out in turn, the rest
    /// re-fitted, the one whose removal is the least held-out loss dropped if that loss is not
    /// significant; again until none is. A supply gain of 1.034 that stood in for a lag
    /// fitted alone (17.6 ms) kept the pair on its ridge at 3.2 ms and 14.1 ms; taken out, the
    /// pair went to 5.7 ms and 10.9 ms (the log's 6.0 ms and 10.6 ms) and the held-out error
    /// fell. Returns the dropped effects; `all`, `e` and `held` are the model without them.
    fn drop_stand_ins(
        &mut self,
        lib: &[Candidate],
        (a, b): (&Candidate, &Candidate),
        all: &mut Vec<EffectKind>,
        e: &mut EffectParams,
        held: &mut (f64, Vec<f64>),
    ) -> Vec<EffectKind> {
        let mut dropped = vec![];
        loop {
            type Drop = (EffectKind, Vec<EffectKind>, EffectParams, (f64, Vec<f64>));
            let mut best: Option<Drop> = None;
            for &k in all.iter().filter(|&&k| k != a.kind && k != b.kind) {
                let Some(c) = lib.iter().find(|c| c.kind == k) else {
                    continue;
                };
                let mut without = *e;
                crate::fit::unset(c, &mut without);
                let mut rest: Vec<EffectKind> = all.iter().copied().filter(|&x| x != k).collect();
                // The second pass only when the first leaves the loss not significant (the
                // drop path then as before: two passes) or within 5 % (as the selection's
                // backward step takes a second pass). A loss larger than that after one pass
                // is taken as final: a second pass moves the rest further along the valley
                // they share with `k` and could, in principle, still bring it under the
                // test (not seen on the self-check's seeds 1-3). A supply gain that is the
                // robot's own (0.84 with a delay and a lag) costs far more than that taken
                // out, and its second pass was a sixth of a 60 s log's diagnosis.
                self.fitter.refit(&mut rest, &mut without, 1);
                let mut h = held_by(self.proj, self.pred, self.split, &|_| without);
                if !significant_gain(&h, held, self.floor)
                    || h.0 < crate::select::BACKWARD_SECOND_PASS * held.0
                {
                    self.fitter.refit(&mut rest, &mut without, 1);
                    h = held_by(self.proj, self.pred, self.split, &|_| without);
                }
                if !significant_gain(&h, held, self.floor)
                    && best.as_ref().is_none_or(|d| h.0 < d.3.0)
                {
                    best = Some((k, rest, without, h));
                }
            }
            let Some((k, rest, without, h)) = best else {
                return dropped;
            };
            (*all, *e, *held) = (rest, without, h);
            dropped.push(k);
        }
    }

    /// The edges of the profile's kept range, found by bisection: on each side, between the
    /// outermost point of `points` the held-out blocks do not reject against the best one and
    /// the nearest one beyond it that they do, `b` held halfway and `a` re-fitted,
    /// [`EDGE_STEPS`] times. The points are a grid and factors of the model's value; a range
    /// drawn through them alone ends at the last kept one, short of where the test would
    /// reject: on a narrow ridge it shrank to the best point (a lag of 3.53 ms kept, 2.65 ms
    /// rejected, the log's 3.1 ms outside an interval of ±0.2 ms). Returns the points fitted.
    fn edges(
        &mut self,
        a: &Candidate,
        b: &Candidate,
        model: &EffectParams,
        points: &[(EffectParams, (f64, Vec<f64>))],
    ) -> Vec<(EffectParams, (f64, Vec<f64>))> {
        let Some(mut best) = argmin(points).map(|i| points[i].1.clone()) else {
            return vec![];
        };
        // A point whose prediction failed (a non-finite error) is rejected, never kept: kept,
        // it would move the edge outward without end.
        let floor = self.floor;
        let kept_by = |best: &(f64, Vec<f64>), p: &(EffectParams, (f64, Vec<f64>))| {
            p.1.0.is_finite() && !significant_gain(&p.1, best, floor)
        };
        let kept = |p: &(EffectParams, (f64, Vec<f64>))| kept_by(&best, p);
        let bv = |p: &(EffectParams, (f64, Vec<f64>))| (b.get)(&p.0);
        let inner = points.iter().filter(|p| kept(p)).map(bv);
        let (lo, hi) = inner.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
        if !lo.is_finite() {
            return vec![];
        }
        let below = points
            .iter()
            .filter(|p| !kept(p) && bv(p) < lo)
            .map(bv)
            .fold(f64::NEG_INFINITY, f64::max);
        let above = points
            .iter()
            .filter(|p| !kept(p) && bv(p) > hi)
            .map(bv)
            .fold(f64::INFINITY, f64::min);
        let mut out = vec![];
        for (mut inside, mut outside) in [(lo, below), (hi, above)] {
            if !outside.is_finite() {
                continue;
            }
            for _ in 0..EDGE_STEPS {
                let mid = 0.5 * (inside + outside);
                let e = self.fitter.fit(a, &with(model, b, mid));
                let held = held_by(self.proj, self.pred, self.split, &|_| e);
                let point = (e, held);
                // A better point than the best is the best from here on (the ranges are
                // drawn against the final best).
                if point.1.0 < best.0 {
                    best = point.1.clone();
                }
                if kept_by(&best, &point) {
                    inside = mid;
                } else {
                    outside = mid;
                }
                out.push(point);
            }
        }
        out
    }

    /// Effect `b` held at [`AROUND`] times its value in `model` (when it has one, and inside
    /// its range), `a` re-fitted at each: each point's parameters and held-out error.
    fn around(
        &mut self,
        a: &Candidate,
        b: &Candidate,
        model: &EffectParams,
    ) -> Vec<(EffectParams, (f64, Vec<f64>))> {
        let (v, none) = ((b.get)(model), b.no_effect_value());
        if (v - none).abs() <= 1e-3 * (b.hi - b.lo) {
            return vec![];
        }
        AROUND
            .iter()
            .map(|f| none + f * (v - none))
            .filter(|x| (b.lo..=b.hi).contains(x))
            .map(|bv| {
                let e = self.fitter.fit(a, &with(model, b, bv));
                let held = held_by(self.proj, self.pred, self.split, &|_| e);
                (e, held)
            })
            .collect()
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

/// Moves along a pair's ridge at most ([`Check::along_ridge`]).
pub(crate) const RIDGE_STEPS: usize = 2;

/// Bisections of each edge of a pair's kept range ([`Check::edges`]): an eighth of the gap
/// between the last kept and the first rejected point.
pub(crate) const EDGE_STEPS: usize = 3;

/// Factors of the profiled effect's value at which [`Check::around`] fits the other: to a
/// factor of two either way, the [`confounded`] test's reach.
pub(crate) const AROUND: [f64; 5] = [0.5, 0.75, 1.25, 1.5, 2.0];

/// The point of least held-out error.
fn argmin(points: &[(EffectParams, (f64, Vec<f64>))]) -> Option<usize> {
    (0..points.len()).min_by(|&i, &j| points[i].1.0.total_cmp(&points[j].1.0))
}

/// The range of candidate `c`'s values over the points the held-out blocks do not reject
/// against the best one (the selection's test).
fn kept_range(
    c: &Candidate,
    points: &[(EffectParams, (f64, Vec<f64>))],
    floor: f64,
) -> Option<[f64; 2]> {
    let best = &points[argmin(points)?];
    Some(
        points
            .iter()
            .filter(|p| !significant_gain(&p.1, &best.1, floor))
            .fold([f64::INFINITY, f64::NEG_INFINITY], |r, p| {
                [r[0].min((c.get)(&p.0)), r[1].max((c.get)(&p.0))]
            }),
    )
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
