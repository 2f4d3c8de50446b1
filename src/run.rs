//! Runs a scene: builds or loads the sample, sets up the simulation with the scene's
//! effects and runs its experiment, writing `series.csv` and `summary.json`. Every
//! experiment is a resumable driver stepped by one loop that writes checkpoints and stops
//! cleanly on Ctrl-C (`docs/checkpoints.md`).

use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, Checkpointer, Policy};
use crate::engine::phase_clock::Phase;
use crate::engine::{Simulation, time_step};
use crate::error::{InputError, RunError};
use crate::experiment::{Cx, Driver, Outcome, base_summary};
use crate::generate::GeneratorSpec;
use crate::generate::compaction::{CompactionSpec, Compactor, as_input};
use crate::io::trajectory::Trajectory;
use crate::material::{J_PER_ERG, Material};
use crate::output::Summary;
use crate::sample::{Provenance, Sample};
use crate::scene::{Experiment, Scene};

type V3 = Vector3<f64>;

/// A progress bar on stderr (hidden when stderr is not a terminal or `quiet`).
pub fn progress_bar(len: u64, what: &str, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} steps, {elapsed} elapsed, ETA {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Builds the scene's sample (or the experiment's own, for probes).
pub fn build_sample(scene: &Scene, material: &Material, quiet: bool) -> Result<Sample, InputError> {
    match (&scene.experiment, &scene.sample) {
        (Experiment::PairPulloff { .. }, _) => {
            let mut s = Sample::at_rest(
                material.params.clone(),
                vec![
                    V3::zeros(),
                    V3::new(material.equilibrium_distance(), 0.0, 0.0),
                ],
                Provenance {
                    generator: "pair".into(),
                    seed: scene.scene.seed,
                    ..Default::default()
                },
            );
            s.detect_contacts(material.radius);
            Ok(s)
        }
        (_, Some(spec)) => {
            let s = with_spinner(quiet, |pb| spec.build(material, scene.scene.seed, pb));
            // Grains close in space close in memory: better cache use, same physics.
            s.map(|s| s.sorted_spatially(material.radius))
        }
        (_, None) => Err(InputError::invalid(
            "sample",
            "this experiment needs a [sample] table",
        )),
    }
}

/// Progress of a run as plain timestamped lines, once a minute, when stderr is not a
/// terminal (a batch log; on a terminal the bar shows it).
struct StepLines {
    name: String,
    on: bool,
    start: std::time::Instant,
    last: std::time::Instant,
}

impl StepLines {
    fn new(name: &str, quiet: bool) -> Self {
        let now = std::time::Instant::now();
        Self {
            name: name.to_string(),
            on: crate::progress::Mode::auto(quiet) == crate::progress::Mode::Lines,
            start: now,
            last: now,
        }
    }

    fn tick(&mut self, step: u64, estimate: u64) {
        if !self.on || self.last.elapsed().as_secs() < 60 {
            return;
        }
        self.last = std::time::Instant::now();
        let el = self.start.elapsed().as_secs_f64();
        let frac = step as f64 / estimate.max(1) as f64;
        let eta = if frac > 0.0 {
            crate::progress::short_duration(el / frac * (1.0 - frac).max(0.0))
        } else {
            "?".into()
        };
        eprintln!(
            "{} {}: step {step} of ≈ {estimate} ({:.0} %), {} elapsed, ETA {eta}",
            crate::progress::utc_now(),
            self.name,
            100.0 * frac.min(1.0),
            crate::progress::short_duration(el)
        );
    }
}

/// Runs `f` with a spinner on stderr (none when `quiet`).
fn with_spinner<T>(quiet: bool, f: impl FnOnce(Option<&ProgressBar>) -> T) -> T {
    let pb = (!quiet).then(ProgressBar::new_spinner);
    let out = f(pb.as_ref());
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    out
}

/// The sample spec of `scene` when its build is resumable: a top-level `method =
/// "compaction"` (the long part of a run, `docs/checkpoints.md` "The sample build"), for
/// an experiment that uses the `[sample]` table.
fn resumable_build(scene: &Scene) -> Option<(&GeneratorSpec, &CompactionSpec)> {
    match (&scene.experiment, &scene.sample) {
        (Experiment::PairPulloff { .. }, _) => None,
        (_, Some(g @ GeneratorSpec::Compaction(c))) => Some((g, c.as_ref())),
        _ => None,
    }
}

/// Whether `scene`'s sample build is resumable (checkpointed like the experiments).
pub fn build_is_resumable(scene: &Scene) -> bool {
    resumable_build(scene).is_some()
}

/// Starts the resumable build of `spec` (the sample spec `g` of the scene): the base
/// sample is built whole (a quick generator, not checkpointed), then put into the box.
fn start_build(
    scene: &Scene,
    (g, spec): (&GeneratorSpec, &CompactionSpec),
    material: &Material,
    quiet: bool,
) -> Result<Compactor, InputError> {
    g.validate(material)?;
    let seed = scene.scene.seed;
    let base = with_spinner(quiet, |pb| spec.base.build(material, seed, pb))?;
    Compactor::start(spec, material, &base, seed, None).map_err(as_input)
}

/// The sample a finished build leaves, exactly as [`build_sample`] gives it: the
/// generator's provenance wrapped by `g` and the grains sorted in space; `wall_seconds` [s]
/// is the build's wall time so far (recorded in the provenance).
fn built_sample(
    g: &GeneratorSpec,
    material: &Material,
    build: Compactor,
    wall_seconds: f64,
) -> Result<Sample, InputError> {
    let (sample, _) = build.finish(wall_seconds).map_err(as_input)?;
    Ok(g.finish_build(material, sample)?
        .sorted_spatially(material.radius))
}

/// What to do with a checkpoint found in the output directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Resume {
    /// Refuse to start while one exists (it holds work): pass `--resume` or `--fresh`.
    #[default]
    Refuse,
    /// Continue from it; an error if there is none (`--resume`).
    Require,
    /// Continue from it if there is one, else start (sweeps).
    IfPresent,
    /// Delete it and start over (`--fresh`).
    Fresh,
}

/// Options of [`run_scene_with`].
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// No progress bar.
    pub quiet: bool,
    pub checkpoint: Policy,
    pub resume: Resume,
    /// Resume a checkpoint written by another build (not guaranteed bit-identical).
    pub allow_other_build: bool,
}

/// Runs `scene`, writing its outputs into `out`; returns the summary (default options:
/// checkpoints every 5 minutes of wall time, an existing checkpoint refused).
pub fn run_scene(scene: &Scene, out: &Path, quiet: bool) -> Result<Summary, RunError> {
    run_scene_with(
        scene,
        out,
        &RunOptions {
            quiet,
            ..Default::default()
        },
    )
}

/// The experiment of a run as resumable state (`docs/checkpoints.md`).
#[derive(Debug, Clone, Serialize, Deserialize)]
enum RunState {
    PairPulloff(crate::experiment::pair_pulloff::PairPulloff),
    Free(crate::experiment::free::Free),
    Tensile(crate::experiment::tensile::Tensile),
    Shear(crate::experiment::shear::Shear),
    Compression(crate::experiment::compression::Compression),
    Bench(crate::experiment::bench::Bench),
}

impl RunState {
    fn start(scene: &Scene, sim: &mut Simulation, wall: f64) -> Result<Self, RunError> {
        use crate::experiment::{
            compression, free::Free, pair_pulloff::PairPulloff, shear, tensile,
        };
        Ok(match &scene.experiment {
            Experiment::PairPulloff { speed_cm_s } => {
                Self::PairPulloff(PairPulloff::new(sim, *speed_cm_s))
            }
            Experiment::Free {
                steps,
                initial_speed_cm_s,
            } => Self::Free(Free::new(
                scene.scene.seed,
                sim,
                *steps,
                *initial_speed_cm_s,
            )),
            Experiment::Tensile(p) => Self::Tensile(tensile::Tensile::start(
                scene.effects.plate_glue(),
                sim,
                p,
                wall,
            )?),
            Experiment::Shear(p) => Self::Shear(shear::Shear::start(
                scene.effects.plate_glue(),
                sim,
                p,
                wall,
            )?),
            Experiment::Compression(p) => Self::Compression(compression::Compression::new(sim, p)?),
            Experiment::Bench(p) => Self::Bench(crate::experiment::bench::Bench::start(
                scene.scene.seed,
                sim,
                p,
                wall,
            )?),
            Experiment::Generate => unreachable!("a generate run has no time steps"),
        })
    }

    fn advance(&mut self, sim: &mut Simulation, cx: &Cx) -> Result<bool, RunError> {
        match self {
            Self::PairPulloff(d) => d.advance(sim, cx),
            Self::Free(d) => d.advance(sim, cx),
            Self::Tensile(d) => d.advance(sim, cx),
            Self::Shear(d) => d.advance(sim, cx),
            Self::Compression(d) => d.advance(sim, cx),
            Self::Bench(d) => d.advance(sim, cx),
        }
    }

    fn estimate(&self) -> u64 {
        match self {
            Self::PairPulloff(d) => d.estimate(),
            Self::Free(d) => d.estimate(),
            Self::Tensile(d) => d.estimate(),
            Self::Shear(d) => d.estimate(),
            Self::Compression(d) => d.estimate(),
            Self::Bench(d) => d.estimate(),
        }
    }

    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError> {
        match self {
            Self::PairPulloff(d) => d.finish(sim, cx),
            Self::Free(d) => d.finish(sim, cx),
            Self::Tensile(d) => d.finish(sim, cx),
            Self::Shear(d) => d.finish(sim, cx),
            Self::Compression(d) => d.finish(sim, cx),
            Self::Bench(d) => d.finish(sim, cx),
        }
    }
}

/// The checkpoint payload of a grain run: where the run is (`docs/checkpoints.md`).
#[derive(Debug, Clone, Serialize, Deserialize)]
enum Stage {
    /// Building the sample (`method = "compaction"`): the compaction driver with its
    /// simulations; the experiment starts from the sample it finishes with.
    Build(Box<Compactor>),
    /// Running the experiment.
    Experiment(Box<Exp>),
}

/// The experiment stage: its driver, its simulation, and what it needs to write at the end.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Exp {
    /// Time steps of the sample build before it (0 when the sample was not built by a
    /// resumable generator) [-]: the checkpoints count the steps of the whole run.
    build_steps: u64,
    state: RunState,
    sim: Simulation,
    /// Provenance of the built sample as JSON (for `sample.dcs`).
    provenance: String,
    /// The trajectory being written (`[output] trajectory_every`).
    trajectory: Option<Trajectory>,
}

impl Exp {
    /// The simulation of the built `sample` (at Δt = `dt` [s]) and the experiment's start.
    fn start(
        scene: &Scene,
        material: Material,
        dt: f64,
        sample: Sample,
        build_steps: u64,
        wall: f64,
    ) -> Result<Self, RunError> {
        let provenance = serde_json::to_string(&sample.provenance).expect("provenance serialises");
        // The generator's freed memory back to the OS before the lists are built.
        crate::heap::release_free_memory();
        // The sample moves into the simulation (never held twice: peak memory).
        let mut sim = Simulation::from_sample(material, scene.effects, dt, sample)?;
        sim.set_skin(scene.integrator.skin_radii * sim.material.radius)?;
        let state = RunState::start(scene, &mut sim, wall)?;
        // The set-up's freed memory (growth, slicing, first lists) back to the OS.
        crate::heap::release_free_memory();
        let trajectory = scene
            .output
            .trajectory_every
            .map(|every| Trajectory::new(every, scene.output.bond_frames_every));
        Ok(Self {
            build_steps,
            state,
            sim,
            provenance,
            trajectory,
        })
    }
}

impl Stage {
    /// Time steps done by the run so far, build and experiment together [-] (the step of
    /// the checkpoints and of `stop_after_steps`).
    fn step(&self) -> u64 {
        match self {
            Self::Build(b) => b.steps(),
            Self::Experiment(e) => e.build_steps + e.sim.steps,
        }
    }

    /// Simulated time of the current simulation [s] (the compaction box while building).
    fn time(&self) -> f64 {
        match self {
            Self::Build(b) => b.time(),
            Self::Experiment(e) => e.sim.time,
        }
    }

    /// Estimate of the steps of the current stage (progress bars).
    fn estimate(&self) -> u64 {
        match self {
            Self::Build(b) => b.estimate(),
            Self::Experiment(e) => e.state.estimate(),
        }
    }
}

/// Runs `scene` into `out` with checkpoints (`docs/checkpoints.md`).
pub fn run_scene_with(scene: &Scene, out: &Path, opts: &RunOptions) -> Result<Summary, RunError> {
    // On a pool worker, so that every step's parallel passes start in place: a bench with
    // its own thread count on a pool of that size, everything else on the global pool.
    if let crate::scene::Experiment::Bench(crate::experiment::BenchParams {
        threads: Some(n),
        ..
    }) = scene.experiment
    {
        let pool = crate::engine::parallel::pool_of(n, "experiment.threads")?;
        return pool.install(|| run_scene_on_pool(scene, out, opts));
    }
    crate::engine::parallel::on_pool(|| run_scene_on_pool(scene, out, opts))
}

fn run_scene_on_pool(scene: &Scene, out: &Path, opts: &RunOptions) -> Result<Summary, RunError> {
    checkpoint::validate_policy(&opts.checkpoint)?;
    std::fs::create_dir_all(out).map_err(|e| RunError::Io {
        path: out.to_path_buf(),
        source: e,
    })?;
    // One process at a time in `out` (held to the end; the OS drops it if the process dies).
    let _lock = dustcal_persist::RunLock::acquire(out)
        .map_err(|e| InputError::invalid("--out", e.to_string()))?;
    let mut ck = Checkpointer::new(
        out.join(checkpoint::FILE_NAME),
        opts.checkpoint,
        scene.identity(),
    );
    let exists = ck.path().exists();
    let resume = match (opts.resume, exists) {
        (Resume::Refuse, true) => {
            return Err(InputError::file(
                ck.path(),
                "a checkpoint of an unfinished run is here: pass --resume to continue it, or --fresh to discard it and start over",
            )
            .into());
        }
        (Resume::Require, false) => {
            return Err(InputError::file(
                ck.path(),
                "no checkpoint to resume from (the run finished, or never wrote one): run without --resume to start it",
            )
            .into());
        }
        (Resume::Fresh, true) => {
            ck.remove()?;
            false
        }
        (Resume::Require | Resume::IfPresent, true) => true,
        _ => false,
    };
    let build = resumable_build(scene);
    if matches!(scene.experiment, Experiment::Generate) && build.is_none() {
        return generate(scene, out, opts.quiet);
    }
    let material = Material::new(scene.material.clone())?;
    let dt = time_step(&material, scene.integrator.dt_fraction)?;
    let mut stage = if resume {
        let (h, stage): (_, Stage) = ck.load(opts.allow_other_build)?;
        let sim = match &stage {
            Stage::Build(b) => b.simulation(),
            Stage::Experiment(e) => &e.sim,
        };
        sim.check_decoded().map_err(|e| {
            InputError::file(
                ck.path(),
                format!(
                    "the checkpoint is inconsistent ({e}): delete it (or pass --fresh) to start the run over"
                ),
            )
        })?;
        if let Stage::Experiment(e) = &stage
            && let Some(t) = &e.trajectory
        {
            t.resume(out)?;
        }
        ck.resumed(h.meta.step, h.meta.wall_seconds);
        eprintln!(
            "resuming {} from step {} (t = {:e} s)",
            ck.path().display(),
            h.meta.step,
            h.meta.time_s
        );
        stage
    } else if let Some(b) = build {
        Stage::Build(Box::new(start_build(scene, b, &material, opts.quiet)?))
    } else {
        let sample = build_sample(scene, &material, opts.quiet)?;
        let e = Exp::start(scene, material.clone(), dt, sample, 0, ck.wall_seconds())?;
        Stage::Experiment(Box::new(e))
    };
    let pb = progress_bar(stage.estimate(), &scene.scene.name, opts.quiet);
    let mut lines = StepLines::new(&scene.scene.name, opts.quiet);
    // `[output] phase_times`: the experiment's steps of this invocation, timed.
    let mut timing: Option<PhaseTiming> = None;
    // One loop steps the build and then the experiment, with the same checkpoints.
    let exp = loop {
        let stepped = match &mut stage {
            Stage::Build(b) => {
                let (_, spec) = build.ok_or_else(|| {
                    InputError::file(
                        ck.path(),
                        "the checkpoint holds a sample build but the scene's [sample] is not method = \"compaction\": resume with the scene as it was, or pass --fresh",
                    )
                })?;
                b.advance(spec, &material, Some(&pb)).map_err(as_input)?
            }
            Stage::Experiment(e) => {
                if let Some(t) = &mut e.trajectory {
                    t.start(&e.sim, out)?;
                }
                let cx = Cx {
                    name: &scene.scene.name,
                    seed: scene.scene.seed,
                    series_every: scene.output.series_every,
                    out,
                    wall_seconds: ck.wall_seconds(),
                };
                if scene.output.phase_times && timing.is_none() {
                    timing = Some(PhaseTiming::start(&mut e.sim));
                }
                let t0 = timing.as_ref().map(|_| Instant::now());
                let stepped = e.state.advance(&mut e.sim, &cx)?;
                if stepped && let Some(t) = &mut e.trajectory {
                    t.after_step(&e.sim, out)?;
                }
                if let (Some(t), Some(t0)) = (&mut timing, t0) {
                    t.advance_s += t0.elapsed().as_secs_f64();
                }
                stepped
            }
        };
        if !stepped {
            match stage {
                Stage::Experiment(e) => break e,
                Stage::Build(b) => {
                    // The sample is built: the experiment starts from it (or, for a
                    // `generate` run, it is written).
                    let (g, _) = build.expect("a build stage has a build spec (checked above)");
                    let build_steps = b.steps();
                    let sample = built_sample(g, &material, *b, ck.wall_seconds())?;
                    if matches!(scene.experiment, Experiment::Generate) {
                        pb.finish_and_clear();
                        let summary =
                            write_generated(scene, out, material, dt, sample, ck.wall_seconds())?;
                        ck.remove()?;
                        return Ok(summary);
                    }
                    let e = Exp::start(
                        scene,
                        material.clone(),
                        dt,
                        sample,
                        build_steps,
                        ck.wall_seconds(),
                    )?;
                    stage = Stage::Experiment(Box::new(e));
                    pb.set_message(scene.scene.name.clone());
                    continue;
                }
            }
        }
        let step = stage.step();
        let stop = ck.must_stop(step);
        if stop || ck.due(step) {
            ck.save(&stage, step, stage.time())?;
            if stop {
                pb.finish_and_clear();
                return Err(RunError::Interrupted {
                    step,
                    checkpoint: ck.path().to_path_buf(),
                });
            }
        }
        // While building, the compaction moves the bar itself.
        if let Stage::Experiment(e) = &stage
            && e.sim.steps.is_multiple_of(PROGRESS_EVERY)
        {
            pb.set_length(e.state.estimate());
            pb.set_position(e.sim.steps);
            lines.tick(e.sim.steps, e.state.estimate());
        }
    };
    pb.finish_and_clear();
    let Exp {
        state,
        sim,
        provenance,
        mut trajectory,
        ..
    } = *exp;
    if let Some(t) = &mut trajectory {
        t.finish(&sim, out)?;
    }
    let cx = Cx {
        name: &scene.scene.name,
        seed: scene.scene.seed,
        series_every: scene.output.series_every,
        out,
        wall_seconds: ck.wall_seconds(),
    };
    let o = state.finish(&sim, &cx)?;
    let mut summary = o.summary;
    if let Some(t) = &timing {
        t.report(&sim, &mut summary);
    }
    if let Some(t) = &trajectory {
        summary.set("trajectory_frames", t.frames());
        summary.set("bond_frames", t.bond_frames());
    }
    if scene.output.write_sample {
        let provenance: Provenance = serde_json::from_str(&provenance).unwrap_or_default();
        write_sample_files(out, &sim.to_sample(provenance), &mut summary)?;
    }
    for (name, table, comment) in &o.tables {
        table.write(
            &out.join(name),
            &format!("{comment}\nscene '{}'", scene.scene.name),
        )?;
    }
    if !o.series.columns.is_empty() {
        // Energies in J beside the F_c δ_c columns of the ledger.
        let unit_j = sim.material.energy_unit() * J_PER_ERG;
        o.series.with_joule_twins(unit_j).write(
            &out.join("series.csv"),
            &format!(
                "dustcal scene '{}'; units in the column names; energies in J and in units of F_c delta_c = {unit_j:e} J (_FcDc)",
                scene.scene.name
            ),
        )?;
    }
    // What made the run, beside its result (a sweep reruns a run whose scene changed).
    if let Some(text) = resolved_scene_text(scene) {
        crate::io::atomic::write_atomic(&out.join(SCENE_FILE), text.as_bytes()).map_err(|e| {
            RunError::Io {
                path: out.join(SCENE_FILE),
                source: e,
            }
        })?;
    }
    // Written last: its presence means the run is done (sweeps skip it).
    summary.write(&out.join("summary.json"))?;
    ck.remove()?;
    Ok(summary)
}

/// The phase clock of an experiment run (`[output] phase_times`): the state when timing
/// began, and the wall time of every driver call since (the step's phases plus the
/// experiment's own work).
struct PhaseTiming {
    steps0: u64,
    rebuilds0: u64,
    made0: u64,
    broken0: u64,
    advance_s: f64,
}

impl PhaseTiming {
    fn start(sim: &mut Simulation) -> Self {
        sim.phase_clock = Some(Box::default());
        Self {
            steps0: sim.steps,
            rebuilds0: sim.rebuilds,
            made0: sim.ledger.contacts_made + sim.ledger.wall_contacts_made,
            broken0: sim.ledger.contacts_broken + sim.ledger.wall_contacts_broken,
            advance_s: 0.0,
        }
    }

    /// Seconds and shares per phase, the timed steps' throughput, and rebuilds and contacts
    /// made and broken per step.
    fn report(&self, sim: &Simulation, s: &mut Summary) {
        let Some(clock) = sim.phase_clock.as_deref() else {
            return;
        };
        let mut clock = clock.clone();
        clock.add(
            Phase::Experiment,
            (self.advance_s - clock.step_seconds()).max(0.0),
        );
        let total = clock.total();
        for p in Phase::ALL {
            let sec = clock.seconds(p);
            s.set(&format!("phase_{}_s", p.name()), sec);
            s.set(
                &format!("phase_{}_share", p.name()),
                if total > 0.0 { sec / total } else { 0.0 },
            );
        }
        let steps = sim.steps - self.steps0;
        let per_step = |n: u64| n as f64 / steps.max(1) as f64;
        s.set("phase_timed_steps", steps);
        s.set("phase_timed_s", total);
        s.set(
            "phase_grain_steps_per_second",
            if total > 0.0 {
                (sim.len() as u64 * steps) as f64 / total
            } else {
                0.0
            },
        );
        s.set("rebuilds_per_step", per_step(sim.rebuilds - self.rebuilds0));
        let made = sim.ledger.contacts_made + sim.ledger.wall_contacts_made - self.made0;
        let broken = sim.ledger.contacts_broken + sim.ledger.wall_contacts_broken - self.broken0;
        s.set("contacts_made_per_step", per_step(made));
        s.set("contacts_broken_per_step", per_step(broken));
    }
}

/// The resolved scene of a finished run, written beside its `summary.json`.
pub const SCENE_FILE: &str = "scene.toml";

/// The scene as TOML, every default filled in (what [`SCENE_FILE`] holds).
pub fn resolved_scene_text(scene: &Scene) -> Option<String> {
    toml::to_string(scene).ok()
}

/// Steps between progress-bar updates.
const PROGRESS_EVERY: u64 = 64;

/// `sample.dcs` and `sample.xyz` of `s`, recorded in the summary.
fn write_sample_files(out: &Path, s: &Sample, summary: &mut Summary) -> Result<(), RunError> {
    crate::io::sample_file::write_sample(&out.join("sample.dcs"), s)?;
    crate::io::xyz::write_xyz(&out.join("sample.xyz"), s)?;
    summary.set("sample_file", "sample.dcs");
    Ok(())
}

/// A `generate` run of a sample whose build is not resumable: builds the sample and writes
/// it (no time steps, no checkpoint).
fn generate(scene: &Scene, out: &Path, quiet: bool) -> Result<Summary, RunError> {
    let material = Material::new(scene.material.clone())?;
    let dt = time_step(&material, scene.integrator.dt_fraction)?;
    let t_build = Instant::now();
    let sample = build_sample(scene, &material, quiet)?;
    let build_seconds = t_build.elapsed().as_secs_f64();
    write_generated(scene, out, material, dt, sample, build_seconds)
}

/// The outputs of a `generate` run: `sample.dcs`, `sample.xyz` and `summary.json` of the
/// built `sample` (forces primed at Δt = `dt` [s]); `build_seconds` [s] is the build's
/// wall time.
fn write_generated(
    scene: &Scene,
    out: &Path,
    material: Material,
    dt: f64,
    sample: Sample,
    build_seconds: f64,
) -> Result<Summary, RunError> {
    let mut sim = Simulation::new(material, scene.effects, dt, &sample)?;
    sim.set_skin(scene.integrator.skin_radii * sim.material.radius)?;
    let mut summary = generate_summary(scene, &sim, &sample, build_seconds);
    write_sample_files(out, &sim.to_sample(sample.provenance.clone()), &mut summary)?;
    summary.write(&out.join("summary.json"))?;
    Ok(summary)
}

/// Summary of a built sample: φ (N V_p / V in the measuring cuboid, docs/generators.md),
/// n_c, method and the time it took.
fn generate_summary(scene: &Scene, sim: &Simulation, sample: &Sample, seconds: f64) -> Summary {
    let mut s = base_summary(&scene.scene.name, scene.scene.seed, sim, 0, seconds);
    s.set("method", sample.provenance.generator.clone());
    s.set(
        "filling_factor",
        crate::observe::phi_bulk(sample, &sim.material, crate::observe::DEFAULT_INSET_RADII),
    );
    let hist = crate::observe::contact_histogram(sample);
    s.set("contact_histogram", hist);
    s
}
