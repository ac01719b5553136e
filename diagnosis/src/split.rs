//! The split of a log by time into identification and held-out blocks, and the windows
//! each holds.

use crate::Options;
use crate::effects::EffectParams;
use crate::predictor::Predictor;
use crate::prepared::{INIT_HALF_WIDTH, Prepared, window_starts};
use crate::rigid::ErrorSums;

/// The window starts that identify, those held out (per block), and the block length.
pub(crate) struct Split {
    pub(crate) id: Vec<usize>,
    pub(crate) heldout_blocks: Vec<Vec<usize>>,
    /// Samples per block (the block of window start i is i / block_len).
    pub(crate) block_len: usize,
}

pub(crate) fn split(d: &Prepared, o: &Options, horizon: usize, stride: usize) -> Split {
    let block_len = ((o.block_s / d.dt).round() as usize).max(horizon + 2 * INIT_HALF_WIDTH + 1);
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
const MAX_BLOCK_WINDOWS: usize = 15;

/// Every k-th element so that at most `max` remain.
pub(crate) fn thin(v: Vec<usize>, max: usize) -> Vec<usize> {
    if v.len() <= max {
        return v;
    }
    let step = v.len().div_ceil(max);
    v.into_iter().step_by(step).collect()
}

/// The held-out error sums of `e`, and the total NRMSE of each held-out block.
pub(crate) fn heldout_sums(
    p: &Predictor,
    e: &EffectParams,
    s: &Split,
    h: usize,
) -> (ErrorSums, Vec<f64>) {
    let mut total = ErrorSums::default();
    let mut per_block = vec![];
    for b in &s.heldout_blocks {
        let sums = p.windows(e, b, h);
        per_block.push(sums.total(&p.d.std));
        total.add(&sums);
    }
    (total, per_block)
}

/// The shortest log the diagnosis accepts, s: three identification and three held-out blocks.
pub fn min_log_s(o: &Options) -> f64 {
    6.0 * o.block_s
}

/// Why a log has too few windows: too short overall, or cut into pieces too short for a
/// prediction window by gaps in time (dropped rows).
pub(crate) fn too_short(d: &Prepared, o: &Options, sp: &Split) -> String {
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
            o.horizon_s + 2.0 * INIT_HALF_WIDTH as f64 * d.dt,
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

#[cfg(test)]
mod tests {
    use super::thin;

    #[test]
    fn thinning_keeps_every_kth() {
        assert_eq!(thin((0..10).collect(), 3), vec![0, 4, 8]);
        assert_eq!(thin(vec![1, 2], 5), vec![1, 2]);
    }
}
