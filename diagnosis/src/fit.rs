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
/// The budget of such a fit's steps in its best grid cell (12 for the others; see
/// [`minimise_with`]).
pub(crate) const SMOOTH_STEPS: usize = 8;
/// Evaluations of each simplex search over a candidate's form and size.
const SIMPLEX_EVALS: usize = 30;
/// Simplex searches at most, each from the last one's best point with a fresh simplex.
const SIMPLEX_RESTARTS: usize = 4;
/// The relative cost reduction a simplex search must find for another to start.
const SIMPLEX_GAIN: f64 = 0.01;

/// Bounded 1-D minimisation: a grid, then Brent's method around the best grid point.
pub(crate) fn minimise(f: &mut dyn FnMut(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    minimise_with(f, lo, hi, 10, 12)
}

/// The bracket's width, as a share of the searched range, at which Brent's method stops: for
/// a delay searched over 0–50 ms, 5 µs, a twentieth of the 0.1 ms width of its 95 % interval
/// on a 60 s log.
const BRENT_XTOL: f64 = 1e-4;

/// [`minimise`] with a grid of `n` intervals, then at most `steps` + 4 evaluations of Brent's
/// method in the two grid cells around the best grid point.
///
/// Brent's method (parabolic steps through the three best points, golden-section steps
/// where a parabola is not to be trusted) replaced a fixed `steps` golden-section steps and
/// one parabolic step: on the smooth valley that the grid's best cell holds it reaches the
/// same width in fewer evaluations, and stops there (measured on a 60 s back-EMF + delay
/// log: the first round of the selection, 14 candidates, took 285 evaluations of the cost
/// and now takes 167).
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
    let (left, right) = (best.saturating_sub(1), (best + 1).min(n));
    brent(
        f,
        [grid[left], grid[right]],
        (grid[best], vals[best]),
        [(grid[left], vals[left]), (grid[right], vals[right])],
        BRENT_XTOL * (hi - lo).abs(),
        steps + 4,
    )
}

/// Brent's minimisation of `f` in `bracket`, from its best known point `x` and two others
/// already evaluated (`known`, the bracket's ends from the grid), until the bracket is within
/// `xtol` of its midpoint or after `max_evals` evaluations. Never returns worse than `x`. A
/// value that is not a number counts as no improvement.
fn brent(
    f: &mut dyn FnMut(f64) -> f64,
    bracket: [f64; 2],
    x: (f64, f64),
    known: [(f64, f64); 2],
    xtol: f64,
    max_evals: usize,
) -> (f64, f64) {
    const GOLDEN: f64 = 0.381_966_011_250_105;
    let [mut a, mut b] = bracket;
    let (mut x, mut fx) = x;
    // w: the second best point, v: the third (the parabola's points); from the grid's
    // neighbours, so the first step can already be parabolic.
    let (mut w, mut fw, mut v, mut fv) = if known[0].1 <= known[1].1 {
        (known[0].0, known[0].1, known[1].0, known[1].1)
    } else {
        (known[1].0, known[1].1, known[0].0, known[0].1)
    };
    let tol = xtol.max(1e-300);
    // The step before last (a parabolic step must be under half of it) and the last one.
    let (mut e, mut d) = (b - a, 0.0f64);
    for _ in 0..max_evals {
        let mid = 0.5 * (a + b);
        if (x - mid).abs() <= 2.0 * tol - 0.5 * (b - a) {
            break;
        }
        let mut parabolic = false;
        if e.abs() > tol && w != x && v != x && v != w {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            } else {
                q = -q;
            }
            if p.abs() < (0.5 * q * e).abs() && p > q * (a - x) && p < q * (b - x) {
                e = d;
                d = p / q;
                let u = x + d;
                // Not within `tol` of the bracket's ends.
                if u - a < 2.0 * tol || b - u < 2.0 * tol {
                    d = tol.copysign(mid - x);
                }
                parabolic = true;
            }
        }
        if !parabolic {
            e = if x >= mid { a - x } else { b - x };
            d = GOLDEN * e;
        }
        let u = if d.abs() >= tol {
            x + d
        } else {
            x + tol.copysign(d)
        };
        let fu = f(u);
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv, w, fw, x, fx) = (w, fw, x, fx, u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv, w, fw) = (w, fw, u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    (x, fx)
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
    /// writes, the rest of `e` held, and its cost: a grid of `n` intervals, then at most
    /// `steps` + 4 steps of Brent's method ([`minimise_with`]).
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

/// Levenberg–Marquardt on the unit box: the `z` in [0, 1]^p from `z` that minimises the sum
/// of squares of `residuals(z, out)` (which fills `out`, cleared). Forward differences
/// (inward at the upper bound), steps clipped to the box, at most 40 iterations; stops when an
/// iteration gains less than 1e-10 of the cost. The drive diagnosis fits with it: its
/// effects are few and its residuals cheap, where the balancing's line searches
/// ([`minimise_with`]) suit costs with local minima and kinks.
pub(crate) fn least_squares_in_unit_box(
    mut z: Vec<f64>,
    residuals: &dyn Fn(&[f64], &mut Vec<f64>),
) -> Vec<f64> {
    let p = z.len();
    let mut r = vec![];
    residuals(&z, &mut r);
    let mut cost: f64 = r.iter().map(|v| v * v).sum();
    let mut lambda = 1e-3;
    let mut jac = vec![vec![]; p];
    for _iter in 0..40 {
        // Forward differences, inward at an upper bound.
        for j in 0..p {
            let h = if z[j] > 1.0 - 1e-4 { -1e-5 } else { 1e-5 };
            let mut zz = z.clone();
            zz[j] += h;
            let mut rj = vec![];
            residuals(&zz, &mut rj);
            jac[j] = rj.iter().zip(&r).map(|(a, b)| (a - b) / h).collect();
        }
        let mut jtj = nalgebra::DMatrix::<f64>::zeros(p, p);
        let mut jtr = nalgebra::DVector::<f64>::zeros(p);
        for a in 0..p {
            jtr[a] = jac[a].iter().zip(&r).map(|(x, y)| x * y).sum();
            for b in a..p {
                let v: f64 = jac[a].iter().zip(&jac[b]).map(|(x, y)| x * y).sum();
                jtj[(a, b)] = v;
                jtj[(b, a)] = v;
            }
        }
        let mut improved = false;
        for _try in 0..12 {
            let mut m = jtj.clone();
            for a in 0..p {
                m[(a, a)] += lambda * (jtj[(a, a)] + 1e-12);
            }
            let Some(step) = m.lu().solve(&(-&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let zn: Vec<f64> = z
                .iter()
                .zip(step.iter())
                .map(|(a, s)| (a + s).clamp(0.0, 1.0))
                .collect();
            let mut rn = vec![];
            residuals(&zn, &mut rn);
            let cn: f64 = rn.iter().map(|v| v * v).sum();
            if cn < cost {
                let rel = (cost - cn) / cost.max(1e-300);
                z = zn;
                r = rn;
                cost = cn;
                lambda = (lambda * 0.3).max(1e-9);
                improved = rel > 1e-10;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_fits_inside_the_box_and_stops_on_its_bound() {
        // y = a·t + b·t² on 20 points, a = 0.3 and b = 0.7 inside the box: found.
        let t: Vec<f64> = (0..20).map(|k| k as f64 / 19.0).collect();
        let t = &t;
        let resid = |a: f64, b: f64| {
            move |z: &[f64], out: &mut Vec<f64>| {
                out.clear();
                out.extend(
                    t.iter()
                        .map(|t| z[0] * t + z[1] * t * t - (a * t + b * t * t)),
                );
            }
        };
        let z = least_squares_in_unit_box(vec![0.5, 0.5], &resid(0.3, 0.7));
        assert!(
            (z[0] - 0.3).abs() < 1e-6 && (z[1] - 0.7).abs() < 1e-6,
            "{z:?}"
        );
        // b = 1.5 lies outside: b stops on its bound and a takes what it can of the rest.
        let z = least_squares_in_unit_box(vec![0.5, 0.5], &resid(0.3, 1.5));
        assert_eq!(z[1], 1.0, "{z:?}");
        assert!(z[0] > 0.3 && z[0] <= 1.0, "{z:?}");
    }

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

    #[test]
    fn brents_method_stops_early_on_a_smooth_valley_and_still_finds_a_kink() {
        // A smooth valley: within the tolerance in fewer evaluations than the budget (the
        // golden section it replaced took all 12 + 4).
        let mut evals = 0;
        let (x, _) = minimise_with(
            &mut |x| {
                evals += 1;
                (x - 0.0123).powi(2) + 0.5 * (x - 0.0123).powi(4)
            },
            0.0,
            0.05,
            10,
            12,
        );
        assert!((x - 0.0123).abs() < 2.0 * BRENT_XTOL * 0.05, "{x}");
        assert!(evals < 11 + 12 + 4, "{evals} evaluations");
        // A kink (a deadzone's or a friction's cost can have one): golden-section steps take
        // over where parabolas fail, and the minimum is still found.
        let (x, _) = minimise_with(&mut |x| (x - 0.37).abs(), 0.0, 1.0, 10, 12);
        assert!((x - 0.37).abs() < 0.01, "{x}");
        // A value that is not a number never wins.
        let (x, fx) = minimise_with(
            &mut |x| {
                if x > 0.2 && x < 0.3 {
                    f64::NAN
                } else {
                    (x - 0.25).powi(2)
                }
            },
            0.0,
            1.0,
            10,
            12,
        );
        assert!(fx.is_finite() && (x - 0.25).abs() < 0.06, "{x} {fx}");
    }
}
