//! Whole-engine checks: conservation laws, determinism across thread counts, disabled
//! effects cost exactly nothing, ledger convergence, and a golden regression.

use std::path::Path;

use dustcal::effects::{Damping, Effects, Spring};
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::material::Material;
use dustcal::run::run_scene;
use dustcal::sample::{Provenance, Sample};
use dustcal::scene::Scene;
use nalgebra::Vector3;

type V3 = Vector3<f64>;

/// A deterministic 32-grain cluster: a 4×4×2 cubic block at the equilibrium distance,
/// jittered by ±2 % of δ₀ so that the contacts are not all alike, with random-looking
/// velocities (uniform in ±`speed`/2 cm/s per component) and spins.
fn block32_at(m: &Material, speed: f64) -> Sample {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let d = m.equilibrium_distance();
    let mut pos = Vec::new();
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..2 {
                let jitter = V3::new(rnd(), rnd(), rnd()) * 0.04 * m.pair.delta0;
                pos.push(V3::new(i as f64, j as f64, k as f64) * d + jitter);
            }
        }
    }
    let mut s = Sample::at_rest(m.params.clone(), pos, Provenance::default());
    s.velocities = (0..32)
        .map(|_| V3::new(rnd(), rnd(), rnd()) * speed)
        .collect();
    s.angular_velocities = (0..32)
        .map(|_| V3::new(rnd(), rnd(), rnd()) * 4e5)
        .collect();
    s.detect_contacts(m.radius);
    s
}

/// The block at ±10 cm/s: it stays together.
fn block32(m: &Material) -> Sample {
    block32_at(m, 20.0)
}

fn all_effects() -> Effects {
    Effects {
        ledger: true,
        ..Effects::default()
    }
}

#[test]
fn isolated_cluster_conserves_momentum_and_angular_momentum() {
    let m = Material::silicate();
    // ±1 m/s: fast enough that bonds break and grains collide again.
    let s = block32_at(&m, 200.0);
    let mut sim = Simulation::new(
        m.clone(),
        all_effects(),
        DEFAULT_DT_FRACTION * m.sliding_period,
        &s,
    )
    .unwrap();
    let p0 = sim.momentum();
    let l0 = sim.angular_momentum();
    let pscale = m.mass * 200.0 * 32.0;
    let lscale = pscale * 4.0 * m.radius;
    for _ in 0..20_000 {
        sim.step().unwrap();
        // Newton's third law: the forces on all grains sum to zero.
        let fsum = sim.force.iter().fold(V3::zeros(), |a, f| a + f);
        assert!(
            fsum.norm() < 1e-12 * m.pair.f_c * 32.0,
            "net force {fsum:?}"
        );
    }
    let dp = (sim.momentum() - p0).norm() / pscale;
    let dl = (sim.angular_momentum() - l0).norm() / lscale;
    assert!(dp < 1e-12, "momentum drift {dp:e}");
    assert!(dl < 1e-10, "angular momentum drift {dl:e}");
    // The conservation held through contact events: the spinning block made and broke
    // contacts on the way.
    assert!(
        sim.ledger.contacts_made > 0 && sim.ledger.contacts_broken > 0,
        "made {}, broken {}",
        sim.ledger.contacts_made,
        sim.ledger.contacts_broken
    );
}

/// A disabled effect contributes exactly nothing: twisting off is bitwise the same
/// trajectory as twisting on with zero stiffness, and it has no per-contact state.
#[test]
fn disabled_effect_contributes_exactly_nothing() {
    let m = Material::silicate();
    let s = block32(&m);
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let off = Effects {
        twisting: Spring::Off,
        ..all_effects()
    };
    let on = Effects {
        twisting: Spring::Elastic,
        ..all_effects()
    };
    let mut m0 = m.clone();
    m0.k_twist = 0.0;
    let mut a = Simulation::new(m.clone(), off, dt, &s).unwrap();
    let mut b = Simulation::new(m0, on, dt, &s).unwrap();
    assert_eq!(
        a.state_sizes()[1],
        0,
        "twisting off still stores a twist per contact"
    );
    assert!(b.state_sizes()[1] > 0);
    for _ in 0..2000 {
        a.step().unwrap();
        b.step().unwrap();
    }
    assert_eq!(a.pos, b.pos);
    assert_eq!(a.vel, b.vel);
    assert_eq!(a.omega, b.omega);
    // and with no tangential springs and no damping nothing per contact is stored
    let bare = Simulation::new(m.clone(), Effects::none(), dt, &s).unwrap();
    assert_eq!(bare.state_sizes(), [0, 0, 0]);
}

/// The shipped cluster-ledger scene closes its ledger to < 1e-2 at the default Δt, and
/// the error falls as Δt² when Δt is halved (the trapezoidal damping work and the exact
/// booking of make/break and inelastic events leave only the integrator's error).
#[test]
fn ledger_error_falls_as_dt_squared() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cluster-ledger.toml");
    let base = Scene::read(&path).unwrap();
    let dir = std::env::temp_dir().join(format!("dustcal-ledger-{}", std::process::id()));
    let err = |halvings: u32| {
        let mut scene = base.clone();
        scene.integrator.dt_fraction /= f64::from(1u32 << halvings);
        if let dustcal::scene::Experiment::Free { steps, .. } = &mut scene.experiment {
            *steps <<= halvings;
        }
        scene.output.series_every = 1 << 30;
        run_scene(&scene, &dir.join(format!("h{halvings}")), true)
            .unwrap()
            .get_f64("ledger_error_rel")
            .unwrap()
    };
    let e1 = err(0);
    let e2 = err(1);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(e1 < 1e-2, "ledger error at the default Δt: {e1:e}");
    let order = (e1 / e2).log2();
    assert!(
        order > 1.6,
        "ledger error {e1:e} → {e2:e}: order {order:.2}, expected ≈ 2"
    );
}

fn run_with_threads(threads: usize, scene: &Scene, out: &Path) -> (String, String) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| run_scene(scene, out, true).unwrap());
    let mut summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for k in ["wall_seconds", "grain_steps_per_second", "threads"] {
        summary.as_object_mut().unwrap().remove(k);
    }
    (
        summary.to_string(),
        std::fs::read_to_string(out.join("series.csv")).unwrap(),
    )
}

#[test]
fn same_seed_gives_bitwise_the_same_run_on_one_and_two_threads() {
    let text = r#"
[scene]
name = "determinism"
seed = 9
[effects]
ledger = true
[sample]
method = "bam"
migration = "random"
particles = 5000
m1 = 1.0
m2 = 0.0
[experiment]
kind = "free"
steps = 300
initial_speed_cm_s = 30.0
[output]
series_every = 50
"#;
    let scene = Scene::parse(text, Path::new("inline")).unwrap();
    let dir = std::env::temp_dir().join(format!("dustcal-det-{}", std::process::id()));
    let one = run_with_threads(1, &scene, &dir.join("one"));
    let teams = dustcal::team::runs();
    let two = run_with_threads(2, &scene, &dir.join("two"));
    // On two threads most steps run as one team (the rest, after a rebuild, as rayon
    // passes): the comparison covers both paths.
    assert!(
        dustcal::team::runs() > teams + 100,
        "the 2-thread run took the team path in {} of 300 steps",
        dustcal::team::runs() - teams
    );
    assert_eq!(one.0, two.0, "summaries differ");
    assert_eq!(one.1, two.1, "series differ");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Forces and torques of a 32-grain block after 5 steps with every effect on, stored at
/// full precision and compared to 1e-10 F_c (torques 1e-10 F_c r). Why not 1e-12: the
/// overlap δ = 2r − d is 1e-4 of the centre distance, so the 1e-16 round-off of the
/// positions becomes ~1e-12 of δ, and the viscoelastic v_n = Δδ/Δt amplifies that to
/// ~1e-11 F_c — a reordering of floating-point operations moves the forces by that much.
/// Regenerate (after a deliberate physics change only) with
/// `DUSTCAL_BLESS=1 cargo test --release --test engine golden`.
#[test]
fn golden_forces_and_torques_of_32_grains() {
    let m = Material::silicate();
    let s = block32(&m);
    let fx = Effects {
        damping: Damping::Viscoelastic,
        ..all_effects()
    };
    let mut sim =
        Simulation::new(m.clone(), fx, DEFAULT_DT_FRACTION * m.sliding_period, &s).unwrap();
    for _ in 0..5 {
        sim.step().unwrap();
    }
    let flat = |v: &[V3]| v.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<f64>>();
    let now = serde_json::json!({ "force_dyn": flat(&sim.force), "torque_dyn_cm": flat(&sim.torque), "contacts": sim.contacts() });
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/step32.json");
    if std::env::var_os("DUSTCAL_BLESS").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(&now).unwrap()).unwrap();
    }
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("golden file missing"))
            .unwrap();
    assert_eq!(want["contacts"], now["contacts"]);
    for (key, scale) in [
        ("force_dyn", m.pair.f_c),
        ("torque_dyn_cm", m.pair.f_c * m.radius),
    ] {
        let a = want[key].as_array().unwrap();
        let b = now[key].as_array().unwrap();
        assert_eq!(a.len(), b.len());
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-10 * scale,
                "{key}[{k}]: golden {x:e}, now {y:e}"
            );
        }
    }
}

/// Renumbering the grains along a space-filling curve leaves the physics unchanged:
/// the trajectories agree to round-off (the summation order differs).
#[test]
fn spatial_sorting_does_not_change_the_physics() {
    let m = Material::silicate();
    let s = block32(&m);
    let sorted = s.sorted_spatially(m.radius);
    assert_eq!(sorted.contacts.len(), s.contacts.len());
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let mut a = Simulation::new(m.clone(), all_effects(), dt, &s).unwrap();
    let mut b = Simulation::new(m.clone(), all_effects(), dt, &sorted).unwrap();
    for _ in 0..3000 {
        a.step().unwrap();
        b.step().unwrap();
    }
    // match grains by their unique initial positions
    for (k, x0) in s.positions.iter().enumerate() {
        let kb = sorted.positions.iter().position(|y| y == x0).unwrap();
        let d = (a.pos[k] - b.pos[kb]).norm();
        assert!(
            d < 1e-9 * m.radius,
            "grain {k}: trajectories differ by {d:e} cm"
        );
        assert!((a.omega[k] - b.omega[kb]).norm() <= 1e-9 * a.omega[k].norm().max(1.0));
    }
    assert_eq!(a.contacts(), b.contacts());
}

/// A pair's j side is added by the kernel when grain j lies in grain i's work chunk
/// (near) and by the gather otherwise (far). Renumbering the grains moves pairs between
/// the two paths; the forces must agree to round-off, grain by grain (1e-9 F_c: swapping
/// i and j reorders the arithmetic of δ = 2r − d, a difference of nearly equal numbers,
/// whose round-off the stiff JKR force amplifies to ~1e-11 F_c; a lost or doubled j side
/// would be ~F_c), and so must the trajectories. (block32 fits one chunk, so only a larger
/// cake exercises both paths.)
#[test]
fn near_and_far_pairs_give_the_same_forces() {
    let m = Material::silicate();
    let spec: dustcal::generate::GeneratorSpec = toml::from_str(
        "method = \"bam\"\nmigration = \"center\"\nparticles = 600\nm1 = 1.0\nm2 = 0.85\n",
    )
    .unwrap();
    let grown = spec.build(&m, 3, None).unwrap();
    let sorted = grown.sorted_spatially(m.radius);
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let mut a = Simulation::new(m.clone(), all_effects(), dt, &grown).unwrap();
    let mut b = Simulation::new(m.clone(), all_effects(), dt, &sorted).unwrap();
    // Both paths in use, in different proportions.
    for s in [&a, &b] {
        assert!(s.far_candidates() > 0 && s.far_candidates() < s.candidates());
    }
    assert_ne!(a.far_candidates(), b.far_candidates());
    let index_in_b: Vec<usize> = grown
        .positions
        .iter()
        .map(|x| sorted.positions.iter().position(|y| y == x).unwrap())
        .collect();
    let (f_c, r) = (m.pair.f_c, m.radius);
    let check_forces = |a: &Simulation, b: &Simulation| {
        for (k, &kb) in index_in_b.iter().enumerate() {
            let df = (a.force[k] - b.force[kb]).norm();
            let dt = (a.torque[k] - b.torque[kb]).norm();
            assert!(df <= 1e-9 * f_c, "grain {k}: forces differ by {df:e} dyn");
            assert!(dt <= 1e-9 * f_c * r, "grain {k}: torques differ by {dt:e}");
        }
    };
    check_forces(&a, &b);
    // Set in motion, so that contacts roll, slide, twist, break and form.
    let v: Vec<V3> = (0..grown.len())
        .map(|k| {
            V3::new(
                (k % 7) as f64 - 3.0,
                (k % 5) as f64 - 2.0,
                (k % 3) as f64 - 1.0,
            )
        })
        .collect();
    let vb: Vec<V3> = {
        let mut vb = vec![V3::zeros(); v.len()];
        for (k, &kb) in index_in_b.iter().enumerate() {
            vb[kb] = v[k];
        }
        vb
    };
    a.set_velocities(v);
    b.set_velocities(vb);
    for _ in 0..400 {
        a.step().unwrap();
        b.step().unwrap();
    }
    check_forces(&a, &b);
    for (k, &kb) in index_in_b.iter().enumerate() {
        let d = (a.pos[k] - b.pos[kb]).norm();
        assert!(d < 1e-9 * r, "grain {k}: trajectories differ by {d:e} cm");
    }
    assert_eq!(a.contacts(), b.contacts());
}
