//! The `bench` experiment on a small cake, and the Verlet skin as a pure speed
//! knob: the skin changes which pairs are candidates, never the results.

use std::path::{Path, PathBuf};

use dustcal::engine::effects::Effects;
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::generate::GeneratorSpec;
use dustcal::material::Material;
use dustcal::sample::Sample;
use dustcal::scene::Scene;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-bench-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const TINY_BENCH: &str = r#"
[scene]
name = "bench-tiny"
seed = 7
[sample]
method = "bam"
migration = "center"
particles = 2000
m1 = 1.0
m2 = 0.85
[experiment]
kind = "bench"
warmup_steps = 10
steps = 50
threads = 1
"#;

#[test]
fn bench_scene_reports_positive_speeds_and_consistent_counts() {
    let scene = Scene::parse(TINY_BENCH, Path::new("bench-tiny")).expect("valid scene");
    let s = dustcal::run::run_scene(&scene, &out_dir("tiny"), true).expect("run");
    let get = |k: &str| {
        s.get_f64(k)
            .unwrap_or_else(|| panic!("summary lacks `{k}`: {:?}", s.0))
    };
    let mut keys = vec![
        "grain_steps_per_second",
        "contact_steps_per_second",
        "bytes_per_grain",
        "threads",
        "particles",
        "contacts",
        "coordination_number",
        "ms_per_step",
        "candidates_per_contact",
    ];
    if cfg!(target_os = "linux") {
        keys.extend([
            "peak_rss_bytes",
            "peak_rss_build_bytes",
            "rss_after_build_bytes",
            "rss_after_steps_bytes",
        ]);
    }
    for k in keys {
        let v = get(k);
        assert!(v.is_finite() && v > 0.0, "{k} = {v}");
    }
    assert!(s.0.contains_key("neighbour_rebuilds"));
    assert_eq!(get("particles"), 2000.0);
    assert_eq!(get("threads"), 1.0);
    assert_eq!(get("timed_steps"), 50.0);
    assert_eq!(get("steps"), 60.0, "warm-up + timed steps");
    // BAM with m1 = 1, m2 = 0.85: n_c = 2(1 + m1 + m1 m2) = 5.7 up to the first grains.
    let nc = get("coordination_number");
    assert!((nc - 5.7).abs() < 0.05, "n_c = {nc}");
    // The two speeds count the same timed steps: their ratio is contacts per grain.
    let ratio = get("contact_steps_per_second") / get("grain_steps_per_second");
    let want = get("contacts") / get("particles");
    assert!((ratio / want - 1.0).abs() < 1e-12, "{ratio} vs {want}");
    // ms per step and grain-steps/s describe the same timing.
    let gs = get("particles") / (1e-3 * get("ms_per_step"));
    assert!((gs / get("grain_steps_per_second") - 1.0).abs() < 1e-9);
    // ns per grain-step is the inverse of grain-steps/s.
    assert!((get("ns_per_grain_step") * 1e-9 * get("grain_steps_per_second") - 1.0).abs() < 1e-9);
    // The cake at rest stays together: no contact made or broken, every state finite.
    // BAM places its grains touching (d = 2r), so they settle into the JKR equilibrium
    // overlap and move a little: the fastest grain after 60 steps, measured 8.9 mm/s;
    // bound 3 cm/s.
    assert_eq!(s.0["state_finite"], serde_json::Value::Bool(true));
    assert_eq!((get("contacts_made"), get("contacts_broken")), (0.0, 0.0));
    let v_max = get("max_speed_m_s");
    assert!(v_max.is_finite() && v_max < 0.03, "max speed {v_max} m/s");
    // Peak RSS is at least the RSS after the build.
    if cfg!(target_os = "linux") {
        assert!(get("peak_rss_bytes") >= get("peak_rss_build_bytes"));
        assert!(get("peak_rss_build_bytes") >= get("rss_after_build_bytes"));
        assert!(get("peak_rss_bytes") >= get("rss_after_steps_bytes"));
        let bpg = get("peak_rss_bytes") / get("particles");
        assert!((get("bytes_per_grain") / bpg - 1.0).abs() < 1e-12);
    }
}

#[test]
fn bench_scene_rejects_bad_parameters_by_name() {
    for (bad, field) in [
        ("steps = 0", "experiment.steps"),
        ("steps = 5\nthreads = 0", "experiment.threads"),
        (
            "steps = 5\ninitial_speed_cm_s = -1.0",
            "experiment.initial_speed_cm_s",
        ),
    ] {
        let text = TINY_BENCH.replace("warmup_steps = 10\nsteps = 50\nthreads = 1", bad);
        let e = Scene::parse(&text, Path::new("bad")).expect_err(bad);
        assert!(e.to_string().contains(field), "{bad}: {e}");
    }
    let no_sample = "[scene]\nname = \"x\"\n[experiment]\nkind = \"bench\"\nsteps = 5\n";
    let e = Scene::parse(no_sample, Path::new("x")).expect_err("no sample");
    assert!(e.to_string().contains("sample"), "{e}");
}

fn cake(n: usize) -> Sample {
    // BAM, center migration, m1 = 1, m2 = 0.85: n_c ≈ 5.7.
    let spec: GeneratorSpec = toml::from_str(&format!(
        "method = \"bam\"\nmigration = \"center\"\nparticles = {n}\nm1 = 1.0\nm2 = 0.85\n"
    ))
    .expect("valid generator spec");
    let m = Material::silicate();
    spec.build(&m, 3, None)
        .expect("BAM builds")
        .sorted_spatially(m.radius)
}

/// A cake with random grain velocities of 20 cm/s (zero net momentum) after `steps`
/// steps with the Verlet skin `skin_radii` r, all effects on.
fn moving_run(sample: &Sample, skin_radii: f64, steps: usize) -> Simulation {
    let m = Material::silicate();
    let dt = DEFAULT_DT_FRACTION * m.sliding_period;
    let mut sim = Simulation::new(m.clone(), Effects::default(), dt, sample).unwrap();
    sim.set_skin(skin_radii * m.radius).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut vel: Vec<Vector3<f64>> = (0..sim.len())
        .map(|_| {
            Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize()
                * 20.0
        })
        .collect();
    let mean = vel.iter().sum::<Vector3<f64>>() / vel.len() as f64;
    vel.iter_mut().for_each(|v| *v -= mean);
    sim.set_velocities(vel);
    for _ in 0..steps {
        sim.step().unwrap();
    }
    sim
}

fn bits(v: &[Vector3<f64>]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|x| [x.x.to_bits(), x.y.to_bits(), x.z.to_bits()])
        .collect()
}

/// The kernel decides make and break exactly for every candidate, and a grain gathers
/// its contacts in (i, j) order, where a non-contact candidate adds an exact zero: a
/// smaller skin (more rebuilds, fewer candidates) must give the same bits as a larger
/// one, as long as no pair can come into contact unseen (rebuild at half the skin).
#[test]
fn the_verlet_skin_does_not_change_a_single_bit() {
    let sample = cake(1500);
    let steps = 1000;
    let small = moving_run(&sample, 0.02, steps);
    let large = moving_run(&sample, 0.4, steps);
    // The test means something only if the lists differed: the small skin rebuilt during
    // the run and had fewer candidates.
    assert!(
        small.rebuilds >= large.rebuilds + 2,
        "rebuilds {} vs {}",
        small.rebuilds,
        large.rebuilds
    );
    assert!(small.candidates() < large.candidates());
    // Contacts were made and broken on the way (the cake moved).
    assert!(
        small.ledger.contacts_broken > 0 && small.ledger.contacts_made > 0,
        "made {}, broken {}",
        small.ledger.contacts_made,
        small.ledger.contacts_broken
    );
    assert_eq!(small.contacts(), large.contacts());
    assert_eq!(small.contact_counts(), large.contact_counts());
    assert!(bits(&small.pos) == bits(&large.pos), "positions differ");
    assert!(bits(&small.vel) == bits(&large.vel), "velocities differ");
    assert!(bits(&small.omega) == bits(&large.omega), "spins differ");
    assert!(bits(&small.force) == bits(&large.force), "forces differ");
    assert!(bits(&small.torque) == bits(&large.torque), "torques differ");
}

/// The bench's own thread pool keeps the engine's determinism: the final state written
/// after a run on 1 and on 2 threads is the same file, byte for byte.
#[test]
fn bench_on_one_and_two_threads_ends_in_the_same_bytes() {
    let mut files = Vec::new();
    for threads in [1, 2] {
        let text = TINY_BENCH.replace(
            "threads = 1",
            &format!("threads = {threads}\ninitial_speed_cm_s = 20.0"),
        ) + "[output]\nwrite_sample = true\n";
        let scene = Scene::parse(&text, Path::new("bench-threads")).expect("valid scene");
        let out = out_dir(&format!("threads{threads}"));
        let s = dustcal::run::run_scene(&scene, &out, true).expect("run");
        assert_eq!(s.get_f64("threads"), Some(threads as f64));
        files.push(std::fs::read(out.join("sample.dcs")).expect("sample written"));
    }
    assert!(files[0] == files[1], "1 and 2 threads differ");
}

/// A short tensile test on a small BAM cake, with or without the phase clock.
fn timed_tensile(phase_times: bool) -> String {
    format!(
        r#"
[scene]
name = "bench-tensile-tiny"
seed = 2
[sample]
method = "bam"
migration = "center"
particles = 3000
m1 = 0.5
m2 = 0.0
slice_um = [8.0, 8.0, 8.0]
[effects.glue]
kappa_max = 2.0
[experiment]
kind = "tensile"
pull_speed_cm_s = 10.0
pull_ramp_um = 0.05
pull_distance_um = 0.1
push = {{ distance_radii = 0.01, speed_cm_s = 1.0 }}
[output]
series_every = 200
phase_times = {phase_times}
"#
    )
}

/// The phase clock reads the time and nothing else: a tensile run gives the same bits
/// with it on and off, and with it on every phase key is there, the shares sum to one
/// and the timed steps are the experiment's.
#[test]
fn the_phase_clock_changes_no_bit_and_its_shares_sum_to_one() {
    let run = |timed: bool, threads: usize, tag: &str| {
        let scene = Scene::parse(&timed_tensile(timed), Path::new(tag)).unwrap();
        dustcal::engine::parallel::pool_of(threads, "test")
            .unwrap()
            .install(|| dustcal::run::run_scene(&scene, &out_dir(tag), true).unwrap())
    };
    let on = run(true, 1, "timed-on");
    let on2 = run(true, 2, "timed-on-2");
    let off = run(false, 1, "timed-off");
    let timing = |k: &str| {
        k.starts_with("phase_")
            || k.ends_with("_per_step")
            || k.contains("seconds")
            || k.ends_with("per_second")
            || k == "build_fingerprint"
    };
    let mut compared = 0;
    for (k, v) in &off.0 {
        if timing(k) || k == "threads" {
            continue;
        }
        assert_eq!(
            on.0.get(k),
            Some(v),
            "`{k}` differs with the phase clock on"
        );
        assert_eq!(
            on2.0.get(k),
            Some(v),
            "`{k}` differs on 2 threads, clock on"
        );
        compared += 1;
    }
    assert!(compared > 20, "only {compared} keys compared");
    assert!(!off.0.keys().any(|k| k.starts_with("phase_")));
    let names = [
        "predictor",
        "neighbor_rebuild",
        "pair_kernel",
        "wall_kernel",
        "gather_corrector",
        "team_step",
        "step_rest",
        "experiment",
    ];
    let get = |k: &str| {
        on.get_f64(k)
            .unwrap_or_else(|| panic!("summary lacks `{k}`"))
    };
    let shares: f64 = names.iter().map(|n| get(&format!("phase_{n}_share"))).sum();
    assert!((shares - 1.0).abs() < 1e-9, "shares sum to {shares}");
    let seconds: f64 = names.iter().map(|n| get(&format!("phase_{n}_s"))).sum();
    assert!((seconds - get("phase_timed_s")).abs() < 1e-9 * seconds.max(1.0));
    // One thread: the pass-by-pass step, no team; the pair kernel does most of the work.
    // Two threads: most steps run as one team.
    assert_eq!(get("phase_team_step_s"), 0.0);
    assert!(on2.get_f64("phase_team_step_s").unwrap() > 0.0);
    assert!(get("phase_pair_kernel_share") > get("phase_predictor_share"));
    // The push, the contact reset's relaxation and the pull: every step of the experiment.
    assert_eq!(get("phase_timed_steps"), get("steps"));
    assert!(get("phase_grain_steps_per_second") > 0.0);
    assert!(get("rebuilds_per_step") >= 0.0 && get("contacts_made_per_step") >= 0.0);
}

/// `dustcal run --set PATH=VALUE` overrides a key of the scene file before it is
/// validated; a malformed override is refused naming `--set` and the fix.
#[test]
fn set_overrides_a_scene_key_and_refuses_a_malformed_one() {
    let dir = out_dir("set");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scene.toml");
    std::fs::write(&path, timed_tensile(false)).unwrap();
    let s = Scene::read_with(
        &path,
        &[
            "experiment.pull_speed_cm_s=3.0".into(),
            "sample.slice_um = [9.0, 8.0, 9.0]".into(),
        ],
    )
    .unwrap();
    let plain = Scene::read(&path).unwrap();
    assert_ne!(s, plain);
    let text = toml::to_string(&s).unwrap();
    assert!(text.contains("pull_speed_cm_s = 3.0"), "{text}");
    assert!(text.contains("slice_um = [9.0, 8.0, 9.0]"), "{text}");
    for (bad, says) in [
        ("experiment.pull_speed_cm_s", "PATH=VALUE"),
        ("experiment.pull_speed_cm_s=fast", "quote strings"),
        ("experiment.pull_speed_cm_s=-1.0", "pull_speed_cm_s"),
    ] {
        let e = Scene::read_with(&path, &[bad.into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains(says), "{bad}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
