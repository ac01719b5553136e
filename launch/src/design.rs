//! `twip design`: the plant's constants, transfer functions, poles and zeros, controllability,
//! and the chosen control law's gains, closed-loop poles and margins.

use std::path::Path;
use twip_components::plan::{ControllerConfig, Plan};
use twip_design::analysis::{LawAnalysis, Pole};
use twip_design::report::{DesignReport, design_report};
use twip_model::Params;
use twip_model::poly::format_sig;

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
    let (source, params, controller, rate) = match file {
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
    let report = design_report(source, &params, &controller, rate, law)?;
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
