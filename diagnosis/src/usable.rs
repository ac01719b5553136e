//! The part of a run log the model describes: a balancing robot, not one lying on the floor.
//! A real log often ends in a fall (the Balboa 32U4's last 0.3 s: the tilt from −0.19 to
//! 1.35 rad, the command at 28 V on a 7.2 V robot), and a fall is no sim-to-real gap: the
//! model of a balancing robot does not describe a body on the floor, and its windows would be
//! the worst of the log (fitted as a deadzone or a supply gain). The log is cut where the fall
//! began and the cut is reported.

use serde::{Deserialize, Serialize};
use twip_model::drivelog::DriveLog;
use twip_model::runlog::{LogRow, RunLog};

/// A fall: |θ2| past [`crate::Options::fall_cutoff_rad`], and where the log was cut.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fall {
    /// When |θ2| first passed the cut-off, s.
    pub at_s: f64,
    /// The tilt there, rad.
    pub tilt_rad: f64,
    /// The last row kept, s: where the tilt began its last uninterrupted run towards the
    /// fall.
    pub cut_at_s: f64,
    /// The rows left out (the fall, and whatever followed it: lying, a pick-up).
    pub rows_cut: usize,
    /// Their share of the log's span.
    pub share: f64,
}

impl Fall {
    /// One line for the report.
    pub fn describe(&self) -> String {
        format!(
            "the robot fell: |tilt| passed the cut-off at {:.3} s ({:+.2} rad); the log is cut at {:.3} s, where the tilt began its last uninterrupted run towards the fall: {} rows ({:.1} % of the log's span) left out",
            self.at_s,
            self.tilt_rad,
            self.cut_at_s,
            self.rows_cut,
            100.0 * self.share
        )
    }
}

/// The log up to its first fall (|tilt| > `cutoff`), and the fall; the log itself when it
/// has none. The cut goes back from the crossing while the tilt moved towards the fall
/// (equal steps included: a tilt printed with two decimals repeats), so that no prediction
/// window holds the fall's start.
pub fn cut_fall(log: &RunLog, cutoff: f64) -> (std::borrow::Cow<'_, RunLog>, Option<Fall>) {
    let rows = &log.rows;
    let Some(k) = rows.iter().position(|r| r.tilt.abs() > cutoff) else {
        return (std::borrow::Cow::Borrowed(log), None);
    };
    let s = rows[k].tilt.signum();
    let mut start = k;
    while start > 0 && s * (rows[start].tilt - rows[start - 1].tilt) >= 0.0 {
        start -= 1;
    }
    let span = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) if b.t > a.t => b.t - a.t,
        _ => 1.0,
    };
    let kept = start + 1;
    let fall = Fall {
        at_s: rows[k].t,
        tilt_rad: rows[k].tilt,
        cut_at_s: rows[start].t,
        rows_cut: rows.len() - kept,
        share: (rows[rows.len() - 1].t - rows[start].t) / span,
    };
    let mut cut = log.clone();
    cut.rows.truncate(kept);
    (std::borrow::Cow::Owned(cut), Some(fall))
}

/// The usable log: on its period's grid ([`regular`]), then up to its first fall
/// ([`cut_fall`]).
pub fn usable(log: &RunLog, cutoff: f64) -> (RunLog, Option<Fall>, Option<TimeBase>) {
    let (regular_log, time_base) = regular(log);
    let (cut, fall) = cut_fall(&regular_log, cutoff);
    (cut.into_owned(), fall, time_base)
}

/// The longest run of missing rows filled in, rows: a longer gap breaks the log there.
pub const MAX_FILLED_RUN: usize = 3;

/// How a log's time base was read: stamps off their sample, rows missing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimeBase {
    /// RMS of the stamps' distance from their place on the period's grid, s.
    pub jitter_rms_s: f64,
    /// The largest such distance, s.
    pub jitter_max_s: f64,
    /// Rows missing (steps of 2–4 periods), filled in.
    pub filled_rows: usize,
    /// The log's rows before filling.
    pub rows: usize,
}

impl TimeBase {
    pub fn describe(&self, dt: f64) -> String {
        let mut parts = vec![];
        if self.jitter_rms_s > 0.0 {
            parts.push(format!(
                "its time stamps jitter around the {:.2} ms period by {:.3} ms RMS (at most {:.3} ms): read as taken on the period's grid, not as gaps",
                dt * 1e3,
                self.jitter_rms_s * 1e3,
                self.jitter_max_s * 1e3
            ));
        }
        if self.filled_rows > 0 {
            parts.push(format!(
                "{} rows ({:.1} %) are missing in runs of at most {MAX_FILLED_RUN}: filled in, the command held (as the robot held it) and the measurements interpolated between their neighbours",
                self.filled_rows,
                100.0 * self.filled_rows as f64 / (self.rows + self.filled_rows).max(1) as f64
            ));
        }
        format!("the log's time base: {}", parts.join("; "))
    }
}

/// Each row's place on a grid of period `dt`: from the previous row's place, the nearest
/// whole number of periods its stamp is ahead (jitter of a few tenths of a period either side
/// makes steps of 0.4–1.6 periods, which taken one by one would read as gaps or lost rows);
/// the grid follows the stamps slowly (a logger's clock may run a little off). A stamp no
/// period or more than [`MAX_FILLED_RUN`] + 1 periods ahead starts a new stretch: a gap.
/// (grid times, grid indices, stretch starts, rows missing.)
fn places(t: &[f64], dt: f64) -> (Vec<f64>, Vec<usize>, Vec<usize>, usize) {
    let n = t.len();
    let mut grid_t = vec![0.0; n];
    let mut index = vec![0usize; n];
    let mut starts = vec![0usize];
    // A stretch's grid starts where its first rows' stamps are on average (its first stamp
    // is as far off its place as any: a grid started there misreads the next early stamp).
    let anchor = |k0: usize| {
        let m = (n - k0).min(32);
        (k0..k0 + m)
            .map(|j| t[j] - ((t[j] - t[k0]) / dt).round() * dt)
            .sum::<f64>()
            / m as f64
    };
    grid_t[0] = anchor(0);
    let mut filled = 0usize;
    for k in 1..n {
        let whole = ((t[k] - grid_t[k - 1]) / dt).round();
        if whole >= 1.0 && whole <= (MAX_FILLED_RUN + 1) as f64 {
            let place = grid_t[k - 1] + whole * dt;
            grid_t[k] = place + 0.05 * (t[k] - place);
            index[k] = index[k - 1] + whole as usize;
            filled += whole as usize - 1;
        } else {
            grid_t[k] = anchor(k);
            index[k] = index[k - 1] + 1;
            starts.push(k);
        }
    }
    (grid_t, index, starts, filled)
}

/// The period the stamps say: the least-squares slope of stamp against grid index, pooled
/// over the stretches (each about its own means); None with too few rows.
fn period(t: &[f64], index: &[usize], starts: &[usize]) -> Option<f64> {
    let mut bounds = starts.to_vec();
    bounds.push(t.len());
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for w in bounds.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b - a < 3 {
            continue;
        }
        let m = (b - a) as f64;
        let mi = (a..b).map(|k| index[k] as f64).sum::<f64>() / m;
        let mt = (a..b).map(|k| t[k]).sum::<f64>() / m;
        for k in a..b {
            let x = index[k] as f64 - mi;
            sxy += x * (t[k] - mt);
            sxx += x * x;
        }
    }
    (sxx > 0.0).then(|| sxy / sxx).filter(|p| *p > 0.0)
}

/// Where a log's stamps go on its period's grid ([`grid`]).
struct Grid {
    /// Each row's time on the grid, s.
    grid_t: Vec<f64>,
    /// Each row's place on the grid (a step of more than one is rows missing).
    index: Vec<usize>,
    /// The period, s.
    dt: f64,
    /// Rows missing, to be filled in.
    filled: usize,
    /// RMS and largest distance of the stamps from their places, s.
    rms: f64,
    max: f64,
}

/// The grid of stamps `t` (see [`regular`]); None when they need none (within 1 % of a
/// period of it, no row missing) or have no period.
fn grid(t: &[f64]) -> Option<Grid> {
    let n = t.len();
    if n < 3 {
        return None;
    }
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    if median.is_nan() || median <= 0.0 {
        return None;
    }
    // The grid at the median step, then again at the period the stamps say (the slope of
    // stamp against place over each stretch: a jittered log's median step is one of its
    // jittered steps, 3 % off on a ±0.3-period jitter, and a grid at it runs away).
    let (mut grid_t, mut index, mut starts, mut filled) = places(t, median);
    let dt = period(t, &index, &starts).unwrap_or(median);
    if dt != median {
        (grid_t, index, starts, filled) = places(t, dt);
    }
    // Each stretch's grid shifted onto its stamps' mean (it started from its first stamp,
    // which is as far off its place as any), and the stamps' distances from it.
    starts.push(n);
    let (mut sq, mut max) = (0.0f64, 0.0f64);
    for w in starts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let shift = (a..b).map(|k| t[k] - grid_t[k]).sum::<f64>() / (b - a) as f64;
        for k in a..b {
            grid_t[k] += shift;
            let off = t[k] - grid_t[k];
            sq += off * off;
            max = max.max(off.abs());
        }
    }
    let rms = (sq / n as f64).sqrt();
    if max <= 0.01 * dt && filled == 0 {
        return None;
    }
    Some(Grid {
        grid_t,
        index,
        dt,
        filled,
        rms,
        max,
    })
}

/// The log on its period's grid: within each stretch whose steps are 1 to
/// [`MAX_FILLED_RUN`] + 1 periods (to the nearest period), stamps are put on the grid (a stamp taken a few tenths of a period off its sample is no gap) and missing
/// rows filled (the command held, measurements interpolated). A longer or fractional step
/// stays a gap. The log itself, and None, when its stamps are within 1 % of a period of the
/// grid and no row is missing (a simulator's log is read as it is).
pub fn regular(log: &RunLog) -> (std::borrow::Cow<'_, RunLog>, Option<TimeBase>) {
    let rows = &log.rows;
    let n = rows.len();
    let t: Vec<f64> = rows.iter().map(|r| r.t).collect();
    let Some(g) = grid(&t) else {
        return (std::borrow::Cow::Borrowed(log), None);
    };
    let mut out = log.clone();
    out.rows = Vec::with_capacity(n + g.filled);
    g.fill(&t, &mut |k, missing, t| {
        let Some(f) = missing else {
            out.rows.push(LogRow { t, ..rows[k] });
            return;
        };
        let (p, q) = (&rows[k - 1], &rows[k]);
        let lerp = |a: f64, b: f64| a + f * (b - a);
        out.rows.push(LogRow {
            t,
            voltage: p.voltage,
            tilt: lerp(p.tilt, q.tilt),
            tilt_rate: lerp(p.tilt_rate, q.tilt_rate),
            encoder_angle: lerp(p.encoder_angle, q.encoder_angle),
            torque_cmd: p.torque_cmd,
            battery_voltage: p.battery_voltage,
        });
    });
    let stamps: Vec<f64> = out.rows.iter().map(|r| r.t).collect();
    match g.base(&stamps, n) {
        Some(base) => (std::borrow::Cow::Owned(out), Some(base)),
        None => (std::borrow::Cow::Borrowed(log), None),
    }
}

/// [`regular`] for a drive log: stamps on the period's grid, missing rows filled (the
/// command held, the position and the reference interpolated; a filled row's line is the
/// row's before it). A longer gap stays one, and the drive diagnosis refuses it.
pub fn regular_drive(log: &DriveLog) -> (std::borrow::Cow<'_, DriveLog>, Option<TimeBase>) {
    let n = log.t.len();
    let Some(g) = grid(&log.t) else {
        return (std::borrow::Cow::Borrowed(log), None);
    };
    let mut out = DriveLog {
        t: Vec::with_capacity(n + g.filled),
        voltage: Vec::with_capacity(n + g.filled),
        position: Vec::with_capacity(n + g.filled),
        reference: log
            .reference
            .as_ref()
            .map(|_| Vec::with_capacity(n + g.filled)),
        line: Vec::with_capacity(n + g.filled),
        dropped: log.dropped.clone(),
        delimiter: log.delimiter,
        byte_order_mark: log.byte_order_mark,
    };
    let line = |k: usize| log.line.get(k).copied().unwrap_or(k + 2);
    g.fill(&log.t, &mut |k, missing, t| {
        // A missing row: the command held from the row before, the rest interpolated.
        let held = if missing.is_some() { k - 1 } else { k };
        let value = |a: &[f64]| match missing {
            None => a[k],
            Some(f) => a[k - 1] + f * (a[k] - a[k - 1]),
        };
        out.t.push(t);
        out.voltage.push(log.voltage[held]);
        out.position.push(value(&log.position));
        if let (Some(r), Some(src)) = (out.reference.as_mut(), log.reference.as_ref()) {
            r.push(value(src));
        }
        out.line.push(line(held));
    });
    match g.base(&out.t, n) {
        Some(base) => (std::borrow::Cow::Owned(out), Some(base)),
        None => (std::borrow::Cow::Borrowed(log), None),
    }
}

impl Grid {
    /// Each row `k` of stamps `t` in order at its grid time (`each(k, None, t)`), the rows
    /// missing before it first (`each(k, Some(f), t)`: `f` of the way from row k − 1 to k).
    fn fill(&self, t: &[f64], each: &mut dyn FnMut(usize, Option<f64>, f64)) {
        let (grid_t, index) = (&self.grid_t, &self.index);
        for k in 0..t.len() {
            let on_grid = k > 0 && (grid_t[k] - t[k]).abs() < 0.5 * self.dt;
            if on_grid && index[k] > index[k - 1] + 1 {
                let gap = (index[k] - index[k - 1]) as f64;
                for j in 1..index[k] - index[k - 1] {
                    let f = j as f64 / gap;
                    each(k, Some(f), grid_t[k - 1] + f * (grid_t[k] - grid_t[k - 1]));
                }
            }
            each(k, None, grid_t[k]);
        }
    }

    /// The time base of a log of `rows` rows put on the grid, its stamps now `stamps`;
    /// None when its stamps are so far off that the grid cannot place them (jitter of nearly
    /// half a period either side): the log is then read as it is, its gaps as gaps.
    fn base(&self, stamps: &[f64], rows: usize) -> Option<TimeBase> {
        if stamps.windows(2).any(|w| w[1] - w[0] < 0.5 * self.dt) {
            return None;
        }
        Some(TimeBase {
            jitter_rms_s: if self.max > 0.01 * self.dt {
                self.rms
            } else {
                0.0
            },
            jitter_max_s: self.max,
            filled_rows: stamps.len() - rows,
            rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use twip_model::runlog::LogRow;

    fn log(tilts: &[f64]) -> RunLog {
        RunLog {
            rows: tilts
                .iter()
                .enumerate()
                .map(|(k, &tilt)| LogRow {
                    t: k as f64 * 0.01,
                    tilt,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        }
    }

    #[test]
    fn jittered_stamps_go_on_the_grid_and_missing_rows_are_filled() {
        let mut l = log(&[0.0; 200]);
        for (k, r) in l.rows.iter_mut().enumerate() {
            // ±0.3 of a period, and a ramp to interpolate.
            // splitmix64 of k: independent offsets, uniform in ±3 ms.
            let mut z = (k as u64 + 1).wrapping_mul(0x9E3779B97F4A7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^= z >> 31;
            let u = (z >> 11) as f64 / (1u64 << 53) as f64;
            r.t += 0.003 * (2.0 * u - 1.0);
            r.tilt = k as f64 * 1e-3;
            r.voltage = k as f64;
        }
        // Rows 50 and 120–121 lost, and a real gap (rows 150–169 gone).
        let kept: Vec<LogRow> = l
            .rows
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != 50 && !(120..122).contains(k) && !(150..170).contains(k))
            .map(|(_, r)| *r)
            .collect();
        l.rows = kept;
        let (g, base) = regular(&l);
        let base = base.expect("jitter and missing rows");
        assert_eq!(base.filled_rows, 3);
        // Uniform within ±3 ms: 1.73 ms RMS.
        assert!(
            (base.jitter_rms_s - 0.00173).abs() < 0.0004 && base.jitter_max_s < 0.005,
            "{base:?}"
        );
        assert_eq!(g.rows.len(), l.rows.len() + 3);
        // The filled row 50: its command held, its tilt interpolated, on the grid.
        let r50 = g.rows[50];
        assert_eq!(r50.voltage, 49.0);
        assert!((r50.tilt - 0.050).abs() < 1e-12);
        for w in g.rows[..150].windows(2) {
            assert!((w[1].t - w[0].t - 0.01).abs() < 1e-3, "{w:?}");
        }
        // The long gap stays one.
        assert!(g.rows.windows(2).any(|w| w[1].t - w[0].t > 0.15));
        assert!(base.describe(0.01).contains("jitter"));
        // Stamps ±0.45 of a period off: the grid cannot place them; the log is read as it is,
        // never with stamps out of order.
        let mut wild = log(&[0.0; 400]);
        for (k, r) in wild.rows.iter_mut().enumerate() {
            r.t += if k % 2 == 0 { 0.0045 } else { -0.0045 } * ((k % 7) as f64 / 6.0);
        }
        let (w, _) = regular(&wild);
        assert!(w.rows.windows(2).all(|p| p[1].t > p[0].t));
        // A simulator's log is read as it is.
        let exact = log(&[0.0; 50]);
        assert!(regular(&exact).1.is_none());
    }

    #[test]
    fn a_fall_is_cut_where_the_tilt_began_to_run_towards_it() {
        let l = log(&[0.0, -0.1, -0.19, -0.19, -0.1, 0.1, 0.5, 0.9, 1.3, 1.3]);
        let (cut, fall) = cut_fall(&l, 0.6);
        let fall = fall.expect("a fall");
        assert_eq!(fall.at_s, 0.07);
        // Back over the rise and the repeated -0.19 to where the tilt last moved away.
        assert_eq!(cut.rows.len(), 3);
        assert_eq!(fall.cut_at_s, 0.02);
        assert_eq!(fall.rows_cut, 7);
        assert!(fall.describe().contains("fell"));
        let upright = log(&[0.0, 0.3, -0.3]);
        let (same, none) = cut_fall(&upright, 0.6);
        assert!(none.is_none());
        assert_eq!(same.rows.len(), 3);
    }
}
