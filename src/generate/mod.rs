//! Sample generators (model.md §6; [P] §3): random ballistic deposition, ballistic
//! aggregation and migration, close-packed lattices, slicing, and the `[sample]` entry
//! point [`GeneratorSpec`]. Every generator places contacts at exactly d_eq = 2r − δ₀ and
//! creates the contact list geometrically (pairs closer than 2r, relaxed pointers, δ_stored
//! = current overlap), leaving no pair closer than d_eq(1 − 1e-9).

pub mod bam;
pub mod compaction;
pub mod lattice;
pub mod phi_nc;
pub mod rbd;
pub mod relax;
pub mod slice;
mod spec_de;

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use bam::{
    BamParams, BamStats, CenterRef, Migration, RandomPick, Trajectory, bam, bam_with_stats,
};
pub use compaction::{
    CompactionMode, CompactionSpec, Expansion, ExpansionParams, PhiMeasure, RelaxSpec,
    StabiliseOutcome, StabiliseParams, TargetReport, compact, expansion, jkr_overlap_at_force,
    relax_sample, stabilise,
};
pub use lattice::{
    CLOSE_PACKED_PHI, LatticeParams, Stacking, lattice, lattice_measuring_cuboid, lattice_phi,
};
pub use phi_nc::{PhiNcFile, run_phi_nc, run_phi_nc_with};
pub use rbd::{RbdAmount, RbdParams, rbd, rbd_bulk_cuboid, rbd_with_progress};
pub use relax::{OnMaxSteps, RelaxDamping, RelaxOutcome, RelaxParams, relax};
pub use slice::{fragment_labels, largest_fragment, slice_cuboid, subset};

use crate::error::InputError;
use crate::material::{CM_PER_UM, Material};
use crate::observe::{self, Cuboid};
use crate::sample::Sample;

/// Most grains a generator accepts in one sample.
pub const MAX_PARTICLES: usize = 50_000_000;

/// Fraction of R_c = √(5/3) R_g used as the central measuring sphere of an aggregate.
pub const AGGREGATE_MEASURE_FRACTION: f64 = 0.5;

pub(crate) fn software() -> String {
    format!("dustcal {}", env!("CARGO_PKG_VERSION"))
}

/// Isotropic unit vector: cos θ uniform in [−1, 1], azimuth uniform in [0, 2π) (model.md §1.1).
pub(crate) fn random_unit_vector(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let cos_t = 2.0 * rng.random::<f64>() - 1.0;
    let phi = std::f64::consts::TAU * rng.random::<f64>();
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    Vector3::new(sin_t * phi.cos(), sin_t * phi.sin(), cos_t)
}

pub(crate) fn check_positive(key: &str, v: f64, fix: &str) -> Result<(), InputError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(InputError::invalid(
            format!("sample.{key}"),
            format!("{v} is not allowed: {fix}"),
        ))
    }
}

pub(crate) fn check_count(key: &str, n: usize) -> Result<(), InputError> {
    if (1..=MAX_PARTICLES).contains(&n) {
        Ok(())
    } else {
        Err(InputError::invalid(
            format!("sample.{key}"),
            format!("{n} is not allowed: give between 1 and {MAX_PARTICLES} grains"),
        ))
    }
}

pub(crate) fn progress_tick(progress: Option<&ProgressBar>, n: usize) {
    if let Some(pb) = progress
        && n.is_multiple_of(1024)
    {
        pb.set_position(n as u64);
    }
}

/// The sample of these centres with its contacts detected (pairs closer than 2r).
pub(crate) fn finish(
    material: &Material,
    positions: Vec<Vector3<f64>>,
    provenance: crate::sample::Provenance,
) -> Sample {
    let mut s = Sample::at_rest(material.params.clone(), positions, provenance);
    s.detect_contacts(material.radius);
    s
}

/// The `[sample]` table of a scene: how to obtain the sample. Lengths in µm.
///
/// ```toml
/// [sample]
/// method = "bam"
/// migration = "center"
/// particles = 5000
/// m1 = 1.0
/// m2 = 1.0
/// slice_um = [20.0, 15.0, 20.0]
/// ```
///
/// Deserialisation goes through a `toml::Table` (`generate/spec_de.rs`) so that a wrong type
/// names its key (`sample.size_um`, `sample.base.particles`); the derived internally
/// tagged form would buffer the table and lose it.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "method", rename_all = "kebab-case")]
pub enum GeneratorSpec {
    /// Random ballistic deposition onto a floor (φ ≈ 0.15).
    Rbd {
        footprint_x_um: f64,
        footprint_z_um: f64,
        /// Number of grains (give this or `height_um`).
        particles: Option<usize>,
        /// Deposit until the top grain surface reaches this height [µm].
        height_um: Option<f64>,
        /// Random thinning to this bulk φ (≤ 0.15).
        target_phi: Option<f64>,
        /// Cut this cuboid [x, y, z] µm out of the deposit (centred on its centre bounding box).
        slice_um: Option<[f64; 3]>,
        slice_center_um: Option<[f64; 3]>,
        /// After slicing, keep only the largest connected fragment.
        largest_fragment: bool,
    },
    /// Ballistic aggregation and migration (Shen et al. 2008).
    Bam {
        particles: usize,
        migration: Migration,
        m1: f64,
        m2: f64,
        trajectory: Trajectory,
        center: CenterRef,
        random_pick: RandomPick,
        fallback_3_to_2: bool,
        /// Cut this cuboid [x, y, z] µm out of the aggregate (centred on the CMS).
        slice_um: Option<[f64; 3]>,
        slice_center_um: Option<[f64; 3]>,
        largest_fragment: bool,
    },
    /// Close-packed lattice with random site occupancy.
    Lattice {
        size_um: [f64; 3],
        /// Site occupancy p (give this or `target_phi`; default 1).
        occupancy: Option<f64>,
        /// φ to reach; sets p = φ / φ(p = 1).
        target_phi: Option<f64>,
        stacking: Stacking,
        largest_fragment: bool,
    },
    /// A binary sample file of the original C++ code (DATA_FILE_VERSION_1_10).
    Import { path: PathBuf },
    /// A dustcal sample file (.dcs).
    Load { path: PathBuf },
    /// Static compaction of a base sample in a box of moving walls, with stabilisation of
    /// compact targets (model.md §6.4–6.5; [`compaction`]).
    Compaction(Box<CompactionSpec>),
    /// Relaxation of a base sample until its kinetic energy is damped away (model.md §6.6).
    Relax(Box<RelaxSpec>),
}

impl GeneratorSpec {
    /// Checks the keys that can be checked without building; errors name the key and fix.
    pub fn validate(&self, material: &Material) -> Result<(), InputError> {
        match self {
            Self::Rbd {
                particles,
                height_um,
                target_phi,
                slice_um,
                footprint_x_um,
                footprint_z_um,
                ..
            } => {
                for (key, v) in [
                    ("footprint_x_um", footprint_x_um),
                    ("footprint_z_um", footprint_z_um),
                ] {
                    check_positive(
                        key,
                        *v,
                        "give the footprint edge in µm, larger than one grain diameter",
                    )?;
                }
                match (particles, height_um) {
                    (Some(n), None) => check_count("particles", *n)?,
                    (None, Some(h)) => {
                        check_positive("height_um", *h, "give the deposit height in µm")?;
                        let expected = rbd::deposit_grains(
                            material.params.radius_um,
                            *footprint_x_um,
                            *footprint_z_um,
                            *h,
                        );
                        if expected.is_nan() || expected > MAX_PARTICLES as f64 {
                            return Err(InputError::invalid(
                                "sample.height_um",
                                format!(
                                    "a deposit of {footprint_x_um} × {footprint_z_um} µm² and {h} µm height would hold about {expected:.2e} grains, more than {MAX_PARTICLES}: give a smaller footprint or height"
                                ),
                            ));
                        }
                    }
                    _ => {
                        return Err(InputError::invalid(
                            "sample.particles",
                            "give exactly one of `particles` (number of grains) or `height_um` (deposit height) for method = \"rbd\"",
                        ));
                    }
                }
                if let Some(t) = target_phi
                    && !(*t > 0.0 && *t <= rbd::RBD_MAX_TARGET_PHI)
                {
                    return Err(InputError::invalid(
                        "sample.target_phi",
                        format!(
                            "{t} cannot be reached by RBD (bulk φ ≈ 0.15; thinning only lowers it): give 0 < target_phi ≤ {}, or use method = \"bam\" / \"lattice\" for denser samples",
                            rbd::RBD_MAX_TARGET_PHI
                        ),
                    ));
                }
                check_slice(slice_um)
            }
            Self::Bam {
                particles,
                m1,
                m2,
                slice_um,
                ..
            } => {
                check_count("particles", *particles)?;
                for (key, v) in [("m1", m1), ("m2", m2)] {
                    if !(0.0..=1.0).contains(v) {
                        return Err(InputError::invalid(
                            format!("sample.{key}"),
                            format!(
                                "{v} is not a probability: give a value in [0, 1] (1 + m1 + m1·m2 contacts per added grain)"
                            ),
                        ));
                    }
                }
                check_slice(slice_um)
            }
            Self::Lattice {
                size_um,
                occupancy,
                target_phi,
                ..
            } => {
                for s in size_um {
                    check_positive(
                        "size_um",
                        *s,
                        "give the cuboid edge lengths [x, y, z] in µm",
                    )?;
                }
                let full = lattice_phi(material, 1.0);
                match (occupancy, target_phi) {
                    (Some(_), Some(_)) => Err(InputError::invalid(
                        "sample.target_phi",
                        "give either `occupancy` or `target_phi` for method = \"lattice\", not both",
                    )),
                    (Some(p), None) if !(*p > 0.0 && *p <= 1.0) => Err(InputError::invalid(
                        "sample.occupancy",
                        format!(
                            "{p} is not a probability in (0, 1]: give the fraction of occupied sites"
                        ),
                    )),
                    (None, Some(t)) if !(*t > 0.0 && *t <= full) => Err(InputError::invalid(
                        "sample.target_phi",
                        format!(
                            "{t} cannot be reached by a close-packed lattice: give 0 < target_phi ≤ {full:.4} (all sites occupied)"
                        ),
                    )),
                    _ => Ok(()),
                }
            }
            Self::Compaction(c) => c.validate(material),
            Self::Relax(c) => c.validate(material),
            Self::Import { path } | Self::Load { path } => {
                if path.as_os_str().is_empty() {
                    Err(InputError::invalid(
                        "sample.path",
                        "give the path of the sample file",
                    ))
                } else {
                    Ok(())
                }
            }
        }
    }

    /// Builds (or reads) the sample. `seed` drives the one RNG stream of this sample.
    pub fn build(
        &self,
        material: &Material,
        seed: u64,
        progress: Option<&ProgressBar>,
    ) -> Result<Sample, InputError> {
        self.validate(material)?;
        let r = material.radius;
        let sample = match self {
            Self::Rbd {
                footprint_x_um,
                footprint_z_um,
                particles,
                height_um,
                target_phi,
                slice_um,
                slice_center_um,
                largest_fragment,
            } => {
                let amount = match (particles, height_um) {
                    (Some(n), _) => RbdAmount::Particles(*n),
                    (None, Some(h)) => RbdAmount::HeightUm(*h),
                    (None, None) => unreachable!("validated"),
                };
                let p = RbdParams {
                    footprint_x_um: *footprint_x_um,
                    footprint_z_um: *footprint_z_um,
                    amount,
                    target_phi: *target_phi,
                };
                let s = rbd_with_progress(material, &p, seed, progress)?;
                apply_slice(s, material, slice_um, slice_center_um, *largest_fragment)?
            }
            Self::Bam {
                particles,
                migration,
                m1,
                m2,
                trajectory,
                center,
                random_pick,
                fallback_3_to_2,
                slice_um,
                slice_center_um,
                largest_fragment,
            } => {
                let p = BamParams {
                    particles: *particles,
                    migration: *migration,
                    m1: *m1,
                    m2: *m2,
                    trajectory: *trajectory,
                    center: *center,
                    random_pick: *random_pick,
                    fallback_3_to_2: *fallback_3_to_2,
                };
                let (s, _) = bam_with_stats(material, &p, seed, progress)?;
                apply_slice(s, material, slice_um, slice_center_um, *largest_fragment)?
            }
            Self::Lattice {
                size_um,
                occupancy,
                target_phi,
                stacking,
                largest_fragment,
            } => {
                let p = match (occupancy, target_phi) {
                    (Some(p), _) => *p,
                    (None, Some(t)) => *t / lattice_phi(material, 1.0),
                    (None, None) => 1.0,
                };
                let s = lattice(
                    material,
                    &LatticeParams {
                        size_um: *size_um,
                        occupancy: p.min(1.0),
                        stacking: *stacking,
                    },
                    seed,
                )?;
                if *largest_fragment {
                    largest_fragment_of(s, r)
                } else {
                    s
                }
            }
            Self::Import { path } => {
                return crate::io::original::import_original(path, Some(material)).map(|(s, _)| s);
            }
            Self::Load { path } => {
                return crate::io::sample_file::read_sample(path, Some(&material.params));
            }
            Self::Compaction(c) => {
                let base = c.base.build(material, seed, progress)?;
                compact(c, material, &base, seed, progress)?.0
            }
            Self::Relax(c) => {
                let base = c.base.build(material, seed, progress)?;
                let (mut s, out) = relax_sample(c, material, &base, progress)?;
                s.provenance.params = serde_json::json!({
                    "base": std::mem::take(&mut s.provenance.params),
                    "relax": out,
                });
                s
            }
        };
        self.finish_build(material, sample)
    }

    /// The last part of [`GeneratorSpec::build`] for a sample this spec built (also by
    /// the resumable compaction of `dustcal run`): refuses an empty sample and records the
    /// spec, the generator's own parameters, N, the contacts, the bulk φ and n_c in its
    /// provenance.
    pub(crate) fn finish_build(
        &self,
        material: &Material,
        mut sample: Sample,
    ) -> Result<Sample, InputError> {
        if sample.is_empty() {
            return Err(InputError::invalid(
                "sample.slice_um",
                "no grain is left after slicing: give a smaller slice or more particles",
            ));
        }
        let phi = observe::phi_bulk(&sample, material, observe::DEFAULT_INSET_RADII);
        let spec = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        let inner = std::mem::take(&mut sample.provenance.params);
        sample.provenance.params = serde_json::json!({
            "spec": spec,
            "generator": inner,
            "grains": sample.len(),
            "contacts": sample.contacts.len(),
            "phi_bulk": phi,
            "n_c": sample.coordination_number(),
        });
        Ok(sample)
    }
}

fn largest_fragment_of(s: Sample, r: f64) -> Sample {
    largest_fragment(&s, r)
}

fn check_slice(slice: &Option<[f64; 3]>) -> Result<(), InputError> {
    if let Some(s) = slice {
        for v in s {
            check_positive("slice_um", *v, "give the slice edges [x, y, z] in µm")?;
        }
    }
    Ok(())
}

fn apply_slice(
    s: Sample,
    material: &Material,
    slice_um: &Option<[f64; 3]>,
    center_um: &Option<[f64; 3]>,
    largest: bool,
) -> Result<Sample, InputError> {
    let Some(size) = slice_um else {
        return Ok(if largest {
            largest_fragment(&s, material.radius)
        } else {
            s
        });
    };
    let centre = match center_um {
        Some(c) => Vector3::new(c[0], c[1], c[2]) * CM_PER_UM,
        None => observe::centre_bounding_box(&s.positions).map_or(Vector3::zeros(), |b| b.center()),
    };
    let cut = Cuboid::centered(centre, Vector3::new(size[0], size[1], size[2]) * CM_PER_UM);
    let sliced = slice_cuboid(&s, &cut, material.radius);
    Ok(if largest {
        largest_fragment(&sliced, material.radius)
    } else {
        sliced
    })
}

/// One point of the φ–n_c map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRow {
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

/// What [`phi_nc_sweep`] maps out (the `[sweep]` table of a φ–n_c file, [`phi_nc`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepConfig {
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

impl Default for SweepConfig {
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
    config: &SweepConfig,
    csv: Option<&Path>,
    progress: Option<&ProgressBar>,
) -> Result<Vec<SweepRow>, InputError> {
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
                    rows.push(SweepRow {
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
            rows.push(SweepRow {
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
            rows.push(SweepRow {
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
