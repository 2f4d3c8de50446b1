//! The φ–n_c sweep file (`sweeps/phi-nc.toml`) and its runner ([P] Fig. 1).
//!
//! ```toml
//! # every key optional; defaults = PhiNcConfig::default()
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

use crate::error::InputError;
use crate::generate::{
    AGGREGATE_MEASURE_FRACTION, BamParams, LatticeParams, Migration, RbdAmount, RbdParams,
    Stacking, Trajectory, bam, lattice, lattice_measuring_cuboid, rbd, rbd_bulk_cuboid,
};
use crate::material::CM_PER_UM;
use crate::material::{Material, MaterialParams};
use crate::observe;

/// A φ–n_c sweep file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhiNcFile {
    pub material: MaterialParams,
    pub sweep: PhiNcConfig,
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

/// One point of the φ–n_c map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhiNcRow {
    /// "bam", "lattice" or "rbd".
    pub method: String,
    /// e.g. "center/random-impact", "abc".
    pub variant: String,
    pub m1: f64,
    pub m2: f64,
    pub occupancy: f64,
    pub grains: usize,
    pub seed: u64,
    /// Bulk φ (central sphere for BAM, inset cuboid for the lattice, slab for RBD).
    pub phi: f64,
    /// Mean n_c of the grains in the measuring region.
    pub n_c_bulk: f64,
    /// Mean n_c of the whole sample.
    pub n_c_all: f64,
    /// Shen et al. φ_c = N (r/R_c)³ (aggregates only; NaN otherwise).
    pub phi_characteristic: f64,
}

/// What [`phi_nc_sweep`] maps out (the `[sweep]` table of a φ–n_c file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhiNcConfig {
    pub bam_particles: usize,
    pub migrations: Vec<Migration>,
    pub trajectories: Vec<Trajectory>,
    /// (m₁, m₂) pairs.
    pub m_values: Vec<(f64, f64)>,
    pub occupancies: Vec<f64>,
    pub lattice_size_um: [f64; 3],
    /// RBD footprint edge [µm] and grains (None: skip RBD).
    pub rbd: Option<(f64, usize)>,
    pub seeds: Vec<u64>,
}

impl Default for PhiNcConfig {
    fn default() -> Self {
        Self {
            bam_particles: 20_000,
            migrations: vec![Migration::Shortest, Migration::Random, Migration::Center],
            trajectories: vec![Trajectory::RandomImpact, Trajectory::ThroughSeed],
            m_values: vec![(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.0, 0.5), (1.0, 1.0)],
            occupancies: vec![0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0],
            lattice_size_um: [25.0, 25.0, 25.0],
            rbd: Some((40.0, 20_000)),
            seeds: vec![1],
        }
    }
}

/// Maps out the φ–n_c relation of every method ([P] Fig. 1); writes a CSV (with its
/// sidecar, `docs/outputs.md`) atomically when `csv` is given. Rows come in a fixed order.
pub fn phi_nc_sweep(
    material: &Material,
    config: &PhiNcConfig,
    csv: Option<&Path>,
    progress: Option<&ProgressBar>,
) -> Result<Vec<PhiNcRow>, InputError> {
    let mut rows = Vec::new();
    let r = material.radius;
    let total = config.seeds.len()
        * (config.migrations.len() * config.trajectories.len() * config.m_values.len()
            + config.occupancies.len()
            + config.rbd.is_some() as usize);
    if let Some(pb) = progress {
        pb.set_length(total as u64);
    }
    for &seed in &config.seeds {
        for &traj in &config.trajectories {
            for &mig in &config.migrations {
                for &(m1, m2) in &config.m_values {
                    let p = BamParams {
                        trajectory: traj,
                        ..BamParams::new(config.bam_particles, mig, m1, m2)
                    };
                    let s = bam(material, &p, seed)?;
                    let (phi, nc) =
                        observe::aggregate_bulk(&s, material, AGGREGATE_MEASURE_FRACTION);
                    let v = serde_json::to_value((mig, traj)).unwrap_or_default();
                    rows.push(PhiNcRow {
                        method: "bam".into(),
                        variant: format!(
                            "{}/{}",
                            v[0].as_str().unwrap_or(""),
                            v[1].as_str().unwrap_or("")
                        ),
                        m1,
                        m2,
                        occupancy: f64::NAN,
                        grains: s.len(),
                        seed,
                        phi,
                        n_c_bulk: nc.unwrap_or(f64::NAN),
                        n_c_all: s.coordination_number(),
                        phi_characteristic: observe::phi_characteristic(&s.positions, r),
                    });
                    if let Some(pb) = progress {
                        pb.inc(1);
                    }
                }
            }
        }
        for &occ in &config.occupancies {
            let lp = LatticeParams {
                size_um: config.lattice_size_um,
                occupancy: occ,
                stacking: Stacking::Abc,
            };
            let s = lattice(material, &lp, seed)?;
            let inner = lattice_measuring_cuboid(material, &lp);
            let (phi, nc) = match inner {
                Some(c) => (
                    observe::phi_in_cuboid(&s.positions, material, &c),
                    observe::mean_coordination_in(&s, &c),
                ),
                None => (0.0, None),
            };
            rows.push(PhiNcRow {
                method: "lattice".into(),
                variant: "abc".into(),
                m1: f64::NAN,
                m2: f64::NAN,
                occupancy: occ,
                grains: s.len(),
                seed,
                phi,
                n_c_bulk: nc.unwrap_or(f64::NAN),
                n_c_all: s.coordination_number(),
                phi_characteristic: f64::NAN,
            });
            if let Some(pb) = progress {
                pb.inc(1);
            }
        }
        if let Some((edge, n)) = config.rbd {
            let s = rbd(
                material,
                &RbdParams {
                    footprint_x_um: edge,
                    footprint_z_um: edge,
                    amount: RbdAmount::Particles(n),
                    target_phi: None,
                },
                seed,
            )?;
            let slab = rbd_bulk_cuboid(&s, edge * CM_PER_UM, edge * CM_PER_UM);
            let (phi, nc) = match slab {
                Some(c) => (
                    observe::phi_in_cuboid(&s.positions, material, &c),
                    observe::mean_coordination_in(&s, &c),
                ),
                None => (0.0, None),
            };
            rows.push(PhiNcRow {
                method: "rbd".into(),
                variant: "floor".into(),
                m1: f64::NAN,
                m2: f64::NAN,
                occupancy: f64::NAN,
                grains: s.len(),
                seed,
                phi,
                n_c_bulk: nc.unwrap_or(f64::NAN),
                n_c_all: s.coordination_number(),
                phi_characteristic: f64::NAN,
            });
            if let Some(pb) = progress {
                pb.inc(1);
            }
        }
    }
    if let Some(path) = csv {
        let mut t = dustcal_persist::Table::new(&[
            "method",
            "variant",
            "m1",
            "m2",
            "occupancy",
            "grains",
            "seed",
            "phi_bulk",
            "n_c_bulk",
            "n_c_all",
            "phi_characteristic",
        ]);
        t.describe(format!(
            "phi-n_c map of the sample generators; material {}, r = {} um",
            material.params.name, material.params.radius_um
        ));
        t.describe("phi_bulk, n_c_bulk: filling factor and coordination number inside the measuring cuboid (2r inset); n_c_all: over every grain; phi_characteristic: N V_p over the volume of the characteristic radius (docs/generators.md); occupancy: lattice site occupancy (NaN for other methods)");
        t.meta.insert(
            "dustcal_version".into(),
            serde_json::Value::from(env!("CARGO_PKG_VERSION")),
        );
        for w in &rows {
            t.push(vec![
                w.method.to_string(),
                w.variant.clone(),
                format!("{}", w.m1),
                format!("{}", w.m2),
                dustcal_persist::number(w.occupancy),
                w.grains.to_string(),
                w.seed.to_string(),
                format!("{:.6}", w.phi),
                format!("{:.6}", w.n_c_bulk),
                format!("{:.6}", w.n_c_all),
                format!("{:.6}", w.phi_characteristic),
            ]);
        }
        t.write(path)
            .map_err(|e| InputError::file(path, format!("cannot write the sweep CSV: {e}")))?;
    }
    Ok(rows)
}
