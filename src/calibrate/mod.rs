//! `dustcal calibrate`: the whole path from nothing to a calibrated material table, the
//! paper's figures and the shear-model comparison, in stages that each read the previous
//! stage's files in the output directory:
//!
//! 1. `phi-nc`: the φ–n_c map of the generators ([P] Fig. 1);
//! 2. `sweeps`: the tensile, shear and compression sweeps that the fits read (each run builds
//!    its sample, then pulls, shears or compresses it) → T(φ), S(φ), Σ(φ) tables;
//! 3. `fits`: power laws per cake type and combined, the Güttler-type law for Σ, with
//!    uncertainties (`dustcal_calibration::fit`);
//! 4. `table`: the material table for SPH, tabulated from the fits over the measured φ range;
//! 5. `sph`: the SPH scenes under the shear models A–D, driven by this run's table and by
//!    the published laws;
//! 6. `pictures`: a tensile and a shear run that write their first and last trajectory
//!    frames, drawn by the report as pictures of the grains (`[pictures]`);
//! 7. `figure-sweeps`: the sweeps that only the figures read (interaction, energy, sample size,
//!    cake types, grain radius), after the SPH comparison so the table does not wait for them;
//! 8. `report`: `REPORT.md` with figures (`dustcal_report`).
//!
//! Resumable stage by stage and run by run: a finished run (its `summary.json`) is never
//! rerun, an interrupted one continues from its checkpoint; fits, table and report are
//! recomputed from the files (they take seconds). `calibrate.json` records what ran, with
//! which profile and revision, and the wall and CPU time of every stage.

pub mod fits;
pub mod pictures;
pub mod profile;
pub mod sph;
pub mod warnings;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use dustcal_report::manifest::{Manifest, SweepRecord};

use crate::progress::{Mode, Progress, cpu_seconds, short_duration, utc_now};
use crate::sweep::{RunSpec, SweepFile, SweepJob, SweepOptions, SweepReport};
pub use profile::Profile;

/// Options of [`calibrate`].
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// Profile name (a file in `profiles/`) or path.
    pub profile: String,
    pub out: PathBuf,
    /// Runs side by side (default: the profile's `threads`; 0 = one per core).
    pub threads: Option<usize>,
    pub quiet: bool,
    pub checkpoint: crate::checkpoint::Policy,
    /// The command line, recorded in the manifest and the report.
    pub command: String,
}

/// How a calibration ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Finish {
    /// Every stage done; the report is written.
    Done { report: PathBuf, warnings: usize },
    /// Stopped by Ctrl-C / SIGTERM with its runs checkpointed: rerun the command to resume.
    Interrupted(String),
}

/// A stage of the plan, with its expected cost (for the ETA).
struct Stage {
    name: String,
    expected_s: Option<f64>,
}

/// The revision of the working tree (`git describe --always --dirty`), or "unknown".
pub fn revision() -> String {
    std::process::Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=10"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// The sweeps of a profile, read and validated before anything runs.
fn load_sweeps(p: &Profile) -> anyhow::Result<Vec<(String, SweepFile)>> {
    let mut out = Vec::new();
    for (name, s) in &p.sweeps {
        let f = SweepFile::read(&s.file)
            .and_then(|f| f.with_profile(s.profile.as_deref()))
            .with_context(|| format!("profile {}: sweep {name}", p.profile.name))?;
        out.push((name.clone(), f));
    }
    Ok(out)
}

fn sweep_record(_name: &str, stage: &profile::SweepStage, f: &SweepFile) -> SweepRecord {
    let runs = f.runs().unwrap_or_default();
    let mut seeds: Vec<u64> = runs.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let prof = f.sweep.profile.clone().unwrap_or_default();
    let sizes = f
        .profiles
        .get(&prof)
        .map(|p| p.description.clone())
        .filter(|d| !d.is_empty())
        .unwrap_or_else(|| f.sweep.description.clone());
    SweepRecord {
        file: stage.file.display().to_string(),
        profile: prof,
        kind: f.kind().to_string(),
        seeds,
        sizes: format!(
            "{sizes}; {} run{}",
            runs.len(),
            if runs.len() == 1 { "" } else { "s" }
        ),
    }
}

/// Runs (or resumes) the calibration of `opts.profile` into `opts.out`.
pub fn calibrate(opts: &CalibrateOptions) -> anyhow::Result<Finish> {
    let prof = Profile::find(&opts.profile)?;
    let sweeps = load_sweeps(&prof)?;
    let sph_plan = match &prof.sph {
        Some(s) => {
            Some(sph::Plan::load(s).with_context(|| format!("profile {}", prof.profile.name))?)
        }
        None => None,
    };
    let picture_runs = match &prof.pictures {
        Some(p) => pictures::load(p).with_context(|| format!("profile {}", prof.profile.name))?,
        None => Vec::new(),
    };
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = dustcal_persist::RunLock::acquire(out)
        .map_err(|e| anyhow::anyhow!("--out {}: {e}", out.display()))?;
    let mut man = match Manifest::read(out) {
        Ok(m) if m.profile != prof.profile.name => bail!(
            "{} holds a calibration with profile {}: give another --out for profile {}",
            out.display(),
            m.profile,
            prof.profile.name
        ),
        Ok(m) => m,
        Err(_) if out.join(dustcal_report::manifest::FILE_NAME).exists() => bail!(
            "{}: {} is not a calibration manifest; give an empty --out",
            out.display(),
            dustcal_report::manifest::FILE_NAME
        ),
        Err(_) => Manifest {
            format_version: dustcal_report::manifest::FORMAT_VERSION,
            started_utc: utc_now(),
            ..Default::default()
        },
    };
    man.profile = prof.profile.name.clone();
    man.profile_description = prof.profile.description.clone();
    man.profile_file = prof.path.display().to_string();
    man.command = opts.command.clone();
    man.version = env!("CARGO_PKG_VERSION").into();
    man.build_fingerprint = crate::checkpoint::build_fingerprint().into();
    man.revision = revision();
    let threads = match opts.threads.unwrap_or(prof.profile.threads) {
        0 => rayon::current_num_threads(),
        n => n,
    };
    man.threads = threads;
    man.sweeps = sweeps
        .iter()
        .map(|(n, f)| (n.clone(), sweep_record(n, &prof.sweeps[n], f)))
        .collect();
    // The profile as it ran, beside its results.
    let ptext = std::fs::read(&prof.path).with_context(|| prof.path.display().to_string())?;
    dustcal_persist::write_atomic(&out.join("profile.toml"), &ptext)
        .with_context(|| out.join("profile.toml").display().to_string())?;

    let mut plan: Vec<Stage> = Vec::new();
    if let Some(p) = &prof.phi_nc {
        plan.push(Stage {
            name: "phi-nc".into(),
            expected_s: p.expected_minutes.map(|m| m * 60.0),
        });
    }
    // The sweeps that feed a fit run before the fits; the sweeps that only feed figures run
    // after the SPH comparison, so that the material table and the model comparison do not
    // wait for them. Within a stage one queue: the runs of its sweeps share the workers.
    let sweep_minutes = |stage: SweepSet| -> f64 {
        prof.sweeps
            .iter()
            .filter(|(n, _)| SweepSet::of(&prof, n) == stage)
            .map(|(_, s)| s.expected_minutes.unwrap_or(0.0) * 60.0)
            .sum()
    };
    let has = |stage: SweepSet| sweeps.iter().any(|(n, _)| SweepSet::of(&prof, n) == stage);
    if has(SweepSet::Fits) {
        plan.push(Stage {
            name: SweepSet::Fits.stage().into(),
            expected_s: Some(sweep_minutes(SweepSet::Fits)),
        });
    }
    plan.push(Stage {
        name: "fits".into(),
        expected_s: Some(5.0),
    });
    plan.push(Stage {
        name: "table".into(),
        expected_s: Some(1.0),
    });
    if let Some(s) = &prof.sph {
        for sc in &s.scenes {
            plan.push(Stage {
                name: format!("sph:{}", sc.name),
                expected_s: sc.expected_minutes.map(|m| m * 60.0),
            });
        }
    }
    if !picture_runs.is_empty() {
        plan.push(Stage {
            name: "pictures".into(),
            expected_s: prof
                .pictures
                .as_ref()
                .and_then(|p| p.expected_minutes)
                .map(|m| m * 60.0),
        });
    }
    if has(SweepSet::Figures) {
        plan.push(Stage {
            name: SweepSet::Figures.stage().into(),
            expected_s: Some(sweep_minutes(SweepSet::Figures)),
        });
    }
    plan.push(Stage {
        name: "report".into(),
        expected_s: Some(15.0),
    });
    // Stages are listed in plan order (a stage of an earlier plan that is gone is dropped).
    man.stages.retain(|s| plan.iter().any(|p| p.name == s.name));
    for st in &plan {
        man.stage_mut(&st.name);
    }
    man.stages
        .sort_by_key(|s| plan.iter().position(|p| p.name == s.name));
    man.fits = Vec::new();
    man.updated_utc = utc_now();
    man.write(out)?;

    let mode = Mode::auto(opts.quiet);
    let n_stages = plan.len();
    // The share of a sweep stage's runs not finished in `out` (a finished run is skipped,
    // so only these cost time).
    let left_share = |set: SweepSet| -> f64 {
        let (mut all, mut done) = (0usize, 0usize);
        for (n, f) in sweeps.iter().filter(|(n, _)| SweepSet::of(&prof, n) == set) {
            let Ok(runs) = f.runs() else { continue };
            let dir = out.join("sweeps").join(n);
            all += runs.len();
            done += runs
                .iter()
                .filter(|r| crate::sweep::run_is_done(&dir.join(&r.dir), &r.scene))
                .count();
        }
        if all == 0 {
            0.0
        } else {
            (all - done) as f64 / all as f64
        }
    };
    // Seconds of the stages after stage `i`, for the overall ETA: a finished stage costs
    // nothing, a sweep stage its expected time times the share of its runs still to do.
    let after = |i: usize, man: &Manifest| -> f64 {
        plan[i + 1..]
            .iter()
            .map(|s| {
                let expected = s.expected_s.unwrap_or(0.0);
                match SweepSet::from_stage(&s.name) {
                    Some(set) => expected * left_share(set),
                    None if man.stage(&s.name).is_some_and(|r| r.status == "done") => 0.0,
                    None => expected,
                }
            })
            .sum()
    };
    let t_all = Instant::now();
    if mode == Mode::Lines || mode == Mode::Bar {
        eprintln!(
            "{} calibrate: profile {} ({}), {} stages, {threads} runs side by side, into {}",
            utc_now(),
            prof.profile.name,
            prof.profile.description,
            n_stages,
            out.display()
        );
    }
    for (i, st) in plan.iter().enumerate() {
        let label = format!("[{}/{}] {}", i + 1, n_stages, st.name);
        let (w0, c0) = (Instant::now(), cpu_seconds());
        let after_s = after(i, &man);
        let res = run_stage(
            &st.name,
            &prof,
            &sweeps,
            &picture_runs,
            sph_plan.as_ref(),
            opts,
            threads,
            &mut man,
            Stagectx {
                label: &label,
                mode,
                prior_s: st.expected_s,
                after_s,
            },
        );
        let rec = man.stage_mut(&st.name);
        rec.wall_s += w0.elapsed().as_secs_f64();
        rec.cpu_s += cpu_seconds() - c0;
        let outcome = match res {
            Ok(o) => o,
            Err(e) => {
                rec.status = "failed".into();
                rec.note = format!("{e:#}");
                man.updated_utc = utc_now();
                man.write(out)?;
                return Err(e.context(format!("stage {}", st.name)));
            }
        };
        match outcome {
            StageOutcome::Done { units, note } => {
                rec.status = "done".into();
                rec.units = units;
                rec.units_done = units;
                rec.note = note;
            }
            StageOutcome::Interrupted { units, done } => {
                rec.status = "interrupted".into();
                rec.units = units;
                rec.units_done = done;
                man.updated_utc = utc_now();
                man.write(out)?;
                return Ok(Finish::Interrupted(format!(
                    "interrupted in stage {} ({done}/{units} runs finished; grain runs in flight wrote checkpoints)",
                    st.name
                )));
            }
        }
        man.updated_utc = utc_now();
        man.write(out)?;
    }
    let warnings = warnings::read(out).len();
    if mode != Mode::Hidden {
        eprintln!(
            "{} calibrate: done in {} (this invocation); report {}",
            utc_now(),
            short_duration(t_all.elapsed().as_secs_f64()),
            out.join("REPORT.md").display()
        );
    }
    Ok(Finish::Done {
        report: out.join("REPORT.md"),
        warnings,
    })
}

/// Which sweep stage a sweep belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SweepSet {
    /// Named by a fit: runs before the fits.
    Fits,
    /// Only drawn in the report's figures: runs after the SPH comparison.
    Figures,
}

impl SweepSet {
    fn of(prof: &Profile, sweep: &str) -> Self {
        if prof
            .fits
            .iter()
            .any(|f| f.sweeps.iter().any(|s| s == sweep))
        {
            SweepSet::Fits
        } else {
            SweepSet::Figures
        }
    }

    fn stage(self) -> &'static str {
        match self {
            SweepSet::Fits => "sweeps",
            SweepSet::Figures => "figure-sweeps",
        }
    }

    fn from_stage(name: &str) -> Option<Self> {
        [SweepSet::Fits, SweepSet::Figures]
            .into_iter()
            .find(|s| s.stage() == name)
    }
}

struct Stagectx<'a> {
    label: &'a str,
    mode: Mode,
    prior_s: Option<f64>,
    after_s: f64,
}

enum StageOutcome {
    Done { units: usize, note: String },
    Interrupted { units: usize, done: usize },
}

#[allow(clippy::too_many_arguments)]
fn run_stage(
    name: &str,
    prof: &Profile,
    sweeps: &[(String, SweepFile)],
    picture_runs: &[RunSpec],
    sph_plan: Option<&sph::Plan>,
    opts: &CalibrateOptions,
    threads: usize,
    man: &mut Manifest,
    cx: Stagectx<'_>,
) -> anyhow::Result<StageOutcome> {
    let out = &opts.out;
    if name == "phi-nc" {
        let p = prof.phi_nc.as_ref().expect("planned from the profile");
        let dir = out.join("phi-nc");
        if dir.join("summary.json").exists() {
            return Ok(StageOutcome::Done {
                units: 1,
                note: "already done".into(),
            });
        }
        let pr = Progress::new(cx.label, 1, 0, cx.mode);
        pr.set_prior(cx.prior_s);
        pr.set_after(Some(cx.after_s));
        pr.line("building the φ–n_c map");
        crate::progress::with_heartbeat(&pr, Duration::from_secs(60), || {
            crate::sweep::phi_nc::run_phi_nc_with(&p.file, &p.set, &dir, true)
        })?;
        pr.inc("φ–n_c map written");
        pr.finish("");
        return Ok(StageOutcome::Done {
            units: 1,
            note: String::new(),
        });
    }
    if let Some(set) = SweepSet::from_stage(name) {
        let sweeps: Vec<&(String, SweepFile)> = sweeps
            .iter()
            .filter(|(n, _)| SweepSet::of(prof, n) == set)
            .collect();
        let jobs = sweeps
            .iter()
            .map(|(n, f)| {
                let mut j = SweepJob::of(f, out.join("sweeps").join(n))?;
                j.label = n.clone();
                Ok(j)
            })
            .collect::<Result<Vec<_>, crate::error::InputError>>()?;
        let (outcome, _) = run_queue(&jobs, opts, threads, &cx)?;
        if matches!(outcome, StageOutcome::Done { .. }) {
            for (n, f) in sweeps {
                warnings::update(out, n, f)?;
            }
        }
        return Ok(outcome);
    }
    if name == "pictures" {
        // The grain runs of the pictures, through the queue of the sweeps (skip and resume
        // as there); the report draws their trajectories.
        let jobs = [SweepJob {
            file: None,
            runs: picture_runs.to_vec(),
            out: out.join(pictures::DIR),
            label: pictures::DIR.into(),
        }];
        return Ok(run_queue(&jobs, opts, threads, &cx)?.0);
    }
    if name == "fits" {
        let recs = fits::run(prof, out)?;
        let ok = recs.iter().filter(|f| f.status == "ok").count();
        let n = recs.len();
        man.fits = recs;
        if cx.mode == Mode::Lines || cx.mode == Mode::Bar {
            eprintln!("{} {}: {ok}/{n} fits", utc_now(), cx.label);
        }
        return Ok(StageOutcome::Done {
            units: n,
            note: format!("{ok} of {n} fits succeeded"),
        });
    }
    if name == "table" {
        let note = match &prof.table {
            Some(t) => fits::write_table(prof, t, out)?,
            None => "the profile has no [table]".into(),
        };
        return Ok(StageOutcome::Done { units: 1, note });
    }
    if let Some(scene) = name.strip_prefix("sph:") {
        let plan = sph_plan.expect("planned from the profile");
        let pr = Progress::new(cx.label, plan.runs_of(scene) as u64, 0, cx.mode);
        pr.set_prior(cx.prior_s);
        pr.set_after(Some(cx.after_s));
        let (units, rec) = match plan.run_scene(scene, out, &pr)? {
            sph::SceneRuns::Done { units, record } => (units, *record),
            sph::SceneRuns::Interrupted { done } => {
                pr.finish("interrupted");
                return Ok(StageOutcome::Interrupted {
                    units: plan.runs_of(scene),
                    done,
                });
            }
        };
        pr.finish("");
        man.sph.retain(|r| r.name != scene);
        man.sph.push(rec);
        sph::write_comparison(out, &man.sph)?;
        return Ok(StageOutcome::Done {
            units,
            note: String::new(),
        });
    }
    if name == "report" {
        man.updated_utc = utc_now();
        // The report reads the manifest; write it with this stage still pending.
        man.write(out)?;
        let r = dustcal_report::write_report(out)?;
        if cx.mode != Mode::Hidden {
            eprintln!(
                "{} {}: {} figures drawn, {} kept from the earlier report, {} left out",
                utc_now(),
                cx.label,
                r.drawn,
                r.kept,
                r.skipped
            );
        }
        return Ok(StageOutcome::Done {
            units: r.drawn + r.kept,
            note: format!(
                "{} figures, {} kept from the earlier report, {} left out",
                r.drawn, r.kept, r.skipped
            ),
        });
    }
    unreachable!("stage {name} is not planned")
}

/// Runs (or resumes) a queue of grain runs (the sweeps of a stage, the pictures) with the
/// stage's progress lines: the stage is interrupted when a run was, fails naming every
/// failed run, and is done otherwise.
fn run_queue(
    jobs: &[SweepJob<'_>],
    opts: &CalibrateOptions,
    threads: usize,
    cx: &Stagectx<'_>,
) -> anyhow::Result<(StageOutcome, Vec<SweepReport>)> {
    let sopts = SweepOptions {
        threads: Some(threads),
        quiet: opts.quiet,
        max_new_runs: None,
        label: Some(cx.label.to_string()),
        prior_s: cx.prior_s,
        after_s: Some(cx.after_s),
    };
    let reports = crate::sweep::run_sweeps(jobs, &sopts, opts.checkpoint)?;
    let units: usize = reports.iter().map(|r| r.total).sum();
    let done: usize = reports.iter().map(|r| r.skipped + r.ran).sum();
    if reports.iter().any(|r| !r.interrupted.is_empty()) {
        return Ok((StageOutcome::Interrupted { units, done }, reports));
    }
    let failed: Vec<String> = jobs
        .iter()
        .zip(&reports)
        .flat_map(|(j, r)| {
            r.failed
                .iter()
                .map(move |(d, e)| format!("{}/{} ({e})", j.label, d.display()))
        })
        .collect();
    if !failed.is_empty() {
        bail!(
            "{} run(s) failed: {}; see their error.txt, then rerun to retry them",
            failed.len(),
            failed.join("; ")
        );
    }
    let ran: usize = reports.iter().map(|r| r.ran).sum();
    Ok((
        StageOutcome::Done {
            units,
            note: format!("{} already done, {ran} ran", units - ran),
        },
        reports,
    ))
}

/// Where a calibration of `profile` lands by default.
pub fn default_out(profile: &str) -> PathBuf {
    let stem = Path::new(profile)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| profile.to_string());
    Path::new("out").join(stem)
}
