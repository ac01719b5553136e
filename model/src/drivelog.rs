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

pub use crate::columns::{ColumnMap, ColumnSet};
use crate::runlog::{Dropped, LogError, Table};

pub const REQUIRED: [&str; 3] = ["t", "voltage", "position"];
pub const OPTIONAL: [&str; 1] = ["reference"];

/// The drive log's columns, for a [`ColumnMap`].
pub const COLUMNS: ColumnSet = ColumnSet {
    kind: "drive log",
    required: &REQUIRED,
    optional: &OPTIONAL,
};

/// The map `s` (`t=time_ms*0.001,position=qm`) of a drive log's columns.
pub fn column_map(s: &str) -> Result<ColumnMap, String> {
    ColumnMap::parse(COLUMNS, s)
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
        let mut table = Table::parse(text, &map.required_files(), &map.optional_files(), min_rows)?;
        for r in &mut table.rows {
            (r.required, r.optional) = map.combine(&r.required, &r.optional);
        }
        let has_reference = map.present(&table.has_optional)[0];
        let col = |i: usize| -> Vec<f64> { table.rows.iter().map(|r| r.required[i]).collect() };
        let t = col(0);
        let derived = |i: usize| {
            let mut x = col(i);
            map.derive(i, &t, &mut x);
            x
        };
        // The set-point only when every kept row has it.
        let reference =
            (has_reference && table.rows.iter().all(|r| r.optional[0].is_some())).then(|| {
                table
                    .rows
                    .iter()
                    .map(|r| r.optional[0].unwrap_or(0.0))
                    .collect()
            });
        Ok(DriveLog {
            voltage: derived(1),
            position: derived(2),
            t,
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
        let map = column_map("t=time_ms*0.001, voltage=u, position=qm_mm*1e-3").unwrap();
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
        let map = column_map("position=qm").unwrap();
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
            let e = column_map(s).unwrap_err();
            assert!(e.contains(want), "{s}: {e}");
        }
    }

    #[test]
    fn the_reference_is_kept_only_when_every_row_has_it() {
        let m = ColumnMap::identity(COLUMNS);
        let full = DriveLog::parse("t,voltage,position,reference\n0,1,2,3\n1,1,2,4\n", &m, 2);
        assert_eq!(full.unwrap().reference, Some(vec![3.0, 4.0]));
        let part = DriveLog::parse("t,voltage,position,reference\n0,1,2,3\n1,1,2,\n", &m, 2);
        assert_eq!(part.unwrap().reference, None);
    }
}
