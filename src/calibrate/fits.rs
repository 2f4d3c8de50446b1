//! The fits and table stages: strength tables of the sweeps → fits with uncertainties
//! (`fits/<name>.json`, `fits/fits.csv`) → the material table (`material.csv`, `.json`).

use std::path::Path;

use anyhow::Context;
use dustcal_calibration::cli::fit_report_json;
use dustcal_calibration::data::{PhiRange, StrengthTable};
use dustcal_calibration::fit::{BootstrapOptions, FitOptions, FitResult, Weighting, fit};
use dustcal_calibration::laws;
use dustcal_calibration::models::Model;
use dustcal_calibration::table::{ColumnSource, MaterialTable};
use dustcal_report::manifest::FitRecord;
use serde_json::{Value, json};

use super::profile::{FitStage, Profile, Quantity, TableStage};

/// Bootstrap resamples of every fit (a second opinion on the covariance errors).
const BOOTSTRAP: usize = 1000;

/// The pooled rows of a fit: the strength tables of its sweeps, filtered by method and
/// variant.
fn rows(f: &FitStage, out: &Path) -> anyhow::Result<StrengthTable> {
    let mut points = Vec::new();
    let mut sources = Vec::new();
    for s in &f.sweeps {
        let path = out
            .join("sweeps")
            .join(s)
            .join(format!("{}.csv", super::profile::sweep_kind(f.quantity)));
        let t = StrengthTable::read_csv(&path)
            .with_context(|| format!("fit {}: reading {}", f.name, path.display()))?;
        sources.push(format!(
            "sweeps/{s}/{}.csv",
            super::profile::sweep_kind(f.quantity)
        ));
        points.extend(t.points.into_iter().filter(|p| {
            (f.methods.is_empty() || p.method.as_ref().is_some_and(|m| f.methods.contains(m)))
                && (f.variants.is_empty()
                    || p.variant.as_ref().is_some_and(|v| f.variants.contains(v)))
                && p.strength_pa.is_finite()
                && p.phi.is_finite()
        }));
    }
    Ok(StrengthTable::from_points(&sources.join(" + "), points))
}

fn model(name: &str) -> Model {
    match name {
        "exp" => Model::Exponential,
        "guttler" => Model::Guttler {
            phi_1: laws::PHI_1,
            phi_2: laws::PHI_2,
            free_phi: false,
        },
        _ => Model::PowerLaw,
    }
}

fn options(f: &FitStage) -> FitOptions {
    FitOptions {
        phi_range: PhiRange {
            phi_min: 0.0,
            phi_max: f.phi_max,
        },
        weighting: match f.weighting.as_str() {
            "relative" => Weighting::Relative,
            "unweighted" => Weighting::Unweighted,
            _ => Weighting::Auto,
        },
        bootstrap: Some(BootstrapOptions {
            resamples: BOOTSTRAP,
            seed: 1,
            kind: None,
        }),
        ..Default::default()
    }
}

/// The law of [P] (or Σ_SPH) a fit is compared with: (label, a [Pa], b) for power laws.
pub fn paper_law(name: &str, q: Quantity) -> Option<(&'static str, f64, f64)> {
    match (name, q) {
        ("T_BAM", _) => Some(("T_BAM = 11.2 φ^1.88 kPa", 11.2e3, 1.88)),
        ("T_SC", _) => Some(("T_SC = 13.4 φ^1.62 kPa", 13.4e3, 1.62)),
        ("T", _) => Some(("T = 12.6 φ^1.77 kPa", 12.6e3, 1.77)),
        ("S", _) => Some(("S = 21.7 φ^2.65 kPa", 21.7e3, 2.65)),
        (_, Quantity::Compressive) => Some((
            "Σ_SPH: p_m = 13 kPa, Δ = 0.58 (Güttler et al. 2009)",
            laws::P_M_PA,
            laws::DELTA,
        )),
        _ => None,
    }
}

/// One fit of the profile: its result, or why there is none.
fn one(f: &FitStage, out: &Path) -> anyhow::Result<Result<FitResult, String>> {
    let t = rows(f, out)?;
    let used = t.points.iter().filter(|p| p.phi < f.phi_max).count();
    let n_params = model(&f.model).n_params();
    if used <= n_params {
        return Ok(Err(format!(
            "{used} point(s) with φ < {}: a {}-parameter fit with uncertainties needs at least {}",
            f.phi_max,
            n_params,
            n_params + 1
        )));
    }
    Ok(fit(&t, &model(&f.model), &options(f)).map_err(|e| e.to_string()))
}

/// Runs every fit of the profile, writing `fits/<name>.json` and `fits/fits.csv`.
pub fn run(p: &Profile, out: &Path) -> anyhow::Result<Vec<FitRecord>> {
    let dir = out.join("fits");
    std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
    let mut recs = Vec::new();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "name",
        "quantity",
        "model",
        "param_1",
        "value_1",
        "stderr_1",
        "param_2",
        "value_2",
        "stderr_2",
        "chi2_red",
        "points",
        "runs",
        "phi_min_measured",
        "phi_max_measured",
        "phi_max_fit",
        "paper_law",
        "paper_1",
        "paper_2",
        "status",
    ])?;
    for f in &p.fits {
        let r = one(f, out)?;
        let path = dir.join(format!("{}.json", f.name));
        let status = match &r {
            Ok(res) => {
                let mut v = fit_report_json(res);
                if let Value::Object(m) = &mut v {
                    m.insert("name".into(), json!(f.name));
                    m.insert("quantity".into(), json!(f.quantity.name()));
                    m.insert("sweeps".into(), json!(f.sweeps));
                    m.insert("methods".into(), json!(f.methods));
                    m.insert("variants".into(), json!(f.variants));
                }
                let text = serde_json::to_string_pretty(&v)? + "\n";
                dustcal_persist::write_atomic(&path, text.as_bytes())
                    .with_context(|| path.display().to_string())?;
                "ok".to_string()
            }
            Err(why) => {
                // A stale fit of an earlier run must not be read as this run's.
                let _ = std::fs::remove_file(&path);
                why.clone()
            }
        };
        let law = paper_law(&f.name, f.quantity);
        let mut row: Vec<String> = vec![f.name.clone(), f.quantity.name().into(), f.model.clone()];
        match &r {
            Ok(res) => {
                for k in 0..2 {
                    row.push(res.names.get(k).cloned().unwrap_or_default());
                    row.push(
                        res.params
                            .get(k)
                            .map(|v| format!("{v:.6e}"))
                            .unwrap_or_default(),
                    );
                    row.push(
                        res.stderr
                            .get(k)
                            .map(|v| format!("{v:.6e}"))
                            .unwrap_or_default(),
                    );
                }
                let (lo, hi) = res
                    .residuals
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
                        (a.min(r.phi), b.max(r.phi))
                    });
                row.extend([
                    format!("{:.4}", res.chi2_red),
                    res.points.to_string(),
                    res.runs.to_string(),
                    format!("{lo:.4}"),
                    format!("{hi:.4}"),
                ]);
            }
            Err(_) => row.extend(std::iter::repeat_n(String::new(), 11)),
        }
        row.push(format!("{}", f.phi_max));
        match law {
            Some((l, a, b)) => row.extend([l.to_string(), format!("{a}"), format!("{b}")]),
            None => row.extend([String::new(), String::new(), String::new()]),
        }
        row.push(status.clone());
        w.write_record(&row)?;
        recs.push(FitRecord {
            name: f.name.clone(),
            quantity: f.quantity.name().into(),
            model: f.model.clone(),
            sweeps: f.sweeps.clone(),
            methods: f.methods.clone(),
            variants: f.variants.clone(),
            phi_max: f.phi_max,
            status,
        });
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    dustcal_persist::write_atomic(&dir.join("fits.csv"), &bytes)
        .with_context(|| dir.join("fits.csv").display().to_string())?;
    Ok(recs)
}

/// Writes `material.csv` and `material.json` from the fits named by `[table]`, tabulated
/// over the φ range the fits measured (rounded out to the step); returns a note.
pub fn write_table(p: &Profile, t: &TableStage, out: &Path) -> anyhow::Result<String> {
    let mut results = Vec::new();
    for name in [&t.tensile, &t.shear, &t.compressive] {
        let f = p
            .fits
            .iter()
            .find(|f| &f.name == name)
            .expect("validated: the table names fits of the profile");
        match one(f, out)? {
            Ok(r) => results.push(r),
            Err(why) => {
                anyhow::bail!("the material table needs fit {name}, which has no result: {why}")
            }
        }
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &results {
        for x in &r.residuals {
            lo = lo.min(x.phi);
            hi = hi.max(x.phi);
        }
    }
    let step = t.phi_step;
    let lo = ((lo / step).floor() * step).max(step);
    // Below φ₂ = 0.58, where the Güttler form of Σ diverges (the close-packing limit).
    let hi = ((hi / step).ceil() * step).min(laws::PHI_2 - step);
    let n = ((hi - lo) / step + 1e-9).floor() as usize;
    let grid: Vec<f64> = (0..=n)
        .map(|i| ((lo + i as f64 * step) * 1e9).round() / 1e9)
        .collect();
    let table = MaterialTable::build(
        &grid,
        [
            ColumnSource::Fit(&results[0]),
            ColumnSource::Fit(&results[1]),
            ColumnSource::Fit(&results[2]),
        ],
        Some(p.profile.name.clone()),
    )?;
    table.write(&out.join("material.csv"))?;
    table.write(&out.join("material.json"))?;
    Ok(format!(
        "{} rows, φ {} … {}, from fits {}, {}, {}",
        grid.len(),
        grid[0],
        grid[grid.len() - 1],
        t.tensile,
        t.shear,
        t.compressive
    ))
}
