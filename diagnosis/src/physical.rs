//! A gross parameter-file error, named first. When the nominal model is far off (its held-out
//! error with initial states corrected over [`GROSS_GAP_RATIO`] times the noise floor) and
//! the effects of the library leave the gap unexplained, the
//! physical values of the parameter file the log can identify are fitted jointly before any
//! effect: the motors' torque constant (with it the back-EMF count·Kt·Ke/R the nominal holds),
//! the centre of mass's distance from the axle, the body's inertia and the wheel radius, each
//! within its [`PHYSICAL_RANGES`] of the file's. A robot builder's file that is off by a factor (a torque
//! constant at another shaft, a guessed centre of mass) otherwise reads as a 3 V "deadzone"
//! or a supply gain.
//!
//! The values are chosen forward (`PhysicalFit::fit`): only those the held-out blocks
//! ask to change are. Intervals are joint: a cluster-robust sandwich on the identification cost (one cluster per
//! identification block) over the chosen log-scales, so two values the log cannot tell apart
//! (a body's inertia and its centre of mass's height trade against each other in a robot that
//! barely tilts) come out wide together, and a value whose interval spans more than a factor
//! of two either way is reported as not identifiable from this log.

use crate::effects::{EffectParams, nominal_effects};
use crate::predictor::Predictor;
use crate::prepared::Prepared;
use crate::projection::InitProjection;
use crate::significance::student_t_quantile;
use serde::{Deserialize, Serialize};
use twip_model::Params;

/// The nominal model's corrected held-out error over the noise floor above which the file's
/// physical values are fitted first.
pub const GROSS_GAP_RATIO: f64 = 10.0;

/// The range searched for each of [`PHYSICAL_KEYS`], as factors of the file's: a torque
/// constant can be off by a gear ratio (written at the motor's shaft for the wheel's), a
/// centre of mass or an inertia that was guessed by a few times, a wheel radius (measured
/// with a ruler) by a factor of two at most.
pub const PHYSICAL_RANGES: [[f64; 2]; 4] = [[0.01, 100.0], [0.2, 5.0], [0.2, 5.0], [0.5, 2.0]];

/// A value whose 95 % interval spans more than this factor either side is not identifiable.
pub const IDENTIFIABLE_FACTOR: f64 = 2.0;

/// The file's values fitted: (key, unit).
pub const PHYSICAL_KEYS: [(&str, &str); 4] = [
    ("motor.torque_constant_nm_a", "N·m/A"),
    ("body.com_distance_m", "m"),
    ("body.body_inertia_kgm2", "kg·m²"),
    ("body.wheel_radius_m", "m"),
];

/// One physical value of the parameter file, as the log has it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicalValue {
    pub key: String,
    pub unit: String,
    pub file: f64,
    pub fitted: f64,
    pub ci95: [f64; 2],
    /// At an end of the range searched: the log asks for more than ×0.2…×5.
    pub at_bound: bool,
    /// Its interval is within ×2 of its value either side.
    pub identifiable: bool,
}

/// The parameter file with `scales` (one per [`PHYSICAL_KEYS`]) applied.
pub fn scaled(p: &Params, scales: &[f64]) -> Params {
    let mut q = p.clone();
    q.motor.torque_constant_nm_a *= scales[0];
    q.body.com_distance_m *= scales[1];
    q.body.body_inertia_kgm2 *= scales[2];
    q.body.wheel_radius_m *= scales[3];
    q
}

/// The parameter file `p` with the fitted `values` ([`PhysicalValue::key`]s) put in.
pub fn applied(values: &[PhysicalValue], p: &Params) -> Params {
    let mut q = p.clone();
    for v in values {
        match v.key.as_str() {
            "motor.torque_constant_nm_a" => q.motor.torque_constant_nm_a = v.fitted,
            "body.com_distance_m" => q.body.com_distance_m = v.fitted,
            "body.body_inertia_kgm2" => q.body.body_inertia_kgm2 = v.fitted,
            "body.wheel_radius_m" => q.body.wheel_radius_m = v.fitted,
            _ => {}
        }
    }
    q
}

fn file_values(p: &Params) -> [f64; 4] {
    [
        p.motor.torque_constant_nm_a,
        p.body.com_distance_m,
        p.body.body_inertia_kgm2,
        p.body.wheel_radius_m,
    ]
}

/// The log-scale `z` of value `k` sits at an end of its range: within 5 % of it (a fit that
/// runs into a bound stops just short of it: a stuck encoder's log asked for a torque
/// constant of ×0.0101 on a range ending at ×0.01).
fn at_bound(k: usize, z: f64) -> bool {
    let [lo, hi] = PHYSICAL_RANGES[k];
    let near = 1.05f64.ln();
    z - lo.ln() < near || hi.ln() - z < near
}

/// What fitting needs: the log, the windows, the fit's weights.
pub(crate) struct PhysicalFit<'a> {
    pub(crate) d: &'a Prepared,
    pub(crate) params: &'a Params,
    pub(crate) known: &'a EffectParams,
    pub(crate) horizon: usize,
    pub(crate) weights: [f64; 3],
    /// Identification windows and the block of each.
    pub(crate) id: &'a [usize],
    pub(crate) heldout_blocks: &'a [Vec<usize>],
    pub(crate) block_len: usize,
}

impl PhysicalFit<'_> {
    fn window_costs(&self, z: &[f64]) -> Vec<f64> {
        let scales: Vec<f64> = z.iter().map(|v| v.exp()).collect();
        let p = scaled(self.params, &scales);
        let pred = Predictor::new(self.d, &p);
        let proj = InitProjection::new(&p, self.d, self.horizon, self.weights, crate::X0_STD);
        proj.window_costs(&pred, &nominal_effects(&p, self.known), self.id)
    }

    fn cost(&self, z: &[f64]) -> f64 {
        let outside = z
            .iter()
            .zip(PHYSICAL_RANGES)
            .any(|(v, [lo, hi])| *v < lo.ln() || *v > hi.ln());
        if outside {
            return f64::INFINITY;
        }
        self.window_costs(z).iter().sum()
    }

    /// The held-out blocks' costs at `z`, one per block.
    fn heldout(&self, z: &[f64]) -> Vec<f64> {
        let scales: Vec<f64> = z.iter().map(|v| v.exp()).collect();
        let p = scaled(self.params, &scales);
        let pred = Predictor::new(self.d, &p);
        let proj = InitProjection::new(&p, self.d, self.horizon, self.weights, crate::X0_STD);
        let e = nominal_effects(&p, self.known);
        self.heldout_blocks
            .iter()
            .map(|b| proj.cost(&pred, &e, b) / b.len().max(1) as f64)
            .collect()
    }

    /// `z` with the scales `free` fitted on the identification windows (Nelder–Mead, a few
    /// restarts; the first simplex's steps a factor of 1.5), the others held.
    fn fit_subset(&self, free: &[usize], z0: &[f64]) -> Vec<f64> {
        let full = |x: &[f64]| {
            let mut z = z0.to_vec();
            for (k, v) in free.iter().zip(x) {
                z[*k] = *v;
            }
            z
        };
        let mut x: Vec<f64> = free.iter().map(|k| z0[*k]).collect();
        let mut fx = self.cost(&full(&x));
        for _restart in 0..3 {
            let (xn, fxn) = crate::fit::nelder_mead(
                &mut |x| self.cost(&full(x)),
                &x,
                fx,
                &vec![1.5f64.ln(); free.len()],
                60 * free.len(),
            );
            let better = fxn < fx * (1.0 - 1e-4);
            x = xn;
            fx = fxn;
            if !better {
                break;
            }
        }
        full(&x)
    }

    /// The values the log asks to change, chosen forward: each round fits every value not
    /// yet chosen with those that are, and keeps the best if the held-out blocks improve
    /// (Wilcoxon's signed-rank test at 99 %, and by at least 5 % of the cost): a file off in
    /// one value is corrected in that one, not in four that trade against each other. The
    /// chosen ones' intervals are joint.
    pub(crate) fn fit(&self) -> (Params, Vec<PhysicalValue>) {
        let n = PHYSICAL_KEYS.len();
        let mut z = vec![0.0; n];
        let mut chosen: Vec<usize> = vec![];
        let mut current = self.heldout(&z);
        loop {
            let tried: Vec<(usize, Vec<f64>, Vec<f64>)> = (0..n)
                .filter(|k| !chosen.contains(k))
                .map(|k| {
                    let mut free = chosen.clone();
                    free.push(k);
                    let zk = self.fit_subset(&free, &z);
                    let h = self.heldout(&zk);
                    (k, zk, h)
                })
                .collect();
            let total = |h: &[f64]| h.iter().sum::<f64>();
            // A value at an end of its range is no correction: the log asks for a robot the
            // file cannot describe (a 20 cm wheel standing in for something else).
            let Some((k, zk, h)) = tried
                .into_iter()
                .filter(|(k, zk, _)| !at_bound(*k, zk[*k]))
                .min_by(|a, b| total(&a.2).total_cmp(&total(&b.2)))
            else {
                break;
            };
            let better = crate::significance::blocks_improve(&current, &h, 0.99)
                && total(&h) < 0.95 * total(&current);
            if !better {
                break;
            }
            chosen.push(k);
            z = zk;
            current = h;
        }
        chosen.sort_unstable();
        let half = self.half_widths(&z, &chosen);
        let file = file_values(self.params);
        let values = chosen
            .iter()
            .zip(&half)
            .map(|(&k, &hw)| {
                let (key, unit) = PHYSICAL_KEYS[k];
                let (lo, hi) = (PHYSICAL_RANGES[k][0].ln(), PHYSICAL_RANGES[k][1].ln());
                let (a, b) = ((z[k] - hw).max(lo), (z[k] + hw).min(hi));
                PhysicalValue {
                    key: key.to_string(),
                    unit: unit.to_string(),
                    file: file[k],
                    fitted: file[k] * z[k].exp(),
                    ci95: [file[k] * a.exp(), file[k] * b.exp()],
                    at_bound: at_bound(k, z[k]),
                    identifiable: hw.is_finite() && hw < IDENTIFIABLE_FACTOR.ln(),
                }
            })
            .collect();
        let scales: Vec<f64> = z.iter().map(|v| v.exp()).collect();
        (scaled(self.params, &scales), values)
    }

    /// The 95 % half-widths of the log-scales at `z`: H⁻¹ (Σ_b g_b g_bᵀ) H⁻¹ · nb/(nb − 1),
    /// g_b the cost's slope summed over block b's windows, H its curvature (central
    /// differences); infinite where the cost is flat.
    fn half_widths(&self, z: &[f64], free: &[usize]) -> Vec<f64> {
        let n = free.len();
        let at = |dz: &[(usize, f64)]| {
            let mut x = z.to_vec();
            for &(k, v) in dz {
                x[free[k]] += v;
            }
            self.window_costs(&x)
        };
        let Some(s) = crate::sandwich::sandwich(&at, &vec![0.02; n], self.id, self.block_len)
        else {
            return vec![f64::INFINITY; n];
        };
        let t = student_t_quantile(0.975, s.blocks - 1);
        (0..n)
            .map(|k| s.se(k).map_or(f64::INFINITY, |se| t * se))
            .collect()
    }
}

/// The report's lines on the file's physical values.
pub fn describe(values: &[PhysicalValue]) -> Vec<String> {
    values
        .iter()
        .map(|v| {
            let factor = v.fitted / v.file;
            let mut s = format!(
                "`{}` = {:.4e} {} in the file; the log says {:.4e} (95 % interval {:.4e}…{:.4e}; ×{factor:.3})",
                v.key, v.file, v.unit, v.fitted, v.ci95[0], v.ci95[1]
            );
            if !v.identifiable {
                s.push_str(": not identifiable from this log (its interval spans more than ×2 either way; what the log says of it is a trade with the others)");
            }
            if v.at_bound {
                s.push_str(": at the end of the range searched: the file is off by more, or the model lacks what this stands in for");
            }
            s
        })
        .collect()
}
