//! Run outputs: a time series (plain CSV, units in the column names, a JSON sidecar saying
//! what it is) and a summary (JSON), all written atomically so that an interrupted run never leaves a half-written file.

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::error::RunError;
use crate::io::atomic::write_atomic;

/// A table of f64 columns; the header names carry their unit.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Series {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Series {
    pub fn new(columns: &[&str]) -> Self {
        Self {
            columns: columns.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    pub fn push(&mut self, row: Vec<f64>) {
        debug_assert_eq!(row.len(), self.columns.len());
        self.rows.push(row);
    }

    /// The series with a `<name>_J` column appended for every `<name>_FcDc` column: the
    /// same energy in J, `unit_j` [J] being F_c δ_c (energies in the ledger's natural unit
    /// and in SI side by side).
    pub fn with_joule_twins(&self, unit_j: f64) -> Series {
        let twins: Vec<(usize, String)> = self
            .columns
            .iter()
            .enumerate()
            .filter_map(|(k, c)| {
                let j = format!("{}_J", c.strip_suffix("_FcDc")?);
                (!self.columns.contains(&j)).then_some((k, j))
            })
            .collect();
        let mut out = self.clone();
        out.columns.extend(twins.iter().map(|(_, j)| j.clone()));
        for r in &mut out.rows {
            let extra: Vec<f64> = twins.iter().map(|&(k, _)| r[k] * unit_j).collect();
            r.extend(extra);
        }
        out
    }

    /// The series as a table: header row, then one row per sample (integral values as
    /// integers); `comment` goes to the sidecar's description.
    pub fn to_table(&self, comment: &str) -> dustcal_persist::Table {
        let mut t = dustcal_persist::Table::new(&self.columns);
        for line in comment.lines() {
            t.describe(line);
        }
        for r in &self.rows {
            t.push(r.iter().map(|&v| dustcal_persist::number(v)).collect());
        }
        t
    }

    /// The CSV bytes (header row first, no comment lines).
    pub fn to_csv(&self) -> Vec<u8> {
        self.to_table("").to_csv().expect("CSV to memory")
    }

    /// Writes `path` (plain CSV) and its sidecar `<stem>.meta.json` with `comment`.
    pub fn write(&self, path: &Path, comment: &str) -> Result<(), RunError> {
        self.to_table(comment)
            .write(path)
            .map_err(|e| RunError::Io {
                path: path.to_path_buf(),
                source: e,
            })
    }
}

/// A summary: a JSON object whose keys carry their unit as suffix.
#[derive(Debug, Clone, Default)]
pub struct Summary(pub Map<String, Value>);

impl Summary {
    pub fn set(&mut self, key: &str, v: impl Into<Value>) {
        self.0.insert(key.to_string(), v.into());
    }

    pub fn get_f64(&self, key: &str) -> Option<f64> {
        self.0.get(key).and_then(Value::as_f64)
    }

    pub fn write(&self, path: &Path) -> Result<(), RunError> {
        let text = serde_json::to_string_pretty(&Value::Object(self.0.clone()))
            .expect("summary serialises");
        write_atomic(path, text.as_bytes()).map_err(|e| RunError::Io {
            path: path.to_path_buf(),
            source: e,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fcdc_column_gets_a_joule_twin() {
        let mut s = Series::new(&["time_s", "kinetic_FcDc", "contacts", "glue_work_FcDc"]);
        s.push(vec![1.0, 2.0, 3.0, -4.0]);
        let t = s.with_joule_twins(0.5);
        assert_eq!(
            t.columns,
            [
                "time_s",
                "kinetic_FcDc",
                "contacts",
                "glue_work_FcDc",
                "kinetic_J",
                "glue_work_J"
            ]
        );
        assert_eq!(t.rows[0], [1.0, 2.0, 3.0, -4.0, 1.0, -2.0]);
        // Counts come out as integers.
        let csv = String::from_utf8(t.to_csv()).unwrap();
        assert_eq!(csv.lines().nth(1), Some("1,2,3,-4,1,-2"));
    }
}
