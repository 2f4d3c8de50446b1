//! Checkpoints and `--resume` (docs/checkpoints.md): a saved simulation steps on bit for
//! bit; a run killed with SIGKILL at a random-ish moment, or stopped with Ctrl-C, and
//! resumed gives the same `series.csv` bytes and the same `summary.json` values as an
//! uninterrupted run (keys that measure wall-clock time excepted); bad checkpoints are
//! refused with messages that say what is wrong and what to do.
//!
//! The binary tests run `tests/scenes/tensile-ckpt.toml` (≈ 300 grains, a few seconds);
//! the in-process tests stop runs of every experiment after given steps (as a Ctrl-C
//! would) and resume them. The whole file takes ≈ 40 s in release on 2 cores.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use common::{Finished, opts, read_finished};
use dustcal::checkpoint::{self, Policy};
use dustcal::engine::box_walls;
use dustcal::engine::walls::WallModifiers;
use dustcal::engine::{Simulation, time_step};
use dustcal::error::RunError;
use dustcal::material::Material;
use dustcal::run::{Resume, run_scene_with};
use dustcal::scene::Scene;
use nalgebra::Vector3;
use serde_json::Value;

/// Summary keys that measure wall-clock time or the machine, not the physics.
const WALL_CLOCK_KEYS: &[&str] = &[
    "wall_seconds",
    "grain_steps_per_second",
    "precompact_wall_seconds",
    "threads",
];

fn scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes/tensile-ckpt.toml")
}

fn tmp(name: &str) -> PathBuf {
    common::tmp("ckpt", name)
}

/// Same series bytes and same summary values key by key (wall-clock keys excepted);
/// also that the run did steps and the checkpoint is gone.
fn assert_same(a: &Finished, b: &Finished, what: &str, dir: &Path) {
    let ck = dir.join(checkpoint::FILE_NAME);
    common::assert_same_run(a, b, WALL_CLOCK_KEYS, what, &ck);
    assert!(a.summary["steps"].as_u64().unwrap() > 0);
}

// ---------------------------------------------------------------------------------------
// (1) A Simulation saved and loaded steps on bit for bit.
// ---------------------------------------------------------------------------------------

fn bits(v: &[Vector3<f64>]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|x| [x.x.to_bits(), x.y.to_bits(), x.z.to_bits()])
        .collect()
}

#[test]
fn simulation_round_trip_steps_bit_for_bit() {
    // Every effect of the paper's model, the ledger and glue; walls moving in: all state
    // arrays of pairs and wall contacts are in use.
    let text = r#"
[scene]
name = "round-trip"
seed = 4
[effects]
ledger = true
[effects.glue]
kappa_max = 2.0
[sample]
method = "rbd"
footprint_x_um = 5.0
footprint_z_um = 5.0
height_um = 6.0
[experiment]
kind = "free"
steps = 1
"#;
    let scene = Scene::parse(text, Path::new("round-trip")).unwrap();
    let m = Material::new(scene.material.clone()).unwrap();
    let sample = dustcal::run::build_sample(&scene, &m, true).unwrap();
    let dt = time_step(&m, 0.025).unwrap();
    let mut sim = Simulation::new(m.clone(), scene.effects, dt, &sample).unwrap();
    let side = WallModifiers {
        compression: 1.0,
        rolling: 0.001,
        sliding: 0.001,
        twisting: 1.0,
    };
    let mut bx = box_walls::fit_box(&sim.pos, &m, 1e-4, true, side).unwrap();
    bx.walls[box_walls::TOP].velocity = Vector3::new(0.3, -50.0, 0.0);
    bx.walls[box_walls::TOP].glue = true;
    bx.walls[box_walls::BOTTOM].glue = true;
    sim.set_walls(bx.walls).unwrap();
    sim.prescribe(0, Vector3::new(1.0, 0.0, 0.0), Vector3::zeros());
    for _ in 0..400 {
        sim.step().unwrap();
    }
    assert!(sim.contacts() > 0 && sim.wall_contacts() > 0);
    let dir = tmp("round-trip");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(checkpoint::FILE_NAME);
    let meta = checkpoint::Meta {
        kind: "test".into(),
        software: "test".into(),
        build: "b".into(),
        step: sim.steps,
        time_s: sim.time,
        wall_seconds: 0.0,
        scene: Value::Null,
    };
    checkpoint::write_file(&path, &meta, &sim).unwrap();
    let (h, payload) = checkpoint::read_file(&path, "test").unwrap();
    assert_eq!(h.meta, meta);
    let mut back: Simulation = checkpoint::decode(&path, &payload).unwrap();
    // The loaded state encodes to the same bytes, then both step on identically.
    assert_eq!(
        postcard::to_stdvec(&back).unwrap(),
        postcard::to_stdvec(&sim).unwrap()
    );
    let rebuilds0 = sim.rebuilds;
    for _ in 0..600 {
        sim.step().unwrap();
        back.step().unwrap();
    }
    assert!(
        sim.rebuilds > rebuilds0,
        "the Verlet list was rebuilt on the way"
    );
    assert_eq!(bits(&sim.pos), bits(&back.pos));
    assert_eq!(bits(&sim.vel), bits(&back.vel));
    assert_eq!(bits(&sim.omega), bits(&back.omega));
    assert_eq!(sim.ledger.total().to_bits(), back.ledger.total().to_bits());
    assert_eq!(
        postcard::to_stdvec(&back).unwrap(),
        postcard::to_stdvec(&sim).unwrap(),
        "the whole state (contacts, walls, ledger) is identical"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------
// In-process: every experiment stopped at given steps and resumed gives the same result.
// ---------------------------------------------------------------------------------------

/// Runs `text` whole, then again stopped after each fraction of its steps and resumed;
/// compares. Returns the total steps.
fn staged(text: &str, name: &str, fractions: &[f64]) -> u64 {
    let scene = Scene::parse(text, Path::new(name)).unwrap();
    let whole = tmp(&format!("{name}-whole"));
    run_scene_with(&scene, &whole, &opts(Resume::Refuse, None)).unwrap();
    let reference = read_finished(&whole);
    let total = reference.summary["steps"].as_u64().unwrap();
    let dir = tmp(&format!("{name}-staged"));
    let mut resume = Resume::Refuse;
    for f in fractions {
        let stop = ((total as f64 * f) as u64).max(1);
        let checkpoint = common::run_and_stop(&scene, &dir, resume, stop, name);
        assert!(checkpoint.exists());
        resume = Resume::Require;
    }
    run_scene_with(&scene, &dir, &opts(Resume::Require, None)).unwrap();
    assert_same(&reference, &read_finished(&dir), name, &dir);
    for d in [&whole, &dir] {
        let _ = std::fs::remove_dir_all(d);
    }
    total
}

/// Tensile with static precompaction: stops inside the compaction, the push and the pull.
#[test]
fn tensile_with_precompaction_resumes_identically() {
    let total = staged(
        r#"
[scene]
name = "tensile-precompact"
seed = 3
[effects]
ledger = true
[sample]
method = "rbd"
footprint_x_um = 5.0
footprint_z_um = 5.0
height_um = 6.0
[experiment]
kind = "tensile"
pull_speed_cm_s = 20.0
pull_distance_um = 0.05
pull_ramp_um = 0.0
window_steps = 25
push = { distance_radii = 0.01, speed_cm_s = 2.0, hold_steps = 200 }
precompact = { target_phi = 0.2, wall_speed_cm_s = 100.0, hold_steps = 100 }
"#,
        "tensile-precompact",
        &[0.15, 0.5, 0.6, 0.9],
    );
    assert!(total > 1000);
}

#[test]
fn shear_resumes_identically() {
    staged(
        r#"
[scene]
name = "shear-resume"
seed = 5
[sample]
method = "lattice"
size_um = [4.0, 5.0, 4.0]
[experiment]
kind = "shear"
window_steps = 20
shear_speed_cm_s = 10.0
shear_distance_um = 0.01
push = { distance_radii = 0.002, speed_cm_s = 1.0, hold_steps = 300 }
"#,
        "shear-resume",
        &[0.2, 0.7],
    );
}

/// Compression with a sample saved mid-run: the file written before the interruption is
/// the one an uninterrupted run writes.
#[test]
fn compression_resumes_identically() {
    let text = r#"
[scene]
name = "compression-resume"
seed = 2
[sample]
method = "rbd"
footprint_x_um = 5.0
footprint_z_um = 5.0
height_um = 6.0
[experiment]
kind = "compression"
wall_speed_cm_s = 100.0
phi_stop = 0.25
phi_grid = [0.2, 0.25]
save_at_phi = [0.2]
"#;
    staged(text, "compression-resume", &[0.3, 0.8]);
}

#[test]
fn free_and_pair_pulloff_resume_identically() {
    staged(
        r#"
[scene]
name = "free-resume"
seed = 9
[effects]
ledger = true
[sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]
[experiment]
kind = "free"
steps = 1500
initial_speed_cm_s = 5.0
[output]
series_every = 50
"#,
        "free-resume",
        &[0.4],
    );
    staged(
        r#"
[scene]
name = "pair-resume"
[experiment]
kind = "pair-pulloff"
speed_cm_s = 2.0
[output]
series_every = 20
"#,
        "pair-resume",
        &[0.5],
    );
}

// ---------------------------------------------------------------------------------------
// (4) Refusals.
// ---------------------------------------------------------------------------------------

fn err_text(r: Result<dustcal::output::Summary, RunError>) -> String {
    match r {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected a refusal, the run went through"),
    }
}

/// Runs `scene` into `dir` until it is interrupted at step 100; returns the checkpoint's
/// path and bytes.
fn interrupt_at_step_100(scene: &Scene, dir: &Path) -> (PathBuf, Vec<u8>) {
    assert!(matches!(
        run_scene_with(scene, dir, &opts(Resume::Refuse, Some(100))),
        Err(RunError::Interrupted { step: 100, .. })
    ));
    let path = dir.join(checkpoint::FILE_NAME);
    let good = std::fs::read(&path).unwrap();
    (path, good)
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
    let text = r#"
[scene]
name = "refusals"
seed = 1
[sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]
[experiment]
kind = "free"
steps = 400
"#;
    let scene = Scene::parse(text, Path::new("refusals")).unwrap();
    let dir = tmp("refusals");
    // No checkpoint yet: --resume says there is nothing to resume.
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Require, None)));
    assert!(e.contains("no checkpoint to resume"), "{e}");
    let (path, good) = interrupt_at_step_100(&scene, &dir);
    // A plain run does not overwrite the unfinished run's checkpoint.
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Refuse, None)));
    assert!(e.contains("--resume") && e.contains("--fresh"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), good);
    // A changed scene: the message names the key.
    let mut changed = scene.clone();
    changed.experiment = dustcal::scene::Experiment::Free {
        steps: 500,
        initial_speed_cm_s: 0.0,
    };
    let e = err_text(run_scene_with(&changed, &dir, &opts(Resume::Require, None)));
    assert!(
        e.contains("scene changed") && e.contains("experiment.steps"),
        "{e}"
    );
    // A changed description changes nothing physical: accepted (checked below by the
    // final resume, which uses the original scene).
    // Truncated.
    std::fs::write(&path, &good[..good.len() / 2]).unwrap();
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Require, None)));
    assert!(e.contains("truncated"), "{e}");
    std::fs::write(&path, &good[..10]).unwrap();
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Require, None)));
    assert!(e.contains("not a dustcal checkpoint"), "{e}");
    // A flipped payload byte.
    let mut bad = good.clone();
    let k = bad.len() - 7;
    bad[k] ^= 0x40;
    std::fs::write(&path, &bad).unwrap();
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Require, None)));
    assert!(e.contains("corrupt"), "{e}");
    // Another format version.
    std::fs::write(&path, &good).unwrap();
    edit_header(&path, |h| h["format_version"] = 999.into());
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Require, None)));
    assert!(
        e.contains("format version 999")
            && e.contains(&format!(
                "reads version {}",
                dustcal::checkpoint::FORMAT_VERSION
            )),
        "{e}"
    );
    // Another build: refused unless allowed.
    std::fs::write(&path, &good).unwrap();
    edit_header(&path, |h| h["build"] = "0123456789abcdef".into());
    let e = err_text(run_scene_with(&scene, &dir, &opts(Resume::Require, None)));
    assert!(
        e.contains("another build") && e.contains("--allow-other-build"),
        "{e}"
    );
    // Every refusal left the file for the user to decide; the good one resumes.
    std::fs::write(&path, &good).unwrap();
    let mut described = scene.clone();
    described.scene.description = "a new description".into();
    run_scene_with(&described, &dir, &opts(Resume::Require, None)).unwrap();
    assert!(!path.exists());
    // --fresh discards a checkpoint and starts over.
    std::fs::write(&path, &good).unwrap();
    let s = run_scene_with(&scene, &dir, &opts(Resume::Fresh, None)).unwrap();
    assert_eq!(s.0["steps"], 400);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A payload edit under a valid hash: NaN written over 8 bytes at 48 places spread over
/// the payload of a free run's checkpoint, the hash re-stamped. Each resume must end in a
/// clear error (the decoder's, the consistency check after decoding, or the engine's
/// non-finite watchdog for a value that decodes as a finite but absurd number, such as a
/// lone grain at 1e270 cm) or finish with a finite summary; never a panic. The check after
/// decoding must catch some of them.
#[test]
fn payload_edits_under_a_valid_hash_are_caught_after_decoding() {
    let text = r#"
[scene]
name = "payload-edits"
seed = 2
[sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]
[experiment]
kind = "free"
steps = 300
initial_speed_cm_s = 2.0
"#;
    let scene = Scene::parse(text, Path::new("payload-edits")).unwrap();
    let dir = tmp("payload-edits");
    let (path, good) = interrupt_at_step_100(&scene, &dir);
    let header_end = {
        let a = good.iter().position(|&b| b == b'\n').unwrap() + 1;
        a + good[a..].iter().position(|&b| b == b'\n').unwrap() + 1
    };
    let payload_len = good.len() - header_end;
    let (mut inconsistent, mut decode, mut finished) = (0, 0, 0);
    for k in 0..48 {
        let at = header_end + k * (payload_len - 8) / 47;
        let mut bad = good.clone();
        bad[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        let hash = format!("{:016x}", dustcal_persist::fnv1a64(&bad[header_end..]));
        std::fs::write(&path, &bad).unwrap();
        edit_header(&path, |h| h["payload_fnv1a64"] = hash.into());
        match run_scene_with(&scene, &dir, &opts(Resume::Require, None)) {
            Ok(s) => {
                finished += 1;
                for (key, v) in s.0.iter() {
                    let finite = v.as_f64().is_none_or(f64::is_finite) && !v.is_null();
                    assert!(finite, "edit at byte {at}: finished with {key} = {v}");
                }
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.is_empty(), "edit at byte {at}: an empty message");
                if msg.contains("inconsistent") {
                    inconsistent += 1;
                } else {
                    decode += 1;
                }
            }
        }
        // The next edit starts from the good file again (a finished run removed it).
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(&path, &good).unwrap();
    }
    eprintln!(
        "payload edits: {inconsistent} inconsistent, {decode} undecodable, {finished} finished"
    );
    assert!(inconsistent > 0, "the check after decoding caught nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------
// The binary: (2) SIGKILL, (3) kills at several moments, (5) Ctrl-C.
// ---------------------------------------------------------------------------------------

fn dustcal(dir: &Path, extra: &[&str], threads: usize) -> Command {
    common::grain_run(&scene_path(), dir, extra, threads)
}

/// The uninterrupted run (once per test process) and its wall time [s].
fn reference() -> &'static (Finished, f64) {
    static R: OnceLock<(Finished, f64)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = tmp("reference");
        let wall = common::timed_reference(dustcal(&dir, &[], 1));
        (read_finished(&dir), wall)
    })
}

/// Starts a run, waits for its first checkpoint plus `delay`, kills it with SIGKILL;
/// returns the step of the checkpoint that survived.
fn start_and_kill(dir: &Path, every_steps: u64, delay: Duration, resume: bool) -> u64 {
    let n = every_steps.to_string();
    let mut args = vec!["--checkpoint-every-steps", n.as_str()];
    if resume {
        args.push("--resume");
    }
    let mut child = dustcal(dir, &args, 1).spawn().unwrap();
    let ck = dir.join(checkpoint::FILE_NAME);
    if !resume {
        let limit = Duration::from_secs(120);
        common::wait_until(&mut child, "the first checkpoint", limit, || ck.exists());
    }
    std::thread::sleep(delay);
    common::sigkill(&mut child, dir, &format!("delay {delay:?} too long"));
    let (h, _) = checkpoint::read_file(&ck, checkpoint::KIND_GRAIN_RUN)
        .expect("the checkpoint that survived the kill is whole");
    assert!(h.meta.step > 0 && h.meta.step.is_multiple_of(every_steps));
    h.meta.step
}

fn resume(dir: &Path, threads: usize) {
    common::assert_resumes(dustcal(dir, &["--resume"], threads));
}

#[test]
fn sigkill_mid_run_then_resume_is_bit_identical() {
    let (reference, wall) = reference();
    let total = reference.summary["steps"].as_u64().unwrap();
    let dir = tmp("sigkill");
    let step = start_and_kill(&dir, total / 10, Duration::from_secs_f64(0.3 * wall), false);
    assert!(
        step < total,
        "killed before the end: step {step} of {total}"
    );
    resume(&dir, 1);
    assert_same(reference, &read_finished(&dir), "SIGKILL + resume", &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Kills at several moments and checkpoint periods (one run killed twice, one resumed
/// on two threads): every resumed run matches the uninterrupted one.
#[test]
fn kills_at_several_moments_all_resume_identically() {
    let (reference, wall) = reference();
    let total = reference.summary["steps"].as_u64().unwrap();
    // (checkpoint period as a fraction of the steps, delays after the first checkpoint
    // as fractions of the reference wall time, threads of the final resume)
    let cases: [(u64, &[f64], usize); 3] =
        [(7, &[0.05], 1), (13, &[0.45], 2), (5, &[0.15, 0.25], 1)];
    for (k, (div, delays, threads)) in cases.iter().enumerate() {
        let dir = tmp(&format!("kills-{k}"));
        let every = (total / div).max(1);
        let mut last = 0;
        for (i, d) in delays.iter().enumerate() {
            let step = start_and_kill(&dir, every, Duration::from_secs_f64(d * wall), i > 0);
            assert!(step >= last, "the checkpoints move on: {step} after {last}");
            last = step;
        }
        resume(&dir, *threads);
        assert_same(
            reference,
            &read_finished(&dir),
            &format!("kill case {k} (every {every} steps, delays {delays:?})"),
            &dir,
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn ctrl_c_writes_a_checkpoint_exits_130_and_resumes_identically() {
    let (reference, wall) = reference();
    let dir = tmp("ctrl-c");
    // No periodic checkpoints: only the interrupt writes one.
    let child = dustcal(&dir, &["--checkpoint-every", "0"], 1)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs_f64(0.5 * wall));
    common::ctrl_c(child, &dir, &dir.join(checkpoint::FILE_NAME));
    resume(&dir, 1);
    assert_same(reference, &read_finished(&dir), "Ctrl-C + resume", &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sweep whose runs are all stopped mid-way (as by Ctrl-C) lists them as interrupted,
/// writes no error; the same sweep again resumes them and writes the tables of an
/// uninterrupted sweep, byte for byte.
#[test]
fn interrupted_sweep_runs_resume_from_their_checkpoints() {
    use dustcal::sweep::{SweepFile, SweepOptions, run_sweep_with};
    let text = r#"
[sweep]
name = "ckpt-sweep"
seeds = [1, 2]
threads = 2
[base.sample]
method = "lattice"
size_um = [3.0, 4.0, 3.0]
[base.experiment]
kind = "tensile"
pull_distance_um = 0.003
pull_ramp_um = 0.0
window_steps = 20
side_walls = false
push = { distance_radii = 0.002, speed_cm_s = 1.0, hold_steps = 200 }
[[methods]]
name = "lattice"
phi_path = "sample.target_phi"
[[methods.points]]
phi = 0.6
"#;
    let f = SweepFile::parse(text, Path::new("ckpt-sweep.toml")).unwrap();
    let quiet = SweepOptions {
        quiet: true,
        ..Default::default()
    };
    let whole = tmp("sweep-whole");
    let r = run_sweep_with(&f, &whole, &quiet, Policy::default()).unwrap();
    assert_eq!((r.ran, r.failed.len()), (2, 0));
    let dir = tmp("sweep-stopped");
    let stop = Policy {
        stop_after_steps: Some(150),
        ..Default::default()
    };
    let r = run_sweep_with(&f, &dir, &quiet, stop).unwrap();
    assert_eq!((r.ran, r.failed.len(), r.interrupted.len()), (0, 0, 2));
    for run in f.runs().unwrap() {
        let d = dir.join(&run.dir);
        assert!(d.join(checkpoint::FILE_NAME).exists() && !d.join("error.txt").exists());
    }
    let r = run_sweep_with(&f, &dir, &quiet, Policy::default()).unwrap();
    assert_eq!((r.ran, r.failed.len(), r.interrupted.len()), (2, 0, 0));
    assert_eq!(common::sweep_tables(&whole), common::sweep_tables(&dir));
    for run in f.runs().unwrap() {
        let (a, b) = (whole.join(&run.dir), dir.join(&run.dir));
        assert_same(&read_finished(&a), &read_finished(&b), "sweep run", &b);
    }
    for d in [&whole, &dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}
