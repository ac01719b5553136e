//! Which column of another logger's file holds each of a log's columns, and by what factor
//! it becomes the SI value: `t=time_ms*0.001,position=qm` for a file with a header row,
//! `t=#1*0.001,voltage=#6` by position for one without (the Balboa 32U4's CSV, a REGBOT's
//! `%`-commented text). One map type for every log kind ([`ColumnSet`]): drive logs and
//! balancing run logs.
//!
//! A column may be a sum of the file's columns (`voltage=#8+#9*0.5`, the mean of a left and
//! a right motor's), and a log column the file does not hold may be derived from one it does:
//! `d(COLUMN)` its time derivative (central differences; a tilt rate from a tilt estimate),
//! `int(COLUMN)` its time integral (trapezoidal, from 0; a wheel angle from a wheel speed).
//! The factor applies last: `encoder_angle=int(#10+#11)*16.667` is the mean of two wheel
//! speeds in m/s over a 0.03 m radius, integrated.

/// The columns of one log kind: what a map may name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColumnSet {
    /// "drive log", "run log": in messages.
    pub kind: &'static str,
    pub required: &'static [&'static str],
    pub optional: &'static [&'static str],
}

/// Which column of a file holds each of the log's columns, and the factor to its unit.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnMap {
    pub set: ColumnSet,
    /// One per column of the set's required and optional ones, in that order.
    entries: Vec<Entry>,
}

/// What a log column is made of: the file's columns summed (`#N` the N-th, 1-based, of a
/// file without a header row), then derived, then scaled.
#[derive(Debug, Clone, PartialEq)]
struct Entry {
    name: &'static str,
    terms: Vec<String>,
    derive: Derive,
    factor: f64,
}

/// A log column derived from the file's in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Derive {
    /// As it is.
    None,
    /// Its time derivative.
    Rate,
    /// Its time integral from 0.
    Integral,
}

impl ColumnMap {
    /// The file's columns have the log's names and units.
    pub fn identity(set: ColumnSet) -> Self {
        ColumnMap {
            set,
            entries: set
                .required
                .iter()
                .chain(set.optional)
                .map(|c| Entry {
                    name: c,
                    terms: vec![c.to_string()],
                    derive: Derive::None,
                    factor: 1.0,
                })
                .collect(),
        }
    }

    /// `name=column[*factor]`, comma-separated, for any of the set's columns (the others
    /// keep their own names): `t=time_ms*0.001,position=qm`; a column `#N` by its position.
    pub fn parse(set: ColumnSet, s: &str) -> Result<Self, String> {
        let mut map = ColumnMap::identity(set);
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
            let (derive, inner) = if let Some(x) = column.strip_prefix("d(") {
                (Derive::Rate, x.strip_suffix(')'))
            } else if let Some(x) = column.strip_prefix("int(") {
                (Derive::Integral, x.strip_suffix(')'))
            } else {
                (Derive::None, Some(column))
            };
            let Some(inner) = inner else {
                return Err(format!("`{part}`: a `(` without its `)`"));
            };
            let terms: Vec<String> = inner.split('+').map(|t| t.trim().to_string()).collect();
            if terms.iter().any(String::is_empty) {
                return Err(format!("`{part}`: no column name after `=` or `+`"));
            }
            for column in &terms {
                if let Some(n) = column.strip_prefix('#')
                    && !n.parse::<usize>().is_ok_and(|n| n >= 1)
                {
                    return Err(format!(
                        "`{part}`: `{column}` is no column position (#1 is the first column)"
                    ));
                }
            }
            if name == set.required[0] && (derive != Derive::None || terms.len() > 1) {
                return Err(format!(
                    "`{part}`: the time column is one column of the file, scaled at most"
                ));
            }
            if derive != Derive::None && !set.required.contains(&name) {
                return Err(format!(
                    "`{part}`: only a required column can be derived (d(…), int(…)); `{name}` is optional"
                ));
            }
            if seen.contains(&name) {
                return Err(format!("`{part}`: `{name}` is mapped twice"));
            }
            seen.push(name);
            let names = map.names();
            let kind = map.set.kind;
            let Some(entry) = map.entries.iter_mut().find(|e| e.name == name) else {
                return Err(format!(
                    "`{part}`: `{name}` is not a column of a {kind} (one of {})",
                    names.join(", ")
                ));
            };
            entry.terms = terms;
            entry.derive = derive;
            entry.factor = factor;
        }
        let positional = map
            .required_files()
            .iter()
            .filter(|c| c.starts_with('#'))
            .count();
        if positional != 0 && !map.positional() {
            return Err(format!(
                "a file without a header row needs every required column by position (#N): {}",
                map.entries[..set.required.len()]
                    .iter()
                    .filter(|e| e.terms.iter().any(|t| !t.starts_with('#')))
                    .map(|e| format!("{}=#?", e.name))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        Ok(map)
    }

    fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.name).collect()
    }

    /// The file's columns the required ones are made of, in order (a sum's terms each).
    pub fn required_files(&self) -> Vec<&str> {
        self.entries[..self.set.required.len()]
            .iter()
            .flat_map(|e| e.terms.iter().map(String::as_str))
            .collect()
    }

    /// The file's columns the optional ones are made of, in order.
    pub fn optional_files(&self) -> Vec<&str> {
        self.entries[self.set.required.len()..]
            .iter()
            .flat_map(|e| e.terms.iter().map(String::as_str))
            .collect()
    }

    /// Every required column is named by position: the file has no header row.
    pub fn positional(&self) -> bool {
        self.required_files().iter().all(|c| c.starts_with('#'))
    }

    /// One row's log columns from its cells of [`Self::required_files`] and
    /// [`Self::optional_files`]: each sum scaled (derived columns are made over the whole log
    /// by [`Self::derive`]). An optional column is None when a term's cell is.
    pub fn combine(
        &self,
        required: &[f64],
        optional: &[Option<f64>],
    ) -> (Vec<f64>, Vec<Option<f64>>) {
        let n = self.set.required.len();
        let mut at = 0;
        let req = self.entries[..n]
            .iter()
            .map(|e| {
                let cells = &required[at..at + e.terms.len()];
                at += e.terms.len();
                // From the first term, not from 0: a lone -0.0 stays -0.0 (logs read back
                // bit-exactly).
                cells[1..].iter().fold(cells[0], |s, c| s + c) * e.factor
            })
            .collect();
        at = 0;
        let opt = self.entries[n..]
            .iter()
            .map(|e| {
                let cells = &optional[at..at + e.terms.len()];
                at += e.terms.len();
                cells[1..]
                    .iter()
                    .try_fold(cells[0]?, |s, c| c.map(|c| s + c))
                    .map(|s| s * e.factor)
            })
            .collect();
        (req, opt)
    }

    /// Which optional log columns the file has, from which of [`Self::optional_files`] it
    /// has: all of a sum's terms.
    pub fn present(&self, files: &[bool]) -> Vec<bool> {
        let mut at = 0;
        self.entries[self.set.required.len()..]
            .iter()
            .map(|e| {
                let all = files[at..at + e.terms.len()].iter().all(|b| *b);
                at += e.terms.len();
                all
            })
            .collect()
    }

    /// How the required column `k` is derived from the file's in time.
    pub fn derivation(&self, k: usize) -> Derive {
        self.entries[k].derive
    }

    /// Derives `x` (sampled at `t`) as column `k` says, in place.
    pub fn derive(&self, k: usize, t: &[f64], x: &mut [f64]) {
        derive(self.entries[k].derive, t, x);
    }

    /// What the map changes, for a report (`position = qm × 0.001`); empty when nothing.
    pub fn describe(&self) -> String {
        self.entries
            .iter()
            .filter(|e| e.terms != [e.name] || e.factor != 1.0 || e.derive != Derive::None)
            .map(|e| {
                let sum = e
                    .terms
                    .iter()
                    .map(|t| format!("`{t}`"))
                    .collect::<Vec<_>>()
                    .join(" + ");
                let sum = match e.derive {
                    Derive::None => sum,
                    Derive::Rate => format!("d/dt({sum})"),
                    Derive::Integral => format!("∫({sum}) dt"),
                };
                if e.factor == 1.0 {
                    format!("{} = {sum}", e.name)
                } else {
                    format!("{} = {sum} × {}", e.name, e.factor)
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// `x` (sampled at `t`) derived in time, in place: central differences (one-sided at the
/// ends), or the trapezoidal integral from 0.
pub fn derive(how: Derive, t: &[f64], x: &mut [f64]) {
    let n = x.len().min(t.len());
    match how {
        Derive::None => {}
        Derive::Rate if n >= 2 => {
            let orig = x[..n].to_vec();
            for (k, v) in x.iter_mut().enumerate().take(n) {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                *v = (orig[b] - orig[a]) / (t[b] - t[a]);
            }
        }
        Derive::Rate => x.iter_mut().for_each(|v| *v = 0.0),
        Derive::Integral => {
            let mut acc = 0.0;
            let mut prev = x.first().copied().unwrap_or(0.0);
            for (k, v) in x.iter_mut().enumerate().take(n) {
                if k > 0 {
                    acc += 0.5 * (*v + prev) * (t[k] - t[k - 1]);
                }
                prev = *v;
                *v = acc;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SET: ColumnSet = ColumnSet {
        kind: "test log",
        required: &["t", "x"],
        optional: &["y"],
    };

    #[test]
    fn positions_need_every_required_column_by_position() {
        let m = ColumnMap::parse(SET, "t=#1*0.001, x=#3").unwrap();
        assert!(m.positional());
        assert_eq!(m.required_files(), vec!["#1", "#3"]);
        let e = ColumnMap::parse(SET, "t=#1").unwrap_err();
        assert!(e.contains("x=#?"), "{e}");
        let e = ColumnMap::parse(SET, "t=#0,x=#2").unwrap_err();
        assert!(e.contains("no column position"), "{e}");
        let e = ColumnMap::parse(SET, "z=#1").unwrap_err();
        assert!(e.contains("not a column of a test log"), "{e}");
        let e = ColumnMap::parse(SET, "t=d(#1),x=#2").unwrap_err();
        assert!(e.contains("the time column is one column"), "{e}");
        let e = ColumnMap::parse(SET, "t=#1+#2,x=#2").unwrap_err();
        assert!(e.contains("the time column is one column"), "{e}");
        let e = ColumnMap::parse(SET, "y=int(c)").unwrap_err();
        assert!(e.contains("only a required column can be derived"), "{e}");
        let e = ColumnMap::parse(SET, "x=d(a").unwrap_err();
        assert!(e.contains("without its `)`"), "{e}");
    }

    #[test]
    fn sums_scale_and_derivations_make_the_columns() {
        let m = ColumnMap::parse(SET, "x=int(a+b)*0.5,y=c").unwrap();
        assert_eq!(m.required_files(), vec!["t", "a", "b"]);
        let (req, opt) = m.combine(&[1.0, 2.0, 4.0], &[Some(3.0)]);
        assert_eq!(req, vec![1.0, 3.0]);
        assert_eq!(opt, vec![Some(3.0)]);
        assert_eq!(m.derivation(1), Derive::Integral);
        let t = [0.0, 1.0, 2.0, 4.0];
        let mut x = [1.0, 1.0, 3.0, 3.0];
        derive(Derive::Integral, &t, &mut x);
        assert_eq!(x, [0.0, 1.0, 3.0, 9.0]);
        let mut x = [0.0, 1.0, 4.0, 8.0];
        derive(Derive::Rate, &t, &mut x);
        assert_eq!(x, [1.0, 2.0, 7.0 / 3.0, 2.0]);
        assert_eq!(m.describe(), "x = ∫(`a` + `b`) dt × 0.5, y = `c`");
    }
}
