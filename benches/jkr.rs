//! Accuracy versus time of the a(δ) solve: Newton from the interpolated seed table (the
//! engine's choice), Newton from the leading-order seed, and the table alone (linear
//! interpolation, no Newton step). Prints the largest force error of each relative to
//! F_c over δ ∈ [−δ_c, 3δ₀], then times 10⁴ solves. Run: `cargo bench --bench jkr`.

use criterion::{Criterion, criterion_group, criterion_main};
use dustcal::engine::contact::jkr;
use dustcal::material::Material;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let m = Material::silicate();
    let p = m.pair;
    let deltas: Vec<f64> = (0..10_000)
        .map(|k| -p.delta_c + (k as f64 + 0.5) / 1e4 * (3.0 * p.delta0 + p.delta_c))
        .collect();
    let force = |a: f64| jkr::force(&p, a);
    // reference: Newton from the table seed, iterated twice more
    let reference: Vec<f64> = deltas
        .iter()
        .map(|&d| force(jkr::contact_radius(&p, d)))
        .collect();
    let err = |f: &dyn Fn(f64) -> f64| {
        deltas
            .iter()
            .zip(&reference)
            .map(|(&d, r)| (f(d) - r).abs() / p.f_c)
            .fold(0.0, f64::max)
    };
    let e_untab = err(&|d| force(jkr::contact_radius_untabulated(&p, d).0));
    let e_table = err(&|d| jkr::force_s(&p, jkr::solve_table_only(&p, d)));
    let iters = |f: &dyn Fn(f64) -> u32| {
        deltas.iter().map(|&d| f64::from(f(d))).sum::<f64>() / deltas.len() as f64
    };
    eprintln!(
        "max |ΔF|/F_c: untabulated Newton {e_untab:.1e} ({:.2} iterations), table only {e_table:.1e}; table+Newton {:.2} iterations",
        iters(&|d| jkr::contact_radius_untabulated(&p, d).1),
        iters(&|d| jkr::contact_radius_counted(&p, d).1)
    );
    let mut g = c.benchmark_group("jkr-solve-1e4");
    g.bench_function("table+newton", |b| {
        b.iter(|| {
            deltas
                .iter()
                .map(|&d| jkr::solve(&p, black_box(d)).0)
                .sum::<f64>()
        })
    });
    g.bench_function("leading-seed+newton", |b| {
        b.iter(|| {
            deltas
                .iter()
                .map(|&d| jkr::contact_radius_untabulated(&p, black_box(d)).0)
                .sum::<f64>()
        })
    });
    g.bench_function("table-only", |b| {
        b.iter(|| {
            deltas
                .iter()
                .map(|&d| jkr::solve_table_only(&p, black_box(d)))
                .sum::<f64>()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
