//! Fuzz targets of twip's parsers (cargo-fuzz; needs a nightly toolchain). See `checks.rs`
//! for what each target asserts, and the README's "Fuzzing" for how to run them.

pub mod checks;
