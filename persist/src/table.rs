//! Tables as plain CSV: the header row first, no comment lines, cells quoted by the `csv`
//! crate where they need it, so that `pandas.read_csv` and polars read every table with no
//! options. What a table is (its description, the unit of each column, provenance) goes to a
//! JSON sidecar beside it, `<stem>.meta.json` (`docs/outputs.md`, "Tables").
//!
//! Column names carry their unit as a suffix (`strength_Pa`, `time_s`, `peak_displacement_um`);
//! [`unit_of`] reads it back for the sidecar. Counts are written as integers ([`number`]).

use std::path::{Path, PathBuf};

use serde_json::{Map, Value, json};

/// Version of the sidecar's layout.
pub const SIDECAR_VERSION: u32 = 1;

/// A table being built: its columns, rows of cells and the sidecar's description.
#[derive(Debug, Clone, Default)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Lines saying what the table is and how its columns were made.
    pub description: Vec<String>,
    /// Further sidecar keys (provenance: scene, sweep, profile, version, …).
    pub meta: Map<String, Value>,
}

impl Table {
    pub fn new<S: AsRef<str>>(columns: &[S]) -> Self {
        Self {
            columns: columns.iter().map(|c| c.as_ref().to_string()).collect(),
            ..Default::default()
        }
    }

    /// Appends a row; its length must match the columns.
    pub fn push(&mut self, row: Vec<String>) {
        debug_assert_eq!(row.len(), self.columns.len(), "row width");
        self.rows.push(row);
    }

    /// Adds a description line.
    pub fn describe(&mut self, line: impl Into<String>) -> &mut Self {
        self.description.push(line.into());
        self
    }

    /// The CSV bytes: header row, then the rows.
    pub fn to_csv(&self) -> std::io::Result<Vec<u8>> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record(&self.columns)
            .map_err(std::io::Error::other)?;
        for r in &self.rows {
            w.write_record(r).map_err(std::io::Error::other)?;
        }
        w.into_inner()
            .map_err(|e| std::io::Error::other(e.to_string()))
    }

    /// The sidecar JSON: layout version, file name, description, each column with its
    /// unit, the row count and the extra keys.
    pub fn sidecar(&self, file_name: &str) -> Value {
        let columns: Vec<Value> = self
            .columns
            .iter()
            .map(|c| json!({"name": c, "unit": unit_of(c)}))
            .collect();
        let mut m = Map::new();
        m.insert("sidecar_version".into(), json!(SIDECAR_VERSION));
        m.insert("file".into(), json!(file_name));
        m.insert("description".into(), json!(self.description));
        m.insert("columns".into(), Value::Array(columns));
        m.insert("rows".into(), json!(self.rows.len()));
        for (k, v) in &self.meta {
            m.insert(k.clone(), v.clone());
        }
        Value::Object(m)
    }

    /// Writes `path` and its sidecar, both atomically (sidecar first: a table on disk
    /// always has its description).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let side =
            serde_json::to_vec_pretty(&self.sidecar(&name)).map_err(std::io::Error::other)?;
        crate::write_atomic(&sidecar_path(path), &side)?;
        crate::write_atomic(path, &self.to_csv()?)
    }
}

/// The sidecar of a table: `dir/<stem>.meta.json` for `dir/<stem>.csv`.
pub fn sidecar_path(csv: &Path) -> PathBuf {
    let stem = csv
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    csv.with_file_name(format!("{stem}.meta.json"))
}

/// A number as a CSV cell: integral values below 2⁵³ as integers (counts read as
/// integers), others in Rust's shortest round-trip exponent form, NaN as `NaN`.
pub fn number(v: f64) -> String {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.007_199_254_740_992e15 {
        format!("{}", v as i64)
    } else if v.is_nan() {
        "NaN".into()
    } else {
        format!("{v:e}")
    }
}

/// The unit a column name's suffix states (`""`: dimensionless or a count).
pub fn unit_of(column: &str) -> &'static str {
    const SUFFIXES: [(&str, &str); 18] = [
        ("_cm_s", "cm/s"),
        ("_m_s", "m/s"),
        ("_kg_m3", "kg/m^3"),
        ("_rad_s", "rad/s"),
        ("_FcDc", "F_c*delta_c"),
        ("_um2", "um^2"),
        ("_Pa", "Pa"),
        ("_kPa", "kPa"),
        ("_um", "um"),
        ("_nm", "nm"),
        ("_m", "m"),
        ("_J", "J"),
        ("_N", "N"),
        ("_s", "s"),
        ("_kg", "kg"),
        ("_B", "bytes"),
        ("_K", "K"),
        ("_percent", "%"),
    ];
    SUFFIXES
        .iter()
        .find(|(s, _)| column.ends_with(s))
        .map_or("", |(_, u)| u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integral_values_are_integers_and_the_rest_round_trips() {
        assert_eq!(number(63.0), "63");
        assert_eq!(number(-2.0), "-2");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::NAN), "NaN");
        for v in [1.958347426799027e-10, 0.1, 2.5e20, -3.75] {
            assert_eq!(number(v).parse::<f64>().unwrap(), v);
        }
    }

    #[test]
    fn units_come_from_the_suffix() {
        assert_eq!(unit_of("strength_std_Pa"), "Pa");
        assert_eq!(unit_of("pull_speed_cm_s"), "cm/s");
        assert_eq!(unit_of("time_s"), "s");
        assert_eq!(unit_of("peak_displacement_um"), "um");
        assert_eq!(unit_of("kinetic_FcDc"), "F_c*delta_c");
        assert_eq!(unit_of("phi"), "");
        assert_eq!(unit_of("runs"), "");
    }

    #[test]
    fn a_cell_with_a_comma_is_quoted_and_the_header_comes_first() {
        let mut t = Table::new(&["sweep", "message"]);
        t.push(vec!["shear".into(), "φ = 0.46, off target".into()]);
        let text = String::from_utf8(t.to_csv().unwrap()).unwrap();
        assert_eq!(text, "sweep,message\nshear,\"φ = 0.46, off target\"\n");
        assert_eq!(
            sidecar_path(Path::new("a/tensile.csv")),
            Path::new("a/tensile.meta.json")
        );
    }
}
