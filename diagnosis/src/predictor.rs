//! The predictor: a prepared log and its nominal model, with the backlash observer's cache
//! (the only state that changes while fitting; it lives here, not in the prepared data).
//! Predicts one window or many for any effect parameters, with the gear gap's form when the
//! parameters have a gap and the rigid model's otherwise.

use crate::effects::EffectParams;
use crate::gear::{self, Pin, TrackCache};
use crate::prepared::Prepared;
use crate::rigid::{self, ErrorSums, Nominal};
use twip_model::Params;

pub struct Predictor<'a> {
    pub d: &'a Prepared,
    pub m: Nominal,
    tracks: TrackCache,
}

impl<'a> Predictor<'a> {
    /// The predictor of log `d` with the nominal model of `params`; the observer runs over the
    /// whole log until [`Predictor::set_blocks`] says otherwise.
    pub fn new(d: &'a Prepared, params: &Params) -> Self {
        Predictor {
            d,
            m: Nominal::new(params),
            tracks: TrackCache::default(),
        }
    }

    /// Runs the backlash observer per block of `block` samples, up to `last_start` into each
    /// (the split's blocks and their last window start), instead of over the whole log.
    pub fn set_blocks(&self, block: usize, last_start: usize) {
        self.tracks.set_blocks(block, last_start);
    }

    /// While the returned guard lives, every parameter set with the gap of `e` gets the
    /// observer's track for `e` (see `TrackCache::pin`).
    pub(crate) fn pin(&self, e: &EffectParams) -> Pin<'_> {
        self.tracks.pin(e)
    }

    /// Predicts one window from sample `i` over `horizon` steps; returns its error sums and
    /// the residuals at each step (into `resid` if given).
    pub fn window(
        &self,
        e: &EffectParams,
        i: usize,
        horizon: usize,
        resid: Option<&mut Vec<[f64; 3]>>,
    ) -> ErrorSums {
        if e.backlash > 0.0 {
            let rotor = self.rotor_estimate(e, i);
            gear::predict_window(self.d, &self.m, e, rotor, i, horizon, resid)
        } else {
            rigid::predict_window(self.d, &self.m, e, i, horizon, resid)
        }
    }

    /// The observer's estimate of a gear gap's rotor, (gap, gap rate), at sample `i`.
    pub(crate) fn rotor_estimate(&self, e: &EffectParams, i: usize) -> [f64; 2] {
        self.tracks.get(self.d, &self.m, e, &[i])[i]
    }

    /// [`Predictor::window`] of parameters with a gap (`e.backlash > 0`), the rotor starting
    /// at `rotor` = (gap, gap rate) instead of the observer's estimate.
    pub(crate) fn window_with_rotor(
        &self,
        e: &EffectParams,
        i: usize,
        horizon: usize,
        rotor: [f64; 2],
        resid: Option<&mut Vec<[f64; 3]>>,
    ) -> ErrorSums {
        gear::predict_window(self.d, &self.m, e, rotor, i, horizon, resid)
    }

    /// Computes the observer's estimates at all of `starts` at once (over both threads)
    /// before a loop predicts their windows one by one.
    pub fn prefetch(&self, e: &EffectParams, starts: &[usize]) {
        if e.backlash > 0.0 {
            self.tracks.get(self.d, &self.m, e, starts);
        }
    }

    /// Error sums over a set of windows (split over two threads: this machine's cores).
    pub fn windows(&self, e: &EffectParams, starts: &[usize], horizon: usize) -> ErrorSums {
        self.prefetch(e, starts);
        let run = |part: &[usize]| {
            let mut s = ErrorSums::default();
            for &i in part {
                s.add(&self.window(e, i, horizon, None));
            }
            s
        };
        if starts.len() < 64 {
            return run(starts);
        }
        let (a, b) = starts.split_at(starts.len() / 2);
        let (mut sa, sb) = std::thread::scope(|sc| {
            let h = sc.spawn(|| run(b));
            let sa = run(a);
            (sa, h.join().expect("prediction thread"))
        });
        sa.add(&sb);
        sa
    }
}
