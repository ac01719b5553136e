//! Diagnosis of a single-axis drive (a motor with the wheels up, a test bench, a linear axis):
//! `inertia · q'' = gain · u − losses`, with the nominal inertia and gain from a parameter
//! file ([`twip_model::drive::DriveParams`]) and the losses what the log says. The same
//! method as the balancing diagnosis, on one signal, the encoder's position:
//!
//! - **Prediction error, not regression on derivatives.** Each window starts from a
//!   model-free estimate of position and velocity (a local quadratic fit of the encoder
//!   around its start), is predicted open-loop over the horizon from the *measured* command,
//!   and compared with the measured position. The part of each window's error a better
//!   initial state would remove (a constant and the velocity's response) is projected out.
//!   Closed-loop data is the normal case (the EMPS benchmark is position-controlled): the
//!   command depends on past measurement noise, but a prediction driven by the measured
//!   command and scored on later measurements sees that noise only through the command, which
//!   is known exactly, so feedback biases nothing, as long as the logged command is what
//!   reached the amplifier and the measurement noise does not depend on the past (white, or
//!   quantisation). Differentiating the encoder twice, as an inverse-dynamics regression
//!   does, is not needed.
//! - **Held out**: alternating blocks identify and hold out; every effect's gain is judged on
//!   the held-out blocks (Wilcoxon's signed-rank test, 99 %, on each block's log error ratio;
//!   Student's t below 7 blocks), its 95 % interval (sandwich, one cluster per identification
//!   block) must exclude the no-effect value, and its value must be inside its physical
//!   range.
//! - **Fit**: Levenberg–Marquardt on the projected residuals, all accepted effects jointly,
//!   each new candidate started from the best of a small grid (a delay's cost has local
//!   minima).
//! - **Stepwise**: forward rounds, then backward elimination.
//!
//! Pure library code: a log and parameters in, a report out.

use crate::assess::student_t_quantile;
use crate::effects::Class;
use serde::{Deserialize, Serialize};
use twip_model::drive::{DriveParams, Motion};
use twip_model::drivelog::DriveLog;

/// The drive's candidates: unmodelled effects of its library, and the parameter file's
/// inertia and gain that can be off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriveEffect {
    ViscousFriction,
    CoulombFriction,
    /// A breakaway force above the Coulomb level: an axis at rest (or reversing) sticks
    /// until the force beats Coulomb + this, then slides against the Coulomb level alone
    /// (the Stribeck effect: the drop from static to sliding friction, over the Stribeck
    /// velocity below).
    StaticFriction,
    /// The static friction's second parameter, fitted with it, never a candidate alone: the
    /// friction while sliding at speed |v| is Coulomb + excess · exp(−(v / this)²) (0: a
    /// step from breakaway to sliding).
    StribeckVelocity,
    ForceOffset,
    Deadzone,
    InputDelay,
    ActuatorLag,
    /// The parameter file's inertia over its gain is off: × scale. Only their ratio shows
    /// in a log of motion: the inertia, the gain and every friction force scaled together
    /// move the axis alike, so a gain that is off reads as an inertia off by its inverse
    /// (and the losses come out in the file's gain's force units).
    Inertia,
}

/// The candidates of the stepwise selection (each one line of the report).
pub const DRIVE_EFFECTS: [DriveEffect; 8] = [
    DriveEffect::ViscousFriction,
    DriveEffect::CoulombFriction,
    DriveEffect::StaticFriction,
    DriveEffect::ForceOffset,
    DriveEffect::Deadzone,
    DriveEffect::InputDelay,
    DriveEffect::ActuatorLag,
    DriveEffect::Inertia,
];

/// Every parameter of the drive model: the candidates and their companions.
const DRIVE_PARAMETERS: [DriveEffect; 9] = [
    DriveEffect::ViscousFriction,
    DriveEffect::CoulombFriction,
    DriveEffect::StaticFriction,
    DriveEffect::StribeckVelocity,
    DriveEffect::ForceOffset,
    DriveEffect::Deadzone,
    DriveEffect::InputDelay,
    DriveEffect::ActuatorLag,
    DriveEffect::Inertia,
];

impl DriveEffect {
    fn index(self) -> usize {
        DRIVE_PARAMETERS
            .iter()
            .position(|e| *e == self)
            .unwrap_or(0)
    }

    /// The parameters fitted with this candidate and reported on its line.
    pub fn companions(self) -> &'static [DriveEffect] {
        match self {
            DriveEffect::StaticFriction => &[DriveEffect::StribeckVelocity],
            _ => &[],
        }
    }

    /// This candidate and its companions.
    fn with_companions(self) -> impl Iterator<Item = DriveEffect> {
        std::iter::once(self).chain(self.companions().iter().copied())
    }

    pub fn name(self) -> &'static str {
        match self {
            DriveEffect::ViscousFriction => "viscous_friction",
            DriveEffect::CoulombFriction => "coulomb_friction",
            DriveEffect::StaticFriction => "static_friction",
            DriveEffect::StribeckVelocity => "stribeck_velocity",
            DriveEffect::ForceOffset => "force_offset",
            DriveEffect::Deadzone => "deadzone",
            DriveEffect::InputDelay => "input_delay",
            DriveEffect::ActuatorLag => "actuator_lag",
            DriveEffect::Inertia => "inertia",
        }
    }

    pub fn parameter(self) -> &'static str {
        match self {
            DriveEffect::ViscousFriction => "damping",
            DriveEffect::CoulombFriction => "force",
            DriveEffect::StaticFriction => "breakaway_excess",
            DriveEffect::StribeckVelocity => "velocity",
            DriveEffect::ForceOffset => "force",
            DriveEffect::Deadzone => "width",
            DriveEffect::InputDelay => "delay",
            DriveEffect::ActuatorLag => "time_constant",
            DriveEffect::Inertia => "scale",
        }
    }

    pub fn unit(self, m: Motion) -> &'static str {
        let u = m.units();
        match self {
            DriveEffect::ViscousFriction => u.damping,
            DriveEffect::CoulombFriction
            | DriveEffect::StaticFriction
            | DriveEffect::ForceOffset => u.force,
            DriveEffect::StribeckVelocity => u.velocity,
            DriveEffect::Deadzone => "V",
            DriveEffect::InputDelay | DriveEffect::ActuatorLag => "s",
            DriveEffect::Inertia => "",
        }
    }

    pub fn class(self) -> Class {
        match self {
            DriveEffect::Inertia => Class::ParameterFile,
            _ => Class::UnmodelledEffect,
        }
    }

    /// The value that means "no such effect".
    pub fn none(self) -> f64 {
        match self {
            DriveEffect::Inertia => 1.0,
            _ => 0.0,
        }
    }

    /// The physical range searched, for the drive `p` whose commands reach `u_max` volts
    /// and whose speed is within `v_typ` 95 % of the time: forces up to half of what the
    /// largest command makes, a damping up to 50 /s × the inertia (a time constant of
    /// 20 ms), a Stribeck velocity up to a tenth of that speed, a file's value off by up to
    /// ×2.
    fn range(self, p: &DriveParams, u_max: f64, v_typ: f64) -> (f64, f64) {
        let f_max = 0.5 * p.gain.abs() * u_max.max(1e-3);
        match self {
            DriveEffect::ViscousFriction => (0.0, 50.0 * p.inertia),
            DriveEffect::CoulombFriction | DriveEffect::StaticFriction => (0.0, f_max),
            DriveEffect::StribeckVelocity => (0.0, 0.1 * v_typ.max(1e-12)),
            DriveEffect::ForceOffset => (-f_max, f_max),
            DriveEffect::Deadzone => (0.0, 0.5 * u_max.max(1e-3)),
            DriveEffect::InputDelay => (0.0, 0.05),
            DriveEffect::ActuatorLag => (0.0, 0.1),
            DriveEffect::Inertia => (0.5, 2.0),
        }
    }
}

/// Values of every candidate (the no-effect value where absent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveEffects(pub [f64; 9]);

impl Default for DriveEffects {
    fn default() -> Self {
        DriveEffects(DRIVE_PARAMETERS.map(DriveEffect::none))
    }
}

impl DriveEffects {
    pub fn get(&self, e: DriveEffect) -> f64 {
        self.0[e.index()]
    }
    pub fn set(&mut self, e: DriveEffect, v: f64) {
        self.0[e.index()] = v;
    }
}

#[derive(Debug, Clone)]
pub struct DriveOptions {
    /// Prediction horizon, s.
    pub horizon_s: f64,
    /// Length of the alternating identification / held-out blocks, s.
    pub block_s: f64,
    /// Window starts every this many samples.
    pub stride: usize,
    pub max_effects: usize,
}

impl Default for DriveOptions {
    fn default() -> Self {
        DriveOptions {
            horizon_s: 0.25,
            block_s: 1.0,
            stride: 50,
            max_effects: 5,
        }
    }
}

/// The shortest log the drive diagnosis takes, s: six identification and six held-out blocks
/// of the default 1 s (Wilcoxon's test needs 7 held-out blocks to reach 99 %; below, Student's
/// t decides).
pub const DRIVE_MIN_LOG_S: f64 = 12.0;
/// The longest sample period the drive diagnosis takes, s (500 Hz).
pub const DRIVE_MAX_DT_S: f64 = 0.002;
/// Half-width of the local quadratic fits that give each window's initial state, samples.
const INIT_HALF_WIDTH: usize = 20;

/// One candidate's line in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveEffectResult {
    pub name: String,
    pub class: Class,
    pub accepted: bool,
    pub rank: usize,
    pub parameter: String,
    pub unit: String,
    pub value: f64,
    pub ci95: [f64; 2],
    /// Held-out RMS position error removed by adding it (to the effects accepted before it;
    /// for an accepted effect: what the final model loses without it).
    pub heldout_gain: f64,
    pub significant: bool,
    pub at_bound: bool,
    /// Parameters fitted with this one (name, value, unit): static friction's Stribeck
    /// velocity.
    #[serde(default)]
    pub companions: Vec<(String, f64, String)>,
}

/// Identified on one half of the log, predicting the other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HalfCheck {
    /// "first half → second half" or the reverse.
    pub direction: String,
    /// (candidate, value) fitted on the identifying half.
    pub values: Vec<(String, f64)>,
    /// RMS position error on the other half, initial states corrected: nominal, with them.
    pub rms_nominal: f64,
    pub rms_with_effects: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveReport {
    pub rows_used: usize,
    pub rows_dropped: usize,
    /// The first rows the reader dropped: line, column, why.
    #[serde(default)]
    pub dropped: Vec<String>,
    pub dt_s: f64,
    pub horizon_s: f64,
    pub motion: Motion,
    pub position_unit: String,
    pub split: String,
    /// Held-out RMS position error, initial states corrected (the position's unit).
    pub rms_nominal: f64,
    pub rms_after: f64,
    /// The same without the correction (raw k-step error).
    pub rms_nominal_raw: f64,
    pub rms_after_raw: f64,
    /// The noise floor (1σ), model-free: the local fits' residual (measurement noise, and any
    /// motion faster than the fits follow): what a right model leaves at best.
    pub noise_floor: f64,
    pub effects: Vec<DriveEffectResult>,
    pub accepted: Vec<String>,
    /// The parameter file's values the log says are off: (key, file value, log value, 95 %).
    pub parameter_file: Vec<(String, f64, f64, [f64; 2])>,
    pub halves: Vec<HalfCheck>,
    pub verdict: String,
    pub notes: Vec<String>,
}

/// A drive log prepared for prediction.
struct Data {
    dt: f64,
    u: Vec<f64>,
    q: Vec<f64>,
    /// Model-free (position, velocity, acceleration) at each sample.
    x0: Vec<[f64; 3]>,
    noise: f64,
    u_max: f64,
    /// The speed the axis stays within 95 % of the time (local fits).
    v_typ: f64,
}

impl Data {
    fn new(log: &DriveLog) -> Result<Data, String> {
        let n = log.len();
        if n < 2 * INIT_HALF_WIDTH + 10 {
            return Err(format!("only {n} usable rows: a drive log needs many more"));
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
            return Err(format!(
                "the log's time step is not even: {:.6} s from line {a} to line {b}, where most are {dt:.6} s{} (the drive diagnosis needs one contiguous, evenly sampled log: cut it there, or fill the gap)",
                log.t[k + 1] - log.t[k],
                if dropped.is_empty() {
                    String::new()
                } else {
                    format!("; dropped between them: {}", dropped.join("; "))
                }
            ));
        }
        if dt > DRIVE_MAX_DT_S {
            return Err(format!(
                "the log is sampled every {:.1} ms; the drive diagnosis needs {:.0} Hz or more (each window's initial state comes from a fit of ±{INIT_HALF_WIDTH} samples, and its horizon and spacing are counted in samples too; on the EMPS log decimated to 200 Hz the viscous friction came out twice the benchmark's)",
                dt * 1e3,
                1.0 / DRIVE_MAX_DT_S
            ));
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
            return Err("the command is 0 throughout: nothing drives the axis, so nothing can be identified".into());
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
            v_typ,
            u: log.voltage.clone(),
            q,
            x0,
            noise,
            u_max,
        })
    }
}

/// The drive model with effects `e`, predicting windows.
struct Model<'a> {
    d: &'a Data,
    p: &'a DriveParams,
    horizon: usize,
}

/// The position's error over one window: its sum of squares after the initial-state
/// projection, and before it.
#[derive(Debug, Clone, Copy, Default)]
struct WindowError {
    projected: f64,
    raw: f64,
    n: usize,
}

impl Model<'_> {
    /// The command through the input path at sample `k` (delay interpolated, then the
    /// amplifier's limit, the deadzone), before the lag.
    #[inline]
    fn command(&self, e: &DriveEffects, k: usize) -> f64 {
        let delay = e.get(DriveEffect::InputDelay) / self.d.dt;
        let at = k as f64 - delay;
        let u = if delay == 0.0 {
            self.d.u[k.min(self.d.u.len() - 1)]
        } else if at <= 0.0 {
            self.d.u[0]
        } else {
            let j = at.floor() as usize;
            let f = at - j as f64;
            let a = self.d.u[j.min(self.d.u.len() - 1)];
            let b = self.d.u[(j + 1).min(self.d.u.len() - 1)];
            a + f * (b - a)
        };
        let u = match self.p.saturation_v {
            Some(s) => u.clamp(-s, s),
            None => u,
        };
        let dz = e.get(DriveEffect::Deadzone);
        u.signum() * (u.abs() - dz).max(0.0)
    }

    /// Predicts the window from `i` with initial velocity `v0` + `dv`; writes the positions
    /// relative to the initial one into `out` (length `horizon`).
    fn simulate(&self, e: &DriveEffects, i: usize, dv: f64, out: &mut [f64]) {
        let dt = self.d.dt;
        let m = self.p.inertia * e.get(DriveEffect::Inertia);
        let g = self.p.gain;
        let fv = e.get(DriveEffect::ViscousFriction);
        let fc = e.get(DriveEffect::CoulombFriction);
        let breakaway = fc + e.get(DriveEffect::StaticFriction);
        let stribeck = e.get(DriveEffect::StribeckVelocity);
        let off = e.get(DriveEffect::ForceOffset);
        let tau = e.get(DriveEffect::ActuatorLag);
        // The lag runs from a warm-up start, five time constants before the window.
        let alpha = if tau > 0.0 {
            1.0 - (-dt / tau).exp()
        } else {
            1.0
        };
        let mut lagged = 0.0;
        if tau > 0.0 {
            let warm = ((5.0 * tau / dt).ceil() as usize).min(i);
            lagged = self.command(e, i - warm);
            for k in i - warm..i {
                lagged += alpha * (self.command(e, k) - lagged);
            }
        }
        // Over a sample the lag's output moves exponentially from where it is towards the
        // held command; the force that sample is its average over the sample, not its end
        // value (which leads the continuous lag by half a sample: a 30 ms lag then also
        // took a 0.5 ms delay).
        let mean_share = if tau > 0.0 { alpha * tau / dt } else { 0.0 };
        let mut v = self.d.x0[i][1] + dv;
        let mut q = 0.0;
        let axis = Axis {
            m,
            fv,
            fc,
            breakaway,
            stribeck,
        };
        let mut f_prev = None;
        for (k, o) in (i..i + out.len()).zip(out.iter_mut()) {
            let u = self.command(e, k);
            let input = if tau > 0.0 {
                let mean = u + (lagged - u) * mean_share;
                lagged += alpha * (u - lagged);
                mean
            } else {
                u
            };
            let f = g * input - off;
            let (next, dq) = axis.step(v, f_prev.unwrap_or(f), f, dt);
            f_prev = Some(f);
            q += dq;
            v = next;
            *o = q;
        }
    }

    /// The window from `i`: its errors, and (if `resid`) the projected residuals.
    fn window(&self, e: &DriveEffects, i: usize, resid: Option<&mut Vec<f64>>) -> WindowError {
        let h = self.horizon;
        let mut pred = vec![0.0; h];
        let mut moved = vec![0.0; h];
        let dv = 1e-3 * (self.d.x0[i][1].abs() + 1e-3);
        self.simulate(e, i, 0.0, &mut pred);
        self.simulate(e, i, dv, &mut moved);
        let q0 = self.d.x0[i][0];
        // r = prediction − measurement; projected on [1, ∂q/∂v0].
        let mut r = vec![0.0; h];
        let mut s = vec![0.0; h];
        let (mut s11, mut s12, mut s22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for k in 0..h {
            r[k] = q0 + pred[k] - self.d.q[i + 1 + k];
            s[k] = (moved[k] - pred[k]) / dv;
            s11 += 1.0;
            s12 += s[k];
            s22 += s[k] * s[k];
            b1 += r[k];
            b2 += s[k] * r[k];
        }
        let ridge = 1e-12 * (s11 + s22);
        let det = (s11 + ridge) * (s22 + ridge) - s12 * s12;
        let (a, b) = if det.abs() > 1e-300 {
            (
                ((s22 + ridge) * b1 - s12 * b2) / det,
                ((s11 + ridge) * b2 - s12 * b1) / det,
            )
        } else {
            (b1 / s11, 0.0)
        };
        let mut w = WindowError {
            n: h,
            ..Default::default()
        };
        let mut out = resid;
        for k in 0..h {
            let pr = r[k] - a - b * s[k];
            w.projected += pr * pr;
            w.raw += r[k] * r[k];
            if let Some(o) = out.as_deref_mut() {
                o.push(pr);
            }
        }
        w
    }
}

/// The axis's mechanics in one window: its inertia and friction.
#[derive(Debug, Clone, Copy)]
struct Axis {
    /// Inertia (mass), the file's × its scale.
    m: f64,
    /// Viscous damping.
    fv: f64,
    /// Sliding (Coulomb) friction.
    fc: f64,
    /// The force an axis at rest must beat to move (≥ fc).
    breakaway: f64,
    /// How fast the friction falls from the breakaway to fc once sliding (0: at once).
    stribeck: f64,
}

impl Axis {
    /// One sample under the force `f` (gain·command − offset; `f_prev` the sample before):
    /// the velocity after `dt` and the distance moved. Semi-implicit: the viscous term
    /// implicit (stable for any damping); Coulomb friction as a stick–slip: a step in which
    /// the velocity would cross zero is split there, and the axis then sticks while the
    /// force is within the breakaway or moves on the other way, against the sliding
    /// friction, for the rest of the step (without the split, an axis with no friction at
    /// all stopped for a step at every reversal, and a window's sensitivity to its initial
    /// velocity jumped with the step it reversed in).
    ///
    /// At rest the axis breaks away when the force, taken as moving linearly from `f_prev`
    /// to `f` over the step, first exceeds the breakaway: at that fraction of the step, not
    /// at its end; then slides against the friction at its start (the breakaway, with a
    /// Stribeck velocity; fc without). The sliding friction at the step's start velocity
    /// (explicit: the Stribeck drop is over speeds many steps apart). A breakaway decided per whole sample made every window's error a
    /// staircase in the breakaway force (a step each time it passed a sample's force), so
    /// its derivative was zero or infinite and neither the fit nor the interval could use it.
    #[inline]
    fn step(&self, v: f64, f_prev: f64, f: f64, dt: f64) -> (f64, f64) {
        let Axis {
            m,
            fv,
            fc,
            breakaway,
            stribeck,
        } = *self;
        // Beyond 6 Stribeck velocities the drop is complete (e^-36): no exp() on the way.
        let sliding = |v: f64| {
            let x2 = (v / stribeck).powi(2);
            if stribeck > 0.0 && breakaway > fc && x2 < 36.0 {
                fc + (breakaway - fc) * (-x2).exp()
            } else {
                fc
            }
        };
        // At rest from `t0` to the end of the step.
        let from_rest = |t0: f64| -> (f64, f64) {
            let fa = f_prev + (f - f_prev) * t0 / dt;
            let t_break = if fa.abs() > breakaway {
                t0
            } else if f.abs() > breakaway {
                let target = breakaway * f.signum();
                t0 + (dt - t0) * ((target - fa) / (f - fa)).clamp(0.0, 1.0)
            } else {
                return (0.0, 0.0);
            };
            let t = dt - t_break;
            let s = if fa.abs() > breakaway {
                fa.signum()
            } else {
                f.signum()
            };
            let w = t * (f - s * sliding(0.0)) / m / (1.0 + t * fv / m);
            if w * s <= 0.0 {
                return (0.0, 0.0);
            }
            (w, 0.5 * t * w)
        };
        if v == 0.0 {
            return from_rest(0.0);
        }
        let s = v.signum();
        let fs = sliding(v);
        let w = (v + dt * (f - s * fs) / m) / (1.0 + dt * fv / m);
        if w * s >= 0.0 {
            return (w, 0.5 * dt * (v + w));
        }
        // Zero speed within the step, at the time the deceleration there takes.
        let decel = -(f - s * fs - fv * v) / m * s;
        let t0 = if decel > 0.0 {
            (v.abs() / decel).min(dt)
        } else {
            dt
        };
        let (w2, dq2) = from_rest(t0);
        (w2, 0.5 * v * t0 + dq2)
    }
}

/// Window starts of each block: identification blocks first, then held-out ones.
struct Split {
    id_blocks: Vec<Vec<usize>>,
    heldout_blocks: Vec<Vec<usize>>,
    block_len: usize,
}

fn split(d: &Data, o: &DriveOptions, horizon: usize) -> Split {
    let n = d.q.len();
    let block_len = ((o.block_s / d.dt).round() as usize).max(horizon + 1);
    let mut sp = Split {
        id_blocks: vec![],
        heldout_blocks: vec![],
        block_len,
    };
    for (b, start) in (0..n).step_by(block_len).enumerate() {
        let end = (start + block_len).min(n);
        let starts: Vec<usize> = (start..end)
            .step_by(o.stride.max(1))
            .filter(|&i| {
                i >= INIT_HALF_WIDTH
                    && i + INIT_HALF_WIDTH < n
                    && i + horizon < end
                    && d.x0[i][0].is_finite()
            })
            .collect();
        if starts.is_empty() {
            continue;
        }
        if b % 2 == 0 {
            sp.id_blocks.push(starts);
        } else {
            sp.heldout_blocks.push(starts);
        }
    }
    sp
}

/// Held-out RMS error per block and in all (projected), and the raw one in all.
#[derive(Debug, Clone)]
struct Held {
    total: f64,
    raw: f64,
    blocks: Vec<f64>,
}

struct Diagnosis<'a> {
    model: Model<'a>,
    sp: Split,
    floor: f64,
    /// The nominal model's held-out error (set once computed).
    nominal_total: f64,
    /// Candidates tried.
    lib: Vec<DriveEffect>,
}

impl Diagnosis<'_> {
    fn held(&self, e: &DriveEffects, blocks: &[Vec<usize>]) -> Held {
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

    fn residuals(&self, e: &DriveEffects, starts: &[usize], out: &mut Vec<f64>) {
        out.clear();
        for &i in starts {
            self.model.window(e, i, Some(out));
        }
    }

    fn range(&self, k: DriveEffect) -> (f64, f64) {
        k.range(self.model.p, self.model.d.u_max, self.model.d.v_typ)
    }

    /// Levenberg–Marquardt over `kinds` (the others fixed at `start`'s values) on the
    /// windows `starts`; bounded by each effect's range.
    fn fit(&self, kinds: &[DriveEffect], start: &DriveEffects, starts: &[usize]) -> DriveEffects {
        let p = kinds.len();
        let ranges: Vec<(f64, f64)> = kinds.iter().map(|k| self.range(*k)).collect();
        let to_e = |z: &[f64]| {
            let mut e = *start;
            for ((k, (lo, hi)), zi) in kinds.iter().zip(&ranges).zip(z) {
                e.set(*k, lo + zi.clamp(0.0, 1.0) * (hi - lo));
            }
            e
        };
        let mut z: Vec<f64> = kinds
            .iter()
            .zip(&ranges)
            .map(|(k, (lo, hi))| ((start.get(*k) - lo) / (hi - lo)).clamp(0.0, 1.0))
            .collect();
        let mut r = vec![];
        self.residuals(&to_e(&z), starts, &mut r);
        let mut cost: f64 = r.iter().map(|v| v * v).sum();
        let mut lambda = 1e-3;
        let mut jac = vec![vec![]; p];
        for _iter in 0..40 {
            // Forward differences, inward at an upper bound.
            for j in 0..p {
                let h = if z[j] > 1.0 - 1e-4 { -1e-5 } else { 1e-5 };
                let mut zz = z.clone();
                zz[j] += h;
                let mut rj = vec![];
                self.residuals(&to_e(&zz), starts, &mut rj);
                jac[j] = rj.iter().zip(&r).map(|(a, b)| (a - b) / h).collect();
            }
            let mut jtj = nalgebra::DMatrix::<f64>::zeros(p, p);
            let mut jtr = nalgebra::DVector::<f64>::zeros(p);
            for a in 0..p {
                jtr[a] = jac[a].iter().zip(&r).map(|(x, y)| x * y).sum();
                for b in a..p {
                    let v: f64 = jac[a].iter().zip(&jac[b]).map(|(x, y)| x * y).sum();
                    jtj[(a, b)] = v;
                    jtj[(b, a)] = v;
                }
            }
            let mut improved = false;
            for _try in 0..12 {
                let mut m = jtj.clone();
                for a in 0..p {
                    m[(a, a)] += lambda * (jtj[(a, a)] + 1e-12);
                }
                let Some(step) = m.lu().solve(&(-&jtr)) else {
                    lambda *= 10.0;
                    continue;
                };
                let zn: Vec<f64> = z
                    .iter()
                    .zip(step.iter())
                    .map(|(a, s)| (a + s).clamp(0.0, 1.0))
                    .collect();
                let mut rn = vec![];
                self.residuals(&to_e(&zn), starts, &mut rn);
                let cn: f64 = rn.iter().map(|v| v * v).sum();
                if cn < cost {
                    let rel = (cost - cn) / cost.max(1e-300);
                    z = zn;
                    r = rn;
                    cost = cn;
                    lambda = (lambda * 0.3).max(1e-9);
                    improved = rel > 1e-10;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        to_e(&z)
    }

    fn id_starts(&self) -> Vec<usize> {
        self.sp.id_blocks.iter().flatten().copied().collect()
    }

    /// Candidate `c` fitted on top of `kinds` at `base`: its grid's best start, then jointly.
    fn fit_candidate(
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
    fn significant(&self, cur: &Held, new: &Held) -> bool {
        self.significant_at(cur, new, 0.99)
    }

    fn significant_at(&self, cur: &Held, new: &Held, level: f64) -> bool {
        let test = crate::assess::blocks_improve(&cur.blocks, &new.blocks, level);
        // Material: 2 % of what is left above the noise, and 1 % of the nominal model's gap
        // (on truth logs of an exact drive with Coulomb friction, an inertia 0.2 % off and a
        // viscous friction of 0.5 % of the drive's force passed the test of consistency
        // by fitting what remains of the friction's form).
        let gap = (self.nominal_total - self.floor).max(0.0);
        test && cur.total - new.total
            > (0.02 * (cur.total - self.floor))
                .max(0.01 * gap)
                .max(1e-300)
    }

    /// 95 % interval of `k` at `e` (the others of `kinds` fitted with it): sandwich on the
    /// identification residuals, one cluster per identification block.
    fn confidence(&self, k: DriveEffect, kinds: &[DriveEffect], e: &DriveEffects) -> [f64; 2] {
        self.confidence_on(k, kinds, e, &self.sp.id_blocks)
    }

    /// The same on the windows of `blocks` (one cluster each).
    fn confidence_on(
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
        let p = all.len();
        let ranges: Vec<(f64, f64)> = all.iter().map(|a| self.range(*a)).collect();
        let mut r0 = vec![];
        let starts: Vec<usize> = blocks.iter().flatten().copied().collect();
        self.residuals(e, &starts, &mut r0);
        let mut jac = vec![];
        for (a, (lo, hi)) in all.iter().zip(&ranges) {
            let h = 1e-5 * (hi - lo);
            let mut ea = *e;
            let v = e.get(*a);
            let h = if v + h > *hi { -h } else { h };
            ea.set(*a, v + h);
            let mut ra = vec![];
            self.residuals(&ea, &starts, &mut ra);
            jac.push(
                ra.iter()
                    .zip(&r0)
                    .map(|(x, y)| (x - y) / h)
                    .collect::<Vec<_>>(),
            );
        }
        let mut jtj = nalgebra::DMatrix::<f64>::zeros(p, p);
        for a in 0..p {
            for b in 0..p {
                jtj[(a, b)] = jac[a].iter().zip(&jac[b]).map(|(x, y)| x * y).sum();
            }
        }
        // Within the physical range: where the data do not bound a value (a lag at 0 has no
        // slope), the interval is the whole range.
        let (lo, hi) = self.range(k);
        let Some(inv) = jtj.try_inverse() else {
            return [lo, hi];
        };
        let mut meat = nalgebra::DMatrix::<f64>::zeros(p, p);
        let h = self.model.horizon;
        let mut at = 0;
        let nb = blocks.len();
        for b in blocks {
            let len = b.len() * h;
            let g = nalgebra::DVector::from_iterator(
                p,
                (0..p).map(|a| {
                    jac[a][at..at + len]
                        .iter()
                        .zip(&r0[at..at + len])
                        .map(|(x, y)| x * y)
                        .sum::<f64>()
                }),
            );
            meat += &g * g.transpose();
            at += len;
        }
        let cov = &inv * meat * &inv * (nb as f64 / (nb as f64 - 1.0).max(1.0));
        let ia = all.iter().position(|a| *a == k).unwrap_or(0);
        let half = student_t_quantile(0.975, nb.saturating_sub(1)) * cov[(ia, ia)].max(0.0).sqrt();
        let v = e.get(k);
        if !half.is_finite() {
            return [lo, hi];
        }
        [(v - half).max(lo), (v + half).min(hi)]
    }

    /// Is adding `new` (fitted to `e`, held-out `h`) to `kinds` (held-out `cur`) accepted:
    /// a significant held-out gain, and each new effect inside its range with a 95 %
    /// interval that excludes its no-effect value?
    fn acceptable(
        &self,
        cur: &Held,
        kinds: &[DriveEffect],
        new: &[DriveEffect],
        e: &DriveEffects,
        h: &Held,
    ) -> bool {
        let mut all = kinds.to_vec();
        all.extend(new.iter().flat_map(|c| c.with_companions()));
        self.significant(cur, h)
            && new.iter().all(|&c| {
                let ci = self.confidence(c, &all, e);
                let excludes_none = c.none() < ci[0] || ci[1] < c.none();
                excludes_none && !self.at_bound(c, e.get(c))
            })
    }

    fn at_bound(&self, k: DriveEffect, v: f64) -> bool {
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
) -> Result<DriveReport, String> {
    crate::plausible::check_time_base(&log.t)?;
    let d = Data::new(log)?;
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let length_s = d.q.len() as f64 * d.dt;
    if length_s < DRIVE_MIN_LOG_S {
        return Err(format!(
            "the log is {length_s:.1} s long; the drive diagnosis needs at least {DRIVE_MIN_LOG_S} s (alternating {} s blocks identify and hold out)",
            o.block_s
        ));
    }
    let sp = split(&d, o, horizon);
    if sp.id_blocks.len() < 3 || sp.heldout_blocks.len() < 3 {
        return Err("too few identification and held-out blocks in this log".into());
    }
    let q_std = {
        let mean = d.q.iter().sum::<f64>() / d.q.len() as f64;
        (d.q.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / d.q.len() as f64).sqrt()
    };
    if q_std < 10.0 * d.noise {
        return Err("the position hardly moves (its spread is within ten times the encoder's noise): a stuck or disconnected encoder?".into());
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
    let total = diag.lib.len() * (o.max_effects + 1);
    let mut done = 0;
    let mut accepted = nominal;
    let mut kinds: Vec<DriveEffect> = vec![];
    let mut current = held_nominal.clone();
    let mut results: std::collections::BTreeMap<DriveEffect, (DriveEffects, Held, bool)> =
        Default::default();
    for _round in 0..o.max_effects {
        let todo: Vec<DriveEffect> = diag
            .lib
            .iter()
            .copied()
            .filter(|c| !kinds.contains(c))
            .collect();
        progress(done.min(total), total, "candidates");
        done += todo.len();
        let mut tried: Vec<(DriveEffect, DriveEffects, Held)> = par_map(&todo, |&c| {
            let e = diag.fit_candidate(c, &kinds, &accepted, &id);
            let h = diag.held(&e, &diag.sp.heldout_blocks);
            (c, e, h)
        });
        if tried.is_empty() {
            break;
        }
        tried.sort_by(|a, b| {
            diag.at_bound(a.0, a.1.get(a.0))
                .cmp(&diag.at_bound(b.0, b.1.get(b.0)))
                .then(a.2.total.total_cmp(&b.2.total))
        });
        for (c, e, h) in &tried {
            let sig = diag.significant(&current, h);
            results.insert(*c, (*e, h.clone(), sig));
        }
        let (c0, e0, h0) = &tried[0];
        if diag.acceptable(&current, &kinds, &[*c0], e0, h0) {
            kinds.extend(c0.with_companions());
            accepted = *e0;
            current = h0.clone();
            continue;
        }
        // Effects that only show together: Coulomb friction and a constant force offset on
        // a closed-loop axis (each alone fits the drive's two directions of travel with one
        // force, which is right in neither; on the EMPS log Coulomb friction alone made the
        // blocks of steady travel in −x four times worse). When no single candidate is
        // accepted, the best three are each tried with every other candidate, fitted jointly.
        if kinds.len() + 2 > o.max_effects {
            break;
        }
        let mut jobs: Vec<(DriveEffect, DriveEffects, DriveEffect)> = vec![];
        for (c1, e1, _) in tried.iter().take(3) {
            for &c2 in &diag.lib {
                let seen = jobs.iter().any(|(a, _, b)| *a == c2 && *b == *c1);
                if c2 != *c1 && !kinds.contains(&c2) && !seen {
                    jobs.push((*c1, *e1, c2));
                }
            }
        }
        progress(done.min(total), total, "pairs");
        let pairs = par_map(&jobs, |(c1, e1, c2)| {
            let mut with: Vec<DriveEffect> = kinds.clone();
            with.extend(c1.with_companions());
            let e = diag.fit_candidate(*c2, &with, e1, &id);
            let h = diag.held(&e, &diag.sp.heldout_blocks);
            ([*c1, *c2], e, h)
        });
        let best_pair = pairs
            .into_iter()
            .min_by(|a, b| a.2.total.total_cmp(&b.2.total));
        match best_pair {
            Some((pair, e, h)) if diag.acceptable(&current, &kinds, &pair, &e, &h) => {
                for c in pair {
                    results.insert(c, (e, h.clone(), true));
                }
                kinds.extend(pair.iter().flat_map(|c| c.with_companions()));
                accepted = e;
                current = h;
            }
            _ => break,
        }
    }
    // Backward elimination: an effect stays if its removal is a significant loss at 95 %,
    // a looser test than the 99 % it entered by (the usual hysteresis of stepwise
    // selection): effects that entered together are not split by a borderline test. On the
    // EMPS log the force offset entered with Coulomb friction (significant against viscous
    // friction alone) and its own removal has p = 0.012: improving 9 of 12 held-out blocks,
    // the three of travel in +x slightly worse.
    let mut k = 0;
    let primaries = |kinds: &[DriveEffect]| -> Vec<DriveEffect> {
        kinds
            .iter()
            .copied()
            .filter(|c| DRIVE_EFFECTS.contains(c))
            .collect()
    };
    while primaries(&kinds).len() > 1 && k < primaries(&kinds).len() {
        let out = primaries(&kinds)[k];
        let rest = without(&kinds, out);
        let mut e = accepted;
        for c in out.with_companions() {
            e.set(c, c.none());
        }
        let e = diag.fit(&rest, &e, &id);
        let h = diag.held(&e, &diag.sp.heldout_blocks);
        if !diag.significant_at(&h, &current, 0.95) {
            kinds = rest;
            accepted = e;
            current = h;
        } else {
            k += 1;
        }
    }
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
    let final_values = if kinds.is_empty() {
        accepted
    } else {
        diag.fit(&kinds, &accepted, &all_starts)
    };
    progress(total, total, "done");
    let units = p.motion.units();
    let mut effects: Vec<DriveEffectResult> = vec![];
    for &c in &diag.lib {
        let is_accepted = kinds.contains(&c);
        let (mut e, gain, sig) = if is_accepted {
            let rest = without(&kinds, c);
            let mut less = accepted;
            for k in c.with_companions() {
                less.set(k, k.none());
            }
            let less = if rest.is_empty() {
                less
            } else {
                diag.fit(&rest, &less, &id)
            };
            let h = diag.held(&less, &diag.sp.heldout_blocks);
            // An accepted effect's test is the one it stays by (95 %, see above).
            (
                accepted,
                h.total - current.total,
                diag.significant_at(&h, &current, 0.95),
            )
        } else if let Some((e, h, sig)) = results.get(&c) {
            (*e, current.total - h.total, *sig)
        } else {
            continue;
        };
        let fitted_with: Vec<DriveEffect> = if is_accepted {
            kinds.clone()
        } else {
            kinds
                .iter()
                .copied()
                .filter(|k| e.get(*k) != k.none())
                .collect()
        };
        let ci95 = if is_accepted {
            e = final_values;
            let mut blocks: Vec<Vec<usize>> = diag
                .sp
                .id_blocks
                .iter()
                .chain(&diag.sp.heldout_blocks)
                .cloned()
                .collect();
            blocks.sort_by_key(|b| b[0]);
            diag.confidence_on(c, &fitted_with, &e, &blocks)
        } else {
            diag.confidence(c, &fitted_with, &e)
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
            at_bound: diag.at_bound(c, v),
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
    effects.sort_by(|a, b| {
        b.accepted
            .cmp(&a.accepted)
            .then(a.at_bound.cmp(&b.at_bound))
            .then(b.heldout_gain.total_cmp(&a.heldout_gain))
    });
    for (k, e) in effects.iter_mut().enumerate() {
        e.rank = k + 1;
    }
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
    let all_blocks: Vec<Vec<usize>> = diag
        .sp
        .id_blocks
        .iter()
        .chain(&diag.sp.heldout_blocks)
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
    if !kinds.is_empty() {
        for (from_first, direction) in [
            (true, "first half → second half"),
            (false, "second half → first half"),
        ] {
            let fit_on: Vec<usize> = half(from_first).into_iter().flatten().collect();
            let other = half(!from_first);
            let e = diag.fit(&kinds, &accepted, &fit_on);
            halves.push(HalfCheck {
                direction: direction.into(),
                values: kinds
                    .iter()
                    .map(|k| (k.name().to_string(), e.get(*k)))
                    .collect(),
                rms_nominal: diag.held(&nominal, &other).total,
                rms_with_effects: diag.held(&e, &other).total,
            });
        }
    }
    let excess = current.total - diag.floor;
    let removed =
        (held_nominal.total - current.total) / (held_nominal.total - diag.floor).max(1e-300);
    let verdict = if excess > 0.2 * diag.floor {
        format!(
            "held-out RMS error with the initial states corrected {:.4e} {pos} remains {:.1}× the noise floor {:.2e} {pos} after the accepted effects ({}); they remove {:.0} % of the nominal model's gap above it",
            current.total,
            current.total / diag.floor,
            diag.floor,
            if kinds.is_empty() {
                "none".to_string()
            } else {
                kinds
                    .iter()
                    .map(|k| k.name())
                    .collect::<Vec<_>>()
                    .join(", ")
            },
            100.0 * removed,
            pos = units.position,
        )
    } else {
        format!(
            "held-out RMS error with the initial states corrected {:.4e} {pos} is within 20 % of the noise floor {:.2e} {pos}",
            current.total,
            diag.floor,
            pos = units.position
        )
    };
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
        rms_after: current.total,
        rms_nominal_raw: held_nominal.raw,
        rms_after_raw: current.raw,
        noise_floor: diag.floor,
        effects,
        accepted: kinds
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

/// What the HTML report of a drive draws.
#[derive(Debug, Clone, Default)]
pub struct DrivePlotData {
    /// The nominal model's three worst held-out windows: (t, measured position, predicted by
    /// the nominal model, with the accepted effects), initial states corrected.
    pub windows: Vec<Vec<(f64, f64, f64, f64)>>,
    /// (window start t, the window's RMS position error) of every held-out window: nominal
    /// model, with the accepted effects.
    pub error_before: Vec<(f64, f64)>,
    pub error_after: Vec<(f64, f64)>,
    /// The losses against velocity, model-free: gain·command − inertia·acceleration from
    /// the local fits (an inverse-dynamics estimate, binned medians: what the drive's force
    /// went into), and the accepted effects' friction law (viscous, Coulomb, static, offset).
    pub losses_measured: Vec<(f64, f64)>,
    pub losses_model: Vec<(f64, f64)>,
}

impl DriveEffects {
    /// The accepted values of a report (the no-effect value elsewhere).
    pub fn accepted_in(r: &DriveReport) -> DriveEffects {
        let mut e = DriveEffects::default();
        for x in r.effects.iter().filter(|x| x.accepted) {
            if let Some(k) = DRIVE_EFFECTS.iter().find(|k| k.name() == x.name) {
                e.set(*k, x.value);
            }
            for (name, v, _) in &x.companions {
                if let Some(k) = DRIVE_PARAMETERS.iter().find(|k| k.name() == name) {
                    e.set(*k, *v);
                }
            }
        }
        e
    }
}

/// The figures of the HTML report of the diagnosis `r` of `log` (with the options it was
/// made with).
pub fn drive_plot_data(
    log: &DriveLog,
    p: &DriveParams,
    o: &DriveOptions,
    r: &DriveReport,
) -> Result<DrivePlotData, String> {
    let d = Data::new(log)?;
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let model = Model { d: &d, p, horizon };
    let sp = split(&d, o, horizon);
    let nominal = DriveEffects::default();
    let after = DriveEffects::accepted_in(r);
    let mut out = DrivePlotData::default();
    let mut worst: Vec<(f64, usize)> = vec![];
    for &i in sp.heldout_blocks.iter().flatten() {
        let t = i as f64 * d.dt;
        let b = model.window(&nominal, i, None);
        let a = model.window(&after, i, None);
        let rms = |w: WindowError| (w.projected / w.n.max(1) as f64).sqrt();
        out.error_before.push((t, rms(b)));
        out.error_after.push((t, rms(a)));
        worst.push((b.projected, i));
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    for &(_, i) in worst.iter().take(3) {
        let (mut rb, mut ra) = (vec![], vec![]);
        model.window(&nominal, i, Some(&mut rb));
        model.window(&after, i, Some(&mut ra));
        out.windows.push(
            (0..horizon)
                .map(|k| {
                    let meas = d.q[i + 1 + k];
                    ((i + 1 + k) as f64 * d.dt, meas, meas + rb[k], meas + ra[k])
                })
                .collect(),
        );
    }
    // Losses against velocity: binned medians over ±1.2 of the typical speed.
    let m = p.inertia * after.get(DriveEffect::Inertia);
    let v_max = 1.2 * d.v_typ.max(1e-12);
    const BINS: usize = 61;
    let mut bins: Vec<Vec<f64>> = vec![vec![]; BINS];
    for (k, x) in d.x0.iter().enumerate() {
        if !x[2].is_finite() || x[1].abs() > v_max {
            continue;
        }
        let u = match p.saturation_v {
            Some(s) => d.u[k].clamp(-s, s),
            None => d.u[k],
        };
        let b = (((x[1] + v_max) / (2.0 * v_max)) * (BINS - 1) as f64).round() as usize;
        bins[b.min(BINS - 1)].push(p.gain * u - m * x[2]);
    }
    for (b, vals) in bins.iter_mut().enumerate() {
        if vals.len() < 20 {
            continue;
        }
        vals.sort_by(f64::total_cmp);
        let v = -v_max + 2.0 * v_max * b as f64 / (BINS - 1) as f64;
        out.losses_measured.push((v, vals[vals.len() / 2]));
    }
    let fv = after.get(DriveEffect::ViscousFriction);
    let fc = after.get(DriveEffect::CoulombFriction);
    let fs = after.get(DriveEffect::StaticFriction);
    let vs = after.get(DriveEffect::StribeckVelocity);
    let off = after.get(DriveEffect::ForceOffset);
    for k in 0..=400 {
        let v = -v_max + 2.0 * v_max * k as f64 / 400.0;
        let drop = if vs > 0.0 {
            (-(v / vs).powi(2)).exp()
        } else {
            0.0
        };
        let dry = if v == 0.0 {
            0.0
        } else {
            v.signum() * (fc + fs * drop)
        };
        out.losses_model.push((v, fv * v + dry + off));
    }
    Ok(out)
}

/// `kinds` less the candidate `c` and its companions.
fn without(kinds: &[DriveEffect], c: DriveEffect) -> Vec<DriveEffect> {
    kinds
        .iter()
        .copied()
        .filter(|k| !c.with_companions().any(|x| x == *k))
        .collect()
}

/// `f` over `items` on two threads (this VM's cores), in order.
fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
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

/// The report as Markdown.
pub fn drive_markdown(r: &DriveReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# twip diagnose (drive)\n\n");
    let pos = &r.position_unit;
    let _ = writeln!(
        s,
        "{} rows at {:.1} ms ({} dropped); {:?} axis; horizon {:.0} ms; {}.\n",
        r.rows_used,
        r.dt_s * 1e3,
        r.rows_dropped,
        r.motion,
        r.horizon_s * 1e3,
        r.split
    );
    if !r.dropped.is_empty() {
        let _ = writeln!(s, "Dropped rows (first {}):\n", r.dropped.len());
        for d in &r.dropped {
            let _ = writeln!(s, "- {d}");
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "| held-out RMS position error ({pos}) | initial states corrected | raw k-step |\n|---|---|---|"
    );
    let _ = writeln!(
        s,
        "| nominal model | {:.4e} | {:.4e} |",
        r.rms_nominal, r.rms_nominal_raw
    );
    let _ = writeln!(
        s,
        "| with accepted effects | {:.4e} | {:.4e} |",
        r.rms_after, r.rms_after_raw
    );
    let _ = writeln!(
        s,
        "\nnoise floor (the local fits' residual: measurement noise and motion faster than ±{INIT_HALF_WIDTH} samples): {:.2e} {pos}\n",
        r.noise_floor
    );
    if !r.parameter_file.is_empty() {
        s.push_str("## Your parameter file is off\n\n| key | file | log | 95 % interval |\n|---|---|---|---|\n");
        let note = "_a log of motion tells only the inertia over the gain: an inertia off by ×s is also a gain off by ×1/s (check the amplifier and the motor constant before the CAD)_\n";
        for (k, f, l, ci) in &r.parameter_file {
            let _ = writeln!(s, "| `{k}` | {f} | {l:.5} | [{:.5}, {:.5}] |", ci[0], ci[1]);
        }
        s.push('\n');
        s.push_str(note);
        s.push('\n');
    }
    s.push_str("| rank | candidate | accepted | parameter | 95 % interval | held-out gain | significant |\n|---|---|---|---|---|---|---|\n");
    for e in &r.effects {
        let _ = writeln!(
            s,
            "| {} | {}{} | {} | {} = {:.5} {}{} | [{:.5}, {:.5}] | {:+.3e} | {} |",
            e.rank,
            e.name,
            if e.class == Class::ParameterFile {
                " (parameter file)"
            } else {
                ""
            },
            if e.accepted { "**yes**" } else { "no" },
            e.parameter,
            e.value,
            e.unit,
            e.companions
                .iter()
                .map(|(n, v, u)| format!(", {n} = {v:.5} {u}"))
                .collect::<String>(),
            e.ci95[0],
            e.ci95[1],
            e.heldout_gain,
            if e.significant {
                "yes"
            } else if e.at_bound {
                "no (at its bound)"
            } else {
                "no"
            }
        );
    }
    if !r.halves.is_empty() {
        s.push_str("\n| identified on | values | RMS on the other half: nominal | with them |\n|---|---|---|---|\n");
        for h in &r.halves {
            let _ = writeln!(
                s,
                "| {} | {} | {:.4e} | {:.4e} |",
                h.direction,
                h.values
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                h.rms_nominal,
                h.rms_with_effects
            );
        }
    }
    let _ = writeln!(s, "\n**Verdict**: {}\n", r.verdict);
    for n in &r.notes {
        let _ = writeln!(s, "_{n}_\n");
    }
    s
}

/// The balancing diagnosis's starting point from a drive report of the robot's wheels (the
/// robot on a stand, both motors under the same voltage, position the encoder's
/// wheel-to-body angle): its accepted effects as the balancing predictor's, and notes on what
/// did not carry over. Torques are per the wheel axis, as the balancing model's are.
///
/// - Viscous damping: under voltage drive it is the motors' back-EMF plus the bearing's and
///   any friction's. Less the parameter file's bearing, it is back-EMF when within back-EMF's
///   physical range of the file's motors ([`crate::BACK_EMF_RANGE`]) and viscous friction
///   otherwise (the same regressor on the ground).
/// - Coulomb friction, deadzone, delay, lag: as they are.
/// - The file's inertia ×s, which is also its gain ×1/s: a supply gain of 1/s.
/// - A constant force offset and a breakaway above the Coulomb level have no balancing
///   candidate: noted, not carried.
pub fn known_effects(
    r: &DriveReport,
    p: &twip_model::Params,
) -> Result<(crate::EffectParams, Vec<String>), String> {
    if r.motion != Motion::Rotary {
        return Err(format!(
            "the drive report is of a {:?} axis; a balancing robot's wheels are rotary (position in rad, torque in N·m)",
            r.motion
        ));
    }
    let mut e = crate::EffectParams::default();
    let mut notes = vec![];
    for x in r.effects.iter().filter(|x| x.accepted) {
        match x.name.as_str() {
            "viscous_friction" => {
                let d = x.value - p.body.bearing_damping_nms;
                let emf = crate::motor_back_emf(p);
                if d >= crate::BACK_EMF_RANGE[0] * emf && d <= crate::BACK_EMF_RANGE[1] * emf {
                    e.back_emf = d;
                } else {
                    e.viscous = d.max(0.0);
                }
            }
            "coulomb_friction" => e.coulomb = x.value,
            "static_friction" => notes.push(format!(
                "the drive's breakaway torque above its Coulomb level ({:.4} N·m) has no balancing candidate (its Coulomb friction slides smoothly) and is not carried over",
                x.value
            )),
            "deadzone" => e.deadzone = x.value,
            "input_delay" => e.delay = x.value,
            "actuator_lag" => e.lag = x.value,
            "inertia" => e.voltage_gain = 1.0 / x.value,
            "force_offset" => notes.push(format!(
                "the drive's constant torque offset ({:.4} N·m) has no balancing candidate and is not carried over",
                x.value
            )),
            other => notes.push(format!("`{other}` from the drive report is not carried over")),
        }
    }
    Ok((e, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drive log written independently of the diagnosis's model: RK4 with 10 substeps per
    /// sample, friction smooth (Fv·v + Fc·tanh(v / 1 mm/s)) instead of a stick-slip, a PD
    /// position loop on a trapezoidal set-point plus a dither, and an encoder quantised at
    /// 1 µm.
    fn drive_log(fv: f64, fc: f64, offset: f64, mass_actual: f64, seconds: f64) -> DriveLog {
        let (gain, dt, sub) = (20.0, 1e-3, 10);
        let mut rng = twip_model::rng::Rng::new(7);
        let (mut q, mut v) = (0.0f64, 0.0f64);
        let mut log = DriveLog {
            delimiter: ',',
            ..Default::default()
        };
        let mut dither = 0.0;
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            // Set-point: 0 → 0.2 m and back every 4 s, ramps of 1 s.
            let phase = t % 4.0;
            let r = 0.2 * (phase.min(1.0) - (phase - 2.0).clamp(0.0, 1.0));
            if k % 50 == 0 {
                dither = 0.5 * rng.gaussian();
            }
            let qm = (q / 1e-6).round() * 1e-6;
            let u = (60.0 * (r - qm) - 8.0 * v + dither).clamp(-10.0, 10.0);
            let acc = |v: f64| (gain * u - fv * v - fc * (v / 1e-3).tanh() - offset) / mass_actual;
            let h = dt / sub as f64;
            for _ in 0..sub {
                let (k1v, k1q) = (acc(v), v);
                let (k2v, k2q) = (acc(v + 0.5 * h * k1v), v + 0.5 * h * k1v);
                let (k3v, k3q) = (acc(v + 0.5 * h * k2v), v + 0.5 * h * k2v);
                let (k4v, k4q) = (acc(v + h * k3v), v + h * k3v);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
                q += h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
            }
            log.t.push(t);
            log.voltage.push(u);
            log.position.push(qm);
        }
        log
    }

    fn params() -> DriveParams {
        DriveParams {
            motion: Motion::Linear,
            inertia: 50.0,
            gain: 20.0,
            saturation_v: Some(10.0),
        }
    }

    fn value(r: &DriveReport, name: &str) -> f64 {
        r.effects
            .iter()
            .find(|e| e.name == name)
            .map(|e| e.value)
            .unwrap_or(f64::NAN)
    }

    #[test]
    fn friction_and_an_offset_of_an_independently_simulated_drive_are_named_and_sized() {
        let log = drive_log(150.0, 15.0, 2.0, 50.0, 16.0);
        let r =
            diagnose_drive(&log, &params(), &DriveOptions::default(), &mut |_, _, _| {}).unwrap();
        let mut got = r.accepted.clone();
        got.sort();
        assert_eq!(
            got,
            ["coulomb_friction", "force_offset", "viscous_friction"],
            "{}",
            drive_markdown(&r)
        );
        for (name, truth, tol) in [
            ("viscous_friction", 150.0, 0.05),
            ("coulomb_friction", 15.0, 0.05),
            ("force_offset", 2.0, 0.1),
        ] {
            let v = value(&r, name);
            assert!((v / truth - 1.0).abs() < tol, "{name}: {v} vs {truth}");
        }
        assert!(r.parameter_file.is_empty(), "{:?}", r.parameter_file);
        assert!(
            r.rms_after < 0.2 * r.rms_nominal,
            "{} vs {}",
            r.rms_after,
            r.rms_nominal
        );
        // Identified on one half, the effects predict the other.
        assert_eq!(r.halves.len(), 2);
        for h in &r.halves {
            assert!(h.rms_with_effects < 0.3 * h.rms_nominal, "{h:?}");
        }
    }

    #[test]
    fn a_drive_without_losses_accepts_nothing_and_a_heavier_one_is_a_parameter_file_error() {
        let none = drive_log(0.0, 0.0, 0.0, 50.0, 16.0);
        let r = diagnose_drive(
            &none,
            &params(),
            &DriveOptions::default(),
            &mut |_, _, _| {},
        )
        .unwrap();
        assert!(
            r.accepted.is_empty() && r.parameter_file.is_empty(),
            "{}",
            drive_markdown(&r)
        );
        let heavy = drive_log(0.0, 0.0, 0.0, 57.5, 16.0);
        let r = diagnose_drive(
            &heavy,
            &params(),
            &DriveOptions::default(),
            &mut |_, _, _| {},
        )
        .unwrap();
        assert!(r.accepted.is_empty(), "{}", drive_markdown(&r));
        let (key, file, log_value, _) = &r.parameter_file[0];
        assert_eq!(key, "drive.inertia");
        assert_eq!(*file, 50.0);
        assert!((log_value / 57.5 - 1.0).abs() < 0.03, "{log_value}");
    }

    /// The breakaway from rest is timed within the step: a force ramping through it moves
    /// the axis by an amount that changes smoothly with the breakaway force, not in steps
    /// of one sample's force (which left the fit and the interval no slope to use).
    #[test]
    fn an_axis_breaks_away_when_a_ramping_force_crosses_its_breakaway() {
        let travel = |breakaway: f64| {
            let axis = Axis {
                m: 10.0,
                fv: 0.0,
                fc: 10.0,
                breakaway,
                stribeck: 0.0,
            };
            let (mut v, mut q, mut f_prev) = (0.0, 0.0, 0.0);
            for k in 1..=30 {
                let f = k as f64; // 1 N per 1 ms sample
                let (w, dq) = axis.step(v, f_prev, f, 1e-3);
                v = w;
                q += dq;
                f_prev = f;
            }
            q
        };
        // Below the last sample's force: it has moved; more breakaway, less travel.
        let (a, b, c) = (travel(15.0), travel(15.01), travel(15.02));
        assert!(a > 0.0);
        assert!(a > b && b > c, "{a} {b} {c}");
        // Smooth: equal steps of the breakaway, nearly equal changes of the travel.
        assert!(((a - b) / (b - c) - 1.0).abs() < 0.05, "{a} {b} {c}");
        // Never moves while the force stays within it.
        assert_eq!(travel(31.0), 0.0);
    }

    /// A Stribeck velocity keeps the friction near the breakaway at low speed: the axis
    /// gains speed more slowly just after breaking away than with a step to Coulomb.
    #[test]
    fn a_stribeck_velocity_slows_the_start_after_breakaway() {
        let speed = |stribeck: f64| {
            let axis = Axis {
                m: 1.0,
                fv: 0.0,
                fc: 1.0,
                breakaway: 2.0,
                stribeck,
            };
            let mut v = 0.0;
            for _ in 0..10 {
                v = axis.step(v, 2.5, 2.5, 1e-3).0;
            }
            v
        };
        // A step: (2.5 − 1) N on 1 kg for 10 ms.
        assert!((speed(0.0) - 0.015).abs() < 1e-9, "{}", speed(0.0));
        assert!(speed(0.01) < 0.6 * speed(0.0), "{}", speed(0.01));
        // A tiny one is a step but for the first sample (which starts at the breakaway).
        assert!(speed(1e-6) > 0.9 * speed(0.0), "{}", speed(1e-6));
    }

    #[test]
    fn a_short_or_still_log_is_refused_with_why() {
        let short = drive_log(10.0, 1.0, 0.0, 50.0, 8.0);
        let e = diagnose_drive(
            &short,
            &params(),
            &DriveOptions::default(),
            &mut |_, _, _| {},
        )
        .unwrap_err();
        assert!(e.contains("at least 12 s"), "{e}");
        let mut still = drive_log(10.0, 1.0, 0.0, 50.0, 16.0);
        still.position.iter_mut().for_each(|q| *q = 0.1);
        let e = diagnose_drive(
            &still,
            &params(),
            &DriveOptions::default(),
            &mut |_, _, _| {},
        )
        .unwrap_err();
        assert!(e.contains("hardly moves"), "{e}");
        // A gap in time names its lines; a slow log is refused with the rate it needs.
        let mut gap = drive_log(10.0, 1.0, 0.0, 50.0, 16.0);
        gap.t.remove(5000);
        gap.voltage.remove(5000);
        gap.position.remove(5000);
        let e = diagnose_drive(&gap, &params(), &DriveOptions::default(), &mut |_, _, _| {})
            .unwrap_err();
        assert!(
            e.contains("not even") && e.contains("line 5001 to line 5002"),
            "{e}"
        );
        let full = drive_log(10.0, 1.0, 0.0, 50.0, 16.0);
        let slow = DriveLog {
            t: full.t.iter().step_by(5).copied().collect(),
            voltage: full.voltage.iter().step_by(5).copied().collect(),
            position: full.position.iter().step_by(5).copied().collect(),
            ..Default::default()
        };
        let e = diagnose_drive(
            &slow,
            &params(),
            &DriveOptions::default(),
            &mut |_, _, _| {},
        )
        .unwrap_err();
        assert!(e.contains("500 Hz or more"), "{e}");
    }
}
