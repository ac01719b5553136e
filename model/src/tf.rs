//! Continuous SISO transfer functions: the thesis's plant and compensators, Tustin
//! discretisation, frequency response and margins, closed-loop poles, step responses.

use crate::ModelError;
use crate::Params;
use crate::poly::Poly;
use nalgebra::{Complex, DMatrix, DVector};

#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    pub num: Poly,
    pub den: Poly,
}

impl TransferFunction {
    /// From coefficients in descending powers. Refuses a zero denominator and an improper
    /// form (more zeros than poles: not realisable without an infinite-bandwidth derivative).
    pub fn new(num_desc: &[f64], den_desc: &[f64]) -> Result<Self, ModelError> {
        let tf = TransferFunction {
            num: Poly::desc(num_desc),
            den: Poly::desc(den_desc),
        };
        if tf.den.is_zero() {
            return Err(ModelError::Numerical(
                "transfer function denominator is zero".into(),
            ));
        }
        if num_desc.iter().chain(den_desc).any(|c| !c.is_finite()) {
            return Err(ModelError::Numerical(
                "transfer function coefficients must be finite".into(),
            ));
        }
        if tf.num.degree() > tf.den.degree() && !tf.num.is_zero() {
            return Err(ModelError::Numerical(format!(
                "transfer function ({}) / ({}) is not proper: numerator degree {} > denominator degree {}",
                tf.num.display("s"),
                tf.den.display("s"),
                tf.num.degree(),
                tf.den.degree()
            )));
        }
        Ok(tf)
    }

    /// Without the properness check (for an ideal PID used only in analysis).
    pub fn raw(num: Poly, den: Poly) -> Self {
        TransferFunction { num, den }
    }

    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        self.num.eval(s) / self.den.eval(s)
    }

    pub fn poles(&self) -> Vec<Complex<f64>> {
        self.den.roots()
    }

    pub fn zeros(&self) -> Vec<Complex<f64>> {
        if self.num.is_zero() {
            vec![]
        } else {
            self.num.roots()
        }
    }

    pub fn series(&self, o: &TransferFunction) -> TransferFunction {
        TransferFunction::raw(self.num.mul(&o.num), self.den.mul(&o.den))
    }

    /// Characteristic polynomial of the loop with this as the open loop L and negative
    /// feedback scaled by k: den + k·num.
    pub fn closed_loop_characteristic(&self, k: f64) -> Poly {
        self.den.add(&self.num.scale(k))
    }

    /// Closed-loop transfer function L/(1 + L) from reference to output.
    pub fn feedback(&self) -> TransferFunction {
        TransferFunction::raw(self.num.clone(), self.closed_loop_characteristic(1.0))
    }

    pub fn display(&self) -> String {
        format!("({}) / ({})", self.num.display("s"), self.den.display("s"))
    }

    /// Tustin (bilinear) discretisation at period dt: s = (2/dt)(z − 1)/(z + 1).
    pub fn tustin(&self, dt: f64) -> Result<DiscreteTf, ModelError> {
        let n = self.den.degree().max(self.num.degree());
        if self.num.degree() > self.den.degree() {
            return Err(ModelError::Numerical(
                "an improper transfer function cannot be discretised".into(),
            ));
        }
        let zm1 = Poly::desc(&[1.0, -1.0]);
        let zp1 = Poly::desc(&[1.0, 1.0]);
        let map = |p: &Poly| {
            (0..=n).fold(Poly::constant(0.0), |acc, i| {
                let term = zm1
                    .pow(i)
                    .mul(&zp1.pow(n - i))
                    .scale(p.coef(i) * (2.0 / dt).powi(i as i32));
                acc.add(&term)
            })
        };
        let (nz, dz) = (map(&self.num), map(&self.den));
        // Coefficients of z^n … z^0 become those of z^0 … z^-n.
        let a0 = dz.coef(n);
        if a0 == 0.0 {
            return Err(ModelError::Numerical(format!(
                "Tustin at dt = {dt} puts a pole at z = −1 (s = ∞)"
            )));
        }
        let b: Vec<f64> = (0..=n).map(|k| nz.coef(n - k) / a0).collect();
        let a: Vec<f64> = (0..=n).map(|k| dz.coef(n - k) / a0).collect();
        Ok(DiscreteTf { b, a, dt })
    }

    /// Controllable canonical realisation (A, B, C, D) of a proper transfer function.
    pub fn state_space(&self) -> (DMatrix<f64>, DVector<f64>, DVector<f64>, f64) {
        let n = self.den.degree();
        let lead = self.den.leading();
        let den: Vec<f64> = (0..=n).map(|i| self.den.coef(i) / lead).collect();
        let num: Vec<f64> = (0..=n).map(|i| self.num.coef(i) / lead).collect();
        let d = num[n];
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n.saturating_sub(1) {
            a[(i, i + 1)] = 1.0;
        }
        for j in 0..n {
            a[(n - 1, j)] = -den[j];
        }
        let mut b = DVector::zeros(n);
        if n > 0 {
            b[n - 1] = 1.0;
        }
        let c = DVector::from_iterator(n, (0..n).map(|j| num[j] - d * den[j]));
        (a, b, c, d)
    }

    /// Response to an input held piecewise constant, sampled every dt (exact ZOH).
    pub fn simulate(&self, input: &[f64], dt: f64) -> Vec<f64> {
        let (a, b, c, d) = self.state_space();
        let n = a.nrows();
        let mut m = DMatrix::zeros(n + 1, n + 1);
        m.view_mut((0, 0), (n, n)).copy_from(&(&a * dt));
        m.view_mut((0, n), (n, 1)).copy_from(&(&b * dt));
        let e = m.exp();
        let ad = e.view((0, 0), (n, n)).into_owned();
        let bd = e.view((0, n), (n, 1)).column(0).into_owned();
        let mut x = DVector::zeros(n);
        input
            .iter()
            .map(|&u| {
                let y = c.dot(&x) + d * u;
                x = &ad * &x + &bd * u;
                y
            })
            .collect()
    }

    /// Magnitude (absolute) and phase (degrees, unwrapped from ω_min up) at each frequency.
    pub fn bode(&self, omegas: &[f64]) -> Vec<(f64, f64, f64)> {
        unwrapped(|w| self.eval(Complex::new(0.0, w)), omegas)
    }

    /// Gain and phase margins of this open loop (negative feedback).
    pub fn margins(&self) -> Margins {
        margins_of(|w| self.eval(Complex::new(0.0, w)))
    }
}

/// Gain and phase margins of an open loop given by its frequency response L(jω), from a log
/// sweep 1e-3…1e5 rad/s refined by bisection.
pub fn margins_of(l: impl Fn(f64) -> Complex<f64>) -> Margins {
    let pts = unwrapped(&l, &log_space(1e-3, 1e5, 4000));
    let mut m = Margins::default();
    for w in pts.windows(2) {
        let ((w0, g0, p0), (w1, g1, p1)) = (w[0], w[1]);
        if (g0 - 1.0) * (g1 - 1.0) <= 0.0 && g0 != g1 {
            let wc = bisect(w0, w1, |x| l(x).norm() - 1.0);
            let ph = p0 + (p1 - p0) * ((wc - w0) / (w1 - w0));
            m.gain_crossovers.push((wc, wrap180(ph + 180.0)));
        }
        // Phase crossing −180° (mod 360).
        let k0 = ((p0 + 180.0) / 360.0).floor();
        let k1 = ((p1 + 180.0) / 360.0).floor();
        if k0 != k1 {
            let target = -180.0 + 360.0 * k0.max(k1);
            let t = (target - p0) / (p1 - p0);
            let wp = w0 + t * (w1 - w0);
            m.phase_crossovers.push((wp, -20.0 * l(wp).norm().log10()));
        }
    }
    m
}

/// Crossovers of an open loop: (ω rad/s, phase margin °) where |L| = 1 and (ω, gain margin dB)
/// where ∠L = −180°. With open-loop poles in the right half-plane these do not decide
/// stability (the Nyquist encirclement count does): see [`crate::tf`] callers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Margins {
    pub gain_crossovers: Vec<(f64, f64)>,
    pub phase_crossovers: Vec<(f64, f64)>,
}

/// (ω, |H|, phase in degrees unwrapped along ω) of a frequency response.
fn unwrapped(h: impl Fn(f64) -> Complex<f64>, omegas: &[f64]) -> Vec<(f64, f64, f64)> {
    let mut prev: Option<f64> = None;
    omegas
        .iter()
        .map(|&w| {
            let v = h(w);
            let mut ph = v.arg().to_degrees();
            if let Some(p) = prev {
                while ph - p > 180.0 {
                    ph -= 360.0;
                }
                while ph - p < -180.0 {
                    ph += 360.0;
                }
            }
            prev = Some(ph);
            (w, v.norm(), ph)
        })
        .collect()
}

fn wrap180(x: f64) -> f64 {
    let mut v = (x + 180.0) % 360.0;
    if v < 0.0 {
        v += 360.0;
    }
    v - 180.0
}

fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    let flo = f(lo);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if (f(mid) > 0.0) == (flo > 0.0) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

pub fn log_space(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let (a, b) = (lo.log10(), hi.log10());
    (0..n)
        .map(|i| 10f64.powf(a + (b - a) * i as f64 / (n - 1) as f64))
        .collect()
}

/// Discrete transfer function in z⁻¹: (b0 + b1 z⁻¹ + …)/(1 + a1 z⁻¹ + …), `a[0] = 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteTf {
    pub b: Vec<f64>,
    pub a: Vec<f64>,
    pub dt: f64,
}

impl DiscreteTf {
    /// Poles in the z-plane.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        // a0 z^n + a1 z^{n-1} + … : ascending coefficients are a reversed.
        Poly(self.a.iter().rev().copied().collect()).roots()
    }
}

/// Runs a discrete transfer function sample by sample (direct form II transposed). The state
/// is allocated once; `step` allocates nothing.
#[derive(Debug, Clone)]
pub struct DiscreteFilter {
    tf: DiscreteTf,
    z: Vec<f64>,
}

impl DiscreteFilter {
    pub fn new(tf: DiscreteTf) -> Self {
        let n = tf.a.len().max(tf.b.len());
        DiscreteFilter {
            z: vec![0.0; n.saturating_sub(1)],
            tf,
        }
    }

    pub fn reset(&mut self) {
        self.z.fill(0.0);
    }

    /// Output for input u, and whether to commit the state update: `commit(y)` returns
    /// false to freeze the state (conditional-integration anti-windup).
    pub fn step_with(&mut self, u: f64, commit: impl FnOnce(f64) -> bool) -> f64 {
        let b = |i: usize| self.tf.b.get(i).copied().unwrap_or(0.0);
        let a = |i: usize| self.tf.a.get(i).copied().unwrap_or(0.0);
        let y = b(0) * u + self.z.first().copied().unwrap_or(0.0);
        if commit(y) {
            let n = self.z.len();
            for i in 0..n {
                let next = if i + 1 < n { self.z[i + 1] } else { 0.0 };
                self.z[i] = next + b(i + 1) * u - a(i + 1) * y;
            }
        }
        y
    }

    pub fn step(&mut self, u: f64) -> f64 {
        self.step_with(u, |_| true)
    }
}

/// The thesis's plant transfer functions θ2/τ (NOTES.md: the checked forms).
pub mod thesis {
    use super::*;

    /// Lossless: −(H1 + H3) / (D s² − a H1).
    pub fn lossless(p: &Params) -> TransferFunction {
        TransferFunction::raw(
            Poly::desc(&[-(p.h1() + p.h3())]),
            Poly::desc(&[p.d(), 0.0, -p.a() * p.h1()]),
        )
    }

    /// With viscous loss c on θ2' − θ1': −(H1 + H3) s / (D s³ + c(H1 + H2 + 2H3) s² − a H1 s − a c).
    pub fn lossy_with(p: &Params, c: f64) -> TransferFunction {
        let (h1, h2, h3, a) = (p.h1(), p.h2(), p.h3(), p.a());
        TransferFunction::raw(
            Poly::desc(&[-(h1 + h3), 0.0]),
            Poly::desc(&[p.d(), c * (h1 + h2 + 2.0 * h3), -a * h1, -a * c]),
        )
    }

    /// With the bearing loss b of Appendix A.
    pub fn lossy(p: &Params) -> TransferFunction {
        lossy_with(p, p.body.bearing_damping_nms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::PlantModel;
    use crate::linear::LinearModel;

    #[test]
    fn lossy_transfer_function_matches_the_state_space_model() {
        let p = Params::thesis();
        let tf = thesis::lossy(&p);
        let lin = LinearModel::upright(&PlantModel::design(&p));
        // θ2/τ from (A, B): C (sI − A)⁻¹ B with C picking θ2, at a few frequencies.
        for w in [0.1, 1.0, 7.0, 50.0] {
            let s = Complex::new(0.0, w);
            let a = lin.a.map(|v| Complex::new(v, 0.0));
            let m = nalgebra::Matrix4::<Complex<f64>>::identity() * s - a;
            let x = m.try_inverse().unwrap() * lin.b.map(|v| Complex::new(v, 0.0));
            let h = tf.eval(s);
            assert!(
                (x[2] - h).norm() < 1e-9 * h.norm().max(1.0),
                "ω {w}: {} vs {h}",
                x[2]
            );
        }
        // Poles: +5.0182, −5.0210, −0.0029373; one zero at the origin (NOTES.md).
        let poles = tf.poles();
        assert!((poles[0].re - 5.0182).abs() < 1e-3 && (poles[2].re + 5.0210).abs() < 1e-3);
        assert!((poles[1].re + 0.0029373).abs() < 1e-6);
        assert_eq!(tf.zeros(), vec![Complex::new(0.0, 0.0)]);
    }

    #[test]
    fn improper_forms_are_refused() {
        // The thesis's PID 17 000 (s² + 16 s + 128)/s has two zeros and one pole.
        let e = TransferFunction::new(&[17_000.0, 272_000.0, 2_176_000.0], &[1.0, 0.0]);
        assert!(e.unwrap_err().to_string().contains("not proper"));
        assert!(TransferFunction::new(&[1.0], &[0.0]).is_err());
    }

    #[test]
    fn tustin_matches_the_continuous_step_response() {
        // Tustin treats the input as linear between samples (from u[−1] = 0 to u[0] = 1), so
        // a step at sample 0 acts like a continuous step half a sample earlier: compare
        // y_d[k] with y_c(k·dt + dt/2).
        let tf = TransferFunction::new(&[0.062, 1.0], &[0.02, 1.0]).unwrap();
        let dt = 1e-3;
        let mut f = DiscreteFilter::new(tf.tustin(dt).unwrap());
        let n = 300;
        let u_half = vec![1.0; 2 * n + 2];
        let exact_half = tf.simulate(&u_half, dt / 2.0);
        let mut worst: f64 = 0.0;
        for k in 0..n {
            let y = f.step(1.0);
            worst = worst.max((y - exact_half[2 * k + 1]).abs());
        }
        // The response spans 1…3.1; the discretisation error is O(dt²).
        assert!(worst < 2e-3, "worst deviation {worst}");
    }

    #[test]
    fn margins_of_a_known_loop() {
        // L = 1/(s (s + 1)): |L| = 1 at ω ≈ 0.786, phase margin ≈ 51.8°; no phase crossover.
        let l = TransferFunction::new(&[1.0], &[1.0, 1.0, 0.0]).unwrap();
        let m = l.margins();
        assert_eq!(m.gain_crossovers.len(), 1);
        let (w, pm) = m.gain_crossovers[0];
        assert!(
            (w - 0.786).abs() < 1e-3 && (pm - 51.8).abs() < 0.1,
            "{w} {pm}"
        );
        assert!(m.phase_crossovers.is_empty());
        // L = 1/(s + 1)³: phase −180° at ω = √3, |L| = 1/8 → gain margin 18.06 dB.
        let l = TransferFunction::new(&[1.0], &[1.0, 3.0, 3.0, 1.0]).unwrap();
        let m = l.margins();
        let (w, gm) = m.phase_crossovers[0];
        assert!(
            (w - 3f64.sqrt()).abs() < 1e-2 && (gm - 18.06).abs() < 0.05,
            "{w} {gm}"
        );
    }
}
