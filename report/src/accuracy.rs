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

/// The committed calibration reports beside `reports_dir/<study>` that reached their fits
/// (a calibration under way has none to compare), placed against the most expensive one.
pub fn placements(reports_dir: &Path) -> Vec<Placement> {
    let present: Vec<&str> = PROFILES
        .iter()
        .copied()
        .filter(|p| {
            let d = reports_dir.join(p);
            d.join("calibrate.json").exists()
                && ["T", "S", "Sigma"]
                    .iter()
                    .any(|f| d.join("fits").join(format!("{f}.json")).exists())
        })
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
                gk.f64s("mean")?,
                gk.f64s("sem")?,
            );
            let _ = sig;
            let (mut xr, mut yr, mut er, mut xu, mut yu) = (vec![], vec![], vec![], vec![], vec![]);
            let ref_mean = (0..isref.len())
                .find(|&i| isref[i] == "true")
                .map(|i| mean[i])
                .unwrap_or(f64::NAN);
            for i in 0..cpu.len() {
                // The reference, and rungs without a value (their runs failed: the table
                // says so), are not points of the map.
                if isref[i] == "true" || !cpu[i].is_finite() || !mean[i].is_finite() {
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
            // Resolved points never wear the cross of an unresolved one.
            let m = MARKERS[k % 3];
            let resolved_any = !xr.is_empty();
            if resolved_any {
                p.push(
                    Series::new(knob.clone(), Style::Points, xr, yr)
                        .with_err(er)
                        .with_color(k)
                        .with_marker(m),
                );
            }
            if !xu.is_empty() {
                // One legend entry per knob: the crosses of a knob with resolved points
                // share its entry.
                let name = if resolved_any {
                    String::new()
                } else {
                    format!("{knob} (× not resolved)")
                };
                p.push(
                    Series::new(name, Style::Points, xu, yu)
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
        title: "What accuracy costs: deviation from the reference rung against CPU time (filled markers: resolved, with the combined standard error; ×: not resolved, drawn at its scatter)".into(),
        footer: footer.clone(),
        columns: 2.min(panels.len().max(1)),
        panels,
    };
    fig.render(&figdir)?;

    // The seed-count curve: the measured standard error at a reference rung, and the one
    // predicted from the seed scatter pooled over every rung of the base (scatter.csv).
    let pooled: Vec<(String, f64)> = match Csv::read(&dir.join("scatter.csv")) {
        Ok(c) => c
            .strs("base")?
            .into_iter()
            .zip(c.f64s("pooled_seed_scatter_rel")?)
            .collect(),
        Err(_) => Vec::new(),
    };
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
        let pooled_s = pooled.iter().find(|(b, _)| b == &base).map(|(_, s)| *s);
        if let Some(sp) = pooled_s {
            p.push(
                Series::curve(
                    format!("{base}: pooled over all rungs, {:.1} %/√n", 100.0 * sp),
                    Style::Dashed,
                    (1.0, 8.0),
                    true,
                    move |x| 100.0 * sp / x.sqrt(),
                )
                .with_color(k),
            );
        } else if let Some((n0, s0)) = first {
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
        "| | |\n|---|---|\n| command | `{}` |\n| study file | `{}` (copied to `study.toml`) |\n| revision | `{}` |\n| runs | {} (seeds {}, Δt perturbation {}) |\n| time | the runs: {:.1} CPU-min (each on one thread); the invocations that finished: wall {:.1} min, CPU {:.1} min |\n",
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
        num(&study, "runs_cpu_s") / 60.0,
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
        let pct = |v: f64| crate::numbers::percent(v, 1);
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
    if let Ok(c) = Csv::read(&dir.join("scatter.csv")) {
        s.push_str(
            "The scatter of one run, pooled over every distinct rung of a base (each rung's seeds \
             are independent samples of its mean; `scatter.csv`), and the standard error of a mean of \
             n seeds it implies:\n\n| base | observable | rungs | dof | one run | 2 seeds | 4 seeds | 6 seeds | seeds for ±5 % |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        let (b, o, r, d, s1, s2, s4, s6, n5) = (
            c.strs("base")?,
            c.strs("observable")?,
            c.strs("rungs")?,
            c.strs("degrees_of_freedom")?,
            c.f64s("sem_rel_1_seed")?,
            c.f64s("sem_rel_2_seeds")?,
            c.f64s("sem_rel_4_seeds")?,
            c.f64s("sem_rel_6_seeds")?,
            c.strs("seeds_for_5pct")?,
        );
        for i in 0..b.len() {
            let pct = |v: f64| crate::numbers::percent(v, 1);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                b[i],
                o[i],
                r[i],
                d[i],
                pct(s1[i]),
                pct(s2[i]),
                pct(s4[i]),
                pct(s6[i]),
                n5[i]
            );
        }
        s.push('\n');
    }
    if placed > 0 {
        s.push_str(&format!(
            "## The profiles\n\nEach calibration profile committed under `reports/`, placed by the CPU time of its \
             whole calibration and the deviation of its fitted T, S and Σ at φ = {PLACE_PHI} from those of \
             `{}`, the most expensive profile present (the best reference available).\n\n\
             ![profiles](figures/profiles.png)\n\n| profile | CPU [min] | T | S | Σ |\n|---|---|---|---|---|\n",
            place[0].reference
        ));
        for q in &place {
            let pct = |v: f64| crate::numbers::percent(v, 0);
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
    s.push_str("## Files\n\n- `accuracy.csv`: one row per knob, rung and base.\n- `cells.csv`: one row per measured run (shared runs appear once per rung they stand for).\n- `seeds.csv`: the seed-count curve.\n- `scatter.csv`: the seed scatter of one run pooled over the rungs of each base.\n- `runs/<base>/<scene hash>/`: the runs (`summary.json`, `scene.toml`).\n");
    crate::write_atomic(&dir.join("REPORT.md"), s.as_bytes())
}

/// Which knob to turn first: per numerics knob, the cheapest rung reached from the reference
/// through rungs whose deviation is not resolved on any base, with what it saves.
pub fn recommendation(acc: &Csv) -> Result<String, ReportError> {
    let mut out = String::from("## Recommendation\n\n");
    let mut lines = Vec::new();
    let mut keep = Vec::new();
    for (knob, g) in acc.group_by("knob")? {
        if g.strs("kind")?.first().map(String::as_str) != Some("numerics") {
            continue;
        }
        let (rung, cost, res, failed, isref, verdict, base) = (
            g.strs("rung")?,
            g.f64s("cost_factor")?,
            g.strs("resolved")?,
            g.f64s("failed_runs")?,
            g.strs("is_reference")?,
            g.strs("verdict")?,
            g.strs("base")?,
        );
        // Each rung once, with its largest cost factor over the bases; walked from the
        // reference towards the cheapest, a rung is safe while no base resolves a deviation
        // there and none of its runs failed: the walk stops at the first rung that is not
        // (a cheaper rung with more scatter is not vouched for by a resolved one before it).
        let refr = (0..rung.len())
            .find(|&i| isref[i] == "true")
            .map(|i| rung[i].clone())
            .unwrap_or_default();
        let mut ladder: Vec<(String, f64, bool, String)> = Vec::new();
        for r in &rung {
            if r == &refr || ladder.iter().any(|l| &l.0 == r) {
                continue;
            }
            let idx: Vec<usize> = (0..rung.len()).filter(|&i| &rung[i] == r).collect();
            let c = idx.iter().map(|&i| cost[i]).fold(0.0, f64::max);
            let why = idx
                .iter()
                .find(|&&i| res[i] == "true" || failed[i] > 0.0)
                .map(|&i| format!("{} on {}", verdict[i], base[i]));
            ladder.push((r.clone(), c, why.is_none(), why.unwrap_or_default()));
        }
        ladder.sort_by(|a, b| b.1.total_cmp(&a.1));
        let stop = ladder.iter().position(|l| !l.2);
        let safe = &ladder[..stop.unwrap_or(ladder.len())];
        let blocked = stop.map(|k| &ladder[k]);
        match (safe.last(), blocked) {
            (Some((r, c, _, _)), b) => {
                let after = b
                    .map(|(br, _, _, why)| format!(" (at `{br}`: {why})"))
                    .unwrap_or_default();
                lines.push((*c, format!("- **{knob}**: down to `{r}` no deviation is resolved; a run there costs {c:.2}× the reference rung{after}.")));
            }
            (None, Some((br, _, _, why))) => keep.push(format!(
                "- **{knob}**: keep `{refr}`; the next rung `{br}` resolves a deviation: {why}."
            )),
            (None, None) => {}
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
    if !keep.is_empty() {
        out.push_str("\nNot to turn:\n\n");
        for l in keep {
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
    fn the_recommendation_stops_at_the_first_resolved_rung() {
        // speed: 10 resolves a deviation, the cheaper 30 does not (more scatter): keep 3.
        // dt: 0.025 and 0.05 are unresolved on both bases, 0.1 failed: down to 0.05.
        let text = "knob,kind,rung,is_reference,base,resolved,failed_runs,cost_factor,verdict\n\
            speed,numerics,3,true,a,false,0,1.0,reference\n\
            speed,numerics,10,false,a,true,0,0.4,+13.7 % (2.9σ)\n\
            speed,numerics,30,false,a,false,0,0.1,not resolved (scatter ±9 %)\n\
            dt,numerics,0.0125,true,a,false,0,1.0,reference\n\
            dt,numerics,0.025,false,a,false,0,0.5,not resolved\n\
            dt,numerics,0.05,false,a,false,0,0.3,not resolved\n\
            dt,numerics,0.1,false,a,false,2,0.2,failed in 2 of 4 runs: time step\n\
            dt,numerics,0.0125,true,b,false,0,1.0,reference\n\
            dt,numerics,0.025,false,b,false,0,0.6,not resolved\n\
            dt,numerics,0.05,false,b,false,0,0.25,not resolved\n\
            dt,numerics,0.1,false,b,false,0,0.2,not resolved\n\
            glue,model,2,true,a,false,0,1.0,reference\n\
            glue,model,3,false,a,true,0,0.9,+30 % (3σ)\n";
        let r = recommendation(&Csv::parse(text, "t").unwrap()).unwrap();
        assert!(
            r.contains("**dt**: down to `0.05`")
                && r.contains("0.30×")
                && r.contains("at `0.1`: failed"),
            "{r}"
        );
        assert!(
            r.contains("**speed**: keep `3`; the next rung `10` resolves a deviation: +13.7 %"),
            "{r}"
        );
        assert!(!r.contains("glue"), "model knobs are not recommended: {r}");
    }

    #[test]
    fn the_pareto_front_keeps_points_cheaper_than_every_better_one() {
        let f = pareto(&[(1.0, 10.0), (2.0, 5.0), (3.0, 7.0), (4.0, 1.0), (0.5, 20.0)]);
        assert_eq!(f, vec![(0.5, 20.0), (1.0, 10.0), (2.0, 5.0), (4.0, 1.0)]);
    }
}
