//! The launcher and supervisor of a twip launch, as a library: [`launch()`] runs a launch
//! file's component processes to the end and returns the run's [`Summary`]; the `twip` CLI
//! prints it. A program of its own can run launches the same way (the component executable
//! is [`Options::component_exe`]).
//!
//! - [`mod@launch`]: spawning, supervising (deaths, restarts, hung components), swaps,
//!   the lockstep gate, stopping in order, answering `ps` and `swap`;
//! - [`control`]: the control service (`twip swap`, `twip ps` ask the running launcher);
//! - [`introspect`]: a running launch seen from outside (its topics, samples, rates);
//! - [`summary`]: the live status line and the end-of-run summary, its exit code;
//! - [`stale`]: run directories, launch prefixes, and what dead launches left behind;
//! - [`teleop`]: a sender of velocity commands into a running launch (`twip teleop`).

mod child;
pub mod control;
pub mod error;
pub mod introspect;
pub mod launch;
pub mod stale;
pub mod summary;
pub mod teleop;

pub use error::LaunchError;
pub use launch::{Options, launch};
pub use summary::{Outcome, Summary};
