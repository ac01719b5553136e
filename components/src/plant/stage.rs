//! The plant in one process (`twip simulate`): it steps through the voltages of the cycle
//! before, then publishes the state of this one; the clock of the loop, first in each cycle.

use super::PlantSimulator;
use crate::simulate::{Board, InProcess, Tick};
use twip_interfaces::{PlantState, topics};

impl InProcess for PlantSimulator {
    fn cycle(&mut self, tick: Tick, board: &mut Board) {
        if let Some(v) = board.get(topics::MOTOR_VOLTAGE) {
            let voltage_v = v.voltage_v;
            self.step(voltage_v);
        }
        let mut truth = PlantState::default();
        self.fill(&mut truth);
        truth.header.cycle = tick.cycle;
        board.put(topics::PLANT_STATE, truth);
    }
}
