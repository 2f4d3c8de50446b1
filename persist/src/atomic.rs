//! Atomic file writes: write a temporary file in the target's directory, fsync it, rename it
//! over the target, then fsync the directory. A reader (or the next run after a kill or a
//! power loss) sees the old file or the new one, never a part of one, and a rename that
//! returned is on disk. A writer killed mid-write (SIGKILL, a crash) leaves its temporary
//! file behind; [`remove_stale_temps`] (called by the holder of a run-directory lock)
//! removes those of processes that no longer run. A write that fails because the file system
//! is full, read-only or not writable says what to do ([`explain`]).

use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// `.NAME.tmp-PID-N` next to `path` (same directory, so the rename stays on one file system).
fn temp_path(path: &Path) -> io::Result<PathBuf> {
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "the path names no file"))?
        .to_string_lossy();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = format!(".{name}.tmp-{}-{n}", std::process::id());
    Ok(match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(tmp),
        _ => PathBuf::from(tmp),
    })
}

/// The process id in the name of a temporary file of [`write_atomic_with`]
/// (`.NAME.tmp-PID-N`); `None` for any other name.
fn temp_pid(name: &str) -> Option<u32> {
    let (_, tail) = name.strip_prefix('.')?.rsplit_once(".tmp-")?;
    let (pid, n) = tail.split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

/// Removes from `dir` (not below it) the temporary files of [`write_atomic_with`] whose
/// writer no longer runs: what a writer killed mid-write left (with SIGKILL, the checkpoint
/// being written is one, as large as the checkpoint). Returns how many were removed.
///
/// Whether a process runs is read from `/proc/PID`; where there is no `/proc` (not Linux)
/// nothing is removed. The caller holds the directory's [`crate::RunLock`], so no other
/// dustcal process writes there; a temporary file of a running process (this one, or a
/// writer that does not take the lock) is kept. Best effort: a file that cannot be removed
/// stays, and a reused process id keeps its file.
pub fn remove_stale_temps(dir: &Path) -> usize {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return 0;
    }
    let Ok(entries) = fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(temp_pid) else {
            continue;
        };
        if pid != std::process::id()
            && !proc.join(pid.to_string()).exists()
            && fs::remove_file(e.path()).is_ok()
        {
            removed += 1;
        }
    }
    if removed > 0 {
        sync_dir(Some(dir));
    }
    removed
}

/// `e`, an error of a write into the directory `dir`, with what to do when the file system
/// is full, over its quota, read-only or not writable (permissions, attributes), or the
/// file would pass this process's file-size limit (`ulimit -f`); any other error is
/// returned as it is. The kind stays (callers match on it) and the operating system's text
/// comes first, e.g. "No space left on device (os error 28): free space on the file system
/// of DIR (or use another output folder) and rerun the same command".
pub fn explain(dir: &Path, e: io::Error) -> io::Error {
    use io::ErrorKind as K;
    let d = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    }
    .display();
    let hint = match e.kind() {
        K::StorageFull => format!(
            "free space on the file system of {d} (or use another output folder) and rerun the same command"
        ),
        K::QuotaExceeded => format!(
            "the disk quota of {d} is used up: free space in it (or use another output folder) and rerun the same command"
        ),
        K::FileTooLarge => "the file would pass this process's file-size limit (`ulimit -f`): raise the limit and rerun the same command".to_string(),
        K::ReadOnlyFilesystem => format!(
            "{d} is on a read-only file system: make it writable (or use another output folder) and rerun the same command"
        ),
        K::PermissionDenied => format!(
            "{d} or the file is not writable (its permissions or attributes): make it writable (or use another output folder) and rerun the same command"
        ),
        _ => return e,
    };
    io::Error::new(e.kind(), format!("{e}: {hint}"))
}

/// Writes `bytes` to `path` atomically (see [`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Streams the content through `f` into a temporary file in the directory of `path`,
/// fsyncs it, renames it to `path` and fsyncs the directory. On an error the temporary
/// file is removed and `path` is left as it was; a full, read-only or unwritable file
/// system says so and what to do ([`explain`]).
pub fn write_atomic_with<F>(path: &Path, f: F) -> io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> io::Result<()>,
{
    let tmp = temp_path(path)?;
    let result = (|| {
        let mut w = BufWriter::new(File::create(&tmp)?);
        f(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)
    })();
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(explain(dir.unwrap_or(Path::new(".")), e));
    }
    sync_dir(dir);
    Ok(())
}

/// Makes a rename or a removal inside `dir` (the current directory for `None`) durable.
/// Best effort: not every platform or file system lets a directory be opened and synced
/// (Windows, some network file systems), and the file itself is already complete.
pub fn sync_dir(dir: Option<&Path>) {
    if let Ok(d) = File::open(dir.unwrap_or(Path::new("."))) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temps(dir: &Path) -> usize {
        fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .count()
    }

    #[test]
    fn replaces_the_file_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("persist-atomic-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        assert_eq!(temps(&dir), 0);
        // A writer that fails half-way leaves the old content and no temporary file.
        let e = write_atomic_with(&p, |w| {
            w.write_all(b"thr")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "disk full");
        assert_eq!(fs::read(&p).unwrap(), b"two");
        assert_eq!(temps(&dir), 0);
        // A path without a file name is refused, not panicked on.
        assert!(write_atomic(Path::new("/"), b"x").is_err());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_files_of_dead_writers_are_removed() {
        assert_eq!(temp_pid(".checkpoint.dcc.tmp-4711-3"), Some(4711));
        assert_eq!(temp_pid(".a.tmp-b.tmp-12-0"), Some(12));
        for other in [
            "checkpoint.dcc",
            ".x.tmp-",
            ".x.tmp-1",
            ".x.tmp-a-1",
            "x.tmp-1-2",
        ] {
            assert_eq!(temp_pid(other), None, "{other}");
        }
        let dir = std::env::temp_dir().join(format!("persist-stale-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        // A process id above Linux's largest (2^22) never runs.
        let dead = dir.join(".checkpoint.dcc.tmp-99999999-0");
        let ours = dir.join(format!(".series.csv.tmp-{}-7", std::process::id()));
        let other = dir.join("summary.json");
        for p in [&dead, &ours, &other] {
            fs::write(p, b"x").unwrap();
        }
        let linux = Path::new("/proc/self").exists();
        assert_eq!(remove_stale_temps(&dir), usize::from(linux));
        assert_eq!(dead.exists(), !linux);
        assert!(ours.exists() && other.exists());
        assert_eq!(remove_stale_temps(&dir.join("missing")), 0);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn full_and_read_only_file_systems_say_what_to_do() {
        use io::ErrorKind as K;
        let dir = Path::new("/data/out");
        for (kind, says) in [
            (K::StorageFull, "free space on the file system of /data/out"),
            (K::QuotaExceeded, "the disk quota of /data/out is used up"),
            (K::FileTooLarge, "file-size limit (`ulimit -f`)"),
            (
                K::ReadOnlyFilesystem,
                "/data/out is on a read-only file system",
            ),
            (K::PermissionDenied, "/data/out or the file is not writable"),
        ] {
            let e = explain(dir, io::Error::new(kind, "os text"));
            assert_eq!(e.kind(), kind);
            let msg = e.to_string();
            assert!(msg.starts_with("os text: ") && msg.contains(says), "{msg}");
            assert!(msg.ends_with("and rerun the same command"), "{msg}");
        }
        let e = explain(dir, io::Error::other("disk full"));
        assert_eq!(e.to_string(), "disk full");
        assert_eq!(
            explain(Path::new(""), io::Error::from(K::StorageFull))
                .to_string()
                .split(": ")
                .nth(1),
            Some(
                "free space on the file system of . (or use another output folder) and rerun the same command"
            )
        );
    }
}
