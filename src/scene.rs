//! The scene file (TOML): what to simulate and with which effects. Every table rejects
//! unknown keys; values are validated with messages that name the key and the fix.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::engine::effects::Effects;
use crate::engine::{DEFAULT_DT_FRACTION, DEFAULT_SKIN_RADII};
use crate::error::InputError;
use crate::generate::GeneratorSpec;
use crate::material::MaterialParams;

/// `[scene]`: name and seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneInfo {
    pub name: String,
    /// Seed of every random stream of the scene.
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub description: String,
}

/// `[integrator]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Integrator {
    /// Δt as a fraction of the sliding period P_slide = 2π√(m/k_s) (≤ 0.05).
    pub dt_fraction: f64,
    /// Verlet skin in grain radii.
    pub skin_radii: f64,
}

impl Default for Integrator {
    fn default() -> Self {
        Self {
            dt_fraction: DEFAULT_DT_FRACTION,
            skin_radii: DEFAULT_SKIN_RADII,
        }
    }
}

/// `[output]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write a row of `series.csv` every this many steps.
    pub series_every: u64,
    /// Also write the final sample (`sample.dcs`) and an OVITO file (`sample.xyz`).
    pub write_sample: bool,
    /// Write a frame of `trajectory.xyz` every this many steps (`2000`) or µm of wall
    /// travel (`"0.2 um"`); none when absent. The first and last frame are always written.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory_every: Option<TrajectoryEvery>,
    /// With a trajectory: write the bond network (`bonds.xyz`) at every this many frames
    /// (the first and last always); 0 = none.
    pub bond_frames_every: u64,
    /// Time every phase of the experiment's steps and report where the time went
    /// (`phase_*_s`, `phase_*_share` in the summary; the experiment bench scenes). No
    /// result depends on it.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub phase_times: bool,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            series_every: 1000,
            write_sample: false,
            trajectory_every: None,
            bond_frames_every: 0,
            phase_times: false,
        }
    }
}

/// How often a trajectory frame is written: every this many time steps, or every this
/// much wall travel [µm] (the largest displacement of any wall since the first frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TrajectoryEveryText", into = "TrajectoryEveryText")]
pub enum TrajectoryEvery {
    Steps(u64),
    WallTravelUm(f64),
}

/// `trajectory_every` as written in the scene: an integer (steps) or `"<x> um"`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
enum TrajectoryEveryText {
    Steps(u64),
    Travel(String),
}

impl TryFrom<TrajectoryEveryText> for TrajectoryEvery {
    type Error = String;
    fn try_from(t: TrajectoryEveryText) -> Result<Self, String> {
        const FIX: &str = "output.trajectory_every: give a number of steps (e.g. 2000) or of µm of wall travel (e.g. \"0.2 um\")";
        match t {
            TrajectoryEveryText::Steps(0) => Err(format!("{FIX}; 0 steps is not allowed")),
            TrajectoryEveryText::Steps(n) => Ok(Self::Steps(n)),
            TrajectoryEveryText::Travel(s) => {
                let number = s.trim().strip_suffix("um").map(str::trim);
                match number.and_then(|x| x.parse::<f64>().ok()) {
                    Some(d) if d.is_finite() && d > 0.0 => Ok(Self::WallTravelUm(d)),
                    _ => Err(format!("{FIX}; `{s}` is neither")),
                }
            }
        }
    }
}

impl From<TrajectoryEvery> for TrajectoryEveryText {
    fn from(t: TrajectoryEvery) -> Self {
        match t {
            TrajectoryEvery::Steps(n) => Self::Steps(n),
            TrajectoryEvery::WallTravelUm(d) => Self::Travel(format!("{d} um")),
        }
    }
}

/// `[experiment]`: what the run does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Experiment {
    /// Two grains at equilibrium; grain 0 fixed, grain 1 pulled away along x at
    /// `speed_cm_s` until the contact breaks.
    PairPulloff {
        #[serde(default = "default_pull_speed")]
        speed_cm_s: f64,
    },
    /// Free evolution of the sample for `steps` steps, optionally started with random
    /// isotropic grain velocities of magnitude `initial_speed_cm_s` (zero net momentum).
    Free {
        steps: u64,
        #[serde(default)]
        initial_speed_cm_s: f64,
    },
    /// Build the sample and write it (no time stepping).
    Generate,
    /// Tensile test ([P] §4.1; `docs/experiments.md`).
    Tensile(crate::experiment::TensileParams),
    /// Shear test ([P] §5.1; `docs/experiments.md`).
    Shear(crate::experiment::ShearParams),
    /// Compression test for Σ(φ) (model.md §7.4; `docs/experiments.md`).
    Compression(crate::experiment::CompressionParams),
    /// Throughput benchmark: warm-up, then timed steps (`docs/performance.md`).
    Bench(crate::experiment::BenchParams),
}

fn default_pull_speed() -> f64 {
    0.5
}

/// A whole scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub scene: SceneInfo,
    #[serde(default)]
    pub material: MaterialParams,
    #[serde(default)]
    pub effects: Effects,
    #[serde(default)]
    pub integrator: Integrator,
    #[serde(default)]
    pub sample: Option<GeneratorSpec>,
    pub experiment: Experiment,
    #[serde(default)]
    pub output: Output,
}

impl Scene {
    /// The scene as a checkpoint records it: its parsed content as JSON, without the
    /// free-text description (which changes nothing).
    pub fn identity(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).expect("a scene serialises to JSON");
        if let Some(info) = v
            .get_mut("scene")
            .and_then(serde_json::Value::as_object_mut)
        {
            info.remove("description");
        }
        v
    }

    /// Parses and validates a scene from TOML text; `origin` names it in messages.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, InputError> {
        let scene: Scene = toml::from_str(text)
            .map_err(|e| InputError::file(origin, format!("not a valid scene: {e}")))?;
        scene.validate()?;
        Ok(scene)
    }

    pub fn read(path: &Path) -> Result<Self, InputError> {
        Self::read_with(path, &[])
    }

    /// Reads a scene and applies command-line overrides `PATH=VALUE` first (dotted path,
    /// TOML value: `sample.slice_um=[12.0, 12.0, 12.0]`, `experiment.pull_speed_cm_s=3.0`).
    pub fn read_with(path: &Path, set: &[String]) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError::file(path, format!("cannot read the scene: {e}")))?;
        if set.is_empty() {
            return Self::parse(&text, path);
        }
        let mut table: toml::Table = toml::from_str(&text)
            .map_err(|e| InputError::file(path, format!("not a valid scene: {e}")))?;
        for kv in set {
            let Some((key, value)) = kv.split_once('=') else {
                return Err(InputError::invalid(
                    "--set",
                    format!("`{kv}` is not PATH=VALUE (e.g. --set experiment.pull_speed_cm_s=3.0)"),
                ));
            };
            let key = key.trim();
            let v: toml::Table = toml::from_str(&format!("v = {}", value.trim())).map_err(|e| {
                InputError::invalid(
                    format!("--set {key}"),
                    format!(
                        "`{}` is not a TOML value ({e}); quote strings: --set 'sample.method=\"bam\"'",
                        value.trim()
                    ),
                )
            })?;
            crate::overrides::set_path(&mut table, key, v["v"].clone())?;
        }
        let text = toml::to_string(&table)
            .map_err(|e| InputError::file(path, format!("cannot apply --set: {e}")))?;
        Self::parse(&text, path)
    }

    pub fn validate(&self) -> Result<(), InputError> {
        self.effects.validate()?;
        let i = &self.integrator;
        if !(i.skin_radii.is_finite() && i.skin_radii > 0.0) {
            return Err(InputError::invalid(
                "integrator.skin_radii",
                "must be a positive number of radii (default 0.1)",
            ));
        }
        if self.output.series_every == 0 {
            return Err(InputError::invalid(
                "output.series_every",
                "must be at least 1 step",
            ));
        }
        if self.output.bond_frames_every > 0 && self.output.trajectory_every.is_none() {
            return Err(InputError::invalid(
                "output.bond_frames_every",
                "writes bonds at trajectory frames: set output.trajectory_every as well, or remove it",
            ));
        }
        match &self.experiment {
            Experiment::PairPulloff { speed_cm_s } => {
                if !(speed_cm_s.is_finite() && *speed_cm_s > 0.0 && *speed_cm_s <= 100.0) {
                    return Err(InputError::invalid(
                        "experiment.speed_cm_s",
                        "must lie in (0, 100] cm/s; the quasi-static pull-off needs ≤ 1 cm/s",
                    ));
                }
            }
            Experiment::Free {
                steps,
                initial_speed_cm_s,
            } => {
                if *steps == 0 {
                    return Err(InputError::invalid(
                        "experiment.steps",
                        "must be at least 1",
                    ));
                }
                if !(initial_speed_cm_s.is_finite() && *initial_speed_cm_s >= 0.0) {
                    return Err(InputError::invalid(
                        "experiment.initial_speed_cm_s",
                        "must be a non-negative speed in cm/s",
                    ));
                }
                if self.sample.is_none() {
                    return Err(InputError::invalid(
                        "sample",
                        "a `free` experiment needs a [sample] table (e.g. method = \"bam\")",
                    ));
                }
            }
            Experiment::Generate => {
                if self.sample.is_none() {
                    return Err(InputError::invalid(
                        "sample",
                        "a `generate` experiment needs a [sample] table",
                    ));
                }
            }
            Experiment::Tensile(p) => {
                p.validate()?;
                self.need_sample("tensile")?;
            }
            Experiment::Shear(p) => {
                p.validate()?;
                self.need_sample("shear")?;
            }
            Experiment::Compression(p) => {
                p.validate()?;
                self.need_sample("compression")?;
            }
            Experiment::Bench(p) => {
                p.validate()?;
                self.need_sample("bench")?;
            }
        }
        Ok(())
    }

    fn need_sample(&self, kind: &str) -> Result<(), InputError> {
        if self.sample.is_none() {
            return Err(InputError::invalid(
                "sample",
                format!(
                    "a `{kind}` experiment needs a [sample] table (e.g. method = \"bam\" with slice_um)"
                ),
            ));
        }
        Ok(())
    }
}
