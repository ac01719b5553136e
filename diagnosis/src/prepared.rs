//! A run log prepared for prediction: time base, contiguous segments, measurements,
//! model-free initial-state estimates at every sample, each signal's spread and noise. Built
//! once and never changed: every later stage reads it.

use crate::effects::EffectParams;
use twip_model::Params;
use twip_model::runlog::RunLog;

/// Half-width of the local regressions that initialise each window, s: 40 samples at the
/// 1 kHz the diagnosis was built on.
pub const INIT_HALF_WIDTH_S: f64 = 0.04;

/// The same in samples at step `dt`: [`INIT_HALF_WIDTH_S`], at least 8 samples (a local
/// quadratic fit of a signal printed with two decimals needs that many to average its steps)
/// and at most 40 (a faster log's fits stay as many samples wide, shorter in time).
pub fn init_half_width(dt: f64) -> usize {
    if !(dt.is_finite() && dt > 0.0) {
        return 40;
    }
    ((INIT_HALF_WIDTH_S / dt).round() as usize).clamp(8, 40)
}

/// A log prepared for prediction.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub dt: f64,
    /// The initial-state fits' half-width at this log's rate, samples
    /// ([`init_half_width`]).
    pub half_width: usize,
    /// Rows whose command was beyond the supply, clipped in [`Prepared::v`].
    pub clipped_rows: usize,
    pub t: Vec<f64>,
    pub v: Vec<f64>,
    /// Measurements [θ2, θ2', θ1 − θ2] per sample.
    pub y: Vec<[f64; 3]>,
    /// Index of the first sample of the contiguous segment each sample belongs to.
    pub seg_start: Vec<usize>,
    /// One past the last sample of that segment.
    pub seg_end: Vec<usize>,
    /// Initial-state estimates [θ1, θ1', θ2, θ2'] (θ2' is the raw gyro); see
    /// [`Prepared::x0_for`].
    pub x0: Vec<[f64; 4]>,
    /// The same from the accelerometer and the encoder alone (the gyro's reading zeroed),
    /// and the change of `x0` per metre of accelerometer height: for [`Prepared::x0_for`].
    x0_accel: Vec<[f64; 4]>,
    x0_height: Vec<[f64; 4]>,
    /// Standard deviation of each measured signal, for NRMSE (at least 1e-9).
    pub std: [f64; 3],
    /// The same, unclamped (0 for a constant signal).
    pub raw_std: [f64; 3],
    /// Measurement noise of each signal (1σ), model-free: the robust (median) spread of the
    /// second difference inside segments over √6 (white noise e gives
    /// `var(e[k+1] − 2e[k] + e[k−1]) = 6σ²`; a smooth signal adds only its second
    /// derivative·dt², nothing at 1 kHz), and at least the quantisation noise LSB/√12 and
    /// 1e-6 of `std`.
    pub noise: [f64; 3],
    /// Largest |voltage| seen (saturation regime).
    pub v_max: f64,
    /// Sensor geometry for the accelerometer's measurement model.
    pub sensors: twip_model::params::SensorParams,
    pub gravity: f64,
    pub wheel_radius: f64,
    /// The external generalised force at each sample, N·m (see [`crate::disturbance`]).
    pub external_torque: Vec<f64>,
    /// The disturbances found: [start, end) sample ranges.
    pub disturbances: Vec<(usize, usize)>,
    /// Disturbed samples before each sample (prefix sums, one longer than the log): a window
    /// is clear of disturbances when the count does not change over its span.
    disturbed_before: Vec<u32>,
}

fn local_fit(ts: &[f64], ys: &[f64], c: f64) -> (f64, f64) {
    // y ≈ a + b·(t − c) by least squares.
    let n = ts.len() as f64;
    let (mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0);
    for (t, y) in ts.iter().zip(ys) {
        let d = t - c;
        st += d;
        sy += y;
        stt += d * d;
        sty += d * y;
    }
    let den = n * stt - st * st;
    if den.abs() < 1e-18 {
        return (sy / n, 0.0);
    }
    let b = (n * sty - st * sy) / den;
    let a = (sy - b * st) / n;
    (a, b)
}

/// Half-width of the local fits that give the sensor point's acceleration for the tilt
/// estimate, samples.
const ACCEL_CORRECTION_HALF_WIDTH: usize = 90;

/// The accelerometer's tilt reading with the sensor point's acceleration (the axle's r·θ1''
/// and the body's h·θ2'') taken out: what it would read at rest, to first order.
fn accel_tilt_at_rest(
    t: &[f64],
    y: &[[f64; 3]],
    seg_start: &[usize],
    seg_end: &[usize],
    params: &Params,
) -> Vec<f64> {
    let (r, h, g) = (
        params.body.wheel_radius_m,
        params.sensors.accel_mount_height_m,
        params.body.gravity_m_s2,
    );
    let enc: Vec<f64> = y.iter().map(|v| v[2]).collect();
    let rate: Vec<f64> = y.iter().map(|v| v[1]).collect();
    (0..t.len())
        .map(|k| {
            let lo = k
                .saturating_sub(ACCEL_CORRECTION_HALF_WIDTH)
                .max(seg_start[k]);
            let hi = (k + ACCEL_CORRECTION_HALF_WIDTH + 1).min(seg_end[k]);
            if hi - lo < 5 {
                return y[k][0];
            }
            let rel_acc = crate::disturbance::quadratic_fit(&t[lo..hi], &enc[lo..hi], t[k]).2;
            let tilt_acc = crate::disturbance::quadratic_fit(&t[lo..hi], &rate[lo..hi], t[k]).1;
            y[k][0] + (r * (rel_acc + tilt_acc) + h * tilt_acc) / g
        })
        .collect()
}

/// Time constant of the complementary filter that estimates θ2 for the initial states, s:
/// the gyro's integral above 1/(2π·τ), the accelerometer's tilt below, so the accelerometer's
/// own wheel-acceleration error (zero-mean) is filtered out. Model-free.
pub const TILT_FILTER_S: f64 = 0.5;

/// Model-free initial-state estimates [θ1, θ1', θ2, θ2'] at every sample of measurements `y`
/// (θ2' is the raw gyro).
fn initial_states(
    t: &[f64],
    y: &[[f64; 3]],
    seg_start: &[usize],
    seg_end: &[usize],
    dt: f64,
    params: &Params,
) -> Vec<[f64; 4]> {
    let n = t.len();
    // The accelerometer's tilt reading less what the sensor point's own acceleration adds
    // (kinematics, no model): a robot that drives accelerates for seconds, and its
    // reading is then off by r·θ1''/g (0.025 rad at 4 rad/s² on the thesis's robot),
    // which the complementary filter below would keep. θ1'' = (θ1 − θ2)'' + θ2'' from
    // local quadratic fits of the encoder and the gyro (their noise is filtered away).
    let reference = accel_tilt_at_rest(t, y, seg_start, seg_end, params);
    // θ2 estimate: complementary filter, run forward and backward (zero phase).
    let alpha = TILT_FILTER_S / (TILT_FILTER_S + dt);
    let mut fwd = vec![0.0; n];
    for k in 0..n {
        fwd[k] = if k == seg_start[k] {
            reference[k]
        } else {
            alpha * (fwd[k - 1] + 0.5 * (y[k][1] + y[k - 1][1]) * dt) + (1.0 - alpha) * reference[k]
        };
    }
    let mut bwd = vec![0.0; n];
    for k in (0..n).rev() {
        bwd[k] = if k + 1 == seg_end[k] {
            reference[k]
        } else {
            alpha * (bwd[k + 1] - 0.5 * (y[k][1] + y[k + 1][1]) * dt) + (1.0 - alpha) * reference[k]
        };
    }
    let theta2: Vec<f64> = fwd.iter().zip(&bwd).map(|(a, b)| 0.5 * (a + b)).collect();
    let phi1: Vec<f64> = y.iter().zip(&theta2).map(|(r, th)| r[2] + th).collect();
    let mut x0 = vec![[0.0; 4]; n];
    let half = init_half_width(dt);
    for k in 0..n {
        let lo = k.saturating_sub(half).max(seg_start[k]);
        let hi = (k + half + 1).min(seg_end[k]);
        let (p1, w1) = local_fit(&t[lo..hi], &phi1[lo..hi], t[k]);
        x0[k] = [p1, w1, theta2[k], y[k][1]];
    }
    x0
}

impl Prepared {
    pub fn new(log: &RunLog, params: &Params) -> Prepared {
        let n = log.rows.len();
        let t: Vec<f64> = log.rows.iter().map(|r| r.t).collect();
        let mut diffs: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        diffs.sort_by(f64::total_cmp);
        let dt = diffs.get(diffs.len() / 2).copied().unwrap_or(1e-3);
        // Segments: a time step over 1.5 dt (dropped rows) breaks the log.
        let mut seg_start = vec![0; n];
        let mut start = 0;
        for k in 1..n {
            if t[k] - t[k - 1] > 1.5 * dt {
                start = k;
            }
            seg_start[k] = start;
        }
        let mut seg_end = vec![n; n];
        let mut end = n;
        for k in (0..n).rev() {
            seg_end[k] = end;
            if k > 0 && seg_start[k] == k {
                end = k;
            }
        }
        let y: Vec<[f64; 3]> = log
            .rows
            .iter()
            .map(|r| [r.tilt, r.tilt_rate, r.encoder_angle])
            .collect();
        // Clipped at the supply, as the motor driver clips it: the row's battery where the log
        // has one, else the parameter file's.
        let supply = params.motor.supply_voltage_v;
        let mut clipped_rows = 0;
        let v: Vec<f64> = log
            .rows
            .iter()
            .map(|r| {
                let limit = r.battery_voltage.filter(|b| *b > 0.0).unwrap_or(supply);
                if r.voltage.abs() > limit {
                    clipped_rows += 1;
                }
                r.voltage.clamp(-limit, limit)
            })
            .collect();
        // The parts of x0 a gyro scale and an accelerometer height change (x0 is linear in
        // the gyro's reading and, through the reference, in the height): x0 less its gyro part,
        // and the gyro part's change per metre of height. The three are independent: each on
        // its own thread (they were a twentieth of a 60 s log's diagnosis, on one core).
        let no_gyro: Vec<[f64; 3]> = y.iter().map(|v| [v[0], 0.0, v[2]]).collect();
        let mut higher = params.clone();
        higher.sensors.accel_mount_height_m += 1.0;
        let states =
            |y: &[[f64; 3]], p: &Params| initial_states(&t, y, &seg_start, &seg_end, dt, p);
        let (x0, x0_accel, x0_higher) = std::thread::scope(|sc| {
            let accel = sc.spawn(|| states(&no_gyro, params));
            let higher = sc.spawn(|| states(&y, &higher));
            let x0 = states(&y, params);
            let join = |h: std::thread::ScopedJoinHandle<'_, Vec<[f64; 4]>>| {
                h.join().expect("initial-state thread")
            };
            (x0, join(accel), join(higher))
        });
        let x0_height: Vec<[f64; 4]> = x0_higher
            .iter()
            .zip(&x0)
            .map(|(a, b)| [0, 1, 2, 3].map(|j| a[j] - b[j]))
            .collect();
        let mut raw_std = [0.0; 3];
        for (i, s) in raw_std.iter_mut().enumerate() {
            let mean = y.iter().map(|r| r[i]).sum::<f64>() / n.max(1) as f64;
            *s = (y.iter().map(|r| (r[i] - mean).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt();
        }
        let std = raw_std.map(|s| s.max(1e-9));
        let mut noise = [0.0; 3];
        for (i, sn) in noise.iter_mut().enumerate() {
            // Robust to the signal's own sparse steps (torque steps move the accelerometer's
            // reading at once): the median absolute second difference, 1.4826·MAD being σ
            // for Gaussian noise.
            let mut d2: Vec<f64> = (1..n.saturating_sub(1))
                .filter(|&k| seg_start[k] < k && k + 1 < seg_end[k])
                .map(|k| (y[k + 1][i] - 2.0 * y[k][i] + y[k - 1][i]).abs())
                .collect();
            d2.sort_by(f64::total_cmp);
            let mad = d2.get(d2.len() / 2).copied().unwrap_or(0.0);
            // A quantised signal (the encoder) has mostly zero second differences: its noise
            // is at least the quantisation's, LSB/√12. The LSB: the median of the smallest
            // tenth of the steps, when the signal steps at least 50 times (one jump of a stuck
            // sensor is no quantisation).
            let mut steps: Vec<f64> = y
                .windows(2)
                .map(|w| (w[1][i] - w[0][i]).abs())
                .filter(|v| *v > 1e-12)
                .collect();
            steps.sort_by(f64::total_cmp);
            let quantisation = if steps.len() >= 50 {
                steps[steps.len() / 20] / 12f64.sqrt()
            } else {
                0.0
            };
            *sn = (1.4826 * mad / 6f64.sqrt())
                .max(quantisation)
                .max(1e-6 * std[i]);
        }
        let v_max = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let rate: Vec<f64> = y.iter().map(|r| r[1]).collect();
        let tilt: Vec<f64> = y.iter().map(|r| r[0]).collect();
        let theta2: Vec<f64> = x0.iter().map(|x| x[2]).collect();
        let external_torque = crate::disturbance::external_torque(
            params, &t, &tilt, &theta2, &rate, &seg_start, &seg_end,
        );
        let disturbances =
            crate::disturbance::find(&t, &external_torque, dt, params.a(), &seg_start, &seg_end);
        let mut disturbed_before = vec![0u32; n + 1];
        {
            let mut mark = vec![false; n];
            for &(a, b) in &disturbances {
                mark[a..b].iter_mut().for_each(|m| *m = true);
            }
            for k in 0..n {
                disturbed_before[k + 1] = disturbed_before[k] + mark[k] as u32;
            }
        }
        Prepared {
            clipped_rows,
            half_width: init_half_width(dt),
            dt,
            t,
            v,
            y,
            seg_start,
            seg_end,
            x0,
            x0_accel,
            x0_height,
            std,
            raw_std,
            noise,
            v_max,
            sensors: params.sensors.clone(),
            gravity: params.body.gravity_m_s2,
            wheel_radius: params.body.wheel_radius_m,
            external_torque,
            disturbances,
            disturbed_before,
        }
    }

    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// The initial state at sample `i` as the sensors of `e` read it: the gyro's bias and
    /// scale taken out of the rate, and out of the tilt estimate (the complementary filter
    /// integrates the gyro), with the accelerometer's reference at `e`'s height.
    #[inline]
    pub fn x0_for(&self, e: &EffectParams, i: usize) -> [f64; 4] {
        let x = self.x0[i];
        let rate = e.rate_from_gyro(x[3]);
        if e.gyro_scale == 1.0 && e.accel_height_offset == 0.0 {
            return [x[0], x[1], x[2], rate];
        }
        let (a, h) = (self.x0_accel[i], self.x0_height[i]);
        let (inv, dh) = (1.0 / e.gyro_scale, e.accel_height_offset);
        let at = |j: usize| a[j] + inv * (x[j] - a[j] + dh * h[j]);
        [at(0), at(1), at(2), rate]
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// No disturbance touches samples [from, to).
    pub fn undisturbed(&self, from: usize, to: usize) -> bool {
        let to = to.min(self.len());
        from >= to || self.disturbed_before[to] == self.disturbed_before[from]
    }

    /// Forgets the disturbances found: every window counts (to measure what leaving them out
    /// changes).
    pub fn keep_disturbances(&mut self) {
        self.disturbed_before.iter_mut().for_each(|c| *c = 0);
    }
}

/// One past the last step of the window from sample `i` (its horizon, or its segment's end).
pub fn window_end(d: &Prepared, i: usize, horizon: usize) -> usize {
    (i + horizon).min(d.seg_end[i] - 1)
}

/// Window starts inside [from, to) every `stride` samples, each with a full horizon inside
/// its segment and past the initialisation margin, and clear of the disturbances found
/// (with the initial-state regression's reach).
pub fn window_starts(
    d: &Prepared,
    from: usize,
    to: usize,
    stride: usize,
    horizon: usize,
) -> Vec<usize> {
    (from..to.min(d.len()))
        .step_by(stride.max(1))
        .filter(|&i| {
            i >= d.seg_start[i] + d.half_width
                && i + horizon < d.seg_end[i]
                && i + horizon <= to
                && d.undisturbed(i - d.half_width, i + horizon + 1)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use twip_model::runlog::{LogRow, RunLog};

    #[test]
    fn initial_states_for_another_gyro_scale_and_accelerometer_height_are_exact() {
        // x0 is linear in the gyro's reading and in the accelerometer's height: the states
        // x0_for gives for a gyro scale s and a height offset δ must be those of the log read
        // with the right scale and height.
        let rows = |scale: f64| -> RunLog {
            let rows: Vec<LogRow> = (0..6000)
                .map(|k| {
                    let t = k as f64 * 1e-3;
                    LogRow {
                        t,
                        voltage: (t * 5.0).sin(),
                        tilt: 0.03 * (2.0 * t).sin() + 0.01 * (9.0 * t).cos(),
                        tilt_rate: scale * (0.06 * (2.0 * t).cos() - 0.09 * (9.0 * t).sin()),
                        encoder_angle: 0.4 * (0.7 * t).sin(),
                        torque_cmd: None,
                        battery_voltage: None,
                    }
                })
                .collect();
            RunLog {
                rows,
                ..Default::default()
            }
        };
        let p = twip_model::Params::thesis();
        let (s, dh) = (0.88, 0.12);
        let mut right = p.clone();
        right.sensors.accel_mount_height_m += dh;
        let truth = super::Prepared::new(&rows(1.0), &right);
        let scaled = super::Prepared::new(&rows(s), &p);
        let e = crate::effects::EffectParams {
            gyro_scale: s,
            accel_height_offset: dh,
            ..Default::default()
        };
        let mut moved = 0.0f64;
        for k in (0..6000).step_by(7) {
            let (got, want) = (scaled.x0_for(&e, k), truth.x0[k]);
            for j in 0..4 {
                assert!(
                    (got[j] - want[j]).abs() < 1e-9,
                    "{k} {j}: {got:?} vs {want:?}"
                );
                moved = moved.max((scaled.x0[k][j] - want[j]).abs());
            }
        }
        // And the scale and height do move them: the test would see a wrong decomposition.
        assert!(moved > 1e-3, "{moved}");
        let none = crate::effects::EffectParams::default();
        assert_eq!(scaled.x0_for(&none, 100), scaled.x0[100]);
    }

    #[test]
    fn the_noise_floor_is_the_measurement_noise_with_quantisation() {
        let mut rng = twip_model::rng::Rng::new(7);
        let lsb = 2.0 * std::f64::consts::PI / 1000.0;
        let rows: Vec<LogRow> = (0..20_000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let smooth = 0.05 * (3.0 * t).sin();
                LogRow {
                    t,
                    voltage: (t * 5.0).sin(),
                    tilt: smooth + 0.004 * rng.gaussian(),
                    tilt_rate: 0.1 * (2.0 * t).cos() + 0.006 * rng.gaussian(),
                    encoder_angle: (0.5 * (0.7 * t).sin() / lsb).round() * lsb,
                    torque_cmd: None,
                    battery_voltage: None,
                }
            })
            .collect();
        let mut log = RunLog {
            rows,
            dropped: vec![],
            has_torque_cmd: false,
            has_battery_voltage: false,
            ..Default::default()
        };
        let d = super::Prepared::new(&log, &twip_model::Params::thesis());
        for (got, want) in d.noise.iter().zip([0.004, 0.006, lsb / 12f64.sqrt()]) {
            assert!((got / want - 1.0).abs() < 0.05, "noise {got} vs {want}");
        }
        // A stuck encoder that jumps once is no quantisation of 0.3 rad (LSB/√12 = 0.087),
        // nor is the jump noise.
        for (k, r) in log.rows.iter_mut().enumerate() {
            r.encoder_angle = if k < 10_000 { 0.0 } else { 0.3 };
        }
        let d = super::Prepared::new(&log, &twip_model::Params::thesis());
        assert!(d.noise[2] < 1e-6, "{}", d.noise[2]);
    }

    #[test]
    fn the_tilt_estimate_is_not_fooled_by_a_robot_that_accelerates_for_seconds() {
        // Upright throughout, the wheels accelerating at ±4 rad/s² in 1 s phases: the
        // accelerometer's reading is off by r·θ1''/g ≈ 0.025 rad for a whole second, longer
        // than the complementary filter's time constant. The estimate must not follow it.
        let p = twip_model::Params::thesis();
        let (r, g) = (p.body.wheel_radius_m, p.body.gravity_m_s2);
        let lsb = 2.0 * std::f64::consts::PI / 4000.0;
        let (mut angle, mut speed) = (0.0f64, 0.0f64);
        let rows: Vec<LogRow> = (0..8000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let acc = if (t as i64) % 2 == 0 { 4.0 } else { -4.0 };
                let row = LogRow {
                    t,
                    voltage: acc,
                    tilt: (-r * acc).atan2(g),
                    tilt_rate: 0.0,
                    encoder_angle: (angle / lsb).floor() * lsb,
                    torque_cmd: None,
                    battery_voltage: None,
                };
                speed += acc * 1e-3;
                angle += speed * 1e-3;
                row
            })
            .collect();
        let log = RunLog {
            rows,
            dropped: vec![],
            has_torque_cmd: false,
            has_battery_voltage: false,
            ..Default::default()
        };
        let d = super::Prepared::new(&log, &p);
        let worst = (500..7500).map(|k| d.x0[k][2].abs()).fold(0.0, f64::max);
        // Uncorrected, 0.025 rad for most of each phase; what remains is the local fits'
        // smoothing of the steps in acceleration.
        assert!(worst < 0.004, "tilt estimate off by {worst} rad");
        let typical = (500..7500).map(|k| d.x0[k][2].abs()).sum::<f64>() / 7000.0;
        assert!(
            typical < 0.001,
            "tilt estimate off by {typical} rad on average"
        );
    }
}
