//! `dustcal sph` checkpoints and the run-directory lock through the real binary
//! (docs/checkpoints.md): an SPH run killed with SIGKILL mid-run and resumed gives the
//! same `series.csv` bytes and `summary.json` values (the wall-clock key `wall_seconds`
//! excepted) as an uninterrupted run; Ctrl-C writes a checkpoint and exits with 130; a
//! second process is refused an output directory while the first holds it, and gets it
//! once the first is killed. The scene is `tests/scenes/sph-ckpt.toml` (≈ 2.5 s); the
//! whole file takes ≈ 15 s in release on 2 cores. The in-process SPH tests (every scene
//! kind, refusals) are in `sph/tests/checkpoint.rs`.
#![cfg(unix)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use common::{Finished, finish, read_finished};
use dustcal_persist::{PersistError, RunLock, container};
use dustcal_sph::checkpoint::{FILE_NAME, FORMAT_VERSION, KIND};

fn scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes/sph-ckpt.toml")
}

/// The only summary key that measures wall-clock time.
const WALL_CLOCK_KEYS: &[&str] = &["wall_seconds"];

/// How long a test waits for a run to write a checkpoint or take the lock.
const WAIT_LIMIT: Duration = Duration::from_secs(60);

fn tmp(name: &str) -> PathBuf {
    common::tmp("sphck", name)
}

fn dustcal_sph(dir: &Path, extra: &[&str], threads: usize) -> Command {
    common::sph_run(&scene_path(), dir, extra, threads)
}

/// Same series bytes and summary values (`wall_seconds` excepted); the run did steps and
/// removed its checkpoint.
fn assert_same(a: &Finished, b: &Finished, what: &str, dir: &Path) {
    common::assert_same_run(a, b, WALL_CLOCK_KEYS, what, &dir.join(FILE_NAME));
    assert!(a.summary["steps"].as_u64().unwrap() > 1000);
}

/// The uninterrupted run (once per test process) and its wall time [s].
fn reference() -> &'static (Finished, f64) {
    static R: OnceLock<(Finished, f64)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = tmp("reference");
        let wall = common::timed_reference(dustcal_sph(&dir, &[], 1));
        (read_finished(&dir), wall)
    })
}

fn resume(dir: &Path, threads: usize) {
    common::assert_resumes(dustcal_sph(dir, &["--resume"], threads));
}

#[test]
fn sigkill_mid_run_then_resume_is_bit_identical() {
    let (reference, wall) = reference();
    let total = reference.summary["steps"].as_u64().unwrap();
    let dir = tmp("sigkill");
    let ck = dir.join(FILE_NAME);
    let mut child = dustcal_sph(&dir, &["--checkpoint-every", "0.2"], 1)
        .spawn()
        .unwrap();
    common::wait_until(&mut child, "the first checkpoint", WAIT_LIMIT, || {
        ck.exists()
    });
    std::thread::sleep(Duration::from_secs_f64(0.2 * wall));
    common::sigkill(
        &mut child,
        &dir,
        "0.2 × the reference wall time after a checkpoint",
    );
    let (h, _) = container::read_file(&ck, KIND, FORMAT_VERSION)
        .expect("the checkpoint that survived the kill is whole");
    assert!(
        h.meta.step > 0 && h.meta.step < total,
        "step {} of {total}",
        h.meta.step
    );
    // A plain run does not overwrite the unfinished run's checkpoint.
    let before = std::fs::read(&ck).unwrap();
    let (code, err) = finish(dustcal_sph(&dir, &[], 1).spawn().unwrap());
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--resume") && err.contains("--fresh"), "{err}");
    assert_eq!(std::fs::read(&ck).unwrap(), before);
    // Resumed on two threads: the solver's sums do not depend on the thread count.
    resume(&dir, 2);
    assert_same(reference, &read_finished(&dir), "SIGKILL + resume", &dir);
    // Nothing left to resume.
    let (code, err) = finish(dustcal_sph(&dir, &["--resume"], 1).spawn().unwrap());
    assert_eq!(code, 1);
    assert!(err.contains("no checkpoint to resume"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_writes_a_checkpoint_exits_130_and_resumes_identically() {
    let (reference, wall) = reference();
    let dir = tmp("ctrl-c");
    // No periodic checkpoints: only the interrupt writes one.
    let child = dustcal_sph(&dir, &["--checkpoint-every", "0"], 1)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs_f64(0.4 * wall));
    common::ctrl_c(child, &dir, &dir.join(FILE_NAME));
    resume(&dir, 1);
    assert_same(reference, &read_finished(&dir), "Ctrl-C + resume", &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_process_is_refused_the_directory_until_the_first_is_killed() {
    let dir = tmp("lock");
    let mut child = dustcal_sph(&dir, &["--checkpoint-every", "0"], 1)
        .spawn()
        .unwrap();
    let pid = child.id();
    let lock = dir.join(dustcal_persist::LOCK_FILE);
    common::wait_until(&mut child, "the lock", WAIT_LIMIT, || {
        std::fs::read_to_string(&lock).is_ok_and(|t| t.contains(&format!("pid {pid}\n")))
    });
    let holder = format!("is in use by another dustcal process (pid {pid}, started ");
    // In this process: refused, naming the holder.
    match RunLock::acquire(&dir) {
        Err(e @ PersistError::Locked { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains(&holder) && m.ends_with("wait for it or use another --out"),
                "{m}"
            );
        }
        other => panic!("expected the directory to be locked, got {other:?}"),
    }
    // Another SPH run, a resume and a grain run into the same directory: all refused.
    for args in [
        vec!["sph", "--resume"],
        vec!["sph", "--fresh"],
        vec!["run", "--quiet"],
    ] {
        let scene = if args[0] == "sph" {
            scene_path()
        } else {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes/tensile-ckpt.toml")
        };
        let o = common::binary(args[0], &scene, &dir)
            .args(&args[1..])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(&holder), "{args:?}: {err}");
    }
    assert!(child.try_wait().unwrap().is_none(), "the first run goes on");
    child.kill().unwrap(); // SIGKILL: the OS releases the lock.
    child.wait().unwrap();
    let l = RunLock::acquire(&dir).expect("free once its holder is dead");
    let text = std::fs::read_to_string(l.path()).unwrap();
    assert!(
        text.contains(&format!("pid {}\n", std::process::id())),
        "{text}"
    );
    drop(l);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `dustcal run` and `dustcal sweep` take the same lock (in process: the library calls).
#[test]
fn grain_runs_and_sweeps_take_the_lock_too() {
    let dir = tmp("grain-lock");
    let held = RunLock::acquire(&dir).unwrap();
    let scene = dustcal::scene::Scene::read(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenes/tensile-ckpt.toml"),
    )
    .unwrap();
    let e = dustcal::run::run_scene(&scene, &dir, true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("is in use by another dustcal process"), "{e}");
    let sweep = dustcal::sweep::SweepFile::parse(
        r#"
[sweep]
name = "lock"
seeds = [1]
[base.sample]
method = "lattice"
size_um = [3.0, 3.0, 3.0]
[base.experiment]
kind = "tensile"
[[methods]]
name = "lattice"
phi_path = "sample.target_phi"
[[methods.points]]
phi = 0.6
"#,
        Path::new("lock.toml"),
    )
    .unwrap();
    let opts = dustcal::sweep::SweepOptions {
        quiet: true,
        ..Default::default()
    };
    let e = match dustcal::sweep::run_sweep(&sweep, &dir, &opts) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("the sweep ran in a locked directory"),
    };
    assert!(e.contains("is in use by another dustcal process"), "{e}");
    assert!(!dir.join("runs").exists(), "nothing ran");
    drop(held);
    let _ = std::fs::remove_dir_all(&dir);
}
