//! The initial-state projection: each window's error less the part a better initial state
//! would remove (variable projection with a prior). The fit's cost.

use crate::effects::EffectParams;
use crate::predictor::Predictor;
use crate::prepared::Prepared;
use crate::rigid::ErrorSums;
use twip_model::Params;

/// Sensitivity of the predicted measurements to the initial state, from the model linearised
/// at upright: S_j = C·Ad^j for every step j of the horizon. Used to take the part of each
/// window's error that a better initial state would remove out of the fit's cost (variable
/// projection with a prior): noisy initial states of an unstable model otherwise bias the fit
/// towards anything that slows the growth of their errors (extra damping, lag, delay). The
/// sensitivity follows the candidate's damping (back-EMF changes the open-loop poles a lot)
/// and the parameter file's values a candidate corrects (mass, centre of mass, the
/// accelerometer's height, the gyro's scale); the other effects act on the input path or
/// leave the linearised model as it is.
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
        p.nominal = p.sensitivity(&EffectParams::default());
        p
    }

    /// The matrices for the effects of `e` that change them: damping on θ1' − θ2' (back-EMF,
    /// viscous friction) over the nominal bearing loss, and the parameter file's values that
    /// are off (the body's mass and centre of mass, the accelerometer's height, the gyro's
    /// scale).
    fn sensitivity(&self, e: &EffectParams) -> Sensitivity {
        use nalgebra::{Matrix4, SMatrix};
        use twip_model::dynamics::PlantModel;
        use twip_model::linear::LinearModel;
        let params = e.actual_params(&self.params);
        let mut plant = PlantModel::design(&params);
        plant.bearing_damping += e.back_emf + e.viscous;
        let lin = LinearModel::upright(&plant);
        let dm = lin.discretize(self.dt);
        let b = &params.body;
        let (r, h, g) = (
            b.wheel_radius_m,
            params.sensors.accel_mount_height_m,
            b.gravity_m_s2,
        );
        // tilt reading ≈ θ2 − (r·θ1'' + h·θ2'')/g; the accelerations are rows 1 and 3 of A.
        let mut c = SMatrix::<f64, 3, 4>::zeros();
        for j in 0..4 {
            c[(0, j)] = -(r * lin.a[(1, j)] + h * lin.a[(3, j)]) / g;
        }
        c[(0, 2)] += 1.0;
        c[(1, 3)] = e.gyro_scale;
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
        p: &Predictor,
        e: &EffectParams,
        i: usize,
        buf: &mut Vec<[f64; 3]>,
    ) -> f64 {
        buf.clear();
        p.window(e, i, sens.s.len(), Some(buf));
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
        p: &Predictor,
        e: &EffectParams,
        i: usize,
        buf: &mut Vec<[f64; 3]>,
    ) -> (f64, ErrorSums) {
        let cost = self.predict_corrected(sens, p, e, i, buf);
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
        let nominal = e.back_emf + e.viscous == 0.0
            && e.body_mass_scale == 1.0
            && e.com_distance_scale == 1.0
            && e.accel_height_offset == 0.0
            && e.gyro_scale == 1.0;
        if nominal {
            std::borrow::Cow::Borrowed(&self.nominal)
        } else {
            std::borrow::Cow::Owned(self.sensitivity(e))
        }
    }

    /// Mean projected cost over windows (two threads), and the corrected error sums.
    pub fn cost_and_sums(
        &self,
        p: &Predictor,
        e: &EffectParams,
        starts: &[usize],
    ) -> (f64, ErrorSums) {
        p.prefetch(e, starts);
        let sens = self.sens_for(e);
        let run = |part: &[usize]| {
            let mut buf = Vec::with_capacity(self.horizon);
            part.iter()
                .fold((0.0, ErrorSums::default()), |(c, mut s), &i| {
                    let (ci, si) = self.window_cost(&sens, p, e, i, &mut buf);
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

    /// Each window's corrected error sums (two threads).
    pub fn window_sums(&self, p: &Predictor, e: &EffectParams, starts: &[usize]) -> Vec<ErrorSums> {
        p.prefetch(e, starts);
        let sens = self.sens_for(e);
        let run = |part: &[usize]| {
            let mut buf = Vec::with_capacity(self.horizon);
            part.iter()
                .map(|&i| self.window_cost(&sens, p, e, i, &mut buf).1)
                .collect::<Vec<_>>()
        };
        if starts.len() < 64 {
            return run(starts);
        }
        let (a, b) = starts.split_at(starts.len() / 2);
        let (mut sa, sb) = std::thread::scope(|sc| {
            let h = sc.spawn(|| run(b));
            (run(a), h.join().expect("projection thread"))
        });
        sa.extend(sb);
        sa
    }

    /// The residuals of window `i` after the best correction of its initial state.
    pub fn corrected_residuals(
        &self,
        p: &Predictor,
        e: &EffectParams,
        i: usize,
        out: &mut Vec<[f64; 3]>,
    ) {
        self.predict_corrected(&self.sens_for(e), p, e, i, out);
    }

    /// Projected cost of each window (the weighted squared error after the initial-state
    /// correction, summed over the window).
    pub fn window_costs(&self, p: &Predictor, e: &EffectParams, starts: &[usize]) -> Vec<f64> {
        p.prefetch(e, starts);
        let sens = self.sens_for(e);
        let mut buf = Vec::with_capacity(self.horizon);
        starts
            .iter()
            .map(|&i| self.window_cost(&sens, p, e, i, &mut buf).0)
            .collect()
    }

    /// Mean projected cost over windows.
    pub fn cost(&self, p: &Predictor, e: &EffectParams, starts: &[usize]) -> f64 {
        self.cost_and_sums(p, e, starts).0
    }
}
