//! SPH bases of an accuracy study: a scene of the SPH solver (`sph_scene`) measured by one
//! summary key (`observable`), with the knob's dotted keys set in the scene (`numerics.dx_m`,
//! `numerics.kernel`, `numerics.artificial_stress`, ...). The seeds are the seeds of the
//! lattice jitter (`numerics.seed`), so independent samples need `numerics.jitter > 0`; the
//! trajectory-scatter twin runs with the Courant factor times (1 − perturbation).
//!
//! A run that the solver stops as unstable (time-step collapse, a non-finite state, a
//! density out of range) is a result of the rung, not an error of the study: it leaves
//! `failed.json` with the solver's message, counts as finished, and the rung's verdict says
//! how many of its runs failed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use super::Base;
use crate::error::InputError;
use crate::progress::{Mode, Progress, short_duration, with_heartbeat};
use dustcal_sph::scene_file::Scene;

/// What an unstable run leaves instead of `summary.json`.
pub const FAILED_FILE: &str = "failed.json";

/// The scene of an SPH base, read and overridden by the base's `set`.
#[derive(Debug, Clone)]
pub struct BaseScene {
    origin: String,
    table: toml::Table,
}

/// One distinct SPH run of the study.
#[derive(Debug, Clone)]
pub struct SphRun {
    pub scene: Scene,
    /// The resolved scene (defaults filled in) as TOML: equal text, equal run.
    text: String,
}

impl SphRun {
    /// A short stable hash of the resolved scene (the run directory).
    pub fn key(&self) -> String {
        format!("{:016x}", dustcal_persist::fnv1a64(self.text.as_bytes()))
    }
}

fn parse(t: &toml::Table, origin: &str, field: &str) -> Result<Scene, InputError> {
    let text = toml::to_string(t)
        .map_err(|e| InputError::invalid(field, format!("scene does not serialise: {e}")))?;
    Scene::parse(&text, origin).map_err(|e| InputError::invalid(field, e.to_string()))
}

impl BaseScene {
    /// Reads `base.sph_scene` and applies `base.set`; with more than one seed the scene must
    /// jitter its lattice, else every seed is the same run.
    pub fn load(name: &str, base: &Base, seeds: usize) -> Result<Self, InputError> {
        let path = base.sph_scene.as_ref().expect("an SPH base");
        let field = format!("bases.{name}.sph_scene");
        let text = std::fs::read_to_string(path).map_err(|e| {
            InputError::invalid(&field, format!("cannot read {} ({e})", path.display()))
        })?;
        let mut table: toml::Table = toml::from_str(&text)
            .map_err(|e| InputError::invalid(&field, format!("{}: {e}", path.display())))?;
        crate::overrides::apply(&mut table, &base.set)?;
        let origin = path.display().to_string();
        let sc = parse(&table, &origin, &format!("bases.{name}"))?;
        if seeds > 1 && sc.numerics.jitter <= 0.0 {
            return Err(InputError::invalid(
                format!("bases.{name}.set"),
                "the seeds of an SPH base seed the lattice jitter, and this scene has none: \
                 every seed would be the same run; add \"numerics.jitter\" = 0.01",
            ));
        }
        Ok(Self { origin, table })
    }

    /// The run of this scene with the knob's `sets`, the jitter `seed` and, for the
    /// trajectory-scatter twin, the Courant factor times (1 − `perturbation`).
    pub fn scene(
        &self,
        sets: &[(String, toml::Value)],
        seed: u64,
        perturbation: Option<f64>,
        field: &str,
    ) -> Result<SphRun, InputError> {
        let mut t = self.table.clone();
        for (k, v) in sets {
            crate::overrides::set_path(&mut t, k, v.clone())?;
        }
        crate::overrides::set_path(&mut t, "numerics.seed", toml::Value::Integer(seed as i64))?;
        let mut sc = parse(&t, &self.origin, field)?;
        if let Some(p) = perturbation {
            let cfl = sc.numerics.cfl * (1.0 - p);
            crate::overrides::set_path(&mut t, "numerics.cfl", toml::Value::Float(cfl))?;
            sc = parse(&t, &self.origin, field)?;
        }
        let text = toml::to_string(&sc)
            .map_err(|e| InputError::invalid(field, format!("scene does not serialise: {e}")))?;
        Ok(SphRun { scene: sc, text })
    }
}

/// Is the run in `dir` finished (measured, or stopped as unstable)?
pub fn finished(dir: &Path) -> bool {
    dir.join("summary.json").exists() || dir.join(FAILED_FILE).exists()
}

/// Runs every unfinished SPH run under `root` (`DIR/runs`), `threads` side by side (0 = one
/// per core), each on one thread so that its wall time is its CPU time. Returns the number
/// of runs run now and the number left unfinished by Ctrl-C / SIGTERM (the SPH runs of a
/// study take minutes at most: they stop between runs and rerun whole).
pub fn run_all(
    runs: &BTreeMap<PathBuf, SphRun>,
    root: &Path,
    threads: usize,
    mode: Mode,
    label: &str,
) -> anyhow::Result<(usize, usize)> {
    let todo: Vec<(&PathBuf, &SphRun)> = runs
        .iter()
        .filter(|(d, _)| !finished(&root.join(d)))
        .collect();
    if todo.is_empty() {
        return Ok((0, 0));
    }
    let p = Progress::new(
        format!("{label} SPH"),
        runs.len() as u64,
        (runs.len() - todo.len()) as u64,
        mode,
    );
    p.line(&format!(
        "{} SPH runs to do, {} already done",
        todo.len(),
        runs.len() - todo.len()
    ));
    let workers = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    }
    .min(todo.len());
    // Plain worker threads pulling runs from one queue, each run on a rayon pool of one
    // thread: a waiting rayon worker would steal the next run into its own stack and the
    // wall time of the first would include the second.
    let next = AtomicUsize::new(0);
    let left = AtomicUsize::new(0);
    let first_error: std::sync::Mutex<Option<anyhow::Error>> = std::sync::Mutex::new(None);
    let one_run = |rel: &PathBuf, run: &SphRun| -> anyhow::Result<()> {
        let dir = root.join(rel);
        let u = p.begin();
        let one = crate::engine::parallel::pool_of(1, "study.threads")?;
        let what = match one.install(|| dustcal_sph::runners::run(&run.scene, Some(&dir))) {
            Ok(res) => {
                dustcal_sph::cli::write_run(&dir, &res, &run.scene)?;
                let wall = res
                    .summary
                    .get("wall_seconds")
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(f64::NAN);
                format!("{} done in {}", rel.display(), short_duration(wall))
            }
            Err(e) => {
                std::fs::create_dir_all(&dir)?;
                dustcal_persist::write_atomic(&dir.join("scene.toml"), run.text.as_bytes())?;
                let j = serde_json::json!({ "error": e.to_string() });
                dustcal_persist::write_atomic(
                    &dir.join(FAILED_FILE),
                    serde_json::to_string_pretty(&j)?.as_bytes(),
                )?;
                format!("{} unstable: {e}", rel.display())
            }
        };
        p.end(u, true, &what);
        Ok(())
    };
    with_heartbeat(&p, Duration::from_secs(60), || {
        std::thread::scope(|sc| {
            for _ in 0..workers {
                sc.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((rel, run)) = todo.get(i) else { break };
                        let failed = first_error
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .is_some();
                        if failed || crate::checkpoint::interrupted() {
                            left.fetch_add(1, Ordering::Relaxed);
                            continue;
                        }
                        if let Err(e) = one_run(rel, run) {
                            left.fetch_add(1, Ordering::Relaxed);
                            first_error
                                .lock()
                                .unwrap_or_else(|e| e.into_inner())
                                .get_or_insert(e);
                        }
                    }
                });
            }
        });
    });
    if let Some(e) = first_error.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    p.finish("");
    let left = left.into_inner();
    Ok((todo.len() - left, left))
}

/// The solver's message of a failed run in `dir`, if it failed.
pub fn failure(dir: &Path) -> Option<String> {
    let b = std::fs::read(dir.join(FAILED_FILE)).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&b).ok()?;
    Some(
        v.get("error")
            .and_then(serde_json::Value::as_str)
            .unwrap_or("unstable")
            .to_string(),
    )
}
