//! What a synchronisation point costs on this machine, at the granularity of an engine step
//! (docs/performance.md, "Threads"). A synthetic per-element workload over 2,000
//! elements is run in `PHASES` phases per step, three ways:
//! - `free`: each of two threads does its half of every phase with no synchronisation at
//!   all (the machine's ceiling);
//! - `team`: the same halves with a spin barrier after every phase (one long-lived team
//!   per run, as the engine's step uses);
//! - `rayon`: one `par_chunks_mut` region per phase, chunked like the engine's per-grain
//!   passes (the engine's fallback where no team runs).
//!
//! `cargo run --release --example sync_cost -- WORK PHASES STEPS`; WORK is the cost per
//! element and phase (11 ≈ 40 µs, 33 ≈ 120 µs per phase on one thread here).

use dustcal::engine::team::SpinBarrier;
use rayon::prelude::*;
use std::time::Instant;

const ELEMENTS: usize = 2000;

fn work(c: &mut [f64], w: usize) {
    for x in c.iter_mut() {
        let mut y = *x;
        for _ in 0..w {
            y = (y * 0.999_999 + 1e-7).sqrt() + 0.5;
        }
        *x = std::hint::black_box(y);
    }
}

fn halves(v: &mut [f64], w: usize, phases: usize, steps: usize, barrier: Option<&SpinBarrier>) {
    let (a, b) = v.split_at_mut(ELEMENTS / 2);
    let run = |h: &mut [f64]| {
        for _ in 0..steps {
            for _ in 0..phases {
                work(h, w);
                if let Some(b) = barrier {
                    b.wait();
                }
            }
        }
    };
    std::thread::scope(|s| {
        s.spawn(|| run(a));
        run(b);
    });
}

fn rayon_regions(v: &mut [f64], w: usize, phases: usize, steps: usize, threads: usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    let chunk = (ELEMENTS / 32).clamp(64, 2048);
    pool.install(|| {
        for _ in 0..steps {
            for _ in 0..phases {
                v.par_chunks_mut(chunk).for_each(|c| work(c, w));
            }
        }
    });
}

fn main() {
    let arg = |k: usize, d: usize| {
        std::env::args()
            .nth(k)
            .map_or(d, |s| s.parse().expect("a whole number"))
    };
    let (w, phases, steps) = (arg(1, 11), arg(2, 3), arg(3, 3000));
    let mut v: Vec<f64> = (0..ELEMENTS).map(|i| i as f64).collect();
    let time = |v: &mut Vec<f64>, f: &dyn Fn(&mut Vec<f64>)| {
        f(v); // warm-up
        let t = Instant::now();
        f(v);
        t.elapsed().as_secs_f64() / steps as f64 * 1e6
    };
    let one = time(&mut v, &|v| {
        for _ in 0..steps * phases {
            work(v, w)
        }
    });
    let free = time(&mut v, &|v| halves(v, w, phases, steps, None));
    let barrier = SpinBarrier::new(2);
    let team = time(&mut v, &|v| halves(v, w, phases, steps, Some(&barrier)));
    let r1 = time(&mut v, &|v| rayon_regions(v, w, phases, steps, 1));
    let r2 = time(&mut v, &|v| rayon_regions(v, w, phases, steps, 2));
    println!(
        "work {w}, {phases} phases: 1 thread {one:.1} µs/step; 2 threads: free {free:.1} (eff {:.2}), \
         team {team:.1} (eff {:.2}), rayon {r2:.1} (eff {:.2} against rayon on 1 thread, {r1:.1})",
        one / (2.0 * free),
        one / (2.0 * team),
        r1 / (2.0 * r2)
    );
}
