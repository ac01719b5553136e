//! `twip design`'s report: the plant's constants, its transfer functions (lossless, with the
//! bearing loss, with the motors' back-EMF), its state models' poles and controllability, and
//! each chosen law's analysis. Pure: the CLI resolves the launch file and prints.

use crate::analysis::{LawAnalysis, Pole, analyse};
use serde::Serialize;
use twip_components::plan::{ControllerConfig, LawKind};
use twip_model::Params;
use twip_model::dynamics::PlantModel;
use twip_model::feedback::{Model, StateSet};
use twip_model::linear::LinearModel;
use twip_model::tf::{TransferFunction, thesis};

#[derive(Debug, Serialize)]
pub struct Tf {
    pub num: Vec<f64>,
    pub den: Vec<f64>,
    pub text: String,
    pub poles: Vec<Pole>,
    pub zeros: Vec<Pole>,
}

impl Tf {
    pub fn of(t: &TransferFunction) -> Tf {
        let p = |v: Vec<nalgebra::Complex<f64>>| v.iter().map(|c| [c.re, c.im]).collect();
        Tf {
            num: t.num.0.iter().rev().copied().collect(),
            den: t.den.0.iter().rev().copied().collect(),
            text: t.display(),
            poles: p(t.poles()),
            zeros: p(t.zeros()),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct StateModel {
    pub state: &'static str,
    pub poles: Vec<Pole>,
    pub controllable: bool,
}

#[derive(Debug, Serialize)]
pub struct DesignReport {
    pub source: String,
    pub h1_kgm2: f64,
    pub h2_kgm2: f64,
    pub h3_kgm2: f64,
    pub a_nm: f64,
    pub d_kg2m4: f64,
    pub bearing_damping_nms: f64,
    pub back_emf_damping_nms: f64,
    pub control_rate_hz: f64,
    /// θ2/τ without losses, with the bearing loss b (the thesis's "modified" plant), and with
    /// the motors' back-EMF added (the robot as built).
    pub lossless: Tf,
    pub lossy: Tf,
    pub with_back_emf: Tf,
    pub state_models: Vec<StateModel>,
    pub controllers: Vec<LawAnalysis>,
}

fn state_model(params: &Params, set: StateSet, name: &'static str) -> StateModel {
    let m = Model::from_linear(&LinearModel::upright(&PlantModel::design(params)), set);
    let mut poles: Vec<Pole> =
        m.a.complex_eigenvalues()
            .iter()
            .map(|c| [c.re, c.im])
            .collect();
    poles.sort_by(|a, b| b[0].total_cmp(&a[0]));
    StateModel {
        state: name,
        poles,
        controllable: m.is_controllable(),
    }
}

/// The report of `params` at `rate` Hz for the laws `law` names (None: the configured one;
/// `all`: every law that can be designed from `controller`); `source` says where the
/// parameters came from.
pub fn design_report(
    source: String,
    params: &Params,
    controller: &ControllerConfig,
    rate: f64,
    law: Option<&str>,
) -> Result<DesignReport, String> {
    let mut controller = controller.clone();
    let laws: Vec<LawKind> = match law {
        None => vec![controller.law],
        Some("all") => LawKind::ALL
            .into_iter()
            .filter(|l| {
                *l != LawKind::TransferFunction || !controller.transfer_function.num.is_empty()
            })
            .collect(),
        Some(n) => vec![LawKind::from_name(n).ok_or_else(|| {
            format!(
                "unknown control law `{n}`; allowed: all, {}",
                LawKind::ALL.map(|l| l.name()).join(", ")
            )
        })?],
    };
    let mut controllers = vec![];
    for l in laws {
        controller.law = l;
        controllers.push(
            analyse(params, &controller, 1.0 / rate).map_err(|e| format!("{}: {e}", l.name()))?,
        );
    }
    let back_emf = params.back_emf_damping_nms();
    Ok(DesignReport {
        source,
        h1_kgm2: params.h1(),
        h2_kgm2: params.h2(),
        h3_kgm2: params.h3(),
        a_nm: params.a(),
        d_kg2m4: params.d(),
        bearing_damping_nms: params.body.bearing_damping_nms,
        back_emf_damping_nms: back_emf,
        control_rate_hz: rate,
        lossless: Tf::of(&thesis::lossless(params)),
        lossy: Tf::of(&thesis::lossy(params)),
        with_back_emf: Tf::of(&thesis::lossy_with(
            params,
            params.body.bearing_damping_nms + back_emf,
        )),
        state_models: vec![
            state_model(params, StateSet::Full, "[θ1, θ1', θ2, θ2']"),
            state_model(params, StateSet::Balance, "[θ1', θ2, θ2']"),
        ],
        controllers,
    })
}
