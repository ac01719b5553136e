//! The candidate effects: what each is ([`EffectKind`]), its parameters in the predictor's
//! forms ([`EffectParams`]), and the library of bounded candidates the selection fits
//! ([`library`]). Only definitions: no data, no prediction.

use serde::{Deserialize, Serialize};
use twip_model::Params;

/// An effect of the library. Declared in the alphabetical order of their names: a report
/// lists ties in that order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum EffectKind {
    AccelMountHeight,
    ActuatorLag,
    BackEmf,
    Backlash,
    BodyMass,
    ComDistance,
    CoulombFriction,
    Deadzone,
    GyroBias,
    GyroScale,
    InputDelay,
    TiltOffset,
    ViscousFriction,
    VoltageGain,
}

/// What a candidate stands for: an effect the model lacks, or a value of the parameter file
/// that is off (the model has it, at another value: "your parameter file is off", reported
/// apart from the effects).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    #[default]
    UnmodelledEffect,
    ParameterFile,
}

impl EffectKind {
    /// Every kind, in the library's order.
    pub const ALL: [EffectKind; 14] = [
        EffectKind::BackEmf,
        EffectKind::ViscousFriction,
        EffectKind::CoulombFriction,
        EffectKind::Deadzone,
        EffectKind::InputDelay,
        EffectKind::ActuatorLag,
        EffectKind::Backlash,
        EffectKind::GyroBias,
        EffectKind::TiltOffset,
        EffectKind::VoltageGain,
        EffectKind::BodyMass,
        EffectKind::ComDistance,
        EffectKind::AccelMountHeight,
        EffectKind::GyroScale,
    ];

    /// The name in reports, effects files and the self-check.
    pub fn name(self) -> &'static str {
        match self {
            EffectKind::AccelMountHeight => "accel_mount_height",
            EffectKind::ActuatorLag => "actuator_lag",
            EffectKind::BackEmf => "back_emf",
            EffectKind::Backlash => "backlash",
            EffectKind::BodyMass => "body_mass",
            EffectKind::ComDistance => "com_distance",
            EffectKind::CoulombFriction => "coulomb_friction",
            EffectKind::Deadzone => "deadzone",
            EffectKind::GyroBias => "gyro_bias",
            EffectKind::GyroScale => "gyro_scale",
            EffectKind::InputDelay => "input_delay",
            EffectKind::TiltOffset => "tilt_offset",
            EffectKind::ViscousFriction => "viscous_friction",
            EffectKind::VoltageGain => "voltage_gain",
        }
    }

    /// The kind of a name, if it is one.
    pub fn from_name(name: &str) -> Option<EffectKind> {
        EffectKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the fit's cost is smooth in this effect's size, with one valley: a gain, a
    /// scale, an offset, a bias or a damping moves every prediction in proportion. Not a delay
    /// or a lag (their cost has side valleys a period of the excitation away), nor the
    /// thresholds of dry friction, a deadzone or a gap, which switch the model's behaviour at
    /// a size. A smooth one's fit needs no fine grid to find its valley.
    pub fn cost_is_smooth(self) -> bool {
        !matches!(
            self,
            EffectKind::ActuatorLag
                | EffectKind::Backlash
                | EffectKind::CoulombFriction
                | EffectKind::Deadzone
                | EffectKind::InputDelay
        )
    }

    /// Back-EMF and viscous friction: the same regressor, damping on θ1' − θ2'.
    pub fn is_damping(self) -> bool {
        matches!(self, EffectKind::BackEmf | EffectKind::ViscousFriction)
    }

    /// An unmodelled effect, or a value of the parameter file that is off.
    pub fn class(self) -> Class {
        match self {
            EffectKind::BodyMass
            | EffectKind::ComDistance
            | EffectKind::AccelMountHeight
            | EffectKind::GyroScale => Class::ParameterFile,
            _ => Class::UnmodelledEffect,
        }
    }

    /// For a parameter-file candidate: the file's key, its unit, its value in `p`, and the
    /// value the candidate's parameter `x` says the robot has.
    pub fn file_entry(self, p: &Params, x: f64) -> Option<(&'static str, &'static str, f64, f64)> {
        let (key, unit, file) = match self {
            EffectKind::BodyMass => ("body.body_mass_kg", "kg", p.body.body_mass_kg),
            EffectKind::ComDistance => ("body.com_distance_m", "m", p.body.com_distance_m),
            EffectKind::AccelMountHeight => (
                "sensors.accel_mount_height_m",
                "m",
                p.sensors.accel_mount_height_m,
            ),
            EffectKind::GyroScale => (
                "sensors.gyro_sensitivity_v_rad_s",
                "V/(rad/s)",
                p.sensors.gyro_sensitivity_v_rad_s,
            ),
            _ => return None,
        };
        let actual = match self {
            EffectKind::AccelMountHeight => file + x,
            _ => file * x,
        };
        Some((key, unit, file, actual))
    }
}

impl std::fmt::Display for EffectKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How back-EMF and viscous friction, the same regressor (damping on θ1' − θ2'), are told
/// apart: a DC motor's back-EMF constant is its torque constant (Ke = Kt in SI), so under
/// voltage drive its damping is count·Kt·Ke/R of the parameter file, known to within the
/// spread of Kt and R; a damping far below that is not the motors' back-EMF but friction.
/// Back-EMF is fitted within [`BACK_EMF_RANGE`] times the parameter file's value, viscous
/// friction up to the lower end of that range.
pub const BACK_EMF_RANGE: [f64; 2] = [0.25, 4.0];

/// The motors' back-EMF damping of a parameter file, N·m·s/rad: count·Kt·Ke/R; with Ke
/// written as 0 ("no back-EMF" in the design model) Ke = Kt, which a DC motor has in SI units.
pub fn motor_back_emf(p: &Params) -> f64 {
    let m = &p.motor;
    let ke = if m.back_emf_constant_vs > 0.0 {
        m.back_emf_constant_vs
    } else {
        m.torque_constant_nm_a
    };
    m.count as f64 * m.torque_constant_nm_a * ke / m.resistance_ohm
}

/// The widest deadzone searched, as a share of the parameter file's supply.
pub const DEADZONE_SHARE_OF_SUPPLY: f64 = 0.25;

/// Reflected rotor inertia (both motors, at the wheel) the backlash candidate assumes,
/// kg·m²: inside the gap the motor torque accelerates only this. A motor datasheet value in
/// practice (rotor inertia × gear ratio²); the simulator's default.
pub const BACKLASH_ROTOR_INERTIA: f64 = 0.02;

/// The contact stiffness the fit starts from, N·m/rad (a small gear mesh), and its range.
pub const STIFFNESS_START: f64 = 2000.0;
pub const STIFFNESS_RANGE: [f64; 2] = [250.0, 16000.0];
/// The contact damping ratio the fit starts from, and its range.
pub const DAMPING_RATIO_START: f64 = 0.4;
pub const DAMPING_RATIO_RANGE: [f64; 2] = [0.05, 1.0];

/// Parameters of the candidate effects in the predictor's own (simplified) forms. Zero (gain:
/// one) means absent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectParams {
    /// Damping on θ1' − θ2' from the motors' back-EMF, N·m·s/rad.
    pub back_emf: f64,
    /// Extra viscous friction on θ1' − θ2', N·m·s/rad.
    pub viscous: f64,
    /// Coulomb friction, N·m (smoothed sign).
    pub coulomb: f64,
    /// Deadzone half-width, V.
    pub deadzone: f64,
    /// Input delay, s.
    pub delay: f64,
    /// Actuator lag time constant, s.
    pub lag: f64,
    /// Gyro bias, rad/s.
    pub gyro_bias: f64,
    /// Centre-of-mass offset, rad.
    pub tilt_offset: f64,
    /// Actual over assumed supply.
    pub voltage_gain: f64,
    /// Backlash, rad (total play between the motor rotor and the wheel). The predictor's
    /// form ([`crate::gear`]): a rotor of [`BACKLASH_ROTOR_INERTIA`] that moves freely inside
    /// the gap and drives the wheel through a spring–damper contact at either end.
    pub backlash: f64,
    /// The gear contact's stiffness, N·m/rad (with a gap only).
    pub backlash_stiffness: f64,
    /// The gear contact's damping ratio, against the rotor's reflected inertia in series
    /// with the bodies' (with a gap only).
    pub backlash_damping_ratio: f64,
    /// The body's mass (and with it its inertia I2) over the parameter file's.
    pub body_mass_scale: f64,
    /// The centre of mass's distance from the axle over the parameter file's.
    pub com_distance_scale: f64,
    /// The accelerometer's height above the axle less the parameter file's, m.
    pub accel_height_offset: f64,
    /// The gyro's reading over its rate (its sensitivity over the parameter file's).
    pub gyro_scale: f64,
}

impl EffectParams {
    /// Every parameter's bits, in the fields' order: a key that tells -0.0 from 0.0 and that
    /// two evaluations of the same parameters share (a field added to the struct must be
    /// added here: the pattern below is exhaustive).
    pub(crate) fn bits(&self) -> [u64; 16] {
        let EffectParams {
            back_emf,
            viscous,
            coulomb,
            deadzone,
            delay,
            lag,
            gyro_bias,
            tilt_offset,
            voltage_gain,
            backlash,
            backlash_stiffness,
            backlash_damping_ratio,
            body_mass_scale,
            com_distance_scale,
            accel_height_offset,
            gyro_scale,
        } = *self;
        [
            back_emf.to_bits(),
            viscous.to_bits(),
            coulomb.to_bits(),
            deadzone.to_bits(),
            delay.to_bits(),
            lag.to_bits(),
            gyro_bias.to_bits(),
            tilt_offset.to_bits(),
            voltage_gain.to_bits(),
            backlash.to_bits(),
            backlash_stiffness.to_bits(),
            backlash_damping_ratio.to_bits(),
            body_mass_scale.to_bits(),
            com_distance_scale.to_bits(),
            accel_height_offset.to_bits(),
            gyro_scale.to_bits(),
        ]
    }

    /// The body's tilt rate for a gyro reading (as the log converts it with the file's
    /// sensitivity), rad/s.
    #[inline]
    pub fn rate_from_gyro(&self, reading: f64) -> f64 {
        (reading - self.gyro_bias) / self.gyro_scale
    }

    /// The gyro's reading for a tilt rate.
    #[inline]
    pub fn gyro_reading(&self, rate: f64) -> f64 {
        self.gyro_scale * rate + self.gyro_bias
    }

    /// The robot of parameter file `p` with these parameter-file values applied, as the
    /// simulator builds it ([`twip_model::effects::Effects::actual_params`]).
    pub fn actual_params(&self, p: &Params) -> Params {
        use twip_model::effects::{Effects, Height, Scale};
        Effects {
            body_mass: Some(Scale {
                scale: self.body_mass_scale,
            }),
            com_distance: Some(Scale {
                scale: self.com_distance_scale,
            }),
            accel_mount_height: Some(Height {
                height_m: p.sensors.accel_mount_height_m + self.accel_height_offset,
            }),
            gyro_scale: Some(Scale {
                scale: self.gyro_scale,
            }),
            ..Default::default()
        }
        .actual_params(p)
    }
}

impl Default for EffectParams {
    fn default() -> Self {
        EffectParams {
            back_emf: 0.0,
            viscous: 0.0,
            coulomb: 0.0,
            deadzone: 0.0,
            delay: 0.0,
            lag: 0.0,
            gyro_bias: 0.0,
            tilt_offset: 0.0,
            voltage_gain: 1.0,
            backlash: 0.0,
            backlash_stiffness: STIFFNESS_START,
            backlash_damping_ratio: DAMPING_RATIO_START,
            body_mass_scale: 1.0,
            com_distance_scale: 1.0,
            accel_height_offset: 0.0,
            gyro_scale: 1.0,
        }
    }
}

/// One candidate of the library: a named effect with one bounded physical parameter (its
/// size: what selection and the self-check judge), and the parameters of its form that are
/// fitted along with it (`shape`: the gear contact of backlash).
#[derive(Clone, Copy)]
pub struct Candidate {
    pub kind: EffectKind,
    pub parameter: &'static str,
    pub unit: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub(crate) set: fn(&mut EffectParams, f64),
    pub(crate) get: fn(&EffectParams) -> f64,
    pub shape: &'static [Shape],
    /// The value that means "as the nominal model has it": 0 (1 for a gain or a scale), or
    /// the parameter file's back-EMF where the nominal model holds it.
    pub none: f64,
    /// It acts on the motor's torque or its input (back-EMF, delay, lag, deadzone, supply),
    /// so on the backlash rotor's flight: the gap's observer sees it.
    pub drives_rotor: bool,
}

/// A parameter of a candidate's form, fitted with its size, searched on a log scale when
/// `log` (a stiffness spans decades).
#[derive(Clone, Copy)]
pub struct Shape {
    pub parameter: &'static str,
    pub unit: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
    /// Intervals of the first, whole-range search grid.
    pub grid: usize,
    pub(crate) set: fn(&mut EffectParams, f64),
    pub(crate) get: fn(&EffectParams) -> f64,
}

/// The gear contact of the backlash candidate (see [`crate::gear`]).
/// Its damping ratio first: the bounces after an impact change with it so much that its
/// valley is narrow (±15 %) and nearly the same at any stiffness.
const GEAR_SHAPE: [Shape; 2] = [
    Shape {
        parameter: "damping_ratio",
        unit: "",
        lo: DAMPING_RATIO_RANGE[0],
        hi: DAMPING_RATIO_RANGE[1],
        log: true,
        grid: 12,
        set: |e, v| e.backlash_damping_ratio = v,
        get: |e| e.backlash_damping_ratio,
    },
    Shape {
        parameter: "stiffness",
        unit: "N·m/rad",
        lo: STIFFNESS_RANGE[0],
        hi: STIFFNESS_RANGE[1],
        log: true,
        grid: 8,
        set: |e, v| e.backlash_stiffness = v,
        get: |e| e.backlash_stiffness,
    },
];

impl Candidate {
    /// The effect's name (see [`EffectKind::name`]).
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }

    /// The parameter's value without the effect (0, or 1 for a gain or a scale; the file's
    /// back-EMF where the nominal model holds it): [`Candidate::none`].
    pub fn no_effect_value(&self) -> f64 {
        self.none
    }

    /// The value sits on a bound of the physical range (within 0.1 % of the span).
    pub fn at_bound(&self, x: f64) -> bool {
        let span = self.hi - self.lo;
        (x - self.lo).abs() < 1e-3 * span || (self.hi - x).abs() < 1e-3 * span
    }
}

/// The rotors' inertia at the wheel the backlash candidate has, kg·m²: parameter file `p`'s
/// `[motor] reflected_rotor_inertia_kgm2`, else [`BACKLASH_ROTOR_INERTIA`].
pub fn rotor_inertia(p: &Params) -> f64 {
    p.motor
        .reflected_rotor_inertia_kgm2
        .unwrap_or(BACKLASH_ROTOR_INERTIA)
}

/// [`rotor_inertia`], and whether parameter file `p` states it (else it is assumed).
pub fn rotor_inertia_stated(p: &Params) -> (f64, bool) {
    (
        rotor_inertia(p),
        p.motor.reflected_rotor_inertia_kgm2.is_some(),
    )
}

/// The candidate effects, with the damping bounds of parameter file `p`. Backlash is left out
/// when its rotor inertia cannot be split off `p`'s mass matrix (a light wheel).
pub fn library(p: &Params) -> Vec<Candidate> {
    let mut lib = library_all(p);
    if rotor_inertia(p) >= twip_model::effects::max_rotor_inertia(p) {
        lib.retain(|c| c.kind != EffectKind::Backlash);
    }
    lib
}

fn library_all(p: &Params) -> Vec<Candidate> {
    let mut lib = unmodelled_candidates(p);
    lib.extend(parameter_file_candidates());
    let nominal = nominal_effects(p, &EffectParams::default());
    for c in &mut lib {
        c.none = (c.get)(&nominal);
    }
    lib
}

/// The nominal model's effects for parameter file `p` with the effects `known` before the
/// log: those, and the file's back-EMF (count·Kt·Ke/R) where the file says the nominal
/// model holds it ([`twip_model::params::MotorParams::model_back_emf`]) and no damping is
/// known.
pub fn nominal_effects(p: &Params, known: &EffectParams) -> EffectParams {
    let mut e = *known;
    if p.motor.model_back_emf && known.back_emf == 0.0 && known.viscous == 0.0 {
        e.back_emf = p.back_emf_damping_nms();
    }
    e
}

/// The unmodelled effects' candidates (class UnmodelledEffect).
fn unmodelled_candidates(p: &Params) -> Vec<Candidate> {
    let back_emf = motor_back_emf(p);
    let (bemf_lo, bemf_hi) = (BACK_EMF_RANGE[0] * back_emf, BACK_EMF_RANGE[1] * back_emf);
    vec![
        Candidate {
            kind: EffectKind::BackEmf,
            parameter: "damping",
            unit: "N·m·s/rad",
            lo: bemf_lo,
            hi: bemf_hi,
            set: |e, v| e.back_emf = v,
            get: |e| e.back_emf,
            shape: &[],
            none: 0.0,
            drives_rotor: true,
        },
        Candidate {
            kind: EffectKind::ViscousFriction,
            parameter: "damping",
            unit: "N·m·s/rad",
            lo: 0.0,
            hi: bemf_lo,
            set: |e, v| e.viscous = v,
            get: |e| e.viscous,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::CoulombFriction,
            parameter: "torque",
            unit: "N·m",
            lo: 0.0,
            hi: 1.0,
            set: |e, v| e.coulomb = v,
            get: |e| e.coulomb,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::Deadzone,
            parameter: "width",
            unit: "V",
            lo: 0.0,
            // A quarter of the supply (3 V of the thesis's 12 V): a motor driver's deadzone
            // is a fraction of a volt; a wider one is a gain or a damping in disguise.
            hi: DEADZONE_SHARE_OF_SUPPLY * p.motor.supply_voltage_v,
            set: |e, v| e.deadzone = v,
            get: |e| e.deadzone,
            shape: &[],
            none: 0.0,
            drives_rotor: true,
        },
        Candidate {
            kind: EffectKind::InputDelay,
            parameter: "delay",
            unit: "s",
            lo: 0.0,
            hi: 0.05,
            set: |e, v| e.delay = v,
            get: |e| e.delay,
            shape: &[],
            none: 0.0,
            drives_rotor: true,
        },
        Candidate {
            kind: EffectKind::ActuatorLag,
            parameter: "time_constant",
            unit: "s",
            lo: 0.0,
            hi: 0.05,
            set: |e, v| e.lag = v,
            get: |e| e.lag,
            shape: &[],
            none: 0.0,
            drives_rotor: true,
        },
        Candidate {
            kind: EffectKind::Backlash,
            parameter: "width",
            unit: "rad",
            lo: 0.0,
            hi: 0.1,
            set: |e, v| e.backlash = v,
            get: |e| e.backlash,
            shape: &GEAR_SHAPE,
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::GyroBias,
            parameter: "bias",
            unit: "rad/s",
            lo: -0.2,
            hi: 0.2,
            set: |e, v| e.gyro_bias = v,
            get: |e| e.gyro_bias,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::TiltOffset,
            parameter: "angle",
            unit: "rad",
            lo: -0.1,
            hi: 0.1,
            set: |e, v| e.tilt_offset = v,
            get: |e| e.tilt_offset,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::VoltageGain,
            parameter: "gain",
            unit: "",
            lo: 0.5,
            hi: 1.5,
            set: |e, v| e.voltage_gain = v,
            get: |e| e.voltage_gain,
            shape: &[],
            none: 0.0,
            drives_rotor: true,
        },
    ]
}

/// The parameter file's values that are off (class ParameterFile).
fn parameter_file_candidates() -> Vec<Candidate> {
    vec![
        Candidate {
            kind: EffectKind::BodyMass,
            parameter: "scale",
            unit: "",
            lo: 0.5,
            hi: 2.0,
            set: |e, v| e.body_mass_scale = v,
            get: |e| e.body_mass_scale,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::ComDistance,
            parameter: "scale",
            unit: "",
            lo: 0.5,
            hi: 2.0,
            set: |e, v| e.com_distance_scale = v,
            get: |e| e.com_distance_scale,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::AccelMountHeight,
            parameter: "offset",
            unit: "m",
            lo: -0.3,
            hi: 0.3,
            set: |e, v| e.accel_height_offset = v,
            get: |e| e.accel_height_offset,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
        Candidate {
            kind: EffectKind::GyroScale,
            parameter: "scale",
            unit: "",
            lo: 0.5,
            hi: 1.5,
            set: |e, v| e.gyro_scale = v,
            get: |e| e.gyro_scale,
            shape: &[],
            none: 0.0,
            drives_rotor: false,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_sort_by_name_and_the_library_has_each_once_in_order() {
        // A report lists ties in the order of the kinds: it must be their names' order.
        let mut by_kind = EffectKind::ALL.to_vec();
        by_kind.sort();
        let mut by_name = EffectKind::ALL.to_vec();
        by_name.sort_by_key(|k| k.name());
        assert_eq!(by_kind, by_name);
        for k in EffectKind::ALL {
            assert_eq!(EffectKind::from_name(k.name()), Some(k));
        }
        assert_eq!(EffectKind::from_name("cogging"), None);
        let lib: Vec<EffectKind> = library_all(&Params::thesis())
            .iter()
            .map(|c| c.kind)
            .collect();
        assert_eq!(lib, EffectKind::ALL);
        for c in library_all(&Params::thesis()) {
            assert!(c.lo < c.hi, "{}", c.name());
            // The no-effect value is in range, except for back-EMF: a motor has it, at a
            // size the parameter file knows within ×4.
            let none = (c.get)(&EffectParams::default());
            let in_range = none >= c.lo && none <= c.hi;
            assert_eq!(in_range, c.kind != EffectKind::BackEmf, "{}", c.name());
        }
    }
}
