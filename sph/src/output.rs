//! Outputs: series CSV (units in the header), summary JSON (units as key suffixes) and VTK
//! legacy snapshots. Every file is written atomically (temporary file, fsync, rename,
//! directory fsync).

use crate::constitutive::von_mises;
use crate::error::SphError;
use crate::sim::Particles;
use std::path::{Path, PathBuf};

/// Format version of the files written here.
pub const FORMAT_VERSION: u32 = 1;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SphError + '_ {
    move |source| SphError::Io {
        path: path.to_path_buf(),
        cause: source,
    }
}

/// Write `bytes` to `path` atomically (temporary file, fsync, rename, directory fsync:
/// `dustcal_persist::write_atomic`), creating its directory if needed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SphError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    dustcal_persist::write_atomic(path, bytes).map_err(io_err(path))
}

/// A time series with named columns (each name carries its unit, e.g. `t_s`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Series {
    /// Column names with unit suffixes.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<f64>>,
}

impl Series {
    /// New series with these columns.
    pub fn new(cols: &[&str]) -> Self {
        Self {
            header: cols.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }
    /// Append a row (must match the header length).
    pub fn push(&mut self, row: Vec<f64>) {
        debug_assert_eq!(row.len(), self.header.len());
        self.rows.push(row);
    }
    /// Column index by name.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
    /// Render as CSV.
    pub fn to_csv(&self) -> Result<Vec<u8>, SphError> {
        let mut w = csv::Writer::from_writer(Vec::new());
        let map = |e: csv::Error| SphError::Io {
            path: PathBuf::from("series.csv"),
            cause: std::io::Error::other(e.to_string()),
        };
        w.write_record(&self.header).map_err(map)?;
        for r in &self.rows {
            w.write_record(r.iter().map(|x| format!("{x:.9e}")))
                .map_err(map)?;
        }
        w.into_inner().map_err(|e| SphError::Io {
            path: PathBuf::from("series.csv"),
            cause: std::io::Error::other(e.to_string()),
        })
    }
}

/// Write a VTK legacy ASCII polydata snapshot of the free particles (SI units).
pub fn write_vtk(path: &Path, p: &Particles, rho_s: f64, t: f64) -> Result<(), SphError> {
    let n = p.n_free;
    let mut s = String::new();
    s.push_str("# vtk DataFile Version 3.0\n");
    s.push_str(&format!(
        "dustcal-sph snapshot t={t:e} s format_version={FORMAT_VERSION}\n"
    ));
    s.push_str("ASCII\nDATASET POLYDATA\n");
    s.push_str(&format!("POINTS {n} double\n"));
    for i in 0..n {
        let x = p.x[i];
        s.push_str(&format!("{:e} {:e} {:e}\n", x[0], x[1], x[2]));
    }
    s.push_str(&format!("VERTICES {n} {}\n", 2 * n));
    for i in 0..n {
        s.push_str(&format!("1 {i}\n"));
    }
    s.push_str(&format!("POINT_DATA {n}\n"));
    let scalar = |s: &mut String, name: &str, f: &dyn Fn(usize) -> f64| {
        s.push_str(&format!("SCALARS {name} double 1\nLOOKUP_TABLE default\n"));
        for i in 0..n {
            s.push_str(&format!("{:e}\n", f(i)));
        }
    };
    scalar(&mut s, "rho_kg_m3", &|i| p.rho[i]);
    scalar(&mut s, "phi", &|i| p.rho[i] / rho_s);
    scalar(&mut s, "pressure_Pa", &|i| p.p[i]);
    scalar(&mut s, "von_mises_Pa", &|i| von_mises(&p.s[i]));
    scalar(&mut s, "yield_Pa", &|i| p.yield_y[i]);
    scalar(&mut s, "plastic_strain", &|i| p.eps_p[i]);
    s.push_str("VECTORS velocity_m_s double\n");
    for i in 0..n {
        let v = p.v[i];
        s.push_str(&format!("{:e} {:e} {:e}\n", v[0], v[1], v[2]));
    }
    write_atomic(path, s.as_bytes())
}
