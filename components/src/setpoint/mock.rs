//! The mock set-point: a scripted path from the launch file.

use crate::plan::SetpointConfig;

/// The scripted path: the row in force at time t (none before the first, or once silent).
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptedPath {
    rows: Vec<[f64; 3]>,
    silent_after_s: Option<f64>,
    valid_for_ns: u64,
}

impl ScriptedPath {
    pub fn new(cfg: &SetpointConfig) -> Self {
        ScriptedPath {
            rows: cfg.script.clone(),
            silent_after_s: cfg.silent_after_s,
            valid_for_ns: (cfg.valid_for_s * 1e9).round() as u64,
        }
    }

    /// The command at time t, s: (forward m/s, yaw rate rad/s), or None when the source
    /// says nothing (silent).
    pub fn at(&self, t: f64) -> Option<(f64, f64)> {
        if self.silent_after_s.is_some_and(|s| t >= s) {
            return None;
        }
        let row = self.rows.iter().rev().find(|r| r[0] <= t);
        Some(row.map(|r| (r[1], r[2])).unwrap_or((0.0, 0.0)))
    }

    /// Fills a command for time t; false when silent.
    pub fn fill(&self, t: f64, out: &mut twip_interfaces::VelocityCommand) -> bool {
        let Some((forward, yaw)) = self.at(t) else {
            return false;
        };
        out.forward_m_s = forward;
        out.yaw_rate_rad_s = yaw;
        out.valid_for_ns = self.valid_for_ns;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{Implementation, RoleSection};

    fn cfg(script: Vec<[f64; 3]>) -> SetpointConfig {
        SetpointConfig {
            script,
            ..Default::default()
        }
    }

    #[test]
    fn each_row_holds_until_the_next_and_the_robot_stands_before_the_first() {
        let mut c = cfg(vec![[1.0, 0.05, 0.0], [3.0, -0.02, 0.0]]);
        c.silent_after_s = Some(5.0);
        let p = ScriptedPath::new(&c);
        assert_eq!(p.at(0.5), Some((0.0, 0.0)));
        assert_eq!(p.at(1.0), Some((0.05, 0.0)));
        assert_eq!(p.at(2.999), Some((0.05, 0.0)));
        assert_eq!(p.at(4.0), Some((-0.02, 0.0)));
        assert_eq!(p.at(5.0), None);
        assert!(c.asked() && c.problems().is_empty());
        assert!(!SetpointConfig::default().asked());
    }

    #[test]
    fn a_bad_script_names_its_row_and_field() {
        let mut c = cfg(vec![[1.0, 0.05, 0.0], [0.5, 0.0, 0.0], [2.0, 0.0, 0.3]]);
        c.valid_for_s = 0.0;
        let p = c.problems();
        let fields: Vec<String> = p.iter().map(|p| p.field()).collect();
        assert_eq!(
            fields,
            [
                "setpoint.valid_for_s",
                "setpoint.script[1]",
                "setpoint.script[2]"
            ]
        );
        assert!(p[2].message.contains("turning"), "{}", p[2].message);
        c = SetpointConfig {
            implementation: Implementation::Real,
            ..Default::default()
        };
        // The relay of the teleop: asked for, and it plays no script nor falls silent.
        assert!(c.asked());
        assert!(c.problems().is_empty());
        c.script = vec![[0.0, 0.05, 0.0]];
        c.silent_after_s = Some(1.0);
        let fields: Vec<String> = c.problems().iter().map(|p| p.field()).collect();
        assert_eq!(fields, ["setpoint.script", "setpoint.silent_after_s"]);
    }
}
