//! Reading the CSV files a calibration leaves (sweep tables, run series, the φ–n_c map, SPH
//! comparisons): a header row after any `#` comment lines, then one record per row.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

use crate::error::ReportError;

/// A CSV file held as text cells, with its column names.
#[derive(Debug, Clone, Default)]
pub struct Csv {
    pub source: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// A column name without a trailing ` [unit]` (older files wrote `phi_bulk [-]` where the
/// current ones write `phi_bulk`).
fn strip_bracket_unit(name: &str) -> &str {
    match name.rfind(" [") {
        Some(i) if name.ends_with(']') => &name[..i],
        _ => name,
    }
}

impl Csv {
    /// Reads `path`; `#` lines (anywhere) and blank lines are skipped.
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|e| ReportError::io(path, e))?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, source: &str) -> Result<Self, ReportError> {
        let body: String = text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
            .map(|l| format!("{l}\n"))
            .collect();
        let mut r = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(false)
            .from_reader(body.as_bytes());
        let columns: Vec<String> = r
            .headers()
            .map_err(|e| ReportError::bad(source, e.to_string()))?
            .iter()
            .map(|c| strip_bracket_unit(c).to_string())
            .collect();
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec.map_err(|e| ReportError::bad(source, e.to_string()))?;
            rows.push(rec.iter().map(str::to_string).collect());
        }
        Ok(Self {
            source: source.to_string(),
            columns,
            rows,
        })
    }

    pub fn has(&self, col: &str) -> bool {
        self.columns.iter().any(|c| c == col)
    }

    fn index(&self, col: &str) -> Result<usize, ReportError> {
        self.columns.iter().position(|c| c == col).ok_or_else(|| {
            ReportError::bad(
                &self.source,
                format!("no column `{col}` (have: {})", self.columns.join(", ")),
            )
        })
    }

    /// A numeric column (unparsable cells become NaN).
    pub fn f64s(&self, col: &str) -> Result<Vec<f64>, ReportError> {
        let i = self.index(col)?;
        Ok(self
            .rows
            .iter()
            .map(|r| r.get(i).and_then(|c| c.parse().ok()).unwrap_or(f64::NAN))
            .collect())
    }

    /// A text column.
    pub fn strs(&self, col: &str) -> Result<Vec<String>, ReportError> {
        let i = self.index(col)?;
        Ok(self
            .rows
            .iter()
            .map(|r| r.get(i).cloned().unwrap_or_default())
            .collect())
    }

    /// Rows grouped by the value of `col`, in order of first appearance.
    pub fn group_by(&self, col: &str) -> Result<Vec<(String, Csv)>, ReportError> {
        let i = self.index(col)?;
        let mut order: Vec<String> = Vec::new();
        let mut groups: BTreeMap<String, Vec<Vec<String>>> = BTreeMap::new();
        for r in &self.rows {
            let k = r.get(i).cloned().unwrap_or_default();
            if !groups.contains_key(&k) {
                order.push(k.clone());
            }
            groups.entry(k).or_default().push(r.clone());
        }
        Ok(order
            .into_iter()
            .map(|k| {
                let rows = groups.remove(&k).unwrap_or_default();
                (
                    k,
                    Csv {
                        source: self.source.clone(),
                        columns: self.columns.clone(),
                        rows,
                    },
                )
            })
            .collect())
    }

    /// The rows whose `col` is one of `keep` (all rows when `keep` is empty).
    pub fn filter(&self, col: &str, keep: &[String]) -> Result<Csv, ReportError> {
        if keep.is_empty() {
            return Ok(self.clone());
        }
        let i = self.index(col)?;
        Ok(Csv {
            source: self.source.clone(),
            columns: self.columns.clone(),
            rows: self
                .rows
                .iter()
                .filter(|r| r.get(i).is_some_and(|c| keep.contains(c)))
                .cloned()
                .collect(),
        })
    }
}

/// A JSON file (a run's `summary.json`, a fit).
pub fn read_json(path: &Path) -> Result<Value, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::io(path, e))?;
    serde_json::from_str(&text)
        .map_err(|e| ReportError::bad(path.display().to_string(), e.to_string()))
}

/// A number of a JSON object (NaN when absent).
pub fn num(v: &Value, key: &str) -> f64 {
    match v.get(key) {
        Some(Value::Bool(b)) => f64::from(u8::from(*b)),
        Some(x) => x.as_f64().unwrap_or(f64::NAN),
        None => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_are_skipped_and_columns_read() {
        let c = Csv::parse(
            "# a comment\nmethod,phi,strength_Pa\n# another\nbam,0.3,100\nsc,0.4,x\n",
            "t",
        )
        .unwrap();
        assert_eq!(c.columns, ["method", "phi", "strength_Pa"]);
        let s = c.f64s("strength_Pa").unwrap();
        assert_eq!(s[0], 100.0);
        assert!(s[1].is_nan());
        let g = c.group_by("method").unwrap();
        assert_eq!(g.len(), 2);
        assert_eq!(g[1].0, "sc");
        assert!(
            c.f64s("nope")
                .unwrap_err()
                .to_string()
                .contains("no column `nope`")
        );
    }
}
