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

    /// The path the script plans, as given (unshaped), from heading 0 at `start` over
    /// `duration_s`: a point every `every_s`, integrated exactly per step (an arc for a
    /// command that turns), m. A silent script plans a stop.
    pub fn planned(&self, start: [f64; 2], duration_s: f64, every_s: f64) -> Vec<[f64; 2]> {
        const STEPS_PER_POINT: usize = 10;
        let h = every_s / STEPS_PER_POINT as f64;
        let n = (duration_s / every_s).round().max(0.0) as usize;
        let (mut p, mut psi) = (start, 0.0f64);
        let mut out = Vec::with_capacity(n + 1);
        out.push(p);
        for k in 0..n {
            for i in 0..STEPS_PER_POINT {
                let t = (k * STEPS_PER_POINT + i) as f64 * h;
                let (v, w) = self.at(t).unwrap_or((0.0, 0.0));
                let turn = w * h;
                // The chord of the arc of this step: its length 2·(v/w)·sin(wh/2).
                let chord = if turn.abs() > 1e-12 {
                    2.0 * v / w * (0.5 * turn).sin()
                } else {
                    v * h
                };
                let mid = psi + 0.5 * turn;
                p = [p[0] + chord * mid.cos(), p[1] + chord * mid.sin()];
                psi += turn;
            }
            out.push(p);
        }
        out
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

    #[test]
    fn a_planned_circle_closes_and_a_straight_line_is_its_length() {
        use std::f64::consts::TAU;
        let cfg = SetpointConfig {
            script: vec![
                [0.0, 0.1, 0.5],
                [TAU / 0.5, 0.1, 0.0],
                [TAU / 0.5 + 2.0, 0.0, 0.0],
            ],
            ..Default::default()
        };
        let p = ScriptedPath::new(&cfg).planned([0.0; 2], TAU / 0.5 + 3.0, 0.05);
        // One circle of radius 0.2 m, leftward (its top at y = 0.4 m), then 0.2 m straight.
        let top = p.iter().map(|q| q[1]).fold(0.0f64, f64::max);
        assert!((top - 0.4).abs() < 1e-3, "{top}");
        let end = p.last().unwrap();
        assert!(
            (end[0] - 0.2).abs() < 1e-3 && end[1].abs() < 1e-3,
            "{end:?}"
        );
    }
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
        let mut c = cfg(vec![
            [1.0, 0.05, 0.0],
            [0.5, 0.0, 0.0],
            [2.0, 0.0, f64::NAN],
        ]);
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
        assert!(p[2].message.contains("finite"), "{}", p[2].message);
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
