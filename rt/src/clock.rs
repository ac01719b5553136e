//! The clock of every stamp (CLOCK_MONOTONIC), process CPU time, and the absolute-deadline
//! schedule of periodic loops.

/// CLOCK_MONOTONIC now, ns (the clock of every `stamp_ns` and `origin_ns`; vDSO, no syscall).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time (user + system) this process has used, s.
pub fn process_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we own.
    let mut ru: libc::rusage = unsafe { core::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// The schedule of a periodic loop on absolute CLOCK_MONOTONIC deadlines (no drift: a late
/// wake-up does not delay the following ones). More than a whole period behind, it counts an
/// overrun and re-anchors instead of bursting cycles to catch up. The plant simulator's
/// realtime loop and every periodic source (a real sensor) keep time with it.
#[derive(Debug, Clone)]
pub struct PeriodicSchedule {
    next_ns: u64,
    period_ns: u64,
    pub overruns: u64,
}

impl PeriodicSchedule {
    /// The first deadline one period from now. The calling thread's timer slack is set to
    /// 1 ns first (see [`set_timer_slack_ns`]): the thread that keeps this schedule sleeps on it.
    pub fn start(period_ns: u64) -> Self {
        set_timer_slack_ns(1);
        PeriodicSchedule {
            next_ns: monotonic_ns() + period_ns,
            period_ns,
            overruns: 0,
        }
    }

    /// The next deadline, CLOCK_MONOTONIC ns.
    pub fn deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// Sleeps until the next deadline.
    pub fn sleep(&self) {
        sleep_until(self.next_ns);
    }

    /// The cycle's work is done: the next deadline.
    pub fn advance(&mut self) {
        let now = monotonic_ns();
        self.next_ns += self.period_ns;
        if now > self.next_ns {
            self.overruns += 1;
            self.next_ns = now + self.period_ns;
        }
    }
}

/// Sets the calling thread's timer slack (how late the kernel may fire its timers, to group
/// wake-ups), ns. A normal thread's default is 50 µs, and every `clock_nanosleep` then woke
/// 50 µs after its deadline on top of the machine's own latency: measured on this 2-core VM,
/// a C loop of 3 000 absolute-deadline wake-ups at 1 kHz read p50 71 µs / p99 101 µs / max
/// 499 µs at the default against 20 / 46 / 74 µs at 1 ns, and the bench's probe p50 71 µs
/// against 22 µs. (A SCHED_FIFO thread has none.) A child process inherits its parent
/// thread's slack. Returns whether the kernel took it.
pub fn set_timer_slack_ns(ns: u64) -> bool {
    // SAFETY: PR_SET_TIMERSLACK takes a value and changes only this thread's slack.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) == 0 }
}

/// The calling thread's timer slack, ns.
pub fn timer_slack_ns() -> u64 {
    // SAFETY: PR_GET_TIMERSLACK reads this thread's slack.
    unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) as u64 }
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns`.
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: clock_nanosleep reads the timespec we own; EINTR (a signal) just returns early,
    // and the caller checks for termination right after.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            core::ptr::null_mut(),
        )
    };
}
