//! Assessing a model: the residual tests, the parameters' intervals,
//! and where the gap lies.

use crate::effects::{Candidate, EffectKind, EffectParams};
use crate::predictor::Predictor;
use crate::prepared::window_starts;
use crate::projection::InitProjection;
use crate::report::{Band, Gap, RESIDUAL_LAGS, Regime, ResidualTests, Window};
use crate::sandwich::{Curvature, Ranged, joint_intervals};
use crate::significance::chi2_99;
use crate::split::Split;
use crate::{UNEXPLAINED_EXCESS, UNEXPLAINED_EXCESS_STRUCTURED};

/// The residual tests of model `e` (see [`ResidualTests`]).
pub(crate) fn residual_tests(
    proj: &InitProjection,
    p: &Predictor,
    e: &EffectParams,
    h: usize,
) -> ResidualTests {
    residual_tests_by(proj, p, &|_| *e, h)
}

/// [`residual_tests`] with the parameters `at(window start)` (a drifting effect's value at
/// the window's time). Prefetches the gear gap's track of the first window's parameters
/// only: a drift is not looked for with a gap.
pub(crate) fn residual_tests_by(
    proj: &InitProjection,
    p: &Predictor,
    at: &dyn Fn(usize) -> EffectParams,
    h: usize,
) -> ResidualTests {
    let d = p.d;
    let spacing = (h / 5).max(1);
    let starts = window_starts(d, 0, d.len(), spacing, h);
    if let Some(&first) = starts.first() {
        p.prefetch(&at(first), &starts);
    }
    let mut buf = Vec::with_capacity(h);
    let mut r = vec![];
    let mut u = vec![];
    for &i in &starts {
        proj.corrected_residuals(p, &at(i), i, &mut buf);
        if let Some(x) = buf.get(h / 2) {
            r.push(x[1]);
            u.push(d.v[i]);
        }
    }
    let n = r.len();
    let norm = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len().max(1) as f64)
            .sqrt()
            .max(1e-300);
        v.iter().map(|x| (x - mean) / sd).collect::<Vec<f64>>()
    };
    let (rn, un) = (norm(&r), norm(&u));
    // The cross-correlation's χ² holds for a white input: both series go through the AR(2)
    // filter that whitens the voltage (Yule–Walker), as in prewhitened transfer-function
    // identification.
    let ac = |v: &[f64], lag: usize| {
        v[lag.min(v.len())..]
            .iter()
            .zip(v)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / v.len().max(1) as f64
    };
    let (c1, c2) = (ac(&un, 1), ac(&un, 2));
    let den = 1.0 - c1 * c1;
    let (p1, p2) = if den.abs() > 1e-9 {
        ((c1 - c1 * c2) / den, (c2 - c1 * c1) / den)
    } else {
        (0.0, 0.0)
    };
    let whiten = |v: &[f64]| {
        let w: Vec<f64> = (2..v.len())
            .map(|k| v[k] - p1 * v[k - 1] - p2 * v[k - 2])
            .collect();
        norm(&w)
    };
    let (rw, uw) = (whiten(&rn), whiten(&un));
    let corr = |a: &[f64], b: &[f64], lag: usize| {
        if lag >= a.len() {
            return 0.0;
        }
        a[lag..].iter().zip(b).map(|(x, y)| x * y).sum::<f64>() / a.len() as f64
    };
    // The residuals are corrected for each window's initial state, so what remains of a
    // right model is measurement noise, independent from one sample to the next even where
    // windows overlap; a missing effect leaves a smooth error, correlated at short lags.
    let lags: Vec<usize> = (1..=RESIDUAL_LAGS).collect();
    let auto: Vec<f64> = lags.iter().map(|&l| corr(&rn, &rn, l)).collect();
    let cross: Vec<f64> = (0..=RESIDUAL_LAGS).map(|l| corr(&rw, &uw, l)).collect();
    let nf = n.max(1) as f64;
    let ljung_box = nf
        * (nf + 2.0)
        * lags
            .iter()
            .zip(&auto)
            .map(|(&l, c)| c * c / (nf - l as f64).max(1.0))
            .sum::<f64>();
    let input_statistic = nf * cross.iter().map(|c| c * c).sum::<f64>();
    let (lb99, in99) = (chi2_99(lags.len()), chi2_99(cross.len()));
    ResidualTests {
        samples: n,
        spacing_s: spacing as f64 * d.dt,
        white: ljung_box < lb99,
        independent_of_input: input_statistic < in99,
        autocorrelation: auto,
        ljung_box,
        ljung_box_99: lb99,
        input_crosscorrelation: cross,
        input_statistic,
        input_statistic_99: in99,
    }
}

/// 95 % interval of a fitted parameter: the sandwich (cluster-robust) estimate on the
/// projected identification cost the fit minimised, with each identification block as one
/// cluster ([`joint_intervals`] with one parameter). The windows of a block overlap and their
/// errors are correlated; blocks are nearly independent. var(x̂) ≈ Σ_b g_b² / H², with g_b
/// the cost's slope summed over block b's windows and H the total curvature; Student's t
/// with (blocks − 1) degrees of freedom. The step of 2 % of the value (at least 0.1 % of the
/// range) averages the curvature over the small steps that event-driven effects (backlash
/// contacts, deadzone crossings) put into the cost. A flat or one-sided cost (a fit on its
/// bound, an effect the data do not see) gives no interval: the whole physical range.
pub(crate) fn confidence(
    proj: &InitProjection,
    p: &Predictor,
    sp: &Split,
    c: &Candidate,
    e: &EffectParams,
) -> [f64; 2] {
    // On top of a gear gap, another effect's cost is the one its fit minimised: with the
    // gap's observer held at the fitted values (see `Fitter::fit`), which the small steps
    // here would change by next to nothing, at the price of an observer run each.
    let _observer = (c.shape.is_empty() && e.backlash > 0.0).then(|| p.pin(e));
    let costs_at = |at: &[f64]| {
        let mut ee = *e;
        (c.set)(&mut ee, at[0]);
        proj.window_costs(p, &ee, &sp.id)
    };
    joint_intervals(
        &[Ranged::of(c, (c.get)(e))],
        Curvature::OfCosts(&costs_at),
        &sp.id,
        sp.block_len,
    )
    .map_or([c.lo, c.hi], |ci| ci[0])
}

/// Where the gap of model `e` lies: its error by regime (speed, voltage, reversals,
/// saturation), its worst windows, and the bands of its tilt-rate residual.
pub(crate) fn where_it_lies(
    p: &Predictor,
    e: &EffectParams,
    h: usize,
) -> (Vec<Regime>, Vec<Window>, Vec<Band>) {
    let d = p.d;
    let stride = (d.len() / 3000).max(10);
    let starts = window_starts(d, 0, d.len(), stride, h);
    let mut per: Vec<(usize, f64)> = vec![];
    let mut series: Vec<f64> = vec![];
    let mut buf = Vec::with_capacity(h);
    for &i in &starts {
        buf.clear();
        let s = p.window(e, i, h, Some(&mut buf));
        per.push((i, s.total(&d.std)));
        series.push(buf.get(h / 2).map(|r| r[1]).unwrap_or(0.0));
    }
    // Regimes.
    let rel = |i: usize| (d.x0[i][1] - d.x0[i][3]).abs();
    let mut speeds: Vec<f64> = starts.iter().map(|&i| rel(i)).collect();
    speeds.sort_by(f64::total_cmp);
    let q = |p: f64| {
        speeds
            .get(((speeds.len() as f64 - 1.0) * p) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let (q1, q3) = (q(0.25), q(0.75));
    let mut regimes = vec![];
    let mut add = |name: String, pick: &dyn Fn(usize) -> bool| {
        let v: Vec<f64> = per
            .iter()
            .filter(|(i, _)| pick(*i))
            .map(|(_, e)| *e)
            .collect();
        if !v.is_empty() {
            regimes.push(Regime {
                regime: name,
                windows: v.len(),
                nrmse_total: v.iter().sum::<f64>() / v.len() as f64,
            });
        }
    };
    add(
        format!("wheel-relative speed |θ1'−θ2'| < {q1:.3} rad/s (slowest quarter)"),
        &|i| rel(i) < q1,
    );
    add(
        format!("wheel-relative speed |θ1'−θ2'| > {q3:.3} rad/s (fastest quarter)"),
        &|i| rel(i) > q3,
    );
    let vq = d.v_max * 0.25;
    add(format!("|voltage| < {vq:.2} V"), &|i| d.v[i].abs() < vq);
    add(format!("|voltage| ≥ {vq:.2} V"), &|i| d.v[i].abs() >= vq);
    let reversal = |i: usize| {
        let s0 = (d.x0[i][1] - d.x0[i][3]).signum();
        (i..(i + h).min(d.len())).any(|k| (d.x0[k][1] - d.x0[k][3]).signum() != s0)
    };
    add("a velocity reversal inside the window".into(), &|i| {
        reversal(i)
    });
    add("no velocity reversal".into(), &|i| !reversal(i));
    add("voltage at its largest (saturation)".into(), &|i| {
        d.v[i].abs() >= 0.98 * d.v_max && d.v_max > 0.0
    });
    // Worst windows (non-overlapping).
    let mut sorted = per.clone();
    sorted.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut worst: Vec<Window> = vec![];
    for (i, err) in sorted {
        if worst.len() >= 5 {
            break;
        }
        let (s, e_) = (d.t[i], d.t[(i + h).min(d.len() - 1)]);
        if worst.iter().all(|w| e_ <= w.start_s || s >= w.end_s) {
            worst.push(Window {
                start_s: s,
                end_s: e_,
                nrmse_total: err,
            });
        }
    }
    // Bands of the tilt-rate residual (sampled every `stride` samples).
    let fs = 1.0 / (d.dt * stride as f64);
    // The bands up to the series' Nyquist frequency: a slow log's series has no 5–20 Hz.
    let nyquist = fs / 2.0;
    let edges: Vec<f64> = [0.0, 0.5, 2.0, 5.0, 20.0]
        .into_iter()
        .filter(|&f| f < nyquist)
        .chain([nyquist])
        .collect();
    let n = series.len();
    let mean = series.iter().sum::<f64>() / n.max(1) as f64;
    let mut power = vec![0.0; edges.len() - 1];
    // Direct DFT on up to 4096 points (enough resolution for these bands).
    let m_pts = n.min(4096);
    let xs = &series[..m_pts];
    for k in 1..m_pts / 2 {
        let f = k as f64 * fs / m_pts as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (j, x) in xs.iter().enumerate() {
            let ph = -2.0 * std::f64::consts::PI * (k * j) as f64 / m_pts as f64;
            re += (x - mean) * ph.cos();
            im += (x - mean) * ph.sin();
        }
        if let Some(b) = (0..edges.len() - 1).find(|&b| f >= edges[b] && f < edges[b + 1]) {
            power[b] += re * re + im * im;
        }
    }
    let total: f64 = power.iter().sum::<f64>().max(1e-300);
    let bands = (0..edges.len() - 1)
        .map(|b| Band {
            band_hz: [edges[b], edges[b + 1]],
            power_share: power[b] / total,
        })
        .collect();
    (regimes, worst, bands)
}

/// The verdict: is a substantial gap left that no candidate explains, and why (or why not).
/// It compares like with like: the held-out error with each window's initial state corrected
/// (what a right model leaves is then measurement noise) against the measurement-noise floor
/// `floor` (per signal: `floors`). `stand_ins`: the effects the selection found but did not
/// keep, and the share of the gap they removed.
pub(crate) fn verdict(
    gap_before_corrected: &Gap,
    gap_after_corrected: &Gap,
    floor: f64,
    floors: [f64; 3],
    residuals: &ResidualTests,
    accepted: &[EffectKind],
    (stand_ins, stand_ins_removed): (&[EffectKind], f64),
) -> (bool, String) {
    let excess = gap_after_corrected.total - floor;
    // Per signal too: the average hides one signal's gap under another's noise (a stuck
    // encoder under the accelerometer's). At least 0.01 of the signal's spread, so that a
    // nearly noise-free signal does not flag what no one would call a gap.
    let after_c = [
        gap_after_corrected.tilt,
        gap_after_corrected.tilt_rate,
        gap_after_corrected.encoder_angle,
    ];
    let signal_gap: Vec<&str> = ["tilt", "tilt_rate", "encoder_angle"]
        .iter()
        .zip(after_c.iter().zip(floors))
        .filter(|(_, (a, f))| **a - f > (UNEXPLAINED_EXCESS * f).max(0.01))
        .map(|(n, _)| *n)
        .collect();
    let unexplained = excess > UNEXPLAINED_EXCESS * floor
        || !signal_gap.is_empty()
        || (excess > UNEXPLAINED_EXCESS_STRUCTURED * floor
            && !(residuals.white && residuals.independent_of_input));
    let unexplained_reason = if unexplained {
        let removed = crate::verdict::Remaining {
            nominal: gap_before_corrected.total,
            after: gap_after_corrected.total,
            floor,
        }
        .removed();
        format!(
            "held-out NRMSE with the initial states corrected {:.4} remains {:.2}× the noise floor {:.4} after the accepted effects ({}){}; {}",
            gap_after_corrected.total,
            gap_after_corrected.total / floor.max(1e-12),
            floor,
            crate::verdict::effect_list(accepted.iter().map(|k| k.name())),
            if residuals.white && residuals.independent_of_input {
                String::new()
            } else {
                ", and the residuals are not noise".to_string()
            } + &if signal_gap.is_empty() {
                String::new()
            } else {
                format!("; above their own noise floors: {}", signal_gap.join(", "))
            },
            if !stand_ins.is_empty() {
                format!(
                    "the best the library found ({}) removes only {:.0} % of the gap above the noise floor, each step a significant gain: not accepted, as effects that remove under {:.0} % of a gap that stays more likely stand in for what is missing than are on the robot (listed as stand-ins)",
                    stand_ins
                        .iter()
                        .map(|k| k.name())
                        .collect::<Vec<_>>()
                        .join(", "),
                    100.0 * stand_ins_removed,
                    100.0 * crate::significance::STAND_IN_SHARE
                )
            } else if accepted.is_empty() {
                "no candidate of the library removes it significantly".to_string()
            } else {
                format!(
                    "no candidate of the library removes it significantly. The accepted effects remove only {:.0} % of the gap above the noise floor: they may stand in for what is missing rather than be on the robot{}",
                    100.0 * removed,
                    if accepted.contains(&EffectKind::Backlash) {
                        " — or, with backlash, part of the rest is its observer's: where the rotor sits in the gap is estimated from the accelerometer, not measured, and a window that starts with it misplaced mispredicts the next impacts"
                    } else {
                        ""
                    }
                )
            }
        )
    } else {
        format!(
            "held-out NRMSE with the initial states corrected {:.4} is within {:.0} % of the noise floor {:.4}{}",
            gap_after_corrected.total,
            100.0 * UNEXPLAINED_EXCESS,
            floor,
            if residuals.white && residuals.independent_of_input {
                ", and the residuals are noise"
            } else {
                " (the residual tests still see some structure, too little to matter)"
            }
        )
    };
    (unexplained, unexplained_reason)
}
