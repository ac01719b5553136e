//! A single-axis drive's parameter file: what a builder knows of one motor axis before
//! measuring it (the rotor's and load's inertia from a datasheet or CAD, the drive's gain from
//! the amplifier and the motor constant). Its losses are what a drive diagnosis measures.
//!
//! ```toml
//! [drive]
//! motion = "linear"        # or "rotary": position in m (rad), force in N (torque in N·m)
//! inertia = 95.11          # kg (kg·m²): the moving mass (inertia) the gain drives
//! gain = 35.15065188       # N/V (N·m/V): force (torque) per volt of command
//! saturation_v = 10.0      # the amplifier's limit, V (optional)
//! ```

use crate::ModelError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Whether the axis moves along a line or turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    Linear,
    Rotary,
}

impl Motion {
    /// Units of (position, velocity, inertia, force, damping) for reports.
    pub fn units(self) -> DriveUnits {
        match self {
            Motion::Linear => DriveUnits {
                position: "m",
                velocity: "m/s",
                inertia: "kg",
                force: "N",
                damping: "N·s/m",
                gain: "N/V",
            },
            Motion::Rotary => DriveUnits {
                position: "rad",
                velocity: "rad/s",
                inertia: "kg·m²",
                force: "N·m",
                damping: "N·m·s/rad",
                gain: "N·m/V",
            },
        }
    }
}

/// The units a drive's quantities are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveUnits {
    pub position: &'static str,
    pub velocity: &'static str,
    pub inertia: &'static str,
    pub force: &'static str,
    pub damping: &'static str,
    pub gain: &'static str,
}

/// The `[drive]` table of a parameter file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveParams {
    pub motion: Motion,
    /// Moving inertia (kg or kg·m²).
    pub inertia: f64,
    /// Force (torque) per volt of command.
    pub gain: f64,
    /// The amplifier's output limit, V: commands beyond it are clipped.
    #[serde(default)]
    pub saturation_v: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DriveFile {
    drive: DriveParams,
}

impl DriveParams {
    /// Reads the `[drive]` table of a parameter file.
    pub fn load(path: &Path) -> Result<DriveParams, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Does this parameter-file text describe a drive (a `[drive]` table) rather than a
    /// balancing robot?
    pub fn is_drive_file(text: &str) -> bool {
        // By its header, not by parsing: a drive file with a syntax error is still a drive
        // file, and its error is reported as such.
        text.lines().any(|l| {
            let l = l.split('#').next().unwrap_or("").trim();
            l == "[drive]" || l.starts_with("drive.") || l.starts_with("drive =")
        })
    }

    /// Parses and validates; `origin` names the file in error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<DriveParams, ModelError> {
        let f: DriveFile = toml::from_str(text).map_err(|e| crate::toml_error(origin, text, &e))?;
        let p = f.drive;
        let bad = |field: &str, message: String| ModelError::Invalid {
            file: origin.to_string(),
            line: crate::toml_line_of(text, &["drive", field]),
            field: format!("drive.{field}"),
            message,
        };
        if !(p.inertia.is_finite() && p.inertia > 0.0) {
            return Err(bad(
                "inertia",
                format!("must be positive, is {}", p.inertia),
            ));
        }
        if !(p.gain.is_finite() && p.gain != 0.0) {
            return Err(bad(
                "gain",
                format!("must be finite and not 0, is {}", p.gain),
            ));
        }
        if let Some(s) = p.saturation_v
            && !(s.is_finite() && s > 0.0)
        {
            return Err(bad("saturation_v", format!("must be positive, is {s}")));
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drive_file_reads_and_bad_values_name_their_line_and_field() {
        let text = "[drive]\nmotion = \"linear\"\ninertia = 95.11\ngain = 35.15\n";
        let p = DriveParams::from_toml_str(text, "emps.toml").unwrap();
        assert_eq!(p.motion, Motion::Linear);
        assert!(DriveParams::is_drive_file(text));
        assert!(!DriveParams::is_drive_file("[body]\nwheel_mass_kg = 1\n"));
        assert!(DriveParams::is_drive_file("[drive]\ninertia = = 1\n"));
        let e = DriveParams::from_toml_str(&text.replace("95.11", "-1"), "emps.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("emps.toml") && e.contains("line 3") && e.contains("drive.inertia"),
            "{e}"
        );
        let e = DriveParams::from_toml_str(&text.replace("gain", "gian"), "emps.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gian"), "{e}");
    }
}
