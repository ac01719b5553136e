//! Diagnosis of a single-axis drive (a motor with the wheels up, a test bench, a linear axis):
//! `inertia · q'' = gain · u − losses`, with the nominal inertia and gain from a parameter
//! file ([`twip_model::drive::DriveParams`]) and the losses what the log says. The same
//! method as the balancing diagnosis, on one signal, the encoder's position:
//!
//! - **Prediction error, not regression on derivatives.** Each window starts from a
//!   model-free estimate of position and velocity (a local quadratic fit of the encoder
//!   around its start), is predicted open-loop over the horizon from the *measured* command,
//!   and compared with the measured position. The part of each window's error a better
//!   initial state would remove (a constant and the velocity's response) is projected out.
//!   Closed-loop data is the normal case (the EMPS benchmark is position-controlled): the
//!   command depends on past measurement noise, but a prediction driven by the measured
//!   command and scored on later measurements sees that noise only through the command, which
//!   is known exactly, so feedback biases nothing, as long as the logged command is what
//!   reached the amplifier and the measurement noise does not depend on the past (white, or
//!   quantisation). Differentiating the encoder twice, as an inverse-dynamics regression
//!   does, is not needed.
//! - **Held out**: alternating blocks identify and hold out; every effect's gain is judged on
//!   the held-out blocks (Wilcoxon's signed-rank test, 99 %, on each block's log error ratio;
//!   Student's t below 7 blocks), its 95 % interval (the balancing diagnosis's joint
//!   cluster sandwich, `sandwich::joint_intervals`, with Gauss–Newton's curvature of the
//!   projected residuals, one cluster per identification block) must exclude the no-effect
//!   value, and its value must be inside its physical range.
//! - **Fit**: Levenberg–Marquardt (`fit::least_squares_in_unit_box`) on the projected
//!   residuals, all accepted effects jointly, each new candidate started from the best of a
//!   small grid (a delay's cost has local minima).
//! - **Stepwise**: forward rounds, then backward elimination.
//!
//! Pure library code: a log and parameters in, a report out.

use crate::DiagnoseError;
use crate::effects::Class;
use serde::{Deserialize, Serialize};
use twip_model::drive::{DriveParams, Motion};
use twip_model::drivelog::DriveLog;

mod data;
mod model;
mod report;
mod select;

use data::*;
use model::*;
pub use report::*;
pub use select::*;

/// The drive's candidates: unmodelled effects of its library, and the parameter file's
/// inertia and gain that can be off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriveEffect {
    ViscousFriction,
    CoulombFriction,
    /// A breakaway force above the Coulomb level: an axis at rest (or reversing) sticks
    /// until the force beats Coulomb + this, then slides against the Coulomb level alone
    /// (the Stribeck effect: the drop from static to sliding friction, over the Stribeck
    /// velocity below).
    StaticFriction,
    /// The static friction's second parameter, fitted with it, never a candidate alone: the
    /// friction while sliding at speed |v| is Coulomb + excess · exp(−(v / this)²) (0: a
    /// step from breakaway to sliding).
    StribeckVelocity,
    ForceOffset,
    Deadzone,
    InputDelay,
    ActuatorLag,
    /// The parameter file's inertia over its gain is off: × scale. Only their ratio shows
    /// in a log of motion: the inertia, the gain and every friction force scaled together
    /// move the axis alike, so a gain that is off reads as an inertia off by its inverse
    /// (and the losses come out in the file's gain's force units).
    Inertia,
}

/// The candidates of the stepwise selection (each one line of the report).
pub const DRIVE_EFFECTS: [DriveEffect; 8] = [
    DriveEffect::ViscousFriction,
    DriveEffect::CoulombFriction,
    DriveEffect::StaticFriction,
    DriveEffect::ForceOffset,
    DriveEffect::Deadzone,
    DriveEffect::InputDelay,
    DriveEffect::ActuatorLag,
    DriveEffect::Inertia,
];

/// Every parameter of the drive model: the candidates and their companions.
pub(crate) const DRIVE_PARAMETERS: [DriveEffect; 9] = [
    DriveEffect::ViscousFriction,
    DriveEffect::CoulombFriction,
    DriveEffect::StaticFriction,
    DriveEffect::StribeckVelocity,
    DriveEffect::ForceOffset,
    DriveEffect::Deadzone,
    DriveEffect::InputDelay,
    DriveEffect::ActuatorLag,
    DriveEffect::Inertia,
];

impl DriveEffect {
    pub(crate) fn index(self) -> usize {
        DRIVE_PARAMETERS
            .iter()
            .position(|e| *e == self)
            .unwrap_or(0)
    }

    /// The parameters fitted with this candidate and reported on its line.
    pub fn companions(self) -> &'static [DriveEffect] {
        match self {
            DriveEffect::StaticFriction => &[DriveEffect::StribeckVelocity],
            _ => &[],
        }
    }

    /// This candidate and its companions.
    pub(crate) fn with_companions(self) -> impl Iterator<Item = DriveEffect> {
        std::iter::once(self).chain(self.companions().iter().copied())
    }

    pub fn name(self) -> &'static str {
        match self {
            DriveEffect::ViscousFriction => "viscous_friction",
            DriveEffect::CoulombFriction => "coulomb_friction",
            DriveEffect::StaticFriction => "static_friction",
            DriveEffect::StribeckVelocity => "stribeck_velocity",
            DriveEffect::ForceOffset => "force_offset",
            DriveEffect::Deadzone => "deadzone",
            DriveEffect::InputDelay => "input_delay",
            DriveEffect::ActuatorLag => "actuator_lag",
            DriveEffect::Inertia => "inertia",
        }
    }

    pub fn parameter(self) -> &'static str {
        match self {
            DriveEffect::ViscousFriction => "damping",
            DriveEffect::CoulombFriction => "force",
            DriveEffect::StaticFriction => "breakaway_excess",
            DriveEffect::StribeckVelocity => "velocity",
            DriveEffect::ForceOffset => "force",
            DriveEffect::Deadzone => "width",
            DriveEffect::InputDelay => "delay",
            DriveEffect::ActuatorLag => "time_constant",
            DriveEffect::Inertia => "scale",
        }
    }

    pub fn unit(self, m: Motion) -> &'static str {
        let u = m.units();
        match self {
            DriveEffect::ViscousFriction => u.damping,
            DriveEffect::CoulombFriction
            | DriveEffect::StaticFriction
            | DriveEffect::ForceOffset => u.force,
            DriveEffect::StribeckVelocity => u.velocity,
            DriveEffect::Deadzone => "V",
            DriveEffect::InputDelay | DriveEffect::ActuatorLag => "s",
            DriveEffect::Inertia => "",
        }
    }

    pub fn class(self) -> Class {
        match self {
            DriveEffect::Inertia => Class::ParameterFile,
            _ => Class::UnmodelledEffect,
        }
    }

    /// The value that means "no such effect".
    pub fn none(self) -> f64 {
        match self {
            DriveEffect::Inertia => 1.0,
            _ => 0.0,
        }
    }

    /// The physical range searched, for the drive `p` whose commands reach `u_max` volts
    /// and whose speed is within `v_typ` 95 % of the time: forces up to half of what the
    /// largest command makes, a damping up to 50 /s × the inertia (a time constant of
    /// 20 ms), a Stribeck velocity up to a tenth of that speed, a file's value off by up to
    /// ×2.
    pub(crate) fn range(self, p: &DriveParams, u_max: f64, v_typ: f64) -> (f64, f64) {
        let f_max = 0.5 * p.gain.abs() * u_max.max(1e-3);
        match self {
            DriveEffect::ViscousFriction => (0.0, 50.0 * p.inertia),
            DriveEffect::CoulombFriction | DriveEffect::StaticFriction => (0.0, f_max),
            DriveEffect::StribeckVelocity => (0.0, 0.1 * v_typ.max(1e-12)),
            DriveEffect::ForceOffset => (-f_max, f_max),
            DriveEffect::Deadzone => (0.0, 0.5 * u_max.max(1e-3)),
            DriveEffect::InputDelay => (0.0, 0.05),
            DriveEffect::ActuatorLag => (0.0, 0.1),
            DriveEffect::Inertia => (0.5, 2.0),
        }
    }
}

/// Values of every candidate (the no-effect value where absent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveEffects(pub [f64; 9]);

impl Default for DriveEffects {
    fn default() -> Self {
        DriveEffects(DRIVE_PARAMETERS.map(DriveEffect::none))
    }
}

impl DriveEffects {
    pub fn get(&self, e: DriveEffect) -> f64 {
        self.0[e.index()]
    }
    pub fn set(&mut self, e: DriveEffect, v: f64) {
        self.0[e.index()] = v;
    }
}

#[derive(Debug, Clone)]
pub struct DriveOptions {
    /// Prediction horizon, s.
    pub horizon_s: f64,
    /// Length of the alternating identification / held-out blocks, s.
    pub block_s: f64,
    /// Window starts every this many samples.
    pub stride: usize,
    pub max_effects: usize,
}

impl Default for DriveOptions {
    fn default() -> Self {
        DriveOptions {
            horizon_s: 0.25,
            block_s: 1.0,
            stride: 50,
            max_effects: 5,
        }
    }
}

/// The shortest log the drive diagnosis takes, s: six identification and six held-out blocks
/// of the default 1 s (Wilcoxon's test needs 7 held-out blocks to reach 99 %; below, Student's
/// t decides).
pub const DRIVE_MIN_LOG_S: f64 = 12.0;
/// The longest sample period the drive diagnosis takes, s (500 Hz).
pub const DRIVE_MAX_DT_S: f64 = 0.002;
/// Half-width of the local quadratic fits that give each window's initial state, samples.
/// Narrower than the balancing diagnosis's 0.04 s (±40 at 1 kHz), which has a gyro's noise
/// to average: on EMPS ±40 moved viscous and Coulomb friction further from the benchmark's
/// (−1.2 % and +1.5 % against −0.3 % and +0.4 %) and doubled the noise floor.
pub(crate) const INIT_HALF_WIDTH: usize = 20;

crate::significance::ranked!(DriveEffectResult);

/// One candidate's line in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveEffectResult {
    pub name: String,
    pub class: Class,
    pub accepted: bool,
    pub rank: usize,
    pub parameter: String,
    pub unit: String,
    pub value: f64,
    pub ci95: [f64; 2],
    /// Held-out RMS position error removed by adding it (to the effects accepted before it;
    /// for an accepted effect: what the final model loses without it).
    pub heldout_gain: f64,
    pub significant: bool,
    pub at_bound: bool,
    /// Parameters fitted with this one (name, value, unit): static friction's Stribeck
    /// velocity.
    #[serde(default)]
    pub companions: Vec<(String, f64, String)>,
}

/// Identified on one half of the log, predicting the other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HalfCheck {
    /// "first half → second half" or the reverse.
    pub direction: String,
    /// (candidate, value) fitted on the identifying half.
    pub values: Vec<(String, f64)>,
    /// RMS position error on the other half, initial states corrected: nominal, with them.
    pub rms_nominal: f64,
    pub rms_with_effects: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveReport {
    pub rows_used: usize,
    pub rows_dropped: usize,
    /// The first rows the reader dropped: line, column, why.
    #[serde(default)]
    pub dropped: Vec<String>,
    pub dt_s: f64,
    /// How the log's stamps were read: jitter around the period, rows filled in
    /// ([`crate::usable::regular_drive`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_base: Option<crate::usable::TimeBase>,
    pub horizon_s: f64,
    pub motion: Motion,
    pub position_unit: String,
    pub split: String,
    /// Held-out RMS position error, initial states corrected (the position's unit).
    pub rms_nominal: f64,
    pub rms_after: f64,
    /// The same without the correction (raw k-step error).
    pub rms_nominal_raw: f64,
    pub rms_after_raw: f64,
    /// The noise floor (1σ), model-free: the local fits' residual (measurement noise, and any
    /// motion faster than the fits follow): what a right model leaves at best.
    pub noise_floor: f64,
    pub effects: Vec<DriveEffectResult>,
    pub accepted: Vec<String>,
    /// The parameter file's values the log says are off: (key, file value, log value, 95 %).
    pub parameter_file: Vec<(String, f64, f64, [f64; 2])>,
    pub halves: Vec<HalfCheck>,
    pub verdict: String,
    pub notes: Vec<String>,
}

/// The balancing diagnosis's starting point from a drive report of the robot's wheels (the
/// robot on a stand, both motors under the same voltage, position the encoder's
/// wheel-to-body angle): its accepted effects as the balancing predictor's, and notes on what
/// did not carry over. Torques are per the wheel axis, as the balancing model's are.
///
/// - Viscous damping: under voltage drive it is the motors' back-EMF plus the bearing's and
///   any friction's. Less the parameter file's bearing, it is back-EMF when within back-EMF's
///   physical range of the file's motors ([`crate::BACK_EMF_RANGE`]) and viscous friction
///   otherwise (the same regressor on the ground).
/// - Coulomb friction, deadzone, delay, lag: as they are.
/// - The file's inertia ×s, which is also its gain ×1/s: a supply gain of 1/s.
/// - A constant force offset and a breakaway above the Coulomb level have no balancing
///   candidate: noted, not carried.
pub fn known_effects(
    r: &DriveReport,
    p: &twip_model::Params,
) -> Result<(crate::EffectParams, Vec<String>), String> {
    if r.motion != Motion::Rotary {
        return Err(format!(
            "the drive report is of a {:?} axis; a balancing robot's wheels are rotary (position in rad, torque in N·m)",
            r.motion
        ));
    }
    let mut e = crate::EffectParams::default();
    let mut notes = vec![];
    for x in r.effects.iter().filter(|x| x.accepted) {
        match x.name.as_str() {
            "viscous_friction" => {
                let d = x.value - p.body.bearing_damping_nms;
                let emf = crate::motor_back_emf(p);
                if d >= crate::BACK_EMF_RANGE[0] * emf && d <= crate::BACK_EMF_RANGE[1] * emf {
                    e.back_emf = d;
                } else {
                    e.viscous = d.max(0.0);
                }
            }
            "coulomb_friction" => e.coulomb = x.value,
            "static_friction" => notes.push(format!(
                "the drive's breakaway torque above its Coulomb level ({:.4} N·m) has no balancing candidate (its Coulomb friction slides smoothly) and is not carried over",
                x.value
            )),
            "deadzone" => e.deadzone = x.value,
            "input_delay" => e.delay = x.value,
            "actuator_lag" => e.lag = x.value,
            "inertia" => e.voltage_gain = 1.0 / x.value,
            "force_offset" => notes.push(format!(
                "the drive's constant torque offset ({:.4} N·m) has no balancing candidate and is not carried over",
                x.value
            )),
            other => notes.push(format!("`{other}` from the drive report is not carried over")),
        }
    }
    Ok((e, notes))
}

#[cfg(test)]
mod tests;
