//! The split of a log by time into identification and held-out blocks, and the windows
//! each holds.

use crate::Options;
use crate::effects::EffectParams;
use crate::predictor::Predictor;
use crate::prepared::{Prepared, window_starts};
use crate::rigid::ErrorSums;

/// The window starts that identify, those held out (per block), and the block length.
pub(crate) struct Split {
    pub(crate) id: Vec<usize>,
    pub(crate) heldout_blocks: Vec<Vec<usize>>,
    /// Samples per block (the block of window start i is i / block_len).
    pub(crate) block_len: usize,
}

impl Split {
    /// One line for a report: how the log is split into blocks of `block_s` seconds.
    pub(crate) fn describe(&self, block_s: f64) -> String {
        format!(
            "alternating {block_s:.1} s blocks: even blocks identify ({} windows), odd blocks are held out ({} blocks)",
            self.id.len(),
            self.heldout_blocks.len()
        )
    }
}

pub(crate) fn split(d: &Prepared, o: &Options, horizon: usize, stride: usize) -> Split {
    let block_len = ((o.block_s / d.dt).round() as usize).max(horizon + 2 * d.half_width + 1);
    let (id, held) = alternating_blocks(d.len(), block_len, &|from, to| {
        window_starts(d, from, to, stride, horizon)
    });
    // Windows beyond these counts add little information (they overlap) and only cost time:
    // keep the fit's cost independent of the log's length.
    Split {
        id: thin_blocks(id, MAX_ID_WINDOWS),
        heldout_blocks: held
            .into_iter()
            .map(|b| thin(b, MAX_BLOCK_WINDOWS))
            .collect(),
        block_len,
    }
}

/// The blocks of a log of `n` samples, `block_len` each from sample 0, alternately
/// identifying (even blocks) and held out (odd ones), each as the window starts
/// `starts(from, to)` it holds. Both diagnoses split so. A block without windows is left out;
/// its parity still counts, so a block's role depends only on its time, and the block of a
/// window start i is i / `block_len`.
pub(crate) fn alternating_blocks(
    n: usize,
    block_len: usize,
    starts: &dyn Fn(usize, usize) -> Vec<usize>,
) -> (Vec<Vec<usize>>, Vec<Vec<usize>>) {
    let (mut id, mut held) = (vec![], vec![]);
    for (b, from) in (0..n).step_by(block_len.max(1)).enumerate() {
        let w = starts(from, (from + block_len).min(n));
        if w.is_empty() {
            continue;
        }
        if b % 2 == 0 {
            id.push(w);
        } else {
            held.push(w);
        }
    }
    (id, held)
}

const MAX_ID_WINDOWS: usize = 160;
const MAX_BLOCK_WINDOWS: usize = 15;

/// Whole blocks, spread evenly over the log, so that at most `max` windows remain: the
/// backlash observer then runs over the blocks kept only, where thinning the windows of
/// every block would leave it running over all of them. At least three blocks (the
/// confidence intervals cluster by block), their windows thinned too if they still hold
/// more than `max` (uneven or very long blocks).
pub(crate) fn thin_blocks(blocks: Vec<Vec<usize>>, max: usize) -> Vec<usize> {
    let total: usize = blocks.iter().map(Vec::len).sum();
    if total <= max {
        return blocks.into_iter().flatten().collect();
    }
    let per_block = total.div_ceil(blocks.len());
    let keep = (max / per_block).clamp(3.min(blocks.len()), blocks.len());
    let n = blocks.len();
    let chosen: std::collections::BTreeSet<usize> = (0..keep)
        .map(|j| {
            if keep == 1 {
                n / 2
            } else {
                (j * (n - 1) + (keep - 1) / 2) / (keep - 1)
            }
        })
        .collect();
    let kept = blocks
        .into_iter()
        .enumerate()
        .filter(|(b, _)| chosen.contains(b))
        .flat_map(|(_, w)| w)
        .collect();
    thin(kept, max)
}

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
    heldout_sums_by(p, &|_| *e, s, h)
}

/// [`heldout_sums`] with each held-out block's parameters `at(its windows)` (a drifting
/// effect's value at the block's time).
pub(crate) fn heldout_sums_by(
    p: &Predictor,
    at: &(dyn Fn(&[usize]) -> EffectParams + Sync),
    s: &Split,
    h: usize,
) -> (ErrorSums, Vec<f64>) {
    let mut total = ErrorSums::default();
    let mut per_block = vec![];
    for sums in each_block(&s.heldout_blocks, &|b| p.windows(&at(b), b, h)) {
        per_block.push(sums.total(&p.d.std));
        total.add(&sums);
    }
    (total, per_block)
}

/// `f` of each block, in order, the blocks split over two threads (this machine's cores)
/// when they hold 64 windows or more: a held-out block has a few windows, too few to split
/// one block's evaluation, and the held-out errors were evaluated on one core (a fifth of
/// a 60 s log's diagnosis). Each block's value is the one `f` gives alone.
pub(crate) fn each_block<T: Send>(
    blocks: &[Vec<usize>],
    f: &(dyn Fn(&[usize]) -> T + Sync),
) -> Vec<T> {
    let windows: usize = blocks.iter().map(Vec::len).sum();
    let run = |part: &[Vec<usize>]| part.iter().map(|b| f(b)).collect::<Vec<T>>();
    if windows < 64 || blocks.len() < 2 {
        return run(blocks);
    }
    // Halved by windows, not blocks: the blocks' window counts differ (disturbances).
    let mut seen = 0;
    let cut = blocks
        .iter()
        .position(|b| {
            seen += b.len();
            2 * seen >= windows
        })
        .map_or(blocks.len(), |k| k + 1)
        .min(blocks.len() - 1);
    let (a, b) = blocks.split_at(cut);
    std::thread::scope(|sc| {
        let h = sc.spawn(|| run(b));
        let mut out = run(a);
        out.extend(h.join().expect("held-out thread"));
        out
    })
}

/// The held-out error with each window's initial state corrected (the selection's), total
/// and per held-out block, each block's parameters `at(its windows)`.
pub(crate) fn held_by(
    proj: &crate::projection::InitProjection,
    p: &Predictor,
    s: &Split,
    at: &(dyn Fn(&[usize]) -> EffectParams + Sync),
) -> (f64, Vec<f64>) {
    let std = &p.d.std;
    let mut total = ErrorSums::default();
    let mut blocks = vec![];
    let block_sums = each_block(&s.heldout_blocks, &|b| {
        let mut sums = ErrorSums::default();
        for w in proj.window_sums(p, &at(b), b) {
            sums.add(&w);
        }
        sums
    });
    for sums in block_sums {
        blocks.push(sums.total(std));
        total.add(&sums);
    }
    (total.total(std), blocks)
}

/// The shortest log the diagnosis accepts, s: three identification and three held-out blocks.
pub fn min_log_s(o: &Options) -> f64 {
    6.0 * o.block_s
}

/// The share of the log's rows inside the disturbances found, when they are left out of the
/// fit (not with `--keep-disturbances`) and are a fifth of the log or more: enough to be why
/// too few windows remain.
fn disturbed_share(d: &Prepared, o: &Options) -> Option<f64> {
    let rows: usize = d.disturbances.iter().map(|(a, b)| b - a).sum();
    let share = rows as f64 / d.len().max(1) as f64;
    (!o.keep_disturbances && share >= 0.2).then_some(share)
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
            o.horizon_s + 2.0 * d.half_width as f64 * d.dt,
            min_log_s(o)
        )
    } else if let Some(disturbed) = disturbed_share(d, o).filter(|_| span_s >= min_log_s(o)) {
        // Long enough, but the windows that would have been are left out as disturbances:
        // "too short" alone would send the user looking for the wrong thing.
        format!(
            "too few prediction windows are left to diagnose: {} disturbances found ({:.0} % of \
             the log's {span_s:.1} s: pushes, impacts, or motion the model cannot follow) are \
             left out of the fit and the tests, and the rest make only {counts}. Look at the \
             log's tilt for what moves it; `--keep-disturbances` diagnoses it with them in",
            d.disturbances.len(),
            100.0 * disturbed,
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
    use super::{thin, thin_blocks};

    #[test]
    fn blocks_alternate_by_time_and_an_empty_one_keeps_its_parity() {
        // 35 samples in blocks of 10: [0, 10) identifies, [10, 20) holds out, [20, 30)
        // identifies, [30, 35) holds out. Block [10, 20) has no windows: left out, and
        // [20, 30) still identifies.
        let starts = |from: usize, to: usize| -> Vec<usize> {
            if from == 10 {
                vec![]
            } else {
                (from..to).step_by(3).collect()
            }
        };
        let (id, held) = super::alternating_blocks(35, 10, &starts);
        assert_eq!(id, vec![vec![0, 3, 6, 9], vec![20, 23, 26, 29]]);
        assert_eq!(held, vec![vec![30, 33]]);
    }

    #[test]
    fn blocks_split_over_two_threads_give_each_blocks_value_in_order() {
        // Uneven blocks, enough windows to be split: the values are the serial ones, in
        // the blocks' order (the held-out tests read them per block).
        let blocks: Vec<Vec<usize>> = (0..9)
            .map(|b| (0..3 + 5 * (b % 3)).map(|i| 100 * b + i).collect())
            .collect();
        assert!(blocks.iter().map(Vec::len).sum::<usize>() >= 64);
        let f = |b: &[usize]| (b[0], b.iter().map(|&i| (i as f64).sqrt()).sum::<f64>());
        let serial: Vec<(usize, f64)> = blocks.iter().map(|b| f(b)).collect();
        assert_eq!(super::each_block(&blocks, &f), serial);
        assert_eq!(super::each_block(&blocks[..1], &f), serial[..1]);
    }

    #[test]
    fn thinning_keeps_every_kth() {
        assert_eq!(thin((0..10).collect(), 3), vec![0, 4, 8]);
        // Whole blocks, the first and the last among them.
        let blocks: Vec<Vec<usize>> = (0..7).map(|b| vec![10 * b, 10 * b + 1]).collect();
        assert_eq!(thin_blocks(blocks.clone(), 6), vec![0, 1, 30, 31, 60, 61]);
        assert_eq!(thin_blocks(blocks.clone(), 14).len(), 14);
        // At least three blocks, their windows thinned when they hold more than asked for.
        assert_eq!(thin_blocks(blocks, 1), vec![0]);
        let uneven: Vec<Vec<usize>> = (0..7)
            .map(|b| {
                (0..if b % 2 == 0 { 60 } else { 10 })
                    .map(|i| 100 * b + i)
                    .collect()
            })
            .collect();
        assert!(thin_blocks(uneven, 100).len() <= 100);
        assert_eq!(thin(vec![1, 2], 5), vec![1, 2]);
    }
}
