//! Reproduction of the analysis of chapters 2–5 of the thesis: every claim recomputed from the
//! model (only the thesis's own statements are typed in), and the pulse responses behind the
//! figures, on the linear model as the thesis did and on the nonlinear simulated robot.
//!
//! The pulse test. The thesis applies "a pulse signal of magnitude of 1 radians and of
//! duration 0.4 s … to mimic an impulse disturbance, as the robot was pushed, rolled over a
//! bump in the floor". A push is a torque on the body, not an angle, and the same "identical"
//! test is applied to the state-feedback loop, which has no angle reference. We therefore
//! simulate a 1 N·m torque on the body for 0.4 s (starting at t = 0.5 s), the same for every
//! controller: the magnitude as printed, in the unit a push has.

use nalgebra::{Complex, DMatrix, DVector, Vector4};
use serde::Serialize;
use twip_components::controller::{
    ControlLaw, ControllerStage, StateFeedbackLaw, TransferFunctionLaw, lead_lag_tf, pid_tf,
};
use twip_components::motor::{MotorStage, SimulatedMotorDriver, TorqueToVoltage};
use twip_components::plan::{
    ControllerConfig, Disturbance, LeadLagConfig, PidConfig, PlantConfig, PolePlacementConfig,
};
use twip_components::plant::PlantSimulator;
use twip_interfaces::{MotorVoltage, StateEstimate, TorqueCommand};
use twip_model::ModelError;
use twip_model::dynamics::PlantModel;
use twip_model::feedback::{self, Model};
use twip_model::linear::LinearModel;
use twip_model::params::Params;
use twip_model::poly::{Poly, format_sig};
use twip_model::tf::{TransferFunction, thesis};

/// The interpretation of the thesis's pulse test (see the module docs).
pub const PULSE_START_S: f64 = 0.5;
pub const PULSE_DURATION_S: f64 = 0.4;
pub const PULSE_TORQUE_NM: f64 = 1.0;
/// Length of every pulse-response simulation.
pub const PULSE_RUN_S: f64 = 4.0;
/// Step of the linear simulations: fine enough to stand for the continuous analysis of the
/// thesis (the PID's fastest closed-loop pole is near −39 000 rad/s).
pub const LINEAR_DT: f64 = 1e-5;

fn pulse(t: f64) -> f64 {
    if (PULSE_START_S..PULSE_START_S + PULSE_DURATION_S).contains(&t) {
        PULSE_TORQUE_NM
    } else {
        0.0
    }
}

/// A simulated response, sampled every `dt_out`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Series {
    pub t: Vec<f64>,
    /// θ2, rad.
    pub tilt: Vec<f64>,
    /// Torque the controller commands (after any limit), N·m.
    pub torque: Vec<f64>,
}

impl Series {
    pub fn max_abs_tilt(&self) -> f64 {
        self.tilt.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
    pub fn max_abs_torque(&self) -> f64 {
        self.torque.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
    /// Time after the pulse ends until |θ2| stays below `frac` of its peak; None if never.
    pub fn response_time(&self, frac: f64) -> Option<f64> {
        let end = PULSE_START_S + PULSE_DURATION_S;
        let band = frac * self.max_abs_tilt();
        let last_out = self
            .t
            .iter()
            .zip(&self.tilt)
            .filter(|(_, y)| y.abs() >= band)
            .map(|(t, _)| *t)
            .fold(f64::NEG_INFINITY, f64::max);
        if last_out >= *self.t.last()? - 1e-12 {
            None
        } else {
            Some((last_out - end).max(0.0))
        }
    }
    /// Sign changes of θ2 after the pulse ends (oscillation count).
    pub fn zero_crossings_after_pulse(&self) -> usize {
        let end = PULSE_START_S + PULSE_DURATION_S;
        let peak = self.max_abs_tilt();
        let ys: Vec<f64> = self
            .t
            .iter()
            .zip(&self.tilt)
            .filter(|(t, y)| **t >= end && y.abs() > 1e-3 * peak)
            .map(|(_, y)| *y)
            .collect();
        ys.windows(2)
            .filter(|w| w[0].signum() != w[1].signum())
            .count()
    }
}

/// Closes `law` around the linearised robot (design model: bearing loss only, or with
/// back-EMF) with the pulse on the body, optionally with a torque limit.
pub fn simulate_linear(
    params: &Params,
    law: &mut dyn ControlLaw,
    dt: f64,
    limit: Option<f64>,
    with_back_emf: bool,
) -> Series {
    let plant = if with_back_emf {
        PlantModel::with_motors(params)
    } else {
        PlantModel::design(params)
    };
    let lin = LinearModel::upright(&plant);
    let dm = lin.discretize(dt);
    let body = lin.body_disturbance(&plant).discretize(dt).bd;
    let steps = (PULSE_RUN_S / dt).round() as usize;
    let every = ((1e-3 / dt).round() as usize).max(1);
    let mut x = Vector4::zeros();
    let mut s = Series::default();
    for k in 0..steps {
        let t = k as f64 * dt;
        let xa = [x[0], x[1], x[2], x[3]];
        let mut tau = law.torque(t, &xa);
        if let Some(l) = limit {
            tau = tau.clamp(-l, l);
        }
        if k % every == 0 {
            s.t.push(t);
            s.tilt.push(x[2]);
            s.torque.push(tau);
        }
        x = dm.ad * x + dm.bd * tau + body * pulse(t);
        if !x.iter().all(|v| v.is_finite()) || x[2].abs() > 10.0 {
            break;
        }
    }
    s
}

/// Closes `law` around the nonlinear simulated robot as built (motors under voltage drive with
/// back-EMF) at the control period dt, with perfect state feedback, through the same safety
/// envelope and motor conversion the pipeline uses: the in-process equivalent of a lockstep
/// launch with the mock estimator.
pub fn simulate_nonlinear(
    params: &Params,
    cfg: &ControllerConfig,
    law: &mut dyn ControlLaw,
    dt: f64,
) -> Series {
    let plant_cfg = PlantConfig {
        initial_state: [0.0; 4],
        disturbance: vec![Disturbance {
            at_s: PULSE_START_S,
            duration_s: PULSE_DURATION_S,
            torque_nm: PULSE_TORQUE_NM,
        }],
        ..Default::default()
    };
    let mut sim = PlantSimulator::new(params, &plant_cfg, dt);
    let mut controller = ControllerStage::new(law, cfg, None, dt);
    let mut motor = MotorStage::new(
        SimulatedMotorDriver::default(),
        TorqueToVoltage::new(params, cfg.torque_limit_nm),
        3,
    );
    let steps = (PULSE_RUN_S / dt).round() as usize;
    let mut s = Series::default();
    for _ in 0..steps {
        let x = *sim.state();
        let mut est = StateEstimate {
            x: [x[0], x[1], x[2], x[3]],
            ..Default::default()
        };
        est.header.cycle = sim.step_index();
        let mut cmd = TorqueCommand::default();
        controller.command(&est, &mut cmd);
        let mut volt = MotorVoltage::default();
        motor.command(&cmd, &mut volt);
        s.t.push(sim.time_s());
        s.tilt.push(x[2]);
        s.torque.push(cmd.torque_nm);
        sim.step(volt.voltage_v);
    }
    s
}

/// One claim of the thesis, recomputed.
#[derive(Debug, Clone, Serialize)]
pub struct Claim {
    pub id: &'static str,
    pub claim: &'static str,
    /// What the thesis says (quoted or summarised).
    pub thesis: String,
    /// What the model gives.
    pub ours: String,
    pub agrees: bool,
    /// The numbers behind `agrees`.
    pub evidence: String,
}

fn fmt_c(z: &Complex<f64>) -> String {
    if z.im.abs() < 1e-9 {
        format_sig(z.re)
    } else {
        format!(
            "{}{}{}j",
            format_sig(z.re),
            if z.im < 0.0 { "−" } else { "+" },
            format_sig(z.im.abs())
        )
    }
}

fn fmt_list(v: &[Complex<f64>]) -> String {
    format!("[{}]", v.iter().map(fmt_c).collect::<Vec<_>>().join(", "))
}

fn max_re(v: &[Complex<f64>]) -> f64 {
    v.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)
}

/// Stable apart from the pole at the origin that an integrator shares with the plant's zero.
fn stable_but_origin(v: &[Complex<f64>]) -> bool {
    v.iter().all(|z| z.re < -1e-9 || z.norm() < 1e-6)
}

/// Negative feedback around P = −G2 (τ = C·θ2): closed-loop poles.
fn cl_poles(c: &TransferFunction, g: &TransferFunction) -> Vec<Complex<f64>> {
    let p = TransferFunction::raw(g.num.scale(-1.0), g.den.clone());
    c.series(&p).closed_loop_characteristic(1.0).roots()
}

/// The thesis's own state-space model (§5.1) in its coordinates [ξ'', ξ', ξ], with the
/// constant term as printed (−a instead of −a·b) or as derived (`printed = false`).
fn thesis_canonical(p: &Params, printed: bool) -> Model {
    let (h1, h2, h3, a, b) = (p.h1(), p.h2(), p.h3(), p.a(), p.body.bearing_damping_nms);
    let d = p.d();
    let c3 = if printed { a / d } else { a * b / d };
    Model {
        a: DMatrix::from_row_slice(
            3,
            3,
            &[
                -b * (h1 + h2 + 2.0 * h3) / d,
                a * h1 / d,
                c3,
                1.0,
                0.0,
                0.0,
                0.0,
                1.0,
                0.0,
            ],
        ),
        b: DVector::from_vec(vec![1.0, 0.0, 0.0]),
    }
}

/// Every claim, computed. `dt` is the control period for the nonlinear simulations.
pub fn claims(params: &Params, dt: f64) -> Result<Vec<Claim>, ModelError> {
    let mut out = vec![];
    out.extend(plant_claims(params));
    out.extend(compensator_claims(params, dt)?);
    out.extend(state_feedback_claims(params, dt)?);
    Ok(out)
}

/// Chapter 3: the modified plant's poles and zero.
fn plant_claims(params: &Params) -> Vec<Claim> {
    let mut out = vec![];
    let lossless = thesis::lossless(params);
    let lossy = thesis::lossy(params);
    // Chapter 3: the modified plant.
    let poles = lossy.poles();
    let rhp = poles.iter().filter(|z| z.re > 0.0).count();
    out.push(Claim {
        id: "open_loop_poles",
        claim: "With the bearing loss the plant has three poles, one unstable (§3.3)",
        thesis: "three poles instead of two; the open-loop system is unstable".into(),
        ours: fmt_list(&poles),
        agrees: poles.len() == 3 && rhp == 1,
        evidence: format!("{} poles, {rhp} in the right half-plane", poles.len()),
    });
    let slow = poles
        .iter()
        .filter(|z| z.re < 0.0)
        .map(|z| z.re.abs())
        .fold(f64::INFINITY, f64::min);
    let tau = 1.0 / slow;
    out.push(Claim {
        id: "slow_pole_time_constant",
        claim: "The pole closest to the origin is extremely slow (§5.2)",
        thesis: "a response time on the order of 300 s".into(),
        ours: format!("{tau:.0} s (pole at −{})", format_sig(slow)),
        agrees: (100.0..1000.0).contains(&tau),
        evidence: format!(
            "1/{} = {tau:.1} s: the same order of magnitude as 300 s",
            format_sig(slow)
        ),
    });
    let zeros = lossy.zeros();
    out.push(Claim {
        id: "zero_at_origin",
        claim: "The losses put a zero at the origin (§3.3)",
        thesis: "the parasitic effects of the losses have manifested as a zero at the origin"
            .into(),
        ours: fmt_list(&zeros),
        agrees: zeros.len() == 1 && zeros[0].norm() < 1e-12,
        evidence: format!(
            "numerator of θ2/τ = {} (lossless: {}, no zero)",
            lossy.num.display("s"),
            lossless.num.display("s")
        ),
    });

    out
}

/// Chapters 2–4: PD on the lossless and lossy plant, the integrator, lead-lag and PID.
fn compensator_claims(params: &Params, dt: f64) -> Result<Vec<Claim>, ModelError> {
    let mut out = vec![];
    let lossless = thesis::lossless(params);
    let lossy = thesis::lossy(params);
    let h1 = params.h1();
    let h3 = params.h3();
    let a = params.a();
    let b = params.body.bearing_damping_nms;
    // Chapter 2/3: PD control.
    let kp_min = a * h1 / (h1 + h3);
    let kp = 2.0 * kp_min;
    let wn = (((h1 + h3) * kp - a * h1) / params.d()).sqrt();
    let kd = 2.0 * 0.7 * wn * params.d() / (h1 + h3);
    let pd = TransferFunction::raw(Poly::desc(&[kd, kp]), Poly::constant(1.0));
    let pd_poles = cl_poles(&pd, &lossless);
    out.push(Claim {
        id: "pd_stabilises_lossless",
        claim: "A PD controller stabilises the lossless plant (§2.3)",
        thesis: "a PD controller may be applied, drawing the root locus into the left half-plane".into(),
        ours: format!("Kp = {}, Kd = {} → poles {}", format_sig(kp), format_sig(kd), fmt_list(&pd_poles)),
        agrees: max_re(&pd_poles) < 0.0,
        evidence: format!(
            "closed loop D·s² + (H1+H3)·Kd·s + (H1+H3)·Kp − a·H1: stable for every Kd > 0 and Kp > a·H1/(H1+H3) = {} N·m/rad",
            format_sig(kp_min)
        ),
    });
    let mut best = f64::INFINITY;
    for i in 0..40 {
        for j in 0..40 {
            let kp = 10f64.powf(-1.0 + 6.0 * i as f64 / 39.0);
            let kd = 10f64.powf(-2.0 + 6.0 * j as f64 / 39.0);
            let c = TransferFunction::raw(Poly::desc(&[kd, kp]), Poly::constant(1.0));
            best = best.min(max_re(&cl_poles(&c, &lossy)));
        }
    }
    out.push(Claim {
        id: "pd_cannot_stabilise_lossy",
        claim: "No PD controller stabilises the lossy plant (§3.3)",
        thesis: "no application of a PD controller can achieve stability".into(),
        ours: format!("largest closed-loop real part ≥ {} over 1 600 PD gains", format_sig(best)),
        agrees: best > 0.0,
        evidence: format!(
            "the closed-loop polynomial's constant term is −a·b = {} whatever Kp and Kd: a sign change, so a root in the right half-plane",
            format_sig(-a * b)
        ),
    });
    let pid_ideal = TransferFunction::raw(
        Poly::desc(&[17_000.0, 17_000.0 * 16.0, 17_000.0 * 128.0]),
        Poly::desc(&[1.0, 0.0]),
    );
    let pid_poles = cl_poles(&pid_ideal, &lossy);
    out.push(Claim {
        id: "integrator_required",
        claim: "Only a pole at the origin (an integrator) lets the locus into the stable region (§4.2)",
        thesis: "application of any one real or complex zero or pole is unable to draw the root locus into the stable region … cancel the zero at the origin using an integrator".into(),
        ours: format!(
            "constant term −a·b·den_C(0): ≥ 0 only if den_C(0) ≤ 0; with the integrator the thesis PID gives {}",
            fmt_list(&pid_poles)
        ),
        agrees: stable_but_origin(&pid_poles) && best > 0.0,
        evidence: format!(
            "closed loop den_C·den_P + num_C·num_P with num_P ∝ s: its constant term is −a·b·den_C(0) = {}·den_C(0); a stable compensator pole (den_C(0) > 0) keeps it negative, a pole at 0 cancels it",
            format_sig(-a * b)
        ),
    });

    // Chapter 4: lead-lag and PID.
    let ll = lead_lag_tf(&LeadLagConfig::default())?;
    let ll_poles = cl_poles(&ll, &lossy);
    out.push(Claim {
        id: "lead_lag_stable",
        claim: "The lead-lag compensator 3300(1+0.062s)(1+370s)/(s(1+0.02s)) stabilises the plant (§4.3)",
        thesis: "an acceptable system response".into(),
        ours: fmt_list(&ll_poles),
        agrees: stable_but_origin(&ll_poles),
        evidence: format!(
            "closed-loop poles on the lossy model; the complex pair has ζ = {:.4} at {} rad/s: the 'significant high-frequency oscillations'",
            ll_poles.iter().filter(|z| z.im > 1.0).map(|z| -z.re / z.norm()).next().unwrap_or(f64::NAN),
            format_sig(ll_poles.iter().map(|z| z.norm()).fold(0.0, f64::max))
        ),
    });
    let limit = 2.5;
    let mut ll_law = TransferFunctionLaw::new(ll.clone(), LINEAR_DT, limit)?;
    let lin_sat = simulate_linear(params, &mut ll_law, LINEAR_DT, Some(limit), false);
    let cfg_ll = ControllerConfig {
        law: twip_components::plan::LawKind::LeadLag,
        ..Default::default()
    };
    let mut ll_rt = TransferFunctionLaw::lead_lag(&LeadLagConfig::default(), dt, limit)?;
    let nl = simulate_nonlinear(params, &cfg_ll, &mut ll_rt, dt);
    let back = |s: &Series| {
        s.tilt.last().map(|v| v.abs() < 0.01).unwrap_or(false) && s.max_abs_tilt() < 0.5
    };
    out.push(Claim {
        id: "lead_lag_saturated_stable",
        claim: "Limited to ±2.5 N·m (±6 V) the lead-lag loop stays stable (§4.3)",
        thesis: "if the output were limited to ±6 V (or the corresponding ±2.5 N·m of torque), stability could still be achieved".into(),
        ours: format!(
            "linear model, saturated: max |θ2| {} rad, final {} rad; nonlinear robot at {} Hz: max |θ2| {} rad, final {} rad",
            format_sig(lin_sat.max_abs_tilt()),
            format_sig(*lin_sat.tilt.last().unwrap_or(&f64::NAN)),
            format_sig(1.0 / dt),
            format_sig(nl.max_abs_tilt()),
            format_sig(*nl.tilt.last().unwrap_or(&f64::NAN))
        ),
        agrees: back(&lin_sat) && back(&nl),
        evidence: format!(
            "pulse test (1 N·m on the body for 0.4 s); torque at the limit {:.0} % of the time on the robot: it balances by saturating, as a relay",
            100.0 * nl.torque.iter().filter(|t| t.abs() >= limit - 1e-9).count() as f64 / nl.torque.len().max(1) as f64
        ),
    });
    out.push(Claim {
        id: "pid_stable",
        claim: "The PID 17 000 (s² + 16 s + 128)/s stabilises the plant (§4.4)",
        thesis: "with a sufficiently high gain, the closed-loop system was predicted to undergo stable oscillations".into(),
        ours: fmt_list(&pid_poles),
        agrees: stable_but_origin(&pid_poles),
        evidence: "closed-loop poles on the lossy model (the pole at 0 is the plant's zero cancelled by the integrator)".into(),
    });
    let pair = pid_poles.iter().find(|z| z.im > 1e-6).copied();
    let zeta = pair.map(|z| -z.re / z.norm()).unwrap_or(f64::NAN);
    out.push(Claim {
        id: "pid_damping_ratio",
        claim: "The PID's complex closed-loop pair has damping ratio 0.707 (§4.4)",
        thesis: "a damping coefficient of 0.707 was selected; the complex zero at s = −8 ± 8j"
            .into(),
        ours: format!(
            "ζ = {zeta:.4} (pair {})",
            pair.map(|z| fmt_c(&z)).unwrap_or_default()
        ),
        agrees: (zeta - 0.707).abs() < 0.01,
        evidence:
            "the high gain pulls the pair onto the compensator's zeros −8 ± 8j, whose ζ is 1/√2"
                .into(),
    });

    Ok(out)
}

/// Chapter 5: pole placement and the designs derived from it.
fn state_feedback_claims(params: &Params, dt: f64) -> Result<Vec<Claim>, ModelError> {
    let mut out = vec![];
    // Chapter 5: state feedback.
    let pp = StateFeedbackLaw::pole_placement(params, &PolePlacementConfig::default(), dt)?;
    let design = pp.design.clone().expect("pole placement has a design");
    let placed = design.discrete_closed_loop_poles();
    out.push(Claim {
        id: "state_feedback_poles",
        claim: "State feedback moves the unstable pole to −100 and the slow pole to −10 (§5.2)",
        thesis: "this pole was moved to s = −10 … and the unstable right half-plane pole was moved to s = −100".into(),
        ours: fmt_list(&placed),
        agrees: [-100.0, -10.0, -5.021]
            .iter()
            .all(|w| placed.iter().any(|z| (z.re - w).abs() < 1e-3 * w.abs() && z.im.abs() < 1e-6)),
        evidence: format!(
            "Ackermann on the balance-only model [θ1', θ2, θ2'] discretised at {} Hz, the stable pole −5.021 left where it was",
            format_sig(1.0 / dt)
        ),
    });
    let poles_c = [
        Complex::new(-100.0, 0.0),
        Complex::new(-10.0, 0.0),
        Complex::new(-5.021, 0.0),
    ];
    let derived = feedback::place(&thesis_canonical(params, false), &poles_c)?;
    let printed = feedback::place(&thesis_canonical(params, true), &poles_c)?;
    let k_thesis = DVector::from_vec(vec![2.0, 8338.0, 10_108.0]);
    let where_thesis = thesis_canonical(params, false).closed_loop_eigenvalues(&k_thesis);
    let kf = |k: &DVector<f64>| {
        format!(
            "[{}]",
            k.iter()
                .map(|v| format_sig(*v))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    out.push(Claim {
        id: "state_feedback_gains",
        claim: "The pole placement gives K = [2, 8338, 10 108] (§5.2)",
        thesis: "K = [2 8338 10,108]".into(),
        ours: format!(
            "on the thesis's own canonical (A, B): K = {}; with its printed −a for −a·b: {}; on our physical balance state [θ1', θ2, θ2']: {}",
            kf(&derived),
            kf(&printed),
            kf(&design.k)
        ),
        agrees: (derived - &k_thesis).abs().max() < 0.05 * k_thesis.abs().max(),
        evidence: format!(
            "the thesis's K on its own model puts the poles at {}, not at −100, −10, −5.02",
            fmt_list(&where_thesis)
        ),
    });
    let cfg_pp = ControllerConfig {
        law: twip_components::plan::LawKind::PolePlacement,
        ..Default::default()
    };
    let mut pp_lin =
        StateFeedbackLaw::pole_placement(params, &PolePlacementConfig::default(), LINEAR_DT)?;
    let sf = simulate_linear(params, &mut pp_lin, LINEAR_DT, None, false);
    let mut pp_rt = pp.clone();
    let sf_nl = simulate_nonlinear(params, &cfg_pp, &mut pp_rt, dt);
    let rt = sf.response_time(0.05);
    out.push(Claim {
        id: "state_feedback_response_time",
        claim: "The state-feedback response time is about 0.25 s (§5.3)",
        thesis: "approximately 0.25 s".into(),
        ours: format!(
            "{} after the pulse (linear); {} on the nonlinear robot",
            rt.map(|t| format!("{t:.3} s")).unwrap_or("never".into()),
            sf_nl.response_time(0.05).map(|t| format!("{t:.3} s")).unwrap_or("never".into())
        ),
        agrees: rt.is_some_and(|t| (0.125..=0.5).contains(&t)),
        evidence: format!(
            "time after the pulse ends until |θ2| stays within 5 % of its peak ('approximately' read as within a factor of 2); the dominant closed-loop pole {} alone has a time constant of {:.3} s",
            format_sig(-5.021),
            1.0 / 5.021
        ),
    });
    out.push(Claim {
        id: "state_feedback_max_torque",
        claim: "The state-feedback torque never exceeds 1.5 N·m (§5.3)",
        thesis: "the torque required never exceeded 1.5 Nm in magnitude".into(),
        ours: format!(
            "max |τ| {} N·m (linear), {} N·m (nonlinear robot)",
            format_sig(sf.max_abs_torque()),
            format_sig(sf_nl.max_abs_torque())
        ),
        agrees: sf.max_abs_torque() <= 1.5,
        evidence: "pulse test on the linear model, no torque limit".into(),
    });
    let real = placed.iter().all(|z| z.im.abs() < 1e-6);
    let crossings = sf.zero_crossings_after_pulse();
    out.push(Claim {
        id: "state_feedback_no_oscillation",
        claim: "State feedback removes all oscillation (§5.3)",
        thesis: "all oscillation—both the high-frequency ringing and the low-frequency oscillation about the point of stability—are removed".into(),
        ours: format!("closed-loop poles all real: {real}; sign changes of θ2 after the pulse: {crossings}"),
        agrees: real && crossings <= 1,
        evidence: "real poles cannot ring; one sign change is the overshoot of the return".into(),
    });
    Ok(out)
}

/// The pulse responses of one controller for the figures: linear model (fine step, as the
/// thesis's continuous analysis) and nonlinear robot (control rate).
pub struct PulseResponses {
    pub linear: Series,
    pub nonlinear: Series,
}

/// Pulse responses of the thesis's three designs: lead-lag (figs 4-5, 4-6), PID (4-8, 4-9),
/// state feedback (5-2, 5-3).
pub fn pulse_responses(
    params: &Params,
    dt: f64,
) -> Result<Vec<(&'static str, PulseResponses)>, ModelError> {
    let mut out = vec![];
    let limit = 2.5;
    let ll = lead_lag_tf(&LeadLagConfig::default())?;
    let pid = pid_tf(&PidConfig::default())?;
    for (name, tf, law) in [
        ("lead_lag", ll, twip_components::plan::LawKind::LeadLag),
        ("pid", pid, twip_components::plan::LawKind::Pid),
    ] {
        let mut lin = TransferFunctionLaw::new(tf.clone(), LINEAR_DT, f64::INFINITY)?;
        let linear = simulate_linear(params, &mut lin, LINEAR_DT, None, false);
        let mut rt = TransferFunctionLaw::new(tf, dt, limit)?;
        let cfg = ControllerConfig {
            law,
            ..Default::default()
        };
        let nonlinear = simulate_nonlinear(params, &cfg, &mut rt, dt);
        out.push((name, PulseResponses { linear, nonlinear }));
    }
    let mut lin =
        StateFeedbackLaw::pole_placement(params, &PolePlacementConfig::default(), LINEAR_DT)?;
    let linear = simulate_linear(params, &mut lin, LINEAR_DT, None, false);
    let mut rt = StateFeedbackLaw::pole_placement(params, &PolePlacementConfig::default(), dt)?;
    let cfg = ControllerConfig {
        law: twip_components::plan::LawKind::PolePlacement,
        ..Default::default()
    };
    let nonlinear = simulate_nonlinear(params, &cfg, &mut rt, dt);
    out.push(("state_feedback", PulseResponses { linear, nonlinear }));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_claim_is_computed() {
        let c = claims(&Params::thesis(), 1e-3).unwrap();
        let ids: Vec<&str> = c.iter().map(|c| c.id).collect();
        for id in [
            "open_loop_poles",
            "slow_pole_time_constant",
            "zero_at_origin",
            "pd_stabilises_lossless",
            "pd_cannot_stabilise_lossy",
            "integrator_required",
            "lead_lag_stable",
            "lead_lag_saturated_stable",
            "pid_stable",
            "pid_damping_ratio",
            "state_feedback_poles",
            "state_feedback_gains",
            "state_feedback_response_time",
            "state_feedback_max_torque",
            "state_feedback_no_oscillation",
        ] {
            assert!(ids.contains(&id), "missing claim {id}");
        }
        for claim in &c {
            assert!(
                !claim.ours.is_empty() && !claim.evidence.is_empty(),
                "{claim:?}"
            );
        }
        // The checked facts of the thesis must come out as agreeing…
        let agrees = |id: &str| c.iter().find(|c| c.id == id).unwrap().agrees;
        for id in [
            "open_loop_poles",
            "zero_at_origin",
            "pd_cannot_stabilise_lossy",
            "pid_damping_ratio",
        ] {
            assert!(agrees(id), "{id}: {:?}", c.iter().find(|c| c.id == id));
        }
        // …and the printed gains, which no reading of §5.1 reproduces, as not agreeing.
        assert!(!agrees("state_feedback_gains"));
    }
}

/// The singularities of Figure 5-1 (the system with state feedback), in rad/s.
#[derive(Debug, Clone)]
pub struct StateFeedbackMap {
    /// Open-loop poles and zeros of the lossy plant θ2/τ.
    pub open_loop_poles: Vec<Complex<f64>>,
    pub zeros: Vec<Complex<f64>>,
    /// Closed-loop poles of the §5.2 design (Ackermann on the balance state, discretised at
    /// `dt`, mapped back to s): −100, −10 and −5.021.
    pub placed: Vec<Complex<f64>>,
    /// Where the thesis's printed K = [2, 8338, 10 108] puts the poles of its own model.
    pub thesis_gains: Vec<Complex<f64>>,
}

pub fn state_feedback_map(params: &Params, dt: f64) -> Result<StateFeedbackMap, ModelError> {
    let plant = twip_model::tf::thesis::lossy(params);
    let pp = StateFeedbackLaw::pole_placement(params, &PolePlacementConfig::default(), dt)?;
    let design = pp.design.expect("pole placement has a design");
    let k_thesis = DVector::from_vec(vec![2.0, 8338.0, 10_108.0]);
    Ok(StateFeedbackMap {
        open_loop_poles: plant.poles(),
        zeros: plant.zeros(),
        placed: design.discrete_closed_loop_poles(),
        thesis_gains: thesis_canonical(params, false).closed_loop_eigenvalues(&k_thesis),
    })
}
