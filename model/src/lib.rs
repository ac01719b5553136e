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

pub mod columns;
pub mod drive;
pub mod drivelog;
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
pub mod turning;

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

/// 1-based line where the field at `path` is set in a TOML document, for validation errors
/// found after parsing: table keys, and for an array of tables the entry's index
/// (`["plant", "disturbance", "1", "torque_nm"]`). From the TOML parser's own spans, so
/// dotted keys, inline tables and the n-th `[[array]]` entry are all placed. When the field
/// itself is not written (a default, or an entry's missing key), the line of the deepest part
/// of the path that is; None when not even the first part is there.
pub fn toml_line_of<S: AsRef<str>>(text: &str, path: &[S]) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(text).ok()?;
    let mut table: &DeTable = doc.get_ref();
    let mut value: Option<&toml::Spanned<DeValue>> = None;
    let mut found = None;
    for seg in path {
        let seg = seg.as_ref();
        let next = match value.map(|v| v.get_ref()) {
            // Inside an array: the segment is an index.
            Some(DeValue::Array(items)) => {
                let item = seg.parse::<usize>().ok().and_then(|i| items.get(i));
                item.map(|v| (v.span(), v))
            }
            _ => table
                .iter()
                .find(|(k, _)| k.get_ref().as_ref() == seg)
                .map(|(k, v)| (k.span(), v)),
        };
        let Some((span, v)) = next else {
            break;
        };
        found = Some(line_of_offset(text, span.start));
        value = Some(v);
        if let DeValue::Table(t) = v.get_ref() {
            table = t;
        }
    }
    found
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
        // Not written (a default): the table that would hold it; nothing at all: none.
        assert_eq!(toml_line_of(text, &["run", "missing"]), Some(2));
        assert_eq!(toml_line_of(text, &["nowhere", "x"]), None);
    }

    /// The n-th entry of an array of tables, and keys inside inline tables: what a line
    /// scanner could not place (it pointed every push's error at the last push).
    #[test]
    fn toml_line_of_places_array_entries_and_inline_tables() {
        let text = "[[plant.disturbance]]\nat_s = 1.0\ntorque_nm = 1.0\n\n\
                    [[plant.disturbance]]\nat_s = 2.0\ntorque_nm = nan\n\n\
                    [[swap]]\nat_s = 3.0\nset = { torque_limit_nm = 2.0,\n  takeover_s = -1 }\n";
        assert_eq!(
            toml_line_of(text, &["plant", "disturbance", "0", "torque_nm"]),
            Some(3)
        );
        assert_eq!(
            toml_line_of(text, &["plant", "disturbance", "1", "torque_nm"]),
            Some(7)
        );
        assert_eq!(
            toml_line_of(text, &["swap", "0", "set", "takeover_s"]),
            Some(12)
        );
        assert_eq!(toml_line_of(text, &["swap", "0", "at_s"]), Some(10));
    }
}
