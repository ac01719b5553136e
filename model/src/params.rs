//! Physical parameters (Appendix A of the thesis) in a TOML file loaded with serde.

use crate::ModelError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The project's parameter file (Appendix A), built in so that every command has a default
/// that works from any directory.
pub const THESIS_PARAMS_TOML: &str = include_str!("../../launch/params/thesis.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    pub body: BodyParams,
    pub motor: MotorParams,
    pub sensors: SensorParams,
    /// What turning adds (the wheels' track, the yaw inertias, [`crate::turning`]); absent,
    /// the thesis's robot as assumed ([`Params::turning_geometry`]). Left out of a plan
    /// when absent, so a file without it gives the plan it always gave.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turning: Option<crate::turning::Geometry>,
}

/// Rigid-body parameters of the two-wheeled robot (both wheels as one unit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyParams {
    /// m1, kg.
    pub wheel_mass_kg: f64,
    /// m2, kg.
    pub body_mass_kg: f64,
    /// I1, kg·m².
    pub wheel_inertia_kgm2: f64,
    /// I2, kg·m².
    pub body_inertia_kgm2: f64,
    /// L, m.
    pub com_distance_m: f64,
    /// r, m.
    pub wheel_radius_m: f64,
    /// b, N·m·s/rad.
    pub bearing_damping_nms: f64,
    pub gravity_m_s2: f64,
}

/// DC motor under voltage drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    pub count: u32,
    /// Kt, N·m/A.
    pub torque_constant_nm_a: f64,
    /// Ke, V·s/rad.
    pub back_emf_constant_vs: f64,
    /// R, Ω.
    pub resistance_ohm: f64,
    /// Supply limit, V.
    pub supply_voltage_v: f64,
    /// The sim-to-real diagnosis's nominal model holds the motors' back-EMF, the damping
    /// count·Kt·Ke/R this file states (default). `false`: it neglects it, as the thesis's
    /// model does (§3.1), and back-EMF is one of its candidates. The plant simulator has the
    /// back-EMF either way.
    #[serde(default = "model_back_emf_default")]
    pub model_back_emf: bool,
    /// Both motors' rotors' inertia reflected to the wheel (each rotor's inertia × the gear
    /// ratio², summed), kg·m²: what moves inside a gear gap. Only the sim-to-real diagnosis's
    /// backlash candidate uses it (the mass matrix already lumps the rotors in); without it
    /// that candidate assumes a value and says so, because a log fixes the gap's width times
    /// this inertia, not the width alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reflected_rotor_inertia_kgm2: Option<f64>,
}

fn model_back_emf_default() -> bool {
    true
}

/// Sensor calibration and the desktop sensor model's noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    pub gyro_neutral_v: f64,
    pub gyro_sensitivity_v_rad_s: f64,
    pub accel_sensitivity_v_g: f64,
    pub accel_x_neutral_v: f64,
    pub accel_y_at_rest_v: f64,
    pub accel_mount_height_m: f64,
    pub encoder_pulses_per_rev: u32,
    pub gyro_noise_v: f64,
    pub accel_noise_v: f64,
    pub adc_resolution_v: f64,
    /// The sensors' supply, V: their outputs lie within [0, supply] (the desktop sensor
    /// saturates there; a reading at a rail is taken as a fault). Default 5 V (§6.3: "a
    /// battery pack producing 5 V").
    #[serde(default = "default_sensor_supply_v")]
    pub supply_v: f64,
}

fn default_sensor_supply_v() -> f64 {
    5.0
}

impl Params {
    /// Appendix A, from the built-in copy of `launch/params/thesis.toml`.
    pub fn thesis() -> Params {
        Self::from_toml_str(THESIS_PARAMS_TOML, "launch/params/thesis.toml")
            .expect("the built-in parameter file is valid")
    }

    /// The file's `[turning]` section, or the thesis's robot as assumed
    /// ([`Geometry::thesis_assumed`](crate::turning::Geometry::thesis_assumed): the thesis
    /// gives no track width).
    pub fn turning_geometry(&self) -> crate::turning::Geometry {
        self.turning
            .unwrap_or_else(crate::turning::Geometry::thesis_assumed)
    }

    /// Reads and validates a parameter file.
    pub fn load(path: &Path) -> Result<Params, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates; `origin` names the file in error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Params, ModelError> {
        let params: Params =
            toml::from_str(text).map_err(|e| crate::toml_error(origin, text, &e))?;
        params
            .validate()
            .map_err(|(field, why)| ModelError::Invalid {
                file: origin.to_string(),
                line: crate::toml_line_of(text, &field),
                field: field.join("."),
                message: why,
            })?;
        Ok(params)
    }

    /// Physically impossible values, as (field path, reason).
    pub fn validate(&self) -> Result<(), (Vec<&'static str>, String)> {
        let b = &self.body;
        let positive = [
            ("body", "wheel_mass_kg", b.wheel_mass_kg),
            ("body", "body_mass_kg", b.body_mass_kg),
            ("body", "wheel_inertia_kgm2", b.wheel_inertia_kgm2),
            ("body", "body_inertia_kgm2", b.body_inertia_kgm2),
            ("body", "com_distance_m", b.com_distance_m),
            ("body", "wheel_radius_m", b.wheel_radius_m),
            ("body", "gravity_m_s2", b.gravity_m_s2),
            (
                "motor",
                "torque_constant_nm_a",
                self.motor.torque_constant_nm_a,
            ),
            ("motor", "resistance_ohm", self.motor.resistance_ohm),
            ("motor", "supply_voltage_v", self.motor.supply_voltage_v),
            (
                "sensors",
                "gyro_sensitivity_v_rad_s",
                self.sensors.gyro_sensitivity_v_rad_s,
            ),
            (
                "sensors",
                "accel_sensitivity_v_g",
                self.sensors.accel_sensitivity_v_g,
            ),
            ("sensors", "supply_v", self.sensors.supply_v),
        ];
        let stated = self
            .motor
            .reflected_rotor_inertia_kgm2
            .map(|j| ("motor", "reflected_rotor_inertia_kgm2", j));
        for (section, field, v) in positive.into_iter().chain(stated) {
            if !(v.is_finite() && v > 0.0) {
                return Err((
                    vec![section, field],
                    format!("must be a finite number > 0, got {v}"),
                ));
            }
        }
        let non_negative = [
            ("body", "bearing_damping_nms", b.bearing_damping_nms),
            (
                "motor",
                "back_emf_constant_vs",
                self.motor.back_emf_constant_vs,
            ),
            ("sensors", "gyro_noise_v", self.sensors.gyro_noise_v),
            ("sensors", "accel_noise_v", self.sensors.accel_noise_v),
            ("sensors", "adc_resolution_v", self.sensors.adc_resolution_v),
            (
                "sensors",
                "accel_mount_height_m",
                self.sensors.accel_mount_height_m,
            ),
        ];
        for (section, field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err((
                    vec![section, field],
                    format!("must be a finite number ≥ 0, got {v}"),
                ));
            }
        }
        for (field, v) in [
            ("gyro_neutral_v", self.sensors.gyro_neutral_v),
            ("accel_x_neutral_v", self.sensors.accel_x_neutral_v),
            ("accel_y_at_rest_v", self.sensors.accel_y_at_rest_v),
        ] {
            if !v.is_finite() {
                return Err((vec!["sensors", field], format!("must be finite, got {v}")));
            }
        }
        if let Some(g) = &self.turning {
            g.check()
                .map_err(|(field, why)| (vec!["turning", field], why))?;
        }
        if self.motor.count == 0 {
            return Err((vec!["motor", "count"], "must be at least 1".into()));
        }
        if self.sensors.encoder_pulses_per_rev == 0 {
            return Err((
                vec!["sensors", "encoder_pulses_per_rev"],
                "must be at least 1".into(),
            ));
        }
        Ok(())
    }

    /// H1 = (m1 + m2)·r² + I1.
    pub fn h1(&self) -> f64 {
        let b = &self.body;
        (b.wheel_mass_kg + b.body_mass_kg) * b.wheel_radius_m.powi(2) + b.wheel_inertia_kgm2
    }
    /// H2 = m2·L² + I2.
    pub fn h2(&self) -> f64 {
        let b = &self.body;
        b.body_mass_kg * b.com_distance_m.powi(2) + b.body_inertia_kgm2
    }
    /// H3 = m2·r·L (the coupling term; cos θ2 times this is the off-diagonal of H).
    pub fn h3(&self) -> f64 {
        let b = &self.body;
        b.body_mass_kg * b.wheel_radius_m * b.com_distance_m
    }
    /// a = m2·g·L.
    pub fn a(&self) -> f64 {
        let b = &self.body;
        b.body_mass_kg * b.gravity_m_s2 * b.com_distance_m
    }
    /// D = H1·H2 − H3² (the thesis misprints it as "H1 + H2 − H3²").
    pub fn d(&self) -> f64 {
        self.h1() * self.h2() - self.h3().powi(2)
    }
    /// Back-EMF damping of all motors under voltage drive, N·m·s/rad on θ1' − θ2':
    /// count · Kt·Ke / R (≈ 0.94 for the thesis's two motors).
    pub fn back_emf_damping_nms(&self) -> f64 {
        let m = &self.motor;
        m.count as f64 * m.torque_constant_nm_a * m.back_emf_constant_vs / m.resistance_ohm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appendix_a_constants_match_the_checked_notes() {
        let p = Params::thesis();
        assert!((p.h1() - 0.340466).abs() < 1e-6, "H1 {}", p.h1());
        assert!((p.h2() - 0.5665).abs() < 1e-6);
        assert!((p.h3() - 0.08540).abs() < 1e-6);
        assert!((p.a() - 13.734).abs() < 1e-3);
        assert!((p.d() - 0.185581).abs() < 1e-5, "D {}", p.d());
        assert!((p.back_emf_damping_nms() - 0.9359).abs() < 1e-3);
    }

    #[test]
    fn negative_mass_is_rejected_with_file_line_and_field() {
        let text = THESIS_PARAMS_TOML.replace("body_mass_kg = 3.5", "body_mass_kg = -3.5");
        let err = Params::from_toml_str(&text, "robot.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("robot.toml"), "{msg}");
        assert!(msg.contains("body.body_mass_kg"), "{msg}");
        let line = 1 + text
            .lines()
            .position(|l| l.starts_with("body_mass_kg"))
            .unwrap();
        assert!(msg.contains(&format!("line {line}")), "{msg}");
    }

    #[test]
    fn unknown_field_is_rejected_naming_allowed_fields() {
        let text = THESIS_PARAMS_TOML.replace("wheel_radius_m", "wheel_radius");
        let msg = Params::from_toml_str(&text, "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("wheel_radius"), "{msg}");
        assert!(msg.contains("expected one of"), "{msg}");
        assert!(msg.contains("line"), "{msg}");
    }
}
