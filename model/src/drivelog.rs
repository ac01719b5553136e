//! The drive-log format: one axis of a drive (a motor with the wheels up, a test bench, a
//! linear axis), one CSV row per sample, a header row, SI units. Read with the run log's
//! rules (byte-order mark, quoting, delimiters, bad rows dropped with line and column).
//!
//! | column | unit | required | meaning |
//! |---|---|---|---|
//! | `t` | s | yes | time of the sample, strictly increasing |
//! | `voltage` | V | yes | the drive's command (what the controller output) |
//! | `position` | m or rad | yes | the encoder's position (units follow the parameter file) |
//! | `reference` | m or rad | no | the position set-point, when the log is closed-loop |
//!
//! Other names and units: a [`ColumnMap`] (`t=time,voltage=u,position=qm*0.001`) says
//! which column of the file is which, and by what factor it becomes the SI value.

use crate::runlog::{Dropped, LogError, Table};

pub const REQUIRED: [&str; 3] = ["t", "voltage", "position"];
pub const OPTIONAL: [&str; 1] = ["reference"];

/// Which column of a file holds each of the log's columns, and the factor to its unit.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnMap {
    /// (the log's column, the file's column, factor), one per column of [`REQUIRED`] and
    /// [`OPTIONAL`] in that order.
    entries: Vec<(&'static str, String, f64)>,
}

impl Default for ColumnMap {
    /// The file's columns have the log's names and units.
    fn default() -> Self {
        ColumnMap {
            entries: REQUIRED
                .iter()
                .chain(&OPTIONAL)
                .map(|c| (*c, c.to_string(), 1.0))
                .collect(),
        }
    }
}

impl std::str::FromStr for ColumnMap {
    type Err = String;

    /// `name=column[*factor]`, comma-separated, for any of the log's columns (the others
    /// keep their own names): `t=time_ms*0.001,position=qm`.
    fn from_str(s: &str) -> Result<Self, String> {
        let mut map = ColumnMap::default();
        let mut seen: Vec<&str> = vec![];
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let Some((name, rest)) = part.split_once('=') else {
                return Err(format!(
                    "`{part}`: expected NAME=COLUMN or NAME=COLUMN*FACTOR (NAME one of {})",
                    map.names().join(", ")
                ));
            };
            let name = name.trim();
            let (column, factor) = match rest.split_once('*') {
                Some((c, f)) => {
                    let f: f64 = f.trim().parse().map_err(|_| {
                        format!("`{part}`: the factor `{}` is not a number", f.trim())
                    })?;
                    if !(f.is_finite() && f != 0.0) {
                        return Err(format!("`{part}`: the factor must be finite and not 0"));
                    }
                    (c.trim(), f)
                }
                None => (rest.trim(), 1.0),
            };
            if column.is_empty() {
                return Err(format!("`{part}`: no column name after `=`"));
            }
            if seen.contains(&name) {
                return Err(format!("`{part}`: `{name}` is mapped twice"));
            }
            seen.push(name);
            let names = map.names();
            let Some(entry) = map.entries.iter_mut().find(|e| e.0 == name) else {
                return Err(format!(
                    "`{part}`: `{name}` is not a column of a drive log (one of {})",
                    names.join(", ")
                ));
            };
            entry.1 = column.to_string();
            entry.2 = factor;
        }
        Ok(map)
    }
}

impl ColumnMap {
    fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.0).collect()
    }

    /// What the map changes, for a report (`position = qm × 0.001`); empty when nothing.
    pub fn describe(&self) -> String {
        self.entries
            .iter()
            .filter(|(n, c, f)| c != n || *f != 1.0)
            .map(|(n, c, f)| {
                if *f == 1.0 {
                    format!("{n} = `{c}`")
                } else {
                    format!("{n} = `{c}` × {f}")
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// A drive log: time, command, position (and set-point) per sample.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DriveLog {
    pub t: Vec<f64>,
    pub voltage: Vec<f64>,
    pub position: Vec<f64>,
    pub reference: Option<Vec<f64>>,
    /// Each row's 1-based line in the file.
    pub line: Vec<usize>,
    pub dropped: Vec<Dropped>,
    /// The column separator found.
    pub delimiter: char,
    pub byte_order_mark: bool,
}

impl DriveLog {
    /// Parses drive-log text whose columns `map` names; `min_rows` usable rows are required.
    pub fn parse(text: &str, map: &ColumnMap, min_rows: usize) -> Result<DriveLog, LogError> {
        let n = REQUIRED.len();
        let files: Vec<&str> = map.entries.iter().map(|e| e.1.as_str()).collect();
        let table = Table::parse(text, &files[..n], &files[n..], min_rows)?;
        let f: Vec<f64> = map.entries.iter().map(|e| e.2).collect();
        let col =
            |i: usize| -> Vec<f64> { table.rows.iter().map(|r| r.required[i] * f[i]).collect() };
        // The set-point only when every kept row has it.
        let reference = (table.has_optional[0]
            && table.rows.iter().all(|r| r.optional[0].is_some()))
        .then(|| {
            table
                .rows
                .iter()
                .map(|r| r.optional[0].unwrap_or(0.0) * f[n])
                .collect()
        });
        Ok(DriveLog {
            t: col(0),
            voltage: col(1),
            position: col(2),
            reference,
            line: table.rows.iter().map(|r| r.line).collect(),
            dropped: table.dropped,
            delimiter: table.delimiter,
            byte_order_mark: table.byte_order_mark,
        })
    }

    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_column_map_renames_and_scales_columns() {
        let text = "time_ms;u;qm_mm\n0;1.5;10\n1;-2;20\n2;0;30\n";
        let map: ColumnMap = "t=time_ms*0.001, voltage=u, position=qm_mm*1e-3"
            .parse()
            .unwrap();
        let log = DriveLog::parse(text, &map, 3).unwrap();
        assert_eq!(log.t, vec![0.0, 0.001, 0.002]);
        assert_eq!(log.voltage, vec![1.5, -2.0, 0.0]);
        assert_eq!(log.position, vec![0.01, 0.02, 0.03]);
        assert_eq!(log.delimiter, ';');
        assert!(log.reference.is_none());
        assert_eq!(
            map.describe(),
            "t = `time_ms` × 0.001, voltage = `u`, position = `qm_mm` × 0.001"
        );
    }

    #[test]
    fn a_missing_column_names_the_files_column_and_what_it_found() {
        let map: ColumnMap = "position=qm".parse().unwrap();
        let e = DriveLog::parse("t,voltage,position\n0,0,0\n", &map, 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`qm`") && e.contains("required: t, voltage, qm") && e.contains("position"),
            "{e}"
        );
    }

    #[test]
    fn bad_maps_are_refused_with_what_is_wrong() {
        for (s, want) in [
            ("speed=v", "not a column of a drive log"),
            ("position", "expected NAME=COLUMN"),
            ("position=q*x", "not a number"),
            ("position=q*0", "not 0"),
            ("position=", "no column name"),
            ("position=a,position=b", "mapped twice"),
        ] {
            let e = s.parse::<ColumnMap>().unwrap_err();
            assert!(e.contains(want), "{s}: {e}");
        }
    }

    #[test]
    fn the_reference_is_kept_only_when_every_row_has_it() {
        let m = ColumnMap::default();
        let full = DriveLog::parse("t,voltage,position,reference\n0,1,2,3\n1,1,2,4\n", &m, 2);
        assert_eq!(full.unwrap().reference, Some(vec![3.0, 4.0]));
        let part = DriveLog::parse("t,voltage,position,reference\n0,1,2,3\n1,1,2,\n", &m, 2);
        assert_eq!(part.unwrap().reference, None);
    }
}
