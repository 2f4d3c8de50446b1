//! `dustcal study accuracy --profile NAME --out DIR`: what accuracy costs in time. For each
//! knob of a study file (`studies/<name>.toml`) a ladder of settings runs on the same samples
//! (seeds) of a few base experiments (a tensile, a shear, a compression run of a shipped
//! sweep at one φ); every rung measures the deviation of T, S and Σ from the knob's reference
//! rung, the scatter of independent samples at that rung, the trajectory scatter of one run
//! whose Δt is perturbed by a tiny relative amount, and the CPU time of a run. A deviation
//! smaller than twice the combined standard error is reported as not resolved.
//!
//! Runs are shared: every rung whose resolved scene equals another's (a knob's default is
//! every other knob's default) runs once. The study resumes like a sweep: a finished run
//! (its `summary.json`) is never rerun.

pub mod accuracy;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::scene::Scene;
use crate::sweep::{RunSpec, SweepFile};

/// `[study]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyInfo {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Independent samples at every rung.
    pub seeds: Vec<u64>,
    /// Relative change of Δt of the trajectory-scatter run (first seed) [-].
    #[serde(default = "default_perturbation")]
    pub perturbation: f64,
    /// Runs side by side (0 = one per core).
    #[serde(default)]
    pub threads: usize,
}

fn default_perturbation() -> f64 {
    1e-3
}

/// `[bases.NAME]`: one experiment of a shipped sweep at one point.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Base {
    pub sweep: PathBuf,
    #[serde(default)]
    pub profile: Option<String>,
    pub method: String,
    /// The point's φ label.
    pub point: f64,
    #[serde(default)]
    pub variant: Option<String>,
    /// Compression bases: Σ is read at this φ grid value [-].
    #[serde(default)]
    pub sigma_at_phi: Option<f64>,
}

/// `[[knobs]]`: a ladder of settings of one dotted scene key.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Knob {
    pub name: String,
    /// What the knob is, for legends.
    #[serde(default)]
    pub label: String,
    /// The dotted scene keys the rung values set (usually one; several move together).
    /// Empty when every rung is a table of dotted keys and values (several keys per rung,
    /// e.g. a cake size and the aggregate it is sliced from).
    #[serde(default)]
    pub keys: Vec<String>,
    pub rungs: Vec<toml::Value>,
    /// Names of the rungs (default: their values).
    #[serde(default)]
    pub labels: Vec<String>,
    /// The rung the others are compared with (the finest setting; for a model choice the
    /// default).
    pub reference: toml::Value,
    /// The bases the knob applies to.
    pub bases: Vec<String>,
    /// `numerics` (a rung trades accuracy for time) or `model` (a choice the spec left
    /// open: its spread is a systematic band, not an error).
    #[serde(default = "default_kind")]
    pub kind: String,
}

fn default_kind() -> String {
    "numerics".into()
}

/// A study file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    pub study: StudyInfo,
    pub bases: BTreeMap<String, Base>,
    pub knobs: Vec<Knob>,
    #[serde(skip)]
    pub path: PathBuf,
}

/// The folder of the shipped study files.
pub const STUDY_DIR: &str = "studies";

/// One measured run of the study: which knob, rung, base and seed it stands for, and the
/// run it is (shared between rungs with the same scene).
#[derive(Debug, Clone)]
pub struct Cell {
    pub knob: String,
    pub rung: String,
    pub is_reference: bool,
    pub base: String,
    pub seed: u64,
    /// The trajectory-scatter twin (Δt × (1 + perturbation)).
    pub perturbed: bool,
    /// The run directory (relative to `DIR/runs`).
    pub dir: PathBuf,
}

/// The text of a TOML value as a rung label (`0.025`, `"original"` → `original`).
pub fn rung_label(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

impl Knob {
    /// The name of rung `v`: its label, or its value.
    pub fn label_of(&self, v: &toml::Value) -> String {
        self.rungs
            .iter()
            .position(|r| r == v)
            .and_then(|i| self.labels.get(i).cloned())
            .unwrap_or_else(|| rung_label(v))
    }

    /// The dotted keys and values rung `v` sets.
    fn sets(&self, v: &toml::Value) -> Vec<(String, toml::Value)> {
        match (self.keys.is_empty(), v) {
            (true, toml::Value::Table(t)) => {
                t.iter().map(|(k, x)| (k.clone(), x.clone())).collect()
            }
            _ => self.keys.iter().map(|k| (k.clone(), v.clone())).collect(),
        }
    }
}

fn scene_with(base: &Scene, sets: &[(String, toml::Value)]) -> Result<Scene, InputError> {
    let mut t = toml::Table::try_from(base)
        .map_err(|e| InputError::invalid("study", format!("scene does not serialise: {e}")))?;
    for (k, v) in sets {
        crate::overrides::set_path(&mut t, k, v.clone())?;
    }
    let s: Scene = toml::Value::Table(t)
        .try_into()
        .map_err(|e| InputError::invalid("study", format!("not a valid scene: {e}")))?;
    s.validate()?;
    Ok(s)
}

/// A short stable hash of a scene's resolved text (the run directory of shared runs).
fn scene_key(s: &Scene) -> String {
    let text = crate::run::resolved_scene_text(s).unwrap_or_default();
    format!("{:016x}", dustcal_persist::fnv1a64(text.as_bytes()))
}

impl StudyFile {
    /// A study file by name (in `studies/`) or path.
    pub fn find(name_or_path: &str) -> Result<Self, InputError> {
        let p = Path::new(name_or_path);
        let path = if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
            p.to_path_buf()
        } else {
            Path::new(STUDY_DIR).join(format!("{name_or_path}.toml"))
        };
        let text = std::fs::read_to_string(&path).map_err(|e| {
            InputError::file(
                &path,
                format!("cannot read the study file ({e}); shipped studies are in {STUDY_DIR}/"),
            )
        })?;
        let mut f: StudyFile = toml::from_str(&text)
            .map_err(|e| InputError::file(&path, format!("not a valid study file: {e}")))?;
        f.path = path;
        f.plan()?;
        Ok(f)
    }

    /// The base run of every (base, seed): the sweep point's run with the study's seed.
    fn base_runs(&self) -> Result<BTreeMap<(String, u64), RunSpec>, InputError> {
        if self.study.seeds.is_empty() {
            return Err(InputError::invalid(
                "study.seeds",
                "give at least two seeds",
            ));
        }
        if !(self.study.perturbation > 0.0 && self.study.perturbation < 0.1) {
            return Err(InputError::invalid(
                "study.perturbation",
                "must lie in (0, 0.1); use 1e-3",
            ));
        }
        let mut out = BTreeMap::new();
        for (name, b) in &self.bases {
            let f = SweepFile::read(&b.sweep)?.with_profile(b.profile.as_deref())?;
            let runs = f.runs()?;
            let run = runs
                .iter()
                .find(|r| {
                    r.method == b.method
                        && (r.phi_target - b.point).abs() < 1e-9
                        && b.variant.as_ref().is_none_or(|v| &r.variant == v)
                })
                .ok_or_else(|| {
                    InputError::invalid(
                        format!("bases.{name}"),
                        format!(
                            "{} (profile {}) has no run of method {} at φ label {}{}",
                            b.sweep.display(),
                            b.profile.as_deref().unwrap_or("-"),
                            b.method,
                            b.point,
                            b.variant
                                .as_ref()
                                .map(|v| format!(", variant {v}"))
                                .unwrap_or_default()
                        ),
                    )
                })?;
            for &seed in &self.study.seeds {
                let mut r = run.clone();
                r.seed = seed;
                r.scene.scene.seed = seed;
                // One name for every rung: identical physics is an identical scene.
                r.scene.scene.name = format!("study/{name}/s{seed}");
                out.insert((name.clone(), seed), r);
            }
        }
        Ok(out)
    }

    /// Every cell of the study and the distinct runs behind them (by directory).
    pub fn plan(&self) -> Result<(Vec<Cell>, BTreeMap<PathBuf, RunSpec>), InputError> {
        let bases = self.base_runs()?;
        let mut cells = Vec::new();
        let mut runs: BTreeMap<PathBuf, RunSpec> = BTreeMap::new();
        for (i, k) in self.knobs.iter().enumerate() {
            let field = format!("knobs[{i}] ({})", k.name);
            if k.rungs.len() < 2 {
                return Err(InputError::invalid(field, "give at least two rungs"));
            }
            if k.keys.is_empty() && !k.rungs.iter().all(toml::Value::is_table) {
                return Err(InputError::invalid(
                    format!("{field}.keys"),
                    "give the keys the rungs set, or make every rung a table of dotted keys",
                ));
            }
            if !k.labels.is_empty() && k.labels.len() != k.rungs.len() {
                return Err(InputError::invalid(
                    format!("{field}.labels"),
                    "give one label per rung",
                ));
            }
            if !k.rungs.contains(&k.reference) {
                return Err(InputError::invalid(
                    format!("{field}.reference"),
                    "must be one of the rungs",
                ));
            }
            if !["numerics", "model"].contains(&k.kind.as_str()) {
                return Err(InputError::invalid(
                    format!("{field}.kind"),
                    "use numerics or model",
                ));
            }
            if let Some(b) = k.bases.iter().find(|b| !self.bases.contains_key(*b)) {
                return Err(InputError::invalid(
                    format!("{field}.bases"),
                    format!("\"{b}\" is not a [bases] entry"),
                ));
            }
            for rung in &k.rungs {
                for b in &k.bases {
                    for (si, &seed) in self.study.seeds.iter().enumerate() {
                        let base = &bases[&(b.clone(), seed)];
                        let scene = scene_with(&base.scene, &k.sets(rung)).map_err(|e| {
                            InputError::invalid(
                                format!("{field}, rung {}", k.label_of(rung)),
                                e.to_string(),
                            )
                        })?;
                        let mut variants = vec![(false, scene.clone())];
                        if si == 0 {
                            let mut s = scene.clone();
                            // Smaller, not larger: a rung may sit at the Δt stability limit.
                            s.integrator.dt_fraction *= 1.0 - self.study.perturbation;
                            s.validate().map_err(|e| {
                                InputError::invalid(
                                    format!("{field}, perturbed rung"),
                                    e.to_string(),
                                )
                            })?;
                            variants.push((true, s));
                        }
                        for (perturbed, s) in variants {
                            let dir = PathBuf::from(b).join(scene_key(&s));
                            runs.entry(dir.clone()).or_insert_with(|| RunSpec {
                                method: base.method.clone(),
                                variant: format!("{}={}", k.name, k.label_of(rung)),
                                phi_target: base.phi_target,
                                seed,
                                dir: dir.clone(),
                                scene: s,
                            });
                            cells.push(Cell {
                                knob: k.name.clone(),
                                rung: k.label_of(rung),
                                is_reference: rung == &k.reference,
                                base: b.clone(),
                                seed,
                                perturbed,
                                dir,
                            });
                        }
                    }
                }
            }
        }
        Ok((cells, runs))
    }
}

/// The observable of a base run's summary: T, S or Σ at the base's φ [Pa].
pub fn observable(base: &Base, summary: &serde_json::Value) -> Option<(String, f64)> {
    if let Some(phi) = base.sigma_at_phi {
        let at = summary.get("compressive_strength_Pa_at")?;
        let v = at
            .as_object()?
            .iter()
            .find(|(k, _)| k.parse::<f64>().is_ok_and(|x| (x - phi).abs() < 1e-9))?
            .1
            .as_f64()?;
        return Some((format!("Sigma_at_{phi}_Pa"), v));
    }
    for k in ["tensile_strength_Pa", "shear_strength_Pa"] {
        if let Some(v) = summary.get(k).and_then(serde_json::Value::as_f64) {
            return Some((k.to_string(), v));
        }
    }
    None
}
