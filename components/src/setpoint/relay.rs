//! The real set-point: the gate between the launch and the commands sent from outside it
//! (`twip teleop` in a terminal; a station over a bridge). It relays the newest command while
//! it holds, by the clock of the link, and says nothing once it has expired: the controller's
//! dead-man rule then stops the robot, which keeps balancing.

use twip_interfaces::VelocityCommand;

/// What the relay counts (its part of the set-point's figures).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RelayCounts {
    /// Commands received from outside.
    pub received: u64,
    /// Times the outside commands stopped holding (the sender quit, froze or lost its link).
    pub link_losses: u64,
}

/// Relays the newest outside command while it holds.
#[derive(Debug, Clone, Default)]
pub struct TeleopRelay {
    /// The newest command and when it stops holding, ns on the relay's clock.
    newest: Option<(VelocityCommand, u64)>,
    /// Whether the last cycle relayed a command (to count each loss once).
    holding: bool,
    pub counts: RelayCounts,
}

impl TeleopRelay {
    /// A command arrived at `now_ns`. It holds `valid_for_ns` from its receipt, not from its
    /// sender's stamp: across machines the sender's clock is not this one's, and on one
    /// machine the two differ by the transport's microseconds.
    pub fn receive(&mut self, cmd: &VelocityCommand, now_ns: u64) {
        self.counts.received += 1;
        let cmd = *cmd;
        self.newest = Some((cmd, now_ns.saturating_add(cmd.valid_for_ns)));
    }

    /// Fills the command to publish at `now_ns` (it holds for what is left of the outside
    /// command's validity); false when there is none that holds. Bad values (NaN, out of
    /// range) pass through: the controller refuses them, counts them and stops the robot.
    pub fn fill(&mut self, now_ns: u64, out: &mut VelocityCommand) -> bool {
        let holding = match &self.newest {
            Some((cmd, until)) if now_ns < *until => {
                out.forward_m_s = cmd.forward_m_s;
                out.yaw_rate_rad_s = cmd.yaw_rate_rad_s;
                out.valid_for_ns = until - now_ns;
                true
            }
            _ => false,
        };
        if self.holding && !holding {
            self.counts.link_losses += 1;
        }
        self.holding = holding;
        holding
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(forward: f64, yaw: f64, valid_ms: u64) -> VelocityCommand {
        VelocityCommand {
            forward_m_s: forward,
            yaw_rate_rad_s: yaw,
            valid_for_ns: valid_ms * 1_000_000,
            ..Default::default()
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_command_holds_for_its_validity_from_receipt_then_the_relay_falls_silent() {
        let mut r = TeleopRelay::default();
        let mut out = VelocityCommand::default();
        assert!(!r.fill(0, &mut out), "nothing received: nothing to relay");
        r.receive(&cmd(0.05, 0.0, 500), 1_000 * MS);
        assert!(r.fill(1_100 * MS, &mut out));
        assert_eq!(out.forward_m_s, 0.05);
        // What is left of its validity, so the controller's own age check agrees.
        assert_eq!(out.valid_for_ns, 400 * MS);
        assert!(r.fill(1_499 * MS, &mut out));
        assert!(!r.fill(1_500 * MS, &mut out), "expired at receipt + 500 ms");
        assert!(!r.fill(1_600 * MS, &mut out));
        assert_eq!(r.counts.link_losses, 1, "one loss, counted once");
        // The link comes back: relayed again, a second loss later.
        r.receive(&cmd(-0.02, 0.0, 100), 2_000 * MS);
        assert!(r.fill(2_050 * MS, &mut out));
        assert_eq!(out.forward_m_s, -0.02);
        assert!(!r.fill(2_100 * MS, &mut out));
        assert_eq!(r.counts.link_losses, 2);
        assert_eq!(r.counts.received, 2);
    }

    #[test]
    fn the_newest_command_wins_with_its_yaw_rate() {
        let mut r = TeleopRelay::default();
        let mut out = VelocityCommand::default();
        r.receive(&cmd(0.01, 0.0, 500), 0);
        r.receive(&cmd(0.03, 0.4, 500), 10 * MS);
        assert!(r.fill(20 * MS, &mut out));
        assert_eq!((out.forward_m_s, out.yaw_rate_rad_s), (0.03, 0.4));
        // A NaN is relayed for the controller to refuse (it counts it and stops the robot).
        r.receive(&cmd(f64::NAN, 0.0, 500), 30 * MS);
        assert!(r.fill(40 * MS, &mut out));
        assert!(out.forward_m_s.is_nan());
    }
}
