//! Control-law process: wakes on each state estimate, publishes the torque command.

use super::{ControlLaw, LqrLaw, SafetyEnvelope, ScriptedTorque};
use crate::plan::{ControlLaw as LawKind, Implementation};
use crate::runtime::{Context, Emit, FinalReport, Stage, run_stage};
use crate::{Error, Result};
use twip_interfaces::{ComponentStatus, FLAG_FAULT, StateEstimate, TorqueCommand, topics};

struct ControllerStage {
    law: Box<dyn ControlLaw>,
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
        let mut raw = 0.0;
        let (o, rearmed) = self.envelope.apply(&est.x, faulty, || {
            raw = law.torque(t, &est.x);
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

pub fn run(ctx: Context) -> Result<()> {
    let cfg = &ctx.plan.launch.controller;
    let law: Box<dyn ControlLaw> = match (cfg.implementation, cfg.law) {
        (Implementation::Real, LawKind::Lqr) => {
            let lqr = LqrLaw::design(&ctx.plan.params, &cfg.lqr, ctx.plan.period_s())?;
            tracing::info!("LQR gain K = {:.4?}", lqr.k.as_slice());
            Box::new(lqr)
        }
        (Implementation::Mock, _) => {
            let path = cfg.script.file.as_deref().map(|p| ctx.plan.resolve_path(p));
            Box::new(ScriptedTorque::new(&cfg.script, path.as_deref()).map_err(Error::Config)?)
        }
    };
    let stage = ControllerStage {
        law,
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
    run_stage(ctx, topics::STATE_ESTIMATE, topics::TORQUE_COMMAND, stage)
}

/// Builds the control law of a plan without running it, so the launcher can refuse a plan
/// whose law cannot be designed (uncontrollable model, bad CSV profile) before anything starts.
pub fn preflight(plan: &crate::plan::Plan) -> Result<()> {
    let cfg = &plan.launch.controller;
    match cfg.implementation {
        Implementation::Real => {
            LqrLaw::design(&plan.params, &cfg.lqr, plan.period_s())?;
        }
        Implementation::Mock => {
            let path = cfg.script.file.as_deref().map(|p| plan.resolve_path(p));
            ScriptedTorque::new(&cfg.script, path.as_deref()).map_err(|e| {
                Error::Config(format!("{}: [controller.script]: {e}", plan.launch_file))
            })?;
        }
    }
    Ok(())
}
