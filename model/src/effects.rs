//! Unmodelled effects a real robot has and the thesis's model does not, each in its physical
//! form, for truth simulations (`twip simulate --effects FILE`).
//!
//! The diagnosis (a later part of `twip diagnose`) never reads an effects file: these are the
//! withheld truth. So each effect is simulated the way it physically happens, not as the
//! formula a diagnosis would fit: backlash is a gear gap between the motor rotor (its own
//! inertia and state) and the wheel; Coulomb friction sticks below a breakaway torque
//! (Karnopp); the input delay is a real transport delay (a queue of past commands); the
//! actuator lag is the armature's first-order electrical response.

use crate::ModelError;
use crate::dynamics::{Inputs, PlantModel};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    /// Back-EMF of the motors: damping on θ1' − θ2', N·m·s/rad, total over both motors;
    /// replaces the parameter file's Kt·Ke/R.
    pub back_emf: Option<Damping>,
    /// Extra viscous friction on θ1' − θ2', N·m·s/rad.
    pub viscous_friction: Option<Damping>,
    pub coulomb_friction: Option<CoulombFriction>,
    pub deadzone: Option<Deadzone>,
    pub input_delay: Option<InputDelay>,
    pub actuator_lag: Option<ActuatorLag>,
    pub backlash: Option<Backlash>,
    pub gyro_bias: Option<GyroBias>,
    pub tilt_offset: Option<TiltOffset>,
    pub voltage_gain: Option<VoltageGain>,
    /// Motor cogging: a torque ripple with the wheel-to-body angle. Not in the diagnosis
    /// library on purpose: the self-check's out-of-library case.
    pub cogging: Option<Cogging>,
    /// Where the robot differs from its parameter file (not effects: the model has them, at
    /// other values): the body's mass (and with it its inertia) × `scale`.
    pub body_mass: Option<Scale>,
    /// The centre of mass's distance from the axle × `scale`.
    pub com_distance: Option<Scale>,
    /// The accelerometer sits at `height_m` above the axle, not where the file says.
    pub accel_mount_height: Option<Height>,
    /// The gyro reads `scale` × its rate (its sensitivity is `scale` × the file's).
    pub gyro_scale: Option<Scale>,
}

/// A parameter of the robot is `scale` times its parameter file's value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scale {
    pub scale: f64,
}

/// A height above the wheel axle, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Height {
    pub height_m: f64,
}

/// τ += amplitude·sin(2π·(θ1 − θ2)/period).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cogging {
    pub amplitude: f64,
    pub period: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Damping {
    pub damping: f64,
}

/// Dry friction on the wheel-to-body rotation: `torque` while sliding; sticks while the torque
/// that would start it moving stays below `stiction_torque` (default 1.3 × torque). The
/// sliding level changes by `drift_per_s` each second of the run (a gearbox whose grease
/// thins as it warms: < 0), never below 0, the breakaway keeping its ratio to it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoulombFriction {
    pub torque: f64,
    #[serde(default)]
    pub stiction_torque: Option<f64>,
    /// N·m per second of the sliding level.
    #[serde(default)]
    pub drift_per_s: f64,
}

/// H-bridge deadzone: |V| below `width` (V, half-width) gives 0 V; above, V − width·sign(V).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deadzone {
    pub width: f64,
}

/// Transport delay of the motor command, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputDelay {
    pub delay: f64,
}

/// First-order lag of the applied voltage (armature L/R), s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorLag {
    pub time_constant: f64,
}

/// Largest rotor inertia that can be split off the nominal mass matrix M of `p` (half of the
/// limit): M − J·[[1, −1], [−1, 1]] stays positive definite at every tilt while
/// J < (H1·H2 − H3²)/(H1 + H2 + 2·H3), the worst case of det/(H1 + H2 + 2·H3·cos θ2).
pub fn max_rotor_inertia(p: &crate::Params) -> f64 {
    let (h1, h2, h3) = (p.h1(), p.h2(), p.h3());
    0.5 * (h1 * h2 - h3 * h3) / (h1 + h2 + 2.0 * h3)
}

/// Gear gap between motor rotor and wheel, rad (total play). The rotor has its own inertia
/// (reflected to the wheel; the nominal inertias include it) and drives the wheel only
/// through a stiff contact once the gap is closed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Backlash {
    pub width: f64,
    #[serde(default = "default_rotor_inertia")]
    pub rotor_inertia_kgm2: f64,
    #[serde(default = "default_contact_stiffness")]
    pub contact_stiffness_nm_rad: f64,
    #[serde(default = "default_contact_damping")]
    pub contact_damping_nms: f64,
}

fn default_rotor_inertia() -> f64 {
    0.02
}
fn default_contact_stiffness() -> f64 {
    2000.0
}
fn default_contact_damping() -> f64 {
    5.0
}

/// Constant gyro offset, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroBias {
    pub bias: f64,
}

/// The body's centre of mass sits `angle` rad forward of the line through the axle that the
/// IMU calls upright.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltOffset {
    pub angle: f64,
}

/// Actual over assumed supply voltage (a sagging battery: < 1), `gain` at the start of the
/// run, changing by `drift_per_s` each second of it (a battery that sags as it discharges:
/// < 0). The gain never goes below 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoltageGain {
    pub gain: f64,
    #[serde(default)]
    pub drift_per_s: f64,
}

impl Effects {
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Effects, ModelError> {
        let e: Effects = toml::from_str(text).map_err(|e| crate::toml_error(origin, text, &e))?;
        e.validate()
            .map_err(|(path, message)| ModelError::Invalid {
                file: origin.to_string(),
                line: crate::toml_line_of(text, &path),
                field: path.join("."),
                message,
            })?;
        Ok(e)
    }

    pub fn load(path: &std::path::Path) -> Result<Effects, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks what depends on the robot's parameters: a backlash rotor's inertia is part of
    /// the nominal inertias (see `TruePlant`), so it must be well below them.
    pub fn check_against(&self, p: &crate::Params, file: &str) -> Result<(), String> {
        if let Some(b) = self.backlash
            && b.rotor_inertia_kgm2 >= max_rotor_inertia(p)
        {
            return Err(format!(
                "{file}: backlash.rotor_inertia_kgm2 = {} is too large for the parameter file: the nominal inertias include the rotor, and what remains of them without it must stay a mass matrix; at most {:.4} kg·m² here",
                b.rotor_inertia_kgm2,
                max_rotor_inertia(p)
            ));
        }
        // One robot, one rotor: the parameter file's (what the diagnosis fits a gap with) and
        // the simulated gap's must agree, or a simulated log diagnosed with that file reads a
        // gap of the wrong width (the log fixes width × inertia).
        if let (Some(b), Some(j)) = (self.backlash, p.motor.reflected_rotor_inertia_kgm2)
            && (b.rotor_inertia_kgm2 - j).abs() > 1e-9 * j
        {
            return Err(format!(
                "{file}: backlash.rotor_inertia_kgm2 = {} (its default when not given) differs from the parameter file's motor.reflected_rotor_inertia_kgm2 = {j}: the robot has one rotor; set backlash.rotor_inertia_kgm2 = {j}",
                b.rotor_inertia_kgm2
            ));
        }
        Ok(())
    }

    /// The robot's actual parameters: `p` with the parameter-file errors applied (the plant
    /// and the sensors are simulated with these; the estimator, the controller and the log's
    /// conversions keep `p`, as on a robot whose file is off).
    pub fn actual_params(&self, p: &crate::Params) -> crate::Params {
        let mut a = p.clone();
        if let Some(m) = self.body_mass {
            a.body.body_mass_kg *= m.scale;
            a.body.body_inertia_kgm2 *= m.scale;
        }
        if let Some(l) = self.com_distance {
            a.body.com_distance_m *= l.scale;
        }
        if let Some(h) = self.accel_mount_height {
            a.sensors.accel_mount_height_m = h.height_m;
        }
        if let Some(g) = self.gyro_scale {
            a.sensors.gyro_sensitivity_v_rad_s *= g.scale;
        }
        a
    }

    pub fn is_empty(&self) -> bool {
        *self == Effects::default()
    }

    /// Names of the effects present.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = vec![];
        let mut add = |on: bool, n| {
            if on {
                v.push(n)
            }
        };
        add(self.back_emf.is_some(), "back_emf");
        add(self.viscous_friction.is_some(), "viscous_friction");
        add(self.coulomb_friction.is_some(), "coulomb_friction");
        add(self.deadzone.is_some(), "deadzone");
        add(self.input_delay.is_some(), "input_delay");
        add(self.actuator_lag.is_some(), "actuator_lag");
        add(self.backlash.is_some(), "backlash");
        add(self.gyro_bias.is_some(), "gyro_bias");
        add(self.tilt_offset.is_some(), "tilt_offset");
        add(self.voltage_gain.is_some(), "voltage_gain");
        add(self.cogging.is_some(), "cogging");
        add(self.body_mass.is_some(), "body_mass");
        add(self.com_distance.is_some(), "com_distance");
        add(self.accel_mount_height.is_some(), "accel_mount_height");
        add(self.gyro_scale.is_some(), "gyro_scale");
        v
    }

    pub fn validate(&self) -> Result<(), (Vec<&'static str>, String)> {
        let nonneg = |sec: &'static str, field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((
                    vec![sec, field],
                    format!("must be a finite number ≥ 0, got {v}"),
                ))
            }
        };
        if let Some(d) = self.back_emf {
            nonneg("back_emf", "damping", d.damping)?;
        }
        if let Some(d) = self.viscous_friction {
            nonneg("viscous_friction", "damping", d.damping)?;
        }
        if let Some(c) = self.coulomb_friction {
            nonneg("coulomb_friction", "torque", c.torque)?;
            if let Some(s) = c.stiction_torque {
                nonneg("coulomb_friction", "stiction_torque", s)?;
                if s < c.torque {
                    return Err((
                        vec!["coulomb_friction", "stiction_torque"],
                        format!("must be ≥ torque ({}), got {s}", c.torque),
                    ));
                }
            }
            // A drift is of the sliding level, with the breakaway in proportion: it needs a
            // level to start from, and more than the whole level per second is no drift.
            let d = c.drift_per_s;
            if d != 0.0 && !(d.is_finite() && c.torque > 0.0 && d.abs() <= c.torque) {
                return Err((
                    vec!["coulomb_friction", "drift_per_s"],
                    format!(
                        "must be within ±torque ({}) N·m per second, with a torque above 0; got {d}",
                        c.torque
                    ),
                ));
            }
        }
        if let Some(d) = self.deadzone {
            nonneg("deadzone", "width", d.width)?;
        }
        if let Some(d) = self.input_delay {
            nonneg("input_delay", "delay", d.delay)?;
            if d.delay > 1.0 {
                return Err((vec!["input_delay", "delay"], "must be ≤ 1 s".into()));
            }
        }
        if let Some(l) = self.actuator_lag {
            nonneg("actuator_lag", "time_constant", l.time_constant)?;
        }
        if let Some(b) = self.backlash {
            nonneg("backlash", "width", b.width)?;
            for (f, v) in [
                ("rotor_inertia_kgm2", b.rotor_inertia_kgm2),
                ("contact_stiffness_nm_rad", b.contact_stiffness_nm_rad),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err((vec!["backlash", f], format!("must be > 0, got {v}")));
                }
            }
            nonneg("backlash", "contact_damping_nms", b.contact_damping_nms)?;
        }
        if let Some(g) = self.gyro_bias
            && !g.bias.is_finite()
        {
            return Err((vec!["gyro_bias", "bias"], "must be finite".into()));
        }
        if let Some(t) = self.tilt_offset
            && !(t.angle.is_finite() && t.angle.abs() < 0.5)
        {
            return Err((
                vec!["tilt_offset", "angle"],
                "must be within ±0.5 rad".into(),
            ));
        }
        if let Some(g) = self.voltage_gain
            && !(g.gain.is_finite() && g.gain > 0.0)
        {
            return Err((vec!["voltage_gain", "gain"], "must be > 0".into()));
        }
        if let Some(g) = self.voltage_gain
            && !(g.drift_per_s.is_finite() && g.drift_per_s.abs() < 1.0)
        {
            return Err((
                vec!["voltage_gain", "drift_per_s"],
                "must be within ±1 per second".into(),
            ));
        }
        if let Some(c) = self.cogging {
            nonneg("cogging", "amplitude", c.amplitude)?;
            if !(c.period.is_finite() && c.period > 0.0) {
                return Err((vec!["cogging", "period"], "must be > 0".into()));
            }
        }
        for (sec, v) in [
            ("body_mass", self.body_mass),
            ("com_distance", self.com_distance),
            ("gyro_scale", self.gyro_scale),
        ] {
            if let Some(v) = v
                && !(v.scale.is_finite() && v.scale > 0.1 && v.scale < 10.0)
            {
                return Err((
                    vec![sec, "scale"],
                    format!("must be within 0.1…10, got {}", v.scale),
                ));
            }
        }
        if let Some(h) = self.accel_mount_height
            && !(h.height_m.is_finite() && h.height_m.abs() < 2.0)
        {
            return Err((
                vec!["accel_mount_height", "height_m"],
                format!("must be within ±2 m, got {}", h.height_m),
            ));
        }
        Ok(())
    }
}

/// Command → applied voltage, per motor: transport delay, deadzone, supply gain, armature
/// lag, in the order a command meets them. Allocates its delay queue once.
#[derive(Debug, Clone)]
pub struct ActuatorChain {
    queue: VecDeque<[f64; 2]>,
    delay_steps: usize,
    deadzone: f64,
    gain: f64,
    gain_drift_per_s: f64,
    /// Time since the first command, s: the drifting gain's clock.
    elapsed_s: f64,
    lag_tau: f64,
    lagged: [f64; 2],
}

impl ActuatorChain {
    pub fn new(e: &Effects, dt: f64) -> Self {
        let delay_steps = e
            .input_delay
            .map(|d| (d.delay / dt).round() as usize)
            .unwrap_or(0);
        ActuatorChain {
            queue: VecDeque::from(vec![[0.0; 2]; delay_steps]),
            delay_steps,
            deadzone: e.deadzone.map(|d| d.width).unwrap_or(0.0),
            gain: e.voltage_gain.map(|g| g.gain).unwrap_or(1.0),
            gain_drift_per_s: e.voltage_gain.map(|g| g.drift_per_s).unwrap_or(0.0),
            elapsed_s: 0.0,
            lag_tau: e.actuator_lag.map(|l| l.time_constant).unwrap_or(0.0),
            lagged: [0.0; 2],
        }
    }

    /// The voltage applied during the next period of length dt for the command `v`.
    pub fn apply(&mut self, v: [f64; 2], dt: f64) -> [f64; 2] {
        let delayed = if self.delay_steps > 0 {
            self.queue.push_back(v);
            self.queue.pop_front().unwrap_or([0.0; 2])
        } else {
            v
        };
        // A constant gain stays the exact product it always was.
        let gain = if self.gain_drift_per_s == 0.0 {
            self.gain
        } else {
            (self.gain + self.gain_drift_per_s * self.elapsed_s).max(0.0)
        };
        self.elapsed_s += dt;
        let shaped = delayed.map(|x| {
            let dz = if x.abs() <= self.deadzone {
                0.0
            } else {
                x - self.deadzone * x.signum()
            };
            dz * gain
        });
        if self.lag_tau > 0.0 {
            // Exact discretisation of τ·v' = u − v over dt.
            let a = (-dt / self.lag_tau).exp();
            for (l, s) in self.lagged.iter_mut().zip(shaped) {
                *l = a * *l + (1.0 - a) * s;
            }
            self.lagged
        } else {
            shaped
        }
    }
}

/// The robot with its mechanical effects: the nominal rigid bodies and motors plus extra
/// friction, a centre-of-mass offset and (optionally) a gear gap with a rotor state.
/// State: [θ1, θ1', θ2, θ2', φ, φ'] with φ the rotor angle relative to the body as seen at the
/// wheel (only used with backlash).
#[derive(Debug, Clone)]
pub struct TruePlant {
    pub base: PlantModel,
    back_emf: f64,
    viscous: f64,
    coulomb: Option<(f64, f64)>,
    /// The sliding level's change per second and the levels at the start (a drift only).
    coulomb_drift: Option<(f64, (f64, f64))>,
    /// Time since the run's start, s: the drifting friction's clock.
    elapsed_s: f64,
    com_offset: f64,
    backlash: Option<Backlash>,
    /// The rotor's reflected inertia J, split off the nominal mass matrix with a gear gap:
    /// the nominal inertias lump the rotor, which turns with θ1 − θ2 (its kinetic energy is
    /// ½·J·(θ1' − θ2')²), so the bodies alone have M − J·[[1, −1], [−1, 1]] and a gap of
    /// zero width is the nominal robot again.
    rotor_split: f64,
    cogging: Option<Cogging>,
}

/// |θ1' − θ2'| below which the wheel counts as stuck to the body (Karnopp's band), rad/s.
const STICK_BAND: f64 = 1e-3;

impl TruePlant {
    /// `base` must have the motor model; its back-EMF is replaced by `effects.back_emf` if set.
    pub fn new(base: PlantModel, e: &Effects) -> Self {
        let m = base.motor.expect("the true plant is driven by voltage");
        let nominal_emf = m.count as f64 * m.kt * m.ke / m.resistance;
        let coulomb = e
            .coulomb_friction
            .map(|c| (c.torque, c.stiction_torque.unwrap_or(1.3 * c.torque)));
        TruePlant {
            back_emf: e.back_emf.map(|d| d.damping).unwrap_or(nominal_emf),
            viscous: e.viscous_friction.map(|d| d.damping).unwrap_or(0.0),
            coulomb,
            coulomb_drift: e
                .coulomb_friction
                .filter(|c| c.drift_per_s != 0.0)
                .zip(coulomb)
                .map(|(c, start)| (c.drift_per_s, start)),
            elapsed_s: 0.0,
            com_offset: e.tilt_offset.map(|t| t.angle).unwrap_or(0.0),
            backlash: e.backlash,
            rotor_split: e.backlash.map(|b| b.rotor_inertia_kgm2).unwrap_or(0.0),
            cogging: e.cogging,
            base,
        }
    }

    /// The run's clock moves on by `dt` (a control period): a drifting friction takes its
    /// level at the new time, held over the period. Nothing else changes with time.
    pub fn advance(&mut self, dt: f64) {
        self.elapsed_s += dt;
        // Validation keeps a drifting friction's starting level above 0.
        if let Some((per_s, (tc0, ts0))) = self.coulomb_drift {
            let tc = (tc0 + per_s * self.elapsed_s).max(0.0);
            self.coulomb = Some((tc, ts0 * tc / tc0));
        }
    }

    fn drive_gain(&self) -> f64 {
        let m = self.base.motor.expect("voltage drive");
        m.kt / m.resistance
    }

    /// Motor torque for the applied voltages at a rotor speed (relative to the body), N·m.
    fn motor_torque(&self, v: [f64; 2], speed: f64) -> f64 {
        let m = self.base.motor.expect("voltage drive");
        let n = (m.count as usize).clamp(1, 2);
        let volts: f64 = v[..n]
            .iter()
            .map(|v| v.clamp(-m.supply_v, m.supply_v))
            .sum();
        self.drive_gain() * volts - self.back_emf * speed
    }

    /// Accelerations of wheel and body for a torque τ on the wheel (−τ on the body).
    fn bodies(&self, x: &[f64; 6], tau: f64, dist: f64) -> (f64, f64) {
        let p = &self.base;
        let (s, c) = (x[2] + self.com_offset).sin_cos();
        let (m11, m12, m22) = self.mass(c);
        let det = m11 * m22 - m12 * m12;
        let r1 = tau + p.h3 * s * x[3] * x[3];
        let r2 = -tau + p.a * s + dist;
        ((m22 * r1 - m12 * r2) / det, (-m12 * r1 + m11 * r2) / det)
    }

    /// The bodies' mass matrix at cos θ2 (without a gap's rotor).
    fn mass(&self, c: f64) -> (f64, f64, f64) {
        let (p, j) = (&self.base, self.rotor_split);
        (p.h1 - j, p.h3 * c + j, p.h2 - j)
    }

    /// Relative acceleration per unit wheel torque, d(θ1'' − θ2'')/dτ > 0.
    fn rel_gain(&self, x: &[f64; 6]) -> f64 {
        let (a1, a2) = self.bodies(x, 1.0, 0.0);
        let (b1, b2) = self.bodies(x, 0.0, 0.0);
        (a1 - a2) - (b1 - b2)
    }

    /// dx/dt of the extended state.
    pub fn derivatives(&self, x: &[f64; 6], u: &Inputs) -> [f64; 6] {
        let rel = x[1] - x[3];
        let bearing = (self.base.bearing_damping + self.viscous) * (-rel);
        // Torque reaching the wheel, and the rotor's acceleration (backlash only).
        let (drive, rotor_acc) = match &self.backlash {
            None => (self.motor_torque(u.voltage_v, rel), 0.0),
            Some(b) => {
                let gap = x[4] - (x[0] - x[2]);
                let half = 0.5 * b.width;
                let pen = if gap > half {
                    gap - half
                } else if gap < -half {
                    gap + half
                } else {
                    0.0
                };
                // A contact pushes, never pulls: while the faces separate, the damping cannot
                // make the torque change sign.
                let contact = if pen != 0.0 {
                    let f = b.contact_stiffness_nm_rad * pen + b.contact_damping_nms * (x[5] - rel);
                    if pen > 0.0 { f.max(0.0) } else { f.min(0.0) }
                } else {
                    0.0
                };
                let motor = self.motor_torque(u.voltage_v, x[5]);
                (contact, (motor - contact) / b.rotor_inertia_kgm2)
            }
        };
        let mut tau = drive + bearing;
        if let Some(c) = self.cogging {
            tau += c.amplitude * (core::f64::consts::TAU * (x[0] - x[2]) / c.period).sin();
        }
        if let Some((tc, ts)) = self.coulomb {
            let (f1, f2) = self.bodies(x, tau, u.disturbance_nm);
            if rel.abs() > STICK_BAND {
                tau -= tc * rel.signum();
            } else {
                // Stuck: the friction that would hold the relative acceleration at zero, up to
                // the breakaway torque; beyond it, sliding friction against the tendency.
                let need = -(f1 - f2) / self.rel_gain(x);
                tau += if need.abs() <= ts {
                    need
                } else {
                    tc * need.signum()
                };
            }
        }
        let (q1, q2) = self.bodies(x, tau, u.disturbance_nm);
        [x[1], q1, x[3], q2, x[5], rotor_acc]
    }

    pub fn rk4_step(&self, x: &[f64; 6], u: &Inputs, dt: f64) -> [f64; 6] {
        let add = |a: &[f64; 6], k: &[f64; 6], h: f64| -> [f64; 6] {
            let mut r = *a;
            for i in 0..6 {
                r[i] += h * k[i];
            }
            r
        };
        let k1 = self.derivatives(x, u);
        let k2 = self.derivatives(&add(x, &k1, dt / 2.0), u);
        let k3 = self.derivatives(&add(x, &k2, dt / 2.0), u);
        let k4 = self.derivatives(&add(x, &k3, dt), u);
        let mut r = *x;
        for i in 0..6 {
            r[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        r
    }

    /// Torque on the wheels in state x (for reports), N·m.
    pub fn wheel_torque(&self, x: &[f64; 6], u: &Inputs) -> f64 {
        let d = self.derivatives(x, u);
        let (q1, _) = (d[1], d[3]);
        // Recover τ from the wheel equation H1·θ1'' + H3·cos·θ2'' − H3·sin·θ2'² = τ.
        let (s, c) = (x[2] + self.com_offset).sin_cos();
        let (m11, m12, _) = self.mass(c);
        m11 * q1 + m12 * d[3] - self.base.h3 * s * x[3] * x[3]
    }

    pub fn has_backlash(&self) -> bool {
        self.backlash.is_some()
    }

    /// RK4 substeps per control period this plant needs for accuracy (the backlash contact
    /// is stiff, friction switches).
    pub fn substeps_needed(&self, dt: f64) -> u32 {
        match &self.backlash {
            Some(b) => {
                // The contact spring sits between the rotor and the bodies, so its frequency
                // is √(k·(1/J + G)), G the bodies' relative acceleration per unit torque
                // (largest upright, cos θ2 = 1).
                let (m11, m12, m22) = self.mass(1.0);
                let g = (m11 + m22 + 2.0 * m12) / (m11 * m22 - m12 * m12);
                let w = (b.contact_stiffness_nm_rad * (1.0 / b.rotor_inertia_kgm2 + g)).sqrt();
                ((w * dt / 0.2).ceil() as u32).max(10)
            }
            None if self.coulomb.is_some() => 10,
            None => 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Params;

    fn plant(e: &Effects) -> TruePlant {
        TruePlant::new(PlantModel::with_motors(&Params::thesis()), e)
    }

    #[test]
    fn no_effects_matches_the_nominal_plant() {
        let p = Params::thesis();
        let nominal = PlantModel::with_motors(&p);
        let t = plant(&Effects::default());
        let x = [0.1, 0.5, 0.05, -0.3, 0.0, 0.0];
        let u = Inputs {
            voltage_v: [2.0, 2.0],
            disturbance_nm: 0.3,
            ..Default::default()
        };
        let d = t.derivatives(&x, &u);
        let n = nominal.derivatives(&crate::State::new(x[0], x[1], x[2], x[3]), &u);
        for i in 0..4 {
            assert!((d[i] - n[i]).abs() < 1e-12, "{i}: {} vs {}", d[i], n[i]);
        }
    }

    #[test]
    fn delay_lag_deadzone_and_gain_shape_the_command() {
        let dt = 1e-3;
        let e = Effects {
            input_delay: Some(InputDelay { delay: 0.003 }),
            ..Default::default()
        };
        let mut c = ActuatorChain::new(&e, dt);
        let out: Vec<f64> = (0..5).map(|_| c.apply([1.0, 1.0], dt)[0]).collect();
        assert_eq!(out, vec![0.0, 0.0, 0.0, 1.0, 1.0]);
        let e = Effects {
            deadzone: Some(Deadzone { width: 0.5 }),
            voltage_gain: Some(VoltageGain {
                gain: 0.8,
                drift_per_s: 0.0,
            }),
            ..Default::default()
        };
        let mut c = ActuatorChain::new(&e, dt);
        assert_eq!(c.apply([0.4, -0.4], dt), [0.0, 0.0]);
        let v = c.apply([2.0, -2.0], dt);
        assert!((v[0] - 1.2).abs() < 1e-12 && (v[1] + 1.2).abs() < 1e-12);
        let e = Effects {
            actuator_lag: Some(ActuatorLag {
                time_constant: 0.01,
            }),
            ..Default::default()
        };
        let mut c = ActuatorChain::new(&e, dt);
        let mut last = 0.0;
        for _ in 0..10 {
            last = c.apply([1.0, 1.0], dt)[0];
        }
        // After one time constant: 1 − e⁻¹.
        assert!((last - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{last}");
    }

    #[test]
    fn a_drifting_gain_follows_the_run_clock() {
        let dt = 0.01;
        let e = Effects {
            voltage_gain: Some(VoltageGain {
                gain: 1.0,
                drift_per_s: -0.1,
            }),
            ..Default::default()
        };
        let mut c = ActuatorChain::new(&e, dt);
        // The first command meets the start's gain; after 2 s of commands, 0.8.
        assert_eq!(c.apply([2.0, 2.0], dt), [2.0, 2.0]);
        for _ in 1..200 {
            c.apply([2.0, 2.0], dt);
        }
        let v = c.apply([2.0, -2.0], dt);
        assert!(
            (v[0] - 1.6).abs() < 1e-9 && (v[1] + 1.6).abs() < 1e-9,
            "{v:?}"
        );
        // It never turns the command around.
        for _ in 0..2000 {
            c.apply([1.0, 1.0], dt);
        }
        assert_eq!(c.apply([1.0, 1.0], dt), [0.0, 0.0]);
        let bad = "[voltage_gain]\ngain = 1.0\ndrift_per_s = 2.0\n";
        let err = Effects::from_toml_str(bad, "fx.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("drift_per_s"), "{err}");
    }

    #[test]
    fn a_drifting_friction_falls_with_the_runs_clock_and_stops_at_zero() {
        let fx = Effects::from_toml_str(
            "[coulomb_friction]\ntorque = 0.2\nstiction_torque = 0.3\ndrift_per_s = -0.01\n",
            "fx.toml",
        )
        .unwrap();
        let mut p = plant(&fx);
        assert_eq!(p.coulomb, Some((0.2, 0.3)));
        for _ in 0..1000 {
            p.advance(1e-2);
        }
        // 10 s: the sliding level 0.1, the breakaway keeping its ratio 1.5.
        let (tc, ts) = p.coulomb.unwrap();
        assert!(
            (tc - 0.1).abs() < 1e-9 && (ts - 0.15).abs() < 1e-9,
            "{tc} {ts}"
        );
        for _ in 0..2000 {
            p.advance(1e-2);
        }
        assert_eq!(p.coulomb, Some((0.0, 0.0)));
        // A constant friction never moves; a drift beyond its level per second is refused.
        let mut q =
            plant(&Effects::from_toml_str("[coulomb_friction]\ntorque = 0.2\n", "f").unwrap());
        q.advance(5.0);
        assert_eq!(q.coulomb, Some((0.2, 0.2 * 1.3)));
        let err = Effects::from_toml_str(
            "[coulomb_friction]\ntorque = 0.2\ndrift_per_s = -0.5\n",
            "fx.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("drift_per_s") && err.contains("fx.toml") && err.contains("-0.5"),
            "{err}"
        );
        // Nothing to drift from: a stiction-only friction cannot drift.
        let zero = "[coulomb_friction]\ntorque = 0.0\nstiction_torque = 0.1\ndrift_per_s = 0.001\n";
        assert!(Effects::from_toml_str(zero, "fx.toml").is_err());
    }

    #[test]
    fn stiction_holds_below_breakaway_and_slides_above() {
        let e = Effects {
            coulomb_friction: Some(CoulombFriction {
                drift_per_s: 0.0,
                torque: 0.3,
                stiction_torque: Some(0.4),
            }),
            back_emf: Some(Damping { damping: 0.0 }),
            ..Default::default()
        };
        let t = plant(&e);
        let drive = |v: f64| Inputs {
            voltage_v: [v / 2.0 / t.drive_gain(), v / 2.0 / t.drive_gain()],
            ..Default::default()
        };
        let x = [0.0; 6];
        // 0.2 N·m of drive at rest (upright, no gravity torque): stuck.
        let d = t.derivatives(&x, &drive(0.2));
        assert!(
            (d[1] - d[3]).abs() < 1e-9,
            "relative acceleration {}",
            d[1] - d[3]
        );
        // 1 N·m: breaks away.
        let d = t.derivatives(&x, &drive(1.0));
        assert!(d[1] - d[3] > 0.1);
    }

    #[test]
    fn a_simulated_gap_has_the_rotor_the_parameter_file_states() {
        let mut p = crate::Params::thesis();
        let fx = |j: f64| Effects {
            backlash: Some(Backlash {
                width: 0.02,
                rotor_inertia_kgm2: j,
                contact_stiffness_nm_rad: 2000.0,
                contact_damping_nms: 5.0,
            }),
            ..Default::default()
        };
        p.motor.reflected_rotor_inertia_kgm2 = Some(0.005);
        assert!(fx(0.005).check_against(&p, "fx.toml").is_ok());
        let err = fx(0.02).check_against(&p, "fx.toml").unwrap_err();
        assert!(
            err.contains("fx.toml") && err.contains("set backlash.rotor_inertia_kgm2 = 0.005"),
            "{err}"
        );
    }

    #[test]
    fn a_rotor_split_off_the_mass_matrix_leaves_a_mass_matrix() {
        let mut p = crate::Params::thesis();
        let fx = Effects {
            backlash: Some(Backlash {
                width: 0.02,
                rotor_inertia_kgm2: 0.02,
                contact_stiffness_nm_rad: 2000.0,
                contact_damping_nms: 5.0,
            }),
            ..Default::default()
        };
        assert!(fx.check_against(&p, "fx.toml").is_ok());
        // A light wheel (a solid 2 kg disc): 0.02 kg·m² is more than the bodies can give up.
        p.body.wheel_inertia_kgm2 = 0.004;
        let err = fx.check_against(&p, "fx.toml").unwrap_err();
        assert!(
            err.contains("fx.toml") && err.contains("rotor_inertia_kgm2"),
            "{err}"
        );
        // Just below the limit (twice `max_rotor_inertia`) the rest stays positive definite
        // at every tilt.
        let j = 2.0 * max_rotor_inertia(&p) * 0.999;
        for c in [-1.0, -0.5, 0.0, 0.5, 1.0] {
            let (m11, m12, m22) = (p.h1() - j, p.h3() * c + j, p.h2() - j);
            assert!(m11 > 0.0 && m11 * m22 - m12 * m12 > 0.0, "cos {c}");
        }
    }

    #[test]
    fn backlash_decouples_the_rotor_inside_the_gap() {
        let e = Effects {
            backlash: Some(Backlash {
                width: 0.02,
                rotor_inertia_kgm2: 0.02,
                contact_stiffness_nm_rad: 2000.0,
                contact_damping_nms: 5.0,
            }),
            ..Default::default()
        };
        let t = plant(&e);
        // Rotor in the middle of the gap: the motor torque accelerates only the rotor.
        let u = Inputs {
            voltage_v: [3.0, 3.0],
            ..Default::default()
        };
        let d = t.derivatives(&[0.0; 6], &u);
        assert!(d[5] > 10.0 && d[1].abs() < 1e-12, "{d:?}");
        // Gap closed: torque reaches the wheel.
        let d = t.derivatives(&[0.0, 0.0, 0.0, 0.0, 0.015, 0.0], &u);
        assert!(d[1] > 0.0);
    }

    #[test]
    fn effects_files_are_validated_with_line_and_field() {
        let e = Effects::from_toml_str("[input_delay]\ndelay = 0.004\n", "fx.toml").unwrap();
        assert_eq!(e.names(), vec!["input_delay"]);
        let msg = Effects::from_toml_str("[deadzone]\nwidth = -1\n", "fx.toml")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("fx.toml, line 2") && msg.contains("deadzone.width"),
            "{msg}"
        );
        let msg = Effects::from_toml_str("[backlsh]\nwidth = 0.01\n", "fx.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("backlash") && msg.contains("line 1"), "{msg}");
    }
}
