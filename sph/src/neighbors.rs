//! Deterministic cell-list neighbour search with optional periodic axes.
//!
//! Every real particle gets its own candidate list, filled in a fixed order (cells in
//! lexicographic order, particles in index order within a cell), independent of the number
//! of threads (continuum.md §1.10).

use nalgebra::Vector3;
use rayon::prelude::*;

/// Periodic axes of the domain: axis k wraps on [lo_k, lo_k + len_k).
///
/// A periodic axis may deform: `rate_k` = dL_k/dt (m/s) with `lo_k` fixed, i.e. the box
/// follows the affine velocity field v_k = (rate_k/L_k)(x_k − lo_k). The image of particle b
/// shifted by n_k L_k then moves with v_b + n_k rate_k (the Lees–Edwards construction for a
/// homogeneous extension/compression); the right-hand side uses that image velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Periodic {
    /// Whether each axis is periodic.
    pub on: [bool; 3],
    /// Lower bound of each periodic axis (m).
    pub lo: [f64; 3],
    /// Period of each periodic axis (m).
    pub len: [f64; 3],
    /// Rate of change dL/dt of each period (m/s); 0 for a fixed box.
    pub rate: [f64; 3],
}

impl Periodic {
    /// Minimum-image separation vector.
    #[inline(always)]
    pub fn min_image(&self, mut d: Vector3<f64>) -> Vector3<f64> {
        for k in 0..3 {
            if self.on[k] {
                d[k] -= self.len[k] * (d[k] / self.len[k]).round();
            }
        }
        d
    }
    /// Minimum-image separation d = x_a − (x_b + n L) and the image numbers n (as f64).
    #[inline(always)]
    pub fn min_image_shift(&self, mut d: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let mut n = Vector3::zeros();
        for k in 0..3 {
            if self.on[k] {
                n[k] = (d[k] / self.len[k]).round();
                d[k] -= self.len[k] * n[k];
            }
        }
        (d, n)
    }
    /// Wrap a position into the periodic box.
    #[inline]
    pub fn wrap(&self, x: &mut Vector3<f64>) {
        for k in 0..3 {
            if self.on[k] {
                x[k] = self.lo[k] + (x[k] - self.lo[k]).rem_euclid(self.len[k]);
            }
        }
    }
    /// Wrap a position into the box and remap its velocity: a particle moved by −n L_k takes
    /// the image velocity v_k − n rate_k of a deforming box (Lees & Edwards 1972).
    #[inline]
    pub fn wrap_with_velocity(&self, x: &mut Vector3<f64>, v: &mut Vector3<f64>) {
        for k in 0..3 {
            if self.on[k] {
                let n = ((x[k] - self.lo[k]) / self.len[k]).floor();
                if n != 0.0 {
                    x[k] -= n * self.len[k];
                    v[k] -= n * self.rate[k];
                    // Guard the upper edge against round-off (x = lo + L exactly).
                    if x[k] >= self.lo[k] + self.len[k] || x[k] < self.lo[k] {
                        x[k] = self.lo[k] + (x[k] - self.lo[k]).rem_euclid(self.len[k]);
                    }
                }
            }
        }
    }
    /// True when any axis is periodic.
    pub fn any(&self) -> bool {
        self.on.iter().any(|&b| b)
    }
    /// True when a periodic axis changes its length.
    pub fn deforming(&self) -> bool {
        (0..3).any(|k| self.on[k] && self.rate[k] != 0.0)
    }
}

/// Neighbour candidate lists of the first `n_query` particles among all `n_all`.
#[derive(Debug, Default, Clone)]
pub struct NeighborList {
    /// Candidates per query particle (indices into the full particle set).
    pub lists: Vec<Vec<u32>>,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
}

impl NeighborList {
    /// Candidates of particle `a`.
    #[inline]
    pub fn of(&self, a: usize) -> &[u32] {
        &self.lists[a]
    }

    /// Build lists: j is a candidate of i when |x_i − x_j| (minimum image) < `radius`.
    /// `dim` = 2 ignores the z axis.
    pub fn build(
        &mut self,
        dim: usize,
        pos: &[Vector3<f64>],
        n_query: usize,
        radius: f64,
        per: &Periodic,
    ) {
        let n = pos.len();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for x in pos {
            for k in 0..dim {
                lo[k] = lo[k].min(x[k]);
                hi[k] = hi[k].max(x[k]);
            }
        }
        let mut nc = [1usize; 3];
        let mut cell = [radius; 3];
        for k in 0..dim {
            if per.on[k] {
                lo[k] = per.lo[k];
                hi[k] = per.lo[k] + per.len[k];
                nc[k] = ((per.len[k] / radius).floor() as usize).max(1);
                cell[k] = per.len[k] / nc[k] as f64;
            } else {
                let ext = (hi[k] - lo[k]).max(0.0);
                nc[k] = ((ext / radius).floor() as usize + 1).max(1);
            }
        }
        // Keep the grid small when a few particles fly far away.
        let cap = 8 * n.max(64);
        while nc[0] * nc[1] * nc[2] > cap {
            for k in 0..dim {
                if !per.on[k] && nc[k] > 1 {
                    nc[k] = nc[k].div_ceil(2);
                    cell[k] *= 2.0;
                }
            }
            if (0..dim).all(|k| per.on[k] || nc[k] == 1) {
                break;
            }
        }
        let cell_of = |x: &Vector3<f64>| -> [usize; 3] {
            let mut c = [0usize; 3];
            for k in 0..dim {
                let f = ((x[k] - lo[k]) / cell[k]).floor();
                c[k] = (f.max(0.0) as usize).min(nc[k] - 1);
            }
            c
        };
        let flat = |c: [usize; 3]| (c[2] * nc[1] + c[1]) * nc[0] + c[0];
        let ncells = nc[0] * nc[1] * nc[2];
        let mut counts = vec![0u32; ncells + 1];
        let cells: Vec<usize> = pos.iter().map(|x| flat(cell_of(x))).collect();
        for &c in &cells {
            counts[c + 1] += 1;
        }
        for i in 0..ncells {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; n];
        // Positions in cell order, so that the scan over one cell reads contiguous memory
        // instead of gathering pos[j] (the candidate order stays: cells in lexicographic
        // order, particles in index order within a cell).
        let mut spos = vec![Vector3::zeros(); n];
        for (i, &c) in cells.iter().enumerate() {
            let k = fill[c] as usize;
            items[k] = i as u32;
            spos[k] = pos[i];
            fill[c] += 1;
        }
        self.cell_start = counts;
        self.cell_items = items;
        self.lists.resize_with(n_query, Vec::new);
        self.lists.truncate(n_query);
        let r2 = radius * radius;
        let (cs, ci) = (&self.cell_start, &self.cell_items);
        let periodic = per.any();
        // A cell is skipped only when its gap exceeds the radius by a relative 1e-8, far
        // beyond the round-off of the cell bounds, so the candidate set is exactly that of
        // the full 27-cell scan.
        let r2_skip = r2 * (1.0 + 1e-8);
        self.lists.par_iter_mut().enumerate().for_each(|(i, list)| {
            list.clear();
            let xi = pos[i];
            let c = cell_of(&xi);
            // Squared distance from x_i to the slab of the neighbouring cell row −1/0/+1 along
            // each axis (0 for the own row); a cell farther than the radius holds no candidate
            // and is skipped (on a periodic axis the wrapped cell is not skipped).
            // A clamped coordinate (a far particle folded into an edge cell) lies outside its
            // cell: then the gap test is off for that particle.
            let mut gap2 = [[0.0f64; 3]; 3];
            let mut inside = true;
            for k in 0..dim {
                if !per.on[k] {
                    let below = xi[k] - (lo[k] + c[k] as f64 * cell[k]);
                    let above = lo[k] + (c[k] + 1) as f64 * cell[k] - xi[k];
                    inside &= below >= 0.0 && above >= 0.0;
                    gap2[k][0] = if below > 0.0 { below * below } else { 0.0 };
                    gap2[k][2] = if above > 0.0 { above * above } else { 0.0 };
                }
            }
            let mut range = [[0isize; 3]; 3];
            for (k, r) in range.iter_mut().enumerate() {
                *r = if k < dim { [-1, 0, 1] } else { [0, 0, 0] };
            }
            let mut visited: [usize; 27] = [usize::MAX; 27];
            let mut nv = 0;
            for dz in range[2] {
                for dy in range[1] {
                    for dx in range[0] {
                        let d = [dx, dy, dz];
                        let mut cc = [0usize; 3];
                        let mut ok = true;
                        let mut g2 = 0.0;
                        for k in 0..3 {
                            let v = c[k] as isize + d[k];
                            g2 += gap2[k][(d[k] + 1) as usize];
                            if v < 0 || v >= nc[k] as isize {
                                if per.on[k] {
                                    cc[k] = v.rem_euclid(nc[k] as isize) as usize;
                                } else {
                                    ok = false;
                                }
                            } else {
                                cc[k] = v as usize;
                            }
                        }
                        if !ok || (inside && g2 >= r2_skip) {
                            continue;
                        }
                        let f = flat(cc);
                        if visited[..nv].contains(&f) {
                            continue;
                        }
                        visited[nv] = f;
                        nv += 1;
                    }
                }
            }
            visited[..nv].sort_unstable();
            // Cells adjacent in the flat order are adjacent in `cell_items`: scan each run of
            // consecutive cells as one range (same order as cell by cell).
            let mut v = 0;
            while v < nv {
                let mut w = v + 1;
                while w < nv && visited[w] == visited[w - 1] + 1 {
                    w += 1;
                }
                let (s, e) = (cs[visited[v]] as usize, cs[visited[w - 1] + 1] as usize);
                v = w;
                // Branch-free compaction: every index is written, only the accepted ones
                // advance the end (a kept/rejected branch would be mispredicted often).
                let start = list.len();
                list.resize(start + (e - s), 0);
                let buf = &mut list[start..];
                let mut k = 0;
                for (&j, &xj) in ci[s..e].iter().zip(&spos[s..e]) {
                    let d = if periodic {
                        per.min_image(xi - xj)
                    } else {
                        xi - xj
                    };
                    buf[k] = j;
                    k += (d.norm_squared() < r2 && j as usize != i) as usize;
                }
                list.truncate(start + k);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform numbers in [0, 1) from a 64-bit LCG (Knuth's MMIX constants), seeded.
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn open_3d_search_with_cell_skipping_matches_brute_force() {
        // 3D, no periodic axis: the slab-gap skip of far cells must keep every candidate,
        // also for particles on cell faces (lattice points at multiples of the radius) and
        // with a far outlier that coarsens the grid and is clamped into an edge cell.
        let mut rnd = uniform(99);
        let radius = 0.25;
        let mut pos: Vec<Vector3<f64>> = (0..600)
            .map(|_| Vector3::new(rnd(), rnd(), 1.5 * rnd()))
            .collect();
        for i in 0..5 {
            for j in 0..5 {
                pos.push(Vector3::new(i as f64 * radius, j as f64 * radius, 0.5));
            }
        }
        for far in [None, Some(Vector3::new(40.0, -30.0, 25.0))] {
            let mut p = pos.clone();
            p.extend(far);
            let mut nl = NeighborList::default();
            nl.build(3, &p, p.len(), radius, &Periodic::default());
            for i in 0..p.len() {
                let mut want: Vec<u32> = (0..p.len() as u32)
                    .filter(|&j| {
                        j as usize != i && (p[i] - p[j as usize]).norm_squared() < radius * radius
                    })
                    .collect();
                let mut got = nl.of(i).to_vec();
                got.sort_unstable();
                want.sort_unstable();
                assert_eq!(got, want, "particle {i}, outlier {far:?}");
            }
        }
    }

    #[test]
    fn matches_brute_force_with_periodic_axis() {
        let mut pos = Vec::new();
        let mut rnd = uniform(12345);
        for _ in 0..400 {
            pos.push(Vector3::new(rnd(), 2.0 * rnd(), 0.0));
        }
        let per = Periodic {
            on: [true, false, false],
            lo: [0.0; 3],
            len: [1.0, 0.0, 0.0],
            ..Periodic::default()
        };
        let mut nl = NeighborList::default();
        nl.build(2, &pos, 300, 0.15, &per);
        for i in 0..300 {
            let mut want: Vec<u32> = (0..400u32)
                .filter(|&j| {
                    j as usize != i && per.min_image(pos[i] - pos[j as usize]).norm() < 0.15
                })
                .collect();
            let mut got = nl.of(i).to_vec();
            got.sort_unstable();
            want.sort_unstable();
            assert_eq!(got, want, "particle {i}");
        }
    }
}
