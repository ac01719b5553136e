//! The balancing diagnosis's stepwise selection of effects by their held-out gain: the
//! shared engine (`crate::stepwise`) with this model's fits (one candidate at a time, the
//! accepted effects then re-fitted together), its swaps, a second start from the motors' own
//! back-EMF for effects that only show together, and each accepted effect's marginal gain in
//! the final model.

use crate::effects::{Candidate, EffectKind, EffectParams, Shape, motor_back_emf};
use crate::fit::{Fitter, unset};
use crate::predictor::Predictor;
use crate::report::EffectResult;
use crate::split::Split;
use crate::stepwise::{self, Job, Progress, Round};
use std::collections::BTreeMap;
use twip_model::Params;

/// Held-out total NRMSE and its value per held-out block.
pub(crate) type Held = (f64, Vec<f64>);

/// The outcome of a selection: the model, the accepted effects, its held-out error, and the
/// result of every candidate tried (with the effects it was last fitted with).
pub(crate) struct Selection {
    pub(crate) accepted: EffectParams,
    pub(crate) kinds: Vec<EffectKind>,
    pub(crate) current: Held,
    pub(crate) results: BTreeMap<EffectKind, (EffectResult, EffectParams)>,
    /// Effects the selection found but did not keep: together they removed less than
    /// [`STAND_IN_SHARE`](crate::significance::STAND_IN_SHARE) of a gap that stays unexplained (see [`Balancing::run`]).
    pub(crate) stand_ins: Vec<EffectKind>,
    /// The share of the gap above the noise floor the stand-ins removed.
    pub(crate) stand_ins_removed: f64,
}

/// The balancing robot's model of the stepwise selection: the fitter, the held-out blocks,
/// the nominal model's held-out error and the noise floor.
pub(crate) struct Balancing<'a> {
    pub(crate) fitter: Fitter<'a>,
    pred: &'a Predictor<'a>,
    lib: &'a [Candidate],
    /// The library's kinds, in its order.
    kinds: Vec<EffectKind>,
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
pub(crate) const BACKWARD_SECOND_PASS: f64 = 1.05;

impl<'a> Balancing<'a> {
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
        let mut s = Balancing {
            fitter,
            pred,
            lib,
            kinds: lib.iter().map(|c| c.kind).collect(),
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
    pub(crate) fn run(&mut self, params: &Params, progress: &mut Progress) -> Selection {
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
        let (nominal, floor) = (self.nominal.0, self.floor);
        let gap = |sel: &Selection| crate::verdict::Remaining {
            nominal,
            after: sel.current.0,
            floor,
        };
        let (excess, removed) = (gap(&sel).nominal_excess(), gap(&sel).removed());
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
        let removed = gap(&sel).removed();
        if !sel.kinds.is_empty()
            && excess > clear
            && gap(&sel).excess() > clear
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

    /// One stepwise selection ([`stepwise::select`]) from `start`, with `start_kinds`
    /// already accepted.
    fn select(
        &mut self,
        start: EffectParams,
        start_kinds: Vec<EffectKind>,
        progress: &mut Progress,
    ) -> Selection {
        let current = if start_kinds.is_empty() {
            self.nominal.clone()
        } else {
            self.held(&start)
        };
        let max_effects = self.max_effects;
        let s = stepwise::select(
            self,
            stepwise::Selection::start(start_kinds, start, current),
            max_effects,
            progress,
        );
        Selection {
            accepted: s.accepted,
            kinds: s.kinds,
            current: s.current,
            results: s.results,
            stand_ins: vec![],
            stand_ins_removed: 0.0,
        }
    }

    fn cand(&self, kind: EffectKind) -> &'a Candidate {
        self.fitter.candidate(kind)
    }
}

impl stepwise::Model for Balancing<'_> {
    type Kind = EffectKind;
    type Values = EffectParams;
    type Held = Held;
    type Record = (EffectResult, EffectParams);

    fn candidates(&self) -> &[EffectKind] {
        &self.kinds
    }

    /// Back-EMF and viscous friction are one regressor (a damping): once one is in, the
    /// other is not tried, and the re-fit moves the damping to the other label when that
    /// fits better ([`Fitter::refit`]).
    fn same_regressor(&self, a: EffectKind, b: EffectKind) -> bool {
        a.is_damping() && b.is_damping()
    }

    fn fit_round(
        &mut self,
        _round: Round,
        jobs: &[Job<EffectKind, EffectParams>],
        progress: &mut Progress,
    ) -> Vec<(EffectParams, Held)> {
        let mut out = vec![];
        for job in jobs {
            let c = self.cand(job.candidate);
            stepwise::Model::progress(self, c.name(), 1, progress);
            let mut e = self.fitter.fit(c, &job.base);
            // Damping and Coulomb friction explain the same misfit (both oppose the
            // wheel's motion): once a damping is in, it has taken the friction's share,
            // and the friction fitted on top of it alone gains little. Fitted jointly
            // with it, the pair is sized as a pair (back-EMF 0.69 with Coulomb 0.15 N·m
            // came out as back-EMF 1.22 and no friction). Not the other way round: a
            // damping fitted jointly with an accepted Coulomb friction took a share of
            // a stick-slip friction the smooth model misses (viscous friction accepted
            // with it, the friction 18 % low). Only when the friction alone found some:
            // the joint fit costs a second on a 60 s back-EMF log.
            let competes = |k: EffectKind| c.kind == EffectKind::CoulombFriction && k.is_damping();
            let found_some = ((c.get)(&e) - c.no_effect_value()).abs() > 1e-3 * (c.hi - c.lo);
            if found_some && job.kinds.iter().any(|&k| competes(k)) {
                let mut joint_kinds = job.kinds.clone();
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
            out.push((e, h));
        }
        out
    }

    fn fit_one(
        &mut self,
        c: EffectKind,
        _kinds: &[EffectKind],
        base: &EffectParams,
    ) -> EffectParams {
        let c = self.cand(c);
        self.fitter.fit(c, base)
    }

    fn refit(&mut self, kinds: &mut Vec<EffectKind>, v: &mut EffectParams, passes: usize) {
        self.fitter.refit(kinds, v, passes);
    }

    /// A candidate is fitted alone on top of the others: once in, all are re-fitted together
    /// (twice round).
    fn after_entry(&mut self, kinds: &mut Vec<EffectKind>, v: &mut EffectParams) -> bool {
        if kinds.len() > 1 {
            self.fitter.refit(kinds, v, 2);
            return true;
        }
        false
    }

    /// The rest re-fitted once, and a second time to move back along a valley they share
    /// with the effect taken out when the loss is small already (a lag taken out for an input
    /// delay: one pass left the back-EMF at 0.605 for a truth of 0.8 and kept the lag).
    fn without(
        &mut self,
        out: EffectKind,
        rest: &mut Vec<EffectKind>,
        v: &EffectParams,
        with: &Held,
    ) -> (EffectParams, Held) {
        let mut e = *v;
        unset(self.cand(out), &mut e);
        self.fitter.refit(rest, &mut e, 1);
        let mut h = self.held(&e);
        if self.significant(&h, with) && h.0 < BACKWARD_SECOND_PASS * with.0 {
            self.fitter.refit(rest, &mut e, 1);
            h = self.held(&e);
        }
        (e, h)
    }

    /// Dropped: the rest re-fitted once more (effects that stood in for the one dropped move
    /// back along their shared valley: with a lag dropped for an input delay, a back-EMF of
    /// 0.757 went on to the truth's 0.8).
    fn after_drop(&mut self, kinds: &mut Vec<EffectKind>, v: &mut EffectParams) {
        self.fitter.refit(kinds, v, 2);
    }

    fn held(&self, v: &EffectParams) -> Held {
        Balancing::held(self, v)
    }

    fn value(&self, c: EffectKind, v: &EffectParams) -> f64 {
        (self.cand(c).get)(v)
    }

    fn set_value(&self, c: EffectKind, v: &mut EffectParams, x: f64) {
        (self.cand(c).set)(v, x);
    }

    fn remove(&self, c: EffectKind, v: &mut EffectParams) {
        unset(self.cand(c), v);
    }

    fn at_bound(&self, c: EffectKind, x: f64) -> bool {
        self.cand(c).at_bound(x)
    }

    fn is_no_effect(&self, c: EffectKind, x: f64) -> bool {
        let c = self.cand(c);
        (x - c.no_effect_value()).abs() < 1e-3 * (c.hi - c.lo)
    }

    fn interval_excludes_no_effect(
        &self,
        c: EffectKind,
        _kinds: &[EffectKind],
        v: &EffectParams,
    ) -> bool {
        let c = self.cand(c);
        let ci = crate::assess::confidence(self.fitter.proj, self.pred, self.split, c, v);
        let none = c.no_effect_value();
        !(ci[0] <= none && none <= ci[1])
    }

    fn enters(&self, cur: &Held, new: &Held) -> bool {
        self.significant(cur, new)
    }

    /// The same test as to enter (99 %).
    fn stays(&self, without: &Held, with: &Held) -> bool {
        self.significant(without, with)
    }

    fn id_cost(&self, v: &EffectParams) -> f64 {
        self.fitter.cost(v)
    }

    fn record(
        &self,
        c: EffectKind,
        v: &EffectParams,
        _held: &Held,
        gain: f64,
        significant: bool,
    ) -> (EffectResult, EffectParams) {
        // Whether it is accepted is set once the selection is done (see `run`).
        (self.result(self.cand(c), v, gain, significant, false), *v)
    }

    /// An effect accepted early may stand in for one found later (backlash's rotor for an
    /// input delay, say): the balancing robot's effects overlap more than a drive's.
    fn tries_swaps(&self) -> bool {
        true
    }

    fn progress(&mut self, what: &str, fits: usize, progress: &mut Progress) {
        progress(self.fits_done.min(self.total_fits), self.total_fits, what);
        self.fits_done += fits;
    }
}
