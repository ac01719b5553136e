//! `twip design`: the plant's constants, transfer functions, poles and zeros, controllability,
//! and the chosen control law's gains, closed-loop poles and margins.

use serde::Serialize;
use std::path::Path;
use twip_components::plan::{ControllerConfig, LawKind, Plan};
use twip_design::analysis::{LawAnalysis, Pole, analyse};
use twip_model::Params;
use twip_model::dynamics::PlantModel;
use twip_model::feedback::{Model, StateSet};
use twip_model::linear::LinearModel;
use twip_model::poly::format_sig;
use twip_model::tf::{TransferFunction, thesis};

#[derive(Debug, Serialize)]
struct Tf {
    num: Vec<f64>,
    den: Vec<f64>,
    text: String,
    poles: Vec<Pole>,
    zeros: Vec<Pole>,
}

impl Tf {
    fn of(t: &TransferFunction) -> Tf {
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
struct StateModel {
    state: &'static str,
    poles: Vec<Pole>,
    controllable: bool,
}

#[derive(Debug, Serialize)]
struct DesignReport {
    source: String,
    h1_kgm2: f64,
    h2_kgm2: f64,
    h3_kgm2: f64,
    a_nm: f64,
    d_kg2m4: f64,
    bearing_damping_nms: f64,
    back_emf_damping_nms: f64,
    control_rate_hz: f64,
    /// θ2/τ without losses, with the bearing loss b (the thesis's "modified" plant), and with
    /// the motors' back-EMF added (the robot as built).
    lossless: Tf,
    lossy: Tf,
    with_back_emf: Tf,
    state_models: Vec<StateModel>,
    controllers: Vec<LawAnalysis>,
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

fn fmt_poles(p: &[Pole]) -> String {
    p.iter()
        .map(|p| {
            if p[1].abs() < 1e-9 {
                format_sig(p[0])
            } else {
                format!(
                    "{} {} {}j",
                    format_sig(p[0]),
                    if p[1] < 0.0 { "−" } else { "+" },
                    format_sig(p[1].abs())
                )
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

pub fn design(file: Option<&Path>, law: Option<&str>, json: bool) -> Result<(), String> {
    let (source, params, mut controller, rate) = match file {
        Some(f) => {
            let plan = Plan::resolve(f, &Default::default(), "twipdesign_")?;
            (
                f.display().to_string(),
                plan.params.clone(),
                plan.launch.controller.clone(),
                plan.launch.run.rate_hz,
            )
        }
        None => (
            "built-in Appendix A parameters, default controller settings".to_string(),
            Params::thesis(),
            ControllerConfig::default(),
            1000.0,
        ),
    };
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
            analyse(&params, &controller, 1.0 / rate).map_err(|e| format!("{}: {e}", l.name()))?,
        );
    }
    let back_emf = params.back_emf_damping_nms();
    let report = DesignReport {
        source,
        h1_kgm2: params.h1(),
        h2_kgm2: params.h2(),
        h3_kgm2: params.h3(),
        a_nm: params.a(),
        d_kg2m4: params.d(),
        bearing_damping_nms: params.body.bearing_damping_nms,
        back_emf_damping_nms: back_emf,
        control_rate_hz: rate,
        lossless: Tf::of(&thesis::lossless(&params)),
        lossy: Tf::of(&thesis::lossy(&params)),
        with_back_emf: Tf::of(&thesis::lossy_with(
            &params,
            params.body.bearing_damping_nms + back_emf,
        )),
        state_models: vec![
            state_model(&params, StateSet::Full, "[θ1, θ1', θ2, θ2']"),
            state_model(&params, StateSet::Balance, "[θ1', θ2, θ2']"),
        ],
        controllers,
    };
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).expect("reports serialise")
        );
        return Ok(());
    }
    print_plant(&report);
    for c in &report.controllers {
        print_controller(c, report.control_rate_hz);
    }
    Ok(())
}

/// The plant's constants, transfer functions and state models.
fn print_plant(report: &DesignReport) {
    let r = &report;
    println!("twip design — {}", r.source);
    println!(
        "  H1 = {} kg·m²   H2 = {} kg·m²   H3 = {} kg·m²   a = m2·g·L = {} N·m   D = H1·H2 − H3² = {} kg²·m⁴",
        format_sig(r.h1_kgm2),
        format_sig(r.h2_kgm2),
        format_sig(r.h3_kgm2),
        format_sig(r.a_nm),
        format_sig(r.d_kg2m4)
    );
    println!(
        "  damping on θ1' − θ2' (the wheel relative to the body): bearing b = {} N·m·s/rad; motors' back-EMF under voltage drive {} N·m·s/rad",
        format_sig(r.bearing_damping_nms),
        format_sig(r.back_emf_damping_nms)
    );
    for (name, t) in [
        ("lossless", &r.lossless),
        ("lossy (b)", &r.lossy),
        ("with back-EMF", &r.with_back_emf),
    ] {
        println!("  θ2/τ {name:<14} = {}", t.text);
        println!(
            "        poles {}   zeros {}",
            fmt_poles(&t.poles),
            if t.zeros.is_empty() {
                "none".into()
            } else {
                fmt_poles(&t.zeros)
            }
        );
    }
    for s in &r.state_models {
        println!(
            "  state {:<18} poles {}   controllable: {}",
            s.state,
            fmt_poles(&s.poles),
            if s.controllable { "yes" } else { "NO" }
        );
    }
}

/// One controller: its gains or compensator, its closed-loop poles and margins.
fn print_controller(c: &LawAnalysis, rate_hz: f64) {
    println!("  controller `{}` at {} Hz", c.law, rate_hz);
    if let Some(k) = c.gains {
        println!(
            "    τ = −K·x on the {} state, K = [{}]",
            c.state.as_deref().unwrap_or("?"),
            k.iter()
                .map(|v| format_sig(*v))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(t) = &c.compensator {
        println!("    τ = C(s)·θ2, C(s) = {t}");
    }
    let yes = |b: bool| if b { "stable" } else { "UNSTABLE" };
    println!(
        "    closed loop, design model: {} ({})",
        fmt_poles(&c.closed_loop_poles),
        yes(c.stable)
    );
    println!(
        "    closed loop, discretised:  {} ({})",
        fmt_poles(&c.closed_loop_poles_discrete),
        yes(c.stable_discrete)
    );
    println!(
        "    closed loop, with back-EMF: {} ({})",
        fmt_poles(&c.closed_loop_poles_with_back_emf),
        yes(c.stable_with_back_emf)
    );
    let m = &c.margins;
    let pm: Vec<String> = m
        .gain_crossovers
        .iter()
        .map(|x| format!("{:.1}° at {} rad/s", x.margin, format_sig(x.omega_rad_s)))
        .collect();
    let gm: Vec<String> = m
        .phase_crossovers
        .iter()
        .map(|x| format!("{:+.1} dB at {} rad/s", x.margin, format_sig(x.omega_rad_s)))
        .collect();
    println!(
        "    margins at the plant input: phase {}; gain {}",
        if pm.is_empty() {
            "—".into()
        } else {
            pm.join(", ")
        },
        if gm.is_empty() {
            "—".into()
        } else {
            gm.join(", ")
        }
    );
    if m.open_loop_unstable_poles > 0 {
        println!(
            "    ({} open-loop pole(s) in the right half-plane: margins are distances to −1, not a \
             stability test; the closed-loop poles above are)",
            m.open_loop_unstable_poles
        );
    }
}
