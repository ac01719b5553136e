//! Real polynomials in s (or z), coefficients in ascending powers: `c[0] + c[1]·s + c[2]·s² + …`

use nalgebra::{Complex, DMatrix};

#[derive(Debug, Clone, PartialEq)]
pub struct Poly(pub Vec<f64>);

impl Poly {
    /// From coefficients in descending powers (the way a transfer function is written):
    /// `Poly::desc(&[1.0, 16.0, 128.0])` is s² + 16s + 128.
    pub fn desc(c: &[f64]) -> Poly {
        let mut v: Vec<f64> = c.iter().rev().copied().collect();
        trim(&mut v);
        Poly(v)
    }

    pub fn constant(c: f64) -> Poly {
        Poly(vec![c])
    }

    /// (s − r1)(s − r2)… for real and complex-conjugate roots (the imaginary parts of a
    /// conjugate pair cancel).
    pub fn from_roots(roots: &[Complex<f64>]) -> Poly {
        let mut c = vec![Complex::new(1.0, 0.0)];
        for r in roots {
            let mut next = vec![Complex::new(0.0, 0.0); c.len() + 1];
            for (i, ci) in c.iter().enumerate() {
                next[i + 1] += ci;
                next[i] -= ci * r;
            }
            c = next;
        }
        let mut v: Vec<f64> = c.iter().map(|z| z.re).collect();
        trim(&mut v);
        Poly(v)
    }

    pub fn degree(&self) -> usize {
        self.0.len().saturating_sub(1)
    }

    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&c| c == 0.0)
    }

    /// Coefficient of s^i (0 beyond the degree).
    pub fn coef(&self, i: usize) -> f64 {
        self.0.get(i).copied().unwrap_or(0.0)
    }

    pub fn leading(&self) -> f64 {
        *self.0.last().unwrap_or(&0.0)
    }

    pub fn eval(&self, s: Complex<f64>) -> Complex<f64> {
        self.0
            .iter()
            .rev()
            .fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
    }

    pub fn eval_real(&self, s: f64) -> f64 {
        self.0.iter().rev().fold(0.0, |acc, &c| acc * s + c)
    }

    pub fn add(&self, o: &Poly) -> Poly {
        let n = self.0.len().max(o.0.len());
        let mut v: Vec<f64> = (0..n).map(|i| self.coef(i) + o.coef(i)).collect();
        trim(&mut v);
        Poly(v)
    }

    pub fn scale(&self, k: f64) -> Poly {
        let mut v: Vec<f64> = self.0.iter().map(|c| c * k).collect();
        trim(&mut v);
        Poly(v)
    }

    pub fn mul(&self, o: &Poly) -> Poly {
        if self.0.is_empty() || o.0.is_empty() {
            return Poly(vec![0.0]);
        }
        let mut v = vec![0.0; self.0.len() + o.0.len() - 1];
        for (i, a) in self.0.iter().enumerate() {
            for (j, b) in o.0.iter().enumerate() {
                v[i + j] += a * b;
            }
        }
        trim(&mut v);
        Poly(v)
    }

    pub fn pow(&self, n: usize) -> Poly {
        (0..n).fold(Poly::constant(1.0), |acc, _| acc.mul(self))
    }

    pub fn derivative(&self) -> Poly {
        if self.0.len() <= 1 {
            return Poly(vec![0.0]);
        }
        Poly(
            self.0
                .iter()
                .enumerate()
                .skip(1)
                .map(|(i, c)| c * i as f64)
                .collect(),
        )
    }

    /// Roots, as eigenvalues of the companion matrix, sorted by real part (descending).
    pub fn roots(&self) -> Vec<Complex<f64>> {
        let mut c = self.0.clone();
        trim(&mut c);
        // Roots at zero: strip them exactly (the companion matrix would blur them).
        let zeros = c.iter().take_while(|&&x| x == 0.0).count();
        let c = &c[zeros..];
        let n = c.len().saturating_sub(1);
        let mut out = vec![Complex::new(0.0, 0.0); zeros.min(self.degree())];
        if n > 0 {
            let lead = c[n];
            let mut m = DMatrix::<f64>::zeros(n, n);
            for i in 1..n {
                m[(i, i - 1)] = 1.0;
            }
            for i in 0..n {
                m[(i, n - 1)] = -c[i] / lead;
            }
            out.extend(m.complex_eigenvalues().iter().copied());
        }
        out.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
        out
    }

    /// "s^3 + 2 s + 1" style, highest power first, 4 significant digits.
    pub fn display(&self, var: &str) -> String {
        let mut terms = vec![];
        for (i, &c) in self.0.iter().enumerate().rev() {
            if c == 0.0 {
                continue;
            }
            let mag = format_sig(c.abs());
            let coef = if i > 0 && (c.abs() - 1.0).abs() < 1e-12 {
                String::new()
            } else {
                mag
            };
            let pow = match i {
                0 => String::new(),
                1 => var.to_string(),
                _ => format!("{var}^{i}"),
            };
            let body = match (coef.is_empty(), pow.is_empty()) {
                (true, _) => pow,
                (false, true) => coef,
                (false, false) => format!("{coef} {pow}"),
            };
            let sign = if c < 0.0 { "- " } else { "+ " };
            terms.push(format!("{sign}{body}"));
        }
        if terms.is_empty() {
            return "0".into();
        }
        let s = terms.join(" ");
        s.strip_prefix("+ ")
            .map(str::to_string)
            .unwrap_or_else(|| format!("-{}", &s[2..]))
    }
}

/// Four significant digits, without trailing zeros.
pub fn format_sig(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{v:.3e}");
    }
    let decimals = (3 - mag).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn trim(v: &mut Vec<f64>) {
    while v.len() > 1 && *v.last().unwrap() == 0.0 {
        v.pop();
    }
    if v.is_empty() {
        v.push(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Up to three real roots and one conjugate pair, at most 100 in size, kept 0.5 apart
    /// (close roots are ill-conditioned for any method).
    fn separated_roots() -> impl Strategy<Value = Vec<Complex<f64>>> {
        (
            prop::collection::vec(-100.0..100.0f64, 0..4),
            prop::option::of((-100.0..100.0f64, 0.5..100.0f64)),
        )
            .prop_map(|(reals, pair)| {
                let mut r: Vec<Complex<f64>> =
                    reals.into_iter().map(|x| Complex::new(x, 0.0)).collect();
                if let Some((re, im)) = pair {
                    r.push(Complex::new(re, im));
                    r.push(Complex::new(re, -im));
                }
                r
            })
            .prop_filter("separated", |r| {
                !r.is_empty()
                    && r.iter()
                        .enumerate()
                        .all(|(i, a)| r.iter().skip(i + 1).all(|b| (a - b).norm() >= 0.5))
            })
    }

    proptest! {
        // A fixed seed: the same cases on every run and machine (tests are deterministic).
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(2026),
            ..ProptestConfig::default()
        })]

        /// The roots of the polynomial built from roots are those roots, to a relative 1e-6.
        #[test]
        fn roots_recover_the_roots_a_polynomial_was_built_from(
            roots in separated_roots(),
            gain in prop_oneof![0.001..1000.0f64, -1000.0..-0.001f64],
        ) {
            let p = Poly::from_roots(&roots).scale(gain);
            prop_assert_eq!(p.degree(), roots.len());
            let got = p.roots();
            let scale = roots.iter().map(|r| r.norm()).fold(1.0, f64::max);
            for want in &roots {
                let nearest = got.iter().map(|g| (g - want).norm()).fold(f64::INFINITY, f64::min);
                prop_assert!(nearest < 1e-6 * scale, "{want} not found in {got:?}");
            }
        }
    }

    #[test]
    fn roots_of_known_polynomials() {
        // s² + 16 s + 128 = 0 → −8 ± 8j (the thesis's PID zeros).
        let r = Poly::desc(&[1.0, 16.0, 128.0]).roots();
        assert!((r[0].re + 8.0).abs() < 1e-9 && (r[0].im.abs() - 8.0).abs() < 1e-9);
        // s (s − 2)(s + 3)
        let p = Poly::from_roots(&[
            Complex::new(0.0, 0.0),
            Complex::new(2.0, 0.0),
            Complex::new(-3.0, 0.0),
        ]);
        assert_eq!(p, Poly::desc(&[1.0, 1.0, -6.0, 0.0]));
        let r = p.roots();
        assert!((r[0].re - 2.0).abs() < 1e-9 && r[1].re == 0.0 && (r[2].re + 3.0).abs() < 1e-9);
    }

    #[test]
    fn arithmetic_and_display() {
        let a = Poly::desc(&[1.0, 2.0]);
        let b = Poly::desc(&[1.0, -2.0]);
        assert_eq!(a.mul(&b), Poly::desc(&[1.0, 0.0, -4.0]));
        assert_eq!(a.add(&b), Poly::desc(&[2.0, 0.0]));
        assert_eq!(a.mul(&b).display("s"), "s^2 - 4");
        assert_eq!(
            Poly::desc(&[0.1856, 0.0, -4.676]).display("s"),
            "0.1856 s^2 - 4.676"
        );
        assert_eq!(
            Poly::desc(&[3.0, 1.0, 0.0]).derivative(),
            Poly::desc(&[6.0, 1.0])
        );
        assert_eq!(format_sig(17000.0), "17000");
    }
}
