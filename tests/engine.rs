//! Whole-engine checks: conservation laws, determinism across thread counts, disabled
//! effects cost exactly nothing, ledger convergence, and a golden regression.

use std::path::Path;

use dustcal::engine::effects::{Damping, DampingStart, Effects, Glue, Spring};
use dustcal::engine::walls::Wall;
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation, StateLengths};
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
        // Newton's third law: the forces on all grains sum to zero, up to the round-off
        // of the sum (measured at most 7.3e-16 of 32 F_c; bound 3e-15).
        let fsum = sim.force.iter().fold(V3::zeros(), |a, f| a + f);
        assert!(
            fsum.norm() < 3e-15 * m.pair.f_c * 32.0,
            "net force {fsum:?}"
        );
    }
    let dp = (sim.momentum() - p0).norm() / pscale;
    let dl = (sim.angular_momentum() - l0).norm() / lscale;
    // Round-off over 20 000 steps: measured 2.7e-16 and 1.4e-14; bounds 1e-15 and 5e-14.
    assert!(dp < 1e-15, "momentum drift {dp:e}");
    assert!(dl < 5e-14, "angular momentum drift {dl:e}");
    // The conservation held through contact events: the spinning block made and broke
    // contacts on the way.
    assert!(
        sim.ledger.contacts_made > 0 && sim.ledger.contacts_broken > 0,
        "made {}, broken {}",
        sim.ledger.contacts_made,
        sim.ledger.contacts_broken
    );
}

/// A kicked run of [`block32_at`] at ±1 m/s over a glued plate just below the block, for
/// the off-against-zero comparisons: bonds break and re-form, grains hit the plate.
struct Kicked {
    /// Bits of positions, velocities and angular velocities after the run.
    bits: Vec<u64>,
    made: u64,
    broken: u64,
    wall_made: u64,
    /// Contact updates finished on the kernel's four-lane path.
    batched: u64,
    lengths: StateLengths,
}

/// Steps of a kicked comparison run: enough for pair bonds to break and form and for
/// grains to reach the plate.
const KICKED_STEPS: usize = 3000;

/// [`kicked_run`] on one thread: 32 grains are one work chunk, and a two-thread team
/// only waits at its barriers (37 s against 2.3 s for the comparisons below on two
/// shared cores). The thread count changes no bit
/// (`same_seed_gives_bitwise_the_same_run_on_one_and_two_threads`).
fn kicked(m: &Material, fx: Effects, velocity_damping: Option<f64>) -> Kicked {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| kicked_run(m, fx, velocity_damping))
}

fn kicked_run(m: &Material, fx: Effects, velocity_damping: Option<f64>) -> Kicked {
    let s = block32_at(m, 200.0);
    let low = s
        .positions
        .iter()
        .map(|x| x.y)
        .fold(f64::INFINITY, f64::min);
    // The plate 0.02 r below the lowest grain's surface: the downward-kicked bottom grains
    // touch it within a few hundred steps; every pair of the block is within the 8 r glue
    // ramp of it.
    let mut plate = Wall::new("plate", V3::new(0.0, low - 1.02 * m.radius, 0.0), V3::y()).unwrap();
    plate.glue = true;
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let mut sim = Simulation::new(m.clone(), fx, dt, &s).unwrap();
    sim.set_walls(vec![plate]).unwrap();
    sim.velocity_damping = velocity_damping;
    let mut batched = 0;
    for _ in 0..KICKED_STEPS {
        sim.step().unwrap();
        batched += sim.last_tally.batched;
    }
    let bits = [&sim.pos, &sim.vel, &sim.omega]
        .iter()
        .flat_map(|v| v.iter().flat_map(|x| x.iter().map(|c| c.to_bits())))
        .collect();
    Kicked {
        bits,
        made: sim.ledger.contacts_made,
        broken: sim.ledger.contacts_broken,
        wall_made: sim.ledger.wall_contacts_made,
        batched,
        lengths: sim.state_lengths(),
    }
}

/// One off-against-zero comparison: the effect off, the effect on at zero strength, and
/// the effect on at the strength of the material (which must change the trajectory, so
/// that the comparison is not of an effect that never acts).
struct OffZero {
    name: &'static str,
    off: Effects,
    zero: Effects,
    zero_material: Material,
    strong: Effects,
    strong_material: Material,
    /// Velocity damping factor of the off, zero and strong runs.
    damping_factor: [Option<f64>; 3],
    /// Zeroes the state arrays that belong to the effect alone in `StateLengths`.
    own: fn(&mut StateLengths),
}

/// A disabled effect contributes exactly nothing. For every switchable effect (rolling,
/// sliding and twisting springs, viscoelastic and constant damping, the energy ledger,
/// glue, global velocity damping), a kicked block over a glued plate, where pair contacts
/// are made and broken and wall contacts made, gives bitwise the same positions,
/// velocities and spins with the effect off as with it on at zero strength:
/// - springs: k = 0 for pairs and walls (the spring force and torque are then ±0);
/// - damping: c_v = 0 or c = 0 (F_d = 0 · v_n);
/// - glue: κ_max = 1 and plate multiplier 1: κ(d) = 1 + (κ_max − 1) max(0, 1 − d/(L r))
///   (paper §4.1) is then exactly 1, the factor of the unglued force;
/// - velocity damping: the factor 1;
/// - the ledger has no strength: on it only books (and sends every pair to the scalar
///   path, which gives the lane path's bits, `tests/kernel_lanes.rs`).
///
/// Each comparison runs with the ledger off (the four-lane path, as production runs) and
/// on (the scalar path). The effect off holds none of its per-contact arrays: the
/// lengths differ from the zero-strength run's exactly in the effect's own arrays, which
/// are empty (rolling and sliding share the pointers, so rolling off with sliding on
/// stores nothing less; rolling alone is checked below).
///
/// An inelastic rolling or sliding spring at zero stiffness is not the same as the spring
/// off: its limit still moves the pointers at a displacement beyond ξ_crit, and the two
/// springs read the same pointers. That case is checked to differ, and to agree where the
/// other spring is off.
#[test]
fn disabled_effect_contributes_exactly_nothing() {
    let m = Material::silicate();
    let base = Effects::default();
    let zeroed = |edit: fn(&mut Material)| {
        let mut z = m.clone();
        edit(&mut z);
        z
    };
    let no_roll = zeroed(|z| (z.k_roll, z.k_roll_wall) = (0.0, 0.0));
    let no_slide = zeroed(|z| (z.k_slide, z.k_slide_wall) = (0.0, 0.0));
    let no_twist = zeroed(|z| (z.k_twist, z.k_twist_wall) = (0.0, 0.0));
    let no_visco = zeroed(|z| z.visco_constant = 0.0);
    let no_constant = zeroed(|z| z.constant_damping = 0.0);
    let glue_one = Glue {
        kappa_max: 1.0,
        wall_multiplier: 1.0,
        ..Glue::default()
    };
    let none = |_: &mut StateLengths| {};
    // The arrays of the viscoelastic and constant damping: the stored overlap and the
    // damping force of every pair and wall contact.
    let damping_arrays = |l: &mut StateLengths| {
        (l.pair_stored, l.pair_damp_force) = (0, 0);
        (l.wall_stored, l.wall_damp_force) = (0, 0);
    };
    let sliding_off = Effects {
        sliding: Spring::Off,
        ..base
    };
    let rolling_off = Effects {
        rolling: Spring::Off,
        ..base
    };
    let cases = [
        OffZero {
            name: "rolling (elastic, k_r = 0)",
            off: rolling_off,
            zero: Effects {
                rolling: Spring::Elastic,
                ..base
            },
            zero_material: no_roll.clone(),
            strong: Effects {
                rolling: Spring::Elastic,
                ..base
            },
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: none,
        },
        OffZero {
            name: "rolling without sliding (inelastic, k_r = 0)",
            off: Effects {
                rolling: Spring::Off,
                ..sliding_off
            },
            zero: sliding_off,
            zero_material: no_roll.clone(),
            strong: sliding_off,
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: |l| (l.pair_pointers, l.wall_pointers) = (0, 0),
        },
        OffZero {
            name: "sliding (elastic, k_s = 0)",
            off: sliding_off,
            zero: Effects {
                sliding: Spring::Elastic,
                ..base
            },
            zero_material: no_slide.clone(),
            strong: Effects {
                sliding: Spring::Elastic,
                ..base
            },
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: |l| l.wall_anchor = 0,
        },
        OffZero {
            name: "sliding without rolling (inelastic, k_s = 0)",
            off: Effects {
                sliding: Spring::Off,
                ..rolling_off
            },
            zero: rolling_off,
            zero_material: no_slide.clone(),
            strong: rolling_off,
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: |l| (l.pair_pointers, l.wall_pointers, l.wall_anchor) = (0, 0, 0),
        },
        OffZero {
            name: "twisting (inelastic, k_t = 0)",
            off: Effects {
                twisting: Spring::Off,
                ..base
            },
            zero: base,
            zero_material: no_twist.clone(),
            strong: base,
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: |l| (l.pair_twist, l.wall_twist) = (0, 0),
        },
        OffZero {
            name: "twisting (elastic, k_t = 0)",
            off: Effects {
                twisting: Spring::Off,
                ..base
            },
            zero: Effects {
                twisting: Spring::Elastic,
                ..base
            },
            zero_material: no_twist,
            strong: Effects {
                twisting: Spring::Elastic,
                ..base
            },
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: |l| (l.pair_twist, l.wall_twist) = (0, 0),
        },
        OffZero {
            name: "viscoelastic damping (c_v = 0)",
            off: Effects {
                damping: Damping::None,
                ..base
            },
            zero: base,
            zero_material: no_visco.clone(),
            strong: base,
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: damping_arrays,
        },
        OffZero {
            name: "viscoelastic damping started at zero overlap (c_v = 0)",
            off: Effects {
                damping: Damping::None,
                ..base
            },
            zero: Effects {
                damping_start: DampingStart::Zero,
                ..base
            },
            zero_material: no_visco,
            strong: Effects {
                damping_start: DampingStart::Zero,
                ..base
            },
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: damping_arrays,
        },
        OffZero {
            name: "constant damping (c = 0)",
            off: Effects {
                damping: Damping::None,
                ..base
            },
            zero: Effects {
                damping: Damping::Constant,
                ..base
            },
            zero_material: no_constant,
            strong: Effects {
                damping: Damping::Constant,
                ..base
            },
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: damping_arrays,
        },
        OffZero {
            name: "glue (κ_max = 1, plate multiplier 1)",
            off: base,
            zero: Effects {
                glue: Some(glue_one),
                ..base
            },
            zero_material: m.clone(),
            strong: Effects {
                glue: Some(Glue::default()),
                ..base
            },
            strong_material: m.clone(),
            damping_factor: [None; 3],
            own: none,
        },
        OffZero {
            name: "global velocity damping (factor 1)",
            off: base,
            zero: base,
            zero_material: m.clone(),
            strong: base,
            strong_material: m.clone(),
            damping_factor: [None, Some(1.0), Some(0.9999)],
            own: none,
        },
    ];
    for c in &cases {
        for ledger in [false, true] {
            let with = |fx: Effects| Effects { ledger, ..fx };
            let name = format!(
                "{} with the ledger {}",
                c.name,
                if ledger { "on" } else { "off" }
            );
            let off = kicked(&m, with(c.off), c.damping_factor[0]);
            let zero = kicked(&c.zero_material, with(c.zero), c.damping_factor[1]);
            // The comparison is of a run where contacts are made and broken, pairs and
            // plate alike (measured over the cases: 12–38 pair contacts made, 60–98
            // broken, 9–17 plate contacts made), and where, with the ledger off, the lane
            // path ran (9 256–51 262 contact updates on it).
            for (what, k) in [("off", &off), ("zero", &zero)] {
                assert!(
                    k.made > 0 && k.broken > 0 && k.wall_made > 0,
                    "{name}, {what}: {} made, {} broken, {} wall contacts made",
                    k.made,
                    k.broken,
                    k.wall_made
                );
                assert_eq!(
                    k.batched > 0,
                    !ledger,
                    "{name}, {what}: {} batched",
                    k.batched
                );
            }
            let first = off.bits.iter().zip(&zero.bits).position(|(a, b)| a != b);
            assert_eq!(
                first, None,
                "{name}: off and zero differ (first differing value)"
            );
            assert_eq!(
                (off.made, off.broken, off.wall_made),
                (zero.made, zero.broken, zero.wall_made),
                "{name}"
            );
            let mut want = zero.lengths;
            (c.own)(&mut want);
            assert_eq!(off.lengths, want, "{name}: the state arrays of off");
            assert!(zero.lengths.pair_candidates > 0 && zero.lengths.wall_candidates > 0);
            if !ledger {
                let strong = kicked(&c.strong_material, c.strong, c.damping_factor[2]);
                assert_ne!(off.bits, strong.bits, "{name}: the effect never acted");
            }
        }
    }
    // The ledger off against on: the same bits (on, every pair takes the scalar path),
    // and off holds neither the previous damping forces nor the previous κ and wall
    // force scales.
    let off = kicked(&m, base, None);
    let on = kicked(
        &m,
        Effects {
            ledger: true,
            ..base
        },
        None,
    );
    assert_eq!(off.bits, on.bits, "the ledger changed the trajectory");
    assert!(off.batched > 0 && on.batched == 0);
    let mut want = on.lengths;
    (want.pair_damp_force, want.pair_kappa) = (0, 0);
    (want.wall_damp_force, want.wall_scale) = (0, 0);
    assert_eq!(off.lengths, want, "the state arrays of the ledger off");
    assert!(on.lengths.pair_kappa > 0 && on.lengths.wall_scale > 0);
    // An inelastic spring at zero stiffness still limits the pointers the other spring
    // reads: rolling off and inelastic rolling at k_r = 0 differ while sliding is on.
    let off = kicked(&m, rolling_off, None);
    let zero = kicked(&no_roll, base, None);
    assert_ne!(
        off.bits, zero.bits,
        "inelastic rolling at k_r = 0 with sliding on"
    );
    let off = kicked(&m, sliding_off, None);
    let zero = kicked(&no_slide, base, None);
    assert_ne!(
        off.bits, zero.bits,
        "inelastic sliding at k_s = 0 with rolling on"
    );
    // Rolling alone stores the pointers and torque slots; nothing but JKR stores none.
    let s = block32(&m);
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let rolling_only = Effects {
        rolling: Spring::Elastic,
        ..Effects::none()
    };
    let sim = Simulation::new(m.clone(), rolling_only, dt, &s).unwrap();
    let l = sim.state_lengths();
    assert!(l.pair_pointers == l.pair_candidates && l.pair_candidates > 0);
    assert_eq!(l.far_torque, l.far_pairs);
    let bare = Simulation::new(m.clone(), Effects::none(), dt, &s).unwrap();
    assert_eq!(bare.state_sizes(), [0, 0, 0]);
    let l = bare.state_lengths();
    assert_eq!(
        (
            l.pair_pointers,
            l.pair_twist,
            l.pair_stored,
            l.pair_damp_force,
            l.pair_kappa
        ),
        (0, 0, 0, 0, 0)
    );
}

/// The shipped cluster-ledger scene closes its ledger to < 2.5e-3 at the default Δt, and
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
    // Measured 7.45e-4 and 1.84e-4 (order 2.02); bounds 2.5e-3 and an order in (1.8, 2.3).
    assert!(e1 < 2.5e-3, "ledger error at the default Δt: {e1:e}");
    let order = (e1 / e2).log2();
    assert!(
        order > 1.8 && order < 2.3,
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
    let teams = dustcal::engine::team::runs();
    let two = run_with_threads(2, &scene, &dir.join("two"));
    // On two threads most steps run as one team (the rest, after a rebuild, as rayon
    // passes): the comparison covers both paths.
    assert!(
        dustcal::engine::team::runs() > teams + 100,
        "the 2-thread run took the team path in {} of 300 steps",
        dustcal::engine::team::runs() - teams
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
    // Match grains by their unique initial positions. Measured after 3000 steps: at most
    // 8.0e-15 r apart, spins 1.6e-10 relative (the stiff torques amplify the round-off);
    // bounds 4e-14 r and 5e-10.
    for (k, x0) in s.positions.iter().enumerate() {
        let kb = sorted.positions.iter().position(|y| y == x0).unwrap();
        let d = (a.pos[k] - b.pos[kb]).norm();
        assert!(
            d < 4e-14 * m.radius,
            "grain {k}: trajectories differ by {d:e} cm"
        );
        let dw = (a.omega[k] - b.omega[kb]).norm() / a.omega[k].norm().max(1.0);
        assert!(dw <= 5e-10, "grain {k}: spins differ by {dw:e} (relative)");
    }
    assert_eq!(a.contacts(), b.contacts());
}

/// A pair's j side is added by the kernel when grain j lies in grain i's work chunk
/// (near) and by the gather otherwise (far). Renumbering the grains moves pairs between
/// the two paths; the forces must agree to round-off, grain by grain (1e-9 F_c: swapping
/// i and j reorders the arithmetic of δ = 2r − d, a difference of nearly equal numbers,
/// whose round-off the stiff JKR force amplifies; measured at most 5.3e-10 F_c and
/// 4.7e-10 F_c r after the 400 kicked steps; a lost or doubled j side would be ~F_c), and
/// so must the trajectories (measured 9.7e-15 r apart; bound 5e-14 r). (block32 fits one
/// chunk, so only a larger cake exercises both paths.)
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
        assert!(d < 5e-14 * r, "grain {k}: trajectories differ by {d:e} cm");
    }
    assert_eq!(a.contacts(), b.contacts());
}
