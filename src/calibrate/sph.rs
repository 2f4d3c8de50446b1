//! The SPH stage: every scene of the profile under the shear models A–D, with the strengths
//! of this run's material table (`table`) and of the published laws (`published`), into
//! `sph/<scene>/<source>/<model>/` (summary.json, series.csv), and the headline observables
//! side by side in `sph/comparison.csv`. Under model A the solver reads no column of a
//! table (Y = √(Σ_SPH T_SPH)), so A runs once, under `published`, and stands for both.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use dustcal_report::manifest::SphRecord;
use dustcal_sph::cli::{initial_phi, write_run};
use dustcal_sph::material::{MaterialTable, ShearModel, table_coverage};
use dustcal_sph::scene_file::Scene;
use serde_json::Value;

use super::profile::{SphScene, SphStage};
use crate::progress::{Progress, short_duration};

/// What an SPH run ran on (hashes of the scene and the table), beside its summary.
const INPUTS_FILE: &str = "inputs.json";

/// Strength sources of the comparison.
pub const SOURCES: [&str; 2] = ["table", "published"];

/// The scenes of the stage, read and checked before anything runs.
pub struct Plan {
    stage: SphStage,
    /// Per scene: its TOML with the profile's overrides applied.
    texts: Vec<(String, toml::Table)>,
}

fn scene_with(
    base: &toml::Table,
    model: &str,
    table: Option<&Path>,
    allow_extrapolation: bool,
    origin: &str,
) -> anyhow::Result<Scene> {
    let mut t = base.clone();
    t.insert("shear_model".into(), toml::Value::String(model.into()));
    if let Some(p) = table {
        crate::overrides::set_path(
            &mut t,
            "material.table",
            toml::Value::String(p.display().to_string()),
        )?;
        if allow_extrapolation {
            crate::overrides::set_path(
                &mut t,
                "material.allow_extrapolation",
                toml::Value::Boolean(true),
            )?;
        }
    }
    let text = toml::to_string(&t)?;
    Ok(Scene::parse(&text, origin)?)
}

impl Plan {
    pub fn load(stage: &SphStage) -> anyhow::Result<Self> {
        let mut texts = Vec::new();
        for sc in &stage.scenes {
            let text = std::fs::read_to_string(&sc.file)
                .with_context(|| format!("sph scene {}: reading {}", sc.name, sc.file.display()))?;
            let mut t: toml::Table = toml::from_str(&text)
                .with_context(|| format!("sph scene {}: {}", sc.name, sc.file.display()))?;
            crate::overrides::apply(&mut t, &sc.set)?;
            if t.get("material").and_then(|m| m.get("table")).is_some() {
                bail!(
                    "sph scene {}: {} names a material table; the calibration sets it (remove material.table)",
                    sc.name,
                    sc.file.display()
                );
            }
            for m in &stage.models {
                scene_with(&t, m, None, false, &sc.file.display().to_string())
                    .with_context(|| format!("sph scene {} under model {m}", sc.name))?;
            }
            texts.push((sc.name.clone(), t));
        }
        Ok(Self {
            stage: stage.clone(),
            texts,
        })
    }

    fn scene(&self, name: &str) -> (&SphScene, &toml::Table) {
        let i = self
            .stage
            .scenes
            .iter()
            .position(|s| s.name == name)
            .expect("a scene of the plan");
        (&self.stage.scenes[i], &self.texts[i].1)
    }

    /// The (source, model) runs of a scene.
    fn runs(&self) -> Vec<(&'static str, String)> {
        let mut v = Vec::new();
        for src in SOURCES {
            for m in &self.stage.models {
                if src == "table" && m == "A" {
                    continue;
                }
                v.push((src, m.clone()));
            }
        }
        v
    }

    pub fn runs_of(&self, _scene: &str) -> usize {
        self.runs().len()
    }

    /// Runs every missing run of `scene`; returns the number of runs and its record, or
    /// how many runs were done when Ctrl-C / SIGTERM stopped it.
    pub fn run_scene(
        &self,
        name: &str,
        out: &Path,
        progress: &Progress,
    ) -> anyhow::Result<SceneRuns> {
        let (spec, base) = self.scene(name);
        // As given (relative to the working directory when `out` is): no machine path in
        // the summaries.
        let table_path = out.join("material.csv");
        let table = MaterialTable::read(&table_path).with_context(|| {
            format!(
                "{}: the SPH stage needs this run's material table",
                table_path.display()
            )
        })?;
        let origin = spec.file.display().to_string();
        // Does the scene stay inside the φ range the table measured (for the models that
        // read it)? If not, it runs clamped at the table's ends and the report says so.
        let mut extrapolated = None;
        for m in &self.stage.models {
            let sc = scene_with(base, m, None, false, &origin)?;
            let model = ShearModel::parse(m).expect("validated model");
            if let Err(why) = table_coverage(&table, model, sc.phi_span()) {
                extrapolated = Some(why);
                break;
            }
        }
        let table_hash = format!(
            "{:016x}",
            dustcal_persist::fnv1a64(&std::fs::read(&table_path)?)
        );
        let runs = self.runs();
        for (k, (src, m)) in runs.iter().enumerate() {
            if crate::checkpoint::interrupted() {
                // Ctrl-C / SIGTERM: stop between runs (an SPH run takes minutes at most);
                // the finished ones are kept.
                return Ok(SceneRuns::Interrupted { done: k });
            }
            let dir = run_dir(out, name, src, m);
            let table = (*src == "table").then_some(table_path.as_path());
            let sc = scene_with(base, m, table, extrapolated.is_some(), &origin)?;
            // A run is done when its summary exists and it ran this scene on this table.
            let inputs = serde_json::json!({
                "scene_toml_fnv1a64": format!("{:016x}", dustcal_persist::fnv1a64(toml::to_string(base)?.as_bytes())),
                "shear_model": m,
                "source": src,
                "table_fnv1a64": if *src == "table" { Some(table_hash.clone()) } else { None },
            });
            let inputs_path = dir.join(INPUTS_FILE);
            if dir.join("summary.json").exists()
                && std::fs::read(&inputs_path)
                    .ok()
                    .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
                    .is_some_and(|v| v == inputs)
            {
                progress.inc(&format!("{src}/{m} already done"));
                continue;
            }
            let (_, warnings) = sc.material(initial_phi(&sc))?;
            let threads = match self.stage.threads {
                0 => rayon::current_num_threads(),
                n => n,
            };
            let res = crate::engine::parallel::pool_of(threads, "sph.threads")?
                .install(|| dustcal_sph::runners::run(&sc, Some(&dir)))
                .with_context(|| format!("sph scene {name}, {src}, model {m}"))?;
            write_run(&dir, &res, &sc)?;
            dustcal_persist::write_atomic(
                &inputs_path,
                serde_json::to_string_pretty(&inputs)?.as_bytes(),
            )?;
            let wall = res
                .summary
                .get("wall_seconds")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN);
            let mut what = format!("{src}/{m} done in {}", short_duration(wall));
            if !warnings.is_empty() {
                what += &format!(" ({} warning(s) in its summary)", warnings.len());
            }
            progress.inc(&what);
        }
        let rec = SphRecord {
            name: name.into(),
            file: origin,
            models: self.stage.models.clone(),
            sources: SOURCES.map(String::from).to_vec(),
            observable: spec.observable.clone(),
            overrides: spec
                .set
                .iter()
                .map(|(k, v)| format!("{k} = {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            extrapolated,
        };
        Ok(SceneRuns::Done {
            units: runs.len(),
            record: Box::new(rec),
        })
    }
}

/// How the runs of a scene ended.
pub enum SceneRuns {
    Done {
        units: usize,
        record: Box<SphRecord>,
    },
    Interrupted {
        done: usize,
    },
}

/// The directory of one SPH run.
pub fn run_dir(out: &Path, scene: &str, source: &str, model: &str) -> PathBuf {
    out.join("sph").join(scene).join(source).join(model)
}

/// `sph/comparison.csv`: scene, observable, source, model, value, dir (one row per run; A
/// under `table` repeats the published run, which it is).
pub fn write_comparison(out: &Path, recs: &[SphRecord]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "scene",
        "observable",
        "source",
        "model",
        "value",
        "dir",
        "note",
    ])?;
    for r in recs {
        for src in SOURCES {
            for m in &r.models {
                let run_src = if src == "table" && m == "A" {
                    "published"
                } else {
                    src
                };
                let dir = run_dir(out, &r.name, run_src, m);
                let Some(v) = std::fs::read(dir.join("summary.json"))
                    .ok()
                    .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
                else {
                    continue;
                };
                let value = v.get(&r.observable).and_then(Value::as_f64);
                let mut note = String::new();
                if run_src != src {
                    note = "model A reads no table column: the published run".into();
                } else if src == "table"
                    && let Some(x) = &r.extrapolated
                {
                    note = format!("table clamped at its ends: {x}");
                }
                let rel = dir.strip_prefix(out).unwrap_or(&dir).display().to_string();
                w.write_record([
                    r.name.as_str(),
                    r.observable.as_str(),
                    src,
                    m.as_str(),
                    &value.map(|x| format!("{x:.6e}")).unwrap_or_default(),
                    &rel,
                    &note,
                ])?;
            }
        }
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    let p = out.join("sph").join("comparison.csv");
    std::fs::create_dir_all(out.join("sph"))?;
    dustcal_persist::write_atomic(&p, &bytes).with_context(|| p.display().to_string())
}
