//! A dust sample: grain positions and motion plus the state of every contact, so that a
//! relaxed sample resumes exactly. Units inside: CGS (cm, cm s⁻¹, rad s⁻¹, dyn, dyn cm).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::material::MaterialParams;

/// The state of one particle–particle contact (md-model §3.1), stored once per pair.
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
    /// line of centres, no twist, stored overlap = current overlap (md-model §8.1 fix).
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
    /// contact (md-model §7.1 contact reset). Uses a cell grid; O(N).
    pub fn detect_contacts(&mut self, radius: f64) {
        let grid = crate::neighbors::HashGrid::from_points(2.0 * radius, &self.positions);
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
        self.contacts = contacts;
    }
}
