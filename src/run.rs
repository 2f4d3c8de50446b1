//! Runs a scene: builds or loads the sample, sets up the simulation with the scene's
//! effects and runs its experiment, writing `series.csv` and `summary.json`.

use std::path::Path;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::engine::{Simulation, time_step};
use crate::error::{InputError, RunError};
use crate::material::{CM_PER_NM, J_PER_ERG, Material, N_PER_DYN};
use crate::output::{Series, Summary};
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
            let pb = if quiet {
                None
            } else {
                Some(ProgressBar::new_spinner())
            };
            let s = spec.build(material, scene.scene.seed, pb.as_ref());
            if let Some(pb) = pb {
                pb.finish_and_clear();
            }
            // Grains close in space close in memory: better cache use, same physics.
            s.map(|s| s.sorted_spatially(material.radius))
        }
        (_, None) => Err(InputError::invalid(
            "sample",
            "this experiment needs a [sample] table",
        )),
    }
}

/// Common summary keys of every run.
pub fn base_summary(scene: &Scene, sim: &Simulation, steps: u64, wall: f64) -> Summary {
    let mut s = Summary::default();
    s.set("scene", scene.scene.name.clone());
    s.set("seed", scene.scene.seed);
    s.set("particles", sim.len() as u64);
    s.set("steps", steps);
    s.set("dt_s", sim.dt);
    s.set("wall_seconds", wall);
    s.set(
        "grain_steps_per_second",
        if wall > 0.0 {
            sim.len() as f64 * steps as f64 / wall
        } else {
            0.0
        },
    );
    s.set("effects", sim.effects.names());
    s.set("threads", rayon::current_num_threads() as u64);
    s.set("contacts", sim.contacts() as u64);
    s.set("coordination_number", sim.coordination_number());
    s
}

/// Runs `scene`, writing its outputs into `out`; returns the summary.
pub fn run_scene(scene: &Scene, out: &Path, quiet: bool) -> Result<Summary, RunError> {
    std::fs::create_dir_all(out).map_err(|e| RunError::Io {
        path: out.to_path_buf(),
        source: e,
    })?;
    let material = Material::new(scene.material.clone())?;
    let dt = time_step(&material, scene.integrator.dt_fraction)?;
    let t_build = Instant::now();
    let sample = build_sample(scene, &material, quiet)?;
    let build_seconds = t_build.elapsed().as_secs_f64();
    let mut sim = Simulation::new(material.clone(), scene.effects, dt, &sample)?;
    sim.set_skin(scene.integrator.skin_radii * material.radius)?;
    let (summary, series) = match &scene.experiment {
        Experiment::PairPulloff { speed_cm_s } => {
            pair_pulloff(scene, &mut sim, *speed_cm_s, quiet)?
        }
        Experiment::Free {
            steps,
            initial_speed_cm_s,
        } => free(scene, &mut sim, *steps, *initial_speed_cm_s, quiet)?,
        Experiment::Generate => (
            generate_summary(scene, &sim, &sample, build_seconds),
            Series::new(&[]),
        ),
        Experiment::Tensile(p) => experiment_outcome(
            crate::experiment::tensile::run(scene, &mut sim, p, quiet)?,
            out,
            scene,
        )?,
        Experiment::Shear(p) => experiment_outcome(
            crate::experiment::shear::run(scene, &mut sim, p, quiet)?,
            out,
            scene,
        )?,
        Experiment::Compression(p) => experiment_outcome(
            crate::experiment::compression::run(scene, &mut sim, p, out, quiet)?,
            out,
            scene,
        )?,
    };
    let mut summary = summary;
    if matches!(scene.experiment, Experiment::Generate) || scene.output.write_sample {
        let s = sim.to_sample(sample.provenance.clone());
        crate::io::sample_file::write_sample(&out.join("sample.dcs"), &s)?;
        crate::io::xyz::write_xyz(&out.join("sample.xyz"), &s)?;
        summary.set("sample_file", "sample.dcs");
    }
    if !series.columns.is_empty() {
        series.write(
            &out.join("series.csv"),
            &format!(
                "dustcal scene '{}'; units in the column names",
                scene.scene.name
            ),
        )?;
    }
    summary.write(&out.join("summary.json"))?;
    Ok(summary)
}

/// Writes an experiment's extra tables; hands back its summary and series.
fn experiment_outcome(
    o: crate::experiment::Outcome,
    out: &Path,
    scene: &Scene,
) -> Result<(Summary, Series), RunError> {
    for (name, table, comment) in &o.tables {
        table.write(
            &out.join(name),
            &format!("{comment}\nscene '{}'", scene.scene.name),
        )?;
    }
    Ok((o.summary, o.series))
}

/// Summary of a built sample: φ (N V_p / V in the measuring cuboid, docs/generators.md),
/// n_c, method and the time it took.
fn generate_summary(scene: &Scene, sim: &Simulation, sample: &Sample, seconds: f64) -> Summary {
    let mut s = base_summary(scene, sim, 0, seconds);
    s.set("method", sample.provenance.generator.clone());
    s.set(
        "filling_factor",
        crate::observe::phi_bulk(sample, &sim.material, crate::observe::DEFAULT_INSET_RADII),
    );
    let hist = crate::observe::contact_histogram(sample);
    s.set("contact_histogram", hist);
    s
}

fn pair_pulloff(
    scene: &Scene,
    sim: &mut Simulation,
    speed: f64,
    quiet: bool,
) -> Result<(Summary, Series), RunError> {
    let m = sim.material.clone();
    sim.prescribe(0, V3::zeros(), V3::zeros());
    sim.prescribe(1, V3::new(speed, 0.0, 0.0), V3::zeros());
    let mut series = Series::new(&["time_s", "stretch_nm", "normal_force_N"]);
    // Travel from δ₀ to beyond δ_c, with margin.
    let max_steps =
        ((3.0 * (m.pair.delta0 + m.pair.delta_c)) / (speed * sim.dt)).ceil() as u64 + 10;
    let pb = progress_bar(max_steps, "pull-off", quiet);
    let t0 = Instant::now();
    let mut max_attraction = 0.0f64;
    let mut break_stretch = None;
    let every = scene.output.series_every;
    while sim.steps < max_steps {
        sim.step()?;
        let stretch = (sim.pos[1] - sim.pos[0]).norm() - 2.0 * m.radius;
        // Force on the moving grain along the pull direction; attraction is negative.
        let f = sim.force[1].x;
        max_attraction = max_attraction.max(-f);
        if sim.steps.is_multiple_of(every) {
            series.push(vec![sim.time, stretch / CM_PER_NM, f * N_PER_DYN]);
        }
        if sim.contacts() == 0 {
            break_stretch = Some(stretch);
            break;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let mut s = base_summary(scene, sim, sim.steps, wall);
    s.set("speed_cm_s", speed);
    s.set("max_attraction_N", max_attraction * N_PER_DYN);
    s.set(
        "expected_pull_off_N",
        m.pair.f_c * m.normal_modifier * N_PER_DYN,
    );
    s.set("break_stretch_nm", break_stretch.map(|d| d / CM_PER_NM));
    s.set("expected_delta_c_nm", m.pair.delta_c / CM_PER_NM);
    s.set("stretch_resolution_nm", speed * sim.dt / CM_PER_NM);
    Ok((s, series))
}

fn ledger_columns() -> Vec<&'static str> {
    vec![
        "time_s",
        "kinetic_FcDc",
        "rotational_FcDc",
        "potential_FcDc",
        "dissipated_rolling_FcDc",
        "dissipated_sliding_FcDc",
        "dissipated_twisting_FcDc",
        "dissipated_damping_FcDc",
        "dissipated_contact_FcDc",
        "dissipated_wall_FcDc",
        "external_work_FcDc",
        "ledger_error_rel",
        "contacts",
        "contacts_made",
        "contacts_broken",
    ]
}

fn free(
    scene: &Scene,
    sim: &mut Simulation,
    steps: u64,
    speed: f64,
    quiet: bool,
) -> Result<(Summary, Series), RunError> {
    if speed > 0.0 {
        // Isotropic random velocities of magnitude `speed`, net momentum removed.
        let mut rng = ChaCha8Rng::seed_from_u64(scene.scene.seed ^ 0x005e_ed0f_f7ee);
        let mut vel: Vec<V3> = (0..sim.len())
            .map(|_| {
                let cos_t: f64 = rng.random_range(-1.0..1.0);
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let sin_t = (1.0 - cos_t * cos_t).sqrt();
                speed * V3::new(sin_t * phi.cos(), sin_t * phi.sin(), cos_t)
            })
            .collect();
        let mean = vel.iter().fold(V3::zeros(), |a, v| a + v) / vel.len() as f64;
        vel.iter_mut().for_each(|v| *v -= mean);
        sim.set_velocities(vel);
    }
    let unit = sim.material.energy_unit();
    let e0 = sim.ledger.total();
    let scale = (sim.ledger.kinetic + sim.ledger.rotational + sim.ledger.potential().abs())
        .max(f64::MIN_POSITIVE);
    let mut series = Series::new(&ledger_columns());
    let mut worst = 0.0f64;
    let pb = progress_bar(steps, &scene.scene.name, quiet);
    let t0 = Instant::now();
    let every = scene.output.series_every;
    let row = |sim: &Simulation, err: f64| {
        let l = &sim.ledger;
        vec![
            sim.time,
            l.kinetic / unit,
            l.rotational / unit,
            l.potential() / unit,
            l.dissipated_rolling / unit,
            l.dissipated_sliding / unit,
            l.dissipated_twisting / unit,
            l.dissipated_damping / unit,
            l.dissipated_contact / unit,
            l.dissipated_wall / unit,
            l.external_work / unit,
            err,
            sim.contacts() as f64,
            l.contacts_made as f64,
            l.contacts_broken as f64,
        ]
    };
    if sim.effects.ledger {
        series.push(row(sim, 0.0));
    }
    for _ in 0..steps {
        sim.step()?;
        let err = if sim.effects.ledger {
            (sim.ledger.total() - e0).abs() / scale
        } else {
            f64::NAN
        };
        worst = worst.max(if err.is_nan() { 0.0 } else { err });
        if sim.steps.is_multiple_of(every) {
            if sim.effects.ledger {
                series.push(row(sim, err));
            }
            pb.set_position(sim.steps);
        }
    }
    pb.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    let mut s = base_summary(scene, sim, steps, wall);
    s.set("initial_speed_cm_s", speed);
    if sim.effects.ledger {
        let l = &sim.ledger;
        s.set("ledger_error_rel", worst);
        s.set("energy_unit_J", unit * J_PER_ERG);
        s.set("initial_mechanical_energy_J", e0 * J_PER_ERG);
        s.set(
            "final_kinetic_energy_J",
            (l.kinetic + l.rotational) * J_PER_ERG,
        );
        s.set("dissipated_total_J", l.dissipated() * J_PER_ERG);
        for (k, v) in [
            ("dissipated_rolling_J", l.dissipated_rolling),
            ("dissipated_sliding_J", l.dissipated_sliding),
            ("dissipated_twisting_J", l.dissipated_twisting),
            ("dissipated_damping_J", l.dissipated_damping),
            ("dissipated_contact_J", l.dissipated_contact),
            ("dissipated_wall_J", l.dissipated_wall),
        ] {
            s.set(k, v * J_PER_ERG);
        }
        s.set("contacts_made", l.contacts_made);
        s.set("contacts_broken", l.contacts_broken);
    }
    Ok((s, series))
}
