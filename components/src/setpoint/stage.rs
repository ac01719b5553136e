//! The set-point in one process (`twip simulate`): the launch file's scripted path on the
//! simulated clock; a cycle between its commands publishes nothing, as the process does.

use super::ScriptedPath;
use crate::simulate::{Board, InProcess, Tick};
use twip_interfaces::{VelocityCommand, topics};

impl InProcess for ScriptedPath {
    fn cycle(&mut self, tick: Tick, board: &mut Board) {
        let mut command: VelocityCommand = tick.sample();
        if self.fill(tick.time_s(), &mut command) {
            board.put(topics::SETPOINT, command);
        }
    }
}
