//! The heading of a real robot against the turning model: what a driving log's wheels and
//! voltages say about the yaw, before any yaw loop relies on the model. Two checks, each on
//! the log's own columns:
//!
//! - **Kinematics**: the heading integrated from the two wheel speeds over the track
//!   (rolling without slip) against the logged heading, and the track that would match.
//! - **Dynamics**: the model's yaw-rate response to the voltage difference
//!   ([`YawLinear`]: a first-order lag, gain and time constant from the parameter file)
//!   driven by the logged ΔV = V_R − V_L, against the yaw rate of the wheel speeds; and the
//!   gain and time constant fitted on each half of the log and checked on the other, so the
//!   difference between the file's and the robot's is measured on data the fit did not see.
//!
//! Pure: samples in, figures out.

use serde::Serialize;
use twip_model::turning::YawLinear;

/// One row of a driving log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawSample {
    pub t_s: f64,
    /// Left, right motor voltage, V.
    pub voltage_v: [f64; 2],
    /// Left, right wheel speed over the ground, m/s.
    pub wheel_speed_m_s: [f64; 2],
    /// The robot's own heading, rad (wrapped or not).
    pub heading_rad: f64,
}

/// The heading from the wheel speeds against the logged one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadingCheck {
    /// How far the robot turned, rad (logged, unwrapped: end − start).
    pub turned_rad: f64,
    pub rms_error_rad: f64,
    /// At the log's end, rad (integrated − logged).
    pub final_error_rad: f64,
    /// The track with which the integrated heading matches the logged one best, m.
    pub track_fit_m: f64,
}

/// A yaw-rate lag and how well it predicts each half of the log, rad/s RMS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct YawFit {
    pub gain_rad_s_per_v: f64,
    pub time_constant_s: f64,
    /// RMS error of the predicted yaw rate on the first and second half.
    pub rms_rad_s: [f64; 2],
}

/// The turning model against a driving log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct YawComparison {
    pub rows: usize,
    pub heading: HeadingCheck,
    /// The yaw rate's RMS per half (what predicting 0 would miss), rad/s.
    pub rms_yaw_rate_rad_s: [f64; 2],
    /// The parameter file's model.
    pub model: YawFit,
    /// Fitted on the first half (its second-half RMS is held out), and on the second.
    pub fitted: [YawFit; 2],
}

/// Compares `model` (the parameter file's yaw lag) and a wheel track `track_m` with a
/// driving log. Errors say what is wrong with the samples.
pub fn compare_yaw(
    samples: &[YawSample],
    model: YawLinear,
    track_m: f64,
) -> Result<YawComparison, String> {
    if samples.len() < 40 {
        return Err(format!(
            "{} rows: a yaw comparison needs at least 40 (two halves of 20)",
            samples.len()
        ));
    }
    for (i, s) in samples.iter().enumerate() {
        let finite = s.t_s.is_finite()
            && s.heading_rad.is_finite()
            && s.voltage_v
                .iter()
                .chain(&s.wheel_speed_m_s)
                .all(|v| v.is_finite());
        if !finite {
            return Err(format!("row {}: a value is not a number", i + 1));
        }
        if i > 0 && s.t_s <= samples[i - 1].t_s {
            return Err(format!("row {}: time does not increase", i + 1));
        }
    }
    let rate: Vec<f64> = samples
        .iter()
        .map(|s| (s.wheel_speed_m_s[1] - s.wheel_speed_m_s[0]) / track_m)
        .collect();
    let dv: Vec<f64> = samples
        .iter()
        .map(|s| s.voltage_v[1] - s.voltage_v[0])
        .collect();
    let t: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
    let half = samples.len() / 2;
    let halves = [0..half, half..samples.len()];
    let rms = |e: &[f64]| (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    let fit_of = |gain: f64, tau: f64| {
        let y = lag_response(&t, &dv, rate[0], gain, tau);
        let err: Vec<f64> = y.iter().zip(&rate).map(|(a, b)| a - b).collect();
        YawFit {
            gain_rad_s_per_v: gain,
            time_constant_s: tau,
            rms_rad_s: [rms(&err[halves[0].clone()]), rms(&err[halves[1].clone()])],
        }
    };
    let fitted = [0, 1].map(|h| {
        let (gain, tau) = fit_lag(&t, &dv, &rate, halves[h].clone());
        fit_of(gain, tau)
    });
    Ok(YawComparison {
        rows: samples.len(),
        heading: heading_check(samples, &rate, track_m),
        rms_yaw_rate_rad_s: [rms(&rate[halves[0].clone()]), rms(&rate[halves[1].clone()])],
        model: fit_of(model.gain_rad_s_per_v, model.time_constant_s),
        fitted,
    })
}

/// Unwraps a heading (jumps of more than π are wraps).
fn unwrapped(samples: &[YawSample]) -> Vec<f64> {
    let mut out = Vec::with_capacity(samples.len());
    let mut offset = 0.0;
    for (i, s) in samples.iter().enumerate() {
        if i > 0 {
            let step = s.heading_rad - samples[i - 1].heading_rad;
            if step > std::f64::consts::PI {
                offset -= std::f64::consts::TAU;
            } else if step < -std::f64::consts::PI {
                offset += std::f64::consts::TAU;
            }
        }
        out.push(s.heading_rad + offset);
    }
    out
}

fn heading_check(samples: &[YawSample], rate: &[f64], track_m: f64) -> HeadingCheck {
    let logged = unwrapped(samples);
    // Trapezoids: the wheel speeds are rates at the sample instants.
    let mut integrated = vec![logged[0]];
    for k in 1..samples.len() {
        let h = samples[k].t_s - samples[k - 1].t_s;
        integrated.push(integrated[k - 1] + 0.5 * (rate[k] + rate[k - 1]) * h);
    }
    let n = samples.len() as f64;
    let err: Vec<f64> = integrated.iter().zip(&logged).map(|(a, b)| a - b).collect();
    // The integrated turn scales as 1/track: the track whose turn fits the logged one in
    // least squares.
    let (mut num, mut den) = (0.0, 0.0);
    for (a, b) in integrated.iter().zip(&logged) {
        num += (a - logged[0]) * (b - logged[0]);
        den += (a - logged[0]) * (a - logged[0]);
    }
    let scale = if den > 0.0 { num / den } else { f64::NAN };
    HeadingCheck {
        turned_rad: logged[logged.len() - 1] - logged[0],
        rms_error_rad: (err.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        final_error_rad: err[err.len() - 1],
        track_fit_m: track_m / scale,
    }
}

/// The yaw rate of a first-order lag `gain/(τ·s + 1)` driven by `dv` (held over each
/// interval: the voltage is a command, applied until the next), from `y0`.
fn lag_response(t: &[f64], dv: &[f64], y0: f64, gain: f64, tau: f64) -> Vec<f64> {
    let mut y = Vec::with_capacity(t.len());
    y.push(y0);
    for k in 1..t.len() {
        let a = (-(t[k] - t[k - 1]) / tau).exp();
        y.push(a * y[k - 1] + (1.0 - a) * gain * dv[k - 1]);
    }
    y
}

/// The gain and time constant that fit `rate` over `rows` best: for a time constant the
/// response is linear in the gain (solved in closed form, the initial rate's decay kept),
/// and the time constant is searched on a log grid from 5 ms to 5 s, then refined.
fn fit_lag(t: &[f64], dv: &[f64], rate: &[f64], rows: std::ops::Range<usize>) -> (f64, f64) {
    let t = &t[rows.clone()];
    let dv = &dv[rows.clone()];
    let rate = &rate[rows];
    let cost = |tau: f64| {
        let unit = lag_response(t, dv, 0.0, 1.0, tau);
        // The initial rate's own decay, which the gain does not scale.
        let free: Vec<f64> = t
            .iter()
            .map(|tk| rate[0] * (-(tk - t[0]) / tau).exp())
            .collect();
        let (mut num, mut den) = (0.0, 0.0);
        for k in 0..t.len() {
            num += unit[k] * (rate[k] - free[k]);
            den += unit[k] * unit[k];
        }
        let gain = if den > 0.0 { num / den } else { 0.0 };
        let sse: f64 = (0..t.len())
            .map(|k| (free[k] + gain * unit[k] - rate[k]).powi(2))
            .sum();
        (sse, gain)
    };
    let grid: Vec<f64> = (0..=60)
        .map(|i| 0.005 * 1000f64.powf(i as f64 / 60.0))
        .collect();
    let costs: Vec<f64> = grid.iter().map(|tau| cost(*tau).0).collect();
    let best = (0..grid.len())
        .min_by(|a, b| costs[*a].total_cmp(&costs[*b]))
        .expect("a grid");
    // Golden section on the log of τ between the best point's neighbours.
    let (mut lo, mut hi) = (
        grid[best.saturating_sub(1)].ln(),
        grid[(best + 1).min(grid.len() - 1)].ln(),
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if cost(a.exp()).0 < cost(b.exp()).0 {
            hi = b;
        } else {
            lo = a;
        }
    }
    let tau = (0.5 * (lo + hi)).exp();
    (cost(tau).1, tau)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot whose yaw rate is exactly a lag of ΔV, its heading logged from wheel speeds
    /// over a track of 0.15 m.
    fn synthetic(gain: f64, tau: f64, track: f64) -> Vec<YawSample> {
        let dt = 0.01;
        let (mut rate, mut heading) = (0.0, 3.0);
        (0..1000)
            .map(|k| {
                let t = k as f64 * dt;
                // Turns of both signs, the square's sort: a step each 2 s.
                let dv = if (k / 200) % 2 == 0 { 1.5 } else { -0.5 } + 0.3 * (t * 7.0).sin();
                let s = YawSample {
                    t_s: t,
                    voltage_v: [2.0, 2.0 + dv],
                    wheel_speed_m_s: [0.3 - rate * track / 2.0, 0.3 + rate * track / 2.0],
                    // Wrapped, as robots log it.
                    heading_rad: (heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI,
                };
                let a = (-dt / tau).exp();
                let next = a * rate + (1.0 - a) * gain * dv;
                heading += 0.5 * (rate + next) * dt;
                rate = next;
                s
            })
            .collect()
    }

    #[test]
    fn the_true_lag_and_track_are_found_and_a_wrong_model_is_measured_against_them() {
        let log = synthetic(1.8, 0.12, 0.15);
        let wrong = YawLinear {
            gain_rad_s_per_v: 1.2,
            time_constant_s: 0.05,
        };
        let c = compare_yaw(&log, wrong, 0.15).unwrap();
        // The heading integrates back, through the wraps.
        assert!(c.heading.rms_error_rad < 1e-3, "{:?}", c.heading);
        assert!(
            (c.heading.track_fit_m - 0.15).abs() < 1e-3,
            "{:?}",
            c.heading
        );
        assert!(c.heading.turned_rad > 5.0, "{:?}", c.heading);
        for f in &c.fitted {
            assert!((f.gain_rad_s_per_v - 1.8).abs() < 0.01, "{f:?}");
            assert!((f.time_constant_s - 0.12).abs() < 0.005, "{f:?}");
            assert!(f.rms_rad_s.iter().all(|r| *r < 0.01), "{f:?}");
        }
        assert!(
            c.model.rms_rad_s[1] > 0.2,
            "the wrong model misses: {:?}",
            c.model
        );
        // A wrong track shows in the heading and its fit names the right one.
        let c = compare_yaw(&log, wrong, 0.16).unwrap();
        assert!(c.heading.final_error_rad.abs() > 0.05, "{:?}", c.heading);
        assert!(
            (c.heading.track_fit_m - 0.15).abs() < 2e-3,
            "{:?}",
            c.heading
        );
    }

    #[test]
    fn a_log_too_short_or_with_a_bad_row_is_refused_naming_the_row() {
        let mut log = synthetic(1.8, 0.12, 0.15);
        let m = YawLinear {
            gain_rad_s_per_v: 1.0,
            time_constant_s: 0.1,
        };
        assert!(
            compare_yaw(&log[..10], m, 0.15)
                .unwrap_err()
                .contains("10 rows")
        );
        log[7].voltage_v[1] = f64::NAN;
        assert!(compare_yaw(&log, m, 0.15).unwrap_err().starts_with("row 8"));
        log[7].voltage_v[1] = 1.0;
        log[9].t_s = log[8].t_s;
        assert!(
            compare_yaw(&log, m, 0.15)
                .unwrap_err()
                .starts_with("row 10")
        );
    }
}
