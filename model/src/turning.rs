//! The robot in three dimensions: a differential-drive wheeled inverted pendulum that drives,
//! tilts and turns, each wheel with its own motor. The thesis's planar model
//! ([`crate::dynamics`]) is its special case: with equal wheels and no yaw the first four
//! states follow the planar equations bit for bit (a test holds it).
//!
//! Coordinates: θ1 the mean of the two wheels' angles (the planar model's wheel angle), θ2 the
//! body's tilt, ψ the heading (positive counter-clockwise seen from above: the right wheel
//! ahead of the left). Each wheel's angle is φ_L = θ1 − k·ψ, φ_R = θ1 + k·ψ with
//! k = track / (2·radius) (rolling without slip, no sideways slip). With
//! Q = m2·L² + I_roll − I_yaw (the body's inertias about its centre of mass):
//!
//! ```text
//! H1·θ1'' + H3·cosθ2·θ2'' − H3·sinθ2·(θ2'² + ψ'²) = τ + τ_loss
//! H3·cosθ2·θ1'' + H2·θ2'' − a·sinθ2 − Q·sinθ2·cosθ2·ψ'² = −τ − τ_loss + τ_d
//! Iψ(θ2)·ψ'' + 2·Q·sinθ2·cosθ2·θ2'·ψ' + H3·sinθ2·θ1'·ψ' = k·(τ_R − τ_L) − b·k²·ψ'
//! Iψ(θ2) = m1·(track/2)² + I1·k² + 2·J_d + I_yaw + Q·sin²θ2
//! ```
//! τ = τ_L + τ_R the motors' torques on the wheels (each against the body), τ_loss the
//! thesis's bearing loss b·(θ2' − θ1') (b for the pair: b/2 per wheel, whose difference is
//! the yaw's −b·k²·ψ'), m1 and I1 both wheels' mass and spin inertia, J_d one wheel's
//! inertia about a diameter. The ψ'² terms are the centrifugal pull on a body whose centre
//! of mass leans ahead of the axle and the tilt's change of the yaw inertia; the yaw's
//! H3·sinθ2·θ1'·ψ' is the moment the moving axle takes from a leaning body (dH/dt about a
//! moving point). Derived here by Newton–Euler for the forward and yaw equations (the
//! Lagrangian in the wheel angle misses the forward ψ'² term under the no-slip constraint)
//! and by Lagrange for the tilt; without losses they conserve energy, which a test checks.

use crate::Params;
use crate::dynamics::{PlantModel, VoltageDrive};
use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

/// x = [θ1, θ1', θ2, θ2', ψ, ψ'].
pub type State3 = Vector6<f64>;

/// What turning adds to the parameter file: the wheels' spacing and the inertias a heading
/// change meets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Between the wheels' contact points, m.
    pub wheel_track_m: f64,
    /// The body's inertia about its own long axis through its centre of mass (the heading's
    /// axis when upright), kg·m².
    pub body_yaw_inertia_kgm2: f64,
    /// The body's inertia about its forward axis through its centre of mass (roll), kg·m².
    pub body_roll_inertia_kgm2: f64,
    /// One wheel's inertia about a diameter, kg·m² (the wheel itself: a gearbox's reflected
    /// inertia turns only about the axle).
    pub wheel_diameter_inertia_kgm2: f64,
}

impl Geometry {
    /// The thesis's robot, assumed: the thesis gives no track width and no inertia but the
    /// tilt's. Track 0.20 m: its 12.2 cm wheels each side of a body plate about 15 cm wide
    /// (the half-inch acrylic sheet of its §5.1 carrying a cast-metal case). The body's yaw
    /// inertia 0.005 kg·m²: a 3.5 kg body 13 cm wide as a plate about its long axis,
    /// m·w²/12 = 0.0049. Its roll inertia, by the perpendicular axes of a plate whose plane
    /// holds the axle and the long axis, the tilt's plus the yaw's: 0.0065 + 0.005. A wheel's
    /// diameter inertia as a 1 kg disc of radius 6.1 cm, m·r²/4 = 0.00093 (the file's
    /// 0.32 kg·m² spin inertia for the pair is mostly the gearboxes').
    pub fn thesis_assumed() -> Self {
        Geometry {
            wheel_track_m: 0.20,
            body_yaw_inertia_kgm2: 0.005,
            body_roll_inertia_kgm2: 0.0115,
            wheel_diameter_inertia_kgm2: 0.00093,
        }
    }

    /// Refuses a geometry no robot has: (the field, why).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.wheel_track_m.is_finite() && self.wheel_track_m > 0.0) {
            return Err((
                "wheel_track_m",
                format!("must be a finite number > 0, got {}", self.wheel_track_m),
            ));
        }
        for (field, v) in [
            ("body_yaw_inertia_kgm2", self.body_yaw_inertia_kgm2),
            ("body_roll_inertia_kgm2", self.body_roll_inertia_kgm2),
            (
                "wheel_diameter_inertia_kgm2",
                self.wheel_diameter_inertia_kgm2,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((field, format!("must be a finite number ≥ 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// Forces on the turning robot during one integration step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Inputs3 {
    /// Voltage per motor (left, right), V, when the motors are modelled.
    pub voltage_v: [f64; 2],
    /// Torque per wheel (left, right) when driving by torque (motors not modelled), N·m.
    pub wheel_torque_nm: [f64; 2],
    /// External torque on the body's tilt (a push), N·m.
    pub disturbance_nm: f64,
}

/// The turning robot: the planar model's bodies and motors, and what turning adds.
#[derive(Debug, Clone, PartialEq)]
pub struct TurningModel {
    pub planar: PlantModel,
    /// track / (2·radius): a wheel's angle per radian of heading.
    pub k: f64,
    /// Q = m2·L² + I_roll − I_yaw, kg·m².
    pub q: f64,
    /// The yaw inertia upright, kg·m² (Iψ(0)).
    pub yaw_inertia_upright: f64,
    /// Each motor (left, right) as built against the parameter file: its torque and
    /// back-EMF constants scaled (1: as the file says; 0.9: a tenth weaker).
    pub motor_scale: [f64; 2],
}

impl TurningModel {
    /// The robot of `p` with `g`'s geometry, as `planar` models it (design or with motors).
    /// A robot that turns needs a motor per wheel: refused otherwise.
    pub fn new(p: &Params, g: &Geometry, planar: PlantModel) -> Result<Self, String> {
        g.check()
            .map_err(|(field, why)| format!("turning.{field}: {why}"))?;
        if planar.motor.is_some() && p.motor.count != 2 {
            return Err(format!(
                "motor.count = {}: a robot that turns needs a motor per wheel (2)",
                p.motor.count
            ));
        }
        let b = &p.body;
        let k = g.wheel_track_m / (2.0 * b.wheel_radius_m);
        let q = b.body_mass_kg * b.com_distance_m.powi(2) + g.body_roll_inertia_kgm2
            - g.body_yaw_inertia_kgm2;
        let yaw_inertia_upright = b.wheel_mass_kg * (0.5 * g.wheel_track_m).powi(2)
            + b.wheel_inertia_kgm2 * k * k
            + 2.0 * g.wheel_diameter_inertia_kgm2
            + g.body_yaw_inertia_kgm2;
        Ok(TurningModel {
            planar,
            k,
            q,
            yaw_inertia_upright,
            motor_scale: [1.0; 2],
        })
    }

    /// Each wheel's rate (left, right), rad/s, in state x.
    pub fn wheel_rates(&self, x: &State3) -> [f64; 2] {
        [x[1] - self.k * x[5], x[1] + self.k * x[5]]
    }

    /// The motors' torque on each wheel (left, right), N·m.
    pub fn wheel_torques(&self, x: &State3, u: &Inputs3) -> [f64; 2] {
        match &self.planar.motor {
            Some(m) => {
                let [l, r] = self.wheel_rates(x);
                let [sl, sr] = self.motor_scale;
                [
                    motor_torque(m, sl, u.voltage_v[0], l - x[3]),
                    motor_torque(m, sr, u.voltage_v[1], r - x[3]),
                ]
            }
            None => u.wheel_torque_nm,
        }
    }

    /// (θ1'', θ2'', ψ'') in state x. The mass matrix is block-diagonal (the heading does not
    /// enter the forward and tilt inertias), so the planar pair is solved as the planar model
    /// does, term by term: with ψ' = 0 every added term is +0 and the result is the planar
    /// model's to the bit.
    pub fn accelerations(&self, x: &State3, u: &Inputs3) -> (f64, f64, f64) {
        let p = &self.planar;
        let (s, c) = x[2].sin_cos();
        let [tl, tr] = self.wheel_torques(x, u);
        let tau = [tl, tr].iter().sum::<f64>();
        let loss = p.bearing_damping * (x[3] - x[1]);
        let yaw2 = x[5] * x[5];
        let rhs0 = tau + loss + p.h3 * s * x[3] * x[3] + p.h3 * s * yaw2;
        let rhs1 = -tau - loss + p.a * s + u.disturbance_nm + self.q * s * c * yaw2;
        let (m00, m01, m11) = (p.h1, p.h3 * c, p.h2);
        let det = m00 * m11 - m01 * m01;
        let q1 = (m11 * rhs0 - m01 * rhs1) / det;
        let q2 = (-m01 * rhs0 + m00 * rhs1) / det;
        let inertia = self.yaw_inertia_upright + self.q * s * s;
        let yaw_torque = self.k * (tr - tl) - p.bearing_damping * self.k * self.k * x[5];
        let coupling = 2.0 * self.q * s * c * x[3] * x[5] + p.h3 * s * x[1] * x[5];
        (q1, q2, (yaw_torque - coupling) / inertia)
    }

    /// dx/dt.
    pub fn derivatives(&self, x: &State3, u: &Inputs3) -> State3 {
        let (q1, q2, q3) = self.accelerations(x, u);
        State3::new(x[1], q1, x[3], q2, x[5], q3)
    }

    /// One classical Runge–Kutta step of length dt, inputs held.
    pub fn rk4_step(&self, x: &State3, u: &Inputs3, dt: f64) -> State3 {
        let k1 = self.derivatives(x, u);
        let k2 = self.derivatives(&(x + k1 * (dt / 2.0)), u);
        let k3 = self.derivatives(&(x + k2 * (dt / 2.0)), u);
        let k4 = self.derivatives(&(x + k3 * dt), u);
        x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0)
    }

    /// Kinetic plus potential energy, J (potential zero with the centre of mass at axle
    /// height).
    pub fn energy(&self, x: &State3) -> f64 {
        let s = x[2].sin();
        let planar = crate::dynamics::State::new(x[0], x[1], x[2], x[3]);
        self.planar.energy(&planar)
            + 0.5 * (self.yaw_inertia_upright + self.q * s * s) * x[5] * x[5]
    }
}

/// The heading's own dynamics about upright and straight-line motion, linearised: the tilt
/// and forward pair does not enter it there (every coupling term carries sinθ2 or ψ'), so a
/// yaw-rate loop can be designed alone. Under a voltage difference ΔV = V_R − V_L:
/// Iψ(0)·ψ'' = k·(Kt/R)·ΔV − k²·(2·Kt·Ke/R + b)·ψ', a first-order lag of the yaw rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawLinear {
    /// Yaw rate per volt of difference in steady state, rad/s per V.
    pub gain_rad_s_per_v: f64,
    /// The yaw rate's time constant, s.
    pub time_constant_s: f64,
}

impl TurningModel {
    /// The linear yaw-rate response of a voltage-driven robot ([`YawLinear`]), or None when
    /// its motors are not modelled (then a torque difference drives it and only b damps).
    pub fn yaw_linear(&self) -> Option<YawLinear> {
        let m = self.planar.motor.as_ref()?;
        let drive = self.k * m.kt / m.resistance;
        let damping =
            self.k * self.k * (2.0 * m.kt * m.ke / m.resistance + self.planar.bearing_damping);
        Some(YawLinear {
            gain_rad_s_per_v: drive / damping,
            time_constant_s: self.yaw_inertia_upright / damping,
        })
    }
}

/// One motor's torque on its wheel at `voltage_v` (clamped at the supply) and the wheel's
/// rate against the body `rel_rate`, as the planar model's [`VoltageDrive::torque`] has it
/// per motor, its constants scaled by `scale` (exactly the planar model's at 1).
fn motor_torque(m: &VoltageDrive, scale: f64, voltage_v: f64, rel_rate: f64) -> f64 {
    let v = voltage_v.clamp(-m.supply_v, m.supply_v);
    if scale == 1.0 {
        return m.kt / m.resistance * (v - m.ke * rel_rate);
    }
    scale * m.kt / m.resistance * (v - scale * m.ke * rel_rate)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{Inputs, State};

    fn thesis(planar: PlantModel) -> TurningModel {
        TurningModel::new(&Params::thesis(), &Geometry::thesis_assumed(), planar).unwrap()
    }

    #[test]
    fn with_equal_wheels_and_no_yaw_it_is_the_planar_model_to_the_bit() {
        let p = Params::thesis();
        for planar in [PlantModel::with_motors(&p), PlantModel::design(&p)] {
            let turning = thesis(planar.clone());
            let mut x2 = State::new(0.0, 0.3, 0.05, -0.1);
            let mut x3 = State3::new(0.0, 0.3, 0.05, -0.1, 0.0, 0.0);
            for k in 0..2000 {
                // A balancing-like input: a feedback on tilt and a slow chirp.
                let v = (-40.0 * x2[2] - 3.0 * x2[3] + (k as f64 * 0.01).sin()).clamp(-12.0, 12.0);
                let u2 = Inputs {
                    voltage_v: [v, v],
                    wheel_torque_nm: 0.2 * v,
                    disturbance_nm: if k == 500 { 0.5 } else { 0.0 },
                };
                let u3 = Inputs3 {
                    voltage_v: [v, v],
                    wheel_torque_nm: [0.1 * v, 0.1 * v],
                    disturbance_nm: u2.disturbance_nm,
                };
                x2 = planar.rk4_step(&x2, &u2, 1e-3);
                x3 = turning.rk4_step(&x3, &u3, 1e-3);
                for i in 0..4 {
                    assert_eq!(x2[i].to_bits(), x3[i].to_bits(), "step {k}, state {i}");
                }
                assert_eq!((x3[4], x3[5]), (0.0, 0.0), "step {k}: no yaw");
            }
        }
    }

    #[test]
    fn energy_is_conserved_while_it_spins_and_swings() {
        // Lossless, no input, tilted and spinning: every ψ'² coupling must balance the
        // others for the energy to stay (drop the forward centrifugal term and it drifts by
        // percents).
        let p = Params::thesis();
        let m = thesis(PlantModel::lossless(&p));
        let mut x = State3::new(0.0, 0.5, 0.3, -0.2, 0.0, 2.0);
        let e0 = m.energy(&x);
        let mut tilts = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..5000 {
            x = m.rk4_step(&x, &Inputs3::default(), 1e-3);
            tilts = (tilts.0.min(x[2]), tilts.1.max(x[2]));
        }
        assert!(
            tilts.1 - tilts.0 > 0.5,
            "it should have swung: θ2 in {tilts:?}"
        );
        assert!(
            (m.energy(&x) - e0).abs() < 1e-6 * e0.abs(),
            "{e0} → {}",
            m.energy(&x)
        );
        // The tilt changed the yaw inertia and with it the yaw rate.
        assert!((x[5] - 2.0).abs() > 1e-3, "ψ' = {}", x[5]);
    }

    #[test]
    fn the_right_wheel_ahead_turns_it_left_at_the_rate_its_inertia_allows() {
        let p = Params::thesis();
        let m = thesis(PlantModel::lossless(&p));
        // Upright and at rest, opposite torques, no loss: no tilt, no forward motion, a pure
        // spin-up.
        let mut x = State3::zeros();
        let u = Inputs3 {
            wheel_torque_nm: [-0.1, 0.1],
            ..Default::default()
        };
        for _ in 0..1000 {
            x = m.rk4_step(&x, &u, 1e-3);
        }
        let expected = m.k * 0.2 / m.yaw_inertia_upright;
        assert!(
            (x[5] - expected).abs() < 1e-9 * expected,
            "{} vs {expected}",
            x[5]
        );
        assert!(x[4] > 0.0 && x[1] == 0.0 && x[2] == 0.0, "{x:?}");
        let [l, r] = m.wheel_rates(&x);
        assert!(r > 0.0 && l < 0.0 && (r + l).abs() < 1e-12);
        // With motors, a higher voltage on the right turns it the same way.
        let m = thesis(PlantModel::with_motors(&p));
        let u = Inputs3 {
            voltage_v: [-1.0, 1.0],
            ..Default::default()
        };
        let x = (0..500).fold(State3::zeros(), |x, _| m.rk4_step(&x, &u, 1e-3));
        assert!(x[5] > 0.0, "{x:?}");
    }

    #[test]
    fn the_linear_yaw_lag_is_what_the_nonlinear_robot_does_upright() {
        // Upright, a voltage difference of ±0.5 V and none in common: the nonlinear model's
        // yaw rate follows the linear lag (its value at one time constant, 63 %, and at
        // five, 99 %) with no tilt and no forward motion.
        let p = Params::thesis();
        let m = thesis(PlantModel::with_motors(&p));
        let lin = m.yaw_linear().unwrap();
        // The thesis's robot as assumed: 0.21 rad/s per volt, a lag of about 0.35 s (its
        // geared wheels' 0.32 kg·m² dominate the yaw inertia).
        assert!((lin.gain_rad_s_per_v - 0.2055).abs() < 1e-3, "{lin:?}");
        assert!((lin.time_constant_s - 0.352).abs() < 5e-3, "{lin:?}");
        let u = Inputs3 {
            voltage_v: [-0.5, 0.5],
            ..Default::default()
        };
        let dt = 1e-4;
        let mut x = State3::zeros();
        let mut t = 0.0;
        for (at, share) in [(1.0, 1.0 - (-1.0f64).exp()), (5.0, 1.0 - (-5.0f64).exp())] {
            while t < at * lin.time_constant_s - 1e-12 {
                x = m.rk4_step(&x, &u, dt);
                t += dt;
            }
            let expected = share * lin.gain_rad_s_per_v * 1.0;
            let lin_at_t = (1.0 - (-t / lin.time_constant_s).exp()) * lin.gain_rad_s_per_v;
            assert!((x[5] - lin_at_t).abs() < 1e-9, "{} vs {lin_at_t}", x[5]);
            assert!(
                (x[5] - expected).abs() < 1e-3 * expected,
                "{} vs {expected}",
                x[5]
            );
        }
        assert_eq!((x[1], x[2]), (0.0, 0.0));
        // Without motors there is no voltage response.
        assert!(thesis(PlantModel::design(&p)).yaw_linear().is_none());
    }

    #[test]
    fn a_robot_with_one_motor_or_no_track_is_refused_by_name() {
        let mut p = Params::thesis();
        p.motor.count = 1;
        let e = TurningModel::new(&p, &Geometry::thesis_assumed(), PlantModel::with_motors(&p))
            .unwrap_err();
        assert!(e.contains("motor.count = 1"), "{e}");
        let g = Geometry {
            wheel_track_m: 0.0,
            ..Geometry::thesis_assumed()
        };
        let e = TurningModel::new(&Params::thesis(), &g, PlantModel::design(&p)).unwrap_err();
        assert!(e.contains("turning.wheel_track_m: must be"), "{e}");
        // In a parameter file: the file, the line and the field.
        let text = crate::params::THESIS_PARAMS_TOML.to_string()
            + "\n[turning]\nwheel_track_m = -0.2\nbody_yaw_inertia_kgm2 = 0.005\nbody_roll_inertia_kgm2 = 0.01\nwheel_diameter_inertia_kgm2 = 0.001\n";
        let e = Params::from_toml_str(&text, "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("robot.toml") && e.contains("turning.wheel_track_m"),
            "{e}"
        );
        // Absent, the thesis's robot as assumed; present, the file's.
        assert_eq!(
            Params::thesis().turning_geometry(),
            Geometry::thesis_assumed()
        );
        let ok = text.replace("-0.2", "0.3");
        let p = Params::from_toml_str(&ok, "robot.toml").unwrap();
        assert_eq!(p.turning_geometry().wheel_track_m, 0.3);
    }
}
