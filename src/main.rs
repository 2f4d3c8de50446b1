//! The `dustcal` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "dustcal", version, about = "Calibrate porous-dust SPH strength models from grain (DEM) simulations")]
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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run { scene, out, quiet } => run(&scene, &out, quiet, false),
        Command::Generate { scene, out, quiet } => run(&scene, &out, quiet, true),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(scene: &std::path::Path, out: &std::path::Path, quiet: bool, generate_only: bool) -> anyhow::Result<()> {
    let mut s = dustcal::scene::Scene::read(scene)?;
    if generate_only {
        s.experiment = dustcal::scene::Experiment::Generate;
        s.validate()?;
    }
    let summary = dustcal::run::run_scene(&s, out, quiet)?;
    println!("{}", serde_json::to_string_pretty(&serde_json::Value::Object(summary.0))?);
    Ok(())
}
