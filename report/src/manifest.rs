//! `calibrate.json`: what a calibration ran, with which profile and revision, and what each
//! stage cost. Written by `dustcal calibrate` after every stage (atomically), read by
//! `dustcal report` to lay out the report. Plain data: a user can read it.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::ReportError;

/// File name of the manifest inside a calibration directory.
pub const FILE_NAME: &str = "calibrate.json";
/// Version of the manifest format.
pub const FORMAT_VERSION: u32 = 1;

/// The manifest of one calibration directory.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    /// Profile name (`smoke`, `quick`, …) and its one-line description.
    pub profile: String,
    pub profile_description: String,
    /// The profile file it was read from (relative to the working directory).
    pub profile_file: String,
    /// The command line of the last `dustcal calibrate` into this directory.
    pub command: String,
    /// `dustcal` version and build fingerprint (hash of the engine's sources).
    pub version: String,
    pub build_fingerprint: String,
    /// `git describe`-like revision of the working tree it ran in ("unknown" outside git).
    pub revision: String,
    /// First start and last update (UTC, RFC 3339).
    pub started_utc: String,
    pub updated_utc: String,
    /// Stages in the order they run.
    pub stages: Vec<StageRecord>,
    /// Grain-engine sweeps by name (their directory is `sweeps/<name>`).
    pub sweeps: BTreeMap<String, SweepRecord>,
    /// Fits by name (their file is `fits/<name>.json`).
    pub fits: Vec<FitRecord>,
    /// SPH scenes by name (their directory is `sph/<name>`).
    pub sph: Vec<SphRecord>,
    /// Threads (runs side by side) the calibration used.
    pub threads: usize,
}

/// One stage: what it is and what it cost.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StageRecord {
    /// `phi-nc`, `sweep:<name>`, `fits`, `table`, `sph:<scene>`, `report`.
    pub name: String,
    /// `pending`, `done`, `failed`, `interrupted`.
    pub status: String,
    /// Wall and CPU time [s] spent in this stage, summed over every invocation.
    pub wall_s: f64,
    pub cpu_s: f64,
    /// Units of work (runs) in the stage, and how many are finished.
    pub units: usize,
    pub units_done: usize,
    /// Last message (an error, or what was skipped).
    pub note: String,
}

/// One sweep of the calibration.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SweepRecord {
    /// Sweep file and the profile of it that ran.
    pub file: String,
    pub profile: String,
    /// `tensile`, `shear` or `compression`.
    pub kind: String,
    /// Seeds per point.
    pub seeds: Vec<u64>,
    /// One line on the sample sizes (from the sweep profile's description).
    pub sizes: String,
}

/// One fit: which rows of which sweeps, which model.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct FitRecord {
    /// `T_BAM`, `T_SC`, `T`, `S`, `Sigma`, …
    pub name: String,
    /// `tensile`, `shear` or `compressive`.
    pub quantity: String,
    /// `power`, `exp`, `guttler`.
    pub model: String,
    pub sweeps: Vec<String>,
    /// Rows kept (empty: all).
    pub methods: Vec<String>,
    pub variants: Vec<String>,
    pub phi_max: f64,
    /// `ok`, or why the fit is missing (too few points, …).
    pub status: String,
}

/// One SPH scene of the comparison.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SphRecord {
    pub name: String,
    pub file: String,
    /// Shear models run (A–D) and the strength sources (`table`, `published`).
    pub models: Vec<String>,
    pub sources: Vec<String>,
    /// Summary key of the headline observable, e.g. `plateau_stress_Pa`.
    pub observable: String,
    /// Overrides applied to the scene (dotted keys), as text.
    pub overrides: String,
    /// Set when the scene's φ lies outside the φ range the table measured: the run used the
    /// table anyway (clamped at its ends) and the report says so.
    pub extrapolated: Option<String>,
}

impl Manifest {
    pub fn read(dir: &Path) -> Result<Self, ReportError> {
        let p = dir.join(FILE_NAME);
        let text = std::fs::read_to_string(&p).map_err(|e| ReportError::io(&p, e))?;
        serde_json::from_str(&text).map_err(|e| {
            ReportError::bad(
                p.display().to_string(),
                format!("not a calibration manifest ({e}); run `dustcal calibrate` into it"),
            )
        })
    }

    pub fn write(&self, dir: &Path) -> Result<(), ReportError> {
        let p = dir.join(FILE_NAME);
        let text = serde_json::to_string_pretty(self).expect("the manifest serialises") + "\n";
        dustcal_persist::write_atomic(&p, text.as_bytes()).map_err(|e| ReportError::io(&p, e))
    }

    pub fn stage(&self, name: &str) -> Option<&StageRecord> {
        self.stages.iter().find(|s| s.name == name)
    }

    pub fn stage_mut(&mut self, name: &str) -> &mut StageRecord {
        if let Some(i) = self.stages.iter().position(|s| s.name == name) {
            return &mut self.stages[i];
        }
        self.stages.push(StageRecord {
            name: name.to_string(),
            status: "pending".into(),
            ..Default::default()
        });
        self.stages.last_mut().expect("just pushed")
    }

    /// Total wall and CPU time of every stage [s].
    pub fn totals(&self) -> (f64, f64) {
        self.stages
            .iter()
            .fold((0.0, 0.0), |(w, c), s| (w + s.wall_s, c + s.cpu_s))
    }
}
