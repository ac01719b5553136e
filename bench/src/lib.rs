//! The transport benchmark behind `twip bench --transport`: the four stages of twip's
//! pipeline (sensor, estimator, controller, motor) as a bare chain of processes, the same
//! payload sizes and the same wake pattern (the source paced by an absolute timer, every other
//! stage woken by its input), over each transport of [`link::Transport`].
//!
//! It has no twip harness in it, on purpose: iceoryx2 event-driven here against twip's own
//! pipeline is what twip's harness costs.

pub mod chain;
pub mod hop;
pub mod link;

pub use chain::{ChainResult, ChainSpec};
pub use link::Transport;
