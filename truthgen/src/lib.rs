//! An independent truth generator for the diagnosis's self-check.
//!
//! The diagnosis was built against the project's simulator (`twip simulate`); logs of that
//! simulator prove little about data it was not built with. This crate writes the same robot
//! (the parameter file's bodies, motors and sensors) a second time, sharing none of the
//! simulator's code, and differing from it wherever a real robot could:
//! - **Integrator**: adaptive Dormand–Prince 5(4) with error control, the command held over
//!   each control period and split where a delayed command switches (the simulator: fixed-step
//!   RK4).
//! - **Motor**: each motor's current is a state (armature inductance, L/R = 0.1 ms); torque
//!   is Kt·i and back-EMF is a voltage Ke·ω (the simulator: a damping term).
//! - **Friction**: Stribeck: breakaway at 1.3 × the Coulomb level, falling to it within
//!   0.05 rad/s, regularised at 2 mrad/s (the simulator: Karnopp stick–slip).
//! - **Gear play**: the contact pushes only (no pull: its damping acts only while the faces
//!   press), the rotor a state of its own.
//! - **Delay**: an exact transport delay of the held command (the diagnosis interpolates).
//! - **Sensors**: voltages with noise through a 16-bit ADC, converted back as the thesis's
//!   software does; a ×4 quadrature encoder.
//! - **Controller and estimator**: its own: a discrete LQR designed here on its own
//!   linearisation, a complementary filter (0.3 s) and a filtered encoder derivative.
//! - **Excitation**: set-point motion (the robot drives back and forth) plus a random
//!   telegraph dither on the torque (the simulator: a PRBS).
//! - **Disturbances**: pushes on the body at random times, durations and sizes, as every
//!   real log has.
//!
//! Pure library code: parameters and a seed in, a run log out.

pub mod drive;

use nalgebra::{Matrix4, SMatrix, Vector4};
use std::f64::consts::PI;
use twip_model::Params;
use twip_model::runlog::{LogRow, RunLog};

/// The generated robot's unmodelled effects, in the generator's own forms. Sizes use the
/// diagnosis library's units so that the self-check can compare them.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The motors' back-EMF as its damping at the wheel, count·Kt·Ke/R, N·m·s/rad (realised
    /// as the voltage Ke·ω in each motor's circuit). 0: none.
    pub back_emf: f64,
    /// Viscous friction on the wheel-to-body rotation, N·m·s/rad.
    pub viscous: f64,
    /// Dry friction's Coulomb (sliding) level at the start of the run, N·m; it breaks away at
    /// 1.3 × this (Stribeck).
    pub coulomb: f64,
    /// Its change per second of the run (a gearbox warming: < 0), never below 0; the level
    /// is held over each control period.
    pub coulomb_drift_per_s: f64,
    /// H-bridge deadzone half-width, V.
    pub deadzone: f64,
    /// Transport delay of the motor command, s.
    pub delay: f64,
    /// First-order lag of the applied voltage, s.
    pub lag: f64,
    pub gear: Option<Gear>,
    /// Gyro offset, rad/s.
    pub gyro_bias: f64,
    /// The centre of mass sits this far forward of the IMU's upright, rad.
    pub tilt_offset: f64,
    /// Actual over assumed supply voltage at the start of the run.
    pub voltage_gain: f64,
    /// Its change per second of the run (a battery that sags: < 0), applied to each command
    /// at the time it was sent.
    pub voltage_gain_drift_per_s: f64,
    /// Outside the diagnosis's library: a torque ripple amplitude·sin(2π·(θ1 − θ2)/period),
    /// (N·m, rad).
    pub cogging: Option<(f64, f64)>,
    /// The real body's mass and centre-of-mass distance over the parameter file's (a wrong
    /// nominal parameter, not an effect).
    pub body_mass_scale: f64,
    pub com_distance_scale: f64,
    /// The accelerometer's real mount height, m (None: the parameter file's).
    pub accel_height_m: Option<f64>,
    /// The gyro's real sensitivity over the parameter file's.
    pub gyro_scale: f64,
}

impl Default for Truth {
    fn default() -> Self {
        Truth {
            back_emf: 0.0,
            viscous: 0.0,
            coulomb: 0.0,
            coulomb_drift_per_s: 0.0,
            deadzone: 0.0,
            delay: 0.0,
            lag: 0.0,
            gear: None,
            gyro_bias: 0.0,
            tilt_offset: 0.0,
            voltage_gain: 1.0,
            voltage_gain_drift_per_s: 0.0,
            cogging: None,
            body_mass_scale: 1.0,
            com_distance_scale: 1.0,
            accel_height_m: None,
            gyro_scale: 1.0,
        }
    }
}

/// A gear gap between the motors' rotor and the wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gear {
    /// Total play, rad.
    pub width: f64,
    /// Reflected rotor inertia of both motors at the wheel, kg·m² (part of the parameter
    /// file's inertias, which lump it).
    pub rotor_inertia: f64,
    /// Contact stiffness, N·m/rad, and damping while the faces press, N·m·s/rad.
    pub stiffness: f64,
    pub damping: f64,
}

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub duration_s: f64,
    /// Seeds the noise, the excitation and the pushes.
    pub seed: u64,
    /// Pushes on the body at random times (mean spacing [`PUSH_MEAN_SPACING_S`]).
    pub pushes: bool,
}

/// Mean time between pushes, s.
pub const PUSH_MEAN_SPACING_S: f64 = 7.0;

/// A push: a horizontal force on the body's centre of mass, a half sine in time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    pub at_s: f64,
    pub duration_s: f64,
    /// Peak force, N (positive: forward).
    pub peak_force_n: f64,
    /// Peak torque about the axle, force × centre-of-mass distance, N·m.
    pub peak_body_torque_nm: f64,
}

/// A generated log and the pushes in it.
#[derive(Debug, Clone)]
pub struct Generated {
    pub log: RunLog,
    pub pushes: Vec<Push>,
    /// Every cycle's raw readings and true state (for checking state estimators).
    pub raw: Vec<RawSample>,
}

/// One cycle as the sensors read it (before any conversion) and as it truly was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawSample {
    pub t: f64,
    /// Accelerometer x, y and gyro, V (noise and ADC included).
    pub accel_x_v: f64,
    pub accel_y_v: f64,
    pub gyro_v: f64,
    /// The ×4 quadrature encoder's count of θ1 − θ2: [`ENCODER_COUNTS_PER_PULSE`] per
    /// pulse of the parameter file.
    pub encoder_counts: i64,
    /// The torque the controller commanded in the previous cycle, N·m.
    pub previous_torque_nm: f64,
    /// True [θ1, θ1', θ2, θ2'] at t.
    pub state: [f64; 4],
}

/// Counts per encoder pulse: the generator decodes quadrature ×4.
pub const ENCODER_COUNTS_PER_PULSE: u32 = 4;

/// Control period, s.
pub const DT: f64 = 1e-3;
/// Armature time constant L/R of the motors, s.
const ELECTRICAL_TIME_CONSTANT_S: f64 = 1e-4;
/// Stribeck: breakaway over Coulomb level, and the speed over which it falls, rad/s.
const STATIC_OVER_COULOMB: f64 = 1.3;
const STRIBECK_SPEED: f64 = 0.05;
/// Below this relative speed dry friction is regularised (tanh), rad/s.
const FRICTION_SMOOTHING: f64 = 0.002;
/// The estimator's complementary-filter time constant, s, and the encoder derivative's
/// low-pass, s.
const TILT_FILTER_S: f64 = 0.3;
const SPEED_FILTER_S: f64 = 0.015;

/// SplitMix64 and Box–Muller: the generator's own random numbers.
struct Random(u64);

impl Random {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }
    fn sign(&mut self) -> f64 {
        if self.uniform() < 0.5 { -1.0 } else { 1.0 }
    }
}

/// The robot's physics with the truth's effects: state
/// [θ1, θ1', θ2, θ2', ψ, ψ', i, v] with ψ the rotor's angle relative to the body (with a gear
/// gap only), i the motors' current and v the lagged voltage (with a lag only).
struct Robot {
    h1: f64,
    h2: f64,
    h3: f64,
    /// m2·g·L.
    gravity_torque: f64,
    radius: f64,
    com: f64,
    bearing: f64,
    motors: f64,
    kt: f64,
    ke: f64,
    resistance: f64,
    inductance: f64,
    truth: Truth,
}

const N: usize = 8;
type State = [f64; N];

impl Robot {
    fn new(p: &Params, truth: &Truth) -> Self {
        let b = &p.body;
        let (m1, m2) = (b.wheel_mass_kg, b.body_mass_kg * truth.body_mass_scale);
        let l = b.com_distance_m * truth.com_distance_scale;
        let r = b.wheel_radius_m;
        // The body's inertia about its centre of mass scales with its mass (same shape).
        let i2 = b.body_inertia_kgm2 * truth.body_mass_scale;
        let motors = p.motor.count as f64;
        let kt = p.motor.torque_constant_nm_a;
        let resistance = p.motor.resistance_ohm;
        Robot {
            // Lagrange with θ1 the wheel's angle and θ2 the body's tilt: the wheels roll
            // (x = r·θ1), the centre of mass sits at x + L·sin θ2.
            h1: (m1 + m2) * r * r + b.wheel_inertia_kgm2,
            h2: m2 * l * l + i2,
            h3: m2 * r * l,
            gravity_torque: m2 * b.gravity_m_s2 * l,
            radius: r,
            com: l,
            bearing: b.bearing_damping_nms,
            motors,
            kt,
            // Per motor: the lumped damping count·Kt·Ke/R gives Ke.
            ke: truth.back_emf * resistance / (motors * kt),
            resistance,
            inductance: ELECTRICAL_TIME_CONSTANT_S * resistance,
            truth: truth.clone(),
        }
    }

    fn friction(&self, w: f64) -> f64 {
        let t = &self.truth;
        let mut f = (self.bearing + t.viscous) * w;
        if t.coulomb > 0.0 {
            let level = t.coulomb
                + (STATIC_OVER_COULOMB - 1.0) * t.coulomb * (-(w / STRIBECK_SPEED).powi(2)).exp();
            f += level * (w / FRICTION_SMOOTHING).tanh();
        }
        f
    }

    /// dx/dt for the applied (delayed, shaped) voltage `u` and push force `push`, and the
    /// bodies' accelerations (θ1'', θ2'').
    fn derivatives(&self, x: &State, u: f64, push: f64) -> (State, (f64, f64)) {
        let t = &self.truth;
        let v_motor = if t.lag > 0.0 { x[7] } else { u };
        let w = x[1] - x[3];
        let (j, rotor_speed) = match t.gear {
            Some(g) => (g.rotor_inertia, x[5]),
            None => (0.0, w),
        };
        let current = x[6];
        let motor_torque = self.motors * self.kt * current;
        // Through the gear's contact, if there is a gap: it pushes, never pulls.
        let contact = match t.gear {
            Some(g) => {
                let gap = x[4] - (x[0] - x[2]);
                let rate = x[5] - w;
                let half = 0.5 * g.width;
                if gap > half {
                    (g.stiffness * (gap - half) + g.damping * rate).max(0.0)
                } else if gap < -half {
                    (g.stiffness * (gap + half) + g.damping * rate).min(0.0)
                } else {
                    0.0
                }
            }
            None => motor_torque,
        };
        let cogging = match t.cogging {
            Some((a, period)) => a * (2.0 * PI * (x[0] - x[2]) / period).sin(),
            None => 0.0,
        };
        let wheel = contact + cogging - self.friction(w);
        let (s, c) = (x[2] + t.tilt_offset).sin_cos();
        // The bodies' mass matrix without the rotor (which the parameter file lumps in).
        let (m11, m22, m12) = (self.h1 - j, self.h2 - j, self.h3 * c + j);
        let r1 = wheel + self.h3 * s * x[3] * x[3] + push * self.radius;
        let r2 = -wheel + self.gravity_torque * s + push * self.com * c;
        let det = m11 * m22 - m12 * m12;
        let a1 = (m22 * r1 - m12 * r2) / det;
        let a2 = (m11 * r2 - m12 * r1) / det;
        let rotor_acc = if j > 0.0 {
            (motor_torque - contact) / j
        } else {
            0.0
        };
        let di = (v_motor - self.resistance * current - self.ke * rotor_speed) / self.inductance;
        let dv = if t.lag > 0.0 { (u - x[7]) / t.lag } else { 0.0 };
        ([x[1], a1, x[3], a2, x[5], rotor_acc, di, dv], (a1, a2))
    }
}

/// The plant over [t, t + dt) under `(earlier, newer)` applied commands: a delay of whole
/// periods applies the newer one throughout; with a fraction `frac` of a period the earlier
/// one holds until t + (1 − frac)·dt.
fn step_plant(
    robot: &Robot,
    x: &mut State,
    h: &mut f64,
    (earlier, newer): (f64, f64),
    frac: f64,
    push_at: &dyn Fn(f64) -> f64,
    t: f64,
) {
    if frac > 1e-12 {
        let switch = t + (1.0 - frac) * DT;
        integrate(robot, x, earlier, push_at, t, switch, h);
        integrate(robot, x, newer, push_at, switch, t + DT, h);
    } else {
        integrate(robot, x, newer, push_at, t, t + DT, h);
    }
}

/// Dormand–Prince 5(4) with step control from `t0` to `t1`, the input held; `h` is the step
/// to try first (updated).
fn integrate(
    robot: &Robot,
    x: &mut State,
    u: f64,
    push: &dyn Fn(f64) -> f64,
    t0: f64,
    t1: f64,
    h: &mut f64,
) {
    const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
    const A: [[f64; 6]; 7] = [
        [0.0; 6],
        [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ];
    const B5: [f64; 7] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ];
    const B4: [f64; 7] = [
        5179.0 / 57600.0,
        0.0,
        7571.0 / 16695.0,
        393.0 / 640.0,
        -92097.0 / 339200.0,
        187.0 / 2100.0,
        1.0 / 40.0,
    ];
    // Absolute tolerance per state: angles and rates to 1e-9, the current to 1e-7 A.
    const ATOL: State = [1e-9, 1e-8, 1e-9, 1e-8, 1e-9, 1e-8, 1e-7, 1e-7];
    const RTOL: f64 = 1e-7;
    let mut t = t0;
    while t < t1 - 1e-15 {
        let step = h.min(t1 - t).max(1e-9);
        let mut k = [[0.0; N]; 7];
        for s in 0..7 {
            let mut xs = *x;
            for (i, xi) in xs.iter_mut().enumerate() {
                for (m, km) in k.iter().enumerate().take(s) {
                    *xi += step * A[s][m] * km[i];
                }
            }
            k[s] = robot.derivatives(&xs, u, push(t + C[s] * step)).0;
        }
        let mut x5 = *x;
        let mut err: f64 = 0.0;
        for i in 0..N {
            let (mut d5, mut d4) = (0.0, 0.0);
            for s in 0..7 {
                d5 += B5[s] * k[s][i];
                d4 += B4[s] * k[s][i];
            }
            x5[i] += step * d5;
            let scale = ATOL[i] + RTOL * x[i].abs().max(x5[i].abs());
            err = err.max((step * (d5 - d4) / scale).abs());
        }
        if err <= 1.0 || step <= 1e-9 {
            *x = x5;
            t += step;
        }
        // The usual controller: safety 0.9, fifth root, growth within [0.2, 5].
        let factor = if err > 0.0 {
            (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
        } else {
            5.0
        };
        *h = (step * factor).min(5e-4);
    }
}

/// The controller's gains, u = −K·x on [θ1, θ1', θ2, θ2'] (torque, N·m): a discrete LQR on
/// the parameter file's model linearised at upright, designed here (Riccati iteration).
fn lqr_gains(p: &Params) -> Vector4<f64> {
    let b = &p.body;
    let r = b.wheel_radius_m;
    let (m1, m2, l) = (b.wheel_mass_kg, b.body_mass_kg, b.com_distance_m);
    let h1 = (m1 + m2) * r * r + b.wheel_inertia_kgm2;
    let h2 = m2 * l * l + b.body_inertia_kgm2;
    let h3 = m2 * r * l;
    let g = m2 * b.gravity_m_s2 * l;
    let det = h1 * h2 - h3 * h3;
    // q'' = M⁻¹·([τ; −τ + g·θ2]) at upright.
    let inv = [[h2 / det, -h3 / det], [-h3 / det, h1 / det]];
    let mut a = SMatrix::<f64, 5, 5>::zeros();
    a[(0, 1)] = 1.0;
    a[(2, 3)] = 1.0;
    for (row, m) in [(1, inv[0]), (3, inv[1])] {
        a[(row, 2)] = m[1] * g;
        a[(row, 4)] = m[0] - m[1];
    }
    // Zero-order hold: exp([[A, B], [0, 0]]·dt).
    let e = (a * DT).exp();
    let ad: Matrix4<f64> = e.fixed_view::<4, 4>(0, 0).into_owned();
    let bd: Vector4<f64> = e.fixed_view::<4, 1>(0, 4).into_owned();
    // Weights: a stiff hold on the wheel's speed, so that the robot still follows its set
    // point with the motors' back-EMF (up to 1.5 N·m·s/rad) which the design leaves out.
    let q = Matrix4::from_diagonal(&Vector4::new(2.5, 20.0, 1000.0, 30.0));
    let rr = 1.0;
    let mut pm = q;
    for _ in 0..20_000 {
        let pb = pm * bd;
        let gain = (bd.transpose() * pm * ad) / (rr + (bd.transpose() * pb)[0]);
        let next = q + ad.transpose() * pm * ad - ad.transpose() * pb * gain;
        let done = (next - pm).abs().max() < 1e-10 * pm.abs().max();
        pm = next;
        if done {
            break;
        }
    }
    let k = (bd.transpose() * pm * ad) / (rr + (bd.transpose() * pm * bd)[0]);
    k.transpose()
}

/// The command `v` sent at step `sent_at` as the motor gets it: through the deadzone and
/// the supply's gain at the time it was sent.
fn applied(truth: &Truth, v: f64, sent_at: usize) -> f64 {
    let shaped = if v.abs() <= truth.deadzone {
        0.0
    } else {
        v - truth.deadzone * v.signum()
    };
    let gain = if truth.voltage_gain_drift_per_s == 0.0 {
        truth.voltage_gain
    } else {
        (truth.voltage_gain + truth.voltage_gain_drift_per_s * sent_at as f64 * DT).max(0.0)
    };
    gain * shaped
}

/// Generates a closed-loop log of the robot with `truth`'s effects.
pub fn generate(p: &Params, truth: &Truth, run: &Run) -> Generated {
    let mut robot = Robot::new(p, truth);
    let mut rng = Random(run.seed ^ 0x7457_6970_7472_7574);
    let mut noise = Random(run.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x006e_6f69_7365);
    let s = &p.sensors;
    let k = lqr_gains(p);
    let drive = p.motor.count as f64 * p.motor.torque_constant_nm_a / p.motor.resistance_ohm;
    let supply = p.motor.supply_voltage_v;
    let steps = (run.duration_s / DT).round() as usize;

    // Pushes, drawn up front.
    let pushes = if run.pushes {
        draw_pushes(&mut rng, run.duration_s, robot.com)
    } else {
        vec![]
    };
    let push_at = |t: f64| -> f64 {
        pushes
            .iter()
            .filter(|q| t >= q.at_s && t < q.at_s + q.duration_s)
            .map(|q| q.peak_force_n * (PI * (t - q.at_s) / q.duration_s).sin())
            .sum()
    };

    let mut x: State = [0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut h = 1e-4;
    // Commands sent, for the transport delay.
    let mut sent: Vec<f64> = Vec::with_capacity(steps);
    let delay_steps = truth.delay / DT;
    let (whole, frac) = (delay_steps.floor() as usize, delay_steps.fract());

    // Estimator and set point.
    let alpha = TILT_FILTER_S / (TILT_FILTER_S + DT);
    let beta = DT / (SPEED_FILTER_S + DT);
    let mut tilt_est = f64::NAN;
    let (mut wheel_prev, mut wheel_speed) = (f64::NAN, 0.0);
    let mut exc = Excitation {
        next_move: rng.between(1.0, 3.0),
        ..Default::default()
    };
    let sensors = Sensors {
        s,
        truth,
        gravity: p.body.gravity_m_s2,
        height: truth.accel_height_m.unwrap_or(s.accel_mount_height_m),
        counts_per_rad: 4.0 * s.encoder_pulses_per_rev as f64 / (2.0 * PI),
    };

    let mut rows = Vec::with_capacity(steps);
    let mut raw = Vec::with_capacity(steps);
    let mut previous_torque = 0.0;
    for step in 0..steps {
        let t = step as f64 * DT;
        if truth.coulomb_drift_per_s != 0.0 {
            robot.truth.coulomb = (truth.coulomb + truth.coulomb_drift_per_s * t).max(0.0);
        }
        // Sensors at t: the accelerations from the state (the current is a state, so the
        // torque, and with it the acceleration, is continuous).
        let u_now = match sent.len().checked_sub(whole + 1) {
            Some(i) => applied(truth, sent[i], i),
            None => 0.0,
        };
        let (_, (a1, a2)) = robot.derivatives(&x, u_now, push_at(t));
        let Measured {
            vx,
            vy,
            gyro_v,
            tilt,
            tilt_rate,
            count,
            encoder,
        } = sensors.measure(&x, robot.radius, (a1, a2), &mut noise);

        // Estimator.
        tilt_est = if tilt_est.is_nan() {
            tilt
        } else {
            alpha * (tilt_est + tilt_rate * DT) + (1.0 - alpha) * tilt
        };
        let wheel = encoder + tilt_est;
        if !wheel_prev.is_nan() {
            wheel_speed += beta * ((wheel - wheel_prev) / DT - wheel_speed);
        }
        wheel_prev = wheel;

        exc.advance(t, &mut rng);
        let xs = Vector4::new(
            wheel - exc.ref_pos,
            wheel_speed - exc.ref_speed,
            tilt_est,
            tilt_rate,
        );
        let torque = (exc.dither - k.dot(&xs)).clamp(-supply * drive, supply * drive);
        let command = (torque / drive).clamp(-supply, supply);
        sent.push(command);
        raw.push(RawSample {
            t,
            accel_x_v: vx,
            accel_y_v: vy,
            gyro_v,
            encoder_counts: count as i64,
            previous_torque_nm: previous_torque,
            state: [x[0], x[1], x[2], x[3]],
        });
        previous_torque = torque;
        rows.push(LogRow {
            t,
            voltage: command,
            tilt,
            tilt_rate,
            encoder_angle: encoder,
            torque_cmd: Some(torque),
            battery_voltage: None,
        });

        // The plant over [t, t + dt): the applied command is the one sent `delay` earlier,
        // switching at t + (1 − frac)·dt when the delay is not whole periods.
        let applied = |back: usize| match sent.len().checked_sub(back + 1) {
            Some(i) => applied(truth, sent[i], i),
            None => 0.0,
        };
        let commands = (applied(whole + 1), applied(whole));
        step_plant(&robot, &mut x, &mut h, commands, frac, &push_at, t);
        if !x.iter().all(|v| v.is_finite()) || x[2].abs() > 1.2 {
            break;
        }
    }
    Generated {
        log: RunLog {
            rows,
            dropped: vec![],
            has_torque_cmd: true,
            has_battery_voltage: false,
            ..Default::default()
        },
        pushes,
        raw,
    }
}

/// Pushes at random times (one every PUSH_MEAN_SPACING_S on average, none in the first
/// 1.5 s or the last 0.5 s), each a half-sine force of random sign, size and length.
fn draw_pushes(rng: &mut Random, duration_s: f64, com: f64) -> Vec<Push> {
    let mut pushes = vec![];
    let mut t = 1.5 + rng.between(0.0, PUSH_MEAN_SPACING_S);
    while t < duration_s - 0.5 {
        let force = rng.sign() * rng.between(1.5, 5.0);
        pushes.push(Push {
            at_s: t,
            duration_s: rng.between(0.05, 0.3),
            peak_force_n: force,
            peak_body_torque_nm: force * com,
        });
        t += 0.5 - PUSH_MEAN_SPACING_S * rng.uniform().max(1e-12).ln();
    }
    pushes
}

/// The generator's excitation: a set point that drives to a random speed and back (ramped
/// at 4 rad/s²), and a dither torque that is a random telegraph signal.
#[derive(Default)]
struct Excitation {
    ref_pos: f64,
    ref_speed: f64,
    target: f64,
    next_move: f64,
    dither: f64,
    next_switch: f64,
}

impl Excitation {
    fn advance(&mut self, t: f64, rng: &mut Random) {
        if t >= self.next_move {
            self.target = if self.target == 0.0 {
                rng.sign() * rng.between(0.5, 2.0)
            } else {
                0.0
            };
            self.next_move = t + rng.between(1.0, 3.5);
        }
        self.ref_speed += (self.target - self.ref_speed).clamp(-4.0 * DT, 4.0 * DT);
        self.ref_pos += self.ref_speed * DT;
        // A new dither level at each switch.
        if t >= self.next_switch {
            self.dither = rng.sign() * rng.between(0.4, 1.0);
            self.next_switch = t + (0.005 - 0.035 * rng.uniform().max(1e-12).ln()).min(0.2);
        }
    }
}

/// The sensors of the generator: accelerometer and gyro through their datasheet's
/// sensitivities, noise and ADC steps, the encoder's counts.
struct Sensors<'a> {
    s: &'a twip_model::params::SensorParams,
    truth: &'a Truth,
    gravity: f64,
    height: f64,
    counts_per_rad: f64,
}

/// One sample of the sensors, and what the generator's estimator reads from it.
struct Measured {
    vx: f64,
    vy: f64,
    gyro_v: f64,
    tilt: f64,
    tilt_rate: f64,
    count: f64,
    encoder: f64,
}

impl Sensors<'_> {
    fn quantise(&self, v: f64) -> f64 {
        if self.s.adc_resolution_v > 0.0 {
            (v / self.s.adc_resolution_v).round() * self.s.adc_resolution_v
        } else {
            v
        }
    }

    /// The sensors at state `x` with the wheel's and the body's accelerations `(a1, a2)`
    /// (the current is a state, so the torque, and with it the acceleration, is continuous).
    fn measure(
        &self,
        x: &State,
        radius: f64,
        (a1, a2): (f64, f64),
        noise: &mut Random,
    ) -> Measured {
        let (s, truth, height, g) = (self.s, self.truth, self.height, self.gravity);
        let (sn, cs) = x[2].sin_cos();
        let ax = radius * a1 + height * (cs * a2 - sn * x[3] * x[3]);
        let az = height * (-sn * a2 - cs * x[3] * x[3]) + g;
        let (fx, fy) = ((-ax * cs + az * sn) / g, (ax * sn + az * cs) / g);
        let sens = s.accel_sensitivity_v_g;
        let vx = self.quantise(s.accel_x_neutral_v + sens * fx + s.accel_noise_v * noise.normal());
        let vy = self
            .quantise(s.accel_y_at_rest_v - sens + sens * fy + s.accel_noise_v * noise.normal());
        let tilt =
            ((vx - s.accel_x_neutral_v) / sens).atan2((vy - s.accel_y_at_rest_v + sens) / sens);
        let gyro_v = self.quantise(
            s.gyro_neutral_v
                - s.gyro_sensitivity_v_rad_s * (truth.gyro_scale * x[3] + truth.gyro_bias)
                + s.gyro_noise_v * noise.normal(),
        );
        let tilt_rate = -(gyro_v - s.gyro_neutral_v) / s.gyro_sensitivity_v_rad_s;
        let count = ((x[0] - x[2]) * self.counts_per_rad).floor();
        Measured {
            vx,
            vy,
            gyro_v,
            tilt,
            tilt_rate,
            count,
            encoder: count / self.counts_per_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seconds: f64, pushes: bool) -> Run {
        Run {
            duration_s: seconds,
            seed: 1,
            pushes,
        }
    }

    #[test]
    fn it_balances_through_pushes_and_set_point_motion() {
        let p = Params::thesis();
        let g = generate(&p, &Truth::default(), &run(30.0, true));
        assert_eq!(g.log.rows.len(), 30_000, "fell over");
        assert!(!g.pushes.is_empty());
        let max_tilt = g.log.rows.iter().map(|r| r.tilt.abs()).fold(0.0, f64::max);
        assert!(max_tilt < 0.5, "{max_tilt}");
        // It drives: the wheel turns by more than a revolution somewhere.
        let (lo, hi) = g.log.rows.iter().fold((0.0f64, 0.0f64), |(a, b), r| {
            (a.min(r.encoder_angle), b.max(r.encoder_angle))
        });
        assert!(hi - lo > 2.0 * PI, "{lo} … {hi}");
    }

    #[test]
    fn the_integrator_conserves_energy_of_the_free_pendulum() {
        // Wheels free, no losses, no input: the robot falls over its own energy balance.
        let p = Params::thesis();
        let mut q = p.clone();
        q.body.bearing_damping_nms = 0.0;
        let robot = Robot::new(&q, &Truth::default());
        let energy = |x: &State| {
            let (s, c) = x[2].sin_cos();
            let _ = s;
            0.5 * robot.h1 * x[1] * x[1]
                + robot.h3 * c * x[1] * x[3]
                + 0.5 * robot.h2 * x[3] * x[3]
                + robot.gravity_torque * c
        };
        let mut x: State = [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
        let e0 = energy(&x);
        let mut h = 1e-4;
        for k in 0..600 {
            let t = k as f64 * DT;
            integrate(&robot, &mut x, 0.0, &|_| 0.0, t, t + DT, &mut h);
        }
        assert!(x[2] > 0.5, "it falls: {}", x[2]);
        assert!(
            (energy(&x) - e0).abs() < 1e-7 * e0.abs(),
            "{} vs {e0}",
            energy(&x)
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_log_and_another_seed_another() {
        let p = Params::thesis();
        let a = generate(&p, &Truth::default(), &run(2.0, true)).log;
        let b = generate(&p, &Truth::default(), &run(2.0, true)).log;
        assert_eq!(a, b);
        let c = generate(
            &p,
            &Truth::default(),
            &Run {
                seed: 2,
                ..run(2.0, true)
            },
        )
        .log;
        assert_ne!(a.rows[1500], c.rows[1500]);
    }
}
