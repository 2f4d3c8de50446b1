//! `REPORT.md`: what ran and what it cost, the warnings, our fitted laws beside the paper's,
//! every figure (or why it is left out), the SPH comparison and the files behind them.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

use crate::data::{Csv, num, read_json};
use crate::error::ReportError;
use crate::figures::{Calibration, Outcome};
use crate::numbers::{dur, percent, pm, sig4};

/// What [`crate::write_report`] did.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReportSummary {
    pub drawn: usize,
    pub skipped: usize,
    /// Figures kept from the earlier report because their raw inputs are not here.
    pub kept: usize,
}

/// The paper's law a fit is compared with: power laws (a [kPa], b).
fn paper(name: &str) -> Option<(f64, f64)> {
    match name {
        "T_BAM" => Some((11.2, 1.88)),
        "T_SC" => Some((13.4, 1.62)),
        "T" => Some((12.6, 1.77)),
        "S" => Some((21.7, 2.65)),
        _ => None,
    }
}

fn fit_rows(c: &Calibration, s: &mut String) -> Result<(), ReportError> {
    let fits = &c.manifest.fits;
    if fits.is_empty() {
        s.push_str("No fits ran.\n\n");
        return Ok(());
    }
    s.push_str("| law | ours | [P] | measured φ | points (runs) | goodness of fit | verdict |\n|---|---|---|---|---|---|---|\n");
    for f in fits {
        let Some(v) = c.fit(&f.name) else {
            let _ = writeln!(
                s,
                "| {} | not fitted: {} | {} | | | | |",
                f.name,
                f.status,
                paper_text(&f.name)
            );
            continue;
        };
        let p = v.get("params").cloned().unwrap_or_default();
        let e = v.get("stderr").cloned().unwrap_or_default();
        let phis: Vec<f64> = v
            .get("residuals")
            .and_then(Value::as_array)
            .map(|a| a.iter().map(|r| num(r, "phi")).collect())
            .unwrap_or_default();
        let (lo, hi) = phis
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let ours = match v.get("model").and_then(Value::as_str) {
            Some("power") => format!(
                "({}) φ^({}) kPa",
                pm(num(&p, "a") / 1e3, num(&e, "a") / 1e3),
                pm(num(&p, "b"), num(&e, "b"))
            ),
            Some("guttler") => format!(
                "p_m = {} kPa, Δ = {}",
                pm(num(&p, "p_m") / 1e3, num(&e, "p_m") / 1e3),
                pm(num(&p, "delta"), num(&e, "delta"))
            ),
            Some(m) => format!("{m}: {p}"),
            None => "?".into(),
        };
        let verdict = verdict(&f.name, &v, lo, hi);
        // Weighted fits have a χ²; unweighted ones (one seed per point: no error bars) the
        // rms relative residual about the law.
        let good = if v.get("weighting").and_then(Value::as_str) == Some("unweighted") {
            let rel: Vec<f64> = v
                .get("residuals")
                .and_then(Value::as_array)
                .map(|a| {
                    a.iter()
                        .map(|r| {
                            // `_Pa` keys; fit files of format 1 wrote `_pa`.
                            let key = |k: &str| {
                                let v = num(r, &format!("{k}_Pa"));
                                if v.is_nan() {
                                    num(r, &format!("{k}_pa"))
                                } else {
                                    v
                                }
                            };
                            (key("observed") - key("fitted")) / key("fitted")
                        })
                        .collect()
                })
                .unwrap_or_default();
            let rms = (rel.iter().map(|x| x * x).sum::<f64>() / rel.len().max(1) as f64).sqrt();
            format!("unweighted, rms residual {:.0} %", 100.0 * rms)
        } else {
            format!("χ²_red = {:.2}", num(&v, "chi2_red"))
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3}–{:.3} | {} ({}) | {} | {} |",
            f.name,
            ours,
            paper_text(&f.name),
            lo,
            hi,
            v.get("points").and_then(Value::as_u64).unwrap_or(0),
            v.get("runs").and_then(Value::as_u64).unwrap_or(0),
            good,
            verdict
        );
    }
    s.push_str(
        "\nUncertainties are 1σ from the covariance of the weighted least-squares fit (scaled by \
         χ²_red; a bootstrap over the points is in each `fits/<name>.json`). Rows are weighted by their \
         standard error where a point has several seeds, equally otherwise. The verdict compares our fit \
         and the paper's at the middle of the measured φ range: *agrees* when they differ by less \
         than twice the fit's 1σ there, *differs* otherwise, with the ratio ours/[P].\n\n",
    );
    Ok(())
}

fn paper_text(name: &str) -> String {
    match name {
        "Sigma" => "Σ_SPH: p_m = 13 kPa, Δ = 0.58 (Güttler et al. 2009)".into(),
        n => match paper(n) {
            Some((a, b)) => format!("{a} φ^{b} kPa"),
            None => "–".into(),
        },
    }
}

/// Our fit against the paper's at the middle of the measured range, with the fit's 1σ there
/// from the parameter covariance (delta method).
fn verdict(name: &str, v: &Value, lo: f64, hi: f64) -> String {
    let p = v.get("params").cloned().unwrap_or_default();
    let cov: Vec<Vec<f64>> = v
        .get("covariance")
        .and_then(|c| serde_json::from_value(c.clone()).ok())
        .unwrap_or_default();
    let x = 0.5 * (lo + hi);
    let (ours, theirs, grad) = match (v.get("model").and_then(Value::as_str), name) {
        (Some("power"), n) => {
            let Some((pa, pb)) = paper(n) else {
                return "–".into();
            };
            let (a, b) = (num(&p, "a"), num(&p, "b"));
            let y = a * x.powf(b);
            (y, pa * 1e3 * x.powf(pb), [x.powf(b), y * x.ln()])
        }
        (Some("guttler"), _) => {
            let (pm_, d) = (num(&p, "p_m"), num(&p, "delta"));
            let f = |pm_: f64, d: f64| {
                dustcal_calibration::laws::guttler_pa(
                    x,
                    pm_,
                    d,
                    dustcal_calibration::laws::PHI_1,
                    dustcal_calibration::laws::PHI_2,
                )
            };
            let y = f(pm_, d);
            let h = 1e-6;
            (
                y,
                dustcal_calibration::laws::sigma_sph_pa(x),
                [y / pm_, (f(pm_, d + h) - f(pm_, d - h)) / (2.0 * h)],
            )
        }
        _ => return "–".into(),
    };
    let var = if cov.len() >= 2 && cov[0].len() >= 2 {
        grad[0] * grad[0] * cov[0][0]
            + 2.0 * grad[0] * grad[1] * cov[0][1]
            + grad[1] * grad[1] * cov[1][1]
    } else {
        f64::NAN
    };
    let sigma = var.max(0.0).sqrt();
    let ratio = ours / theirs;
    if !(sigma.is_finite() && sigma > 0.0) {
        return format!("ratio {ratio:.2} at φ = {x:.2} (no error bar)");
    }
    let z = (ours - theirs).abs() / sigma;
    if z < 2.0 {
        format!("agrees at φ = {x:.2} (ratio {ratio:.2}, {z:.1}σ)")
    } else {
        format!("**differs** at φ = {x:.2}: ratio {ratio:.2} ({z:.1}σ)")
    }
}

fn sph_table(c: &Calibration, s: &mut String) -> Result<(), ReportError> {
    let Ok(t) = Csv::read(&c.dir.join("sph").join("comparison.csv")) else {
        s.push_str("The profile ran no SPH scene.\n\n");
        return Ok(());
    };
    s.push_str("| scene | observable | source | A | B | C | D | B/A | C/A | D/A |\n|---|---|---|---|---|---|---|---|---|---|\n");
    let mut notes = Vec::new();
    for (scene, g) in t.group_by("scene")? {
        let obs = g.strs("observable")?.first().cloned().unwrap_or_default();
        for (src, gs) in g.group_by("source")? {
            let ms = gs.strs("model")?;
            let vs = gs.f64s("value")?;
            for n in gs.strs("note")? {
                if !n.is_empty()
                    && !n.starts_with("model A")
                    && !notes.contains(&format!("{scene}: {n}"))
                {
                    notes.push(format!("{scene}: {n}"));
                }
            }
            let get = |m: &str| ms.iter().position(|x| x == m).map(|i| vs[i]);
            let cell = |m: &str| get(m).map(sig4).unwrap_or("–".into());
            let ratio = |m: &str| match (get(m), get("A")) {
                (Some(x), Some(a)) if a != 0.0 => format!("{:.3}", x / a),
                _ => "–".into(),
            };
            let _ = writeln!(
                s,
                "| {scene} | `{obs}` | {src} | {} | {} | {} | {} | {} | {} | {} |",
                cell("A"),
                cell("B"),
                cell("C"),
                cell("D"),
                ratio("B"),
                ratio("C"),
                ratio("D")
            );
        }
    }
    s.push_str(
        "\nModels: A Y = √(Σ_SPH T_SPH) (Sirono 2004, the SPH model of Geretshauser et al. 2010); \
         B Y = S; C Y = √3 S (von Mises pure-shear yield k = Y/√3 equal to the simple-shear strength S); \
         D T, Σ from the table and Y = √3 S. `table` takes S (and for D also T and Σ) from this run's \
         `material.csv`; `published` from the fits of [P] and Σ_SPH. Under A no table column is read, \
         so its `table` row repeats the published run.\n\n",
    );
    for n in notes {
        let _ = writeln!(s, "- {n}");
    }
    if !s.ends_with("\n\n") {
        s.push('\n');
    }
    Ok(())
}

fn material_table(c: &Calibration, s: &mut String) {
    let p = c.dir.join("material.csv");
    let Ok(text) = std::fs::read_to_string(&p) else {
        s.push_str("No material table was written.\n\n");
        return;
    };
    let rows = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .count()
        .saturating_sub(1);
    let _ = writeln!(
        s,
        "`material.csv` (and `material.json`): {rows} rows of T, S, Σ with their 1σ errors on a φ grid, \
         for `dustcal sph SCENE --table material.csv`. Its sidecar `material.meta.json` records where every \
         column came from (fit, points, measured φ range); the SPH solver refuses to use a column outside its measured \
         range unless `--allow-extrapolation` is given.\n"
    );
    if let Ok(v) = read_json(&c.dir.join("material.json"))
        && let Some(cols) = v.pointer("/provenance/columns").and_then(Value::as_array)
    {
        s.push_str("| column | from | measured φ |\n|---|---|---|\n");
        for col in cols {
            let q = col.get("quantity").and_then(Value::as_str).unwrap_or("?");
            let m = col
                .pointer("/fit/model")
                .and_then(Value::as_str)
                .unwrap_or("?");
            let r = col
                .get("phi_measured")
                .and_then(Value::as_array)
                .map(|a| {
                    format!(
                        "{:.3}–{:.3}",
                        a[0].as_f64().unwrap_or(f64::NAN),
                        a[1].as_f64().unwrap_or(f64::NAN)
                    )
                })
                .unwrap_or("–".into());
            let _ = writeln!(s, "| {q} | {m} fit | {r} |");
        }
        s.push('\n');
    }
}

fn warnings(c: &Calibration, s: &mut String) -> Result<(), ReportError> {
    let Ok(t) = Csv::read(&c.dir.join("warnings.csv")) else {
        s.push_str("None.\n\n");
        return Ok(());
    };
    if t.rows.is_empty() {
        s.push_str("None.\n\n");
        return Ok(());
    }
    let (sw, run, kind, msg) = (
        t.strs("sweep")?,
        t.strs("run")?,
        t.strs("kind")?,
        t.strs("message")?,
    );
    let _ = writeln!(
        s,
        "{} run(s) need a second look (`warnings.csv`):\n",
        sw.len()
    );
    for i in 0..sw.len() {
        let _ = writeln!(s, "- **{}** `{}/{}`: {}", kind[i], sw[i], run[i], msg[i]);
    }
    s.push('\n');
    Ok(())
}

/// What this profile's numbers are worth: its placement against the best reference among
/// the committed reports, and the accuracy study beside it (`../accuracy`), if any.
fn accuracy_section(c: &Calibration, s: &mut String) {
    let parent = c.dir.parent().unwrap_or(Path::new("."));
    let place = crate::accuracy::placements(parent);
    if let Some(me) = place.iter().find(|p| p.profile == c.manifest.profile)
        && me.profile != me.reference
    {
        let pct = |v: f64| percent(v, 0);
        let _ = writeln!(
            s,
            "Against `{}` (the most expensive calibration committed beside this one), this profile's fitted \
             laws at φ = {} differ by T {}, S {}, Σ {}, for {:.1} CPU-minutes.\n",
            me.reference,
            crate::accuracy::PLACE_PHI,
            pct(me.err[0]),
            pct(me.err[1]),
            pct(me.err[2]),
            me.cpu_min
        );
    }
    let study = parent.join("accuracy").join("REPORT.md");
    if study.exists() {
        let _ = writeln!(
            s,
            "The knobs' error against cost, their scatter and the recommendation are in the accuracy study \
             [`../accuracy/REPORT.md`](../accuracy/REPORT.md) (`docs/accuracy.md`).\n"
        );
    } else {
        s.push_str(
            "No accuracy study lies beside this report: `dustcal study accuracy --profile smoke --out \
             reports/accuracy` measures what each knob's setting costs and is worth (`docs/accuracy.md`).\n\n",
        );
    }
}

/// Finished runs of a sweep directory and the sum of their `wall_seconds` [s].
fn run_costs(sweep_dir: &Path) -> (usize, f64) {
    let mut n = 0;
    let mut total = 0.0;
    let mut stack = vec![sweep_dir.join("runs")];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|f| f == "summary.json")
                && let Ok(v) = read_json(&p)
            {
                n += 1;
                let w = num(&v, "wall_seconds");
                if w.is_finite() {
                    total += w;
                }
            }
        }
    }
    (n, total)
}

/// The section of figure `name` in the earlier report `previous` (its heading, image,
/// caption and links, without a kept-note of its own), when its PNG, SVG and CSV are still
/// in `fig_dir`.
fn kept_section(previous: &str, fig_dir: &Path, name: &str, title: &str) -> Option<String> {
    if !["png", "svg", "csv"]
        .iter()
        .all(|ext| fig_dir.join(format!("{name}.{ext}")).is_file())
    {
        return None;
    }
    let head = format!("### {title}\n");
    let start = previous.find(&head)?;
    let rest = &previous[start + head.len()..];
    let end = [rest.find("\n### "), rest.find("\n## ")]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(rest.len());
    let body: Vec<&str> = rest[..end]
        .lines()
        .filter(|l| !l.starts_with("*Kept from the earlier report"))
        .collect();
    let body = body.join("\n");
    body.contains(&format!("](figures/{name}.png)"))
        .then(|| format!("{head}{}", body.trim_end()).trim_end().to_string() + "\n")
}

/// Writes `dir/REPORT.md` and `dir/figures/*`.
pub fn write(dir: &Path) -> Result<ReportSummary, ReportError> {
    let c = Calibration::open(dir)?;
    let m = &c.manifest;
    let mut s = String::new();
    let _ = writeln!(s, "# Calibration report: profile `{}`\n", m.profile);
    let _ = writeln!(s, "{}\n", m.profile_description);
    let (wall, cpu) = m.totals();
    let _ = writeln!(
        s,
        "| | |\n|---|---|\n| command | `{}` |\n| profile file | `{}` (copied to `profile.toml`) |\n| revision | `{}` |\n| dustcal | {} (build fingerprint `{}`) |\n| started, last updated (UTC) | {}, {} |\n| runs side by side | {} |\n| time, all stages | wall {}, CPU {} |\n",
        m.command,
        m.profile_file,
        m.revision,
        m.version,
        m.build_fingerprint,
        m.started_utc,
        m.updated_utc,
        m.threads,
        dur(wall),
        dur(cpu)
    );
    s.push_str(
        "## Stages\n\n| stage | status | runs | wall | CPU | note |\n|---|---|---|---|---|---|\n",
    );
    for st in &m.stages {
        let _ = writeln!(
            s,
            "| {} | {} | {}/{} | {} | {} | {} |",
            st.name,
            if st.name == "report" {
                "written now"
            } else {
                st.status.as_str()
            },
            st.units_done,
            st.units,
            dur(st.wall_s),
            dur(st.cpu_s),
            st.note.replace('|', "/")
        );
    }
    s.push_str("\nWall and CPU times are summed over every invocation of `dustcal calibrate` into this directory; \
                a stage whose runs were already done costs only the time to check them.\n\n");
    s.push_str("## Sweeps\n\n| sweep | file | profile | seeds | samples | runs done | CPU of its runs |\n|---|---|---|---|---|---|---|\n");
    for (n, r) in &m.sweeps {
        let (runs, cpu) = run_costs(&c.sweep_dir(n));
        let _ = writeln!(
            s,
            "| {n} | `{}` | {} | {:?} | {} | {runs} | {} |",
            r.file,
            r.profile,
            r.seeds,
            r.sizes,
            dur(cpu)
        );
    }
    s.push_str("\nEach run is single-threaded: the CPU time of a sweep is the sum of its runs' wall times (their \
                `wall_seconds`, sample build included).\n");
    s.push_str("\n## Warnings\n\n");
    warnings(&c, &mut s)?;
    s.push_str("## Fitted laws against the paper\n\n");
    fit_rows(&c, &mut s)?;
    s.push_str("## Material table\n\n");
    material_table(&c, &mut s);
    s.push_str("## SPH comparison of the shear models\n\n");
    sph_table(&c, &mut s)?;
    s.push_str("## Accuracy and cost\n\n");
    accuracy_section(&c, &mut s);
    s.push_str("## Figures\n\n");
    let fig_dir = dir.join("figures");
    // The report being replaced: figures whose inputs are absent keep their section.
    let previous = std::fs::read_to_string(dir.join("REPORT.md")).unwrap_or_default();
    let mut sum = ReportSummary::default();
    let mut left_out = Vec::new();
    for b in crate::figures::all(&c) {
        match b? {
            Outcome::Drawn { figure, caption } => {
                figure.render(&fig_dir)?;
                let n = &figure.name;
                let _ = writeln!(
                    s,
                    "### {}\n\n![{}](figures/{n}.png)\n\n{caption} [SVG](figures/{n}.svg) · [numbers (CSV)](figures/{n}.csv)\n",
                    figure.title, figure.title
                );
                sum.drawn += 1;
            }
            Outcome::InputsAbsent { name, title, why } => {
                match kept_section(&previous, &fig_dir, &name, &title) {
                    Some(section) => {
                        let _ = writeln!(
                            s,
                            "{section}\n*Kept from the earlier report in this directory: {why}.*\n"
                        );
                        sum.kept += 1;
                    }
                    None => {
                        for ext in ["svg", "png", "csv"] {
                            let _ = std::fs::remove_file(fig_dir.join(format!("{name}.{ext}")));
                        }
                        left_out.push(format!("- {title}: left out, {why}."));
                        sum.skipped += 1;
                    }
                }
            }
            Outcome::Skipped { name, title, why } => {
                // A figure of an earlier report in this directory would be stale.
                for ext in ["svg", "png", "csv"] {
                    let _ = std::fs::remove_file(fig_dir.join(format!("{name}.{ext}")));
                }
                left_out.push(format!("- {title}: left out, {why}."));
                sum.skipped += 1;
            }
        }
    }
    if !left_out.is_empty() {
        s.push_str("### Left out\n\n");
        s.push_str(&left_out.join("\n"));
        s.push_str("\n\n");
    }
    s.push_str(
        "## Files\n\n- `calibrate.json`: the manifest (stages, times, profile, revision).\n\
         - `sweeps/<name>/`: each sweep's tables (`tensile.csv`, `shear.csv`, `compression.csv`, `*_vs_nc.csv`, \
         `runs.csv`) and one directory per run with its `summary.json` (and `series.csv`, not committed).\n\
         - `fits/<name>.json`, `fits/fits.csv`: every fit with parameters, covariance, residuals and bootstrap.\n\
         - `material.csv`, `material.json`: the material table.\n\
         - `sph/comparison.csv` and `sph/<scene>/<source>/<model>/summary.json`: the SPH runs.\n\
         - `pictures/tensile/`, `pictures/shear/`: the grain runs of the pictures stage, each with its \
         `summary.json`, `scene.toml` and `trajectory.xyz` (its first and last frame, drawn in the figure \
         `grain-pictures`; trajectories are not committed).\n\
         - `figures/<name>.{png,svg,csv}`: every figure and the numbers it draws.\n\
         - `warnings.csv`: runs flagged above.\n\n\
         [P] = Seizinger, Speith & Kley 2013, A&A 559, A19.\n",
    );
    crate::write_atomic(&dir.join("REPORT.md"), s.as_bytes())?;
    Ok(sum)
}
