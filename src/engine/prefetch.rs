//! A cache hint for the pair kernel's irregular reads (`docs/performance.md`, "Grain j
//! asked for ahead of its pair").
//!
//! The kernel reads the position and step rotation of each pair's grain j, an index the
//! hardware prefetchers cannot guess. Asking for those lines some pairs ahead hides most
//! of their latency once the grain arrays no longer fit the core's cache (200,000
//! grains: +8–9 % per step on one thread in alternated runs), and costs ≈ 3 % when they
//! do (2,000 grains).

/// Asks the core to bring the cache lines of `x` (all of them: `T` may straddle two)
/// towards the first-level cache. Only a hint: the program's state and results are the
/// same with or without it (a no-op on other targets).
#[inline(always)]
pub fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let first = (x as *const T).cast::<i8>();
        let last = first.wrapping_add(std::mem::size_of::<T>().saturating_sub(1));
        // SAFETY: PREFETCHT0 loads nothing into a register, writes nothing and cannot
        // fault, whatever the address (Intel SDM vol. 2B, "PREFETCHh"). Both addresses
        // are the borrowed object's own plus at most size_of::<T>() − 1, formed with
        // `wrapping_add`, so no out-of-bounds offset is promised to the compiler either.
        // SSE, which the instruction needs, is part of every x86_64 target. Results
        // cannot depend on it: tests/kernel_lanes.rs compares the bits with it off and
        // on, and the golden test of tests/engine.rs checks them with it on.
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(first);
            _mm_prefetch::<_MM_HINT_T0>(last);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}
