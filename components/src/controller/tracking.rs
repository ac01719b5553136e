//! Driving (issue 30, step 3a: forward, planar): a commanded speed becomes a reference the
//! balancing law tracks. Pure: no clock, no I/O.
//!
//! A balancing robot cannot simply be given a wheel speed: to accelerate it must first lean
//! the way it goes, and the lean it can take, the torque it has left for balancing at speed
//! (the motors' back-EMF eats it) and the jerk its body can follow bound what it may be asked.
//! So the command goes through a [`RateShaper`] (speed, acceleration and jerk limits, the
//! acceleration also limited by the lean it needs), and the shaped motion becomes a full
//! state reference: the wheel angle (the integral of the speed: a robot told to stop holds
//! the spot where its reference stopped), the wheel rate, and the lean and torque that carry
//! that acceleration at that speed on the linearised robot with its motors ([`Feedforward`]).
//! A state-feedback law then acts on the error, τ = τ_ref − K·(x − x_ref) ([`TrackingLaw`]);
//! with a zero command the reference is the origin and the law is the balancing law itself.

use crate::plan::DriveLimits;
use twip_model::ModelError;
use twip_model::dynamics::PlantModel;
use twip_model::linear::LinearModel;
use twip_model::params::Params;

/// A jerk- and acceleration-limited follower of a commanded rate (a speed, or later a yaw
/// rate): it reaches the command without overshoot, its acceleration ramping at the jerk
/// limit and easing off as the command comes near (a = √(2·j·|e|) at most).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateShaper {
    pub max_rate: f64,
    pub max_accel: f64,
    pub max_jerk: f64,
    /// The shaped rate, its derivative and its integral.
    pub rate: f64,
    pub accel: f64,
    pub position: f64,
}

impl RateShaper {
    pub fn new(max_rate: f64, max_accel: f64, max_jerk: f64) -> Self {
        RateShaper {
            max_rate,
            max_accel,
            max_jerk,
            rate: 0.0,
            accel: 0.0,
            position: 0.0,
        }
    }

    /// One period dt towards `command` (clamped to ± the top rate; a non-finite command is
    /// a stop).
    pub fn step(&mut self, command: f64, dt: f64) {
        let target = if command.is_finite() {
            command.clamp(-self.max_rate, self.max_rate)
        } else {
            0.0
        };
        let j = self.max_jerk;
        // The rate still to go once the acceleration is ramped down to zero at the jerk limit.
        let coast = self.accel * self.accel.abs() / (2.0 * j);
        let error = target - self.rate - coast;
        let wanted = error.signum() * self.max_accel.min((2.0 * j * error.abs()).sqrt());
        let step = (wanted - self.accel).clamp(-j * dt, j * dt);
        let accel = self.accel + step;
        let rate = self.rate + 0.5 * (self.accel + accel) * dt;
        self.position += 0.5 * (self.rate + rate) * dt;
        self.rate = rate;
        self.accel = accel;
        // Arrived: within one period's jerk of the target, at rest in acceleration.
        if (target - self.rate).abs() <= j * dt * dt && self.accel.abs() <= j * dt {
            self.rate = target;
            self.accel = 0.0;
        }
    }

    /// Back to rest at the origin (a fall: the envelope re-arms with a fresh reference).
    pub fn reset(&mut self) {
        self.rate = 0.0;
        self.accel = 0.0;
        self.position = 0.0;
    }
}

/// The robot's motion from its flat output, on the linear model with its motors. Adding the
/// wheel's and the body's equations cancels the motor torque and every loss between them:
/// (H1 + H3)·θ1'' + (H2 + H3)·θ2'' = a·θ2. With κ1 = (H1 + H3)/a and κ2 = (H2 + H3)/a, any
/// smooth y(t) is followed by θ2 = κ1·y'' and θ1 = y − κ2·y'': the lean is the
/// acceleration's, and under a forward jerk the wheels first roll back (−κ2·y''' in θ1'),
/// which is what tips the body forward. A reference built this way is one the robot can
/// follow; a lean asked for without that roll-back is not, and the law saturates trying.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedforward {
    /// κ1 = (H1 + H3)/a: lean per wheel acceleration, rad per rad/s².
    pub lean_per_accel: f64,
    /// κ2 = (H2 + H3)/a, s².
    pub wheel_shift: f64,
    /// H1, kg·m², for the torque.
    pub h1: f64,
    /// The losses between wheel and body: the bearing and the motors' back-EMF, N·m·s/rad.
    pub damping: f64,
}

impl Feedforward {
    pub fn new(params: &Params) -> Result<Self, ModelError> {
        let m = PlantModel::with_motors(params);
        if !(m.a.is_finite() && m.a > 0.0) {
            return Err(ModelError::Numerical(
                "the robot's model gives no lean for an acceleration (is the body's weight zero?)"
                    .into(),
            ));
        }
        // A[1][1] = −(H2 + H3)/D·c: the damping c read back from the linearisation, so it is
        // the one the model states.
        let lin = LinearModel::upright(&m);
        let d = m.h1 * m.h2 - m.h3 * m.h3;
        let damping = -lin.a[(1, 1)] * d / (m.h2 + m.h3);
        Ok(Feedforward {
            lean_per_accel: (m.h1 + m.h3) / m.a,
            wheel_shift: (m.h2 + m.h3) / m.a,
            h1: m.h1,
            damping,
        })
    }

    /// The state and torque for the flat output y at its rate, acceleration and jerk (rad,
    /// rad/s, rad/s², rad/s³); the snap's terms are left to the feedback.
    pub fn reference(&self, y: f64, rate: f64, accel: f64, jerk: f64) -> Reference {
        let state = [
            y - self.wheel_shift * accel,
            rate - self.wheel_shift * jerk,
            self.lean_per_accel * accel,
            self.lean_per_accel * jerk,
        ];
        Reference {
            state,
            // The wheel's equation, H1·θ1'' + H3·θ2'' = τ + c·(θ2' − θ1'), with θ1'' ≈ y''
            // and θ2'' ≈ 0.
            torque_nm: self.h1 * accel - self.damping * (state[3] - state[1]),
        }
    }
}

/// A critically damped low-pass 1/(T·s + 1)² on the shaped motion's position, rate,
/// acceleration and jerk alike, so they stay one motion. The shaper's jerk steps (at the
/// start, and where the acceleration turns) would step the reference's wheel rate and lean
/// rate (−κ2·y''', κ1·y''') and kick the feedback past the torque limit; filtered, the jerk
/// is continuous. The filter's weights are positive, so no limit is exceeded and nothing
/// overshoots; it delays the motion by 2·T.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothing {
    pub time_constant_s: f64,
    stages: [[f64; 2]; 4],
}

impl Smoothing {
    /// T = 50 ms: a tenth of the lean's ramp at the default limits.
    pub const TIME_CONSTANT_S: f64 = 0.05;

    pub fn new(time_constant_s: f64) -> Self {
        Smoothing {
            time_constant_s,
            stages: [[0.0; 2]; 4],
        }
    }

    pub fn step(&mut self, input: [f64; 4], dt: f64) -> [f64; 4] {
        // Exact for an input held over the period.
        let g = 1.0 - (-dt / self.time_constant_s).exp();
        std::array::from_fn(|i| {
            let s = &mut self.stages[i];
            s[0] += g * (input[i] - s[0]);
            s[1] += g * (s[0] - s[1]);
            s[1]
        })
    }

    pub fn reset(&mut self) {
        self.stages = [[0.0; 2]; 4];
    }

    /// At rest at these values (the output is `values` until the input moves).
    pub fn hold(&mut self, values: [f64; 4]) {
        self.stages = values.map(|v| [v, v]);
    }
}

/// Why a law cannot drive.
#[derive(Debug, Clone, PartialEq)]
pub enum DriveError {
    /// The law has no gain on the wheel angle: it balances but drifts, and cannot hold the
    /// spot a stop asks for.
    NoPositionGain,
    /// A limit is not a positive finite number: which one.
    BadLimit(&'static str),
    Model(ModelError),
}

impl std::fmt::Display for DriveError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DriveError::NoPositionGain => write!(
                f,
                "this law has no gain on the wheel angle θ1 (a balance-only state): it cannot \
                 hold the spot a stop asks for, so it cannot drive; use a law on the full state"
            ),
            DriveError::BadLimit(name) => {
                write!(
                    f,
                    "[controller.drive] {name} must be a positive finite number"
                )
            }
            DriveError::Model(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for DriveError {}

/// The full-state reference of one period and the torque that carries it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Reference {
    /// [θ1, θ1', θ2, θ2'] the robot should be at.
    pub state: [f64; 4],
    pub torque_nm: f64,
}

/// A state-feedback balancing law that drives: τ = τ_ref − K·(x − x_ref).
#[derive(Debug, Clone)]
pub struct TrackingLaw {
    k: [f64; 4],
    /// Whether the reference has started from the robot's state: at the first command,
    /// after a fall, and in a controller that takes over, it starts where the robot is (at
    /// its speed), not at the origin it would otherwise drive back to.
    started: bool,
    feedforward: Feedforward,
    wheel_radius_m: f64,
    shaper: RateShaper,
    smoothing: Smoothing,
    reference: Reference,
}

impl TrackingLaw {
    /// The state feedback with gains `k` driving the robot `params` within `limits`, with
    /// a torque limit of `torque_limit_nm` (the envelope's) for the derived top speed.
    pub fn new(
        k: [f64; 4],
        params: &Params,
        limits: &DriveLimits,
        torque_limit_nm: f64,
    ) -> Result<Self, DriveError> {
        if k[0] == 0.0 {
            return Err(DriveError::NoPositionGain);
        }
        let positive = |v: f64, name| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(DriveError::BadLimit(name))
            }
        };
        let accel = positive(limits.max_accel_m_s2, "max_accel_m_s2")?;
        let jerk = positive(limits.max_jerk_m_s3, "max_jerk_m_s3")?;
        let lean = positive(limits.max_lean_rad, "max_lean_rad")?;
        let lean_rate = positive(limits.max_lean_rate_rad_s, "max_lean_rate_rad_s")?;
        let r = params.body.wheel_radius_m;
        let feedforward = Feedforward::new(params).map_err(DriveError::Model)?;
        // The acceleration whose steady lean is the limit (at rest: the speed's own lean,
        // from the bearing and back-EMF losses, is small beside it).
        let lean_per_accel = feedforward.lean_per_accel.abs() / r;
        let accel = accel.min(lean / lean_per_accel);
        let jerk = jerk.min(lean_rate / lean_per_accel);
        let speed = match limits.max_speed_m_s {
            Some(v) => positive(v, "max_speed_m_s")?,
            None => {
                let share = limits.balance_torque_share;
                if !(share.is_finite() && share > 0.0 && share < 1.0) {
                    return Err(DriveError::BadLimit("balance_torque_share (in (0, 1))"));
                }
                let per_rate = feedforward.damping.abs();
                if per_rate > 0.0 {
                    (1.0 - share) * torque_limit_nm / per_rate * r
                } else {
                    f64::INFINITY
                }
            }
        };
        Ok(TrackingLaw {
            k,
            started: false,
            feedforward,
            wheel_radius_m: r,
            shaper: RateShaper::new(speed, accel, jerk),
            smoothing: Smoothing::new(Smoothing::TIME_CONSTANT_S),
            reference: Reference::default(),
        })
    }

    /// The shaper's limits after the lean and the motors had their say.
    pub fn shaper(&self) -> &RateShaper {
        &self.shaper
    }

    /// One line for the log: the limits the robot drives within.
    pub fn describe(&self) -> String {
        let s = &self.shaper;
        format!(
            "drives at most {:.3} m/s, {:.3} m/s², jerk {:.2} m/s³ (the limits of [controller.drive] after the lean, its rate and the motors' back-EMF had their say)",
            s.max_rate, s.max_accel, s.max_jerk
        )
    }

    /// r, m.
    pub fn wheel_radius_m(&self) -> f64 {
        self.wheel_radius_m
    }

    /// The reference of the last period.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// One period dt: the shaped reference towards `speed_m_s`, then the torque for the
    /// state x.
    pub fn torque(&mut self, speed_m_s: f64, dt: f64, x: &[f64; 4]) -> f64 {
        if !self.started {
            self.start_at(x);
        }
        let accel_before = self.shaper.accel;
        self.shaper.step(speed_m_s, dt);
        let s = &self.shaper;
        let jerk = (s.accel - accel_before) / dt;
        let [y, rate, accel, jerk] = self.smoothing.step([s.position, s.rate, s.accel, jerk], dt);
        let r = self.wheel_radius_m;
        self.reference = self
            .feedforward
            .reference(y / r, rate / r, accel / r, jerk / r);
        let e: [f64; 4] = std::array::from_fn(|i| x[i] - self.reference.state[i]);
        self.reference.torque_nm
            - (self.k[0] * e[0] + self.k[1] * e[1] + self.k[2] * e[2] + self.k[3] * e[3])
    }

    /// The reference at rest in acceleration at the robot's place and speed.
    fn start_at(&mut self, x: &[f64; 4]) {
        let r = self.wheel_radius_m;
        let (position, rate) = (x[0] * r, x[1] * r);
        self.shaper.reset();
        self.shaper.position = position;
        self.shaper.rate = if rate.is_finite() {
            rate.clamp(-self.shaper.max_rate, self.shaper.max_rate)
        } else {
            0.0
        };
        self.smoothing.hold([position, self.shaper.rate, 0.0, 0.0]);
        self.started = true;
    }

    /// A fall: the reference starts again where the robot is picked up.
    pub fn reset(&mut self) {
        self.started = false;
        self.shaper.reset();
        self.smoothing.reset();
        self.reference = Reference::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{ControlLaw, StateFeedbackLaw};
    use crate::motor::TorqueToVoltage;
    use crate::plan::{LqrConfig, PlantConfig};
    use crate::plant::PlantSimulator;

    #[test]
    fn the_shaper_keeps_its_limits_and_arrives_without_overshoot() {
        let dt = 1e-3;
        for target in [0.3, -0.05, 2.0] {
            let mut s = RateShaper::new(0.5, 0.4, 1.5);
            let (mut prev_accel, mut max_rate) = (0.0f64, 0.0f64);
            for _ in 0..10_000 {
                s.step(target, dt);
                assert!(s.accel.abs() <= 0.4 + 1e-12, "{}", s.accel);
                // The jerk limit, bar the final snap to rest.
                if s.accel != 0.0 {
                    assert!((s.accel - prev_accel).abs() <= 1.5 * dt + 1e-12);
                }
                prev_accel = s.accel;
                max_rate = max_rate.max(s.rate * target.signum());
            }
            let want = f64::clamp(target, -0.5, 0.5);
            assert_eq!(s.rate, want);
            assert_eq!(s.accel, 0.0);
            assert!(max_rate <= want.abs() + 1e-9, "overshoot to {max_rate}");
        }
        // A non-finite command is a stop.
        let mut s = RateShaper::new(0.5, 0.4, 1.5);
        for _ in 0..3000 {
            s.step(0.3, dt);
        }
        for _ in 0..5000 {
            s.step(f64::NAN, dt);
        }
        assert_eq!((s.rate, s.accel), (0.0, 0.0));
    }

    #[test]
    fn the_reference_is_a_motion_of_the_linear_model() {
        let p = Params::thesis();
        let ff = Feedforward::new(&p).unwrap();
        let lin = LinearModel::upright(&PlantModel::with_motors(&p));
        // The losses between wheel and body: the bearing and both motors' back-EMF.
        assert!((ff.damping - (0.001 + 2.0 * 1.483 * 1.483 / 4.7)).abs() < 1e-12);
        // At a steady acceleration the reference is held exactly: θ1'' = y'', θ2'' = 0.
        let (accel, rate) = (1.3, 2.1);
        let r = ff.reference(0.4, rate, accel, 0.0);
        let x = nalgebra::Vector4::from(r.state);
        let dx = lin.a * x + lin.b * r.torque_nm;
        assert!((dx[1] - accel).abs() < 1e-12 && dx[3].abs() < 1e-12, "{dx}");
        // Forward acceleration leans forward; a forward jerk rolls the wheels back first.
        assert!(r.state[2] > 0.0 && r.torque_nm > 0.0);
        let jerked = ff.reference(0.0, 0.0, 0.0, 5.0);
        assert!(jerked.state[1] < 0.0 && jerked.state[3] > 0.0);
        // Along a motion (y = sin t), the reference's angles and rates agree.
        let at = |t: f64| ff.reference(t.sin(), t.cos(), -t.sin(), -t.cos()).state;
        let h = 1e-6;
        for t in [0.3, 1.1, 2.0] {
            let (a, b) = (at(t - h), at(t + h));
            assert!(((b[0] - a[0]) / (2.0 * h) - at(t)[1]).abs() < 1e-6);
            assert!(((b[2] - a[2]) / (2.0 * h) - at(t)[3]).abs() < 1e-6);
        }
    }

    #[test]
    fn a_balance_only_law_cannot_drive() {
        let p = Params::thesis();
        let cfg = LqrConfig {
            state: crate::plan::FeedbackState::Balance,
            ..Default::default()
        };
        let law = StateFeedbackLaw::lqr(&p, &cfg, 1e-3).unwrap();
        let err = TrackingLaw::new(law.k, &p, &DriveLimits::default(), 2.5).unwrap_err();
        assert_eq!(err, DriveError::NoPositionGain);
        let law = StateFeedbackLaw::lqr(&p, &LqrConfig::default(), 1e-3).unwrap();
        let bad = DriveLimits {
            max_jerk_m_s3: -1.0,
            ..Default::default()
        };
        let err = TrackingLaw::new(law.k, &p, &bad, 2.5).unwrap_err();
        assert!(err.to_string().contains("max_jerk_m_s3"), "{err}");
    }

    /// The thesis robot on the nonlinear simulator with its motors' back-EMF, the launch
    /// file's LQR tracking on the true state: told to drive, then to stop.
    fn drive(command: impl Fn(f64) -> f64, seconds: f64, feedforward: bool) -> Trace {
        let p = Params::thesis();
        let dt = 1e-3;
        let law = StateFeedbackLaw::lqr(&p, &LqrConfig::default(), dt).unwrap();
        let mut balance = law.clone();
        let mut tracking = TrackingLaw::new(law.k, &p, &DriveLimits::default(), 2.5).unwrap();
        if !feedforward {
            // Only the wheel angle and rate to track: the law finds its own lean.
            tracking.feedforward = Feedforward {
                lean_per_accel: 0.0,
                wheel_shift: 0.0,
                h1: 0.0,
                damping: 0.0,
            };
        }
        let convert = TorqueToVoltage::new(&p, 2.5);
        let standing = PlantConfig {
            initial_state: [0.0; 4],
            ..Default::default()
        };
        let mut plant = PlantSimulator::new(&p, &standing, dt);
        let mut trace = Trace::default();
        let r = p.body.wheel_radius_m;
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            let x: [f64; 4] = (*plant.state()).into();
            let tau = tracking.torque(command(t), dt, &x);
            // With no command the tracking law is the balancing law.
            if command(t) == 0.0 && tracking.shaper.rate == 0.0 && tracking.shaper.position == 0.0 {
                assert_eq!(tau, balance.torque(t, &x));
            }
            let (v, clamped, _) = convert.convert(tau);
            trace.clamped += clamped as usize;
            plant.step([v, v]);
            let x = plant.state();
            trace.max_lean = trace.max_lean.max(x[2].abs());
            trace.max_reference_lean = trace
                .max_reference_lean
                .max(tracking.reference.state[2].abs());
            trace.max_torque = trace.max_torque.max(tau.abs());
            trace
                .position_error
                .push(x[0] * r - tracking.shaper.position);
            trace.speed.push(x[1] * r);
            trace.position.push(x[0] * r);
        }
        trace.top_speed = tracking.shaper.max_rate;
        trace
    }

    #[derive(Default)]
    struct Trace {
        max_lean: f64,
        max_reference_lean: f64,
        max_torque: f64,
        clamped: usize,
        top_speed: f64,
        position_error: Vec<f64>,
        speed: Vec<f64>,
        position: Vec<f64>,
    }

    #[test]
    fn the_robot_drives_where_told_and_holds_its_spot_when_stopped() {
        let cruise = 0.06;
        // 8 s forward, then stop, 8 s standing.
        let go = |t: f64| if t < 8.0 { cruise } else { 0.0 };
        let trace = drive(go, 16.0, true);
        // The derived top speed: back-EMF (0.94 N·m·s/rad) may take half the 2.5 N·m.
        assert!(
            (trace.top_speed - 0.5 * 2.5 / 0.936 * 0.061).abs() < 0.002,
            "{}",
            trace.top_speed
        );
        // Cruising (from 4 s, past the ramp) at the commanded speed.
        let cruising = &trace.speed[4000..8000];
        let mean = cruising.iter().sum::<f64>() / cruising.len() as f64;
        assert!((mean - cruise).abs() < 0.002, "mean speed {mean}");
        // The reference never leans past the limit, the robot not far past it (it follows
        // within a few mrad), and the torque never saturates.
        assert!(trace.max_reference_lean <= 0.05 + 1e-12);
        assert!(trace.max_lean < 0.055, "lean {}", trace.max_lean);
        assert_eq!(trace.clamped, 0, "max torque {}", trace.max_torque);
        // Stopped: standing where its reference stopped (about 8 s × 6 cm/s), within 5 mm,
        // and still there at the end.
        let end = *trace.position.last().unwrap();
        assert!(end > 0.4 && end < 0.5, "travelled {end} m");
        for e in &trace.position_error[12_000..] {
            assert!(e.abs() < 0.005, "position error {e}");
        }
        assert!(trace.speed[15_000..].iter().all(|v| v.abs() < 0.005));
    }

    #[test]
    fn the_feedforward_is_what_keeps_the_robot_on_its_reference() {
        let go = |t: f64| if t < 8.0 { 0.06 } else { 0.0 };
        let worst = |t: &Trace| {
            t.position_error[..8000]
                .iter()
                .fold(0.0f64, |m, e| m.max(e.abs()))
        };
        let with = worst(&drive(go, 8.0, true));
        let without = worst(&drive(go, 8.0, false));
        // Without the lean and the back-EMF's torque the robot trails its reference.
        assert!(with < 0.3 * without, "with {with} m, without {without} m");
    }
}
