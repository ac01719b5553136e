//! Physics and control math of the two-wheeled robot of Bageant's thesis.
//!
//! Pure library code: no shared memory, no clock, no I/O except reading a parameter file.
//! State convention everywhere: x = [θ1, θ1', θ2, θ2'] with θ1 the absolute wheel angle
//! (positive rolling forward) and θ2 the body tilt (positive leaning forward); τ acts on the
//! wheels (+τ) and, as reaction, on the body (−τ).

/// The thesis as this project reads it: conventions, the corrected equations, the checked
/// numbers (`model/THESIS.md`).
#[doc = include_str!("../THESIS.md")]
pub mod thesis {}

pub mod dynamics;
pub mod effects;
pub mod feedback;
pub mod linear;
pub mod params;
pub mod poly;
pub mod rng;
pub mod runlog;
pub mod sensors;
pub mod tf;

pub use dynamics::{PlantModel, State};
pub use params::Params;

use std::fmt;

/// The one error type of the model crate.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelError {
    Io {
        path: String,
        message: String,
    },
    /// A TOML syntax or schema error (unknown field, wrong type), with its position.
    Parse {
        file: String,
        line: Option<usize>,
        message: String,
    },
    /// A value that parses but is physically impossible.
    Invalid {
        file: String,
        line: Option<usize>,
        field: String,
        message: String,
    },
    /// A numerical problem (uncontrollable model, Riccati equation without a solution, …).
    Numerical(String),
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::Io { path, message } => write!(f, "{path}: {message}"),
            ModelError::Parse {
                file,
                line,
                message,
            } => match line {
                Some(l) => write!(f, "{file}, line {l}: {message}"),
                None => write!(f, "{file}: {message}"),
            },
            ModelError::Invalid {
                file,
                line,
                field,
                message,
            } => match line {
                Some(l) => write!(f, "{file}, line {l}, field `{field}`: {message}"),
                None => write!(f, "{file}, field `{field}`: {message}"),
            },
            ModelError::Numerical(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for ModelError {}

/// 1-based line of `offset` in `text`.
pub fn line_of_offset(text: &str, offset: usize) -> usize {
    1 + text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
}

/// Formats a TOML deserialisation error as "FILE, line N: message" (the line computed from the
/// error's span in `text`).
pub fn toml_error(file: &str, text: &str, e: &toml::de::Error) -> ModelError {
    ModelError::Parse {
        file: file.to_string(),
        line: e.span().map(|s| line_of_offset(text, s.start)),
        message: e.message().trim().to_string(),
    }
}

/// 1-based line where the dotted key `path` (e.g. ["body", "body_mass_kg"]) is set in a TOML
/// document, for validation errors found after parsing. Understands `[table]` and
/// `[[array]]` headers and `key = value` lines; returns None when it cannot tell.
pub fn toml_line_of(text: &str, path: &[&str]) -> Option<usize> {
    let (key, tables) = path.split_last()?;
    let want_table = tables.join(".");
    let mut table = String::new();
    let mut last_hit = None;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if let Some(h) = line.strip_prefix("[[").and_then(|l| l.split("]]").next()) {
            table = h.trim().to_string();
            continue;
        }
        if let Some(h) = line.strip_prefix('[').and_then(|l| l.split(']').next()) {
            table = h.trim().to_string();
            continue;
        }
        if let Some((k, _)) = line.split_once('=') {
            let k = k.trim().trim_matches('"');
            let (full_table, k) = match k.rsplit_once('.') {
                Some((t, k)) if table.is_empty() => (t.to_string(), k),
                Some((t, k)) => (format!("{table}.{t}"), k),
                None => (table.clone(), k),
            };
            if k == *key && full_table == want_table {
                last_hit = Some(i + 1);
            }
        }
    }
    last_hit
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_line_of_finds_keys_in_tables_and_dotted_keys() {
        let text = "a = 1\n[run]\nrate_hz = 0\n[controller]\nlqr.q = 2\n";
        assert_eq!(toml_line_of(text, &["a"]), Some(1));
        assert_eq!(toml_line_of(text, &["run", "rate_hz"]), Some(3));
        assert_eq!(toml_line_of(text, &["controller", "lqr", "q"]), Some(5));
        assert_eq!(toml_line_of(text, &["run", "missing"]), None);
    }
}
