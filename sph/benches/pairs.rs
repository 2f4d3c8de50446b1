//! SPH pair throughput on a 3D porous cube of 37³ = 50,653 particles, against the memory
//! bandwidth of this machine (results in docs/performance.md, "SPH throughput").
//!
//! Run: `cargo bench -p dustcal-sph --bench pairs` (a filter such as `-- rhs` runs one group).
//!
//! Scene: φ = 0.35 Sirono dust (the material block of `sph/scenes/unconfined-compression.toml`:
//! ρ_s = 2000 kg/m³, K0 = 4.5 kPa), Δx = 0.2 mm, M4 cubic spline with h = 1.3 Δx (support
//! 2h = 2.6 Δx), neighbour search radius 2 × 1.1 (skin) × h = 2.86 Δx, lattice jittered by
//! ±0.05 Δx, compressed between two free-slip mirror platens (y = 0 fixed, y = H moving down
//! at 0.01 m/s) with the affine velocity v_y = −(0.01 m/s) y/H so that approaching pairs carry
//! artificial viscosity. Default effects (no correction matrix, no artificial stress, no XSPH),
//! as in the unconfined-compression scene.
//!
//! Groups (each on 1 and 2 rayon threads):
//! - `stream`: STREAM copy (a = b) and triad (a = b + s c) over 3 × 256 MiB (≫ every cache)
//!   and 3 × 16 MiB (the size of the pair loop's working set); bytes counted as STREAM does
//!   (16 B per copied, 24 B per triad element; write-allocate traffic not counted).
//! - `rhs`: one right-hand-side evaluation, the pair loop only (continuity, ∇v, AV, momentum,
//!   work; one gather pass per particle over its candidate list). Throughput = candidate pairs
//!   visited: ordered pairs (a, b), each particle a visits every b of its list, the pairs
//!   beyond the support included (they are loaded and rejected).
//! - `evaluate`: ghosts + frame (EOS per particle) + neighbour search + pair loop, as
//!   `Sim::evaluate`.
//! - `search`: the cell-list neighbour search alone (throughput: candidate pairs found).
//! - `step`: one full midpoint step (one search, two frames, two pair loops, two updates);
//!   throughput: pairs of the two pair loops.

use criterion::{Criterion, SamplingMode, Throughput, criterion_group};
use dustcal_sph::kernel::CubicSpline;
use dustcal_sph::neighbors::NeighborList;
use dustcal_sph::rhs::{Deriv, rhs};
use dustcal_sph::scene_file::Scene;
use dustcal_sph::sim::{Particles, Sim, Wall};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Duration;

/// Lattice cells per cube edge: 37³ = 50,653 particles.
const N_EDGE: usize = 37;
/// Particle spacing Δx (m).
const DX: f64 = 2.0e-4;
/// h/Δx.
const H_OVER_DX: f64 = 1.3;
/// Filling factor of the cube.
const PHI: f64 = 0.35;
/// Platen speed (m/s).
const V_PLATEN: f64 = 0.01;

fn cube() -> Sim<3> {
    let sc = Scene::parse(
        include_str!("../scenes/unconfined-compression.toml"),
        "sph/scenes/unconfined-compression.toml",
    )
    .expect("the shipped scene parses");
    let (mat, _warnings) = sc.material(PHI).expect("material builds");
    let (num, fx) = sc.numerics();
    let rho = PHI * mat.rho_s();
    let (m, h) = (rho * DX.powi(3), H_OVER_DX * DX);
    let hist = mat.fresh(rho);
    let side = N_EDGE as f64 * DX;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let mut p = Particles::default();
    for iz in 0..N_EDGE {
        for iy in 0..N_EDGE {
            for ix in 0..N_EDGE {
                let mut x = Vector3::new(ix as f64 + 0.5, iy as f64 + 0.5, iz as f64 + 0.5) * DX;
                for k in 0..3 {
                    x[k] += 0.05 * DX * rng.random_range(-1.0..1.0);
                }
                let v = Vector3::new(0.0, -V_PLATEN * x[1] / side, 0.0);
                p.push(x, v, m, rho, h, hist);
            }
        }
    }
    p.n_free = p.len();
    let walls = vec![
        Wall::mirror(1, 0.0, 1.0, 0.0),
        Wall::mirror(1, side, -1.0, -V_PLATEN),
    ];
    Sim::new(p, walls, mat, Default::default(), num, fx)
}

/// (candidate pairs visited, pairs inside the support 2h̄) of the last evaluation.
fn pair_counts(sim: &Sim<3>) -> (u64, u64) {
    let f = sim.frame();
    let nl = sim.neighbors();
    let mut cand = 0u64;
    let mut inside = 0u64;
    for a in 0..sim.p.n_free {
        for &b in nl.of(a) {
            let b = b as usize;
            cand += 1;
            let hb = 0.5 * (f.h[a] + f.h[b]);
            let r2 = (f.pos[a] - f.pos[b]).norm_squared();
            if r2 < 4.0 * hb * hb && r2 > 0.0 {
                inside += 1;
            }
        }
    }
    (cand, inside)
}

fn pools() -> Vec<(usize, rayon::ThreadPool)> {
    [1, 2]
        .into_iter()
        .map(|t| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .expect("thread pool");
            (t, pool)
        })
        .collect()
}

fn stream(c: &mut Criterion) {
    let pools = pools();
    let mut g = c.benchmark_group("stream");
    g.sample_size(10).warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(2));
    // Chunk of 64 Ki doubles (512 KiB) per rayon task.
    const CHUNK: usize = 1 << 16;
    for (label, mib) in [("256MiB", 256usize), ("16MiB", 16)] {
        let n = mib * (1 << 20) / 8;
        let mut a = vec![0.0f64; n];
        let b = vec![1.5f64; n];
        let cc = vec![0.25f64; n];
        let s = 3.0;
        for (t, pool) in &pools {
            g.throughput(Throughput::Bytes(16 * n as u64));
            g.bench_function(format!("copy/{label}/{t}t"), |bch| {
                bch.iter(|| {
                    pool.install(|| {
                        a.par_chunks_mut(CHUNK)
                            .zip(b.par_chunks(CHUNK))
                            .for_each(|(a, b)| a.copy_from_slice(b));
                    });
                    black_box(&a);
                })
            });
            g.throughput(Throughput::Bytes(24 * n as u64));
            g.bench_function(format!("triad/{label}/{t}t"), |bch| {
                bch.iter(|| {
                    pool.install(|| {
                        a.par_chunks_mut(CHUNK)
                            .zip(b.par_chunks(CHUNK).zip(cc.par_chunks(CHUNK)))
                            .for_each(|(a, (b, c))| {
                                for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                                    *a = b + s * c;
                                }
                            });
                    });
                    black_box(&a);
                })
            });
        }
    }
    g.finish();
}

fn pairs(c: &mut Criterion) {
    let pools = pools();
    let mut sim = cube();
    sim.evaluate();
    let (cand, inside) = pair_counts(&sim);
    let n = sim.p.len();
    let ng = sim.frame().pos.len() - n;
    eprintln!(
        "SPH cube: {n} particles + {ng} ghosts, {cand} candidate pairs ({:.1}/particle), \
         {inside} inside 2h ({:.1}/particle)",
        cand as f64 / n as f64,
        inside as f64 / n as f64
    );
    let par = sim.rhs_params();
    let mut out = vec![Deriv::default(); sim.p.n_free];

    // Flat sampling: 10 samples of equal iteration count (a step takes ~0.1–0.3 s).
    let mut g = c.benchmark_group("sph");
    g.sample_size(10).sampling_mode(SamplingMode::Flat);
    g.warm_up_time(Duration::from_millis(500));
    g.measurement_time(Duration::from_secs(3));
    g.throughput(Throughput::Elements(cand));
    for (t, pool) in &pools {
        g.bench_function(format!("rhs/{t}t"), |b| {
            b.iter(|| {
                pool.install(|| {
                    rhs::<3, CubicSpline, false, false, false>(
                        sim.frame(),
                        sim.neighbors(),
                        &par,
                        &mut out,
                    )
                });
                black_box(&out);
            })
        });
    }
    for (t, pool) in &pools {
        let f = sim.frame();
        let radius = 2.0 * sim.num.skin * f.h.iter().cloned().fold(0.0, f64::max);
        let mut nl = NeighborList::default();
        g.bench_function(format!("search/{t}t"), |b| {
            b.iter(|| {
                pool.install(|| nl.build(3, &f.pos, n, radius, &sim.per));
                black_box(&nl);
            })
        });
    }
    for (t, pool) in &pools {
        g.bench_function(format!("evaluate/{t}t"), |b| {
            b.iter(|| {
                pool.install(|| {
                    sim.evaluate();
                });
            })
        });
    }
    g.throughput(Throughput::Elements(2 * cand));
    for (t, pool) in &pools {
        g.bench_function(format!("step/{t}t"), |b| {
            b.iter(|| pool.install(|| black_box(sim.step().expect("step"))))
        });
    }
    g.finish();
    let (cand2, _) = pair_counts(&sim);
    eprintln!(
        "after {} steps (t = {:.3e} s): {cand2} candidate pairs",
        sim.steps, sim.t
    );
}

/// FNV-1a over the bits of every derivative (bit-identity checks across code changes).
fn checksum(d: &[Deriv]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |x: f64| {
        for byte in x.to_bits().to_le_bytes() {
            h = (h ^ byte as u64).wrapping_mul(0x0100_0000_01b3);
        }
    };
    for d in d {
        d.acc.iter().for_each(|&x| eat(x));
        d.ds.iter().for_each(|&x| eat(x));
        d.grad_v.iter().for_each(|&x| eat(x));
        d.xs.iter().for_each(|&x| eat(x));
        d.wall_acc.iter().flatten().for_each(|&x| eat(x));
        [d.drho, d.du, d.du_av, d.dh, d.maxmu]
            .into_iter()
            .for_each(&mut eat);
    }
    h
}

/// `DUSTCAL_PAIRS_PROFILE=WHAT:N` (WHAT = rhs, search, step or none): no criterion; one
/// evaluation, then N pair loops, N neighbour searches or N steps (`none`: 5 steps) on the
/// global pool; prints checksums of the derivatives and of the particle state after the steps
/// (`none` is the bit-identity check). Instructions per call: run under
/// `valgrind --tool=callgrind` with `rhs:0` and `WHAT:2` and halve the difference.
fn profile(what: &str, reps: usize) {
    let mut sim = cube();
    sim.evaluate();
    let (cand, inside) = pair_counts(&sim);
    let par = sim.rhs_params();
    let mut out = vec![Deriv::default(); sim.p.n_free];
    rhs::<3, CubicSpline, false, false, false>(sim.frame(), sim.neighbors(), &par, &mut out);
    let c_rhs = checksum(&out);
    let f = sim.frame();
    let radius = 2.0 * sim.num.skin * f.h.iter().cloned().fold(0.0, f64::max);
    let mut nl = NeighborList::default();
    for _ in 0..reps {
        match what {
            "rhs" => rhs::<3, CubicSpline, false, false, false>(f, sim.neighbors(), &par, &mut out),
            "search" => nl.build(3, &f.pos, sim.p.len(), radius, &sim.per),
            "step" | "none" => {}
            _ => panic!("DUSTCAL_PAIRS_PROFILE: WHAT is rhs, search, step or none"),
        }
    }
    black_box((&out, &nl));
    let mut sim2 = cube();
    let steps = match what {
        "step" => reps,
        "none" => 5,
        _ => 0,
    };
    for _ in 0..steps {
        sim2.step().expect("step");
    }
    let c_step = checksum(&sim2.last);
    let bits: Vec<u8> = serde_json::to_vec(&sim2.p).expect("particles serialise");
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bits {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    println!(
        "pairs {cand} inside {inside} rhs {c_rhs:016x} step-derivs {c_step:016x} state {h:016x}"
    );
}

criterion_group!(benches, stream, pairs);

fn main() {
    if let Ok(n) = std::env::var("DUSTCAL_PAIRS_PROFILE") {
        let (what, reps) = n.split_once(':').unwrap_or((n.as_str(), "1"));
        let reps = reps
            .parse()
            .expect("DUSTCAL_PAIRS_PROFILE=WHAT:N: N is a repetition count, e.g. rhs:2");
        profile(what, reps);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
