//! The joint cluster-robust ("sandwich") covariance of parameters fitted on the projected
//! identification cost: H⁻¹ (Σ_b (g_b − ḡ)(g_b − ḡ)ᵀ) H⁻¹ · nb/(nb − 1), with g_b the cost's
//! slope summed over identification block b's windows (the windows of a block overlap and
//! their errors are correlated; blocks are nearly independent) and H its curvature, both by
//! central differences. Used for the physical values fitted first ([`crate::physical`]) and
//! for the accepted effects taken together ([`crate::confound`]): two values the log cannot
//! tell apart then come out wide together.

use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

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
    let mut slopes: BTreeMap<usize, DVector<f64>> = BTreeMap::new();
    for (w, &i) in id.iter().enumerate() {
        let g = slopes
            .entry(i / block_len.max(1))
            .or_insert_with(|| DVector::zeros(n));
        for k in 0..n {
            g[k] += (plus[k][w] - minus[k][w]) / (2.0 * steps[k]);
        }
    }
    let nb = slopes.len();
    let inv = hess.clone().try_inverse()?;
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
        curvature: (0..n).map(|k| hess[(k, k)]).collect(),
        blocks: nb,
    })
}

#[cfg(test)]
mod tests {
    use super::sandwich;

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
