//! Motor output: torque command → motor voltages, with the supply clamp and a watchdog.
//!
//! The conversion is the thesis's (§7: "using the motor torque constant and resistance, the
//! torque command was scaled into a voltage command"): each of the `count` motors supplies
//! τ/count, so V = (τ/count)·R/Kt. It ignores back-EMF, exactly as the thesis's software did.
//!
//! Real: driving the robot's H-bridges needs Linux hardware drivers (a later issue).
//! Mock: [`SimulatedMotorDriver`] hands the voltage to the plant simulator.

pub mod node;

use twip_model::params::Params;

/// Where the voltages go.
pub trait MotorDriver {
    /// Applies the voltages (left, right), V, already clamped and finite.
    fn apply(&mut self, voltage_v: [f64; 2]);
    /// Drives both motors to 0 V.
    fn disable(&mut self) {
        self.apply([0.0, 0.0]);
    }
}

/// The desktop driver: the voltage sample published on the bus *is* what the plant simulator
/// applies, so there is nothing else to drive; it remembers the last voltage for reports.
#[derive(Debug, Default, Clone)]
pub struct SimulatedMotorDriver {
    pub last_v: [f64; 2],
}

impl MotorDriver for SimulatedMotorDriver {
    fn apply(&mut self, voltage_v: [f64; 2]) {
        self.last_v = voltage_v;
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
