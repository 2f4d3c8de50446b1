//! The φ–n_c sweep file (`sweeps/phi-nc.toml`) and its runner ([P] Fig. 1).
//!
//! ```toml
//! # every key optional; defaults = SweepConfig::default()
//! [material]            # optional, default silicate
//! [sweep]
//! bam_particles = 20000
//! migrations = ["shortest", "random", "center"]
//! trajectories = ["random-impact", "through-seed"]
//! m_values = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
//! occupancies = [0.5, 1.0]
//! lattice_size_um = [25.0, 25.0, 25.0]
//! rbd = [40.0, 20000]   # footprint edge [µm], grains; omit to skip RBD
//! seeds = [1]
//! ```
//! [`run_phi_nc`] writes `OUT/phi_nc.csv` (with its sidecar `phi_nc.meta.json`) and `OUT/summary.json`.

use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use super::{SweepConfig, phi_nc_sweep};
use crate::error::InputError;
use crate::material::{Material, MaterialParams};

/// A φ–n_c sweep file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhiNcFile {
    pub material: MaterialParams,
    pub sweep: SweepConfig,
}

impl PhiNcFile {
    /// Parses a sweep file from TOML text; `origin` names it in messages.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, InputError> {
        let f: Self = toml::from_str(text)
            .map_err(|e| InputError::file(origin, format!("not a valid φ–n_c sweep file: {e}")))?;
        let s = &f.sweep;
        if s.seeds.is_empty() {
            return Err(InputError::invalid(
                "sweep.seeds",
                "give at least one seed, e.g. seeds = [1]",
            ));
        }
        for &(m1, m2) in &s.m_values {
            if !((0.0..=1.0).contains(&m1) && (0.0..=1.0).contains(&m2)) {
                return Err(InputError::invalid(
                    "sweep.m_values",
                    format!("({m1}, {m2}) are not probabilities: give pairs in [0, 1]"),
                ));
            }
        }
        for &p in &s.occupancies {
            if !(p > 0.0 && p <= 1.0) {
                return Err(InputError::invalid(
                    "sweep.occupancies",
                    format!("{p} is not a site occupancy in (0, 1]"),
                ));
            }
        }
        Ok(f)
    }
}

/// Runs the sweep in `path`, writing `out/phi_nc.csv` and `out/summary.json`
/// (the body of a `dustcal phi-nc FILE --out DIR` subcommand).
pub fn run_phi_nc(path: &Path, out: &Path, quiet: bool) -> Result<(), InputError> {
    run_phi_nc_with(path, &toml::Table::new(), out, quiet)
}

/// [`run_phi_nc`] with dotted-path overrides of the file (`{ "sweep.bam_particles" = 3000 }`).
pub fn run_phi_nc_with(
    path: &Path,
    set: &toml::Table,
    out: &Path,
    quiet: bool,
) -> Result<(), InputError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::file(path, format!("cannot read the sweep file: {e}")))?;
    let text = if set.is_empty() {
        text
    } else {
        let mut t: toml::Table = toml::from_str(&text)
            .map_err(|e| InputError::file(path, format!("not a valid φ–n_c sweep file: {e}")))?;
        crate::overrides::apply(&mut t, set)?;
        toml::to_string(&t).map_err(|e| InputError::file(path, e.to_string()))?
    };
    let file = PhiNcFile::parse(&text, path)?;
    let material = Material::new(file.material.clone())?;
    std::fs::create_dir_all(out)
        .map_err(|e| InputError::file(out, format!("cannot create the output folder: {e}")))?;
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        let pb = ProgressBar::new(0);
        pb.set_style(
            ProgressStyle::with_template(
                "φ–n_c sweep [{bar:40}] {pos}/{len} samples, {elapsed} elapsed, ETA {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        pb
    };
    let t0 = Instant::now();
    let csv = out.join("phi_nc.csv");
    let rows = phi_nc_sweep(&material, &file.sweep, Some(&csv), Some(&pb))?;
    pb.finish_and_clear();
    let summary = serde_json::json!({
        "kind": "phi-nc-sweep",
        "sweep_file": path.display().to_string(),
        "csv": "phi_nc.csv",
        "samples": rows.len(),
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "config": file.sweep,
        "rows": rows,
    });
    let text = serde_json::to_vec_pretty(&summary).unwrap_or_default();
    crate::io::atomic::write_atomic(&out.join("summary.json"), &text)
        .map_err(|e| InputError::file(out.join("summary.json"), format!("cannot write: {e}")))
}
