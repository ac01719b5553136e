//! When a difference counts: the quantiles of the significance tests, the paired test on
//! held-out blocks that every accepted effect must pass, and the share of a gap the accepted
//! effects must remove. Used alike by the balancing and the drive diagnosis.

/// The share of the held-out gap above the noise floor that the accepted effects must remove
/// when a clear gap remains unexplained after them; below it they are reported as possible
/// stand-ins, not accepted. An effect of the library that is on the robot removes most of
/// the gap it makes (the target is 80 %; the least measured over the self-check, 3 seeds and
/// both generators, was backlash at 39 %, where the observer's misplaced rotor keeps the
/// rest), while friction or a deadzone fitted to a cogging torque outside the library
/// removed 14–15 % and passed every per-step test (each was a significant, material gain).
pub const STAND_IN_SHARE: f64 = 0.25;

/// Held-out blocks from which the significance test is Wilcoxon's signed-rank test (2^−7 is
/// the first power of one half below 1 %); Student's t below.
pub const SIGNED_RANK_MIN_BLOCKS: usize = 7;

/// The `p` quantile of χ² with `k` degrees of freedom.
pub fn chi2_quantile(p: f64, k: usize) -> f64 {
    use statrs::distribution::{ChiSquared, ContinuousCDF};
    match ChiSquared::new(k as f64) {
        Ok(d) => d.inverse_cdf(p),
        Err(_) => f64::INFINITY,
    }
}

/// 99 % quantile of χ² with `k` degrees of freedom.
pub(crate) fn chi2_99(k: usize) -> f64 {
    chi2_quantile(0.99, k)
}

/// The `p` quantile of Student's t with `dof` degrees of freedom (infinite without any).
pub fn student_t_quantile(p: f64, dof: usize) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    match StudentsT::new(0.0, 1.0, dof as f64) {
        Ok(d) if dof > 0 => d.inverse_cdf(p),
        _ => f64::INFINITY,
    }
}

/// Two-sided 95 % quantile of Student's t with `dof` degrees of freedom.
pub(crate) fn student_t_975(dof: usize) -> f64 {
    student_t_quantile(0.975, dof)
}

/// Do held-out blocks' errors `new` improve on `cur`, one-sided at `level`? Paired on the
/// log of each block's error; Wilcoxon's signed-rank test (exact) from
/// [`SIGNED_RANK_MIN_BLOCKS`] blocks, Student's t (blocks − 1 degrees of
/// freedom) below, where the signed-rank test cannot reach 99 %.
pub fn blocks_improve(cur: &[f64], new: &[f64], level: f64) -> bool {
    let diffs: Vec<f64> = cur
        .iter()
        .zip(new)
        .map(|(a, b)| a.max(1e-300).ln() - b.max(1e-300).ln())
        .collect();
    if diffs.len() >= SIGNED_RANK_MIN_BLOCKS {
        signed_rank_p(&diffs) < 1.0 - level
    } else {
        let n = diffs.len() as f64;
        let mean = diffs.iter().sum::<f64>() / n;
        let sd =
            (diffs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        mean > student_t_quantile(level, diffs.len().saturating_sub(1)) * sd / n.sqrt()
    }
}

/// A held-out error: in all, and per held-out block (what both diagnoses' gains are judged on).
pub trait HeldOut {
    fn total(&self) -> f64;
    fn blocks(&self) -> &[f64];
}

impl HeldOut for (f64, Vec<f64>) {
    fn total(&self) -> f64 {
        self.0
    }
    fn blocks(&self) -> &[f64] {
        &self.1
    }
}

/// When a held-out gain counts, in both diagnoses: [`blocks_improve`] at `level`, and a
/// material size, at least 2 % of the current error's excess over the noise `floor` (the
/// excess taken as no less than `min_excess`) and at least `least`, so that fitting noise is
/// not taken for an effect.
#[derive(Debug, Clone, Copy)]
pub struct GainRule {
    pub floor: f64,
    /// One-sided level of the paired test (0.99 for an effect to enter).
    pub level: f64,
    /// The smallest excess 2 % is taken of: 1e-6 for the balancing's normalised errors.
    pub min_excess: f64,
    /// The least gain whatever the excess (a drive asks 1 % of its nominal model's excess).
    pub least: f64,
}

impl GainRule {
    /// The balancing diagnosis's rule at 99 % over noise `floor`.
    pub fn balancing(floor: f64) -> Self {
        GainRule {
            floor,
            level: 0.99,
            min_excess: 1e-6,
            least: 0.0,
        }
    }

    /// Is going from `cur` to `new` a significant, material held-out gain?
    pub fn significant(&self, cur: &impl HeldOut, new: &impl HeldOut) -> bool {
        let material = (0.02 * (cur.total() - self.floor).max(self.min_excess)).max(self.least);
        blocks_improve(cur.blocks(), new.blocks(), self.level)
            && cur.total() - new.total() > material
    }
}

/// Is going from `cur` to `new` (each a held-out total and its value per held-out block) a
/// significant held-out gain? [`GainRule::balancing`] (see `select::Balancing::significant`).
pub fn significant_gain(cur: &(f64, Vec<f64>), new: &(f64, Vec<f64>), floor: f64) -> bool {
    GainRule::balancing(floor).significant(cur, new)
}

/// One-sided p-value of Wilcoxon's signed-rank test that `diffs` are centred above zero:
/// the chance, with each difference's sign a fair coin, of a sum of the positive ones' ranks
/// at least as large as observed. Exact (the ranks' sums counted), zeros dropped, ties given
/// their mean rank. No assumption on the differences' spread: a few blocks that exercise an
/// effect far more than the others do not hide it, as they do from Student's t.
pub fn signed_rank_p(diffs: &[f64]) -> f64 {
    let mut d: Vec<f64> = diffs
        .iter()
        .copied()
        .filter(|v| *v != 0.0 && v.is_finite())
        .collect();
    let n = d.len();
    if n == 0 {
        return 1.0;
    }
    d.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    // Ranks doubled, so that tied mean ranks stay integers.
    let mut rank2 = vec![0usize; n];
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && d[j + 1].abs() == d[i].abs() {
            j += 1;
        }
        for r in &mut rank2[i..=j] {
            *r = i + j + 2;
        }
        i = j + 1;
    }
    let observed: usize = (0..n).filter(|&k| d[k] > 0.0).map(|k| rank2[k]).sum();
    let total: usize = rank2.iter().sum();
    // ways[s]: sign assignments whose positive ranks sum to s (doubled).
    let mut ways = vec![0.0f64; total + 1];
    ways[0] = 1.0;
    for &r in &rank2 {
        for s in (r..=total).rev() {
            ways[s] += ways[s - r];
        }
    }
    let all: f64 = ways.iter().sum();
    ways[observed..].iter().sum::<f64>() / all
}

/// A candidate's result as the ranking sees it (both diagnoses' reports rank alike).
pub trait Ranked {
    fn accepted(&self) -> bool;
    fn at_bound(&self) -> bool;
    fn heldout_gain(&self) -> f64;
    fn set_rank(&mut self, rank: usize);
}

/// The ranking: the accepted effects first, then those not at a bound, each by held-out gain;
/// ranks from 1.
pub fn rank<T: Ranked>(effects: &mut [T]) {
    effects.sort_by(|a, b| {
        b.accepted()
            .cmp(&a.accepted())
            .then(a.at_bound().cmp(&b.at_bound()))
            .then(b.heldout_gain().total_cmp(&a.heldout_gain()))
    });
    for (k, e) in effects.iter_mut().enumerate() {
        e.set_rank(k + 1);
    }
}

/// Implements [`Ranked`] for a result type with the fields `accepted`, `at_bound`,
/// `heldout_gain` and `rank`.
macro_rules! ranked {
    ($t:ty) => {
        impl $crate::significance::Ranked for $t {
            fn accepted(&self) -> bool {
                self.accepted
            }
            fn at_bound(&self) -> bool {
                self.at_bound
            }
            fn heldout_gain(&self) -> f64 {
                self.heldout_gain
            }
            fn set_rank(&mut self, rank: usize) {
                self.rank = rank;
            }
        }
    };
}

pub(crate) use ranked;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gain_counts_when_the_blocks_agree_and_it_is_material() {
        // Eight blocks all 10 % better: the signed-rank test passes (p = 1/256).
        let cur = (1.0, vec![1.0; 8]);
        let new = (0.9, vec![0.9; 8]);
        let rule = GainRule::balancing(0.5);
        assert!(rule.significant(&cur, &new));
        // 2 % of the excess over the floor: 0.02 · (1 − 0.5) = 0.01; a gain of 0.005 is not
        // material though every block improves.
        assert!(!rule.significant(&cur, &(0.995, vec![0.995; 8])));
        // The least gain asked whatever the excess (a drive's 1 % of its nominal gap).
        let strict = GainRule { least: 0.2, ..rule };
        assert!(!strict.significant(&cur, &new));
        // One block worse of eight, the others better: not significant at 99 %.
        let mixed = (0.9, [vec![0.9; 7], vec![1.2]].concat());
        assert!(!rule.significant(&cur, &mixed));
    }

    #[test]
    fn signed_rank_p_values_are_exact() {
        // Ten gains of any sizes, all positive: one sign assignment in 2^10.
        let all = [0.02, 0.06, 0.06, 0.33, 0.07, 0.06, 0.08, 0.12, 0.09, 0.52];
        assert!((signed_rank_p(&all) - 1.0 / 1024.0).abs() < 1e-12);
        // Ranks 1–4 positive, 5 negative: W+ = 10; 10 of the 32 subsets of {1…5} sum to ≥ 10.
        assert!((signed_rank_p(&[0.1, 0.2, 0.3, 0.4, -0.5]) - 10.0 / 32.0).abs() < 1e-12);
        // Ties share their mean rank; a symmetric sample is at least even odds.
        assert!(signed_rank_p(&[0.1, -0.1, 0.2, -0.2]) >= 0.5);
        assert_eq!(signed_rank_p(&[]), 1.0);
    }

    #[test]
    fn quantiles_match_their_tables() {
        // χ² 99 %: 6.635 (1), 23.209 (10), 24.725 (11), 50.892 (30).
        for (k, q) in [(1, 6.635), (10, 23.209), (11, 24.725), (30, 50.892)] {
            assert!((chi2_99(k) - q).abs() < 1e-3, "χ²({k}) {}", chi2_99(k));
        }
        // t one-sided 99 %: 31.821 (1), 2.821 (9), 2.602 (15), 2.457 (30); two-sided 95 %:
        // 12.706 (1), 2.262 (9), 2.021 (40).
        for (k, q) in [(1, 31.821), (9, 2.821), (15, 2.602), (30, 2.457)] {
            let t = student_t_quantile(0.99, k);
            assert!((t - q).abs() < 1e-3, "t({k}) {t}");
        }
        for (k, q) in [(1, 12.706), (9, 2.262), (40, 2.021)] {
            assert!(
                (student_t_975(k) - q).abs() < 1e-3,
                "t({k}) {}",
                student_t_975(k)
            );
        }
        assert_eq!(student_t_quantile(0.99, 0), f64::INFINITY);
        // A corrected level: one-sided 99.9 % with 9 degrees of freedom is 4.297.
        assert!((student_t_quantile(0.999, 9) - 4.297).abs() < 1e-3);
    }
}
