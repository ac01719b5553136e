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
    /// The first deadline one period from now.
    pub fn start(period_ns: u64) -> Self {
        PeriodicSchedule {
            next_ns: monotonic_ns() + period_ns,
            period_ns,
            overruns: 0,
        }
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
