//! The report of an accuracy study (`dustcal study accuracy`): error against CPU time per
//! knob with the Pareto front, the seed-count curve, the calibration profiles placed by their
//! cost and their error against the best reference available, and the tables behind them.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

use crate::data::{Csv, num, read_json};
use crate::error::ReportError;
use crate::plot::{Axis, Figure, Marker, Panel, Series, Style};

const MARKERS: [Marker; 4] = [
    Marker::Circle,
    Marker::Square,
    Marker::Triangle,
    Marker::Cross,
];

/// The calibration profiles in order of cost; the last one present is the reference.
const PROFILES: [&str; 4] = ["smoke", "quick", "standard", "paper"];

/// A profile's cost and its error against the reference profile.
#[derive(Debug, Clone)]
pub struct Placement {
    pub profile: String,
    pub cpu_min: f64,
    /// |X/X_ref − 1| of T, S, Σ at [`PLACE_PHI`] (NaN where a fit is missing).
    pub err: [f64; 3],
    pub reference: String,
}

/// Where the profiles are compared [-] (the φ of the SPH scenes).
pub const PLACE_PHI: f64 = 0.35;

fn fit_at(dir: &Path, name: &str, phi: f64) -> f64 {
    let Ok(v) = read_json(&dir.join("fits").join(format!("{name}.json"))) else {
        return f64::NAN;
    };
    let p = v.get("params").cloned().unwrap_or_default();
    match v.get("model").and_then(Value::as_str) {
        Some("power") => num(&p, "a") * phi.powf(num(&p, "b")),
        Some("guttler") => dustcal_calibration::laws::guttler_pa(
            phi,
            num(&p, "p_m"),
            num(&p, "delta"),
            dustcal_calibration::laws::PHI_1,
            dustcal_calibration::laws::PHI_2,
        ),
        _ => f64::NAN,
    }
}

/// The committed calibration reports beside `reports_dir/<study>`, placed against the most
/// expensive one present.
pub fn placements(reports_dir: &Path) -> Vec<Placement> {
    let present: Vec<&str> = PROFILES
        .iter()
        .copied()
        .filter(|p| reports_dir.join(p).join("calibrate.json").exists())
        .collect();
    let Some(&refp) = present.last() else {
        return Vec::new();
    };
    let rdir = reports_dir.join(refp);
    let refv = ["T", "S", "Sigma"].map(|f| fit_at(&rdir, f, PLACE_PHI));
    present
        .iter()
        .map(|p| {
            let d = reports_dir.join(p);
            let m = read_json(&d.join("calibrate.json")).unwrap_or_default();
            let cpu: f64 = m
                .get("stages")
                .and_then(Value::as_array)
                .map(|a| {
                    a.iter()
                        .map(|s| num(s, "cpu_s"))
                        .filter(|x| x.is_finite())
                        .sum()
                })
                .unwrap_or(f64::NAN);
            let err = ["T", "S", "Sigma"]
                .iter()
                .zip(refv)
                .map(|(f, r)| (fit_at(&d, f, PLACE_PHI) / r - 1.0).abs())
                .collect::<Vec<_>>();
            Placement {
                profile: p.to_string(),
                cpu_min: cpu / 60.0,
                err: [err[0], err[1], err[2]],
                reference: refp.to_string(),
            }
        })
        .collect()
}

/// The lower-left envelope of (cost, error) points: each point cheaper than every point
/// with a smaller error.
pub fn pareto(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(c, e)| c.is_finite() && e.is_finite() && *c > 0.0 && *e > 0.0)
        .collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for (c, e) in p {
        if e < best {
            best = e;
            front.push((c, e));
        }
    }
    front
}

/// Writes `dir/REPORT.md` and `dir/figures/*` of the study in `dir`.
pub fn write(dir: &Path) -> Result<(), ReportError> {
    let study = read_json(&dir.join("study.json"))?;
    let acc = Csv::read(&dir.join("accuracy.csv"))?;
    let seeds = Csv::read(&dir.join("seeds.csv"))?;
    let name = study
        .get("study")
        .and_then(Value::as_str)
        .unwrap_or("accuracy");
    let footer = format!(
        "study {name} · seeds {} · dustcal {} rev {}",
        study
            .get("seeds")
            .map(|s| s.to_string())
            .unwrap_or_default(),
        study.get("version").and_then(Value::as_str).unwrap_or("?"),
        study.get("revision").and_then(Value::as_str).unwrap_or("?")
    );
    let figdir = dir.join("figures");

    // Error against CPU time, one panel per base.
    let mut panels = Vec::new();
    for (base, g) in acc.group_by("base")? {
        let obs = g.strs("observable")?.first().cloned().unwrap_or_default();
        let mut p = Panel::new(
            format!("{base}: {obs}"),
            Axis::log("CPU time per run [s]"),
            Axis::log("deviation from the reference rung [%]"),
        );
        let mut front_pts = Vec::new();
        for (k, (knob, gk)) in g.group_by("knob")?.into_iter().enumerate() {
            let kind = gk.strs("kind")?.first().cloned().unwrap_or_default();
            let (cpu, dev, sig, res, isref, mean, sem) = (
                gk.f64s("cpu_s_per_run")?,
                gk.f64s("deviation_rel")?,
                gk.f64s("deviation_sigma")?,
                gk.strs("resolved")?,
                gk.strs("is_reference")?,
                gk.f64s("mean_Pa")?,
                gk.f64s("sem_Pa")?,
            );
            let _ = sig;
            let (mut xr, mut yr, mut er, mut xu, mut yu) = (vec![], vec![], vec![], vec![], vec![]);
            let ref_mean = (0..isref.len())
                .find(|&i| isref[i] == "true")
                .map(|i| mean[i])
                .unwrap_or(f64::NAN);
            for i in 0..cpu.len() {
                if isref[i] == "true" {
                    continue;
                }
                let scatter = 100.0 * sem[i] / ref_mean.abs();
                if res[i] == "true" {
                    xr.push(cpu[i]);
                    yr.push(100.0 * dev[i].abs());
                    er.push(scatter);
                    if kind == "numerics" {
                        front_pts.push((cpu[i], 100.0 * dev[i].abs()));
                    }
                } else {
                    // Not resolved: drawn at its scatter, an upper bound of the deviation.
                    xu.push(cpu[i]);
                    yu.push(scatter.max(1e-3));
                    if kind == "numerics" {
                        front_pts.push((cpu[i], scatter.max(1e-3)));
                    }
                }
            }
            let m = MARKERS[k % 4];
            if !xr.is_empty() {
                p.push(
                    Series::new(format!("{knob} ({kind})"), Style::Points, xr, yr)
                        .with_err(er)
                        .with_color(k)
                        .with_marker(m),
                );
            }
            if !xu.is_empty() {
                p.push(
                    Series::new(
                        format!("{knob}: not resolved (at its scatter)"),
                        Style::Points,
                        xu,
                        yu,
                    )
                    .with_color(k)
                    .with_marker(Marker::Cross),
                );
            }
        }
        let front = pareto(&front_pts);
        if front.len() > 1 {
            let (x, y): (Vec<f64>, Vec<f64>) = front.into_iter().unzip();
            p.push(Series::new("Pareto front (numerics knobs)", Style::Dashed, x, y).with_color(6));
        }
        panels.push(p);
    }
    let fig = Figure {
        name: "accuracy-cost".into(),
        title: "What accuracy costs: deviation from the finest rung against CPU time".into(),
        footer: footer.clone(),
        columns: 2.min(panels.len().max(1)),
        panels,
    };
    fig.render(&figdir)?;

    // The seed-count curve.
    let mut p = Panel::new(
        "",
        Axis::log("seeds (independent samples)"),
        Axis::log("standard error of the mean [% of the mean]"),
    );
    for (k, (base, g)) in seeds.group_by("base")?.into_iter().enumerate() {
        let n = g.f64s("seeds")?;
        let s: Vec<f64> = g.f64s("sem_rel")?.iter().map(|v| 100.0 * v).collect();
        let first = n
            .iter()
            .zip(&s)
            .find(|(_, v)| v.is_finite())
            .map(|(n, v)| (*n, *v));
        p.push(
            Series::new(
                format!("{base} (measured)"),
                Style::PointsLine,
                n.clone(),
                s,
            )
            .with_color(k)
            .with_marker(MARKERS[k % 4]),
        );
        if let Some((n0, s0)) = first {
            let nmax = n.iter().copied().fold(1.0, f64::max).max(8.0);
            p.push(
                Series::curve(
                    format!("{base}: ∝ 1/√n"),
                    Style::Dashed,
                    (n0, nmax),
                    true,
                    move |x| s0 * (n0 / x).sqrt(),
                )
                .with_color(k),
            );
        }
    }
    Figure {
        name: "seed-count".into(),
        title: "How the standard error of the mean falls with the seed count".into(),
        footer: footer.clone(),
        columns: 1,
        panels: vec![p],
    }
    .render(&figdir)?;

    // The profiles placed by cost and error against the best reference available.
    let reports = dir.parent().unwrap_or(Path::new("."));
    let place = placements(reports);
    let placed = place.iter().filter(|p| p.profile != p.reference).count();
    if placed > 0 {
        let mut p = Panel::new(
            format!("against {} at φ = {PLACE_PHI}", place[0].reference),
            Axis::log("CPU time of the calibration [min]"),
            Axis::log("error [%]"),
        );
        for (j, q) in ["T", "S", "Σ"].iter().enumerate() {
            let (x, y): (Vec<f64>, Vec<f64>) = place
                .iter()
                .filter(|p| p.profile != p.reference && p.err[j].is_finite())
                .map(|p| (p.cpu_min, 100.0 * p.err[j].max(1e-4)))
                .unzip();
            p.push(
                Series::new(format!("{q} of the profiles"), Style::Points, x, y)
                    .with_color(j)
                    .with_marker(MARKERS[j]),
            );
        }
        Figure {
            name: "profiles".into(),
            title: "The calibration profiles: error against CPU time".into(),
            footer: footer.clone(),
            columns: 1,
            panels: vec![p],
        }
        .render(&figdir)?;
    }

    // REPORT.md
    let mut s = String::new();
    let _ = writeln!(s, "# Accuracy and cost: study `{name}`\n");
    let _ = writeln!(
        s,
        "{}\n",
        study
            .get("description")
            .and_then(Value::as_str)
            .unwrap_or("")
    );
    let _ = writeln!(
        s,
        "| | |\n|---|---|\n| command | `{}` |\n| study file | `{}` (copied to `study.toml`) |\n| revision | `{}` |\n| runs | {} (seeds {}, Δt perturbation {}) |\n| time | wall {:.1} min, CPU {:.1} min |\n",
        study.get("command").and_then(Value::as_str).unwrap_or(""),
        study
            .get("study_file")
            .and_then(Value::as_str)
            .unwrap_or(""),
        study.get("revision").and_then(Value::as_str).unwrap_or(""),
        num(&study, "runs"),
        study
            .get("seeds")
            .map(|v| v.to_string())
            .unwrap_or_default(),
        num(&study, "perturbation"),
        num(&study, "wall_s") / 60.0,
        num(&study, "cpu_s") / 60.0
    );
    s.push_str(
        "For every knob a ladder of settings ran on the same samples (seeds) of each base experiment. \
         A row gives the rung's mean over the seeds, its deviation from the knob's reference rung, the \
         scatter of independent samples (seed scatter: standard deviation over the mean) and of one \
         trajectory whose Δt was perturbed by the study's relative amount (trajectory scatter), and the \
         CPU time of a run. A deviation smaller than twice the combined standard error of the two means \
         is *not resolved*: it is given as the scatter it hides in, never as a number. `model` knobs are \
         choices the spec left open: their spread is a systematic band of the model, not an error.\n\n",
    );
    s.push_str("![error against cost](figures/accuracy-cost.png)\n\n[SVG](figures/accuracy-cost.svg) · [numbers (CSV)](figures/accuracy-cost.csv)\n\n");
    s.push_str("| knob | kind | base | rung | cost factor | deviation | seed scatter | trajectory scatter |\n|---|---|---|---|---|---|---|---|\n");
    let (kn, kind, base, rung, cost, verdict, ss, ts) = (
        acc.strs("knob")?,
        acc.strs("kind")?,
        acc.strs("base")?,
        acc.strs("rung")?,
        acc.f64s("cost_factor")?,
        acc.strs("verdict")?,
        acc.f64s("seed_scatter_rel")?,
        acc.f64s("trajectory_scatter_rel")?,
    );
    for i in 0..kn.len() {
        let pct = |v: f64| crate::markdown::percent(v, 1);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {} | {} | {} |",
            kn[i],
            kind[i],
            base[i],
            rung[i],
            cost[i],
            verdict[i],
            pct(ss[i]),
            pct(ts[i])
        );
    }
    s.push('\n');
    s.push_str(&recommendation(&acc)?);
    s.push_str("\n## Seeds\n\n![seed count](figures/seed-count.png)\n\n[SVG](figures/seed-count.svg) · [numbers (CSV)](figures/seed-count.csv)\n\n");
    if placed > 0 {
        s.push_str(&format!(
            "## The profiles\n\nEach calibration profile committed under `reports/`, placed by the CPU time of its \
             whole calibration and the deviation of its fitted T, S and Σ at φ = {PLACE_PHI} from those of \
             `{}`, the most expensive profile present (the best reference available).\n\n\
             ![profiles](figures/profiles.png)\n\n| profile | CPU [min] | T | S | Σ |\n|---|---|---|---|---|\n",
            place[0].reference
        ));
        for q in &place {
            let pct = |v: f64| crate::markdown::percent(v, 0);
            let _ = writeln!(
                s,
                "| {} | {:.1} | {} | {} | {} |",
                q.profile,
                q.cpu_min,
                pct(q.err[0]),
                pct(q.err[1]),
                pct(q.err[2])
            );
        }
        s.push('\n');
    }
    s.push_str("## Files\n\n- `accuracy.csv`: one row per knob, rung and base.\n- `cells.csv`: one row per measured run (shared runs appear once per rung they stand for).\n- `seeds.csv`: the seed-count curve.\n- `runs/<base>/<scene hash>/`: the runs (`summary.json`, `scene.toml`).\n");
    crate::write_atomic(&dir.join("REPORT.md"), s.as_bytes())
}

/// Which knob to turn first: per numerics knob, the cheapest rung whose deviation on every
/// base is not resolved, with what it saves.
pub fn recommendation(acc: &Csv) -> Result<String, ReportError> {
    let mut out = String::from("## Recommendation\n\n");
    let mut lines = Vec::new();
    for (knob, g) in acc.group_by("knob")? {
        if g.strs("kind")?.first().map(String::as_str) != Some("numerics") {
            continue;
        }
        let (rung, cost, res) = (g.strs("rung")?, g.f64s("cost_factor")?, g.strs("resolved")?);
        // The rungs in file order; a rung is safe when no base resolves a deviation there.
        let mut safe: Vec<(String, f64)> = Vec::new();
        let mut seen: Vec<String> = Vec::new();
        for r in &rung {
            if seen.contains(r) {
                continue;
            }
            seen.push(r.clone());
            let idx: Vec<usize> = (0..rung.len()).filter(|&i| &rung[i] == r).collect();
            if idx.iter().all(|&i| res[i] != "true") {
                let c = idx.iter().map(|&i| cost[i]).fold(0.0, f64::max);
                safe.push((r.clone(), c));
            }
        }
        if let Some((r, c)) = safe.iter().min_by(|a, b| a.1.total_cmp(&b.1)) {
            lines.push((*c, format!("- **{knob}**: down to `{r}` no deviation is resolved; a run there costs {c:.2}× the reference rung.")));
        }
    }
    lines.sort_by(|a, b| a.0.total_cmp(&b.0));
    if lines.is_empty() {
        out.push_str("Every cheaper rung of every numerics knob resolves a deviation: keep the references.\n");
    } else {
        out.push_str("Turn first the knob whose cheapest safe rung saves the most (smallest cost factor first):\n\n");
        for (_, l) in lines {
            out.push_str(&l);
            out.push('\n');
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pareto_front_keeps_points_cheaper_than_every_better_one() {
        let f = pareto(&[(1.0, 10.0), (2.0, 5.0), (3.0, 7.0), (4.0, 1.0), (0.5, 20.0)]);
        assert_eq!(f, vec![(0.5, 20.0), (1.0, 10.0), (2.0, 5.0), (4.0, 1.0)]);
    }
}
