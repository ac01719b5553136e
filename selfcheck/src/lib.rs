//! The checks of twip's estimators and diagnosis against generators that share no code with
//! the simulator (`twip-truthgen`) and against the simulator itself, as a library: the CLI
//! (`twip diagnose --self-check`, `twip bench --estimators`) and the integration tests call
//! them and read the same typed results.
//!
//! - [`balancing`]: the diagnosis's self-check on balancing logs with a withheld effect;
//! - [`drive`]: the same for single-axis drive logs (`--drive-cases`);
//! - [`estimators`]: every estimator scored against the truth on the same readings.

pub mod balancing;
pub mod drive;
pub mod estimators;
