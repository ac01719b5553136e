//! The backlash candidate in its physical form, and the observer it needs.
//!
//! A gear gap between the motor rotor and the wheel: the rotor (reflected inertia
//! [`BACKLASH_ROTOR_INERTIA`] unless the parameter file states it) has its own state, flies
//! freely inside the gap under the motor torque, and drives the wheel through a
//! spring–damper contact at either end. The contact
//! is compliant because a real gear mesh is: after each impact the rotor rings against the
//! bodies (tens of Hz), and that ringing is much of what an accelerometer sees of a gap. A
//! rigid lock with plastic impacts left three quarters of a gap's prediction error in place.
//!
//! No sensor measures where in the gap the rotor is, and a window's prediction depends on
//! it: a rotor about to hit and one just leaving the face give opposite torques. So the gap
//! state at each window's start is estimated by [`gap_track`], a particle filter over the log
//! up to that sample (weighted by the readings up to it; the body states it uses are the
//! log's model-free initial-state estimates, which look ±40 ms around each sample). Its
//! evidence is the accelerometer: under voltage drive
//! its reading is linear in the torque reaching the wheel (the wheel's r·θ1'' moves the
//! measured tilt by about 0.025 rad per N·m on the thesis's robot), so it measures the
//! contact torque to a fraction of a newton-metre per sample. In flight the rotor's motion
//! is deterministic and the filter carries it; each contact it sees pulls the particles to
//! the face and speed the torque implies.
//!
//! The contact's stiffness and damping ratio are not in a parameter file; they are fitted
//! with the width (the candidate's "form", see `Candidate::shape`). The damping ratio sets
//! how the rotor bounces after an impact and has a narrow valley (±15 %), so it is searched
//! over its whole range first. The observer runs once per trial value, per block of the log
//! that the fit's windows need, from [`FILTER_WARMUP_S`] before the block; its random numbers
//! are hashes of (sample, particle), the same for every trial value, so that comparing two
//! values compares their physics and not two draws between far-apart values. Near each
//! other, the resampling's discrete picks still make the cost jitter (by up to about 2 %
//! for a relative change of 1e-6): the line searches' grids see the valley, their last
//! steps in the best cell partly the jitter.

use crate::effects::EffectParams;
pub use crate::effects::{
    BACKLASH_ROTOR_INERTIA, DAMPING_RATIO_RANGE, DAMPING_RATIO_START, STIFFNESS_RANGE,
    STIFFNESS_START,
};
use crate::prepared::{Prepared, window_end};
use crate::rigid::{Bodies, ErrorSums, HeldMass, InputChain, Nominal, record};
use std::sync::{Arc, Mutex};

/// Integration substeps per sample, in the predictor and the observer: the contact rings
/// at 300–1000 rad/s over the stiffness range, up to one radian per millisecond.
const PREDICT_SUBSTEPS: usize = 3;
const OBSERVER_SUBSTEPS: usize = 2;
/// Particles of the observer.
const PARTICLES: usize = 48;
/// The observer's model error, N·m: added to the accelerometer's noise (as a torque), it
/// keeps the filter from trusting the nominal model's torque balance to the last digit.
const TORQUE_MODEL_STD: f64 = 0.1;
/// Random walk of each particle per sample: gap rate (rad/s) and gap (rad).
const WALK_RATE: f64 = 0.02;
const WALK_GAP: f64 = 0.0002;
/// A reading further than this (χ², one degree of freedom) from every particle, with a
/// contact torque clearly measured, resets half of the particles onto the face that torque
/// implies (sensor resetting: the filter recovers from a contact it did not foresee).
const RESET_CHI2: f64 = 9.0;

/// The gap's contact: half-width, stiffness and damping.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GearContact {
    half: f64,
    k: f64,
    c: f64,
}

impl GearContact {
    pub(crate) fn new(m: &Nominal, e: &EffectParams) -> Self {
        // Damping from the ratio against the rotor in series with the bodies at upright.
        let j = m.rotor_inertia;
        let t = m.terms(e);
        let (h1, h2, h3) = (t.h1 - j, t.h2 - j, t.h3 + j);
        let g = (h1 + h2 + 2.0 * h3) / (h1 * h2 - h3 * h3);
        let inertia = 1.0 / (1.0 / j + g);
        let k = e.backlash_stiffness;
        GearContact {
            half: 0.5 * e.backlash,
            k,
            c: 2.0 * e.backlash_damping_ratio * (k * inertia).sqrt(),
        }
    }

    /// Damping of the contact, N·m·s/rad.
    pub fn damping(&self) -> f64 {
        self.c
    }

    /// Torque on the wheel for the rotor's offset from the wheel `gap` (rad, 0 in the middle
    /// of the gap) and its rate.
    #[inline]
    pub(crate) fn torque(&self, gap: f64, rate: f64) -> f64 {
        // No early return (the observer runs it over its particles in lockstep; the select
        // below compiles to a mask).
        let pen = (gap - self.half).max(0.0) + (gap + self.half).min(0.0);
        let damping = if pen != 0.0 { self.c * rate } else { 0.0 };
        // A contact pushes, never pulls: while the faces separate, the damping cannot make
        // the torque change sign.
        let f = self.k * pen + damping;
        if pen > 0.0 {
            f.max(0.0)
        } else if pen < 0.0 {
            f.min(0.0)
        } else {
            0.0
        }
    }
}

/// The contact damping, N·m·s/rad, of effect parameters `e` on the robot `m`.
pub fn contact_damping(m: &Nominal, e: &EffectParams) -> f64 {
    GearContact::new(m, e).damping()
}

/// Accelerations of the extended state [θ1, θ1', θ2, θ2', gap, gap'] (gap: rotor − wheel,
/// relative to the body): the bodies get the contact torque, the rotor the motor torque
/// (with back-EMF on its own speed) less the contact's.
#[allow(clippy::too_many_arguments)]
fn derivatives(
    body: &Bodies,
    mass: &HeldMass,
    gear: &GearContact,
    m: &Nominal,
    e: &EffectParams,
    x: &[f64; 6],
    u: f64,
) -> [f64; 6] {
    let w = x[1] - x[3];
    let tc = gear.torque(x[4], x[5]);
    let a = body.acc_held(mass, x, tc + Bodies::losses(e, m, w, 0.0));
    let rotor = (m.drive * u - e.back_emf * (x[5] + w) - tc) / m.rotor_inertia;
    [x[1], a.0, x[3], a.1, x[5], rotor - (a.0 - a.1)]
}

/// [`crate::rigid::predict_window`] with a gear gap: the bodies from the window's initial
/// state, the rotor from `rotor` = (gap, gap rate) at its start (the observer's estimate, see
/// [`TrackCache`], or a corrected one).
#[allow(clippy::too_many_arguments)]
pub(crate) fn predict_window(
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    rotor: [f64; 2],
    i: usize,
    horizon: usize,
    mut resid: Option<&mut Vec<[f64; 3]>>,
) -> ErrorSums {
    let end = window_end(d, i, horizon);
    let mut input = InputChain::warmed_to(d, e, i);
    let x0 = d.x0_for(e, i);
    let [g, gr] = rotor;
    let mut x = [x0[0], x0[1], x0[2], x0[3], g, gr];
    let body = Bodies::new(m, m.rotor_inertia, e);
    let gear = GearContact::new(m, e);
    let h = d.dt / PREDICT_SUBSTEPS as f64;
    let mut sums = ErrorSums::default();
    for k in i..end {
        let u = input.next(k);
        let mass = body.hold(x[2]);
        for _ in 0..PREDICT_SUBSTEPS {
            // Midpoint (RK2).
            let k1 = derivatives(&body, &mass, &gear, m, e, &x, u);
            let mut xm = x;
            for (a, b) in xm.iter_mut().zip(k1) {
                *a += 0.5 * h * b;
            }
            let k2 = derivatives(&body, &mass, &gear, m, e, &xm, u);
            for (a, b) in x.iter_mut().zip(k2) {
                *a += h * b;
            }
        }
        // The reading at the sample, from the exact accelerations there.
        let tc = gear.torque(x[4], x[5]);
        let a = body.acc(&x, tc + Bodies::losses(e, m, x[1] - x[3], 0.0));
        record(&mut sums, &mut resid, d.y[k + 1], body.measure(d, e, &x, a));
        if !x.iter().all(|v| v.is_finite()) {
            break;
        }
    }
    sums
}

/// The observer's estimates for recent effect parameters (a fit asks for the same ones for
/// its identification and held-out windows, from two threads). The observer runs per block
/// of the log (the split's blocks, see [`TrackCache::set_blocks`]), each from
/// [`FILTER_WARMUP_S`] before the block's start to its last window start, and only for the
/// blocks whose windows are asked for: a fit's windows lie in half of the blocks.
#[derive(Default)]
pub(crate) struct TrackCache(Mutex<Tracks>);

#[derive(Default)]
struct Tracks {
    /// Samples per block, and the last window start in a block (0: one block, the log).
    block: usize,
    last_start: usize,
    tracks: Vec<Entry>,
    /// The bodies' response for their effects (tilt offset, friction, gyro, mass terms).
    response: Option<([u64; 8], Arc<Response>)>,
    /// The parameters whose track stands for every set with their gap (see
    /// [`TrackCache::pin`]).
    pinned: Option<EffectParams>,
}

struct Entry {
    key: TrackKey,
    track: Track,
    /// How far into each block the estimates are computed (samples past its start).
    done: Vec<usize>,
}

fn gap_key(e: &EffectParams) -> [u64; 3] {
    [e.backlash, e.backlash_stiffness, e.backlash_damping_ratio].map(f64::to_bits)
}

fn track_key(e: &EffectParams) -> TrackKey {
    [
        e.back_emf,
        e.viscous,
        e.coulomb,
        e.deadzone,
        e.delay,
        e.lag,
        e.gyro_bias,
        e.tilt_offset,
        e.voltage_gain,
        e.backlash,
        e.backlash_stiffness,
        e.backlash_damping_ratio,
        e.body_mass_scale,
        e.com_distance_scale,
        e.accel_height_offset,
        e.gyro_scale,
    ]
    .map(f64::to_bits)
}

/// Puts back the pin it replaced on drop.
pub(crate) struct Pin<'a>(&'a TrackCache, Option<EffectParams>);

impl Drop for Pin<'_> {
    fn drop(&mut self) {
        self.0.lock().pinned = self.1.take();
    }
}

type TrackKey = [u64; 16];

/// (gap, gap rate) at every sample (where computed).
pub(crate) type Track = Arc<Vec<[f64; 2]>>;

const CACHED_TRACKS: usize = 4;

impl std::fmt::Debug for TrackCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TrackCache")
    }
}

impl TrackCache {
    fn lock(&self) -> std::sync::MutexGuard<'_, Tracks> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs the observer per block of `block` samples, up to `last_start` into each (the
    /// split's blocks and their last window start), instead of over the whole log.
    pub(crate) fn set_blocks(&self, block: usize, last_start: usize) {
        let mut c = self.lock();
        c.block = block;
        c.last_start = last_start.min(block.saturating_sub(1));
        c.tracks.clear();
    }

    /// While the returned guard lives, every parameter set with the gap of `e` gets the
    /// observer's track for `e`. Fitting another effect on top of a gap, the observer then
    /// runs once per fit rather than once per trial value: it sees that effect only through
    /// the rotor's flight between contacts, and the held-out evaluation after the fit runs it
    /// exactly again.
    pub(crate) fn pin(&self, e: &EffectParams) -> Pin<'_> {
        let previous = self.lock().pinned.replace(*e);
        Pin(self, previous)
    }

    /// The observer's estimate (gap, gap rate) for effect parameters `e`, computed at least
    /// at the samples `starts`.
    pub(crate) fn get(
        &self,
        d: &Prepared,
        m: &Nominal,
        e: &EffectParams,
        starts: &[usize],
    ) -> Track {
        // Held while computing: the other thread wants the same track and waits for it.
        let mut cache = self.lock();
        let e = match cache.pinned {
            Some(p) if gap_key(&p) == gap_key(e) => p,
            _ => *e,
        };
        let key = track_key(&e);
        let n = d.len();
        let (block, last_start) = match cache.block {
            0 => (n.max(1), n),
            b => (b, cache.last_start),
        };
        let blocks = n.div_ceil(block);
        let pos = match cache.tracks.iter().position(|t| t.key == key) {
            Some(p) => p,
            None => {
                if cache.tracks.len() >= CACHED_TRACKS {
                    cache.tracks.remove(0);
                }
                cache.tracks.push(Entry {
                    key,
                    track: Arc::new(vec![[f64::NAN; 2]; n]),
                    done: vec![0; blocks],
                });
                cache.tracks.len() - 1
            }
        };
        let entry = cache.tracks.remove(pos);
        // Blocks to compute, and how far: to the last window start, or further if asked
        // (the filter is causal, so running on changes none of the earlier estimates).
        let mut need: Vec<(usize, usize)> = vec![];
        for &i in starts {
            let (b, off) = (i / block, i % block);
            if off >= entry.done[b] {
                need.push((b, off.max(last_start) + 1));
            }
        }
        need.sort_unstable();
        let mut missing: Vec<(usize, usize)> = vec![];
        for (b, to) in need {
            match missing.last_mut() {
                Some(last) if last.0 == b => last.1 = last.1.max(to),
                _ => missing.push((b, to)),
            }
        }
        let mut entry = entry;
        if !missing.is_empty() {
            let body_key = [
                e.tilt_offset,
                e.viscous,
                e.coulomb,
                e.gyro_bias,
                e.body_mass_scale,
                e.com_distance_scale,
                e.accel_height_offset,
                e.gyro_scale,
            ]
            .map(f64::to_bits);
            let resp = match &cache.response {
                Some((k, r)) if *k == body_key => r.clone(),
                _ => {
                    let r = Arc::new(Response::new(d, m, &e));
                    cache.response = Some((body_key, r.clone()));
                    r
                }
            };
            let warm = (FILTER_WARMUP_S / d.dt).round() as usize;
            // Each block from its warm-up start (not before its segment's start) to its last
            // window start: the same estimates whichever blocks are asked for together.
            let run = |&(b, len): &(usize, usize)| {
                let start = b * block;
                let from = start.saturating_sub(warm).max(d.seg_start[start]);
                (
                    start,
                    filter(d, m, &e, &resp, from, start, (start + len).min(n)),
                )
            };
            let (ours, theirs): (Vec<_>, Vec<_>) =
                missing.iter().enumerate().partition(|(k, _)| k % 2 == 0);
            let results: Vec<(usize, Vec<[f64; 2]>)> = std::thread::scope(|sc| {
                let other = sc.spawn(|| theirs.iter().map(|(_, b)| run(b)).collect::<Vec<_>>());
                let mut r: Vec<_> = ours.iter().map(|(_, b)| run(b)).collect();
                r.extend(other.join().expect("observer thread"));
                r
            });
            let track = Arc::make_mut(&mut entry.track);
            for (start, est) in results {
                track[start..start + est.len()].copy_from_slice(&est);
            }
            for (b, len) in missing {
                entry.done[b] = entry.done[b].max(len);
            }
        }
        let track = entry.track.clone();
        cache.tracks.push(entry);
        track
    }
}

/// Standard normal samples for the particle filter, drawn once (deterministic).
fn normal_table() -> &'static [f64; 1024] {
    static TABLE: std::sync::OnceLock<[f64; 1024]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut rng = twip_model::rng::Rng::new(0x9a9);
        std::array::from_fn(|_| rng.gaussian())
    })
}

/// The observer's random numbers, each a hash of (sample, particle, use) rather than a
/// stream: two parameter sets see the same numbers (common random numbers), so the
/// difference of their costs is the parameters' and not the draw's — the fit's line searches
/// and the significance tests compare such differences.
#[derive(Clone, Copy)]
struct Noise {
    table: &'static [f64; 1024],
}

impl Noise {
    fn new() -> Self {
        Noise {
            table: normal_table(),
        }
    }
    #[inline]
    fn bits(k: usize, p: usize, tag: u64) -> u64 {
        // SplitMix64's finaliser over the three.
        let mut x = (k as u64)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add((p as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
            .wrapping_add(tag.wrapping_mul(0x1656_67B1_9E37_79F9));
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    }
    fn uniform(&self, k: usize, p: usize, tag: u64) -> f64 {
        (Self::bits(k, p, tag) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    #[inline]
    fn normal(&self, k: usize, p: usize, tag: u64) -> f64 {
        self.table[(Self::bits(k, p, tag) >> 54) as usize]
    }
}

/// The bodies' response at each sample to the torque on the wheel, from the initial-state
/// estimates: θ1'' − θ2'' and the accelerometer's reading, at zero contact torque and per
/// N·m of it. Only the body-side effects enter (not the gap's), so one serves a whole fit.
pub(crate) struct Response {
    rel: Vec<[f64; 2]>,
    reading: Vec<[f64; 2]>,
}

impl Response {
    fn new(d: &Prepared, m: &Nominal, e: &EffectParams) -> Self {
        let body = Bodies::new(m, m.rotor_inertia, e);
        let (rel, reading) = (0..d.len())
            .map(|k| {
                let x = &d.x0_for(e, k);
                let loss = Bodies::losses(e, m, x[1] - x[3], 0.0);
                let a0 = body.acc(x, loss);
                let a1 = body.acc(x, loss + 1.0);
                let r0 = body.measure(d, e, x, a0)[0];
                let r1 = body.measure(d, e, x, a1)[0];
                let g0 = a0.0 - a0.1;
                ([g0, (a1.0 - a1.1) - g0], [r0, r1 - r0])
            })
            .unzip();
        Response { rel, reading }
    }
}

/// Seconds the observer runs before a block's first sample (from nothing known: the
/// particles spread over the gap): enough for a few contacts to place the rotor.
pub const FILTER_WARMUP_S: f64 = 0.3;

/// The rotor's offset from the wheel and its rate, (gap, gap'), at every sample of the log:
/// the weighted mean of a particle filter run forward through each segment (each estimate
/// weighs the readings up to its own sample). Deterministic: the same log and parameters
/// give the same estimates.
pub fn gap_track(d: &Prepared, m: &Nominal, e: &EffectParams) -> Vec<[f64; 2]> {
    filter(d, m, e, &Response::new(d, m, e), 0, 0, d.len())
}

/// The filter from sample `from` to `to`, restarted at each segment start; the estimates
/// for samples `report..to`.
fn filter(
    d: &Prepared,
    m: &Nominal,
    e: &EffectParams,
    resp: &Response,
    from: usize,
    report: usize,
    to: usize,
) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0; 2]; to - report];
    let gear = GearContact::new(m, e);
    let h = d.dt / OBSERVER_SUBSTEPS as f64;
    let jr = m.rotor_inertia;
    let noise = Noise::new();
    let mut gap = [0.0; PARTICLES];
    let mut rate = [0.0; PARTICLES];
    let mut w = [1.0; PARTICLES];
    let mut lik = [0.0; PARTICLES];
    let mut tc_of = [0.0; PARTICLES];
    let mut k = from;
    while k < to {
        let seg_end = d.seg_end[k].min(to);
        // A segment starts with the rotor anywhere in the gap, at any speed near the wheel's.
        for p in 0..PARTICLES {
            gap[p] = (noise.uniform(k, p, 1) - 0.5) * 2.0 * gear.half;
            rate[p] = noise.normal(k, p, 2);
            w[p] = 1.0;
        }
        let mut input = InputChain::at(d, e, d.seg_start[k], k);
        loop {
            if k >= report {
                let total: f64 = w.iter().sum();
                let (mut g, mut r) = (0.0, 0.0);
                for p in 0..PARTICLES {
                    g += w[p] * gap[p];
                    r += w[p] * rate[p];
                }
                out[k - report] = [g / total, r / total];
            }
            if k + 1 >= seg_end {
                k += 1;
                break;
            }
            // Propagate to k + 1: the rotor against the bodies' response at k.
            let u = input.next(k);
            let x0 = d.x0_for(e, k);
            let wheel = x0[1] - x0[3];
            let [rel0, rel_gain] = resp.rel[k];
            let drive = (m.drive * u - e.back_emf * wheel) / jr - rel0;
            let (bemf, gain) = (e.back_emf / jr, 1.0 / jr + rel_gain);
            for _ in 0..OBSERVER_SUBSTEPS {
                for p in 0..PARTICLES {
                    let tc = gear.torque(gap[p], rate[p]);
                    rate[p] += h * (drive - bemf * rate[p] - gain * tc);
                    gap[p] += h * rate[p];
                }
            }
            k += 1;
            // The random walk, then the weight by the accelerometer at k: its reading is
            // base + slope·(contact torque).
            let [base, slope] = resp.reading[k];
            let var = d.noise[0].powi(2) + (slope * TORQUE_MODEL_STD).powi(2);
            // During a disturbance (a push moves the bodies, and with them the reading) the
            // reading says nothing about the contact: the particles fly on unweighed.
            let inv_var = if d.undisturbed(k, k + 1) {
                1.0 / var
            } else {
                0.0
            };
            let y = d.y[k][0] - base;
            let mut touching = 0.0;
            for p in 0..PARTICLES {
                let i = Noise::bits(k, p, 3);
                rate[p] += WALK_RATE * noise.table[(i >> 54) as usize];
                gap[p] += WALK_GAP * noise.table[((i >> 44) & 1023) as usize];
                let tc = gear.torque(gap[p], rate[p]);
                tc_of[p] = tc;
                touching += tc * tc;
                let res = y - slope * tc;
                lik[p] = res * res * inv_var;
            }
            let best = lik.iter().fold(f64::INFINITY, |a, &b| a.min(b));
            let touching = touching > 0.0;
            // With every particle in flight the reading tells them nothing apart; those in
            // flight share one likelihood.
            if touching {
                let free = exp_neg(0.5 * (y * y * inv_var - best));
                for p in 0..PARTICLES {
                    w[p] *= if tc_of[p] == 0.0 {
                        free
                    } else {
                        exp_neg(0.5 * (lik[p] - best))
                    };
                }
            }
            let measured = y / slope;
            let sd = var.sqrt() / slope.abs();
            if best > RESET_CHI2 && measured.abs() > 3.0 * sd {
                let keep = w.iter().cloned().fold(0.0, f64::max);
                for p in (0..PARTICLES).step_by(2) {
                    let pen = ((measured.abs() + sd * noise.normal(k, p, 4)) / gear.k).max(0.0);
                    gap[p] = measured.signum() * (gear.half + pen);
                    rate[p] = 0.3 * noise.normal(k, p, 5);
                    w[p] = keep;
                }
            }
            resample(&mut gap, &mut rate, &mut w, noise.uniform(k, 0, 6));
        }
    }
    out
}

/// e^−z for z ≥ 0 to 3e-6 relative (particle weights need no more), 0 beyond z = 40: the
/// library's exp dominated the observer's time.
#[inline]
fn exp_neg(z: f64) -> f64 {
    if z >= 40.0 {
        return 0.0;
    }
    // e^−z = 2^−(z·log2 e) = 2^−n · 2^−f, f in [0, 1): 2^−f by its series in f·ln 2.
    let t = z * std::f64::consts::LOG2_E;
    // Truncation is the floor here (t ≥ 0), and no library call.
    let n = t as i64 as f64;
    let x = -(t - n) * std::f64::consts::LN_2;
    let p = 1.0
        + x * (1.0
            + x * (0.5
                + x * (1.0 / 6.0
                    + x * (1.0 / 24.0 + x * (1.0 / 120.0 + x * (1.0 / 720.0 + x / 5040.0))))));
    p * f64::from_bits(((1023 - n as i64) as u64) << 52)
}

/// Systematic resampling when the effective sample size falls below half; the weights are
/// renormalised either way.
fn resample(
    gap: &mut [f64; PARTICLES],
    rate: &mut [f64; PARTICLES],
    w: &mut [f64; PARTICLES],
    offset: f64,
) {
    let total: f64 = w.iter().sum();
    if !(total > 0.0 && total.is_finite()) {
        w.fill(1.0);
        return;
    }
    let sq: f64 = w.iter().map(|v| v * v).sum();
    if total * total / sq >= 0.5 * PARTICLES as f64 {
        let s = 1.0 / total;
        w.iter_mut().for_each(|v| *v *= s);
        return;
    }
    let step = total / PARTICLES as f64;
    let mut pos = offset * step;
    let (mut acc, mut src) = (w[0], 0);
    let (old_gap, old_rate) = (*gap, *rate);
    for p in 0..PARTICLES {
        while pos > acc && src + 1 < PARTICLES {
            src += 1;
            acc += w[src];
        }
        gap[p] = old_gap[src];
        rate[p] = old_rate[src];
        pos += step;
    }
    w.fill(1.0);
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::Params;
    use twip_model::dynamics::{Inputs, PlantModel};
    use twip_model::effects::{Backlash, Effects, TruePlant};
    use twip_model::runlog::{LogRow, RunLog};

    /// A noise-free log of the thesis's robot with a gear gap, balanced by a state feedback
    /// with a square-wave excitation, and the true (gap, gap rate) at every sample.
    fn gapped_log(width: f64, k: f64, ratio: f64) -> (RunLog, Vec<[f64; 2]>) {
        let p = Params::thesis();
        let mut base = PlantModel::with_motors(&p);
        base.motor.as_mut().unwrap().ke = 0.0;
        let c = contact_damping(
            &Nominal::new(&p),
            &EffectParams {
                backlash_stiffness: k,
                backlash_damping_ratio: ratio,
                ..Default::default()
            },
        );
        let fx = Effects {
            backlash: Some(Backlash {
                width,
                rotor_inertia_kgm2: BACKLASH_ROTOR_INERTIA,
                contact_stiffness_nm_rad: k,
                contact_damping_nms: c,
            }),
            ..Default::default()
        };
        let plant = TruePlant::new(base, &fx);
        let dt = 1e-3;
        let sub = plant.substeps_needed(dt);
        let mut x: [f64; 6] = [0.0, 0.0, 0.01, 0.0, 0.0, 0.0];
        let (mut rows, mut truth) = (vec![], vec![]);
        for step in 0..8000 {
            let t = step as f64 * dt;
            let exc = if (t * 7.0) as i64 % 2 == 0 { 0.8 } else { -0.8 };
            let tau = (60.0 * x[2] + 10.0 * x[3] + 0.5 * x[1] + exc).clamp(-5.0, 5.0);
            let v = tau / (2.0 * 1.483 / 4.7);
            let u = Inputs {
                voltage_v: [v, v],
                ..Default::default()
            };
            let dx = plant.derivatives(&x, &u);
            let f = twip_model::sensors::specific_force_g(
                &p.sensors,
                p.body.gravity_m_s2,
                p.body.wheel_radius_m,
                dx[1],
                x[2],
                x[3],
                dx[3],
            );
            rows.push(LogRow {
                t,
                voltage: v,
                tilt: f.0.atan2(f.1),
                tilt_rate: x[3],
                encoder_angle: x[0] - x[2],
                torque_cmd: None,
                battery_voltage: None,
            });
            truth.push([x[4] - (x[0] - x[2]), x[5] - (x[1] - x[3])]);
            for _ in 0..sub {
                x = plant.rk4_step(&x, &u, dt / sub as f64);
            }
        }
        let log = RunLog {
            rows,
            dropped: vec![],
            has_torque_cmd: false,
            has_battery_voltage: false,
            ..Default::default()
        };
        (log, truth)
    }

    #[test]
    fn the_observer_finds_the_rotor_in_the_gap() {
        let (width, k, ratio) = (0.03, 1500.0, 0.3);
        let (log, truth) = gapped_log(width, k, ratio);
        let p = Params::thesis();
        let d = Prepared::new(&log, &p);
        let m = Nominal::new(&p);
        let e = EffectParams {
            backlash: width,
            backlash_stiffness: k,
            backlash_damping_ratio: ratio,
            ..Default::default()
        };
        let track = gap_track(&d, &m, &e);
        // After a second of warm-up (the filter starts knowing nothing), against the truth
        // and against the best guess without the filter (the middle of the gap).
        let errs = |f: &dyn Fn(usize) -> f64| {
            let mut v: Vec<f64> = (1000..truth.len())
                .map(|i| (f(i) - truth[i][0]).abs())
                .collect();
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[v.len() * 9 / 10])
        };
        let (median, p90) = errs(&|i| track[i][0]);
        let (blind, _) = errs(&|_| 0.0);
        assert!(
            median < 0.1 * blind && median < 1e-3,
            "median {median} (blind {blind})"
        );
        assert!(p90 < 0.2 * width, "90th percentile {p90}");
        // The gap rate too, where the rotor is pressed against a face.
        let mut rate: Vec<f64> = (1000..truth.len())
            .filter(|&i| truth[i][0].abs() > 0.5 * width)
            .map(|i| (track[i][1] - truth[i][1]).abs())
            .collect();
        rate.sort_by(f64::total_cmp);
        assert!(
            rate[rate.len() / 2] < 0.05,
            "rate error {}",
            rate[rate.len() / 2]
        );
    }

    #[test]
    fn the_observers_estimates_do_not_depend_on_what_was_asked_before() {
        // The cache runs the filter per block, for the blocks asked for, from a fixed
        // warm-up start: an estimate must be the same whichever starts came with it, in
        // whichever order, and whatever was computed before.
        let (log, _) = gapped_log(0.03, 1500.0, 0.3);
        let p = Params::thesis();
        let m = Nominal::new(&p);
        let e = EffectParams {
            backlash: 0.03,
            backlash_stiffness: 1500.0,
            backlash_damping_ratio: 0.3,
            ..Default::default()
        };
        let d1 = Prepared::new(&log, &p);
        let d2 = d1.clone();
        let (c1, c2) = (TrackCache::default(), TrackCache::default());
        c1.set_blocks(1000, 750);
        c2.set_blocks(1000, 750);
        let all: Vec<usize> = (40..7900).step_by(50).collect();
        let a = c1.get(&d1, &m, &e, &all);
        for &s in &all {
            assert!(a[s][0].is_finite() && a[s][1].is_finite(), "start {s}");
        }
        for s in [5000, 1500, 7140, 1940, 3340, 1990] {
            let b = c2.get(&d2, &m, &e, &[s]);
            assert_eq!(a[s], b[s], "start {s}");
        }
        // Enough other parameters in between to drop the first ones from the cache, then
        // the first ones again: the same estimates, computed afresh.
        let other = EffectParams {
            backlash: 0.02,
            ..e
        };
        for k in 0..CACHED_TRACKS {
            let w = EffectParams {
                backlash: 0.021 + 0.001 * k as f64,
                ..e
            };
            c2.get(&d2, &m, &w, &all[..20]);
        }
        let again = c2.get(&d2, &m, &e, &all);
        for &s in &all {
            assert_eq!(a[s], again[s], "start {s}");
        }
        // A different gap gives a different track (the cache is keyed by it).
        let b = c2.get(&d2, &m, &other, &[1500]);
        assert_ne!(a[1500], b[1500]);
    }

    #[test]
    fn correcting_the_rotors_start_never_costs_and_removes_the_observers_error() {
        // The assessment's rotor start is the best of the observer's and a search over the
        // gap: per window never worse than the observer's, and on a log with a gap clearly
        // better in total; without a gap it changes nothing.
        let (log, _) = gapped_log(0.03, 1500.0, 0.3);
        let p = Params::thesis();
        let d = Prepared::new(&log, &p);
        let pred = crate::predictor::Predictor::new(&d, &p);
        let horizon = 250;
        let weights = [0, 1, 2].map(|i| 1.0 / d.noise[i].powi(2).max(1e-18));
        let proj = crate::projection::InitProjection::new(&p, &d, horizon, weights, crate::X0_STD);
        let corrected = proj.rotor_corrected();
        let starts: Vec<usize> = (1500..7500).step_by(150).collect();
        let e = EffectParams {
            backlash: 0.03,
            backlash_stiffness: 1500.0,
            backlash_damping_ratio: 0.3,
            ..Default::default()
        };
        let (a, b) = (
            proj.window_costs(&pred, &e, &starts),
            corrected.window_costs(&pred, &e, &starts),
        );
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(y <= x, "window {}: {y} > {x}", starts[k]);
        }
        let (sa, sb) = (a.iter().sum::<f64>(), b.iter().sum::<f64>());
        assert!(sb < 0.9 * sa, "corrected {sb} vs the observer's {sa}");
        let none = EffectParams::default();
        assert_eq!(
            proj.window_costs(&pred, &none, &starts),
            corrected.window_costs(&pred, &none, &starts)
        );
    }

    #[test]
    fn a_remembered_cost_is_the_one_computed_for_those_parameters_and_windows() {
        // The projection remembers its costs: asked again, the same numbers; asked for other
        // windows or other parameters (a gap 1e-12 wider, a -0.0 for a 0.0), what a projection
        // that remembers nothing computes for them.
        let (log, _) = gapped_log(0.03, 1500.0, 0.3);
        let p = Params::thesis();
        let d = Prepared::new(&log, &p);
        let pred = crate::predictor::Predictor::new(&d, &p);
        let weights = [0, 1, 2].map(|i| 1.0 / d.noise[i].powi(2).max(1e-18));
        let proj = crate::projection::InitProjection::new(&p, &d, 250, weights, crate::X0_STD);
        let (a, b): (Vec<usize>, Vec<usize>) = (
            (1500..7500).step_by(150).collect(),
            (1500..7500).step_by(300).collect(),
        );
        let e = EffectParams {
            backlash: 0.03,
            backlash_stiffness: 1500.0,
            backlash_damping_ratio: 0.3,
            ..Default::default()
        };
        let wider = EffectParams {
            backlash: 0.03 + 1e-12,
            ..e
        };
        let signed = EffectParams { delay: -0.0, ..e };
        let first = proj.cost_and_sums(&pred, &e, &a);
        for (params, windows) in [(&e, &a), (&e, &b), (&wider, &a), (&signed, &a)] {
            let fresh = proj.clone().cost_and_sums(&pred, params, windows);
            let got = proj.cost_and_sums(&pred, params, windows);
            assert_eq!(got.0.to_bits(), fresh.0.to_bits());
            assert_eq!(got.1.sq, fresh.1.sq);
        }
        assert_ne!(proj.cost_and_sums(&pred, &e, &b).0, first.0);
        assert_ne!(proj.cost_and_sums(&pred, &wider, &a).0, first.0);
    }

    #[test]
    fn the_contact_pushes_only_outside_the_gap() {
        let p = Params::thesis();
        let e = EffectParams {
            backlash: 0.02,
            backlash_stiffness: 2000.0,
            backlash_damping_ratio: 0.4,
            ..Default::default()
        };
        let g = GearContact::new(&Nominal::new(&p), &e);
        assert_eq!(g.torque(0.0, 5.0), 0.0);
        assert_eq!(g.torque(0.0099, -5.0), 0.0);
        let c = g.damping();
        assert!((g.torque(0.011, 0.0) - 2.0).abs() < 1e-9);
        assert!((g.torque(-0.011, -1.0) - (-2.0 - c)).abs() < 1e-9);
        // ζ = 0.4 against the rotor in series with the bodies: c = 2ζ√(k·J_eff), J_eff just
        // under the rotor's own 0.02 kg·m².
        assert!(c > 2.0 * 0.4 * (2000.0f64 * 0.016).sqrt() && c < 2.0 * 0.4 * 40f64.sqrt());
    }

    #[test]
    fn the_fast_exponential_matches_the_library() {
        // A sweep: the worst case is a fraction of a power of two near 1.
        for i in 0..40_000 {
            let z = i as f64 * 1e-3;
            let (a, b) = (exp_neg(z), (-z).exp());
            assert!((a - b).abs() <= 3e-6 * b, "e^-{z}: {a} vs {b}");
        }
        assert_eq!(exp_neg(40.0), 0.0);
        assert_eq!(exp_neg(1e300), 0.0);
    }
}
