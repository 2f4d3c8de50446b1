//! One long-lived team of threads per engine step (docs/performance.md, "Threads").
//!
//! A step's three per-grain and per-pair passes, run as three rayon regions, cost a
//! region start and a work-stealing hand-out each. The team runs them in one
//! `rayon::broadcast`: every thread of the pool takes part, the passes are separated by a
//! spin barrier, and each thread works mostly on its own contiguous share of the chunks
//! (spatially compact after the Morton sort), taking the others' chunks at the tail.
//!
//! Results never depend on the team: every chunk is computed by exactly one thread with
//! the same arithmetic, and whatever is summed across chunks is summed afterwards in chunk
//! order.

use std::marker::PhantomData;
use std::ops::Range;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Only one team runs at a time in the process. Two teams on one pool could deadlock: each
/// pool thread could be waiting at the barrier of a different team. A step that finds a
/// team running uses the rayon passes instead (same bits).
static TEAM: Mutex<()> = Mutex::new(());

/// Teams run so far in this process (for tests: that the team path is taken at all).
static RUNS: AtomicUsize = AtomicUsize::new(0);

/// How many teams have run in this process.
pub fn runs() -> usize {
    RUNS.load(Ordering::Relaxed)
}

/// Runs `f(thread, threads)` once on every thread of the current rayon pool at the same
/// time. Returns `None` (and runs nothing) if the pool has one thread or another team is
/// running.
pub fn run<F: Fn(usize, usize) + Sync>(f: F) -> Option<()> {
    if rayon::current_num_threads() < 2 {
        return None;
    }
    let _only = TEAM.try_lock().ok()?;
    rayon::broadcast(|ctx| f(ctx.index(), ctx.num_threads()));
    RUNS.fetch_add(1, Ordering::Relaxed);
    Some(())
}

/// A barrier for the `threads` members of a team: spins, then yields, so that a team on
/// an oversubscribed machine still makes progress.
pub struct SpinBarrier {
    arrived: AtomicUsize,
    epoch: AtomicUsize,
    threads: usize,
}

impl SpinBarrier {
    pub fn new(threads: usize) -> Self {
        Self {
            arrived: AtomicUsize::new(0),
            epoch: AtomicUsize::new(0),
            threads,
        }
    }

    /// Returns when all members have called it. Every write a member made before the call
    /// happens-before every read any member makes after it (Release on arrival and on the
    /// epoch bump, Acquire on both).
    pub fn wait(&self) {
        let e = self.epoch.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.threads {
            self.arrived.store(0, Ordering::Relaxed);
            self.epoch.fetch_add(1, Ordering::Release);
        } else {
            let mut spins = 0u32;
            while self.epoch.load(Ordering::Acquire) == e {
                spins = spins.saturating_add(1);
                if spins < 2000 {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
        }
    }
}

/// Hands out the items `0..n` of one pass: thread t owns the contiguous segment
/// `t n / T .. (t + 1) n / T` and claims from its front; when it is empty the thread
/// claims from the other segments' fronts. Each item is handed out exactly once.
pub struct Claims {
    next: Vec<AtomicUsize>,
    end: Vec<usize>,
}

impl Claims {
    pub fn new(n: usize, threads: usize) -> Self {
        let bound = |t: usize| t * n / threads;
        Self {
            next: (0..threads).map(|t| AtomicUsize::new(bound(t))).collect(),
            end: (1..=threads).map(bound).collect(),
        }
    }

    /// The next item for `thread`, or `None` when every item has been handed out.
    pub fn claim(&self, thread: usize) -> Option<usize> {
        let t = self.next.len();
        (0..t).map(|k| (thread + k) % t).find_map(|s| {
            if self.next[s].load(Ordering::Relaxed) >= self.end[s] {
                return None;
            }
            let i = self.next[s].fetch_add(1, Ordering::Relaxed);
            (i < self.end[s]).then_some(i)
        })
    }
}

/// A slice the members of a team share, each touching only what the pass in progress
/// allows it (the safety contracts of the accessors). Holds the slice's `&mut` borrow for
/// the whole team.
pub struct Shared<'a, T> {
    ptr: *mut T,
    len: usize,
    _borrow: PhantomData<&'a mut [T]>,
}

// SAFETY: a `Shared` is only a way to reach a `&'a mut [T]` from several threads; the
// accessors' contracts make every access either exclusive or shared-read-only, as for
// `&mut [T]` sent to one thread (`T: Send`) or `&[T]` shared (`T: Sync`).
unsafe impl<T: Send + Sync> Sync for Shared<'_, T> {}
unsafe impl<T: Send + Sync> Send for Shared<'_, T> {}

impl<'a, T> Shared<'a, T> {
    pub fn new(s: &'a mut [T]) -> Self {
        Self {
            ptr: s.as_mut_ptr(),
            len: s.len(),
            _borrow: PhantomData,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The elements `r` for writing (an empty slice if the whole slice is empty: the
    /// array of a disabled effect).
    ///
    /// # Safety
    /// While the result lives, no other reference (from any thread) to an element of `r`
    /// may exist or be made.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn part_mut(&self, r: Range<usize>) -> &mut [T] {
        if self.len == 0 {
            return &mut [];
        }
        assert!(
            r.start <= r.end && r.end <= self.len,
            "range {r:?} of {}",
            self.len
        );
        // SAFETY: in bounds (asserted) of the slice this borrows; exclusive by contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(r.start), r.end - r.start) }
    }

    /// The whole slice for reading.
    ///
    /// # Safety
    /// While the result lives, no reference made by `part_mut` (from any thread) may
    /// exist or be made.
    pub unsafe fn all(&self) -> &[T] {
        // SAFETY: the slice this borrows; no writer while it lives, by contract.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn claims_hand_out_every_item_once() {
        for (n, threads) in [(0, 2), (1, 2), (7, 2), (32, 2), (33, 3), (5, 8)] {
            let c = Claims::new(n, threads);
            let mut seen = vec![0u32; n];
            // Thread 1 drains first: it takes its own segment, then thread 0's.
            for t in [1, 0] {
                while let Some(i) = c.claim(t) {
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&k| k == 1), "n {n}, T {threads}: {seen:?}");
        }
    }

    #[test]
    fn claims_start_with_the_own_segment() {
        let c = Claims::new(10, 2);
        assert_eq!(c.claim(0), Some(0));
        assert_eq!(c.claim(1), Some(5));
        assert_eq!(c.claim(1), Some(6));
    }

    #[test]
    fn a_team_sums_what_its_members_wrote_before_the_barrier() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let mut v = vec![0u64; 1000];
        let ran = pool.install(|| {
            let s = Shared::new(&mut v);
            let claims = Claims::new(10, 2);
            let barrier = SpinBarrier::new(2);
            let sums: Vec<AtomicUsize> = (0..2).map(|_| AtomicUsize::new(0)).collect();
            let r = run(|t, threads| {
                assert_eq!(threads, 2);
                for _ in 0..50 {
                    while let Some(c) = claims.claim(t) {
                        // SAFETY: chunk c is handed to this thread alone.
                        for x in unsafe { s.part_mut(c * 100..(c + 1) * 100) } {
                            *x += 1;
                        }
                    }
                    barrier.wait();
                    // SAFETY: no member writes between the two barriers.
                    let total: u64 = unsafe { s.all() }.iter().sum();
                    sums[t].store(total as usize, Ordering::Relaxed);
                    barrier.wait();
                    if t == 0 {
                        // Reset the claims for the next round (all members are past
                        // their reads and wait at the next barrier).
                        for (k, n) in claims.next.iter().enumerate() {
                            n.store(k * 5, Ordering::Relaxed);
                        }
                    }
                    barrier.wait();
                }
            });
            (
                r,
                sums[0].load(Ordering::Relaxed),
                sums[1].load(Ordering::Relaxed),
            )
        });
        assert_eq!(ran.0, Some(()), "a 2-thread pool runs a team");
        assert_eq!((ran.1, ran.2), (50_000, 50_000), "both saw every write");
        assert!(v.iter().all(|&x| x == 50));
    }
}
