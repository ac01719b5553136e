//! Effects that drift over a run: a battery that sags as it discharges (the supply's gain),
//! friction that falls as a gearbox warms, a gyro bias that wanders with temperature, a part
//! that shifts (the tilt offset). A constant fit of such an effect sees blocks that disagree:
//! a gain that falls from 1.05 to 0.90 fits as about 0.97 and removes little, so the
//! selection may accept nothing and the residuals, each block's a little off, pass as noise.
//!
//! Method, on top of the selection's final model:
//! - each candidate of [`DRIFT_KINDS`] is fitted on each identification block alone (the
//!   same projected cost as the selection's fit, over that block's windows);
//! - a straight line through those values by least squares; its slope's Student's t against
//!   the scatter of the values about it (blocks − 2 degrees of freedom), two-sided at
//!   [`TREND_LEVEL`] with Bonferroni's correction over the kinds tried: a trend;
//! - a trend is accepted when the effect drifting along that line (each held-out window with
//!   the value at its time) is a significant held-out gain (the selection's rule,
//!   [`GainRule`], its paired test at [`HELDOUT_CONFIRMATION`]) over both the final model and
//!   the effect held constant at the line's mean: a drift, not an effect that is merely
//!   there. At most one is accepted (the one that leaves the least held-out error): two
//!   drifts at once would need a joint fit.
//!
//! Not tried on a model with a gear gap: its observer's track is per parameter set, so a
//! drifting parameter would need one track per window.

use crate::effects::{Candidate, EffectKind, EffectParams};
use crate::fit::{SMOOTH_GRID, SMOOTH_STEPS, minimise_with};
use crate::predictor::Predictor;
use crate::projection::InitProjection;
use crate::significance::{GainRule, student_t_975, student_t_quantile};
use crate::split::{Split, held_by};
use serde::{Deserialize, Serialize};

/// The one-sided level at which the held-out blocks must confirm a trend the identification
/// blocks found (at [`TREND_LEVEL`] with Bonferroni's correction). The two sets of blocks
/// are disjoint, so a trend that is not there passes both with a chance of the order of
/// 5 % × 5 % over the kinds tried (the two tests are not independent: both judge the same
/// line). Chosen on the self-check after
/// the warming-gearbox case failed at 99 % on 3 of its 6 logs; no other case gained a drift
/// at 95 % (seeds 1–4 on both generators, seed 5 on the independent one).
pub const HELDOUT_CONFIRMATION: f64 = 0.95;

/// The effects whose drift is looked for: what changes while a robot runs (the supply, the
/// friction, the gyro's bias, the balance point). Not the delay, lag, deadzone or gap (a
/// robot's electronics and gears, which do not change over minutes), nor the parameter
/// file's values.
pub const DRIFT_KINDS: [EffectKind; 5] = [
    EffectKind::VoltageGain,
    EffectKind::CoulombFriction,
    EffectKind::ViscousFriction,
    EffectKind::GyroBias,
    EffectKind::TiltOffset,
];

/// Identification blocks a trend needs (three degrees of freedom about its line).
pub const MIN_BLOCKS: usize = 5;

/// The two-sided level of the trend test, before Bonferroni's correction over the kinds. It
/// only finds a trend; the disjoint held-out blocks then confirm it
/// ([`HELDOUT_CONFIRMATION`]). At 99 % a gearbox's friction that fell by a third over 20 s
/// was missed on the self-check's noisiest log (|t| = 4.28 against 4.50, seed 3's
/// simulator); at 95 % it is found and confirmed on all six logs of seeds 1-3, and no other
/// case of seeds 1-4 gained a drift.
pub const TREND_LEVEL: f64 = 0.95;

/// An effect whose fitted value changes over the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Drift {
    pub name: String,
    pub parameter: String,
    pub unit: String,
    /// (time of the block's windows, s; the value fitted on that identification block alone).
    pub blocks: Vec<(f64, f64)>,
    /// The trend: value = `at_mid` + `slope_per_s` · (t − `mid_s`).
    pub mid_s: f64,
    pub at_mid: f64,
    pub slope_per_s: f64,
    pub slope_ci95: [f64; 2],
    /// The log's first and last time, s.
    pub span_s: [f64; 2],
    /// The slope's Student's t, and the |t| it had to pass.
    pub trend_t: f64,
    pub trend_t_needed: f64,
    /// Corrected held-out NRMSE of the selection's final model, of that model with the
    /// effect held at the line's mean, and with the effect drifting along the line.
    pub heldout_model: f64,
    pub heldout_constant: f64,
    pub heldout_drifting: f64,
    /// The drift is part of the final model.
    pub accepted: bool,
    /// Why a trend is not accepted (empty when it is).
    #[serde(default)]
    pub why_not: String,
}

impl Drift {
    /// The line's value at time `t`, s.
    pub fn value_at(&self, t: f64) -> f64 {
        self.at_mid + self.slope_per_s * (t - self.mid_s)
    }

    /// Its change over the log.
    pub fn change(&self) -> f64 {
        self.slope_per_s * (self.span_s[1] - self.span_s[0])
    }

    /// One line for a report.
    pub fn describe(&self) -> String {
        let [t0, t1] = self.span_s;
        format!(
            "`{}.{}` drifts from {:.4} at {t0:.1} s to {:.4} at {t1:.1} s ({:+.5} {u}/s, 95 % [{:+.5}, {:+.5}]; trend t = {:.1}, |t| > {:.1} needed, {} identification blocks); corrected held-out NRMSE {:.4} drifting, {:.4} held constant at {:.4}, {:.4} without it",
            self.name,
            self.parameter,
            self.value_at(t0),
            self.value_at(t1),
            self.slope_per_s,
            self.slope_ci95[0],
            self.slope_ci95[1],
            self.trend_t,
            self.trend_t_needed,
            self.blocks.len(),
            self.heldout_drifting,
            self.heldout_constant,
            self.at_mid,
            self.heldout_model,
            u = if self.unit.is_empty() {
                "1"
            } else {
                &self.unit
            },
        )
    }
}

/// Why a drift of candidate `c` stands in for something else, if it does: a block's fit
/// (`values`: time, value) at a bound of the candidate's range, or the `line` beyond the
/// range at an end of the log's `span_s`. The selection accepts no effect at a bound; a drift
/// that needs more than the range is no measurement of the effect either (on the Balboa's
/// second half, a tilt offset from −0.086 rad to +0.121 rad over 21 s, two blocks at the
/// range's 0.1 rad: the robot's own tilt estimate, not a sensor that turns on the body).
fn at_bound(
    c: &Candidate,
    values: &[(f64, f64)],
    line: impl Fn(f64) -> f64,
    span_s: [f64; 2],
) -> Option<String> {
    let blocks = values.iter().filter(|(_, v)| c.at_bound(*v)).count();
    let ends = span_s.map(&line);
    let out = |v: f64| v < c.lo || v > c.hi;
    let beyond = out(ends[0]) || out(ends[1]);
    (blocks > 0 || beyond).then(|| {
        let mut parts = vec![];
        if blocks > 0 {
            parts.push(format!("{blocks} of its {} blocks' values on it", values.len()));
        }
        if beyond {
            let end = match (out(ends[0]), out(ends[1])) {
                (true, true) => "start and end",
                (true, false) => "start",
                _ => "end",
            };
            parts.push(format!("its line outside it at the log's {end}"));
        }
        format!(
            "at a bound of its range [{}, {}]: {}; it stands in for something else, as an effect at its bound does",
            c.lo,
            c.hi,
            parts.join(", and ")
        )
    })
}

/// A candidate's value along a line in time: how a drifting effect enters a prediction.
#[derive(Clone, Copy)]
pub(crate) struct Trend {
    c: Candidate,
    mid_s: f64,
    at_mid: f64,
    slope: f64,
}

impl Trend {
    /// The value at time `t`, within the candidate's physical range.
    fn value(&self, t: f64) -> f64 {
        (self.at_mid + self.slope * (t - self.mid_s)).clamp(self.c.lo, self.c.hi)
    }

    /// `base` with the drifting effect at its value at time `t`.
    pub(crate) fn params(&self, base: &EffectParams, t: f64) -> EffectParams {
        with(base, &self.c, self.value(t))
    }
}

fn with(base: &EffectParams, c: &Candidate, x: f64) -> EffectParams {
    let mut e = *base;
    (c.set)(&mut e, x);
    e
}

/// What the drift search judges with: the fit's cost, the predictor and the split.
pub(crate) struct DriftSearch<'a> {
    pub(crate) proj: &'a InitProjection,
    pub(crate) pred: &'a Predictor<'a>,
    pub(crate) split: &'a Split,
    pub(crate) horizon: usize,
    pub(crate) floor: f64,
}

/// A straight line through (t, v) by least squares: (mean t, value there, slope, the
/// slope's standard error), or none with fewer than three points or one time.
fn line(points: &[(f64, f64)]) -> Option<(f64, f64, f64, f64)> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let tm = points.iter().map(|p| p.0).sum::<f64>() / n as f64;
    let vm = points.iter().map(|p| p.1).sum::<f64>() / n as f64;
    let sxx: f64 = points.iter().map(|p| (p.0 - tm).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = points.iter().map(|p| (p.0 - tm) * (p.1 - vm)).sum::<f64>() / sxx;
    let rss: f64 = points
        .iter()
        .map(|p| (p.1 - vm - slope * (p.0 - tm)).powi(2))
        .sum();
    let se = (rss / (n - 2) as f64 / sxx).sqrt();
    Some((tm, vm, slope, se))
}

impl<'a> DriftSearch<'a> {
    pub(crate) fn new(
        proj: &'a InitProjection,
        pred: &'a Predictor<'a>,
        split: &'a Split,
        horizon: usize,
        floor: f64,
    ) -> Self {
        DriftSearch {
            proj,
            pred,
            split,
            horizon,
            floor,
        }
    }

    /// The time a window set stands for: its windows' middle, on average.
    pub(crate) fn time_of(&self, windows: &[usize]) -> f64 {
        let d = self.pred.d;
        let mid = 0.5 * self.horizon as f64 * d.dt;
        windows.iter().map(|&i| d.t[i]).sum::<f64>() / windows.len().max(1) as f64 + mid
    }

    /// The identification windows by block, in time order.
    fn id_blocks(&self) -> Vec<Vec<usize>> {
        let mut blocks: Vec<Vec<usize>> = vec![];
        let mut last = usize::MAX;
        for &i in &self.split.id {
            let b = i / self.split.block_len.max(1);
            if b != last {
                blocks.push(vec![]);
                last = b;
            }
            if let Some(w) = blocks.last_mut() {
                w.push(i);
            }
        }
        blocks
    }

    /// The corrected held-out error (total and per block) with each held-out block's
    /// parameters `at(its time)`.
    pub(crate) fn held(&self, at: &(dyn Fn(f64) -> EffectParams + Sync)) -> (f64, Vec<f64>) {
        held_by(self.proj, self.pred, self.split, &|w| at(self.time_of(w)))
    }

    /// The drifts found on top of `model` (every trend, accepted or not) and the accepted
    /// one's trend, if any.
    pub(crate) fn run(
        &self,
        lib: &[Candidate],
        model: &EffectParams,
        progress: &mut dyn FnMut(usize, usize, &str),
    ) -> (Vec<Drift>, Option<Trend>) {
        let blocks = self.id_blocks();
        let kinds: Vec<&Candidate> = lib
            .iter()
            .filter(|c| DRIFT_KINDS.contains(&c.kind))
            .collect();
        if model.backlash > 0.0 || blocks.len() < MIN_BLOCKS || kinds.is_empty() {
            return (vec![], None);
        }
        let times: Vec<f64> = blocks.iter().map(|b| self.time_of(b)).collect();
        let dof = blocks.len() - 2;
        let needed =
            student_t_quantile(1.0 - (1.0 - TREND_LEVEL) / (2.0 * kinds.len() as f64), dof);
        let d = self.pred.d;
        let span_s = [
            d.t.first().copied().unwrap_or(0.0),
            d.t.last().copied().unwrap_or(0.0),
        ];
        let heldout_model = self.held(&|_| *model);
        let mut found: Vec<(Drift, Trend, (f64, Vec<f64>))> = vec![];
        for (k, c) in kinds.iter().enumerate() {
            progress(k, kinds.len(), &format!("drift of {}", c.name()));
            // The selection's search for a cost of one valley; a finer one for friction's.
            let (grid, steps) = if c.kind.cost_is_smooth() {
                (SMOOTH_GRID, SMOOTH_STEPS)
            } else {
                (8, 10)
            };
            let fit = |w: &Vec<usize>| {
                let mut cost = |x: f64| self.proj.cost(self.pred, &with(model, c, x), w);
                minimise_with(&mut cost, c.lo, c.hi, grid, steps).0
            };
            // The blocks' fits are independent: half on each of this machine's two cores (a
            // block's windows are too few for the cost's own split).
            let (first, second) = blocks.split_at(blocks.len() / 2);
            let (mut fitted, rest) = std::thread::scope(|sc| {
                let h = sc.spawn(|| second.iter().map(fit).collect::<Vec<f64>>());
                let a: Vec<f64> = first.iter().map(fit).collect();
                (a, h.join().expect("drift thread"))
            });
            fitted.extend(rest);
            let values: Vec<(f64, f64)> = times.iter().copied().zip(fitted).collect();
            let Some((mid_s, at_mid, slope, se)) = line(&values) else {
                continue;
            };
            let trend_t = slope / se.max(1e-300);
            if trend_t.abs() <= needed {
                continue;
            }
            let trend = Trend {
                c: **c,
                mid_s,
                at_mid,
                slope,
            };
            let constant = self.held(&|_| with(model, c, at_mid));
            let drifting = self.held(&|t| trend.params(model, t));
            let confirm = GainRule {
                level: HELDOUT_CONFIRMATION,
                ..GainRule::balancing(self.floor)
            };
            let beats_model = confirm.significant(&heldout_model, &drifting);
            let beats_constant = confirm.significant(&constant, &drifting);
            let half = student_t_975(dof) * se;
            let bound = at_bound(c, &values, |t| at_mid + slope * (t - mid_s), span_s);
            let mut why_not: Vec<String> = match (beats_model, beats_constant) {
                (true, true) => vec![],
                (false, _) => {
                    vec!["drifting, it is no significant held-out gain over the final model".into()]
                }
                (true, false) => vec![
                    "drifting, it is no significant held-out gain over the effect held constant"
                        .into(),
                ],
            };
            why_not.extend(bound);
            let drift = Drift {
                name: c.name().into(),
                parameter: c.parameter.into(),
                unit: c.unit.into(),
                blocks: values,
                mid_s,
                at_mid,
                slope_per_s: slope,
                slope_ci95: [slope - half, slope + half],
                span_s,
                trend_t,
                trend_t_needed: needed,
                heldout_model: heldout_model.0,
                heldout_constant: constant.0,
                heldout_drifting: drifting.0,
                accepted: why_not.is_empty(),
                why_not: why_not.join("; "),
            };
            found.push((drift, trend, drifting));
        }
        progress(kinds.len(), kinds.len(), "drift");
        // At most one drift: the accepted one that leaves the least held-out error.
        let best = found
            .iter()
            .enumerate()
            .filter(|(_, f)| f.0.accepted)
            .min_by(|a, b| a.1.2.0.total_cmp(&b.1.2.0))
            .map(|(i, _)| i);
        let mut trend = None;
        let drifts = found
            .into_iter()
            .enumerate()
            .map(|(i, (mut drift, t, _))| {
                if Some(i) == best {
                    trend = Some(t);
                } else if drift.accepted {
                    drift.accepted = false;
                    drift.why_not = "another drift removes more of the held-out gap (one drift is modelled at a time)".into();
                }
                drift
            })
            .collect();
        (drifts, trend)
    }
}

#[cfg(test)]
mod tests {
    use super::{at_bound, line};
    use crate::effects::{EffectKind, library};

    #[test]
    fn a_drift_at_a_bound_of_its_range_is_a_stand_in() {
        let lib = library(&twip_model::Params::thesis());
        let c = lib
            .iter()
            .find(|c| c.kind == EffectKind::TiltOffset)
            .unwrap();
        let inside: Vec<(f64, f64)> = (0..6).map(|k| (k as f64, 0.01 * k as f64)).collect();
        let line = |t: f64| 0.01 * t;
        assert_eq!(at_bound(c, &inside, line, [0.0, 5.0]), None);
        // The line leaves the range by the end though every block is inside.
        let why = at_bound(c, &inside, |t| 0.03 * t, [0.0, 5.0]).unwrap();
        assert!(
            why.contains("its line outside it at the log's end"),
            "{why}"
        );
        // A block's fit on the bound.
        let mut at = inside.clone();
        at[5].1 = c.hi;
        let why = at_bound(c, &at, line, [0.0, 5.0]).unwrap();
        assert!(why.contains("1 of its 6 blocks"), "{why}");
    }

    #[test]
    fn the_line_recovers_a_slope_and_its_error() {
        // v = 1 − 0.01·t, with ±0.001 alternating about it.
        let pts: Vec<(f64, f64)> = (0..10)
            .map(|k| {
                let t = 2.0 * k as f64 + 1.0;
                (t, 1.0 - 0.01 * t + if k % 2 == 0 { 1e-3 } else { -1e-3 })
            })
            .collect();
        let (tm, vm, slope, se) = line(&pts).unwrap();
        assert!((tm - 10.0).abs() < 1e-12);
        assert!((vm - 0.9).abs() < 1e-12, "{vm}");
        assert!((slope + 0.01).abs() < 2e-4, "{slope}");
        assert!(se > 0.0 && se < 2e-4, "{se}");
        // A flat set has no slope; too few points or one time, no line.
        let flat: Vec<(f64, f64)> = (0..6).map(|k| (k as f64, 0.5)).collect();
        assert_eq!(line(&flat).unwrap().2, 0.0);
        assert!(line(&pts[..2]).is_none());
        assert!(line(&[(1.0, 0.0), (1.0, 1.0), (1.0, 2.0)]).is_none());
    }
}
