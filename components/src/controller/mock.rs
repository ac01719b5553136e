use super::ControlLaw;
use crate::plan::{ScriptConfig, ScriptKind};
use std::path::Path;

/// The mock control law: a torque profile of time only.
#[derive(Debug, Clone)]
pub struct ScriptedTorque {
    kind: ScriptKind,
    amplitude: f64,
    start: f64,
    f0: f64,
    f1: f64,
    sweep: f64,
    /// (t, τ) rows of a CSV profile, sorted by t.
    profile: Vec<(f64, f64)>,
}

impl ScriptedTorque {
    /// `csv_path` is the resolved `file` of a CSV script.
    pub fn new(cfg: &ScriptConfig, csv_path: Option<&Path>) -> Result<Self, String> {
        let profile = match (cfg.kind, csv_path) {
            (ScriptKind::Csv, Some(p)) => {
                let text =
                    std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
                parse_profile(&text).map_err(|e| format!("{}: {e}", p.display()))?
            }
            (ScriptKind::Csv, None) => return Err("a csv script needs `file`".into()),
            _ => vec![],
        };
        Ok(ScriptedTorque {
            kind: cfg.kind,
            amplitude: cfg.amplitude_nm,
            start: cfg.start_s,
            f0: cfg.f0_hz,
            f1: cfg.f1_hz,
            sweep: cfg.sweep_s,
            profile,
        })
    }
}

/// Parses `t,torque_nm` rows (header required; t strictly increasing).
pub fn parse_profile(text: &str) -> Result<Vec<(f64, f64)>, String> {
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, l)| l.trim()).unwrap_or("");
    if header.replace(' ', "") != "t,torque_nm" {
        return Err(format!(
            "line 1: header must be `t,torque_nm`, got `{header}`"
        ));
    }
    let mut rows: Vec<(f64, f64)> = vec![];
    for (i, line) in lines {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let mut cells = line.split(',');
        let mut cell = |col: &str| -> Result<f64, String> {
            let c = cells
                .next()
                .ok_or(format!("line {}: missing column `{col}`", i + 1))?;
            c.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or(format!(
                    "line {}, column `{col}`: `{}` is not a finite number",
                    i + 1,
                    c.trim()
                ))
        };
        let t = cell("t")?;
        let tau = cell("torque_nm")?;
        if let Some(&(prev, _)) = rows.last()
            && t <= prev
        {
            return Err(format!(
                "line {}, column `t`: time {t} is not after {prev}",
                i + 1
            ));
        }
        rows.push((t, tau));
    }
    if rows.is_empty() {
        return Err("no data rows".into());
    }
    Ok(rows)
}

impl ControlLaw for ScriptedTorque {
    fn torque(&mut self, t: f64, _x: &[f64; 4]) -> f64 {
        match self.kind {
            ScriptKind::Zero => 0.0,
            ScriptKind::Step => {
                if t >= self.start {
                    self.amplitude
                } else {
                    0.0
                }
            }
            ScriptKind::Chirp => {
                let s = t - self.start;
                if s < 0.0 || s > self.sweep {
                    return 0.0;
                }
                // Linear sweep: phase = 2π(f0·s + (f1 − f0)·s²/(2T)).
                let phase = 2.0
                    * core::f64::consts::PI
                    * (self.f0 * s + (self.f1 - self.f0) * s * s / (2.0 * self.sweep));
                self.amplitude * phase.sin()
            }
            ScriptKind::Csv => {
                let i = self.profile.partition_point(|&(pt, _)| pt <= t);
                if i == 0 { 0.0 } else { self.profile[i - 1].1 }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_and_csv_profiles() {
        let cfg = ScriptConfig {
            kind: ScriptKind::Step,
            amplitude_nm: 0.5,
            start_s: 1.0,
            ..Default::default()
        };
        let mut s = ScriptedTorque::new(&cfg, None).unwrap();
        assert_eq!(s.torque(0.9, &[0.0; 4]), 0.0);
        assert_eq!(s.torque(1.0, &[0.0; 4]), 0.5);
        let rows = parse_profile("t,torque_nm\n0,0.1\n0.5,-0.2\n").unwrap();
        let mut c = ScriptedTorque {
            kind: ScriptKind::Csv,
            profile: rows,
            ..s.clone()
        };
        assert_eq!(c.torque(0.2, &[0.0; 4]), 0.1);
        assert_eq!(c.torque(0.7, &[0.0; 4]), -0.2);
    }

    #[test]
    fn bad_profiles_name_line_and_column() {
        assert!(parse_profile("time,tau\n").unwrap_err().contains("line 1"));
        let e = parse_profile("t,torque_nm\n0,1\n0,2\n").unwrap_err();
        assert!(e.contains("line 3") && e.contains("`t`"), "{e}");
        let e = parse_profile("t,torque_nm\n0,nan\n").unwrap_err();
        assert!(e.contains("line 2") && e.contains("torque_nm"), "{e}");
    }

    #[test]
    fn chirp_stays_within_amplitude_and_window() {
        let cfg = ScriptConfig {
            kind: ScriptKind::Chirp,
            amplitude_nm: 0.3,
            ..Default::default()
        };
        let mut s = ScriptedTorque::new(&cfg, None).unwrap();
        let max = (0..10_000)
            .map(|k| s.torque(k as f64 * 1e-3, &[0.0; 4]).abs())
            .fold(0.0, f64::max);
        assert!(max <= 0.3 && max > 0.29);
        assert_eq!(s.torque(11.0, &[0.0; 4]), 0.0);
    }
}
