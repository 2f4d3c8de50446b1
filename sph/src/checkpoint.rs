//! SPH checkpoints (docs/checkpoints.md, "SPH runs"): `dustcal sph SCENE --out DIR` saves
//! its whole state to `DIR/checkpoint.dcc` (kind `sph-run`, the container of
//! `dustcal-persist`) every few minutes of wall time and on Ctrl-C / SIGTERM, and `--resume`
//! continues from it to a result identical bit for bit to an uninterrupted run.
//!
//! The payload of each scene runner is a tuple: the evolving part of the simulation
//! ([`SimStateRef`] / [`SimState`]: particles, walls, periodic box, time, step count, wall
//! work) followed by the runner's loop state (series so far, open block averages, peaks,
//! flags). Everything else in a [`Sim`] is either fixed by the scene (material, numerics,
//! effects: rebuilt from it, and the scene is checked equal) or rebuilt from the particles
//! at the start of every step (neighbour lists, ghosts, the stage buffers); `Sim::last` (the
//! derivatives of the last stage) is overwritten by the next step before anything reads it.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use dustcal_persist::container::{self, Header, Meta};
use dustcal_persist::{PersistError, fnv1a64};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::SphError;
use crate::neighbors::Periodic;
use crate::scene_file::Scene;
use crate::sim::{Particles, Sim, Wall};

/// File name of a run's checkpoint inside its output directory.
pub const FILE_NAME: &str = "checkpoint.dcc";
/// Kind of the payload of an SPH run.
pub const KIND: &str = "sph-run";
/// Version of the `sph-run` payload encoding; bump it whenever a serialised type or a
/// runner's payload tuple changes (the build fingerprint catches the other cases).
pub const FORMAT_VERSION: u32 = 1;
pub use dustcal_persist::{DEFAULT_EVERY_SECONDS, Policy};

/// Sources that decide the serialised layout or the arithmetic of an SPH run (the solver
/// and the strength laws and tables of the calibration crate it evaluates).
const SOURCES: &[&str] = &[
    include_str!("checkpoint.rs"),
    include_str!("sim.rs"),
    include_str!("rhs.rs"),
    include_str!("kernel.rs"),
    include_str!("neighbors.rs"),
    include_str!("material.rs"),
    include_str!("constitutive.rs"),
    include_str!("diagnostics.rs"),
    include_str!("output.rs"),
    include_str!("scene_file.rs"),
    include_str!("runners.rs"),
    include_str!("../../calibration/src/laws.rs"),
    include_str!("../../calibration/src/interp.rs"),
    include_str!("../../calibration/src/table.rs"),
];

/// Fingerprint of this build of the SPH solver (hex).
pub fn build_fingerprint() -> &'static str {
    static FP: OnceLock<String> = OnceLock::new();
    FP.get_or_init(|| container::fingerprint(env!("CARGO_PKG_VERSION"), FORMAT_VERSION, SOURCES))
}

/// The scene as the checkpoint records it: its parsed content as JSON (after the `--model`
/// and `--dx` overrides), plus the FNV-1a 64 hashes of the material table file it reads and
/// of its sidecar `<stem>.meta.json` when there is one, so that an edited table is refused
/// like an edited scene.
pub fn scene_identity(sc: &Scene) -> Result<Value, SphError> {
    let mut v = serde_json::to_value(sc)
        .map_err(|e| SphError::Material(format!("the scene does not serialise: {e}")))?;
    if let (Some(path), Some(obj)) = (&sc.material.table, v.as_object_mut()) {
        let bytes = std::fs::read(path).map_err(|source| SphError::Io {
            path: path.clone(),
            cause: source,
        })?;
        obj.insert(
            "material_table_fnv1a64".into(),
            Value::String(format!("{:016x}", fnv1a64(&bytes))),
        );
        // The sidecar holds the provenance (measured φ ranges decide extrapolation).
        let side = dustcal_persist::sidecar_path(path);
        if let Ok(bytes) = std::fs::read(&side) {
            obj.insert(
                "material_sidecar_fnv1a64".into(),
                Value::String(format!("{:016x}", fnv1a64(&bytes))),
            );
        }
    }
    Ok(v)
}

/// Refuses a bad checkpoint policy, naming the flag.
pub fn validate_policy(p: &Policy) -> Result<(), SphError> {
    match p.invalid_flag() {
        Some((flag, msg)) => Err(SphError::Flag {
            flag: flag.into(),
            msg: msg.into(),
        }),
        None => Ok(()),
    }
}

/// Writes the checkpoints of one SPH run, hands a loaded one to the runner, and keeps the
/// run's wall-time account. A disabled one ([`Checkpointer::disabled`]) does nothing.
#[derive(Debug)]
pub struct Checkpointer {
    path: Option<PathBuf>,
    policy: Policy,
    scene: Value,
    interrupted: fn() -> bool,
    resume: Option<Vec<u8>>,
    wall_before: f64,
    started: Instant,
    last_save: Instant,
    last_step: u64,
    /// Checkpoints written by this process.
    pub saves: u64,
    /// Size of the last checkpoint file [bytes].
    pub last_bytes: u64,
    /// Wall time spent writing checkpoints [s].
    pub save_seconds: f64,
    /// Plain progress lines on stderr (a batch log): the run's name and the last line's time.
    progress: Option<(String, Instant)>,
}

fn never() -> bool {
    false
}

impl Checkpointer {
    /// No checkpoints, no interrupt (library runs, tests, `dustcal sph compare`).
    pub fn disabled() -> Self {
        let now = Instant::now();
        Self {
            path: None,
            policy: Policy {
                every_seconds: 0.0,
                every_steps: None,
                stop_after_steps: None,
            },
            scene: Value::Null,
            interrupted: never,
            resume: None,
            wall_before: 0.0,
            started: now,
            last_save: now,
            last_step: 0,
            saves: 0,
            last_bytes: 0,
            save_seconds: 0.0,
            progress: None,
        }
    }

    /// Prints a timestamped progress line once a minute when stderr is not a terminal (a
    /// batch log; a terminal user sees the summary at the end).
    pub fn with_progress_lines(mut self, label: &str) -> Self {
        use std::io::IsTerminal;
        if !std::io::stderr().is_terminal() {
            self.progress = Some((label.to_string(), Instant::now()));
        }
        self
    }

    /// The progress line, if one is due (called at the top of each step).
    pub(crate) fn heartbeat(&mut self, step: u64, time_s: f64) {
        let started = self.started;
        if let Some((label, last)) = &mut self.progress
            && last.elapsed().as_secs() >= 60
        {
            *last = Instant::now();
            eprintln!(
                "{} {label}: step {step}, t = {time_s:.4e} s simulated, {:.0} s elapsed",
                humantime::format_rfc3339_seconds(std::time::SystemTime::now()),
                started.elapsed().as_secs_f64()
            );
        }
    }

    /// A checkpointer writing `path` for a run of `scene` (from [`scene_identity`]); the run
    /// stops with a checkpoint when `interrupted()` turns true (the Ctrl-C flag of the
    /// binary).
    pub fn new(path: PathBuf, policy: Policy, scene: Value, interrupted: fn() -> bool) -> Self {
        Self {
            path: Some(path),
            policy,
            scene,
            interrupted,
            ..Self::disabled()
        }
    }

    /// The checkpoint file (`None` when disabled).
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Reads the checkpoint of this run for the runner to resume from: refuses a bad file,
    /// one of another build (unless `allow_other_build`) or of another scene (naming the
    /// keys that differ).
    pub fn load(&mut self, allow_other_build: bool) -> Result<Header, SphError> {
        let path = self.path.clone().ok_or_else(|| {
            SphError::Material("a disabled checkpointer has no checkpoint to load".into())
        })?;
        let (h, payload) = container::read_file(&path, KIND, FORMAT_VERSION)?;
        container::check_build(&path, &h, build_fingerprint(), allow_other_build)?;
        container::check_scene(&path, &h, &self.scene)?;
        self.resume = Some(payload);
        self.wall_before = h.meta.wall_seconds;
        self.last_step = h.meta.step;
        Ok(h)
    }

    /// The loaded payload, decoded as the runner's tuple `T` (once; `None` for a fresh run).
    pub(crate) fn take_resume<T: DeserializeOwned>(&mut self) -> Result<Option<T>, SphError> {
        match (self.resume.take(), &self.path) {
            (Some(bytes), Some(path)) => Ok(Some(container::decode(path, &bytes)?)),
            _ => Ok(None),
        }
    }

    /// Puts the state of the loaded checkpoint into `sim` (see [`restore`]).
    pub(crate) fn restore<const D: usize>(
        &self,
        sim: &mut Sim<D>,
        st: SimState,
    ) -> Result<(), SphError> {
        restore(
            sim,
            st,
            self.path.as_deref().unwrap_or(Path::new(FILE_NAME)),
        )
    }

    /// Wall time of the run before this process resumed it [s].
    pub fn wall_before(&self) -> f64 {
        self.wall_before
    }

    /// Wall time of the run so far, all resumed parts together [s].
    pub fn wall_seconds(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Whether the runner must save now at `step`: `Some(true)` to save and stop
    /// (interrupt, or the testing step limit), `Some(false)` for a periodic save.
    pub(crate) fn due(&self, step: u64) -> Option<bool> {
        self.path.as_ref()?;
        let stop = (self.interrupted)() || self.policy.stop_after_steps.is_some_and(|n| step >= n);
        let periodic = self
            .policy
            .every_steps
            .is_some_and(|n| step >= self.last_step + n)
            || (self.policy.every_seconds > 0.0
                && self.last_save.elapsed().as_secs_f64() >= self.policy.every_seconds);
        (stop || periodic).then_some(stop)
    }

    /// Writes `payload` at `step` / simulated `time_s` [s]; with `stop`, then ends the run
    /// with [`SphError::Interrupted`].
    pub(crate) fn save<T: Serialize + ?Sized>(
        &mut self,
        payload: &T,
        step: u64,
        time_s: f64,
        stop: bool,
    ) -> Result<(), SphError> {
        let Some(path) = self.path.clone() else {
            return Ok(());
        };
        let t0 = Instant::now();
        let meta = Meta {
            kind: KIND.into(),
            software: format!("dustcal-sph {}", env!("CARGO_PKG_VERSION")),
            build: build_fingerprint().into(),
            step,
            time_s,
            wall_seconds: self.wall_seconds(),
            scene: self.scene.clone(),
        };
        self.last_bytes =
            container::write_file(&path, FORMAT_VERSION, &meta, payload).map_err(|source| {
                SphError::Io {
                    path: path.clone(),
                    cause: source,
                }
            })?;
        self.save_seconds += t0.elapsed().as_secs_f64();
        self.last_save = Instant::now();
        self.last_step = step;
        self.saves += 1;
        if stop {
            return Err(SphError::Interrupted {
                step,
                checkpoint: path,
            });
        }
        Ok(())
    }

    /// Deletes the checkpoint (the run finished and wrote its outputs).
    pub fn remove(&self) -> Result<(), SphError> {
        match &self.path {
            Some(p) => Ok(container::remove(p)?),
            None => Ok(()),
        }
    }
}

/// The evolving part of a [`Sim`], by reference (what a checkpoint writes).
#[derive(Serialize)]
pub struct SimStateRef<'a> {
    p: &'a Particles,
    walls: &'a [Wall],
    #[serde(with = "periodic_serde")]
    per: Periodic,
    t: f64,
    steps: u64,
    wall_work: f64,
}

/// The evolving part of a [`Sim`], owned (what a checkpoint reads; same encoding as
/// [`SimStateRef`]).
#[derive(Debug, Clone, Deserialize)]
pub struct SimState {
    /// Particles, fixed ones included.
    pub p: Particles,
    /// Walls with their current position and velocity.
    pub walls: Vec<Wall>,
    /// Periodic box (a deforming box changes its periods).
    #[serde(with = "periodic_serde")]
    pub per: Periodic,
    /// Time (s).
    pub t: f64,
    /// Steps taken.
    pub steps: u64,
    /// Work of the walls on the material (J; J/m in 2D).
    pub wall_work: f64,
}

/// The state of `sim` to checkpoint.
pub fn state_of<const D: usize>(sim: &Sim<D>) -> SimStateRef<'_> {
    SimStateRef {
        p: &sim.p,
        walls: &sim.walls,
        per: sim.per,
        t: sim.t,
        steps: sim.steps,
        wall_work: sim.wall_work,
    }
}

/// Puts a checkpointed state (read from `path`) into `sim`, which the runner built from
/// the same scene; refuses a state of another shape (particle or wall count).
pub fn restore<const D: usize>(
    sim: &mut Sim<D>,
    st: SimState,
    path: &Path,
) -> Result<(), SphError> {
    let shape = |p: &Particles, w: &[Wall]| (p.len(), p.n_free, w.len());
    if shape(&st.p, &st.walls) != shape(&sim.p, &sim.walls) {
        return Err(PersistError::refused(
            path,
            format!(
                "the checkpoint holds {:?} (particles, free particles, walls) but the scene builds {:?}: it was written by an incompatible build; delete it (or pass --fresh) to start over",
                shape(&st.p, &st.walls),
                shape(&sim.p, &sim.walls)
            ),
        )
        .into());
    }
    sim.p = st.p;
    sim.walls = st.walls;
    sim.per = st.per;
    sim.t = st.t;
    sim.steps = st.steps;
    sim.wall_work = st.wall_work;
    Ok(())
}

/// Serde of [`Periodic`] (a type of the neighbour search, which has no serde of its own).
mod periodic_serde {
    use super::Periodic;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    type Repr = ([bool; 3], [f64; 3], [f64; 3], [f64; 3]);

    pub fn serialize<S: Serializer>(p: &Periodic, s: S) -> Result<S::Ok, S::Error> {
        (p.on, p.lo, p.len, p.rate).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Periodic, D::Error> {
        let (on, lo, len, rate) = Repr::deserialize(d)?;
        Ok(Periodic { on, lo, len, rate })
    }
}

/// Serde of the committed Sirono histories of [`Particles`] as `[ρ'_0, ρ_c⁺, ρ_c⁻, K]`
/// (kg/m³, kg/m³, kg/m³, Pa) per particle.
pub(crate) mod history_serde {
    use crate::material::History;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(h: &[History], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(h.iter().map(|h| [h.rho0p, h.rho_cp, h.rho_cm, h.k]))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<History>, D::Error> {
        Ok(Vec::<[f64; 4]>::deserialize(d)?
            .into_iter()
            .map(|[rho0p, rho_cp, rho_cm, k]| History {
                rho0p,
                rho_cp,
                rho_cm,
                k,
            })
            .collect())
    }
}
