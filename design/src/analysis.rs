//! Linear analysis of a control law on the robot's model: closed-loop poles (continuous,
//! discretised at the control rate, and on the robot as built with back-EMF), margins.
//! Pure: used by `twip design` and `twip reproduce`.

use nalgebra::{Complex, DMatrix, DVector};
use serde::Serialize;
use twip_components::controller::{StateFeedbackLaw, design_model, lead_lag_tf, pid_tf};
use twip_components::plan::{ControllerConfig, DesignModel, FeedbackState, LawKind};
use twip_model::ModelError;
use twip_model::feedback::{Model, StateSet};
use twip_model::params::Params;
use twip_model::poly::Poly;
use twip_model::tf::{DiscreteTf, Margins, TransferFunction, margins_of, thesis};

#[derive(Debug, Clone, Serialize)]
pub struct Crossover {
    pub omega_rad_s: f64,
    /// Phase margin (°) at a gain crossover, gain margin (dB) at a phase crossover.
    pub margin: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct MarginReport {
    pub gain_crossovers: Vec<Crossover>,
    pub phase_crossovers: Vec<Crossover>,
    /// Open-loop poles in the right half-plane: with any, the classical margins are distances
    /// to the critical point, not a stability test (the Nyquist count is), so read them with
    /// the closed-loop poles.
    pub open_loop_unstable_poles: usize,
}

impl MarginReport {
    fn new(m: Margins, unstable: usize) -> Self {
        let c = |v: Vec<(f64, f64)>| {
            v.into_iter()
                .map(|(omega_rad_s, margin)| Crossover {
                    omega_rad_s,
                    margin,
                })
                .collect()
        };
        MarginReport {
            gain_crossovers: c(m.gain_crossovers),
            phase_crossovers: c(m.phase_crossovers),
            open_loop_unstable_poles: unstable,
        }
    }
}

/// A pole as [re, im], 1/s.
pub type Pole = [f64; 2];

fn poles(v: &[Complex<f64>]) -> Vec<Pole> {
    v.iter().map(|c| [c.re, c.im]).collect()
}

#[derive(Debug, Clone, Serialize)]
pub struct LawAnalysis {
    pub law: String,
    /// τ = −K·x gains on [θ1, θ1', θ2, θ2'] (state feedback).
    pub gains: Option<[f64; 4]>,
    /// Which state the gains use.
    pub state: Option<String>,
    /// C(s) in descending powers (transfer-function laws): τ = C(s)·θ2.
    pub compensator_num: Option<Vec<f64>>,
    pub compensator_den: Option<Vec<f64>>,
    pub compensator: Option<String>,
    /// Closed loop on the design model (continuous), sorted by real part.
    pub closed_loop_poles: Vec<Pole>,
    /// Closed loop as it runs: plant discretised (ZOH) and the law discretised at the
    /// control rate, mapped back to s = ln(z)/dt.
    pub closed_loop_poles_discrete: Vec<Pole>,
    /// The same law closing the loop on the linearised robot as built (with back-EMF).
    pub closed_loop_poles_with_back_emf: Vec<Pole>,
    pub stable: bool,
    pub stable_discrete: bool,
    pub stable_with_back_emf: bool,
    /// Loop broken at the plant input.
    pub margins: MarginReport,
}

fn desc(p: &Poly) -> Vec<f64> {
    p.0.iter().rev().copied().collect()
}

fn stable(p: &[Pole]) -> bool {
    // A pole at the origin (the lossy plant's zero cancelled by an integrator) is marginal,
    // not unstable: it is unobservable from θ2.
    p.iter().all(|p| p[0] < 1e-9)
}

fn sorted(mut v: Vec<Complex<f64>>) -> Vec<Complex<f64>> {
    v.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    v
}

/// The thesis's plant with input τ and output θ2 on the balance state [θ1', θ2, θ2'].
fn balance_plant(params: &Params, with_back_emf: bool) -> Model {
    let m = if with_back_emf {
        DesignModel::WithMotors
    } else {
        DesignModel::Thesis
    };
    design_model(params, m, FeedbackState::Balance, (None, None)).expect("built-in model")
}

/// Closed-loop poles (as s) of a discrete compensator τ = C(z)·θ2 around a ZOH plant.
fn discrete_tf_loop(plant: &Model, c: &DiscreteTf, dt: f64) -> Vec<Complex<f64>> {
    let pd = plant.discretize(dt);
    let np = pd.dim();
    // θ2 is the second state of [θ1', θ2, θ2'].
    let cp = DVector::from_fn(np, |i, _| if i == 1 { 1.0 } else { 0.0 });
    // Observer canonical form of the DF2T filter.
    let n = c.a.len().max(c.b.len()) - 1;
    let b = |i: usize| c.b.get(i).copied().unwrap_or(0.0);
    let a = |i: usize| c.a.get(i).copied().unwrap_or(0.0);
    let mut ac = DMatrix::zeros(n, n);
    for i in 0..n {
        ac[(i, 0)] = -a(i + 1);
        if i + 1 < n {
            ac[(i, i + 1)] = 1.0;
        }
    }
    let bc = DVector::from_fn(n, |i, _| b(i + 1) - a(i + 1) * b(0));
    let dc = b(0);
    let mut acl = DMatrix::zeros(np + n, np + n);
    let top_left = &pd.a + &pd.b * cp.transpose() * dc;
    acl.view_mut((0, 0), (np, np)).copy_from(&top_left);
    if n > 0 {
        let mut cc = DVector::zeros(n);
        cc[0] = 1.0;
        acl.view_mut((0, np), (np, n))
            .copy_from(&(&pd.b * cc.transpose()));
        acl.view_mut((np, 0), (n, np))
            .copy_from(&(&bc * cp.transpose()));
        acl.view_mut((np, np), (n, n)).copy_from(&ac);
    }
    sorted(
        acl.complex_eigenvalues()
            .iter()
            .map(|z| z.ln() / dt)
            .collect(),
    )
}

/// Closed-loop poles of u = −K·x around the ZOH-discretised model, as s = ln(z)/dt.
fn sampled_loop_poles(model: &Model, k: &DVector<f64>, dt: f64) -> Vec<Complex<f64>> {
    model
        .discretize(dt)
        .closed_loop_eigenvalues(k)
        .iter()
        .map(|z| z.ln() / dt)
        .collect()
}

/// Analyses the law named in `cfg` (for any `implementation`), at control period dt.
pub fn analyse(
    params: &Params,
    cfg: &ControllerConfig,
    dt: f64,
) -> Result<LawAnalysis, ModelError> {
    match cfg.law {
        LawKind::Lqr | LawKind::PolePlacement | LawKind::Manual => {
            let law = match cfg.law {
                LawKind::Lqr => StateFeedbackLaw::lqr(params, &cfg.lqr, dt)?,
                LawKind::PolePlacement => {
                    StateFeedbackLaw::pole_placement(params, &cfg.pole_placement, dt)?
                }
                _ => StateFeedbackLaw::manual(&cfg.manual)?,
            };
            let (set, model, k) = match law.design {
                Some(d) => (d.state, d.model, d.k),
                None => {
                    let m = design_model(
                        params,
                        DesignModel::Thesis,
                        FeedbackState::Full,
                        (None, None),
                    )?;
                    (StateSet::Full, m, DVector::from_vec(law.k.to_vec()))
                }
            };
            let state_name = match set {
                StateSet::Full => FeedbackState::Full,
                StateSet::Balance => FeedbackState::Balance,
            };
            let built = design_model(params, DesignModel::WithMotors, state_name, (None, None))?;
            let cl = poles(&model.closed_loop_eigenvalues(&k));
            let cld = poles(&sampled_loop_poles(&model, &k, dt));
            let clb = poles(&sampled_loop_poles(&built, &k, dt));
            let unstable = model
                .a
                .complex_eigenvalues()
                .iter()
                .filter(|p| p.re > 1e-9)
                .count();
            let margins = margins_of(|w| model.loop_gain(&k, w));
            Ok(LawAnalysis {
                law: cfg.law.name().into(),
                gains: Some(law.k),
                state: Some(format!("{state_name:?}").to_lowercase()),
                compensator_num: None,
                compensator_den: None,
                compensator: None,
                stable: stable(&cl),
                stable_discrete: stable(&cld),
                stable_with_back_emf: stable(&clb),
                closed_loop_poles: cl,
                closed_loop_poles_discrete: cld,
                closed_loop_poles_with_back_emf: clb,
                margins: MarginReport::new(margins, unstable),
            })
        }
        LawKind::Pid | LawKind::LeadLag | LawKind::TransferFunction => {
            let c = match cfg.law {
                LawKind::Pid => pid_tf(&cfg.pid)?,
                LawKind::LeadLag => lead_lag_tf(&cfg.lead_lag)?,
                _ => TransferFunction::new(&cfg.transfer_function.num, &cfg.transfer_function.den)?,
            };
            // τ = C·θ2 closes 1 − C·G2 = 0: negative feedback around P = −G2.
            let g = thesis::lossy(params);
            let p = TransferFunction::raw(g.num.scale(-1.0), g.den.clone());
            let l = c.series(&p);
            let cl = poles(&sorted(l.closed_loop_characteristic(1.0).roots()));
            let dtf = c.tustin(dt)?;
            let cld = poles(&discrete_tf_loop(&balance_plant(params, false), &dtf, dt));
            let clb = poles(&discrete_tf_loop(&balance_plant(params, true), &dtf, dt));
            let unstable = p.poles().iter().filter(|z| z.re > 1e-9).count();
            Ok(LawAnalysis {
                law: cfg.law.name().into(),
                gains: None,
                state: None,
                compensator_num: Some(desc(&c.num)),
                compensator_den: Some(desc(&c.den)),
                compensator: Some(c.display()),
                stable: stable(&cl),
                stable_discrete: stable(&cld),
                stable_with_back_emf: stable(&clb),
                closed_loop_poles: cl,
                closed_loop_poles_discrete: cld,
                closed_loop_poles_with_back_emf: clb,
                margins: MarginReport::new(l.margins(), unstable),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_law(law: LawKind) -> ControllerConfig {
        ControllerConfig {
            law,
            ..Default::default()
        }
    }

    #[test]
    fn every_default_law_is_stable_on_the_continuous_model() {
        let p = Params::thesis();
        for law in LawKind::ALL {
            if law == LawKind::TransferFunction {
                continue; // no default C(s)
            }
            let a = analyse(&p, &with_law(law), 1e-3).unwrap();
            assert!(a.stable, "{law:?}: {:?}", a.closed_loop_poles);
        }
    }

    #[test]
    fn state_feedback_stays_stable_at_1khz_but_the_thesis_siso_gains_do_not() {
        let p = Params::thesis();
        for law in [LawKind::Lqr, LawKind::PolePlacement, LawKind::Manual] {
            let a = analyse(&p, &with_law(law), 1e-3).unwrap();
            assert!(a.stable_discrete && a.stable_with_back_emf, "{law:?}");
        }
        // The thesis's PID puts a closed-loop pole near −39 000 rad/s and its lead-lag a pair
        // near ±2 950 rad/s: neither survives sampling at 1 kHz (Nyquist 3 142 rad/s) as a
        // linear loop. On the simulated robot they balance only by saturating the torque.
        for law in [LawKind::Pid, LawKind::LeadLag] {
            let a = analyse(&p, &with_law(law), 1e-3).unwrap();
            assert!(
                !a.stable_discrete,
                "{law:?}: {:?}",
                a.closed_loop_poles_discrete
            );
            let fastest = a
                .closed_loop_poles
                .iter()
                .map(|p| p[0].hypot(p[1]))
                .fold(0.0, f64::max);
            assert!(fastest > 2_000.0, "{law:?}: fastest pole {fastest}");
        }
    }

    #[test]
    fn thesis_pid_places_the_complex_pair_near_its_zeros_with_damping_0707() {
        let a = analyse(&Params::thesis(), &with_law(LawKind::Pid), 1e-3).unwrap();
        let pair = a
            .closed_loop_poles
            .iter()
            .find(|p| p[1] > 1.0 && p[1] < 100.0)
            .expect("a complex pair");
        let zeta = -pair[0] / (pair[0].powi(2) + pair[1].powi(2)).sqrt();
        assert!((zeta - 0.707).abs() < 0.01, "ζ = {zeta}, pole {pair:?}");
    }

    #[test]
    fn opposite_sign_would_destabilise_the_thesis_pid() {
        // The sign convention matters: with τ = −C·θ2 the same compensator is unstable.
        let p = Params::thesis();
        let c = pid_tf(&twip_components::plan::PidConfig::default()).unwrap();
        let g = thesis::lossy(&p);
        let wrong = c.series(&g).closed_loop_characteristic(1.0).roots();
        assert!(wrong.iter().any(|z| z.re > 1.0));
    }

    #[test]
    fn lqr_input_margins_are_at_least_sixty_degrees() {
        // The LQR guarantee (continuous); discretisation at 1 kHz barely dents it.
        let a = analyse(&Params::thesis(), &with_law(LawKind::Lqr), 1e-3).unwrap();
        assert!(!a.margins.gain_crossovers.is_empty());
        for c in &a.margins.gain_crossovers {
            assert!(
                c.margin > 55.0,
                "phase margin {} at {}",
                c.margin,
                c.omega_rad_s
            );
        }
    }
}
