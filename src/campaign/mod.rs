//! Campaigns for a batch scheduler: `dustcal sweep plan` writes a manifest of independent
//! tasks (one task = one run of a sweep) with stable ids and their expected cost, and the
//! Slurm scripts of a job array; `dustcal sweep task` runs one task (what each array element
//! calls), idempotently and resumably; `dustcal sweep collect` writes the tables of whatever
//! has finished — the same tables, through the same code, as a local `dustcal sweep` — and a
//! script that resubmits only the missing tasks.
//!
//! ```text
//! CAMPAIGN/campaign.json          the manifest (plain JSON: tasks, costs, sweeps)
//! CAMPAIGN/sweeps/<name>.toml     each sweep file as planned (the campaign stands alone)
//! CAMPAIGN/<name>/runs/…          the runs, laid out as a local sweep's
//! CAMPAIGN/<name>/tensile.csv …   the tables (collect)
//! CAMPAIGN/job.sh, submit.sh      the array job and its submission by time class
//! CAMPAIGN/logs/                  one log per task (%A_%a)
//! CAMPAIGN/resubmit.sh            the missing and failed tasks (collect)
//! ```

pub mod cost;
pub mod slurm;

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::sweep::{RunSpec, SweepFile};

/// File name of the manifest.
pub const MANIFEST: &str = "campaign.json";
/// Version of the manifest format.
pub const FORMAT_VERSION: u32 = 1;

/// One sweep of a campaign.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CampaignSweep {
    /// Name: its output folder `CAMPAIGN/<name>` and its file `CAMPAIGN/sweeps/<name>.toml`.
    pub name: String,
    /// The sweep file it was planned from.
    pub source: String,
    /// The profile of the sweep file.
    pub profile: Option<String>,
}

/// One task: one run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Task {
    /// Stable id: the array index.
    pub id: usize,
    pub sweep: String,
    /// The run directory inside `CAMPAIGN/<sweep>`.
    pub dir: PathBuf,
    pub method: String,
    pub variant: String,
    pub phi_target: f64,
    pub seed: u64,
    /// Expected grains, grain-steps, wall time [s] at the planned rate, memory [MB].
    pub grains: f64,
    pub grain_steps: f64,
    pub expected_s: f64,
    pub memory_mb: f64,
}

/// The manifest of a campaign.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub created_utc: String,
    pub dustcal_version: String,
    pub build_fingerprint: String,
    /// Grain-steps per second per task assumed for the expected times.
    pub rate_grain_steps_per_s: f64,
    /// Threads of one task (`--cpus-per-task`; results do not depend on it).
    pub threads_per_task: usize,
    pub sweeps: Vec<CampaignSweep>,
    pub tasks: Vec<Task>,
}

/// Options of [`plan`].
#[derive(Debug, Clone)]
pub struct PlanOptions {
    pub rate: f64,
    pub threads_per_task: usize,
    /// Extra `#SBATCH` lines (partition, account, …), verbatim.
    pub sbatch_extra: Vec<String>,
    /// The command that runs dustcal on the cluster (default: this binary's path).
    pub dustcal: String,
}

impl Manifest {
    pub fn read(campaign: &Path) -> anyhow::Result<Self> {
        let p = campaign.join(MANIFEST);
        let text = std::fs::read_to_string(&p).with_context(|| {
            format!(
                "{}: no campaign here (write one with `dustcal sweep plan SWEEP.toml --out {}`)",
                p.display(),
                campaign.display()
            )
        })?;
        let m: Manifest = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a campaign manifest", p.display()))?;
        if m.format_version != FORMAT_VERSION {
            bail!(
                "{}: format_version {} (this dustcal reads {FORMAT_VERSION}): plan the campaign again",
                p.display(),
                m.format_version
            );
        }
        Ok(m)
    }

    /// The sweep file of sweep `name` as planned.
    fn sweep_file(&self, campaign: &Path, name: &str) -> anyhow::Result<SweepFile> {
        let s = self
            .sweeps
            .iter()
            .find(|s| s.name == name)
            .with_context(|| format!("the manifest has no sweep {name}"))?;
        let path = campaign.join("sweeps").join(format!("{name}.toml"));
        Ok(SweepFile::read(&path)?.with_profile(s.profile.as_deref())?)
    }

    /// The runs of every sweep, in task order.
    fn runs(&self, campaign: &Path) -> anyhow::Result<Vec<(String, SweepFile, Vec<RunSpec>)>> {
        let mut out = Vec::new();
        for s in &self.sweeps {
            let f = self.sweep_file(campaign, &s.name)?;
            let runs = f.runs()?;
            out.push((s.name.clone(), f, runs));
        }
        Ok(out)
    }
}

/// Writes a campaign of `sweeps` (name, file path, profile) into `out`.
pub fn plan(
    sweeps: &[(String, PathBuf, Option<String>)],
    out: &Path,
    opts: &PlanOptions,
) -> anyhow::Result<Manifest> {
    if out.join(MANIFEST).exists() {
        bail!(
            "{} already holds a campaign: give a new --out (a campaign is planned once; collect and resubmit it)",
            out.display()
        );
    }
    std::fs::create_dir_all(out.join("sweeps")).with_context(|| out.display().to_string())?;
    std::fs::create_dir_all(out.join("logs"))?;
    let mut tasks = Vec::new();
    let mut recs = Vec::new();
    for (name, path, profile) in sweeps {
        let file = SweepFile::read(path)?.with_profile(profile.as_deref())?;
        let text = std::fs::read(path).with_context(|| path.display().to_string())?;
        dustcal_persist::write_atomic(&out.join("sweeps").join(format!("{name}.toml")), &text)?;
        for r in file.runs()? {
            let (grains, steps, mem) = cost::estimate(&r.scene, r.phi_target);
            tasks.push(Task {
                id: tasks.len(),
                sweep: name.clone(),
                dir: r.dir.clone(),
                method: r.method.clone(),
                variant: r.variant.clone(),
                phi_target: r.phi_target,
                seed: r.seed,
                grains: grains.round(),
                grain_steps: steps,
                // Two threads on one run measured 1.3–1.9× one (docs/performance.md).
                expected_s: steps
                    / (opts.rate * (1.0 + 0.6 * (opts.threads_per_task.max(1) - 1) as f64)),
                memory_mb: mem,
            });
        }
        recs.push(CampaignSweep {
            name: name.clone(),
            source: path.display().to_string(),
            profile: file.sweep.profile.clone(),
        });
    }
    let m = Manifest {
        format_version: FORMAT_VERSION,
        created_utc: crate::progress::utc_now(),
        dustcal_version: env!("CARGO_PKG_VERSION").into(),
        build_fingerprint: crate::checkpoint::build_fingerprint().into(),
        rate_grain_steps_per_s: opts.rate,
        threads_per_task: opts.threads_per_task.max(1),
        sweeps: recs,
        tasks,
    };
    let text = serde_json::to_string_pretty(&m)? + "\n";
    dustcal_persist::write_atomic(&out.join(MANIFEST), text.as_bytes())?;
    slurm::write_scripts(out, &m, opts)?;
    Ok(m)
}

/// How a task ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TaskOutcome {
    /// It ran to its end now.
    Ran,
    /// It had finished before: nothing was done.
    AlreadyDone,
    /// SIGTERM / Ctrl-C (the scheduler's warning before a kill or a preemption): its
    /// checkpoint is written; the next start continues from it.
    Interrupted,
}

/// The task id from `--task`, else from `SLURM_ARRAY_TASK_ID`.
pub fn task_id(arg: Option<usize>) -> anyhow::Result<usize> {
    if let Some(i) = arg {
        return Ok(i);
    }
    let v = std::env::var("SLURM_ARRAY_TASK_ID").context(
        "no --task given and SLURM_ARRAY_TASK_ID is not set: pass --task ID outside a job array",
    )?;
    v.trim()
        .parse()
        .with_context(|| format!("SLURM_ARRAY_TASK_ID = {v:?} is not a task id"))
}

/// Runs task `id` of the campaign (idempotent: a finished task does nothing; an interrupted
/// one continues from its checkpoint).
pub fn run_task(
    campaign: &Path,
    id: usize,
    checkpoint: crate::checkpoint::Policy,
) -> anyhow::Result<TaskOutcome> {
    let m = Manifest::read(campaign)?;
    let t = m.tasks.get(id).with_context(|| {
        format!(
            "task {id}: the campaign has tasks 0..{} (see {})",
            m.tasks.len().saturating_sub(1),
            campaign.join(MANIFEST).display()
        )
    })?;
    let f = m.sweep_file(campaign, &t.sweep)?;
    let run = f
        .runs()?
        .into_iter()
        .find(|r| r.dir == t.dir)
        .with_context(|| {
            format!(
                "task {id}: {} no longer has the run {} (the sweep file in {}/sweeps changed?)",
                t.sweep,
                t.dir.display(),
                campaign.display()
            )
        })?;
    let dir = campaign.join(&t.sweep).join(&t.dir);
    if crate::sweep::run_is_done(&dir, &run.scene) {
        return Ok(TaskOutcome::AlreadyDone);
    }
    let opts = crate::run::RunOptions {
        quiet: true,
        checkpoint,
        resume: crate::run::Resume::IfPresent,
        allow_other_build: false,
    };
    let pool = crate::engine::parallel::pool_of(m.threads_per_task, "threads_per_task")?;
    match pool.install(|| crate::run::run_scene_with(&run.scene, &dir, &opts)) {
        Ok(_) => Ok(TaskOutcome::Ran),
        Err(crate::error::RunError::Interrupted { .. }) => Ok(TaskOutcome::Interrupted),
        Err(e) => {
            let _ = std::fs::create_dir_all(&dir);
            let _ = dustcal_persist::write_atomic(&dir.join("error.txt"), e.to_string().as_bytes());
            Err(anyhow::Error::from(e).context(format!(
                "task {id} ({}/{})",
                t.sweep,
                t.dir.display()
            )))
        }
    }
}

/// What [`collect`] found.
#[derive(Debug, Clone, Default)]
pub struct Collected {
    pub done: usize,
    pub missing: Vec<usize>,
    /// Failed tasks with their error.
    pub failed: Vec<(usize, String)>,
    pub tables: Vec<PathBuf>,
}

/// Writes the tables of every sweep from the finished tasks, and `resubmit.sh` for the rest.
pub fn collect(campaign: &Path) -> anyhow::Result<Collected> {
    let m = Manifest::read(campaign)?;
    let mut c = Collected::default();
    let mut id = 0usize;
    for (name, file, runs) in m.runs(campaign)? {
        let out = campaign.join(&name);
        std::fs::create_dir_all(&out)?;
        for r in &runs {
            let dir = out.join(&r.dir);
            if crate::sweep::run_is_done(&dir, &r.scene) {
                c.done += 1;
            } else if let Ok(e) = std::fs::read_to_string(dir.join("error.txt")) {
                c.failed.push((id, e.trim().to_string()));
            } else {
                c.missing.push(id);
            }
            id += 1;
        }
        c.tables
            .extend(crate::sweep::write_sweep_tables(&file, &runs, &out)?);
    }
    let redo: Vec<usize> = c
        .missing
        .iter()
        .copied()
        .chain(c.failed.iter().map(|f| f.0))
        .collect();
    slurm::write_resubmit(campaign, &m, &redo)?;
    let status = serde_json::json!({
        "collected_utc": crate::progress::utc_now(),
        "tasks": m.tasks.len(),
        "done": c.done,
        "missing": c.missing,
        "failed": c.failed.iter().map(|(i, e)| serde_json::json!({"id": i, "error": e})).collect::<Vec<Value>>(),
    });
    dustcal_persist::write_atomic(
        &campaign.join("collect.json"),
        serde_json::to_string_pretty(&status)?.as_bytes(),
    )?;
    Ok(c)
}
