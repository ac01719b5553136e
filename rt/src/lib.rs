//! Small real-time utilities shared by every twip process, with no role logic in them: the
//! component harness, the launcher and the transport benchmark's stage processes all use
//! them, and the benchmark needs nothing else of the component crate.
//!
//! - [`clock`]: CLOCK_MONOTONIC (the clock of every stamp), process CPU time, the
//!   absolute-deadline schedule of periodic loops;
//! - [`latency`]: a fixed-size latency histogram that allocates nothing once made;
//! - [`probe`]: the machine's own wake-up jitter on the loop's schedule (cyclictest's idea);
//! - [`signals`]: SIGINT/SIGTERM as a flag set once and never cleared;
//! - [`waiter`]: one `ppoll` over a few descriptors, a pidfd, a bounded spin;
//! - [`allocations`]: the counting global allocator;
//! - [`resources`]: a launch's iceoryx2 configuration and its files (dead nodes, leftovers).

pub mod allocations;
pub mod clock;
pub mod latency;
pub mod probe;
pub mod resources;
pub mod signals;
pub mod waiter;
