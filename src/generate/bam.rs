//! Ballistic aggregation and migration, BAM (Shen et al. 2008; model.md §6.2; [P] §3.2).
//!
//! Grains are shot one by one at the growing aggregate. At the first touch (1 contact at
//! d_eq) the grain migrates, with probability m₁, to a spot touching two grains, and with
//! probability m₁m₂ to one touching three; expected contacts per added grain 1 + m₁ + m₁m₂.
//! The first-hit search marches the ray through the hash grid cell by cell (3-D DDA,
//! Amanatides & Woo 1987), so a shot costs O(1) expected, the whole growth O(N).

use indicatif::ProgressBar;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{check_count, finish, progress_tick, random_unit_vector};
use crate::engine::neighbors::HashGrid;
use crate::error::InputError;
use crate::material::Material;
use crate::sample::{Provenance, Sample};

/// Angles tried on each 2-contact circle (the original's 64).
pub const CIRCLE_STEPS: usize = 64;
/// Relative tolerance on distances: no grain may come closer than d_eq(1 − this).
pub const DIST_TOL: f64 = 1e-9;
/// Relative accuracy a migration spot must reach on its contact distances.
const SPOT_TOL: f64 = 1e-12;

/// Which migration spot a grain takes ([P] §3.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Migration {
    /// The spot closest to the impact point ("shortest migration").
    Shortest,
    /// A random spot among all valid ones ("random migration").
    Random,
    /// The spot closest to the centre ("center migration").
    #[serde(alias = "centre")]
    Center,
}

/// Shot trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Trajectory {
    /// Random impact parameter, uniform over the disc that can hit (Shen et al. 2008).
    #[default]
    RandomImpact,
    /// Every shot passes through the seed grain: zero impact parameter (the original).
    ThroughSeed,
}

/// What "center" migration measures to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CenterRef {
    /// The current centre of mass.
    #[default]
    Cms,
    /// The seed grain (the original).
    Seed,
}

/// How "random" migration picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RandomPick {
    /// Uniformly among all valid spots.
    #[default]
    Uniform,
    /// The first valid spot in scan order (the original).
    FirstFound,
}

/// Parameters of [`bam`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BamParams {
    pub particles: usize,
    pub migration: Migration,
    /// Probability of migrating to a 2-contact spot.
    pub m1: f64,
    /// Probability (given a migration) of going on to a 3-contact spot.
    pub m2: f64,
    pub trajectory: Trajectory,
    pub center: CenterRef,
    pub random_pick: RandomPick,
    /// A failed 3-contact search falls back to a 2-contact one (the original: no fallback).
    pub fallback_3_to_2: bool,
}

impl BamParams {
    /// Our defaults (random impact parameter, CMS, uniform pick, fallback) for a method.
    pub fn new(particles: usize, migration: Migration, m1: f64, m2: f64) -> Self {
        Self {
            particles,
            migration,
            m1,
            m2,
            trajectory: Trajectory::default(),
            center: CenterRef::default(),
            random_pick: RandomPick::default(),
            fallback_3_to_2: true,
        }
    }

    /// The original code's choices (model.md §6.2 and §10.8).
    pub fn original(particles: usize, migration: Migration, m1: f64, m2: f64) -> Self {
        Self {
            trajectory: Trajectory::ThroughSeed,
            center: CenterRef::Seed,
            random_pick: RandomPick::FirstFound,
            fallback_3_to_2: false,
            ..Self::new(particles, migration, m1, m2)
        }
    }
}

/// What happened during growth.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BamStats {
    /// Shots that missed (random impact parameter only) and were redrawn.
    pub misses: u64,
    /// Grains that stayed at 1, took 2 or 3 contacts.
    pub placed_1: u64,
    pub placed_2: u64,
    pub placed_3: u64,
    /// 3-contact searches that failed and fell back to 2 contacts (successfully).
    pub fallback_3_to_2: u64,
    /// Migration searches that failed and left the grain at 1 contact.
    pub failed_to_1: u64,
}

/// The first grain hit by the ray s + t u (t ∈ [0, t_end]) of a grain that touches at
/// distance d, by marching the grid's cells along the ray. Returns (grain, t).
fn first_hit(
    grid: &HashGrid,
    positions: &[Vector3<f64>],
    s: &Vector3<f64>,
    u: &Vector3<f64>,
    t_end: f64,
    d: f64,
) -> Option<(u32, f64)> {
    let c = grid.cell_size();
    let mut cell = grid.key(s);
    let mut step = [0i32; 3];
    let mut t_max = [f64::INFINITY; 3];
    let mut t_delta = [f64::INFINITY; 3];
    for k in 0..3 {
        if u[k] > 0.0 {
            step[k] = 1;
            t_max[k] = ((cell[k] as f64 + 1.0) * c - s[k]) / u[k];
            t_delta[k] = c / u[k];
        } else if u[k] < 0.0 {
            step[k] = -1;
            t_max[k] = (cell[k] as f64 * c - s[k]) / u[k];
            t_delta[k] = -c / u[k];
        }
    }
    let mut t_entry = 0.0f64;
    let mut best: Option<(u32, f64)> = None;
    loop {
        // A grain first touched at t sits within one cell of the cell holding s + t u.
        if t_entry > t_end || best.is_some_and(|(_, tb)| t_entry > tb) {
            break;
        }
        let centre = Vector3::new(
            (cell[0] as f64 + 0.5) * c,
            (cell[1] as f64 + 0.5) * c,
            (cell[2] as f64 + 0.5) * c,
        );
        grid.for_each_candidate(&centre, 0.99 * c, |j| {
            // Ray–sphere: t = a − √(a² − |w|² + d²), a = w·u, w = x_j − s.
            let w = positions[j as usize] - s;
            let a = w.dot(u);
            let disc = a * a - w.norm_squared() + d * d;
            if disc >= 0.0 {
                let t = a - disc.sqrt();
                if t >= 0.0
                    && t <= t_end
                    && best.is_none_or(|(jb, tb)| t < tb || (t == tb && j < jb))
                {
                    best = Some((j, t));
                }
            }
        });
        let k = if t_max[0] <= t_max[1] && t_max[0] <= t_max[2] {
            0
        } else if t_max[1] <= t_max[2] {
            1
        } else {
            2
        };
        if !t_max[k].is_finite() {
            break;
        }
        t_entry = t_max[k];
        cell[k] += step[k];
        t_max[k] += t_delta[k];
    }
    best
}

/// The two points at distance d from a, b and c (trilateration in the frame ex ∥ b − a).
fn trilaterate(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
    d: f64,
) -> Option<[Vector3<f64>; 2]> {
    let ab = b - a;
    let dab = ab.norm();
    let ex = ab / dab;
    let ac = c - a;
    let i = ex.dot(&ac);
    let ey_raw = ac - i * ex;
    let j = ey_raw.norm();
    if j < 1e-3 * d {
        return None; // nearly collinear: ill-conditioned
    }
    let ey = ey_raw / j;
    let ez = ex.cross(&ey);
    // x = (r₁² − r₂² + |ab|²)/(2|ab|), y = (r₁² − r₃² + i² + j²)/(2j) − i x/j, with r₁ = r₂ = r₃ = d.
    let x = 0.5 * dab;
    let y = (i * i + j * j) / (2.0 * j) - i * x / j;
    let z2 = d * d - x * x - y * y;
    if z2 < 0.0 {
        return None;
    }
    let z = z2.sqrt();
    let base = a + x * ex + y * ey;
    Some([base + z * ez, base - z * ez])
}

/// Candidate-spot bookkeeping for one migration search.
struct Search<'a> {
    positions: &'a [Vector3<f64>],
    /// Every grain that could block a spot (all within 2d of the first-hit grain).
    blockers: &'a [u32],
    d: f64,
    pick: Pick,
    metric_ref: Vector3<f64>,
    valid: Vec<Vector3<f64>>,
    best: Option<(f64, Vector3<f64>)>,
    first: Option<Vector3<f64>>,
}

#[derive(Clone, Copy)]
enum Pick {
    Min,
    All,
    First,
}

impl Search<'_> {
    fn done(&self) -> bool {
        matches!(self.pick, Pick::First) && self.first.is_some()
    }

    /// Tests spot `x` meant to touch `touching` at d; records it if valid.
    fn offer(&mut self, x: Vector3<f64>, touching: &[u32]) {
        let d = self.d;
        for &t in touching {
            let dist = (self.positions[t as usize] - x).norm();
            if (dist - d).abs() > SPOT_TOL * d {
                return;
            }
        }
        let dmin2 = (d * (1.0 - DIST_TOL)).powi(2);
        if self
            .blockers
            .iter()
            .any(|&b| (self.positions[b as usize] - x).norm_squared() < dmin2)
        {
            return;
        }
        match self.pick {
            Pick::Min => {
                let m = (x - self.metric_ref).norm_squared();
                if self.best.is_none_or(|(bm, _)| m < bm) {
                    self.best = Some((m, x));
                }
            }
            Pick::All => self.valid.push(x),
            Pick::First => {
                if self.first.is_none() {
                    self.first = Some(x);
                }
            }
        }
    }

    fn result(self, rng: &mut ChaCha8Rng) -> Option<Vector3<f64>> {
        match self.pick {
            Pick::Min => self.best.map(|(_, x)| x),
            Pick::First => self.first,
            Pick::All => {
                (!self.valid.is_empty()).then(|| self.valid[rng.random_range(0..self.valid.len())])
            }
        }
    }
}

/// Cell width of the original's neighbour grid, in radii (model.md §5.4: 2.1 r).
pub const ORIGINAL_CELL_RADII: f64 = 2.1;

/// Puts the migration neighbours of p1 into the original's scan order (model.md §6.2
/// step 5), which decides the spot a first-found ("random") migration takes: gathered
/// cell by cell from a grid of cells 2.1 r wide with boundaries at multiples of the
/// width from the origin (model.md §5.4), then the list reversed with probability ½.
/// The order of the cells and within a cell is not documented: here cells in
/// lexicographic (x, y, z) order, ascending index inside a cell. What matters is that
/// the order carries no bias for the grain's age: an index-sorted list (oldest first)
/// tries the pairs nearest the seed first and packs the aggregate denser (a 12 µm slice
/// of m₁ = m₂ = 1: φ_bulk 0.60 instead of the original's 0.57, docs/generators.md).
fn original_scan_order(
    others: &mut [u32],
    positions: &[Vector3<f64>],
    radius: f64,
    rng: &mut ChaCha8Rng,
) {
    let w = ORIGINAL_CELL_RADII * radius;
    others.sort_by_key(|&j| {
        let x = positions[j as usize];
        let c = |v: f64| (v / w).floor() as i64;
        (c(x.x), c(x.y), c(x.z), j)
    });
    if rng.random::<f64>() < 0.5 {
        others.reverse();
    }
}

/// Ballistic aggregation and migration. Deterministic for a given seed.
pub fn bam(material: &Material, params: &BamParams, seed: u64) -> Result<Sample, InputError> {
    bam_with_stats(material, params, seed, None).map(|(s, _)| s)
}

/// [`bam`] returning growth statistics, with an optional progress bar.
pub fn bam_with_stats(
    material: &Material,
    params: &BamParams,
    seed: u64,
    progress: Option<&ProgressBar>,
) -> Result<(Sample, BamStats), InputError> {
    check_count("particles", params.particles)?;
    for (key, v) in [("m1", params.m1), ("m2", params.m2)] {
        if !(0.0..=1.0).contains(&v) {
            return Err(InputError::invalid(
                format!("sample.{key}"),
                format!("{v} is not a probability: give a value in [0, 1]"),
            ));
        }
    }
    let r = material.radius;
    let d = material.equilibrium_distance();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut grid = HashGrid::new(2.0 * r);
    let mut positions: Vec<Vector3<f64>> = Vec::with_capacity(params.particles);
    let mut stats = BamStats::default();
    positions.push(Vector3::zeros());
    grid.insert(0, &positions[0]);
    let mut r_out = 0.0f64;
    let mut sum = Vector3::zeros();
    if let Some(pb) = progress {
        pb.set_length(params.particles as u64);
    }
    let mut neighbours: Vec<u32> = Vec::new();
    while positions.len() < params.particles {
        let n_now = positions.len();
        let reach = r_out + 4.0 * r;
        let (start, u, p1, t) = loop {
            let u = random_unit_vector(&mut rng);
            let start = match params.trajectory {
                Trajectory::ThroughSeed => -reach * u,
                Trajectory::RandomImpact => {
                    // Uniform point of the disc ⟂ u of radius R_out + d around the seed.
                    let e1 = if u.x.abs() < 0.9 {
                        u.cross(&Vector3::x())
                    } else {
                        u.cross(&Vector3::y())
                    }
                    .normalize();
                    let e2 = u.cross(&e1);
                    let rho = (r_out + d) * rng.random::<f64>().sqrt();
                    let ang = std::f64::consts::TAU * rng.random::<f64>();
                    rho * (ang.cos() * e1 + ang.sin() * e2) - reach * u
                }
            };
            match first_hit(&grid, &positions, &start, &u, 2.0 * reach, d) {
                Some((p1, t)) => break (start, u, p1, t),
                None => stats.misses += 1,
            }
        };
        let x1 = start + t * u;
        let want = if n_now >= 2 && rng.random::<f64>() < params.m1 {
            if n_now >= 3 && rng.random::<f64>() < params.m2 {
                3
            } else {
                2
            }
        } else {
            1
        };
        let mut placed = (x1, 1);
        if want > 1 {
            let xp1 = positions[p1 as usize];
            neighbours.clear();
            grid.for_each_candidate(&xp1, 2.0 * d, |j| {
                if (positions[j as usize] - xp1).norm_squared() < 4.0 * d * d * (1.0 + DIST_TOL) {
                    neighbours.push(j);
                }
            });
            neighbours.sort_unstable();
            let mut others: Vec<u32> = neighbours.iter().copied().filter(|&j| j != p1).collect();
            let metric_ref = match (params.migration, params.center) {
                (Migration::Center, CenterRef::Cms) => sum / n_now as f64,
                (Migration::Center, CenterRef::Seed) => Vector3::zeros(),
                _ => x1,
            };
            let pick = match (params.migration, params.random_pick) {
                (Migration::Random, RandomPick::Uniform) => Pick::All,
                (Migration::Random, RandomPick::FirstFound) => Pick::First,
                _ => Pick::Min,
            };
            if matches!(pick, Pick::First) {
                original_scan_order(&mut others, &positions, r, &mut rng);
            }
            let mut attempt = want;
            loop {
                let mut search = Search {
                    positions: &positions,
                    blockers: &neighbours,
                    d,
                    pick,
                    metric_ref,
                    valid: Vec::new(),
                    best: None,
                    first: None,
                };
                if attempt == 3 {
                    'pairs: for (a, &pa) in others.iter().enumerate() {
                        for &pb in &others[a + 1..] {
                            if (positions[pa as usize] - positions[pb as usize]).norm_squared()
                                >= 4.0 * d * d
                            {
                                continue;
                            }
                            if let Some(spots) = trilaterate(
                                &xp1,
                                &positions[pa as usize],
                                &positions[pb as usize],
                                d,
                            ) {
                                for x in spots {
                                    search.offer(x, &[p1, pa, pb]);
                                }
                            }
                            if search.done() {
                                break 'pairs;
                            }
                        }
                    }
                } else {
                    for &p2 in &others {
                        // Circle of spots at d from p1 and p2: centre the midpoint, radius √(d² − l²/4).
                        let x2 = positions[p2 as usize];
                        let l = (x2 - xp1).norm();
                        let rho2 = d * d - 0.25 * l * l;
                        if rho2 <= 0.0 {
                            continue;
                        }
                        let n = (x2 - xp1) / l;
                        let k1 = loop {
                            let k = n.cross(&random_unit_vector(&mut rng));
                            if k.norm() > 1e-3 {
                                break k.normalize();
                            }
                        };
                        let k2 = n.cross(&k1);
                        let mid = 0.5 * (xp1 + x2);
                        let rho = rho2.sqrt();
                        for a in 0..CIRCLE_STEPS {
                            let ang = std::f64::consts::TAU * a as f64 / CIRCLE_STEPS as f64;
                            search.offer(mid + rho * (ang.cos() * k1 + ang.sin() * k2), &[p1, p2]);
                        }
                        if search.done() {
                            break;
                        }
                    }
                }
                if let Some(x) = search.result(&mut rng) {
                    if attempt == 2 && want == 3 {
                        stats.fallback_3_to_2 += 1;
                    }
                    placed = (x, attempt);
                    break;
                }
                if attempt == 3 && params.fallback_3_to_2 {
                    attempt = 2;
                } else {
                    stats.failed_to_1 += 1;
                    break;
                }
            }
        }
        match placed.1 {
            1 => stats.placed_1 += 1,
            2 => stats.placed_2 += 1,
            _ => stats.placed_3 += 1,
        }
        let x = placed.0;
        grid.insert(positions.len() as u32, &x);
        positions.push(x);
        r_out = r_out.max(x.norm());
        sum += x;
        progress_tick(progress, positions.len());
    }
    // Centre the CMS on the origin (model.md §6.2 step 8).
    let cms = positions.iter().fold(Vector3::zeros(), |a, p| a + p) / positions.len() as f64;
    positions.iter_mut().for_each(|p| *p -= cms);
    let name = match params.migration {
        Migration::Shortest => "bam-shortest",
        Migration::Random => "bam-random",
        Migration::Center => "bam-center",
    };
    let provenance = Provenance {
        generator: name.into(),
        seed,
        params: serde_json::json!({"bam": params, "stats": stats}),
        software: Provenance::this_software(),
    };
    Ok((finish(material, positions, provenance), stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trilateration_hits_all_three() {
        let d = 1.0;
        let a = Vector3::new(0.0, 0.0, 0.0);
        let b = Vector3::new(1.0, 0.0, 0.0);
        let c = Vector3::new(0.4, 0.9, 0.0);
        let [p, q] = trilaterate(&a, &b, &c, d).unwrap();
        for x in [p, q] {
            for y in [a, b, c] {
                assert!(((x - y).norm() - d).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn ray_march_finds_the_nearest_grain() {
        let c = 1.0;
        let pts = vec![
            Vector3::new(5.0, 0.1, 0.0),
            Vector3::new(3.0, -0.2, 0.1),
            Vector3::new(9.0, 0.0, 0.0),
        ];
        let grid = HashGrid::from_points(c, &pts);
        let s = Vector3::new(-2.0, 0.0, 0.0);
        let (j, t) = first_hit(&grid, &pts, &s, &Vector3::x(), 20.0, 0.9).unwrap();
        assert_eq!(j, 1);
        assert!(((s + t * Vector3::x() - pts[1]).norm() - 0.9).abs() < 1e-12);
    }
}
