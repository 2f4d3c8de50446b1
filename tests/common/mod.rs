//! Scaffolding shared by the integration tests that run whole runs (docs/checkpoints.md):
//! temporary output directories; the real binary spawned, waited on, killed with SIGKILL
//! and resumed; the outputs of a finished run and their comparison with the keys that
//! measure wall-clock time or the machine excepted (each test names its own); in-process
//! runs stopped after given steps, as a Ctrl-C would stop them.
//!
//! Each test file includes it with `mod common;`. Every test file is its own crate, so an
//! item that some of them do not use carries `#[allow(dead_code)]`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use dustcal::checkpoint::Policy;
use dustcal::error::RunError;
use dustcal::run::{Resume, RunOptions, run_scene_with};
use dustcal::scene::Scene;
use serde_json::{Map, Value};

/// `<temp>/dustcal-<tag>-<pid>-<name>`, removed if it is there (not created).
#[allow(dead_code)]
pub fn tmp(tag: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustcal-{tag}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

// ---------------------------------------------------------------------------------------
// The outputs of a finished run.
// ---------------------------------------------------------------------------------------

/// `summary.json` of a finished run in `dir`, as a JSON object.
#[allow(dead_code)]
pub fn read_summary(dir: &Path) -> Map<String, Value> {
    let summary: Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).expect("summary.json"))
            .expect("summary parses");
    summary.as_object().expect("an object").clone()
}

/// What a finished run leaves: series bytes and summary.
#[allow(dead_code)]
#[derive(Debug, Clone)]
pub struct Finished {
    pub series: Vec<u8>,
    pub summary: Map<String, Value>,
}

#[allow(dead_code)]
pub fn read_finished(dir: &Path) -> Finished {
    Finished {
        series: std::fs::read(dir.join("series.csv")).expect("series.csv"),
        summary: read_summary(dir),
    }
}

/// The same summary keys with the same values, key by key, except the keys in `excluded`
/// (those that measure wall-clock time or the machine, not the physics).
#[allow(dead_code)]
pub fn assert_same_summary(
    a: &Map<String, Value>,
    b: &Map<String, Value>,
    excluded: &[&str],
    what: &str,
) {
    let keys = |m: &Map<String, Value>| {
        let mut k: Vec<String> = m
            .keys()
            .filter(|k| !excluded.contains(&k.as_str()))
            .cloned()
            .collect();
        k.sort();
        k
    };
    assert_eq!(keys(a), keys(b), "{what}: summary keys differ");
    for k in keys(a) {
        assert_eq!(a[&k], b[&k], "{what}: summary key `{k}` differs");
    }
}

/// A finished run removes its checkpoint.
#[allow(dead_code)]
pub fn assert_checkpoint_removed(checkpoint: &Path, what: &str) {
    assert!(
        !checkpoint.exists(),
        "{what}: a finished run removes its checkpoint"
    );
}

/// Same series bytes and same summary values (the keys in `excluded` excepted); the run `b`
/// removed its `checkpoint` when it finished.
#[allow(dead_code)]
pub fn assert_same_run(
    a: &Finished,
    b: &Finished,
    excluded: &[&str],
    what: &str,
    checkpoint: &Path,
) {
    assert!(
        a.series == b.series,
        "{what}: series.csv differs from the uninterrupted run"
    );
    assert_same_summary(&a.summary, &b.summary, excluded, what);
    assert_checkpoint_removed(checkpoint, what);
}

/// The tables a sweep writes (`tensile.csv`, `tensile_vs_nc.csv`, `runs.csv`), as bytes.
#[allow(dead_code)]
pub fn sweep_tables(dir: &Path) -> Vec<Vec<u8>> {
    ["tensile.csv", "tensile_vs_nc.csv", "runs.csv"]
        .iter()
        .map(|t| std::fs::read(dir.join(t)).unwrap())
        .collect()
}

// ---------------------------------------------------------------------------------------
// The real binary.
// ---------------------------------------------------------------------------------------

/// `dustcal <sub> <scene> --out <dir>`: stdout dropped, stderr piped.
#[allow(dead_code)]
pub fn binary(sub: &str, scene: &Path, dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dustcal"));
    c.arg(sub)
        .arg(scene)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

/// `dustcal run <scene> --out <dir> --quiet <extra…>` on `threads` rayon threads.
#[allow(dead_code)]
pub fn grain_run(scene: &Path, dir: &Path, extra: &[&str], threads: usize) -> Command {
    let mut c = binary("run", scene, dir);
    c.arg("--quiet")
        .args(extra)
        .env("RAYON_NUM_THREADS", threads.to_string());
    c
}

/// `dustcal sph <scene> --out <dir> --threads <threads> <extra…>`.
#[allow(dead_code)]
pub fn sph_run(scene: &Path, dir: &Path, extra: &[&str], threads: usize) -> Command {
    let mut c = binary("sph", scene, dir);
    c.arg("--threads").arg(threads.to_string()).args(extra);
    c
}

/// Waits for a spawned run to end: (exit code, −1 when a signal ended it; stderr).
#[allow(dead_code)]
pub fn finish(c: Child) -> (i32, String) {
    let o = c.wait_with_output().expect("the run ends");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Runs `cmd` to the end and asserts that `what` (the run) succeeded; returns its stderr.
#[allow(dead_code)]
pub fn assert_succeeds(mut cmd: Command, what: &str) -> String {
    let (code, err) = finish(cmd.spawn().unwrap());
    assert_eq!(code, 0, "{what} succeeds: {err}");
    err
}

/// Runs `cmd` (the uninterrupted reference run) to the end, asserting that it succeeded;
/// returns its wall time [s].
#[allow(dead_code)]
pub fn timed_reference(cmd: Command) -> f64 {
    let t = Instant::now();
    assert_succeeds(cmd, "the reference run");
    t.elapsed().as_secs_f64()
}

/// Runs `cmd` (a run with `--resume`) to the end: it succeeds and says it resumed.
#[allow(dead_code)]
pub fn assert_resumes(cmd: Command) {
    let err = assert_succeeds(cmd, "the resumed run");
    assert!(err.contains("resuming"), "it says it resumed: {err}");
}

/// Polls every 2 ms until `ready()`; fails if the child ends first or `limit` passes.
#[allow(dead_code)]
pub fn wait_until(child: &mut Child, what: &str, limit: Duration, ready: impl Fn() -> bool) {
    let t = Instant::now();
    while !ready() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before {what}"
        );
        assert!(t.elapsed() < limit, "no {what} within {limit:?}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Kills a run that is still going (`context` says what the test waited for) with SIGKILL:
/// no handler runs, no last checkpoint is written. It ends unsuccessfully, without a
/// summary in `dir`.
#[allow(dead_code)]
pub fn sigkill(child: &mut Child, dir: &Path, context: &str) {
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run must still be going when it is killed ({context})"
    );
    child.kill().unwrap(); // SIGKILL on Unix.
    assert!(!child.wait().unwrap().success());
    assert!(!dir.join("summary.json").exists(), "killed mid-way");
}

/// Sends SIGINT (what Ctrl-C sends) to a run that is still going: it writes its
/// `checkpoint`, says how to continue and exits with 130, without a summary in `dir`.
#[allow(dead_code)]
pub fn ctrl_c(mut child: Child, dir: &Path, checkpoint: &Path) {
    assert!(child.try_wait().unwrap().is_none(), "still running");
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let (code, err) = finish(child);
    assert_eq!(code, 130, "Ctrl-C exits with 130: {err}");
    assert!(
        err.contains("interrupted at step") && err.contains("--resume"),
        "it says how to continue: {err}"
    );
    assert!(checkpoint.exists());
    assert!(!dir.join("summary.json").exists());
}

// ---------------------------------------------------------------------------------------
// In-process runs stopped after given steps.
// ---------------------------------------------------------------------------------------

/// Options of a quiet in-process run without periodic checkpoints, stopped (as a Ctrl-C
/// would stop it) after `stop` steps when given.
#[allow(dead_code)]
pub fn opts(resume: Resume, stop: Option<u64>) -> RunOptions {
    RunOptions {
        quiet: true,
        checkpoint: Policy {
            every_seconds: 0.0,
            every_steps: None,
            stop_after_steps: stop,
        },
        resume,
        allow_other_build: false,
    }
}

/// Runs `scene` into `dir` (resuming per `resume`) and stops it after `stop` steps; asserts
/// that it stopped there and returns the checkpoint it wrote.
#[allow(dead_code)]
pub fn run_and_stop(scene: &Scene, dir: &Path, resume: Resume, stop: u64, name: &str) -> PathBuf {
    match run_scene_with(scene, dir, &opts(resume, Some(stop))) {
        Err(RunError::Interrupted { step, checkpoint }) => {
            assert_eq!(step, stop, "{name}: stops at the step asked for");
            checkpoint
        }
        other => panic!("{name}: expected an interruption at {stop}, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------
// Kicked cakes for the kernel comparisons (tests/kernel_isa.rs, tests/kernel_lanes.rs).
// ---------------------------------------------------------------------------------------

/// A simulation of a Morton-sorted BAM cake (center migration, m₁ = 1, m₂ = 0.85, so
/// n_c ≈ 5.7) of `n` silicate grains grown with `seed`, under `fx`, at the default Δt.
#[allow(dead_code)]
pub fn bam_simulation(
    n: usize,
    seed: u64,
    fx: dustcal::engine::effects::Effects,
) -> dustcal::engine::Simulation {
    let m = dustcal::material::Material::silicate();
    let spec: dustcal::generate::GeneratorSpec = toml::from_str(&format!(
        "method = \"bam\"\nmigration = \"center\"\nparticles = {n}\nm1 = 1.0\nm2 = 0.85\n"
    ))
    .unwrap();
    let sample = spec
        .build(&m, seed, None)
        .unwrap()
        .sorted_spatially(m.radius);
    let dt = dustcal::engine::DEFAULT_DT_FRACTION * m.sliding_period;
    dustcal::engine::Simulation::new(m, fx, dt, &sample).unwrap()
}

/// Puts a glued plate one radius below the lowest grain of `sim` (facing +y), as the
/// plates of the tensile and shear tests: pairs within 8 r of it have κ > 1.
#[allow(dead_code)]
pub fn glue_plate_below(sim: &mut dustcal::engine::Simulation) {
    let low = sim.pos.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let r = sim.material.radius;
    let at = nalgebra::Vector3::new(0.0, low - r, 0.0);
    let mut plate =
        dustcal::engine::walls::Wall::new("bottom", at, nalgebra::Vector3::y()).unwrap();
    plate.glue = true;
    sim.set_walls(vec![plate]).unwrap();
}

/// Fixed, irregular velocities from the grain index, up to `speed` / 2 per component
/// [cm/s]: enough to make a cake's contacts roll, slide and twist past their limits,
/// break and form.
#[allow(dead_code)]
pub fn index_kick(grains: usize, speed: f64) -> Vec<nalgebra::Vector3<f64>> {
    (0..grains)
        .map(|k| {
            let s = (k as f64 * 0.618_033_988_75).fract() - 0.5;
            let t = (k as f64 * 0.414_213_562_37).fract() - 0.5;
            nalgebra::Vector3::new(s, t, s * t) * speed
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// Whole sweeps through the binary, killed and resumed (tests/soak.rs, tests/faults.rs).
// ---------------------------------------------------------------------------------------

/// A spawned process, killed with SIGKILL and reaped if the test ends (or fails) while it
/// runs, so that no run outlives its test or holds a test's mount busy.
#[allow(dead_code)]
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// `dustcal sweep <file> --out <out> --quiet <extra…>`: stdout dropped, stderr into `log`
/// (a file: a killed process leaves what it wrote, and nothing blocks on a full pipe).
#[allow(dead_code)]
pub fn sweep_logged(file: &Path, out: &Path, log: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dustcal"));
    c.arg("sweep")
        .arg(file)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(extra)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).expect("a log file in the temporary directory"));
    c
}

/// Runs `cmd` to the end and asserts that `what` succeeded (`log`, its stderr, shown if not).
#[allow(dead_code)]
pub fn succeeds_logged(mut cmd: Command, log: &Path, what: &str) {
    let status = cmd.status().expect("the binary starts");
    assert!(
        status.success(),
        "{what} succeeds: {status:?}: {}",
        std::fs::read_to_string(log).unwrap_or_default()
    );
}

/// Every file under `dir` (recursively), by its path relative to `dir`.
#[allow(dead_code)]
pub fn files(dir: &Path) -> std::collections::BTreeMap<PathBuf, PathBuf> {
    fn walk(root: &Path, d: &Path, out: &mut std::collections::BTreeMap<PathBuf, PathBuf>) {
        for e in std::fs::read_dir(d).expect("a readable directory") {
            let p = e.expect("a directory entry").path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_path_buf(), p);
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    if dir.exists() {
        walk(dir, dir, &mut out);
    }
    out
}

/// The temporary files of the atomic writer (`.NAME.tmp-PID-N`) under `dir`.
#[allow(dead_code)]
pub fn temp_files(dir: &Path) -> Vec<PathBuf> {
    files(dir)
        .into_keys()
        .filter(|k| {
            let name = k.file_name().unwrap().to_string_lossy();
            name.starts_with('.') && name.contains(".tmp-")
        })
        .collect()
}

/// The finished sweep in `b` has the files of the finished sweep in `a` with the same
/// bytes, no file more or less (no checkpoint, no temporary file left); each `summary.json`
/// has the same values except the keys in `excluded` (wall-clock time, the machine).
/// `sweep.json` (the log of the last invocation: its wall time, the runs it skipped) and the
/// run-directory locks (left by killed processes; harmless, taken over by the next one) are
/// not compared; `b`'s log says that all `runs` finished, none failed or was interrupted.
#[allow(dead_code)]
pub fn assert_same_sweep(a: &Path, b: &Path, excluded: &[&str], runs: usize, what: &str) {
    let keep = |m: std::collections::BTreeMap<PathBuf, PathBuf>| {
        m.into_iter()
            .filter(|(k, _)| {
                k.file_name().unwrap() != dustcal_persist::LOCK_FILE && k != Path::new("sweep.json")
            })
            .collect::<std::collections::BTreeMap<_, _>>()
    };
    let (fa, fb) = (keep(files(a)), keep(files(b)));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "{what}: not the files of the uninterrupted sweep (a checkpoint or a temporary file left?)"
    );
    for (k, pa) in &fa {
        if k.file_name().unwrap() == "summary.json" {
            let (sa, sb) = (
                read_summary(pa.parent().unwrap()),
                read_summary(fb[k].parent().unwrap()),
            );
            assert_same_summary(&sa, &sb, excluded, &format!("{what}: {}", k.display()));
        } else {
            assert!(
                std::fs::read(pa).unwrap() == std::fs::read(&fb[k]).unwrap(),
                "{what}: {} differs from the uninterrupted sweep's",
                k.display()
            );
        }
    }
    let log: Value = serde_json::from_slice(&std::fs::read(b.join("sweep.json")).unwrap())
        .expect("sweep.json parses");
    assert_eq!(log["runs_total"], runs, "{what}: {log}");
    assert_eq!(log["runs_failed"], serde_json::json!([]), "{what}: {log}");
    assert_eq!(
        log["runs_interrupted"],
        serde_json::json!([]),
        "{what}: {log}"
    );
}

/// The number of `resuming … from step N` lines in a run's or sweep's stderr `log`.
#[allow(dead_code)]
pub fn resumes_in(log: &Path) -> usize {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter(|l| l.starts_with("resuming ") && l.contains(" from step "))
        .count()
}

// ---------------------------------------------------------------------------------------
// Sweep files.
// ---------------------------------------------------------------------------------------

/// The text of a small tensile sweep on lattice cakes: `[sweep]` with `name`, `seeds` and
/// `threads`, a lattice of edges `size_um` pushed by 0.002 r and pulled by `pull_um`
/// (no ramp, no side walls), one method `lattice` with a point per φ in `phis`. Callers
/// append their `[[variants]]` and `[profiles.*]` tables.
#[allow(dead_code)]
pub fn lattice_tensile_sweep(
    name: &str,
    seeds: &[u64],
    threads: usize,
    size_um: [f64; 3],
    pull_um: f64,
    phis: &[f64],
) -> String {
    let points: String = phis
        .iter()
        .map(|phi| format!("[[methods.points]]\nphi = {phi:?}\n"))
        .collect();
    format!(
        r#"[sweep]
name = "{name}"
seeds = {seeds:?}
threads = {threads}

[base.sample]
method = "lattice"
size_um = {size_um:?}

[base.experiment]
kind = "tensile"
pull_distance_um = {pull_um:?}
pull_ramp_um = 0.0
window_steps = 20
side_walls = false
push = {{ distance_radii = 0.002, speed_cm_s = 1.0 }}

[[methods]]
name = "lattice"
phi_path = "sample.target_phi"
{points}"#
    )
}
