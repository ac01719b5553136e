//! Sparse disturbances (a push, a bump, a hand on the robot): found in the log, reported as
//! part of where the gap lies, and kept out of the fit, the ranking and the tests.
//!
//! The detector uses the one balance that no effect of the library can touch: the robot's
//! angular momentum about the wheel's contact point. Summing the two equations of motion
//! cancels every torque between wheel and body — the motors', friction, back-EMF, a gear
//! gap's contact, a deadzone, a delay, a lag, a supply gain —
//!
//! E = (H1 + H3·cos θ2)·θ1'' + (H3·cos θ2 + H2)·θ2'' − H3·sin θ2·θ2'² − m2·g·L·sin θ2,
//!
//! which is the external generalised force on the robot: zero for the nominal robot (plus
//! measurement noise), a steady offset for a centre-of-mass offset or a wrong parameter, and a
//! burst for a push. Its unit is N·m: a pure torque on the body of that size gives that E,
//! which is the "equivalent body torque" a report gives. θ2' and θ2'' come from local
//! quadratic fits (±[`SMOOTHING_HALF_WIDTH`] samples) of the gyro, θ1'' from the
//! accelerometer's smoothed reading (see [`external_torque`]), θ2 from the zero-phase
//! complementary filter of [`crate::prepared`].
//!
//! A disturbance is a run of samples where E departs from its running median by more than
//! [`THRESHOLD_SIGMAS`] robust standard deviations (1.4826·MAD), extended while it exceeds
//! half that, merged with runs less than [`MERGE_S`] apart, widened by [`PAD_S`]; none is
//! looked for within [`EDGE_S`] of a segment's ends. The fit's and the tests' windows that overlap one (with the
//! initial-state regression's reach) are left out; the events are listed in the report.

use serde::{Deserialize, Serialize};
use twip_model::Params;

/// Half-width of the local quadratic fits that give θ1'' and θ2'', samples.
pub const SMOOTHING_HALF_WIDTH: usize = 20;
/// A disturbance starts where |E − median| exceeds this many robust standard deviations.
pub const THRESHOLD_SIGMAS: f64 = 5.0;
/// Disturbances closer than this are one, s.
pub const MERGE_S: f64 = 0.1;
/// No disturbance is looked for this close to a segment's start or end, s (the tilt
/// estimate's time constant: see [`crate::prepared::TILT_FILTER_S`]).
pub const EDGE_S: f64 = 0.5;
/// Each disturbance is widened by this on both sides, s: its rise and fall lie under the
/// threshold.
pub const PAD_S: f64 = 0.05;
/// Shortest disturbance reported, s (a single noisy sample is none).
pub const MIN_DURATION_S: f64 = 0.01;

/// A disturbance found in the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    pub start_s: f64,
    pub duration_s: f64,
    /// Equivalent body torque at its largest (signed) and its mean over the event, N·m.
    pub peak_torque_nm: f64,
    pub mean_torque_nm: f64,
}

impl Disturbance {
    /// "at T s for D ms: equivalent body torque …", and whether its windows were `left_out`
    /// of the fit and the tests: the report's line (Markdown and HTML).
    pub fn summary(&self, left_out: bool) -> String {
        format!(
            "at {:.3} s for {:.0} ms: equivalent body torque {:+.2} N·m at its peak, {:+.2} N·m on average ({})",
            self.start_s,
            self.duration_s * 1e3,
            self.peak_torque_nm,
            self.mean_torque_nm,
            if left_out {
                "left out of the fit and the tests"
            } else {
                "kept in the fit and the tests"
            }
        )
    }
}

/// The external generalised force E at each sample (see the module's doc), N·m, from the
/// log's accelerometer tilt `tilt`, estimated tilts `theta2`, gyro `rate` and times `t`,
/// within segments `[seg_start[k], seg_end[k])`.
///
/// θ1'' comes from the accelerometer, not the encoder: twice differentiating a quantised
/// encoder angle over ±20 ms leaves ±3 N·m of noise in E (1000 lines), while the
/// accelerometer measures the axle's acceleration directly — its reading departs from the
/// tilt by the sensor point's acceleration, a = g·tan(θ2 − tilt reading), of which r·θ1'' is
/// all but the body's rotation at the mount height.
#[allow(clippy::too_many_arguments)]
pub fn external_torque(
    p: &Params,
    t: &[f64],
    tilt: &[f64],
    theta2: &[f64],
    rate: &[f64],
    seg_start: &[usize],
    seg_end: &[usize],
) -> Vec<f64> {
    let (h1, h2, h3, a) = (p.h1(), p.h2(), p.h3(), p.a());
    let (r, g, height) = (
        p.body.wheel_radius_m,
        p.body.gravity_m_s2,
        p.sensors.accel_mount_height_m,
    );
    let n = t.len();
    let mut out = vec![0.0; n];
    // An accelerometer at another height than the file says adds (H1 + H3·cos θ2)/r·δh
    // times the body's rotation (c·θ2'' − s·θ2'²) to E, which swamps a push (δh = 0.1 m
    // makes ±4 N·m of it on the thesis's robot): δh is fitted robustly and taken out below.
    // It is the one error of the parameter file fitted here: the others (mass, centre of
    // mass, gyro scale) scale E's own terms, and fitting those terms to E takes out any
    // external force with them.
    let mut regressors: [Vec<f64>; PARAMETER_REGRESSORS] = std::array::from_fn(|_| vec![0.0; n]);
    for k in 0..n {
        let lo = k.saturating_sub(SMOOTHING_HALF_WIDTH).max(seg_start[k]);
        let hi = (k + SMOOTHING_HALF_WIDTH + 1).min(seg_end[k]);
        if hi - lo < 5 {
            continue;
        }
        let reading = quadratic_fit(&t[lo..hi], &tilt[lo..hi], t[k]).0;
        let (w2, acc2, _) = quadratic_fit(&t[lo..hi], &rate[lo..hi], t[k]);
        let (s, c) = theta2[k].sin_cos();
        let sensor_acc = g * (theta2[k] - reading).tan();
        let rotation = c * acc2 - s * w2 * w2;
        let acc1 = (sensor_acc - height * rotation) / r;
        out[k] = (h1 + h3 * c) * acc1 + (h3 * c + h2) * acc2 - h3 * s * w2 * w2 - a * s;
        regressors[0][k] = (h1 + h3 * c) * rotation / r;
    }
    let beta = robust_fit(t, &out, &regressors, seg_start, seg_end);
    for (k, o) in out.iter_mut().enumerate() {
        *o -= (0..PARAMETER_REGRESSORS)
            .map(|j| beta[j] * regressors[j][k])
            .sum::<f64>();
    }
    out
}

/// Regressors of E on the parameter file's errors (see [`external_torque`]).
const PARAMETER_REGRESSORS: usize = 1;
/// The share of E's robust spread the parameter errors' fit must remove to be kept.
const MIN_SPREAD_REDUCTION: f64 = 0.2;

/// The parameter errors' coefficients in `e`, fitted robustly (Huber, then Tukey's
/// biweight, by iteratively reweighted least squares) on every fifth sample away from the
/// segments' ends, each series less its running median: a push is an outlier there, and the
/// tilt estimate's slow errors are left to the baseline.
fn robust_fit(
    t: &[f64],
    e: &[f64],
    regressors: &[Vec<f64>; PARAMETER_REGRESSORS],
    seg_start: &[usize],
    seg_end: &[usize],
) -> [f64; PARAMETER_REGRESSORS] {
    let n = e.len();
    if n < 100 {
        return [0.0; PARAMETER_REGRESSORS];
    }
    let dt = (t[n - 1] - t[0]) / (n - 1) as f64;
    let edge = (EDGE_S / dt.max(1e-9)).round() as usize;
    let high_pass = |v: &[f64]| -> Vec<f64> {
        let base = baseline(v, dt);
        v.iter().zip(base).map(|(a, b)| a - b).collect()
    };
    let y = high_pass(e);
    let x: Vec<Vec<f64>> = regressors.iter().map(|r| high_pass(r)).collect();
    let rows: Vec<usize> = (0..n)
        .step_by(5)
        .filter(|&k| k >= seg_start[k] + edge && k + edge < seg_end[k])
        .collect();
    if rows.len() < 50 {
        return [0.0; PARAMETER_REGRESSORS];
    }
    // Scaled so that the normal equations are well conditioned.
    let scale: Vec<f64> = x
        .iter()
        .map(|xj| {
            (rows.iter().map(|&k| xj[k] * xj[k]).sum::<f64>() / rows.len() as f64)
                .sqrt()
                .max(1e-12)
        })
        .collect();
    type M = nalgebra::SMatrix<f64, PARAMETER_REGRESSORS, PARAMETER_REGRESSORS>;
    type V = nalgebra::SVector<f64, PARAMETER_REGRESSORS>;
    let row = |k: usize| V::from_fn(|j, _| x[j][k] / scale[j]);
    let mut b = V::zeros();
    let mut weights = vec![1.0; rows.len()];
    for iteration in 0..12 {
        let mut m = M::identity() * 1e-9;
        let mut rhs = V::zeros();
        for (&k, w) in rows.iter().zip(&weights) {
            let xk = row(k);
            m += *w * xk * xk.transpose();
            rhs += *w * y[k] * xk;
        }
        let Some(inv) = m.try_inverse() else {
            return [0.0; PARAMETER_REGRESSORS];
        };
        b = inv * rhs;
        let resid: Vec<f64> = rows.iter().map(|&k| y[k] - row(k).dot(&b)).collect();
        let mut abs: Vec<f64> = resid.iter().map(|r| r.abs()).collect();
        let mid = abs.len() / 2;
        let sigma = (1.4826 * *abs.select_nth_unstable_by(mid, f64::total_cmp).1).max(1e-12);
        for (w, r) in weights.iter_mut().zip(&resid) {
            let u = r.abs() / sigma;
            *w = if iteration < 6 {
                // Huber, at 1.345 σ.
                if u <= 1.345 { 1.0 } else { 1.345 / u }
            } else {
                // Tukey's biweight, at 4.685 σ.
                let z = u / 4.685;
                if z < 1.0 { (1.0 - z * z).powi(2) } else { 0.0 }
            };
        }
    }
    let beta: [f64; PARAMETER_REGRESSORS] = std::array::from_fn(|j| b[j] / scale[j]);
    // Kept only when it is a physical height error (within 0.3 m) and removes a clear part
    // of E's spread: on a log whose file is right it only fits the smoothing's own error.
    let spread = |r: &mut Vec<f64>| {
        let mid = r.len() / 2;
        1.4826 * *r.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let before = spread(&mut rows.iter().map(|&k| y[k].abs()).collect());
    let after = spread(
        &mut rows
            .iter()
            .map(|&k| {
                (y[k]
                    - (0..PARAMETER_REGRESSORS)
                        .map(|j| beta[j] * x[j][k])
                        .sum::<f64>())
                .abs()
            })
            .collect(),
    );
    if beta[0].abs() <= 0.3 && after < (1.0 - MIN_SPREAD_REDUCTION) * before {
        beta
    } else {
        [0.0; PARAMETER_REGRESSORS]
    }
}

/// y ≈ a + b·(t − c) + q·(t − c)² by least squares: (value a, slope b, second derivative 2q).
pub(crate) fn quadratic_fit(ts: &[f64], ys: &[f64], c: f64) -> (f64, f64, f64) {
    // In units of the half-span, so that the normal equations are well conditioned.
    let h = ts
        .iter()
        .map(|t| (t - c).abs())
        .fold(0.0f64, f64::max)
        .max(1e-12);
    let mut s = [0.0f64; 5];
    let mut r = [0.0f64; 3];
    for (t, y) in ts.iter().zip(ys) {
        let d = (t - c) / h;
        let mut p = 1.0;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += p;
            if k < 3 {
                r[k] += p * y;
            }
            p *= d;
        }
    }
    let m = nalgebra::Matrix3::new(s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4]);
    match m.try_inverse() {
        Some(inv) => {
            let x = inv * nalgebra::Vector3::new(r[0], r[1], r[2]);
            (x[0], x[1] / h, 2.0 * x[2] / (h * h))
        }
        None => (ys.iter().sum::<f64>() / ys.len().max(1) as f64, 0.0, 0.0),
    }
}

/// The smallest spread [`find`] assumes, as a share of the robot's gravity torque m2·g·L: on
/// a noise-free log the median deviation is nearly zero, and the smoothing's own error at a
/// torque step would count as a push.
pub const MIN_SIGMA_OF_GRAVITY_TORQUE: f64 = 0.002;

/// The disturbances in the series `e` (sampled at `t`, period `dt`) of a robot whose gravity
/// torque m2·g·L is `gravity_torque`: the runs described in the module's doc.
pub fn find(
    t: &[f64],
    e: &[f64],
    dt: f64,
    gravity_torque: f64,
    seg_start: &[usize],
    seg_end: &[usize],
) -> Vec<(usize, usize)> {
    if e.len() < 10 {
        return vec![];
    }
    let base = baseline(e, dt);
    // Near a segment's ends the tilt estimate has only one side to go on (its filter's time
    // constant), and E with it: nothing is looked for there.
    let edge = (EDGE_S / dt).round() as usize;
    let dev: Vec<f64> = (0..e.len())
        .map(|k| {
            if k < seg_start[k] + edge || k + edge >= seg_end[k] {
                0.0
            } else {
                e[k] - base[k]
            }
        })
        .collect();
    let mut abs: Vec<f64> = dev.iter().filter(|v| **v != 0.0).map(|v| v.abs()).collect();
    if abs.is_empty() {
        return vec![];
    }
    abs.sort_by(f64::total_cmp);
    let sigma = (1.4826 * abs[abs.len() / 2])
        .max(MIN_SIGMA_OF_GRAVITY_TORQUE * gravity_torque.abs())
        .max(1e-9);
    let (hi, lo) = (THRESHOLD_SIGMAS * sigma, 0.5 * THRESHOLD_SIGMAS * sigma);
    let above = |k: usize, level: f64| dev[k].abs() > level;
    let mut runs: Vec<(usize, usize)> = vec![];
    let mut k = 0;
    while k < e.len() {
        if !above(k, hi) {
            k += 1;
            continue;
        }
        let (mut a, mut b) = (k, k + 1);
        while a > 0 && above(a - 1, lo) {
            a -= 1;
        }
        while b < e.len() && above(b, lo) {
            b += 1;
        }
        match runs.last_mut() {
            Some(last) if t[a] - t[last.1 - 1] < MERGE_S => last.1 = b,
            _ => runs.push((a, b)),
        }
        k = b;
    }
    let min = (MIN_DURATION_S / dt).round() as usize;
    runs.retain(|(a, b)| b - a >= min.max(1));
    // A push's rise and fall sit under the threshold: its windows reach further.
    let pad = (PAD_S / dt).round() as usize;
    for r in &mut runs {
        r.0 = r.0.saturating_sub(pad);
        r.1 = (r.1 + pad).min(e.len());
    }
    runs
}

/// Half-width of the running median that [`find`] takes off E, s: the tilt estimate's slow
/// errors move E (by about 55 N·m per radian on the thesis's robot), a push lasts well under
/// this.
pub const BASELINE_HALF_WIDTH_S: f64 = 1.0;

/// The running median of `e` over ±[`BASELINE_HALF_WIDTH_S`], evaluated every 50 ms and
/// interpolated between.
fn baseline(e: &[f64], dt: f64) -> Vec<f64> {
    let n = e.len();
    let half = ((BASELINE_HALF_WIDTH_S / dt).round() as usize).max(1);
    let every = ((0.05 / dt).round() as usize).max(1);
    let knots: Vec<usize> = (0..n)
        .step_by(every)
        .chain(std::iter::once(n - 1))
        .collect();
    let mut window = Vec::with_capacity(2 * half + 1);
    let values: Vec<f64> = knots
        .iter()
        .map(|&k| {
            window.clear();
            window.extend_from_slice(&e[k.saturating_sub(half)..(k + half + 1).min(n)]);
            let mid = window.len() / 2;
            *window.select_nth_unstable_by(mid, f64::total_cmp).1
        })
        .collect();
    let mut out = vec![0.0; n];
    for w in 0..knots.len() - 1 {
        let (a, b) = (knots[w], knots[w + 1]);
        for (k, o) in out.iter_mut().enumerate().take(b + 1).skip(a) {
            let f = if b > a {
                (k - a) as f64 / (b - a) as f64
            } else {
                0.0
            };
            *o = values[w] + f * (values[w + 1] - values[w]);
        }
    }
    out
}

/// The report's entries for `runs` of series `e`: sizes over E's running median.
pub fn describe(t: &[f64], e: &[f64], dt: f64, runs: &[(usize, usize)]) -> Vec<Disturbance> {
    if e.is_empty() {
        return vec![];
    }
    let base = baseline(e, dt);
    runs.iter()
        .map(|&(a, b)| {
            let part: Vec<f64> = (a..b).map(|k| e[k] - base[k]).collect();
            let peak = part
                .iter()
                .copied()
                .max_by(|x, y| x.abs().total_cmp(&y.abs()))
                .unwrap_or(0.0);
            Disturbance {
                start_s: t[a],
                duration_s: (b - a) as f64 * dt,
                peak_torque_nm: peak,
                mean_torque_nm: part.iter().sum::<f64>() / part.len() as f64,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_is_found_and_noise_is_not() {
        let dt = 1e-3;
        let t: Vec<f64> = (0..10_000).map(|k| k as f64 * dt).collect();
        let mut rng = twip_model::rng::Rng::new(3);
        let mut e: Vec<f64> = t.iter().map(|_| 0.3 + 0.05 * rng.gaussian()).collect();
        assert!(
            find(&t, &e, dt, 13.7, &vec![0; t.len()], &vec![t.len(); t.len()]).is_empty(),
            "noise alone"
        );
        for (k, v) in e.iter_mut().enumerate().skip(4000).take(150) {
            *v += 2.0 * (std::f64::consts::PI * (k - 4000) as f64 / 150.0).sin();
        }
        let runs = find(&t, &e, dt, 13.7, &vec![0; t.len()], &vec![t.len(); t.len()]);
        assert_eq!(runs.len(), 1, "{runs:?}");
        let d = &describe(&t, &e, dt, &runs)[0];
        // Widened by PAD_S on either side.
        assert!((d.start_s - (4.0 - PAD_S)).abs() < 0.02, "{d:?}");
        assert!((d.duration_s - (0.15 + 2.0 * PAD_S)).abs() < 0.04, "{d:?}");
        assert!((d.peak_torque_nm - 2.0).abs() < 0.2, "{d:?}");
    }

    #[test]
    fn quadratic_fit_is_exact_on_a_parabola() {
        let ts: Vec<f64> = (0..41).map(|k| k as f64 * 1e-3).collect();
        let ys: Vec<f64> = ts.iter().map(|t| 1.0 + 2.0 * t + 3.0 * t * t).collect();
        let (a, b, c) = quadratic_fit(&ts, &ys, 0.02);
        let t0 = 0.02;
        assert!((a - (1.0 + 2.0 * t0 + 3.0 * t0 * t0)).abs() < 1e-9);
        assert!((b - (2.0 + 6.0 * t0)).abs() < 1e-6);
        assert!((c - 6.0).abs() < 1e-3);
    }
}
