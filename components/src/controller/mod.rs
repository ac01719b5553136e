//! The control law: state estimate → torque command.
//!
//! Real: the law named in the launch file — [`StateFeedbackLaw`] (LQR, pole placement,
//! manual gains) or [`TransferFunctionLaw`] (PID, lead-lag, any proper C(s) on θ2), all
//! discretised for the control rate. Mock: [`ScriptedTorque`], a scripted command (zero, step,
//! chirp or a CSV profile) that ignores the state. Every law runs
//! inside the same [`SafetyEnvelope`]: torque limit, fall cutoff with hysteresis, zero torque
//! on a faulty or non-finite estimate.
//!
//! Sign convention: τ > 0 drives the wheels forward; the body feels −τ. A forward lean
//! (θ2 > 0) is caught by driving the wheels forward under it. State feedback is τ = −K·x, so
//! the gain on θ2 is negative (`K[2] < 0`; test `leaning_forward_drives_forward`). A
//! transfer-function law is τ = +C(s)·θ2: the loop is 1 − C(s)·G2(s) = 0 with the thesis's
//! G2 = θ2/τ = −(H1 + H3)s/(…), i.e. ordinary negative feedback around −G2. With the other
//! sign the thesis's PID and lead-lag close an unstable loop (test in `design`).

mod excitation;
mod mock;
pub mod node;
mod safety;
mod stage;
mod state_feedback;
mod tf_law;
mod tracking;
mod yaw;

pub use excitation::Excitation;
pub use mock::ScriptedTorque;
pub use safety::{
    PICKUP_HOLD_S, PICKUP_REARM_S, PICKUP_SPEED_SHARE, PickUpWatch, SafetyEnvelope, SafetyOutcome,
};
pub use stage::{ControllerInProcess, ControllerStage, build_law, drive_law};

/// The control law as this crate runs it.
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Controller,
    process: |ctx, rt| crate::runtime::finish(node::run(ctx), rt),
    in_process: Some(|plan| Ok(Box::new(ControllerInProcess::from_plan(plan)?))),
};
pub use state_feedback::{FeedbackDesign, StateFeedbackLaw, design_model};
pub use tf_law::{TransferFunctionLaw, lead_lag_tf, pid_tf};
pub use tracking::{DriveError, Feedforward, RateShaper, Reference, TrackingLaw};
pub use yaw::{
    RUNAWAY_ERROR_RAD, RUNAWAY_MIN_PUSH, RUNAWAY_TURN_RAD, RunawayWatch, YawTracking,
    yield_to_balance,
};

use crate::plan::{ControllerConfig, LawKind};

/// The controller's own figures in its final report.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControllerFigures {
    /// The largest |τ| it commanded, standby warm-ups included, N·m (the loop's is the motor
    /// output's record of what it acted on).
    pub max_abs_torque_nm: f64,
    /// Its safety envelope's fall cut-offs.
    pub disarm_events: u64,
    /// The bumpless-transfer offset its takeover started with, N·m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub takeover_offset_nm: Option<f64>,
    /// Driving (a launch with a set-point): how it went.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<DriveFigures>,
    /// The pick-up check's (none without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick_up: Option<PickUpFigures>,
}

/// What the pick-up check saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PickUpFigures {
    /// Times it found the robot held off the ground (0 V until it stood upright and still).
    pub events: u64,
    /// When first, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_at_s: Option<f64>,
    /// The largest wheel-speed error with the body still while on the ground, rad/s, and the
    /// error past which it fires: the run's margin.
    pub max_error_rad_s: f64,
    pub threshold_rad_s: f64,
}

impl PickUpFigures {
    /// Two controllers' figures (a swap) as one run's.
    pub fn merge(a: PickUpFigures, b: PickUpFigures) -> PickUpFigures {
        PickUpFigures {
            events: a.events + b.events,
            first_at_s: match (a.first_at_s, b.first_at_s) {
                (Some(x), Some(y)) => Some(x.min(y)),
                (x, y) => x.or(y),
            },
            max_error_rad_s: a.max_error_rad_s.max(b.max_error_rad_s),
            threshold_rad_s: a.threshold_rad_s.min(b.threshold_rad_s),
        }
    }
}

/// A driving controller's figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DriveFigures {
    /// Times the set-point went stale (older than its validity, never came, or refused) after a
    /// valid one: the dead-man rule stopped the robot.
    pub deadman_stops: u64,
    /// When the first of them happened, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_deadman_stop_s: Option<f64>,
    /// Cycles driven without a valid set-point (standing by the dead-man rule).
    pub stale_cycles: u64,
    /// The fastest the shaped reference went, m/s.
    pub max_reference_speed_m_s: f64,
    /// Runs of fresh commands refused (flagged faulty, not finite, or beyond
    /// ±`MAX_COMMAND_SPEED_M_S` / ±`MAX_COMMAND_YAW_RATE_RAD_S`): each stops the robot.
    #[serde(default)]
    pub refused_commands: u64,
    /// Tracking: cycles driven armed on a usable estimate, and the sums of the squared
    /// errors against the shaped reference over them (the estimate's speed, m/s; its yaw
    /// rate, rad/s), so runs of several controllers (a swap) add up.
    #[serde(default)]
    pub tracked_cycles: u64,
    #[serde(default)]
    pub speed_error_sq_sum: f64,
    #[serde(default)]
    pub yaw_rate_error_sq_sum: f64,
    /// The largest heading error against the reference, rad.
    #[serde(default)]
    pub max_heading_error_rad: f64,
    /// The fastest the shaped yaw rate went, rad/s.
    #[serde(default)]
    pub max_reference_yaw_rate_rad_s: f64,
    /// From the first dead-man stop until the robot stood still (estimated speed under
    /// 5 mm/s and yaw rate under 0.02 rad/s), s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub standstill_after_deadman_s: Option<f64>,
    /// The twins' check: time driven straight (the yaw reference at rest) with the wheels
    /// pushing (|τ| at least a tenth of the limit), s, and over it Σ|τ| and Σ Δτ·sign(τ): the
    /// torque difference the heading loop needed to keep such a robot straight.
    #[serde(default)]
    pub straight_s: f64,
    #[serde(default)]
    pub straight_abs_torque_sum: f64,
    #[serde(default)]
    pub straight_turn_torque_sum: f64,
    /// When the heading loop's sign check fired (the robot turned far against the torque
    /// difference pushing it back: left and right crossed), s; it stopped turning and driving.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_runaway_at_s: Option<f64>,
}

/// The wheels disagree beyond this Δτ/τ (one wheel needing 10 % of a wheel's mean torque
/// more than its twin to go straight) over at least [`TWIN_CHECK_MIN_S`] of straight
/// driving: named.
pub const TWIN_IMBALANCE_BOUND: f64 = 0.05;
pub const TWIN_CHECK_MIN_S: f64 = 1.0;

impl DriveFigures {
    /// RMS speed error against the shaped reference, m/s.
    pub fn rms_speed_error_m_s(&self) -> Option<f64> {
        (self.tracked_cycles > 0)
            .then(|| (self.speed_error_sq_sum / self.tracked_cycles as f64).sqrt())
    }

    /// RMS yaw-rate error against the shaped reference, rad/s.
    pub fn rms_yaw_rate_error_rad_s(&self) -> Option<f64> {
        (self.tracked_cycles > 0)
            .then(|| (self.yaw_rate_error_sq_sum / self.tracked_cycles as f64).sqrt())
    }

    /// Going straight, the torque difference the heading loop needed per torque, Δτ/τ
    /// (positive: the right wheel needed more); none before [`TWIN_CHECK_MIN_S`] of it. On
    /// twins 0. Motors of other constants, an encoder that miscounts, a wheel larger than
    /// its twin all show here. Its sign does not say which motor is the weaker: under
    /// voltage drive a motor with a fifth less Kt and Ke has a fifth less back-EMF too, and
    /// at cruise, where the torque mostly pays the back-EMF, it pushes harder than its twin.
    pub fn twin_imbalance(&self) -> Option<f64> {
        (self.straight_s >= TWIN_CHECK_MIN_S && self.straight_abs_torque_sum > 0.0)
            .then(|| self.straight_turn_torque_sum / self.straight_abs_torque_sum)
    }

    /// Two controllers' figures as one run's (a swap: each drove part of it).
    pub fn merge(a: DriveFigures, b: DriveFigures) -> DriveFigures {
        let first = |x: Option<f64>, y: Option<f64>| match (x, y) {
            (Some(x), Some(y)) => Some(x.min(y)),
            (x, y) => x.or(y),
        };
        DriveFigures {
            deadman_stops: a.deadman_stops + b.deadman_stops,
            first_deadman_stop_s: first(a.first_deadman_stop_s, b.first_deadman_stop_s),
            stale_cycles: a.stale_cycles + b.stale_cycles,
            max_reference_speed_m_s: a.max_reference_speed_m_s.max(b.max_reference_speed_m_s),
            refused_commands: a.refused_commands + b.refused_commands,
            tracked_cycles: a.tracked_cycles + b.tracked_cycles,
            speed_error_sq_sum: a.speed_error_sq_sum + b.speed_error_sq_sum,
            yaw_rate_error_sq_sum: a.yaw_rate_error_sq_sum + b.yaw_rate_error_sq_sum,
            max_heading_error_rad: a.max_heading_error_rad.max(b.max_heading_error_rad),
            max_reference_yaw_rate_rad_s: a
                .max_reference_yaw_rate_rad_s
                .max(b.max_reference_yaw_rate_rad_s),
            standstill_after_deadman_s: first(
                a.standstill_after_deadman_s,
                b.standstill_after_deadman_s,
            ),
            straight_s: a.straight_s + b.straight_s,
            straight_abs_torque_sum: a.straight_abs_torque_sum + b.straight_abs_torque_sum,
            straight_turn_torque_sum: a.straight_turn_torque_sum + b.straight_turn_torque_sum,
            heading_runaway_at_s: first(a.heading_runaway_at_s, b.heading_runaway_at_s),
        }
    }
}

pub trait ControlLaw {
    /// Torque on the wheels, N·m, for state x at time t_s (s since the start of the run).
    fn torque(&mut self, t_s: f64, x: &[f64; 4]) -> f64;
    /// The envelope re-armed after a fall: forget any internal state.
    fn reset(&mut self) {}
    /// One line for the log: the gains or the transfer function.
    fn describe(&self) -> String {
        String::new()
    }
    /// Its gains K on [θ1, θ1', θ2, θ2'] if it is state feedback τ = −K·x: what a law
    /// needs to drive (it then tracks a reference, see [`TrackingLaw`]).
    fn state_gains(&self) -> Option<[f64; 4]> {
        None
    }
}

impl<L: ControlLaw + ?Sized> ControlLaw for Box<L> {
    fn torque(&mut self, t_s: f64, x: &[f64; 4]) -> f64 {
        (**self).torque(t_s, x)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn state_gains(&self) -> Option<[f64; 4]> {
        (**self).state_gains()
    }
}

impl<L: ControlLaw + ?Sized> ControlLaw for &mut L {
    fn torque(&mut self, t_s: f64, x: &[f64; 4]) -> f64 {
        (**self).torque(t_s, x)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn state_gains(&self) -> Option<[f64; 4]> {
        (**self).state_gains()
    }
}

impl core::fmt::Debug for dyn ControlLaw {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "ControlLaw({})", self.describe())
    }
}

/// The real control law a controller section names, discretised at period dt.
pub fn real_law(
    p: &twip_model::Params,
    cfg: &ControllerConfig,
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

/// Builds the control law of a plan without running it, so the launcher can refuse a plan
/// whose law cannot be designed (uncontrollable model, bad poles, bad CSV profile) before
/// anything starts. Errors name the launch file and the law's section.
pub fn preflight(plan: &crate::plan::Plan) -> crate::Result<()> {
    let law = build_law(plan).map_err(|e| match e {
        crate::Error::Model(m) => crate::Error::Config(format!(
            "{}: [controller.{}]: {m}{}",
            plan.launch_file,
            plan.launch.controller.law.name(),
            rate_note(plan).unwrap_or_default()
        )),
        other => other,
    })?;
    if let Some(tracking) = drive_law(plan, law.as_ref())? {
        let top = tracking.shaper().max_rate;
        let asked = plan
            .launch
            .setpoint
            .script
            .iter()
            .map(|r| r[1].abs())
            .fold(0.0, f64::max);
        if asked > top {
            tracing::warn!(
                "{}: [setpoint] asks for {asked} m/s, and this robot {}: the speed is held at {top:.3} m/s",
                plan.launch_file,
                tracking.describe()
            );
        }
    }
    Ok(())
}

/// The control rate the thesis's loop runs at, where every built-in law designs.
const REFERENCE_RATE_HZ: f64 = 1000.0;

/// When a law that designs at 1 kHz does not design at the plan's rate, the rate is the
/// cause: says so, and from or up to which rate it designs (bisected on a log scale; each
/// design takes microseconds). None when the law fails at 1 kHz too.
pub fn rate_note(plan: &crate::plan::Plan) -> Option<String> {
    let rate = plan.launch.run.rate_hz;
    let at = |hz: f64| {
        let mut p = plan.clone();
        p.launch.run.rate_hz = hz;
        build_law(&p).is_ok()
    };
    if rate == REFERENCE_RATE_HZ || !at(REFERENCE_RATE_HZ) {
        return None;
    }
    let (mut bad, mut good) = (rate.ln(), REFERENCE_RATE_HZ.ln());
    for _ in 0..40 {
        let mid = 0.5 * (bad + good);
        if at(mid.exp()) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    let edge = good.exp();
    let edge = if rate < REFERENCE_RATE_HZ {
        // Round up: the printed rate must design.
        let e = format_sig_up(edge);
        format!("it designs from {e} Hz up")
    } else {
        format!("it designs up to {} Hz", format_sig_down(edge))
    };
    Some(format!(
        "; the control rate is the cause: this law designs at {REFERENCE_RATE_HZ} Hz but not at \
         run.rate_hz = {rate} Hz; {edge}"
    ))
}

/// Three significant digits, rounded away from the edge (up / down), printed with exactly
/// the decimals those digits need (`1.23`, `1500`).
fn format_sig_up(x: f64) -> String {
    round_sig(x, f64::ceil)
}

fn format_sig_down(x: f64) -> String {
    round_sig(x, f64::floor)
}

/// (Not `twip_model::poly::format_sig`, which rounds to nearest: an edge must be rounded away.)
fn round_sig(x: f64, round: fn(f64) -> f64) -> String {
    let exp = x.log10().floor() as i32 - 2;
    let v = round(x / 10f64.powi(exp)) * 10f64.powi(exp);
    format!("{v:.*}", (-exp).max(0) as usize)
}

#[cfg(test)]
mod rate_note_tests {
    use super::*;

    #[test]
    fn edges_print_three_significant_digits_rounded_away_from_the_edge() {
        assert_eq!(format_sig_up(1.2201), "1.23");
        assert_eq!(format_sig_up(1.13), "1.13");
        assert_eq!(format_sig_down(1234.5), "1230");
        assert_eq!(format_sig_up(0.012301), "0.0124");
        for x in [1.1300000000000001, 1.49, 7.77, 1.0e4 / 3.0] {
            let s = format_sig_up(x);
            assert!(s.len() <= 6 && s.parse::<f64>().unwrap() >= x, "{x}: {s}");
        }
    }
}
