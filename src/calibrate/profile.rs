//! Calibration profiles (`profiles/<name>.toml`): which sweeps run with which of their own
//! profiles, the φ–n_c map, the fits, the material table and the SPH scenes of the
//! comparison. Profiles are data: the code knows no profile by name.
//!
//! ```toml
//! [profile]
//! name = "smoke"
//! description = "…"
//! threads = 0                       # runs side by side (0 = one per core)
//!
//! [phi_nc]                          # optional: the φ–n_c map ([P] Fig. 1)
//! file = "sweeps/phi-nc.toml"
//! set = { "sweep.bam_particles" = 3000 }
//! expected_minutes = 0.3
//!
//! [sweeps.tensile-bam]              # output in DIR/sweeps/tensile-bam
//! file = "sweeps/tensile-bam.toml"
//! profile = "smoke"                 # the sweep file's [profiles.smoke]
//! expected_minutes = 1.5            # measured here; the ETA before a run finished
//!
//! [[fits]]
//! name = "T_BAM"
//! quantity = "tensile"              # tensile | shear | compressive
//! sweeps = ["tensile-bam"]
//! model = "power"                   # power | exp | guttler
//! methods = []                      # rows kept (empty: all); also `variants`
//!
//! [table]                           # the material table: which fit gives each column
//! tensile = "T"
//! shear = "S"
//! compressive = "Sigma"
//!
//! [sph]
//! models = ["A", "B", "C", "D"]
//! [[sph.scenes]]
//! name = "simple-shear"
//! file = "sph/scenes/simple-shear.toml"
//! observable = "plateau_shear_stress_Pa"
//! set = { "numerics.dx_m" = 2.0e-4 }
//!
//! [pictures]                        # optional: grain runs drawn as pictures in the report
//! tensile = "scenes/picture-tensile.toml"   # output in DIR/pictures/tensile
//! shear = "scenes/picture-shear.toml"       # output in DIR/pictures/shear
//! expected_minutes = 1.8
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::InputError;

/// `[profile]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileInfo {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Runs side by side (0 = one per core).
    #[serde(default)]
    pub threads: usize,
}

/// `[phi_nc]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhiNcStage {
    pub file: PathBuf,
    /// Dotted-path overrides of the φ–n_c file, e.g. `{ "sweep.bam_particles" = 3000 }`.
    #[serde(default)]
    pub set: toml::Table,
    #[serde(default)]
    pub expected_minutes: Option<f64>,
}

/// `[sweeps.NAME]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepStage {
    pub file: PathBuf,
    /// The profile of the sweep file to apply (default: the file's own default).
    #[serde(default)]
    pub profile: Option<String>,
    /// Wall minutes this sweep took here (the stage's ETA before a run finished).
    #[serde(default)]
    pub expected_minutes: Option<f64>,
}

/// The quantity a fit describes (the material table's column).
pub use dustcal_calibration::table::Quantity;

/// The sweep kind whose tables hold quantity `q`.
pub fn sweep_kind(q: Quantity) -> &'static str {
    match q {
        Quantity::Tensile => "tensile",
        Quantity::Shear => "shear",
        Quantity::Compressive => "compression",
    }
}

/// `[[fits]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitStage {
    pub name: String,
    pub quantity: Quantity,
    /// Sweeps whose strength tables are pooled.
    pub sweeps: Vec<String>,
    /// `power`, `exp` or `guttler`.
    #[serde(default = "default_model")]
    pub model: String,
    /// Rows kept by their `method` / `variant` column (empty: all).
    #[serde(default)]
    pub methods: Vec<String>,
    #[serde(default)]
    pub variants: Vec<String>,
    /// Rows with φ below this (the paper fits φ < 0.5).
    #[serde(default = "default_phi_max")]
    pub phi_max: f64,
    /// `auto` (inverse variance of the seeds' spread where every point has one, else
    /// unweighted), `relative` (equal relative errors) or `unweighted`.
    #[serde(default = "default_weighting")]
    pub weighting: String,
}

fn default_weighting() -> String {
    "auto".into()
}

fn default_model() -> String {
    "power".into()
}
fn default_phi_max() -> f64 {
    0.5
}

/// `[table]`: the fit behind each column of the material table.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableStage {
    pub tensile: String,
    pub shear: String,
    pub compressive: String,
    /// φ step of the table [-] over the measured range (default 0.01).
    #[serde(default = "default_step")]
    pub phi_step: f64,
}

fn default_step() -> f64 {
    0.01
}

/// `[[sph.scenes]]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphScene {
    pub name: String,
    pub file: PathBuf,
    /// The summary key compared across models, e.g. `plateau_stress_Pa`.
    pub observable: String,
    /// Dotted-path overrides of the scene (resolution, duration).
    #[serde(default)]
    pub set: toml::Table,
    #[serde(default)]
    pub expected_minutes: Option<f64>,
}

/// `[sph]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphStage {
    #[serde(default = "default_models")]
    pub models: Vec<String>,
    /// Worker threads of each SPH run (0 = one per core; results do not depend on it).
    #[serde(default)]
    pub threads: usize,
    pub scenes: Vec<SphScene>,
}

fn default_models() -> Vec<String> {
    ["A", "B", "C", "D"].map(String::from).to_vec()
}

/// `[pictures]`: a tensile and a shear run whose first and last trajectory frames the
/// report draws (`grain-pictures`). Scene paths are relative to the working directory (the
/// repository root), as every file path of a profile.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PicturesStage {
    /// A tensile scene with `[output] trajectory_every` (runs into `DIR/pictures/tensile`).
    #[serde(default)]
    pub tensile: Option<PathBuf>,
    /// A shear scene with `[output] trajectory_every` (runs into `DIR/pictures/shear`).
    #[serde(default)]
    pub shear: Option<PathBuf>,
    /// Wall minutes of both runs here (the stage's ETA before a run finished).
    #[serde(default)]
    pub expected_minutes: Option<f64>,
}

impl PicturesStage {
    /// The runs of the stage: (name, which is also the experiment kind and the directory
    /// under `DIR/pictures`, scene file).
    pub fn runs(&self) -> Vec<(&'static str, &Path)> {
        [("tensile", &self.tensile), ("shear", &self.shear)]
            .into_iter()
            .filter_map(|(n, f)| f.as_deref().map(|f| (n, f)))
            .collect()
    }
}

/// A calibration profile file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    pub profile: ProfileInfo,
    #[serde(default)]
    pub phi_nc: Option<PhiNcStage>,
    /// Sweeps by name, run in this (alphabetical) order.
    #[serde(default)]
    pub sweeps: BTreeMap<String, SweepStage>,
    #[serde(default)]
    pub fits: Vec<FitStage>,
    #[serde(default)]
    pub table: Option<TableStage>,
    #[serde(default)]
    pub sph: Option<SphStage>,
    #[serde(default)]
    pub pictures: Option<PicturesStage>,
    /// Where it was read from (not a key).
    #[serde(skip)]
    pub path: PathBuf,
}

/// The folder of the shipped profiles.
pub const PROFILE_DIR: &str = "profiles";

impl Profile {
    /// The profile `name_or_path`: a path to a `.toml` file, or the name of one in
    /// `profiles/`.
    pub fn find(name_or_path: &str) -> Result<Self, InputError> {
        let p = Path::new(name_or_path);
        let path = if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
            p.to_path_buf()
        } else {
            Path::new(PROFILE_DIR).join(format!("{name_or_path}.toml"))
        };
        if !path.exists() {
            let have: Vec<String> = std::fs::read_dir(PROFILE_DIR)
                .into_iter()
                .flatten()
                .flatten()
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().to_string();
                    n.strip_suffix(".toml").map(str::to_string)
                })
                .collect();
            return Err(InputError::invalid(
                "--profile",
                format!(
                    "no profile file {} (run from the repository root; shipped profiles: {})",
                    path.display(),
                    if have.is_empty() {
                        "none found here".into()
                    } else {
                        have.join(", ")
                    }
                ),
            ));
        }
        Self::read(&path)
    }

    pub fn read(path: &Path) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError::file(path, format!("cannot read the profile: {e}")))?;
        let mut p: Profile = toml::from_str(&text)
            .map_err(|e| InputError::file(path, format!("not a valid calibration profile: {e}")))?;
        p.path = path.to_path_buf();
        p.validate()?;
        Ok(p)
    }

    /// Every name a stage refers to exists; fits have what they need.
    pub fn validate(&self) -> Result<(), InputError> {
        for (i, f) in self.fits.iter().enumerate() {
            let field = format!("fits[{i}] ({})", f.name);
            if f.sweeps.is_empty() {
                return Err(InputError::invalid(
                    format!("{field}.sweeps"),
                    "name at least one sweep of [sweeps]",
                ));
            }
            if let Some(s) = f.sweeps.iter().find(|s| !self.sweeps.contains_key(*s)) {
                return Err(InputError::invalid(
                    format!("{field}.sweeps"),
                    format!(
                        "\"{s}\" is not a sweep of this profile (have: {})",
                        self.sweeps.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
            if !["power", "exp", "guttler"].contains(&f.model.as_str()) {
                return Err(InputError::invalid(
                    format!("{field}.model"),
                    format!("\"{}\" is unknown: use power, exp or guttler", f.model),
                ));
            }
            if !["auto", "relative", "unweighted"].contains(&f.weighting.as_str()) {
                return Err(InputError::invalid(
                    format!("{field}.weighting"),
                    format!(
                        "\"{}\" is unknown: use auto, relative or unweighted",
                        f.weighting
                    ),
                ));
            }
            if !(f.phi_max > 0.0 && f.phi_max <= 1.0) {
                return Err(InputError::invalid(
                    format!("{field}.phi_max"),
                    "must lie in (0, 1]; the paper fits φ < 0.5",
                ));
            }
            if self.fits[..i].iter().any(|g| g.name == f.name) {
                return Err(InputError::invalid(
                    format!("{field}.name"),
                    "two fits have this name: give each its own",
                ));
            }
        }
        if let Some(t) = &self.table {
            for (col, fit, q) in [
                ("tensile", &t.tensile, Quantity::Tensile),
                ("shear", &t.shear, Quantity::Shear),
                ("compressive", &t.compressive, Quantity::Compressive),
            ] {
                match self.fits.iter().find(|f| &f.name == fit) {
                    None => {
                        return Err(InputError::invalid(
                            format!("table.{col}"),
                            format!("\"{fit}\" names no [[fits]] entry"),
                        ));
                    }
                    Some(f) if f.quantity != q => {
                        return Err(InputError::invalid(
                            format!("table.{col}"),
                            format!("fit \"{fit}\" is a {} fit", f.quantity.name()),
                        ));
                    }
                    _ => {}
                }
            }
            if !(t.phi_step > 0.0 && t.phi_step <= 0.1) {
                return Err(InputError::invalid(
                    "table.phi_step",
                    "must lie in (0, 0.1]; use 0.01",
                ));
            }
        }
        if let Some(s) = &self.sph {
            if s.scenes.is_empty() {
                return Err(InputError::invalid(
                    "sph.scenes",
                    "give at least one [[sph.scenes]] or remove [sph]",
                ));
            }
            if let Some(m) = s
                .models
                .iter()
                .find(|m| !["A", "B", "C", "D"].contains(&m.as_str()))
            {
                return Err(InputError::invalid(
                    "sph.models",
                    format!("\"{m}\" is unknown: use A, B, C or D"),
                ));
            }
            if self.table.is_none() {
                return Err(InputError::invalid(
                    "sph",
                    "the SPH comparison reads this run's material table: add a [table]",
                ));
            }
            for (i, sc) in s.scenes.iter().enumerate() {
                if s.scenes[..i].iter().any(|o| o.name == sc.name) {
                    return Err(InputError::invalid(
                        format!("sph.scenes[{i}].name"),
                        "two scenes have this name",
                    ));
                }
            }
        }
        if let Some(p) = &self.pictures {
            if p.runs().is_empty() {
                return Err(InputError::invalid(
                    "pictures",
                    "name a `tensile` or a `shear` scene, or remove [pictures]",
                ));
            }
            if let Some(m) = p.expected_minutes
                && !(m.is_finite() && m >= 0.0)
            {
                return Err(InputError::invalid(
                    "pictures.expected_minutes",
                    "must be a number of minutes ≥ 0",
                ));
            }
        }
        Ok(())
    }
}
