//! Storage of pair and wall contact candidates (a Verlet list with a skin) and the state
//! of the active contacts among them.
//!
//! Candidates are the pairs closer than 2r + skin at the last rebuild, sorted by (i, j)
//! with i < j, so each grain's pairs are contiguous. A candidate is *active* while the
//! two grains are in contact; make and break are decided exactly every step by the
//! kernel. State arrays of disabled effects have length zero.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::engine::effects::Effects;
use crate::sample::ContactState;

type V3 = Vector3<f64>;

/// Which per-contact state arrays exist.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    pub pointers: bool,
    pub anchor: bool,
    pub twist: bool,
    pub stored: bool,
    /// The previous damping force, for the trapezoidal damping work (ledger only).
    pub damp_force: bool,
    /// The previous glue factor κ (pairs) and wall force scale (walls), for the work
    /// of the glue field (ledger only).
    pub kappa: bool,
    pub torques: bool,
}

impl Layout {
    pub fn of(fx: &Effects) -> Self {
        Self {
            pointers: fx.pointers(),
            anchor: fx.sliding.on(),
            twist: fx.twisting.on(),
            stored: fx.damped(),
            damp_force: fx.damped() && fx.ledger,
            kappa: fx.ledger,
            torques: fx.pointers() || fx.twisting.on(),
        }
    }
}

/// Pair candidates and their contact state.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PairList {
    pub ij: Vec<[u32; 2]>,
    pub active: Vec<bool>,
    pub ptr: Vec<[V3; 2]>,
    pub twist: Vec<f64>,
    pub stored: Vec<f64>,
    pub damp_force: Vec<f64>,
    /// κ of the previous step (ledger only).
    pub kappa: Vec<f64>,
    /// CSR offsets of the pairs by i (length N + 1).
    pub first: Vec<u32>,
    /// Grain offsets of the kernel's work chunks (see [`PairList::chunk_grains`]; first 0,
    /// last N): fixed by the list, so that the near/far split below is too.
    chunk_grains: Vec<usize>,
    /// Offsets of each chunk's far pairs in `far_force`/`far_torque` (length chunks + 1).
    /// A pair is *far* when its grain j lies outside the chunk of its grain i; the kernel
    /// adds a near pair's j side to grain j's sum itself, and stores a far pair's here,
    /// in pair order, for the gather.
    pub chunk_far: Vec<u32>,
    /// Force on grain i of each far pair [dyn] (grain j gets minus it, in the gather).
    pub far_force: Vec<V3>,
    /// Torque on grain j of each far pair [dyn cm].
    pub far_torque: Vec<V3>,
    /// Far pairs (indices into `far_force`) grouped by j, in increasing pair index, with
    /// offsets `far_first` (length N + 1).
    pub far_by_j: Vec<u32>,
    pub far_first: Vec<u32>,
}

/// Grains per work chunk of the per-grain passes and of the pair kernel: about 1/32 of
/// the grains, between 64 and 2048, so that a small cake still gives both threads many
/// items. Set by the grain count alone, never by the thread count or the
/// candidates, so that every grain's sum is formed in the same order on any number of
/// threads and with any Verlet skin (the near/far split of [`PairList`] depends on the
/// chunks).
pub fn grains_per_chunk(grains: usize) -> usize {
    (grains / 32).clamp(64, 2048)
}

impl PairList {
    pub fn len(&self) -> usize {
        self.ij.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ij.is_empty()
    }

    /// The grain offsets of the kernel's work chunks (first 0, last N): blocks of
    /// [`grains_per_chunk`] grains, so that every grain's own force sum is formed inside
    /// one chunk.
    pub fn chunk_grains(&self) -> &[usize] {
        &self.chunk_grains
    }

    pub fn active_count(&self) -> usize {
        self.active.iter().filter(|&&a| a).count()
    }

    /// Replaces the candidates by `candidates[i]` (sorted j > i) for each grain,
    /// carrying over the state of pairs present before and keeping every active
    /// contact even if it is no longer a candidate.
    pub fn rebuild(&mut self, n: usize, candidates: &[Vec<u32>], layout: Layout) {
        let mut old = std::mem::take(self);
        // The far pairs' forces and their index are outputs of the next evaluation, not
        // state: freed before the new list is allocated (peak memory of a rebuild).
        old.far_force = Vec::new();
        old.far_torque = Vec::new();
        old.far_by_j = Vec::new();
        let old_range = |i: usize| {
            if old.first.len() > i + 1 {
                old.first[i] as usize..old.first[i + 1] as usize
            } else {
                0..0
            }
        };
        // The exact new length first (a counting pass of the same merge), so that every
        // array is allocated once at its final size (peak memory of a rebuild).
        let mut len = 0;
        for (i, cand) in candidates.iter().enumerate() {
            merge(&old, old_range(i), cand, |_| len += 1);
        }
        let mut new = PairList::default();
        new.reserve(len, layout);
        new.first.reserve(n + 1);
        new.first.push(0);
        for (i, cand) in candidates.iter().enumerate() {
            merge(&old, old_range(i), cand, |m| match m {
                Merged::Kept(o) => new.push_from(&old, o, layout),
                Merged::Fresh(j) => new.push_fresh([i as u32, j], layout),
            });
            new.first.push(new.ij.len() as u32);
        }
        debug_assert_eq!(new.ij.len(), len);
        drop(old);
        new.index_j_sides(n, layout);
        *self = new;
    }

    fn reserve(&mut self, cap: usize, layout: Layout) {
        self.ij.reserve_exact(cap);
        self.active.reserve_exact(cap);
        if layout.pointers {
            self.ptr.reserve_exact(cap);
        }
        if layout.twist {
            self.twist.reserve_exact(cap);
        }
        if layout.stored {
            self.stored.reserve_exact(cap);
        }
        if layout.damp_force {
            self.damp_force.reserve_exact(cap);
        }
        if layout.kappa {
            self.kappa.reserve_exact(cap);
        }
    }

    fn push_from(&mut self, old: &PairList, o: usize, layout: Layout) {
        self.ij.push(old.ij[o]);
        self.active.push(old.active[o]);
        if layout.pointers {
            self.ptr.push(old.ptr[o]);
        }
        if layout.twist {
            self.twist.push(old.twist[o]);
        }
        if layout.stored {
            self.stored.push(old.stored[o]);
        }
        if layout.damp_force {
            self.damp_force.push(old.damp_force[o]);
        }
        if layout.kappa {
            self.kappa.push(old.kappa[o]);
        }
    }

    fn push_fresh(&mut self, ij: [u32; 2], layout: Layout) {
        self.ij.push(ij);
        self.active.push(false);
        if layout.pointers {
            self.ptr.push([V3::zeros(); 2]);
        }
        if layout.twist {
            self.twist.push(0.0);
        }
        if layout.stored {
            self.stored.push(0.0);
        }
        if layout.damp_force {
            self.damp_force.push(0.0);
        }
        if layout.kappa {
            self.kappa.push(1.0);
        }
    }

    /// A list holding exactly the given contacts, active (for loading a sample).
    pub fn from_contacts(n: usize, contacts: &[ContactState], layout: Layout) -> Self {
        let mut l = PairList::default();
        l.reserve(contacts.len(), layout);
        let mut first = vec![0u32; n + 1];
        for c in contacts {
            l.ij.push([c.i, c.j]);
            l.active.push(true);
            if layout.pointers {
                l.ptr.push([c.n1, c.n2]);
            }
            if layout.twist {
                l.twist.push(c.twist);
            }
            if layout.stored {
                l.stored.push(c.delta_stored);
            }
            if layout.damp_force {
                l.damp_force.push(0.0);
            }
            if layout.kappa {
                // Refreshed by the priming evaluation (no glue work booked there).
                l.kappa.push(1.0);
            }
            first[c.i as usize + 1] += 1;
        }
        for i in 0..n {
            first[i + 1] += first[i];
        }
        l.first = first;
        l.index_j_sides(n, layout);
        l
    }

    /// The work chunks, the far pairs of each (in pair order) and their counting sort by
    /// j; the far outputs zeroed (an inactive candidate's slots hold zeros), allocated
    /// last so that a rebuild never holds them twice.
    fn index_j_sides(&mut self, n: usize, layout: Layout) {
        let mut grains: Vec<usize> = (0..n).step_by(grains_per_chunk(n)).collect();
        grains.push(n);
        let mut chunk_far = vec![0u32];
        let mut far_j = Vec::new();
        for w in grains.windows(2) {
            let pairs = self.first[w[0]] as usize..self.first[w[1]] as usize;
            far_j.extend(
                self.ij[pairs]
                    .iter()
                    .filter(|p| p[1] as usize >= w[1])
                    .map(|p| p[1]),
            );
            chunk_far.push(far_j.len() as u32);
        }
        let mut far_first = vec![0u32; n + 1];
        for &j in &far_j {
            far_first[j as usize + 1] += 1;
        }
        for i in 0..n {
            far_first[i + 1] += far_first[i];
        }
        let mut fill = far_first.clone();
        let mut far_by_j = vec![0u32; far_j.len()];
        for (q, &j) in far_j.iter().enumerate() {
            let next = &mut fill[j as usize];
            far_by_j[*next as usize] = q as u32;
            *next += 1;
        }
        self.chunk_grains = grains;
        self.chunk_far = chunk_far;
        self.far_by_j = far_by_j;
        self.far_first = far_first;
        self.far_force = vec![V3::zeros(); far_j.len()];
        self.far_torque = if layout.torques {
            vec![V3::zeros(); far_j.len()]
        } else {
            Vec::new()
        };
    }

    /// The active contacts as sample records (pointers default to the line of centres
    /// when the run has no pointers).
    pub fn to_contacts(&self, pos: &[V3], radius: f64, layout: Layout) -> Vec<ContactState> {
        (0..self.len())
            .filter(|&k| self.active[k])
            .map(|k| {
                let [i, j] = self.ij[k];
                let mut c = ContactState::relaxed(i, j, &pos[i as usize], &pos[j as usize], radius);
                if layout.pointers {
                    [c.n1, c.n2] = self.ptr[k];
                }
                if layout.twist {
                    c.twist = self.twist[k];
                }
                if layout.stored {
                    c.delta_stored = self.stored[k];
                }
                c
            })
            .collect()
    }
}

/// Wall contact candidates (grain, wall) and their state.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct WallList {
    pub pw: Vec<[u32; 2]>,
    pub active: Vec<bool>,
    pub ptr: Vec<V3>,
    pub anchor: Vec<V3>,
    pub twist: Vec<f64>,
    pub stored: Vec<f64>,
    pub damp_force: Vec<f64>,
    /// The wall's force scale (compression modifier × glue multiplier) of the previous
    /// step (ledger only).
    pub scale: Vec<f64>,
    pub force: Vec<V3>,
    pub torque: Vec<V3>,
    pub record: Vec<V3>,
    /// CSR offsets by grain (length N + 1).
    pub first: Vec<u32>,
}

impl WallList {
    pub fn len(&self) -> usize {
        self.pw.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pw.is_empty()
    }

    /// Replaces the candidates by `candidates` (sorted by grain, then wall), keeping the
    /// state of pairs present before and every active contact.
    pub fn rebuild(&mut self, n: usize, candidates: &[[u32; 2]], layout: Layout) {
        let old = std::mem::take(self);
        let mut new = WallList::default();
        let (mut o, mut c) = (0, 0);
        while o < old.len() || c < candidates.len() {
            let ko = old.pw.get(o).copied().unwrap_or([u32::MAX; 2]);
            let kc = candidates.get(c).copied().unwrap_or([u32::MAX; 2]);
            if ko == kc {
                new.push_from(&old, o, layout);
                o += 1;
                c += 1;
            } else if ko < kc {
                if old.active[o] {
                    new.push_from(&old, o, layout);
                }
                o += 1;
            } else {
                new.push_fresh(kc, layout);
                c += 1;
            }
        }
        let mut first = vec![0u32; n + 1];
        for p in &new.pw {
            first[p[0] as usize + 1] += 1;
        }
        for i in 0..n {
            first[i + 1] += first[i];
        }
        new.first = first;
        *self = new;
    }

    fn push_from(&mut self, old: &WallList, o: usize, layout: Layout) {
        self.pw.push(old.pw[o]);
        self.active.push(old.active[o]);
        if layout.pointers {
            self.ptr.push(old.ptr[o]);
        }
        if layout.anchor {
            self.anchor.push(old.anchor[o]);
        }
        if layout.twist {
            self.twist.push(old.twist[o]);
        }
        if layout.stored {
            self.stored.push(old.stored[o]);
        }
        if layout.damp_force {
            self.damp_force.push(old.damp_force[o]);
        }
        if layout.kappa {
            self.scale.push(old.scale[o]);
        }
        self.push_outputs(layout);
    }

    fn push_fresh(&mut self, pw: [u32; 2], layout: Layout) {
        self.pw.push(pw);
        self.active.push(false);
        if layout.pointers {
            self.ptr.push(V3::zeros());
        }
        if layout.anchor {
            self.anchor.push(V3::zeros());
        }
        if layout.twist {
            self.twist.push(0.0);
        }
        if layout.stored {
            self.stored.push(0.0);
        }
        if layout.damp_force {
            self.damp_force.push(0.0);
        }
        if layout.kappa {
            self.scale.push(1.0);
        }
        self.push_outputs(layout);
    }

    fn push_outputs(&mut self, layout: Layout) {
        self.force.push(V3::zeros());
        self.record.push(V3::zeros());
        if layout.torques {
            self.torque.push(V3::zeros());
        }
    }

    /// Drops every wall contact (walls removed or replaced).
    pub fn clear(&mut self, n: usize) {
        *self = WallList {
            first: vec![0; n + 1],
            ..Default::default()
        };
    }
}

/// One pair of a merged list: carried over from the old list, or a new candidate.
enum Merged {
    Kept(usize),
    Fresh(u32),
}

/// Merges grain i's old pairs `old.ij[range]` with its sorted new candidates `cand`
/// (both ordered by j): a pair in both keeps its state, an old pair that is no longer
/// a candidate is kept only while it is an active contact, a new candidate starts fresh.
fn merge(
    old: &PairList,
    range: std::ops::Range<usize>,
    cand: &[u32],
    mut emit: impl FnMut(Merged),
) {
    let (mut o, hi) = (range.start, range.end);
    let mut c = 0;
    while o < hi || c < cand.len() {
        let jo = if o < hi { old.ij[o][1] } else { u32::MAX };
        let jc = if c < cand.len() { cand[c] } else { u32::MAX };
        if jo == jc {
            emit(Merged::Kept(o));
            o += 1;
            c += 1;
        } else if jo < jc {
            if old.active[o] {
                emit(Merged::Kept(o));
            }
            o += 1;
        } else {
            emit(Merged::Fresh(jc));
            c += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel adds a near pair's j side itself and leaves a far pair's (grain j beyond
    /// grain i's block) to the gather: every pair must be exactly one of the two, each far
    /// pair must have one slot in its chunk's range, and the gather's index must list a
    /// grain's far pairs in increasing pair order (its fixed summation order).
    #[test]
    fn far_pairs_are_those_leaving_their_block_indexed_by_j() {
        let n = 200;
        // Every grain i paired with a few j > i, near and far.
        let candidates: Vec<Vec<u32>> = (0..n as u32)
            .map(|i| {
                [1, 2, 63, 64, 65, 130]
                    .iter()
                    .map(|d| i + d)
                    .filter(|&j| j < n as u32)
                    .collect()
            })
            .collect();
        let layout = Layout {
            pointers: true,
            anchor: false,
            twist: true,
            stored: true,
            damp_force: false,
            kappa: false,
            torques: true,
        };
        let mut l = PairList::default();
        l.rebuild(n, &candidates, layout);
        let blocks = l.chunk_grains().to_vec();
        assert_eq!(blocks, vec![0, 64, 128, 192, 200]);
        let block_end = |g: usize| blocks[blocks.iter().rposition(|&b| b <= g).unwrap() + 1];
        let mut far_pairs = Vec::new();
        for (c, w) in blocks.windows(2).enumerate() {
            let pairs = l.first[w[0]] as usize..l.first[w[1]] as usize;
            let fars: Vec<usize> = pairs
                .clone()
                .filter(|&k| l.ij[k][1] as usize >= block_end(l.ij[k][0] as usize))
                .collect();
            assert_eq!(
                (l.chunk_far[c + 1] - l.chunk_far[c]) as usize,
                fars.len(),
                "chunk {c}"
            );
            far_pairs.extend(fars);
        }
        assert!(!far_pairs.is_empty() && far_pairs.len() < l.len());
        assert_eq!(l.far_force.len(), far_pairs.len());
        assert_eq!(l.far_torque.len(), far_pairs.len());
        // The index by j: slot q is the q-th far pair in pair order.
        for j in 0..n {
            let listed: Vec<usize> = l.far_by_j
                [l.far_first[j] as usize..l.far_first[j + 1] as usize]
                .iter()
                .map(|&q| far_pairs[q as usize])
                .collect();
            let want: Vec<usize> = far_pairs
                .iter()
                .copied()
                .filter(|&k| l.ij[k][1] as usize == j)
                .collect();
            assert_eq!(listed, want, "far pairs of grain {j}");
        }
    }
}
