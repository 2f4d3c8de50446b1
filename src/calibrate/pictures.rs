//! The pictures stage: a tensile and a shear grain run (`[pictures]`) whose first and last
//! trajectory frames the report draws as slab pictures (`grain-pictures`), into
//! `pictures/tensile/` and `pictures/shear/`. The runs go through the queue of the sweeps
//! (`crate::sweep::run_sweeps`): a run whose `summary.json` exists and whose `scene.toml` is
//! the scene asked for now is done and never rerun; an interrupted one continues from its
//! checkpoint.

use std::path::PathBuf;

use anyhow::{Context, bail};

use super::profile::PicturesStage;
use crate::scene::{Experiment, Scene};
use crate::sweep::RunSpec;

/// Folder of the stage's runs in the output directory.
pub const DIR: &str = "pictures";

/// The runs of the stage, read and checked before anything runs: each scene is of the
/// experiment its key names and writes a trajectory.
pub fn load(stage: &PicturesStage) -> anyhow::Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    for (name, file) in stage.runs() {
        let scene =
            Scene::read(file).with_context(|| format!("pictures.{name}: {}", file.display()))?;
        let kind_ok = match name {
            "tensile" => matches!(scene.experiment, Experiment::Tensile(_)),
            _ => matches!(scene.experiment, Experiment::Shear(_)),
        };
        if !kind_ok {
            bail!(
                "pictures.{name}: {} is not a {name} experiment ([experiment] kind = \"{name}\")",
                file.display()
            );
        }
        if scene.output.trajectory_every.is_none() {
            bail!(
                "pictures.{name}: {} writes no trajectory: set [output] trajectory_every (a very large step count writes only the first and the last frame)",
                file.display()
            );
        }
        runs.push(RunSpec {
            method: name.into(),
            variant: "default".into(),
            phi_target: f64::NAN,
            seed: scene.scene.seed,
            dir: PathBuf::from(name),
            scene,
        });
    }
    Ok(runs)
}
