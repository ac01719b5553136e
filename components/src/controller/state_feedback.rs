use super::ControlLaw;
use crate::plan::{DesignModel, FeedbackState, LqrConfig, ManualConfig, PolePlacementConfig};
use nalgebra::{Complex, DMatrix, DVector};
use twip_model::ModelError;
use twip_model::dynamics::PlantModel;
use twip_model::feedback::{self, Model, StateSet};
use twip_model::linear::LinearModel;
use twip_model::params::Params;

/// τ = −K·x on [θ1, θ1', θ2, θ2'] (zeros where the law does not use a state).
#[derive(Debug, Clone)]
pub struct StateFeedbackLaw {
    pub k: [f64; 4],
    /// The design behind the gains (none for manual gains).
    pub design: Option<FeedbackDesign>,
}

/// What a state-feedback design was computed on, for `twip design`.
#[derive(Debug, Clone)]
pub struct FeedbackDesign {
    pub state: StateSet,
    /// The continuous design model on that state.
    pub model: Model,
    /// Gains on that state.
    pub k: DVector<f64>,
    pub dt: f64,
}

impl FeedbackDesign {
    /// Continuous closed-loop poles eig(A − B·K) of the design model.
    pub fn closed_loop_poles(&self) -> Vec<Complex<f64>> {
        self.model.closed_loop_eigenvalues(&self.k)
    }

    /// Closed-loop poles of the discretised loop, mapped back to s = ln(z)/dt.
    pub fn discrete_closed_loop_poles(&self) -> Vec<Complex<f64>> {
        self.model
            .discretize(self.dt)
            .closed_loop_eigenvalues(&self.k)
            .iter()
            .map(|z| z.ln() / self.dt)
            .collect()
    }
}

/// The continuous design model on a state set: the entered (A, B) if given, else the
/// linearised robot (with or without back-EMF).
pub fn design_model(
    params: &Params,
    design: DesignModel,
    state: FeedbackState,
    entered: (Option<&Vec<Vec<f64>>>, Option<&Vec<f64>>),
) -> Result<Model, ModelError> {
    let set = state.set();
    let n = set.indices().len();
    match entered {
        (Some(a), Some(b)) => {
            if a.len() != n || a.iter().any(|r| r.len() != n) || b.len() != n {
                return Err(ModelError::Numerical(format!(
                    "the entered model must be A {n}×{n} and B {n} for the {state:?} state, got A {}×{} and B {}",
                    a.len(),
                    a.first().map(|r| r.len()).unwrap_or(0),
                    b.len()
                )));
            }
            if a.iter().flatten().chain(b).any(|v| !v.is_finite()) {
                return Err(ModelError::Numerical(
                    "the entered model has non-finite entries".into(),
                ));
            }
            Ok(Model {
                a: DMatrix::from_fn(n, n, |i, j| a[i][j]),
                b: DVector::from_vec(b.clone()),
            })
        }
        (None, None) => {
            let plant = match design {
                DesignModel::Thesis => PlantModel::design(params),
                DesignModel::WithMotors => PlantModel::with_motors(params),
            };
            Ok(Model::from_linear(&LinearModel::upright(&plant), set))
        }
        _ => Err(ModelError::Numerical(
            "an entered model needs both `a` and `b`".into(),
        )),
    }
}

impl StateFeedbackLaw {
    /// Discrete LQR at period dt; Q, R explicit or by Bryson's rule.
    pub fn lqr(params: &Params, cfg: &LqrConfig, dt: f64) -> Result<Self, ModelError> {
        let set = cfg.state.set();
        let idx = set.indices();
        let n = idx.len();
        let model = design_model(
            params,
            cfg.design_model,
            cfg.state,
            (cfg.a.as_ref(), cfg.b.as_ref()),
        )?;
        let q = match &cfg.q {
            Some(rows) => {
                if rows.len() != n || rows.iter().any(|r| r.len() != n) {
                    return Err(ModelError::Numerical(format!(
                        "Q must be {n}×{n} for the {:?} state",
                        cfg.state
                    )));
                }
                DMatrix::from_fn(n, n, |i, j| rows[i][j])
            }
            None => {
                let (q4, _) = feedback::bryson(cfg.max_state, cfg.max_torque_nm)?;
                DMatrix::from_fn(n, n, |i, j| q4[(idx[i], idx[j])])
            }
        };
        let r = match cfg.r {
            Some(r) => r,
            None => 1.0 / (cfg.max_torque_nm * cfg.max_torque_nm),
        };
        let (k, _, _) = feedback::dlqr(&model.discretize(dt), &q, r)?;
        Ok(StateFeedbackLaw {
            k: set.embed(&k),
            design: Some(FeedbackDesign {
                state: set,
                model,
                k,
                dt,
            }),
        })
    }

    /// Places the discretised closed loop's poles at e^{p·dt} for the continuous poles p.
    pub fn pole_placement(
        params: &Params,
        cfg: &PolePlacementConfig,
        dt: f64,
    ) -> Result<Self, ModelError> {
        let set = cfg.state.set();
        let model = design_model(params, cfg.design_model, cfg.state, (None, None))?;
        let poles: Vec<Complex<f64>> = cfg.poles.iter().map(|p| Complex::new(p[0], p[1])).collect();
        feedback::check_poles(&poles, model.dim())?;
        if let Some(p) = poles.iter().find(|p| p.re >= 0.0) {
            return Err(ModelError::Numerical(format!(
                "pole {}{:+}j is not in the left half-plane: the closed loop would be unstable",
                p.re, p.im
            )));
        }
        let k = feedback::place(
            &model.discretize(dt),
            &feedback::to_discrete_poles(&poles, dt),
        )?;
        Ok(StateFeedbackLaw {
            k: set.embed(&k),
            design: Some(FeedbackDesign {
                state: set,
                model,
                k,
                dt,
            }),
        })
    }

    pub fn manual(cfg: &ManualConfig) -> Result<Self, ModelError> {
        if cfg.gains.iter().any(|g| !g.is_finite()) {
            return Err(ModelError::Numerical("manual gains must be finite".into()));
        }
        Ok(StateFeedbackLaw {
            k: cfg.gains,
            design: None,
        })
    }
}

impl ControlLaw for StateFeedbackLaw {
    fn torque(&mut self, _t_s: f64, x: &[f64; 4]) -> f64 {
        -(self.k[0] * x[0] + self.k[1] * x[1] + self.k[2] * x[2] + self.k[3] * x[3])
    }

    fn describe(&self) -> String {
        format!("state feedback τ = −K·x, K = {:.4?}", self.k)
    }

    fn state_gains(&self) -> Option<[f64; 4]> {
        Some(self.k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leaning_forward_drives_forward() {
        let p = Params::thesis();
        let laws = [
            StateFeedbackLaw::lqr(&p, &LqrConfig::default(), 1e-3).unwrap(),
            StateFeedbackLaw::lqr(
                &p,
                &LqrConfig {
                    state: FeedbackState::Balance,
                    ..Default::default()
                },
                1e-3,
            )
            .unwrap(),
            StateFeedbackLaw::pole_placement(&p, &PolePlacementConfig::default(), 1e-3).unwrap(),
        ];
        for mut law in laws {
            assert!(law.k[2] < 0.0, "K = {:?}", law.k);
            assert!(law.torque(0.0, &[0.0, 0.0, 0.05, 0.0]) > 0.0);
        }
    }

    #[test]
    fn pole_placement_hits_the_requested_poles() {
        let p = Params::thesis();
        let law =
            StateFeedbackLaw::pole_placement(&p, &PolePlacementConfig::default(), 1e-3).unwrap();
        let d = law.design.unwrap();
        assert_eq!(law.k[0], 0.0, "balance-only: no wheel-position gain");
        let mut got: Vec<f64> = d
            .discrete_closed_loop_poles()
            .iter()
            .map(|p| p.re)
            .collect();
        got.sort_by(f64::total_cmp);
        for (g, want) in got.iter().zip([-100.0, -10.0, -5.021]) {
            assert!((g - want).abs() < 1e-6 * want.abs(), "{got:?}");
        }
    }

    #[test]
    fn entered_model_must_match_the_state() {
        let p = Params::thesis();
        let cfg = LqrConfig {
            a: Some(vec![vec![0.0; 3]; 3]),
            b: Some(vec![1.0; 3]),
            ..Default::default()
        };
        let e = StateFeedbackLaw::lqr(&p, &cfg, 1e-3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("4×4"), "{e}");
        // Entering the linearised model itself gives the same gains as designing on it.
        let lin = LinearModel::upright(&PlantModel::design(&p));
        let cfg = LqrConfig {
            a: Some(
                (0..4)
                    .map(|i| (0..4).map(|j| lin.a[(i, j)]).collect())
                    .collect(),
            ),
            b: Some(lin.b.iter().copied().collect()),
            ..Default::default()
        };
        let a = StateFeedbackLaw::lqr(&p, &cfg, 1e-3).unwrap();
        let b = StateFeedbackLaw::lqr(&p, &LqrConfig::default(), 1e-3).unwrap();
        for i in 0..4 {
            assert!((a.k[i] - b.k[i]).abs() < 1e-9 * b.k[i].abs().max(1.0));
        }
    }

    #[test]
    fn right_half_plane_poles_are_refused() {
        let cfg = PolePlacementConfig {
            poles: vec![[1.0, 0.0], [-10.0, 0.0], [-5.0, 0.0]],
            ..Default::default()
        };
        let e = StateFeedbackLaw::pole_placement(&Params::thesis(), &cfg, 1e-3).unwrap_err();
        assert!(e.to_string().contains("left half-plane"));
    }
}
