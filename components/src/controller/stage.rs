use super::{
    ControlLaw, DriveFigures, Excitation, PICKUP_REARM_S, PickUpWatch, RunawayWatch,
    SafetyEnvelope, ScriptedTorque, TrackingLaw, YawTracking, real_law, yield_to_balance,
};
use crate::plan::{ControllerConfig, Implementation, Plan};
use crate::simulate::{Board, InProcess, Tick};
use crate::{Error, Result};
use twip_interfaces::{FLAG_FAULT, Role, StateEstimate, TorqueCommand, VelocityCommand, topics};

/// The control-law role, as every executor runs it (the process node, `twip simulate`, the
/// reproduction): the law of the launch file plus its excitation, inside the safety envelope,
/// with bumpless transfer when it takes over from another controller. Pure: no clock, no I/O.
#[derive(Debug)]
pub struct ControllerStage<L: ControlLaw = Box<dyn ControlLaw>> {
    law: L,
    excitation: Option<Excitation>,
    envelope: SafetyEnvelope,
    period_s: f64,
    pub faults: u64,
    pub max_abs_torque: f64,
    pub last_torque: f64,
    /// Bumpless transfer: added to the law's output, shrinking by `decay` every cycle.
    offset: f64,
    decay: f64,
    /// The replaced controller's last torque, to be matched by the next command.
    pending_takeover: Option<f64>,
    /// The same for the torque difference (turning), and its decaying offset.
    pending_yaw_takeover: Option<f64>,
    yaw_offset: f64,
    /// The offset a takeover started with, N·m (for the report).
    pub takeover_offset_nm: Option<f64>,
    /// The source of the last estimate and this stage's last command (cycle, torque, usable).
    last_input_source: Option<u32>,
    last_command: Option<(u64, f64, bool)>,
    /// Driving (a launch with a set-point): the law tracking the shaped speed.
    tracking: Option<TrackingLaw>,
    /// Turning (a launch with a set-point): the heading loop.
    yaw: Option<YawTracking>,
    /// The speed and yaw rate the commands drive toward: the set-point's while it is valid,
    /// else 0.
    speed_m_s: f64,
    yaw_rate_rad_s: f64,
    setpoint_valid: bool,
    /// Whether the last cycle's fresh command was refused: a run of refused commands (a
    /// relay republishes the same bad command every cycle) counts once.
    refusing: bool,
    /// The heading loop's sign check; once it fired, the robot no longer turns or drives
    /// (it stops and keeps balancing) for the rest of the run.
    runaway: RunawayWatch,
    /// The pick-up check (a balancing law's: none for the scripted mock, which drives robots
    /// on stands), and when it first fired, s.
    pick_up: Option<PickUpWatch>,
    pub first_pick_up_s: Option<f64>,
    pub drive: DriveFigures,
}

/// Beyond these a command is not a velocity any balancing robot drives at, but a broken
/// sender's (a unit slip, an uninitialised value): refused, counted, the robot stops. A
/// command within them but above the robot's own top speed is driven at its top speed.
pub const MAX_COMMAND_SPEED_M_S: f64 = 10.0;
pub const MAX_COMMAND_YAW_RATE_RAD_S: f64 = 20.0;

/// Standing still, for the time from a dead-man stop: under these (the estimate's).
pub const STANDSTILL_SPEED_M_S: f64 = 0.005;
pub const STANDSTILL_YAW_RATE_RAD_S: f64 = 0.02;

impl ControllerStage {
    /// The controller a plan asks for: the real law, or the scripted mock.
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        let cfg = &plan.launch.controller;
        let law = build_law(plan)?;
        let excitation = cfg
            .excitation
            .as_ref()
            .map(|x| Excitation::new(x, plan.launch.run.seed));
        let tracking = drive_law(plan, law.as_ref())?;
        let yaw = turn_law(plan)?;
        // The scripted mock drives robots on stands (the wheels-up runs): no pick-up check.
        let pick_up = (cfg.implementation == Implementation::Real && cfg.pick_up_check)
            .then(|| PickUpWatch::new(&plan.params, cfg.torque_limit_nm, plan.period_s()));
        Ok(ControllerStage::new(law, cfg, excitation, plan.period_s())
            .driving(tracking)
            .turning(yaw)
            .watching_pick_ups(pick_up))
    }
}

/// The heading loop, when the launch has a set-point (every law that drives turns).
pub fn turn_law(plan: &Plan) -> Result<Option<YawTracking>> {
    if !plan.has_role(Role::Setpoint) {
        return Ok(None);
    }
    let cfg = &plan.launch.controller;
    YawTracking::new(&plan.params, &cfg.drive, cfg.torque_limit_nm)
        .map(Some)
        .map_err(|e| Error::Config(format!("{}: [controller]: {e}", plan.launch_file)))
}

/// The law that drives, when the launch has a set-point: the state feedback's gains
/// tracking a reference. A law that cannot drive is refused, naming why.
pub fn drive_law(plan: &Plan, law: &dyn ControlLaw) -> Result<Option<TrackingLaw>> {
    if !plan.has_role(Role::Setpoint) {
        return Ok(None);
    }
    let cfg = &plan.launch.controller;
    let Some(k) = law.state_gains() else {
        return Err(Error::Config(format!(
            "{}: [setpoint] asks the robot to drive, and [controller] law = \"{}\"{} cannot: \
             driving tracks a reference of the whole state (the wheel angle, its rate, the lean, \
             its rate), which only state feedback (lqr, pole_placement, manual) acts on",
            plan.launch_file,
            cfg.law.name(),
            if cfg.implementation == Implementation::Mock {
                " (the scripted mock)"
            } else {
                ""
            }
        )));
    };
    TrackingLaw::new(k, &plan.params, &cfg.drive, cfg.torque_limit_nm)
        .map(Some)
        .map_err(|e| Error::Config(format!("{}: [controller]: {e}", plan.launch_file)))
}

impl<L: ControlLaw> ControllerStage<L> {
    pub fn new(
        law: L,
        cfg: &ControllerConfig,
        excitation: Option<Excitation>,
        period_s: f64,
    ) -> Self {
        ControllerStage {
            law,
            excitation,
            envelope: SafetyEnvelope::new(
                cfg.torque_limit_nm,
                cfg.fall_cutoff_rad,
                cfg.rearm_below_rad,
            ),
            period_s,
            faults: 0,
            max_abs_torque: 0.0,
            last_torque: f64::NAN,
            offset: 0.0,
            decay: (-period_s / cfg.takeover_s).exp(),
            pending_takeover: None,
            pending_yaw_takeover: None,
            yaw_offset: 0.0,
            takeover_offset_nm: None,
            last_input_source: None,
            last_command: None,
            tracking: None,
            yaw: None,
            speed_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
            setpoint_valid: false,
            refusing: false,
            runaway: RunawayWatch::default(),
            pick_up: None,
            first_pick_up_s: None,
            drive: DriveFigures::default(),
        }
    }

    /// The same controller driving with `tracking` (none: balancing in place).
    pub fn driving(mut self, tracking: Option<TrackingLaw>) -> Self {
        self.tracking = tracking;
        self
    }

    /// The same controller turning with `yaw` (none: a torque difference of 0).
    pub fn turning(mut self, yaw: Option<YawTracking>) -> Self {
        self.yaw = yaw;
        self
    }

    /// With the pick-up check `watch` (none: no check).
    pub fn watching_pick_ups(mut self, watch: Option<PickUpWatch>) -> Self {
        self.pick_up = watch;
        self
    }

    pub fn pick_up(&self) -> Option<&PickUpWatch> {
        self.pick_up.as_ref()
    }

    pub fn yaw_tracking(&self) -> Option<&YawTracking> {
        self.yaw.as_ref()
    }

    pub fn tracking(&self) -> Option<&TrackingLaw> {
        self.tracking.as_ref()
    }

    /// The set-point for cycle `cycle`: the newest command received and its age, s (in
    /// lockstep simulated time), or none if none has come. A command older than its
    /// validity, faulty or not finite means stop (the dead-man rule): the shaped speed goes
    /// to 0 and the robot holds where its reference comes to rest.
    pub fn set_point(&mut self, cycle: u64, newest: Option<(&VelocityCommand, f64)>) {
        let fresh = newest.filter(|(c, age)| *age <= c.valid_for_ns as f64 * 1e-9);
        let valid = fresh.filter(|(c, _)| {
            let ok = c.header.flags & FLAG_FAULT == 0
                && c.forward_m_s.abs() <= MAX_COMMAND_SPEED_M_S
                && c.yaw_rate_rad_s.abs() <= MAX_COMMAND_YAW_RATE_RAD_S;
            if !ok && !self.refusing {
                self.drive.refused_commands += 1;
                if self.drive.refused_commands == 1 {
                    tracing::warn!(
                        "controller: refused a set-point of {} m/s, {} rad/s{} (within \
                         ±{MAX_COMMAND_SPEED_M_S} m/s and ±{MAX_COMMAND_YAW_RATE_RAD_S} \
                         rad/s, finite and not flagged faulty is a command): the robot stops",
                        c.forward_m_s,
                        c.yaw_rate_rad_s,
                        if c.header.flags & FLAG_FAULT != 0 {
                            ", flagged faulty"
                        } else {
                            ""
                        }
                    );
                }
            }
            ok
        });
        self.refusing = fresh.is_some() && valid.is_none();
        self.speed_m_s = valid.map(|(c, _)| c.forward_m_s).unwrap_or(0.0);
        self.yaw_rate_rad_s = valid.map(|(c, _)| c.yaw_rate_rad_s).unwrap_or(0.0);
        if self.setpoint_valid && valid.is_none() {
            self.drive.deadman_stops += 1;
            if self.drive.first_deadman_stop_s.is_none() {
                self.drive.first_deadman_stop_s = Some(cycle as f64 * self.period_s);
            }
        }
        if valid.is_none() {
            self.drive.stale_cycles += 1;
        }
        self.setpoint_valid = valid.is_some();
    }

    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    pub fn law(&self) -> &L {
        &self.law
    }

    pub fn disarm_events(&self) -> u64 {
        self.envelope.disarm_events
    }

    /// One cycle: the estimate of cycle k → the torque command of cycle k.
    pub fn command(&mut self, est: &StateEstimate, out: &mut TorqueCommand) {
        let cycle = est.header.cycle;
        // A new estimator (a swap) sees the state differently, by its estimation error times
        // the gains: continue the last command and let the difference decay, as at a
        // controller takeover.
        let source = est.header.source;
        if self.last_input_source.is_some_and(|s| s != source)
            && let Some((c, torque, usable)) = self.last_command
            && c + 1 == cycle
            && usable
        {
            self.pending_takeover = Some(torque);
        }
        self.last_input_source = Some(source);
        let t = cycle as f64 * self.period_s;
        if self.drive.heading_runaway_at_s.is_some() {
            // Crossed wiring turns every command into a spin: stop and stand.
            self.speed_m_s = 0.0;
            self.yaw_rate_rad_s = 0.0;
        }
        let faulty = est.header.flags & FLAG_FAULT != 0;
        let law = &mut self.law;
        let (tracking, speed, dt) = (&mut self.tracking, self.speed_m_s, self.period_s);
        let exc = self.excitation.as_ref().map(|e| e.at(t)).unwrap_or(0.0);
        let (offset, pending) = (&mut self.offset, self.pending_takeover.take());
        let mut raw = 0.0;
        let (o, rearmed) = self.envelope.apply(&est.x, faulty, || {
            raw = match tracking {
                Some(tr) => tr.torque(speed, dt, &est.x),
                None => law.torque(t, &est.x),
            } + exc;
            if let Some(previous) = pending {
                *offset = previous - raw;
            }
            // Added only when non-zero, so a run without a takeover is bit for bit the law.
            if *offset != 0.0 {
                raw += *offset;
            }
            raw
        });
        let (o, set_down) = self.watch_pick_up(&est.x, o, t);
        if pending.is_some() && o.armed && !o.fault {
            self.takeover_offset_nm = Some(self.offset);
        }
        self.offset *= self.decay;
        if self.offset.abs() < 1e-9 {
            self.offset = 0.0;
        }
        if rearmed || set_down {
            self.law.reset();
            if let Some(tr) = &mut self.tracking {
                tr.reset();
            }
            if let Some(y) = &mut self.yaw {
                y.reset();
            }
            self.offset = 0.0;
            self.yaw_offset = 0.0;
        }
        // The turn, only on a command the motors act on; it yields to balancing.
        let limit = self.envelope.torque_limit_nm();
        // Held off the ground no torque at all: the heading loop would spin the lifted wheels
        // against each other.
        let held = self.pick_up.as_ref().is_some_and(|w| w.held());
        out.yaw_torque_nm = match &mut self.yaw {
            Some(y)
                if o.armed && !o.fault && !held && self.drive.heading_runaway_at_s.is_none() =>
            {
                let mut d = y.torque(self.yaw_rate_rad_s, dt, est.yaw_rad, est.yaw_rate_rad_s);
                // Bumpless as the torque is: the replaced controller's Δτ, then the
                // difference decays.
                if let Some(previous) = self.pending_yaw_takeover.take() {
                    self.yaw_offset = previous - d;
                }
                if self.yaw_offset != 0.0 {
                    d += self.yaw_offset;
                    self.yaw_offset *= self.decay;
                    if self.yaw_offset.abs() < 1e-9 {
                        self.yaw_offset = 0.0;
                    }
                }
                let d = yield_to_balance(d, o.torque_nm, limit);
                let error = y.reference[0] - est.yaw_rad;
                if self
                    .runaway
                    .update(error, d, super::yaw::RUNAWAY_MIN_PUSH * limit, est.yaw_rad)
                {
                    self.drive.heading_runaway_at_s = Some(t);
                    tracing::error!(
                        "controller: the heading loop runs away at {t:.2} s: the robot turned at least \
                         {:.2} rad against the torque difference pushing it back (heading error \
                         {error:.2} rad): left and right are crossed (the motors' leads or the \
                         encoders' channels; see the wiring table), or a wheel is blocked. It \
                         no longer turns or drives: it stops and keeps balancing",
                        super::yaw::RUNAWAY_TURN_RAD
                    );
                }
                // The twins' check: going straight, pushing.
                let s = y.shaper();
                if s.rate == 0.0 && s.accel == 0.0 && o.torque_nm.abs() >= 0.1 * limit {
                    self.drive.straight_s += dt;
                    self.drive.straight_abs_torque_sum += o.torque_nm.abs();
                    self.drive.straight_turn_torque_sum += d * o.torque_nm.signum();
                }
                d
            }
            _ => {
                // A push the sign check watches is one the loop acted on all along.
                self.runaway = RunawayWatch::default();
                0.0
            }
        };
        if let Some(tr) = &self.tracking {
            let v = tr.shaper().rate.abs();
            self.drive.max_reference_speed_m_s = self.drive.max_reference_speed_m_s.max(v);
            if o.armed && !o.fault {
                self.track(est, cycle);
            }
        }
        if o.fault {
            self.faults += 1;
            out.header.flags |= FLAG_FAULT;
        }
        self.last_command = Some((cycle, o.torque_nm, o.armed && !o.fault));
        out.torque_nm = o.torque_nm;
        out.unlimited_torque_nm = raw;
        out.armed = o.armed as u32;
        out.saturated = o.saturated as u32;
        self.max_abs_torque = self.max_abs_torque.max(o.torque_nm.abs());
        self.last_torque = o.torque_nm;
    }

    /// The pick-up check on the envelope's outcome `o` at time `t`: held off the ground, the
    /// command is 0 N·m (still armed: a pick-up is not a fall); returns the command and
    /// whether the robot was set down this cycle (the law starts again).
    fn watch_pick_up(
        &mut self,
        x: &[f64; 4],
        mut o: super::SafetyOutcome,
        t: f64,
    ) -> (super::SafetyOutcome, bool) {
        let rearm = self.envelope.rearm_below_rad();
        let Some(w) = &mut self.pick_up else {
            return (o, false);
        };
        if o.fault || !o.armed {
            w.forget();
            return (o, false);
        }
        let was_held = w.held();
        let reference = self
            .tracking
            .as_ref()
            .map_or(0.0, |t| t.reference().state[1]);
        let (held, set_down) = w.update(x, reference, rearm);
        if held {
            if !was_held {
                self.first_pick_up_s.get_or_insert(t);
                tracing::warn!(
                    "controller: picked up at {t:.2} s (the wheels spun up under a still, upright \
                     body): 0 V, no turning, until the wheels are still and the body upright \
                     for {PICKUP_REARM_S} s (held on, it races them again and is found again)"
                );
            }
            o.torque_nm = 0.0;
            o.saturated = false;
        } else if set_down {
            tracing::info!("controller: set down at {t:.2} s: balancing again");
        }
        (o, set_down)
    }

    /// The tracking figures of one armed cycle on a usable estimate.
    fn track(&mut self, est: &StateEstimate, cycle: u64) {
        let (Some(tr), d) = (&self.tracking, &mut self.drive) else {
            return;
        };
        let r = tr.wheel_radius_m();
        let speed = est.x[1] * r;
        let e = (tr.reference().state[1] - est.x[1]) * r;
        d.tracked_cycles += 1;
        d.speed_error_sq_sum += e * e;
        let mut yaw_rate = 0.0;
        if let Some(y) = &self.yaw
            && est.yaw_rad.is_finite()
            && est.yaw_rate_rad_s.is_finite()
        {
            let [psi, rate] = y.reference;
            let e = rate - est.yaw_rate_rad_s;
            d.yaw_rate_error_sq_sum += e * e;
            d.max_heading_error_rad = d.max_heading_error_rad.max((psi - est.yaw_rad).abs());
            d.max_reference_yaw_rate_rad_s = d.max_reference_yaw_rate_rad_s.max(rate.abs());
            yaw_rate = est.yaw_rate_rad_s;
        }
        if let Some(stop) = d.first_deadman_stop_s
            && d.standstill_after_deadman_s.is_none()
            && speed.abs() < STANDSTILL_SPEED_M_S
            && yaw_rate.abs() < STANDSTILL_YAW_RATE_RAD_S
            && tr.shaper().rate == 0.0
        {
            d.standstill_after_deadman_s = Some(cycle as f64 * self.period_s - stop);
        }
    }

    /// Bumpless transfer: this controller replaces one whose last command was `previous`
    /// (of the cycle just before `cycle`). Its next command equals that torque, and the
    /// difference to its own law decays with the time constant `takeover_s`: the swap adds no
    /// step to the torque, whatever the two laws disagree on.
    pub fn take_over(&mut self, cycle: u64, previous: &TorqueCommand) {
        let continuous = previous.header.cycle + 1 == cycle;
        let usable = previous.armed == 1
            && previous.header.flags & FLAG_FAULT == 0
            && previous.torque_nm.is_finite();
        if continuous && usable {
            self.pending_takeover = Some(previous.torque_nm);
            // A warm standby's heading reference started where the robot was when the
            // standby did: it starts again where the robot is now.
            if let Some(y) = &mut self.yaw {
                y.reset();
                if previous.yaw_torque_nm.is_finite() {
                    self.pending_yaw_takeover = Some(previous.yaw_torque_nm);
                }
            }
        }
    }
}

/// The control law a plan asks for.
pub fn build_law(plan: &Plan) -> Result<Box<dyn ControlLaw>> {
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

/// The control law in one process: the estimate of the cycle and, with a set-point, its newest
/// command aged in simulated time (the dead-man rule's clock in lockstep).
pub struct ControllerInProcess {
    stage: ControllerStage,
    setpoint: bool,
}

impl ControllerInProcess {
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        Ok(ControllerInProcess {
            stage: ControllerStage::from_plan(plan)?,
            setpoint: plan.has_role(Role::Setpoint),
        })
    }
}

impl InProcess for ControllerInProcess {
    fn cycle(&mut self, tick: Tick, board: &mut Board) {
        if self.setpoint {
            let aged = board.get(topics::SETPOINT).map(|c| {
                let age = (tick.cycle - c.header.cycle) as f64 * tick.period_s;
                (*c, age)
            });
            self.stage
                .set_point(tick.cycle, aged.as_ref().map(|(c, age)| (c, *age)));
        }
        let Some(est) = board.get(topics::STATE_ESTIMATE).copied() else {
            return;
        };
        let mut cmd: TorqueCommand = tick.sample();
        self.stage.command(&est, &mut cmd);
        board.put(topics::TORQUE_COMMAND, cmd);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Constant(f64);
    impl ControlLaw for Constant {
        fn torque(&mut self, _t: f64, _x: &[f64; 4]) -> f64 {
            self.0
        }
    }

    fn estimate(cycle: u64) -> StateEstimate {
        let mut e = StateEstimate::default();
        e.header.cycle = cycle;
        e
    }

    /// A driving robot held off the ground: once the pick-up check fires, neither the
    /// balancing torque nor the heading loop's difference reaches the wheels (a heading error
    /// would otherwise spin the lifted wheels against each other), whatever is asked.
    #[test]
    fn a_held_robot_gets_no_torque_and_no_turn() {
        let plan = Plan::resolve_text(
            "[run]\nclock = \"lockstep\"\nduration_s = 1.0\n\
             [setpoint]\nscript = [[0.0, 0.05, 0.3]]\n",
            "held.toml",
            std::path::Path::new("."),
            &Default::default(),
            "t",
        )
        .unwrap();
        let mut c = ControllerStage::from_plan(&plan).unwrap();
        let command = VelocityCommand {
            forward_m_s: 0.05,
            yaw_rate_rad_s: 0.3,
            valid_for_ns: 1_000_000_000,
            ..Default::default()
        };
        let mut last = TorqueCommand::default();
        for k in 0..1000 {
            c.set_point(k, Some((&command, 0.0)));
            // Wheels racing at 3 rad/s under a body held still and upright; the heading
            // left behind its reference.
            let mut e = estimate(k);
            e.x = [0.003 * k as f64, 3.0, 0.0, 0.0];
            e.yaw_rad = 0.0;
            e.yaw_rate_rad_s = 0.0;
            let mut out = TorqueCommand::default();
            c.command(&e, &mut out);
            last = out;
        }
        // Without the balancing torque the heading loop would have the whole limit for its
        // error of a second at 0.3 rad/s.
        assert_eq!(c.pick_up().unwrap().events, 1);
        assert!(c.first_pick_up_s.unwrap() < 0.3, "{:?}", c.first_pick_up_s);
        assert_eq!((last.torque_nm, last.yaw_torque_nm), (0.0, 0.0), "{last:?}");
        assert_eq!(last.armed, 1, "a pick-up is not a fall");
    }

    #[test]
    fn a_takeover_continues_the_previous_torque_and_hands_over_smoothly() {
        let cfg = ControllerConfig::default();
        let mut c = ControllerStage::new(Constant(1.0), &cfg, None, 1e-3);
        let mut prev = TorqueCommand {
            torque_nm: 0.4,
            armed: 1,
            ..Default::default()
        };
        prev.header.cycle = 99;
        c.take_over(100, &prev);
        let mut torques = vec![];
        for k in 100..400 {
            let mut out = TorqueCommand::default();
            c.command(&estimate(k), &mut out);
            torques.push(out.torque_nm);
        }
        assert!((torques[0] - 0.4).abs() < 1e-12, "no step at the swap");
        assert!((c.takeover_offset_nm.unwrap() + 0.6).abs() < 1e-12);
        // Monotone towards the law's 1 N·m, never a step larger than the first one.
        let steps: Vec<f64> = torques.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(
            steps
                .iter()
                .all(|s| *s >= 0.0 && *s <= 0.6 * (1.0 - c.decay) + 1e-12)
        );
        // After 6 time constants (300 ms at 50 ms) within e^−6 ≈ 0.25 % of the offset.
        assert!((torques[299] - 1.0).abs() < 0.6 * 0.003, "{}", torques[299]);
        assert!(
            (torques[299] - 1.0).abs() > 0.6 * 0.002,
            "decays, not jumps"
        );
    }

    #[test]
    fn a_new_estimator_adds_no_step_to_the_torque() {
        struct Gain;
        impl ControlLaw for Gain {
            fn torque(&mut self, _t: f64, x: &[f64; 4]) -> f64 {
                -100.0 * x[2]
            }
        }
        let cfg = ControllerConfig::default();
        let mut c = ControllerStage::new(Gain, &cfg, None, 1e-3);
        let mut out = TorqueCommand::default();
        let mut e = estimate(10);
        e.header.source = 3;
        e.x[2] = 0.001;
        c.command(&e, &mut out);
        assert!((out.torque_nm + 0.1).abs() < 1e-12);
        // The replacement sees 3 mrad more tilt: without bumpless transfer a 0.3 N·m step.
        let mut e = estimate(11);
        e.header.source = 3 | 1 << 3;
        e.x[2] = 0.004;
        c.command(&e, &mut out);
        assert!((out.torque_nm + 0.1).abs() < 1e-12, "{}", out.torque_nm);
        let mut e = estimate(12);
        e.header.source = 3 | 1 << 3;
        e.x[2] = 0.004;
        c.command(&e, &mut out);
        assert!(
            out.torque_nm < -0.1 && out.torque_nm > -0.4,
            "decays towards −0.4"
        );
    }

    #[test]
    fn no_takeover_from_a_stale_or_disarmed_command() {
        let cfg = ControllerConfig::default();
        let mut c = ControllerStage::new(Constant(1.0), &cfg, None, 1e-3);
        let mut stale = TorqueCommand {
            torque_nm: 0.4,
            armed: 1,
            ..Default::default()
        };
        stale.header.cycle = 50;
        c.take_over(100, &stale);
        let mut out = TorqueCommand::default();
        c.command(&estimate(100), &mut out);
        assert_eq!(out.torque_nm, 1.0, "after an outage the law acts at once");
        let mut disarmed = TorqueCommand::default();
        disarmed.header.cycle = 100;
        c.take_over(101, &disarmed);
        c.command(&estimate(101), &mut out);
        assert_eq!(out.torque_nm, 1.0);
        assert!(c.takeover_offset_nm.is_none());
    }

    #[test]
    fn a_stale_set_point_stops_the_robot_and_is_counted_once() {
        let p = twip_model::Params::thesis();
        let law = crate::controller::StateFeedbackLaw::lqr(&p, &Default::default(), 1e-3).unwrap();
        let cfg = ControllerConfig::default();
        let tracking = TrackingLaw::new(law.k, &p, &cfg.drive, cfg.torque_limit_nm).unwrap();
        let mut c = ControllerStage::new(law, &cfg, None, 1e-3).driving(Some(tracking));
        let sp = VelocityCommand {
            forward_m_s: 0.05,
            valid_for_ns: 500_000_000,
            ..Default::default()
        };
        let mut out = TorqueCommand::default();
        // Nothing has come yet: standing, and no stop counted (nothing was valid).
        c.set_point(0, None);
        assert_eq!(c.speed_m_s, 0.0);
        for k in 1..1000 {
            c.set_point(k, Some((&sp, 0.1)));
            c.command(&estimate(k), &mut out);
        }
        assert_eq!(c.speed_m_s, 0.05);
        assert!(c.tracking().unwrap().shaper().rate > 0.0);
        // Older than its validity: stop, counted once however long it stays stale.
        c.set_point(1000, Some((&sp, 0.5001)));
        c.set_point(1001, Some((&sp, 0.6)));
        assert_eq!(c.speed_m_s, 0.0);
        assert_eq!(c.drive.deadman_stops, 1);
        assert_eq!(c.drive.first_deadman_stop_s, Some(1.0));
        assert_eq!(c.drive.stale_cycles, 3);
        // A faulty or non-finite command is no command.
        let faulty = VelocityCommand {
            header: twip_interfaces::Header {
                flags: FLAG_FAULT,
                ..Default::default()
            },
            ..sp
        };
        c.set_point(1002, Some((&sp, 0.0)));
        c.set_point(1003, Some((&faulty, 0.0)));
        let nan = VelocityCommand {
            forward_m_s: f64::NAN,
            ..sp
        };
        c.set_point(1004, Some((&sp, 0.0)));
        c.set_point(1005, Some((&nan, 0.0)));
        assert_eq!((c.speed_m_s, c.drive.deadman_stops), (0.0, 3));
        // Out of range (a unit slip: mm/s sent as m/s; a NaN yaw); a run of refused commands
        // counts once however many cycles it lasts.
        let absurd = VelocityCommand {
            forward_m_s: 50.0,
            ..sp
        };
        let nan_yaw = VelocityCommand {
            yaw_rate_rad_s: f64::NAN,
            ..sp
        };
        c.set_point(1006, Some((&sp, 0.0)));
        c.set_point(1007, Some((&absurd, 0.0)));
        c.set_point(1008, Some((&absurd, 0.001)));
        assert_eq!((c.speed_m_s, c.drive.deadman_stops), (0.0, 4));
        c.set_point(1009, Some((&nan_yaw, 0.0)));
        // faulty, NaN, and 50 m/s followed by a NaN yaw: three runs of refused commands.
        assert_eq!(c.drive.refused_commands, 3);
        // A stale command is not refused: it is old.
        c.set_point(1010, Some((&absurd, 9.0)));
        assert_eq!(c.drive.refused_commands, 3);
        c.set_point(1011, Some((&absurd, 0.0)));
        assert_eq!(c.drive.refused_commands, 4, "a new run after a stale cycle");
    }

    #[test]
    fn a_controller_taking_over_while_driving_starts_its_reference_where_the_robot_is() {
        let p = twip_model::Params::thesis();
        let law = crate::controller::StateFeedbackLaw::lqr(&p, &Default::default(), 1e-3).unwrap();
        let cfg = ControllerConfig::default();
        let mut tracking = TrackingLaw::new(law.k, &p, &cfg.drive, cfg.torque_limit_nm).unwrap();
        // The robot 2 m along (32.8 rad of wheel) at 0.05 m/s, told to keep going: the
        // torque is the cruise's, not a drive back to the origin.
        let r = p.body.wheel_radius_m;
        let x = [2.0 / r, 0.05 / r, 0.0, 0.0];
        let tau = tracking.torque(0.05, 1e-3, &x);
        let cruise = tracking.reference().torque_nm;
        assert!((tau - cruise).abs() < 1e-6, "{tau} vs {cruise}");
        assert!((tracking.shaper().position - 2.0).abs() < 1e-3);
        // After a reset (a fall) it starts again from where the robot then is.
        tracking.reset();
        let x = [1.0 / r, 0.0, 0.0, 0.0];
        tracking.torque(0.0, 1e-3, &x);
        assert!((tracking.shaper().position - 1.0).abs() < 1e-9);
    }
}
