//! State-feedback design of any dimension: LQR (discrete Riccati by doubling) and pole
//! placement (Ackermann), on the full state [θ1, θ1', θ2, θ2'] or the balance-only state.
//!
//! Balance-only state. θ1 does not enter the dynamics (the θ1 column of A is zero), so the
//! third-order model on [θ1', θ2, θ2'] carries exactly the lossy transfer function θ2/τ with
//! its three poles — the system the thesis designs on in §5.1. The thesis's own coordinates
//! (its "θ2'', θ2', θ2") are the controllable canonical form of that transfer function, whose
//! states are derivatives of a partial state ξ with θ2 = ((H1 + H3)/D)·ξ', not of θ2; we design
//! on physical states and convert gains only for comparison.

use crate::ModelError;
use nalgebra::{Complex, DMatrix, DVector};

/// A continuous linear model of any dimension, dx/dt = A x + B u.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
}

/// Which state the feedback uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateSet {
    /// [θ1, θ1', θ2, θ2'].
    Full,
    /// [θ1', θ2, θ2'] (no wheel position).
    Balance,
}

impl StateSet {
    /// Indices into the full state.
    pub fn indices(self) -> &'static [usize] {
        match self {
            StateSet::Full => &[0, 1, 2, 3],
            StateSet::Balance => &[1, 2, 3],
        }
    }

    /// Gains on this state set, as gains on the full state (zeros elsewhere).
    pub fn embed(self, k: &DVector<f64>) -> [f64; 4] {
        let mut full = [0.0; 4];
        for (j, &i) in self.indices().iter().enumerate() {
            full[i] = k[j];
        }
        full
    }
}

impl Model {
    pub fn from_linear(lin: &crate::linear::LinearModel, set: StateSet) -> Model {
        let idx = set.indices();
        let n = idx.len();
        Model {
            a: DMatrix::from_fn(n, n, |i, j| lin.a[(idx[i], idx[j])]),
            b: DVector::from_fn(n, |i, _| lin.b[idx[i]]),
        }
    }

    pub fn dim(&self) -> usize {
        self.a.nrows()
    }

    /// Exact zero-order-hold discretisation.
    pub fn discretize(&self, dt: f64) -> Model {
        let n = self.dim();
        let mut m = DMatrix::zeros(n + 1, n + 1);
        m.view_mut((0, 0), (n, n)).copy_from(&(&self.a * dt));
        m.view_mut((0, n), (n, 1)).copy_from(&(&self.b * dt));
        let e = m.exp();
        Model {
            a: e.view((0, 0), (n, n)).into_owned(),
            b: e.view((0, n), (n, 1)).column(0).into_owned(),
        }
    }

    pub fn controllability(&self) -> DMatrix<f64> {
        let n = self.dim();
        let mut c = DMatrix::zeros(n, n);
        let mut col = self.b.clone();
        for i in 0..n {
            c.set_column(i, &col);
            col = &self.a * col;
        }
        c
    }

    ///
    /// Scale-aware: the test runs on the model shifted and scaled to unit size (see
    /// [`Model::normalised`]), whose Krylov columns are as well separated at a 100 kHz ZOH
    /// model (A ≈ I + A_c·dt, B ≈ B_c·dt) as for the continuous one. On the raw discrete
    /// model the columns B, A·B, … differ only in terms of order dt, dt², dt³, and above
    /// ≈ 3 kHz a rank test took them for dependent.
    pub fn is_controllable(&self) -> bool {
        let (m, _, _) = self.normalised();
        let mut c = m.controllability();
        for mut col in c.column_iter_mut() {
            let norm = col.norm();
            if norm > 0.0 {
                col /= norm;
            }
        }
        c.rank(1e-10) == self.dim()
    }

    /// (Ã, B̃, σ, h) with A = σ·I + h·Ã, B = h·B̃ and ‖Ã‖ = 1 (σ the mean eigenvalue,
    /// trace/n): the same Krylov spaces and, for feedback u = −K·x, eig(A − B·K) = σ + h·
    /// eig(Ã − B̃·K). A discrete model at a high rate is I plus a small matrix; this takes
    /// the I out and scales the rest up, so its numerics do not depend on the rate.
    pub fn normalised(&self) -> (Model, f64, f64) {
        let n = self.dim();
        let sigma = self.a.trace() / n as f64;
        let shifted = &self.a - DMatrix::<f64>::identity(n, n) * sigma;
        let h = shifted.norm();
        let h = if h > 0.0 && h.is_finite() { h } else { 1.0 };
        (
            Model {
                a: shifted / h,
                b: &self.b / h,
            },
            sigma,
            h,
        )
    }

    /// Eigenvalues of A − B·K, sorted by real part (descending).
    pub fn closed_loop_eigenvalues(&self, k: &DVector<f64>) -> Vec<Complex<f64>> {
        let acl = &self.a - &self.b * k.transpose();
        let mut v: Vec<Complex<f64>> = acl.complex_eigenvalues().iter().copied().collect();
        v.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
        v
    }

    /// The loop broken at the plant input: L(jω) = K (jωI − A)⁻¹ B.
    pub fn loop_gain(&self, k: &DVector<f64>, w: f64) -> Complex<f64> {
        let n = self.dim();
        let m = DMatrix::<Complex<f64>>::from_fn(n, n, |i, j| {
            let d = if i == j {
                Complex::new(0.0, w)
            } else {
                Complex::new(0.0, 0.0)
            };
            d - Complex::new(self.a[(i, j)], 0.0)
        });
        let b = self.b.map(|v| Complex::new(v, 0.0));
        match m.lu().solve(&b) {
            Some(x) => k.iter().zip(x.iter()).map(|(k, x)| x * *k).sum(),
            None => Complex::new(f64::INFINITY, 0.0),
        }
    }
}

/// Bryson's rule on the full state [θ1, θ1', θ2, θ2']: Q = diag(1/x_max²), R = 1/u_max².
pub fn bryson(x_max: [f64; 4], u_max: f64) -> Result<(DMatrix<f64>, f64), ModelError> {
    if x_max
        .iter()
        .chain([u_max].iter())
        .any(|v| !(v.is_finite() && *v > 0.0))
    {
        return Err(ModelError::Numerical(format!(
            "Bryson's rule needs finite maxima > 0, got state {x_max:?} and input {u_max}"
        )));
    }
    let q = DMatrix::from_diagonal(&DVector::from_iterator(
        4,
        x_max.iter().map(|m| 1.0 / (m * m)),
    ));
    Ok((q, 1.0 / (u_max * u_max)))
}

/// Solves the discrete Riccati equation of (Ad, Bd, Q, R) and returns (K, P, relative
/// residual); u = −K·x.
pub fn dlqr(
    d: &Model,
    q: &DMatrix<f64>,
    r: f64,
) -> Result<(DVector<f64>, DMatrix<f64>, f64), ModelError> {
    let n = d.dim();
    if q.nrows() != n || q.ncols() != n {
        return Err(ModelError::Numerical(format!(
            "Q must be {n}×{n} for this state, got {}×{}",
            q.nrows(),
            q.ncols()
        )));
    }
    if !(r.is_finite() && r > 0.0) {
        return Err(ModelError::Numerical(format!(
            "R must be positive definite (a number > 0), got {r}"
        )));
    }
    if !q.iter().all(|v| v.is_finite())
        || (q - q.transpose()).abs().max() > 1e-9 * q.abs().max().max(1.0)
    {
        return Err(ModelError::Numerical("Q must be symmetric".into()));
    }
    let min_eig = q.clone().symmetric_eigenvalues().min();
    if min_eig < -1e-12 * q.abs().max().max(1.0) {
        return Err(ModelError::Numerical(format!(
            "Q must be positive semi-definite; its smallest eigenvalue is {min_eig:.3e}"
        )));
    }
    if !d.is_controllable() {
        return Err(ModelError::Numerical(
            "(A, B) is not controllable: no state feedback can place all its poles".into(),
        ));
    }
    // Structure-preserving doubling: A0 = A, G0 = B R⁻¹ Bᵀ, H0 = Q; W = I + G H;
    // A ← A W⁻¹ A, G ← G + A W⁻¹ G Aᵀ, H ← H + Aᵀ H W⁻¹ A; H → P (quadratic convergence).
    let (a, b) = (&d.a, &d.b);
    let mut ak = a.clone();
    let mut gk = b * b.transpose() / r;
    let mut hk = q.clone();
    let i = DMatrix::<f64>::identity(n, n);
    for _ in 0..100 {
        let w = &i + &gk * &hk;
        let winv = w
            .try_inverse()
            .ok_or_else(|| ModelError::Numerical("Riccati iteration became singular".into()))?;
        let a_next = &ak * &winv * &ak;
        let g_next = &gk + &ak * &winv * &gk * ak.transpose();
        let h_next = &hk + ak.transpose() * &hk * &winv * &ak;
        let change = (&h_next - &hk).abs().max() / h_next.abs().max().max(1.0);
        ak = a_next;
        gk = (&g_next + g_next.transpose()) * 0.5;
        hk = (&h_next + h_next.transpose()) * 0.5;
        if change < 1e-15 {
            break;
        }
    }
    let p = hk;
    let s = r + (b.transpose() * &p * b)[(0, 0)];
    let k = (b.transpose() * &p * a).transpose() / s;
    let pb = a.transpose() * &p * b;
    let res = a.transpose() * &p * a - &p - &pb * pb.transpose() / s + q;
    let residual = res.abs().max() / p.abs().max().max(1.0);
    if !residual.is_finite() || residual > 1e-8 {
        return Err(ModelError::Numerical(format!(
            "Riccati equation did not converge (relative residual {residual:.2e})"
        )));
    }
    Ok((k, p, residual))
}

/// Checks that poles can be the eigenvalues of a real matrix: finite, and complex ones in
/// conjugate pairs.
pub fn check_poles(poles: &[Complex<f64>], n: usize) -> Result<(), ModelError> {
    if poles.len() != n {
        return Err(ModelError::Numerical(format!(
            "{} poles given for a {n}-state model: name exactly {n}",
            poles.len()
        )));
    }
    for p in poles {
        if !(p.re.is_finite() && p.im.is_finite()) {
            return Err(ModelError::Numerical(format!("pole {p} is not finite")));
        }
        if p.im != 0.0 {
            let pairs = poles
                .iter()
                .filter(|q| (q.re - p.re).abs() < 1e-9 && (q.im + p.im).abs() < 1e-9)
                .count();
            let same = poles
                .iter()
                .filter(|q| (q.re - p.re).abs() < 1e-9 && (q.im - p.im).abs() < 1e-9)
                .count();
            if pairs != same {
                return Err(ModelError::Numerical(format!(
                    "complex pole {}{:+}j has no conjugate: a real controller can only place conjugate pairs",
                    p.re, p.im
                )));
            }
        }
    }
    Ok(())
}

/// Ackermann's formula: K with eig(A − B K) = poles (for a continuous model pass continuous
/// poles; for a discrete one, z-plane poles).
pub fn place(m: &Model, poles: &[Complex<f64>]) -> Result<DVector<f64>, ModelError> {
    let n = m.dim();
    check_poles(poles, n)?;
    if !m.is_controllable() {
        return Err(ModelError::Numerical(
            "(A, B) is not controllable: these poles cannot be placed".into(),
        ));
    }
    // Ackermann on the normalised model (the same K: A − B·K = σ·I + h·(Ã − B̃·K)), whose
    // controllability matrix is as well conditioned at any control rate.
    let (norm, sigma, h) = m.normalised();
    let shifted: Vec<Complex<f64>> = poles.iter().map(|p| (p - sigma) / h).collect();
    let phi = crate::poly::Poly::from_roots(&shifted);
    // φ(Ã) = Σ c_i Ã^i.
    let mut pa = DMatrix::<f64>::zeros(n, n);
    let mut ai = DMatrix::<f64>::identity(n, n);
    for i in 0..=n {
        pa += &ai * phi.coef(i);
        ai = &ai * &norm.a;
    }
    let cinv = norm
        .controllability()
        .try_inverse()
        .ok_or_else(|| ModelError::Numerical("controllability matrix is singular".into()))?;
    let mut en = DVector::<f64>::zeros(n);
    en[n - 1] = 1.0;
    let k = (en.transpose() * cinv * pa).transpose();
    // Verify: numerically ill-conditioned placements are refused instead of returned wrong.
    let got = m.closed_loop_eigenvalues(&k);
    let mut want: Vec<Complex<f64>> = poles.to_vec();
    want.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    let scale = want.iter().map(|p| p.norm()).fold(1.0, f64::max);
    let worst = got
        .iter()
        .map(|g| {
            want.iter()
                .map(|w| (g - w).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    if worst > 1e-6 * scale {
        return Err(ModelError::Numerical(format!(
            "pole placement is numerically ill-conditioned here (placed poles off by {worst:.2e})"
        )));
    }
    Ok(k)
}

/// Continuous poles → discrete poles at period dt (z = e^{s·dt}).
pub fn to_discrete_poles(poles: &[Complex<f64>], dt: f64) -> Vec<Complex<f64>> {
    poles.iter().map(|p| (p * dt).exp()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Params;
    use crate::dynamics::PlantModel;
    use crate::linear::LinearModel;

    fn balance() -> Model {
        Model::from_linear(
            &LinearModel::upright(&PlantModel::design(&Params::thesis())),
            StateSet::Balance,
        )
    }

    #[test]
    fn balance_model_has_the_three_poles_of_the_lossy_transfer_function() {
        let m = balance();
        let mut e: Vec<f64> = m.a.complex_eigenvalues().iter().map(|c| c.re).collect();
        e.sort_by(|a, b| b.total_cmp(a));
        assert!((e[0] - 5.0182).abs() < 1e-3 && (e[1] + 0.0029373).abs() < 1e-6);
        assert!((e[2] + 5.0210).abs() < 1e-3);
    }

    #[test]
    fn placement_puts_the_poles_where_asked_continuous_and_discrete() {
        let m = balance();
        let poles = [
            Complex::new(-100.0, 0.0),
            Complex::new(-10.0, 0.0),
            Complex::new(-5.021, 0.0),
        ];
        let k = place(&m, &poles).unwrap();
        let got = m.closed_loop_eigenvalues(&k);
        assert!((got[0].re + 5.021).abs() < 1e-6 && (got[2].re + 100.0).abs() < 1e-6);
        let d = m.discretize(1e-3);
        let zp = to_discrete_poles(&poles, 1e-3);
        let kd = place(&d, &zp).unwrap();
        assert!(
            d.closed_loop_eigenvalues(&kd)
                .iter()
                .all(|z| z.norm() < 1.0)
        );
    }

    /// The ZOH model's input matrix shrinks with dt and A tends to I: at 3 kHz and above a
    /// raw rank test called the robot uncontrollable. Controllability, placement and LQR
    /// must hold at every rate a launch file allows, and an uncontrollable model must still
    /// be refused at those rates.
    #[test]
    fn design_is_rate_independent_up_to_100_khz() {
        let full = Model::from_linear(
            &LinearModel::upright(&PlantModel::design(&Params::thesis())),
            StateSet::Full,
        );
        let poles = [
            Complex::new(-100.0, 0.0),
            Complex::new(-10.0, 0.0),
            Complex::new(-5.021, 0.0),
        ];
        for hz in [100.0, 1e3, 3e3, 1e4, 3e4, 1e5] {
            let dt = 1.0 / hz;
            let d = balance().discretize(dt);
            assert!(d.is_controllable(), "{hz} Hz");
            let kd = place(&d, &to_discrete_poles(&poles, dt)).unwrap();
            let mut got: Vec<f64> = d
                .closed_loop_eigenvalues(&kd)
                .iter()
                .map(|z| z.ln().re / dt)
                .collect();
            got.sort_by(f64::total_cmp);
            for (g, w) in got.iter().zip([-100.0, -10.0, -5.021]) {
                assert!((g - w).abs() < 1e-3 * w.abs(), "{hz} Hz: {got:?}");
            }
            let fd = full.discretize(dt);
            assert!(fd.is_controllable(), "{hz} Hz");
            let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 1.0, 400.0, 4.0]));
            let (k, _, _) = dlqr(&fd, &q, 0.16).unwrap();
            assert!(
                fd.closed_loop_eigenvalues(&k)
                    .iter()
                    .all(|z| z.norm() < 1.0),
                "{hz} Hz"
            );
            // The wheel angle does not feed the tilt; with the input cut off from it (B's
            // wheel-acceleration row zero and nothing coupling back) the model loses rank.
            let mut cut = fd.clone();
            cut.a
                .set_row(0, &nalgebra::RowDVector::from_vec(vec![1.0, 0.0, 0.0, 0.0]));
            cut.a[(1, 0)] = 0.0;
            cut.a[(2, 0)] = 0.0;
            cut.a[(3, 0)] = 0.0;
            cut.b[0] = 0.0;
            assert!(!cut.is_controllable(), "{hz} Hz: θ1 unreachable");
        }
    }

    /// A known answer: a scalar integrator x' = u discretised at dt = 1 (a = b = 1) with
    /// Q = R = 1 has P² − P − 1 = 0, P the golden ratio, K = P/(1 + P). The other states are
    /// weakly coupled so the pair stays controllable.
    #[test]
    fn dlqr_matches_the_golden_ratio_of_the_scalar_integrator() {
        let mut a = DMatrix::identity(4, 4) * 0.5;
        a[(0, 0)] = 1.0;
        a[(1, 0)] = 1.0;
        a[(2, 1)] = 1.0;
        a[(3, 2)] = 1.0;
        let m = Model {
            a,
            b: DVector::from_vec(vec![1.0, 0.0, 0.0, 0.0]),
        };
        let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.0, 0.0, 0.0]));
        let (k, p, residual) = dlqr(&m, &q, 1.0).unwrap();
        let phi = (1.0 + 5f64.sqrt()) / 2.0;
        assert!((p[(0, 0)] - phi).abs() < 1e-12, "P00 {}", p[(0, 0)]);
        assert!((k[0] - phi / (1.0 + phi)).abs() < 1e-12);
        assert!(residual < 1e-12);
    }

    /// Designed as the thesis did (no back-EMF) and applied to the nonlinear robot as built,
    /// through the torque limit and the motors' voltage drive: it balances from 0.05 rad.
    #[test]
    fn lqr_on_the_thesis_model_balances_the_nonlinear_robot_with_motors() {
        use crate::dynamics::{Inputs, State};
        let p = Params::thesis();
        let full = Model::from_linear(
            &LinearModel::upright(&PlantModel::design(&p)),
            StateSet::Full,
        );
        let (q, r) = bryson([1.0, 5.0, 0.05, 0.5], 2.5).unwrap();
        let (k, _, _) = dlqr(&full.discretize(1e-3), &q, r).unwrap();
        let plant = PlantModel::with_motors(&p);
        let gain = p.motor.count as f64 * p.motor.torque_constant_nm_a / p.motor.resistance_ohm;
        let mut x = State::new(0.0, 0.0, 0.05, 0.0);
        let mut max_tilt: f64 = 0.0;
        for _ in 0..5_000 {
            let tau = (-(k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3])).clamp(-2.5, 2.5);
            let v = tau / gain;
            x = plant.rk4_step(
                &x,
                &Inputs {
                    voltage_v: [v, v],
                    ..Default::default()
                },
                1e-3,
            );
            max_tilt = max_tilt.max(x[2].abs());
        }
        assert!(max_tilt < 0.06, "max tilt {max_tilt}");
        assert!(x[2].abs() < 1e-3 && x[3].abs() < 1e-2, "final {x}");
        assert!(bryson([1.0, 0.0, 1.0, 1.0], 1.0).is_err());
        assert!(bryson([1.0, 1.0, 1.0, 1.0], f64::NAN).is_err());
    }

    #[test]
    fn unplaceable_poles_are_refused() {
        let m = balance();
        let lonely = [
            Complex::new(-1.0, 2.0),
            Complex::new(-10.0, 0.0),
            Complex::new(-5.0, 0.0),
        ];
        assert!(
            place(&m, &lonely)
                .unwrap_err()
                .to_string()
                .contains("conjugate")
        );
        assert!(place(&m, &lonely[1..]).is_err());
        let unctrl = Model {
            a: DMatrix::identity(2, 2),
            b: DVector::from_vec(vec![1.0, 0.0]),
        };
        let p = [Complex::new(-1.0, 0.0), Complex::new(-2.0, 0.0)];
        assert!(
            place(&unctrl, &p)
                .unwrap_err()
                .to_string()
                .contains("not controllable")
        );
    }

    #[test]
    fn dlqr_of_any_dimension_solves_the_riccati_equation() {
        let d = balance().discretize(1e-3);
        let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0 / 25.0, 400.0, 4.0]));
        let (k, _, res) = dlqr(&d, &q, 0.16).unwrap();
        assert!(res < 1e-9, "residual {res}");
        assert!(d.closed_loop_eigenvalues(&k).iter().all(|z| z.norm() < 1.0));
        let bad = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, -1.0, 1.0]));
        assert!(
            dlqr(&d, &bad, 1.0)
                .unwrap_err()
                .to_string()
                .contains("semi-definite")
        );
        assert!(
            dlqr(&d, &q, 0.0)
                .unwrap_err()
                .to_string()
                .contains("positive definite")
        );
    }
}
