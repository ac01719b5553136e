//! Offline control design and the thesis's analysis: what `twip design` and `twip reproduce`
//! compute. Pure library code over the same control laws, stages and plant the processes run
//! (no shared memory, no clock, no I/O).
//!
//! - [`analysis`]: a control law's closed-loop poles (design model, discretised, with
//!   back-EMF), stability and margins.
//! - [`thesis`]: the thesis's claims recomputed from the model, its pulse tests on the linear
//!   model and on the nonlinear robot, and the data of its figures.

pub mod analysis;
pub mod report;
pub mod thesis;
