//! Command-line entry points, wired by the `dustcal` binary as
//! `dustcal sph SCENE.toml --out DIR` and `dustcal sph compare SCENE.toml --models A,B --out DIR`.
//!
//! Both lock their output directory (`DIR/.dustcal.lock`: one process at a time). A scene
//! run checkpoints (`DIR/checkpoint.dcc`, docs/checkpoints.md) and resumes with
//! `--resume`; `compare` does not checkpoint (rerun it whole).

use crate::checkpoint::{self, Checkpointer, Policy};
use crate::error::SphError;
use crate::material::ShearModel;
use crate::output::write_atomic;
use crate::runners::{RunResult, run, run_with};
use crate::scene_file::Scene;
use anyhow::{Context, bail};
use dustcal_persist::RunLock;
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// Checkpoint and resume flags of `dustcal sph SCENE` (docs/checkpoints.md).
#[derive(clap::Args, Debug, Clone)]
pub struct CheckpointFlags {
    /// Write a checkpoint every this many seconds of wall time (0 = only on Ctrl-C).
    #[arg(long, value_name = "SECONDS", default_value_t = checkpoint::DEFAULT_EVERY_SECONDS)]
    pub checkpoint_every: f64,
    /// Also write one every N steps (testing).
    #[arg(long, value_name = "N", hide = true)]
    pub checkpoint_every_steps: Option<u64>,
    /// Continue the interrupted run from DIR/checkpoint.dcc (bit-identical result).
    #[arg(long, conflicts_with = "fresh")]
    pub resume: bool,
    /// Discard a checkpoint in DIR and start the run over.
    #[arg(long)]
    pub fresh: bool,
    /// With --resume: accept a checkpoint written by another build of dustcal (the result
    /// is then not guaranteed to be bit-identical).
    #[arg(long, requires = "resume")]
    pub allow_other_build: bool,
}

impl Default for CheckpointFlags {
    fn default() -> Self {
        Self {
            checkpoint_every: checkpoint::DEFAULT_EVERY_SECONDS,
            checkpoint_every_steps: None,
            resume: false,
            fresh: false,
            allow_other_build: false,
        }
    }
}

impl CheckpointFlags {
    /// The checkpoint policy these flags ask for.
    pub fn policy(&self) -> Policy {
        Policy {
            every_seconds: self.checkpoint_every,
            every_steps: self.checkpoint_every_steps,
            stop_after_steps: None,
        }
    }
}

/// `dustcal sph SCENE.toml --out DIR`: run one SPH scene.
#[derive(clap::Args, Debug, Clone)]
pub struct SphArgs {
    /// Scene file (TOML), e.g. sph/scenes/unconfined-compression.toml.
    pub scene: PathBuf,
    /// Output directory (summary.json, series.csv, snapshots).
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scene's shear model (A, B, C or D).
    #[arg(long)]
    pub model: Option<String>,
    /// Override numerics.dx_m (particle spacing, m).
    #[arg(long)]
    pub dx: Option<f64>,
    /// Worker threads (default: rayon's choice; results are identical for any count).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Material table (CSV or JSON from `dustcal calibrate` or `dustcal table`); overrides
    /// the scene's `[material] table`.
    #[arg(long, value_name = "TABLE")]
    pub table: Option<PathBuf>,
    /// Use the table even outside the φ range it was measured over (clamped at its ends).
    #[arg(long)]
    pub allow_extrapolation: bool,
    /// Checkpoints and --resume.
    #[command(flatten)]
    pub ckpt: CheckpointFlags,
}

/// `dustcal sph compare SCENE.toml --models A,B,C,D --out DIR`: run a scene under several
/// shear models and put the observables side by side.
#[derive(clap::Args, Debug, Clone)]
pub struct CompareArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// Shear models to compare, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "A,B,C,D")]
    pub models: Vec<String>,
    /// Output directory (comparison.csv, comparison.json, one sub-directory per model).
    #[arg(long)]
    pub out: PathBuf,
    /// Override numerics.dx_m (particle spacing, m).
    #[arg(long)]
    pub dx: Option<f64>,
    /// Worker threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Material table (CSV or JSON from `dustcal calibrate` or `dustcal table`); overrides
    /// the scene's `[material] table`.
    #[arg(long, value_name = "TABLE")]
    pub table: Option<PathBuf>,
    /// Use the table even outside the φ range it was measured over (clamped at its ends).
    #[arg(long)]
    pub allow_extrapolation: bool,
}

/// Overrides of a scene from the command line.
#[derive(Debug, Clone, Default)]
pub struct SceneOverrides {
    pub model: Option<String>,
    pub dx: Option<f64>,
    pub table: Option<PathBuf>,
    pub allow_extrapolation: bool,
}

/// Reads a scene and applies the command line's overrides.
pub fn load(path: &Path, o: &SceneOverrides) -> anyhow::Result<Scene> {
    let mut sc = Scene::read(path)?;
    if let Some(m) = &o.model {
        if ShearModel::parse(m).is_none() {
            bail!("--model {m}: unknown shear model; use A, B, C or D");
        }
        sc.shear_model = m.to_string();
    }
    if let Some(dx) = o.dx {
        sc.numerics.dx_m = dx;
    }
    if let Some(t) = &o.table {
        sc.material.table = Some(t.clone());
    }
    if o.allow_extrapolation {
        sc.material.allow_extrapolation = true;
    }
    sc.validate()?;
    Ok(sc)
}

fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> anyhow::Result<T> + Send,
) -> anyhow::Result<T> {
    match threads {
        None => f(),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .context("--threads: cannot build the thread pool")?
            .install(f),
    }
}

/// Write `series.csv`, `scene.toml` (`sc` as run) and `summary.json` (with the version and
/// build fingerprint) of a run into `dir` (the summary last: its
/// presence means the run is done).
pub fn write_run(dir: &Path, res: &RunResult, sc: &Scene) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomic(&dir.join("series.csv"), &res.series.to_csv()?)?;
    if let Some(f) = &res.final_state {
        write_atomic(&dir.join("final_state.csv"), &f.to_csv()?)?;
    }
    // What made the run: the scene as run (overrides applied, defaults filled in) and the
    // build, beside the result.
    if let Ok(text) = toml::to_string(sc) {
        write_atomic(&dir.join("scene.toml"), text.as_bytes())?;
    }
    let mut summary = res.summary.clone();
    summary.insert(
        "dustcal_version".into(),
        Value::from(env!("CARGO_PKG_VERSION")),
    );
    summary.insert(
        "build_fingerprint".into(),
        Value::from(crate::checkpoint::build_fingerprint()),
    );
    let json = serde_json::to_string_pretty(&Value::Object(summary))?;
    write_atomic(&dir.join("summary.json"), json.as_bytes())?;
    Ok(())
}

/// Run one scene (see [`SphArgs`]); Ctrl-C is not watched (see [`run_scene_with`]).
pub fn run_scene(args: SphArgs) -> anyhow::Result<()> {
    run_scene_with(args, || false)
}

/// Run one scene (see [`SphArgs`]) into its locked output directory, with checkpoints:
/// when `interrupted()` turns true (the binary's Ctrl-C / SIGTERM flag) the run writes a
/// checkpoint and returns [`SphError::Interrupted`] (not wrapped in context, so that the
/// caller can downcast it). A plain run refuses to start over an existing checkpoint
/// (`--resume` continues it, `--fresh` discards it); the checkpoint is removed once
/// `summary.json` is written.
pub fn run_scene_with(args: SphArgs, interrupted: fn() -> bool) -> anyhow::Result<()> {
    let sc = load(
        &args.scene,
        &SceneOverrides {
            model: args.model.clone(),
            dx: args.dx,
            table: args.table.clone(),
            allow_extrapolation: args.allow_extrapolation,
        },
    )?;
    for w in sc.material(initial_phi(&sc)).map(|(_, w)| w)? {
        eprintln!("warning: {w}");
    }
    let policy = args.ckpt.policy();
    checkpoint::validate_policy(&policy)?;
    // Held to the end: nobody else runs into, resumes or removes this directory meanwhile.
    let _lock = RunLock::acquire(&args.out)?;
    let mut ck = Checkpointer::new(
        args.out.join(checkpoint::FILE_NAME),
        policy,
        checkpoint::scene_identity(&sc)?,
        interrupted,
    )
    .with_progress_lines(&sc.name);
    let path = args.out.join(checkpoint::FILE_NAME);
    match (args.ckpt.resume, args.ckpt.fresh, path.exists()) {
        (false, false, true) => bail!(
            "{}: a checkpoint of an unfinished run is here: pass --resume to continue it, or --fresh to discard it and start over",
            path.display()
        ),
        (true, _, false) => bail!(
            "{}: no checkpoint to resume from (the run finished, or never wrote one): run without --resume to start it",
            path.display()
        ),
        (_, true, true) => ck.remove()?,
        (true, _, true) => {
            let h = ck.load(args.ckpt.allow_other_build)?;
            eprintln!(
                "resuming {} from step {} (t = {:e} s)",
                path.display(),
                h.meta.step,
                h.meta.time_s
            );
        }
        _ => {}
    }
    let out = args.out.clone();
    let res = with_threads(args.threads, || Ok(run_with(&sc, Some(&out), &mut ck)?));
    if ck.saves > 0 {
        eprintln!(
            "{} checkpoint(s) written, {:.3} MB each, {:.1} ms per save",
            ck.saves,
            ck.last_bytes as f64 / 1e6,
            1e3 * ck.save_seconds / ck.saves as f64
        );
    }
    let res = match res {
        Ok(r) => r,
        Err(e) if matches!(e.downcast_ref(), Some(SphError::Interrupted { .. })) => {
            return Err(e);
        }
        Err(e) => return Err(e.context(format!("running {}", args.scene.display()))),
    };
    write_run(&args.out, &res, &sc)?;
    ck.remove()?;
    eprintln!(
        "{}: wrote {}/series.csv and summary.json",
        args.scene.display(),
        args.out.display()
    );
    Ok(())
}

/// The filling factor a scene starts from (the K0-versus-Σ check is made there).
pub fn initial_phi(sc: &Scene) -> f64 {
    use crate::scene_file::SceneKind::*;
    match sc.kind {
        DieCompaction => sc.die.clone().unwrap_or_default().phi0,
        UnconfinedCompression => sc.unconfined.clone().unwrap_or_default().phi,
        BrazilianDisk => sc.brazilian.clone().unwrap_or_default().phi,
        WallImpact => sc.impact.clone().unwrap_or_default().cases[0].phi,
        SimpleShear => sc.shear.clone().unwrap_or_default().phi,
    }
}

/// Numeric observables of a summary (booleans as 0/1), metadata left out.
pub fn observables(summary: &Map<String, Value>) -> Vec<(String, f64)> {
    const META: [&str; 5] = ["format_version", "dim", "dx_m", "h_over_dx", "k0_Pa"];
    summary
        .iter()
        .filter(|(k, _)| !META.contains(&k.as_str()) && k.as_str() != "gamma_k")
        .filter_map(|(k, v)| match v {
            Value::Number(n) => n.as_f64().map(|x| (k.clone(), x)),
            Value::Bool(b) => Some((k.clone(), if *b { 1.0 } else { 0.0 })),
            _ => None,
        })
        .collect()
}

/// Compare shear models (see [`CompareArgs`]).
pub fn run_compare(args: CompareArgs) -> anyhow::Result<()> {
    if args.models.is_empty() {
        bail!("--models: give at least one of A,B,C,D");
    }
    // No checkpoints here (docs/checkpoints.md): an interrupted comparison is rerun whole.
    // Every model and its scene are checked before anything runs.
    let mut scenes = Vec::new();
    for m in &args.models {
        let model = ShearModel::parse(m)
            .with_context(|| format!("--models: \"{m}\" is unknown; use A, B, C or D"))?;
        let sc = load(
            &args.scene,
            &SceneOverrides {
                model: Some(model.name().into()),
                dx: args.dx,
                table: args.table.clone(),
                allow_extrapolation: args.allow_extrapolation,
            },
        )?;
        sc.material(initial_phi(&sc))?;
        scenes.push((model, sc));
    }
    let _lock = RunLock::acquire(&args.out)?;
    let mut names = Vec::new();
    let mut per_model: Vec<Vec<(String, f64)>> = Vec::new();
    for (model, sc) in scenes {
        let dir = args.out.join(model.name());
        let res = with_threads(args.threads, || Ok(run(&sc, Some(&dir))?)).with_context(|| {
            format!(
                "running {} under model {}",
                args.scene.display(),
                model.name()
            )
        })?;
        write_run(&dir, &res, &sc)?;
        eprintln!(
            "model {}: done in {:.1} s",
            model.name(),
            res.summary
                .get("wall_seconds")
                .and_then(Value::as_f64)
                .unwrap_or(0.0)
        );
        names.push(model.name().to_string());
        per_model.push(observables(&res.summary));
    }
    // Observables in the order of the first model.
    let keys: Vec<String> = per_model[0].iter().map(|(k, _)| k.clone()).collect();
    let get = |i: usize, k: &str| per_model[i].iter().find(|(kk, _)| kk == k).map(|(_, v)| *v);
    let mut header = vec!["observable".to_string()];
    header.extend(names.iter().cloned());
    for n in names.iter().skip(1) {
        header.push(format!("rel_diff_{n}_vs_{}", names[0]));
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(&header)?;
    for k in &keys {
        let mut row = vec![k.clone()];
        for i in 0..names.len() {
            row.push(get(i, k).map(|v| format!("{v:.6e}")).unwrap_or_default());
        }
        for i in 1..names.len() {
            let rel = match (get(0, k), get(i, k)) {
                (Some(a), Some(b)) if a != 0.0 => format!("{:.6e}", (b - a) / a.abs()),
                _ => String::new(),
            };
            row.push(rel);
        }
        w.write_record(&row)?;
    }
    write_atomic(&args.out.join("comparison.csv"), &w.into_inner()?)?;
    let mut obj = Map::new();
    for (i, n) in names.iter().enumerate() {
        let mut m = Map::new();
        for (k, v) in &per_model[i] {
            m.insert(k.clone(), serde_json::json!(v));
        }
        obj.insert(n.clone(), Value::Object(m));
    }
    write_atomic(
        &args.out.join("comparison.json"),
        serde_json::to_string_pretty(&Value::Object(obj))?.as_bytes(),
    )?;
    eprintln!(
        "wrote {}/comparison.csv and comparison.json",
        args.out.display()
    );
    Ok(())
}
