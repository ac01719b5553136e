//! The nominal model and the candidate effects' forms in the predictor: rigid bodies driven
//! through the input chain (delay, deadzone, supply gain, lag), losses (bearing, back-EMF,
//! friction), the accelerometer's reading; one prediction window of the rigid model.
//! The gear gap's form, with its own rotor state, is in [`crate::gear`].

use crate::effects::EffectParams;
use crate::prepared::{Prepared, window_end};
use twip_model::Params;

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
    /// The body mass's share of H1 (m2·r²) and I2: what a body-mass scale moves.
    m2_r2: f64,
    i2: f64,
    /// The accelerometer's height of the parameter file, m.
    accel_height: f64,
    /// The rotors' inertia at the wheel a gear gap's rotor has, kg·m²: the parameter file's
    /// when it states one, else [`crate::effects::BACKLASH_ROTOR_INERTIA`].
    pub(crate) rotor_inertia: f64,
}

/// The mass-matrix terms (H1, H2, H3, a) of a robot.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MassTerms {
    pub(crate) h1: f64,
    pub(crate) h2: f64,
    pub(crate) h3: f64,
    pub(crate) a: f64,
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
            m2_r2: p.body.body_mass_kg * p.body.wheel_radius_m.powi(2),
            i2: p.body.body_inertia_kgm2,
            accel_height: p.sensors.accel_mount_height_m,
            rotor_inertia: crate::effects::rotor_inertia(p),
        }
    }

    /// The mass-matrix terms with the body's mass (and inertia) and its centre of mass's
    /// distance scaled as `e` says: H1 = (m1 + m2)·r² + I1, H2 = m2·L² + I2, H3 = m2·r·L,
    /// a = m2·g·L.
    pub(crate) fn terms(&self, e: &EffectParams) -> MassTerms {
        let (sm, sl) = (e.body_mass_scale, e.com_distance_scale);
        if sm == 1.0 && sl == 1.0 {
            return MassTerms {
                h1: self.h1,
                h2: self.h2,
                h3: self.h3,
                a: self.a,
            };
        }
        MassTerms {
            h1: self.h1 + (sm - 1.0) * self.m2_r2,
            h2: sm * ((self.h2 - self.i2) * sl * sl + self.i2),
            h3: sm * sl * self.h3,
            a: sm * sl * self.a,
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
    // A balancing robot's readings are mostly within 0.05 rad of upright, where five terms
    // reach the same accuracy (0.05¹¹/11 < 1e-15) at less than half the work.
    let terms: &[f64] = if z2 < 0.0025 {
        &ATAN_SERIES[..5]
    } else {
        &ATAN_SERIES
    };
    let mut t = 0.0;
    for c in terms.iter().rev() {
        t = c - z2 * t;
    }
    z * t
}

/// 1/(2k + 1), k = 0..12: the arctangent series' coefficients, written out so that its
/// evaluation is multiplications only (the same values the divisions gave).
const ATAN_SERIES: [f64; 12] = {
    let mut c = [0.0; 12];
    let mut k = 0;
    while k < 12 {
        c[k] = 1.0 / (2 * k + 1) as f64;
        k += 1;
    }
    c
};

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

/// The mass-matrix terms at one tilt (see [`Bodies::hold`]).
pub(crate) struct HeldMass {
    tilt: f64,
    /// sin and cos of the tilt (with the tilt offset).
    s: f64,
    c: f64,
    h3c: f64,
    det: f64,
}

/// The two bodies' dynamics for a torque τ on the wheel (−τ on the body), with a gap's rotor
/// inertia `j` split off the nominal mass matrix (which lumps it: the rotor turns with
/// θ1 − θ2, so the bodies alone have M − j·[[1, −1], [−1, 1]]).
pub(crate) struct Bodies {
    h1: f64,
    h2: f64,
    h3: f64,
    a: f64,
    j: f64,
    tilt_offset: f64,
    accel_height: f64,
    /// The mass terms at the last tilt asked for (a step asks for the same state up to four
    /// times; sin_cos dominated the predictor's time): (tilt, sin, H3·cos + j, det).
    last: std::cell::Cell<(f64, (f64, f64), f64, f64)>,
}

impl Bodies {
    /// The bodies of `m` with the effects `e` on them (tilt offset, mass, centre of mass,
    /// accelerometer height).
    pub(crate) fn new(m: &Nominal, j: f64, e: &EffectParams) -> Self {
        let t = m.terms(e);
        Bodies {
            h1: t.h1 - j,
            h2: t.h2 - j,
            h3: t.h3,
            a: t.a,
            j,
            tilt_offset: e.tilt_offset,
            accel_height: m.accel_height + e.accel_height_offset,
            last: std::cell::Cell::new((f64::NAN, (0.0, 0.0), 0.0, 0.0)),
        }
    }

    /// (sin, cos) of the tilt with its offset, the mass matrix's coupling term and its
    /// determinant at `tilt` (the last ones kept: consecutive calls ask for the same tilt).
    fn mass(&self, tilt: f64) -> ((f64, f64), f64, f64) {
        let (t, sc, h3c, det) = self.last.get();
        if t == tilt {
            return (sc, h3c, det);
        }
        let sc = sin_cos(tilt + self.tilt_offset);
        let h3c = self.h3 * sc.1 + self.j;
        let det = self.h1 * self.h2 - h3c * h3c;
        self.last.set((tilt, sc, h3c, det));
        (sc, h3c, det)
    }

    /// The mass matrix at tilt `tilt`, held over one sample of a gear prediction (see
    /// [`Bodies::acc_held`]).
    pub(crate) fn hold(&self, tilt: f64) -> HeldMass {
        let ((s, c), h3c, det) = self.mass(tilt);
        HeldMass {
            tilt,
            s,
            c,
            h3c,
            det,
        }
    }

    /// [`Bodies::acc`] with the mass matrix held at `m` and the sine of the tilt linearised
    /// about it, within one sample. A gear prediction evaluates the bodies six times a sample
    /// for the contact's sake (the rigid one twice), while the tilt moves by about 1e-4 rad
    /// in a sample: the accelerations are then within a few 1e-6 of the exact ones (the
    /// mass matrix's cosine term is what is held), far below the sensors' noise, and the
    /// mass matrix's terms did a fifth of the whole diagnosis's work.
    #[inline]
    pub(crate) fn acc_held(&self, m: &HeldMass, x: &[f64], tau: f64) -> (f64, f64) {
        let s = m.s + m.c * (x[2] - m.tilt);
        let r1 = tau + self.h3 * s * x[3] * x[3];
        let r2 = -tau + self.a * s;
        (
            (self.h2 * r1 - m.h3c * r2) / m.det,
            (-m.h3c * r1 + self.h1 * r2) / m.det,
        )
    }

    /// (θ1'', θ2'') in state `x` ([θ1, θ1', θ2, θ2', …]) for wheel torque `tau`.
    pub(crate) fn acc(&self, x: &[f64], tau: f64) -> (f64, f64) {
        let ((s, _), h3c, det) = self.mass(x[2]);
        let r1 = tau + self.h3 * s * x[3] * x[3];
        let r2 = -tau + self.a * s;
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
            self.mass(x[2]).0
        } else {
            sin_cos(x[2])
        };
        let f = twip_model::sensors::specific_force_g_at_height(
            self.accel_height,
            d.gravity,
            d.wheel_radius,
            a.0,
            sc,
            x[3],
            a.1,
        );
        [atan2(f.0, f.1), e.gyro_reading(x[3]), x[0] - x[2]]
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
    let dt = d.dt;
    let end = window_end(d, i, horizon);
    let mut input = InputChain::warmed_to(d, e, i);
    let mut x = d.x0_for(e, i);
    let body = Bodies::new(m, 0.0, e);
    let mut sums = ErrorSums::default();
    for k in i..end {
        let u = input.next(k);
        let tau_of = |x: &[f64; 4]| m.drive * u + Bodies::losses(e, m, x[1] - x[3], e.back_emf);
        // Midpoint (RK2) step; the midpoint's mass matrix is the sample's (see
        // `Bodies::acc_held`).
        let mass = body.hold(x[2]);
        let (q1, q2) = body.acc_held(&mass, &x, tau_of(&x));
        let xm = [
            x[0] + 0.5 * dt * x[1],
            x[1] + 0.5 * dt * q1,
            x[2] + 0.5 * dt * x[3],
            x[3] + 0.5 * dt * q2,
        ];
        let (m1, m2) = body.acc_held(&mass, &xm, tau_of(&xm));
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

#[cfg(test)]
mod tests {
    #[test]
    fn mass_terms_of_a_scaled_body_are_those_of_the_scaled_parameter_file() {
        // The predictor's form of a body mass and a centre-of-mass distance that are off
        // must be the robot the simulator builds for them (twip_model's actual_params).
        use twip_model::effects::{Effects, Scale};
        let p = twip_model::Params::thesis();
        let (sm, sl) = (1.13, 0.9);
        let fx = Effects {
            body_mass: Some(Scale { scale: sm }),
            com_distance: Some(Scale { scale: sl }),
            ..Default::default()
        };
        let want = super::Nominal::new(&fx.actual_params(&p));
        let e = crate::effects::EffectParams {
            body_mass_scale: sm,
            com_distance_scale: sl,
            ..Default::default()
        };
        // The predictor's parameter set applies them as the simulator does.
        assert_eq!(e.actual_params(&p).body, fx.actual_params(&p).body);
        let got = super::Nominal::new(&p).terms(&e);
        for (g, w) in [
            (got.h1, want.h1),
            (got.h2, want.h2),
            (got.h3, want.h3),
            (got.a, want.a),
        ] {
            assert!((g / w - 1.0).abs() < 1e-12, "{g} vs {w}");
        }
        assert!((got.h2 / super::Nominal::new(&p).h2 - 1.0).abs() > 0.01);
    }

    #[test]
    fn the_bodies_with_the_mass_matrix_held_over_a_sample_match_the_exact_ones() {
        // Within a sample the tilt moves by about 1e-4 rad (0.1 rad/s): held at the sample's
        // start, the accelerations stay within 1e-5 (relative) of the exact ones; a tilt 0.2
        // rad away shows the hold is not a no-op.
        let p = twip_model::Params::thesis();
        let m = super::Nominal::new(&p);
        for j in [0.0, 0.02] {
            let e = crate::effects::EffectParams {
                tilt_offset: 0.01,
                ..Default::default()
            };
            let body = super::Bodies::new(&m, j, &e);
            for tilt0 in [-0.05, 0.0, 0.03] {
                let held = body.hold(tilt0);
                for dt in [-2e-4, 1e-4, 3e-4] {
                    let x = [0.0, 1.0, tilt0 + dt, 0.5];
                    let (a, b) = (body.acc(&x, 0.7), body.acc_held(&held, &x, 0.7));
                    assert!(
                        (a.0 - b.0).abs() < 1e-5 * (1.0 + a.0.abs())
                            && (a.1 - b.1).abs() < 1e-5 * (1.0 + a.1.abs()),
                        "{a:?} {b:?}"
                    );
                }
                let far = [0.0, 1.0, tilt0 + 0.2, 0.5];
                let (a, b) = (body.acc(&far, 0.7), body.acc_held(&held, &far, 0.7));
                assert!((a.1 - b.1).abs() > 1e-4, "{a:?} {b:?}");
            }
        }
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
