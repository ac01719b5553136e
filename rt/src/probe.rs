//! The machine's own timing jitter, as a reference for the loop's: a bare periodic thread on
//! the loop's schedule ([`PeriodicSchedule`]: absolute CLOCK_MONOTONIC deadlines, a late
//! wake-up re-anchors), doing nothing but measure how late each wake-up is (as cyclictest
//! does). What the loop adds to these figures is the loop's; what the probe shows too is the
//! machine's (its timer, its scheduler, the other tenants of its cores).

use crate::clock::{PeriodicSchedule, monotonic_ns};
use crate::latency::{LatencyHistogram, LatencySummary};

/// What a probe measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeFigures {
    /// Its period, ns (the loop's).
    pub period_ns: u64,
    /// How long it ran, s.
    pub seconds: f64,
    /// Wake-ups: how far past its deadline each came, ns.
    pub wakeup: LatencySummary,
    /// Wake-ups later than half a period: a loop woken so late has half its period left for
    /// the sensor-to-motor chain.
    pub late_half_period: u64,
    /// Wake-ups more than a whole period late: the schedule skipped a cycle (re-anchored),
    /// as the plant's own overruns count.
    pub overruns: u64,
}

/// Runs the probe on the calling thread every `period_ns` for `seconds` (or until `stop()`),
/// and returns what it measured. Allocates once (the histogram), before the first wake-up.
pub fn probe(period_ns: u64, seconds: f64, stop: &dyn Fn() -> bool) -> ProbeFigures {
    let period_ns = period_ns.max(1);
    let mut hist = LatencyHistogram::new();
    let mut late_half_period = 0;
    let started = monotonic_ns();
    let end = started + (seconds.max(0.0) * 1e9) as u64;
    let mut schedule = PeriodicSchedule::start(period_ns);
    while schedule.deadline_ns() <= end && !stop() {
        schedule.sleep();
        let now = monotonic_ns();
        if now < schedule.deadline_ns() {
            // Woken early by a signal (EINTR): no wake-up to count; sleep again.
            continue;
        }
        let late = now - schedule.deadline_ns();
        hist.record(late);
        if 2 * late > period_ns {
            late_half_period += 1;
        }
        schedule.advance();
    }
    ProbeFigures {
        period_ns,
        seconds: (monotonic_ns() - started) as f64 * 1e-9,
        wakeup: hist.summary(),
        late_half_period,
        overruns: schedule.overruns,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_probe_wakes_once_a_period_and_counts_each_wake_up() {
        // 0.2 s at 1 kHz: one wake-up per deadline, at most 200 (fewer where a loaded
        // machine made the schedule skip cycles: no timing is asserted), their percentiles
        // in order.
        let f = super::probe(1_000_000, 0.2, &|| false);
        let w = f.wakeup;
        assert!((1..=200).contains(&w.count), "{f:?}");
        assert!(w.p50_ns <= w.p99_ns && w.p99_ns <= w.p999_ns && w.p999_ns <= w.max_ns);
        assert!(f.late_half_period <= w.count && f.seconds >= 0.19, "{f:?}");
        // It sleeps as the loop's periodic threads do: with 1 ns of timer slack.
        assert_eq!(crate::clock::timer_slack_ns(), 1);
        // Stopped at once: no wake-up.
        assert_eq!(super::probe(1_000_000, 10.0, &|| true).wakeup.count, 0);
    }
}
