//! Motor output: torque command → motor voltages, with the supply clamp and a watchdog.
//!
//! The conversion is the thesis's (§7: "using the motor torque constant and resistance, the
//! torque command was scaled into a voltage command"): each of the `count` motors supplies
//! τ/count, so V = (τ/count)·R/Kt. It ignores back-EMF, exactly as the thesis's software did.
//!
//! Real: [`hbridge::HBridgeMotorDriver`] (driver `pwm_sysfs`), a PWM channel (sysfs) and a
//! direction GPIO line (character device, Linux) per motor, with its own safety (disabled
//! until the first valid command, voltage and slew limits, 0 duty on drop, dry run).
//! Mock: [`SimulatedMotorDriver`] hands the voltage to the plant simulator.

pub mod hbridge;
mod mock;
pub mod node;
mod stage;

pub use mock::SimulatedMotorDriver;
pub use stage::*;

/// The motor output as this crate runs it.
pub const RUNNER: crate::RoleRunner = crate::RoleRunner {
    role: twip_interfaces::Role::Motor,
    process: |ctx, rt| crate::runtime::finish(node::run(ctx), rt),
    in_process: Some(|plan| Ok(Box::new(MotorStage::from_plan(plan)?))),
};

use crate::plan::{Implementation, MotorDriverKind, Plan};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use twip_interfaces::{FLAG_FAULT, MotorVoltage, TorqueCommand, source_name};
use twip_model::params::Params;

/// The motor output's own figures in its final report: what its driver did, its watchdog,
/// and the commands it acted on (the loop's torque and fall cut-offs).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorFigures {
    pub watchdog_trips: u64,
    /// What its driver did.
    pub motor_driver: MotorDriverFigures,
    /// The largest |τ| of the commands it acted on (the active controller's), N·m.
    pub max_abs_torque_taken_nm: f64,
    /// Fall cut-offs among the commands it acted on, and the first one's cycle.
    pub fall_cutoffs: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_fall_cutoff_cycle: Option<u64>,
    /// Every change of the torque command's source it acted on.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub source_changes: Vec<SourceChange>,
    /// The torque across every switch of an upstream source.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switch_steps: Vec<SwitchStep>,
    /// |Δτ| per cycle outside switches, N·m: p50, p99, max.
    pub torque_steps_nm: [f64; 3],
    /// Per outage of commands, the time from the last command to the watchdog's 0 V sample,
    /// in control periods (its own record): p50, max, and how many were later than
    /// `watchdog_periods`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub watchdog_periods: Option<WatchdogFigures>,
    /// Every outage of at least [`LONG_OUTAGE_PERIODS`] (a death upstream, a restart), with
    /// the time to its 0 V.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub long_outages: Vec<Outage>,
}

/// What the motor output's driver did in a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MotorDriverFigures {
    /// `mock` or `pwm_sysfs`.
    pub driver: String,
    /// Commands and 0 V it failed to apply.
    pub errors: u64,
    /// H-bridges: duty values written (computed, in a dry run) and the largest, ns.
    pub duty_writes: u64,
    pub max_duty_ns: u64,
    pub dry_run: bool,
    /// H-bridges with `supply_adc`: the lowest and highest supply measured, V, and the
    /// readings not trusted (a rail, an error, outside half to 1.5× the nominal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supply_v: Option<(f64, f64)>,
    #[serde(default)]
    pub supply_faults: u64,
}

/// The motor output's watchdog, over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WatchdogFigures {
    pub p50: f64,
    pub max: f64,
    /// Trips whose 0 V came later than `watchdog_periods` after the last command.
    pub late: u64,
}

/// An outage of commands at the motor output.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    /// The cycle of the last command before it.
    pub last_cycle: u64,
    /// Last command → 0 V published, control periods.
    pub zero_volts_after_periods: f64,
    /// Last command → the next command, control periods.
    pub length_periods: f64,
}

/// An outage this long is a component gone, not a hiccup, control periods.
pub const LONG_OUTAGE_PERIODS: f64 = 20.0;

/// A change of the source of the commands the motor output acted on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SourceChange {
    pub cycle: u64,
    pub from: String,
    pub to: String,
    /// |τ(k) − τ(k−1)| across the change, N·m.
    pub torque_step_nm: f64,
    /// Cycles between the previous source's last command and the new source's first.
    pub gap_cycles: u64,
}

use twip_rt::latency::LatencyHistogram;

/// Where the voltages go. A driver fails with an error naming its device, never a panic.
pub trait MotorDriver {
    /// Applies the voltages (left, right), V, already clamped and finite.
    fn apply(&mut self, voltage_v: [f64; 2]) -> Result<()>;
    /// Drives both motors to 0 V (and a real driver's outputs off).
    fn disable(&mut self) -> Result<()> {
        self.apply([0.0, 0.0])
    }
}

/// The driver a plan names.
pub enum AnyMotorDriver {
    Simulated(SimulatedMotorDriver),
    HBridge(Box<hbridge::HBridgeMotorDriver>),
}

impl MotorDriver for AnyMotorDriver {
    fn apply(&mut self, voltage_v: [f64; 2]) -> Result<()> {
        match self {
            AnyMotorDriver::Simulated(d) => d.apply(voltage_v),
            AnyMotorDriver::HBridge(d) => d.apply(voltage_v),
        }
    }
    fn disable(&mut self) -> Result<()> {
        match self {
            AnyMotorDriver::Simulated(d) => d.disable(),
            AnyMotorDriver::HBridge(d) => d.disable(),
        }
    }
}

/// Torque → per-motor voltage, clamped at the torque limit and the supply. The torque limit
/// is enforced here too, not only in the controller's envelope, so that a controller of the
/// user's own (an external executable) cannot exceed it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueToVoltage {
    volts_per_nm: f64,
    supply_v: f64,
    torque_limit_nm: f64,
}

impl TorqueToVoltage {
    pub fn new(p: &Params, torque_limit_nm: f64) -> Self {
        let m = &p.motor;
        TorqueToVoltage {
            volts_per_nm: m.resistance_ohm / (m.torque_constant_nm_a * m.count as f64),
            supply_v: m.supply_voltage_v,
            torque_limit_nm,
        }
    }

    /// (voltage per motor, clamped?, fault?). A non-finite torque gives 0 V and a fault.
    pub fn convert(&self, torque_nm: f64) -> (f64, bool, bool) {
        if !torque_nm.is_finite() {
            return (0.0, false, true);
        }
        let limited = torque_nm.clamp(-self.torque_limit_nm, self.torque_limit_nm);
        let v = limited * self.volts_per_nm;
        let c = v.clamp(-self.supply_v, self.supply_v);
        (c, c != v || limited != torque_nm, false)
    }
}

/// 0 V unless a fresh command arrived within the timeout. Fed on every command; `expire`
/// is called when the input deadline passes.
#[derive(Debug, Default, Clone)]
pub struct MotorWatchdog {
    tripped: bool,
    armed: bool,
    pub trips: u64,
}

impl MotorWatchdog {
    /// A fresh command arrived.
    pub fn feed(&mut self) {
        self.tripped = false;
        self.armed = true;
    }

    /// No command within the timeout: returns true (0 V now). Counts a trip once per outage,
    /// and only after the first command (before it, 0 V is simply the resting state).
    pub fn expire(&mut self) -> bool {
        if self.armed && !self.tripped {
            self.trips += 1;
        }
        self.tripped = true;
        true
    }

    pub fn tripped(&self) -> bool {
        self.tripped
    }
}

/// Cycles after a switch over which the torque's steps are watched.
pub const SWITCH_WINDOW_CYCLES: u64 = 20;

/// The torque's cycle-to-cycle steps: their spread in normal running, and at every switch of
/// an upstream source (a swap or restart of the sensor, estimator or controller), the step at
/// the switch cycle and the largest in the window after it. Pure; fixed memory.
#[derive(Debug, Clone, Default)]
pub struct TorqueSteps {
    last: Option<(u64, f64)>,
    /// |Δτ| per cycle outside switch windows, in µN·m.
    normal: LatencyHistogram,
    pub switches: Vec<SwitchStep>,
    active: usize,
}

/// The torque across one switch.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwitchStep {
    /// The switched topic's service name.
    pub topic: String,
    pub cycle: u64,
    /// |τ(k) − τ(k−1)| at the switch cycle k, N·m (none when either command did not arrive).
    pub step_nm: Option<f64>,
    /// The largest |Δτ| from k over [`SWITCH_WINDOW_CYCLES`] cycles, N·m.
    pub max_step_nm: f64,
    #[serde(skip)]
    remaining: u64,
}

impl TorqueSteps {
    pub fn new() -> Self {
        TorqueSteps {
            switches: Vec::with_capacity(64),
            ..Default::default()
        }
    }

    /// A topic switches source at `cycle` (called before that cycle's command).
    pub fn switch_at(&mut self, topic: &str, cycle: u64) {
        if self
            .switches
            .iter()
            .any(|s| s.cycle == cycle && s.topic == topic)
            || self.switches.len() == self.switches.capacity()
        {
            return;
        }
        self.switches.push(SwitchStep {
            topic: topic.to_string(),
            cycle,
            step_nm: None,
            max_step_nm: 0.0,
            remaining: SWITCH_WINDOW_CYCLES,
        });
        self.active += 1;
    }

    pub fn observe(&mut self, cycle: u64, torque_nm: f64) {
        let prev = self.last.replace((cycle, torque_nm));
        let Some((c, t)) = prev.filter(|p| p.0 + 1 == cycle) else {
            return;
        };
        let d = (torque_nm - t).abs();
        if !d.is_finite() {
            return;
        }
        if self.active == 0 {
            self.normal.record((d * 1e6).round() as u64);
            return;
        }
        let _ = c;
        for s in self.switches.iter_mut().filter(|s| s.remaining > 0) {
            if s.cycle == cycle {
                s.step_nm = Some(d);
            }
            s.max_step_nm = s.max_step_nm.max(d);
            s.remaining -= 1;
            if s.remaining == 0 {
                self.active -= 1;
            }
        }
    }

    /// Percentiles of the normal steps, N·m: (p50, p99, max).
    pub fn normal(&self) -> (f64, f64, f64) {
        let q = |p| self.normal.quantile(p) as f64 * 1e-6;
        (q(0.5), q(0.99), q(1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // A fixed seed: the same cases on every run and machine (tests are deterministic).
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(2026),
            ..ProptestConfig::default()
        })]

        /// Any torque, NaN and infinities included: a finite voltage within the supply; a
        /// non-finite torque gives exactly 0 V and a fault; within the limits the voltage is
        /// the torque over the motors' Kt/R, and more torque never gives less voltage.
        #[test]
        fn any_torque_gives_a_safe_voltage(
            tau in prop_oneof![-10.0..10.0f64, any::<f64>()],
            other in -10.0..10.0f64,
            limit in 0.1..5.0f64,
        ) {
            let p = Params::thesis();
            let c = TorqueToVoltage::new(&p, limit);
            let (v, clamped, fault) = c.convert(tau);
            let supply = p.motor.supply_voltage_v;
            prop_assert!(v.is_finite() && v.abs() <= supply);
            if !tau.is_finite() {
                prop_assert!(fault && v == 0.0);
            } else {
                prop_assert!(!fault);
                let per_nm = p.motor.resistance_ohm / (p.motor.torque_constant_nm_a * p.motor.count as f64);
                if !clamped {
                    prop_assert!((v - tau * per_nm).abs() <= 1e-12 * (1.0 + v.abs()));
                }
                let (w, _, _) = c.convert(other);
                if tau <= other {
                    prop_assert!(v <= w, "{tau} → {v} V but {other} → {w} V");
                }
            }
        }
    }

    #[test]
    fn torque_splits_over_the_motors_and_clamps_at_the_supply() {
        let c = TorqueToVoltage::new(&Params::thesis(), 100.0);
        let (v, clamped, fault) = c.convert(1.0);
        assert!((v - 4.7 / (1.483 * 2.0)).abs() < 1e-12 && !clamped && !fault);
        let (v, clamped, _) = c.convert(100.0);
        assert_eq!((v, clamped), (12.0, true));
        assert_eq!(c.convert(-100.0).0, -12.0);
        // The torque limit applies whoever computed the command.
        let c = TorqueToVoltage::new(&Params::thesis(), 2.5);
        let (v, clamped, _) = c.convert(7.0);
        assert!((v - 2.5 * 4.7 / (1.483 * 2.0)).abs() < 1e-12 && clamped);
        assert_eq!(c.convert(f64::NAN), (0.0, false, true));
        assert_eq!(c.convert(f64::INFINITY), (0.0, false, true));
    }

    #[test]
    fn watchdog_counts_one_trip_per_outage_after_the_first_command() {
        let mut w = MotorWatchdog::default();
        assert!(w.expire());
        assert_eq!(w.trips, 0);
        w.feed();
        assert!(!w.tripped());
        w.expire();
        w.expire();
        assert_eq!(w.trips, 1);
        w.feed();
        w.expire();
        assert_eq!(w.trips, 2);
    }

    #[test]
    fn disarmed_or_faulty_commands_give_zero_volts_and_source_changes_are_recorded() {
        let p = Params::thesis();
        let mut m = MotorStage::new(
            SimulatedMotorDriver::default(),
            TorqueToVoltage::new(&p, 2.5),
            3,
        );
        let mut cmd = TorqueCommand {
            torque_nm: 1.0,
            armed: 1,
            ..Default::default()
        };
        cmd.header.source = 2;
        let mut out = MotorVoltage::default();
        m.command(&cmd, &mut out);
        assert!(out.voltage_v[0] > 0.0);
        cmd.armed = 0;
        let mut out = MotorVoltage::default();
        m.command(&cmd, &mut out);
        assert_eq!(out.voltage_v, [0.0, 0.0]);
        assert_ne!(out.header.flags & FLAG_FAULT, 0);
        cmd.armed = 1;
        cmd.header.flags = FLAG_FAULT;
        let mut out = MotorVoltage::default();
        m.command(&cmd, &mut out);
        assert_eq!(out.voltage_v, [0.0, 0.0]);
        // A new source at cycle 7 with a 0.25 N·m step.
        let mut next = TorqueCommand {
            torque_nm: 1.25,
            armed: 1,
            ..Default::default()
        };
        next.header.source = 2 | 1 << 3;
        next.header.cycle = 7;
        m.command(&next, &mut MotorVoltage::default());
        assert_eq!(m.source_changes.len(), 1);
        let c = &m.source_changes[0];
        assert_eq!((c.cycle, c.to.as_str()), (7, "controller#1"));
        assert!((c.torque_step_nm - 0.25).abs() < 1e-12);
    }

    /// A driver whose device fails from its second command on.
    #[derive(Default)]
    struct FailingDriver {
        applied: u32,
        disabled: u32,
    }
    impl MotorDriver for FailingDriver {
        fn apply(&mut self, _v: [f64; 2]) -> Result<()> {
            self.applied += 1;
            if self.applied > 1 {
                return Err(Error::Device {
                    device: "/sys/class/pwm/pwmchip0/pwm0/duty_cycle".into(),
                    message: "cannot write: No such device".into(),
                });
            }
            Ok(())
        }
        fn disable(&mut self) -> Result<()> {
            self.disabled += 1;
            Ok(())
        }
    }

    #[test]
    fn a_failing_driver_gives_a_flagged_zero_volt_sample_and_is_disabled() {
        let p = Params::thesis();
        let mut m = MotorStage::new(FailingDriver::default(), TorqueToVoltage::new(&p, 2.5), 3);
        let cmd = TorqueCommand {
            torque_nm: 1.0,
            armed: 1,
            ..Default::default()
        };
        let mut out = MotorVoltage::default();
        m.command(&cmd, &mut out);
        assert!(out.voltage_v[0] > 0.0 && out.header.flags & FLAG_FAULT == 0);
        for _ in 0..3 {
            let mut out = MotorVoltage::default();
            m.command(&cmd, &mut out);
            assert_eq!(out.voltage_v, [0.0, 0.0]);
            assert_ne!(out.header.flags & FLAG_FAULT, 0);
        }
        assert_eq!(m.driver_errors, 3);
        assert_eq!(m.driver().disabled, 3);
    }

    #[test]
    fn the_commands_taken_count_falls_of_an_armed_robot_and_the_torque_applied() {
        let cmd = |k: u64, torque: f64, armed: bool, fault: bool| {
            let mut c = TorqueCommand::default();
            c.header.cycle = k;
            c.torque_nm = torque;
            c.armed = armed as u32;
            if fault {
                c.header.flags |= FLAG_FAULT;
            }
            c
        };
        let mut t = TakenCommands::default();
        // Started lying down: disarmed from the first command, no fall.
        t.observe(&cmd(0, 0.0, false, false));
        assert_eq!(t.fall_cutoffs, 0);
        t.observe(&cmd(1, 1.5, true, false));
        // A faulty command's torque reached no motor; a fault does not disarm.
        t.observe(&cmd(2, 9.0, true, true));
        t.observe(&cmd(3, 0.0, false, true));
        assert_eq!((t.fall_cutoffs, t.max_abs_torque_nm), (0, 1.5));
        t.observe(&cmd(4, 0.0, false, false));
        t.observe(&cmd(5, 0.0, false, false));
        t.observe(&cmd(6, -2.0, true, false));
        t.observe(&cmd(7, 0.0, false, false));
        assert_eq!(t.fall_cutoffs, 2);
        assert_eq!(t.first_fall_cutoff_cycle, Some(4));
        assert_eq!(t.max_abs_torque_nm, 2.0);
    }

    #[test]
    fn torque_steps_are_watched_after_a_switch_and_kept_apart_from_normal_ones() {
        let mut t = TorqueSteps::new();
        for k in 0..100 {
            t.observe(k, 0.01 * (k % 2) as f64);
        }
        t.switch_at("twip/control/torque", 100);
        t.observe(100, 0.5);
        for k in 101..130 {
            t.observe(k, 0.5 + 0.002 * (k - 100) as f64);
        }
        let s = &t.switches[0];
        assert!((s.step_nm.unwrap() - 0.49).abs() < 1e-12, "{s:?}");
        assert!((s.max_step_nm - 0.49).abs() < 1e-12);
        let (p50, _, max) = t.normal();
        // Normal steps: 0.01 before the switch, 0.002 after its window.
        assert!((max - 0.01).abs() < 1e-6 && p50 > 0.0, "{max}");
    }
}
