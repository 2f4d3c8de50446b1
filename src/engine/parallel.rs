//! Where the engine's parallel passes run.
//!
//! Each step has three parallel passes (predictor, pair kernel, gather). Started from a
//! thread outside a rayon pool, every pass is handed to the pool and the caller blocks
//! until it is done: three hand-overs and wake-ups per step. Measured on a 2,000-grain
//! cake with the scalar pair kernel (docs/performance.md, "Threads"): 2.1–2.3·10⁶
//! grain-steps/s from outside against 5.4–5.5·10⁶ on a pool worker (1 thread), 4.8–5.6
//! against 6.2–8.6·10⁶ (2 threads).

/// Runs `f` on a worker of rayon's global pool (at once when the caller already is a
/// worker of some pool), so that the parallel passes inside `f` start in place.
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        // `scope` runs its body on a worker of the global pool and waits for it.
        rayon::scope(|_| f())
    }
}

/// A pool of `n` threads, or an error naming the scene field `field` that asked for it.
pub fn pool_of(n: usize, field: &str) -> Result<rayon::ThreadPool, crate::error::InputError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| {
            crate::error::InputError::invalid(
                field,
                format!("cannot start {n} threads ({e}): use fewer"),
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_on_a_pool_worker_from_outside_and_in_place_from_inside() {
        assert!(
            rayon::current_thread_index().is_none(),
            "test threads are not workers"
        );
        let inside = on_pool(rayon::current_thread_index);
        assert!(inside.is_some(), "the body must run on a pool worker");
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let (outer, inner) = pool.install(|| {
            let outer = std::thread::current().id();
            (outer, on_pool(|| std::thread::current().id()))
        });
        assert_eq!(
            outer, inner,
            "a worker runs the body itself, in its own pool"
        );
        assert_eq!(on_pool(|| 6 * 7), 42);
    }
}
