//! Sample generators (model.md §6; [P] §3): random ballistic deposition, ballistic
//! aggregation and migration, close-packed lattices, slicing, and the `[sample]` entry
//! point [`GeneratorSpec`]. Every generator places contacts at exactly d_eq = 2r − δ₀ and
//! creates the contact list geometrically (pairs closer than 2r, relaxed pointers, δ_stored
//! = current overlap), leaving no pair closer than d_eq(1 − 1e-9).

pub mod bam;
pub mod compaction;
pub mod lattice;
pub mod rbd;
pub mod relax;
pub mod slice;
mod spec_de;

use std::path::PathBuf;

use indicatif::ProgressBar;
use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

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
