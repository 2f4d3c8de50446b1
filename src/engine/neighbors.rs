//! Unbounded uniform cell grid (spatial hash) for neighbour candidates.
//!
//! No fixed world box: cells are keyed by their integer coordinates in a hash map,
//! so samples may sit anywhere in space with any extent (model.md §8.11 pitfall).
//! Queries visit cells in a fixed order and return candidates in insertion order
//! per cell, so results are deterministic.

use nalgebra::Vector3;
use rustc_hash::FxHashMap;

/// Integer cell coordinates.
pub type CellKey = [i32; 3];

/// A grid of cubic cells of edge `cell_size`, holding point indices.
#[derive(Debug, Clone)]
pub struct HashGrid {
    cell_size: f64,
    inv_cell: f64,
    cells: FxHashMap<CellKey, Vec<u32>>,
}

impl HashGrid {
    /// An empty grid. `cell_size` must be positive and finite.
    pub fn new(cell_size: f64) -> Self {
        assert!(
            cell_size.is_finite() && cell_size > 0.0,
            "cell size must be positive"
        );
        Self {
            cell_size,
            inv_cell: 1.0 / cell_size,
            cells: FxHashMap::default(),
        }
    }

    /// A grid holding all `points` (indices 0..n).
    pub fn from_points(cell_size: f64, points: &[Vector3<f64>]) -> Self {
        let mut grid = Self::new(cell_size);
        grid.cells.reserve(points.len());
        for (i, p) in points.iter().enumerate() {
            grid.insert(i as u32, p);
        }
        grid
    }

    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    /// The key of the cell holding `p`.
    #[inline]
    pub fn key(&self, p: &Vector3<f64>) -> CellKey {
        [
            (p.x * self.inv_cell).floor() as i32,
            (p.y * self.inv_cell).floor() as i32,
            (p.z * self.inv_cell).floor() as i32,
        ]
    }

    pub fn insert(&mut self, index: u32, p: &Vector3<f64>) {
        let key = self.key(p);
        self.cells.entry(key).or_default().push(index);
    }

    /// Removes `index` stored at position `p` (no-op if absent).
    pub fn remove(&mut self, index: u32, p: &Vector3<f64>) {
        let key = self.key(p);
        if let Some(v) = self.cells.get_mut(&key) {
            v.retain(|&i| i != index);
        }
    }

    /// Calls `f(j)` for every stored index in the cells that can hold points within
    /// `radius` of `p`. Candidates still need a distance check.
    pub fn for_each_candidate(&self, p: &Vector3<f64>, radius: f64, mut f: impl FnMut(u32)) {
        let reach = (radius * self.inv_cell).ceil() as i32;
        let c = self.key(p);
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    if let Some(v) = self.cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                        v.iter().for_each(|&j| f(j));
                    }
                }
            }
        }
    }

    /// Indices of the points in `points` within `radius` of `p` (sorted ascending).
    pub fn within(&self, points: &[Vector3<f64>], p: &Vector3<f64>, radius: f64) -> Vec<u32> {
        let r2 = radius * radius;
        let mut out = Vec::new();
        self.for_each_candidate(p, radius, |j| {
            if (points[j as usize] - p).norm_squared() < r2 {
                out.push(j);
            }
        });
        out.sort_unstable();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_exactly_the_brute_force_neighbours_far_from_the_origin() {
        let mut pts = Vec::new();
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..500 {
            pts.push(Vector3::new(
                1e3 + rnd() * 10.0,
                -5e2 + rnd() * 10.0,
                rnd() * 10.0,
            ));
        }
        let grid = HashGrid::from_points(1.3, &pts);
        for (i, p) in pts.iter().enumerate().step_by(7) {
            let got = grid.within(&pts, p, 1.3);
            let want: Vec<u32> = (0..pts.len() as u32)
                .filter(|&j| (pts[j as usize] - p).norm_squared() < 1.69)
                .collect();
            assert_eq!(got, want, "point {i}");
        }
    }
}
