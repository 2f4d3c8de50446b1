//! Observables used everywhere: the filling factor φ, the coordination number n_c and the
//! contact-number histogram (see `docs/generators.md` for the definitions chosen).
//!
//! **φ, the one definition** ([P] §3: φ = N V_p / V): N is the number of grain *centres*
//! inside a measuring region of volume V. For cuboid samples the measuring region is the
//! bounding box of the grain centres shrunk by an inset on every side ([`phi_bulk`], default
//! inset 2r), which keeps the rough or cut surface out of the estimate. The box-wall variant
//! ([`phi_box_walls`]) divides all N V_p by the volume of the box that walls touching the
//! outermost grains would enclose (what a wall-measured φ reports; biased low by the surface).

use nalgebra::Vector3;

use crate::engine::neighbors::HashGrid;
use crate::material::Material;
use crate::sample::Sample;

/// Default inset of the measuring cuboid from the grain-centre bounding box, in radii.
pub const DEFAULT_INSET_RADII: f64 = 2.0;

/// An axis-aligned cuboid [cm].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

impl Cuboid {
    pub fn new(min: Vector3<f64>, max: Vector3<f64>) -> Self {
        Self { min, max }
    }

    /// The cuboid of edge lengths `size` centred on `center`.
    pub fn centered(center: Vector3<f64>, size: Vector3<f64>) -> Self {
        Self {
            min: center - 0.5 * size,
            max: center + 0.5 * size,
        }
    }

    pub fn size(&self) -> Vector3<f64> {
        self.max - self.min
    }

    pub fn center(&self) -> Vector3<f64> {
        0.5 * (self.min + self.max)
    }

    /// Volume [cm³] (0 for an empty or inverted cuboid).
    pub fn volume(&self) -> f64 {
        let s = self.size();
        if s.x <= 0.0 || s.y <= 0.0 || s.z <= 0.0 {
            0.0
        } else {
            s.x * s.y * s.z
        }
    }

    /// Closed containment test.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }

    /// The cuboid shrunk by `d` on every side (None if nothing is left).
    pub fn inset(&self, d: f64) -> Option<Self> {
        let c = Self {
            min: self.min.add_scalar(d),
            max: self.max.add_scalar(-d),
        };
        (c.volume() > 0.0).then_some(c)
    }
}

/// Bounding box of the grain centres (None for an empty sample).
pub fn centre_bounding_box(positions: &[Vector3<f64>]) -> Option<Cuboid> {
    let first = positions.first()?;
    let (mut min, mut max) = (*first, *first);
    for p in positions {
        min = min.inf(p);
        max = max.sup(p);
    }
    Some(Cuboid { min, max })
}

/// Bounding box of the grain surfaces: centres ± r (where walls fitted to the sample sit).
pub fn surface_bounding_box(positions: &[Vector3<f64>], radius: f64) -> Option<Cuboid> {
    centre_bounding_box(positions).map(|b| Cuboid {
        min: b.min.add_scalar(-radius),
        max: b.max.add_scalar(radius),
    })
}

/// Centre of mass of identical grains [cm] (zero for an empty set).
pub fn centre_of_mass(positions: &[Vector3<f64>]) -> Vector3<f64> {
    if positions.is_empty() {
        return Vector3::zeros();
    }
    positions.iter().fold(Vector3::zeros(), |a, p| a + p) / positions.len() as f64
}

/// Radius of gyration R_g = √(⟨|x − x_cms|²⟩) [cm].
pub fn radius_of_gyration(positions: &[Vector3<f64>]) -> f64 {
    if positions.is_empty() {
        return 0.0;
    }
    let c = centre_of_mass(positions);
    (positions
        .iter()
        .map(|p| (p - c).norm_squared())
        .sum::<f64>()
        / positions.len() as f64)
        .sqrt()
}

/// φ = N_in V_p / V over a cuboid, N_in = centres inside ([P] §3 Eq. 1).
pub fn phi_in_cuboid(positions: &[Vector3<f64>], material: &Material, cuboid: &Cuboid) -> f64 {
    let v = cuboid.volume();
    if v <= 0.0 {
        return 0.0;
    }
    let n = positions.iter().filter(|p| cuboid.contains(p)).count();
    n as f64 * material.grain_volume() / v
}

/// φ = N_in V_p / (4π R³/3) over a sphere, N_in = centres inside ([P] §3 Eq. 1).
pub fn phi_in_sphere(
    positions: &[Vector3<f64>],
    material: &Material,
    centre: &Vector3<f64>,
    radius: f64,
) -> f64 {
    if radius <= 0.0 {
        return 0.0;
    }
    let n = positions
        .iter()
        .filter(|p| (*p - centre).norm_squared() <= radius * radius)
        .count();
    n as f64 * material.grain_volume() / (4.0 / 3.0 * std::f64::consts::PI * radius.powi(3))
}

/// The default measuring cuboid: the grain-centre bounding box shrunk by `inset` [cm].
pub fn measuring_cuboid(positions: &[Vector3<f64>], inset: f64) -> Option<Cuboid> {
    centre_bounding_box(positions)?.inset(inset)
}

/// φ of a cuboid sample, the project's definition: centres in the measuring cuboid
/// (centre bounding box shrunk by `inset_radii`·r), φ = N_in V_p / V (see module docs).
pub fn phi_bulk(sample: &Sample, material: &Material, inset_radii: f64) -> f64 {
    match measuring_cuboid(&sample.positions, inset_radii * material.radius) {
        Some(c) => phi_in_cuboid(&sample.positions, material, &c),
        None => 0.0,
    }
}

/// [`phi_bulk`] of bare centres (e.g. a running simulation's positions) [-].
pub fn phi_bulk_of(positions: &[Vector3<f64>], material: &Material, inset_radii: f64) -> f64 {
    match measuring_cuboid(positions, inset_radii * material.radius) {
        Some(c) => phi_in_cuboid(positions, material, &c),
        None => 0.0,
    }
}

/// Largest pair overlap 2r − d over the stored contacts [cm] (0 without contacts).
pub fn max_overlap(sample: &Sample, radius: f64) -> f64 {
    sample
        .contacts
        .iter()
        .map(|c| {
            2.0 * radius - (sample.positions[c.i as usize] - sample.positions[c.j as usize]).norm()
        })
        .fold(0.0, f64::max)
}

/// Box-wall variant: φ = N V_p / V_box, V_box = bounding box of the grain surfaces.
pub fn phi_box_walls(sample: &Sample, material: &Material) -> f64 {
    match surface_bounding_box(&sample.positions, material.radius) {
        Some(b) if b.volume() > 0.0 => sample.len() as f64 * material.grain_volume() / b.volume(),
        _ => 0.0,
    }
}

/// Fraction of the cuboid's volume covered by grain material, estimated on `points`
/// quasi-random points (Roberts' R₃ additive recurrence, free of the aliasing a regular grid
/// has on lattices); a cross-check of the centre-counting φ. Error ≈ 1/points.
pub fn phi_volume_fraction(
    positions: &[Vector3<f64>],
    material: &Material,
    cuboid: &Cuboid,
    points: usize,
) -> f64 {
    let n = points.max(1);
    let r = material.radius;
    let grid = HashGrid::from_points(2.0 * r, positions);
    // Plastic-number generalisation of the golden ratio: g³ = g + 1 (Roberts 2018).
    let g = 1.324_717_957_244_746_f64;
    let alpha = [1.0 / g, 1.0 / (g * g), 1.0 / (g * g * g)];
    let s = cuboid.size();
    let mut covered = 0usize;
    for k in 0..n {
        let f = |a: usize| (0.5 + alpha[a] * (k as f64 + 1.0)).fract();
        let p = cuboid.min + Vector3::new(f(0) * s.x, f(1) * s.y, f(2) * s.z);
        let mut hit = false;
        grid.for_each_candidate(&p, r, |j| {
            hit |= (positions[j as usize] - p).norm_squared() < r * r
        });
        covered += hit as usize;
    }
    covered as f64 / n as f64
}

/// Number of pair contacts of every grain (from the contact list).
pub fn contact_counts(sample: &Sample) -> Vec<u32> {
    let mut counts = vec![0u32; sample.len()];
    for c in &sample.contacts {
        counts[c.i as usize] += 1;
        counts[c.j as usize] += 1;
    }
    counts
}

/// Mean coordination number n_c = 2 N_contacts / N ([P] §3).
pub fn mean_coordination(sample: &Sample) -> f64 {
    sample.coordination_number()
}

/// Mean number of contacts of the grains whose centres satisfy `inside` (None if none).
pub fn mean_coordination_where(
    sample: &Sample,
    inside: impl Fn(&Vector3<f64>) -> bool,
) -> Option<f64> {
    let counts = contact_counts(sample);
    let (mut n, mut sum) = (0usize, 0u64);
    for (p, &c) in sample.positions.iter().zip(&counts) {
        if inside(p) {
            n += 1;
            sum += c as u64;
        }
    }
    (n > 0).then(|| sum as f64 / n as f64)
}

/// Mean n_c of the grains with centres in a cuboid (None if none).
pub fn mean_coordination_in(sample: &Sample, cuboid: &Cuboid) -> Option<f64> {
    mean_coordination_where(sample, |p| cuboid.contains(p))
}

/// Contact-number histogram: `h[k]` = number of grains with exactly k contacts.
pub fn contact_histogram(sample: &Sample) -> Vec<u64> {
    let counts = contact_counts(sample);
    let kmax = counts.iter().copied().max().unwrap_or(0) as usize;
    let mut h = vec![0u64; kmax + 1];
    for c in counts {
        h[c as usize] += 1;
    }
    h
}

/// The central measuring sphere of an aggregate: centred on the CMS with radius
/// `fraction`·R_c, R_c = √(5/3) R_g the characteristic radius (Shen et al. 2008 Eq. 3 form).
pub fn central_sphere(positions: &[Vector3<f64>], fraction: f64) -> (Vector3<f64>, f64) {
    let rc = (5.0f64 / 3.0).sqrt() * radius_of_gyration(positions);
    (centre_of_mass(positions), fraction * rc)
}

/// Shen et al. (2008) global filling factor φ_c = N (r/R_c)³, R_c = √(5/3) R_g.
pub fn phi_characteristic(positions: &[Vector3<f64>], radius: f64) -> f64 {
    let rc = (5.0f64 / 3.0).sqrt() * radius_of_gyration(positions);
    if rc <= 0.0 {
        0.0
    } else {
        positions.len() as f64 * (radius / rc).powi(3)
    }
}

/// Bulk φ and n_c of an aggregate measured in its central sphere (radius `fraction`·R_c).
pub fn aggregate_bulk(sample: &Sample, material: &Material, fraction: f64) -> (f64, Option<f64>) {
    let (c, rm) = central_sphere(&sample.positions, fraction);
    let phi = phi_in_sphere(&sample.positions, material, &c, rm);
    let nc = mean_coordination_where(sample, |p| (p - c).norm_squared() <= rm * rm);
    (phi, nc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_inset_and_volume() {
        let c = Cuboid::new(Vector3::zeros(), Vector3::new(2.0, 3.0, 4.0));
        assert_eq!(c.volume(), 24.0);
        assert_eq!(c.inset(0.5).unwrap().volume(), 1.0 * 2.0 * 3.0);
        assert!(c.inset(1.0).is_none());
    }

    #[test]
    fn histogram_counts_grains() {
        let m = Material::silicate();
        let d = m.equilibrium_distance();
        let pos = vec![
            Vector3::zeros(),
            Vector3::new(d, 0.0, 0.0),
            Vector3::new(2.0 * d, 0.0, 0.0),
            Vector3::new(10.0 * d, 0.0, 0.0),
        ];
        let mut s = Sample::at_rest(m.params.clone(), pos, Default::default());
        s.detect_contacts(m.radius);
        assert_eq!(contact_histogram(&s), vec![1, 2, 1]);
        assert_eq!(mean_coordination(&s), 1.0);
    }
}
