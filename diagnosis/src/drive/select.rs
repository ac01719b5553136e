//! The split into identification and held-out blocks, the held-out sums, the fit of each
//! candidate and the stepwise selection ([`diagnose_drive`]).

use super::*;
use crate::sandwich::{Curvature, Ranged, joint_intervals};
use crate::significance::{GainRule, HeldOut};
use crate::stepwise::{self, Job, Progress, Round};

/// Window starts of each block: identification blocks first, then held-out ones.
pub(crate) struct Split {
    pub(crate) id_blocks: Vec<Vec<usize>>,
    pub(crate) heldout_blocks: Vec<Vec<usize>>,
    pub(crate) block_len: usize,
}

pub(crate) fn split(d: &Data, o: &DriveOptions, horizon: usize) -> Split {
    let n = d.q.len();
    let block_len = ((o.block_s / d.dt).round() as usize).max(horizon + 1);
    let (id_blocks, heldout_blocks) =
        crate::split::alternating_blocks(n, block_len, &|start, end| {
            (start..end)
                .step_by(o.stride.max(1))
                .filter(|&i| {
                    i >= INIT_HALF_WIDTH
                        && i + INIT_HALF_WIDTH < n
                        && i + horizon < end
                        && d.x0[i][0].is_finite()
                })
                .collect()
        });
    Split {
        id_blocks,
        heldout_blocks,
        block_len,
    }
}

/// Held-out RMS error per block and in all (projected), and the raw one in all.
#[derive(Debug, Clone)]
pub(crate) struct Held {
    pub(crate) total: f64,
    pub(crate) raw: f64,
    pub(crate) blocks: Vec<f64>,
}

impl HeldOut for Held {
    fn total(&self) -> f64 {
        self.total
    }
    fn blocks(&self) -> &[f64] {
        &self.blocks
    }
}

pub(crate) struct Diagnosis<'a> {
    pub(crate) model: Model<'a>,
    pub(crate) sp: Split,
    pub(crate) floor: f64,
    /// The nominal model's held-out error (set once computed).
    pub(crate) nominal_total: f64,
    /// Candidates tried.
    pub(crate) lib: Vec<DriveEffect>,
}

impl Diagnosis<'_> {
    pub(crate) fn held(&self, e: &DriveEffects, blocks: &[Vec<usize>]) -> Held {
        let (mut sq, mut raw, mut n) = (0.0, 0.0, 0usize);
        let mut per = vec![];
        for b in blocks {
            let (mut bs, mut bn) = (0.0, 0usize);
            for &i in b {
                let w = self.model.window(e, i, None);
                bs += w.projected;
                raw += w.raw;
                bn += w.n;
            }
            per.push((bs / bn.max(1) as f64).sqrt());
            sq += bs;
            n += bn;
        }
        Held {
            total: (sq / n.max(1) as f64).sqrt(),
            raw: (raw / n.max(1) as f64).sqrt(),
            blocks: per,
        }
    }

    pub(crate) fn residuals(&self, e: &DriveEffects, starts: &[usize], out: &mut Vec<f64>) {
        out.clear();
        for &i in starts {
            self.model.window(e, i, Some(out));
        }
    }

    pub(crate) fn range(&self, k: DriveEffect) -> (f64, f64) {
        k.range(self.model.p, self.model.d.u_max, self.model.d.v_typ)
    }

    /// Levenberg–Marquardt ([`crate::fit::least_squares_in_unit_box`]) over `kinds` (the
    /// others fixed at `start`'s values) on the windows `starts`, each effect's range mapped
    /// to [0, 1].
    pub(crate) fn fit(
        &self,
        kinds: &[DriveEffect],
        start: &DriveEffects,
        starts: &[usize],
    ) -> DriveEffects {
        let ranges: Vec<(f64, f64)> = kinds.iter().map(|k| self.range(*k)).collect();
        let to_e = |z: &[f64]| {
            let mut e = *start;
            for ((k, (lo, hi)), zi) in kinds.iter().zip(&ranges).zip(z) {
                e.set(*k, lo + zi.clamp(0.0, 1.0) * (hi - lo));
            }
            e
        };
        let z: Vec<f64> = kinds
            .iter()
            .zip(&ranges)
            .map(|(k, (lo, hi))| ((start.get(*k) - lo) / (hi - lo)).clamp(0.0, 1.0))
            .collect();
        let z = crate::fit::least_squares_in_unit_box(z, &|z, out| {
            self.residuals(&to_e(z), starts, out)
        });
        to_e(&z)
    }

    pub(crate) fn id_starts(&self) -> Vec<usize> {
        self.sp.id_blocks.iter().flatten().copied().collect()
    }

    /// Candidate `c` fitted on top of `kinds` at `base`: its grid's best start, then jointly.
    pub(crate) fn fit_candidate(
        &self,
        c: DriveEffect,
        kinds: &[DriveEffect],
        base: &DriveEffects,
        starts: &[usize],
    ) -> DriveEffects {
        let (lo, hi) = self.range(c);
        let mut best = (f64::INFINITY, *base);
        let mut r = vec![];
        // A companion (the Stribeck velocity) from a few shares of its range, never 0:
        // there a Stribeck velocity has no slope (the friction's drop is a step whatever
        // small value it takes), so the fit could not leave it.
        let shares: &[f64] = if c.companions().is_empty() {
            &[0.0]
        } else {
            &[0.02, 0.1, 0.4]
        };
        for &share in shares {
            for g in 0..=8 {
                let mut e = *base;
                let v = if c == DriveEffect::ForceOffset {
                    lo + (hi - lo) * g as f64 / 8.0
                } else {
                    lo + (hi - lo) * (g as f64 / 8.0).powi(2)
                };
                e.set(c, v);
                for &k in c.companions() {
                    let (a, b) = self.range(k);
                    e.set(k, a + share * (b - a));
                }
                self.residuals(&e, starts, &mut r);
                let cost: f64 = r.iter().map(|v| v * v).sum();
                if cost < best.0 {
                    best = (cost, e);
                }
            }
        }
        let mut all: Vec<DriveEffect> = kinds.to_vec();
        all.extend(c.with_companions());
        self.fit(&all, &best.1, starts)
    }

    /// Is `new` a significant held-out gain over `cur`: one-sided at 99 % (an effect
    /// enters), paired across held-out blocks, and at least 2 % of the excess over the
    /// noise floor.
    pub(crate) fn significant(&self, cur: &Held, new: &Held) -> bool {
        self.significant_at(cur, new, 0.99)
    }

    pub(crate) fn significant_at(&self, cur: &Held, new: &Held, level: f64) -> bool {
        // Material: 2 % of what is left above the noise, and 1 % of the nominal model's gap
        // (on truth logs of an exact drive with Coulomb friction, an inertia 0.2 % off and a
        // viscous friction of 0.5 % of the drive's force passed the test of consistency
        // by fitting what remains of the friction's form).
        let gap = (self.nominal_total - self.floor).max(0.0);
        let rule = GainRule {
            floor: self.floor,
            level,
            min_excess: 0.0,
            least: (0.01 * gap).max(1e-300),
        };
        rule.significant(cur, new)
    }

    /// 95 % interval of `k` at `e` (the others of `kinds` fitted with it) on the
    /// identification blocks ([`Diagnosis::confidence_on`]).
    pub(crate) fn confidence(
        &self,
        k: DriveEffect,
        kinds: &[DriveEffect],
        e: &DriveEffects,
    ) -> [f64; 2] {
        self.confidence_on(k, kinds, e, &self.sp.id_blocks)
    }

    /// The same on the windows of `blocks`: the joint interval of both diagnoses
    /// ([`joint_intervals`]: the cluster sandwich of the projected windows, one cluster per
    /// block) over `k`, its companions and `kinds`, with Gauss–Newton's curvature (see
    /// [`Curvature::GaussNewton`] for why) and the drive's own bound rule.
    /// Where the data do not bound a value (a lag at 0 has no slope) the interval is the
    /// whole range.
    pub(crate) fn confidence_on(
        &self,
        k: DriveEffect,
        kinds: &[DriveEffect],
        e: &DriveEffects,
        blocks: &[Vec<usize>],
    ) -> [f64; 2] {
        let mut all: Vec<DriveEffect> = kinds.to_vec();
        for c in k.with_companions() {
            if !all.contains(&c) {
                all.push(c);
            }
        }
        let params: Vec<Ranged> = all
            .iter()
            .map(|&a| {
                let (lo, hi) = self.range(a);
                let x = e.get(a);
                Ranged {
                    x,
                    lo,
                    hi,
                    at_bound: self.at_bound(a, x),
                }
            })
            .collect();
        let starts: Vec<usize> = blocks.iter().flatten().copied().collect();
        let residuals_at = |at: &[f64]| {
            let mut ee = *e;
            for (a, v) in all.iter().zip(at) {
                ee.set(*a, *v);
            }
            starts
                .iter()
                .map(|&i| {
                    let mut r = vec![];
                    self.model.window(&ee, i, Some(&mut r));
                    r
                })
                .collect()
        };
        // Windows of block b start in [b, b + 1) · block_len (see `split`), so the block of
        // start i is i / block_len whichever blocks are given.
        let (lo, hi) = self.range(k);
        let ia = all.iter().position(|a| *a == k).unwrap_or(0);
        joint_intervals(
            &params,
            Curvature::GaussNewton(&residuals_at),
            &starts,
            self.sp.block_len,
        )
        .map_or([lo, hi], |ci| ci[ia])
    }

    pub(crate) fn at_bound(&self, k: DriveEffect, v: f64) -> bool {
        let (lo, hi) = self.range(k);
        let tol = 1e-3 * (hi - lo);
        (v - lo < tol && k.none() != lo) || hi - v < tol
    }
}

/// Diagnoses a drive log against the drive `p`. `progress(done, total, what)` while fitting.
pub fn diagnose_drive(
    log: &DriveLog,
    p: &DriveParams,
    o: &DriveOptions,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<DriveReport, DiagnoseError> {
    crate::plausible::check_time_base(&log.t)?;
    let d = Data::new(log)?;
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let length_s = d.q.len() as f64 * d.dt;
    if length_s < DRIVE_MIN_LOG_S {
        return Err(DiagnoseError::TooShort(format!(
            "the log is {length_s:.1} s long; the drive diagnosis needs at least {DRIVE_MIN_LOG_S} s (alternating {} s blocks identify and hold out)",
            o.block_s
        )));
    }
    let sp = split(&d, o, horizon);
    if sp.id_blocks.len() < 3 || sp.heldout_blocks.len() < 3 {
        return Err(DiagnoseError::TooShort(
            "too few identification and held-out blocks in this log".into(),
        ));
    }
    let q_std = {
        let mean = d.q.iter().sum::<f64>() / d.q.len() as f64;
        (d.q.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / d.q.len() as f64).sqrt()
    };
    if q_std < 10.0 * d.noise {
        return Err(DiagnoseError::NothingToIdentify("the position hardly moves (its spread is within ten times the encoder's noise): a stuck or disconnected encoder?".into()));
    }
    let mut diag = Diagnosis {
        model: Model { d: &d, p, horizon },
        floor: d.noise,
        nominal_total: f64::NAN,
        sp,
        lib: DRIVE_EFFECTS.to_vec(),
    };
    let nominal = DriveEffects::default();
    let held_nominal = diag.held(&nominal, &diag.sp.heldout_blocks);
    diag.nominal_total = held_nominal.total;
    let diag = diag;
    let id = diag.id_starts();
    let mut stepwise = DriveStepwise {
        diag: &diag,
        id: &id,
        done: 0,
        total: diag.lib.len() * (o.max_effects + 1),
    };
    let sel = stepwise::select(
        &mut stepwise,
        stepwise::Selection::start(vec![], nominal, held_nominal.clone()),
        o.max_effects,
        progress,
    );
    let total = stepwise.total;
    // The values reported: the accepted effects fitted again on the whole log (identifying
    // and held-out blocks). The held-out blocks chose the effects; once chosen, their sizes
    // are best estimated from all the data (on the EMPS log the identifying half alone gave
    // a viscous friction 8 % below the benchmark's, each half of the log 1–5 % above it).
    let all_starts: Vec<usize> = {
        let mut v: Vec<usize> = diag
            .sp
            .id_blocks
            .iter()
            .chain(&diag.sp.heldout_blocks)
            .flatten()
            .copied()
            .collect();
        v.sort_unstable();
        v
    };
    let final_values = if sel.kinds.is_empty() {
        sel.accepted
    } else {
        diag.fit(&sel.kinds, &sel.accepted, &all_starts)
    };
    progress(total, total, "done");
    let units = p.motion.units();
    let effects = diag.effect_results(p, &id, &sel, &final_values);
    let parameter_file = effects
        .iter()
        .filter(|e| e.accepted && e.class == Class::ParameterFile)
        .map(|e| {
            (
                "drive.inertia".to_string(),
                p.inertia,
                p.inertia * e.value,
                [p.inertia * e.ci95[0], p.inertia * e.ci95[1]],
            )
        })
        .collect();
    // Identified on one half, predicting the other.
    let n = d.q.len();
    let halves = diag.halves(&sel, &nominal);
    let verdict = diag.verdict(&sel, &held_nominal, &units);
    Ok(DriveReport {
        rows_used: n,
        rows_dropped: log.dropped.len(),
        dropped: log
            .dropped
            .iter()
            .take(20)
            .map(|x| x.to_string())
            .collect(),
        dt_s: d.dt,
        time_base: d.time_base.clone(),
        horizon_s: horizon as f64 * d.dt,
        motion: p.motion,
        position_unit: units.position.into(),
        split: format!(
            "alternating {:.1} s blocks: even blocks identify ({} windows), odd blocks are held out ({} blocks)",
            o.block_s,
            id.len(),
            diag.sp.heldout_blocks.len()
        ),
        rms_nominal: held_nominal.total,
        rms_after: sel.current.total,
        rms_nominal_raw: held_nominal.raw,
        rms_after_raw: sel.current.raw,
        noise_floor: diag.floor,
        effects,
        accepted: sel.kinds
            .iter()
            .filter(|k| k.class() == Class::UnmodelledEffect && DRIVE_EFFECTS.contains(k))
            .map(|k| k.name().to_string())
            .collect(),
        parameter_file,
        halves,
        verdict,
        notes: vec![
            format!("force_offset follows the inverse-dynamics convention: the drive's gain·u = inertia·q'' + losses + offset, so a positive offset is a constant force the drive must overcome in the + direction ({})", units.force),
            "back-EMF under a voltage command is a damping: it is in viscous_friction (the balancing diagnosis's --drive splits it by the motors' constants); a supply gain reads as the inertia (only their ratio shows); backlash against the load is not yet a candidate of the drive diagnosis".into(),
            "significant: for a candidate not accepted, its held-out gain on top of the accepted effects at 99 % (what it would take to enter); for an accepted one, what removing it loses, at 95 % (what it takes to stay); Wilcoxon's signed-rank test across held-out blocks (Student's t under 7)".into(),
            "accepted effects' values and intervals: fitted again on the whole log once chosen (the held-out blocks chose them); the others' on the identifying blocks, on top of the accepted effects".into(),
            format!("block length {} samples; initial state of each window from a local quadratic fit of ±{INIT_HALF_WIDTH} samples, corrected per window (a constant and the velocity's response projected out)", diag.sp.block_len),
        ],
    })
}

/// The effects chosen and what the held-out blocks said of every candidate tried: its fit,
/// its held-out error, whether it was significant.
pub(crate) type Selection<'d, 'a> = stepwise::Selection<DriveStepwise<'d, 'a>>;

/// The drive's model of the stepwise selection ([`stepwise::select`]): each candidate fitted
/// jointly with the accepted effects on the identification windows `id`, two at a time.
pub(crate) struct DriveStepwise<'d, 'a> {
    pub(crate) diag: &'d Diagnosis<'a>,
    pub(crate) id: &'d [usize],
    pub(crate) done: usize,
    pub(crate) total: usize,
}

impl stepwise::Model for DriveStepwise<'_, '_> {
    type Kind = DriveEffect;
    type Values = DriveEffects;
    type Held = Held;
    type Record = (DriveEffects, Held, bool);

    fn candidates(&self) -> &[DriveEffect] {
        &self.diag.lib
    }

    /// The static friction's Stribeck velocity is fitted with it.
    fn members(&self, c: DriveEffect) -> Vec<DriveEffect> {
        c.with_companions().collect()
    }

    fn fit_round(
        &mut self,
        round: Round,
        jobs: &[Job<DriveEffect, DriveEffects>],
        progress: &mut Progress,
    ) -> Vec<(DriveEffects, Held)> {
        match round {
            Round::Candidates => {
                stepwise::Model::progress(self, "candidates", jobs.len(), progress)
            }
            Round::Pairs => stepwise::Model::progress(self, "pairs", 0, progress),
        }
        let (diag, id) = (self.diag, self.id);
        par_map(jobs, |j| {
            let e = diag.fit_candidate(j.candidate, &j.kinds, &j.base, id);
            let h = diag.held(&e, &diag.sp.heldout_blocks);
            (e, h)
        })
    }

    fn fit_one(
        &mut self,
        c: DriveEffect,
        kinds: &[DriveEffect],
        base: &DriveEffects,
    ) -> DriveEffects {
        self.diag.fit_candidate(c, kinds, base, self.id)
    }

    /// Levenberg–Marquardt goes round by itself: `passes` is not needed.
    fn refit(&mut self, kinds: &mut Vec<DriveEffect>, v: &mut DriveEffects, _passes: usize) {
        *v = self.diag.fit(kinds, v, self.id);
    }

    fn without(
        &mut self,
        out: DriveEffect,
        rest: &mut Vec<DriveEffect>,
        v: &DriveEffects,
        _with: &Held,
    ) -> (DriveEffects, Held) {
        let mut e = *v;
        stepwise::Model::remove(self, out, &mut e);
        let e = self.diag.fit(rest, &e, self.id);
        let h = self.diag.held(&e, &self.diag.sp.heldout_blocks);
        (e, h)
    }

    fn held(&self, v: &DriveEffects) -> Held {
        self.diag.held(v, &self.diag.sp.heldout_blocks)
    }

    fn value(&self, c: DriveEffect, v: &DriveEffects) -> f64 {
        v.get(c)
    }

    fn set_value(&self, c: DriveEffect, v: &mut DriveEffects, x: f64) {
        v.set(c, x);
    }

    fn remove(&self, c: DriveEffect, v: &mut DriveEffects) {
        for k in c.with_companions() {
            v.set(k, k.none());
        }
    }

    fn at_bound(&self, c: DriveEffect, x: f64) -> bool {
        self.diag.at_bound(c, x)
    }

    fn is_no_effect(&self, c: DriveEffect, x: f64) -> bool {
        let (lo, hi) = self.diag.range(c);
        (x - c.none()).abs() < 1e-3 * (hi - lo)
    }

    fn interval_excludes_no_effect(
        &self,
        c: DriveEffect,
        kinds: &[DriveEffect],
        v: &DriveEffects,
    ) -> bool {
        let ci = self.diag.confidence(c, kinds, v);
        c.none() < ci[0] || ci[1] < c.none()
    }

    fn enters(&self, cur: &Held, new: &Held) -> bool {
        self.diag.significant(cur, new)
    }

    /// An effect stays if its removal is a significant loss at 95 %, a looser test than the
    /// 99 % it entered by (the usual hysteresis of stepwise selection): effects that entered
    /// together are not split by a borderline test. On the EMPS log the force offset entered
    /// with Coulomb friction (significant against viscous friction alone) and its own removal
    /// has p = 0.012: improving 9 of 12 held-out blocks, the three of travel in +x slightly
    /// worse.
    fn stays(&self, without: &Held, with: &Held) -> bool {
        self.diag.significant_at(without, with, 0.95)
    }

    fn id_cost(&self, v: &DriveEffects) -> f64 {
        let mut r = vec![];
        self.diag.residuals(v, self.id, &mut r);
        r.iter().map(|x| x * x).sum()
    }

    fn record(
        &self,
        _c: DriveEffect,
        v: &DriveEffects,
        held: &Held,
        _gain: f64,
        significant: bool,
    ) -> (DriveEffects, Held, bool) {
        (*v, held.clone(), significant)
    }

    /// The drive's fits are cheap, and an effect can show only once another is in: an input
    /// delay fitted at 0 with no gain before the viscous friction was in was found after it
    /// (the simulator's input-delay case of the drive self-check, seed 1, lost it when it was
    /// left out).
    fn skips_dead(&self) -> bool {
        false
    }

    /// Effects that only show together: Coulomb friction and a constant force offset on a
    /// closed-loop axis (each alone fits the drive's two directions of travel with one
    /// force, which is right in neither; on the EMPS log Coulomb friction alone made the
    /// blocks of steady travel in −x four times worse).
    fn tries_pairs(&self) -> bool {
        true
    }

    fn progress(&mut self, what: &str, fits: usize, progress: &mut Progress) {
        progress(self.done.min(self.total), self.total, what);
        self.done += fits;
    }
}

impl Diagnosis<'_> {
    /// Every candidate's result: the accepted ones' values fitted on the whole log and what
    /// removing each loses; the others' gain on top of the accepted effects.
    pub(crate) fn effect_results(
        &self,
        p: &DriveParams,
        id: &[usize],
        sel: &Selection,
        final_values: &DriveEffects,
    ) -> Vec<DriveEffectResult> {
        let mut effects: Vec<DriveEffectResult> = vec![];
        for &c in &self.lib {
            let is_accepted = sel.kinds.contains(&c);
            let (mut e, gain, sig) = if is_accepted {
                let rest = without(&sel.kinds, c);
                let mut less = sel.accepted;
                for k in c.with_companions() {
                    less.set(k, k.none());
                }
                let less = if rest.is_empty() {
                    less
                } else {
                    self.fit(&rest, &less, id)
                };
                let h = self.held(&less, &self.sp.heldout_blocks);
                // An accepted effect's test is the one it stays by (95 %, see
                // `DriveStepwise::stays`).
                (
                    sel.accepted,
                    h.total - sel.current.total,
                    self.significant_at(&h, &sel.current, 0.95),
                )
            } else if let Some((e, h, sig)) = sel.results.get(&c) {
                (*e, sel.current.total - h.total, *sig)
            } else {
                continue;
            };
            let fitted_with: Vec<DriveEffect> = if is_accepted {
                sel.kinds.clone()
            } else {
                sel.kinds
                    .iter()
                    .copied()
                    .filter(|k| e.get(*k) != k.none())
                    .collect()
            };
            let ci95 = if is_accepted {
                e = *final_values;
                let mut blocks: Vec<Vec<usize>> = self
                    .sp
                    .id_blocks
                    .iter()
                    .chain(&self.sp.heldout_blocks)
                    .cloned()
                    .collect();
                blocks.sort_by_key(|b| b[0]);
                self.confidence_on(c, &fitted_with, &e, &blocks)
            } else {
                self.confidence(c, &fitted_with, &e)
            };
            let v = e.get(c);
            effects.push(DriveEffectResult {
                name: c.name().into(),
                class: c.class(),
                accepted: is_accepted,
                rank: 0,
                parameter: c.parameter().into(),
                unit: c.unit(p.motion).into(),
                value: v,
                ci95,
                heldout_gain: gain,
                significant: sig,
                at_bound: self.at_bound(c, v),
                companions: c
                    .companions()
                    .iter()
                    .map(|k| {
                        (
                            k.name().to_string(),
                            e.get(*k),
                            k.unit(p.motion).to_string(),
                        )
                    })
                    .collect(),
            });
        }
        crate::significance::rank(&mut effects);
        effects
    }

    /// The accepted effects identified on each half of the log, predicting the other.
    pub(crate) fn halves(&self, sel: &Selection, nominal: &DriveEffects) -> Vec<HalfCheck> {
        // Identified on one half, predicting the other.
        let n = self.model.d.q.len();
        let all_blocks: Vec<Vec<usize>> = self
            .sp
            .id_blocks
            .iter()
            .chain(&self.sp.heldout_blocks)
            .cloned()
            .collect();
        let half = |first: bool| -> Vec<Vec<usize>> {
            all_blocks
                .iter()
                .filter(|b| (b[0] < n / 2) == first)
                .cloned()
                .collect()
        };
        let mut halves = vec![];
        if !sel.kinds.is_empty() {
            for (from_first, direction) in [
                (true, "first half → second half"),
                (false, "second half → first half"),
            ] {
                let fit_on: Vec<usize> = half(from_first).into_iter().flatten().collect();
                let other = half(!from_first);
                let e = self.fit(&sel.kinds, &sel.accepted, &fit_on);
                halves.push(HalfCheck {
                    direction: direction.into(),
                    values: sel
                        .kinds
                        .iter()
                        .map(|k| (k.name().to_string(), e.get(*k)))
                        .collect(),
                    rms_nominal: self.held(nominal, &other).total,
                    rms_with_effects: self.held(&e, &other).total,
                });
            }
        }
        halves
    }

    /// The report's verdict: how far above the noise floor the held-out error remains.
    pub(crate) fn verdict(
        &self,
        sel: &Selection,
        held_nominal: &Held,
        units: &twip_model::drive::DriveUnits,
    ) -> String {
        let gap = crate::verdict::Remaining {
            nominal: held_nominal.total,
            after: sel.current.total,
            floor: self.floor,
        };
        if gap.excess() > 0.2 * self.floor {
            format!(
                "held-out RMS error with the initial states corrected {:.4e} {pos} remains {:.1}× the noise floor {:.2e} {pos} after the accepted effects ({}); they remove {:.0} % of the nominal model's gap above it",
                sel.current.total,
                sel.current.total / self.floor,
                self.floor,
                crate::verdict::effect_list(sel.kinds.iter().map(|k| k.name())),
                100.0 * gap.removed(),
                pos = units.position,
            )
        } else {
            format!(
                "held-out RMS error with the initial states corrected {:.4e} {pos} is within 20 % of the noise floor {:.2e} {pos}",
                sel.current.total,
                self.floor,
                pos = units.position
            )
        }
    }
}

/// `kinds` less the candidate `c` and its companions.
pub(crate) fn without(kinds: &[DriveEffect], c: DriveEffect) -> Vec<DriveEffect> {
    kinds
        .iter()
        .copied()
        .filter(|k| !c.with_companions().any(|x| x == *k))
        .collect()
}

/// `f` over `items` on two threads (this VM's cores), in order.
pub(crate) fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    type Indexed<'a, T> = Vec<(usize, &'a T)>;
    let (even, odd): (Indexed<T>, Indexed<T>) =
        items.iter().enumerate().partition(|(k, _)| k % 2 == 0);
    let f = &f;
    let (mut a, b) = std::thread::scope(|sc| {
        let other = sc.spawn(move || odd.into_iter().map(|(k, t)| (k, f(t))).collect::<Vec<_>>());
        let mine: Vec<(usize, R)> = even.into_iter().map(|(k, t)| (k, f(t))).collect();
        (mine, other.join().expect("fit thread"))
    });
    a.extend(b);
    a.sort_by_key(|(k, _)| *k);
    a.into_iter().map(|(_, r)| r).collect()
}
