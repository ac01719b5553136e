//! The control loop's wait: a few descriptors at once with one `ppoll`, a nanosecond timeout
//! and no allocation; a process's death as a readable descriptor (pidfd); a bounded spin
//! before blocking.

use iceoryx2::prelude::*;
use std::time::Duration;

/// Spins until `arrived` or `budget_ns` have passed (`[ROLE.rt] spin_us`): an input that comes
/// within the budget is taken without the wake-up of a halted CPU; the wait that follows then
/// returns at once.
pub fn spin_for_input(arrived: impl Fn() -> bool, budget_ns: u64) {
    let until = crate::clock::monotonic_ns() + budget_ns;
    while !arrived() && crate::clock::monotonic_ns() < until {
        // SAFETY: sched_yield takes no arguments.
        unsafe { libc::sched_yield() };
    }
}

/// Why [`FdWaiter::wait`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// These descriptors (bit i: the i-th added) are readable.
    Ready(u32),
    TimedOut,
    /// SIGINT or SIGTERM reached the process.
    TerminationRequested,
    /// Any other EINTR (SIGSTOP then SIGCONT, a debugger attaching): no stop.
    Interrupted,
}

/// Waits on a few descriptors (listeners, a pidfd) at once with one `ppoll`: a timeout in
/// nanoseconds, so an input deadline needs no timer of its own, and no allocation. The
/// control loop's wait: iceoryx2 0.10's WaitSet allocates a Vec and makes an `fcntl` on every
/// wake and rounds its timeout up to whole milliseconds (measured on the stage loop: 3.0
/// allocations and 5 syscalls a cycle with it, against 1.0 and 3 with this).
#[derive(Debug)]
pub struct FdWaiter {
    fds: [libc::pollfd; FdWaiter::MAX],
    used: usize,
}

impl Default for FdWaiter {
    fn default() -> Self {
        crate::signals::catch_termination();
        FdWaiter {
            fds: [libc::pollfd {
                fd: -1,
                events: 0,
                revents: 0,
            }; FdWaiter::MAX],
            used: 0,
        }
    }
}

impl FdWaiter {
    const MAX: usize = 8;

    /// Adds a descriptor to wait on; returns its bit in [`Wake::Ready`]. The descriptor must
    /// outlive the waiter (its owner is kept beside it).
    pub fn add<F: FileDescriptorBased + ?Sized>(&mut self, f: &F) -> std::io::Result<u32> {
        if self.used == Self::MAX {
            return Err(std::io::Error::other(format!(
                "a wait on more than {} descriptors",
                Self::MAX
            )));
        }
        // SAFETY: the raw number only; the owner keeps the descriptor open (see above).
        let fd = unsafe { f.file_descriptor().native_handle() };
        self.fds[self.used] = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        self.used += 1;
        Ok(1 << (self.used - 1))
    }

    /// Waits up to `timeout_ns` for any descriptor to become readable.
    pub fn wait(&mut self, timeout_ns: u64) -> std::io::Result<Wake> {
        // A signal between this check and the ppoll waits out the timeout (at most a status
        // period); every later wait sees it.
        if crate::signals::termination_requested() {
            return Ok(Wake::TerminationRequested);
        }
        let ts = libc::timespec {
            tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: `used` initialised pollfds we own and a timespec on the stack; the signal
        // mask is left as it is (null).
        let n = unsafe {
            libc::ppoll(
                self.fds.as_mut_ptr(),
                self.used as libc::nfds_t,
                &ts,
                core::ptr::null(),
            )
        };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(if crate::signals::termination_requested() {
                    Wake::TerminationRequested
                } else {
                    Wake::Interrupted
                });
            }
            return Err(std::io::Error::other(format!("waiting (ppoll): {e}")));
        }
        if n == 0 {
            return Ok(Wake::TimedOut);
        }
        let mut ready = 0u32;
        for (i, p) in self.fds[..self.used].iter().enumerate() {
            // A hung-up or failed descriptor (a dead launcher's pidfd: POLLIN) counts as ready:
            // its owner finds out what happened.
            if p.revents != 0 {
                ready |= 1 << i;
            }
        }
        Ok(Wake::Ready(ready))
    }
}

/// A process file descriptor (pidfd_open(2)): readable once the process has exited, so a
/// wait wakes on a process's death instead of polling for it.
#[derive(Debug)]
pub struct PidFd(FileDescriptor);

impl PidFd {
    pub fn open(pid: u32) -> Option<PidFd> {
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
        if fd < 0 {
            return None;
        }
        FileDescriptor::new(fd as i32).map(PidFd)
    }

    /// poll(2): whether the process has exited, waiting at most `timeout`.
    pub fn wait_exited(&self, timeout: Duration) -> bool {
        let mut p = libc::pollfd {
            // SAFETY: the descriptor we own.
            fd: unsafe { self.0.native_handle() },
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd we own.
        unsafe { libc::poll(&mut p, 1, timeout.as_millis().min(i32::MAX as u128) as i32) > 0 }
    }
}

impl FileDescriptorBased for PidFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}

impl SynchronousMultiplexing for PidFd {}
