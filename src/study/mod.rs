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
pub mod sph;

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

/// `[bases.NAME]`: what a rung is measured on. Either one experiment of a shipped sweep at
/// one point (`sweep`, `method`, `point`; a grain run) or one scene of the SPH solver
/// (`sph_scene`, `observable`; see [`sph`]).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Base {
    #[serde(default)]
    pub sweep: Option<PathBuf>,
    #[serde(default)]
    pub profile: Option<String>,
    #[serde(default)]
    pub method: Option<String>,
    /// The point's φ label.
    #[serde(default)]
    pub point: Option<f64>,
    #[serde(default)]
    pub variant: Option<String>,
    /// Compression bases: Σ is read at this φ grid value [-].
    #[serde(default)]
    pub sigma_at_phi: Option<f64>,
    /// SPH bases: the scene file.
    #[serde(default)]
    pub sph_scene: Option<PathBuf>,
    /// SPH bases: the summary key measured (its unit is its suffix).
    #[serde(default)]
    pub observable: Option<String>,
    /// SPH bases: dotted overrides of the scene applied before the knob's (e.g. a profile's
    /// Δx, or the lattice jitter that makes the seeds independent samples).
    #[serde(default)]
    pub set: toml::Table,
}

impl Base {
    /// Is this a scene of the SPH solver (else a grain run)?
    pub fn is_sph(&self) -> bool {
        self.sph_scene.is_some()
    }

    /// The base's fields are those of one kind, complete.
    fn check(&self, name: &str) -> Result<(), InputError> {
        let field = |f: &str| format!("bases.{name}.{f}");
        match (&self.sweep, &self.sph_scene) {
            (Some(_), Some(_)) | (None, None) => Err(InputError::invalid(
                format!("bases.{name}"),
                "give either sweep (a grain experiment) or sph_scene (an SPH scene)",
            )),
            (Some(_), None) => {
                if self.method.is_none() {
                    return Err(InputError::invalid(
                        field("method"),
                        "give the sweep's method, e.g. \"bam-center\"",
                    ));
                }
                if self.point.is_none() {
                    return Err(InputError::invalid(
                        field("point"),
                        "give the sweep point's φ label, e.g. 0.35",
                    ));
                }
                if self.observable.is_some() || !self.set.is_empty() {
                    return Err(InputError::invalid(
                        field(if self.observable.is_some() {
                            "observable"
                        } else {
                            "set"
                        }),
                        "belongs to SPH bases; a grain base measures T, S or Σ of its sweep point",
                    ));
                }
                Ok(())
            }
            (None, Some(_)) => {
                if self.observable.is_none() {
                    return Err(InputError::invalid(
                        field("observable"),
                        "give the summary key measured, e.g. \"plateau_shear_stress_Pa\"",
                    ));
                }
                for (f, given) in [
                    ("profile", self.profile.is_some()),
                    ("method", self.method.is_some()),
                    ("point", self.point.is_some()),
                    ("variant", self.variant.is_some()),
                    ("sigma_at_phi", self.sigma_at_phi.is_some()),
                ] {
                    if given {
                        return Err(InputError::invalid(
                            field(f),
                            "belongs to grain bases (sweep = ...); remove it from this SPH base",
                        ));
                    }
                }
                Ok(())
            }
        }
    }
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
    /// The trajectory-scatter twin: Δt of a grain run, the Courant factor of an SPH run,
    /// times (1 − perturbation).
    pub perturbed: bool,
    /// The run directory (relative to `DIR/runs`).
    pub dir: PathBuf,
}

/// Every cell of a study and the distinct runs behind them, by directory.
#[derive(Debug, Clone)]
pub struct Plan {
    pub cells: Vec<Cell>,
    /// The grain runs (run by the sweep runner).
    pub runs: BTreeMap<PathBuf, RunSpec>,
    /// The SPH runs.
    pub sph_runs: BTreeMap<PathBuf, sph::SphRun>,
}

impl Plan {
    /// The number of distinct runs.
    pub fn len(&self) -> usize {
        self.runs.len() + self.sph_runs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every run directory (relative to `DIR/runs`).
    pub fn dirs(&self) -> impl Iterator<Item = &PathBuf> {
        self.runs.keys().chain(self.sph_runs.keys())
    }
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
            b.check(name)?;
            let (Some(sweep), Some(method), Some(point)) = (&b.sweep, &b.method, b.point) else {
                continue;
            };
            let f = SweepFile::read(sweep)?.with_profile(b.profile.as_deref())?;
            let runs = f.runs()?;
            let run = runs
                .iter()
                .find(|r| {
                    &r.method == method
                        && (r.phi_target - point).abs() < 1e-9
                        && b.variant.as_ref().is_none_or(|v| &r.variant == v)
                })
                .ok_or_else(|| {
                    InputError::invalid(
                        format!("bases.{name}"),
                        format!(
                            "{} (profile {}) has no run of method {} at φ label {}{}",
                            sweep.display(),
                            b.profile.as_deref().unwrap_or("-"),
                            method,
                            point,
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

    /// Every cell of the study and the distinct runs behind them.
    pub fn plan(&self) -> Result<Plan, InputError> {
        let bases = self.base_runs()?;
        let sph_bases = self
            .bases
            .iter()
            .filter(|(_, b)| b.is_sph())
            .map(|(n, b)| {
                Ok((
                    n.clone(),
                    sph::BaseScene::load(n, b, self.study.seeds.len())?,
                ))
            })
            .collect::<Result<BTreeMap<_, _>, InputError>>()?;
        let mut cells = Vec::new();
        let mut runs: BTreeMap<PathBuf, RunSpec> = BTreeMap::new();
        let mut sph_runs: BTreeMap<PathBuf, sph::SphRun> = BTreeMap::new();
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
                        let cell = |perturbed: bool, dir: PathBuf| Cell {
                            knob: k.name.clone(),
                            rung: k.label_of(rung),
                            is_reference: rung == &k.reference,
                            base: b.clone(),
                            seed,
                            perturbed,
                            dir,
                        };
                        if let Some(sb) = sph_bases.get(b) {
                            let label = format!("{field}, rung {}", k.label_of(rung));
                            for perturbed in [false, true] {
                                if perturbed && si != 0 {
                                    continue;
                                }
                                let p = perturbed.then_some(self.study.perturbation);
                                let run = sb.scene(&k.sets(rung), seed, p, &label)?;
                                let dir = PathBuf::from(b).join(run.key());
                                sph_runs.entry(dir.clone()).or_insert(run);
                                cells.push(cell(perturbed, dir));
                            }
                            continue;
                        }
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
                            cells.push(cell(perturbed, dir));
                        }
                    }
                }
            }
        }
        Ok(Plan {
            cells,
            runs,
            sph_runs,
        })
    }
}

/// The observable of a base run's summary: T, S or Σ at the base's φ [Pa] of a grain
/// run, the named key of an SPH run.
pub fn observable(base: &Base, summary: &serde_json::Value) -> Option<(String, f64)> {
    if let Some(k) = &base.observable {
        return Some((k.clone(), summary.get(k)?.as_f64()?));
    }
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
