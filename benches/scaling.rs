//! Scaling of the grain engine: one full step (Verlet-skin check, contacts,
//! all effects, integrator) on BAM cakes (center migration, m1 = 1, m2 = 0.85, n_c ≈
//! 5.7) of 2·10³, 2·10⁴ and 2·10⁵ grains on 1 and 2 threads, and the BAM growth of 10⁵
//! grains. Run: `cargo bench --bench scaling` (≈ 5 min; one group:
//! `cargo bench --bench scaling -- scaling-step`, `-- bam-build`).
//!
//! Throughput is in grain-steps/s ("elem/s"); the time per grain-step is its inverse.
//! Each cake is built once, and only if one of its benchmarks runs.

use std::cell::OnceCell;
use std::time::Duration;

use criterion::{
    BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
use dustcal::engine::effects::Effects;
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::generate::GeneratorSpec;
use dustcal::material::Material;
use dustcal::sample::Sample;

/// BAM, center migration, m1 = 1, m2 = 0.85: n_c ≈ 2(1 + m1 + m1 m2) = 5.7.
fn spec(n: usize) -> GeneratorSpec {
    toml::from_str(&format!(
        "method = \"bam\"\nmigration = \"center\"\nparticles = {n}\nm1 = 1.0\nm2 = 0.85\n"
    ))
    .expect("valid generator spec")
}

fn cake(n: usize) -> Sample {
    let m = Material::silicate();
    let t = std::time::Instant::now();
    let s = spec(n)
        .build(&m, 7, None)
        .expect("BAM builds")
        .sorted_spatially(m.radius);
    eprintln!(
        "built a {n}-grain BAM cake in {:.2} s",
        t.elapsed().as_secs_f64()
    );
    s
}

fn steps(c: &mut Criterion) {
    let m = Material::silicate();
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let mut g = c.benchmark_group("scaling-step");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(8));
    for n in [2_000usize, 20_000, 200_000] {
        let sample: OnceCell<Sample> = OnceCell::new();
        g.throughput(Throughput::Elements(n as u64));
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            let mut sim: Option<Simulation> = None;
            g.bench_with_input(BenchmarkId::new(format!("{threads}t"), n), &n, |b, &n| {
                let sim = sim.get_or_insert_with(|| {
                    let s = sample.get_or_init(|| cake(n));
                    pool.install(|| {
                        let mut sim =
                            Simulation::new(m.clone(), Effects::default(), dt, s).expect("sim");
                        // Warm-up outside the timing: the first steps of a fresh cake.
                        for _ in 0..10 {
                            sim.step().expect("step");
                        }
                        eprintln!(
                            "{n} grains, {threads} threads: {} contacts (n_c = {:.3}), {} candidates",
                            sim.contacts(),
                            sim.coordination_number(),
                            sim.candidates()
                        );
                        sim
                    })
                });
                // Timed on a worker of the pool, as `dustcal run` steps.
                pool.install(|| b.iter(|| sim.step().expect("step")))
            });
        }
    }
    g.finish();
}

fn build(c: &mut Criterion) {
    let m = Material::silicate();
    let mut g = c.benchmark_group("bam-build");
    // One build takes seconds: one build per sample, the fewest samples criterion allows.
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(90));
    let n = 100_000usize;
    g.throughput(Throughput::Elements(n as u64));
    let s = spec(n);
    g.bench_function(BenchmarkId::new("center", n), |b| {
        b.iter(|| s.build(&m, 7, None).expect("BAM builds"))
    });
    g.finish();
}

criterion_group!(benches, steps, build);
criterion_main!(benches);
