//! The `dustcal` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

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
    Run {
        /// The scene file (TOML), e.g. scenes/cluster-ledger.toml.
        scene: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Build the sample of a scene and write it (DIR/sample.dcs, DIR/sample.xyz).
    Generate {
        scene: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        quiet: bool,
    },
    /// Run (or resume) a sweep: DIR/runs/…, DIR/tensile.csv | shear.csv | compression.csv.
    Sweep {
        /// The sweep file (TOML), e.g. sweeps/tensile-bam-quick.toml.
        sweep: PathBuf,
        /// Output directory (finished runs in it are skipped).
        #[arg(long)]
        out: PathBuf,
        /// Runs in parallel (default: the file's `threads`, 0 = one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// Profile of the sweep file to apply, e.g. quick or paper (default: the file's).
        #[arg(long)]
        profile: Option<String>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Map out the φ–n_c relation of the sample generators (the paper's Fig. 1):
    /// DIR/phi_nc.csv and DIR/summary.json.
    PhiNc {
        /// The φ–n_c sweep file (TOML), e.g. sweeps/phi-nc.toml.
        file: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        quiet: bool,
    },
    /// Fit a strength table (power law, exponential or Güttler) with uncertainties.
    Fit(dustcal_calibration::cli::FitArgs),
    /// Write a material table (T, S, Σ on a φ grid) for the SPH solver.
    Table(dustcal_calibration::cli::TableArgs),
    /// Run a porous-SPH scene (`dustcal sph SCENE.toml --out DIR`), or compare shear
    /// models on it (`dustcal sph compare SCENE.toml --models A,B,C,D --out DIR`).
    Sph(SphCommand),
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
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
}

#[derive(Subcommand)]
enum SphSub {
    /// Run a scene under several shear models; writes DIR/comparison.csv and .json.
    Compare(dustcal_sph::cli::CompareArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { scene, out, quiet } => run(&scene, &out, quiet, false),
        Command::Generate { scene, out, quiet } => run(&scene, &out, quiet, true),
        Command::Sweep {
            sweep,
            out,
            threads,
            profile,
            quiet,
        } => run_sweep(&sweep, &out, threads, profile.as_deref(), quiet),
        Command::PhiNc { file, out, quiet } => {
            dustcal::generate::run_phi_nc(&file, &out, quiet).map_err(anyhow::Error::from)
        }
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
        }) => dustcal_sph::cli::run_scene(dustcal_sph::cli::SphArgs {
            scene: scene.expect("clap requires the scene"),
            out: out.expect("clap requires --out"),
            model,
            dx,
            threads,
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(
    scene: &std::path::Path,
    out: &std::path::Path,
    quiet: bool,
    generate_only: bool,
) -> anyhow::Result<()> {
    let mut s = dustcal::scene::Scene::read(scene)?;
    if generate_only {
        s.experiment = dustcal::scene::Experiment::Generate;
        s.validate()?;
    }
    let summary = dustcal::run::run_scene(&s, out, quiet)?;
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
) -> anyhow::Result<()> {
    let file = dustcal::sweep::SweepFile::read(sweep)?.with_profile(profile)?;
    let opts = dustcal::sweep::SweepOptions {
        threads,
        quiet,
        max_new_runs: None,
    };
    let r = dustcal::sweep::run_sweep(&file, out, &opts)?;
    println!(
        "sweep '{}': {} runs, {} already done, {} ran, {} failed",
        file.sweep.name,
        r.total,
        r.skipped,
        r.ran,
        r.failed.len()
    );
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
