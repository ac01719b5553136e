//! Sim-to-real gap diagnosis of a run log: how big the nominal model's gap is, where it lies,
//! which unmodelled effect causes it, and how far it shrinks once that effect is added —
//! judged on held-out parts of the log. Pure library code: a log and parameters in, a report
//! out.
//!
//! Method.
//! - Gap: the nominal model's k-step-ahead prediction error (multiple shooting, horizon
//!   [`Options::horizon_s`]) as NRMSE per signal — RMS error over the signal's standard
//!   deviation — and their mean as the total.
//! - Split by time: alternating blocks of [`Options::block_s`]; even blocks identify, odd blocks
//!   are held out. Every window lies inside one block.
//! - Candidates: each effect of the library is fitted alone (bounded, physical parameter; grid
//!   then golden-section search on the identification windows), on top of the effects
//!   accepted so far. The fit's cost weights each signal by its noise (the one-step error)
//!   and projects out the part of each window's error that a better initial state would
//!   remove ([`predict::InitProjection`]): without it, the noise of the re-initialised states
//!   of an unstable model biases every fit towards extra damping, lag and delay; ranked by how much of the held-out gap it removes; the best is accepted
//!   if its held-out gain is significant (paired across held-out blocks, 99 %), then the
//!   remaining candidates are tried again, until none is.
//! - Back-EMF and viscous friction are the same regressor (damping on θ1' − θ2'); they are
//!   told apart by physical bounds: see [`BACK_EMF_RANGE`].
//! - Backlash is a gear gap with its own rotor state and a compliant contact whose stiffness
//!   and damping ratio are fitted with the width; an observer estimates the rotor's place in
//!   the gap at each window start: see [`gear`].

pub mod gear;
pub mod predict;

use predict::{
    EffectParams, ErrorSums, Nominal, Prepared, predict_window, predict_windows, window_starts,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use twip_model::Params;
use twip_model::runlog::RunLog;

/// 1σ of the initial-state estimates [θ1, θ1', θ2, θ2'] (rad, rad/s): the prior of the
/// initial-state correction in the fit's cost.
pub const X0_STD: [f64; 4] = [0.003, 0.05, 0.003, 0.01];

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

/// A gap is unexplained when the corrected held-out NRMSE exceeds the noise floor by more
/// than this share of it; or by more than [`UNEXPLAINED_EXCESS_STRUCTURED`] with residuals
/// that are not noise.
pub const UNEXPLAINED_EXCESS: f64 = 0.2;
pub const UNEXPLAINED_EXCESS_STRUCTURED: f64 = 0.05;

#[derive(Debug, Clone)]
pub struct Options {
    /// Prediction horizon, s.
    pub horizon_s: f64,
    /// Length of the alternating identification / held-out blocks, s.
    pub block_s: f64,
    /// Window starts every this many samples while fitting.
    pub stride: usize,
    /// Stop after accepting this many effects.
    pub max_effects: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            horizon_s: 0.25,
            block_s: 1.0,
            stride: 50,
            max_effects: 3,
        }
    }
}

/// One candidate of the library: a named effect with one bounded physical parameter (its
/// size: what selection and the self-check judge), and the parameters of its form that are
/// fitted along with it (`shape`: the gear contact of backlash).
#[derive(Clone, Copy)]
pub struct Candidate {
    pub name: &'static str,
    pub parameter: &'static str,
    pub unit: &'static str,
    pub lo: f64,
    pub hi: f64,
    set: fn(&mut EffectParams, f64),
    get: fn(&EffectParams) -> f64,
    pub shape: &'static [Shape],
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
    set: fn(&mut EffectParams, f64),
    get: fn(&EffectParams) -> f64,
}

/// The gear contact of the backlash candidate (see [`gear`]).
/// Its damping ratio first: the bounces after an impact change with it so much that its
/// valley is narrow (±15 %) and nearly the same at any stiffness.
const GEAR_SHAPE: [Shape; 2] = [
    Shape {
        parameter: "damping_ratio",
        unit: "",
        lo: gear::DAMPING_RATIO_RANGE[0],
        hi: gear::DAMPING_RATIO_RANGE[1],
        log: true,
        grid: 12,
        set: |e, v| e.backlash_damping_ratio = v,
        get: |e| e.backlash_damping_ratio,
    },
    Shape {
        parameter: "stiffness",
        unit: "N·m/rad",
        lo: gear::STIFFNESS_RANGE[0],
        hi: gear::STIFFNESS_RANGE[1],
        log: true,
        grid: 8,
        set: |e, v| e.backlash_stiffness = v,
        get: |e| e.backlash_stiffness,
    },
];

impl Candidate {
    /// The value sits on a bound of the physical range (within 0.1 % of the span).
    pub fn at_bound(&self, x: f64) -> bool {
        let span = self.hi - self.lo;
        (x - self.lo).abs() < 1e-3 * span || (self.hi - x).abs() < 1e-3 * span
    }
}

/// The candidate effects, with the damping bounds of parameter file `p`. Backlash is left out
/// when its assumed rotor inertia cannot be split off `p`'s mass matrix (a light wheel).
pub fn library(p: &Params) -> Vec<Candidate> {
    let mut lib = library_all(p);
    if predict::BACKLASH_ROTOR_INERTIA >= twip_model::effects::max_rotor_inertia(p) {
        lib.retain(|c| c.name != "backlash");
    }
    lib
}

fn library_all(p: &Params) -> Vec<Candidate> {
    let back_emf = motor_back_emf(p);
    let (bemf_lo, bemf_hi) = (BACK_EMF_RANGE[0] * back_emf, BACK_EMF_RANGE[1] * back_emf);
    vec![
        Candidate {
            name: "back_emf",
            parameter: "damping",
            unit: "N·m·s/rad",
            lo: bemf_lo,
            hi: bemf_hi,
            set: |e, v| e.back_emf = v,
            get: |e| e.back_emf,
            shape: &[],
            drives_rotor: true,
        },
        Candidate {
            name: "viscous_friction",
            parameter: "damping",
            unit: "N·m·s/rad",
            lo: 0.0,
            hi: bemf_lo,
            set: |e, v| e.viscous = v,
            get: |e| e.viscous,
            shape: &[],
            drives_rotor: false,
        },
        Candidate {
            name: "coulomb_friction",
            parameter: "torque",
            unit: "N·m",
            lo: 0.0,
            hi: 1.0,
            set: |e, v| e.coulomb = v,
            get: |e| e.coulomb,
            shape: &[],
            drives_rotor: false,
        },
        Candidate {
            name: "deadzone",
            parameter: "width",
            unit: "V",
            lo: 0.0,
            hi: 3.0,
            set: |e, v| e.deadzone = v,
            get: |e| e.deadzone,
            shape: &[],
            drives_rotor: true,
        },
        Candidate {
            name: "input_delay",
            parameter: "delay",
            unit: "s",
            lo: 0.0,
            hi: 0.05,
            set: |e, v| e.delay = v,
            get: |e| e.delay,
            shape: &[],
            drives_rotor: true,
        },
        Candidate {
            name: "actuator_lag",
            parameter: "time_constant",
            unit: "s",
            lo: 0.0,
            hi: 0.05,
            set: |e, v| e.lag = v,
            get: |e| e.lag,
            shape: &[],
            drives_rotor: true,
        },
        Candidate {
            name: "backlash",
            parameter: "width",
            unit: "rad",
            lo: 0.0,
            hi: 0.1,
            set: |e, v| e.backlash = v,
            get: |e| e.backlash,
            shape: &GEAR_SHAPE,
            drives_rotor: false,
        },
        Candidate {
            name: "gyro_bias",
            parameter: "bias",
            unit: "rad/s",
            lo: -0.2,
            hi: 0.2,
            set: |e, v| e.gyro_bias = v,
            get: |e| e.gyro_bias,
            shape: &[],
            drives_rotor: false,
        },
        Candidate {
            name: "tilt_offset",
            parameter: "angle",
            unit: "rad",
            lo: -0.1,
            hi: 0.1,
            set: |e, v| e.tilt_offset = v,
            get: |e| e.tilt_offset,
            shape: &[],
            drives_rotor: false,
        },
        Candidate {
            name: "voltage_gain",
            parameter: "gain",
            unit: "",
            lo: 0.5,
            hi: 1.5,
            set: |e, v| e.voltage_gain = v,
            get: |e| e.voltage_gain,
            shape: &[],
            drives_rotor: true,
        },
    ]
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Gap {
    pub tilt: f64,
    pub tilt_rate: f64,
    pub encoder_angle: f64,
    pub total: f64,
}

impl Gap {
    fn of(s: &ErrorSums, std: &[f64; 3]) -> Gap {
        let n = s.nrmse(std);
        Gap {
            tilt: n[0],
            tilt_rate: n[1],
            encoder_angle: n[2],
            total: s.total(std),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EffectResult {
    pub name: String,
    pub accepted: bool,
    /// Position in the ranking: accepted effects first, then by held-out gain (1 = best).
    pub rank: usize,
    /// The parameter that sizes the effect (the others, if any, are its form's).
    pub parameter: String,
    pub parameters: BTreeMap<String, f64>,
    pub units: BTreeMap<String, String>,
    pub ci95: BTreeMap<String, [f64; 2]>,
    /// Held-out total NRMSE removed by adding this effect (to those accepted before it).
    pub heldout_gain: f64,
    /// Whether that gain is significant across held-out blocks (99 %).
    pub significant: bool,
    /// The parameter sits on a bound of its physical range: the effect would need a value the
    /// library does not allow (e.g. damping too large for viscous friction).
    pub at_bound: bool,
}

impl EffectResult {
    /// The sizing parameter's name, value, unit and 95 % interval.
    pub fn main(&self) -> (&str, f64, &str, [f64; 2]) {
        let p = self.parameter.as_str();
        (
            p,
            self.parameters.get(p).copied().unwrap_or(f64::NAN),
            self.units.get(p).map(String::as_str).unwrap_or(""),
            self.ci95.get(p).copied().unwrap_or([f64::NAN; 2]),
        )
    }

    /// The form's parameters, "name = value unit, …" (empty without any).
    pub fn shape_text(&self) -> String {
        self.parameters
            .iter()
            .filter(|(k, _)| **k != self.parameter)
            .map(|(k, v)| {
                let unit = self.units.get(k).map(String::as_str).unwrap_or("");
                format!("{k} = {v:.4} {unit}").trim_end().to_string()
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Regime {
    pub regime: String,
    pub windows: usize,
    pub nrmse_total: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Window {
    pub start_s: f64,
    pub end_s: f64,
    pub nrmse_total: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Band {
    pub band_hz: [f64; 2],
    /// Share of the nominal tilt-rate residual's power in this band.
    pub power_share: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub rows_used: usize,
    pub rows_dropped: usize,
    pub dropped: Vec<String>,
    pub dt_s: f64,
    pub horizon_s: f64,
    pub split: String,
    pub gap_before: Gap,
    pub gap_after: Gap,
    /// The same with each held-out window's initial state corrected by least squares on the
    /// window (multiple shooting): the model's own error plus measurement noise, without the
    /// re-initialisation's. The verdict compares this with the noise floor.
    pub gap_before_corrected: Gap,
    pub gap_after_corrected: Gap,
    /// A substantial gap remains that no candidate explains.
    pub unexplained: bool,
    pub unexplained_reason: String,
    /// Noise floor of the NRMSE: each signal's measurement noise (model-free, from second
    /// differences of the log) over its standard deviation, averaged like the total: what a
    /// perfect model with perfect initial states would leave.
    pub noise_floor_total: f64,
    pub effects: Vec<EffectResult>,
    pub accepted: Vec<String>,
    pub regimes: Vec<Regime>,
    pub worst_windows: Vec<Window>,
    pub bands: Vec<Band>,
    /// Residual tests of the final model, and of the nominal model (for comparison: what
    /// the tests see of the gap before).
    pub residuals: ResidualTests,
    pub residuals_nominal: ResidualTests,
    pub notes: Vec<String>,
}

/// Is what remains noise? Residual: the tilt-rate prediction error halfway through the
/// horizon after the window's initial-state correction, one per window, a window every
/// fifth of a horizon. A model that has captured the dynamics leaves measurement noise:
/// uncorrelated from one residual to the next, and with the voltage at the window start.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResidualTests {
    pub samples: usize,
    /// Spacing of the residuals, s.
    pub spacing_s: f64,
    /// Autocorrelation at lags 1…`RESIDUAL_LAGS` spacings.
    pub autocorrelation: Vec<f64>,
    /// Ljung–Box statistic of those lags, and its 99 % quantile (χ² with as many degrees of
    /// freedom as lags).
    pub ljung_box: f64,
    pub ljung_box_99: f64,
    /// Cross-correlation with the voltage at the window start, lags 0…`RESIDUAL_LAGS`, both
    /// prewhitened by the voltage's AR(2) filter.
    pub input_crosscorrelation: Vec<f64>,
    /// n·Σ cross-correlation² (χ² with lags + 1 degrees of freedom if independent) and its
    /// 99 % quantile.
    pub input_statistic: f64,
    pub input_statistic_99: f64,
    /// The Ljung–Box statistic is below its 99 % quantile.
    pub white: bool,
    /// The input statistic is below its 99 % quantile.
    pub independent_of_input: bool,
}

/// Lags of the residual tests (in residual spacings).
const RESIDUAL_LAGS: usize = 10;

/// 99 % quantile of χ² with `k` degrees of freedom (Wilson–Hilferty).
fn chi2_99(k: usize) -> f64 {
    let k = k as f64;
    let z = 2.326_348;
    k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
}

fn residual_tests(
    proj: &predict::InitProjection,
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    h: usize,
) -> ResidualTests {
    let spacing = (h / 5).max(1);
    let starts = window_starts(d, 0, d.len(), spacing, h);
    gear::prefetch(d, m, e, &starts);
    let mut buf = Vec::with_capacity(h);
    let mut r = vec![];
    let mut u = vec![];
    for &i in &starts {
        proj.corrected_residuals(d, m, e, i, &mut buf);
        if let Some(x) = buf.get(h / 2) {
            r.push(x[1]);
            u.push(d.v[i]);
        }
    }
    let n = r.len();
    let norm = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len().max(1) as f64)
            .sqrt()
            .max(1e-300);
        v.iter().map(|x| (x - mean) / sd).collect::<Vec<f64>>()
    };
    let (rn, un) = (norm(&r), norm(&u));
    // The cross-correlation's χ² holds for a white input: both series go through the AR(2)
    // filter that whitens the voltage (Yule–Walker), as in prewhitened transfer-function
    // identification.
    let ac = |v: &[f64], lag: usize| {
        v[lag.min(v.len())..]
            .iter()
            .zip(v)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            / v.len().max(1) as f64
    };
    let (c1, c2) = (ac(&un, 1), ac(&un, 2));
    let den = 1.0 - c1 * c1;
    let (p1, p2) = if den.abs() > 1e-9 {
        ((c1 - c1 * c2) / den, (c2 - c1 * c1) / den)
    } else {
        (0.0, 0.0)
    };
    let whiten = |v: &[f64]| {
        let w: Vec<f64> = (2..v.len())
            .map(|k| v[k] - p1 * v[k - 1] - p2 * v[k - 2])
            .collect();
        norm(&w)
    };
    let (rw, uw) = (whiten(&rn), whiten(&un));
    let corr = |a: &[f64], b: &[f64], lag: usize| {
        if lag >= a.len() {
            return 0.0;
        }
        a[lag..].iter().zip(b).map(|(x, y)| x * y).sum::<f64>() / a.len() as f64
    };
    // The residuals are corrected for each window's initial state, so what remains of a
    // right model is measurement noise, independent from one sample to the next even where
    // windows overlap; a missing effect leaves a smooth error, correlated at short lags.
    let lags: Vec<usize> = (1..=RESIDUAL_LAGS).collect();
    let auto: Vec<f64> = lags.iter().map(|&l| corr(&rn, &rn, l)).collect();
    let cross: Vec<f64> = (0..=RESIDUAL_LAGS).map(|l| corr(&rw, &uw, l)).collect();
    let nf = n.max(1) as f64;
    let ljung_box = nf
        * (nf + 2.0)
        * lags
            .iter()
            .zip(&auto)
            .map(|(&l, c)| c * c / (nf - l as f64).max(1.0))
            .sum::<f64>();
    let input_statistic = nf * cross.iter().map(|c| c * c).sum::<f64>();
    let (lb99, in99) = (chi2_99(lags.len()), chi2_99(cross.len()));
    ResidualTests {
        samples: n,
        spacing_s: spacing as f64 * d.dt,
        white: ljung_box < lb99,
        independent_of_input: input_statistic < in99,
        autocorrelation: auto,
        ljung_box,
        ljung_box_99: lb99,
        input_crosscorrelation: cross,
        input_statistic,
        input_statistic_99: in99,
    }
}

struct Split {
    id: Vec<usize>,
    heldout_blocks: Vec<Vec<usize>>,
    /// Samples per block (the block of window start i is i / block_len).
    block_len: usize,
}

fn split(d: &Prepared, o: &Options, horizon: usize, stride: usize) -> Split {
    let block_len =
        ((o.block_s / d.dt).round() as usize).max(horizon + 2 * predict::INIT_HALF_WIDTH + 1);
    let mut id = vec![];
    let mut held = vec![];
    let mut b = 0;
    let mut from = 0;
    while from < d.len() {
        let to = (from + block_len).min(d.len());
        let starts = window_starts(d, from, to, stride, horizon);
        if b % 2 == 0 {
            id.extend(starts);
        } else if !starts.is_empty() {
            held.push(starts);
        }
        b += 1;
        from = to;
    }
    // Windows beyond these counts add little information (they overlap) and only cost time:
    // keep the fit's cost independent of the log's length.
    Split {
        id: thin(id, MAX_ID_WINDOWS),
        heldout_blocks: held
            .into_iter()
            .map(|b| thin(b, MAX_BLOCK_WINDOWS))
            .collect(),
        block_len,
    }
}

const MAX_ID_WINDOWS: usize = 200;
/// Passes over a candidate's form and size after its first fit, at most.
const SHAPE_PASSES: usize = 4;
/// The relative cost reduction the size must find, with the form's starting values, for the
/// form to be searched.
const SHAPE_GAIN: f64 = 0.05;
const MAX_BLOCK_WINDOWS: usize = 15;

/// Every k-th element so that at most `max` remain.
fn thin(v: Vec<usize>, max: usize) -> Vec<usize> {
    if v.len() <= max {
        return v;
    }
    let step = v.len().div_ceil(max);
    v.into_iter().step_by(step).collect()
}

fn heldout_sums(
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    s: &Split,
    h: usize,
) -> (ErrorSums, Vec<f64>) {
    let mut total = ErrorSums::default();
    let mut per_block = vec![];
    for b in &s.heldout_blocks {
        let sums = predict_windows(d, m, e, b, h);
        per_block.push(sums.total(&d.std));
        total.add(&sums);
    }
    (total, per_block)
}

/// Held-out total NRMSE and its value per held-out block.
type Held = (f64, Vec<f64>);
/// A candidate, the effects with it fitted, and their held-out error.
type Fitted<'a> = (&'a Candidate, EffectParams, Held);

/// Bounded 1-D minimisation: a grid, then golden section around the best grid point.
fn minimise(f: &mut dyn FnMut(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    minimise_with(f, lo, hi, 10, 12)
}

/// [`minimise`] with a grid of `n` intervals and `steps` golden-section steps.
fn minimise_with(
    f: &mut dyn FnMut(f64) -> f64,
    lo: f64,
    hi: f64,
    n: usize,
    steps: usize,
) -> (f64, f64) {
    let grid: Vec<f64> = (0..=n)
        .map(|i| lo + (hi - lo) * i as f64 / n as f64)
        .collect();
    let vals: Vec<f64> = grid.iter().map(|&x| f(x)).collect();
    let best = (0..=n)
        .min_by(|&a, &b| vals[a].total_cmp(&vals[b]))
        .unwrap_or(0);
    let (mut a, mut b) = (grid[best.saturating_sub(1)], grid[(best + 1).min(n)]);
    let g = 0.618_033_988_75;
    let mut c = b - g * (b - a);
    let mut dd = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(dd));
    for _ in 0..steps {
        if fc < fd {
            b = dd;
            dd = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = dd;
            fc = fd;
            dd = a + g * (b - a);
            fd = f(dd);
        }
    }
    let (mut x, mut fx) = if fc < fd { (c, fc) } else { (dd, fd) };
    // One parabolic step through the two inner golden-section points and the bracket's
    // midpoint refines a smooth minimum (kept only if it is lower).
    let mid = 0.5 * (a + b);
    let fm = f(mid);
    let pts = [(c, fc), (mid, fm), (dd, fd)];
    let (x0, f0, x1, f1, x2, f2) = (pts[0].0, pts[0].1, pts[1].0, pts[1].1, pts[2].0, pts[2].1);
    let num = (x1 - x0).powi(2) * (f1 - f2) - (x1 - x2).powi(2) * (f1 - f0);
    let den = (x1 - x0) * (f1 - f2) - (x1 - x2) * (f1 - f0);
    if fm < fx {
        (x, fx) = (mid, fm);
    }
    if den.abs() > 1e-300 {
        let xp = (x1 - 0.5 * num / den).clamp(a, b);
        let fp = f(xp);
        if fp < fx {
            (x, fx) = (xp, fp);
        }
    }
    if vals[best] < fx {
        (grid[best], vals[best])
    } else {
        (x, fx)
    }
}

/// The shortest log the diagnosis accepts, s: three identification and three held-out blocks.
pub fn min_log_s(o: &Options) -> f64 {
    6.0 * o.block_s
}

/// Why a log has too few windows: too short overall, or cut into pieces too short for a
/// prediction window by gaps in time (dropped rows).
fn too_short(d: &Prepared, o: &Options, sp: &Split) -> String {
    let n = d.len();
    let pieces: Vec<usize> = (0..n)
        .filter(|&k| d.seg_start[k] == k)
        .map(|k| d.seg_end[k] - k)
        .collect();
    let span_s = match (d.t.first(), d.t.last()) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    let counts = format!(
        "{} identification windows and {} held-out blocks (at least 20 and 3 are needed)",
        sp.id.len(),
        sp.heldout_blocks.len()
    );
    if pieces.len() > 1 && span_s >= min_log_s(o) {
        let longest = pieces.iter().max().copied().unwrap_or(0) as f64 * d.dt;
        format!(
            "the log has {} gaps in time (rows missing or dropped): its {span_s:.1} s are cut into \
             {} contiguous pieces, the longest {longest:.2} s, which make only {counts}. A \
             prediction window needs {:.2} s of contiguous rows; at least {:.0} s of such log \
             are needed",
            pieces.len() - 1,
            pieces.len(),
            o.horizon_s + 2.0 * predict::INIT_HALF_WIDTH as f64 * d.dt,
            min_log_s(o)
        )
    } else {
        format!(
            "the log is too short to diagnose: {n} usable rows at {:.1} ms ({span_s:.1} s) make \
             {counts}; at least {:.0} s of log are needed",
            d.dt * 1e3,
            min_log_s(o)
        )
    }
}

/// Diagnoses a log against the nominal model of `params`. `progress(done, total, what)` is
/// called while fitting.
pub fn diagnose(
    log: &RunLog,
    params: &Params,
    o: &Options,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Report, String> {
    let d = Prepared::new(log, params);
    let m = Nominal::new(params);
    let horizon = ((o.horizon_s / d.dt).round() as usize).max(2);
    let sp = split(&d, o, horizon, o.stride);
    d.gap_tracks
        .set_blocks(sp.block_len, sp.block_len.saturating_sub(horizon));
    if sp.id.len() < 20 || sp.heldout_blocks.len() < 3 {
        return Err(too_short(&d, o, &sp));
    }
    let v_std = {
        let mean = d.v.iter().sum::<f64>() / d.len() as f64;
        (d.v.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt()
    };
    if v_std < 1e-6 {
        return Err("the log has no excitation: the voltage is constant, so no effect can be identified (add an identification signal: [controller.excitation])".into());
    }
    for (name, sd) in ["tilt", "tilt_rate", "encoder_angle"].iter().zip(d.raw_std) {
        if sd < 1e-9 {
            return Err(format!(
                "column `{name}` is constant over the whole log (a stuck or disconnected sensor?): nothing can be compared with the model"
            ));
        }
    }
    let nominal = EffectParams::default();

    // Noise floor: each signal's measurement noise, model-free (second differences), as
    // NRMSE. The weights of the fit's cost are its inverse variances.
    let floor = (0..3).map(|i| d.noise[i] / d.std[i]).sum::<f64>() / 3.0;
    let weights = [0, 1, 2].map(|i| 1.0 / d.noise[i].powi(2).max(1e-18));

    let projection = predict::InitProjection::new(params, &d, horizon, weights, X0_STD);
    let (before_sums, before_blocks) = heldout_sums(&d, &m, &nominal, &sp, horizon);
    let gap_before = Gap::of(&before_sums, &d.std);
    let lib = library(params);
    let by_name = |name: &str| {
        lib.iter()
            .find(|c| c.name == name)
            .expect("accepted from the library")
    };
    // Fits one candidate's parameter on top of `base` (the projected identification cost);
    // a candidate with a form to fit (backlash's contact) then fits that and its size again,
    // in turn, each around its current value — unless its size found nothing.
    // The forms that a search produced (a form never searched keeps its starting values,
    // which the report then leaves out).
    let searched_forms: std::cell::RefCell<std::collections::BTreeSet<Vec<u64>>> =
        Default::default();
    let form_key = |c: &Candidate, e: &EffectParams| -> Vec<u64> {
        c.shape.iter().map(|s| (s.get)(e).to_bits()).collect()
    };
    // Searches a candidate's form and its size in passes from `e` (whose cost is `here`):
    // each pass fits the form's parameters in turn, then the size, then a pattern move, and
    // every step keeps its result only if it lowers the cost. With `global`, the first pass
    // searches each form parameter over its whole range; otherwise around its value.
    let cost = |e: &EffectParams| projection.cost(&d, &m, e, &sp.id);
    // The best value over [lo, hi] (in `map`'s coordinate) of the parameter that `set`
    // writes, the rest of `e` held, and its cost: a grid of `n` intervals, then `steps`
    // golden-section steps.
    let search = |set: fn(&mut EffectParams, f64),
                  map: &dyn Fn(f64) -> f64,
                  e: &EffectParams,
                  (lo, hi): (f64, f64),
                  n: usize,
                  steps: usize|
     -> (f64, f64) {
        let (t, ft) = minimise_with(
            &mut |t| {
                let mut q = *e;
                set(&mut q, map(t));
                cost(&q)
            },
            lo,
            hi,
            n,
            steps,
        );
        (map(t), ft)
    };
    let linear = |t: f64| t;
    let form = |c: &Candidate,
                mut e: EffectParams,
                mut here: f64,
                global: bool,
                passes: usize|
     -> EffectParams {
        // In the size and the form's (log) parameters, which pattern moves interpolate.
        let coords = |e: &EffectParams| -> Vec<f64> {
            std::iter::once((c.get)(e))
                .chain(c.shape.iter().map(|s| {
                    let v = (s.get)(e);
                    if s.log { v.ln() } else { v }
                }))
                .collect()
        };
        let at = |base: &EffectParams, x: &[f64]| {
            let mut q = *base;
            (c.set)(&mut q, x[0].clamp(c.lo, c.hi));
            for (s, v) in c.shape.iter().zip(&x[1..]) {
                let v = if s.log { v.exp() } else { *v };
                (s.set)(&mut q, v.clamp(s.lo, s.hi));
            }
            q
        };
        let mut last = f64::INFINITY;
        for pass in 0..passes {
            let start = coords(&e);
            for s in c.shape {
                let map = |t: f64| if s.log { t.exp() } else { t };
                let unmap = |v: f64| if s.log { v.ln() } else { v };
                // First over the whole range (a contact's damping has a narrow valley), then
                // around the value found.
                let (lo, hi, n, steps) = if pass == 0 && global {
                    (unmap(s.lo), unmap(s.hi), s.grid, 5)
                } else {
                    let v = unmap((s.get)(&e));
                    let r = (unmap(s.hi) - unmap(s.lo)) / s.grid as f64;
                    ((v - r).max(unmap(s.lo)), (v + r).min(unmap(s.hi)), 2, 4)
                };
                let (v, fv) = search(s.set, &map, &e, (lo, hi), n, steps);
                if fv < here {
                    (s.set)(&mut e, v);
                    here = fv;
                }
            }
            let v = (c.get)(&e);
            let r = 0.25 * v;
            let (x, fx) = search(
                c.set,
                &linear,
                &e,
                ((v - r).max(c.lo), (v + r).min(c.hi)),
                2,
                4,
            );
            if fx < here {
                (c.set)(&mut e, x);
                here = fx;
            }
            // Pattern move (Hooke–Jeeves): the size and the contact trade off along a curved
            // valley (a wider gap with a softer, more damped contact), which coordinate steps
            // only creep along.
            let (from, to) = (start, coords(&e));
            let along = |t: f64| -> Vec<f64> {
                from.iter().zip(&to).map(|(a, b)| a + t * (b - a)).collect()
            };
            let (t, ct) = minimise_with(&mut |t| cost(&at(&e, &along(t))), 1.0, 3.0, 2, 3);
            if ct < here {
                e = at(&e, &along(t));
                here = ct;
            }
            // Passes until one gains less than 2 %.
            if here > last * (1.0 - 0.02) {
                break;
            }
            last = here;
        }
        searched_forms.borrow_mut().insert(form_key(c, &e));
        e
    };
    let fit = |c: &Candidate, base: &EffectParams| -> EffectParams {
        // On top of a gap, the observer is held at `base`'s estimates while this effect is
        // fitted (see `TrackCache::pin`).
        let _observer = (c.shape.is_empty() && base.backlash > 0.0).then(|| d.gap_tracks.pin(base));
        let mut e = *base;
        // A candidate with a form costs more per trial (backlash's observer): fewer steps.
        let steps = if c.shape.is_empty() { 12 } else { 8 };
        let (x, fx) = search(c.set, &linear, &e, (c.lo, c.hi), 10, steps);
        (c.set)(&mut e, x);
        if c.shape.is_empty() {
            // Held at `base`, the observer lacked this effect; one it sees (back-EMF damps the
            // rotor's flight, an input delay shifts it) and that explains something (1 % of
            // the cost) is fitted again around its value with the observer at that value.
            let none = (c.get)(&EffectParams::default());
            if base.backlash > 0.0
                && c.drives_rotor
                && (x - none).abs() > 1e-3 * (c.hi - c.lo)
                && fx < 0.99 * cost(base)
            {
                let _again = d.gap_tracks.pin(&e);
                let r = 0.5 * (x - none).abs();
                let (x, fx2) = search(
                    c.set,
                    &linear,
                    &e,
                    ((x - r).max(c.lo), (x + r).min(c.hi)),
                    4,
                    6,
                );
                let mut t = e;
                (c.set)(&mut t, x);
                if fx2 < cost(&e) {
                    e = t;
                }
            }
            return e;
        }
        // The form only matters, and is only searched, when the size found a clear gain
        // with the form's starting values. (A later joint re-fit, on top of the gap itself,
        // searches it around its values.)
        if fx >= cost(base) * (1.0 - SHAPE_GAIN) {
            return e;
        }
        form(c, e, fx, true, SHAPE_PASSES)
    };
    let held = |e: &EffectParams| {
        let (s, blocks) = heldout_sums(&d, &m, e, &sp, horizon);
        (s.total(&d.std), blocks)
    };
    // Is going from `cur` to `new` a significant held-out gain? Paired across held-out
    // blocks, one-sided 99 % (Student's t with blocks − 1 degrees of freedom), plus a floor
    // of 2 % of the remaining excess over the noise floor so that fitting noise is not taken
    // for an effect.
    let significant = |cur: &(f64, Vec<f64>), new: &(f64, Vec<f64>)| {
        let diffs: Vec<f64> = cur.1.iter().zip(&new.1).map(|(a, b)| a - b).collect();
        let n = diffs.len() as f64;
        let mean = diffs.iter().sum::<f64>() / n;
        let sd =
            (diffs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        mean > student_t_99_one_sided(diffs.len().saturating_sub(1)) * sd / n.sqrt()
            && cur.0 - new.0 > 0.02 * (cur.0 - floor).max(1e-6)
    };
    let is_damping = |name: &str| name == "back_emf" || name == "viscous_friction";
    let unset = |c: &Candidate, e: &mut EffectParams| (c.set)(e, (c.get)(&EffectParams::default()));
    // Re-fits every accepted parameter on top of the others (coordinate descent): an effect
    // accepted early absorbs part of one found later, and would keep it otherwise. The
    // damping (back-EMF or viscous friction: one regressor) moves to the other label when it
    // ends on its own label's bound and the other fits better.
    let value = |name: &str, e: &EffectParams| {
        if is_damping(name) {
            e.back_emf + e.viscous
        } else {
            (by_name(name).get)(e)
        }
    };
    let refit = |names: &mut Vec<&'static str>, e: &mut EffectParams, passes: usize| {
        for _ in 0..passes {
            let start = *e;
            for name in names.iter_mut() {
                if is_damping(name) {
                    let (bemf, visc) = (by_name("back_emf"), by_name("viscous_friction"));
                    let mut base = *e;
                    unset(bemf, &mut base);
                    unset(visc, &mut base);
                    // Re-fitted under its label; if that ends on the label's bound, under the
                    // other label too (each within its own bounds: with a gear gap they act
                    // on different speeds, back-EMF on the rotor's, friction on the
                    // wheel's), and the better kept.
                    let (this, other) = if *name == bemf.name {
                        (bemf, visc)
                    } else {
                        (visc, bemf)
                    };
                    let mut best = (fit(this, &base), this.name);
                    if this.at_bound((this.get)(&best.0)) {
                        let alt = fit(other, &base);
                        if projection.cost(&d, &m, &alt, &sp.id)
                            < projection.cost(&d, &m, &best.0, &sp.id)
                        {
                            best = (alt, other.name);
                        }
                    }
                    *e = best.0;
                    *name = best.1;
                } else {
                    let c = by_name(name);
                    let mut x = fit(c, e);
                    if !c.shape.is_empty() && (c.get)(&x) > 0.0 {
                        let here = projection.cost(&d, &m, &x, &sp.id);
                        x = form(c, x, here, false, 1);
                    }
                    *e = x;
                }
            }
            // Pattern move (Hooke–Jeeves): correlated parameters (a delay and a damping, say)
            // make coordinate descent creep along the cost's valley; a line search along the
            // pass's own step follows it.
            if names.len() >= 2 {
                let from: Vec<f64> = names.iter().map(|n| value(n, &start)).collect();
                let to: Vec<f64> = names.iter().map(|n| value(n, e)).collect();
                let base = *e;
                let at = |t: f64| {
                    let mut x = base;
                    for (k, n) in names.iter().enumerate() {
                        let c = by_name(n);
                        (c.set)(&mut x, (from[k] + t * (to[k] - from[k])).clamp(c.lo, c.hi));
                    }
                    x
                };
                let here = projection.cost(&d, &m, e, &sp.id);
                let (t, cost) =
                    minimise(&mut |t| projection.cost(&d, &m, &at(t), &sp.id), 0.0, 4.0);
                if cost < here {
                    *e = at(t);
                }
            }
        }
    };
    let total_fits = lib.len() * (o.max_effects + 1);
    let mut fits_done = 0;
    let result = |c: &Candidate, e: &EffectParams, gain: f64, sig: bool, accept: bool| {
        let x = (c.get)(e);
        let shape: &[Shape] = if searched_forms.borrow().contains(&form_key(c, e)) {
            c.shape
        } else {
            &[]
        };
        EffectResult {
            name: c.name.into(),
            accepted: accept,
            rank: 0,
            parameter: c.parameter.to_string(),
            parameters: std::iter::once((c.parameter.to_string(), x))
                .chain(shape.iter().map(|s| (s.parameter.to_string(), (s.get)(e))))
                .collect(),
            units: std::iter::once((c.parameter.to_string(), c.unit.to_string()))
                .chain(
                    shape
                        .iter()
                        .map(|s| (s.parameter.to_string(), s.unit.to_string())),
                )
                .collect(),
            // Filled in at the end, for the model each result was last fitted with.
            ci95: BTreeMap::new(),
            heldout_gain: gain,
            significant: sig,
            at_bound: c.at_bound(x),
        }
    };
    // One stepwise selection (forward rounds, swaps, backward elimination) from `start`, with
    // `start_names` already accepted: the model, its names, its held-out error and the
    // results of every candidate tried.
    type Selection<'a> = (
        EffectParams,
        Vec<&'static str>,
        (f64, Vec<f64>),
        BTreeMap<&'a str, (EffectResult, EffectParams)>,
    );
    let select = |start: EffectParams,
                  start_names: Vec<&'static str>,
                  fits_done: &mut usize,
                  progress: &mut dyn FnMut(usize, usize, &str)|
     -> Selection<'_> {
        let mut accepted = start;
        let mut accepted_names: Vec<&'static str> = start_names;
        let mut current = if accepted_names.is_empty() {
            (gap_before.total, before_blocks.clone())
        } else {
            held(&accepted)
        };
        let mut results: BTreeMap<&str, (EffectResult, EffectParams)> = BTreeMap::new();
        // Candidates with a significant gain in some round: the only ones worth a swap.
        let mut ever_significant: std::collections::BTreeSet<&str> = Default::default();
        let mut dead: std::collections::BTreeSet<&str> = Default::default();
        // Each candidate's value when it was first significant: a swap is only fitted when the
        // candidate at that value already does better than the effect it would replace (its
        // later fits, on top of the effect standing in for it, have collapsed).
        let mut significant_value: BTreeMap<&str, f64> = BTreeMap::new();
        // Forward selection: each round fits every candidate not yet accepted on top of those
        // that are and accepts the best if its held-out gain is significant.
        for _round in 0..o.max_effects {
            let mut tried: Vec<Fitted> = vec![];
            for c in &lib {
                // Same regressor: once one damping is accepted, the other is not tried.
                if accepted_names.contains(&c.name)
                    || (is_damping(c.name) && accepted_names.iter().any(|n| is_damping(n)))
                {
                    continue;
                }
                // A candidate whose last fit was the no-effect value with no gain is not fitted
                // again: the effects accepted since do not make room for it (this halves the
                // later rounds).
                if dead.contains(c.name) {
                    continue;
                }
                progress((*fits_done).min(total_fits), total_fits, c.name);
                *fits_done += 1;
                let e = fit(c, &accepted);
                let h = held(&e);
                tried.push((c, e, h));
            }
            if tried.is_empty() {
                break;
            }
            // Ranked by held-out gain, but a fit that ends on a bound of its physical range
            // after every candidate that does not: the data asks for a value the effect cannot
            // have (e.g. damping too small for back-EMF), so it is no explanation.
            tried.sort_by(|a, b| {
                a.0.at_bound((a.0.get)(&a.1))
                    .cmp(&b.0.at_bound((b.0.get)(&b.1)))
                    .then(a.2.0.total_cmp(&b.2.0))
            });
            let (c0, e0, h0) = &tried[0];
            let accept = significant(&current, h0) && !c0.at_bound((c0.get)(e0));
            for (k, (c, e, h)) in tried.iter().enumerate() {
                let sig = significant(&current, h);
                if sig {
                    ever_significant.insert(c.name);
                    significant_value.entry(c.name).or_insert((c.get)(e));
                }
                let none = (c.get)(&EffectParams::default());
                if ((c.get)(e) - none).abs() < 1e-3 * (c.hi - c.lo) && current.0 - h.0 <= 0.0 {
                    dead.insert(c.name);
                }
                results.insert(
                    c.name,
                    (result(c, e, current.0 - h.0, sig, accept && k == 0), *e),
                );
            }
            if !accept {
                break;
            }
            accepted = *e0;
            accepted_names.push(c0.name);
            current = h0.clone();
            if accepted_names.len() > 1 {
                refit(&mut accepted_names, &mut accepted, 2);
                current = held(&accepted);
            }
        }
        // Swaps: an effect accepted early may stand in for one found later (backlash's rotor for
        // an input delay, say). Each accepted effect is replaced by each other candidate, fitted
        // on top of the rest; a replacement is kept if it is a significant held-out gain.
        if !accepted_names.is_empty() {
            progress((*fits_done).min(total_fits), total_fits, "swaps");
            let mut k = 0;
            while k < accepted_names.len() {
                let out = by_name(accepted_names[k]);
                let mut rest = accepted;
                unset(out, &mut rest);
                let current_cost = projection.cost(&d, &m, &accepted, &sp.id);
                let others: Vec<&str> = accepted_names
                    .iter()
                    .copied()
                    .filter(|n| *n != out.name)
                    .collect();
                let mut best: Option<Fitted> = None;
                for c in &lib {
                    if c.name == out.name
                        || !ever_significant.contains(c.name)
                        || others.contains(&c.name)
                        || (is_damping(c.name) && others.iter().any(|n| is_damping(n)))
                        || (is_damping(c.name) && is_damping(out.name))
                    {
                        continue;
                    }
                    let mut guess = rest;
                    (c.set)(
                        &mut guess,
                        significant_value.get(c.name).copied().unwrap_or(0.0),
                    );
                    if projection.cost(&d, &m, &guess, &sp.id) >= current_cost {
                        continue;
                    }
                    let e = fit(c, &rest);
                    if c.at_bound((c.get)(&e)) {
                        continue;
                    }
                    let h = held(&e);
                    if significant(&current, &h) && best.as_ref().is_none_or(|b| h.0 < b.2.0) {
                        best = Some((c, e, h));
                    }
                }
                if let Some((c, e, _)) = best {
                    accepted_names[k] = c.name;
                    accepted = e;
                    refit(&mut accepted_names, &mut accepted, 2);
                    current = held(&accepted);
                    if let Some(r) = results.get_mut(out.name) {
                        r.0.accepted = false;
                    }
                }
                k += 1;
            }
        }
        // Backward elimination: an accepted effect whose removal (the others re-fitted) is no
        // significant held-out loss is dropped.
        let mut k = 0;
        while accepted_names.len() > 1 && k < accepted_names.len() {
            let out = by_name(accepted_names[k]);
            let mut names: Vec<&'static str> = accepted_names
                .iter()
                .copied()
                .filter(|n| *n != out.name)
                .collect();
            let mut e = accepted;
            unset(out, &mut e);
            refit(&mut names, &mut e, 1);
            let h = held(&e);
            if !significant(&h, &current) {
                accepted_names = names;
                accepted = e;
                current = h;
                if let Some(r) = results.get_mut(out.name) {
                    r.0.accepted = false;
                }
            } else {
                k += 1;
            }
        }
        (accepted, accepted_names, current, results)
    };
    let (mut accepted, mut accepted_names, mut current, mut results) =
        select(EffectParams::default(), vec![], &mut fits_done, progress);
    // Effects that only show together: a gear gap's rotor flies damped by the motors'
    // back-EMF (J/b ≈ 20 ms on the thesis's robot), so on a robot with both neither alone
    // explains the log, and back-EMF alone ends on its bound. When back-EMF was not accepted
    // and the accepted effects removed less than half of a clear held-out gap above the noise
    // floor (more than half the floor again), the selection is run again from the motors' own back-EMF (count·Kt·Ke/R of the
    // parameter file) and kept if it is a significant held-out gain.
    let excess = gap_before.total - floor;
    let removed = (gap_before.total - current.0) / excess.max(1e-12);
    if excess > 0.5 * floor && removed < 0.5 && !accepted_names.contains(&"back_emf") {
        let bemf = by_name("back_emf");
        let mut start = EffectParams::default();
        (bemf.set)(&mut start, motor_back_emf(params).clamp(bemf.lo, bemf.hi));
        let again = select(start, vec![bemf.name], &mut fits_done, progress);
        if significant(&current, &again.2) {
            let first = std::mem::take(&mut results);
            (accepted, accepted_names, current, results) = again;
            for (k, v) in first {
                results.entry(k).or_insert(v);
            }
        }
    }
    // The final model: each accepted effect's parameter, interval and marginal held-out gain
    // (what the final model loses without it, the others kept).
    for (r, _) in results.values_mut() {
        r.accepted = accepted_names.contains(&r.name.as_str());
    }
    for name in accepted_names.clone() {
        let c = by_name(name);
        let mut without = accepted;
        unset(c, &mut without);
        let h = held(&without);
        let sig = significant(&h, &current);
        results.insert(
            c.name,
            (result(c, &accepted, h.0 - current.0, sig, true), accepted),
        );
    }
    progress(total_fits, total_fits, "done");
    let (after_sums, _) = heldout_sums(&d, &m, &accepted, &sp, horizon);
    let gap_after = Gap::of(&after_sums, &d.std);
    // The verdict compares like with like: the held-out error with each window's initial
    // state corrected (what a right model leaves is then measurement noise) against the
    // measurement-noise floor. The raw k-step error also carries the re-initialisation's
    // error, which grows with gaps in the log and says nothing about the model.
    let all_heldout: Vec<usize> = sp.heldout_blocks.iter().flatten().copied().collect();
    let corrected =
        |e: &EffectParams| Gap::of(&projection.cost_and_sums(&d, &m, e, &all_heldout).1, &d.std);
    let gap_before_corrected = corrected(&nominal);
    let gap_after_corrected = corrected(&accepted);
    let residuals = residual_tests(&projection, &d, &m, &accepted, horizon);
    let residuals_nominal = residual_tests(&projection, &d, &m, &nominal, horizon);
    let excess = gap_after_corrected.total - floor;
    // Per signal too: the average hides one signal's gap under another's noise (a stuck
    // encoder under the accelerometer's). At least 0.01 of the signal's spread, so that a
    // nearly noise-free signal does not flag what no one would call a gap.
    let floors: [f64; 3] = [0, 1, 2].map(|i| d.noise[i] / d.std[i]);
    let after_c = [
        gap_after_corrected.tilt,
        gap_after_corrected.tilt_rate,
        gap_after_corrected.encoder_angle,
    ];
    let signal_gap: Vec<&str> = ["tilt", "tilt_rate", "encoder_angle"]
        .iter()
        .zip(after_c.iter().zip(floors))
        .filter(|(_, (a, f))| **a - f > (UNEXPLAINED_EXCESS * f).max(0.01))
        .map(|(n, _)| *n)
        .collect();
    let unexplained = excess > UNEXPLAINED_EXCESS * floor
        || !signal_gap.is_empty()
        || (excess > UNEXPLAINED_EXCESS_STRUCTURED * floor
            && !(residuals.white && residuals.independent_of_input));
    let unexplained_reason = if unexplained {
        let removed = (gap_before_corrected.total - gap_after_corrected.total)
            / (gap_before_corrected.total - floor).max(1e-12);
        format!(
            "held-out NRMSE with the initial states corrected {:.4} remains {:.2}× the noise floor {:.4} after the accepted effects ({}){}; no candidate of the library removes it significantly{}",
            gap_after_corrected.total,
            gap_after_corrected.total / floor.max(1e-12),
            floor,
            if accepted_names.is_empty() {
                "none".to_string()
            } else {
                accepted_names.join(", ")
            },
            if residuals.white && residuals.independent_of_input {
                String::new()
            } else {
                ", and the residuals are not noise".to_string()
            } + &if signal_gap.is_empty() {
                String::new()
            } else {
                format!("; above their own noise floors: {}", signal_gap.join(", "))
            },
            if accepted_names.is_empty() {
                String::new()
            } else {
                format!(
                    ". The accepted effects remove only {:.0} % of the gap above the noise floor: they may stand in for what is missing rather than be on the robot{}",
                    100.0 * removed,
                    if accepted_names.contains(&"backlash") {
                        " — or, with backlash, part of the rest is its observer's: where the rotor sits in the gap is estimated from the accelerometer, not measured, and a window that starts with it misplaced mispredicts the next impacts"
                    } else {
                        ""
                    }
                )
            }
        )
    } else {
        format!(
            "held-out NRMSE with the initial states corrected {:.4} is within {:.0} % of the noise floor {:.4}{}",
            gap_after_corrected.total,
            100.0 * UNEXPLAINED_EXCESS,
            floor,
            if residuals.white && residuals.independent_of_input {
                ", and the residuals are noise"
            } else {
                " (the residual tests still see some structure, too little to matter)"
            }
        )
    };
    let mut effects: Vec<EffectResult> = results
        .into_values()
        .map(|(mut r, e)| {
            let c = by_name(&r.name);
            r.ci95.insert(
                c.parameter.to_string(),
                confidence(&projection, &d, &m, &sp, c, &e),
            );
            r
        })
        .collect();
    effects.sort_by(|a, b| {
        b.accepted
            .cmp(&a.accepted)
            .then(a.at_bound.cmp(&b.at_bound))
            .then(b.heldout_gain.total_cmp(&a.heldout_gain))
    });
    for (k, e) in effects.iter_mut().enumerate() {
        e.rank = k + 1;
    }
    let (regimes, worst, bands) = where_it_lies(&d, &m, &nominal, horizon);
    Ok(Report {
        rows_used: d.len(),
        rows_dropped: log.dropped.len(),
        dropped: log
            .dropped
            .iter()
            .take(20)
            .map(|x| format!("line {}, column `{}`: {}", x.line, x.column, x.reason))
            .collect(),
        dt_s: d.dt,
        horizon_s: horizon as f64 * d.dt,
        split: format!(
            "alternating {:.1} s blocks: even blocks identify ({} windows), odd blocks are held out ({} blocks)",
            o.block_s,
            sp.id.len(),
            sp.heldout_blocks.len()
        ),
        gap_before,
        gap_after,
        gap_before_corrected,
        gap_after_corrected,
        unexplained,
        unexplained_reason,
        noise_floor_total: floor,
        effects,
        accepted: accepted_names.iter().map(|s| s.to_string()).collect(),
        regimes,
        worst_windows: worst,
        bands,
        residuals,
        residuals_nominal,
        notes: vec![
            format!(
                "back_emf and viscous_friction are the same regressor (damping on θ1' − θ2'); they are told apart by physical bounds: the motors' back-EMF count·Kt·Ke/R (Kt for a Ke of 0) = {:.3} N·m·s/rad of the parameter file within ×{}…×{} ({:.3}…{:.3}), viscous friction up to {:.3} N·m·s/rad",
                motor_back_emf(params),
                BACK_EMF_RANGE[0],
                BACK_EMF_RANGE[1],
                BACK_EMF_RANGE[0] * motor_back_emf(params),
                BACK_EMF_RANGE[1] * motor_back_emf(params),
                BACK_EMF_RANGE[0] * motor_back_emf(params),
            ),
            "95 % intervals: sandwich estimate on the projected identification cost, one cluster per identification block (Student's t)".into(),
            if lib.iter().any(|c| c.name == "backlash") {
                String::new()
            } else {
                format!(
                    "backlash was not tried: its assumed rotor inertia {} kg·m² cannot be split off this parameter file's mass matrix (at most {:.4})",
                    predict::BACKLASH_ROTOR_INERTIA,
                    twip_model::effects::max_rotor_inertia(params)
                )
            },
        ],
    })
}

/// 95 % interval of a fitted parameter: the sandwich (cluster-robust) estimate on the
/// projected identification cost the fit minimised, with each identification block as one
/// cluster. The windows of a block overlap and their errors are correlated; blocks are
/// nearly independent. var(x̂) ≈ Σ_b g_b² / H², with g_b the cost's slope summed over block
/// b's windows and H the total curvature; Student's t with (blocks − 1) degrees of freedom.
fn confidence(
    proj: &predict::InitProjection,
    d: &Prepared,
    m: &Nominal,
    sp: &Split,
    c: &Candidate,
    e: &EffectParams,
) -> [f64; 2] {
    let x = (c.get)(e);
    // A step of 2 % of the value (at least 0.1 % of the range) averages the curvature over
    // the small steps that event-driven effects (backlash contacts, deadzone crossings) put
    // into the cost.
    let step = ((c.hi - c.lo) * 1e-3).max(0.02 * x.abs());
    // Central differences, shifted inside the physical range at a bound.
    let centre = x.clamp(c.lo + step, c.hi - step);
    let costs = |v: f64| {
        let mut ee = *e;
        (c.set)(&mut ee, v);
        proj.window_costs(d, m, &ee, &sp.id)
    };
    let (lo, mid, hi) = (costs(centre - step), costs(centre), costs(centre + step));
    let curvature: f64 = (0..sp.id.len())
        .map(|k| (hi[k] - 2.0 * mid[k] + lo[k]) / (step * step))
        .sum();
    let mut slopes: BTreeMap<usize, f64> = BTreeMap::new();
    for (k, &i) in sp.id.iter().enumerate() {
        *slopes.entry(i / sp.block_len).or_default() += (hi[k] - lo[k]) / (2.0 * step);
    }
    let nb = slopes.len();
    // A flat or one-sided cost (a fit on its bound, an effect the data do not see) gives no
    // interval: the whole physical range is reported.
    let whole = [c.lo, c.hi];
    if curvature <= 0.0 || nb < 2 {
        return whole;
    }
    let mean = slopes.values().sum::<f64>() / nb as f64;
    // Centred: at the exact optimum the slopes sum to zero.
    let spread: f64 =
        slopes.values().map(|g| (g - mean).powi(2)).sum::<f64>() * nb as f64 / (nb as f64 - 1.0);
    let se = spread.sqrt() / curvature;
    if !(se.is_finite() && se > 0.0) {
        return whole;
    }
    let t = student_t_975(nb - 1);
    // Clipped to the physical range; a fit on a bound keeps that bound as its end.
    let (mut lo, mut hi) = ((x - t * se).max(c.lo), (x + t * se).min(c.hi));
    if c.at_bound(x) {
        if (x - c.lo).abs() < (c.hi - x).abs() {
            lo = c.lo;
        } else {
            hi = c.hi;
        }
    }
    [lo, hi]
}

/// One-sided 99 % quantile of Student's t with `dof` degrees of freedom.
fn student_t_99_one_sided(dof: usize) -> f64 {
    const T: [f64; 10] = [
        31.821, 6.965, 4.541, 3.747, 3.365, 3.143, 2.998, 2.896, 2.821, 2.764,
    ];
    match dof {
        0 => f64::INFINITY,
        1..=10 => T[dof - 1],
        // Within 0.7 % of the table beyond 10, on the safe side (2.602 at 15, 2.457 at 30).
        _ => 2.326 + 4.4 / dof as f64,
    }
}

/// Two-sided 95 % quantile of Student's t with `dof` degrees of freedom.
fn student_t_975(dof: usize) -> f64 {
    const T: [f64; 10] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    ];
    match dof {
        0 => f64::INFINITY,
        1..=10 => T[dof - 1],
        _ => 1.96 + 2.5 / dof as f64,
    }
}

fn where_it_lies(
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    h: usize,
) -> (Vec<Regime>, Vec<Window>, Vec<Band>) {
    let stride = (d.len() / 3000).max(10);
    let starts = window_starts(d, 0, d.len(), stride, h);
    let mut per: Vec<(usize, f64)> = vec![];
    let mut series: Vec<f64> = vec![];
    let mut buf = Vec::with_capacity(h);
    for &i in &starts {
        buf.clear();
        let s = predict_window(d, m, e, i, h, Some(&mut buf));
        per.push((i, s.total(&d.std)));
        series.push(buf.get(h / 2).map(|r| r[1]).unwrap_or(0.0));
    }
    // Regimes.
    let rel = |i: usize| (d.x0[i][1] - d.x0[i][3]).abs();
    let mut speeds: Vec<f64> = starts.iter().map(|&i| rel(i)).collect();
    speeds.sort_by(f64::total_cmp);
    let q = |p: f64| {
        speeds
            .get(((speeds.len() as f64 - 1.0) * p) as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let (q1, q3) = (q(0.25), q(0.75));
    let mut regimes = vec![];
    let mut add = |name: String, pick: &dyn Fn(usize) -> bool| {
        let v: Vec<f64> = per
            .iter()
            .filter(|(i, _)| pick(*i))
            .map(|(_, e)| *e)
            .collect();
        if !v.is_empty() {
            regimes.push(Regime {
                regime: name,
                windows: v.len(),
                nrmse_total: v.iter().sum::<f64>() / v.len() as f64,
            });
        }
    };
    add(
        format!("wheel-relative speed |θ1'−θ2'| < {q1:.3} rad/s (slowest quarter)"),
        &|i| rel(i) < q1,
    );
    add(
        format!("wheel-relative speed |θ1'−θ2'| > {q3:.3} rad/s (fastest quarter)"),
        &|i| rel(i) > q3,
    );
    let vq = d.v_max * 0.25;
    add(format!("|voltage| < {vq:.2} V"), &|i| d.v[i].abs() < vq);
    add(format!("|voltage| ≥ {vq:.2} V"), &|i| d.v[i].abs() >= vq);
    let reversal = |i: usize| {
        let s0 = (d.x0[i][1] - d.x0[i][3]).signum();
        (i..(i + h).min(d.len())).any(|k| (d.x0[k][1] - d.x0[k][3]).signum() != s0)
    };
    add("a velocity reversal inside the window".into(), &|i| {
        reversal(i)
    });
    add("no velocity reversal".into(), &|i| !reversal(i));
    add("voltage at its largest (saturation)".into(), &|i| {
        d.v[i].abs() >= 0.98 * d.v_max && d.v_max > 0.0
    });
    // Worst windows (non-overlapping).
    let mut sorted = per.clone();
    sorted.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut worst: Vec<Window> = vec![];
    for (i, err) in sorted {
        if worst.len() >= 5 {
            break;
        }
        let (s, e_) = (d.t[i], d.t[(i + h).min(d.len() - 1)]);
        if worst.iter().all(|w| e_ <= w.start_s || s >= w.end_s) {
            worst.push(Window {
                start_s: s,
                end_s: e_,
                nrmse_total: err,
            });
        }
    }
    // Bands of the tilt-rate residual (sampled every `stride` samples).
    let fs = 1.0 / (d.dt * stride as f64);
    let edges = [0.0, 0.5, 2.0, 5.0, 20.0, fs / 2.0];
    let n = series.len();
    let mean = series.iter().sum::<f64>() / n.max(1) as f64;
    let mut power = vec![0.0; edges.len() - 1];
    // Direct DFT on up to 4096 points (enough resolution for these bands).
    let m_pts = n.min(4096);
    let xs = &series[..m_pts];
    for k in 1..m_pts / 2 {
        let f = k as f64 * fs / m_pts as f64;
        let (mut re, mut im) = (0.0, 0.0);
        for (j, x) in xs.iter().enumerate() {
            let ph = -2.0 * std::f64::consts::PI * (k * j) as f64 / m_pts as f64;
            re += (x - mean) * ph.cos();
            im += (x - mean) * ph.sin();
        }
        if let Some(b) = (0..edges.len() - 1).find(|&b| f >= edges[b] && f < edges[b + 1]) {
            power[b] += re * re + im * im;
        }
    }
    let total: f64 = power.iter().sum::<f64>().max(1e-300);
    let bands = (0..edges.len() - 1)
        .map(|b| Band {
            band_hz: [edges[b], edges[b + 1]],
            power_share: power[b] / total,
        })
        .collect();
    (regimes, worst, bands)
}

/// A Markdown summary of a report.
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    s.push_str("# twip diagnose\n\n");
    s.push_str(&format!(
        "{} rows at {:.1} ms ({} dropped); horizon {:.0} ms; {}.\n\n",
        r.rows_used,
        r.dt_s * 1e3,
        r.rows_dropped,
        r.horizon_s * 1e3,
        r.split
    ));
    s.push_str(
        "| held-out NRMSE | tilt | tilt_rate | encoder_angle | total |\n|---|---|---|---|---|\n",
    );
    for (name, g) in [
        ("nominal model", &r.gap_before),
        ("with accepted effects", &r.gap_after),
        ("nominal, initial states corrected", &r.gap_before_corrected),
        ("accepted, initial states corrected", &r.gap_after_corrected),
    ] {
        s.push_str(&format!(
            "| {name} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            g.tilt, g.tilt_rate, g.encoder_angle, g.total
        ));
    }
    s.push_str(&format!(
        "\nnoise floor (measurement noise, from second differences): {:.4}\n\n",
        r.noise_floor_total
    ));
    s.push_str("| rank | effect | accepted | parameter | 95 % interval | held-out gain | significant |\n|---|---|---|---|---|---|---|\n");
    for e in &r.effects {
        let (p, v, unit, ci) = e.main();
        let shape = e.shape_text();
        s.push_str(&format!(
            "| {} | {} | {} | {p} = {v:.5} {unit}{} | [{:.5}, {:.5}] | {:+.4} | {}{} |\n",
            e.rank,
            e.name,
            if e.accepted { "**yes**" } else { "no" },
            if shape.is_empty() {
                String::new()
            } else {
                format!(" ({shape})")
            },
            ci[0],
            ci[1],
            e.heldout_gain,
            if e.significant { "yes" } else { "no" },
            if e.at_bound { " (at its bound)" } else { "" }
        ));
    }
    s.push_str(&format!(
        "\n**{}**: {}\n",
        if r.unexplained {
            "Unexplained gap"
        } else {
            "Explained"
        },
        r.unexplained_reason
    ));
    for (which, t) in [
        ("the nominal model", &r.residuals_nominal),
        ("the final model", &r.residuals),
    ] {
        s.push_str(&format!(
        "\nResiduals of {which} (tilt rate halfway through the horizon, initial state corrected, {} samples {:.0} ms apart): {} (Ljung–Box {:.1} vs {:.1} at 99 %, lags 1–{}), {} (n·Σr² {:.1} vs {:.1} at 99 %, lags 0–{}).\n",
        t.samples,
        t.spacing_s * 1e3,
        if t.white {
            "white"
        } else {
            "NOT white (structure remains)"
        },
        t.ljung_box,
        t.ljung_box_99,
        RESIDUAL_LAGS,
        if t.independent_of_input {
            "uncorrelated with the input"
        } else {
            "CORRELATED with the input"
        },
        t.input_statistic,
        t.input_statistic_99,
        RESIDUAL_LAGS,
    ));
    }
    s.push_str("\nWhere the nominal gap lies:\n\n");
    for g in &r.regimes {
        s.push_str(&format!(
            "- {}: NRMSE {:.4} ({} windows)\n",
            g.regime, g.nrmse_total, g.windows
        ));
    }
    for b in &r.bands {
        s.push_str(&format!(
            "- tilt-rate residual {:.1}–{:.1} Hz: {:.1} % of its power\n",
            b.band_hz[0],
            b.band_hz[1],
            100.0 * b.power_share
        ));
    }
    for w in &r.worst_windows {
        s.push_str(&format!(
            "- worst window {:.3}–{:.3} s: NRMSE {:.4}\n",
            w.start_s, w.end_s, w.nrmse_total
        ));
    }
    if !r.dropped.is_empty() {
        s.push_str("\nDropped rows:\n\n");
        for d in &r.dropped {
            s.push_str(&format!("- {d}\n"));
        }
    }
    for n in r.notes.iter().filter(|n| !n.is_empty()) {
        s.push_str(&format!("\n_{n}_\n"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::runlog::LogRow;

    /// A noise-free log of the nominal model itself under a PD balance and a square-wave
    /// excitation, measured the way the predictor measures.
    fn nominal_log(seconds: f64) -> RunLog {
        let p = Params::thesis();
        let dt = 1e-3;
        let mut x = [0.0f64, 0.0, 0.01, 0.0];
        let mut rows = vec![];
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            let exc = if (t * 5.0) as i64 % 2 == 0 { 0.5 } else { -0.5 };
            let tau = (60.0 * x[2] + 10.0 * x[3] + 0.5 * x[1] + exc).clamp(-2.5, 2.5);
            let v = tau / (2.0 * 1.483 / 4.7);
            // Integrated here (RK2, as the predictor does), independently of the predictor.
            let acc = |x: &[f64; 4]| {
                let (s, c) = x[2].sin_cos();
                let h3c = p.h3() * c;
                let det = p.h1() * p.h2() - h3c * h3c;
                let tq = m_drive(&p) * v - p.body.bearing_damping_nms * (x[1] - x[3]);
                let r1 = tq + p.h3() * s * x[3] * x[3];
                let r2 = -tq + p.a() * s;
                (
                    (p.h2() * r1 - h3c * r2) / det,
                    (-h3c * r1 + p.h1() * r2) / det,
                )
            };
            let (a1, a2) = acc(&x);
            let f =
                twip_model::sensors::specific_force_g(&p.sensors, 9.81, 0.061, a1, x[2], x[3], a2);
            rows.push(LogRow {
                t,
                voltage: v,
                tilt: f.0.atan2(f.1),
                tilt_rate: x[3],
                encoder_angle: x[0] - x[2],
                torque_cmd: Some(tau),
                battery_voltage: None,
            });
            let xm = [
                x[0] + 0.5 * dt * x[1],
                x[1] + 0.5 * dt * a1,
                x[2] + 0.5 * dt * x[3],
                x[3] + 0.5 * dt * a2,
            ];
            let (m1, m2) = acc(&xm);
            x = [
                x[0] + dt * xm[1],
                x[1] + dt * m1,
                x[2] + dt * xm[3],
                x[3] + dt * m2,
            ];
        }
        RunLog {
            rows,
            dropped: vec![],
            has_torque_cmd: true,
            has_battery_voltage: false,
            ..Default::default()
        }
    }

    /// The thesis's robot, a 6 s noise-free nominal log of it, and its windows.
    fn nominal_windows() -> (Params, Prepared, Nominal, Vec<usize>) {
        let p = Params::thesis();
        let d = Prepared::new(&nominal_log(6.0), &p);
        let m = Nominal::new(&p);
        let starts = window_starts(&d, 0, d.len(), 50, 250);
        (p, d, m, starts)
    }

    fn m_drive(p: &Params) -> f64 {
        p.motor.count as f64 * p.motor.torque_constant_nm_a / p.motor.resistance_ohm
    }

    #[test]
    fn the_true_model_predicts_its_own_log_and_a_wrong_one_does_not() {
        let (p, d, m, starts) = nominal_windows();
        let right = predict_windows(&d, &m, &EffectParams::default(), &starts, 250).total(&d.std);
        let wrong = EffectParams {
            back_emf: 0.9,
            ..Default::default()
        };
        let bad = predict_windows(&d, &m, &wrong, &starts, 250).total(&d.std);
        // Noise-free, the remaining error is that of the model-free re-initialisation (θ2 from
        // the complementary filter, θ1' from local regressions), which the fit projects out.
        assert!(
            right < 0.4,
            "nominal NRMSE on its own noise-free log: {right}"
        );
        assert!(
            bad > 1.5 * right,
            "a missing back-EMF must show: {bad} vs {right}"
        );
        // The projected cost (what the fit minimises) sees the truth as clearly better.
        let w = [1.0 / 1e-6, 1.0 / 1e-4, 1.0 / 1e-6];
        let proj = predict::InitProjection::new(&p, &d, 250, w, X0_STD);
        let c_right = proj.cost(&d, &m, &EffectParams::default(), &starts);
        let c_bad = proj.cost(&d, &m, &wrong, &starts);
        assert!(c_bad > 2.0 * c_right, "projected cost {c_bad} vs {c_right}");
    }

    #[test]
    fn a_zero_width_gear_gap_tends_to_the_nominal_model_as_its_contact_stiffens() {
        // The gap's rotor drives the wheel through a spring: with no play it is the nominal
        // model's rigid drive plus that spring's resonance, which fades as the spring
        // stiffens; a real gap shows well above either.
        let (_p, d, m, starts) = nominal_windows();
        let err = |w: f64, k: f64| {
            let e = EffectParams {
                backlash: w,
                backlash_stiffness: k,
                ..Default::default()
            };
            predict_windows(&d, &m, &e, &starts, 250).total(&d.std)
        };
        let none = err(0.0, 0.0);
        let soft = err(1e-9, 2000.0);
        let stiff = err(1e-9, 16000.0);
        let stiffer = err(1e-9, 64000.0);
        assert!(
            soft > stiff && stiff > stiffer && stiffer > none,
            "{soft} > {stiff} > {stiffer} > {none}"
        );
        assert!(stiffer < 1.05 * none, "{stiffer} vs {none}");
        let wide = err(0.03, 2000.0);
        assert!(
            wide > 2.0 * soft,
            "a 0.03 rad gap must show: {wide} vs {soft}"
        );
    }

    #[test]
    fn quantiles_match_their_tables() {
        // χ² 99 %: 6.635 (1), 23.209 (10), 24.725 (11), 50.892 (30).
        for (k, q) in [(1, 6.635), (10, 23.209), (11, 24.725), (30, 50.892)] {
            assert!((chi2_99(k) - q).abs() < 0.01 * q, "χ²({k}) {}", chi2_99(k));
        }
        // t one-sided 99 %: 2.821 (9), 2.602 (15), 2.457 (30); two-sided 95 %: 2.262 (9).
        for (k, q) in [(9, 2.821), (15, 2.602), (30, 2.457)] {
            let t = student_t_99_one_sided(k);
            assert!((t - q).abs() < 0.01 * q, "t({k}) {t}");
        }
        assert!((student_t_975(9) - 2.262).abs() < 1e-3);
        assert!((student_t_975(40) - 2.021).abs() < 0.01);
    }

    #[test]
    fn bounded_minimisation_and_thinning() {
        let (x, _) = minimise(&mut |x| (x - 0.3).powi(2), 0.0, 1.0);
        assert!((x - 0.3).abs() < 1e-3, "{x}");
        let (x, _) = minimise(&mut |x| x, 0.0, 1.0);
        assert_eq!(x, 0.0, "minimum on the bound");
        assert_eq!(thin((0..10).collect(), 3), vec![0, 4, 8]);
        assert_eq!(thin(vec![1, 2], 5), vec![1, 2]);
    }
}

/// Series behind the report's figures.
#[derive(Debug, Clone, Default)]
pub struct PlotData {
    /// Worst windows of the nominal model: (t, measured tilt rate, predicted before, after).
    pub windows: Vec<Vec<(f64, f64, f64, f64)>>,
    /// (t, tilt-rate residual halfway through the horizon) before and after.
    pub residual_before: Vec<(f64, f64)>,
    pub residual_after: Vec<(f64, f64)>,
    /// (|θ1' − θ2'| at the window start, window NRMSE) before and after.
    pub speed_before: Vec<(f64, f64)>,
    pub speed_after: Vec<(f64, f64)>,
}

/// The accepted effects of a report as predictor parameters.
pub fn accepted_params(r: &Report, p: &Params) -> EffectParams {
    let mut e = EffectParams::default();
    for c in library(p) {
        if let Some(res) = r.effects.iter().find(|x| x.name == c.name && x.accepted)
            && let Some(v) = res.parameters.get(c.parameter)
        {
            (c.set)(&mut e, *v);
            for s in c.shape {
                if let Some(v) = res.parameters.get(s.parameter) {
                    (s.set)(&mut e, *v);
                }
            }
        }
    }
    e
}

/// Recomputes the series of the figures for a diagnosed log.
pub fn plot_data(log: &RunLog, params: &Params, o: &Options, r: &Report) -> PlotData {
    let d = Prepared::new(log, params);
    let m = Nominal::new(params);
    let h = ((o.horizon_s / d.dt).round() as usize).max(2);
    let after = accepted_params(r, params);
    let nominal = EffectParams::default();
    let mut p = PlotData::default();
    let stride = (d.len() / 2000).max(h / 5).max(1);
    let mut buf_b = Vec::with_capacity(h);
    let mut buf_a = Vec::with_capacity(h);
    for i in window_starts(&d, 0, d.len(), stride, h) {
        buf_b.clear();
        buf_a.clear();
        let sb = predict_window(&d, &m, &nominal, i, h, Some(&mut buf_b));
        let sa = predict_window(&d, &m, &after, i, h, Some(&mut buf_a));
        let k = (h / 2)
            .min(buf_b.len().saturating_sub(1))
            .min(buf_a.len().saturating_sub(1));
        if buf_b.is_empty() || buf_a.is_empty() {
            continue;
        }
        p.residual_before.push((d.t[i + k + 1], buf_b[k][1]));
        p.residual_after.push((d.t[i + k + 1], buf_a[k][1]));
        let rel = (d.x0[i][1] - d.x0[i][3]).abs();
        p.speed_before.push((rel, sb.total(&d.std)));
        p.speed_after.push((rel, sa.total(&d.std)));
    }
    for w in r.worst_windows.iter().take(3) {
        let i = d.t.partition_point(|&t| t < w.start_s);
        if i + 1 >= d.len() {
            continue;
        }
        buf_b.clear();
        buf_a.clear();
        predict_window(&d, &m, &nominal, i, h, Some(&mut buf_b));
        predict_window(&d, &m, &after, i, h, Some(&mut buf_a));
        let series = buf_b
            .iter()
            .zip(&buf_a)
            .enumerate()
            .map(|(j, (b, a))| {
                let y = d.y[i + j + 1][1];
                (d.t[i + j + 1], y, y - b[1], y - a[1])
            })
            .collect();
        p.windows.push(series);
    }
    p
}
