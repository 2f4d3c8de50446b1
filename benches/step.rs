//! One full step (neighbour check, contacts, all effects, integrator) on a BAM cake of
//! ~20,000 grains at n_c ≈ 5.7, on 1 and 2 threads, and per effect set.
//! Run: `cargo bench --bench step`. Throughput is reported in grain-steps/s; the
//! contact count is printed so that contact-steps/s follow.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dustcal::engine::effects::{Effects, Spring};
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::generate::GeneratorSpec;
use dustcal::material::Material;
use dustcal::sample::Sample;

fn cake(n: usize) -> Sample {
    // BAM, center migration, m1 = 1, m2 = 0.85: n_c ≈ 2(1 + m1 + m1 m2) = 5.7.
    let spec: GeneratorSpec = toml::from_str(&format!(
        "method = \"bam\"\nmigration = \"center\"\nparticles = {n}\nm1 = 1.0\nm2 = 0.85\n"
    ))
    .expect("valid generator spec");
    spec.build(&Material::silicate(), 7, None)
        .expect("BAM builds")
}

fn bench(c: &mut Criterion) {
    let m = Material::silicate();
    let unsorted = cake(20_000);
    let sample = unsorted.sorted_spatially(m.radius);
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let sets = [
        ("all", Effects::default()),
        (
            "all+ledger",
            Effects {
                ledger: true,
                ..Effects::default()
            },
        ),
        (
            "no-tangential",
            Effects {
                rolling: Spring::Off,
                sliding: Spring::Off,
                twisting: Spring::Off,
                ..Effects::default()
            },
        ),
        ("jkr-only", Effects::none()),
        (
            "rolling-off",
            Effects {
                rolling: Spring::Off,
                ..Effects::default()
            },
        ),
        (
            "sliding-off",
            Effects {
                sliding: Spring::Off,
                ..Effects::default()
            },
        ),
        (
            "twisting-off",
            Effects {
                twisting: Spring::Off,
                ..Effects::default()
            },
        ),
        (
            "damping-off",
            Effects {
                damping: dustcal::engine::effects::Damping::None,
                ..Effects::default()
            },
        ),
    ];
    let mut g = c.benchmark_group("step-20k");
    g.sample_size(20);
    g.measurement_time(std::time::Duration::from_secs(6));
    g.throughput(Throughput::Elements(sample.len() as u64));
    {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let mut sim =
            pool.install(|| Simulation::new(m.clone(), Effects::default(), dt, &unsorted).unwrap());
        g.bench_function("all-growth-order/1t", |b| {
            pool.install(|| b.iter(|| sim.step().unwrap()))
        });
    }
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        for (name, fx) in &sets {
            if threads == 1 && *name != "all" {
                continue;
            }
            let mut sim = pool.install(|| Simulation::new(m.clone(), *fx, dt, &sample).unwrap());
            eprintln!(
                "{name}/{threads}t: {} grains, {} contacts (n_c = {:.2})",
                sim.len(),
                sim.contacts(),
                sim.coordination_number()
            );
            // The timing loop runs on a worker of the pool, as `dustcal run` steps do
            // (a step handed to the pool from outside costs a wake-up per pass).
            g.bench_function(format!("{name}/{threads}t"), |b| {
                pool.install(|| b.iter(|| sim.step().unwrap()))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
