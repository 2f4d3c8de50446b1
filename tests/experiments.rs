//! Tensile, shear and compression experiments on small samples (release: a few seconds).

mod common;

use std::path::PathBuf;

use dustcal::engine::effects::Effects;
use dustcal::engine::walls::Wall;
use dustcal::engine::{Simulation, time_step};
use dustcal::material::Material;
use dustcal::output::Summary;
use dustcal::sample::Sample;
use dustcal::scene::Scene;
use nalgebra::Vector3;

fn out_dir(name: &str) -> PathBuf {
    common::tmp("exp", name)
}

fn run(text: &str, name: &str) -> Summary {
    let scene = Scene::parse(text, std::path::Path::new(name)).expect("valid scene");
    dustcal::run::run_scene(&scene, &out_dir(name), true).expect("run")
}

const LATTICE_TENSILE: &str = r#"
[scene]
name = "lattice-tensile"
seed = 3
[effects]
rolling = "off"
sliding = "off"
twisting = "off"
damping = "viscoelastic"
[effects.glue]
kappa_max = 2.0
wall_multiplier = 3.0
[sample]
method = "lattice"
size_um = [5.0, 13.0, 5.0]
[experiment]
kind = "tensile"
pull_speed_cm_s = 1.0
pull_distance_um = 0.02
window_steps = 10
peak_smoothing_um = 0.0
side_walls = false
push = { distance_radii = 0.002, speed_cm_s = 1.0, hold_steps = 2000 }
"#;

/// A full fcc slab (13 close-packed layers along y), JKR only: a rupture must cut the n
/// bonds between two layers, so T = Σ F_c |n_y| / A over the bonds crossing a plane
/// between the two middle layers (the weakest, unglued planes; all of them are alike).
#[test]
fn lattice_slab_strength_counts_the_broken_bonds() {
    let scene = Scene::parse(LATTICE_TENSILE, std::path::Path::new("lattice")).unwrap();
    let m = Material::new(scene.material.clone()).unwrap();
    let sample = scene
        .sample
        .as_ref()
        .unwrap()
        .build(&m, scene.scene.seed, None)
        .unwrap();
    let mut layers: Vec<f64> = sample.positions.iter().map(|p| p.y).collect();
    layers.sort_by(f64::total_cmp);
    layers.dedup_by(|a, b| (*a - *b).abs() < 0.1 * m.radius);
    let k = layers.len() / 2;
    let plane = 0.5 * (layers[k - 1] + layers[k]);
    let (mut bonds, mut projection) = (0usize, 0.0);
    for c in &sample.contacts {
        let (a, b) = (
            sample.positions[c.i as usize],
            sample.positions[c.j as usize],
        );
        if (a.y - plane) * (b.y - plane) < 0.0 {
            bonds += 1;
            projection += ((a - b).y / (a - b).norm()).abs();
        }
    }
    let s = dustcal::run::run_scene(&scene, &out_dir("lattice-tensile"), true).unwrap();
    let area = s.get_f64("base_area_um2").unwrap() * 1e-8; // cm²
    let expected = projection * m.pair.f_c / area * 0.1; // Pa
    let t = s.get_f64("tensile_strength_Pa").unwrap();
    assert!(
        bonds >= 20,
        "a close-packed plane of the slab has many bonds: {bonds}"
    );
    assert_eq!(
        s.0["rupture_at_plate"], false,
        "the glue keeps the crack off the plates: {s:?}"
    );
    assert!(
        s.get_f64("contacts_broken").unwrap() >= bonds as f64,
        "at least one plane of bonds broke"
    );
    // Margin: the bonds of a plane do not all peak in the same step, edge grains (±20 %).
    eprintln!("lattice slab: T = {t} Pa, bond count {bonds}, Σ F_c n_y / A = {expected} Pa");
    assert!(
        (t / expected - 1.0).abs() < 0.2,
        "T = {t} Pa, n F_c |n_y| / A = {expected} Pa ({bonds} bonds)"
    );
}

/// The force a wall records is minus the sum of the forces its grains feel (no pair
/// contacts, no damping, no gravity), with the sliding springs loaded by a tangential move.
#[test]
fn wall_force_is_the_sum_of_the_grain_forces() {
    let m = Material::silicate();
    let r = m.radius;
    let pos: Vec<Vector3<f64>> = (0..6)
        .map(|k| {
            Vector3::new(
                3.0 * r * k as f64,
                r * (1.0 - 0.002 * k as f64) - 1e-8,
                0.2 * r * k as f64,
            )
        })
        .collect();
    let sample = Sample::at_rest(m.params.clone(), pos, Default::default());
    let mut effects = Effects::none();
    effects.sliding = dustcal::engine::effects::Spring::Inelastic;
    effects.rolling = dustcal::engine::effects::Spring::Elastic;
    let dt = time_step(&m, 0.025).unwrap();
    let mut sim = Simulation::new(m, effects, dt, &sample).unwrap();
    let mut w = Wall::new("floor", Vector3::zeros(), Vector3::y()).unwrap();
    w.velocity = Vector3::new(2.0, 0.0, 0.5);
    sim.set_walls(vec![w]).unwrap();
    assert_eq!(sim.wall_contacts(), 6);
    for _ in 0..400 {
        sim.step().unwrap();
        let sum = sim.force.iter().fold(Vector3::zeros(), |a, f| a + f);
        let wf = sim.walls[0].force;
        let scale = wf.norm().max(1e-30);
        assert!(
            (sum + wf).norm() <= 1e-10 * scale,
            "Σ grain forces {sum:?} vs wall record {wf:?}"
        );
        assert!((sum - sim.walls[0].force_on_grains).norm() <= 1e-10 * scale);
    }
    assert!(
        sim.walls[0].force.x.abs() > 0.0,
        "the sliding springs carry a tangential force"
    );
}

const SHEAR_SLAB: &str = r#"
[scene]
name = "lattice-shear"
seed = 5
[sample]
method = "lattice"
size_um = [5.0, 6.0, 5.0]
[experiment]
kind = "shear"
window_steps = 20
push = { distance_radii = 0.002, speed_cm_s = 1.0, hold_steps = 1000 }
"#;

/// A shear run whose plate does not move measures no traction.
#[test]
fn shear_at_zero_speed_gives_zero_traction() {
    let still = run(
        &format!("{SHEAR_SLAB}shear_speed_cm_s = 0.0\nsteps = 3000\n"),
        "shear-still",
    );
    let moving = run(
        &format!(
            "{SHEAR_SLAB}shear_speed_cm_s = 10.0\nshear_distance_um = 0.01\nshear_ramp_um = 0.0\n"
        ),
        "shear-moving",
    );
    let t0 = still.get_f64("max_abs_traction_Pa").unwrap();
    let t1 = moving.get_f64("shear_strength_Pa").unwrap();
    assert!(t1 > 10.0, "a moving plate shears the slab: {t1} Pa");
    assert!(
        t0 <= 1e-6 * t1,
        "zero speed: |τ| = {t0} Pa vs {t1} Pa when moving"
    );
}

/// Σ(φ) of a small RBD cake: rises with φ and the summary map has the grid keys.
#[test]
fn compression_curve_rises() {
    let s = run(
        r#"
[scene]
name = "rbd-compression"
seed = 2
[sample]
method = "rbd"
footprint_x_um = 6.0
footprint_z_um = 6.0
height_um = 8.0
[experiment]
kind = "compression"
wall_speed_cm_s = 50.0
phi_stop = 0.3
phi_grid = [0.2, 0.3]
"#,
        "rbd-compression",
    );
    let at = s.0["compressive_strength_Pa_at"].as_object().unwrap();
    let (a, b) = (at["0.2"].as_f64().unwrap(), at["0.3"].as_f64().unwrap());
    assert!(b > a && b > 0.0, "Σ(0.2) = {a}, Σ(0.3) = {b}");
}

/// The shipped quick scenes against the paper's fits, within a factor 1.5
/// (≈ 9 minutes in release on 2 cores):
/// `cargo test --release -p dustcal --test experiments -- --ignored`.
#[test]
#[ignore]
fn quick_scenes_match_the_paper() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let scene = |name: &str| Scene::read(&dir.join(format!("{name}.toml"))).unwrap();
    let within = |got: f64, want: f64, what: &str| {
        assert!(
            got / want < 1.5 && want / got < 1.5,
            "{what}: {got} Pa against the paper's {want} Pa"
        );
    };
    let t = dustcal::run::run_scene(&scene("tensile-quick"), &out_dir("tq"), true).unwrap();
    let phi = t.get_f64("filling_factor").unwrap();
    within(
        t.get_f64("tensile_strength_Pa").unwrap(),
        11.2e3 * phi.powf(1.88),
        "T_BAM",
    ); // [P] Eq. 3
    assert_eq!(t.0["rupture_at_plate"], false);
    let s = dustcal::run::run_scene(&scene("shear-quick"), &out_dir("sq"), true).unwrap();
    let phi = s.get_f64("filling_factor").unwrap();
    within(
        s.get_f64("shear_strength_Pa").unwrap(),
        21.7e3 * phi.powf(2.65),
        "S",
    ); // [P] Eq. 5
    let c = dustcal::run::run_scene(&scene("compression-quick"), &out_dir("cq"), true).unwrap();
    let at = c.0["compressive_strength_Pa_at"].as_object().unwrap();
    for phi in ["0.2", "0.3"] {
        let p: f64 = phi.parse().unwrap();
        within(
            at[phi].as_f64().unwrap(),
            dustcal::experiment::compression::sigma_sph_pa(p),
            "Σ",
        );
    }
}

/// Every shipped scene parses and validates (unknown keys are errors, so a renamed key in
/// a scene file fails here rather than in a user's hands), and the quick tensile and
/// shear scenes ramp their plates over 0.3 µm as documented.
#[test]
fn shipped_scenes_parse_and_validate() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_some_and(|x| x == "toml") {
            Scene::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 13, "the shipped scenes are there: {n}");
    let text = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap();
    assert!(text("tensile-quick.toml").contains("pull_ramp_um = 0.3"));
    assert!(text("shear-quick.toml").contains("shear_ramp_um = 0.3"));
}

/// the lattice slab snaps within 0.01 µm, so without the wait the pull ends 0.5 µm
/// after the rupture; with it, not before stop_after_um + 0.5 µm.
#[test]
fn early_stop_waits_for_stop_after_um() {
    let base = LATTICE_TENSILE
        .replace("pull_speed_cm_s = 1.0", "pull_speed_cm_s = 20.0")
        .replace("pull_distance_um = 0.02", "pull_distance_um = 2.5")
        .replace(
            "window_steps = 10",
            "window_steps = 200\nstop_below_fraction = 0.3",
        );
    let pulled = |after: f64, name: &str| {
        let s = run(
            &base.replace(
                "window_steps = 200",
                &format!("window_steps = 200\nstop_after_um = {after}"),
            ),
            name,
        );
        assert_eq!(
            s.0["stopped_early"], true,
            "{name}: the slab broke, the pull stops"
        );
        s.get_f64("pull_distance_um").unwrap()
    };
    let at_once = pulled(0.0, "stop-after-0");
    let waited = pulled(1.2, "stop-after-1.2");
    assert!(
        at_once < 0.8,
        "no wait: stopped at {at_once} µm (rupture + 0.5 µm)"
    );
    assert!(waited >= 1.7, "stop_after_um = 1.2: stopped at {waited} µm");
}

/// [P] §4.2 attaches lattices "without compacting"; a deep push does compact them
/// (docs/experiments.md, "How the push sets the lattice strength"): in a dense lattice
/// (n_c ≈ 8) a push of 0.001 r per wall breaks no bond, a push of 0.1 r per wall breaks
/// a large share of them before the contact reset.
#[test]
fn a_deep_push_breaks_bonds_of_a_dense_lattice() {
    let scene = |push: f64, name: &str| {
        format!(
            r#"
[scene]
name = "{name}"
seed = 1
[effects.glue]
kappa_max = 2.0
[sample]
method = "lattice"
size_um = [8.0, 8.0, 8.0]
target_phi = 0.55
largest_fragment = true
[experiment]
kind = "tensile"
pull_speed_cm_s = 10.0
pull_distance_um = 0.005
window_steps = 10
push = {{ distance_radii = {push}, speed_cm_s = 1.0 }}
"#
        )
    };
    let lost = |s: &Summary| {
        1.0 - s.get_f64("coordination_number_before_reset").unwrap()
            / s.get_f64("coordination_number").unwrap()
    };
    let touch = run(&scene(0.001, "push-touch"), "push-touch");
    let deep = run(&scene(0.1, "push-deep"), "push-deep");
    let nc = touch.get_f64("coordination_number").unwrap();
    eprintln!(
        "n_c {nc}: bonds lost in the push {:.4} (0.001 r), {:.4} (0.1 r)",
        lost(&touch),
        lost(&deep)
    );
    assert!(
        nc > 6.5,
        "a dense lattice (surface grains included): n_c = {nc}"
    );
    assert!(
        touch.get_f64("wall_contacts_after_push").unwrap() > 0.0,
        "0.001 r reaches the plates: {touch:?}"
    );
    assert!(
        lost(&touch).abs() < 0.005,
        "0.001 r breaks no bond: n_c lost {:.3}",
        lost(&touch)
    );
    assert!(
        lost(&deep) > 0.1,
        "0.1 r compacts the lattice: n_c lost only {:.3}",
        lost(&deep)
    );
}

/// A precompaction whose target the box cannot reach before it is 4 r thin stops with an
/// error naming the key, instead of going on with a cake short of its target φ (the 12-grain
/// cake reaches φ_box = 0.35 at a height of 4 r); a
/// reachable target is reached (φ_box within one check interval of it).
#[test]
fn precompaction_reaches_its_target_or_names_it() {
    let text = |target: f64| {
        format!(
            r#"
[scene]
name = "precompact-target"
seed = 3
[sample]
method = "rbd"
footprint_x_um = 8.0
footprint_z_um = 8.0
height_um = 8.0
[experiment]
kind = "tensile"
pull_speed_cm_s = 20.0
pull_distance_um = 0.02
pull_ramp_um = 0.0
push = {{ distance_radii = 0.01, speed_cm_s = 2.0 }}
precompact = {{ target_phi = {target}, wall_speed_cm_s = 100.0 }}
"#
        )
    };
    let scene = Scene::parse(&text(0.4), std::path::Path::new("unreachable")).unwrap();
    let err = dustcal::run::run_scene(&scene, &out_dir("precompact-unreachable"), true)
        .expect_err("φ_box = 0.4 is beyond this cake squeezed to a height of 4 r (0.35)");
    let msg = err.to_string();
    assert!(
        msg.contains("experiment.precompact.target_phi") && msg.contains("thinner than 4 r"),
        "{msg}"
    );
    let s = run(&text(0.2), "precompact-reachable");
    let start = s.get_f64("precompact_phi_box_start").unwrap();
    let reached = s.get_f64("precompact_phi_box_reached").unwrap();
    assert!(start < 0.15, "the cake starts at φ_box = {start}");
    assert!((0.2..0.21).contains(&reached), "φ_box reached {reached}");
}
