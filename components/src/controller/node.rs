//! Control-law process: wakes on each state estimate, publishes the torque command.

use super::{ControlLaw, SafetyEnvelope, ScriptedTorque, StateFeedbackLaw, TransferFunctionLaw};
use crate::plan::{ControlLaw as LawKind, Implementation};
use crate::runtime::{Context, Emit, FinalReport, Stage, run_stage};
use crate::{Error, Result};
use twip_interfaces::{ComponentStatus, FLAG_FAULT, StateEstimate, TorqueCommand, topics};

struct ControllerStage {
    law: Box<dyn ControlLaw>,
    excitation: Option<super::Excitation>,
    envelope: SafetyEnvelope,
    period_s: f64,
    faults: u64,
    max_abs_torque: f64,
    last_torque: f64,
}

impl Stage for ControllerStage {
    type In = StateEstimate;
    type Out = TorqueCommand;

    fn process(&mut self, est: &StateEstimate, out: &mut TorqueCommand) -> Emit {
        let t = est.header.cycle as f64 * self.period_s;
        let faulty = est.header.flags & FLAG_FAULT != 0;
        let law = &mut self.law;
        let exc = self.excitation.as_ref().map(|e| e.at(t)).unwrap_or(0.0);
        let mut raw = 0.0;
        let (o, rearmed) = self.envelope.apply(&est.x, faulty, || {
            raw = law.torque(t, &est.x) + exc;
            raw
        });
        if rearmed {
            self.law.reset();
        }
        if o.fault {
            self.faults += 1;
            out.header.flags |= FLAG_FAULT;
        }
        out.torque_nm = o.torque_nm;
        out.unlimited_torque_nm = raw;
        out.armed = o.armed as u32;
        out.saturated = o.saturated as u32;
        self.max_abs_torque = self.max_abs_torque.max(o.torque_nm.abs());
        self.last_torque = o.torque_nm;
        Emit::Publish
    }

    fn status(&self, s: &mut ComponentStatus) {
        s.torque_nm = self.last_torque;
    }

    fn report(&self, r: &mut FinalReport) {
        r.max_abs_torque_nm = Some(self.max_abs_torque);
        r.disarm_events = Some(self.envelope.disarm_events);
    }

    fn faults(&self) -> u64 {
        self.faults
    }
}

/// The real control law a controller section names, discretised at period dt.
pub fn real_law(
    p: &twip_model::Params,
    cfg: &crate::plan::ControllerConfig,
    dt: f64,
) -> std::result::Result<Box<dyn ControlLaw>, twip_model::ModelError> {
    let limit = cfg.torque_limit_nm;
    Ok(match cfg.law {
        LawKind::Lqr => Box::new(StateFeedbackLaw::lqr(p, &cfg.lqr, dt)?),
        LawKind::PolePlacement => Box::new(StateFeedbackLaw::pole_placement(
            p,
            &cfg.pole_placement,
            dt,
        )?),
        LawKind::Manual => Box::new(StateFeedbackLaw::manual(&cfg.manual)?),
        LawKind::Pid => Box::new(TransferFunctionLaw::pid(&cfg.pid, dt, limit)?),
        LawKind::LeadLag => Box::new(TransferFunctionLaw::lead_lag(&cfg.lead_lag, dt, limit)?),
        LawKind::TransferFunction => Box::new(TransferFunctionLaw::generic(
            &cfg.transfer_function,
            dt,
            limit,
        )?),
    })
}

/// Builds the control law a plan asks for.
pub fn build_law(plan: &crate::plan::Plan) -> Result<Box<dyn ControlLaw>> {
    let cfg = &plan.launch.controller;
    let law: Box<dyn ControlLaw> = match cfg.implementation {
        Implementation::Real => real_law(&plan.params, cfg, plan.period_s())?,
        Implementation::Mock => {
            let path = cfg.script.file.as_deref().map(|f| plan.resolve_path(f));
            Box::new(
                ScriptedTorque::new(&cfg.script, path.as_deref()).map_err(|e| {
                    Error::Config(format!("{}: [controller.script]: {e}", plan.launch_file))
                })?,
            )
        }
    };
    Ok(law)
}

pub fn run(ctx: Context) -> Result<()> {
    let cfg = &ctx.plan.launch.controller;
    let law = build_law(&ctx.plan)?;
    let what = law.describe();
    if !what.is_empty() {
        tracing::info!("{}: {what}", cfg.law.name());
    }
    let stage = ControllerStage {
        law,
        excitation: cfg
            .excitation
            .as_ref()
            .map(|x| super::Excitation::new(x, ctx.plan.launch.run.seed)),
        envelope: SafetyEnvelope::new(
            cfg.torque_limit_nm,
            cfg.fall_cutoff_rad,
            cfg.rearm_below_rad,
        ),
        period_s: ctx.plan.period_s(),
        faults: 0,
        max_abs_torque: 0.0,
        last_torque: f64::NAN,
    };
    run_stage(
        ctx,
        topics::STATE_ESTIMATE,
        Some(topics::TORQUE_COMMAND),
        stage,
    )
}

/// Builds the control law of a plan without running it, so the launcher can refuse a plan
/// whose law cannot be designed (uncontrollable model, bad poles, bad CSV profile) before
/// anything starts. Errors name the launch file and the law's section.
pub fn preflight(plan: &crate::plan::Plan) -> Result<()> {
    build_law(plan).map(|_| ()).map_err(|e| match e {
        Error::Model(m) => Error::Config(format!(
            "{}: [controller.{}]: {m}",
            plan.launch_file,
            plan.launch.controller.law.name()
        )),
        other => other,
    })
}
