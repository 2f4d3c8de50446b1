//! Running an accuracy study and reducing its runs to `accuracy.csv` (one row per knob, rung
//! and base), `cells.csv` (one row per measured run) and `seeds.csv` (the standard error of
//! the mean against the number of seeds), then the study's REPORT.md (`dustcal_report`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde_json::Value;

use super::{StudyFile, observable};
use crate::progress::{Mode, cpu_seconds, utc_now};
use crate::sweep::{SweepJob, SweepOptions};

/// Options of [`run`].
#[derive(Debug, Clone)]
pub struct StudyOptions {
    pub study: String,
    pub out: PathBuf,
    pub threads: Option<usize>,
    pub quiet: bool,
    pub checkpoint: crate::checkpoint::Policy,
    pub command: String,
}

/// How a study ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finish {
    Done { report: PathBuf },
    Interrupted(String),
}

/// A deviation is resolved when it exceeds this many combined standard errors.
pub const RESOLVED_SIGMA: f64 = 2.0;

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        f64::NAN
    };
    (m, s)
}

/// One rung of one knob on one base, reduced over its seeds.
#[derive(Debug, Clone)]
struct Rung {
    values: Vec<f64>,
    cpu: Vec<f64>,
    seed1: Option<f64>,
    perturbed: Option<f64>,
    observable: String,
}

/// Runs (or resumes) the study of `opts.study` into `opts.out`.
pub fn run(opts: &StudyOptions) -> anyhow::Result<Finish> {
    let f = StudyFile::find(&opts.study)?;
    let (cells, runs) = f.plan()?;
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| out.display().to_string())?;
    let _lock = dustcal_persist::RunLock::acquire(out)
        .map_err(|e| anyhow::anyhow!("--out {}: {e}", out.display()))?;
    let text = std::fs::read(&f.path)?;
    dustcal_persist::write_atomic(&out.join("study.toml"), &text)?;
    let (w0, c0) = (Instant::now(), cpu_seconds());
    let n_runs = runs.len();
    let job = SweepJob {
        file: None,
        runs: runs.into_values().collect(),
        out: out.join("runs"),
        label: format!("study {}", f.study.name),
    };
    let sopts = SweepOptions {
        threads: opts.threads.or(Some(f.study.threads)),
        quiet: opts.quiet,
        ..Default::default()
    };
    let r = crate::sweep::run_sweeps(&[job], &sopts, opts.checkpoint)?.remove(0);
    let wall = w0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - c0;
    if !r.interrupted.is_empty() {
        return Ok(Finish::Interrupted(format!(
            "interrupted: {}/{n_runs} runs finished, the runs in flight wrote checkpoints",
            r.skipped + r.ran
        )));
    }
    if !r.failed.is_empty() {
        anyhow::bail!(
            "{} run(s) failed: {}; see their error.txt, then rerun to retry them",
            r.failed.len(),
            r.failed
                .iter()
                .map(|(d, e)| format!("{} ({e})", d.display()))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    reduce(&f, &cells, out)?;
    // The manifest: what ran and what it cost (summed over invocations).
    let mpath = out.join("study.json");
    let prev: Value = std::fs::read(&mpath)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null);
    let sum = |k: &str, x: f64| prev.get(k).and_then(Value::as_f64).unwrap_or(0.0) + x;
    let manifest = serde_json::json!({
        "format_version": 1,
        "study": f.study.name,
        "description": f.study.description,
        "study_file": f.path.display().to_string(),
        "command": opts.command,
        "version": env!("CARGO_PKG_VERSION"),
        "build_fingerprint": crate::checkpoint::build_fingerprint(),
        "revision": crate::calibrate::revision(),
        "updated_utc": utc_now(),
        "runs": n_runs,
        "runs_ran_now": r.ran,
        "seeds": f.study.seeds,
        "perturbation": f.study.perturbation,
        "resolved_sigma": RESOLVED_SIGMA,
        "wall_s": sum("wall_s", wall),
        "cpu_s": sum("cpu_s", cpu),
    });
    dustcal_persist::write_atomic(&mpath, serde_json::to_string_pretty(&manifest)?.as_bytes())?;
    dustcal_report::accuracy::write(out)?;
    if Mode::auto(opts.quiet) != Mode::Hidden {
        eprintln!(
            "{} study {}: report {}",
            utc_now(),
            f.study.name,
            out.join("REPORT.md").display()
        );
    }
    Ok(Finish::Done {
        report: out.join("REPORT.md"),
    })
}

/// The plan of a study as text: per knob and base the cells and the distinct runs they
/// need, and how many of the study's runs are already finished in `opts.out`.
pub fn plan_text(opts: &StudyOptions) -> anyhow::Result<String> {
    let f = StudyFile::find(&opts.study)?;
    let (cells, runs) = f.plan()?;
    let done = runs
        .keys()
        .filter(|d| opts.out.join("runs").join(d).join("summary.json").exists())
        .count();
    let mut s = format!(
        "study {}: {} cells, {} distinct runs ({} finished in {})\n",
        f.study.name,
        cells.len(),
        runs.len(),
        done,
        opts.out.display()
    );
    for k in &f.knobs {
        for b in &k.bases {
            let mine: Vec<&super::Cell> = cells
                .iter()
                .filter(|c| c.knob == k.name && &c.base == b)
                .collect();
            let mut dirs: Vec<&PathBuf> = mine.iter().map(|c| &c.dir).collect();
            dirs.sort();
            dirs.dedup();
            s += &format!(
                "  {:<24} {:<12} {} rungs, {} cells, {} runs\n",
                k.name,
                b,
                k.rungs.len(),
                mine.len(),
                dirs.len()
            );
        }
    }
    Ok(s)
}

/// Reads every cell's summary and writes `cells.csv`, `accuracy.csv` and `seeds.csv`.
pub fn reduce(f: &StudyFile, cells: &[super::Cell], out: &Path) -> anyhow::Result<()> {
    let mut rungs: BTreeMap<(String, String, String), Rung> = BTreeMap::new();
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "knob",
        "rung",
        "is_reference",
        "base",
        "seed",
        "perturbed",
        "observable",
        "value_Pa",
        "cpu_s",
        "dir",
    ])?;
    for c in cells {
        let p = out.join("runs").join(&c.dir).join("summary.json");
        let s: Value = serde_json::from_slice(
            &std::fs::read(&p)
                .with_context(|| format!("{}: the run is not finished", p.display()))?,
        )?;
        let base = &f.bases[&c.base];
        let (obs, v) = observable(base, &s)
            .with_context(|| format!("{}: no T, S or Σ in the summary", p.display()))?;
        let cpu = s
            .get("wall_seconds")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN);
        w.write_record([
            c.knob.as_str(),
            &c.rung,
            &c.is_reference.to_string(),
            &c.base,
            &c.seed.to_string(),
            &c.perturbed.to_string(),
            &obs,
            &format!("{v:.6e}"),
            &format!("{cpu:.3}"),
            &c.dir.display().to_string(),
        ])?;
        let e = rungs
            .entry((c.knob.clone(), c.base.clone(), c.rung.clone()))
            .or_insert_with(|| Rung {
                values: Vec::new(),
                cpu: Vec::new(),
                seed1: None,
                perturbed: None,
                observable: obs.clone(),
            });
        if c.perturbed {
            e.perturbed = Some(v);
        } else {
            e.values.push(v);
            e.cpu.push(cpu);
            if c.seed == f.study.seeds[0] {
                e.seed1 = Some(v);
            }
        }
    }
    dustcal_persist::write_atomic(
        &out.join("cells.csv"),
        &w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?;

    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "knob",
        "kind",
        "label",
        "rung",
        "is_reference",
        "base",
        "observable",
        "seeds",
        "mean_Pa",
        "std_Pa",
        "sem_Pa",
        "seed_scatter_rel",
        "trajectory_scatter_rel",
        "cpu_s_per_run",
        "cost_factor",
        "deviation_rel",
        "deviation_sigma",
        "resolved",
        "verdict",
    ])?;
    for k in &f.knobs {
        for b in &k.bases {
            let key = |r: &str| (k.name.clone(), b.clone(), r.to_string());
            let refr = &rungs[&key(&k.label_of(&k.reference))];
            let (rm, rs) = mean_std(&refr.values);
            let rsem = rs / (refr.values.len() as f64).sqrt();
            let (rcpu, _) = mean_std(&refr.cpu);
            for rung in &k.rungs {
                let label = k.label_of(rung);
                let r = &rungs[&key(&label)];
                let (m, sd) = mean_std(&r.values);
                let sem = sd / (r.values.len() as f64).sqrt();
                let (cpu, _) = mean_std(&r.cpu);
                let traj = match (r.seed1, r.perturbed) {
                    (Some(a), Some(p)) => (p - a).abs() / rm.abs(),
                    _ => f64::NAN,
                };
                let is_ref = rung == &k.reference;
                let dev = m / rm - 1.0;
                let comb = (sem * sem + rsem * rsem).sqrt();
                let sigma = (m - rm).abs() / comb;
                let resolved = !is_ref && sigma > RESOLVED_SIGMA;
                let verdict = if is_ref {
                    "reference".to_string()
                } else if resolved {
                    format!("{:+.1} % ({sigma:.1}σ)", 100.0 * dev)
                } else {
                    format!("not resolved (scatter ±{:.1} %)", 100.0 * comb / rm.abs())
                };
                w.write_record([
                    k.name.as_str(),
                    &k.kind,
                    &k.label,
                    &label,
                    &is_ref.to_string(),
                    b,
                    &r.observable,
                    &r.values.len().to_string(),
                    &format!("{m:.6e}"),
                    &format!("{sd:.6e}"),
                    &format!("{sem:.6e}"),
                    &format!("{:.6}", sd / m.abs()),
                    &format!("{traj:.6}"),
                    &format!("{cpu:.3}"),
                    &format!("{:.4}", cpu / rcpu),
                    &format!("{dev:.6}"),
                    &format!("{sigma:.3}"),
                    &resolved.to_string(),
                    &verdict,
                ])?;
            }
        }
    }
    dustcal_persist::write_atomic(
        &out.join("accuracy.csv"),
        &w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?;

    // The seed-count curve: at each base's reference rung of the first knob on it, the
    // standard error of the mean of the first n seeds and the deviation of that mean from
    // the mean of all seeds.
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "base",
        "knob",
        "rung",
        "seeds",
        "mean_Pa",
        "sem_Pa",
        "sem_rel",
        "deviation_from_all_rel",
    ])?;
    for b in f.bases.keys() {
        let Some(k) = f.knobs.iter().find(|k| k.bases.contains(b)) else {
            continue;
        };
        let r = &rungs[&(k.name.clone(), b.clone(), k.label_of(&k.reference))];
        let (all, _) = mean_std(&r.values);
        for n in 1..=r.values.len() {
            let (m, sd) = mean_std(&r.values[..n]);
            let sem = sd / (n as f64).sqrt();
            w.write_record([
                b.as_str(),
                &k.name,
                &k.label_of(&k.reference),
                &n.to_string(),
                &format!("{m:.6e}"),
                &format!("{sem:.6e}"),
                &format!("{:.6}", sem / all.abs()),
                &format!("{:.6}", m / all - 1.0),
            ])?;
        }
    }
    dustcal_persist::write_atomic(
        &out.join("seeds.csv"),
        &w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?;
    Ok(())
}
