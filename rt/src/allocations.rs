//! Counting heap allocations, so that a run can show its control cycles allocate nothing.
//!
//! The `twip` binary installs [`CountingAllocator`] as its global allocator: the system
//! allocator plus one relaxed atomic increment per allocation (a few nanoseconds, on a path
//! that should not be taken in a cycle anyway). The harness reads [`allocations`] at the end
//! of every cycle and reports how many happened in the steady state (`FinalReport::
//! steady_allocations`). A process whose allocator is another one (an external executable
//! linking this crate) reports nothing rather than a false zero.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

/// The system allocator, counting allocations and reallocations.
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to the system allocator; the counters are plain
// atomics and allocate nothing.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        INSTALLED.store(true, Ordering::Relaxed);
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        INSTALLED.store(true, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations so far in this process, or `None` when [`CountingAllocator`] is not its
/// global allocator.
pub fn allocations() -> Option<u64> {
    INSTALLED
        .load(Ordering::Relaxed)
        .then(|| ALLOCATIONS.load(Ordering::Relaxed))
}

/// Cycles after which a component counts as warmed up: its buffers are sized, its ports
/// connected, its first status published.
pub const WARMUP_CYCLES: u64 = 1_000;

/// The steady state's allocations, watched cycle by cycle.
#[derive(Debug, Default, Clone, Copy)]
pub struct SteadyStateWatch {
    from: Option<(u64, u64)>,
    last: (u64, u64),
}

impl SteadyStateWatch {
    /// At the end of cycle `k` (one atomic load).
    pub fn cycle_done(&mut self, k: u64) {
        let Some(a) = allocations() else {
            return;
        };
        if self.from.is_none() && k >= WARMUP_CYCLES {
            self.from = Some((k, a));
        }
        self.last = (k, a);
    }

    /// (cycles watched, allocations in them) from the end of the warm-up to the last cycle.
    pub fn figures(&self) -> Option<SteadyAllocations> {
        let (k0, a0) = self.from?;
        Some(SteadyAllocations {
            cycles: self.last.0 - k0,
            allocations: self.last.1 - a0,
        })
    }
}

/// Heap allocations of a component's steady state.
#[derive(Debug, Default, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SteadyAllocations {
    pub cycles: u64,
    pub allocations: u64,
}
