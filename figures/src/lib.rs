//! Every figure twip draws, as SVG (plotters): what a person would rather look at than read.
//! Pure in, text out (or a file written); the CLI decides where they go.
//!
//! - [`thesis`]: the thesis's figures recomputed (`twip reproduce --out DIR`);
//! - [`html`]: the diagnosis's self-contained HTML reports (`twip diagnose --html`);
//! - [`drive`]: a driving run's top view, planned against driven (`twip launch --path-svg`);
//! - [`estimators`]: the estimator bench's tilt errors (`twip bench --estimators --svg`);
//! - [`transports`]: the transport bench's latencies (`twip bench --transport --svg`).

pub mod drive;
pub mod estimators;
pub mod html;
pub mod thesis;
pub mod transports;
