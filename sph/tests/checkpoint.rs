//! SPH checkpoints (docs/checkpoints.md, "SPH runs"), in process: a saved simulation state
//! steps on bit for bit; every scene kind stopped at given steps (as an interrupt would)
//! and resumed gives the series and summary of an uninterrupted run, bit for bit; bad
//! checkpoints are refused with messages that say what is wrong and what to do. The
//! binary (SIGKILL, Ctrl-C, the directory lock) is tested in `tests/sph_checkpoint.rs` of
//! the root crate. ≈ 10 s in release on 2 cores.

use std::path::{Path, PathBuf};

use dustcal_persist::container::{self, Meta};
use dustcal_sph::SphError;
use dustcal_sph::checkpoint::{
    self, Checkpointer, FILE_NAME, KIND, Policy, SimState, restore, scene_identity, state_of,
};
use dustcal_sph::kernel::KernelKind;
use dustcal_sph::material::{
    KMode, Material, ShearModel, SironoParams, StrengthModel, StrengthSource,
};
use dustcal_sph::neighbors::Periodic;
use dustcal_sph::runners::{RunResult, lattice, run, run_with};
use dustcal_sph::scene_file::Scene;
use dustcal_sph::sim::{Effects, Numerics, Particles, Sim, Wall};
use nalgebra::Vector3;
use serde_json::Value;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-sph-ckpt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn never() -> bool {
    false
}

// ---------------------------------------------------------------------------------------
// (1) A simulation state saved and loaded steps on bit for bit.
// ---------------------------------------------------------------------------------------

/// A 2D layer, periodic along x with a shrinking period (Lees–Edwards image velocities),
/// between a no-slip floor sliding along x and a mirror piston moving down fast enough
/// to compact the Sirono material (its history moves): every part of the state is in use.
fn layer() -> Sim<2> {
    let dx = 1e-4;
    let (w, h) = (1.2e-3, 1.0e-3);
    let mat = Material::Sirono {
        par: SironoParams {
            rho_s: 2000.0,
            k0_pa: 4500.0,
            phi_ref: 0.15,
            gamma_k: 4.0,
            k_floor_pa: 2000.0,
            k_mode: KMode::Continuous,
        },
        strengths: Box::new(StrengthModel {
            source: StrengthSource::Published,
            model: ShearModel::B,
            sigma_cap_pa: 1e7,
        }),
    };
    let rho = 0.2 * 2000.0;
    let mut p = Particles::default();
    for x in lattice(2, [0.0; 3], [w, h, 0.0], dx, |_| true) {
        p.push(
            x,
            Vector3::zeros(),
            rho * dx * dx,
            rho,
            1.3 * dx,
            mat.fresh(rho),
        );
    }
    p.n_free = p.len();
    let per = Periodic {
        on: [true, false, false],
        lo: [0.0; 3],
        len: [w, 0.0, 0.0],
        rate: [-0.02, 0.0, 0.0],
    };
    let walls = vec![
        Wall::no_slip(1, 0.0, 1.0, Vector3::new(0.05, 0.0, 0.0)),
        Wall::mirror(1, h, -1.0, -0.5),
    ];
    let num = Numerics {
        kernel: KernelKind::WendlandC2,
        ..Numerics::default()
    };
    let fx = Effects {
        artificial_stress: 0.3,
        as_n: 4,
        as_dp: dx,
        ..Effects::default()
    };
    Sim::<2>::new(p, walls, mat, per, num, fx)
}

fn encoded(sim: &Sim<2>) -> Vec<u8> {
    container::encode(&state_of(sim)).unwrap()
}

#[test]
fn simulation_state_round_trip_steps_bit_for_bit() {
    let mut sim = layer();
    let hist0 = sim.p.hist.clone();
    for _ in 0..60 {
        sim.step().unwrap();
    }
    let dir = tmp("round-trip");
    let path = dir.join(FILE_NAME);
    let meta = Meta {
        kind: KIND.into(),
        software: "test".into(),
        build: "b".into(),
        step: sim.steps,
        time_s: sim.t,
        wall_seconds: 0.0,
        scene: Value::Null,
    };
    let bytes =
        container::write_file(&path, checkpoint::FORMAT_VERSION, &meta, &state_of(&sim)).unwrap();
    assert_eq!(bytes, std::fs::metadata(&path).unwrap().len());
    let (h, payload) = container::read_file(&path, KIND, checkpoint::FORMAT_VERSION).unwrap();
    assert_eq!(h.meta, meta);
    let st: SimState = container::decode(&path, &payload).unwrap();
    // A fresh simulation of the same set-up takes the state and encodes to the same bytes.
    let mut back = layer();
    assert_ne!(encoded(&back), encoded(&sim));
    restore(&mut back, st, &path).unwrap();
    assert_eq!(encoded(&back), encoded(&sim));
    for _ in 0..120 {
        let a = sim.step().unwrap();
        let b = back.step().unwrap();
        assert_eq!(a.dt.to_bits(), b.dt.to_bits());
        assert_eq!(a.wall_force[1].to_bits(), b.wall_force[1].to_bits());
    }
    assert_eq!(
        encoded(&back),
        encoded(&sim),
        "positions, velocities, stresses, histories, walls, box and time are identical"
    );
    // The run did what the set-up is for: the material compacted, the box shrank.
    assert!(sim.p.hist.iter().zip(&hist0).any(|(a, b)| a != b));
    assert!(sim.per.len[0] < 1.2e-3 && sim.walls[1].pos < 1.0e-3);
    assert!(sim.wall_work != 0.0);
    // A state of another shape is refused, not loaded.
    let mut small = layer();
    small.p.x.pop();
    let st: SimState = container::decode(&path, &payload).unwrap();
    let e = restore(&mut small, st, &path).unwrap_err().to_string();
    assert!(e.contains("(particles, free particles, walls)"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------
// (2) Every scene kind stopped at given steps and resumed gives the uninterrupted result.
// ---------------------------------------------------------------------------------------

const MATERIAL: &str = r#"
[material]
rho_s_kg_m3 = 2000.0
k0_Pa = 4500.0
phi_ref = 0.15
gamma_k = 4.0
k_mode = "continuous"
k0_check = "off"
"#;

fn scene(head: &str, rest: &str) -> Scene {
    Scene::parse(
        &format!("format_version = 1\n{head}\n{MATERIAL}\n{rest}"),
        "test",
    )
    .unwrap()
}

/// Steps of a run (all cases of an impact scene together).
fn total_steps(r: &RunResult) -> u64 {
    r.summary
        .iter()
        .filter(|(k, _)| k.starts_with("steps"))
        .map(|(_, v)| v.as_u64().unwrap())
        .sum()
}

fn bits(r: &RunResult) -> Vec<Vec<u64>> {
    r.series
        .rows
        .iter()
        .map(|row| row.iter().map(|x| x.to_bits()).collect())
        .collect()
}

/// Same series bits and summary values (the wall-clock key `wall_seconds` excepted).
fn assert_same(a: &RunResult, b: &RunResult, what: &str) {
    assert_eq!(a.series.header, b.series.header, "{what}: series header");
    assert_eq!(
        a.series.rows.len(),
        b.series.rows.len(),
        "{what}: series rows"
    );
    assert!(bits(a) == bits(b), "{what}: series values differ");
    let keys = |r: &RunResult| {
        r.summary
            .keys()
            .filter(|k| *k != "wall_seconds")
            .cloned()
            .collect::<Vec<_>>()
    };
    assert_eq!(keys(a), keys(b), "{what}: summary keys");
    for k in keys(a) {
        assert_eq!(a.summary[&k], b.summary[&k], "{what}: summary key `{k}`");
    }
}

fn stopping(dir: &Path, sc: &Scene, stop: Option<u64>) -> Checkpointer {
    let policy = Policy {
        every_seconds: 0.0,
        every_steps: None,
        stop_after_steps: stop,
    };
    Checkpointer::new(
        dir.join(FILE_NAME),
        policy,
        scene_identity(sc).unwrap(),
        never,
    )
}

/// Runs `sc` whole, then stopped after each fraction of its steps and resumed; compares.
/// Returns the steps at which it stopped.
fn staged(sc: &Scene, name: &str, fractions: &[f64]) -> Vec<u64> {
    let whole = run(sc, None).unwrap();
    let total = total_steps(&whole);
    assert!(total > 20, "{name}: {total} steps");
    let dir = tmp(name);
    let mut stops = Vec::new();
    for (i, f) in fractions.iter().enumerate() {
        let stop = ((total as f64 * f) as u64).max(1);
        let mut ck = stopping(&dir, sc, Some(stop));
        if i > 0 {
            let h = ck.load(false).unwrap();
            assert_eq!(h.meta.step, stops[i - 1]);
        }
        match run_with(sc, None, &mut ck) {
            Err(SphError::Interrupted { step, checkpoint }) => {
                assert_eq!(step, stop, "{name}: stops at the step asked for");
                assert!(checkpoint.exists());
            }
            other => panic!("{name}: expected an interruption at {stop}, got {other:?}"),
        }
        stops.push(stop);
    }
    let mut ck = stopping(&dir, sc, None);
    ck.load(false).unwrap();
    let resumed = run_with(sc, None, &mut ck).unwrap();
    assert_same(&whole, &resumed, name);
    let _ = std::fs::remove_dir_all(&dir);
    stops
}

#[test]
fn simple_shear_and_unconfined_compression_resume_identically() {
    let shear = scene(
        r#"kind = "simple-shear"
dim = 2
shear_model = "C""#,
        r#"[numerics]
dx_m = 1.0e-4
artificial_stress = 0.3
[shear]
width_m = 1.2e-3
height_m = 1.6e-3
phi = 0.35
plate_speed_m_s = 0.01
strain_end = 0.02
plateau_from_strain = 0.01
[output]
series_every = 20"#,
    );
    staged(&shear, "shear", &[0.2, 0.55, 0.9]);
    let unconfined = scene(
        r#"kind = "unconfined-compression"
dim = 2"#,
        r#"[numerics]
dx_m = 1.0e-4
[unconfined]
width_m = 8.0e-4
height_m = 8.0e-4
phi = 0.35
platen_speed_m_s = 0.05
strain_end = 0.03
plateau_from_strain = 0.02
[output]
series_every = 7"#,
    );
    staged(&unconfined, "unconfined", &[0.33, 0.8]);
}

#[test]
fn die_compaction_and_brazilian_disk_resume_identically() {
    // Stops in the loading and in the unloading phase (the piston reverses at φ_target).
    let die = scene(
        r#"kind = "die-compaction"
dim = 2"#,
        r#"[numerics]
kernel = "wendland-c2"
dx_m = 1.0e-4
[die]
width_m = 8.0e-4
height_m = 1.2e-3
phi0 = 0.15
piston_speed_m_s = 0.2
phi_target = 0.2
unload = true
report_phi = [0.17, 0.19]
[output]
series_every = 10"#,
    );
    staged(&die, "die", &[0.3, 0.7, 0.95]);
    let disk = scene(
        r#"kind = "brazilian-disk"
dim = 2"#,
        r#"[numerics]
dx_m = 1.0e-4
artificial_stress = 0.3
jitter = 0.01
[brazilian]
diameter_m = 1.2e-3
phi = 0.35
platen_speed_m_s = 0.05
displacement_end = 0.01
[output]
series_every = 10"#,
    );
    staged(&disk, "brazilian", &[0.5]);
}

#[test]
fn wall_impact_resumes_identically_inside_each_case() {
    let sc = scene(
        r#"kind = "wall-impact"
dim = 2"#,
        r#"[numerics]
dx_m = 1.0e-4
artificial_stress = 0.3
[impact]
diameter_m = 8.0e-4
contact_times = 2.0
cases = [
  { phi = 0.35, speed_m_s = 1.0 },
  { phi = 0.2, speed_m_s = 1.0 },
]
[output]
series_every = 10"#,
    );
    let whole = run(&sc, None).unwrap();
    let first_case = whole.summary["steps_phi_0.35_v_1"].as_u64().unwrap();
    let stops = staged(&sc, "impact", &[0.25, 0.75]);
    assert!(
        stops[0] < first_case && stops[1] > first_case,
        "one stop in each case: {stops:?}, first case {first_case} steps"
    );
}

// ---------------------------------------------------------------------------------------
// (3) Refusals.
// ---------------------------------------------------------------------------------------

fn load_err(dir: &Path, sc: &Scene) -> String {
    match stopping(dir, sc, None).load(false) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected a refusal, the checkpoint loaded"),
    }
}

/// Rewrites the JSON header line of a checkpoint with `f`.
fn edit_header(path: &Path, f: impl FnOnce(&mut Value)) {
    let data = std::fs::read(path).unwrap();
    let a = data.iter().position(|&b| b == b'\n').unwrap() + 1;
    let b = a + data[a..].iter().position(|&b| b == b'\n').unwrap();
    let mut h: Value = serde_json::from_slice(&data[a..b]).unwrap();
    f(&mut h);
    let mut out = data[..a].to_vec();
    out.extend_from_slice(serde_json::to_string(&h).unwrap().as_bytes());
    out.extend_from_slice(&data[b..]);
    std::fs::write(path, out).unwrap();
}

#[test]
fn bad_checkpoints_are_refused_with_clear_messages() {
    let text = r#"kind = "simple-shear"
dim = 2"#;
    let rest = |speed: f64| {
        format!(
            "[numerics]\ndx_m = 1.0e-4\n[shear]\nwidth_m = 1.2e-3\nheight_m = 1.6e-3\nplate_speed_m_s = {speed}\nstrain_end = 0.01\nplateau_from_strain = 0.005"
        )
    };
    let sc = scene(text, &rest(0.01));
    let dir = tmp("refusals");
    let path = dir.join(FILE_NAME);
    assert!(matches!(
        run_with(&sc, None, &mut stopping(&dir, &sc, Some(50))),
        Err(SphError::Interrupted { step: 50, .. })
    ));
    let good = std::fs::read(&path).unwrap();
    // A changed scene: the message names the key.
    let e = load_err(&dir, &scene(text, &rest(0.02)));
    assert!(
        e.contains("scene changed") && e.contains("shear.plate_speed_m_s"),
        "{e}"
    );
    // Truncated, in the payload and in the magic line.
    std::fs::write(&path, &good[..good.len() - 100]).unwrap();
    let e = load_err(&dir, &sc);
    assert!(e.contains("truncated") && e.contains("--fresh"), "{e}");
    std::fs::write(&path, &good[..10]).unwrap();
    assert!(load_err(&dir, &sc).contains("not a dustcal checkpoint"));
    // A flipped payload byte.
    let mut bad = good.clone();
    let k = bad.len() - 9;
    bad[k] ^= 0x08;
    std::fs::write(&path, &bad).unwrap();
    let e = load_err(&dir, &sc);
    assert!(
        e.contains("corrupt") && e.contains(&path.display().to_string()),
        "{e}"
    );
    // Another kind (a grain run's checkpoint in an SPH directory).
    std::fs::write(&path, &good).unwrap();
    edit_header(&path, |h| h["kind"] = "grain-run".into());
    let e = load_err(&dir, &sc);
    assert!(
        e.contains("holds a `grain-run` run, not a `sph-run` run"),
        "{e}"
    );
    // Another format version.
    std::fs::write(&path, &good).unwrap();
    edit_header(&path, |h| h["format_version"] = 999.into());
    let e = load_err(&dir, &sc);
    assert!(
        e.contains("format version 999")
            && e.contains(&format!("reads version {}", checkpoint::FORMAT_VERSION)),
        "{e}"
    );
    // Another build: refused unless allowed.
    std::fs::write(&path, &good).unwrap();
    edit_header(&path, |h| h["build"] = "0123456789abcdef".into());
    let e = load_err(&dir, &sc);
    assert!(
        e.contains("another build") && e.contains("--allow-other-build"),
        "{e}"
    );
    stopping(&dir, &sc, None).load(true).unwrap();
    // The good file resumes to the end.
    std::fs::write(&path, &good).unwrap();
    let mut ck = stopping(&dir, &sc, None);
    ck.load(false).unwrap();
    let resumed = run_with(&sc, None, &mut ck).unwrap();
    assert_same(&run(&sc, None).unwrap(), &resumed, "refusals");
    let _ = std::fs::remove_dir_all(&dir);
}

/// An edited material table counts as an edited scene: the hashes of the table and of its
/// sidecar are part of the identity.
#[test]
fn the_material_table_is_part_of_the_scene_identity() {
    use dustcal_sph::material::MaterialTable;
    let dir = tmp("table");
    let table = dir.join("table.csv");
    MaterialTable::from_published_laws(&[0.15, 0.3, 0.5])
        .write_csv(&table)
        .unwrap();
    let text = format!(
        "format_version = 1\nkind = \"simple-shear\"\ndim = 2\n{MATERIAL}table = \"{}\"\n[numerics]\ndx_m = 1.0e-4\n[shear]\nwidth_m = 1.2e-3\nheight_m = 1.6e-3",
        table.display()
    );
    let sc = Scene::parse(&text, "table").unwrap();
    let a = scene_identity(&sc).unwrap();
    assert!(a["material_table_fnv1a64"].is_string());
    MaterialTable::from_published_laws(&[0.15, 0.3, 0.4, 0.5])
        .write_csv(&table)
        .unwrap();
    let b = scene_identity(&sc).unwrap();
    assert_eq!(
        dustcal_persist::container::differences(&a, &b, 5),
        vec!["material_sidecar_fnv1a64", "material_table_fnv1a64"]
    );
    // The sidecar alone (provenance: measured φ ranges decide extrapolation) counts too.
    let side = dustcal_persist::sidecar_path(&table);
    let edited = std::fs::read_to_string(&side).unwrap().replacen(
        "\"description\"",
        "\"edited\": 1, \"description\"",
        1,
    );
    std::fs::write(&side, edited).unwrap();
    let c = scene_identity(&sc).unwrap();
    assert_eq!(
        dustcal_persist::container::differences(&b, &c, 5),
        vec!["material_sidecar_fnv1a64"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
