//! Durable files for dustcal ("nothing lost", docs/checkpoints.md): atomic writes
//! ([`write_atomic`]: temporary file, fsync, rename, directory fsync), the checkpoint
//! container format ([`container`]: magic line, JSON header, postcard payload, FNV-1a hash,
//! build fingerprint) and the run-directory lock ([`RunLock`]). Shared by the grain engine
//! (`dustcal`), the SPH solver (`dustcal-sph`) and the calibration stage
//! (`dustcal-calibration`); depends on std, serde, serde_json and postcard only.

pub mod atomic;
pub mod container;
pub mod error;
pub mod lock;
pub mod policy;
pub mod table;

pub use atomic::{explain, remove_stale_temps, sync_dir, write_atomic, write_atomic_with};
pub use container::{Header, MAGIC, Meta, fnv1a64};
pub use error::PersistError;
pub use lock::{LOCK_FILE, RunLock};
pub use policy::{DEFAULT_EVERY_SECONDS, Policy};
pub use table::{Table, number, sidecar_path, unit_of};
