//! Faults of the output folder (docs/hard-cases.md, "Faults"): the built `dustcal sweep`
//! binary runs a sweep of 3 tensile runs (one after the other, a checkpoint every 300 steps)
//! into a file system that fills up while the second run is going, or into a folder that is
//! read-only when an interrupted sweep is resumed. Each time the sweep stops with an error
//! that names the file or folder and says what to do, exits with 1 without a panic, leaves
//! every finished run and every checkpoint whole and no temporary file; once the space is
//! back (the folder writable), the same command completes with the files of an
//! uninterrupted sweep.
//!
//! As root with mounts allowed the folder is a small tmpfs, filled by the test (a real
//! ENOSPC) and remounted read-only (EROFS). Elsewhere the full disk is a file-size limit
//! (`ulimit -f` with SIGXFSZ ignored: EFBIG) and the read-only folder is `chmod -R a-w`
//! (EACCES; `chattr +i` for root without mounts); the test prints which one it used. The two
//! tests take turns (they share the cores and the reference sweep): ≈ 15 s in release on 2
//! shared cores.

mod common;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::Duration;

use dustcal::checkpoint;
use dustcal::sweep::SweepFile;

/// Three runs (3 seeds of one φ) of a lattice (≈ 250 grains) pushed and pulled apart over
/// ≈ 10 800 steps, one after the other.
fn sweep_text() -> String {
    common::lattice_tensile_sweep("faults", &[1, 2, 3], 1, [8.0, 8.0, 8.0], 0.2, &[0.6])
}

/// The flags of every invocation.
const FLAGS: &[&str] = &["--checkpoint-every-steps", "300"];

/// Summary keys that measure wall-clock time or the machine, not the physics.
const WALL_CLOCK_KEYS: &[&str] = &[
    "wall_seconds",
    "grain_steps_per_second",
    "precompact_wall_seconds",
    "threads",
];

/// Size of the tmpfs [KiB]: the sweep needs ≈ 1 MiB; the test fills the rest.
const TMPFS_KIB: u64 = 16 * 1024;

/// File-size limit of the fallback [blocks of 512 B or 1 KiB, as the shell counts]: above
/// the lock file, the summaries and `error.txt` (≤ 3 KiB), below a checkpoint (≈ 220 KiB).
const FSIZE_BLOCKS: u64 = 64;

/// One test at a time (both time their kills against runs that share 2 cores).
fn serial() -> MutexGuard<'static, ()> {
    static M: Mutex<()> = Mutex::new(());
    M.lock().unwrap_or_else(|e| e.into_inner())
}

/// The sweep file (written once per test process).
fn sweep_file() -> &'static Path {
    static F: OnceLock<PathBuf> = OnceLock::new();
    F.get_or_init(|| {
        let d = common::tmp("faults", "file");
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("faults.toml");
        std::fs::write(&f, sweep_text()).unwrap();
        f
    })
}

/// The run directories, in the order the sweep runs them.
fn run_dirs() -> Vec<PathBuf> {
    let f = SweepFile::parse(&sweep_text(), Path::new("faults.toml")).unwrap();
    f.runs().unwrap().into_iter().map(|r| r.dir).collect()
}

/// The uninterrupted sweep (once per test process).
fn reference() -> &'static Path {
    static R: OnceLock<PathBuf> = OnceLock::new();
    R.get_or_init(|| {
        let out = common::tmp("faults", "reference");
        let log = sweep_file().with_extension("reference.log");
        let cmd = common::sweep_logged(sweep_file(), &out, &log, FLAGS);
        common::succeeds_logged(cmd, &log, "the uninterrupted sweep");
        out
    })
}

/// Called at the end of each test: the last one removes the sweep file and the reference
/// (a failed test leaves them for a look).
fn done() {
    static DONE: AtomicUsize = AtomicUsize::new(0);
    if DONE.fetch_add(1, Ordering::SeqCst) + 1 == 2 {
        let _ = std::fs::remove_dir_all(reference());
        let _ = std::fs::remove_dir_all(sweep_file().parent().unwrap());
    }
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

/// Runs a command of the test's own set-up and says whether it succeeded.
fn sh(program: &str, args: &[&str]) -> bool {
    Command::new(program)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// How the test turns the folder read-only.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ReadOnly {
    /// `mount -o remount,ro` of the tmpfs (EROFS).
    Remount,
    /// `chattr -R +i` (root without mounts: EPERM).
    Immutable,
    /// `chmod -R a-w` (not root: EACCES).
    Chmod,
}

/// The folder the sweep writes into: a tmpfs of [`TMPFS_KIB`] where this process may
/// mount one, else a plain directory. Unmounted (and made writable) when dropped, also when
/// the test fails.
struct Folder {
    dir: PathBuf,
    mounted: bool,
    read_only: Option<ReadOnly>,
}

impl Folder {
    fn new(tag: &str) -> Self {
        let dir = common::tmp("faults", tag);
        std::fs::create_dir_all(&dir).unwrap();
        let size = format!("size={TMPFS_KIB}k");
        let mounted = sh("mount", &["-t", "tmpfs", "-o", &size, "tmpfs", path(&dir)]);
        Self {
            dir,
            mounted,
            read_only: None,
        }
    }

    /// How [`Self::set_read_only`] works here.
    fn read_only_mechanism(&self) -> ReadOnly {
        if self.mounted {
            ReadOnly::Remount
        } else if is_root() {
            ReadOnly::Immutable
        } else {
            ReadOnly::Chmod
        }
    }

    /// Makes the folder and everything in it read-only (`true`) or writable again.
    fn set_read_only(&mut self, ro: bool) {
        let m = self.read_only_mechanism();
        let d = path(&self.dir);
        let ok = match (m, ro) {
            (ReadOnly::Remount, true) => sh("mount", &["-o", "remount,ro", d]),
            (ReadOnly::Remount, false) => sh("mount", &["-o", "remount,rw", d]),
            (ReadOnly::Immutable, true) => sh("chattr", &["-R", "+i", d]),
            (ReadOnly::Immutable, false) => sh("chattr", &["-R", "-i", d]),
            (ReadOnly::Chmod, true) => sh("chmod", &["-R", "a-w", d]),
            (ReadOnly::Chmod, false) => sh("chmod", &["-R", "u+w", d]),
        };
        assert!(ok, "{m:?} (read-only = {ro}) of {d} failed");
        self.read_only = ro.then_some(m);
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        if self.read_only.is_some() {
            self.set_read_only(false);
        }
        if self.mounted && !sh("umount", &[path(&self.dir)]) {
            // Busy (a process of a failed test still in it): detach it now.
            let _ = sh("umount", &["-l", path(&self.dir)]);
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn path(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temporary path")
}

/// Writes `file` until the file system is full: 1 MiB pieces, then 4 KiB ones (tmpfs
/// allocates whole pages, so no new file gets a byte in after that).
fn fill(file: &Path) -> u64 {
    let mut f = std::fs::File::create(file).unwrap();
    let mut written = 0;
    for piece in [1 << 20, 4096] {
        let block = vec![0xa5u8; piece];
        loop {
            match f.write(&block) {
                Ok(n) if n == piece => written += n as u64,
                Ok(n) => {
                    written += n as u64;
                    break;
                }
                Err(e) => {
                    assert_eq!(
                        e.kind(),
                        std::io::ErrorKind::StorageFull,
                        "filling {}: {e}",
                        file.display()
                    );
                    break;
                }
            }
        }
    }
    written
}

/// The one `error:` line of a failed invocation's `log`, after checking that it exited
/// with 1 (not a signal), did not panic and quoted its OS error once.
fn error_line(status: std::process::ExitStatus, log: &Path) -> String {
    let err = std::fs::read_to_string(log).unwrap();
    assert_eq!(status.code(), Some(1), "exits with 1: {status:?}: {err}");
    assert!(!err.contains("panicked"), "no panic: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(lines.len(), 1, "one error line: {err}");
    assert_eq!(
        err.matches("os error").count(),
        1,
        "the OS error once: {err}"
    );
    lines[0].to_string()
}

/// Asserts that the finished run `dir` has the reference run's files and values.
fn assert_run_kept(reference: &Path, dir: &Path, what: &str) {
    let (a, b) = (common::read_finished(reference), common::read_finished(dir));
    common::assert_same_run(
        &a,
        &b,
        WALL_CLOCK_KEYS,
        what,
        &dir.join(checkpoint::FILE_NAME),
    );
    for f in ["scene.toml", "series.meta.json"] {
        assert!(
            std::fs::read(reference.join(f)).unwrap() == std::fs::read(dir.join(f)).unwrap(),
            "{what}: {f} differs"
        );
    }
}

/// The checkpoint in `dir` is whole and after some steps; its step.
fn whole_checkpoint(dir: &Path) -> u64 {
    let ck = dir.join(checkpoint::FILE_NAME);
    let (h, _) = checkpoint::read_file(&ck, checkpoint::KIND_GRAIN_RUN)
        .unwrap_or_else(|e| panic!("the checkpoint is whole: {e}"));
    assert!(h.meta.step > 0);
    h.meta.step
}

#[test]
fn a_full_disk_stops_the_sweep_with_a_clear_error_and_loses_no_finished_run() {
    let _turn = serial();
    let reference = reference();
    let folder = Folder::new("full");
    let out = folder.dir.join("out");
    let runs = run_dirs();
    let (first, second, third) = (out.join(&runs[0]), out.join(&runs[1]), out.join(&runs[2]));
    let logs = folder.dir.with_extension("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let log = logs.join("first.log");
    let mut child = common::KillOnDrop(
        common::sweep_logged(sweep_file(), &out, &log, FLAGS)
            .spawn()
            .unwrap(),
    );
    // The first run finished, the second one is under way with a checkpoint on disk.
    common::wait_until(
        &mut child.0,
        "the second run's first checkpoint",
        Duration::from_secs(120),
        || first.join("summary.json").exists() && second.join(checkpoint::FILE_NAME).exists(),
    );
    let (status, log, says) = if folder.mounted {
        // The disk fills while the second run goes on: its next checkpoint finds no room.
        let filler = folder.dir.join("filler.bin");
        let n = fill(&filler);
        eprintln!(
            "full disk: a {TMPFS_KIB} KiB tmpfs, filled with {} KiB while the second run was going (ENOSPC)",
            n / 1024
        );
        let status = child.0.wait().unwrap();
        let says = [
            "No space left on device",
            "free space on the file system of",
        ];
        (status, log, says)
    } else {
        // No mount here: the sweep is killed and resumed under a file-size limit, which the
        // resumed second run's next checkpoint passes.
        let _ = child.0.kill();
        let _ = child.0.wait();
        eprintln!(
            "full disk: no mount allowed here; `ulimit -f {FSIZE_BLOCKS}` with SIGXFSZ ignored (EFBIG)"
        );
        let log = logs.join("limited.log");
        let mut c = Command::new("sh");
        c.arg("-c")
            .arg(format!(
                "trap '' XFSZ; ulimit -f {FSIZE_BLOCKS} && exec \"$0\" \"$@\""
            ))
            .arg(env!("CARGO_BIN_EXE_dustcal"))
            .args(common::sweep_logged(sweep_file(), &out, &log, FLAGS).get_args())
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap());
        let status = c.status().unwrap();
        let says = ["File too large", "file-size limit (`ulimit -f`)"];
        (status, log, says)
    };
    let line = error_line(status, &log);
    eprintln!("{line}");
    let failed = second.join(checkpoint::FILE_NAME);
    for s in [path(&failed), says[0], says[1]] {
        assert!(line.contains(s), "the error says {s:?}: {line}");
    }
    assert!(
        line.contains(&format!(
            "the sweep stopped before starting its other runs: its 1 finished run(s) are kept in {}",
            out.display()
        )),
        "{line}"
    );
    // Nothing lost, nothing half-written, nothing more started.
    assert_run_kept(
        &reference.join(&runs[0]),
        &first,
        "the run finished before the disk filled",
    );
    let step = whole_checkpoint(&second);
    assert!(!second.join("summary.json").exists());
    assert!(!third.exists(), "no run starts after the disk is full");
    assert_eq!(
        common::temp_files(&out),
        Vec::<PathBuf>::new(),
        "no temporary file"
    );
    assert!(
        !out.join("runs.csv").exists(),
        "no table of a stopped sweep"
    );
    // Space back: the same command resumes the second run and completes.
    if folder.mounted {
        std::fs::remove_file(folder.dir.join("filler.bin")).unwrap();
    }
    let log = logs.join("resumed.log");
    let cmd = common::sweep_logged(sweep_file(), &out, &log, FLAGS);
    common::succeeds_logged(cmd, &log, "the sweep once there is space");
    assert_eq!(
        common::resumes_in(&log),
        1,
        "the second run resumed (from step {step})"
    );
    common::assert_same_sweep(reference, &out, WALL_CLOCK_KEYS, 3, "after the full disk");
    drop(folder);
    let _ = std::fs::remove_dir_all(&logs);
    done();
}

#[test]
fn a_read_only_folder_is_refused_untouched_and_the_sweep_resumes_once_writable() {
    let _turn = serial();
    let reference = reference();
    let mut folder = Folder::new("read-only");
    let out = folder.dir.join("out");
    let first = out.join(&run_dirs()[0]);
    let logs = folder.dir.with_extension("logs");
    std::fs::create_dir_all(&logs).unwrap();
    // A sweep killed with SIGKILL while its first run is under way.
    let log = logs.join("killed.log");
    let mut child = common::KillOnDrop(
        common::sweep_logged(sweep_file(), &out, &log, FLAGS)
            .spawn()
            .unwrap(),
    );
    let ck = first.join(checkpoint::FILE_NAME);
    common::wait_until(
        &mut child.0,
        "the first checkpoint",
        Duration::from_secs(120),
        || ck.exists(),
    );
    let _ = child.0.kill();
    assert!(!child.0.wait().unwrap().success());
    let step = whole_checkpoint(&first);
    let before: Vec<(PathBuf, Vec<u8>)> = common::files(&out)
        .into_iter()
        .map(|(k, p)| (k, std::fs::read(p).unwrap()))
        .collect();
    let m = folder.read_only_mechanism();
    folder.set_read_only(true);
    // The mechanism does refuse writes, for this process too (root passes permissions).
    assert!(
        std::fs::write(out.join("probe"), b"x").is_err(),
        "{m:?} does not make {} read-only here",
        out.display()
    );
    let says = match m {
        ReadOnly::Remount => "Read-only file system (os error 30)",
        ReadOnly::Immutable => "Operation not permitted (os error 1)",
        ReadOnly::Chmod => "Permission denied (os error 13)",
    };
    eprintln!("read-only folder: {m:?}");
    let log = logs.join("read-only.log");
    let status = common::sweep_logged(sweep_file(), &out, &log, FLAGS)
        .status()
        .unwrap();
    let line = error_line(status, &log);
    eprintln!("{line}");
    for s in [
        format!(
            "error: --out: {}",
            out.join(dustcal_persist::LOCK_FILE).display()
        ),
        says.to_string(),
        "make it writable (or use another output folder) and rerun the same command".into(),
    ] {
        assert!(line.contains(&s), "the error says {s:?}: {line}");
    }
    // Nothing written, nothing half-written: every file as it was.
    let after: Vec<(PathBuf, Vec<u8>)> = common::files(&out)
        .into_iter()
        .map(|(k, p)| (k, std::fs::read(p).unwrap()))
        .collect();
    assert!(before == after, "the read-only folder is unchanged");
    folder.set_read_only(false);
    let log = logs.join("resumed.log");
    let cmd = common::sweep_logged(sweep_file(), &out, &log, FLAGS);
    common::succeeds_logged(cmd, &log, "the sweep once the folder is writable");
    assert_eq!(
        common::resumes_in(&log),
        1,
        "the first run resumed (from step {step})"
    );
    common::assert_same_sweep(
        reference,
        &out,
        WALL_CLOCK_KEYS,
        3,
        "after the read-only folder",
    );
    drop(folder);
    let _ = std::fs::remove_dir_all(&logs);
    done();
}
