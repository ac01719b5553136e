//! The transport benchmark behind `twip bench --transport`: the four stages of twip's
//! pipeline (sensor, estimator, controller, motor) as a bare chain of processes, the same
//! payload sizes and the same wake pattern (the source paced by an absolute timer, every other
//! stage woken by its input), over each transport of [`link::Transport`].
//!
//! It has no twip harness in it, on purpose: iceoryx2 event-driven here against twip's own
//! pipeline is what twip's harness costs. The chains' stages ([`hop`], [`link`], [`chain`])
//! need only `twip-rt`.
//!
//! Beside it, the other benches' measurements, each returning its figures for the CLI to
//! print: [`transports`] (the pipeline, the chains and the sweep, side by side),
//! [`pipeline`] (`twip bench`: realtime latency, lockstep speed) and [`diagnosis`]
//! (`twip bench --diagnosis`); [`launches`] runs a real launch for them.

pub mod chain;
pub mod diagnosis;
pub mod hop;
pub mod launches;
pub mod link;
pub mod pipeline;
pub mod transports;

pub use chain::{ChainResult, ChainSpec};
pub use link::Transport;
