//! A cache hint for the pair kernel's irregular reads (issue 8; `docs/performance.md`,
//! session 11).
//!
//! The kernel reads the position and step rotation of each pair's grain j, an index the
//! hardware prefetchers cannot guess. Asking for those lines some pairs ahead hides most
//! of their latency once the grain arrays no longer fit the core's cache (200,000
//! grains: +14–16 % on one thread), and costs nothing measurable when they do.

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
        // fault, whatever the address (Intel SDM vol. 2B, "PREFETCHh"); both addresses lie
        // inside the object that `x` borrows, so no out-of-bounds pointer is formed for
        // the compiler either. SSE, which the instruction needs, is part of every x86_64
        // target. Results cannot depend on it: tests/kernel_lanes.rs, the golden and the
        // determinism tests of tests/engine.rs compare bits with it on and off.
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(first);
            _mm_prefetch::<_MM_HINT_T0>(last);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}
