//! What stops a diagnosis before it starts, by kind, so a caller can act on it (ask for a
//! longer log, convert a column, add excitation); each carries the message users see.

use std::fmt;

/// Why a log cannot be diagnosed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DiagnoseError {
    /// The time column is no control loop's clock: milliseconds read as seconds, or (a drive
    /// log) a step that is not even.
    TimeBase(String),
    /// A column's units are not the ones the diagnosis reads (degrees, millivolts, counts).
    Units(String),
    /// Sampled too slowly for the diagnosis (the message names the rate or length that would
    /// do).
    TooSlow(String),
    /// Too few rows, or too short for the split into identifying and held-out blocks.
    TooShort(String),
    /// Nothing to identify: no excitation, or a sensor that never moves.
    NothingToIdentify(String),
}

impl DiagnoseError {
    /// The message users see.
    pub fn message(&self) -> &str {
        match self {
            DiagnoseError::TimeBase(m)
            | DiagnoseError::Units(m)
            | DiagnoseError::TooSlow(m)
            | DiagnoseError::TooShort(m)
            | DiagnoseError::NothingToIdentify(m) => m,
        }
    }
}

impl DiagnoseError {
    /// The same kind, its message preceded by `context` (what was done to the log first).
    pub fn with_context(self, context: &str) -> DiagnoseError {
        let m = |m: String| format!("{context}; then: {m}");
        match self {
            DiagnoseError::TimeBase(s) => DiagnoseError::TimeBase(m(s)),
            DiagnoseError::Units(s) => DiagnoseError::Units(m(s)),
            DiagnoseError::TooSlow(s) => DiagnoseError::TooSlow(m(s)),
            DiagnoseError::TooShort(s) => DiagnoseError::TooShort(m(s)),
            DiagnoseError::NothingToIdentify(s) => DiagnoseError::NothingToIdentify(m(s)),
        }
    }
}

impl fmt::Display for DiagnoseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.message())
    }
}

impl std::error::Error for DiagnoseError {}

/// Callers whose errors are messages keep using `?`.
impl From<DiagnoseError> for String {
    fn from(e: DiagnoseError) -> String {
        e.message().to_string()
    }
}
