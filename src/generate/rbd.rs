//! Random ballistic deposition onto a floor (model.md §6.1; [P] §3.1). y is vertical.
//!
//! Grains fall straight down (−y) at uniform random (x, z) in [r, X−r] × [r, Z−r] and stick
//! where they first touch a deposited grain (at d_eq) or the floor (y = r). Hit-and-stick,
//! no migration: bulk φ ≈ 0.15.

use indicatif::ProgressBar;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{check_count, check_positive, finish, progress_tick};
use crate::engine::neighbors::HashGrid;
use crate::error::InputError;
use crate::material::{CM_PER_UM, Material};
use crate::observe::{self, Cuboid};
use crate::sample::{Provenance, Sample};

/// Largest φ random thinning accepts as a target: RBD itself reaches only ≈ 0.15.
pub const RBD_MAX_TARGET_PHI: f64 = 0.15;

/// Bulk filling factor of an RBD deposit, φ ≈ 0.15 ([P] §2.1) [-].
pub const RBD_BULK_PHI: f64 = 0.15;

/// The grains an RBD deposit holds at its bulk φ over a footprint `x_um` × `z_um` and a
/// height `h_um` (or any cuboid of these edges) [-], for grains of radius `radius_um`.
pub fn deposit_grains(radius_um: f64, x_um: f64, z_um: f64, h_um: f64) -> f64 {
    let grain_um3 = 4.0 / 3.0 * std::f64::consts::PI * radius_um * radius_um * radius_um;
    RBD_BULK_PHI * x_um * z_um * h_um / grain_um3
}

/// How many grains to deposit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RbdAmount {
    /// Exactly this many grains.
    Particles(usize),
    /// Deposit until the highest grain surface reaches this height [µm].
    HeightUm(f64),
}

/// Parameters of [`rbd`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RbdParams {
    /// Footprint edge along x [µm].
    pub footprint_x_um: f64,
    /// Footprint edge along z [µm].
    pub footprint_z_um: f64,
    pub amount: RbdAmount,
    /// Optional random thinning to this bulk φ (must be below what RBD reaches).
    pub target_phi: Option<f64>,
}

/// The slab in which RBD's bulk φ is measured: the whole footprint in x and z, and
/// y ∈ [0.15, 0.65]·y_max (away from the floor layer and from the rough top).
pub fn rbd_bulk_cuboid(sample: &Sample, footprint_x: f64, footprint_z: f64) -> Option<Cuboid> {
    let top = sample
        .positions
        .iter()
        .map(|p| p.y)
        .fold(f64::NEG_INFINITY, f64::max);
    (top.is_finite() && top > 0.0).then(|| {
        Cuboid::new(
            Vector3::new(0.0, 0.15 * top, 0.0),
            Vector3::new(footprint_x, 0.65 * top, footprint_z),
        )
    })
}

/// Landing height of a grain dropped at (x, z): scan the grid column ±1 cell from the top
/// down; y = y_j + √(d² − ρ_h²) maximised over grains with ρ_h < d, else the floor y = r.
fn landing_height(
    grid: &HashGrid,
    positions: &[Vector3<f64>],
    x: f64,
    z: f64,
    top: f64,
    d: f64,
    r: f64,
) -> f64 {
    let c = grid.cell_size();
    let (kx, kz) = ((x / c).floor(), (z / c).floor());
    let mut layer = (top / c).floor();
    let mut best = f64::NEG_INFINITY;
    let mut stop: Option<f64> = None;
    while layer >= -1.0 {
        for dx in -1..=1 {
            for dz in -1..=1 {
                let p = Vector3::new(
                    (kx + dx as f64 + 0.5) * c,
                    (layer + 0.5) * c,
                    (kz + dz as f64 + 0.5) * c,
                );
                grid.for_each_candidate(&p, 0.0, |j| {
                    let q = positions[j as usize];
                    let rho2 = (q.x - x).powi(2) + (q.z - z).powi(2);
                    if rho2 < d * d {
                        best = best.max(q.y + (d * d - rho2).sqrt());
                    }
                });
            }
        }
        // A hit at layer k lands at y ≥ k c; grains below layer k−1 land lower (d < c).
        if best.is_finite() && stop.is_none() {
            stop = Some(layer - 1.0);
        }
        if stop.is_some_and(|s| layer <= s) {
            break;
        }
        layer -= 1.0;
    }
    if best.is_finite() { best.max(r) } else { r }
}

/// Random ballistic deposition (model.md §6.1). Deterministic for a given seed.
pub fn rbd(material: &Material, params: &RbdParams, seed: u64) -> Result<Sample, InputError> {
    rbd_with_progress(material, params, seed, None)
}

/// [`rbd`] with an optional progress bar (length = grains, when known).
pub fn rbd_with_progress(
    material: &Material,
    params: &RbdParams,
    seed: u64,
    progress: Option<&ProgressBar>,
) -> Result<Sample, InputError> {
    let r = material.radius;
    let d = material.equilibrium_distance();
    let fx = params.footprint_x_um * CM_PER_UM;
    let fz = params.footprint_z_um * CM_PER_UM;
    let min_um = 2.0 * material.params.radius_um;
    for (key, v) in [
        ("footprint_x_um", params.footprint_x_um),
        ("footprint_z_um", params.footprint_z_um),
    ] {
        check_positive(
            key,
            v,
            "give the footprint edge in µm, larger than one grain diameter",
        )?;
        if v <= min_um {
            return Err(InputError::invalid(
                format!("sample.{key}"),
                format!(
                    "{v} µm is not larger than a grain diameter ({min_um} µm): give a larger footprint"
                ),
            ));
        }
    }
    let (max_n, max_top) = match params.amount {
        RbdAmount::Particles(n) => {
            check_count("particles", n)?;
            (n, f64::INFINITY)
        }
        RbdAmount::HeightUm(h) => {
            check_positive("height_um", h, "give the deposit height in µm")?;
            if h <= min_um {
                return Err(InputError::invalid(
                    "sample.height_um",
                    format!("{h} µm is below a grain diameter: give a larger height"),
                ));
            }
            (super::MAX_PARTICLES, h * CM_PER_UM - r)
        }
    };
    if let Some(t) = params.target_phi
        && !(t > 0.0 && t <= RBD_MAX_TARGET_PHI)
    {
        return Err(InputError::invalid(
            "sample.target_phi",
            format!(
                "{t} cannot be reached by RBD (bulk φ ≈ 0.15; thinning only lowers it): give 0 < target_phi ≤ {RBD_MAX_TARGET_PHI}, or use method = \"bam\" / \"lattice\" for denser samples"
            ),
        ));
    }

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut grid = HashGrid::new(2.0 * r);
    let mut positions: Vec<Vector3<f64>> = Vec::new();
    let mut top = r;
    if let (Some(pb), RbdAmount::Particles(n)) = (progress, params.amount) {
        pb.set_length(n as u64);
    }
    while positions.len() < max_n {
        let x = r + (fx - 2.0 * r) * rng.random::<f64>();
        let z = r + (fz - 2.0 * r) * rng.random::<f64>();
        let y = landing_height(&grid, &positions, x, z, top, d, r);
        if y > max_top {
            break;
        }
        let p = Vector3::new(x, y, z);
        grid.insert(positions.len() as u32, &p);
        positions.push(p);
        top = top.max(y);
        progress_tick(progress, positions.len());
    }

    let mut sample = Sample::at_rest(material.params.clone(), positions, Provenance::default());
    let bulk = rbd_bulk_cuboid(&sample, fx, fz);
    let phi_deposited = bulk.map_or(0.0, |c| {
        observe::phi_in_cuboid(&sample.positions, material, &c)
    });
    let mut removed = 0usize;
    if let (Some(t), Some(_)) = (params.target_phi, bulk)
        && phi_deposited > t
    {
        // Remove exactly round(N(1 − t/φ)) grains chosen uniformly (partial Fisher–Yates).
        let n = sample.positions.len();
        let k = ((n as f64) * (1.0 - t / phi_deposited)).round() as usize;
        let mut idx: Vec<usize> = (0..n).collect();
        for a in 0..k {
            let b = rng.random_range(a..n);
            idx.swap(a, b);
        }
        let mut keep = vec![true; n];
        idx[..k].iter().for_each(|&i| keep[i] = false);
        sample.positions = sample
            .positions
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(p, _)| *p)
            .collect();
        removed = k;
    }
    let positions = std::mem::take(&mut sample.positions);
    let provenance = Provenance {
        generator: "rbd".into(),
        seed,
        params: serde_json::json!({
            "footprint_x_um": params.footprint_x_um,
            "footprint_z_um": params.footprint_z_um,
            "amount": params.amount,
            "target_phi": params.target_phi,
            "phi_deposited": phi_deposited,
            "removed_by_thinning": removed,
        }),
        software: Provenance::this_software(),
    };
    Ok(finish(material, positions, provenance))
}
