//! The `dustcal` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "dustcal",
    version,
    about = "Calibrate porous-dust SPH strength models from grain (DEM) simulations"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene: writes DIR/series.csv and DIR/summary.json.
    #[command(
        after_help = "Examples:\n  dustcal run scenes/cluster-ledger.toml --out out/ledger        # 64 grains, energy ledger, seconds\n  dustcal run scenes/tensile-quick.toml --out out/tensile --threads 2\n  dustcal run scenes/tensile-quick.toml --out out/tensile --resume   # after Ctrl-C"
    )]
    Run {
        /// The scene file (TOML), e.g. scenes/cluster-ledger.toml.
        scene: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Worker threads (default: one per core; results are identical for any count).
        #[arg(long)]
        threads: Option<usize>,
        /// Override a key of the scene, PATH=VALUE with a TOML value (repeatable), e.g.
        /// --set sample.slice_um=[12.0,12.0,12.0]
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        #[command(flatten)]
        ckpt: CheckpointArgs,
        #[command(flatten)]
        resume: ResumeArgs,
    },
    /// Build the sample of a scene and write it (DIR/sample.dcs, DIR/sample.xyz); a
    /// `method = "compaction"` build checkpoints and resumes like a run.
    #[command(
        after_help = "Examples:\n  dustcal generate scenes/tensile-quick.toml --out out/cake     # the scene's [sample] only\n  dustcal generate my-cake.toml --out out/cake --resume           # a compaction build after Ctrl-C"
    )]
    Generate {
        /// The scene file (TOML) whose `[sample]` is built, e.g. scenes/tensile-quick.toml.
        scene: PathBuf,
        /// Output directory (sample.dcs, sample.xyz, summary.json).
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Worker threads (default: one per core; results are identical for any count).
        #[arg(long)]
        threads: Option<usize>,
        /// Override a key of the scene, PATH=VALUE with a TOML value (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        #[command(flatten)]
        ckpt: CheckpointArgs,
        #[command(flatten)]
        resume: ResumeArgs,
    },
    /// Run (or resume) a sweep: DIR/runs/…, DIR/tensile.csv | shear.csv | compression.csv;
    /// or plan it as a campaign of batch tasks (`sweep plan`, `sweep task`, `sweep collect`).
    #[command(
        after_help = "Examples:\n  dustcal sweep sweeps/tensile-bam.toml --out out/tensile-bam\n  dustcal sweep sweeps/shear.toml --profile paper --out out/shear-paper\n  dustcal sweep plan sweeps/tensile-bam.toml --profile paper --out campaign/   # then campaign/submit.sh\n  dustcal sweep collect campaign/"
    )]
    Sweep(SweepCommand),
    /// Map out the φ–n_c relation of the sample generators (the paper's Fig. 1):
    /// DIR/phi_nc.csv and DIR/summary.json.
    #[command(
        after_help = "Examples:\n  dustcal phi-nc sweeps/phi-nc.toml --out out/phi-nc     # every generator, about a minute here"
    )]
    PhiNc {
        /// The φ–n_c sweep file (TOML), e.g. sweeps/phi-nc.toml.
        file: PathBuf,
        /// Output directory (phi_nc.csv, summary.json).
        #[arg(long)]
        out: PathBuf,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
    },
    /// The whole path in one command: samples, sweeps, fits, material table, SPH comparison
    /// of the shear models and the report (DIR/REPORT.md). Resumes where it stopped.
    #[command(
        after_help = "Examples:\n  dustcal calibrate                      # profile smoke (minutes) into out/smoke\n  dustcal calibrate --profile quick --out reports/quick\n  dustcal calibrate --profile profiles/my.toml --out out/my"
    )]
    Calibrate {
        /// A profile of profiles/ (smoke, ci, quick, standard, paper) or a profile file.
        #[arg(long, default_value = "smoke")]
        profile: String,
        /// Output directory (default: out/<profile>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs side by side (default: the profile's; 0 = one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
        /// Do not run: write the profile's sweeps as a batch campaign into this directory
        /// (`dustcal sweep plan` for every sweep; then CAMPAIGN/submit.sh).
        #[arg(long, value_name = "CAMPAIGN")]
        plan: Option<PathBuf>,
        #[command(flatten)]
        batch: BatchArgs,
        #[command(flatten)]
        ckpt: CheckpointArgs,
    },
    /// Studies of the engine: `dustcal study accuracy` maps what accuracy costs in time.
    #[command(subcommand)]
    Study(StudyCommand),
    /// Write DIR/REPORT.md and its figures (SVG, PNG and CSV under DIR/figures) from a
    /// calibration directory.
    #[command(
        after_help = "Examples:\n  dustcal report reports/quick      # redraw the report of a calibration (seconds)"
    )]
    Report {
        /// A directory written by `dustcal calibrate`.
        dir: PathBuf,
    },
    /// Fit a strength table (power law, exponential or Güttler) with uncertainties.
    #[command(
        after_help = "Examples:\n  dustcal fit reports/quick/sweeps/tensile-bam/tensile.csv --model power --relative\n  dustcal fit reports/quick/sweeps/compression/compression.csv --model guttler --variant v3 --json out/sigma.json"
    )]
    Fit(dustcal_calibration::cli::FitArgs),
    /// Write a material table (T, S, Σ on a φ grid) for the SPH solver.
    #[command(
        after_help = "Examples:\n  dustcal table --published --out out/material.csv      # the paper's laws\n  dustcal calibrate --profile quick                     # our own: DIR/material.csv"
    )]
    Table(dustcal_calibration::cli::TableArgs),
    /// Run a porous-SPH scene (`dustcal sph SCENE.toml --out DIR`), or compare shear
    /// models on it (`dustcal sph compare SCENE.toml --models A,B,C,D --out DIR`).
    Sph(SphCommand),
}

#[derive(Subcommand)]
enum StudyCommand {
    /// For every knob of a study file, a ladder of settings on the same samples: deviation
    /// from the finest rung, seed and trajectory scatter, CPU time; DIR/REPORT.md with the
    /// error-against-cost figure. Resumes like a sweep.
    #[command(
        after_help = "Examples:\n  dustcal study accuracy --profile smoke --out reports/accuracy\n  dustcal study accuracy --profile studies/my-study.toml --out out/my-study"
    )]
    Accuracy {
        /// A study of studies/ (`smoke` reads studies/accuracy-smoke.toml) or a study file.
        #[arg(long, default_value = "smoke")]
        profile: String,
        /// Output directory (default: out/accuracy-<profile>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Runs side by side (default: the study file's; 0 = one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress output.
        #[arg(long)]
        quiet: bool,
        /// Print the plan (cells and distinct runs per knob and base, runs already done in
        /// --out) and exit without running.
        #[arg(long)]
        dry_run: bool,
        #[command(flatten)]
        ckpt: CheckpointArgs,
    },
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct SweepCommand {
    #[command(subcommand)]
    sub: Option<SweepSub>,
    /// The sweep file (TOML), e.g. sweeps/tensile-bam.toml.
    #[arg(required = true)]
    sweep: Option<PathBuf>,
    /// Output directory (finished runs in it are skipped).
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Runs in parallel (default: the file's `threads`, 0 = one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Profile of the sweep file to apply, e.g. quick or paper (default: the file's).
    #[arg(long)]
    profile: Option<String>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    ckpt: CheckpointArgs,
}

#[derive(Subcommand)]
enum SweepSub {
    /// Write a campaign: CAMPAIGN/campaign.json (one task per run, with its expected cost),
    /// job.sh and submit.sh (Slurm job arrays by time class). See docs/campaigns.md.
    Plan {
        /// The sweep file (TOML).
        sweep: PathBuf,
        /// Profile of the sweep file to apply.
        #[arg(long)]
        profile: Option<String>,
        /// The campaign directory (new).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// Run one task of a campaign (what a job-array element calls): the id from --task or
    /// SLURM_ARRAY_TASK_ID; a finished task does nothing, an interrupted one resumes.
    Task {
        /// The campaign directory.
        campaign: PathBuf,
        /// Task id (default: $SLURM_ARRAY_TASK_ID).
        #[arg(long)]
        task: Option<usize>,
        #[command(flatten)]
        ckpt: CheckpointArgs,
    },
    /// Write the tables of what finished, list missing and failed tasks, write resubmit.sh.
    Collect {
        /// The campaign directory.
        campaign: PathBuf,
    },
}

/// How a campaign's tasks are run on a cluster.
#[derive(clap::Args)]
struct BatchArgs {
    /// Grain-steps per second of one task, for the expected times (measured here: 3e6).
    #[arg(long, default_value_t = dustcal::campaign::cost::DEFAULT_RATE)]
    rate: f64,
    /// Threads of one task (--cpus-per-task; results do not depend on it).
    #[arg(long, default_value_t = 1)]
    cpus_per_task: usize,
    /// Extra #SBATCH line for job.sh, e.g. --sbatch "--partition=long" (repeatable).
    #[arg(long)]
    sbatch: Vec<String>,
    /// The dustcal command on the cluster (default: this binary's path).
    #[arg(long)]
    dustcal: Option<String>,
}

impl BatchArgs {
    fn options(&self) -> dustcal::campaign::PlanOptions {
        dustcal::campaign::PlanOptions {
            rate: self.rate,
            threads_per_task: self.cpus_per_task,
            sbatch_extra: self.sbatch.clone(),
            dustcal: self.dustcal.clone().unwrap_or_else(|| {
                std::env::current_exe()
                    .map(|p| p.display().to_string())
                    .unwrap_or_else(|_| "dustcal".into())
            }),
        }
    }
}

/// When long runs write their checkpoint (docs/checkpoints.md).
#[derive(clap::Args)]
struct CheckpointArgs {
    /// Write a checkpoint every this many seconds of wall time (0 = only on Ctrl-C).
    #[arg(long, value_name = "SECONDS", default_value_t = dustcal::checkpoint::DEFAULT_EVERY_SECONDS)]
    checkpoint_every: f64,
    /// Also write one every N steps (testing).
    #[arg(long, value_name = "N", hide = true)]
    checkpoint_every_steps: Option<u64>,
}

impl CheckpointArgs {
    fn policy(&self) -> dustcal::checkpoint::Policy {
        dustcal::checkpoint::Policy {
            every_seconds: self.checkpoint_every,
            every_steps: self.checkpoint_every_steps,
            stop_after_steps: None,
        }
    }
}

/// What to do with a checkpoint left in the output directory (docs/checkpoints.md).
#[derive(clap::Args)]
struct ResumeArgs {
    /// Continue the interrupted run or build from DIR/checkpoint.dcc (bit-identical result).
    #[arg(long, conflicts_with = "fresh")]
    resume: bool,
    /// Discard a checkpoint in DIR and start over.
    #[arg(long)]
    fresh: bool,
    /// With --resume: accept a checkpoint written by another build of dustcal (the
    /// result is then not guaranteed to be bit-identical).
    #[arg(long, requires = "resume")]
    allow_other_build: bool,
}

impl ResumeArgs {
    fn mode(&self) -> dustcal::run::Resume {
        if self.resume {
            dustcal::run::Resume::Require
        } else if self.fresh {
            dustcal::run::Resume::Fresh
        } else {
            dustcal::run::Resume::Refuse
        }
    }
}

/// Exit status of a run stopped by Ctrl-C / SIGTERM (128 + SIGINT).
const EXIT_INTERRUPTED: u8 = 130;

#[derive(clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "Examples:\n  dustcal sph sph/scenes/simple-shear.toml --out out/shear                # about a minute\n  dustcal sph sph/scenes/brazilian-disk.toml --table reports/quick/material.csv --model B --out out/bd\n  dustcal sph compare sph/scenes/simple-shear.toml --models A,B,C,D --out out/compare"
)]
struct SphCommand {
    #[command(subcommand)]
    sub: Option<SphSub>,
    /// Scene file (TOML), e.g. sph/scenes/unconfined-compression.toml.
    #[arg(required = true)]
    scene: Option<PathBuf>,
    /// Output directory.
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Override the scene's shear model (A, B, C or D).
    #[arg(long)]
    model: Option<String>,
    /// Override the particle spacing numerics.dx_m [m].
    #[arg(long)]
    dx: Option<f64>,
    /// Worker threads (results are identical for any count).
    #[arg(long)]
    threads: Option<usize>,
    /// Material table (CSV or JSON from `dustcal calibrate` or `dustcal table`); overrides
    /// the scene's `[material] table`.
    #[arg(long, value_name = "TABLE")]
    table: Option<PathBuf>,
    /// Use the table even outside the φ range it was measured over (clamped at its ends).
    #[arg(long)]
    allow_extrapolation: bool,
    /// Checkpoints every --checkpoint-every seconds, --resume, --fresh (docs/checkpoints.md).
    #[command(flatten)]
    ckpt: dustcal_sph::cli::CheckpointFlags,
}

#[derive(Subcommand)]
enum SphSub {
    /// Run a scene under several shear models; writes DIR/comparison.csv and .json.
    #[command(
        after_help = "Examples:\n  dustcal sph compare sph/scenes/simple-shear.toml --models A,B,C,D --out out/compare\n  dustcal sph compare sph/scenes/brazilian-disk.toml --table reports/quick/material.csv --out out/bd"
    )]
    Compare(dustcal_sph::cli::CompareArgs),
}

fn main() -> ExitCode {
    // `--version` names the build, as the checkpoints and summaries do.
    let version: &'static str = Box::leak(
        format!(
            "{} (build fingerprint {})",
            env!("CARGO_PKG_VERSION"),
            dustcal::checkpoint::build_fingerprint()
        )
        .into_boxed_str(),
    );
    let matches = Cli::command().version(version).get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    if matches!(
        cli.command,
        Command::Run { .. }
            | Command::Sweep(SweepCommand {
                sub: None | Some(SweepSub::Task { .. }),
                ..
            })
            | Command::Calibrate { .. }
            | Command::Study(_)
            | Command::Sph(SphCommand { sub: None, .. })
    ) && let Err(e) = dustcal::checkpoint::install_interrupt_handler()
    {
        // Only the grain runs and the SPH scene runs check the flag; every other command
        // (`sph compare` too) keeps the default Ctrl-C (end at once).
        eprintln!("warning: {e}; Ctrl-C will end the run without a checkpoint");
    }
    let generate_only = matches!(cli.command, Command::Generate { .. });
    let result = match cli.command {
        Command::Run {
            scene,
            out,
            quiet,
            threads,
            set,
            ckpt,
            resume,
        }
        | Command::Generate {
            scene,
            out,
            quiet,
            threads,
            set,
            ckpt,
            resume,
        } => {
            let opts = dustcal::run::RunOptions {
                quiet,
                checkpoint: ckpt.policy(),
                resume: resume.mode(),
                allow_other_build: resume.allow_other_build,
            };
            match threads {
                None => run(&scene, &set, &out, &opts, generate_only),
                Some(0) => Err(anyhow::anyhow!(
                    "--threads: must be at least 1 (leave it out for one thread per core)"
                )),
                Some(n) => match dustcal::engine::parallel::pool_of(n, "--threads") {
                    Ok(pool) => pool.install(|| run(&scene, &set, &out, &opts, generate_only)),
                    Err(e) => Err(e.into()),
                },
            }
        }
        Command::Sweep(SweepCommand {
            sub: None,
            sweep,
            out,
            threads,
            profile,
            quiet,
            ckpt,
        }) => run_sweep(
            &sweep.expect("clap requires the sweep file"),
            &out.expect("clap requires --out"),
            threads,
            profile.as_deref(),
            quiet,
            ckpt.policy(),
        ),
        Command::Sweep(SweepCommand { sub: Some(sub), .. }) => run_campaign(sub),
        Command::PhiNc { file, out, quiet } => {
            dustcal::sweep::phi_nc::run_phi_nc(&file, &out, quiet).map_err(anyhow::Error::from)
        }
        Command::Calibrate {
            profile,
            plan: Some(campaign),
            batch,
            ..
        } => plan_calibration(&profile, &campaign, &batch),
        Command::Calibrate {
            profile,
            out,
            threads,
            quiet,
            ckpt,
            ..
        } => run_calibrate(profile, out, threads, quiet, ckpt.policy()),
        Command::Study(StudyCommand::Accuracy {
            profile,
            out,
            threads,
            quiet,
            dry_run,
            ckpt,
        }) => run_study(profile, out, threads, quiet, dry_run, ckpt.policy()),
        Command::Report { dir } => dustcal_report::write_report(&dir)
            .map(|r| {
                println!(
                    "wrote {} ({} figures drawn, {} kept from the earlier report, {} left out)",
                    dir.join("REPORT.md").display(),
                    r.drawn,
                    r.kept,
                    r.skipped
                )
            })
            .map_err(anyhow::Error::from),
        Command::Fit(args) => dustcal_calibration::cli::run_fit(&args),
        Command::Table(args) => dustcal_calibration::cli::run_table(&args),
        Command::Sph(SphCommand {
            sub: Some(SphSub::Compare(args)),
            ..
        }) => dustcal_sph::cli::run_compare(args),
        Command::Sph(SphCommand {
            sub: None,
            scene,
            out,
            model,
            dx,
            threads,
            table,
            allow_extrapolation,
            ckpt,
        }) => dustcal_sph::cli::run_scene_with(
            dustcal_sph::cli::SphArgs {
                scene: scene.expect("clap requires the scene"),
                out: out.expect("clap requires --out"),
                model,
                dx,
                threads,
                table,
                allow_extrapolation,
                ckpt,
            },
            dustcal::checkpoint::interrupted,
        )
        .map_err(|e| match e.downcast_ref() {
            Some(dustcal_sph::SphError::Interrupted { step, .. }) => Interrupted(format!(
                "interrupted at step {step}; continue with `{}`",
                resume_command()
            ))
            .into(),
            _ => e,
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.is::<Interrupted>() => {
            eprintln!("{e}");
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", as `{:#}` writes them, except the causes whose
/// text the message before already holds (an i/o error quotes its OS error, which is also
/// its cause): each part once.
fn error_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

/// A run or sweep stopped by Ctrl-C / SIGTERM after writing its checkpoint(s).
#[derive(Debug)]
struct Interrupted(String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// The same command line with `--resume` (and without `--fresh`), for the message.
fn resume_command() -> String {
    let mut args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--fresh" && a != "--resume")
        .collect();
    if args
        .first()
        .is_some_and(|a| a == "run" || a == "generate" || a == "sph")
    {
        args.push("--resume".into());
    }
    format!("dustcal {}", args.join(" "))
}

fn run(
    scene: &std::path::Path,
    set: &[String],
    out: &std::path::Path,
    opts: &dustcal::run::RunOptions,
    generate_only: bool,
) -> anyhow::Result<()> {
    let mut s = dustcal::scene::Scene::read_with(scene, set)?;
    if generate_only {
        s.experiment = dustcal::scene::Experiment::Generate;
        s.validate()?;
        // A resumable build (`method = "compaction"`) checkpoints on Ctrl-C like a run;
        // every other generator keeps the default Ctrl-C (end at once).
        if dustcal::run::build_is_resumable(&s)
            && let Err(e) = dustcal::checkpoint::install_interrupt_handler()
        {
            eprintln!("warning: {e}; Ctrl-C will end the build without a checkpoint");
        }
    }
    let summary = match dustcal::run::run_scene_with(&s, out, opts) {
        Err(dustcal::error::RunError::Interrupted { step, .. }) => {
            return Err(Interrupted(format!(
                "interrupted at step {step}; continue with `{}`",
                resume_command()
            ))
            .into());
        }
        r => r?,
    };
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::Value::Object(summary.0))?
    );
    Ok(())
}

fn run_sweep(
    sweep: &std::path::Path,
    out: &std::path::Path,
    threads: Option<usize>,
    profile: Option<&str>,
    quiet: bool,
    checkpoint: dustcal::checkpoint::Policy,
) -> anyhow::Result<()> {
    let file = dustcal::sweep::SweepFile::read(sweep)?.with_profile(profile)?;
    let opts = dustcal::sweep::SweepOptions {
        threads,
        quiet,
        ..Default::default()
    };
    let r = dustcal::sweep::run_sweep_with(&file, out, &opts, checkpoint)?;
    println!(
        "sweep '{}': {} runs, {} already done, {} ran, {} failed, {} interrupted",
        file.sweep.name,
        r.total,
        r.skipped,
        r.ran,
        r.failed.len(),
        r.interrupted.len()
    );
    if r.ran > 0 {
        println!(
            "  throughput: {:.3e} grain-steps/s over all workers (the runs that ran)",
            r.grain_steps_per_second_total
        );
    }
    if !r.interrupted.is_empty() {
        return Err(Interrupted(format!(
            "interrupted: {} run(s) checkpointed; continue with `{}`",
            r.interrupted.len(),
            resume_command()
        ))
        .into());
    }
    for (d, e) in &r.failed {
        println!("  failed {}: {e}", d.display());
    }
    for t in &r.tables {
        println!("  table {}", t.display());
    }
    if r.failed.is_empty() {
        Ok(())
    } else {
        anyhow::bail!(
            "{} run(s) failed (see their error.txt); rerun the sweep to retry them",
            r.failed.len()
        )
    }
}

fn run_calibrate(
    profile: String,
    out: Option<PathBuf>,
    threads: Option<usize>,
    quiet: bool,
    checkpoint: dustcal::checkpoint::Policy,
) -> anyhow::Result<()> {
    let out = out.unwrap_or_else(|| dustcal::calibrate::default_out(&profile));
    let opts = dustcal::calibrate::CalibrateOptions {
        profile,
        out: out.clone(),
        threads,
        quiet,
        checkpoint,
        command: format!(
            "dustcal {}",
            std::env::args().skip(1).collect::<Vec<_>>().join(" ")
        ),
    };
    match dustcal::calibrate::calibrate(&opts)? {
        dustcal::calibrate::Finish::Done { report, warnings } => {
            println!("report: {}", report.display());
            if warnings > 0 {
                println!(
                    "{warnings} warning(s): see the Warnings section of the report ({})",
                    out.join("warnings.csv").display()
                );
            }
            Ok(())
        }
        dustcal::calibrate::Finish::Interrupted(msg) => Err(Interrupted(format!(
            "{msg}; continue with `dustcal {}`",
            std::env::args().skip(1).collect::<Vec<_>>().join(" ")
        ))
        .into()),
    }
}

fn run_study(
    profile: String,
    out: Option<PathBuf>,
    threads: Option<usize>,
    quiet: bool,
    dry_run: bool,
    checkpoint: dustcal::checkpoint::Policy,
) -> anyhow::Result<()> {
    // A bare name is a study of studies/: `smoke` → studies/accuracy-smoke.toml.
    let is_file = profile.ends_with(".toml") || profile.contains('/');
    let study = if is_file {
        profile.clone()
    } else {
        format!("accuracy-{profile}")
    };
    let out =
        out.unwrap_or_else(|| dustcal::calibrate::default_out(&format!("accuracy-{profile}")));
    let opts = dustcal::study::accuracy::StudyOptions {
        study,
        out,
        threads,
        quiet,
        checkpoint,
        command: format!(
            "dustcal {}",
            std::env::args().skip(1).collect::<Vec<_>>().join(" ")
        ),
    };
    if dry_run {
        print!("{}", dustcal::study::accuracy::plan_text(&opts)?);
        return Ok(());
    }
    match dustcal::study::accuracy::run(&opts)? {
        dustcal::study::accuracy::Finish::Done { report } => {
            println!("report: {}", report.display());
            Ok(())
        }
        dustcal::study::accuracy::Finish::Interrupted(msg) => Err(Interrupted(format!(
            "{msg}; continue with `dustcal {}`",
            std::env::args().skip(1).collect::<Vec<_>>().join(" ")
        ))
        .into()),
    }
}

fn print_plan(m: &dustcal::campaign::Manifest, campaign: &std::path::Path) {
    let total: f64 = m.tasks.iter().map(|t| t.expected_s).sum();
    let longest = m.tasks.iter().map(|t| t.expected_s).fold(0.0, f64::max);
    println!(
        "campaign {}: {} tasks of {} sweep(s), {:.1} CPU-hours expected in all, the longest task {:.1} h (at {:.2e} grain-steps/s)",
        campaign.display(),
        m.tasks.len(),
        m.sweeps.len(),
        total / 3600.0,
        longest / 3600.0,
        m.rate_grain_steps_per_s
    );
    println!(
        "  submit: {}/submit.sh   collect: dustcal sweep collect {}",
        campaign.display(),
        campaign.display()
    );
}

fn plan_calibration(
    profile: &str,
    campaign: &std::path::Path,
    batch: &BatchArgs,
) -> anyhow::Result<()> {
    let p = dustcal::calibrate::Profile::find(profile)?;
    let sweeps: Vec<(String, PathBuf, Option<String>)> = p
        .sweeps
        .iter()
        .map(|(n, s)| (n.clone(), s.file.clone(), s.profile.clone()))
        .collect();
    let m = dustcal::campaign::plan(&sweeps, campaign, &batch.options())?;
    print_plan(&m, campaign);
    // The φ–n_c map and the picture runs are not batch tasks: that last calibrate runs them
    // where it runs (the pictures are two small grain runs).
    let pictures = match &p.pictures {
        Some(pc) => format!(
            ", pictures ({} run{} into OUT/pictures)",
            pc.runs().len(),
            if pc.runs().len() == 1 { "" } else { "s" }
        ),
        None => String::new(),
    };
    println!(
        "  afterwards: copy each CAMPAIGN/<sweep> to OUT/sweeps/<sweep> and run `dustcal calibrate --profile {profile} --out OUT` for the fits, table, SPH{pictures} and report"
    );
    Ok(())
}

fn run_campaign(sub: SweepSub) -> anyhow::Result<()> {
    match sub {
        SweepSub::Plan {
            sweep,
            profile,
            out,
            batch,
        } => {
            let name = dustcal::sweep::SweepFile::read(&sweep)?.sweep.name.clone();
            let m = dustcal::campaign::plan(&[(name, sweep, profile)], &out, &batch.options())?;
            print_plan(&m, &out);
            Ok(())
        }
        SweepSub::Task {
            campaign,
            task,
            ckpt,
        } => {
            let id = dustcal::campaign::task_id(task)?;
            match dustcal::campaign::run_task(&campaign, id, ckpt.policy())? {
                dustcal::campaign::TaskOutcome::Ran => {
                    println!("task {id}: done");
                    Ok(())
                }
                dustcal::campaign::TaskOutcome::AlreadyDone => {
                    println!("task {id}: already done, nothing to do");
                    Ok(())
                }
                dustcal::campaign::TaskOutcome::Interrupted => Err(Interrupted(format!(
                    "task {id}: interrupted, checkpoint written; the next start of the task continues from it"
                ))
                .into()),
            }
        }
        SweepSub::Collect { campaign } => {
            let c = dustcal::campaign::collect(&campaign)?;
            println!(
                "{}: {} task(s) done, {} missing, {} failed",
                campaign.display(),
                c.done,
                c.missing.len(),
                c.failed.len()
            );
            for (id, e) in &c.failed {
                println!(
                    "  failed task {id}: {e} (log: {}/logs/task-{id}.log)",
                    campaign.display()
                );
            }
            for t in &c.tables {
                println!("  table {}", t.display());
            }
            if !c.missing.is_empty() || !c.failed.is_empty() {
                println!("  resubmit the rest: {}/resubmit.sh", campaign.display());
            }
            Ok(())
        }
    }
}
