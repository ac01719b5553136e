//! Fitting one candidate, or every accepted effect together, on the identification windows:
//! bounded line searches on the projected cost ([`crate::projection`]), a candidate's form
//! (the gear contact of backlash) with its size, and coordinate descent with pattern moves
//! over the accepted effects.

use crate::effects::{Candidate, EffectKind, EffectParams};
use crate::predictor::Predictor;
use crate::projection::InitProjection;
use std::collections::BTreeSet;

/// Coordinate passes over a candidate's form and size after its first fit, at most, before
/// the simplex search takes over.
const SHAPE_PASSES_BEFORE_SIMPLEX: usize = 1;
/// The relative cost reduction the size must find, with the form's starting values, for the
/// form to be searched.
const SHAPE_GAIN: f64 = 0.05;

/// Intervals of the first grid over the range of a candidate whose cost is smooth in its
/// size (see `EffectKind::cost_is_smooth`); 10 for the others.
pub(crate) const SMOOTH_GRID: usize = 4;
/// Golden-section steps of such a fit before its parabolic step (12 for the others).
pub(crate) const SMOOTH_STEPS: usize = 8;
/// Evaluations of each simplex search over a candidate's form and size.
const SIMPLEX_EVALS: usize = 30;
/// Simplex searches at most, each from the last one's best point with a fresh simplex.
const SIMPLEX_RESTARTS: usize = 4;
/// The relative cost reduction a simplex search must find for another to start.
const SIMPLEX_GAIN: f64 = 0.01;

/// Bounded 1-D minimisation: a grid, then golden section around the best grid point.
pub(crate) fn minimise(f: &mut dyn FnMut(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    minimise_with(f, lo, hi, 10, 12)
}

/// [`minimise`] with a grid of `n` intervals and `steps` golden-section steps.
pub(crate) fn minimise_with(
    f: &mut dyn FnMut(f64) -> f64,
    lo: f64,
    hi: f64,
    n: usize,
    steps: usize,
) -> (f64, f64) {
    let grid: Vec<f64> = (0..=n)
        .map(|i| lo + (hi - lo) * i as f64 / n as f64)
        .collect();
    let vals: Vec<f64> = grid.iter().map(|&x| f(x)).collect();
    let best = (0..=n)
        .min_by(|&a, &b| vals[a].total_cmp(&vals[b]))
        .unwrap_or(0);
    let (mut a, mut b) = (grid[best.saturating_sub(1)], grid[(best + 1).min(n)]);
    let g = 0.618_033_988_75;
    let mut c = b - g * (b - a);
    let mut dd = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(dd));
    for _ in 0..steps {
        if fc < fd {
            b = dd;
            dd = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = dd;
            fc = fd;
            dd = a + g * (b - a);
            fd = f(dd);
        }
    }
    let (mut x, mut fx) = if fc < fd { (c, fc) } else { (dd, fd) };
    // One parabolic step through the two inner golden-section points and the bracket's
    // midpoint refines a smooth minimum (kept only if it is lower).
    let mid = 0.5 * (a + b);
    let fm = f(mid);
    let pts = [(c, fc), (mid, fm), (dd, fd)];
    let (x0, f0, x1, f1, x2, f2) = (pts[0].0, pts[0].1, pts[1].0, pts[1].1, pts[2].0, pts[2].1);
    let num = (x1 - x0).powi(2) * (f1 - f2) - (x1 - x2).powi(2) * (f1 - f0);
    let den = (x1 - x0) * (f1 - f2) - (x1 - x2) * (f1 - f0);
    if fm < fx {
        (x, fx) = (mid, fm);
    }
    if den.abs() > 1e-300 {
        let xp = (x1 - 0.5 * num / den).clamp(a, b);
        let fp = f(xp);
        if fp < fx {
            (x, fx) = (xp, fp);
        }
    }
    if vals[best] < fx {
        (grid[best], vals[best])
    } else {
        (x, fx)
    }
}

/// Nelder–Mead's simplex search from `x0` (initial simplex: `x0` and one step `steps[i]`
/// along each coordinate), about `max_evals` evaluations of `f` (a last shrink can add up to
/// n − 1 more); the best point and its value. It follows a narrow valley that lies across
/// the coordinates, where coordinate steps stall. A value that is not a number counts as
/// infinite.
pub(crate) fn nelder_mead(
    f: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    f0: f64,
    steps: &[f64],
    max_evals: usize,
) -> (Vec<f64>, f64) {
    let n = x0.len();
    let mut f = |x: &[f64]| {
        let v = f(x);
        if v.is_nan() { f64::INFINITY } else { v }
    };
    let mut pts: Vec<(Vec<f64>, f64)> = vec![(x0.to_vec(), f0)];
    let mut evals = 0;
    for i in 0..n {
        let mut x = x0.to_vec();
        x[i] += steps[i];
        let fx = f(&x);
        evals += 1;
        pts.push((x, fx));
    }
    while evals + 2 <= max_evals {
        pts.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (pts[0].1, pts[n].1);
        if worst - best <= 1e-4 * best.abs() + 1e-12 {
            break;
        }
        let centroid: Vec<f64> = (0..n)
            .map(|i| pts[..n].iter().map(|p| p.0[i]).sum::<f64>() / n as f64)
            .collect();
        let towards = |t: f64| -> Vec<f64> {
            centroid
                .iter()
                .zip(&pts[n].0)
                .map(|(c, w)| c + t * (c - w))
                .collect()
        };
        let xr = towards(1.0);
        let fr = f(&xr);
        evals += 1;
        if fr < best {
            let xe = towards(2.0);
            let fe = f(&xe);
            evals += 1;
            pts[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < pts[n - 1].1 {
            pts[n] = (xr, fr);
        } else {
            let xc = if fr < worst {
                towards(0.5)
            } else {
                towards(-0.5)
            };
            let fc = f(&xc);
            evals += 1;
            if fc < fr.min(worst) {
                pts[n] = (xc, fc);
            } else {
                // Shrink towards the best point.
                let b = pts[0].0.clone();
                for p in pts.iter_mut().skip(1) {
                    for (v, bv) in p.0.iter_mut().zip(&b) {
                        *v = bv + 0.5 * (*v - bv);
                    }
                    p.1 = f(&p.0);
                    evals += 1;
                }
            }
        }
    }
    pts.sort_by(|a, b| a.1.total_cmp(&b.1));
    pts.swap_remove(0)
}

/// Fits candidates of the library on the identification windows `id`.
pub(crate) struct Fitter<'a> {
    pred: &'a Predictor<'a>,
    pub(crate) proj: &'a InitProjection,
    lib: &'a [Candidate],
    id: &'a [usize],
    /// The forms that a search produced (a form never searched keeps its starting values,
    /// which the report then leaves out).
    searched_forms: BTreeSet<Vec<u64>>,
}

fn form_key(c: &Candidate, e: &EffectParams) -> Vec<u64> {
    c.shape.iter().map(|s| (s.get)(e).to_bits()).collect()
}

fn linear(t: f64) -> f64 {
    t
}

impl<'a> Fitter<'a> {
    pub(crate) fn new(
        pred: &'a Predictor<'a>,
        proj: &'a InitProjection,
        lib: &'a [Candidate],
        id: &'a [usize],
    ) -> Self {
        Fitter {
            pred,
            proj,
            lib,
            id,
            searched_forms: BTreeSet::new(),
        }
    }

    /// The library's candidate of `kind` (only kinds from the library are ever asked for).
    pub(crate) fn candidate(&self, kind: EffectKind) -> &'a Candidate {
        self.lib
            .iter()
            .find(|c| c.kind == kind)
            .expect("accepted from the library")
    }

    /// The projected identification cost of `e`.
    pub(crate) fn cost(&self, e: &EffectParams) -> f64 {
        self.proj.cost(self.pred, e, self.id)
    }

    /// Whether `c`'s form in `e` came from a search (and so belongs in the report).
    pub(crate) fn form_searched(&self, c: &Candidate, e: &EffectParams) -> bool {
        self.searched_forms.contains(&form_key(c, e))
    }

    /// The best value over [lo, hi] (in `map`'s coordinate) of the parameter that `set`
    /// writes, the rest of `e` held, and its cost: a grid of `n` intervals, then `steps`
    /// golden-section steps.
    fn search(
        &self,
        set: fn(&mut EffectParams, f64),
        map: &dyn Fn(f64) -> f64,
        e: &EffectParams,
        (lo, hi): (f64, f64),
        n: usize,
        steps: usize,
    ) -> (f64, f64) {
        let (t, ft) = minimise_with(
            &mut |t| {
                let mut q = *e;
                set(&mut q, map(t));
                self.cost(&q)
            },
            lo,
            hi,
            n,
            steps,
        );
        (map(t), ft)
    }

    /// Searches a candidate's form and its size in passes from `e` (whose cost is `here`):
    /// each pass fits the form's parameters in turn, then the size, then a pattern move, and
    /// every step keeps its result only if it lowers the cost. With `global`, the first pass
    /// searches each form parameter over its whole range; otherwise around its value.
    fn form(
        &mut self,
        c: &Candidate,
        mut e: EffectParams,
        mut here: f64,
        global: bool,
        passes: usize,
    ) -> EffectParams {
        // In the size and the form's (log) parameters, which pattern moves interpolate.
        let coords = |e: &EffectParams| -> Vec<f64> {
            std::iter::once((c.get)(e))
                .chain(c.shape.iter().map(|s| {
                    let v = (s.get)(e);
                    if s.log { v.ln() } else { v }
                }))
                .collect()
        };
        let at = |base: &EffectParams, x: &[f64]| {
            let mut q = *base;
            (c.set)(&mut q, x[0].clamp(c.lo, c.hi));
            for (s, v) in c.shape.iter().zip(&x[1..]) {
                let v = if s.log { v.exp() } else { *v };
                (s.set)(&mut q, v.clamp(s.lo, s.hi));
            }
            q
        };
        let mut last = f64::INFINITY;
        for pass in 0..passes {
            let start = coords(&e);
            for s in c.shape {
                let map = |t: f64| if s.log { t.exp() } else { t };
                let unmap = |v: f64| if s.log { v.ln() } else { v };
                // First over the whole range (a contact's damping has a narrow valley), then
                // around the value found.
                let (lo, hi, n, steps) = if pass == 0 && global {
                    (unmap(s.lo), unmap(s.hi), s.grid, 5)
                } else {
                    let v = unmap((s.get)(&e));
                    let r = (unmap(s.hi) - unmap(s.lo)) / s.grid as f64;
                    ((v - r).max(unmap(s.lo)), (v + r).min(unmap(s.hi)), 2, 4)
                };
                let (v, fv) = self.search(s.set, &map, &e, (lo, hi), n, steps);
                if fv < here {
                    (s.set)(&mut e, v);
                    here = fv;
                }
            }
            let v = (c.get)(&e);
            let r = 0.25 * v;
            let (x, fx) = self.search(
                c.set,
                &linear,
                &e,
                ((v - r).max(c.lo), (v + r).min(c.hi)),
                2,
                4,
            );
            if fx < here {
                (c.set)(&mut e, x);
                here = fx;
            }
            // Pattern move (Hooke–Jeeves): the size and the contact trade off along a curved
            // valley (a wider gap with a softer, more damped contact), which coordinate steps
            // only creep along.
            let (from, to) = (start, coords(&e));
            let along = |t: f64| -> Vec<f64> {
                from.iter().zip(&to).map(|(a, b)| a + t * (b - a)).collect()
            };
            let (t, ct) = minimise_with(&mut |t| self.cost(&at(&e, &along(t))), 1.0, 3.0, 2, 3);
            if ct < here {
                e = at(&e, &along(t));
                here = ct;
            }
            // Passes until one gains less than 2 %.
            if here > last * (1.0 - 0.02) {
                break;
            }
            last = here;
        }
        // The contact's parameters and the gap trade off along a narrow valley that lies
        // across all three coordinates (a gap found too narrow with a stiffer, more damped
        // contact, measured on an independent generator's log: 10× the cost of the truth's),
        // which coordinate passes and pattern moves stall in. A simplex search follows it;
        // restarted while a restart gains, because its simplex collapses on the cost's
        // jitter before it reaches the valley's floor.
        if global {
            let mut x0 = coords(&e);
            let mut steps = vec![0.1 * x0[0].abs().max(1e-3 * (c.hi - c.lo))];
            steps.extend(
                c.shape
                    .iter()
                    .map(|s| if s.log { 0.2 } else { 0.1 * (s.hi - s.lo) }),
            );
            for _ in 0..SIMPLEX_RESTARTS {
                let (x, fx) = nelder_mead(
                    &mut |x| self.cost(&at(&e, x)),
                    &x0,
                    here,
                    &steps,
                    SIMPLEX_EVALS,
                );
                if fx >= here * (1.0 - SIMPLEX_GAIN) {
                    if fx < here {
                        e = at(&e, &x);
                    }
                    break;
                }
                e = at(&e, &x);
                here = fx;
                x0 = x;
            }
        }
        self.searched_forms.insert(form_key(c, &e));
        e
    }

    /// Fits one candidate's parameter on top of `base` (the projected identification cost);
    /// a candidate with a form to fit (backlash's contact) then fits that and its size again,
    /// in turn, each around its current value — unless its size found nothing.
    pub(crate) fn fit(&mut self, c: &Candidate, base: &EffectParams) -> EffectParams {
        // On top of a gap, the observer is held at `base`'s estimates while this effect is
        // fitted (see `TrackCache::pin`).
        let pred = self.pred;
        let _observer = (c.shape.is_empty() && base.backlash > 0.0).then(|| pred.pin(base));
        let mut e = *base;
        // A candidate with a form costs more per trial (backlash's observer): fewer steps. A
        // smooth cost needs a coarse grid only (its last steps are a parabola's).
        let (grid, steps) = if c.kind.cost_is_smooth() {
            (SMOOTH_GRID, SMOOTH_STEPS)
        } else if c.shape.is_empty() {
            (10, 12)
        } else {
            (10, 8)
        };
        let (x, fx) = self.search(c.set, &linear, &e, (c.lo, c.hi), grid, steps);
        (c.set)(&mut e, x);
        if c.shape.is_empty() {
            // Held at `base`, the observer lacked this effect; one it sees (back-EMF damps the
            // rotor's flight, an input delay shifts it) and that explains something (1 % of
            // the cost) is fitted again around its value with the observer at that value.
            let none = c.no_effect_value();
            if base.backlash > 0.0
                && c.drives_rotor
                && (x - none).abs() > 1e-3 * (c.hi - c.lo)
                && fx < 0.99 * self.cost(base)
            {
                let _again = pred.pin(&e);
                let r = 0.5 * (x - none).abs();
                let (x, fx2) = self.search(
                    c.set,
                    &linear,
                    &e,
                    ((x - r).max(c.lo), (x + r).min(c.hi)),
                    4,
                    6,
                );
                let mut t = e;
                (c.set)(&mut t, x);
                if fx2 < self.cost(&e) {
                    e = t;
                }
            }
            return e;
        }
        // The form only matters, and is only searched, when the size found a clear gain
        // with the form's starting values. (A later joint re-fit, on top of the gap itself,
        // searches it around its values.)
        if fx >= self.cost(base) * (1.0 - SHAPE_GAIN) {
            return e;
        }
        self.form(c, e, fx, true, SHAPE_PASSES_BEFORE_SIMPLEX)
    }

    /// The size of accepted effect `kind` in `e`; for a damping, the damping whichever its
    /// label (back-EMF and viscous friction are one regressor).
    fn value(&self, kind: EffectKind, e: &EffectParams) -> f64 {
        if kind.is_damping() {
            e.back_emf + e.viscous
        } else {
            (self.candidate(kind).get)(e)
        }
    }

    /// Re-fits every accepted parameter on top of the others (coordinate descent): an effect
    /// accepted early absorbs part of one found later, and would keep it otherwise. The
    /// damping (back-EMF or viscous friction: one regressor) moves to the other label when it
    /// ends on its own label's bound and the other fits better.
    pub(crate) fn refit(&mut self, kinds: &mut [EffectKind], e: &mut EffectParams, passes: usize) {
        for _ in 0..passes {
            let start = *e;
            for kind in kinds.iter_mut() {
                if kind.is_damping() {
                    let bemf = self.candidate(EffectKind::BackEmf);
                    let visc = self.candidate(EffectKind::ViscousFriction);
                    let mut base = *e;
                    unset(bemf, &mut base);
                    unset(visc, &mut base);
                    // Re-fitted under its label; if that ends on the label's bound, under the
                    // other label too (each within its own bounds: with a gear gap they act
                    // on different speeds, back-EMF on the rotor's, friction on the
                    // wheel's), and the better kept.
                    let (this, other) = if *kind == bemf.kind {
                        (bemf, visc)
                    } else {
                        (visc, bemf)
                    };
                    let mut best = (self.fit(this, &base), this.kind);
                    if this.at_bound((this.get)(&best.0)) {
                        let alt = self.fit(other, &base);
                        if self.cost(&alt) < self.cost(&best.0) {
                            best = (alt, other.kind);
                        }
                    }
                    *e = best.0;
                    *kind = best.1;
                } else {
                    let c = self.candidate(*kind);
                    let mut x = self.fit(c, e);
                    if !c.shape.is_empty() && (c.get)(&x) > 0.0 {
                        let here = self.cost(&x);
                        x = self.form(c, x, here, false, 1);
                    }
                    *e = x;
                }
            }
            // Pattern move (Hooke–Jeeves): correlated parameters (a delay and a damping, say)
            // make coordinate descent creep along the cost's valley; a line search along the
            // pass's own step follows it.
            if kinds.len() >= 2 {
                let from: Vec<f64> = kinds.iter().map(|&k| self.value(k, &start)).collect();
                let to: Vec<f64> = kinds.iter().map(|&k| self.value(k, e)).collect();
                let base = *e;
                let at = |t: f64| {
                    let mut x = base;
                    for (k, &kind) in kinds.iter().enumerate() {
                        let c = self.candidate(kind);
                        (c.set)(&mut x, (from[k] + t * (to[k] - from[k])).clamp(c.lo, c.hi));
                    }
                    x
                };
                let here = self.cost(e);
                let (t, cost) = minimise(&mut |t| self.cost(&at(t)), 0.0, 4.0);
                if cost < here {
                    *e = at(t);
                }
            }
        }
    }
}

/// `e` without candidate `c`'s effect.
pub(crate) fn unset(c: &Candidate, e: &mut EffectParams) {
    (c.set)(e, c.no_effect_value());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simplex_follows_a_narrow_valley_across_the_coordinates() {
        // A valley along x = y, a hundred times steeper across than along: from (−1, −0.9),
        // a coordinate step moves by about 1 % of the way at a time; the simplex reaches the
        // bottom at (1, 1).
        let mut evals = 0;
        let mut f = |x: &[f64]| {
            evals += 1;
            (x[0] - 1.0).powi(2) + 100.0 * (x[1] - x[0]).powi(2)
        };
        let start = [-1.0, -0.9];
        let f0 = f(&start);
        let (x, fx) = nelder_mead(&mut f, &start, f0, &[0.2, 0.2], 200);
        assert!(evals <= 1 + 200 + 1, "{evals} evaluations");
        assert!(
            fx < 1e-6 && (x[0] - 1.0).abs() < 1e-2 && (x[1] - 1.0).abs() < 1e-2,
            "{x:?} {fx}"
        );
        // It never returns worse than its start.
        let mut flat = |_: &[f64]| 1.0;
        let (_, f1) = nelder_mead(&mut flat, &start, 0.5, &[0.2, 0.2], 20);
        assert_eq!(f1, 0.5);
    }

    #[test]
    fn bounded_minimisation() {
        let (x, _) = minimise(&mut |x| (x - 0.3).powi(2), 0.0, 1.0);
        assert!((x - 0.3).abs() < 1e-3, "{x}");
        let (x, _) = minimise(&mut |x| x, 0.0, 1.0);
        assert_eq!(x, 0.0, "minimum on the bound");
    }
}
