//! Reading strength tables: CSV files with one row per filling factor (or per
//! run) and at least the columns `phi`, `strength_Pa`, `strength_std_Pa`,
//! `runs`. Sweep tables also carry `phi_std`, `n_c`, `method`, `variant`;
//! `variant` and `method` are kept for filtering, other extra columns are
//! ignored. Lines starting with `#` are comments.

use std::io::Read;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{CalibrationError, CellError, Result};

use crate::columns::{METHOD, PHI, RUNS, STRENGTH, STRENGTH_STD, VARIANT};

/// CSV text with `#` comment lines (and blank lines) removed, remembering the
/// original line number of every kept line so that errors point into the
/// user's file. (The csv crate's own comment handling does not count comment
/// lines between records.)
pub(crate) struct CommentFreeCsv {
    text: String,
    lines: Vec<u64>,
}

impl CommentFreeCsv {
    /// Strip comment and blank lines from `text`.
    pub(crate) fn new(text: &str) -> Self {
        let mut out = String::with_capacity(text.len());
        let mut lines = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let t = line.trim_start();
            if t.is_empty() || t.starts_with('#') {
                continue;
            }
            out.push_str(line);
            out.push('\n');
            lines.push(i as u64 + 1);
        }
        Self { text: out, lines }
    }

    /// Line in the original text of 1-based line `line` of the stripped text.
    pub(crate) fn original_line(&self, line: u64) -> u64 {
        let i = (line as usize).saturating_sub(1);
        self.lines.get(i).copied().unwrap_or(line)
    }

    /// A csv reader over the stripped text (header row first, fields trimmed).
    pub(crate) fn reader(&self) -> csv::Reader<&[u8]> {
        csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(self.text.as_bytes())
    }
}

/// One row of a strength table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrengthPoint {
    /// Filling factor φ (dimensionless), 0 < φ < 1.
    pub phi: f64,
    /// Mean strength over the runs, in Pa.
    pub strength_pa: f64,
    /// Sample standard deviation of the strength over the runs, in Pa (0 if unknown or one run).
    pub strength_std_pa: f64,
    /// Number of runs averaged into this row (≥ 1).
    pub runs: u32,
    /// Sample variant (e.g. `SC`, `BAM`), if the table has that column.
    pub variant: Option<String>,
    /// Measurement method, if the table has that column.
    pub method: Option<String>,
    /// 1-based line of the row in its file (comment lines counted), for error messages.
    pub line: u64,
}

impl StrengthPoint {
    /// Standard error of the mean strength, σ/√n, in Pa.
    pub fn std_error_pa(&self) -> f64 {
        self.strength_std_pa / f64::from(self.runs.max(1)).sqrt()
    }
}

/// Filling-factor filter `phi_min <= φ < phi_max`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PhiRange {
    /// Inclusive lower bound (dimensionless).
    pub phi_min: f64,
    /// Exclusive upper bound (dimensionless).
    pub phi_max: f64,
}

impl Default for PhiRange {
    /// φ < 0.5, the range of the fits in [P] §4–5.
    fn default() -> Self {
        Self {
            phi_min: 0.0,
            phi_max: 0.5,
        }
    }
}

impl PhiRange {
    /// No filtering (0 ≤ φ < 1).
    pub const ALL: PhiRange = PhiRange {
        phi_min: 0.0,
        phi_max: 1.0,
    };

    /// True when `phi_min <= phi < phi_max`.
    pub fn contains(&self, phi: f64) -> bool {
        phi >= self.phi_min && phi < self.phi_max
    }
}

/// A strength table: the rows of one CSV file (or built in memory).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StrengthTable {
    /// Where the rows came from (file path or a label such as `<input>`).
    pub source: String,
    /// The rows, in file order.
    pub points: Vec<StrengthPoint>,
}

impl StrengthTable {
    /// Read a strength table from a CSV file.
    pub fn read_csv(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| CalibrationError::io(path, e))?;
        Self::from_csv_reader(file, &path.display().to_string())
    }

    /// Read a strength table from any reader; `source` names it in errors.
    pub fn from_csv_reader<R: Read>(mut reader: R, source: &str) -> Result<Self> {
        let mut text = String::new();
        reader
            .read_to_string(&mut text)
            .map_err(|e| CalibrationError::io(source, e))?;
        let csv_text = CommentFreeCsv::new(&text);
        let csv_err = |e: csv::Error| CalibrationError::Csv {
            file: source.to_string(),
            line: e.position().map(|p| csv_text.original_line(p.line())),
            message: e.to_string(),
        };
        let mut rdr = csv_text.reader();
        let headers = rdr.headers().map_err(csv_err)?.clone();
        let find = |name: &str| headers.iter().position(|h| h == name);
        let require = |name: &str| {
            find(name).ok_or_else(|| CalibrationError::MissingColumn {
                file: source.to_string(),
                column: name.to_string(),
                found: headers.iter().collect::<Vec<_>>().join(","),
            })
        };
        let (i_phi, i_s, i_std, i_runs) = (
            require(PHI)?,
            require(STRENGTH)?,
            require(STRENGTH_STD)?,
            require(RUNS)?,
        );
        let (i_variant, i_method) = (find(VARIANT), find(METHOD));

        let mut points = Vec::new();
        for record in rdr.records() {
            let record = record.map_err(csv_err)?;
            let line = record
                .position()
                .map_or(0, |p| csv_text.original_line(p.line()));
            let cell = |i: usize| record.get(i).unwrap_or("");
            let bad = |column: &str, value: &str, problem: &str, fix: &str| {
                CalibrationError::BadValue(Box::new(CellError {
                    file: source.to_string(),
                    line,
                    column: column.to_string(),
                    value: value.to_string(),
                    problem: problem.to_string(),
                    fix: fix.to_string(),
                }))
            };
            let number = |i: usize, column: &str| -> Result<f64> {
                let text = cell(i);
                let x: f64 = text
                    .parse()
                    .map_err(|_| bad(column, text, "not a number", "write a decimal number"))?;
                if x.is_finite() {
                    Ok(x)
                } else {
                    Err(bad(
                        column,
                        text,
                        "not finite",
                        "replace NaN/inf by a measured value or drop the row",
                    ))
                }
            };
            let phi = number(i_phi, PHI)?;
            if phi <= 0.0 || phi >= 1.0 {
                return Err(bad(
                    PHI,
                    cell(i_phi),
                    "filling factor must satisfy 0 < phi < 1",
                    "give phi as a volume fraction, not a percentage",
                ));
            }
            let strength_pa = number(i_s, STRENGTH)?;
            let strength_std_pa = number(i_std, STRENGTH_STD)?;
            if strength_std_pa < 0.0 {
                return Err(bad(
                    STRENGTH_STD,
                    cell(i_std),
                    "standard deviation is negative",
                    "give the sample standard deviation (>= 0) in Pa",
                ));
            }
            let runs_f = number(i_runs, RUNS)?;
            if runs_f < 1.0 || runs_f.fract() != 0.0 || runs_f > f64::from(u32::MAX) {
                return Err(bad(
                    RUNS,
                    cell(i_runs),
                    "run count must be a whole number >= 1",
                    "give the number of runs averaged into this row",
                ));
            }
            let text_col =
                |i: Option<usize>| i.map(|i| cell(i).to_string()).filter(|s| !s.is_empty());
            points.push(StrengthPoint {
                phi,
                strength_pa,
                strength_std_pa,
                runs: runs_f as u32,
                variant: text_col(i_variant),
                method: text_col(i_method),
                line,
            });
        }
        Ok(Self {
            source: source.to_string(),
            points,
        })
    }

    /// Build a table from in-memory points (`source` names it in errors).
    pub fn from_points(source: &str, points: Vec<StrengthPoint>) -> Self {
        Self {
            source: source.to_string(),
            points,
        }
    }

    /// Rows with `range.contains(phi)`; an error naming the range if none remain.
    pub fn filter_phi(&self, range: PhiRange) -> Result<Self> {
        let points: Vec<_> = self
            .points
            .iter()
            .filter(|p| range.contains(p.phi))
            .cloned()
            .collect();
        if points.is_empty() {
            let (lo, hi) = self.phi_extent();
            return Err(CalibrationError::EmptyRange {
                file: self.source.clone(),
                phi_min: range.phi_min,
                phi_max: range.phi_max,
                n_total: self.points.len(),
                data_min: lo,
                data_max: hi,
            });
        }
        Ok(Self {
            source: self.source.clone(),
            points,
        })
    }

    /// Rows whose `variant` equals `variant` (case-insensitive); error if none.
    pub fn filter_variant(&self, variant: &str) -> Result<Self> {
        let points: Vec<_> = self
            .points
            .iter()
            .filter(|p| {
                p.variant
                    .as_deref()
                    .is_some_and(|v| v.eq_ignore_ascii_case(variant))
            })
            .cloned()
            .collect();
        if points.is_empty() {
            let mut seen: Vec<&str> = self
                .points
                .iter()
                .filter_map(|p| p.variant.as_deref())
                .collect();
            seen.sort_unstable();
            seen.dedup();
            return Err(CalibrationError::InvalidArgument(format!(
                "{}: no rows with variant `{variant}` (variants present: {})",
                self.source,
                if seen.is_empty() {
                    "none, the table has no variant column".to_string()
                } else {
                    seen.join(", ")
                }
            )));
        }
        Ok(Self {
            source: self.source.clone(),
            points,
        })
    }

    /// Smallest and largest φ (NaN, NaN for an empty table).
    pub fn phi_extent(&self) -> (f64, f64) {
        self.points
            .iter()
            .fold((f64::NAN, f64::NAN), |(lo, hi), p| {
                (lo.min(p.phi), hi.max(p.phi))
            })
    }

    /// Total number of runs behind the table.
    pub fn total_runs(&self) -> u64 {
        self.points.iter().map(|p| u64::from(p.runs)).sum()
    }

    /// Number of distinct φ values.
    pub fn distinct_phi(&self) -> usize {
        let mut phis: Vec<f64> = self.points.iter().map(|p| p.phi).collect();
        phis.sort_by(f64::total_cmp);
        phis.dedup();
        phis.len()
    }

    /// Error unless every strength is > 0 (needed by the log-space models and
    /// log-linear interpolation); `why` names the consumer.
    pub fn require_positive(&self, why: &str) -> Result<()> {
        match self.points.iter().find(|p| p.strength_pa <= 0.0) {
            None => Ok(()),
            Some(p) => Err(CalibrationError::BadValue(Box::new(CellError {
                file: self.source.clone(),
                line: p.line,
                column: STRENGTH.to_string(),
                value: p.strength_pa.to_string(),
                problem: format!("strength must be > 0 for {why}"),
                fix: "drop rows where the sample did not resist (strength 0) or fit a range above them".to_string(),
            }))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<StrengthTable> {
        StrengthTable::from_csv_reader(text.as_bytes(), "t.csv")
    }

    #[test]
    fn reads_sweep_table_with_comments_and_extra_columns() {
        let t = read(
            "# sweep output\n# units: Pa\nphi,phi_std,strength_Pa,strength_std_Pa,runs,n_c,method,variant\n\
             0.2,0.01,730,20,6,3.1,pull,SC\n# mid comment\n0.3, 0.01 ,1496,30,6,3.9,pull,BAM\n",
        )
        .unwrap();
        assert_eq!(t.points.len(), 2);
        assert_eq!(t.points[1].phi, 0.3);
        assert_eq!(t.points[1].variant.as_deref(), Some("BAM"));
        assert_eq!(t.points[0].runs, 6);
        // Lines count comments: the second data row is line 6 of the file.
        assert_eq!(t.points[0].line, 4);
        assert_eq!(t.points[1].line, 6);
        assert!((t.points[0].std_error_pa() - 20.0 / 6f64.sqrt()).abs() < 1e-12);
        assert_eq!(t.filter_variant("sc").unwrap().points.len(), 1);
    }

    #[test]
    fn bad_cells_name_line_and_column() {
        let head = "phi,strength_Pa,strength_std_Pa,runs\n";
        let cases = [
            ("0.2,NaN,1,1\n", "strength_Pa", "not finite"),
            ("0,100,1,1\n", "phi", "0 < phi < 1"),
            ("1.0,100,1,1\n", "phi", "0 < phi < 1"),
            ("-0.1,100,1,1\n", "phi", "0 < phi < 1"),
            ("0.2,abc,1,1\n", "strength_Pa", "not a number"),
            ("0.2,100,-1,1\n", "strength_std_Pa", "negative"),
            ("0.2,100,1,0\n", "runs", "whole number"),
            ("0.2,100,1,2.5\n", "runs", "whole number"),
        ];
        for (row, column, problem) in cases {
            let text = format!("{head}0.1,50,1,1\n{row}");
            let msg = read(&text).unwrap_err().to_string();
            assert!(msg.contains("line 3"), "{msg}");
            assert!(msg.contains(&format!("`{column}`")), "{msg}");
            assert!(msg.contains(problem), "{msg}");
        }
    }

    #[test]
    fn missing_column_is_named() {
        let msg = read("phi,strength_Pa,runs\n0.2,1,1\n")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("strength_std_Pa"), "{msg}");
    }

    #[test]
    fn empty_range_and_non_positive_are_reported() {
        let t = read("phi,strength_Pa,strength_std_Pa,runs\n0.55,10,1,1\n0.6,0,1,1\n").unwrap();
        let msg = t.filter_phi(PhiRange::default()).unwrap_err().to_string();
        assert!(msg.contains("no rows") && msg.contains("0.55"), "{msg}");
        let msg = t.require_positive("a power law").unwrap_err().to_string();
        assert!(msg.contains("line 3") && msg.contains("power law"), "{msg}");
    }
}
