//! Running an accuracy study and reducing its runs to `accuracy.csv` (one row per knob, rung
//! and base), `cells.csv` (one row per measured run), `seeds.csv` (the standard error of
//! the mean against the number of seeds at a reference rung) and `scatter.csv` (the seed
//! scatter of one run pooled over every rung of a base), then the study's REPORT.md
//! (`dustcal_report`).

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
    /// The solver's messages of the runs that failed (SPH runs stopped as unstable).
    failed: Vec<String>,
}

impl Rung {
    fn new(observable: &str) -> Self {
        Self {
            values: Vec::new(),
            cpu: Vec::new(),
            seed1: None,
            perturbed: None,
            observable: observable.to_string(),
            failed: Vec::new(),
        }
    }
}

/// The unit of an observable, from the suffix of its summary key.
pub fn unit_of(observable: &str) -> &'static str {
    if observable.ends_with("_Pa") {
        "Pa"
    } else if observable.ends_with("_N_per_m") {
        "N/m"
    } else if observable.ends_with("_N") {
        "N"
    } else {
        "1"
    }
}

/// Runs (or resumes) the study of `opts.study` into `opts.out`.
pub fn run(opts: &StudyOptions) -> anyhow::Result<Finish> {
    let f = StudyFile::find(&opts.study)?;
    let plan = f.plan()?;
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| out.display().to_string())?;
    let _lock = dustcal_persist::RunLock::acquire(out)
        .map_err(|e| anyhow::anyhow!("--out {}: {e}", out.display()))?;
    let text = std::fs::read(&f.path)?;
    dustcal_persist::write_atomic(&out.join("study.toml"), &text)?;
    let (w0, c0) = (Instant::now(), cpu_seconds());
    let n_runs = plan.len();
    let threads = opts.threads.unwrap_or(f.study.threads);
    let label = format!("study {}", f.study.name);
    let job = SweepJob {
        file: None,
        runs: plan.runs.values().cloned().collect(),
        out: out.join("runs"),
        label: label.clone(),
    };
    let sopts = SweepOptions {
        threads: Some(threads),
        quiet: opts.quiet,
        ..Default::default()
    };
    let r = crate::sweep::run_sweeps(&[job], &sopts, opts.checkpoint)?.remove(0);
    if !r.interrupted.is_empty() {
        return Ok(Finish::Interrupted(format!(
            "interrupted: {}/{} grain runs finished, the runs in flight wrote checkpoints",
            r.skipped + r.ran,
            plan.runs.len()
        )));
    }
    let (sph_ran, sph_left) = super::sph::run_all(
        &plan.sph_runs,
        &out.join("runs"),
        threads,
        Mode::auto(opts.quiet),
        &label,
    )?;
    let wall = w0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - c0;
    if sph_left > 0 {
        return Ok(Finish::Interrupted(format!(
            "interrupted: {sph_left} of {} SPH runs left (they rerun whole)",
            plan.sph_runs.len()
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
    reduce(&f, &plan.cells, out)?;
    // The manifest: what ran and what it cost (summed over invocations).
    let mpath = out.join("study.json");
    let prev: Value = std::fs::read(&mpath)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null);
    let sum = |k: &str, x: f64| prev.get(k).and_then(Value::as_f64).unwrap_or(0.0) + x;
    // What the study's runs cost, whichever invocation ran them: the wall time of every
    // distinct run (each on one thread, so its CPU time).
    let runs_cpu_s: f64 = plan
        .dirs()
        .filter_map(|d| std::fs::read(out.join("runs").join(d).join("summary.json")).ok())
        .filter_map(|b| serde_json::from_slice::<Value>(&b).ok())
        .filter_map(|v| v.get("wall_seconds").and_then(Value::as_f64))
        .sum();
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
        "runs_ran_now": r.ran + sph_ran,
        "seeds": f.study.seeds,
        "perturbation": f.study.perturbation,
        "resolved_sigma": RESOLVED_SIGMA,
        "wall_s": sum("wall_s", wall),
        "cpu_s": sum("cpu_s", cpu),
        "runs_cpu_s": runs_cpu_s,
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
    let plan = f.plan()?;
    let cells = &plan.cells;
    let done = plan
        .dirs()
        .filter(|d| super::sph::finished(&opts.out.join("runs").join(d)))
        .count();
    let mut s = format!(
        "study {}: {} cells, {} distinct runs ({} finished in {})\n",
        f.study.name,
        cells.len(),
        plan.len(),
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
        "unit",
        "value",
        "cpu_s",
        "failed",
        "dir",
    ])?;
    for c in cells {
        let run_dir = out.join("runs").join(&c.dir);
        let base = &f.bases[&c.base];
        // An SPH run the solver stopped as unstable: a result of its rung (no value).
        let failed = super::sph::failure(&run_dir);
        let (obs, v, cpu) = if let Some(why) = &failed {
            let obs = base.observable.clone().unwrap_or_default();
            let e = rungs
                .entry((c.knob.clone(), c.base.clone(), c.rung.clone()))
                .or_insert_with(|| Rung::new(&obs));
            e.failed.push(why.clone());
            (obs, f64::NAN, f64::NAN)
        } else {
            let p = run_dir.join("summary.json");
            let s: Value = serde_json::from_slice(
                &std::fs::read(&p)
                    .with_context(|| format!("{}: the run is not finished", p.display()))?,
            )?;
            let (obs, v) = observable(base, &s).with_context(|| {
                format!(
                    "{}: no {} in the summary",
                    p.display(),
                    base.observable.as_deref().unwrap_or("T, S or Σ")
                )
            })?;
            let cpu = s
                .get("wall_seconds")
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN);
            (obs, v, cpu)
        };
        w.write_record([
            c.knob.as_str(),
            &c.rung,
            &c.is_reference.to_string(),
            &c.base,
            &c.seed.to_string(),
            &c.perturbed.to_string(),
            &obs,
            unit_of(&obs),
            &format!("{v:.6e}"),
            &format!("{cpu:.3}"),
            failed.as_deref().unwrap_or(""),
            &c.dir.display().to_string(),
        ])?;
        if failed.is_some() {
            continue;
        }
        let e = rungs
            .entry((c.knob.clone(), c.base.clone(), c.rung.clone()))
            .or_insert_with(|| Rung::new(&obs));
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
        "unit",
        "seeds",
        "failed_runs",
        "mean",
        "std",
        "sem",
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
                let resolved =
                    !is_ref && r.failed.is_empty() && rm.is_finite() && sigma > RESOLVED_SIGMA;
                let verdict = if !r.failed.is_empty() {
                    let n = r.failed.len() + r.values.len() + usize::from(r.perturbed.is_some());
                    format!(
                        "failed in {} of {n} runs: {}",
                        r.failed.len(),
                        r.failed[0].split(':').next().unwrap_or("unstable")
                    )
                } else if is_ref {
                    "reference".to_string()
                } else if !rm.is_finite() {
                    "not resolved (the reference rung failed)".to_string()
                } else if resolved {
                    // A deterministic observable (an SPH plateau at the yield stress) can
                    // resolve a deviation far below 0.1 %: give its digits.
                    if dev.abs() < 1e-3 {
                        format!("{:+.1e} % ({sigma:.1}σ)", 100.0 * dev)
                    } else {
                        format!("{:+.1} % ({sigma:.1}σ)", 100.0 * dev)
                    }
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
                    unit_of(&r.observable),
                    &r.values.len().to_string(),
                    &r.failed.len().to_string(),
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
        "observable",
        "unit",
        "seeds",
        "mean",
        "sem",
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
                &r.observable,
                unit_of(&r.observable),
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

    // The seed scatter pooled over every rung of a base (each rung's seeds are independent
    // samples of its own mean): s² = Σ (n_i − 1) (s_i/m_i)² / Σ (n_i − 1), the relative
    // scatter of one run, and the standard error of a mean of n seeds, s/√n.
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "base",
        "observable",
        "rungs",
        "degrees_of_freedom",
        "pooled_seed_scatter_rel",
        "sem_rel_1_seed",
        "sem_rel_2_seeds",
        "sem_rel_4_seeds",
        "sem_rel_6_seeds",
        "seeds_for_5pct",
    ])?;
    for b in f.bases.keys() {
        let (mut ss, mut dof, mut n_rungs, mut obs) = (0.0, 0.0, 0usize, String::new());
        // Rungs of several knobs share runs (the base scene is the reference of most): each
        // set of runs counts once.
        let mut seen = std::collections::BTreeSet::new();
        for ((_, rb, _), r) in &rungs {
            if rb != b || r.values.len() < 2 || !r.failed.is_empty() {
                continue;
            }
            if !seen.insert(r.values.iter().map(|v| v.to_bits()).collect::<Vec<u64>>()) {
                continue;
            }
            let (m, sd) = mean_std(&r.values);
            let k = (r.values.len() - 1) as f64;
            ss += k * (sd / m).powi(2);
            dof += k;
            n_rungs += 1;
            obs.clone_from(&r.observable);
        }
        if dof == 0.0 {
            continue;
        }
        let s = (ss / dof).sqrt();
        w.write_record([
            b.as_str(),
            &obs,
            &n_rungs.to_string(),
            &format!("{dof}"),
            &format!("{s:.6}"),
            &format!("{s:.6}"),
            &format!("{:.6}", s / 2f64.sqrt()),
            &format!("{:.6}", s / 2.0),
            &format!("{:.6}", s / 6f64.sqrt()),
            &format!("{}", ((s / 0.05).powi(2)).ceil().max(1.0)),
        ])?;
    }
    dustcal_persist::write_atomic(
        &out.join("scatter.csv"),
        &w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?;
    Ok(())
}
