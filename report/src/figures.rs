//! The figures of a report, each built from the files of a calibration directory. A figure
//! whose data the profile did not produce is [`Outcome::Skipped`] with the reason, never
//! drawn empty; one whose raw inputs are not committed and not here is
//! [`Outcome::InputsAbsent`], and an earlier drawing of it is kept. Laws: [P] = Seizinger, Speith & Kley 2013; T_SPH of Blum & Schräpler 2004;
//! Σ_SPH of Güttler et al. 2009 (all in `dustcal_calibration::laws`).

use dustcal_calibration::columns as col;
use std::path::{Path, PathBuf};

use dustcal_calibration::laws;
use serde_json::Value;

use crate::data::{Csv, num, read_json};
use crate::error::ReportError;
use crate::manifest::Manifest;
use crate::plot::{Axis, Figure, Marker, Panel, Series, Style};

/// A calibration directory and its manifest.
pub struct Calibration {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

/// A figure drawn, or the reason it is left out.
pub enum Outcome {
    Drawn {
        figure: Figure,
        /// What the figure shows and where its numbers come from (Markdown).
        caption: String,
    },
    Skipped {
        name: String,
        title: String,
        why: String,
    },
    /// The figure's raw inputs (run series, trajectories, SPH final states: never
    /// committed) are not in this directory, although the runs finished: a figure an
    /// earlier report drew from them is kept rather than deleted.
    InputsAbsent {
        name: String,
        title: String,
        why: String,
    },
}

/// A reference law drawn beside data: its legend label and its strength [Pa] at φ.
type Law<'a> = (&'a str, fn(f64) -> f64);

/// The result of one figure builder.
type Built = Result<Outcome, ReportError>;

const KPA: f64 = 1e3;
const MARKERS: [Marker; 4] = [
    Marker::Circle,
    Marker::Square,
    Marker::Triangle,
    Marker::Cross,
];

fn skipped(name: &str, title: &str, why: impl Into<String>) -> Built {
    Ok(Outcome::Skipped {
        name: name.into(),
        title: title.into(),
        why: why.into(),
    })
}

fn inputs_absent(name: &str, title: &str, why: impl Into<String>) -> Built {
    Ok(Outcome::InputsAbsent {
        name: name.into(),
        title: title.into(),
        why: why.into(),
    })
}

impl Calibration {
    pub fn open(dir: &Path) -> Result<Self, ReportError> {
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest: Manifest::read(dir)?,
        })
    }

    pub fn sweep_dir(&self, sweep: &str) -> PathBuf {
        self.dir.join("sweeps").join(sweep)
    }

    /// A table of a sweep (`tensile.csv`, `runs.csv`, …) when the sweep ran and wrote it.
    pub fn sweep_table(&self, sweep: &str, file: &str) -> Option<Csv> {
        let p = self.sweep_dir(sweep).join(file);
        Csv::read(&p).ok().filter(|c| !c.rows.is_empty())
    }

    /// The `series.csv` of one run of a sweep (`dir` as in `runs.csv`).
    pub fn run_series(&self, sweep: &str, dir: &str) -> Option<Csv> {
        Csv::read(&self.sweep_dir(sweep).join(dir).join("series.csv")).ok()
    }

    /// A fit of the fits stage (`fits/<name>.json`), when it succeeded.
    pub fn fit(&self, name: &str) -> Option<Value> {
        read_json(&self.dir.join("fits").join(format!("{name}.json"))).ok()
    }

    /// The provenance line under every figure: profile, sizes, seeds, revision.
    pub fn footer(&self, sweeps: &[&str]) -> String {
        let m = &self.manifest;
        let mut parts = vec![format!("profile {}", m.profile)];
        for s in sweeps {
            if let Some(r) = m.sweeps.get(*s) {
                let seeds = if r.seeds.len() == 1 {
                    "1 seed".to_string()
                } else {
                    format!("{} seeds", r.seeds.len())
                };
                parts.push(format!("{s}: {} ({seeds})", r.sizes));
            }
        }
        parts.push(format!("dustcal {} rev {}", m.version, m.revision));
        parts.join(" · ")
    }

    pub fn has_sweep(&self, s: &str) -> bool {
        self.manifest.sweeps.contains_key(s)
    }
}

/// Parameters `a` [Pa] and `b` of a power-law fit JSON, with their standard errors.
fn power_params(fit: &Value) -> Option<(f64, f64, f64, f64)> {
    let p = fit.get("params")?;
    let e = fit.get("stderr")?;
    Some((num(p, "a"), num(p, "b"), num(e, "a"), num(e, "b")))
}

/// A fitted curve as a series, over the fit's φ range (or `range`).
fn fit_curve(
    fit: &Value,
    name: &str,
    style: Style,
    range: (f64, f64),
    color: usize,
) -> Option<Series> {
    let model = fit.get("model")?.as_str()?;
    let p = fit.get("params")?;
    let f: Box<dyn Fn(f64) -> f64> = match model {
        "power" => {
            let (a, b) = (num(p, "a"), num(p, "b"));
            Box::new(move |x: f64| a * x.powf(b))
        }
        "exp" => {
            let (a, b) = (num(p, "a"), num(p, "b"));
            Box::new(move |x: f64| 10f64.powf(a + b * x))
        }
        "guttler" => {
            let (pm, d) = (num(p, "p_m"), num(p, "delta"));
            let (p1, p2) = (
                p.get("phi_1")
                    .and_then(Value::as_f64)
                    .unwrap_or(laws::PHI_1),
                p.get("phi_2")
                    .and_then(Value::as_f64)
                    .unwrap_or(laws::PHI_2),
            );
            Box::new(move |x: f64| laws::guttler_pa(x, pm, d, p1, p2))
        }
        _ => return None,
    };
    Some(Series::curve(name, style, range, true, f).with_color(color))
}

/// The φ range of the points a fit was made to.
fn fit_phi_range(fit: &Value) -> Option<(f64, f64)> {
    let r = fit.get("residuals")?.as_array()?;
    let (lo, hi) = r
        .iter()
        .map(|x| num(x, "phi"))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p), b.max(p))
        });
    (lo.is_finite() && hi > lo).then_some((lo, hi))
}

/// A readable axis label and the scale to it from a summary key with a unit suffix:
/// `plateau_stress_Pa` → ("plateau stress [kPa]", 1e-3).
pub fn observable_label(key: &str) -> (String, f64) {
    let (stem, unit, scale) = if let Some(s) = key.strip_suffix("_Pa") {
        (s.to_string(), "kPa", 1e-3)
    } else if let Some(s) = key.strip_suffix("_N_per_m") {
        (s.to_string(), "N/m", 1.0)
    } else if let Some(s) = key.strip_suffix("_m") {
        (s.to_string(), "mm", 1e3)
    } else if let Some((s, rest)) = key.split_once("_Pa_at_") {
        (format!("{s} at {}", rest.replace('_', " ")), "kPa", 1e-3)
    } else {
        (key.to_string(), "-", 1.0)
    };
    (format!("{} [{unit}]", stem.replace('_', " ")), scale)
}

/// Label of a fit for legends: "ours: 12.3 φ^1.80 kPa".
pub fn fit_label(fit: &Value) -> String {
    match fit.get("model").and_then(Value::as_str) {
        Some("power") => {
            let (a, b, _, _) = power_params(fit).unwrap_or((f64::NAN, f64::NAN, 0.0, 0.0));
            format!("{:.1} φ^{:.2} kPa", a / KPA, b)
        }
        Some("guttler") => {
            let p = fit.get("params").cloned().unwrap_or_default();
            format!(
                "Güttler law, p_m = {:.1} kPa, Δ = {:.2}",
                num(&p, "p_m") / KPA,
                num(&p, "delta")
            )
        }
        Some(m) => m.to_string(),
        None => "fit".into(),
    }
}

/// Strength table rows as points [kPa] with the sample standard deviation as error bars.
fn strength_points(
    t: &Csv,
    name: &str,
    x_col: &str,
    color: usize,
    marker: Marker,
) -> Result<Series, ReportError> {
    let x = t.f64s(x_col)?;
    let y: Vec<f64> = t.f64s(col::STRENGTH)?.iter().map(|v| v / KPA).collect();
    let e: Vec<f64> = t.f64s(col::STRENGTH_STD)?.iter().map(|v| v / KPA).collect();
    Ok(Series::new(name, Style::Points, x, y)
        .with_err(e)
        .with_color(color)
        .with_marker(marker))
}

fn phi_range(t: &[&Csv]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for c in t {
        for v in c.f64s("phi").unwrap_or_default() {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if lo.is_finite() {
        (lo, hi)
    } else {
        (0.15, 0.6)
    }
}

/// Block means of a curve down to at most `n` points (for the figure and its CSV).
fn thin(x: &[f64], y: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let k = x.len().div_ceil(n.max(1)).max(1);
    let mut xo = Vec::new();
    let mut yo = Vec::new();
    for (cx, cy) in x.chunks(k).zip(y.chunks(k)) {
        xo.push(cx.iter().sum::<f64>() / cx.len() as f64);
        yo.push(cy.iter().sum::<f64>() / cy.len() as f64);
    }
    (xo, yo)
}

/// The φ–n_c map of the generators ([P] Fig. 1, `fig:ff_nc`).
pub fn phi_nc(c: &Calibration) -> Built {
    let (name, title) = (
        "phi-nc",
        "Filling factor against coordination number of the generators ([P] Fig. 1)",
    );
    let Ok(t) = Csv::read(&c.dir.join("phi-nc").join("phi_nc.csv")) else {
        return skipped(name, title, "the profile ran no φ–n_c map");
    };
    let mut p = Panel::new(
        "",
        Axis::linear("coordination number n_c (bulk) [-]"),
        Axis::linear("filling factor φ (bulk) [-]"),
    );
    // One series per generator and variant (BAM: migration / trajectory; lattice: stacking).
    for (method, gm) in t.group_by("method")? {
        for (variant, g) in gm.group_by("variant")? {
            let phi = g.f64s("phi_bulk")?;
            let nc = g.f64s("n_c_bulk")?;
            let (migration, trajectory) = variant.split_once('/').unwrap_or((&variant, ""));
            let shape = if trajectory == "through-seed" {
                Marker::Triangle
            } else {
                Marker::Circle
            };
            let (color, marker) = match (method.as_str(), migration) {
                ("bam", "shortest") => (0, shape),
                ("bam", "random") => (1, shape),
                ("bam", "center") => (2, shape),
                ("lattice", _) => (3, Marker::Square),
                _ => (6, Marker::Cross),
            };
            let label = match method.as_str() {
                "bam" => format!("BAM, {migration} migration, {trajectory}"),
                "lattice" => format!("lattice ({variant} stacking)"),
                "rbd" => "RBD".to_string(),
                m => format!("{m} {variant}"),
            };
            p.push(
                Series::new(label, Style::Points, nc, phi)
                    .with_color(color)
                    .with_marker(marker),
            );
        }
    }
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: format!("{} · {}", c.footer(&[]), "phi-nc/phi_nc.csv"),
            panels: vec![p],
            columns: 1,
        },
        caption: "Bulk filling factor against bulk coordination number of every generator \
                  (BAM with shortest, random and centre migration for several migration \
                  probabilities m₁, m₂; lattices at several site occupancies; RBD). For one \
                  n_c, shortest migration gives the lowest φ and centre migration the highest, \
                  as in [P] Fig. 1. Data: `phi-nc/phi_nc.csv`."
            .into(),
    })
}

/// Curves of a few runs of a sweep against the plate displacement: tension or traction.
fn curves(
    c: &Calibration,
    sweep: &str,
    name: &str,
    title: &str,
    y_col: &str,
    y_label: &str,
) -> Built {
    let Some(runs) = c.sweep_table(sweep, "runs.csv") else {
        return skipped(name, title, format!("the profile ran no `{sweep}` sweep"));
    };
    // One run per distinct φ label (the first seed), at most four, lowest to highest.
    let targets = runs.f64s(col::PHI_TARGET)?;
    let dirs = runs.strs(col::DIR)?;
    let phis = runs.f64s(col::PHI)?;
    let methods = runs.strs(col::METHOD)?;
    let mut picked: Vec<(f64, String, f64, String)> = Vec::new();
    for i in 0..targets.len() {
        if !picked
            .iter()
            .any(|p| (p.0 - targets[i]).abs() < 1e-9 && p.3 == methods[i])
        {
            picked.push((targets[i], dirs[i].clone(), phis[i], methods[i].clone()));
        }
    }
    let first_method = methods.first().cloned().unwrap_or_default();
    picked.retain(|p| p.3 == first_method);
    picked.sort_by(|a, b| a.0.total_cmp(&b.0));
    if picked.len() > 4 {
        let n = picked.len();
        picked = [0, n / 3, 2 * n / 3, n - 1]
            .iter()
            .map(|&i| picked[i].clone())
            .collect();
    }
    let mut p = Panel::new(
        format!("{first_method} cakes"),
        Axis::linear("plate displacement [µm]"),
        Axis::linear(y_label),
    );
    let mut used = Vec::new();
    for (k, (_, dir, phi, _)) in picked.iter().enumerate() {
        let Some(s) = c.run_series(sweep, dir) else {
            continue;
        };
        let (x, y) = thin(&s.f64s("displacement_um")?, &s.f64s(y_col)?, 400);
        let y: Vec<f64> = y.iter().map(|v| v / KPA).collect();
        p.push(Series::new(format!("φ = {phi:.2}"), Style::Line, x, y).with_color(k));
        used.push(format!("`sweeps/{sweep}/{dir}/series.csv`"));
    }
    if p.series.is_empty() {
        return inputs_absent(
            name,
            title,
            format!(
                "no run series of `{sweep}` are present (they are not committed; rerun the sweep)"
            ),
        );
    }
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: c.footer(&[sweep]),
            panels: vec![p],
            columns: 1,
        },
        caption: format!(
            "Mean of the top and bottom plate stress (block means, thinned to ≤ 400 points) \
             against the displacement of the moving plate for one run per φ. Data: {}.",
            used.join(", ")
        ),
    })
}

pub fn tensile_curves(c: &Calibration) -> Built {
    curves(
        c,
        "tensile-bam",
        "tensile-curves",
        "Tension against pull distance ([P] fig:tensile_strength_example)",
        "tension_mean_Pa",
        "tension [kPa]",
    )
}

pub fn shear_curves(c: &Calibration) -> Built {
    curves(
        c,
        "shear",
        "shear-curves",
        "Shear traction against displacement ([P] fig:shear_strength_example)",
        "traction_mean_Pa",
        "shear traction [kPa]",
    )
}

/// Strength against φ with one series per (method, variant) of a sweep.
fn by_variant(
    c: &Calibration,
    sweep: &str,
    name: &str,
    title: &str,
    caption: &str,
    law: Option<Law>,
) -> Built {
    let Some(t) = c.sweep_table(sweep, "tensile.csv") else {
        return skipped(name, title, format!("the profile ran no `{sweep}` sweep"));
    };
    let mut p = Panel::new(
        "",
        Axis::linear("filling factor φ [-]"),
        Axis::log("tensile strength T [kPa]"),
    );
    let mut k = 0;
    for (method, gm) in t.group_by(col::METHOD)? {
        for (variant, g) in gm.group_by(col::VARIANT)? {
            let label = if variant == "default" {
                method.clone()
            } else {
                format!("{method} {variant}")
            };
            p.push(strength_points(&g, &label, "phi", k, MARKERS[k % 4])?);
            k += 1;
        }
    }
    if let Some((lname, f)) = law {
        let r = phi_range(&[&t]);
        p.push(
            Series::curve(lname, Style::Dashed, (r.0 * 0.95, r.1 * 1.05), false, |x| {
                f(x) / KPA
            })
            .with_color(6),
        );
    }
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: c.footer(&[sweep]),
            panels: vec![p],
            columns: 1,
        },
        caption: format!(
            "{caption} Error bars: sample standard deviation over the seeds. Data: `sweeps/{sweep}/tensile.csv`."
        ),
    })
}

pub fn interaction(c: &Calibration) -> Built {
    by_variant(
        c,
        "tensile-interaction",
        "interaction",
        "Tensile strength under κ, m_n and m_r = m_s = 1 ([P] Fig. 5)",
        "T of BAM cakes for the glue strength κ, the normal-force modifier m_n and the unmodified rolling and sliding (m_r = m_s = 1). [P] finds T linear in m_n and nearly independent of m_r, m_s.",
        Some(("[P] T_BAM = 11.2 φ^1.88 kPa", laws::tensile_md_bam_pa)),
    )
}

pub fn size(c: &Calibration) -> Built {
    by_variant(
        c,
        "tensile-size",
        "size",
        "Tensile strength against sample size ([P] Fig. 10)",
        "T for several cake edge lengths at the same φ labels. [P] sees no significant size effect at 30–60 µm.",
        Some(("[P] T_BAM = 11.2 φ^1.88 kPa", laws::tensile_md_bam_pa)),
    )
}

pub fn radius(c: &Calibration) -> Built {
    by_variant(
        c,
        "tensile-radius",
        "radius",
        "Tensile strength against grain radius ([P] Fig. 12)",
        "T for grain radii other than 0.6 µm. JKR adhesion grows as grains get smaller, and so does T.",
        None,
    )
}

/// T against φ and against n_c per cake type ([P] Figs. 6, 7).
pub fn cake_types(c: &Calibration) -> Built {
    let (name, title) = (
        "cake-types",
        "Tensile strength of every cake type against φ and n_c ([P] Figs. 6, 7)",
    );
    let mut found: Vec<(&str, String, Csv)> = Vec::new();
    for sweep in ["tensile-bam", "tensile-sc", "tensile-cake-types"] {
        if let Some(t) = c.sweep_table(sweep, "tensile.csv") {
            for (method, g) in t.group_by(col::METHOD)? {
                found.push((sweep, method, g));
            }
        }
    }
    // A method of the same name in two sweeps (bam-center) is told apart by its sweep.
    let tables: Vec<(String, Csv)> = found
        .iter()
        .map(|(sweep, m, g)| {
            let twice = found.iter().filter(|(_, o, _)| o == m).count() > 1;
            let label = if twice {
                format!("{m} ({sweep})")
            } else {
                m.clone()
            };
            (label, g.clone())
        })
        .collect();
    if tables.is_empty() {
        return skipped(name, title, "the profile ran no tensile sweep");
    }
    let mut a = Panel::new(
        "against φ",
        Axis::linear("filling factor φ [-]"),
        Axis::log("tensile strength T [kPa]"),
    );
    let mut b = Panel::new(
        "against n_c",
        Axis::linear("coordination number n_c [-]"),
        Axis::log("tensile strength T [kPa]"),
    );
    for (k, (m, t)) in tables.iter().enumerate() {
        a.push(strength_points(t, m, "phi", k, MARKERS[k % 4])?);
        b.push(strength_points(t, m, "n_c", k, MARKERS[k % 4])?);
    }
    let used: Vec<&str> = ["tensile-bam", "tensile-sc", "tensile-cake-types"]
        .into_iter()
        .filter(|s| c.has_sweep(s))
        .collect();
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: c.footer(&used),
            panels: vec![a, b],
            columns: 2,
        },
        caption: format!(
            "T per cake type (BAM by migration, static compaction, lattices) against the bulk φ (left) and the initial \
             n_c (right). [P] sees SC above BAM at equal φ and a drop of BAM strength near n_c ≈ 4.5. Error bars: sample \
             standard deviation over seeds. Data: {}.",
            used.iter()
                .map(|s| format!("`sweeps/{s}/tensile.csv`"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })
}

/// T(φ) of SC and BAM with our fits, the paper's and the laboratory law ([P] Fig. 11).
pub fn tensile_fit(c: &Calibration) -> Built {
    let (name, title) = (
        "tensile-fit",
        "T(φ) of SC and BAM cakes with fits ([P] Fig. 11)",
    );
    let bam = c.sweep_table("tensile-bam", "tensile.csv");
    let sc = c.sweep_table("tensile-sc", "tensile.csv");
    if bam.is_none() && sc.is_none() {
        return skipped(
            name,
            title,
            "the profile ran neither `tensile-bam` nor `tensile-sc`",
        );
    }
    let present: Vec<&Csv> = [&bam, &sc].into_iter().flatten().collect();
    let r = phi_range(&present);
    let range = ((r.0 * 0.9).max(0.1), (r.1 * 1.08).min(0.7));
    let mut p = Panel::new(
        "",
        Axis::log("filling factor φ [-]"),
        Axis::log("tensile strength T [kPa]"),
    );
    if let Some(t) = &bam {
        p.push(strength_points(t, "BAM (ours)", "phi", 0, Marker::Circle)?);
    }
    if let Some(t) = &sc {
        p.push(strength_points(t, "SC (ours)", "phi", 1, Marker::Square)?);
    }
    for (fit, label, color) in [
        ("T_BAM", "BAM fit", 0),
        ("T_SC", "SC fit", 1),
        ("T", "combined fit", 2),
    ] {
        if let Some(f) = c.fit(fit)
            && let Some(s) = fit_curve(
                &f,
                &format!("ours {label}: {}", fit_label(&f)),
                Style::Line,
                range,
                color,
            )
        {
            p.push(s.map_y(|v| v / KPA));
        }
    }
    p.push(
        Series::curve(
            "[P] T_BAM = 11.2 φ^1.88 kPa",
            Style::Dashed,
            range,
            true,
            |x| laws::tensile_md_bam_pa(x) / KPA,
        )
        .with_color(0),
    );
    p.push(
        Series::curve(
            "[P] T_SC = 13.4 φ^1.62 kPa",
            Style::Dashed,
            range,
            true,
            |x| laws::tensile_md_sc_pa(x) / KPA,
        )
        .with_color(1),
    );
    p.push(
        Series::curve(
            "[P] T = 12.6 φ^1.77 kPa",
            Style::Dashed,
            range,
            true,
            |x| laws::tensile_md_all_pa(x) / KPA,
        )
        .with_color(2),
    );
    p.push(
        Series::curve(
            "lab: T = 10^(2.8+1.48φ) Pa (Blum & Schräpler 2004)",
            Style::Dotted,
            range,
            true,
            |x| laws::tensile_sph_pa(x) / KPA,
        )
        .with_color(6),
    );
    let used: Vec<&str> = ["tensile-bam", "tensile-sc"]
        .into_iter()
        .filter(|s| c.has_sweep(s))
        .collect();
    Ok(Outcome::Drawn {
        figure: Figure { name: name.into(), title: title.into(), footer: c.footer(&used), panels: vec![p], columns: 1 },
        caption: "Tensile strength of BAM (centre migration) and static-compaction cakes with our power-law fits \
                  (φ < 0.5, weighted by the standard error where a point has several seeds), the fits of [P] §4.2 and \
                  the laboratory law of Blum & Schräpler 2004 that [P] compares with. The laboratory data points \
                  themselves are not drawn: no public source gives them as numbers. Error bars: sample standard \
                  deviation over seeds. Data: `sweeps/tensile-bam/tensile.csv`, `sweeps/tensile-sc/tensile.csv`, \
                  `fits/T_BAM.json`, `fits/T_SC.json`, `fits/T.json`."
            .into(),
    })
}

/// S(φ) with fits ([P] Fig. 14).
pub fn shear_fit(c: &Calibration) -> Built {
    let (name, title) = ("shear-fit", "S(φ) with fits ([P] Fig. 14)");
    let Some(t) = c.sweep_table("shear", "shear.csv") else {
        return skipped(name, title, "the profile ran no `shear` sweep");
    };
    let r = phi_range(&[&t]);
    let range = ((r.0 * 0.9).max(0.1), (r.1 * 1.08).min(0.7));
    let mut p = Panel::new(
        "",
        Axis::log("filling factor φ [-]"),
        Axis::log("shear strength S [kPa]"),
    );
    for (k, (m, g)) in t.group_by(col::METHOD)?.into_iter().enumerate() {
        p.push(strength_points(
            &g,
            &format!("{m} (ours)"),
            "phi",
            k,
            MARKERS[k % 4],
        )?);
    }
    if let Some(f) = c.fit("S")
        && let Some(s) = fit_curve(
            &f,
            &format!("ours fit: {}", fit_label(&f)),
            Style::Line,
            range,
            0,
        )
    {
        p.push(s.map_y(|v| v / KPA));
    }
    p.push(
        Series::curve(
            "[P] S = 21.7 φ^2.65 kPa",
            Style::Dashed,
            range,
            true,
            |x| laws::shear_md_pa(x) / KPA,
        )
        .with_color(6),
    );
    Ok(Outcome::Drawn {
        figure: Figure { name: name.into(), title: title.into(), footer: c.footer(&["shear"]), panels: vec![p], columns: 1 },
        caption: "Shear strength (peak of the smoothed mean plate traction) per cake type, with our power-law fit and the \
                  fit of [P] §5.2. Error bars: sample standard deviation over seeds. Data: `sweeps/shear/shear.csv`, \
                  `fits/S.json`."
            .into(),
    })
}

/// Σ(φ) from the compression sweep with Σ_SPH.
pub fn compression(c: &Calibration) -> Built {
    let (name, title) = ("compression", "Compressive strength Σ(φ) against Σ_SPH");
    let Some(t) = c.sweep_table("compression", "compression.csv") else {
        return skipped(name, title, "the profile ran no `compression` sweep");
    };
    let mut p = Panel::new(
        "",
        Axis::linear("filling factor φ_box [-]"),
        Axis::log("compressive strength Σ [kPa]"),
    );
    for (k, (v, g)) in t.group_by(col::VARIANT)?.into_iter().enumerate() {
        // Variants of the compression sweep are named by the wall speed: v10 = 10 cm/s.
        let label = match v.strip_prefix('v').and_then(|x| x.parse::<f64>().ok()) {
            Some(speed) => format!("ours, wall at {speed} cm/s"),
            None => format!("ours, {v}"),
        };
        p.push(strength_points(&g, &label, "phi", k, MARKERS[k % 4])?);
    }
    let r = phi_range(&[&t]);
    if let Some(f) = c.fit("Sigma")
        && let Some(s) = fit_curve(
            &f,
            &format!("ours fit: {}", fit_label(&f)),
            Style::Line,
            r,
            0,
        )
    {
        p.push(s.map_y(|v| v / KPA));
    }
    p.push(
        Series::curve(
            "Σ_SPH (Güttler et al. 2009)",
            Style::Dashed,
            r,
            false,
            |x| laws::sigma_sph_pa(x) / KPA,
        )
        .with_color(6),
    );
    Ok(Outcome::Drawn {
        figure: Figure { name: name.into(), title: title.into(), footer: c.footer(&["compression"]), panels: vec![p], columns: 1 },
        caption: "Top-wall pressure along the loading curve of RBD cakes compressed in a six-wall box, resampled on a φ \
                  grid (variants name the wall speed in cm/s), with our Güttler-type fit and Σ_SPH. Error bars: sample \
                  standard deviation over seeds. Data: `sweeps/compression/compression.csv`, `fits/Sigma.json`."
            .into(),
    })
}

/// Σ, T and S of this run against Σ_SPH, T_SPH, S_SPH and √(ΣT) ([P] Fig. 15).
pub fn sph_strengths(c: &Calibration) -> Built {
    let (name, title) = (
        "sph-strengths",
        "Our Σ, T, S against the SPH laws ([P] Fig. 15)",
    );
    let (ft, fs, fsig) = (c.fit("T"), c.fit("S"), c.fit("Sigma"));
    if ft.is_none() && fs.is_none() && fsig.is_none() {
        return skipped(name, title, "no fit of T, S or Σ succeeded");
    }
    let range = (0.13, 0.55);
    let mut p = Panel::new(
        "",
        Axis::linear("filling factor φ [-]"),
        Axis::log("strength [kPa]").with_range(0.03, 3e3),
    );
    // Our fits over the φ range each was measured on.
    let ours = |f: &Option<Value>, name: &str, color: usize| -> Option<Series> {
        let f = f.as_ref()?;
        let r = fit_phi_range(f)?;
        Some(
            fit_curve(
                f,
                &format!("{name} ours ({})", fit_label(f)),
                Style::Line,
                r,
                color,
            )?
            .map_y(|v| v / KPA),
        )
    };
    let (ssig, st, ss) = (ours(&fsig, "Σ", 0), ours(&ft, "T", 1), ours(&fs, "S", 2));
    if let (Some(a), Some(b)) = (&ssig, &st) {
        // The Sirono rule on our Σ and T, where both were measured.
        let (lo, hi) = (
            a.x[0].max(b.x[0]),
            a.x[a.x.len() - 1].min(b.x[b.x.len() - 1]),
        );
        if hi > lo {
            let (ax, ay, bx, by) = (a.x.clone(), a.y.clone(), b.x.clone(), b.y.clone());
            p.push(
                Series::curve(
                    "√(ΣT) ours (Sirono rule on our Σ, T)",
                    Style::Dotted,
                    (lo, hi),
                    false,
                    move |x| (interp(&ax, &ay, x) * interp(&bx, &by, x)).sqrt(),
                )
                .with_color(3),
            );
        }
    }
    for s in [ssig, st, ss].into_iter().flatten() {
        p.push(s);
    }
    p.push(
        Series::curve("Σ_SPH", Style::Dashed, range, false, |x| {
            laws::sigma_sph_pa(x) / KPA
        })
        .with_color(0),
    );
    p.push(
        Series::curve("T_SPH", Style::Dashed, range, false, |x| {
            laws::tensile_sph_pa(x) / KPA
        })
        .with_color(1),
    );
    p.push(
        Series::curve(
            "S_SPH = √(Σ_SPH T_SPH)",
            Style::Dashed,
            range,
            false,
            |x| laws::shear_sph_pa(x) / KPA,
        )
        .with_color(2),
    );
    let used: Vec<&str> = ["tensile-bam", "tensile-sc", "shear", "compression"]
        .into_iter()
        .filter(|s| c.has_sweep(s))
        .collect();
    Ok(Outcome::Drawn {
        figure: Figure { name: name.into(), title: title.into(), footer: c.footer(&used), panels: vec![p], columns: 1 },
        caption: "Our fitted compressive, tensile and shear strengths (solid) against the laws of the SPH model of \
                  Geretshauser et al. 2010 (dashed): Σ_SPH (Güttler et al. 2009), T_SPH (Blum & Schräpler 2004) and \
                  S_SPH = √(Σ_SPH T_SPH) (Sirono 2004). [P] finds T close to T_SPH and S nearly an order of magnitude \
                  below S_SPH. Curves are drawn over 0.13 ≤ φ ≤ 0.55 whatever range was measured: see the fit table \
                  for the measured range. Data: `fits/T.json`, `fits/S.json`, `fits/Sigma.json`."
            .into(),
    })
}

/// Each SPH scene's observable under models A–D, from this run's table and the published laws.
pub fn sph_comparison(c: &Calibration) -> Built {
    let (name, title) = ("sph-comparison", "SPH scenes under the shear models A–D");
    let Ok(t) = Csv::read(&c.dir.join("sph").join("comparison.csv")) else {
        return skipped(name, title, "the profile ran no SPH scene");
    };
    let mut panels = Vec::new();
    for (scene, g) in t.group_by("scene")? {
        let obs = g.strs("observable")?.first().cloned().unwrap_or_default();
        let (label, scale) = observable_label(&obs);
        let models = ["A", "B", "C", "D"];
        let mut p = Panel::new(
            scene.clone(),
            Axis::linear("shear model"),
            Axis::linear(label),
        );
        p.x_categories = Some(models.iter().map(|m| m.to_string()).collect());
        for (k, (source, gs)) in g.group_by("source")?.into_iter().enumerate() {
            let ms = gs.strs("model")?;
            let vs = gs.f64s("value")?;
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for (m, v) in ms.iter().zip(vs) {
                if let Some(i) = models.iter().position(|q| q == m) {
                    x.push(i as f64);
                    y.push(v * scale);
                }
            }
            p.push(Series::new(source, Style::Bars, x, y).with_color(k));
        }
        p.x.range = Some((-0.6, 3.6));
        panels.push(p);
    }
    if panels.is_empty() {
        return skipped(name, title, "the SPH comparison holds no rows");
    }
    Ok(Outcome::Drawn {
        figure: Figure { name: name.into(), title: title.into(), footer: c.footer(&[]), columns: 2.min(panels.len()), panels },
        caption: "The headline observable of every SPH scene under the shear models A (Y = √(Σ_SPH T_SPH)), B (Y = S), \
                  C (Y = √3 S) and D (T, Σ and Y = √3 S all from the table), with S from this run's material table \
                  (`table`) and from the published laws of [P] (`published`). Under A the table is not used, so both \
                  bars agree. Data: `sph/comparison.csv`."
            .into(),
    })
}

/// Plastic strain over the particles at the end of an SPH run, for the scenes whose runs
/// wrote their final state: model A (published laws) beside B and C (this run's table).
pub fn sph_fields(c: &Calibration) -> Built {
    let (name, title) = (
        "sph-fields",
        "SPH field pictures: plastic strain at the end of the run",
    );
    let Ok(rd) = std::fs::read_dir(c.dir.join("sph")) else {
        return skipped(name, title, "the profile ran no SPH scene");
    };
    let mut scenes: Vec<String> = rd
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    scenes.sort();
    let runs = [("published", "A"), ("table", "B"), ("table", "C")];
    let mut panels = Vec::new();
    let mut used = Vec::new();
    for scene in &scenes {
        let mut fields = Vec::new();
        for (src, m) in runs {
            let p = c
                .dir
                .join("sph")
                .join(scene)
                .join(src)
                .join(m)
                .join("final_state.csv");
            if let Ok(t) = Csv::read(&p) {
                fields.push((src, m, t));
                used.push(format!("`sph/{scene}/{src}/{m}/final_state.csv`"));
            }
        }
        if fields.is_empty() {
            continue;
        }
        // A slab through the middle of a 3D body (the whole body in 2D, where z = 0).
        let zmax = fields
            .iter()
            .flat_map(|f| f.2.f64s("z_m").unwrap_or_default())
            .fold(f64::NEG_INFINITY, f64::max);
        let zmin = fields
            .iter()
            .flat_map(|f| f.2.f64s("z_m").unwrap_or_default())
            .fold(f64::INFINITY, f64::min);
        let (zmid, half) = (0.5 * (zmin + zmax), 0.1 * (zmax - zmin));
        let mut all = Vec::new();
        for (src, m, t) in &fields {
            let (x, y, z, e) = (
                t.f64s("x_m")?,
                t.f64s("y_m")?,
                t.f64s("z_m")?,
                t.f64s("plastic_strain")?,
            );
            let keep: Vec<usize> = (0..x.len())
                .filter(|&i| (z[i] - zmid).abs() <= half)
                .collect();
            all.push((
                format!("{scene}: model {m} ({src})"),
                keep.iter().map(|&i| x[i] * 1e3).collect::<Vec<f64>>(),
                keep.iter().map(|&i| y[i] * 1e3).collect::<Vec<f64>>(),
                keep.iter().map(|&i| e[i]).collect::<Vec<f64>>(),
            ));
        }
        let emax = all
            .iter()
            .flat_map(|a| a.3.iter().copied())
            .fold(0.0, f64::max)
            .max(1e-12);
        let span = |vals: &mut dyn Iterator<Item = f64>| {
            vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            })
        };
        let (x0, x1) = span(&mut all.iter().flat_map(|a| a.1.iter().copied()));
        let (y0, y1) = span(&mut all.iter().flat_map(|a| a.2.iter().copied()));
        // Equal scales on both axes (the chart area is about 1.48 times as wide as high).
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let half_w = (0.55 * (x1 - x0)).max(0.55 * (y1 - y0) * 1.48);
        let half_h = half_w / 1.48;
        for (label, x, y, e) in all {
            let mut p = Panel::new(
                label.clone(),
                Axis::linear("x [mm]").with_range(cx - half_w, cx + half_w),
                Axis::linear("y [mm]").with_range(cy - half_h, cy + half_h),
            );
            p.push(Series::field(
                label,
                x,
                y,
                e,
                "plastic strain [-]",
                (0.0, emax),
            ));
            panels.push(p);
        }
    }
    if panels.is_empty() {
        return inputs_absent(
            name,
            title,
            "no SPH run's `final_state.csv` is present (written only with `output.final_state = true` in a scene of the profile, and never committed)",
        );
    }
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: c.footer(&[]),
            columns: 3.min(panels.len()),
            panels,
        },
        caption: format!(
            "The particles at the end of each SPH run that wrote its final state, coloured by the \
             accumulated plastic strain (one colour scale per scene; a slab of 20 % of the thickness \
             through the middle of a 3D body): model A with the published laws against B and C with \
             this run's table. Data: {}.",
            used.join(", ")
        ),
    })
}

/// The share of contact making and breaking in the dissipation that [P] §4.2 reports for
/// Fig. 9 [%], drawn as a reference line.
const PAPER_CONTACT_SHARE_PCT: f64 = 3.0;

/// Dissipated energy by channel and broken contacts during a pull ([P] Fig. 9), for every
/// cake and contact-model variant of the `tensile-energy` sweep (first seed of each). The
/// channel breakdown is drawn for the first variant (the paper's model); every run adds a
/// curve of broken contacts and of the share of contact making and breaking, and a
/// sentence of end-of-pull shares read from its `summary.json`.
pub fn dissipation(c: &Calibration) -> Built {
    let (name, title) = (
        "dissipation",
        "Dissipated energy and broken contacts during a pull ([P] Fig. 9)",
    );
    let sweep = "tensile-energy";
    let Some(runs) = c.sweep_table(sweep, "runs.csv") else {
        return skipped(name, title, "the profile ran no `tensile-energy` sweep");
    };
    let dirs = runs.strs(col::DIR)?;
    let methods = runs.strs(col::METHOD)?;
    let variants = runs.strs(col::VARIANT)?;
    let first_variant = variants.first().cloned().unwrap_or_default();
    let several_variants = variants.iter().any(|v| *v != first_variant);
    let channels = [
        "rolling", "sliding", "twisting", "damping", "contact", "wall",
    ];
    let mut panels = Vec::new();
    let mut broken = Panel::new(
        "broken contacts",
        Axis::linear("pull distance [µm]"),
        Axis::linear("contacts broken since the pull began [-]"),
    );
    let mut share = Panel::new(
        "contact making and breaking",
        Axis::linear("pull distance [µm]"),
        Axis::log("share of the dissipation [%]"),
    );
    let mut sentences = Vec::new();
    let mut x_max: f64 = 0.0;
    let mut seen = std::collections::BTreeSet::new();
    for (k, ((dir, m), v)) in dirs.iter().zip(&methods).zip(&variants).enumerate() {
        if !seen.insert((m.clone(), v.clone())) {
            continue;
        }
        let label = if several_variants {
            format!("{m}, {v}")
        } else {
            m.clone()
        };
        let series = c
            .run_series(sweep, dir)
            .filter(|s| s.has("dissipated_total_FcDc"));
        let run = c.sweep_dir(sweep).join(dir);
        if let Ok(sum) = read_json(&run.join("summary.json")) {
            // F_c δ_c in J: the ledger's total in J over the series' last total in F_c δ_c.
            let unit = match &series {
                Some(s) => s.f64s("dissipated_total_FcDc")?.last().copied(),
                None => None,
            }
            .map(|fcdc| num(&sum, "dissipated_total_J") / fcdc)
            .filter(|u| u.is_finite() && *u > 0.0);
            sentences.push(shares_sentence(&label, &sum, unit));
        }
        let Some(s) = series else {
            continue;
        };
        let x = s.f64s("displacement_um")?;
        x_max = x.iter().copied().fold(x_max, f64::max);
        if *v == first_variant {
            let mut p = Panel::new(
                format!("{label}: dissipation by channel"),
                Axis::linear("pull distance [µm]"),
                Axis::log("dissipated energy [F_c δ_c]"),
            );
            for (j, ch) in channels.iter().enumerate() {
                let (xx, yy) = thin(&x, &s.f64s(&format!("dissipated_{ch}_FcDc"))?, 300);
                p.push(Series::new(*ch, Style::Line, xx, yy).with_color(j));
            }
            panels.push(p);
        }
        let (xx, yy) = thin(&x, &s.f64s("contacts_broken")?, 300);
        broken.push(Series::new(label.clone(), Style::Line, xx, yy).with_color(k));
        // The share is drawn where the dissipation is already resolved (a tenth of a
        // percent of its final value), so the first steps' noise does not set the axis.
        let (contact, total) = (
            s.f64s("dissipated_contact_FcDc")?,
            s.f64s("dissipated_total_FcDc")?,
        );
        let floor = 1e-3 * total.last().copied().unwrap_or(0.0);
        let (mut sx, mut sy) = (Vec::new(), Vec::new());
        for ((&xi, &ci), &ti) in x.iter().zip(&contact).zip(&total) {
            if ti > floor && ti > 0.0 && ci > 0.0 {
                sx.push(xi);
                sy.push(100.0 * ci / ti);
            }
        }
        let (xx, yy) = thin(&sx, &sy, 300);
        share.push(Series::new(label, Style::Line, xx, yy).with_color(k));
    }
    if panels.is_empty() {
        return inputs_absent(
            name,
            title,
            "no series of the ledger runs are present (they are not committed; rerun the sweep)",
        );
    }
    share.push(
        Series::new(
            format!("[P]: ≈ {PAPER_CONTACT_SHARE_PCT} %"),
            Style::Dashed,
            vec![0.0, x_max],
            vec![PAPER_CONTACT_SHARE_PCT; 2],
        )
        .with_color(7),
    );
    panels.push(broken);
    panels.push(share);
    let variants_note = if several_variants {
        " Variants: `default` is the paper's model (m_r = 8, m_s = 2.5), `rolling-1` sets the rolling \
         modifier to 1, `wada` sets m_r = m_s = 1 (Wada et al. 2007)."
    } else {
        ""
    };
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: c.footer(&[sweep]),
            columns: 2,
            panels,
        },
        caption: format!(
            "Energy dissipated since the start of the pull by each channel of the energy ledger (inelastic \
             rolling, sliding, twisting, viscoelastic damping, contact making and breaking, wall contacts), in \
             units of F_c δ_c of a grain pair, the contacts broken, and the share of contact making and breaking \
             in the dissipation, for a BAM and a static-compaction cake. [P] finds rolling ≈ 80 % and contact \
             breaking ≈ 3 % of the total.{variants_note} At the end of the pull (from each run's `summary.json`): \
             {}. Data: the runs' `series.csv` and `summary.json` under `sweeps/tensile-energy`.",
            sentences.join("; ")
        ),
    })
}

/// The end-of-pull shares of one ledger run: each channel's percentage of the dissipated
/// energy, the contacts made and broken, and the dissipation per broken contact (in F_c δ_c
/// when the energy unit `unit_j` [J] is known, else in J).
fn shares_sentence(label: &str, sum: &Value, unit_j: Option<f64>) -> String {
    let total = num(sum, "dissipated_total_J");
    let pct = |ch: &str| 100.0 * num(sum, &format!("dissipated_{ch}_J")) / total;
    let (made, broken) = (num(sum, "contacts_made"), num(sum, "contacts_broken"));
    let per_broken = if broken > 0.0 {
        let e = total / broken;
        match unit_j {
            Some(u) => format!(
                ", {} F_c δ_c dissipated per broken contact",
                crate::numbers::sig4(e / u)
            ),
            None => format!(
                ", {} J dissipated per broken contact",
                crate::numbers::sig4(e)
            ),
        }
    } else {
        String::new()
    };
    format!(
        "{label}: rolling {:.0} %, twisting {:.0} %, sliding {:.1} %, damping {:.2} %, contact making and \
         breaking {:.2} % ({made:.0} made, {broken:.0} broken{per_broken})",
        pct("rolling"),
        pct("twisting"),
        pct("sliding"),
        pct("damping"),
        pct("contact"),
    )
}

/// The runs of the `pictures` stage: directory under `DIR/pictures`, name in titles, the
/// axis the top plate moves along (1 = y: pulled; 0 = x: sheared).
const PICTURE_RUNS: [(&str, &str, usize); 2] =
    [("tensile", "tensile test", 1), ("shear", "shear test", 0)];

/// Palette indices of the grain pictures: grains that lost no contact (and every grain of
/// the first frame), then 1, 2 and 3 or more contacts lost.
const INTACT: usize = 5;
const LOST: [(usize, &str); 3] = [
    (4, "1 contact lost"),
    (1, "2 contacts lost"),
    (6, "3 or more contacts lost"),
];
/// Label of the value each grain is coloured by (the CSV's `z`).
const LOST_LABEL: &str = "contacts lost since the first frame [-]";

/// One run of the pictures stage, read from its trajectory.
struct PictureRun {
    dir: &'static str,
    what: &'static str,
    axis: usize,
    first: crate::xyz::Frame,
    last: crate::xyz::Frame,
    /// Per grain: contacts lost over the run (`broken` summed over the frames after the
    /// first: with two frames, the contacts of the first frame gone at the last).
    lost: Vec<f64>,
}

/// A plate's position along y in a frame's header (`wall_<name>_um="x y z"`).
fn plate_y(f: &crate::xyz::Frame, name: &str) -> Option<f64> {
    f.info_vec(&format!("wall_{name}_um"))
        .and_then(|v| v.get(1).copied())
}

/// The grains of frame `f` whose centre lies within `half` of the plane z = `z0`: x, y,
/// radius and index.
fn slab(f: &crate::xyz::Frame, z0: f64, half: f64) -> Result<Vec<(f64, f64, f64, usize)>, String> {
    let (x, y, z, r) = (
        f.f64s("pos", 0)?,
        f.f64s("pos", 1)?,
        f.f64s("pos", 2)?,
        f.f64s("radius", 0)?,
    );
    Ok((0..x.len())
        .filter(|&i| (z[i] - z0).abs() <= half)
        .map(|i| (x[i], y[i], r[i], i))
        .collect())
}

/// The run in `DIR/pictures/<dir>`: Ok(None) when it did not run, Err(why) when it ran but
/// cannot be drawn.
fn picture_run(
    c: &Calibration,
    (dir, what, axis): (&'static str, &'static str, usize),
) -> Result<Option<PictureRun>, String> {
    let run = c.dir.join("pictures").join(dir);
    if !run.join("summary.json").exists() {
        return Ok(None);
    }
    let path = run.join("trajectory.xyz");
    if !path.exists() {
        return Err(format!(
            "`pictures/{dir}/trajectory.xyz` is not present (trajectories are not committed: delete `pictures/{dir}` and rerun `dustcal calibrate` to draw it)"
        ));
    }
    let frames = crate::xyz::read_frames(&path).map_err(|e| e.to_string())?;
    if frames.len() < 2 {
        return Err(format!(
            "`pictures/{dir}/trajectory.xyz` holds {} frame(s), not a first and a last",
            frames.len()
        ));
    }
    let n = frames[0].len();
    let mut lost = vec![0.0; n];
    for f in &frames[1..] {
        if f.len() != n {
            return Err(format!(
                "`pictures/{dir}/trajectory.xyz`: frames of {n} and {} grains",
                f.len()
            ));
        }
        for (l, b) in lost.iter_mut().zip(f.f64s("broken", 0)?) {
            *l += b;
        }
    }
    let mut frames = frames.into_iter();
    let first = frames.next().expect("two frames or more");
    let last = frames.last().expect("two frames or more");
    Ok(Some(PictureRun {
        dir,
        what,
        axis,
        first,
        last,
        lost,
    }))
}

/// Grains of a tensile and a shear run before and after, as slab pictures (the `pictures`
/// stage; compare the paper's snapshots of the tensile and shear tests).
pub fn grain_pictures(c: &Calibration) -> Built {
    let (name, title) = (
        "grain-pictures",
        "Grains of the tensile and shear tests, first and last frame ([P] §4.1, §5.1)",
    );
    let mut runs = Vec::new();
    for spec in PICTURE_RUNS {
        match picture_run(c, spec) {
            Ok(Some(r)) => runs.push(r),
            Ok(None) => {}
            Err(why) => return inputs_absent(name, title, why),
        }
    }
    if runs.is_empty() {
        return skipped(
            name,
            title,
            "the profile ran no pictures stage (`[pictures]` in the profile)",
        );
    }
    let bad = |e: String| ReportError::bad(name, e);
    let mut panels = Vec::new();
    let mut moved = Vec::new();
    let mut counts = Vec::new();
    for r in &runs {
        // The slab: 4 r thick about the middle of the first frame's centres along z.
        let z = r.first.f64s("pos", 2).map_err(bad)?;
        let radius = r.first.f64s("radius", 0).map_err(bad)?;
        let (zlo, zhi) = z
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let z0 = 0.5 * (zlo + zhi);
        let r_mean = radius.iter().sum::<f64>() / radius.len().max(1) as f64;
        let half = 2.0 * r_mean;
        let frames = [
            slab(&r.first, z0, half).map_err(bad)?,
            slab(&r.last, z0, half).map_err(bad)?,
        ];
        // One range for both frames of a run (so that they compare), plates included.
        let plates: Vec<[Option<f64>; 2]> = [&r.first, &r.last]
            .iter()
            .map(|f| [plate_y(f, "bottom"), plate_y(f, "top")])
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for g in frames.iter().flatten() {
            x0 = x0.min(g.0 - g.2);
            x1 = x1.max(g.0 + g.2);
            y0 = y0.min(g.1 - g.2);
            y1 = y1.max(g.1 + g.2);
        }
        for y in plates.iter().flatten().flatten() {
            y0 = y0.min(*y);
            y1 = y1.max(*y);
        }
        if !(x1 > x0 && y1 > y0) {
            return skipped(
                name,
                title,
                format!("`pictures/{}`: no grain lies in the slab", r.dir),
            );
        }
        let pad = 2.0 * r_mean;
        let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
        let top = |f: &crate::xyz::Frame| f.info_vec("wall_top_um").unwrap_or_default();
        let (t0, t1) = (top(&r.first), top(&r.last));
        let shift = match (t0.get(r.axis), t1.get(r.axis)) {
            (Some(a), Some(b)) => b - a,
            _ => f64::NAN,
        };
        let along = ["x", "y", "z"][r.axis];
        moved.push(format!(
            "{}: top plate moved by {shift:+.2} µm along {along}",
            r.what
        ));
        counts.push(format!(
            "{}: {} and {} grains in the slab of the first and last frame",
            r.dir,
            frames[0].len(),
            frames[1].len()
        ));
        for (k, (g, f)) in frames.iter().zip([&r.first, &r.last]).enumerate() {
            let ptitle = if k == 0 {
                format!("{}: first frame (before the push)", r.what)
            } else {
                format!(
                    "{}: last frame (top plate {shift:+.1} µm along {along})",
                    r.what
                )
            };
            let mut p = Panel::new(
                ptitle,
                Axis::linear("x [µm]").with_range(x0, x1),
                Axis::linear("y [µm] (plate normal)").with_range(y0, y1),
            )
            .with_equal_aspect();
            // Classes of contacts lost: 0 (every grain of the first frame), 1, 2, 3 or more.
            let class = |i: usize| -> usize {
                if k == 0 {
                    0
                } else {
                    (r.lost[i].max(0.0) as usize).min(3)
                }
            };
            for cl in 0..4 {
                let sel: Vec<&(f64, f64, f64, usize)> =
                    g.iter().filter(|q| class(q.3) == cl).collect();
                if sel.is_empty() {
                    continue;
                }
                let (label, color) = match cl {
                    0 if k == 0 => (format!("grains, z = {z0:.2} ± {half:.2} µm"), INTACT),
                    0 => ("no contact lost".to_string(), INTACT),
                    n => (LOST[n - 1].1.to_string(), LOST[n - 1].0),
                };
                p.push(
                    Series::disks(
                        label,
                        sel.iter().map(|q| q.0).collect(),
                        sel.iter().map(|q| q.1).collect(),
                        sel.iter().map(|q| q.2).collect(),
                        sel.iter()
                            .map(|q| if k == 0 { 0.0 } else { r.lost[q.3] })
                            .collect(),
                        LOST_LABEL,
                    )
                    .with_color(color),
                );
            }
            // The plates: lines across the panel at their heights (a break between them).
            let ys = [plate_y(f, "bottom"), plate_y(f, "top")];
            let (mut px, mut py) = (Vec::new(), Vec::new());
            for y in ys.into_iter().flatten() {
                px.extend([x0, x1, f64::NAN]);
                py.extend([y, y, f64::NAN]);
            }
            if !px.is_empty() {
                p.push(Series::new("plates (bottom, top)", Style::Line, px, py).with_color(6));
            }
            panels.push(p);
        }
    }
    let used: Vec<String> = runs
        .iter()
        .map(|r| format!("`pictures/{}/trajectory.xyz`", r.dir))
        .collect();
    Ok(Outcome::Drawn {
        figure: Figure {
            name: name.into(),
            title: title.into(),
            footer: format!("{} · {}", c.footer(&[]), counts.join(" · ")),
            columns: 2,
            panels,
        },
        caption: format!(
            "Slab pictures of the grain runs of the `pictures` stage: the grains whose centre lies within 2 r \
             of the cake's mid-plane in z (a slab 4 r thick about the middle of the first frame's centres), \
             drawn to scale as circles of their radius in the x–y plane (equal scales on both axes), with the \
             bottom and top plates as lines at their heights. First frame: the cake as sliced, before the plates \
             are pushed in; last frame: the end of the run ({}). Grains of the last frame are coloured by the \
             contacts they lost over the run (the contacts of the first frame gone at the last: the `broken` \
             column of the trajectory, summed over the frames after the first). Compare the paper's snapshots \
             of the tensile and shear tests ([P] §4.1, §5.1). Data: {}; the CSV lists every grain drawn with \
             its radius and colour value.",
            moved.join("; "),
            used.join(", ")
        ),
    })
}

fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    if x <= xs[0] {
        return ys[0];
    }
    for i in 1..xs.len() {
        if x <= xs[i] {
            let t = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
            return ys[i - 1] + t * (ys[i] - ys[i - 1]);
        }
    }
    ys[ys.len() - 1]
}

/// Every figure of a report, in report order.
pub fn all(c: &Calibration) -> Vec<Built> {
    vec![
        phi_nc(c),
        tensile_curves(c),
        interaction(c),
        cake_types(c),
        dissipation(c),
        size(c),
        tensile_fit(c),
        radius(c),
        shear_curves(c),
        shear_fit(c),
        compression(c),
        sph_strengths(c),
        sph_comparison(c),
        sph_fields(c),
        grain_pictures(c),
    ]
}
