//! The drive's model: predicting a window open-loop from the measured command, the
//! initial-state projection, and one axis of the fit.

use super::*;

/// The drive model with effects `e`, predicting windows.
pub(crate) struct Model<'a> {
    pub(crate) d: &'a Data,
    pub(crate) p: &'a DriveParams,
    pub(crate) horizon: usize,
}

/// The position's error over one window: its sum of squares after the initial-state
/// projection, and before it.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct WindowError {
    pub(crate) projected: f64,
    pub(crate) raw: f64,
    pub(crate) n: usize,
}

impl Model<'_> {
    /// The command through the input path at sample `k` (delay interpolated, then the
    /// amplifier's limit, the deadzone), before the lag.
    #[inline]
    pub(crate) fn command(&self, e: &DriveEffects, k: usize) -> f64 {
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
    pub(crate) fn simulate(&self, e: &DriveEffects, i: usize, dv: f64, out: &mut [f64]) {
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
    pub(crate) fn window(
        &self,
        e: &DriveEffects,
        i: usize,
        resid: Option<&mut Vec<f64>>,
    ) -> WindowError {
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
pub(crate) struct Axis {
    /// Inertia (mass), the file's × its scale.
    pub(crate) m: f64,
    /// Viscous damping.
    pub(crate) fv: f64,
    /// Sliding (Coulomb) friction.
    pub(crate) fc: f64,
    /// The force an axis at rest must beat to move (≥ fc).
    pub(crate) breakaway: f64,
    /// How fast the friction falls from the breakaway to fc once sliding (0: at once).
    pub(crate) stribeck: f64,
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
    pub(crate) fn step(&self, v: f64, f_prev: f64, f: f64, dt: f64) -> (f64, f64) {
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
