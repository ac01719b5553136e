//! Multiple-shooting prediction of a run log by the nominal model plus candidate effects.
//!
//! The robot is open-loop unstable (pole near +5/s), so a free-run simulation of a whole log
//! diverges whatever the model. Instead the model predicts a short horizon from many starts:
//! at each start the state is re-initialised from the measurements (local regressions over
//! ±10 ms, model-free), the logged voltages drive the model for `horizon` steps, and the
//! predicted measurements are compared with the logged ones.

use twip_model::Params;
use twip_model::runlog::RunLog;

/// Half-width of the local regressions that initialise each window, samples.
pub const INIT_HALF_WIDTH: usize = 40;

pub use crate::gear::BACKLASH_ROTOR_INERTIA;

/// A log prepared for prediction.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub dt: f64,
    pub t: Vec<f64>,
    pub v: Vec<f64>,
    /// Measurements [θ2, θ2', θ1 − θ2] per sample.
    pub y: Vec<[f64; 3]>,
    /// Index of the first sample of the contiguous segment each sample belongs to.
    pub seg_start: Vec<usize>,
    /// One past the last sample of that segment.
    pub seg_end: Vec<usize>,
    /// Initial-state estimates [θ1, θ1', θ2, θ2'] (θ2' is the raw gyro).
    pub x0: Vec<[f64; 4]>,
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
    /// The backlash observer's estimates, per effect parameters (see [`crate::gear`]).
    pub(crate) gap_tracks: crate::gear::TrackCache,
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

/// Time constant of the complementary filter that estimates θ2 for the initial states, s:
/// the gyro's integral above 1/(2π·τ), the accelerometer's tilt below, so the accelerometer's
/// own wheel-acceleration error (zero-mean) is filtered out. Model-free.
pub const TILT_FILTER_S: f64 = 0.5;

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
        let v: Vec<f64> = log.rows.iter().map(|r| r.voltage).collect();
        // θ2 estimate: complementary filter, run forward and backward (zero phase).
        let alpha = TILT_FILTER_S / (TILT_FILTER_S + dt);
        let mut fwd = vec![0.0; n];
        for k in 0..n {
            fwd[k] = if k == seg_start[k] {
                y[k][0]
            } else {
                alpha * (fwd[k - 1] + 0.5 * (y[k][1] + y[k - 1][1]) * dt) + (1.0 - alpha) * y[k][0]
            };
        }
        let mut bwd = vec![0.0; n];
        for k in (0..n).rev() {
            bwd[k] = if k + 1 == seg_end[k] {
                y[k][0]
            } else {
                alpha * (bwd[k + 1] - 0.5 * (y[k][1] + y[k + 1][1]) * dt) + (1.0 - alpha) * y[k][0]
            };
        }
        let theta2: Vec<f64> = fwd.iter().zip(&bwd).map(|(a, b)| 0.5 * (a + b)).collect();
        let phi1: Vec<f64> = log
            .rows
            .iter()
            .zip(&theta2)
            .map(|(r, th)| r.encoder_angle + th)
            .collect();
        let mut x0 = vec![[0.0; 4]; n];
        for k in 0..n {
            let lo = k.saturating_sub(INIT_HALF_WIDTH).max(seg_start[k]);
            let hi = (k + INIT_HALF_WIDTH + 1).min(seg_end[k]);
            let (p1, w1) = local_fit(&t[lo..hi], &phi1[lo..hi], t[k]);
            x0[k] = [p1, w1, theta2[k], y[k][1]];
        }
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
        Prepared {
            dt,
            t,
            v,
            y,
            seg_start,
            seg_end,
            x0,
            std,
            raw_std,
            noise,
            v_max,
            sensors: params.sensors.clone(),
            gravity: params.body.gravity_m_s2,
            wheel_radius: params.body.wheel_radius_m,
            gap_tracks: crate::gear::TrackCache::default(),
        }
    }

    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

/// Parameters of the candidate effects in the predictor's own (simplified) forms. Zero (gain:
/// one) means absent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectParams {
    /// Damping on θ1' − θ2' from the motors' back-EMF, N·m·s/rad.
    pub back_emf: f64,
    /// Extra viscous friction on θ1' − θ2', N·m·s/rad.
    pub viscous: f64,
    /// Coulomb friction, N·m (smoothed sign).
    pub coulomb: f64,
    /// Deadzone half-width, V.
    pub deadzone: f64,
    /// Input delay, s.
    pub delay: f64,
    /// Actuator lag time constant, s.
    pub lag: f64,
    /// Gyro bias, rad/s.
    pub gyro_bias: f64,
    /// Centre-of-mass offset, rad.
    pub tilt_offset: f64,
    /// Actual over assumed supply.
    pub voltage_gain: f64,
    /// Backlash, rad (total play between the motor rotor and the wheel). The predictor's
    /// form ([`crate::gear`]): a rotor of [`BACKLASH_ROTOR_INERTIA`] that moves freely inside
    /// the gap and drives the wheel through a spring–damper contact at either end.
    pub backlash: f64,
    /// The gear contact's stiffness, N·m/rad (with a gap only).
    pub backlash_stiffness: f64,
    /// The gear contact's damping ratio, against the rotor's reflected inertia in series
    /// with the bodies' (with a gap only).
    pub backlash_damping_ratio: f64,
}

impl Default for EffectParams {
    fn default() -> Self {
        EffectParams {
            back_emf: 0.0,
            viscous: 0.0,
            coulomb: 0.0,
            deadzone: 0.0,
            delay: 0.0,
            lag: 0.0,
            gyro_bias: 0.0,
            tilt_offset: 0.0,
            voltage_gain: 1.0,
            backlash: 0.0,
            backlash_stiffness: crate::gear::STIFFNESS_START,
            backlash_damping_ratio: crate::gear::DAMPING_RATIO_START,
        }
    }
}

/// The nominal model as the thesis designed it: rigid bodies, bearing loss b, τ = count·Kt/R·V
/// (the motor conversion the thesis's software inverts), no back-EMF.
#[derive(Debug, Clone, Copy)]
pub struct Nominal {
    pub(crate) h1: f64,
    pub(crate) h2: f64,
    pub(crate) h3: f64,
    a: f64,
    b: f64,
    pub(crate) drive: f64,
}

impl Nominal {
    pub fn new(p: &Params) -> Self {
        Nominal {
            h1: p.h1(),
            h2: p.h2(),
            h3: p.h3(),
            a: p.a(),
            b: p.body.bearing_damping_nms,
            drive: p.motor.count as f64 * p.motor.torque_constant_nm_a / p.motor.resistance_ohm,
        }
    }
}

/// Squared prediction errors per signal, and their count.
#[derive(Debug, Clone, Copy, Default)]
pub struct ErrorSums {
    pub sq: [f64; 3],
    pub n: usize,
}

impl ErrorSums {
    pub fn add(&mut self, o: &ErrorSums) {
        for (a, b) in self.sq.iter_mut().zip(o.sq) {
            *a += b;
        }
        self.n += o.n;
    }

    /// NRMSE per signal (RMS error over the signal's standard deviation).
    pub fn nrmse(&self, std: &[f64; 3]) -> [f64; 3] {
        let n = self.n.max(1) as f64;
        [0, 1, 2].map(|i| (self.sq[i] / n).sqrt() / std[i])
    }

    /// The mean of the three NRMSEs.
    pub fn total(&self, std: &[f64; 3]) -> f64 {
        self.nrmse(std).iter().sum::<f64>() / 3.0
    }
}

fn dz(v: f64, w: f64) -> f64 {
    if v.abs() <= w {
        0.0
    } else {
        v - w * v.signum()
    }
}

/// sin and cos: a Taylor series for the small tilts of a balancing robot (error below
/// 1e-13 for |x| < 0.3 rad), the library's otherwise. The predictor's hottest call.
fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() >= 0.3 {
        return x.sin_cos();
    }
    let x2 = x * x;
    let s = x
        * (1.0
            - x2 / 6.0
                * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0)))));
    let c = 1.0
        - x2 / 2.0
            * (1.0
                - x2 / 12.0
                    * (1.0
                        - x2 / 30.0 * (1.0 - x2 / 56.0 * (1.0 - x2 / 90.0 * (1.0 - x2 / 132.0)))));
    (s, c)
}

/// atan2(y, x) for x > 0 and |y/x| < 0.3 by its series (error below 1e-12), the library's
/// otherwise: the accelerometer's tilt, y along the body, is such a case.
fn atan2(y: f64, x: f64) -> f64 {
    if x <= 0.0 || y.abs() >= 0.3 * x {
        return y.atan2(x);
    }
    let z = y / x;
    let z2 = z * z;
    let mut t = 0.0;
    for k in (0..12).rev() {
        t = 1.0 / (2 * k + 1) as f64 - z2 * t;
    }
    z * t
}

/// The logged voltage through the candidate input path: delay (interpolated between
/// samples, held before the segment's start), deadzone, supply gain, then the first-order
/// lag, which runs sequentially from a warm-up start.
pub(crate) struct InputChain<'a> {
    v: &'a [f64],
    seg0: usize,
    delay_steps: f64,
    gain: f64,
    deadzone: f64,
    /// Lag filter coefficient per sample (None: no lag).
    alpha: Option<f64>,
    filtered: f64,
}

impl<'a> InputChain<'a> {
    /// The chain of the segment holding sample `i`, run up to `i` from far enough back that
    /// the lag has settled (5 time constants, no further back than the segment): the next
    /// call of [`Self::next`] is for `i`.
    pub(crate) fn warmed_to(d: &'a Prepared, e: &EffectParams, i: usize) -> Self {
        let seg0 = d.seg_start[i];
        let warm = if e.lag > 0.0 {
            (5.0 * e.lag / d.dt).ceil() as usize
        } else {
            0
        };
        let k0 = i - warm.min(i - seg0);
        let mut chain = Self::at(d, e, seg0, k0);
        for k in k0..i {
            chain.next(k);
        }
        chain
    }

    /// The chain of the segment starting at `seg0`, started at sample `k0`.
    pub(crate) fn at(d: &'a Prepared, e: &EffectParams, seg0: usize, k0: usize) -> Self {
        let mut c = InputChain {
            v: &d.v,
            seg0,
            delay_steps: e.delay / d.dt,
            gain: e.voltage_gain,
            deadzone: e.deadzone,
            alpha: (e.lag > 0.0).then(|| 1.0 - (-d.dt / e.lag).exp()),
            filtered: 0.0,
        };
        c.filtered = c.shaped(k0);
        c
    }

    /// Delayed and shaped voltage at sample `k` (before the lag).
    fn shaped(&self, k: usize) -> f64 {
        let k = (k as f64 - self.delay_steps).max(self.seg0 as f64);
        let k0 = k.floor() as usize;
        let f = k - k0 as f64;
        let last = self.v.len() - 1;
        let a = self.v[k0.min(last)];
        let v = if f == 0.0 {
            a
        } else {
            a + f * (self.v[(k0 + 1).min(last)] - a)
        };
        self.gain * dz(v, self.deadzone)
    }

    /// The input applied from sample `k` to `k + 1`; called for consecutive `k`.
    pub(crate) fn next(&mut self, k: usize) -> f64 {
        let u = self.shaped(k);
        match self.alpha {
            Some(a) => {
                self.filtered += a * (u - self.filtered);
                self.filtered
            }
            None => u,
        }
    }
}

/// The two bodies' dynamics for a torque τ on the wheel (−τ on the body), with a gap's rotor
/// inertia `j` split off the nominal mass matrix (which lumps it: the rotor turns with
/// θ1 − θ2, so the bodies alone have M − j·[[1, −1], [−1, 1]]).
pub(crate) struct Bodies<'a> {
    m: &'a Nominal,
    h1: f64,
    h2: f64,
    j: f64,
    tilt_offset: f64,
    /// The mass terms at the last tilt asked for (a step asks for the same state up to four
    /// times; sin_cos dominated the predictor's time): (tilt, sin, H3·cos + j, det).
    last: std::cell::Cell<(f64, f64, f64, f64)>,
}

impl<'a> Bodies<'a> {
    pub(crate) fn new(m: &'a Nominal, j: f64, tilt_offset: f64) -> Self {
        Bodies {
            m,
            h1: m.h1 - j,
            h2: m.h2 - j,
            j,
            tilt_offset,
            last: std::cell::Cell::new((f64::NAN, 0.0, 0.0, 0.0)),
        }
    }

    fn mass(&self, tilt: f64) -> (f64, f64, f64) {
        let (t, s, h3c, det) = self.last.get();
        if t == tilt {
            return (s, h3c, det);
        }
        let (s, c) = sin_cos(tilt + self.tilt_offset);
        let h3c = self.m.h3 * c + self.j;
        let det = self.h1 * self.h2 - h3c * h3c;
        self.last.set((tilt, s, h3c, det));
        (s, h3c, det)
    }

    /// (θ1'', θ2'') in state `x` ([θ1, θ1', θ2, θ2', …]) for wheel torque `tau`.
    pub(crate) fn acc(&self, x: &[f64], tau: f64) -> (f64, f64) {
        let (s, h3c, det) = self.mass(x[2]);
        let r1 = tau + self.m.h3 * s * x[3] * x[3];
        let r2 = -tau + self.m.a * s;
        (
            (self.h2 * r1 - h3c * r2) / det,
            (-h3c * r1 + self.h1 * r2) / det,
        )
    }

    /// The wheel's bearing, friction and (without a gap) back-EMF torque at θ1' − θ2' = `w`.
    pub(crate) fn losses(e: &EffectParams, m: &Nominal, w: f64, back_emf: f64) -> f64 {
        let coulomb = if e.coulomb > 0.0 {
            e.coulomb * (w / 0.02).tanh()
        } else {
            0.0
        };
        -(m.b + e.viscous + back_emf) * w - coulomb
    }

    /// The predicted measurements [tilt, tilt rate, encoder] in state `x` with accelerations
    /// (a1, a2). The log's tilt is the accelerometer's: gravity plus the sensor point's own
    /// acceleration (the wheel's r·θ1'' above all), so that reading is predicted.
    pub(crate) fn measure(
        &self,
        d: &Prepared,
        e: &EffectParams,
        x: &[f64],
        a: (f64, f64),
    ) -> [f64; 3] {
        let sc = if self.tilt_offset == 0.0 {
            let (s, h3c, _) = self.mass(x[2]);
            (s, (h3c - self.j) / self.m.h3)
        } else {
            sin_cos(x[2])
        };
        let f = twip_model::sensors::specific_force_g_at(
            &d.sensors,
            d.gravity,
            d.wheel_radius,
            a.0,
            sc,
            x[3],
            a.1,
        );
        [atan2(f.0, f.1), x[3] + e.gyro_bias, x[0] - x[2]]
    }
}

/// Adds the residuals of measurement `y` against `pred` to `sums` (and to `resid`).
pub(crate) fn record(
    sums: &mut ErrorSums,
    resid: &mut Option<&mut Vec<[f64; 3]>>,
    y: [f64; 3],
    pred: [f64; 3],
) {
    let r = [y[0] - pred[0], y[1] - pred[1], y[2] - pred[2]];
    for (sq, rj) in sums.sq.iter_mut().zip(r) {
        *sq += rj * rj;
    }
    sums.n += 1;
    if let Some(buf) = resid.as_deref_mut() {
        buf.push(r);
    }
}

/// One past the last step of the window from sample `i` (its horizon, or its segment's end).
pub(crate) fn window_end(d: &Prepared, i: usize, horizon: usize) -> usize {
    (i + horizon).min(d.seg_end[i] - 1)
}

/// Predicts one window from sample `i` over `horizon` steps; returns its error sums and the
/// residuals at each step (into `resid` if given).
pub fn predict_window(
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    i: usize,
    horizon: usize,
    mut resid: Option<&mut Vec<[f64; 3]>>,
) -> ErrorSums {
    if e.backlash > 0.0 {
        return crate::gear::predict_window(d, m, e, i, horizon, resid);
    }
    let dt = d.dt;
    let end = window_end(d, i, horizon);
    let mut input = InputChain::warmed_to(d, e, i);
    let x0 = d.x0[i];
    let mut x = [x0[0], x0[1], x0[2], x0[3] - e.gyro_bias];
    let body = Bodies::new(m, 0.0, e.tilt_offset);
    let mut sums = ErrorSums::default();
    for k in i..end {
        let u = input.next(k);
        let tau_of = |x: &[f64; 4]| m.drive * u + Bodies::losses(e, m, x[1] - x[3], e.back_emf);
        // Midpoint (RK2) step.
        let (q1, q2) = body.acc(&x, tau_of(&x));
        let xm = [
            x[0] + 0.5 * dt * x[1],
            x[1] + 0.5 * dt * q1,
            x[2] + 0.5 * dt * x[3],
            x[3] + 0.5 * dt * q2,
        ];
        let (m1, m2) = body.acc(&xm, tau_of(&xm));
        x = [
            x[0] + dt * xm[1],
            x[1] + dt * m1,
            x[2] + dt * xm[3],
            x[3] + dt * m2,
        ];
        let pred = body.measure(d, e, &x, body.acc(&x, tau_of(&x)));
        record(&mut sums, &mut resid, d.y[k + 1], pred);
        if !x.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    sums
}

/// Window starts inside [from, to) every `stride` samples, each with a full horizon inside
/// its segment and past the initialisation margin.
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
            i >= d.seg_start[i] + INIT_HALF_WIDTH && i + horizon < d.seg_end[i] && i + horizon <= to
        })
        .collect()
}

/// Error sums over a set of windows (split over two threads: this machine's cores).
pub fn predict_windows(
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    starts: &[usize],
    horizon: usize,
) -> ErrorSums {
    crate::gear::prefetch(d, m, e, starts);
    let run = |part: &[usize]| {
        let mut s = ErrorSums::default();
        for &i in part {
            s.add(&predict_window(d, m, e, i, horizon, None));
        }
        s
    };
    if starts.len() < 64 {
        return run(starts);
    }
    let (a, b) = starts.split_at(starts.len() / 2);
    let (mut sa, sb) = std::thread::scope(|sc| {
        let h = sc.spawn(|| run(b));
        let sa = run(a);
        (sa, h.join().expect("prediction thread"))
    });
    sa.add(&sb);
    sa
}

/// Sensitivity of the predicted measurements to the initial state, from the model linearised
/// at upright: S_j = C·Ad^j for every step j of the horizon. Used to take the part of each
/// window's error that a better initial state would remove out of the fit's cost (variable
/// projection with a prior): noisy initial states of an unstable model otherwise bias the fit
/// towards anything that slows the growth of their errors (extra damping, lag, delay). The
/// sensitivity follows the candidate's damping (back-EMF changes the open-loop poles a lot);
/// the other effects act on the input path or the sensors and leave it as it is.
#[derive(Debug, Clone)]
pub struct InitProjection {
    params: Params,
    dt: f64,
    horizon: usize,
    w: [f64; 3],
    x0_std: [f64; 4],
    /// The matrices for the nominal damping.
    nominal: Sensitivity,
}

#[derive(Debug, Clone)]
struct Sensitivity {
    s: Vec<nalgebra::SMatrix<f64, 3, 4>>,
    /// (Σ Sᵀ W S + P)⁻¹.
    m_inv: nalgebra::Matrix4<f64>,
}

impl InitProjection {
    /// `w`: weight of each signal's squared error; `x0_std`: 1σ of the initial-state
    /// estimates [θ1, θ1', θ2, θ2'] (the prior).
    pub fn new(
        params: &Params,
        d: &Prepared,
        horizon: usize,
        w: [f64; 3],
        x0_std: [f64; 4],
    ) -> Self {
        let mut p = InitProjection {
            params: params.clone(),
            dt: d.dt,
            horizon,
            w,
            x0_std,
            nominal: Sensitivity {
                s: vec![],
                m_inv: nalgebra::Matrix4::zeros(),
            },
        };
        p.nominal = p.sensitivity(0.0);
        p
    }

    /// The matrices for `extra_damping` on θ1' − θ2' over the nominal bearing loss.
    fn sensitivity(&self, extra_damping: f64) -> Sensitivity {
        use nalgebra::{Matrix4, SMatrix};
        use twip_model::dynamics::PlantModel;
        use twip_model::linear::LinearModel;
        let mut plant = PlantModel::design(&self.params);
        plant.bearing_damping += extra_damping;
        let lin = LinearModel::upright(&plant);
        let dm = lin.discretize(self.dt);
        let b = &self.params.body;
        let (r, h, g) = (
            b.wheel_radius_m,
            self.params.sensors.accel_mount_height_m,
            b.gravity_m_s2,
        );
        // tilt reading ≈ θ2 − (r·θ1'' + h·θ2'')/g; the accelerations are rows 1 and 3 of A.
        let mut c = SMatrix::<f64, 3, 4>::zeros();
        for j in 0..4 {
            c[(0, j)] = -(r * lin.a[(1, j)] + h * lin.a[(3, j)]) / g;
        }
        c[(0, 2)] += 1.0;
        c[(1, 3)] = 1.0;
        c[(2, 0)] = 1.0;
        c[(2, 2)] = -1.0;
        let w = self.w;
        let wm = SMatrix::<f64, 3, 3>::from_diagonal(&nalgebra::Vector3::new(w[0], w[1], w[2]));
        let mut s = Vec::with_capacity(self.horizon);
        let mut ak = Matrix4::<f64>::identity();
        let mut gram = Matrix4::<f64>::zeros();
        for _ in 0..self.horizon {
            ak = dm.ad * ak;
            let sj = c * ak;
            gram += sj.transpose() * wm * sj;
            s.push(sj);
        }
        let prior =
            Matrix4::from_diagonal(&nalgebra::Vector4::from(self.x0_std.map(|v| 1.0 / (v * v))));
        let m_inv = (gram + prior).try_inverse().unwrap_or_else(Matrix4::zeros);
        Sensitivity { s, m_inv }
    }

    /// Predicts window `i` into `buf` and corrects its residuals in place for the best
    /// initial state; returns the window's projected cost (weighted squared error after the
    /// correction, with the prior's share taken off).
    fn predict_corrected(
        &self,
        sens: &Sensitivity,
        d: &Prepared,
        m: &Nominal,
        e: &EffectParams,
        i: usize,
        buf: &mut Vec<[f64; 3]>,
    ) -> f64 {
        buf.clear();
        predict_window(d, m, e, i, sens.s.len(), Some(buf));
        let mut b = nalgebra::Vector4::<f64>::zeros();
        let mut c = 0.0;
        for (j, r) in buf.iter().enumerate() {
            let wr = nalgebra::Vector3::new(self.w[0] * r[0], self.w[1] * r[1], self.w[2] * r[2]);
            b += sens.s[j].transpose() * wr;
            c += r[0] * wr[0] + r[1] * wr[1] + r[2] * wr[2];
        }
        let dx = sens.m_inv * b;
        for (j, r) in buf.iter_mut().enumerate() {
            let fit = sens.s[j] * dx;
            for k in 0..3 {
                r[k] -= fit[k];
            }
        }
        (c - b.dot(&dx)).max(0.0)
    }

    /// The projected cost of one window and its corrected residuals' squares per signal
    /// (unweighted).
    fn window_cost(
        &self,
        sens: &Sensitivity,
        d: &Prepared,
        m: &Nominal,
        e: &EffectParams,
        i: usize,
        buf: &mut Vec<[f64; 3]>,
    ) -> (f64, ErrorSums) {
        let cost = self.predict_corrected(sens, d, m, e, i, buf);
        let mut sums = ErrorSums::default();
        for r in buf.iter() {
            for (sq, rk) in sums.sq.iter_mut().zip(r) {
                *sq += rk * rk;
            }
        }
        sums.n = buf.len();
        (cost, sums)
    }

    fn sens_for(&self, e: &EffectParams) -> std::borrow::Cow<'_, Sensitivity> {
        let extra = e.back_emf + e.viscous;
        if extra == 0.0 {
            std::borrow::Cow::Borrowed(&self.nominal)
        } else {
            std::borrow::Cow::Owned(self.sensitivity(extra))
        }
    }

    /// Mean projected cost over windows (two threads), and the corrected error sums.
    pub fn cost_and_sums(
        &self,
        d: &Prepared,
        m: &Nominal,
        e: &EffectParams,
        starts: &[usize],
    ) -> (f64, ErrorSums) {
        crate::gear::prefetch(d, m, e, starts);
        let sens = self.sens_for(e);
        let run = |part: &[usize]| {
            let mut buf = Vec::with_capacity(self.horizon);
            part.iter()
                .fold((0.0, ErrorSums::default()), |(c, mut s), &i| {
                    let (ci, si) = self.window_cost(&sens, d, m, e, i, &mut buf);
                    s.add(&si);
                    (c + ci, s)
                })
        };
        let ((ca, mut sa), (cb, sb)) = if starts.len() < 64 {
            (run(starts), (0.0, ErrorSums::default()))
        } else {
            let (a, b) = starts.split_at(starts.len() / 2);
            std::thread::scope(|sc| {
                let h = sc.spawn(|| run(b));
                (run(a), h.join().expect("projection thread"))
            })
        };
        sa.add(&sb);
        ((ca + cb) / sa.n.max(1) as f64, sa)
    }

    /// The residuals of window `i` after the best correction of its initial state.
    pub fn corrected_residuals(
        &self,
        d: &Prepared,
        m: &Nominal,
        e: &EffectParams,
        i: usize,
        out: &mut Vec<[f64; 3]>,
    ) {
        self.predict_corrected(&self.sens_for(e), d, m, e, i, out);
    }

    /// Projected cost of each window (the weighted squared error after the initial-state
    /// correction, summed over the window).
    pub fn window_costs(
        &self,
        d: &Prepared,
        m: &Nominal,
        e: &EffectParams,
        starts: &[usize],
    ) -> Vec<f64> {
        crate::gear::prefetch(d, m, e, starts);
        let sens = self.sens_for(e);
        let mut buf = Vec::with_capacity(self.horizon);
        starts
            .iter()
            .map(|&i| self.window_cost(&sens, d, m, e, i, &mut buf).0)
            .collect()
    }

    /// Mean projected cost over windows.
    pub fn cost(&self, d: &Prepared, m: &Nominal, e: &EffectParams, starts: &[usize]) -> f64 {
        self.cost_and_sums(d, m, e, starts).0
    }
}

#[cfg(test)]
mod tests {
    use twip_model::runlog::{LogRow, RunLog};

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
    fn series_sin_cos_and_atan2_match_the_library() {
        for k in -400..=400 {
            let x = k as f64 * 1e-3;
            let (s, c) = super::sin_cos(x);
            assert!(
                (s - x.sin()).abs() < 1e-13 && (c - x.cos()).abs() < 1e-13,
                "{x}"
            );
            for fy in [0.5, 1.0, 1.3] {
                let y = x * fy;
                assert!(
                    (super::atan2(y, fy) - y.atan2(fy)).abs() < 1e-12,
                    "{y} {fy}"
                );
            }
        }
        assert_eq!(super::atan2(1.0, -1.0), 1.0f64.atan2(-1.0));
    }
}
