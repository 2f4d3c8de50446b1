//! Sweeps (`dustcal sweep SWEEP.toml --out DIR`): the product methods × points (target φ)
//! × variants × seeds of one experiment, run in parallel (one run per worker, each run
//! single-threaded), resumable (a run whose `summary.json` exists is done: it is written
//! atomically, last; a run with a `checkpoint.dcc` continues from it, bit for bit), and
//! aggregated into tables of mean, standard deviation and count per
//! point. Format and choices: `docs/experiments.md`.

pub mod phi_nc;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use dustcal_calibration::columns as col;
use dustcal_persist::Table;
use serde::Deserialize;
use serde_json::Value;

use crate::engine::time_step;
use crate::error::{InputError, RunError};
use crate::io::atomic::write_atomic;
use crate::material::Material;
use crate::overrides::{apply, set_path};
use crate::progress::{Mode, Progress, short_duration};
use crate::scene::{Experiment, Scene};

/// `[sweep]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepInfo {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Seeds of every point (each seed gives an independent sample).
    pub seeds: Vec<u64>,
    /// Runs in parallel (0 = one per core).
    #[serde(default)]
    pub threads: usize,
    /// The `[profiles.NAME]` to apply (e.g. "quick" or "paper"; the CLI's --profile wins).
    #[serde(default)]
    pub profile: Option<String>,
}

/// `[profiles.NAME]`: a size/speed profile applied on top of everything else.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    #[serde(default)]
    pub description: String,
    /// Replaces `[sweep] seeds`.
    #[serde(default)]
    pub seeds: Option<Vec<u64>>,
    /// Dotted-path overrides of every run.
    #[serde(default)]
    pub set: toml::Table,
    /// Dotted-path overrides of the runs of one method: `[profiles.NAME.method_set.METHOD]`.
    #[serde(default)]
    pub method_set: BTreeMap<String, toml::Table>,
    /// Dotted-path overrides of the runs of one variant: `[profiles.NAME.variant_set.VARIANT]`.
    #[serde(default)]
    pub variant_set: BTreeMap<String, toml::Table>,
    /// Keep only these methods (names of `[[methods]]`; default: all).
    #[serde(default)]
    pub methods: Option<Vec<String>>,
    /// Keep only the points with these nominal φ labels (default: all).
    #[serde(default)]
    pub points: Option<Vec<f64>>,
    /// Keep only these variants (names of `[[variants]]`; default: all).
    #[serde(default)]
    pub variants: Option<Vec<String>>,
}

impl Profile {
    fn keeps_method(&self, name: &str) -> bool {
        self.methods
            .as_ref()
            .is_none_or(|m| m.iter().any(|k| k == name))
    }
    fn keeps_point(&self, phi: f64) -> bool {
        self.points
            .as_ref()
            .is_none_or(|p| p.iter().any(|&k| (k - phi).abs() < 1e-9))
    }
    fn keeps_variant(&self, name: &str) -> bool {
        self.variants
            .as_ref()
            .is_none_or(|v| v.iter().any(|k| k == name))
    }
}

/// One target φ of a method.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// Nominal (target) φ: the label of the point; the tables report the measured φ.
    pub phi: f64,
    /// Dotted-path overrides of the scene, e.g. `{ "sample.m1" = 0.5 }`.
    #[serde(default)]
    pub set: toml::Table,
    /// Overrides under one profile only: `profile_set = { paper = { "sample.particles" = 25000 } }`.
    #[serde(default)]
    pub profile_set: BTreeMap<String, toml::Table>,
}

/// A sample method (BAM, lattice, static compaction…).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Method {
    pub name: String,
    /// Replaces the base `[sample]` table.
    #[serde(default)]
    pub sample: Option<toml::Table>,
    /// Dotted path that receives each point's φ, e.g. "sample.target_phi" or
    /// "experiment.precompact.target_phi".
    #[serde(default)]
    pub phi_path: Option<String>,
    #[serde(default)]
    pub set: toml::Table,
    pub points: Vec<Point>,
}

/// A model or setup variant (κ, m_n, m_r/m_s, radius, size, speed…).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub name: String,
    #[serde(default)]
    pub set: toml::Table,
}

/// A sweep file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    pub sweep: SweepInfo,
    /// A scene without `[scene]`: material, effects, integrator, sample, experiment, output.
    pub base: toml::Table,
    pub methods: Vec<Method>,
    #[serde(default)]
    pub variants: Vec<Variant>,
    #[serde(default)]
    pub profiles: BTreeMap<String, Profile>,
}

/// One run of a sweep.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub method: String,
    pub variant: String,
    pub phi_target: f64,
    pub seed: u64,
    /// Directory relative to the sweep output.
    pub dir: PathBuf,
    pub scene: Scene,
}

/// Options of [`run_sweep`].
#[derive(Debug, Clone, Default)]
pub struct SweepOptions {
    /// Override of `[sweep] threads`.
    pub threads: Option<usize>,
    pub quiet: bool,
    /// Stop after starting this many new runs (tests use it to stand in for a Ctrl-C).
    pub max_new_runs: Option<usize>,
    /// Label of the progress lines (default: the sweep's name).
    pub label: Option<String>,
    /// Expected wall seconds of the sweep before a run finished (the first ETA).
    pub prior_s: Option<f64>,
    /// Expected wall seconds of the work after this sweep (an overall ETA in each line).
    pub after_s: Option<f64>,
}

/// What a sweep did.
#[derive(Debug, Clone, Default)]
pub struct SweepReport {
    pub total: usize,
    pub skipped: usize,
    pub ran: usize,
    /// Grain-steps per second of the runs that ran here, summed over the workers: the
    /// queue's throughput (0 when nothing ran).
    pub grain_steps_per_second_total: f64,
    pub failed: Vec<(PathBuf, String)>,
    /// Runs stopped by Ctrl-C / SIGTERM with a checkpoint (the next sweep resumes them).
    pub interrupted: Vec<PathBuf>,
    pub tables: Vec<PathBuf>,
}

/// A filesystem-safe name.
fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

impl SweepFile {
    pub fn read(path: &Path) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError::file(path, format!("cannot read the sweep: {e}")))?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, origin: &Path) -> Result<Self, InputError> {
        let s: SweepFile = toml::from_str(text)
            .map_err(|e| InputError::file(origin, format!("not a valid sweep: {e}")))?;
        if s.sweep.seeds.is_empty() {
            return Err(InputError::invalid(
                "sweep.seeds",
                "give at least one seed, e.g. [1, 2, 3]",
            ));
        }
        if s.methods.is_empty() || s.methods.iter().any(|m| m.points.is_empty()) {
            return Err(InputError::invalid(
                "methods",
                "give at least one [[methods]] with at least one [[methods.points]]",
            ));
        }
        if let Some(p) = &s.sweep.profile
            && !s.profiles.contains_key(p)
        {
            return Err(InputError::invalid(
                "sweep.profile",
                format!(
                    "no [profiles.{p}] in the file (have: {:?})",
                    s.profiles.keys().collect::<Vec<_>>()
                ),
            ));
        }
        for (name, p) in &s.profiles {
            if let Some(k) = p
                .method_set
                .keys()
                .find(|k| !s.methods.iter().any(|m| &m.name == *k))
            {
                return Err(InputError::invalid(
                    format!("profiles.{name}.method_set.{k}"),
                    "names no [[methods]] entry",
                ));
            }
            let vs = s.variants();
            if let Some(k) = p
                .variant_set
                .keys()
                .find(|k| !vs.iter().any(|v| &v.name == *k))
            {
                return Err(InputError::invalid(
                    format!("profiles.{name}.variant_set.{k}"),
                    "names no [[variants]] entry",
                ));
            }
            if let Some(k) = p
                .methods
                .iter()
                .flatten()
                .find(|k| !s.methods.iter().any(|m| &m.name == *k))
            {
                return Err(InputError::invalid(
                    format!("profiles.{name}.methods"),
                    format!("\"{k}\" names no [[methods]] entry"),
                ));
            }
            if let Some(k) = p
                .variants
                .iter()
                .flatten()
                .find(|k| !vs.iter().any(|v| &v.name == *k))
            {
                return Err(InputError::invalid(
                    format!("profiles.{name}.variants"),
                    format!("\"{k}\" names no [[variants]] entry"),
                ));
            }
            if let Some(x) = p.points.iter().flatten().find(|&&x| {
                !s.methods
                    .iter()
                    .filter(|m| p.keeps_method(&m.name))
                    .any(|m| m.points.iter().any(|q| (q.phi - x).abs() < 1e-9))
            }) {
                return Err(InputError::invalid(
                    format!("profiles.{name}.points"),
                    format!("{x} is the φ label of no point of the kept methods"),
                ));
            }
        }
        if s.base.contains_key("scene") {
            return Err(InputError::invalid(
                "base.scene",
                "the sweep sets each run's [scene] (name and seed): remove it",
            ));
        }
        s.check_points()?;
        s.check_distinct()?;
        s.check_runs()?;
        Ok(s)
    }

    /// Every point's φ label is a filling factor in (0, 1): it names the run directories
    /// and the table rows, and `phi_path` writes it into the scene.
    fn check_points(&self) -> Result<(), InputError> {
        for m in &self.methods {
            if let Some((k, p)) = m
                .points
                .iter()
                .enumerate()
                .find(|(_, p)| !(p.phi.is_finite() && p.phi > 0.0 && p.phi < 1.0))
            {
                return Err(InputError::invalid(
                    format!("methods.{}.points[{k}].phi", m.name),
                    format!("{} is not a filling factor in (0, 1)", p.phi),
                ));
            }
        }
        Ok(())
    }

    /// Every run has a directory of its own. A seed, a method or variant name (as the
    /// directory spells it) or a point's φ label (to the three decimals of the directory
    /// name) given twice would run one directory twice and count it twice in the tables.
    fn check_distinct(&self) -> Result<(), InputError> {
        fn repeated<T: PartialEq + Clone>(v: &[T]) -> Option<T> {
            v.iter()
                .enumerate()
                .find(|(k, x)| v[..*k].contains(x))
                .map(|(_, x)| x.clone())
        }
        let twice = |key: String, what: String| {
            Err(InputError::invalid(
                key,
                format!("{what} appears twice: each run needs a directory of its own"),
            ))
        };
        if let Some(x) = repeated(&self.sweep.seeds) {
            return twice("sweep.seeds".into(), format!("seed {x}"));
        }
        for (name, p) in &self.profiles {
            if let Some(x) = p.seeds.as_deref().and_then(repeated) {
                return twice(format!("profiles.{name}.seeds"), format!("seed {x}"));
            }
        }
        let methods: Vec<String> = self.methods.iter().map(|m| slug(&m.name)).collect();
        if let Some(x) = repeated(&methods) {
            return twice("methods".into(), format!("the method directory `{x}`"));
        }
        let variants: Vec<String> = self.variants.iter().map(|v| slug(&v.name)).collect();
        if let Some(x) = repeated(&variants) {
            return twice("variants".into(), format!("the variant directory `{x}`"));
        }
        for m in &self.methods {
            let labels: Vec<String> = m.points.iter().map(|p| format!("{:.3}", p.phi)).collect();
            if let Some(x) = repeated(&labels) {
                return twice(
                    format!("methods.{}.points", m.name),
                    format!("the φ label {x}"),
                );
            }
        }
        Ok(())
    }

    /// Every run of the selected profile validates, and there is at least one.
    fn check_runs(&self) -> Result<(), InputError> {
        if self.runs()?.is_empty() {
            return Err(InputError::invalid(
                format!("profiles.{}", self.sweep.profile.as_deref().unwrap_or("-")),
                "the profile keeps no run: its methods, points or variants select nothing",
            ));
        }
        Ok(())
    }

    /// Selects the profile (None: the file's `[sweep] profile`, if any).
    pub fn with_profile(mut self, name: Option<&str>) -> Result<Self, InputError> {
        if let Some(n) = name {
            if !self.profiles.contains_key(n) {
                return Err(InputError::invalid(
                    "--profile",
                    format!(
                        "no [profiles.{n}] in the sweep (have: {:?})",
                        self.profiles.keys().collect::<Vec<_>>()
                    ),
                ));
            }
            self.sweep.profile = Some(n.to_string());
        }
        self.check_runs()?;
        Ok(self)
    }

    fn profile(&self) -> Profile {
        self.sweep
            .profile
            .as_ref()
            .and_then(|p| self.profiles.get(p))
            .cloned()
            .unwrap_or_default()
    }

    fn variants(&self) -> Vec<Variant> {
        if self.variants.is_empty() {
            vec![Variant {
                name: "default".into(),
                set: toml::Table::new(),
            }]
        } else {
            self.variants.clone()
        }
    }

    /// Every run, in the fixed order methods × points × variants × seeds.
    pub fn runs(&self) -> Result<Vec<RunSpec>, InputError> {
        let mut out = Vec::new();
        let prof = self.profile();
        let seeds = prof
            .seeds
            .clone()
            .unwrap_or_else(|| self.sweep.seeds.clone());
        for m in self.methods.iter().filter(|m| prof.keeps_method(&m.name)) {
            for p in m.points.iter().filter(|p| prof.keeps_point(p.phi)) {
                for v in self
                    .variants()
                    .into_iter()
                    .filter(|v| prof.keeps_variant(&v.name))
                {
                    for &seed in &seeds {
                        let label = format!("{:.3}", p.phi);
                        let name = format!("{}/{}/phi{}/s{}", m.name, v.name, label, seed);
                        let mut t = self.base.clone();
                        if let Some(s) = &m.sample {
                            t.insert("sample".into(), toml::Value::Table(s.clone()));
                        }
                        if let Some(path) = &m.phi_path {
                            set_path(&mut t, path, toml::Value::Float(p.phi))?;
                        }
                        apply(&mut t, &m.set)?;
                        apply(&mut t, &p.set)?;
                        apply(&mut t, &v.set)?;
                        apply(&mut t, &prof.set)?;
                        if let Some(ms) = prof.method_set.get(&m.name) {
                            apply(&mut t, ms)?;
                        }
                        if let Some(vs) = prof.variant_set.get(&v.name) {
                            apply(&mut t, vs)?;
                        }
                        if let Some(ps) = self
                            .sweep
                            .profile
                            .as_ref()
                            .and_then(|n| p.profile_set.get(n))
                        {
                            apply(&mut t, ps)?;
                        }
                        let mut info = toml::Table::new();
                        info.insert("name".into(), toml::Value::String(name.clone()));
                        info.insert("seed".into(), toml::Value::Integer(seed as i64));
                        t.insert("scene".into(), toml::Value::Table(info));
                        let scene: Scene = toml::Value::Table(t).try_into().map_err(|e| {
                            InputError::invalid(
                                format!("run {name}"),
                                format!("not a valid scene: {e}"),
                            )
                        })?;
                        scene.validate().map_err(|e| {
                            InputError::invalid(format!("run {name}"), e.to_string())
                        })?;
                        check_run_start(&scene).map_err(|e| {
                            InputError::invalid(format!("run {name}"), e.to_string())
                        })?;
                        let dir = PathBuf::from("runs")
                            .join(slug(&m.name))
                            .join(slug(&v.name))
                            .join(format!("phi{label}_s{seed}"));
                        out.push(RunSpec {
                            method: m.name.clone(),
                            variant: v.name.clone(),
                            phi_target: p.phi,
                            seed,
                            dir,
                            scene,
                        });
                    }
                }
            }
        }
        Ok(out)
    }

    /// `tensile`, `shear`, `compression` (or `other`): the experiment of its runs.
    pub fn kind(&self) -> &'static str {
        match self
            .runs()
            .ok()
            .and_then(|r| r.first().map(|r| r.scene.experiment.clone()))
        {
            Some(Experiment::Tensile(_)) => "tensile",
            Some(Experiment::Shear(_)) => "shear",
            Some(Experiment::Compression(_)) => "compression",
            _ => "other",
        }
    }
}

/// The checks a run makes of its scene before it builds anything
/// (`run::run_scene_with`): the material, Δt against the spring periods and the sample
/// generator's parameters. A sweep makes them when it expands, so that a run that would
/// fail at its start stops the sweep before any run starts.
fn check_run_start(scene: &Scene) -> Result<(), InputError> {
    let material = Material::new(scene.material.clone())?;
    time_step(&material, scene.integrator.dt_fraction)?;
    if let Some(g) = &scene.sample {
        g.validate(&material)?;
    }
    Ok(())
}

/// Whether a run is done: its summary exists and parses, and the resolved scene written
/// beside it (if any: runs of older builds have none) is the scene the sweep asks for now. A
/// run whose scene changed (an edited sweep file) is run again. The stored scene is read
/// back and resolved with this build's defaults before the comparison, so a build that adds
/// a setting (written into every resolved scene with its default) does not rerun finished
/// runs whose scene it leaves as it was.
pub fn run_is_done(dir: &Path, scene: &Scene) -> bool {
    let finished = std::fs::read(dir.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
        .is_some();
    let path = dir.join(crate::run::SCENE_FILE);
    finished
        && match std::fs::read_to_string(&path) {
            Ok(t) => {
                let now = crate::run::resolved_scene_text(scene);
                Some(&t) == now.as_ref()
                    || Scene::parse(&t, &path)
                        .ok()
                        .and_then(|stored| crate::run::resolved_scene_text(&stored))
                        == now
            }
            Err(_) => true,
        }
}

/// Runs (or resumes) a sweep into `out` and writes its tables (checkpoints every 5
/// minutes of wall time).
pub fn run_sweep(
    file: &SweepFile,
    out: &Path,
    opts: &SweepOptions,
) -> Result<SweepReport, RunError> {
    run_sweep_with(file, out, opts, crate::checkpoint::Policy::default())
}

/// Runs (or resumes) a sweep with the given checkpoint policy for each run; a run with a
/// checkpoint in its directory continues from it, bit for bit.
pub fn run_sweep_with(
    file: &SweepFile,
    out: &Path,
    opts: &SweepOptions,
    checkpoint: crate::checkpoint::Policy,
) -> Result<SweepReport, RunError> {
    let mut r = run_sweeps(&[SweepJob::of(file, out.to_path_buf())?], opts, checkpoint)?;
    Ok(r.remove(0))
}

/// One batch of runs of [`run_sweeps`]: the runs, their output directory, the name in
/// progress lines, and the sweep file whose tables are written after them (none for a run
/// list built elsewhere, e.g. the ladders of an accuracy study).
pub struct SweepJob<'a> {
    pub file: Option<&'a SweepFile>,
    pub runs: Vec<RunSpec>,
    pub out: PathBuf,
    pub label: String,
}

impl<'a> SweepJob<'a> {
    /// The runs of a sweep file, tabled after they ran.
    pub fn of(file: &'a SweepFile, out: PathBuf) -> Result<Self, InputError> {
        Ok(Self {
            file: Some(file),
            runs: file.runs()?,
            out,
            label: file.sweep.name.clone(),
        })
    }
}

/// Runs (or resumes) several sweeps from one queue of runs, so that the workers stay busy
/// across the end of one sweep and the start of the next; then writes each sweep's tables
/// and `sweep.json`. The workers take `opts.threads` (default: the first file's `threads`;
/// 0 = one per core). A run that cannot write because the file system is full or
/// read-only (or a file passes the size limit) stops the sweep: no further run starts, no
/// table is written, and the error names the file, says what to do and that the finished
/// runs are kept.
pub fn run_sweeps(
    jobs: &[SweepJob<'_>],
    opts: &SweepOptions,
    checkpoint: crate::checkpoint::Policy,
) -> Result<Vec<SweepReport>, RunError> {
    let io = |p: &Path, e: std::io::Error| RunError::Io {
        path: p.to_path_buf(),
        source: e,
    };
    // One process at a time in each sweep directory; each run also locks its own.
    let mut locks = Vec::new();
    let mut all_runs = Vec::new();
    for j in jobs {
        std::fs::create_dir_all(&j.out).map_err(|e| io(&j.out, e))?;
        locks.push(
            dustcal_persist::RunLock::acquire(&j.out)
                .map_err(|e| InputError::invalid("--out", e.to_string()))?,
        );
        all_runs.push(j.runs.clone());
    }
    // The queue: every unfinished run, sweep after sweep, each tagged with its sweep.
    let mut todo: Vec<(usize, &RunSpec)> = Vec::new();
    let mut skipped = vec![0usize; jobs.len()];
    for (k, (j, runs)) in jobs.iter().zip(&all_runs).enumerate() {
        for r in runs {
            if run_is_done(&j.out.join(&r.dir), &r.scene) {
                skipped[k] += 1;
            } else {
                todo.push((k, r));
            }
        }
    }
    if let Some(n) = opts.max_new_runs {
        todo.truncate(n);
    }
    let total: usize = all_runs.iter().map(Vec::len).sum();
    let skipped_all: usize = skipped.iter().sum();
    // Runs side by side (0 = as many as the global pool has threads, one per core).
    let threads = match opts.threads.unwrap_or_else(|| {
        jobs.first()
            .and_then(|j| j.file)
            .map_or(0, |f| f.sweep.threads)
    }) {
        0 => rayon::current_num_threads(),
        n => n,
    };
    let label = opts.label.clone().unwrap_or_else(|| {
        jobs.iter()
            .map(|j| j.label.as_str())
            .collect::<Vec<_>>()
            .join(" + ")
    });
    let pb = Progress::new(
        label,
        total as u64,
        skipped_all as u64,
        Mode::auto(opts.quiet),
    );
    pb.set_prior(opts.prior_s);
    pb.set_after(opts.after_s);
    pb.line(&format!(
        "{} runs to do, {skipped_all} already done, {threads} side by side",
        todo.len()
    ));
    let t0 = Instant::now();
    let ran: Vec<AtomicUsize> = jobs.iter().map(|_| AtomicUsize::new(0)).collect();
    let failed = std::sync::Mutex::new(vec![Vec::new(); jobs.len()]);
    let interrupted = std::sync::Mutex::new(vec![Vec::new(); jobs.len()]);
    let run_opts = crate::run::RunOptions {
        quiet: true,
        checkpoint,
        // A run interrupted in an earlier sweep continues from its checkpoint.
        resume: crate::run::Resume::IfPresent,
        allow_other_build: false,
    };
    // Grain-steps of the runs that ran here, per sweep (the sweep's throughput over all its
    // workers: `grain_steps_per_second_total` in sweep.json).
    let grain_steps: Vec<AtomicU64> = jobs.iter().map(|_| AtomicU64::new(0)).collect();
    // Runs in flight now and at most (`runs_in_flight_max` in sweep.json).
    let (in_flight, in_flight_max) = (AtomicUsize::new(0), AtomicUsize::new(0));
    // The first write that failed because the file system is full or read-only (or the file
    // passed the size limit): (sweep, file, error). No run starts after it, since each
    // would compute up to its first write and fail the same way.
    let storage = std::sync::Mutex::new(None::<(usize, PathBuf, std::io::Error)>);
    let storage_failed = std::sync::atomic::AtomicBool::new(false);
    let run_one = |k: usize, r: &RunSpec| {
        if crate::checkpoint::interrupted() || storage_failed.load(Ordering::SeqCst) {
            // Ctrl-C, or a full or read-only file system: start nothing new; the runs in
            // flight write their checkpoints (or fail at their next write).
            return;
        }
        let now = in_flight.fetch_add(1, Ordering::SeqCst) + 1;
        in_flight_max.fetch_max(now, Ordering::SeqCst);
        let unit = pb.begin();
        let dir = jobs[k].out.join(&r.dir);
        // Each run single-threaded: the engine's sums do not depend on the thread count.
        let result = crate::engine::parallel::pool_of(1, "sweep.threads")
            .map_err(|e| e.to_string())
            .and_then(|p| {
                p.install(
                    || match crate::run::run_scene_with(&r.scene, &dir, &run_opts) {
                        Err(RunError::Interrupted { .. }) => Ok(false),
                        Err(e) => {
                            if let RunError::Io { path, source } = &e
                                && storage_is_unusable(source.kind())
                            {
                                storage_failed.store(true, Ordering::SeqCst);
                                let copy = std::io::Error::new(source.kind(), source.to_string());
                                storage.lock().expect("no poisoned lock").get_or_insert((
                                    k,
                                    path.clone(),
                                    copy,
                                ));
                            }
                            Err(e.to_string())
                        }
                        Ok(_) => Ok(true),
                    },
                )
            });
        let finished = matches!(result, Ok(true));
        match result {
            Ok(true) => {
                // A run that failed before and finished now: its old error no longer holds.
                let _ = std::fs::remove_file(dir.join("error.txt"));
                ran[k].fetch_add(1, Ordering::Relaxed);
            }
            Ok(false) => {
                interrupted.lock().expect("no poisoned lock")[k].push(r.dir.clone());
            }
            Err(e) => {
                let _ = std::fs::create_dir_all(&dir);
                let _ = write_atomic(&dir.join("error.txt"), e.as_bytes());
                failed.lock().expect("no poisoned lock")[k].push((r.dir.clone(), e));
            }
        }
        in_flight.fetch_sub(1, Ordering::SeqCst);
        let summary = std::fs::read(dir.join("summary.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok());
        if finished && let Some(v) = &summary {
            // Grain-steps of the experiment (the sample build's steps are not counted).
            let gs = num(v, "particles") * num(v, "steps");
            if gs.is_finite() && gs > 0.0 {
                grain_steps[k].fetch_add(gs as u64, Ordering::Relaxed);
            }
        }
        let wall = summary.map(|v| num(&v, "wall_seconds"));
        let name = format!("{}/{}", jobs[k].label, r.dir.display());
        match wall {
            Some(w) => pb.end(unit, true, &format!("{name} done in {}", short_duration(w))),
            None => pb.end(unit, false, &format!("{name} stopped")),
        }
    };
    // Each run on a plain thread with a one-thread pool of its own. (A rayon worker that
    // waits for a nested pool steals further runs meanwhile: with `threads = 1` three runs
    // were in flight at once, and their wall times overlapped.)
    let next = AtomicUsize::new(0);
    crate::progress::with_heartbeat(&pb, std::time::Duration::from_secs(60), || {
        std::thread::scope(|s| -> Result<(), RunError> {
            for w in 0..threads.min(todo.len()) {
                std::thread::Builder::new()
                    .name(format!("sweep-{w}"))
                    .spawn_scoped(s, || {
                        while let Some(&(k, r)) = todo.get(next.fetch_add(1, Ordering::Relaxed)) {
                            run_one(k, r);
                        }
                    })
                    .map_err(|e| {
                        InputError::invalid(
                            "sweep.threads",
                            format!("cannot start {threads} run threads ({e}): use fewer"),
                        )
                    })?;
            }
            Ok(())
        })
    })?;
    pb.finish("");
    // Stopped by a full or read-only file system: no tables (they are written when the
    // sweep completes); the finished runs stay, and the same command resumes the others.
    if let Some((k, path, source)) = storage.into_inner().expect("no poisoned lock") {
        let kept = skipped[k] + ran[k].load(Ordering::Relaxed);
        return Err(RunError::Io {
            path,
            source: std::io::Error::new(
                source.kind(),
                format!(
                    "{source}; the sweep stopped before starting its other runs: its {kept} finished run(s) are kept in {}, and the same command skips them and resumes the rest",
                    jobs[k].out.display()
                ),
            ),
        });
    }
    let mut failed = failed.into_inner().expect("no poisoned lock");
    let mut interrupted = interrupted.into_inner().expect("no poisoned lock");
    let mut reports = Vec::new();
    // The queue's throughput over every worker: the runs' grain-steps over the wall time of
    // this invocation (the same figure in each sweep of the queue; sample builds in the
    // wall time, not in the grain-steps).
    let ran_grain_steps: u64 = grain_steps.iter().map(|g| g.load(Ordering::Relaxed)).sum();
    let total_rate = ran_grain_steps as f64 / t0.elapsed().as_secs_f64().max(1e-9);
    for (k, j) in jobs.iter().enumerate() {
        let runs = &all_runs[k];
        let mut f = std::mem::take(&mut failed[k]);
        f.sort();
        let mut it = std::mem::take(&mut interrupted[k]);
        it.sort();
        let tables = match j.file {
            Some(f) => write_tables(f, runs, &j.out)?,
            None => Vec::new(),
        };
        let log = serde_json::json!({
            "sweep": j.label,
            "profile": j.file.and_then(|f| f.sweep.profile.clone()),
            "runs_total": runs.len(),
            "runs_skipped_done": skipped[k],
            "runs_ran": ran[k].load(Ordering::Relaxed),
            "runs_failed": f.iter().map(|(d, e)| serde_json::json!({"dir": d, "error": e})).collect::<Vec<_>>(),
            "runs_interrupted": it,
            "wall_seconds": t0.elapsed().as_secs_f64(),
            "grain_steps_ran": grain_steps[k].load(Ordering::Relaxed),
            "grain_steps_per_second_total": total_rate,
            "sweeps_in_queue": jobs.len(),
            "threads": threads,
            "runs_in_flight_max": in_flight_max.load(Ordering::SeqCst),
            "dustcal_version": env!("CARGO_PKG_VERSION"),
            "build_fingerprint": crate::checkpoint::build_fingerprint(),
        });
        write_atomic(
            &j.out.join("sweep.json"),
            serde_json::to_string_pretty(&log).expect("json").as_bytes(),
        )
        .map_err(|e| io(&j.out.join("sweep.json"), e))?;
        reports.push(SweepReport {
            total: runs.len(),
            skipped: skipped[k],
            ran: ran[k].load(Ordering::Relaxed),
            grain_steps_per_second_total: total_rate,
            failed: f,
            interrupted: it,
            tables,
        });
    }
    drop(locks);
    Ok(reports)
}

/// Whether a write that failed with `kind` fails for every run of a sweep alike: the file
/// system is full, over its quota or read-only, or the file passed the size limit.
fn storage_is_unusable(kind: std::io::ErrorKind) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        kind,
        K::StorageFull | K::QuotaExceeded | K::FileTooLarge | K::ReadOnlyFilesystem
    )
}

/// Mean, sample standard deviation (0 for one value) and count of the finite values.
pub fn mean_std(v: &[f64]) -> (f64, f64, usize) {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN, 0);
    }
    let m = v.iter().sum::<f64>() / n as f64;
    let s = if n > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    (m, s, n)
}

fn num(s: &Value, k: &str) -> f64 {
    match s.get(k) {
        Some(Value::Bool(b)) => *b as u8 as f64,
        Some(v) => v.as_f64().unwrap_or(f64::NAN),
        None => f64::NAN,
    }
}

type Key = (usize, String, String);
/// (method index, method, variant, φ grid value as bits).
type GridKey = (usize, String, String, u64);

/// Writes the tables of `file`'s `runs` in `out` from the summaries on disk: what a local
/// sweep writes after its runs, and a campaign's collect (the same bytes from the same
/// summaries).
pub fn write_sweep_tables(
    file: &SweepFile,
    runs: &[RunSpec],
    out: &Path,
) -> Result<Vec<PathBuf>, RunError> {
    write_tables(file, runs, out)
}

/// Writes the tables from the summaries on disk (so a resumed sweep gives the same bytes).
fn write_tables(file: &SweepFile, runs: &[RunSpec], out: &Path) -> Result<Vec<PathBuf>, RunError> {
    let kind = file.kind();
    let summaries: Vec<Option<Value>> = runs
        .iter()
        .map(|r| {
            std::fs::read(out.join(&r.dir).join("summary.json"))
                .ok()
                .and_then(|b| serde_json::from_slice(&b).ok())
        })
        .collect();
    // What every table of the sweep says of itself (its sidecar, `docs/outputs.md`).
    let table = |columns: &[&str], what: &str| {
        let mut t = Table::new(columns);
        t.describe(format!(
            "dustcal sweep '{}' ({kind}), profile {}",
            file.sweep.name,
            file.sweep.profile.as_deref().unwrap_or("-")
        ));
        t.describe(file.sweep.description.replace('\n', " "));
        t.describe(what);
        t.meta
            .insert("sweep".into(), Value::from(file.sweep.name.clone()));
        t.meta.insert("kind".into(), Value::from(kind));
        t.meta.insert(
            "profile".into(),
            file.sweep.profile.clone().map_or(Value::Null, Value::from),
        );
        t.meta.insert(
            "dustcal_version".into(),
            Value::from(env!("CARGO_PKG_VERSION")),
        );
        t
    };
    let mut written = Vec::new();
    let mut write = |name: &str, t: Table| -> Result<(), RunError> {
        let p = out.join(name);
        t.write(&p).map_err(|e| RunError::Io {
            path: p.clone(),
            source: e,
        })?;
        written.push(p);
        Ok(())
    };
    let cell = |v: f64| format!("{v}");
    // Per-run table.
    let mut per = table(
        &col::RUNS_TABLE,
        "one row per finished run: phi = bulk filling factor (2r inset; final box φ for compression), n_c = initial coordination number, strength_Pa = the run's strength, rupture_at_plate = 1 when the rupture sat at a plate",
    );
    let skey = match kind {
        "tensile" => "tensile_strength_Pa",
        "shear" => "shear_strength_Pa",
        _ => "final_pressure_Pa",
    };
    for (r, s) in runs.iter().zip(&summaries) {
        if let Some(s) = s {
            let phi = if kind == "compression" {
                num(s, "filling_factor_final")
            } else {
                num(s, "filling_factor")
            };
            per.push(vec![
                r.method.clone(),
                r.variant.clone(),
                cell(r.phi_target),
                r.seed.to_string(),
                cell(phi),
                cell(num(s, "coordination_number")),
                cell(num(s, skey)),
                cell(num(s, "peak_displacement_um")),
                cell(num(s, "plate_spread_rel")),
                cell(num(s, "rupture_at_plate")),
                cell(num(s, "contacts_broken")),
                cell(num(s, "dissipated_total_J")),
                cell(num(s, "particles")),
                r.dir.display().to_string(),
            ]);
        }
    }
    write("runs.csv", per)?;
    if kind == "compression" {
        // One row per (method, variant, φ grid value), over seeds.
        let mut groups: BTreeMap<GridKey, Vec<(f64, f64)>> = BTreeMap::new();
        for (r, s) in runs.iter().zip(&summaries) {
            let Some(s) = s else { continue };
            let mi = file
                .methods
                .iter()
                .position(|m| m.name == r.method)
                .unwrap_or(0);
            if let (Some(Value::Object(at)), nc) = (
                s.get("compressive_strength_Pa_at"),
                s.get("coordination_number_at"),
            ) {
                for (g, v) in at {
                    let phi: f64 = g.parse().unwrap_or(f64::NAN);
                    let ncv = nc
                        .and_then(|n| n.get(g))
                        .and_then(Value::as_f64)
                        .unwrap_or(f64::NAN);
                    groups
                        .entry((mi, r.method.clone(), r.variant.clone(), phi.to_bits()))
                        .or_default()
                        .push((v.as_f64().unwrap_or(f64::NAN), ncv));
                }
            }
        }
        let mut t = table(
            &col::COMPRESSION_TABLE,
            "Σ(φ): top-wall pressure along the loading curve resampled on the φ grid (φ = φ_box), mean over runs; *_std = sample standard deviation; sigma_sph_Pa = the SPH compressive law at that φ",
        );
        let mut rows: Vec<_> = groups.into_iter().collect();
        rows.sort_by(|a, b| {
            (a.0.0, &a.0.2, f64::from_bits(a.0.3))
                .partial_cmp(&(b.0.0, &b.0.2, f64::from_bits(b.0.3)))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        for ((_, method, variant, phi), vals) in rows {
            let phi = f64::from_bits(phi);
            let (sm, ss, n) = mean_std(&vals.iter().map(|v| v.0).collect::<Vec<_>>());
            let (nm, _, _) = mean_std(&vals.iter().map(|v| v.1).collect::<Vec<_>>());
            t.push(vec![
                method,
                variant,
                cell(phi),
                "0".into(),
                cell(nm),
                cell(sm),
                cell(ss),
                n.to_string(),
                cell(crate::experiment::compression::sigma_sph_pa(phi)),
            ]);
        }
        write("compression.csv", t)?;
        return Ok(written);
    }
    // Tensile / shear: one row per (method, point, variant).
    let mut groups: BTreeMap<Key, (f64, Vec<&Value>)> = BTreeMap::new();
    for (r, s) in runs.iter().zip(&summaries) {
        let mi = file
            .methods
            .iter()
            .position(|m| m.name == r.method)
            .unwrap_or(0);
        let pi = file.methods[mi]
            .points
            .iter()
            .position(|p| p.phi == r.phi_target)
            .unwrap_or(0);
        let vi = file
            .variants()
            .iter()
            .position(|v| v.name == r.variant)
            .unwrap_or(0);
        let e = groups
            .entry((
                mi * 1_000_000 + vi * 1000 + pi,
                r.method.clone(),
                r.variant.clone(),
            ))
            .or_insert((r.phi_target, Vec::new()));
        if let Some(s) = s {
            e.1.push(s);
        }
    }
    let col = |v: &[&Value], k: &str| mean_std(&v.iter().map(|s| num(s, k)).collect::<Vec<_>>());
    let mut rows = Vec::new();
    for ((_, method, variant), (target, vals)) in &groups {
        if vals.is_empty() {
            continue;
        }
        let (phi, phi_s, _) = col(vals, "filling_factor");
        let (nc, nc_s, _) = col(vals, "coordination_number");
        let (st, st_s, n) = col(vals, skey);
        let (pd, pd_s, _) = col(vals, "peak_displacement_um");
        let (sp, _, _) = col(vals, "plate_spread_rel");
        let at_plate = vals
            .iter()
            .filter(|s| s.get("rupture_at_plate").and_then(Value::as_bool) == Some(true))
            .count();
        rows.push((
            method.clone(),
            variant.clone(),
            *target,
            phi,
            phi_s,
            nc,
            nc_s,
            st,
            st_s,
            n,
            pd,
            pd_s,
            sp,
            at_plate,
        ));
    }
    let units = "phi = bulk filling factor (2r inset), n_c = initial coordination number, strength_Pa = mean over runs of each run's peak, *_std = sample standard deviation, runs = count, plate_spread_rel = |top − bottom| / mean of the plate peaks, rupture_at_plate_runs = runs whose rupture sat at a plate";
    let mut t = table(&col::STRENGTH_TABLE, units);
    for r in &rows {
        t.push(vec![
            r.0.clone(),
            r.1.clone(),
            cell(r.2),
            cell(r.3),
            cell(r.4),
            cell(r.5),
            cell(r.6),
            cell(r.7),
            cell(r.8),
            r.9.to_string(),
            cell(r.10),
            cell(r.11),
            cell(r.12),
            r.13.to_string(),
        ]);
    }
    write(&format!("{kind}.csv"), t)?;
    // Strength against the initial coordination number ([P] Fig. 7), sorted by n_c per method/variant.
    let mut v = table(&col::VS_NC_TABLE, units);
    let mut by_nc = rows.clone();
    by_nc.sort_by(|a, b| (&a.0, &a.1).cmp(&(&b.0, &b.1)).then(a.5.total_cmp(&b.5)));
    for r in &by_nc {
        v.push(vec![
            r.0.clone(),
            r.1.clone(),
            cell(r.5),
            cell(r.6),
            cell(r.7),
            cell(r.8),
            r.9.to_string(),
            cell(r.3),
            cell(r.4),
        ]);
    }
    write(&format!("{kind}_vs_nc.csv"), v)?;
    Ok(written)
}
