//! Stepwise selection of effects by their held-out gain: forward rounds, swaps, backward
//! elimination, and a second start from the motors' own back-EMF for effects that only show
//! together. Each accepted effect's marginal gain in the final model.

use crate::effects::{Candidate, EffectKind, EffectParams, Shape, motor_back_emf};
use crate::fit::{Fitter, unset};
use crate::predictor::Predictor;
use crate::report::EffectResult;
use crate::split::Split;
use std::collections::{BTreeMap, BTreeSet};
use twip_model::Params;

/// Held-out total NRMSE and its value per held-out block.
pub(crate) type Held = (f64, Vec<f64>);
/// A candidate, the effects with it fitted, and their held-out error.
type Fitted<'a> = (&'a Candidate, EffectParams, Held);

/// The outcome of a selection: the model, the accepted effects, its held-out error, and the
/// result of every candidate tried (with the effects it was last fitted with).
pub(crate) struct Selection {
    pub(crate) accepted: EffectParams,
    pub(crate) kinds: Vec<EffectKind>,
    pub(crate) current: Held,
    pub(crate) results: BTreeMap<EffectKind, (EffectResult, EffectParams)>,
    /// Effects the selection found but did not keep: together they removed less than
    /// [`STAND_IN_SHARE`](crate::significance::STAND_IN_SHARE) of a gap that stays unexplained (see [`Stepwise::run`]).
    pub(crate) stand_ins: Vec<EffectKind>,
    /// The share of the gap above the noise floor the stand-ins removed.
    pub(crate) stand_ins_removed: f64,
}

/// What the selection judges with: the fitter, the held-out blocks, the nominal model's
/// held-out error and the noise floor.
pub(crate) struct Stepwise<'a> {
    pub(crate) fitter: Fitter<'a>,
    pred: &'a Predictor<'a>,
    lib: &'a [Candidate],
    split: &'a Split,
    floor: f64,
    max_effects: usize,
    nominal: Held,
    /// The nominal model's effects (those known before this log).
    start: EffectParams,
    total_fits: usize,
    fits_done: usize,
}

/// Backward elimination re-fits the rest a second time when taking an effect out raised the
/// held-out error by less than this factor.
const BACKWARD_SECOND_PASS: f64 = 1.05;

impl<'a> Stepwise<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        fitter: Fitter<'a>,
        pred: &'a Predictor<'a>,
        lib: &'a [Candidate],
        split: &'a Split,
        floor: f64,
        max_effects: usize,
        start: EffectParams,
    ) -> Self {
        let mut s = Stepwise {
            fitter,
            pred,
            lib,
            split,
            floor,
            max_effects,
            nominal: (f64::NAN, vec![]),
            start,
            total_fits: lib.len() * (max_effects + 1),
            fits_done: 0,
        };
        s.nominal = s.held(&start);
        s
    }

    /// The held-out error of `e`: each held-out window's error after the best correction of
    /// its initial state (the projection the fit minimises), as NRMSE per held-out block and
    /// in all. The raw k-step error also carries the model-free initial state's own error,
    /// and that differs between candidates that explain the same misfit: a gyro that reads
    /// 11 % low also puts 11 % into the tilt estimate's gyro part, and the raw error then
    /// favoured a supply gain of 0.90 over the gyro's scale of 0.89 that made the log.
    pub(crate) fn held(&self, e: &EffectParams) -> Held {
        let std = &self.pred.d.std;
        let all: Vec<usize> = self
            .split
            .heldout_blocks
            .iter()
            .flatten()
            .copied()
            .collect();
        let sums = self.fitter.proj.window_sums(self.pred, e, &all);
        let mut total = crate::rigid::ErrorSums::default();
        let mut blocks = vec![];
        let mut at = 0;
        for b in &self.split.heldout_blocks {
            let mut s = crate::rigid::ErrorSums::default();
            for w in &sums[at..at + b.len()] {
                s.add(w);
            }
            at += b.len();
            blocks.push(s.total(std));
            total.add(&s);
        }
        (total.total(std), blocks)
    }

    /// Is going from `cur` to `new` a significant held-out gain? Paired across held-out
    /// blocks, one-sided 99 % (Wilcoxon's signed-rank test, exact), plus a floor of 2 % of
    /// the remaining excess over the noise floor so that fitting noise is not taken for an
    /// effect. Paired on the log of each block's error: an effect's gain grows with how much a
    /// block exercises it (back-EMF gains most where the wheels turn fastest). Even their
    /// ratios spread: a supply gain that improved all ten held-out blocks, two of them by
    /// 30–50 % and the others by 2–9 %, failed Student's t (2.75 against 2.82) and passes the
    /// signed-rank test (p = 1/1024). Measured over the self-check (3 seeds, both
    /// generators): the signed-rank test accepted three true effects more (viscous friction
    /// on two seeds, that supply gain) and nothing false. Its smallest p-value is 2^−n, so
    /// with fewer than [`SIGNED_RANK_MIN_BLOCKS`](crate::significance::SIGNED_RANK_MIN_BLOCKS) blocks (a log under 14 s) it cannot reach
    /// 99 %, and Student's t (blocks − 1 degrees of freedom) decides.
    pub(crate) fn significant(&self, cur: &Held, new: &Held) -> bool {
        crate::significance::significant_gain(cur, new, self.floor)
    }

    /// The report's entry for candidate `c` fitted to `e`.
    fn result(
        &self,
        c: &Candidate,
        e: &EffectParams,
        gain: f64,
        sig: bool,
        accept: bool,
    ) -> EffectResult {
        let x = (c.get)(e);
        let shape: &[Shape] = if self.fitter.form_searched(c, e) {
            c.shape
        } else {
            &[]
        };
        EffectResult {
            name: c.name().into(),
            class: c.kind.class(),
            accepted: accept,
            rank: 0,
            parameter: c.parameter.to_string(),
            parameters: std::iter::once((c.parameter.to_string(), x))
                .chain(shape.iter().map(|s| (s.parameter.to_string(), (s.get)(e))))
                .collect(),
            units: std::iter::once((c.parameter.to_string(), c.unit.to_string()))
                .chain(
                    shape
                        .iter()
                        .map(|s| (s.parameter.to_string(), s.unit.to_string())),
                )
                .collect(),
            // Filled in at the end, for the model each result was last fitted with.
            ci95: BTreeMap::new(),
            heldout_gain: gain,
            significant: sig,
            at_bound: c.at_bound(x),
        }
    }

    /// The whole selection: a stepwise selection from the nominal model, again from the
    /// motors' back-EMF when that explains too little (effects that only show together),
    /// then each accepted effect's marginal held-out gain in the final model.
    pub(crate) fn run(
        &mut self,
        params: &Params,
        progress: &mut dyn FnMut(usize, usize, &str),
    ) -> Selection {
        let mut sel = self.select(self.start, vec![], progress);
        // Effects that only show together: a gear gap's rotor flies damped by the motors'
        // back-EMF (J/b ≈ 20 ms on the thesis's robot), so on a robot with both neither alone
        // explains the log, and back-EMF alone ends on its bound. When the accepted effects
        // removed less than half of a clear held-out gap above the noise floor (more than
        // half the floor again), the selection is run again from the motors' own back-EMF
        // (count·Kt·Ke/R of the parameter file) and kept if it is a significant held-out
        // gain. Also when back-EMF was among them: accepted after an actuator lag, at 0.54
        // for a truth of 0.74, it left no room for the gap (the simulator's back-EMF +
        // backlash log, seed 1), while from the motors' value the gap is found.
        let excess = self.nominal.0 - self.floor;
        let removed = (self.nominal.0 - sel.current.0) / excess.max(1e-12);
        // A damping known before the log takes back-EMF out of the library: no restart then.
        let bemf = self.lib.iter().find(|c| c.kind == EffectKind::BackEmf);
        if let Some(bemf) = bemf
            && excess > 0.5 * self.floor
            && removed < 0.5
        {
            let mut start = self.start;
            (bemf.set)(&mut start, motor_back_emf(params).clamp(bemf.lo, bemf.hi));
            let again = self.select(start, vec![bemf.kind], progress);
            if self.significant(&sel.current, &again.current) {
                let first = std::mem::replace(&mut sel, again);
                for (k, v) in first.results {
                    sel.results.entry(k).or_insert(v);
                }
            }
        }
        // The final model: each accepted effect's parameter, interval and marginal held-out
        // gain (what the final model loses without it, the others kept).
        for (r, _) in sel.results.values_mut() {
            r.accepted = sel.kinds.iter().any(|k| k.name() == r.name);
        }
        for kind in sel.kinds.clone() {
            let c = self.fitter.candidate(kind);
            let mut without = sel.accepted;
            unset(c, &mut without);
            let h = self.held(&without);
            let sig = self.significant(&h, &sel.current);
            let r = self.result(c, &sel.accepted, h.0 - sel.current.0, sig, true);
            sel.results.insert(kind, (r, sel.accepted));
        }
        // Stand-ins: each step above was a significant gain, but when together they remove
        // under a quarter of a clear gap and a clear gap remains, what they explain is more
        // likely a side of something the library does not have (a cogging torque's mean
        // drag looks like Coulomb friction) than the effects themselves. They stay in the
        // report with their fits and gains, marked as stand-ins, and the verdict says so.
        let clear = crate::UNEXPLAINED_EXCESS * self.floor;
        let removed = (self.nominal.0 - sel.current.0) / excess.max(1e-12);
        if !sel.kinds.is_empty()
            && excess > clear
            && sel.current.0 - self.floor > clear
            && removed < crate::significance::STAND_IN_SHARE
        {
            for (r, _) in sel.results.values_mut() {
                r.accepted = false;
            }
            sel.stand_ins = std::mem::take(&mut sel.kinds);
            sel.stand_ins_removed = removed;
            sel.accepted = self.start;
            sel.current = self.nominal.clone();
        }
        progress(self.total_fits, self.total_fits, "done");
        sel
    }

    /// One stepwise selection (forward rounds, swaps, backward elimination) from `start`,
    /// with `start_kinds` already accepted.
    fn select(
        &mut self,
        start: EffectParams,
        start_kinds: Vec<EffectKind>,
        progress: &mut dyn FnMut(usize, usize, &str),
    ) -> Selection {
        let lib = self.lib;
        let total_fits = self.total_fits;
        let current = if start_kinds.is_empty() {
            self.nominal.clone()
        } else {
            self.held(&start)
        };
        let mut sel = Selection {
            accepted: start,
            kinds: start_kinds,
            current,
            results: BTreeMap::new(),
            stand_ins: vec![],
            stand_ins_removed: 0.0,
        };
        // Candidates with a significant gain in some round: the only ones worth a swap.
        let mut ever_significant: BTreeSet<EffectKind> = BTreeSet::new();
        let mut dead: BTreeSet<EffectKind> = BTreeSet::new();
        // Each candidate's value when it was first significant: a swap is only fitted when the
        // candidate at that value already does better than the effect it would replace (its
        // later fits, on top of the effect standing in for it, have collapsed).
        let mut significant_value: BTreeMap<EffectKind, f64> = BTreeMap::new();
        // Forward selection: each round fits every candidate not yet accepted on top of those
        // that are and accepts the best if its held-out gain is significant.
        for _round in 0..self.max_effects {
            let mut tried: Vec<Fitted> = vec![];
            for c in lib {
                // Same regressor: once one damping is accepted, the other is not tried.
                if sel.kinds.contains(&c.kind)
                    || (c.kind.is_damping() && sel.kinds.iter().any(|k| k.is_damping()))
                {
                    continue;
                }
                // A candidate whose last fit was the no-effect value with no gain is not fitted
                // again: the effects accepted since do not make room for it (this halves the
                // later rounds).
                if dead.contains(&c.kind) {
                    continue;
                }
                progress(self.fits_done.min(total_fits), total_fits, c.name());
                self.fits_done += 1;
                let mut e = self.fitter.fit(c, &sel.accepted);
                // Damping and Coulomb friction explain the same misfit (both oppose the
                // wheel's motion): once a damping is in, it has taken the friction's share,
                // and the friction fitted on top of it alone gains little. Fitted jointly
                // with it, the pair is sized as a pair (back-EMF 0.69 with Coulomb 0.15 N·m
                // came out as back-EMF 1.22 and no friction). Not the other way round: a
                // damping fitted jointly with an accepted Coulomb friction took a share of
                // a stick-slip friction the smooth model misses (viscous friction accepted
                // with it, the friction 18 % low). Only when the friction alone found some:
                // the joint fit costs a second on a 60 s back-EMF log.
                let competes =
                    |k: EffectKind| c.kind == EffectKind::CoulombFriction && k.is_damping();
                let found_some = ((c.get)(&e) - c.no_effect_value()).abs() > 1e-3 * (c.hi - c.lo);
                if found_some && sel.kinds.iter().any(|&k| competes(k)) {
                    let mut joint_kinds = sel.kinds.clone();
                    joint_kinds.push(c.kind);
                    let mut joint = e;
                    self.fitter.refit(&mut joint_kinds, &mut joint, 2);
                    if joint_kinds.last() == Some(&c.kind)
                        && self.fitter.cost(&joint) < self.fitter.cost(&e)
                    {
                        e = joint;
                    }
                }
                let h = self.held(&e);
                tried.push((c, e, h));
            }
            if tried.is_empty() {
                break;
            }
            // Ranked by held-out gain, but a fit that ends on a bound of its physical range
            // after every candidate that does not: the data asks for a value the effect cannot
            // have (e.g. damping too small for back-EMF), so it is no explanation.
            tried.sort_by(|a, b| {
                a.0.at_bound((a.0.get)(&a.1))
                    .cmp(&b.0.at_bound((b.0.get)(&b.1)))
                    .then(a.2.0.total_cmp(&b.2.0))
            });
            let (c0, e0, h0) = &tried[0];
            // Accepted only if its gain is significant, its value is inside its physical
            // range, and its 95 % interval excludes the no-effect value. (A Bonferroni
            // correction for the candidates tried, 1 − 0.01/m, was measured and not kept:
            // on seed 1 it lost a true viscous friction and still accepted a deadzone for
            // cogging.)
            let accept = self.significant(&sel.current, h0) && !c0.at_bound((c0.get)(e0)) && {
                let ci = crate::assess::confidence(self.fitter.proj, self.pred, self.split, c0, e0);
                let none = c0.no_effect_value();
                !(ci[0] <= none && none <= ci[1])
            };
            for (k, (c, e, h)) in tried.iter().enumerate() {
                let sig = self.significant(&sel.current, h);
                if sig {
                    ever_significant.insert(c.kind);
                    significant_value.entry(c.kind).or_insert((c.get)(e));
                }
                let none = c.no_effect_value();
                if ((c.get)(e) - none).abs() < 1e-3 * (c.hi - c.lo) && sel.current.0 - h.0 <= 0.0 {
                    dead.insert(c.kind);
                }
                let r = self.result(c, e, sel.current.0 - h.0, sig, accept && k == 0);
                sel.results.insert(c.kind, (r, *e));
            }
            if !accept {
                break;
            }
            sel.accepted = *e0;
            sel.kinds.push(c0.kind);
            sel.current = h0.clone();
            if sel.kinds.len() > 1 {
                self.fitter.refit(&mut sel.kinds, &mut sel.accepted, 2);
                sel.current = self.held(&sel.accepted);
            }
        }
        self.swaps(&mut sel, &ever_significant, &significant_value, progress);
        self.backward(&mut sel);
        sel
    }

    /// Swaps: an effect accepted early may stand in for one found later (backlash's rotor
    /// for an input delay, say). Each accepted effect is replaced by each other candidate that
    /// was ever significant, fitted on top of the rest; a replacement is kept if it is a
    /// significant held-out gain.
    fn swaps(
        &mut self,
        sel: &mut Selection,
        ever_significant: &BTreeSet<EffectKind>,
        significant_value: &BTreeMap<EffectKind, f64>,
        progress: &mut dyn FnMut(usize, usize, &str),
    ) {
        let lib = self.lib;
        let total_fits = self.total_fits;
        if !sel.kinds.is_empty() {
            progress(self.fits_done.min(total_fits), total_fits, "swaps");
            let mut k = 0;
            while k < sel.kinds.len() {
                let out = self.fitter.candidate(sel.kinds[k]);
                let mut rest = sel.accepted;
                unset(out, &mut rest);
                let current_cost = self.fitter.cost(&sel.accepted);
                let others: Vec<EffectKind> = sel
                    .kinds
                    .iter()
                    .copied()
                    .filter(|n| *n != out.kind)
                    .collect();
                let mut best: Option<Fitted> = None;
                for c in lib {
                    if c.kind == out.kind
                        || !ever_significant.contains(&c.kind)
                        || others.contains(&c.kind)
                        || (c.kind.is_damping() && others.iter().any(|n| n.is_damping()))
                        || (c.kind.is_damping() && out.kind.is_damping())
                    {
                        continue;
                    }
                    let mut guess = rest;
                    (c.set)(
                        &mut guess,
                        significant_value.get(&c.kind).copied().unwrap_or(0.0),
                    );
                    if self.fitter.cost(&guess) >= current_cost {
                        continue;
                    }
                    let e = self.fitter.fit(c, &rest);
                    if c.at_bound((c.get)(&e)) {
                        continue;
                    }
                    let h = self.held(&e);
                    if self.significant(&sel.current, &h)
                        && best.as_ref().is_none_or(|b| h.0 < b.2.0)
                    {
                        best = Some((c, e, h));
                    }
                }
                if let Some((c, e, _)) = best {
                    sel.kinds[k] = c.kind;
                    sel.accepted = e;
                    self.fitter.refit(&mut sel.kinds, &mut sel.accepted, 2);
                    sel.current = self.held(&sel.accepted);
                    if let Some(r) = sel.results.get_mut(&out.kind) {
                        r.0.accepted = false;
                    }
                }
                k += 1;
            }
        }
    }

    /// Backward elimination: an accepted effect whose removal (the others re-fitted) is no
    /// significant held-out loss is dropped.
    fn backward(&mut self, sel: &mut Selection) {
        let mut k = 0;
        while sel.kinds.len() > 1 && k < sel.kinds.len() {
            let out = self.fitter.candidate(sel.kinds[k]);
            let mut rest: Vec<EffectKind> = sel
                .kinds
                .iter()
                .copied()
                .filter(|n| *n != out.kind)
                .collect();
            let mut e = sel.accepted;
            unset(out, &mut e);
            self.fitter.refit(&mut rest, &mut e, 1);
            let mut h = self.held(&e);
            // The rest may need a second pass to move back along a valley they share with
            // the effect taken out (a lag taken out for an input delay: one pass left the
            // back-EMF at 0.605 for a truth of 0.8 and kept the lag); worth it only when the
            // loss is small already.
            if self.significant(&h, &sel.current) && h.0 < BACKWARD_SECOND_PASS * sel.current.0 {
                self.fitter.refit(&mut rest, &mut e, 1);
                h = self.held(&e);
            }
            if !self.significant(&h, &sel.current) {
                // Dropped: the rest re-fitted once more (effects that stood in for the one
                // dropped move back along their shared valley: with a lag dropped for an
                // input delay, a back-EMF of 0.757 went on to the truth's 0.8).
                sel.kinds = rest;
                self.fitter.refit(&mut sel.kinds, &mut e, 2);
                sel.accepted = e;
                sel.current = self.held(&e);
                if let Some(r) = sel.results.get_mut(&out.kind) {
                    r.0.accepted = false;
                }
            } else {
                k += 1;
            }
        }
    }
}
