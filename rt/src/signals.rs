//! SIGINT and SIGTERM as a flag that is set once and never cleared, the one handler every twip
//! process installs (the components, the launcher's benches, a bench's stage processes): a
//! stop asked for is never forgotten, and a blocking call without SA_RESTART returns EINTR so
//! its loop looks at the flag.

/// Set by SIGINT/SIGTERM (our handler, installed by [`catch_termination`]: the first
/// [`FdWaiter`](crate::waiter::FdWaiter) does it) and never
/// cleared: a stop asked for is never forgotten. iceoryx2's own record keeps only the last
/// signal caught and is cleared when read, so a SIGTERM followed by any other caught signal
/// was lost with it.
static TERMINATION: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_termination(_: libc::c_int) {
    TERMINATION.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// Installs the SIGINT/SIGTERM handler once (in place of iceoryx2's: the control loop's wait
/// is ours). No SA_RESTART: a blocked `ppoll` returns EINTR and the loop sees the flag.
pub fn catch_termination() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        for sig in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: a handler that only stores to an atomic is async-signal-safe; the
            // sigaction struct is plain data, zeroed then filled.
            unsafe {
                let mut sa: libc::sigaction = core::mem::zeroed();
                sa.sa_sigaction = on_termination as *const () as usize;
                libc::sigemptyset(&mut sa.sa_mask);
                libc::sigaction(sig, &sa, core::ptr::null_mut());
            }
        }
    });
}

/// Whether SIGINT or SIGTERM reached this process since its first wait was set up.
pub fn termination_requested() -> bool {
    TERMINATION.load(std::sync::atomic::Ordering::Relaxed)
}
