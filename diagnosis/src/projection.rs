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
    rotor: RotorStart,
    /// The costs computed so far (see [`CostMemo`]).
    memo: CostMemo,
}

/// The projected costs already computed, by parameters and windows. The fits ask for the same
/// point again and again: a coordinate pass starts where the last one ended, a re-fit's grid
/// meets the selection's, the profile of a pair ends at the model's own point (measured: 8 % of
/// a 60 s log's evaluations repeat one already made). A hit returns the very numbers the
/// evaluation gave, so nothing downstream changes. Behind a lock: the drift search fits blocks
/// from two threads.
#[derive(Default)]
struct CostMemo(std::sync::Mutex<Vec<MemoEntry>>);

/// A memo entry: the parameters' bits, the windows, and the cost with its error sums.
type MemoEntry = ([u64; 16], Vec<usize>, (f64, ErrorSums));

/// Entries kept (the oldest dropped first): a fit's repeats lie within a few dozen
/// evaluations of each other.
const MEMO_ENTRIES: usize = 256;

impl CostMemo {
    fn get(&self, key: &[u64; 16], starts: &[usize]) -> Option<(f64, ErrorSums)> {
        let memo = self.0.lock().unwrap_or_else(|p| p.into_inner());
        memo.iter()
            .rev()
            .find(|(k, s, _)| k == key && s.as_slice() == starts)
            .map(|(_, _, v)| *v)
    }

    fn put(&self, key: [u64; 16], starts: &[usize], value: (f64, ErrorSums)) {
        let mut memo = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if memo.len() == MEMO_ENTRIES {
            memo.remove(0);
        }
        memo.push((key, starts.to_vec(), value));
    }
}

impl Clone for CostMemo {
    /// A clone starts empty (a projection with another rotor start has other costs).
    fn clone(&self) -> Self {
        CostMemo::default()
    }
}

impl std::fmt::Debug for CostMemo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("CostMemo")
    }
}

/// Where a gear gap's rotor starts each window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RotorStart {
    /// At the observer's estimate: one prediction per window (the fit and the selection).
    Observer,
    /// At the best of the observer's estimate and [`ROTOR_STARTS`] over the gap, by the
    /// window's own projected cost: the rotor's initial state corrected as the bodies' is
    /// (the assessment). No sensor sees the rotor, and the observer, which sees it only
    /// through the contacts' torques, places it within a fraction of the gap at best: a
    /// window that starts it misplaced mispredicts every impact that follows, which is the
    /// model's initial state and not its physics.
    Corrected,
}

/// The rotor starts tried besides the observer's ([`RotorStart::Corrected`]): the gap at
/// these fractions of its half-width, each at the observer's gap rate and at rest on the
/// wheel, and the observer's place at rest. The best is then refined in three rounds, with
/// steps of a quarter, an eighth and a sixteenth of the half-width in the place and 0.2,
/// 0.1 and 0.05 rad/s in the rate (the first round's places can repeat the grid's).
pub const ROTOR_STARTS: [f64; 9] = [-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0];
/// The grid's step, in half-widths of the gap.
const ROTOR_STARTS_STEP: f64 = 0.25;
/// The first step of the refinement in the gap rate, rad/s (a rotor crosses a gap of a few
/// centiradians in tens of milliseconds).
const ROTOR_RATE_STEP: f64 = 0.2;
/// Halvings of the refinement's steps.
const ROTOR_REFINE_STEPS: usize = 3;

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
            rotor: RotorStart::Observer,
            memo: CostMemo::default(),
        };
        p.nominal = p.sensitivity(&EffectParams::default());
        p
    }

    /// The same projection with a gear gap's rotor start corrected per window too
    /// ([`RotorStart::Corrected`]).
    pub fn rotor_corrected(&self) -> Self {
        InitProjection {
            rotor: RotorStart::Corrected,
            ..self.clone()
        }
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
        let cost = Self::correct(&self.w, sens, buf);
        if self.rotor == RotorStart::Observer || e.backlash <= 0.0 {
            return cost;
        }
        let [g, rate] = p.rotor_estimate(e, i);
        let half = 0.5 * e.backlash;
        let mut trial = Vec::with_capacity(buf.len());
        let mut best = (cost, [g, rate]);
        let mut try_start =
            |rotor: [f64; 2], buf: &mut Vec<[f64; 3]>, best: &mut (f64, [f64; 2])| {
                trial.clear();
                p.window_with_rotor(e, i, sens.s.len(), rotor, Some(&mut trial));
                // A prediction that diverged (it stops early, its last residual not finite)
                // costs infinity in `correct`: never the best, and any start that does not
                // diverge beats an observer's start that did.
                let c = Self::correct(&self.w, sens, &mut trial);
                if c < best.0 {
                    *best = (c, rotor);
                    std::mem::swap(buf, &mut trial);
                }
            };
        // The grid over the gap, at the observer's rate and at rest on the wheel, and the
        // observer's place at rest; then the best of them refined, place and rate in turn,
        // by halving steps.
        for f in ROTOR_STARTS {
            try_start([f * half, rate], buf, &mut best);
            try_start([f * half, 0.0], buf, &mut best);
        }
        try_start([g, 0.0], buf, &mut best);
        for k in 0..ROTOR_REFINE_STEPS {
            let scale = 0.5f64.powi(k as i32);
            let step = ROTOR_STARTS_STEP * half * scale;
            for rotor in [[best.1[0] - step, best.1[1]], [best.1[0] + step, best.1[1]]] {
                try_start(rotor, buf, &mut best);
            }
            let step = ROTOR_RATE_STEP * scale;
            for rotor in [[best.1[0], best.1[1] - step], [best.1[0], best.1[1] + step]] {
                try_start(rotor, buf, &mut best);
            }
        }
        best.0
    }

    /// Corrects the residuals `buf` of a window in place for the best initial state of the
    /// bodies; returns the projected cost, infinite for a prediction that diverged (its
    /// residuals are not finite; `max` would otherwise turn the NaN into a cost of 0).
    fn correct(w: &[f64; 3], sens: &Sensitivity, buf: &mut [[f64; 3]]) -> f64 {
        let mut b = nalgebra::Vector4::<f64>::zeros();
        let mut c = 0.0;
        for (j, r) in buf.iter().enumerate() {
            let wr = nalgebra::Vector3::new(w[0] * r[0], w[1] * r[1], w[2] * r[2]);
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
        let cost = c - b.dot(&dx);
        if cost.is_finite() {
            cost.max(0.0)
        } else {
            f64::INFINITY
        }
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
        let key = e.bits();
        if let Some(hit) = self.memo.get(&key, starts) {
            return hit;
        }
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
        let value = ((ca + cb) / sa.n.max(1) as f64, sa);
        self.memo.put(key, starts, value);
        value
    }

    /// Each window's corrected error sums (two threads).
    pub fn window_sums(&self, p: &Predictor, e: &EffectParams, starts: &[usize]) -> Vec<ErrorSums> {
        self.window_sums_and_costs(p, e, starts)
            .into_iter()
            .map(|(_, s)| s)
            .collect()
    }

    /// Each window's projected cost and corrected error sums (two threads).
    fn window_sums_and_costs(
        &self,
        p: &Predictor,
        e: &EffectParams,
        starts: &[usize],
    ) -> Vec<(f64, ErrorSums)> {
        p.prefetch(e, starts);
        let sens = self.sens_for(e);
        let run = |part: &[usize]| {
            let mut buf = Vec::with_capacity(self.horizon);
            part.iter()
                .map(|&i| self.window_cost(&sens, p, e, i, &mut buf))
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
        self.window_sums_and_costs(p, e, starts)
            .into_iter()
            .map(|(c, _)| c)
            .collect()
    }

    /// Mean projected cost over windows.
    pub fn cost(&self, p: &Predictor, e: &EffectParams, starts: &[usize]) -> f64 {
        self.cost_and_sums(p, e, starts).0
    }
}
