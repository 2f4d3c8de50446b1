//! Checkpoints: a long run saves its whole state every few minutes of wall time (and on
//! Ctrl-C / SIGTERM) into `DIR/checkpoint.dcc`, and `--resume` continues from it to a
//! result identical bit for bit to an uninterrupted run (`docs/checkpoints.md`).
//!
//! The file is written atomically (temporary file, fsync, rename, directory fsync): a kill
//! at any moment leaves the previous checkpoint or the new one, never a part of one. Layout:
//!
//! ```text
//! DUSTCAL-CHECKPOINT\n            magic line
//! {"format_version":N,…}\n       header: one JSON line (kind, build, step, scene, payload size and hash)
//! <payload_bytes bytes>          postcard (serde) encoding of the payload
//! ```
//!
//! The format ([`write_file`], [`read_file`], [`Header`], [`Meta`]) is the generic
//! container of the `dustcal-persist` crate, which the SPH solver uses too (kind
//! `sph-run`); this module adds the policy of the grain runs ([`Checkpointer`], the
//! interrupt flag, [`build_fingerprint`]).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use dustcal_persist::{PersistError, container};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::error::{InputError, RunError};

/// File name of a run's checkpoint inside its output directory.
pub const FILE_NAME: &str = "checkpoint.dcc";
/// Version of the grain-run payload encoding (the header's `format_version`); bump it
/// whenever a serialised type changes (the build fingerprint catches the other cases).
/// 3: the payload is a stage, the sample build (`method = "compaction"`) or the experiment.
/// 4: the pair list keeps only its far pairs' j sides (`chunk_far`, `far_force`, …).
/// 5: the experiment stage carries the trajectory being written (`[output] trajectory_every`).
pub const FORMAT_VERSION: u32 = 5;
/// Kind of the payload of a grain (DEM) run.
pub const KIND_GRAIN_RUN: &str = "grain-run";
pub use dustcal_persist::{DEFAULT_EVERY_SECONDS, Policy};

// ---------------------------------------------------------------------------------------
// The file format (generic over the payload).
// ---------------------------------------------------------------------------------------

// The format lives in the `dustcal-persist` crate (shared with the SPH solver); these are
// its grain-run entry points, under their old names, with the grain payload version.

pub use dustcal_persist::container::{Header, MAGIC, Meta, differences, fnv1a64};

/// Writes `payload` with `meta` to `path` atomically (payload version [`FORMAT_VERSION`]);
/// returns the file size [bytes].
pub fn write_file<T: Serialize + ?Sized>(
    path: &Path,
    meta: &Meta,
    payload: &T,
) -> std::io::Result<u64> {
    container::write_file(path, FORMAT_VERSION, meta, payload)
}

/// Reads and checks a checkpoint of `kind` (magic, format version, kind, payload length
/// and hash); returns the header and the raw payload. Every refusal names the file and
/// what to do.
pub fn read_file(path: &Path, kind: &str) -> Result<(Header, Vec<u8>), InputError> {
    container::read_file(path, kind, FORMAT_VERSION).map_err(input_error)
}

/// Decodes a payload checked by [`read_file`].
pub fn decode<T: DeserializeOwned>(path: &Path, payload: &[u8]) -> Result<T, InputError> {
    container::decode(path, payload).map_err(input_error)
}

/// A refusal of the format crate as the grain engine's input error (same text).
fn input_error(e: PersistError) -> InputError {
    InputError::file(e.path(), e.message())
}

// ---------------------------------------------------------------------------------------
// Grain runs: build fingerprint, scene identity, interrupt flag, policy.
// ---------------------------------------------------------------------------------------

/// Source files whose content decides the serialised layout or the arithmetic of a grain
/// run. A checkpoint resumes bit for bit only under the same code.
const SOURCES: &[&str] = &[
    include_str!("checkpoint.rs"),
    include_str!("engine/mod.rs"),
    include_str!("engine/kernel.rs"),
    include_str!("engine/verlet_list.rs"),
    include_str!("engine/ledger.rs"),
    include_str!("engine/walls.rs"),
    include_str!("engine/effects.rs"),
    include_str!("material.rs"),
    include_str!("sample.rs"),
    include_str!("engine/neighbors.rs"),
    include_str!("output.rs"),
    include_str!("run.rs"),
    include_str!("engine/contact/mod.rs"),
    include_str!("engine/contact/jkr.rs"),
    include_str!("engine/contact/pointers.rs"),
    include_str!("engine/contact/rolling.rs"),
    include_str!("engine/contact/sliding.rs"),
    include_str!("engine/contact/twisting.rs"),
    include_str!("experiment/mod.rs"),
    include_str!("engine/box_walls.rs"),
    include_str!("experiment/compression.rs"),
    include_str!("experiment/plates.rs"),
    include_str!("experiment/precompact.rs"),
    include_str!("experiment/shear.rs"),
    include_str!("experiment/strength.rs"),
    include_str!("experiment/tensile.rs"),
    // The resumable sample build (`Stage::Build` in run.rs).
    include_str!("generate/compaction.rs"),
    include_str!("generate/relax.rs"),
    include_str!("generate/mod.rs"),
    include_str!("observe.rs"),
];

/// Fingerprint of this build: FNV-1a 64 of the engine and experiment sources, of the
/// format version and of the package version (hex).
pub fn build_fingerprint() -> &'static str {
    static FP: OnceLock<String> = OnceLock::new();
    FP.get_or_init(|| {
        let mut all = format!("{} {FORMAT_VERSION}\n", env!("CARGO_PKG_VERSION")).into_bytes();
        for s in SOURCES {
            all.extend_from_slice(s.as_bytes());
            all.push(0);
        }
        format!("{:016x}", fnv1a64(&all))
    })
}

static INTERRUPT: AtomicBool = AtomicBool::new(false);

/// Installs the handler of Ctrl-C (SIGINT), SIGTERM and SIGHUP: it only raises the
/// interrupt flag; the runs check it between steps, write a checkpoint and stop. A second
/// signal while the first is being handled ends the process at once (exit 130).
pub fn install_interrupt_handler() -> Result<(), String> {
    ctrlc::set_handler(|| {
        if INTERRUPT.swap(true, Ordering::SeqCst) {
            // Second signal: the user insists; the last checkpoint on disk stays valid.
            std::process::exit(130);
        }
    })
    .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))
}

/// Whether an interrupt (Ctrl-C, SIGTERM, or [`request_interrupt`]) is pending.
pub fn interrupted() -> bool {
    INTERRUPT.load(Ordering::Relaxed)
}

/// Raises the interrupt flag, as a signal would (every run in the process stops at its
/// next step with a checkpoint).
pub fn request_interrupt() {
    INTERRUPT.store(true, Ordering::SeqCst);
}

/// Refuses a bad checkpoint policy, naming the flag.
pub fn validate_policy(p: &Policy) -> Result<(), InputError> {
    match p.invalid_flag() {
        Some((flag, msg)) => Err(InputError::invalid(flag, msg)),
        None => Ok(()),
    }
}

/// How often `due` looks at the clock [calls] (a clock read costs ~20 ns; a step of a
/// two-grain run ~1 µs).
const CLOCK_EVERY: u32 = 32;

/// Writes the checkpoints of one run and keeps its wall-time account.
#[derive(Debug)]
pub struct Checkpointer {
    path: PathBuf,
    policy: Policy,
    scene: Value,
    last_save: Instant,
    last_step: u64,
    calls: u32,
    started: Instant,
    wall_before: f64,
    /// Checkpoints written by this process.
    pub saves: u64,
}

impl Checkpointer {
    /// A checkpointer writing `path` for a run of `scene` (identity from `Scene::identity`).
    pub fn new(path: PathBuf, policy: Policy, scene: Value) -> Self {
        let now = Instant::now();
        Self {
            path,
            policy,
            scene,
            last_save: now,
            last_step: 0,
            calls: 0,
            started: now,
            wall_before: 0.0,
            saves: 0,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Continues the account of a resumed run at `step` after `wall_seconds` [s].
    pub fn resumed(&mut self, step: u64, wall_seconds: f64) {
        self.last_step = step;
        self.wall_before = wall_seconds;
    }

    /// Wall time of the run so far, all resumed parts together [s].
    pub fn wall_seconds(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Whether a periodic checkpoint is due at `step`.
    pub fn due(&mut self, step: u64) -> bool {
        if let Some(n) = self.policy.every_steps
            && step >= self.last_step + n
        {
            return true;
        }
        if self.policy.every_seconds > 0.0 {
            self.calls += 1;
            if self.calls >= CLOCK_EVERY {
                self.calls = 0;
                return self.last_save.elapsed().as_secs_f64() >= self.policy.every_seconds;
            }
        }
        false
    }

    /// Whether the run must stop now (interrupt, or the testing step limit).
    pub fn must_stop(&self, step: u64) -> bool {
        interrupted() || self.policy.stop_after_steps.is_some_and(|n| step >= n)
    }

    /// Writes a checkpoint of `payload` at `step` / simulated `time_s` [s].
    pub fn save<T: Serialize + ?Sized>(
        &mut self,
        payload: &T,
        step: u64,
        time_s: f64,
    ) -> Result<(), RunError> {
        let meta = Meta {
            kind: KIND_GRAIN_RUN.into(),
            software: format!("dustcal {}", env!("CARGO_PKG_VERSION")),
            build: build_fingerprint().into(),
            step,
            time_s,
            wall_seconds: self.wall_seconds(),
            scene: self.scene.clone(),
        };
        write_file(&self.path, &meta, payload).map_err(|e| RunError::Io {
            path: self.path.clone(),
            source: e,
        })?;
        self.last_save = Instant::now();
        self.last_step = step;
        self.calls = 0;
        self.saves += 1;
        Ok(())
    }

    /// Reads the checkpoint of this run: refuses one of another build (unless
    /// `allow_other_build`) or of another scene, naming the keys that differ.
    pub fn load<T: DeserializeOwned>(
        &self,
        allow_other_build: bool,
    ) -> Result<(Header, T), InputError> {
        let (h, payload) = read_file(&self.path, KIND_GRAIN_RUN)?;
        if !allow_other_build && h.meta.build != build_fingerprint() {
            return Err(InputError::file(
                &self.path,
                format!(
                    "written by another build of dustcal ({}, fingerprint {}; this build {}): the resumed result would not be bit-identical. Resume with the build that wrote it, pass --allow-other-build to resume anyway, or --fresh to start over",
                    h.meta.software,
                    h.meta.build,
                    build_fingerprint()
                ),
            ));
        }
        let diff = differences(&h.meta.scene, &self.scene, 5);
        if !diff.is_empty() {
            return Err(InputError::file(
                &self.path,
                format!(
                    "the scene changed since this checkpoint was written (differs in: {}): resume with the scene as it was, or delete the checkpoint (or pass --fresh) to start over",
                    diff.join(", ")
                ),
            ));
        }
        Ok((h.clone(), decode(&self.path, &payload)?))
    }

    /// Deletes the checkpoint (the run finished and wrote its outputs).
    pub fn remove(&self) -> Result<(), RunError> {
        match std::fs::remove_file(&self.path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(RunError::Io {
                path: self.path.clone(),
                source: e,
            }),
        }
    }
}

/// Serde of a [`crate::sample::Sample`] inside a checkpoint: its provenance (free-form
/// JSON, which a non-self-describing format cannot hold) travels as JSON text.
pub mod sample_serde {
    use nalgebra::Vector3;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::material::MaterialParams;
    use crate::sample::{ContactState, Sample};

    #[derive(Serialize)]
    struct Ref<'a> {
        material: &'a MaterialParams,
        positions: &'a [Vector3<f64>],
        velocities: &'a [Vector3<f64>],
        angular_velocities: &'a [Vector3<f64>],
        forces: &'a [Vector3<f64>],
        torques: &'a [Vector3<f64>],
        contacts: &'a [ContactState],
        provenance: String,
    }

    #[derive(Deserialize)]
    struct Owned {
        material: MaterialParams,
        positions: Vec<Vector3<f64>>,
        velocities: Vec<Vector3<f64>>,
        angular_velocities: Vec<Vector3<f64>>,
        forces: Vec<Vector3<f64>>,
        torques: Vec<Vector3<f64>>,
        contacts: Vec<ContactState>,
        provenance: String,
    }

    pub fn serialize<S: Serializer>(s: &Sample, ser: S) -> Result<S::Ok, S::Error> {
        Ref {
            material: &s.material,
            positions: &s.positions,
            velocities: &s.velocities,
            angular_velocities: &s.angular_velocities,
            forces: &s.forces,
            torques: &s.torques,
            contacts: &s.contacts,
            provenance: serde_json::to_string(&s.provenance).map_err(serde::ser::Error::custom)?,
        }
        .serialize(ser)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(de: D) -> Result<Sample, D::Error> {
        let o = Owned::deserialize(de)?;
        Ok(Sample {
            material: o.material,
            positions: o.positions,
            velocities: o.velocities,
            angular_velocities: o.angular_velocities,
            forces: o.forces,
            torques: o.torques,
            contacts: o.contacts,
            provenance: serde_json::from_str(&o.provenance).map_err(serde::de::Error::custom)?,
        })
    }
}
