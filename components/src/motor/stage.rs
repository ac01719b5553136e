//! The motor output role as every executor runs it: torque command → voltages, the
//! watchdog, the figures of the commands it took.

use super::*;
use crate::simulate::{Board, InProcess, Tick};
use twip_interfaces::topics;

/// The motor output role, as every executor runs it (the process node, `twip simulate`, the
/// reproduction): torque command → voltages with the fault/disarm rule, the watchdog, and
/// 0 V when stopping. Pure: no clock, no I/O beyond its driver.
#[derive(Debug, Clone)]
pub struct MotorStage<D: MotorDriver = AnyMotorDriver> {
    driver: D,
    convert: TorqueToVoltage,
    pub watchdog: MotorWatchdog,
    /// Periods without a command before 0 V.
    pub watchdog_periods: u32,
    pub faults: u64,
    /// Commands or 0 V the driver failed to apply.
    pub driver_errors: u64,
    last: Option<(u32, u64, f64)>,
    /// Every change of the commands' source (a swap, a restart).
    pub source_changes: Vec<SourceChange>,
    /// What the loop acted on: figures of the commands this stage took (the active
    /// controller's only; a standby instance's warm-up never reaches it).
    pub taken: TakenCommands,
}

/// Figures of the torque commands the motor output acted on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TakenCommands {
    /// Largest |τ| commanded, N·m (0 before the first command).
    pub max_abs_torque_nm: f64,
    /// Fall cut-offs: commands that went from armed to disarmed (not for a fault).
    pub fall_cutoffs: u64,
    /// The cycle of the first fall cut-off.
    pub first_fall_cutoff_cycle: Option<u64>,
    armed: bool,
}

impl Default for TakenCommands {
    fn default() -> Self {
        TakenCommands {
            max_abs_torque_nm: 0.0,
            fall_cutoffs: 0,
            first_fall_cutoff_cycle: None,
            // Not armed until a command says so: a robot started lying down (disarmed from
            // its first command) has not fallen; it falls once it was up and armed.
            armed: false,
        }
    }
}

impl TakenCommands {
    pub(crate) fn observe(&mut self, cmd: &TorqueCommand) {
        let faulty = cmd.header.flags & FLAG_FAULT != 0;
        let armed = cmd.armed != 0;
        // The torque the motors were given: a faulty or disarmed command gets 0 V.
        if !faulty && armed && cmd.torque_nm.is_finite() {
            self.max_abs_torque_nm = self.max_abs_torque_nm.max(cmd.torque_nm.abs());
        }
        // A faulty estimate leaves the envelope's arming as it was: only a tilt beyond the
        // cut-off disarms it.
        if !faulty {
            if self.armed && !armed {
                self.fall_cutoffs += 1;
                self.first_fall_cutoff_cycle.get_or_insert(cmd.header.cycle);
            }
            self.armed = armed;
        }
    }
}

impl MotorStage<AnyMotorDriver> {
    /// The motor output a plan asks for, its driver opened (the H-bridges' outputs disabled
    /// until the first valid command).
    pub fn from_plan(plan: &Plan) -> Result<Self> {
        let cfg = &plan.launch.motor;
        let driver = match (cfg.implementation, cfg.driver_kind()) {
            (Implementation::Mock, MotorDriverKind::Mock) => {
                AnyMotorDriver::Simulated(SimulatedMotorDriver::default())
            }
            (Implementation::Real, MotorDriverKind::PwmSysfs) => {
                let Some(mut h) = cfg.hbridge.clone() else {
                    return Err(Error::Config(
                        "motor.hbridge: driver \"pwm_sysfs\" needs the H-bridges' wiring".into(),
                    ));
                };
                h.resolve_paths(|p| plan.resolve_path(p));
                let mut driver = hbridge::HBridgeMotorDriver::open(h, plan.period_s())?;
                // Only on the plant's emulated bridges: a lockstep run outruns the wall
                // clock, so on real ones a per-command step would be a faster slew than
                // the one configured.
                if plan.clock() == crate::plan::Clock::Lockstep && plan.launch.plant.emulate_devices
                {
                    driver = driver.with_per_command_slew();
                }
                AnyMotorDriver::HBridge(Box::new(driver))
            }
            (i, _) => {
                return Err(Error::Config(format!(
                    "motor: implementation \"{}\" and its driver do not match",
                    i.name()
                )));
            }
        };
        Ok(MotorStage::new(
            driver,
            TorqueToVoltage::new(&plan.params, plan.launch.controller.torque_limit_nm),
            cfg.watchdog_periods,
        ))
    }
}

impl<D: MotorDriver> MotorStage<D> {
    pub fn new(driver: D, convert: TorqueToVoltage, watchdog_periods: u32) -> Self {
        MotorStage {
            driver,
            convert,
            watchdog: MotorWatchdog::default(),
            watchdog_periods,
            faults: 0,
            driver_errors: 0,
            last: None,
            source_changes: Vec::with_capacity(64),
            taken: TakenCommands::default(),
        }
    }

    /// The driver (for its reports and tests).
    pub fn driver(&self) -> &D {
        &self.driver
    }

    fn zero(&mut self, out: &mut MotorVoltage) {
        if let Err(e) = self.driver.disable() {
            self.driver_error(&e, out);
        }
        out.voltage_v = [0.0, 0.0];
    }

    /// The driver failed: counted, the sample flagged, the first error logged (a failing
    /// device fails every cycle: one line, not a thousand a second).
    fn driver_error(&mut self, e: &Error, out: &mut MotorVoltage) {
        if self.driver_errors == 0 {
            tracing::error!("motor driver: {e}");
        }
        self.driver_errors += 1;
        out.header.flags |= FLAG_FAULT;
    }

    /// One command: the voltages, or 0 V (flagged) for a non-finite torque or turn, a faulty
    /// command or a disarmed controller (fallen robot).
    pub fn command(&mut self, cmd: &TorqueCommand, out: &mut MotorVoltage) {
        self.watchdog.feed();
        let h = &cmd.header;
        if let Some((source, cycle, torque)) = self.last
            && source != h.source
            && self.source_changes.len() < self.source_changes.capacity()
        {
            self.source_changes.push(SourceChange {
                cycle: h.cycle,
                from: source_name(source),
                to: source_name(h.source),
                torque_step_nm: (cmd.torque_nm - torque).abs(),
                gap_cycles: h.cycle.saturating_sub(cycle),
            });
        }
        self.last = Some((h.source, h.cycle, cmd.torque_nm));
        self.taken.observe(cmd);
        // Each wheel (τ ∓ Δτ)/2: the pair's conversion of τ ∓ Δτ (Δτ = 0: both τ's).
        let turn = cmd.yaw_torque_nm;
        let (l, r) = if turn == 0.0 {
            let v = self.convert.convert(cmd.torque_nm);
            (v, v)
        } else {
            (
                self.convert.convert(cmd.torque_nm - turn),
                self.convert.convert(cmd.torque_nm + turn),
            )
        };
        let bad = l.2 || r.2;
        if bad || h.flags & FLAG_FAULT != 0 || cmd.armed == 0 {
            if bad {
                self.faults += 1;
            }
            out.header.flags |= FLAG_FAULT;
            self.zero(out);
        } else if let Err(e) = self.driver.apply([l.0, r.0]) {
            self.driver_error(&e, out);
            self.zero(out);
        } else {
            out.voltage_v = [l.0, r.0];
            out.clamped = (l.1 || r.1) as u32;
        }
    }

    /// No fresh command in time: 0 V.
    pub fn watchdog_expired(&mut self, out: &mut MotorVoltage) {
        self.watchdog.expire();
        out.watchdog = 1;
        self.zero(out);
    }

    /// Stopping: 0 V.
    pub fn stop(&mut self, out: &mut MotorVoltage) {
        self.zero(out);
    }
}

/// The motor output in one process: the cycle's torque command to the voltages the plant
/// steps through.
impl InProcess for MotorStage {
    fn cycle(&mut self, tick: Tick, board: &mut Board) {
        let Some(cmd) = board.get(topics::TORQUE_COMMAND).copied() else {
            return;
        };
        let mut volt: MotorVoltage = tick.sample();
        self.command(&cmd, &mut volt);
        board.put(topics::MOTOR_VOLTAGE, volt);
    }
}
