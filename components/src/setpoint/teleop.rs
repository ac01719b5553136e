//! The keyboard teleop's state: what each key does to the commanded velocity. Terminals send
//! key presses, not releases, so a key steps the command (as ROS's `teleop_twist_keyboard`
//! does) and the command holds until another key changes it; the teleop republishes it
//! several times within its validity, so a teleop that quits or freezes stops the robot.

use serde::{Deserialize, Serialize};
use twip_interfaces::VelocityCommand;

/// How the keys step the command, and how often and how long it holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TeleopConfig {
    /// Forward speed added or taken by one key press, m/s.
    pub speed_step_m_s: f64,
    /// Yaw rate added or taken by one key press, rad/s.
    pub yaw_step_rad_s: f64,
    /// The largest forward speed either way, m/s (the controller holds its own, lower, top
    /// speed: a command above it is driven at that speed).
    pub max_speed_m_s: f64,
    /// The largest yaw rate either way, rad/s.
    pub max_yaw_rate_rad_s: f64,
    /// How long each command holds once received, s: the robot stops this long after the
    /// teleop stops sending.
    pub valid_for_s: f64,
    /// Commands sent per second (several within `valid_for_s`, so one lost sample never stops
    /// the robot).
    pub rate_hz: f64,
}

impl Default for TeleopConfig {
    fn default() -> Self {
        TeleopConfig {
            speed_step_m_s: 0.02,
            yaw_step_rad_s: 0.2,
            max_speed_m_s: 0.5,
            max_yaw_rate_rad_s: 2.0,
            valid_for_s: 0.5,
            rate_hz: 20.0,
        }
    }
}

impl TeleopConfig {
    /// Every problem of the options, named by their command-line flag.
    pub fn problems(&self) -> Vec<String> {
        let mut out = vec![];
        let mut positive = |flag: &str, v: f64| {
            if !(v.is_finite() && v > 0.0) {
                out.push(format!("{flag} must be a positive number, got {v}"));
            }
        };
        positive("--speed-step", self.speed_step_m_s);
        positive("--yaw-step", self.yaw_step_rad_s);
        positive("--max-speed", self.max_speed_m_s);
        positive("--max-yaw-rate", self.max_yaw_rate_rad_s);
        positive("--valid-for", self.valid_for_s);
        positive("--rate", self.rate_hz);
        if out.is_empty() && self.rate_hz * self.valid_for_s < 2.0 {
            out.push(format!(
                "--rate {} Hz sends fewer than two commands within --valid-for {} s: one lost \
                 sample would stop the robot",
                self.rate_hz, self.valid_for_s
            ));
        }
        out
    }
}

/// A key as the teleop reads it (the terminal's own key codes are mapped to these by the
/// command-line tool).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TeleopKey {
    Char(char),
    Up,
    Down,
    Left,
    Right,
    Escape,
    /// Ctrl-C (in a raw terminal it is a key, not a signal).
    Interrupt,
    /// Any other key (function keys, …), by the terminal's name for it.
    Other(&'static str),
}

/// What a key did.
#[derive(Debug, Clone, PartialEq)]
pub enum TeleopAction {
    /// The command changed (or stayed at a limit).
    Changed,
    /// Speed and yaw rate set to 0.
    Stopped,
    /// The teleop ends.
    Quit,
    /// A key that does nothing, with what the keys are.
    Unknown(String),
}

/// The keys, as the teleop's help line shows them.
pub const TELEOP_KEYS: &str =
    "w/↑ faster  s/↓ slower (back)  a/← turn left  d/→ turn right  space stop  q quit";

/// The command the keys have set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopState {
    pub cfg: TeleopConfig,
    pub forward_m_s: f64,
    pub yaw_rate_rad_s: f64,
}

impl TeleopState {
    pub fn new(cfg: TeleopConfig) -> Self {
        TeleopState {
            cfg,
            forward_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
        }
    }

    /// Applies one key.
    pub fn key(&mut self, key: TeleopKey) -> TeleopAction {
        let c = self.cfg;
        let step = |v: f64, by: f64, max: f64| {
            // Rounded to the step so repeated presses land on its multiples exactly.
            let n = ((v + by) / by.abs()).round() * by.abs();
            n.clamp(-max, max)
        };
        match key {
            TeleopKey::Char('w' | 'W') | TeleopKey::Up => {
                self.forward_m_s = step(self.forward_m_s, c.speed_step_m_s, c.max_speed_m_s)
            }
            TeleopKey::Char('s' | 'S') | TeleopKey::Down => {
                self.forward_m_s = step(self.forward_m_s, -c.speed_step_m_s, c.max_speed_m_s)
            }
            TeleopKey::Char('a' | 'A') | TeleopKey::Left => {
                self.yaw_rate_rad_s =
                    step(self.yaw_rate_rad_s, c.yaw_step_rad_s, c.max_yaw_rate_rad_s)
            }
            TeleopKey::Char('d' | 'D') | TeleopKey::Right => {
                self.yaw_rate_rad_s =
                    step(self.yaw_rate_rad_s, -c.yaw_step_rad_s, c.max_yaw_rate_rad_s)
            }
            TeleopKey::Char(' ') => {
                self.forward_m_s = 0.0;
                self.yaw_rate_rad_s = 0.0;
                return TeleopAction::Stopped;
            }
            TeleopKey::Char('q' | 'Q') | TeleopKey::Escape | TeleopKey::Interrupt => {
                return TeleopAction::Quit;
            }
            TeleopKey::Char(ch) => {
                return TeleopAction::Unknown(format!(
                    "unknown key {:?}; the keys are: {TELEOP_KEYS}",
                    ch
                ));
            }
            TeleopKey::Other(name) => {
                return TeleopAction::Unknown(format!(
                    "unknown key {name}; the keys are: {TELEOP_KEYS}"
                ));
            }
        }
        TeleopAction::Changed
    }

    /// The command to send now (the header is stamped by the publisher).
    pub fn command(&self) -> VelocityCommand {
        VelocityCommand {
            forward_m_s: self.forward_m_s,
            yaw_rate_rad_s: self.yaw_rate_rad_s,
            valid_for_ns: (self.cfg.valid_for_s * 1e9).round() as u64,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_step_the_command_within_its_limits_and_space_stops() {
        let mut t = TeleopState::new(TeleopConfig {
            max_speed_m_s: 0.05,
            ..Default::default()
        });
        for _ in 0..3 {
            assert_eq!(t.key(TeleopKey::Char('w')), TeleopAction::Changed);
        }
        assert_eq!(t.forward_m_s, 0.05, "two steps and a clamp at 0.05");
        assert_eq!(t.key(TeleopKey::Down), TeleopAction::Changed);
        assert_eq!(t.forward_m_s, 0.04, "on the step's multiples, no drift");
        t.key(TeleopKey::Left);
        t.key(TeleopKey::Char('a'));
        assert_eq!(t.yaw_rate_rad_s, 0.4);
        t.key(TeleopKey::Right);
        assert_eq!(t.yaw_rate_rad_s, 0.2);
        let c = t.command();
        assert_eq!((c.forward_m_s, c.yaw_rate_rad_s), (0.04, 0.2));
        assert_eq!(c.valid_for_ns, 500_000_000);
        assert_eq!(t.key(TeleopKey::Char(' ')), TeleopAction::Stopped);
        assert_eq!((t.forward_m_s, t.yaw_rate_rad_s), (0.0, 0.0));
        for _ in 0..40 {
            t.key(TeleopKey::Char('s'));
        }
        assert_eq!(t.forward_m_s, -0.05, "backwards, to the same limit");
    }

    #[test]
    fn quit_keys_quit_and_an_unknown_key_says_what_the_keys_are() {
        let mut t = TeleopState::new(TeleopConfig::default());
        for k in [
            TeleopKey::Char('q'),
            TeleopKey::Escape,
            TeleopKey::Interrupt,
        ] {
            assert_eq!(t.key(k), TeleopAction::Quit);
        }
        match t.key(TeleopKey::Char('x')) {
            TeleopAction::Unknown(m) => {
                assert!(m.contains("'x'") && m.contains("space stop"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            t.key(TeleopKey::Other("F5")),
            TeleopAction::Unknown(m) if m.contains("F5")
        ));
        assert_eq!(t.forward_m_s, 0.0, "unknown keys change nothing");
    }

    #[test]
    fn options_that_would_stop_the_robot_by_themselves_are_refused() {
        assert!(TeleopConfig::default().problems().is_empty());
        let slow = TeleopConfig {
            rate_hz: 2.0,
            ..Default::default()
        };
        assert!(slow.problems()[0].contains("fewer than two"));
        let bad = TeleopConfig {
            speed_step_m_s: f64::NAN,
            valid_for_s: -1.0,
            ..Default::default()
        };
        let p = bad.problems();
        assert!(p.iter().any(|m| m.starts_with("--speed-step")), "{p:?}");
        assert!(p.iter().any(|m| m.starts_with("--valid-for")), "{p:?}");
    }
}
