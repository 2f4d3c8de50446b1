//! Checkpoints of the sample build (docs/checkpoints.md, "The sample build"): a run whose
//! sample is built by `method = "compaction"` checkpoints during the build and resumes
//! it, then the experiment, to the same `summary.json` values, `series.csv` bytes and
//! `sample.dcs` / `sample.xyz` as an uninterrupted run (wall-clock values excepted).
//!
//! The scene: an RBD cake (12 × 12 µm floor, 12 µm high, 225 grains) compacted
//! isotropically at 30 cm/s to φ = 0.30 (not stabilised) and 0.45 (stabilised: the
//! residual-pressure limit 0 forces both rounds), 300 hold steps at each, then 3000 free
//! steps with the energy ledger: ≈ 50 000 build steps and 3000 experiment steps, ≈ 2 s.
//! The phase boundaries (targets reached, stabilisation rounds and stages) are read off
//! the reference run's sample provenance, so the stops land where the test says.
//! The whole file takes ≈ 20 s in release on 2 cores.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use common::opts;
use dustcal::checkpoint;
use dustcal::engine::time_step;
use dustcal::material::Material;
use dustcal::run::{Resume, run_scene_with};
use dustcal::scene::Scene;
use serde_json::Value;

/// Summary keys that measure wall-clock time or the machine, not the physics.
const WALL_CLOCK_KEYS: &[&str] = &["wall_seconds", "grain_steps_per_second", "threads"];

/// Experiment steps of the scene.
const FREE_STEPS: u64 = 3000;
/// Hold steps at each target, final steps and damping time of a stabilisation round [s].
const HOLD_STEPS: u64 = 300;
const FINAL_STEPS: u64 = 1500;
const DAMPING_TIME_S: f64 = 1e-6;

fn scene_text(experiment: &str) -> String {
    format!(
        r#"
[scene]
name = "compaction-build-ckpt"
seed = 11

[sample]
method = "compaction"
mode = "isotropic"
wall_speed_cm_s = 30.0
targets_phi = [0.3, 0.45]
hold_steps = {HOLD_STEPS}

[sample.base]
method = "rbd"
footprint_x_um = 12.0
footprint_z_um = 12.0
height_um = 12.0
largest_fragment = false

[sample.stabilisation]
above_phi = 0.4
residual_pressure_pc = 0.0
max_rounds = 2
damping_time_s = {DAMPING_TIME_S:e}
final_steps = {FINAL_STEPS}

[effects]
ledger = true

[experiment]
{experiment}

[output]
series_every = 100
write_sample = true
"#
    )
}

fn free_scene() -> String {
    scene_text(&format!("kind = \"free\"\nsteps = {FREE_STEPS}"))
}

fn tmp(name: &str) -> PathBuf {
    common::tmp("ckb", name)
}

/// Removes every `wall_seconds` key (the build's wall time in the sample provenance).
fn strip_wall(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.remove("wall_seconds");
            m.values_mut().for_each(strip_wall);
        }
        Value::Array(a) => a.iter_mut().for_each(strip_wall),
        _ => {}
    }
}

/// `sample.dcs` as (header JSON without wall-clock keys, the binary payload after it).
fn read_dcs(path: &Path) -> (Value, Vec<u8>) {
    let d = std::fs::read(path).expect("sample.dcs");
    let text_end = |from: usize| from + d[from..].iter().position(|&b| b == b'\n').unwrap() + 1;
    let (l1, l2) = (text_end(0), text_end(text_end(0)));
    let l3 = text_end(l2);
    let n: usize = std::str::from_utf8(&d[l2..l3 - 1])
        .unwrap()
        .strip_prefix("header_bytes=")
        .expect("a header_bytes line")
        .parse()
        .unwrap();
    assert!(d[..l1].starts_with(b"DUSTCAL-SAMPLE"));
    let mut h: Value = serde_json::from_slice(&d[l3..l3 + n]).expect("the header parses");
    strip_wall(&mut h);
    (h, d[l3 + n..].to_vec())
}

/// What a finished run leaves.
#[derive(Debug, Clone)]
struct Outputs {
    summary: serde_json::Map<String, Value>,
    series: Option<Vec<u8>>,
    dcs: (Value, Vec<u8>),
    xyz: Vec<u8>,
}

fn read_outputs(dir: &Path) -> Outputs {
    Outputs {
        summary: common::read_summary(dir),
        series: std::fs::read(dir.join("series.csv")).ok(),
        dcs: read_dcs(&dir.join("sample.dcs")),
        xyz: std::fs::read(dir.join("sample.xyz")).expect("sample.xyz"),
    }
}

fn assert_same(a: &Outputs, b: &Outputs, what: &str, dir: &Path) {
    assert!(a.series == b.series, "{what}: series.csv differs");
    assert!(
        a.dcs.1 == b.dcs.1,
        "{what}: the grain data of sample.dcs differ"
    );
    assert_eq!(a.dcs.0, b.dcs.0, "{what}: the sample.dcs header differs");
    assert!(a.xyz == b.xyz, "{what}: sample.xyz differs");
    common::assert_same_summary(&a.summary, &b.summary, WALL_CLOCK_KEYS, what);
    common::assert_checkpoint_removed(&dir.join(checkpoint::FILE_NAME), what);
}

/// Steps of the whole run (build and experiment together, as the checkpoints count them)
/// where its phases begin, read off a finished run's sample provenance.
#[derive(Debug, Clone, Copy)]
struct Phases {
    /// The walls reach the targets (the holds begin) [step].
    reached: [u64; 2],
    /// The stabilisation of the second target begins (its hold is over) [step].
    stab: u64,
    /// Steps of a round's damping stage (⌈damping_time_s / Δt⌉).
    damping: u64,
    /// The experiment begins [step].
    experiment: u64,
}

fn phases(o: &Outputs) -> Phases {
    let g = &o.dcs.0["provenance"]["params"]["generator"];
    let t = g["targets"].as_array().expect("target reports");
    assert_eq!(t.len(), 2);
    // Report steps: compaction steps up to the target, hold included. The first target is
    // not stabilised, so the compaction box is the only simulation before the second.
    let steps = |k: usize| t[k]["steps"].as_u64().unwrap();
    assert_eq!(t[0]["stabilised"], false);
    assert_eq!(t[1]["stabilised"], true);
    let rounds = t[1]["stabilisation"]["rounds"].as_u64().unwrap();
    assert_eq!(
        rounds, 2,
        "the zero residual-pressure limit runs every round"
    );
    let m = Material::silicate();
    let dt = time_step(&m, dustcal::engine::DEFAULT_DT_FRACTION).unwrap();
    let damping = (DAMPING_TIME_S / dt).ceil() as u64;
    assert!(damping > 2000, "a damping stage long enough to stop inside");
    let stab = steps(1);
    Phases {
        reached: [steps(0) - HOLD_STEPS, steps(1) - HOLD_STEPS],
        stab,
        damping,
        experiment: stab + rounds * (damping + FINAL_STEPS),
    }
}

/// Which stage a checkpoint holds: the payload begins with the stage's variant index
/// (postcard: a varint), 0 = sample build, 1 = experiment.
fn stage_of(path: &Path) -> (u64, u8) {
    let (h, payload) = checkpoint::read_file(path, checkpoint::KIND_GRAIN_RUN).unwrap();
    (h.meta.step, payload[0])
}

const BUILD: u8 = 0;
const EXPERIMENT: u8 = 1;

/// The uninterrupted in-process run of the free-experiment scene (once per process).
fn in_process_reference() -> &'static (Outputs, Phases) {
    static R: OnceLock<(Outputs, Phases)> = OnceLock::new();
    R.get_or_init(|| {
        let scene = Scene::parse(&free_scene(), Path::new("build-ckpt")).unwrap();
        let dir = tmp("whole");
        run_scene_with(&scene, &dir, &opts(Resume::Refuse, None)).unwrap();
        let o = read_outputs(&dir);
        let p = phases(&o);
        let _ = std::fs::remove_dir_all(&dir);
        (o, p)
    })
}

/// Stops `text`'s run after each of `stops` (step, expected stage), resuming in between,
/// then finishes it; returns its outputs.
fn staged(text: &str, name: &str, stops: &[(u64, u8)]) -> (Outputs, PathBuf) {
    let scene = Scene::parse(text, Path::new(name)).unwrap();
    let dir = tmp(&format!("{name}-staged"));
    let mut resume = Resume::Refuse;
    for &(stop, stage) in stops {
        let checkpoint = common::run_and_stop(&scene, &dir, resume, stop, name);
        assert_eq!(
            stage_of(&checkpoint),
            (stop, stage),
            "{name}: the checkpoint at {stop} holds the stage expected"
        );
        resume = Resume::Require;
    }
    run_scene_with(&scene, &dir, &opts(Resume::Require, None)).unwrap();
    (read_outputs(&dir), dir)
}

/// Stops inside every phase of the build (compressing to each target, each hold, both
/// stages of both stabilisation rounds) and in the experiment.
#[test]
fn stops_in_every_build_phase_resume_identically() {
    let (reference, p) = in_process_reference();
    assert_eq!(reference.summary["steps"], FREE_STEPS);
    let d = p.damping;
    let stops = [
        (p.reached[0] / 3, BUILD),                   // compressing to 0.30
        (p.reached[0] + HOLD_STEPS / 2, BUILD),      // holding at 0.30
        ((p.reached[0] + p.reached[1]) / 2, BUILD),  // compressing to 0.45
        (p.reached[1] + HOLD_STEPS / 3, BUILD),      // holding at 0.45
        (p.stab + d / 2, BUILD),                     // round 1, damping
        (p.stab + d + FINAL_STEPS / 2, BUILD),       // round 1, final steps
        (p.stab + d + FINAL_STEPS + 1, BUILD),       // round 2, first damping step
        (p.stab + 2 * d + FINAL_STEPS + 700, BUILD), // round 2, final steps
        (p.experiment, BUILD),                       // the last build step done
        (p.experiment + 1, EXPERIMENT),              // the first experiment step done
        (p.experiment + FREE_STEPS / 2, EXPERIMENT), // mid-experiment
    ];
    for w in stops.windows(2) {
        assert!(w[0].0 < w[1].0, "stops in order: {stops:?}");
    }
    let (o, dir) = staged(&free_scene(), "free", &stops);
    assert_same(reference, &o, "stopped in every phase", &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `generate` run of the same sample checkpoints its build too; the sample it writes is
/// the one-shot generator's (`build_sample`, the thin wrapper over the same driver) bit for
/// bit, and the one of the free run's start.
#[test]
fn generate_run_resumes_its_build_and_writes_the_one_shot_sample() {
    let (free, p) = in_process_reference();
    let text = scene_text("kind = \"generate\"");
    let scene = Scene::parse(&text, Path::new("generate")).unwrap();
    let whole = tmp("generate-whole");
    run_scene_with(&scene, &whole, &opts(Resume::Refuse, None)).unwrap();
    let reference = read_outputs(&whole);
    let (o, dir) = staged(
        &text,
        "generate",
        &[(p.reached[0] / 2, BUILD), (p.stab + p.damping / 3, BUILD)],
    );
    assert_same(&reference, &o, "generate, stopped and resumed", &dir);
    let m = Material::new(scene.material.clone()).unwrap();
    let one_shot = dustcal::run::build_sample(&scene, &m, true).unwrap();
    let written = dustcal::io::sample_file::read_sample(&dir.join("sample.dcs"), None).unwrap();
    let bits = |s: &dustcal::sample::Sample| {
        s.positions
            .iter()
            .chain(&s.velocities)
            .chain(&s.angular_velocities)
            .flat_map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect::<Vec<u64>>()
    };
    assert_eq!(one_shot.len(), 225);
    assert_eq!(
        bits(&written),
        bits(&one_shot),
        "resumed build = one-shot build"
    );
    let mut prov = serde_json::to_value(&one_shot.provenance).unwrap();
    strip_wall(&mut prov);
    assert_eq!(reference.dcs.0["provenance"], prov);
    // The free run started from that sample: same provenance, same grain count.
    assert_eq!(free.dcs.0["provenance"], prov);
    assert_eq!(free.summary["particles"], 225);
    for d in [&whole, &dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

// ---------------------------------------------------------------------------------------
// The binary, killed with SIGKILL during the build.
// ---------------------------------------------------------------------------------------

fn scene_file() -> &'static Path {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let d = tmp("scene");
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("build-ckpt.toml");
        std::fs::write(&p, free_scene()).unwrap();
        p
    })
}

fn dustcal(dir: &Path, extra: &[&str], threads: usize) -> Command {
    common::grain_run(scene_file(), dir, extra, threads)
}

/// Runs (resuming if `resume`) with a checkpoint every 1000 steps, waits until one at
/// `at` or later is on disk and kills the process with SIGKILL; returns the stage of the
/// checkpoint that survived.
fn run_and_kill(dir: &Path, at: u64, resume: bool) -> (u64, u8) {
    let mut args = vec![
        "--checkpoint-every",
        "0",
        "--checkpoint-every-steps",
        "1000",
    ];
    if resume {
        args.push("--resume");
    }
    let mut child = dustcal(dir, &args, 1).spawn().unwrap();
    let ck = dir.join(checkpoint::FILE_NAME);
    let what = format!("a checkpoint at step {at}");
    common::wait_until(&mut child, &what, Duration::from_secs(120), || {
        checkpoint::read_file(&ck, checkpoint::KIND_GRAIN_RUN).is_ok_and(|(h, _)| h.meta.step >= at)
    });
    common::sigkill(&mut child, dir, &what);
    stage_of(&ck)
}

#[test]
fn sigkill_during_the_build_then_resume_is_bit_identical() {
    let reference_dir = tmp("bin-reference");
    common::assert_succeeds(dustcal(&reference_dir, &[], 1), "the reference run");
    let reference = read_outputs(&reference_dir);
    let p = phases(&reference);
    let dir = tmp("bin-killed");
    // Killed while compressing to the first target...
    let (step, stage) = run_and_kill(&dir, 3000, false);
    assert_eq!(stage, BUILD);
    assert!(step < p.reached[0], "killed while compressing: step {step}");
    // ... resumed, killed again during the first stabilisation round...
    let (step, stage) = run_and_kill(&dir, p.stab + 1000, true);
    assert_eq!(stage, BUILD, "killed during the build (step {step})");
    assert!(
        step > p.stab && step < p.stab + p.damping,
        "killed in the damping stage of round 1: step {step}, {p:?}"
    );
    // ... and resumed to the end on two threads.
    common::assert_resumes(dustcal(&dir, &["--resume"], 2));
    assert_same(
        &reference,
        &read_outputs(&dir),
        "SIGKILL twice + resume",
        &dir,
    );
    for d in [&reference_dir, &dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}
