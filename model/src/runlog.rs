//! The run-log format: one CSV row per control cycle, a header row, SI units. A real robot's
//! logs can be converted to it.
//!
//! | column | unit | required | meaning |
//! |---|---|---|---|
//! | `t` | s | yes | time of the cycle, strictly increasing |
//! | `voltage` | V | yes | voltage commanded to each motor |
//! | `tilt` | rad | yes | θ2 as measured from the accelerometer |
//! | `tilt_rate` | rad/s | yes | θ2' from the gyro |
//! | `encoder_angle` | rad | yes | wheel relative to body, θ1 − θ2, from the encoders |
//! | `torque_cmd` | N·m | no | torque the controller commanded |
//! | `battery_voltage` | V | no | supply voltage |
//!
//! Other columns are ignored. A reader keeps what it can: a row with a missing, non-numeric or
//! non-finite cell in a used column, a time that does not increase, or a truncated last line
//! is dropped and reported with its line and column; a missing required column or too few
//! usable rows is an error.

pub use crate::columns::{ColumnMap, ColumnSet};
use std::fmt::Write as _;

pub const REQUIRED: [&str; 5] = ["t", "voltage", "tilt", "tilt_rate", "encoder_angle"];
pub const OPTIONAL: [&str; 2] = ["torque_cmd", "battery_voltage"];

/// The run log's columns, for a [`ColumnMap`].
pub const COLUMNS: ColumnSet = ColumnSet {
    kind: "run log",
    required: &REQUIRED,
    optional: &OPTIONAL,
};

/// The map `s` (`t=#1*0.001,voltage=#6,…`) of another logger's columns to a run log's.
pub fn column_map(s: &str) -> Result<ColumnMap, String> {
    ColumnMap::parse(COLUMNS, s)
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogRow {
    pub t: f64,
    pub voltage: f64,
    pub tilt: f64,
    pub tilt_rate: f64,
    pub encoder_angle: f64,
    pub torque_cmd: Option<f64>,
    pub battery_voltage: Option<f64>,
}

/// A row the reader dropped, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    /// 1-based line in the file.
    pub line: usize,
    pub column: String,
    pub reason: String,
}

impl std::fmt::Display for Dropped {
    /// `line 12, column `tilt`: `nan` is not a finite number`, as reports list them.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "line {}, column `{}`: {}",
            self.line, self.column, self.reason
        )
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct RunLog {
    pub rows: Vec<LogRow>,
    pub dropped: Vec<Dropped>,
    pub has_torque_cmd: bool,
    pub has_battery_voltage: bool,
    /// The column separator found: ',' (written by twip), ';', a tab, or ' ' for whitespace.
    pub delimiter: char,
    /// The text started with a UTF-8 byte-order mark (removed).
    pub byte_order_mark: bool,
}

impl Default for RunLog {
    /// An empty log as twip writes them (comma-separated, no byte-order mark).
    fn default() -> Self {
        RunLog {
            rows: vec![],
            dropped: vec![],
            has_torque_cmd: false,
            has_battery_voltage: false,
            delimiter: ',',
            byte_order_mark: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum LogError {
    Empty,
    MissingColumn {
        column: String,
        /// Every column the reader needs, as named in the file.
        required: Vec<String>,
        found: Vec<String>,
        /// The header's line.
        line: usize,
        delimiter: &'static str,
    },
    TooShort {
        usable: usize,
        needed: usize,
        dropped: usize,
    },
}

impl std::fmt::Display for LogError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LogError::Empty => write!(f, "line 1: the log is empty (a header row is required)"),
            LogError::MissingColumn {
                column,
                required,
                found,
                line,
                delimiter,
            } => write!(
                f,
                "line {line}: required column `{column}` is missing (required: {}; found, \
                 separated by {delimiter}: {})",
                required.join(", "),
                found.join(", ")
            ),
            LogError::TooShort {
                usable,
                needed,
                dropped,
            } => write!(
                f,
                "only {usable} usable rows ({dropped} dropped); at least {needed} are needed"
            ),
        }
    }
}

/// The column separators a log may use; the one that finds the most required columns in the
/// header is taken (a tie goes to the comma).
const DELIMITERS: [u8; 3] = [b',', b';', b'\t'];

/// The byte offsets of a text's line breaks, to name the line of a record (csv's own line
/// count does not see the blank lines it skips). Built once: counting the breaks before each
/// record made reading a log quadratic in its length (6 s for 20 000 rows).
struct LineIndex<'a> {
    text: &'a str,
    breaks: Vec<usize>,
}

impl<'a> LineIndex<'a> {
    fn new(text: &'a str) -> Self {
        LineIndex {
            text,
            breaks: text
                .bytes()
                .enumerate()
                .filter(|(_, b)| *b == b'\n')
                .map(|(i, _)| i)
                .collect(),
        }
    }

    /// 1-based line of a record that starts at byte `at` (past any blank lines there).
    fn line_at(&self, at: u64) -> u64 {
        let text = self.text;
        let at = (at as usize).min(text.len());
        let start = text[at..].len() - text[at..].trim_start_matches(['\n', '\r']).len();
        1 + self.breaks.partition_point(|&b| b < at + start) as u64
    }
}

fn delimiter_name(d: u8) -> &'static str {
    match d {
        b';' => "semicolon",
        b'\t' => "tab",
        b' ' => "whitespace",
        _ => "comma",
    }
}

/// The required columns `map` derives in time (`d(…)`, `int(…)`), made over the rows kept.
fn derive_columns(table: &mut Table, map: &ColumnMap) {
    let t: Vec<f64> = table.rows.iter().map(|r| r.required[0]).collect();
    for k in 1..map.set.required.len() {
        if map.derivation(k) == crate::columns::Derive::None {
            continue;
        }
        let mut x: Vec<f64> = table.rows.iter().map(|r| r.required[k]).collect();
        map.derive(k, &t, &mut x);
        for (r, v) in table.rows.iter_mut().zip(x) {
            r.required[k] = v;
        }
    }
}

impl RunLog {
    /// How the text differed from the plain comma-separated form twip writes, for the user
    /// (`semicolon-separated, with a byte-order mark`); None when it did not.
    pub fn format_note(&self) -> Option<String> {
        let mut parts = vec![];
        if self.delimiter != ',' {
            parts.push(format!(
                "{}-separated",
                delimiter_name(self.delimiter as u8)
            ));
        }
        if self.byte_order_mark {
            parts.push("with a byte-order mark".to_string());
        }
        (!parts.is_empty()).then(|| parts.join(", "))
    }

    /// Parses log text; `min_rows` usable rows are required. A UTF-8 byte-order mark, quoted
    /// cells (`"t","voltage",…`) and a semicolon or tab delimiter are accepted, as exported by
    /// spreadsheets and other robots' loggers; [`RunLog::delimiter`] says which was found.
    pub fn parse(text: &str, min_rows: usize) -> Result<RunLog, LogError> {
        Self::parse_mapped(text, &ColumnMap::identity(COLUMNS), min_rows)
    }

    /// Parses another logger's text whose columns `map` names (`--columns`), each scaled by
    /// its factor to the run log's unit.
    pub fn parse_mapped(text: &str, map: &ColumnMap, min_rows: usize) -> Result<RunLog, LogError> {
        let mut table = Table::parse(text, &map.required_files(), &map.optional_files(), min_rows)?;
        for r in &mut table.rows {
            (r.required, r.optional) = map.combine(&r.required, &r.optional);
        }
        table.has_optional = map.present(&table.has_optional);
        derive_columns(&mut table, map);
        Ok(RunLog {
            rows: table
                .rows
                .iter()
                .map(|r| LogRow {
                    t: r.required[0],
                    voltage: r.required[1],
                    tilt: r.required[2],
                    tilt_rate: r.required[3],
                    encoder_angle: r.required[4],
                    torque_cmd: r.optional[0],
                    battery_voltage: r.optional[1],
                })
                .collect(),
            has_torque_cmd: table.has_optional[0],
            has_battery_voltage: table.has_optional[1],
            dropped: table.dropped,
            delimiter: table.delimiter,
            byte_order_mark: table.byte_order_mark,
        })
    }
}

/// One row of a [`Table`]: its required cells in the order asked for, and its optional
/// ones (None where the column is absent or the cell empty).
#[derive(Debug, Clone, PartialEq)]
pub struct TableRow {
    pub required: Vec<f64>,
    pub optional: Vec<Option<f64>>,
    /// 1-based line in the file.
    pub line: usize,
}

/// A CSV table of numbers with a time column first, read the way run logs are (the same
/// rules for byte-order marks, quoting, delimiters and bad rows): the reader of every log
/// kind (balancing logs, drive logs).
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub rows: Vec<TableRow>,
    pub dropped: Vec<Dropped>,
    /// Which optional columns the header has.
    pub has_optional: Vec<bool>,
    pub delimiter: char,
    pub byte_order_mark: bool,
}

/// A CSV reader of `text` with delimiter `d`: no header row of its own, ragged rows allowed,
/// cells trimmed.
fn csv_reader(text: &str, d: u8) -> csv::Reader<&[u8]> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .delimiter(d)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes())
}

/// The header: the first non-empty row, split by whichever delimiter finds the most of the
/// required columns; with its delimiter and line.
fn find_header(
    text: &str,
    required: &[&str],
    lines: &LineIndex,
) -> Result<(u8, Vec<String>, u64), LogError> {
    let header_of = |d: u8| -> Option<(Vec<String>, u64)> {
        let mut r = csv_reader(text, d);
        let mut rec = csv::StringRecord::new();
        while r.read_record(&mut rec).ok()? {
            if rec.iter().any(|c| !c.is_empty()) {
                let line = rec.position().map_or(1, |p| lines.line_at(p.byte()));
                return Some((rec.iter().map(str::to_string).collect(), line));
            }
        }
        None
    };
    let found = |names: &[String]| {
        required
            .iter()
            .filter(|r| names.iter().any(|n| n == *r))
            .count()
    };
    let mut best: Option<(u8, Vec<String>, u64)> = None;
    for d in DELIMITERS {
        if let Some((names, line)) = header_of(d)
            && best
                .as_ref()
                .is_none_or(|(_, b, _)| found(&names) > found(b))
        {
            best = Some((d, names, line));
        }
    }
    best.ok_or(LogError::Empty)
}

/// The text as the CSV reader takes it: comment lines (a first character `%`, as MATLAB and
/// a REGBOT write their header) blanked, and a whitespace-separated text (no comma,
/// semicolon or tab on any line) turned tab-separated. Line numbers are kept.
fn normalised(text: &str) -> (std::borrow::Cow<'_, str>, bool) {
    let comment = |l: &str| l.trim_start().starts_with('%');
    let has_comments = text.lines().any(comment);
    let data = || text.lines().filter(|l| !comment(l));
    let whitespace_separated = !data().any(|l| l.contains([',', ';', '\t']))
        && data().any(|l| l.split_whitespace().count() > 1);
    if !has_comments && !whitespace_separated {
        return (std::borrow::Cow::Borrowed(text), false);
    }
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let (body, end) = match line.strip_suffix('\n') {
            Some(b) => (b, "\n"),
            None => (line, ""),
        };
        if !comment(body) {
            if whitespace_separated {
                out.push_str(&body.split_whitespace().collect::<Vec<_>>().join("\t"));
            } else {
                out.push_str(body);
            }
        }
        out.push_str(end);
    }
    (std::borrow::Cow::Owned(out), whitespace_separated)
}

/// A file without a header row, its columns named `#1`, `#2`, … by position: the delimiter
/// that splits its first row into the most cells, and as many names as that row has cells.
fn positional_columns(text: &str) -> Result<(u8, Vec<String>, u64), LogError> {
    let first = text
        .lines()
        .find(|l| !l.trim().is_empty())
        .ok_or(LogError::Empty)?;
    let (d, cells) = DELIMITERS
        .iter()
        .map(|&d| (d, first.split(d as char).count()))
        .fold((b',', 0), |best, x| if x.1 > best.1 { x } else { best });
    Ok((d, (1..=cells).map(|k| format!("#{k}")).collect(), 0))
}

impl Table {
    /// Parses `text` with the columns `required` (the first is the time, which must
    /// increase) and `optional`, named as in the file; `min_rows` usable rows are required.
    pub fn parse<S: AsRef<str>>(
        text: &str,
        required: &[S],
        optional: &[S],
        min_rows: usize,
    ) -> Result<Table, LogError> {
        let required: Vec<&str> = required.iter().map(AsRef::as_ref).collect();
        let optional: Vec<&str> = optional.iter().map(AsRef::as_ref).collect();
        let bom = text.starts_with('\u{feff}');
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let (text, spaced) = normalised(text);
        let text = &*text;
        if text.trim().is_empty() {
            return Err(LogError::Empty);
        }
        let lines = LineIndex::new(text);
        let positional = !required.is_empty() && required.iter().all(|c| c.starts_with('#'));
        let (delimiter, names, header_line) = if positional {
            positional_columns(text)?
        } else {
            find_header(text, &required, &lines)?
        };
        let reader = |d: u8| csv_reader(text, d);
        let col = |n: &str| names.iter().position(|c| c == n);
        let mut req = vec![];
        for name in &required {
            req.push(col(name).ok_or_else(|| LogError::MissingColumn {
                column: name.to_string(),
                required: required.iter().map(|r| r.to_string()).collect(),
                found: names.clone(),
                line: header_line as usize,
                delimiter: delimiter_name(if spaced { b' ' } else { delimiter }),
            })?);
        }
        let opt: Vec<Option<usize>> = optional.iter().map(|n| col(n)).collect();
        let ends_with_newline = text.ends_with('\n');
        let mut log = Table {
            rows: vec![],
            dropped: vec![],
            has_optional: opt.iter().map(Option::is_some).collect(),
            delimiter: if spaced { ' ' } else { delimiter as char },
            byte_order_mark: bom,
        };
        let mut last_t = f64::NEG_INFINITY;
        let mut records = reader(delimiter).into_records().peekable();
        while let Some(rec) = records.next() {
            let Ok(rec) = rec else {
                // Only invalid UTF-8 fails here, and `text` is a str.
                continue;
            };
            let line_no = rec
                .position()
                .map_or(0, |p| lines.line_at(p.byte()) as usize);
            if line_no as u64 <= header_line || rec.iter().all(str::is_empty) {
                continue;
            }
            let is_last = records.peek().is_none();
            let cells: Vec<&str> = rec.iter().collect();
            if cells.len() < names.len() {
                let reason = if is_last && !ends_with_newline {
                    "truncated last line"
                } else {
                    "fewer cells than the header"
                };
                log.dropped.push(Dropped {
                    line: line_no,
                    column: names.get(cells.len()).cloned().unwrap_or_default(),
                    reason: reason.into(),
                });
                continue;
            }
            let mut bad = None;
            let mut num = |idx: usize| -> f64 {
                match cells[idx].parse::<f64>() {
                    Ok(v) if v.is_finite() => v,
                    _ => {
                        if bad.is_none() {
                            bad = Some((
                                names[idx].clone(),
                                format!("`{}` is not a finite number", cells[idx]),
                            ));
                        }
                        f64::NAN
                    }
                }
            };
            let row = TableRow {
                required: req.iter().map(|&i| num(i)).collect(),
                // An optional column may be empty in a row (not recorded there); a cell that
                // is there must be a finite number.
                optional: opt
                    .iter()
                    .map(|o| o.filter(|&i| !cells[i].is_empty()).map(&mut num))
                    .collect(),
                line: line_no,
            };
            if let Some((column, reason)) = bad {
                log.dropped.push(Dropped {
                    line: line_no,
                    column,
                    reason,
                });
                continue;
            }
            let t = row.required[0];
            if t <= last_t {
                log.dropped.push(Dropped {
                    line: line_no,
                    column: required[0].into(),
                    reason: if t == last_t {
                        format!("duplicated time {t}")
                    } else {
                        format!("time {t} goes back (previous {last_t})")
                    },
                });
                continue;
            }
            last_t = t;
            log.rows.push(row);
        }
        if log.rows.len() < min_rows {
            return Err(LogError::TooShort {
                usable: log.rows.len(),
                needed: min_rows,
                dropped: log.dropped.len(),
            });
        }
        Ok(log)
    }
}

/// The header row the writers produce.
pub fn header() -> &'static str {
    "t,voltage,tilt,tilt_rate,encoder_angle,torque_cmd\n"
}

/// Appends one row (full precision: Rust prints the shortest text that parses back to the
/// same f64, so a log re-read gives the same numbers). A row without a torque command leaves
/// that cell empty.
pub fn write_row(out: &mut String, r: &LogRow) {
    let _ = write!(
        out,
        "{},{},{},{},{},",
        r.t, r.voltage, r.tilt, r.tilt_rate, r.encoder_angle
    );
    if let Some(tau) = r.torque_cmd {
        let _ = write!(out, "{tau}");
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1e3..1e3f64,
            any::<f64>().prop_filter("finite", |v| v.is_finite()),
            Just(0.0),
            Just(-0.0),
            Just(f64::MIN_POSITIVE),
        ]
    }

    /// Logs as spreadsheets and other robots' loggers export them: a byte-order mark,
    /// quoted cells, a semicolon or tab delimiter. Each reads as the plain log does, and says
    /// which delimiter it found.
    #[test]
    fn exported_logs_read_like_plain_ones() {
        let plain = good(200);
        let want = RunLog::parse(&plain, 100).unwrap();
        assert_eq!(want.delimiter, ',');
        let quoted: String = plain
            .lines()
            .map(|l| {
                l.split(',')
                    .map(|c| format!("\"{c}\""))
                    .collect::<Vec<_>>()
                    .join(",")
                    + "\n"
            })
            .collect();
        for (text, delimiter) in [
            (format!("\u{feff}{plain}"), ','),
            (quoted.clone(), ','),
            (format!("\u{feff}{}", quoted.replace(',', ";")), ';'),
            (plain.replace(',', "\t"), '\t'),
            (plain.replace(',', " , "), ','),
        ] {
            let got = RunLog::parse(&text, 100).unwrap();
            assert_eq!(got.rows, want.rows, "{:?}", &text[..40]);
            assert_eq!(got.delimiter, delimiter);
            assert_eq!(
                got.format_note().is_some(),
                delimiter != ',' || text.starts_with('\u{feff}')
            );
            assert!(got.dropped.is_empty(), "{:?}", got.dropped);
        }
        // A header that is not one names what it found and how it split it.
        let err = RunLog::parse("time;volts\n1;2\n", 1)
            .unwrap_err()
            .to_string();
        assert!(err.contains("`t`") && err.contains("separated by"), "{err}");
        // Blank lines before the header: the header's own line is named.
        let err = RunLog::parse("\n\nt,voltage\n", 1).unwrap_err().to_string();
        assert!(err.starts_with("line 3:"), "{err}");
    }

    proptest! {
        // A fixed seed: the same cases on every run and machine (tests are deterministic).
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(2026),
            ..ProptestConfig::default()
        })]

        /// Whatever finite numbers a writer logs, the reader gives back exactly (bit for bit,
        /// −0 included), rows with and without a torque command alike.
        #[test]
        fn a_written_log_reads_back_exactly(
            rows in prop::collection::vec(
                (finite(), finite(), finite(), finite(), prop::option::of(finite())),
                1..40,
            ),
            dt in 1e-6..1.0f64,
        ) {
            let rows: Vec<LogRow> = rows
                .into_iter()
                .enumerate()
                .map(|(k, (voltage, tilt, tilt_rate, encoder_angle, torque_cmd))| LogRow {
                    t: (k as f64 + 1.0) * dt,
                    voltage,
                    tilt,
                    tilt_rate,
                    encoder_angle,
                    torque_cmd,
                    battery_voltage: None,
                })
                .collect();
            let mut text = String::from(header());
            for r in &rows {
                write_row(&mut text, r);
            }
            let log = RunLog::parse(&text, 1).unwrap();
            prop_assert!(log.dropped.is_empty(), "{:?}", log.dropped);
            prop_assert_eq!(log.rows.len(), rows.len());
            for (a, b) in log.rows.iter().zip(&rows) {
                let bits = |r: &LogRow| {
                    [r.t, r.voltage, r.tilt, r.tilt_rate, r.encoder_angle, r.torque_cmd.unwrap_or(1.5)]
                        .map(f64::to_bits)
                };
                prop_assert_eq!(bits(a), bits(b));
                prop_assert_eq!(a.torque_cmd.is_some(), b.torque_cmd.is_some());
            }
        }
    }

    fn good(n: usize) -> String {
        let mut s = String::from(header());
        for k in 0..n {
            write_row(
                &mut s,
                &LogRow {
                    t: k as f64 * 1e-3,
                    voltage: 0.1,
                    tilt: 0.01,
                    tilt_rate: -0.2,
                    encoder_angle: 1.5,
                    torque_cmd: Some(0.05),
                    battery_voltage: None,
                },
            );
        }
        s
    }

    #[test]
    fn written_logs_read_back_exactly() {
        let log = RunLog::parse(&good(10), 5).unwrap();
        assert_eq!(log.rows.len(), 10);
        assert!(log.dropped.is_empty() && log.has_torque_cmd && !log.has_battery_voltage);
        assert_eq!(log.rows[3].t, 0.003);
        assert_eq!(log.rows[3].torque_cmd, Some(0.05));
    }

    #[test]
    fn other_loggers_files_read_by_position_with_comments_and_whitespace() {
        // A header-less CSV (the Balboa 32U4's): ms clock, columns by position.
        let map =
            column_map("t=#1*0.001,voltage=#6,tilt=#3,tilt_rate=#5,encoder_angle=#2").unwrap();
        let csv = "24659,0.00,0.07,0.00,-0.26,0.72,0.00,2.00\n24669,0.10,0.06,0.00,-0.24,0.71,0.00,2.00\n";
        let log = RunLog::parse_mapped(csv, &map, 2).unwrap();
        assert_eq!(log.rows[1].t, 24.669);
        assert_eq!(log.rows[1].encoder_angle, 0.1);
        assert_eq!(log.rows[0].voltage, 0.72);
        // A `%`-commented, whitespace-separated text (a REGBOT's), per-wheel columns
        // averaged, a rate and an angle derived.
        let map = column_map(
            "t=#1,voltage=#2+#3*0.5,tilt=#4,tilt_rate=d(#4),encoder_angle=int(#5)*10,battery_voltage=#6",
        )
        .unwrap();
        let txt = "%% logfile\n%  1 time, 2 3 voltage left, right\n0.0  1.0 3.0  0.00 0.1 7.9\n0.5  2.0 2.0  0.01 0.3 7.8\n1.0 -1.0 -3.0 0.03 0.1 7.8\n";
        let log = RunLog::parse_mapped(txt, &map, 3).unwrap();
        assert_eq!(log.delimiter, ' ');
        assert_eq!(log.format_note().as_deref(), Some("whitespace-separated"));
        let v: Vec<f64> = log.rows.iter().map(|r| r.voltage).collect();
        assert_eq!(v, vec![2.0, 2.0, -2.0]);
        assert!((log.rows[1].tilt_rate - 0.03).abs() < 1e-12);
        assert!((log.rows[2].encoder_angle - 2.0).abs() < 1e-12);
        assert!(log.has_battery_voltage);
        assert_eq!(log.rows[0].battery_voltage, Some(7.9));
        // A bad row's line is the file's own, comments counted.
        let bad = txt.replace("0.5  2.0", "0.5  x");
        let log = RunLog::parse_mapped(&bad, &map, 2).unwrap();
        assert_eq!(log.dropped[0].line, 4, "{:?}", log.dropped);
    }

    #[test]
    fn missing_column_is_an_error_naming_it() {
        let e = RunLog::parse("t,voltage,tilt,encoder_angle\n0,0,0,0\n", 1).unwrap_err();
        assert!(e.to_string().contains("`tilt_rate`") && e.to_string().contains("line 1"));
    }

    #[test]
    fn bad_rows_are_dropped_with_line_and_column_and_the_rest_kept() {
        let mut s = good(6);
        s.push_str("0.006,0.1,nan,0,0,0\n"); // line 8: NaN tilt
        s.push_str("0.005,0.1,0,0,0,0\n"); // line 9: time goes back
        s.push_str("0.007,0.1,0,0,0,0\n"); // kept
        s.push_str("0.007,0.1,0,0,0,0\n"); // line 11: duplicated time
        s.push_str("0.008,0.1,0"); // line 12: truncated
        let log = RunLog::parse(&s, 3).unwrap();
        assert_eq!(log.rows.len(), 7);
        let d: Vec<(usize, &str)> = log
            .dropped
            .iter()
            .map(|d| (d.line, d.column.as_str()))
            .collect();
        assert_eq!(d, vec![(8, "tilt"), (9, "t"), (11, "t"), (12, "tilt_rate")]);
        assert_eq!(log.dropped[3].reason, "truncated last line");
        assert!(log.dropped[2].reason.contains("duplicated"));
    }

    #[test]
    fn too_short_logs_are_refused() {
        let e = RunLog::parse(&good(3), 100).unwrap_err();
        assert!(e.to_string().contains("only 3 usable rows"));
        assert_eq!(RunLog::parse("", 1).unwrap_err(), LogError::Empty);
    }
}
