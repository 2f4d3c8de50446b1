//! Close-packed lattice with random site occupancy (model.md §6.3; [P] Fig. 1 "hexagonal").
//!
//! Close-packed layers lie in the x–z plane and stack along y (vertical), spacing d_eq, so
//! every nearest-neighbour pair sits exactly at the equilibrium distance. Stacking ABC (fcc,
//! what the original builds) or ABAB (hcp). Each site is occupied with probability p:
//! φ ≈ 0.7405 p (2r/d_eq)³, bulk n_c ≈ 12 p. The cuboid is centred on the origin.

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{check_positive, finish};
use crate::error::InputError;
use crate::material::{CM_PER_UM, Material};
use crate::sample::{Provenance, Sample};

/// φ of a fully occupied close packing, π/(3√2) (Kepler; Gauss 1831).
pub const CLOSE_PACKED_PHI: f64 = std::f64::consts::PI / (3.0 * std::f64::consts::SQRT_2);

/// Layer stacking sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Stacking {
    /// ABCABC…: face-centred cubic (the original code).
    #[default]
    #[serde(alias = "fcc")]
    Abc,
    /// ABAB…: hexagonal close packing.
    #[serde(alias = "hcp")]
    Abab,
}

/// Parameters of [`lattice`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatticeParams {
    /// Cuboid edge lengths (x, y, z) [µm]; grains lie wholly inside.
    pub size_um: [f64; 3],
    /// Site occupancy probability p ∈ (0, 1].
    pub occupancy: f64,
    pub stacking: Stacking,
}

/// φ a lattice of occupancy p reaches: 0.7405 p (2r/d_eq)³ (site volume d_eq³/√2).
pub fn lattice_phi(material: &Material, occupancy: f64) -> f64 {
    occupancy * material.grain_volume() * std::f64::consts::SQRT_2
        / material.equilibrium_distance().powi(3)
}

/// A measuring cuboid inside the lattice of `params` whose faces lie halfway between
/// lattice planes and span whole periods along x (d), y (layer spacing d√(2/3)) and z
/// (two rows, d√3), so centre counting gives φ without boundary bias; every grain in
/// it is at least d_eq from the block's outer grains (interior: all 12 sites inside).
pub fn lattice_measuring_cuboid(
    material: &Material,
    params: &LatticeParams,
) -> Option<crate::observe::Cuboid> {
    let r = material.radius;
    let d = material.equilibrium_distance();
    let u = d / (2.0 * 3f64.sqrt());
    let spacing = [0.5 * d, d * (2.0f64 / 3.0).sqrt(), u];
    let period = [d, spacing[1], 6.0 * u];
    let mut lo = Vector3::zeros();
    let mut hi = Vector3::zeros();
    for a in 0..3 {
        let size = params.size_um[a] * CM_PER_UM;
        let (o, s) = (-0.5 * size + r, spacing[a]);
        let k0 = ((1.01 * d + 0.5 * s) / s).ceil();
        lo[a] = o + k0 * s - 0.5 * s;
        let m = ((0.5 * size - r - 1.01 * d - lo[a]) / period[a]).floor();
        if m < 1.0 {
            return None;
        }
        hi[a] = lo[a] + m * period[a];
    }
    Some(crate::observe::Cuboid::new(lo, hi))
}

/// Builds the lattice. Deterministic for a given seed (one draw per site, in site order).
pub fn lattice(
    material: &Material,
    params: &LatticeParams,
    seed: u64,
) -> Result<Sample, InputError> {
    let p = params.occupancy;
    if !(p > 0.0 && p <= 1.0) {
        return Err(InputError::invalid(
            "sample.occupancy",
            format!(
                "{p} is not a probability in (0, 1]: give the fraction of occupied sites (φ ≈ 0.74·occupancy)"
            ),
        ));
    }
    let r = material.radius;
    let d = material.equilibrium_distance();
    let mut size = Vector3::zeros();
    for (k, &s) in params.size_um.iter().enumerate() {
        check_positive("size_um", s, "give the cuboid edge lengths [x, y, z] in µm")?;
        size[k] = s * CM_PER_UM;
        if size[k] < 2.0 * r {
            return Err(InputError::invalid(
                "sample.size_um",
                format!("edge {s} µm is below a grain diameter: give larger edges"),
            ));
        }
    }
    // Layer spacing d√(2/3); rows along x spaced d, rows spaced d√3/2 along z (hexagonal layer).
    let h = d * (2.0f64 / 3.0).sqrt();
    let row = d * 3f64.sqrt() / 2.0;
    let shift = Vector3::new(0.5 * d, 0.0, d / (2.0 * 3f64.sqrt()));
    let (nx, ny, nz) = (
        (size.x / d).ceil() as i64 + 2,
        ((size.y - 2.0 * r) / h).floor() as i64,
        (size.z / row).ceil() as i64 + 2,
    );
    let lo = Vector3::from_element(r);
    let hi = size.add_scalar(-r);
    let tol = 1e-9 * r;
    let total = (nx + 3) * (ny + 1) * (nz + 3);
    if total > 4 * super::MAX_PARTICLES as i64 {
        return Err(InputError::invalid(
            "sample.size_um",
            "the cuboid holds too many sites: give smaller edges",
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut positions = Vec::new();
    for k in 0..=ny {
        let layer_shift = match params.stacking {
            Stacking::Abc => (k % 3) as f64,
            Stacking::Abab => (k % 2) as f64,
        } * shift;
        for j in -2..=nz {
            for i in -2..=nx {
                let x = lo.x + i as f64 * d + (j.rem_euclid(2)) as f64 * 0.5 * d + layer_shift.x;
                let y = lo.y + k as f64 * h;
                let z = lo.z + j as f64 * row + layer_shift.z;
                let q = Vector3::new(x, y, z);
                if (0..3).all(|a| q[a] >= lo[a] - tol && q[a] <= hi[a] + tol) {
                    // Every in-box site draws once, occupied or not: layout-independent stream.
                    if rng.random::<f64>() < p {
                        positions.push(q - 0.5 * size);
                    }
                }
            }
        }
    }
    let provenance = Provenance {
        generator: "lattice".into(),
        seed,
        params: serde_json::json!({"size_um": params.size_um, "occupancy": p, "stacking": params.stacking}),
        software: Provenance::this_software(),
    };
    Ok(finish(material, positions, provenance))
}
