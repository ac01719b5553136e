//! The library half of the `twip` package: what the command-line tool and the integration
//! tests share, so that a test reads a summary or a self-check result as the same typed
//! struct the tool writes (a renamed field is a compile error, not a silent `null`).

pub mod drive_selfcheck;
pub mod estimators;
pub mod selfcheck;
