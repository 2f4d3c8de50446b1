//! The run-directory lock: one process at a time runs (or resumes) into an output
//! directory. [`RunLock::acquire`] takes an exclusive advisory lock on `DIR/.dustcal.lock`
//! (`flock` on Unix, `LockFileEx` on Windows, through std's `File::try_lock`). The
//! operating system releases it when the process ends in any way (exit, panic, SIGKILL,
//! crash), so a stale lock cannot block a resume. The holder removes the file when it lets
//! go normally (on Unix; a file left by a killed process is harmless). Removing a lock file
//! races with a process that opened it just before: so an acquirer that got the lock checks
//! that the path still names the file it locked, and starts over if not. The new holder
//! removes the temporary files that killed writers left in the directory
//! ([`crate::remove_stale_temps`]).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read as _, Seek as _, SeekFrom, Write as _};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::atomic::explain;
use crate::error::PersistError;

/// File name of the lock inside a run directory.
pub const LOCK_FILE: &str = ".dustcal.lock";

/// An exclusive lock on a run directory, held until dropped (or the process ends).
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
}

impl RunLock {
    /// Creates `dir` if needed and locks it; refuses with [`PersistError::Locked`]
    /// ("DIR is in use by another dustcal process (pid N, started T); …") while another
    /// lock on it is held, by this process or another one. A directory that cannot be
    /// written (full, read-only, not ours) is refused with what to do
    /// ([`crate::explain`]). Once locked, the temporary files of killed writers in `dir` are
    /// removed.
    pub fn acquire(dir: &Path) -> Result<Self, PersistError> {
        std::fs::create_dir_all(dir).map_err(|e| PersistError::io(dir, explain(dir, e)))?;
        let path = dir.join(LOCK_FILE);
        // A retry means that a holder removed the file between our open and our lock.
        let mut locked = None;
        for _ in 0..8 {
            let file = Self::try_once(dir, &path)?;
            if names_file(&path, &file) {
                locked = Some(file);
                break;
            }
        }
        let Some(mut file) = locked else {
            return Err(PersistError::io(
                &path,
                std::io::Error::other(
                    "the lock file is replaced again and again while it is being locked; is another program removing it?",
                ),
            ));
        };
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let text = format!(
            "pid {}\nstarted_unix_s {now}\nstarted {}\n",
            std::process::id(),
            utc(now)
        );
        let write = (|| {
            file.set_len(0)?;
            file.seek(SeekFrom::Start(0))?;
            file.write_all(text.as_bytes())?;
            file.flush()
        })();
        write.map_err(|e| PersistError::io(&path, explain(dir, e)))?;
        crate::remove_stale_temps(dir);
        Ok(Self { file, path })
    }

    /// Opens (creating) the lock file and takes its lock, or says who holds it.
    fn try_once(dir: &Path, path: &Path) -> Result<File, PersistError> {
        // No truncation on open: the holder's pid and start time must stay readable.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| PersistError::io(path, explain(dir, e)))?;
        match file.try_lock() {
            Ok(()) => Ok(file),
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                Err(PersistError::Locked {
                    dir: dir.to_path_buf(),
                    holder: holder(&text),
                })
            }
            Err(TryLockError::Error(e)) => Err(PersistError::io(
                path,
                std::io::Error::new(
                    e.kind(),
                    format!(
                        "cannot lock the run directory ({e}); the file system may not support locks: use an --out on a local disk"
                    ),
                ),
            )),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Removed while still locked (an acquirer that opened it meanwhile sees that the
        // path no longer names its file and starts over), and only if it is still ours.
        if cfg!(unix) && names_file(&self.path, &self.file) {
            let _ = std::fs::remove_file(&self.path);
        }
        // Closing the file releases the lock as well; unlocking first is explicit.
        let _ = self.file.unlock();
    }
}

/// Whether `path` still names the open `file` (same device and inode).
#[cfg(unix)]
fn names_file(path: &Path, file: &File) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    match (std::fs::metadata(path), file.metadata()) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Elsewhere an open file cannot be removed, so the path names it while it is open.
#[cfg(not(unix))]
fn names_file(_path: &Path, _file: &File) -> bool {
    true
}

/// "pid N, started T" from the lock file's text (what a holder wrote).
fn holder(text: &str) -> String {
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key).map(|v| v.trim().to_string()))
    };
    match (field("pid "), field("started ")) {
        (Some(pid), Some(t)) => format!("pid {pid}, started {t}"),
        (Some(pid), None) => format!("pid {pid}"),
        _ => "pid unknown: it is starting up".into(),
    }
}

/// `YYYY-MM-DD HH:MM:SS UTC` of a Unix time [s], by the proleptic Gregorian civil-from-days
/// conversion (H. Hinnant, "chrono-Compatible Low-Level Date Algorithms", `civil_from_days`).
pub fn utc(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    let z = days + 719_468; // days since 0000-03-01
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097; // [0, 146096]
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365; // [0, 399]
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // [0, 365], from 1 March
    let mp = (5 * doy + 2) / 153; // [0, 11], March = 0
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates_of_known_instants() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(951_782_400), "2000-02-29 00:00:00 UTC"); // a leap day of a /400 year
        assert_eq!(utc(1_234_567_890), "2009-02-13 23:31:30 UTC");
        assert_eq!(utc(4_107_542_399), "2100-02-28 23:59:59 UTC"); // 2100 is no leap year
        assert_eq!(utc(4_107_542_400), "2100-03-01 00:00:00 UTC");
    }

    #[test]
    fn a_second_lock_is_refused_until_the_first_is_dropped() {
        let dir = std::env::temp_dir().join(format!("persist-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let first = RunLock::acquire(&dir).unwrap();
        assert_eq!(first.path(), dir.join(LOCK_FILE));
        let e = RunLock::acquire(&dir).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, PersistError::Locked { .. }), "{msg}");
        assert!(
            msg.contains(&format!(
                "is in use by another dustcal process (pid {}, started ",
                std::process::id()
            )) && msg.contains("UTC); wait for it or use another --out"),
            "{msg}"
        );
        drop(first);
        // Let go normally: the file is removed (Unix), the directory is as before.
        assert_eq!(dir.join(LOCK_FILE).exists(), !cfg!(unix));
        // A file left behind by a killed holder (unlocked: its process is gone) is taken
        // over and rewritten (tests/sph_checkpoint.rs kills a real holder with SIGKILL).
        std::fs::write(
            dir.join(LOCK_FILE),
            "pid 1\nstarted 1970-01-01 00:00:00 UTC\n",
        )
        .unwrap();
        let again = RunLock::acquire(&dir).unwrap();
        let text = std::fs::read_to_string(again.path()).unwrap();
        assert!(
            text.starts_with(&format!("pid {}\n", std::process::id())),
            "{text}"
        );
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn holder_text_without_fields_says_so() {
        assert_eq!(holder(""), "pid unknown: it is starting up");
        assert_eq!(
            holder("pid 7\nstarted_unix_s 0\nstarted 1970-01-01 00:00:00 UTC\n"),
            "pid 7, started 1970-01-01 00:00:00 UTC"
        );
    }
}
