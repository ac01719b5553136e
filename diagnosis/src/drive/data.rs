//! The drive log as the diagnosis reads it: evenly sampled position and command, the
//! encoder's noise floor.

use super::*;

/// A drive log prepared for prediction.
pub(crate) struct Data {
    pub(crate) dt: f64,
    /// How the log's time base was read (None: as it is).
    pub(crate) time_base: Option<crate::usable::TimeBase>,
    pub(crate) u: Vec<f64>,
    pub(crate) q: Vec<f64>,
    /// Model-free (position, velocity, acceleration) at each sample.
    pub(crate) x0: Vec<[f64; 3]>,
    pub(crate) noise: f64,
    pub(crate) u_max: f64,
    /// The speed the axis stays within 95 % of the time (local fits).
    pub(crate) v_typ: f64,
}

impl Data {
    pub(crate) fn new(log: &DriveLog) -> Result<Data, DiagnoseError> {
        // Stamps on the period's grid and short runs of missing rows filled, as for a
        // balancing log: a real logger's stamps jitter and it loses a row now and then.
        let (log, time_base) = crate::usable::regular_drive(log);
        let log = &*log;
        let n = log.len();
        if n < 2 * INIT_HALF_WIDTH + 10 {
            return Err(DiagnoseError::TooShort(format!(
                "only {n} usable rows: a drive log needs many more"
            )));
        }
        let mut steps: Vec<f64> = log.t.windows(2).map(|w| w[1] - w[0]).collect();
        steps.sort_by(f64::total_cmp);
        let dt = steps[steps.len() / 2];
        // Evenly sampled: every step within a quarter of the usual one. A longer step is a
        // gap (rows dropped, or the logger paused), a shorter one a change of rate.
        let line = |k: usize| log.line.get(k).copied().unwrap_or(k + 2);
        if let Some(k) = log
            .t
            .windows(2)
            .position(|w| ((w[1] - w[0]) / dt - 1.0).abs() > 0.25)
        {
            let (a, b) = (line(k), line(k + 1));
            let dropped: Vec<String> = log
                .dropped
                .iter()
                .filter(|x| x.line > a && x.line < b)
                .take(3)
                .map(|x| x.to_string())
                .collect();
            return Err(DiagnoseError::TimeBase(format!(
                "the log's time step is not even: {:.6} s from line {a} to line {b}, where most are {dt:.6} s{} (the drive diagnosis needs one contiguous log: stamps a few tenths of a period off and runs of up to {} missing rows are read on the period's grid, a longer gap is not; cut the log there, or fill the gap)",
                log.t[k + 1] - log.t[k],
                if dropped.is_empty() {
                    String::new()
                } else {
                    format!("; dropped between them: {}", dropped.join("; "))
                },
                crate::usable::MAX_FILLED_RUN
            )));
        }
        if dt > DRIVE_MAX_DT_S {
            return Err(DiagnoseError::TooSlow(format!(
                "the log is sampled every {:.1} ms; the drive diagnosis needs {:.0} Hz or more (each window's initial state comes from a fit of ±{INIT_HALF_WIDTH} samples, and its horizon and spacing are counted in samples too; on the EMPS log decimated to 200 Hz the viscous friction came out twice the benchmark's)",
                dt * 1e3,
                1.0 / DRIVE_MAX_DT_S
            )));
        }
        let q = log.position.clone();
        // Local quadratic fits: q ≈ a + b·s + c·s², s in samples.
        let h = INIT_HALF_WIDTH;
        let mut x0 = vec![[f64::NAN; 3]; n];
        let (s2, s4) = {
            let s: Vec<f64> = (-(h as i64)..=h as i64).map(|s| s as f64).collect();
            (
                s.iter().map(|v| v * v).sum::<f64>(),
                s.iter().map(|v| v.powi(4)).sum::<f64>(),
            )
        };
        let m = (2 * h + 1) as f64;
        let mut spreads = vec![];
        for (k, x) in x0.iter_mut().enumerate().take(n - h).skip(h) {
            let (mut y0, mut y1, mut y2) = (0.0, 0.0, 0.0);
            for j in 0..=2 * h {
                let s = j as f64 - h as f64;
                let y = q[k + j - h] - q[k];
                y0 += y;
                y1 += s * y;
                y2 += s * s * y;
            }
            // Symmetric design: b from Σs·y; a and c from the even moments.
            let b = y1 / s2;
            let c = (m * y2 - s2 * y0) / (m * s4 - s2 * s2);
            let a = (y0 - c * s2) / m;
            *x = [q[k] + a, b / dt, 2.0 * c / (dt * dt)];
            if k % 10 == 0 {
                let rss: f64 = (0..=2 * h)
                    .map(|j| {
                        let s = j as f64 - h as f64;
                        let y = q[k + j - h] - q[k];
                        (y - a - b * s - c * s * s).powi(2)
                    })
                    .sum();
                spreads.push((rss / (m - 3.0)).sqrt());
            }
        }
        // Noise, model-free: the median over the log of the local quadratic fits' residual
        // spread (±20 samples, three parameters). It sees white noise and an encoder's
        // quantisation alike (LSB/√12 on a moving axis); differences of the samples do not:
        // a quantised encoder's third differences read twice its LSB/√12.
        // And at least the quantisation's LSB/√12 when the axis stands still at times
        // (repeated values show the LSB, and a still axis's fits leave nothing).
        spreads.sort_by(f64::total_cmp);
        let still = q.windows(2).filter(|w| w[1] == w[0]).count();
        let lsb = if still * 100 >= n {
            q.windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .filter(|d| *d > 0.0)
                .fold(f64::INFINITY, f64::min)
        } else {
            f64::INFINITY
        };
        let noise = spreads
            .get(spreads.len() / 2)
            .copied()
            .unwrap_or(0.0)
            .max(if lsb.is_finite() {
                lsb / 12f64.sqrt()
            } else {
                0.0
            })
            .max(1e-12);
        let u_max = log.voltage.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if u_max < 1e-9 {
            return Err(DiagnoseError::NothingToIdentify(
                "the command is 0 throughout: nothing drives the axis, so nothing can be identified".into(),
            ));
        }
        let v_typ = {
            let mut v: Vec<f64> = x0
                .iter()
                .map(|x| x[1].abs())
                .filter(|v| v.is_finite())
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() * 95 / 100).copied().unwrap_or(0.0)
        };
        Ok(Data {
            dt,
            time_base,
            v_typ,
            u: log.voltage.clone(),
            q,
            x0,
            noise,
            u_max,
        })
    }
}
