//! The stepwise selection both diagnoses run: forward rounds over the candidates not yet in
//! the model (the best enters when its held-out gain is significant, its value inside its
//! physical range and its 95 % interval clear of its no-effect value); pairs of candidates
//! when none enters alone; swaps of an accepted effect for one found later; backward
//! elimination of an effect whose removal loses nothing significant.
//!
//! The engine holds the order of these steps and the rules they share; a [`Model`] says how
//! a candidate is fitted, what its held-out error is, when a gain counts and which of the
//! optional steps it takes (pairs for the drive, swaps for the balancing robot, see
//! [`Model::tries_pairs`] and [`Model::tries_swaps`] for why).

use crate::significance::HeldOut;
use std::collections::{BTreeMap, BTreeSet};

/// Progress while fitting: `(done, total, what)`.
pub(crate) type Progress<'p> = dyn FnMut(usize, usize, &str) + 'p;

/// One fit of a round: `candidate` fitted on top of `kinds` (already in the model) at `base`.
pub(crate) struct Job<K, V> {
    pub(crate) candidate: K,
    pub(crate) kinds: Vec<K>,
    pub(crate) base: V,
}

/// A job of model `M`.
type JobOf<M> = Job<<M as Model>::Kind, <M as Model>::Values>;

/// Which fits a round does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Round {
    /// Each candidate on top of the accepted effects.
    Candidates,
    /// Pairs of candidates fitted jointly.
    Pairs,
}

/// The model of a stepwise selection: its candidates, their fits and held-out errors, and
/// the significance rules it judges by.
pub(crate) trait Model {
    /// A candidate effect.
    type Kind: Copy + Ord + std::fmt::Debug;
    /// Every effect's value (one model of the robot).
    type Values: Copy;
    /// A model's held-out error, in all and per held-out block.
    type Held: HeldOut + Clone;
    /// What the report keeps of a candidate tried.
    type Record;

    /// The candidates, in the order they are tried (ties go to the first).
    fn candidates(&self) -> &[Self::Kind];
    /// The kinds a candidate brings into the model: itself and the parameters fitted with it
    /// (the drive's Stribeck velocity with its static friction).
    fn members(&self, c: Self::Kind) -> Vec<Self::Kind> {
        vec![c]
    }
    /// Do `a` and `b` fit one regressor, so that only one of them is ever in the model (the
    /// balancing robot's back-EMF and viscous friction)?
    fn same_regressor(&self, _a: Self::Kind, _b: Self::Kind) -> bool {
        false
    }
    /// Fits every job of a forward round (or of the pairs), in order, each with its
    /// held-out error.
    fn fit_round(
        &mut self,
        round: Round,
        jobs: &[Job<Self::Kind, Self::Values>],
        progress: &mut Progress,
    ) -> Vec<(Self::Values, Self::Held)>;
    /// Fits `c` on top of `kinds` at `base` (a swap's replacement).
    fn fit_one(&mut self, c: Self::Kind, kinds: &[Self::Kind], base: &Self::Values)
    -> Self::Values;
    /// Re-fits `kinds` (all in the model) from `v`, `passes` times where the fit goes round.
    fn refit(&mut self, kinds: &mut Vec<Self::Kind>, v: &mut Self::Values, passes: usize);
    /// After `kinds`' newest entered at `v`: whatever the model does then (the balancing
    /// robot's fits are one candidate at a time, so all are re-fitted together; the drive's
    /// fit of a candidate is joint already). Returns whether `v` changed.
    fn after_entry(&mut self, _kinds: &mut Vec<Self::Kind>, _v: &mut Self::Values) -> bool {
        false
    }
    /// The model without `out` (`rest` re-fitted as the model does for a backward step),
    /// and its held-out error; `with` is the held-out error with `out`.
    fn without(
        &mut self,
        out: Self::Kind,
        rest: &mut Vec<Self::Kind>,
        v: &Self::Values,
        with: &Self::Held,
    ) -> (Self::Values, Self::Held);
    /// After `out` was dropped and `kinds` is the rest at `v`.
    fn after_drop(&mut self, _kinds: &mut Vec<Self::Kind>, _v: &mut Self::Values) {}
    fn held(&self, v: &Self::Values) -> Self::Held;
    /// Candidate `c`'s value in `v`.
    fn value(&self, c: Self::Kind, v: &Self::Values) -> f64;
    fn set_value(&self, c: Self::Kind, v: &mut Self::Values, x: f64);
    /// `v` without `c` (and its members).
    fn remove(&self, c: Self::Kind, v: &mut Self::Values);
    /// Is `x` on a bound of `c`'s physical range (the data ask for a value it cannot have)?
    fn at_bound(&self, c: Self::Kind, x: f64) -> bool;
    /// Is `x` `c`'s no-effect value (within a thousandth of its range)?
    fn is_no_effect(&self, c: Self::Kind, x: f64) -> bool;
    /// Does `c`'s 95 % interval in `v` (fitted with `kinds`) exclude its no-effect value?
    fn interval_excludes_no_effect(
        &self,
        c: Self::Kind,
        kinds: &[Self::Kind],
        v: &Self::Values,
    ) -> bool;
    /// Is going from `cur` to `new` a significant held-out gain for an effect to enter?
    fn enters(&self, cur: &Self::Held, new: &Self::Held) -> bool;
    /// Is `with` a significant held-out gain over `without` for an effect to stay?
    fn stays(&self, without: &Self::Held, with: &Self::Held) -> bool;
    /// The identification cost of `v` (a swap is only fitted when its starting value beats
    /// the model's).
    fn id_cost(&self, v: &Self::Values) -> f64;
    /// The report's record of candidate `c` tried at `v` (held-out `held`, `gain` over the
    /// model it was tried on top of, `significant` at the entry's level).
    fn record(
        &self,
        c: Self::Kind,
        v: &Self::Values,
        held: &Self::Held,
        gain: f64,
        significant: bool,
    ) -> Self::Record;
    /// Whether pairs of candidates are tried when none enters alone.
    fn tries_pairs(&self) -> bool {
        false
    }
    /// Whether a candidate whose fit was its no-effect value with no gain is left out of the
    /// later rounds.
    fn skips_dead(&self) -> bool {
        true
    }
    /// Whether an accepted effect may be swapped for a later one.
    fn tries_swaps(&self) -> bool {
        false
    }
    /// Reports progress `what` and counts `fits` fits done.
    fn progress(&mut self, what: &str, fits: usize, progress: &mut Progress);
}

/// The effects chosen and what the held-out blocks said of every candidate tried.
pub(crate) struct Selection<M: Model> {
    /// In the model, in the order they entered (with their members).
    pub(crate) kinds: Vec<M::Kind>,
    pub(crate) accepted: M::Values,
    /// The held-out error with the accepted effects.
    pub(crate) current: M::Held,
    /// Per candidate tried, its last record.
    pub(crate) results: BTreeMap<M::Kind, M::Record>,
}

impl<M: Model> Selection<M> {
    /// A selection that starts from `accepted` with `kinds` in it, held-out `current`.
    pub(crate) fn start(kinds: Vec<M::Kind>, accepted: M::Values, current: M::Held) -> Self {
        Selection {
            kinds,
            accepted,
            current,
            results: BTreeMap::new(),
        }
    }

    /// The accepted candidates (without the parameters fitted with them).
    pub(crate) fn primaries(&self, m: &M) -> Vec<M::Kind> {
        self.kinds
            .iter()
            .copied()
            .filter(|k| m.candidates().contains(k))
            .collect()
    }
}

/// What a forward round learnt for the swaps: the candidates ever significant, each with
/// its value when it first was.
struct Seen<K> {
    significant_value: BTreeMap<K, f64>,
    /// Candidates whose last fit was the no-effect value with no gain: the effects accepted
    /// since do not make room for them, so they are not fitted again (this halves the later
    /// rounds).
    dead: BTreeSet<K>,
}

/// The whole selection from `sel`: forward rounds (at most `max_effects`), swaps where the
/// model takes them, backward elimination.
pub(crate) fn select<M: Model>(
    m: &mut M,
    mut sel: Selection<M>,
    max_effects: usize,
    progress: &mut Progress,
) -> Selection<M> {
    let mut seen = Seen {
        significant_value: BTreeMap::new(),
        dead: BTreeSet::new(),
    };
    forward(m, &mut sel, &mut seen, max_effects, progress);
    if m.tries_swaps() {
        swaps(m, &mut sel, &seen, progress);
    }
    backward(m, &mut sel);
    sel
}

/// `kinds` with `new`'s members added.
fn with_members<M: Model>(m: &M, kinds: &[M::Kind], new: &[M::Kind]) -> Vec<M::Kind> {
    let mut all = kinds.to_vec();
    all.extend(new.iter().flat_map(|&c| m.members(c)));
    all
}

/// Is adding `new` (fitted to `v`, held-out `h`) to the selection accepted: a significant
/// held-out gain, each new effect inside its range with a 95 % interval that excludes its
/// no-effect value. (A Bonferroni correction for the candidates tried, 1 − 0.01/m, was
/// measured on the balancing self-check and not kept: on seed 1 it lost a true viscous
/// friction and still accepted a deadzone for cogging.)
fn acceptable<M: Model>(
    m: &M,
    sel: &Selection<M>,
    new: &[M::Kind],
    v: &M::Values,
    h: &M::Held,
) -> bool {
    let all = with_members(m, &sel.kinds, new);
    m.enters(&sel.current, h)
        && new
            .iter()
            .all(|&c| !m.at_bound(c, m.value(c, v)) && m.interval_excludes_no_effect(c, &all, v))
}

/// Forward rounds: each fits every candidate not yet accepted on top of those that are and
/// accepts the best if [`acceptable`]; when none is, pairs where the model tries them.
fn forward<M: Model>(
    m: &mut M,
    sel: &mut Selection<M>,
    seen: &mut Seen<M::Kind>,
    max_effects: usize,
    progress: &mut Progress,
) {
    for _round in 0..max_effects {
        let jobs: Vec<JobOf<M>> = m
            .candidates()
            .iter()
            .copied()
            .filter(|&c| {
                !sel.kinds.contains(&c)
                    && !sel.kinds.iter().any(|&k| m.same_regressor(c, k))
                    && !seen.dead.contains(&c)
            })
            .map(|c| Job {
                candidate: c,
                kinds: sel.kinds.clone(),
                base: sel.accepted,
            })
            .collect();
        if jobs.is_empty() {
            break;
        }
        let fitted = m.fit_round(Round::Candidates, &jobs, progress);
        let mut tried: Vec<(M::Kind, M::Values, M::Held)> = jobs
            .iter()
            .zip(fitted)
            .map(|(j, (v, h))| (j.candidate, v, h))
            .collect();
        // Ranked by held-out gain, but a fit that ends on a bound of its physical range
        // after every candidate that does not: the data asks for a value the effect cannot
        // have (e.g. damping too small for back-EMF), so it is no explanation.
        tried.sort_by(|a, b| {
            m.at_bound(a.0, m.value(a.0, &a.1))
                .cmp(&m.at_bound(b.0, m.value(b.0, &b.1)))
                .then(a.2.total().total_cmp(&b.2.total()))
        });
        for (c, v, h) in &tried {
            let sig = m.enters(&sel.current, h);
            let x = m.value(*c, v);
            if sig {
                seen.significant_value.entry(*c).or_insert(x);
            }
            let gain = sel.current.total() - h.total();
            if m.skips_dead() && m.is_no_effect(*c, x) && gain <= 0.0 {
                seen.dead.insert(*c);
            }
            let r = m.record(*c, v, h, gain, sig);
            sel.results.insert(*c, r);
        }
        let (c0, e0, h0) = &tried[0];
        if acceptable(m, sel, &[*c0], e0, h0) {
            sel.kinds.extend(m.members(*c0));
            sel.accepted = *e0;
            sel.current = h0.clone();
            if m.after_entry(&mut sel.kinds, &mut sel.accepted) {
                sel.current = m.held(&sel.accepted);
            }
            continue;
        }
        if !(m.tries_pairs()
            && sel.kinds.len() + 2 <= max_effects
            && pair(m, sel, &tried, progress))
        {
            break;
        }
    }
}

/// Effects that only show together: when no single candidate is accepted, the best three
/// are each tried with every other candidate, fitted jointly; the best pair enters if
/// [`acceptable`]. Returns whether it did.
fn pair<M: Model>(
    m: &mut M,
    sel: &mut Selection<M>,
    tried: &[(M::Kind, M::Values, M::Held)],
    progress: &mut Progress,
) -> bool {
    // Each pair's first (one of the best three alone) and the fit of its second on top.
    let mut firsts: Vec<M::Kind> = vec![];
    let mut fits: Vec<JobOf<M>> = vec![];
    for (c1, e1, _) in tried.iter().take(3) {
        for &c2 in m.candidates() {
            let seen = firsts
                .iter()
                .zip(&fits)
                .any(|(a, j)| *a == c2 && j.candidate == *c1);
            if c2 != *c1 && !sel.kinds.contains(&c2) && !seen {
                firsts.push(*c1);
                fits.push(Job {
                    candidate: c2,
                    kinds: with_members(m, &sel.kinds, &[*c1]),
                    base: *e1,
                });
            }
        }
    }
    let fitted = m.fit_round(Round::Pairs, &fits, progress);
    let best = firsts
        .iter()
        .zip(&fits)
        .zip(fitted)
        .map(|((c1, j), (v, h))| ([*c1, j.candidate], v, h))
        .min_by(|a, b| a.2.total().total_cmp(&b.2.total()));
    match best {
        Some((pair, v, h)) if acceptable(m, sel, &pair, &v, &h) => {
            let gain = sel.current.total() - h.total();
            for c in pair {
                let r = m.record(c, &v, &h, gain, true);
                sel.results.insert(c, r);
            }
            sel.kinds = with_members(m, &sel.kinds, &pair);
            sel.accepted = v;
            sel.current = h;
            true
        }
        _ => false,
    }
}

/// Swaps: an effect accepted early may stand in for one found later (backlash's rotor for an
/// input delay, say). Each accepted effect is replaced by each other candidate that was ever
/// significant, fitted on top of the rest; a replacement is kept if it is a significant
/// held-out gain. A replacement is only fitted when, at its value when it was first
/// significant, it already does better than the effect it would replace (its later fits, on
/// top of the effect standing in for it, have collapsed).
fn swaps<M: Model>(
    m: &mut M,
    sel: &mut Selection<M>,
    seen: &Seen<M::Kind>,
    progress: &mut Progress,
) {
    if sel.kinds.is_empty() {
        return;
    }
    m.progress("swaps", 0, progress);
    let mut k = 0;
    while k < sel.kinds.len() {
        let out = sel.kinds[k];
        let mut rest = sel.accepted;
        m.remove(out, &mut rest);
        let current_cost = m.id_cost(&sel.accepted);
        let others: Vec<M::Kind> = sel.kinds.iter().copied().filter(|n| *n != out).collect();
        let mut best: Option<(M::Kind, M::Values, M::Held)> = None;
        for c in m.candidates().to_vec() {
            let Some(&first_value) = seen.significant_value.get(&c) else {
                continue;
            };
            if c == out
                || others.contains(&c)
                || others.iter().any(|&n| m.same_regressor(c, n))
                || m.same_regressor(c, out)
            {
                continue;
            }
            let mut guess = rest;
            m.set_value(c, &mut guess, first_value);
            if m.id_cost(&guess) >= current_cost {
                continue;
            }
            let v = m.fit_one(c, &others, &rest);
            if m.at_bound(c, m.value(c, &v)) {
                continue;
            }
            let h = m.held(&v);
            if m.enters(&sel.current, &h) && best.as_ref().is_none_or(|b| h.total() < b.2.total()) {
                best = Some((c, v, h));
            }
        }
        if let Some((c, v, _)) = best {
            sel.kinds[k] = c;
            sel.accepted = v;
            m.refit(&mut sel.kinds, &mut sel.accepted, 2);
            sel.current = m.held(&sel.accepted);
        }
        k += 1;
    }
}

/// Backward elimination: an accepted effect whose removal (the rest re-fitted) is no
/// significant held-out loss at the model's level to stay ([`Model::stays`]) is dropped.
fn backward<M: Model>(m: &mut M, sel: &mut Selection<M>) {
    let mut k = 0;
    loop {
        let primaries = sel.primaries(m);
        if primaries.len() <= 1 || k >= primaries.len() {
            break;
        }
        let out = primaries[k];
        let members = m.members(out);
        let mut rest: Vec<M::Kind> = sel
            .kinds
            .iter()
            .copied()
            .filter(|n| !members.contains(n))
            .collect();
        let (mut v, h) = m.without(out, &mut rest, &sel.accepted, &sel.current);
        if m.stays(&h, &sel.current) {
            k += 1;
            continue;
        }
        m.after_drop(&mut rest, &mut v);
        sel.kinds = rest;
        sel.accepted = v;
        sel.current = m.held(&v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A toy model of three candidates on one value each: the held-out error of a model is
    /// the distance of its values from a truth, per block the same; candidate 2 is the
    /// same regressor as candidate 1.
    struct Toy {
        truth: [f64; 3],
        kinds: [usize; 3],
        pairs: bool,
        /// A candidate fitted on its own finds nothing.
        nothing_alone: bool,
    }

    impl Model for Toy {
        type Kind = usize;
        type Values = [f64; 3];
        type Held = (f64, Vec<f64>);
        type Record = f64;
        fn candidates(&self) -> &[usize] {
            &self.kinds
        }
        fn same_regressor(&self, a: usize, b: usize) -> bool {
            a != 0 && b != 0
        }
        fn fit_round(
            &mut self,
            _: Round,
            jobs: &[Job<usize, [f64; 3]>],
            _: &mut Progress,
        ) -> Vec<([f64; 3], (f64, Vec<f64>))> {
            jobs.iter()
                .map(|j| {
                    let v = self.fit_one(j.candidate, &j.kinds, &j.base);
                    (v, self.held(&v))
                })
                .collect()
        }
        fn fit_one(&mut self, c: usize, kinds: &[usize], base: &[f64; 3]) -> [f64; 3] {
            // Fitted jointly with others, a candidate finds them all.
            let mut v = *base;
            if self.nothing_alone && kinds.is_empty() {
                v[c] = 0.0;
                return v;
            }
            for &k in kinds.iter().chain([c].iter()) {
                v[k] = self.truth[k];
            }
            v
        }
        fn refit(&mut self, kinds: &mut Vec<usize>, v: &mut [f64; 3], _: usize) {
            for &k in kinds.iter() {
                v[k] = self.truth[k];
            }
        }
        fn without(
            &mut self,
            out: usize,
            rest: &mut Vec<usize>,
            v: &[f64; 3],
            _: &(f64, Vec<f64>),
        ) -> ([f64; 3], (f64, Vec<f64>)) {
            let mut v = *v;
            v[out] = 0.0;
            self.refit(rest, &mut v, 1);
            (v, self.held(&v))
        }
        fn held(&self, v: &[f64; 3]) -> (f64, Vec<f64>) {
            let e: f64 = (0..3).map(|k| (v[k] - self.truth[k]).abs()).sum::<f64>() + 0.01;
            (e, (0..12).map(|b| e * (1.0 + 0.01 * b as f64)).collect())
        }
        fn value(&self, c: usize, v: &[f64; 3]) -> f64 {
            v[c]
        }
        fn set_value(&self, c: usize, v: &mut [f64; 3], x: f64) {
            v[c] = x;
        }
        fn remove(&self, c: usize, v: &mut [f64; 3]) {
            v[c] = 0.0;
        }
        fn at_bound(&self, _: usize, x: f64) -> bool {
            x >= 10.0
        }
        fn is_no_effect(&self, _: usize, x: f64) -> bool {
            x == 0.0
        }
        fn interval_excludes_no_effect(&self, c: usize, _: &[usize], v: &[f64; 3]) -> bool {
            v[c] != 0.0
        }
        fn enters(&self, cur: &(f64, Vec<f64>), new: &(f64, Vec<f64>)) -> bool {
            crate::significance::GainRule::balancing(0.01).significant(cur, new)
        }
        fn stays(&self, without: &(f64, Vec<f64>), with: &(f64, Vec<f64>)) -> bool {
            self.enters(without, with)
        }
        fn id_cost(&self, v: &[f64; 3]) -> f64 {
            self.held(v).0
        }
        fn record(&self, _: usize, _: &[f64; 3], _: &(f64, Vec<f64>), gain: f64, _: bool) -> f64 {
            gain
        }
        fn tries_pairs(&self) -> bool {
            self.pairs
        }
        fn progress(&mut self, _: &str, _: usize, _: &mut Progress) {}
    }

    fn run(truth: [f64; 3], pairs: bool, nothing_alone: bool) -> Vec<usize> {
        let mut m = Toy {
            truth,
            kinds: [0, 1, 2],
            pairs,
            nothing_alone,
        };
        let h = m.held(&[0.0; 3]);
        let sel = select(
            &mut m,
            Selection::start(vec![], [0.0; 3], h),
            3,
            &mut |_, _, _| {},
        );
        sel.kinds
    }

    #[test]
    fn the_effects_that_made_the_log_enter_and_one_regressor_enters_once() {
        // Candidates 0 and 1 are in the truth: both enter, the larger first.
        assert_eq!(run([0.5, 2.0, 0.0], false, false), vec![1, 0]);
        // Candidate 2 shares candidate 1's regressor: once 1 is in, 2 is never tried.
        assert_eq!(run([0.0, 2.0, 1.5], false, false), vec![1]);
        // Nothing in the truth: nothing enters.
        assert!(run([0.0; 3], false, false).is_empty());
        // A candidate out of its range (10 is its bound) does not enter.
        assert!(run([0.0, 0.0, 20.0], false, false).is_empty());
    }

    #[test]
    fn a_pair_enters_when_neither_does_alone() {
        // Nothing shows alone: without pairs nothing enters, with them the pair that made
        // the log (candidates 0 and 1) enters together.
        assert_eq!(run([1.0, 0.5, 0.0], true, true), vec![0, 1]);
        assert!(run([1.0, 0.5, 0.0], false, true).is_empty());
    }
}
