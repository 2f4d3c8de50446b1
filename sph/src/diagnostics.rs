//! Diagnostics: centre of mass, momenta, energy ledger, friends-of-friends fragments,
//! volume-averaged stresses and contact radius. All sums run sequentially in index order.

use crate::constitutive::von_mises;
use crate::neighbors::{NeighborList, Periodic};
use crate::sim::Particles;
use nalgebra::{Matrix3, Vector3};

/// Total mass of the free particles (kg; kg/m in 2D).
pub fn total_mass(p: &Particles) -> f64 {
    p.m[..p.n_free].iter().sum()
}

/// Centre of mass and its velocity of the free particles.
pub fn com(p: &Particles) -> (Vector3<f64>, Vector3<f64>) {
    let mut x = Vector3::zeros();
    let mut v = Vector3::zeros();
    let mut m = 0.0;
    for i in 0..p.n_free {
        x += p.m[i] * p.x[i];
        v += p.m[i] * p.v[i];
        m += p.m[i];
    }
    (x / m, v / m)
}

/// Linear momentum Σ m v (kg m/s).
pub fn momentum(p: &Particles) -> Vector3<f64> {
    (0..p.n_free).fold(Vector3::zeros(), |a, i| a + p.m[i] * p.v[i])
}

/// Angular momentum about the origin Σ m x × v.
pub fn angular_momentum(p: &Particles) -> Vector3<f64> {
    (0..p.n_free).fold(Vector3::zeros(), |a, i| a + p.m[i] * p.x[i].cross(&p.v[i]))
}

/// Energy ledger of the free particles (J; J/m in 2D).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Energies {
    /// Kinetic energy.
    pub kinetic: f64,
    /// Mechanical work stored or dissipated in the material, Σ m u.
    pub internal: f64,
    /// AV heat, Σ m u_AV.
    pub av_heat: f64,
    /// Deviatoric plastic work.
    pub plastic_deviatoric: f64,
    /// Compaction work on the Σ branch.
    pub compaction: f64,
}

/// Sum the energy ledger.
pub fn energies(p: &Particles) -> Energies {
    let mut e = Energies::default();
    for i in 0..p.n_free {
        e.kinetic += 0.5 * p.m[i] * p.v[i].norm_squared();
        e.internal += p.m[i] * p.u[i];
        e.av_heat += p.m[i] * p.u_av[i];
        e.plastic_deviatoric += p.m[i] * p.w_dev[i];
        e.compaction += p.m[i] * p.w_comp[i];
    }
    e
}

/// Volume-weighted mean Cauchy stress σ = −pI + S over the free particles selected by `sel`.
pub fn mean_stress(p: &Particles, sel: impl Fn(usize) -> bool) -> Matrix3<f64> {
    let mut acc = Matrix3::zeros();
    let mut vol = 0.0;
    for i in 0..p.n_free {
        if !sel(i) {
            continue;
        }
        let v = p.m[i] / p.rho[i];
        let mut s = p.s[i];
        for k in 0..3 {
            s[(k, k)] -= p.p[i];
        }
        acc += v * s;
        vol += v;
    }
    if vol > 0.0 { acc / vol } else { acc }
}

/// Sample volume Σ m/ρ (m³; m² in 2D).
pub fn volume(p: &Particles) -> f64 {
    (0..p.n_free).map(|i| p.m[i] / p.rho[i]).sum()
}

/// Mean filling factor by volume, Σ m / (ρ_s Σ m/ρ).
pub fn mean_phi(p: &Particles, rho_s: f64) -> f64 {
    total_mass(p) / (rho_s * volume(p))
}

/// Largest von Mises stress over yield of the selected particles.
pub fn max_yield_ratio(p: &Particles, sel: impl Fn(usize) -> bool) -> f64 {
    (0..p.n_free)
        .filter(|&i| sel(i))
        .map(|i| von_mises(&p.s[i]) / p.yield_y[i])
        .fold(0.0, f64::max)
}

/// Friends-of-friends groups with linking length `link` (m); returns the group masses sorted
/// in decreasing order. Deterministic union–find over the neighbour list.
pub fn fof_masses(p: &Particles, link: f64, dim: usize, per: &Periodic) -> Vec<f64> {
    let n = p.n_free;
    let mut nl = NeighborList::default();
    nl.build(dim, &p.x[..n], n, link, per);
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(par: &mut [usize], mut i: usize) -> usize {
        while par[i] != i {
            par[i] = par[par[i]];
            i = par[i];
        }
        i
    }
    for a in 0..n {
        for &b in nl.of(a) {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b as usize));
            if ra != rb {
                let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                parent[hi] = lo;
            }
        }
    }
    let mut mass = vec![0.0; n];
    for i in 0..n {
        let r = find(&mut parent, i);
        mass[r] += p.m[i];
    }
    let mut groups: Vec<f64> = mass.into_iter().filter(|&m| m > 0.0).collect();
    groups.sort_by(|a, b| b.total_cmp(a));
    groups
}
