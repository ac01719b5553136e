//! Turning (issue 30): a commanded yaw rate becomes a heading the wheels' torque difference
//! tracks. Pure: no clock, no I/O.
//!
//! About upright the heading is its own first-order system (every coupling to the tilt and
//! the forward motion carries sinθ2 or ψ', [`twip_model::turning::YawLinear`]): with the
//! motors driven by torque through their resistance, Iψ·ψ'' = k·Δτ − k²·c·ψ', where Δτ is the
//! right wheel's torque less the left's, k = track / (2·radius) and c the losses between
//! wheel and body (bearing and back-EMF, the forward [`Feedforward`]'s damping). So the
//! command is shaped as the forward speed is ([`RateShaper`]), and the torque difference is
//! the shaped motion's own (Iψ·ψ''_ref + k²·c·ψ'_ref)/k plus a critically damped PD on the
//! heading's error: the robot turns by the reference, and holds its heading when told to go
//! straight (a weaker motor, a larger wheel).

use super::{Feedforward, RateShaper};
use crate::plan::DriveLimits;
use twip_model::dynamics::PlantModel;
use twip_model::params::Params;
use twip_model::turning::TurningModel;

/// The heading loop of a robot that drives.
#[derive(Debug, Clone)]
pub struct YawTracking {
    shaper: RateShaper,
    /// Iψ upright, kg·m².
    inertia: f64,
    /// k = track / (2·radius).
    k: f64,
    /// k²·c: the yaw's damping, N·m·s/rad.
    damping: f64,
    /// Gains on the heading's error and its rate's, N·m per rad and per rad/s of Δτ.
    k_yaw: f64,
    k_rate: f64,
    started: bool,
    /// The reference of the last period: ψ, ψ'.
    pub reference: [f64; 2],
}

impl YawTracking {
    /// The heading loop of `params`'s robot within `limits`; `torque_limit_nm` (the pair's)
    /// for the derived top yaw rate. Errors name the field.
    pub fn new(
        params: &Params,
        limits: &DriveLimits,
        torque_limit_nm: f64,
    ) -> Result<Self, String> {
        let model = TurningModel::new(
            params,
            &params.turning_geometry(),
            PlantModel::with_motors(params),
        )?;
        let c = Feedforward::new(params).map_err(|e| e.to_string())?.damping;
        let positive = |v: f64, name: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(format!(
                    "[controller.drive] {name} must be a positive finite number, got {v}"
                ))
            }
        };
        let accel = positive(limits.max_yaw_accel_rad_s2, "max_yaw_accel_rad_s2")?;
        let jerk = positive(limits.max_yaw_jerk_rad_s3, "max_yaw_jerk_rad_s3")?;
        let w = positive(limits.yaw_bandwidth_rad_s, "yaw_bandwidth_rad_s")?;
        let (k, inertia) = (model.k, model.yaw_inertia_upright);
        let damping = k * k * c;
        let rate = match limits.max_yaw_rate_rad_s {
            Some(v) => positive(v, "max_yaw_rate_rad_s")?,
            None => {
                let share = limits.yaw_torque_share;
                if !(share.is_finite() && share > 0.0 && share < 1.0) {
                    return Err("[controller.drive] yaw_torque_share must be in (0, 1)".into());
                }
                // Steady turning: Δτ = k·c·ψ'.
                if damping > 0.0 {
                    share * torque_limit_nm / (k * c)
                } else {
                    f64::INFINITY
                }
            }
        };
        // Iψ·s² + (k²c + k·Kr)·s + k·Kψ = (s + ω)²·Iψ; the motors' own damping counts
        // towards it, so the rate gain is never negative.
        let k_yaw = inertia * w * w / k;
        let k_rate = ((2.0 * w * inertia - damping) / k).max(0.0);
        Ok(YawTracking {
            shaper: RateShaper::new(rate, accel, jerk),
            inertia,
            k,
            damping,
            k_yaw,
            k_rate,
            started: false,
            reference: [0.0; 2],
        })
    }

    pub fn shaper(&self) -> &RateShaper {
        &self.shaper
    }

    /// One line for the log.
    pub fn describe(&self) -> String {
        let s = &self.shaper;
        format!(
            "turns at most {:.3} rad/s, {:.2} rad/s², jerk {:.1} rad/s³; heading gains {:.3} N·m/rad, {:.3} N·m·s/rad",
            s.max_rate, s.max_accel, s.max_jerk, self.k_yaw, self.k_rate
        )
    }

    /// One period dt towards `yaw_rate_rad_s` from the heading `yaw` and its rate: the
    /// torque difference Δτ, N·m (right less left). A heading not measured (NaN: a faulty
    /// encoder before any good reading) gives 0 and the reference waits.
    pub fn torque(&mut self, yaw_rate_rad_s: f64, dt: f64, yaw: f64, rate: f64) -> f64 {
        if !(yaw.is_finite() && rate.is_finite()) {
            return 0.0;
        }
        if !self.started {
            self.shaper.reset();
            self.shaper.position = yaw;
            self.shaper.rate = rate.clamp(-self.shaper.max_rate, self.shaper.max_rate);
            self.started = true;
        }
        self.shaper.step(yaw_rate_rad_s, dt);
        let s = &self.shaper;
        self.reference = [s.position, s.rate];
        let feedforward = (self.inertia * s.accel + self.damping * s.rate) / self.k;
        feedforward + self.k_yaw * (s.position - yaw) + self.k_rate * (s.rate - rate)
    }

    /// A fall: the reference starts again from the robot's heading when it is picked up.
    pub fn reset(&mut self) {
        self.started = false;
        self.shaper.reset();
        self.reference = [0.0; 2];
    }
}

/// A heading error this large with the torque difference pushing it back starts a watch.
pub const RUNAWAY_ERROR_RAD: f64 = 0.2;
/// The robot turning this far against the push it is given is a heading loop of the wrong
/// sign.
pub const RUNAWAY_TURN_RAD: f64 = 0.2;
/// A push counts from this share of the torque limit on.
pub const RUNAWAY_MIN_PUSH: f64 = 0.05;

/// The heading loop's sign check. A torque difference that pushes the heading towards its
/// reference turns a robot that way within a few hundredths of a second (the yaw's inertia
/// is small against the wheels' torque); a robot that keeps turning the other way, far, has
/// its left and right crossed (the motors' leads or the encoders' channels): its heading loop
/// is positive feedback and spins it up. Only a hand twisting the robot could do the same.
#[derive(Debug, Clone, Default)]
pub struct RunawayWatch {
    /// The heading when the present push began, and the push's sign.
    push: Option<(f64, f64)>,
}

impl RunawayWatch {
    /// One cycle of the heading loop: `error` = reference − heading, rad; the torque
    /// difference applied, N·m; the least that counts as a push, N·m; the heading, rad.
    /// True when the robot has turned [`RUNAWAY_TURN_RAD`] against one push.
    pub fn update(&mut self, error: f64, yaw_torque_nm: f64, min_push_nm: f64, yaw: f64) -> bool {
        let pushing = error.abs() >= RUNAWAY_ERROR_RAD
            && yaw_torque_nm.abs() >= min_push_nm
            && error * yaw_torque_nm > 0.0
            && yaw.is_finite();
        if !pushing {
            self.push = None;
            return false;
        }
        let sign = yaw_torque_nm.signum();
        match self.push {
            Some((start, s)) if s == sign => (yaw - start) * sign <= -RUNAWAY_TURN_RAD,
            _ => {
                self.push = Some((yaw, sign));
                false
            }
        }
    }
}

/// The torque difference a wheel pair can take beside `torque_nm` within the pair's
/// `limit_nm` (each wheel at most half of it): balancing comes first.
pub fn yield_to_balance(yaw_torque_nm: f64, torque_nm: f64, limit_nm: f64) -> f64 {
    let room = (limit_nm - torque_nm.abs()).max(0.0);
    if yaw_torque_nm.is_finite() {
        yaw_torque_nm.clamp(-room, room)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::turning::{Inputs3, State3};

    /// The thesis's robot turning on the turning model, upright and held still forward
    /// (the heading alone), torques per wheel as the motor output gives them.
    #[test]
    fn the_heading_follows_the_shaped_command_and_holds_when_told_to_stop() {
        let p = Params::thesis();
        let limits = DriveLimits::default();
        let mut yaw = YawTracking::new(&p, &limits, 2.5).unwrap();
        // A quarter of 2.5 N·m against k·c = 1.64 × 0.937 N·m·s/rad.
        let k = 0.2 / (2.0 * 0.061);
        let want = 0.25 * 2.5 / (k * (0.001 + 2.0 * 1.483 * 1.483 / 4.7));
        assert!(
            (yaw.shaper().max_rate - want).abs() < 1e-9,
            "{}",
            yaw.shaper().max_rate
        );
        let model =
            TurningModel::new(&p, &p.turning_geometry(), PlantModel::with_motors(&p)).unwrap();
        let m = model.planar.motor.unwrap();
        let per_nm = m.resistance / m.kt;
        let dt = 1e-3;
        let mut x = State3::zeros();
        let (mut worst_lag, mut max_torque) = (0.0f64, 0.0f64);
        for i in 0..8000 {
            let t = i as f64 * dt;
            let command = if t < 4.0 { 0.3 } else { 0.0 };
            let d = yaw.torque(command, dt, x[4], x[5]);
            let d = yield_to_balance(d, 0.0, 2.5);
            max_torque = max_torque.max(d.abs());
            // Each wheel's half of ±Δτ/2 as a voltage.
            let u = Inputs3 {
                voltage_v: [-0.5 * d * per_nm, 0.5 * d * per_nm],
                ..Default::default()
            };
            x = model.rk4_step(&x, &u, dt);
            if t > 1.0 {
                worst_lag = worst_lag.max((x[4] - yaw.reference[0]).abs());
            }
        }
        // On its reference within a few mrad all along, then at rest where it stopped.
        assert!(worst_lag < 0.01, "heading error {worst_lag} rad");
        assert!(x[5].abs() < 1e-3 && (x[4] - yaw.reference[0]).abs() < 1e-3);
        let turned = yaw.reference[0];
        assert!(turned > 0.3 * 3.5 && turned < 0.3 * 4.0, "{turned}");
        assert!(max_torque < 2.5, "{max_torque}");
    }

    /// On the turning model: the same loop with its left and right crossed spins the robot
    /// up and the watch names it within half a turn; wired right, the same commands never
    /// fire it (their heading errors stay far under its 0.2 rad).
    #[test]
    fn a_heading_loop_of_the_wrong_sign_is_caught() {
        let p = Params::thesis();
        let model =
            TurningModel::new(&p, &p.turning_geometry(), PlantModel::with_motors(&p)).unwrap();
        let m = model.planar.motor.unwrap();
        let per_nm = m.resistance / m.kt;
        let dt = 0.01;
        let run = |crossed: bool, command: f64| {
            let mut yaw = YawTracking::new(&p, &DriveLimits::default(), 2.5).unwrap();
            let mut watch = RunawayWatch::default();
            let mut x = State3::zeros();
            x[5] = 1e-3;
            for i in 0..1000 {
                let d = yield_to_balance(yaw.torque(command, dt, x[4], x[5]), 0.0, 2.5);
                let e = yaw.reference[0] - x[4];
                if watch.update(e, d, RUNAWAY_MIN_PUSH * 2.5, x[4]) {
                    return Some((i as f64 * dt, x[4]));
                }
                let half = 0.5 * d * per_nm;
                let v = if crossed {
                    [half, -half]
                } else {
                    [-half, half]
                };
                let u = Inputs3 {
                    voltage_v: v,
                    ..Default::default()
                };
                x = model.rk4_step(&x, &u, dt);
            }
            None
        };
        for command in [0.0, 0.3, -0.3] {
            assert_eq!(run(false, command), None, "wired right, {command} rad/s");
            let (at, heading) = run(true, command).expect("crossed: caught");
            assert!(
                at < 1.5 && heading.abs() < 0.6,
                "{command}: {at} s, {heading} rad"
            );
        }
        // A robot twisted back by a hand is the only other way: turned against the push.
        let mut w = RunawayWatch::default();
        assert!(!w.update(0.3, 0.5, 0.1, 0.0));
        assert!(!w.update(0.35, 0.5, 0.1, -0.1));
        assert!(w.update(0.45, 0.5, 0.1, -0.2));
        // A push that changes sign starts again; none below the push threshold counts.
        assert!(!w.update(-0.45, -0.5, 0.1, -0.2));
        assert!(!w.update(0.5, 0.05, 0.1, -0.9));
    }

    #[test]
    fn balancing_comes_first_and_nonsense_is_no_turn() {
        assert_eq!(yield_to_balance(1.0, 2.0, 2.5), 0.5);
        assert!((yield_to_balance(-1.0, -2.4, 2.5) + 0.1).abs() < 1e-12);
        assert_eq!(yield_to_balance(1.0, 3.0, 2.5), 0.0);
        assert_eq!(yield_to_balance(f64::NAN, 0.0, 2.5), 0.0);
        let p = Params::thesis();
        let bad = DriveLimits {
            yaw_bandwidth_rad_s: 0.0,
            ..Default::default()
        };
        let e = YawTracking::new(&p, &bad, 2.5).unwrap_err();
        assert!(e.contains("yaw_bandwidth_rad_s"), "{e}");
        let mut yaw = YawTracking::new(&p, &DriveLimits::default(), 2.5).unwrap();
        assert_eq!(yaw.torque(0.3, 1e-3, f64::NAN, 0.0), 0.0);
    }
}
