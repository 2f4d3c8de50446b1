//! Slicing a cuboid out of a larger aggregate and keeping its largest connected fragment
//! (model.md §6.2 "Cake from BAM": `sliceBox` + `filterFragments`).

use nalgebra::Vector3;

use crate::engine::neighbors::HashGrid;
use crate::observe::Cuboid;
use crate::sample::{ContactState, Sample};

/// The grains with `keep[i]`, with their motion, forces and the contacts among them
/// (indices remapped, order kept, so contacts stay sorted). Provenance is kept.
pub fn subset(sample: &Sample, keep: &[bool]) -> Sample {
    assert_eq!(keep.len(), sample.len(), "keep mask length");
    let mut new_id = vec![u32::MAX; sample.len()];
    let mut n = 0u32;
    for (i, &k) in keep.iter().enumerate() {
        if k {
            new_id[i] = n;
            n += 1;
        }
    }
    let pick = |v: &Vec<Vector3<f64>>| -> Vec<Vector3<f64>> {
        if v.len() != keep.len() {
            return Vec::new();
        }
        v.iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .map(|(x, _)| *x)
            .collect()
    };
    // Counted first so the list is allocated once at its size (peak memory of large cuts).
    let kept = |c: &&ContactState| keep[c.i as usize] && keep[c.j as usize];
    let mut contacts = Vec::with_capacity(sample.contacts.iter().filter(kept).count());
    contacts.extend(sample.contacts.iter().filter(kept).map(|c| {
        let mut c = *c;
        c.i = new_id[c.i as usize];
        c.j = new_id[c.j as usize];
        c
    }));
    Sample {
        material: sample.material.clone(),
        positions: pick(&sample.positions),
        velocities: pick(&sample.velocities),
        angular_velocities: pick(&sample.angular_velocities),
        forces: pick(&sample.forces),
        torques: pick(&sample.torques),
        contacts,
        provenance: sample.provenance.clone(),
    }
}

/// Keeps the grains whose whole sphere lies inside `cuboid` (centres inside it shrunk by r).
pub fn slice_cuboid(sample: &Sample, cuboid: &Cuboid, radius: f64) -> Sample {
    let keep: Vec<bool> = match cuboid.inset(radius) {
        Some(inner) => sample.positions.iter().map(|p| inner.contains(p)).collect(),
        None => vec![false; sample.len()],
    };
    subset(sample, &keep)
}

fn find(parent: &mut [u32], mut a: u32) -> u32 {
    while parent[a as usize] != a {
        parent[a as usize] = parent[parent[a as usize] as usize];
        a = parent[a as usize];
    }
    a
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        // Smaller root wins: labels do not depend on the order of unions.
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        parent[hi as usize] = lo;
    }
}

/// Fragment label (smallest grain index of its fragment) of every grain. Connected means
/// closer than 2r or linked by a stored contact (stretched bonds of relaxed samples count).
pub fn fragment_labels(sample: &Sample, radius: f64) -> Vec<u32> {
    let n = sample.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for c in &sample.contacts {
        union(&mut parent, c.i, c.j);
    }
    let grid = HashGrid::from_points(2.0 * radius, &sample.positions);
    for (i, p) in sample.positions.iter().enumerate() {
        for j in grid.within(&sample.positions, p, 2.0 * radius) {
            if (j as usize) > i {
                union(&mut parent, i as u32, j);
            }
        }
    }
    (0..n as u32).map(|i| find(&mut parent, i)).collect()
}

/// The largest connected fragment (ties: the one holding the lowest grain index).
pub fn largest_fragment(sample: &Sample, radius: f64) -> Sample {
    if sample.is_empty() {
        return sample.clone();
    }
    let labels = fragment_labels(sample, radius);
    let mut size = vec![0usize; sample.len()];
    labels.iter().for_each(|&l| size[l as usize] += 1);
    let mut best = 0usize;
    for (l, &s) in size.iter().enumerate() {
        if s > size[best] {
            best = l;
        }
    }
    let keep: Vec<bool> = labels.iter().map(|&l| l as usize == best).collect();
    subset(sample, &keep)
}
