//! The motor output's mock: the desktop driver.

use super::*;

/// The desktop driver: the voltage sample published on the bus *is* what the plant simulator
/// applies, so there is nothing else to drive; it remembers the last voltage for reports.
#[derive(Debug, Default, Clone)]
pub struct SimulatedMotorDriver {
    pub last_v: [f64; 2],
}

impl MotorDriver for SimulatedMotorDriver {
    fn apply(&mut self, voltage_v: [f64; 2]) -> Result<()> {
        self.last_v = voltage_v;
        Ok(())
    }
}
