//! The joint cluster-robust ("sandwich") covariance of parameters fitted on the projected
//! identification cost: H⁻¹ (Σ_b (g_b − ḡ)(g_b − ḡ)ᵀ) H⁻¹ · nb/(nb − 1), with g_b the cost's
//! slope summed over identification block b's windows (the windows of a block overlap and
//! their errors are correlated; blocks are nearly independent) and H its curvature, both by
//! central differences. Used for the physical values fitted first ([`crate::physical`]) and
//! for the accepted effects taken together ([`crate::confound`]) and for a drive's effects
//! ([`crate::drive`]): two values the log cannot tell apart then come out wide together.
//! `joint_intervals` is the one way both pipelines turn a fit into 95 % intervals.

use crate::effects::Candidate;
use crate::significance::student_t_975;
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// A fitted value with its physical range, and whether it sits on a bound of it (each
/// pipeline has its rule: a drive's no-effect value at the lower end is not a bound).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ranged {
    pub(crate) x: f64,
    pub(crate) lo: f64,
    pub(crate) hi: f64,
    pub(crate) at_bound: bool,
}

impl Ranged {
    /// A balancing candidate's value `x` with its range and bound rule.
    pub(crate) fn of(c: &Candidate, x: f64) -> Self {
        Ranged {
            x,
            lo: c.lo,
            hi: c.hi,
            at_bound: c.at_bound(x),
        }
    }
}

/// The 95 % interval of value `r` with standard error `se` (Student's t with `dof`),
/// clipped to its range; a value on a bound keeps that bound as its end (the data cannot
/// say how far past it the truth lies).
pub(crate) fn interval(r: &Ranged, se: f64, dof: usize) -> [f64; 2] {
    let t = student_t_975(dof);
    let (mut lo, mut hi) = ((r.x - t * se).max(r.lo), (r.x + t * se).min(r.hi));
    if r.at_bound {
        if (r.x - r.lo).abs() < (r.hi - r.x).abs() {
            lo = r.lo;
        } else {
            hi = r.hi;
        }
    }
    [lo, hi]
}

/// Each identification window's cost (in the order of the windows given to
/// [`joint_intervals`]) with the parameters at the absolute values given.
pub(crate) type CostsAt<'a> = &'a dyn Fn(&[f64]) -> Vec<f64>;

/// Each identification window's residuals (its cost is their sum of squares), in the same
/// order, with the parameters at the absolute values given.
pub(crate) type ResidualsAt<'a> = &'a dyn Fn(&[f64]) -> Vec<Vec<f64>>;

/// Where the sandwich's curvature (its bread) comes from.
pub(crate) enum Curvature<'a> {
    /// Central differences of the window costs, each parameter at a step of 0.1 % of its
    /// range (2 % of its value when larger), its centre moved inside the range by a step so
    /// both sides are physical. Needs only costs; right for a cost that is smooth at the
    /// scale of the step (the balancing diagnosis's, fitted by line searches on it).
    OfCosts(CostsAt<'a>),
    /// Gauss–Newton, JᵀJ from forward differences of the residuals (steps of 1e-5 of each
    /// range, inward at the upper bound), the slopes Jᵀr. Needs the residuals; positive
    /// semi-definite whatever the cost's fine structure: a drive's cost with stick–slip
    /// friction has kinks whose second differences swamp its curvature (on seed 3's
    /// simulated Coulomb log the costs' curvature in Coulomb friction read 4 600, 50, 6.4 at
    /// steps of 1e-5, 1e-4, 1e-3 of the range, and the joint interval with viscous friction
    /// came out [0, 0.52] N·m around 0.126).
    GaussNewton(ResidualsAt<'a>),
}

/// The joint 95 % intervals of `params`: the cluster sandwich around them with the
/// curvature `curvature` gives, `id` and `block_len` as for [`sandwich`]. A parameter the
/// data do not bound (no curvature, or a variance that is not a number) gets its whole
/// range. None when the curvature cannot be inverted or there is one block.
pub(crate) fn joint_intervals(
    params: &[Ranged],
    curvature: Curvature,
    id: &[usize],
    block_len: usize,
) -> Option<Vec<[f64; 2]>> {
    let s = match curvature {
        Curvature::OfCosts(costs_at) => {
            let steps: Vec<f64> = params
                .iter()
                .map(|r| ((r.hi - r.lo) * 1e-3).max(0.02 * r.x.abs()))
                .collect();
            let centres: Vec<f64> = params
                .iter()
                .zip(&steps)
                .map(|(r, s)| r.x.clamp(r.lo + s, r.hi - s))
                .collect();
            let costs = |shifts: &[(usize, f64)]| {
                let at: Vec<f64> = (0..params.len())
                    .map(|k| {
                        centres[k] + shifts.iter().filter(|s| s.0 == k).map(|s| s.1).sum::<f64>()
                    })
                    .collect();
                costs_at(&at)
            };
            sandwich(&costs, &steps, id, block_len)?
        }
        Curvature::GaussNewton(residuals_at) => {
            gauss_newton_sandwich(params, residuals_at, id, block_len)?
        }
    };
    let ci = params
        .iter()
        .enumerate()
        .map(|(k, r)| match s.se(k) {
            Some(se) => interval(r, se, s.blocks - 1),
            None => [r.lo, r.hi],
        })
        .collect();
    Some(ci)
}

/// The sandwich with Gauss–Newton's curvature ([`Curvature::GaussNewton`]): JᵀJ⁻¹
/// (Σ_b (g_b − ḡ)(g_b − ḡ)ᵀ) JᵀJ⁻¹ · nb/(nb − 1), g_b = Σ Jᵀr over block b's windows.
fn gauss_newton_sandwich(
    params: &[Ranged],
    residuals_at: ResidualsAt,
    id: &[usize],
    block_len: usize,
) -> Option<Sandwich> {
    let n = params.len();
    let x: Vec<f64> = params.iter().map(|r| r.x).collect();
    let r0 = residuals_at(&x);
    // jac[k][w][j]: residual j of window w, differentiated in parameter k.
    let jac: Vec<Vec<Vec<f64>>> = params
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let h = 1e-5 * (r.hi - r.lo);
            let h = if r.x + h > r.hi { -h } else { h };
            let mut xk = x.clone();
            xk[k] += h;
            residuals_at(&xk)
                .iter()
                .zip(&r0)
                .map(|(a, b)| a.iter().zip(b).map(|(u, v)| (u - v) / h).collect())
                .collect()
        })
        .collect();
    let dot = |a: &[Vec<f64>], b: &[Vec<f64>]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(u, v)| u.iter().zip(v).map(|(p, q)| p * q).sum::<f64>())
            .sum()
    };
    let mut jtj = DMatrix::<f64>::zeros(n, n);
    for a in 0..n {
        for b in a..n {
            let v = dot(&jac[a], &jac[b]);
            jtj[(a, b)] = v;
            jtj[(b, a)] = v;
        }
    }
    clustered(jtj, id, block_len, &|w, k| {
        jac[k][w].iter().zip(&r0[w]).map(|(p, q)| p * q).sum()
    })
}

/// The cluster sandwich from curvature `bread` (n × n) and each window's slope
/// `slope(window, parameter)`: bread⁻¹ (Σ_b (g_b − ḡ)(g_b − ḡ)ᵀ) bread⁻¹ · nb/(nb − 1), g_b
/// the slopes summed over block b's windows (the block of start i is i / `block_len`).
fn clustered(
    bread: DMatrix<f64>,
    id: &[usize],
    block_len: usize,
    slope: &dyn Fn(usize, usize) -> f64,
) -> Option<Sandwich> {
    let n = bread.nrows();
    let mut slopes: BTreeMap<usize, DVector<f64>> = BTreeMap::new();
    for (w, &i) in id.iter().enumerate() {
        let g = slopes
            .entry(i / block_len.max(1))
            .or_insert_with(|| DVector::zeros(n));
        for k in 0..n {
            g[k] += slope(w, k);
        }
    }
    let nb = slopes.len();
    let inv = bread.clone().try_inverse()?;
    if nb < 2 {
        return None;
    }
    let mean = slopes.values().fold(DVector::zeros(n), |a, g| a + g) / nb as f64;
    let mut meat = DMatrix::<f64>::zeros(n, n);
    for g in slopes.values() {
        let c = g - &mean;
        meat += &c * c.transpose();
    }
    Some(Sandwich {
        cov: &inv * meat * &inv * (nb as f64 / (nb as f64 - 1.0)),
        curvature: (0..n).map(|k| bread[(k, k)]).collect(),
        blocks: nb,
    })
}

/// The covariance, the curvature's diagonal and the number of blocks (clusters).
pub(crate) struct Sandwich {
    pub(crate) cov: DMatrix<f64>,
    pub(crate) curvature: Vec<f64>,
    pub(crate) blocks: usize,
}

impl Sandwich {
    /// The standard error of parameter `k`, if the cost is curved there and its variance a
    /// number.
    pub(crate) fn se(&self, k: usize) -> Option<f64> {
        let v = self.cov[(k, k)];
        (v.is_finite() && v >= 0.0 && self.curvature[k] > 0.0).then(|| v.sqrt())
    }
}

/// Each identification window's cost with parameters moved by (parameter, shift).
pub(crate) type ShiftedCosts<'a> = &'a dyn Fn(&[(usize, f64)]) -> Vec<f64>;

/// The sandwich of the parameters `0..steps.len()`: `costs(shifts)` is each identification
/// window's cost (in the order of `id`) with parameter k moved by its shift, `steps[k]` the
/// difference step of parameter k, `id` the windows' starts (the block of start i is
/// i / `block_len`). None when the curvature cannot be inverted or there is one block.
pub(crate) fn sandwich(
    costs: ShiftedCosts,
    steps: &[f64],
    id: &[usize],
    block_len: usize,
) -> Option<Sandwich> {
    let n = steps.len();
    let sum = |v: &[f64]| v.iter().sum::<f64>();
    let mid = costs(&[]);
    let plus: Vec<Vec<f64>> = (0..n).map(|k| costs(&[(k, steps[k])])).collect();
    let minus: Vec<Vec<f64>> = (0..n).map(|k| costs(&[(k, -steps[k])])).collect();
    let mut hess = DMatrix::<f64>::zeros(n, n);
    for a in 0..n {
        let ha = steps[a];
        hess[(a, a)] = (sum(&plus[a]) - 2.0 * sum(&mid) + sum(&minus[a])) / (ha * ha);
        for b in a + 1..n {
            let hb = steps[b];
            let pp = sum(&costs(&[(a, ha), (b, hb)]));
            let pm = sum(&costs(&[(a, ha), (b, -hb)]));
            let mp = sum(&costs(&[(a, -ha), (b, hb)]));
            let mm = sum(&costs(&[(a, -ha), (b, -hb)]));
            let v = (pp - pm - mp + mm) / (4.0 * ha * hb);
            hess[(a, b)] = v;
            hess[(b, a)] = v;
        }
    }
    clustered(hess, id, block_len, &|w, k| {
        (plus[k][w] - minus[k][w]) / (2.0 * steps[k])
    })
}

#[cfg(test)]
mod tests {
    use super::{Curvature, Ranged, joint_intervals, sandwich};

    /// A mean of 40 noisy windows in 4 blocks: both curvatures give the textbook cluster
    /// interval, x̂ ± t(3) · √(Σ_b (g_b − ḡ)² · 4/3) / 40.
    #[test]
    fn both_curvatures_give_the_cluster_interval_of_a_mean() {
        let id: Vec<usize> = (0..40).collect();
        let y: Vec<f64> = (0..40)
            .map(|w| 1.0 + ((w * 7919) % 13) as f64 / 13.0 - 0.5 + 0.02 * (w / 10) as f64)
            .collect();
        let mean = y.iter().sum::<f64>() / 40.0;
        let g: Vec<f64> = (0..4)
            .map(|b| y[10 * b..10 * b + 10].iter().map(|v| mean - v).sum())
            .collect();
        let gm = g.iter().sum::<f64>() / 4.0;
        let se = (g.iter().map(|v| (v - gm).powi(2)).sum::<f64>() * 4.0 / 3.0).sqrt() / 40.0;
        let half = crate::significance::student_t_975(3) * se;
        let p = [Ranged {
            x: mean,
            lo: 0.0,
            hi: 10.0,
            at_bound: false,
        }];
        let costs = |at: &[f64]| y.iter().map(|v| (at[0] - v).powi(2)).collect::<Vec<_>>();
        let resid = |at: &[f64]| y.iter().map(|v| vec![at[0] - v]).collect::<Vec<_>>();
        for ci in [
            joint_intervals(&p, Curvature::OfCosts(&costs), &id, 10).unwrap(),
            joint_intervals(&p, Curvature::GaussNewton(&resid), &id, 10).unwrap(),
        ] {
            assert!(
                (ci[0][0] - (mean - half)).abs() < 1e-6 * half,
                "{ci:?} {half}"
            );
            assert!(
                (ci[0][1] - (mean + half)).abs() < 1e-6 * half,
                "{ci:?} {half}"
            );
        }
        // Away from the optimum the blocks' mean slope is not 0: the meat is centred on it
        // (the spread of the slopes, not their size), so the interval's half-width stays.
        let off = [Ranged {
            x: mean + 0.3,
            ..p[0]
        }];
        let ci = joint_intervals(&off, Curvature::GaussNewton(&resid), &id, 10).unwrap();
        assert!(
            ((ci[0][1] - ci[0][0]) - 2.0 * half).abs() < 1e-6 * half,
            "{ci:?} {half}"
        );
        // A value on its upper bound keeps the bound as its end (clipping alone would stop
        // short of it: x + t·se < hi), and the lower end is the usual one.
        let at_hi = [Ranged {
            x: 10.0 - 3.0 * half,
            lo: 0.0,
            hi: 10.0,
            at_bound: true,
        }];
        let ci = joint_intervals(&at_hi, Curvature::GaussNewton(&resid), &id, 10).unwrap();
        assert_eq!(ci[0][1], 10.0);
        assert!(
            (ci[0][0] - (10.0 - 4.0 * half)).abs() < 1e-6 * half,
            "{ci:?} {half}"
        );
        // One block gives no interval.
        assert!(joint_intervals(&p, Curvature::GaussNewton(&resid), &id, 40).is_none());
    }

    /// Two parameters seen only through their sum: the errors are large and the
    /// correlation −1; seen apart, they are independent.
    #[test]
    fn a_sum_seen_alone_is_confounded_and_parts_seen_apart_are_not() {
        // Windows 0..40 in 4 blocks of 10; window w's cost (x·a_w − y_w)², y with noise.
        let id: Vec<usize> = (0..40).collect();
        let noise = |w: usize| ((w * 7919) % 13) as f64 / 13.0 - 0.5;
        let model = |apart: bool| {
            move |s: &[(usize, f64)]| -> Vec<f64> {
                let mut x = [1.0, 1.0];
                for &(k, v) in s {
                    x[k] += v;
                }
                (0..40)
                    .map(|w| {
                        let (u, v) = if apart {
                            if w % 2 == 0 { (1.0, 0.0) } else { (0.0, 1.0) }
                        } else {
                            (1.0, 1.0)
                        };
                        (u * x[0] + v * x[1] - (u + v) - 0.1 * noise(w)).powi(2)
                    })
                    .collect()
            }
        };
        let apart = sandwich(&model(true), &[0.01, 0.01], &id, 10).unwrap();
        assert_eq!(apart.blocks, 4);
        let rho = |s: &super::Sandwich| s.cov[(0, 1)] / (s.cov[(0, 0)] * s.cov[(1, 1)]).sqrt();
        assert!(rho(&apart).abs() < 0.9, "{}", rho(&apart));
        assert!(apart.se(0).unwrap() < 0.1);
        // Seen only as a sum the curvature is singular: no covariance at all.
        assert!(
            sandwich(&model(false), &[0.01, 0.01], &id, 10).is_none_or(|s| rho(&s).abs() > 0.99)
        );
    }
}
