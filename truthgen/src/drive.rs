//! An independent drive for the drive diagnosis's self-check: one axis (a wheel spinning
//! free with the robot on its back, a test bench, a linear axis) written without the
//! diagnosis's model, and differing from it where a real drive could:
//! - **Integrator**: RK4 at 10 substeps per sample, the command held over each sample (the
//!   diagnosis: one semi-implicit step per sample).
//! - **Friction**: smooth, Fv·v + Fc·tanh(v/v₀) with v₀ = 0.1 mm/s (or mrad/s), plus a static
//!   (Stribeck) part when asked for (the diagnosis: a Karnopp-like stick–slip).
//! - **Delay**: of the held command, to the substep (0.1 ms; the diagnosis interpolates
//!   between samples).
//! - **Lag and deadzone**: the lag a state of the integration.
//! - **Controller**: a PD position loop on a measured, quantised encoder, tracking random
//!   trapezoidal moves (speeds and dwell times drawn), plus a random telegraph dither on the
//!   command: closed-loop data, as the EMPS benchmark is.
//!
//! Pure library code: a drive, its effects and a seed in, a drive log out.

use twip_model::drive::DriveParams;
use twip_model::drivelog::DriveLog;
use twip_model::rng::Rng;

/// The generated drive's effects, in the diagnosis's units (force or torque, V, s, scales).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveTruth {
    pub viscous: f64,
    pub coulomb: f64,
    /// Breakaway over Coulomb level (1: none), falling to it within 10 v₀.
    pub static_ratio: f64,
    /// Constant force the drive must overcome (the inverse-dynamics convention).
    pub offset: f64,
    pub deadzone: f64,
    pub delay: f64,
    pub lag: f64,
    /// Actual over the parameter file's gain and inertia.
    pub gain_scale: f64,
    pub inertia_scale: f64,
}

impl Default for DriveTruth {
    fn default() -> Self {
        DriveTruth {
            viscous: 0.0,
            coulomb: 0.0,
            static_ratio: 1.0,
            offset: 0.0,
            deadzone: 0.0,
            delay: 0.0,
            lag: 0.0,
            gain_scale: 1.0,
            inertia_scale: 1.0,
        }
    }
}

/// How the log is made: its length, the seed of the moves and the dither, and the
/// encoder's resolution (in the position's unit).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveRun {
    pub duration_s: f64,
    pub seed: u64,
    pub encoder_resolution: f64,
    /// Travel of the moves (position units) and their speeds (lowest, highest).
    pub travel: f64,
    pub speeds: (f64, f64),
}

impl Default for DriveRun {
    /// A 20 s log of a linear axis moving over 0.2 m at 0.04–0.15 m/s, a 1 µm encoder.
    fn default() -> Self {
        DriveRun {
            duration_s: 20.0,
            seed: 1,
            encoder_resolution: 1e-6,
            travel: 0.2,
            speeds: (0.04, 0.15),
        }
    }
}

/// The dry friction's shape over the Coulomb level at velocity `v` over v₀: the static part
/// (`static_ratio` at rest, falling to 1 within 10 v₀) times the regularised sign.
fn dry_shape(static_ratio: f64, v_over_v0: f64) -> f64 {
    (1.0 + (static_ratio - 1.0) * (-(v_over_v0 / 10.0).powi(2)).exp()) * v_over_v0.tanh()
}

/// The force an axis at rest must beat to move, over the Coulomb level, less one: the peak
/// of the smooth friction curve (its breakaway; `static_ratio` − 1 only in the limit of a
/// sharp sign). For the diagnosis's step from breakaway to sliding friction, this is the
/// excess it should find.
pub fn breakaway_excess(static_ratio: f64) -> f64 {
    (0..=4000)
        .map(|k| dry_shape(static_ratio, k as f64 * 0.01))
        .fold(1.0, f64::max)
        - 1.0
}

const SUBSTEPS: usize = 10;
const DT: f64 = 1e-3;

/// Generates a drive log of `p` with the effects `t`.
pub fn generate_drive(p: &DriveParams, t: &DriveTruth, r: &DriveRun) -> DriveLog {
    let mut rng = Rng::new(r.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0xd71e);
    let m = p.inertia * t.inertia_scale;
    let g = p.gain * t.gain_scale;
    // The dry friction's regularisation: 0.1 mm/s on the default 0.2 m travel. A softer one
    // lets the axis creep at standstill under any force below the friction (1 mm/s under
    // 90 % of it at 1 mm/s), which no real dry contact does: its pre-sliding travel is
    // microns, not millimetres.
    let v0 = 1e-4 * r.travel / 0.2;
    // The PD loop, tuned on the parameter file (as a builder would): natural frequency
    // 8 rad/s, damping ratio 0.5 without friction.
    let wn = 8.0;
    let kp = p.inertia * wn * wn / p.gain.abs() * p.gain.signum();
    let kd = p.inertia * 2.0 * 0.5 * wn / p.gain.abs() * p.gain.signum();
    let n = (r.duration_s / DT).round() as usize;
    let mut log = DriveLog {
        delimiter: ',',
        ..Default::default()
    };
    let mut reference = vec![];
    // Moves: from the current set-point to a random place, at a random speed, then a dwell.
    let (mut target, mut set, mut speed, mut dwell) = (0.0f64, 0.0f64, 0.0f64, 0.5f64);
    let (mut dither, mut dither_left) = (0.0f64, 0);
    let (mut q, mut v, mut lagged) = (0.0f64, 0.0f64, 0.0f64);
    let delay_steps = t.delay / (DT / SUBSTEPS as f64);
    let mut history: Vec<f64> = vec![];
    let (mut q_prev, mut v_est) = (0.0f64, 0.0f64);
    for k in 0..n {
        let time = k as f64 * DT;
        if (set - target).abs() < 1e-12 {
            dwell -= DT;
            if dwell <= 0.0 {
                target = r.travel * rng.uniform();
                speed = r.speeds.0 + (r.speeds.1 - r.speeds.0) * rng.uniform();
                dwell = 0.2 + 0.8 * rng.uniform();
            }
        } else {
            let step = speed * DT;
            set += (target - set).clamp(-step, step);
        }
        if dither_left == 0 {
            dither = if rng.uniform() < 0.5 { -0.3 } else { 0.3 } * (1.0 + rng.uniform());
            dither_left = 20 + (rng.uniform() * 60.0) as usize;
        }
        dither_left -= 1;
        let measured = (q / r.encoder_resolution).round() * r.encoder_resolution;
        // A filtered encoder derivative (5 ms).
        v_est += (1.0 - (-DT / 0.005f64).exp()) * ((measured - q_prev) / DT - v_est);
        q_prev = measured;
        // The controller's output is logged; the amplifier clips it (below).
        let u = kp * (set - measured) - kd * v_est + dither;
        log.t.push(time);
        log.voltage.push(u);
        log.position.push(measured);
        reference.push(set);
        for _ in 0..SUBSTEPS {
            history.push(u);
            // The command that reaches the amplifier now: held, exactly delayed.
            let back = delay_steps.round() as usize;
            let held = if history.len() > back {
                history[history.len() - 1 - back]
            } else {
                history[0]
            };
            let mut applied = held.signum() * (held.abs() - t.deadzone).max(0.0);
            if let Some(s) = p.saturation_v {
                applied = applied.clamp(-s, s);
            }
            let h = DT / SUBSTEPS as f64;
            let deriv = |v: f64, lagged: f64| -> (f64, f64) {
                let input = if t.lag > 0.0 { lagged } else { applied };
                let dry = t.coulomb * dry_shape(t.static_ratio, v / v0);
                let a = (g * input - t.viscous * v - dry - t.offset) / m;
                let dl = if t.lag > 0.0 {
                    (applied - lagged) / t.lag
                } else {
                    0.0
                };
                (a, dl)
            };
            let (a1, l1) = deriv(v, lagged);
            let (a2, l2) = deriv(v + 0.5 * h * a1, lagged + 0.5 * h * l1);
            let (a3, l3) = deriv(v + 0.5 * h * a2, lagged + 0.5 * h * l2);
            let (a4, l4) = deriv(v + h * a3, lagged + h * l3);
            let q1 = v;
            let q2 = v + 0.5 * h * a1;
            let q3 = v + 0.5 * h * a2;
            let q4 = v + h * a3;
            q += h / 6.0 * (q1 + 2.0 * q2 + 2.0 * q3 + q4);
            v += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            lagged += h / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
        }
    }
    log.reference = Some(reference);
    log
}
