//! A dust sample: grain positions and motion plus the state of every contact, so that a
//! relaxed sample resumes exactly. Units inside: CGS (cm, cm s⁻¹, rad s⁻¹, dyn, dyn cm).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::material::MaterialParams;

/// The state of one particle–particle contact (model.md §3.1), stored once per pair.
///
/// `i < j`; the contact normal is n_c = (x_i − x_j)/|x_i − x_j| (from j to i).
/// `n1` is the contact pointer of grain i (≈ −n_c when relaxed), `n2` that of grain j
/// (≈ +n_c), both unit vectors in the space frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactState {
    pub i: u32,
    pub j: u32,
    pub n1: Vector3<f64>,
    pub n2: Vector3<f64>,
    /// Twisting angle φ [rad].
    pub twist: f64,
    /// Overlap stored at the previous force evaluation [cm] (viscoelastic damping).
    pub delta_stored: f64,
}

impl ContactState {
    /// A relaxed contact between `i < j` at their current positions: pointers along the
    /// line of centres, no twist, stored overlap = current overlap (model.md §8.1 fix).
    pub fn relaxed(i: u32, j: u32, xi: &Vector3<f64>, xj: &Vector3<f64>, radius: f64) -> Self {
        debug_assert!(i < j);
        let d = xi - xj;
        let dist = d.norm();
        let n = d / dist;
        Self {
            i,
            j,
            n1: -n,
            n2: n,
            twist: 0.0,
            delta_stored: 2.0 * radius - dist,
        }
    }
}

/// Where a sample came from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Provenance {
    /// Generator name, e.g. "rbd", "bam-center", "lattice", "compaction", "import-v1_10".
    pub generator: String,
    /// RNG seed (0 if none).
    pub seed: u64,
    /// Generator parameters as given (free-form JSON object).
    pub params: serde_json::Value,
    /// dustcal version that wrote it.
    pub software: String,
}

impl Provenance {
    /// The `software` entry of a sample this build writes: "dustcal <version>".
    pub fn this_software() -> String {
        format!("dustcal {}", env!("CARGO_PKG_VERSION"))
    }
}

/// A sample of identical spherical grains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub material: MaterialParams,
    /// Centres [cm].
    pub positions: Vec<Vector3<f64>>,
    /// Velocities [cm s⁻¹].
    pub velocities: Vec<Vector3<f64>>,
    /// Angular velocities [rad s⁻¹].
    pub angular_velocities: Vec<Vector3<f64>>,
    /// Forces of the last step [dyn] (empty if none: they are then recomputed).
    pub forces: Vec<Vector3<f64>>,
    /// Torques of the last step [dyn cm] (empty if none).
    pub torques: Vec<Vector3<f64>>,
    /// Pair contacts, sorted by (i, j) with i < j.
    pub contacts: Vec<ContactState>,
    pub provenance: Provenance,
}

impl Sample {
    /// A sample at rest with the given centres and no contacts yet.
    pub fn at_rest(
        material: MaterialParams,
        positions: Vec<Vector3<f64>>,
        provenance: Provenance,
    ) -> Self {
        let n = positions.len();
        Self {
            material,
            positions,
            velocities: vec![Vector3::zeros(); n],
            angular_velocities: vec![Vector3::zeros(); n],
            forces: Vec::new(),
            torques: Vec::new(),
            contacts: Vec::new(),
            provenance,
        }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Mean coordination number n_c = 2 N_contacts / N.
    pub fn coordination_number(&self) -> f64 {
        if self.is_empty() {
            0.0
        } else {
            2.0 * self.contacts.len() as f64 / self.len() as f64
        }
    }

    /// Rebuilds the contact list geometrically: every pair closer than 2r gets a relaxed
    /// contact (model.md §7.1 contact reset). Uses a cell grid; O(N).
    pub fn detect_contacts(&mut self, radius: f64) {
        let grid = crate::engine::neighbors::HashGrid::from_points(2.0 * radius, &self.positions);
        let mut contacts = Vec::new();
        for (i, xi) in self.positions.iter().enumerate() {
            for j in grid.within(&self.positions, xi, 2.0 * radius) {
                if (j as usize) > i {
                    contacts.push(ContactState::relaxed(
                        i as u32,
                        j,
                        xi,
                        &self.positions[j as usize],
                        radius,
                    ));
                }
            }
        }
        // Grown by doubling: give back the spare capacity (peak memory of large samples).
        contacts.shrink_to_fit();
        self.contacts = contacts;
    }

    /// The same sample with the grains renumbered along a Morton (Z-order) curve of
    /// cells of edge 2r, so that grains close in space are close in memory (better cache
    /// use in the contact loop). Contacts are renumbered and re-sorted; a contact whose
    /// grains swap order has its pointers swapped, so the physics is unchanged.
    pub fn sorted_spatially(&self, radius: f64) -> Self {
        let n = self.len();
        if n == 0 {
            return self.clone();
        }
        let min = self
            .positions
            .iter()
            .fold(Vector3::repeat(f64::INFINITY), |a, p| a.inf(p));
        let cell = 2.0 * radius;
        let spread = |v: u64| {
            // 21 bits per axis interleaved (Morton 1966).
            let mut x = v & 0x1f_ffff;
            x = (x | x << 32) & 0x1f_0000_0000_ffff;
            x = (x | x << 16) & 0x1f_0000_ff00_00ff;
            x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
            x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
            (x | x << 2) & 0x1249_2492_4924_9249
        };
        let key = |p: &Vector3<f64>| {
            let c = (p - min) / cell;
            spread(c.x as u64) | spread(c.y as u64) << 1 | spread(c.z as u64) << 2
        };
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by_key(|&k| (key(&self.positions[k as usize]), k));
        let mut new_index = vec![0u32; n];
        for (new, &old) in order.iter().enumerate() {
            new_index[old as usize] = new as u32;
        }
        let pick = |v: &Vec<Vector3<f64>>| {
            if v.is_empty() {
                Vec::new()
            } else {
                order.iter().map(|&k| v[k as usize]).collect()
            }
        };
        let mut contacts: Vec<ContactState> = self
            .contacts
            .iter()
            .map(|c| {
                let (i, j) = (new_index[c.i as usize], new_index[c.j as usize]);
                if i < j {
                    ContactState { i, j, ..*c }
                } else {
                    // i and j swap roles: n_c flips, pointers swap, the twist angle (about
                    // n_c) keeps its sense relative to the new normal.
                    ContactState {
                        i: j,
                        j: i,
                        n1: c.n2,
                        n2: c.n1,
                        ..*c
                    }
                }
            })
            .collect();
        contacts.sort_by_key(|c| (c.i, c.j));
        Self {
            material: self.material.clone(),
            positions: pick(&self.positions),
            velocities: pick(&self.velocities),
            angular_velocities: pick(&self.angular_velocities),
            forces: pick(&self.forces),
            torques: pick(&self.torques),
            contacts,
            provenance: self.provenance.clone(),
        }
    }
}
