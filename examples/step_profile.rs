//! Times full engine steps on a resting BAM cake, for profiling (`perf record`) and
//! quick comparisons: `cargo run --release --example step_profile -- N STEPS THREADS
//! [noprefetch]` (the last word switches off the kernel's prefetch of grain j). Prints
//! grain-steps/s and contact-steps/s of the timed steps.

use dustcal::engine::effects::Effects;
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::generate::GeneratorSpec;
use dustcal::material::Material;

fn main() {
    let no_prefetch = std::env::args().any(|a| a == "noprefetch");
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter(|a| a != "noprefetch")
        .map(|a| a.parse().expect("N STEPS THREADS as integers"))
        .collect();
    let (n, steps, threads) = (
        *args.first().unwrap_or(&20_000),
        *args.get(1).unwrap_or(&500),
        *args.get(2).unwrap_or(&2),
    );
    let m = Material::silicate();
    // BAM, center migration, m1 = 1, m2 = 0.85: n_c ≈ 2(1 + m1 + m1 m2) = 5.7.
    let spec: GeneratorSpec = toml::from_str(&format!(
        "method = \"bam\"\nmigration = \"center\"\nparticles = {n}\nm1 = 1.0\nm2 = 0.85\n"
    ))
    .expect("valid generator spec");
    let sample = spec
        .build(&m, 7, None)
        .expect("BAM builds")
        .sorted_spatially(m.radius);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    pool.install(|| {
        let mut sim = Simulation::new(m.clone(), Effects::default(), dt, &sample).expect("sim");
        sim.kernel.prefetch = !no_prefetch;
        for _ in 0..20 {
            sim.step().expect("step");
        }
        let t = std::time::Instant::now();
        let (mut batched, mut active) = (0u64, 0u64);
        for _ in 0..steps {
            sim.step().expect("step");
            batched += sim.last_tally.batched;
            active += sim.last_tally.active;
        }
        let s = t.elapsed().as_secs_f64();
        let gs = (n * steps) as f64 / s;
        eprintln!(
            "{} candidates, {:.1} % far (j side added by the gather)",
            sim.candidates(),
            100.0 * sim.far_candidates() as f64 / sim.candidates() as f64
        );
        eprintln!(
            "{:.1} % of the contact updates on the four-lane path",
            100.0 * batched as f64 / active.max(1) as f64
        );
        println!(
            "{n} grains, {} contacts (n_c {:.2}), {threads} threads: {:.3e} grain-steps/s, {:.3e} contact-steps/s, {:.3} ms/step",
            sim.contacts(),
            sim.coordination_number(),
            gs,
            gs * sim.contacts() as f64 / n as f64,
            1e3 * s / steps as f64
        );
    });
}
