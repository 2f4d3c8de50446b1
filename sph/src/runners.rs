//! Scene builders and runners (continuum.md §3.2): S1 die compaction, S2a unconfined
//! compression, S2b Brazilian disk, S3 wall impact, and the T10 simple-shear box.

use crate::checkpoint::{Checkpointer, SimState, state_of};
use crate::constitutive::von_mises;
use crate::diagnostics as dg;
use crate::error::SphError;
use crate::material::{Material, PointStrengths};
use crate::neighbors::Periodic;
use crate::output::{Series, Snapshots};
use crate::scene_file::{Scene, SceneKind};
use crate::sim::{Particles, Sim, Wall, WallKind};
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::{Map, Value, json};
use std::path::Path;
use std::time::Instant;

/// Result of a scene run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Summary: keys carry their units as suffixes.
    pub summary: Map<String, Value>,
    /// Time series.
    pub series: Series,
    /// The free particles at the end of the run (`[output] final_state = true`).
    pub final_state: Option<Series>,
}

/// The keys every scene's summary ends with (particles, steps, simulated and wall time,
/// the wall time summed over resumed sessions), and the result.
fn finish_run<const D: usize>(
    sc: &Scene,
    sim: &Sim<D>,
    mut sum: Map<String, Value>,
    series: Series,
    ck: &Checkpointer,
    start: Instant,
) -> RunResult {
    sum.insert("particles".into(), json!(sim.p.n_free));
    sum.insert("steps".into(), json!(sim.steps));
    sum.insert("simulated_time_s".into(), json!(sim.t));
    sum.insert(
        "wall_seconds".into(),
        json!(ck.wall_before() + start.elapsed().as_secs_f64()),
    );
    RunResult {
        summary: sum,
        series,
        final_state: sc.output.final_state.then(|| final_state(sim)),
    }
}

/// Position, φ, pressure, von Mises stress, plastic strain and velocity of every free
/// particle (SI units; z = 0 in 2D): the field pictures of a report.
fn final_state<const D: usize>(sim: &Sim<D>) -> Series {
    let mut s = Series::new(&[
        "x_m",
        "y_m",
        "z_m",
        "phi",
        "pressure_Pa",
        "von_mises_Pa",
        "plastic_strain",
        "vx_m_s",
        "vy_m_s",
        "vz_m_s",
    ]);
    let rho_s = sim.material.rho_s();
    let p = &sim.p;
    for i in 0..p.n_free {
        let (x, v) = (p.x[i], p.v[i]);
        s.push(vec![
            x[0],
            x[1],
            x[2],
            p.rho[i] / rho_s,
            p.p[i],
            crate::constitutive::von_mises(&p.s[i]),
            p.eps_p[i],
            v[0],
            v[1],
            v[2],
        ]);
    }
    s
}

/// Largest number of steps of one run (guards against a stalled run).
const MAX_STEPS: u64 = 5_000_000;

/// Most steps of one simulation of `sc`: [`MAX_STEPS`], or the scene's `max_steps` cap
/// (tests and fuzzing) when lower.
fn step_limit(sc: &Scene) -> u64 {
    sc.max_steps.map_or(MAX_STEPS, |n| n.min(MAX_STEPS))
}

/// Deterministic uniform in [−1, 1) from (seed, i, k) (SplitMix64).
fn jitter_unit(seed: u64, i: usize, k: usize) -> f64 {
    let mut z =
        seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 * 3 + k as u64 + 1));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Cell-centred square/cubic lattice points in [lo, hi) that satisfy `keep`.
pub fn lattice(
    dim: usize,
    lo: [f64; 3],
    hi: [f64; 3],
    dx: f64,
    keep: impl Fn(&Vector3<f64>) -> bool,
) -> Vec<Vector3<f64>> {
    let n: Vec<usize> = (0..3)
        .map(|k| {
            if k < dim {
                ((hi[k] - lo[k]) / dx).round().max(1.0) as usize
            } else {
                1
            }
        })
        .collect();
    let mut out = Vec::new();
    for iz in 0..n[2] {
        for iy in 0..n[1] {
            for ix in 0..n[0] {
                let mut x = Vector3::new(
                    lo[0] + (ix as f64 + 0.5) * dx,
                    lo[1] + (iy as f64 + 0.5) * dx,
                    0.0,
                );
                if dim == 3 {
                    x[2] = lo[2] + (iz as f64 + 0.5) * dx;
                }
                if keep(&x) {
                    out.push(x);
                }
            }
        }
    }
    out
}

/// The scene's material at filling factor `phi` (with its warnings) and a simulation of
/// particles at `pos`, all at that filling factor and moving at `vel` [m/s]. Each particle
/// carries the mass of its lattice cell, ρ Δx^D with ρ = φ ρ_s [kg (2D: per m of depth)].
fn build_sim<const D: usize>(
    sc: &Scene,
    phi: f64,
    mut pos: Vec<Vector3<f64>>,
    vel: Vector3<f64>,
    walls: Vec<Wall>,
    per: Periodic,
) -> Result<(Sim<D>, Material, Vec<String>), SphError> {
    let (material, warnings) = sc.material(phi)?;
    let n = &sc.numerics;
    let dx = n.dx_m;
    let rho = phi * material.rho_s();
    let m = rho * dx.powi(D as i32);
    let h = n.h_over_dx * dx;
    if n.jitter > 0.0 {
        for (i, x) in pos.iter_mut().enumerate() {
            for k in 0..D {
                x[k] += n.jitter * dx * jitter_unit(n.seed, i, k);
            }
        }
    }
    let mut p = Particles::default();
    let hist = material.fresh(rho);
    for x in pos {
        p.push(x, vel, m, rho, h, hist);
    }
    p.n_free = p.len();
    let (num, fx) = sc.numerics();
    Ok((
        Sim::new(p, walls, material.clone(), per, num, fx),
        material,
        warnings,
    ))
}

/// Periodic along x (and z in 3D) with period `w` [m]: the column of the die and the
/// layer of the shear box.
fn periodic_xz<const D: usize>(w: f64) -> Periodic {
    Periodic {
        on: [true, false, D == 3],
        lo: [0.0; 3],
        len: [w, 0.0, w],
        ..Periodic::default()
    }
}

/// Yield stress Y [Pa] of fresh material at filling factor `phi`.
fn fresh_yield(mat: &Material, phi: f64) -> f64 {
    let rho = phi * mat.rho_s();
    mat.eval(rho, &mat.fresh(rho)).yield_y
}

/// Strengths (Σ, T, Y) at `phi` of the Sirono material; `None` for another material.
fn strengths_at(mat: &Material, phi: f64) -> Option<PointStrengths> {
    match mat {
        Material::Sirono { strengths, .. } => Some(strengths.at(phi)),
        _ => None,
    }
}

/// Fraction of the free particles on the yield surface (√(3 J₂) ≥ 0.999 Y).
fn yielded_fraction(p: &Particles) -> f64 {
    let nf = p.n_free;
    (0..nf)
        .filter(|&i| von_mises(&p.s[i]) >= 0.999 * p.yield_y[i])
        .count() as f64
        / nf as f64
}

/// Volume-mean stress [Pa] of the gauge section, the middle third of the height between
/// the plates at y = `y0` and y = `y1` [m] (away from the plates).
fn gauge_stress(p: &Particles, y0: f64, y1: f64) -> nalgebra::Matrix3<f64> {
    dg::mean_stress(p, |i| {
        let y = (p.x[i][1] - y0) / (y1 - y0);
        y > 1.0 / 3.0 && y < 2.0 / 3.0
    })
}

/// Arithmetic mean (0 for no values).
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Saves the runner's loop state (the tuple it reads back on resume) when `ck` says so;
/// called at the top of each step.
fn checkpoint_if_due<const D: usize, T: Serialize>(
    ck: &mut Checkpointer,
    sim: &Sim<D>,
    loop_state: impl FnOnce() -> T,
) -> Result<(), SphError> {
    ck.heartbeat(sim.steps, sim.t);
    if let Some(stop) = ck.due(sim.steps) {
        ck.save(&loop_state(), sim.steps, sim.t, stop)?;
    }
    Ok(())
}

fn units(dim: usize) -> (&'static str, &'static str) {
    // Plane strain: forces per unit depth, energies per unit depth.
    if dim == 2 {
        ("N_per_m", "J_per_m")
    } else {
        ("N", "J")
    }
}

/// The work terms of a quasi-static scene's summary, as `<name>_<eu>` (`eu` from
/// [`units`]: J, or J per m of depth in 2D): the deviatoric plastic work and the
/// artificial-viscosity heat of `e`, then the scene's `extra` terms.
fn work_keys(sum: &mut Map<String, Value>, eu: &str, e: &dg::Energies, extra: &[(&str, f64)]) {
    let common = [
        ("plastic_deviatoric_work", e.plastic_deviatoric),
        ("av_heat", e.av_heat),
    ];
    for &(name, value) in common.iter().chain(extra) {
        sum.insert(format!("{name}_{eu}"), json!(value));
    }
}

/// The keys every scene's summary begins with: format, scene, numerics and material.
fn common_summary(sc: &Scene, warnings: &[String]) -> Map<String, Value> {
    let mut sum = Map::new();
    sum.insert(
        "format_version".into(),
        json!(crate::output::FORMAT_VERSION),
    );
    sum.insert("scene".into(), json!(sc.kind));
    sum.insert("name".into(), json!(sc.name));
    sum.insert("dim".into(), json!(sc.dim));
    sum.insert("shear_model".into(), json!(sc.model().name()));
    sum.insert("kernel".into(), json!(sc.numerics.kernel.name()));
    sum.insert("dx_m".into(), json!(sc.numerics.dx_m));
    sum.insert("h_over_dx".into(), json!(sc.numerics.h_over_dx));
    sum.insert("k0_Pa".into(), json!(sc.material.k0_pa));
    sum.insert("gamma_k".into(), json!(sc.material.gamma_k));
    sum.insert("k_mode".into(), json!(sc.material.k_mode));
    sum.insert("wall_kind".into(), json!(WallKind::Mirror));
    sum.insert(
        "strength_source".into(),
        json!(match &sc.material.table {
            Some(p) => p.display().to_string(),
            None => "published laws".into(),
        }),
    );
    sum.insert("warnings".into(), json!(warnings));
    sum
}

/// The snapshots of the sub-run `tag` of `sc` into `out` (`[output] snapshot_every`,
/// `snapshot_format`; docs/sph.md, "Snapshots").
fn snapshots(sc: &Scene, out: Option<&Path>, tag: &str) -> Snapshots {
    let (every, format) = sc.output.snapshots();
    Snapshots::new(out, every, format, tag)
}

/// Run a validated scene; snapshots go to `out` when the scene asks.
pub fn run(sc: &Scene, out: Option<&Path>) -> Result<RunResult, SphError> {
    run_with(sc, out, &mut Checkpointer::disabled())
}

/// Run a validated scene with checkpoints: resumes from the checkpoint `ck` has loaded (if
/// any), saves when `ck` says so, and stops with [`SphError::Interrupted`] after the save
/// that an interrupt asks for (docs/checkpoints.md). Each runner saves at the top of its
/// step loop the tuple (simulation state, loop state) that it reads back on resume.
pub fn run_with(
    sc: &Scene,
    out: Option<&Path>,
    ck: &mut Checkpointer,
) -> Result<RunResult, SphError> {
    match (sc.kind, sc.dim) {
        (SceneKind::DieCompaction, 2) => die::<2>(sc, out, ck),
        (SceneKind::DieCompaction, _) => die::<3>(sc, out, ck),
        (SceneKind::UnconfinedCompression, 2) => unconfined::<2>(sc, out, ck),
        (SceneKind::UnconfinedCompression, _) => unconfined::<3>(sc, out, ck),
        (SceneKind::BrazilianDisk, _) => brazilian::<2>(sc, out, ck),
        (SceneKind::WallImpact, 2) => impact::<2>(sc, out, ck),
        (SceneKind::WallImpact, _) => impact::<3>(sc, out, ck),
        (SceneKind::SimpleShear, 2) => shear::<2>(sc, out, ck),
        (SceneKind::SimpleShear, _) => shear::<3>(sc, out, ck),
    }
}

fn plane_walls(bottom: f64, top: f64, v_top: f64) -> Vec<Wall> {
    vec![
        Wall::mirror(1, bottom, 1.0, 0.0),
        Wall::mirror(1, top, -1.0, v_top),
    ]
}

/// S2a: unconfined compression between frictionless platens.
fn unconfined<const D: usize>(
    sc: &Scene,
    out: Option<&Path>,
    ck: &mut Checkpointer,
) -> Result<RunResult, SphError> {
    let start = Instant::now();
    let u = sc.unconfined.clone().unwrap_or_default();
    let r = 0.5 * u.width_m;
    let pos = lattice(
        D,
        [-r, 0.0, -r],
        [r, u.height_m, r],
        sc.numerics.dx_m,
        |x| D == 2 || x[0] * x[0] + x[2] * x[2] < r * r,
    );
    let walls = plane_walls(0.0, u.height_m, -u.platen_speed_m_s);
    let (mut sim, mat, warnings) =
        build_sim::<D>(sc, u.phi, pos, Vector3::zeros(), walls, Periodic::default())?;
    let area0 = if D == 2 {
        u.width_m
    } else {
        std::f64::consts::PI * r * r
    };
    let rho_s = mat.rho_s();
    let phi_init = dg::mean_phi(&sim.p, rho_s);
    let y_init = fresh_yield(&mat, u.phi);
    let (fu, eu) = units(D);
    let mut series = Series::new(&[
        "time_s",
        "strain",
        &format!("axial_force_{fu}"),
        "nominal_stress_Pa",
        "platen_true_stress_Pa",
        "gauge_axial_stress_Pa",
        "mean_lateral_stress_Pa",
        "mean_phi",
        "max_vm_over_Y",
    ]);
    let mut plateau = Vec::new();
    let mut plateau_p = Vec::new();
    let mut f_acc = 0.0;
    let mut nacc = 0usize;
    type Loop = (
        SimState,
        crate::output::Series,
        Vec<f64>,
        Vec<f64>,
        f64,
        usize,
    );
    if let Some((st, s, a, b, f, n)) = ck.take_resume::<Loop>()? {
        ck.restore(&mut sim, st)?;
        (series, plateau, plateau_p, f_acc, nacc) = (s, a, b, f, n);
    }
    let mut snaps = snapshots(sc, out, "");
    snaps.begin(&sim)?;
    loop {
        checkpoint_if_due(ck, &sim, || {
            (state_of(&sim), &series, &plateau, &plateau_p, f_acc, nacc)
        })?;
        let info = sim.step()?;
        f_acc += 0.5 * (info.wall_force[1] - info.wall_force[0]);
        nacc += 1;
        let hcur = sim.walls[1].pos - sim.walls[0].pos;
        let strain = 1.0 - hcur / u.height_m;
        let done = strain >= u.strain_end || sim.steps >= step_limit(sc);
        if sim.steps.is_multiple_of(sc.output.series_every) || done {
            let f = f_acc / nacc as f64;
            (f_acc, nacc) = (0.0, 0);
            let vol = dg::volume(&sim.p);
            let true_stress = f * hcur / vol;
            let ms = gauge_stress(&sim.p, sim.walls[0].pos, sim.walls[1].pos);
            let axial = -ms[(1, 1)];
            series.push(vec![
                sim.t,
                strain,
                f,
                f / area0,
                true_stress,
                axial,
                -ms[(0, 0)],
                dg::mean_phi(&sim.p, rho_s),
                dg::max_yield_ratio(&sim.p, |_| true),
            ]);
            if strain >= u.plateau_from_strain {
                plateau.push(true_stress);
                plateau_p.push(axial);
            }
        }
        snaps.after_step(&sim)?;
        if done {
            break;
        }
    }
    snaps.end(&sim)?;
    // Plateau = volume-mean axial stress of the gauge section (the mirror-wall pair force
    // under-reads the traction by a few per cent at h = 1.3Δx; reported separately).
    let plateau_pa = mean(&plateau_p);
    let phi_end = dg::mean_phi(&sim.p, rho_s);
    let y_end = strengths_at(&mat, phi_end).map_or(y_init, |st| st.yield_y);
    // Plane strain raises the uniaxial plateau to 2Y/√3 (σ_zz = σ_yy/2 at plastic flow).
    let expected = if D == 2 {
        2.0 / 3f64.sqrt() * y_init
    } else {
        y_init
    };
    let e = dg::energies(&sim.p);
    let mut sum = common_summary(sc, &warnings);
    sum.insert("phi_initial".into(), json!(phi_init));
    sum.insert("phi_final_mean".into(), json!(dg::mean_phi(&sim.p, rho_s)));
    sum.insert("yield_stress_Pa".into(), json!(y_init));
    sum.insert("expected_plateau_stress_Pa".into(), json!(expected));
    sum.insert("plateau_stress_Pa".into(), json!(plateau_pa));
    sum.insert(
        "plateau_platen_true_stress_Pa".into(),
        json!(mean(&plateau)),
    );
    sum.insert("yield_stress_at_final_phi_Pa".into(), json!(y_end));
    sum.insert("plateau_over_expected".into(), json!(plateau_pa / expected));
    sum.insert("strain_end".into(), json!(u.strain_end));
    work_keys(&mut sum, eu, &e, &[]);
    Ok(finish_run(sc, &sim, sum, series, ck, start))
}

/// S1: die compaction by a piston in a periodic column (uniaxial strain).
fn die<const D: usize>(
    sc: &Scene,
    out: Option<&Path>,
    ck: &mut Checkpointer,
) -> Result<RunResult, SphError> {
    let start = Instant::now();
    let d = sc.die.clone().unwrap_or_default();
    let w = d.width_m;
    let pos = lattice(
        D,
        [0.0, 0.0, 0.0],
        [w, d.height_m, w],
        sc.numerics.dx_m,
        |_| true,
    );
    let walls = plane_walls(0.0, d.height_m, -d.piston_speed_m_s);
    let per = periodic_xz::<D>(w);
    let (mut sim, mat, warnings) = build_sim::<D>(sc, d.phi0, pos, Vector3::zeros(), walls, per)?;
    let rho_s = mat.rho_s();
    let area = if D == 2 { w } else { w * w };
    let mass = dg::total_mass(&sim.p);
    let phi_bar = |sim: &Sim<D>| mass / (rho_s * area * (sim.walls[1].pos - sim.walls[0].pos));
    let (fu, eu) = units(D);
    let mut series = Series::new(&[
        "time_s",
        "mean_phi",
        "piston_stress_Pa",
        "floor_stress_Pa",
        "lateral_stress_Pa",
        "mean_pressure_Pa",
        "expected_piston_stress_Pa",
        &format!("piston_force_{fu}"),
        "loading",
        "strain",
        "column_axial_stress_Pa",
        "column_pressure_Pa",
        "column_deviator_Pa",
        "yielded_fraction",
    ]);
    let expected = |phi: f64| {
        let st = strengths_at(&mat, phi).expect("scenes use the Sirono material");
        // continuum.md §3.2 S1: P = Σ + (2/3) Y once both limits are active.
        st.sigma + 2.0 / 3.0 * fresh_yield(&mat, phi)
    };
    let mut reports: Vec<Option<(f64, f64)>> = vec![None; d.report_phi.len()];
    let mut prev: Option<(f64, f64, f64)> = None;
    let mut loading = true;
    let mut residual_phi = None;
    let mut max_phi_reached: f64 = 0.0;
    let (mut fp_acc, mut ff_acc, mut nacc) = (0.0, 0.0, 0usize);
    type Loop = (
        SimState,
        crate::output::Series,
        Vec<Option<(f64, f64)>>,
        Option<(f64, f64, f64)>,
        bool,
        Option<f64>,
        f64,
        (f64, f64, usize),
    );
    if let Some((st, s, r, pr, l, res, mx, acc)) = ck.take_resume::<Loop>()? {
        ck.restore(&mut sim, st)?;
        (
            series,
            reports,
            prev,
            loading,
            residual_phi,
            max_phi_reached,
        ) = (s, r, pr, l, res, mx);
        (fp_acc, ff_acc, nacc) = acc;
    }
    let mut snaps = snapshots(sc, out, "");
    snaps.begin(&sim)?;
    loop {
        checkpoint_if_due(ck, &sim, || {
            (
                state_of(&sim),
                &series,
                &reports,
                prev,
                loading,
                residual_phi,
                max_phi_reached,
                (fp_acc, ff_acc, nacc),
            )
        })?;
        let info = sim.step()?;
        fp_acc += info.wall_force[1];
        ff_acc += -info.wall_force[0];
        nacc += 1;
        let phi = phi_bar(&sim);
        max_phi_reached = max_phi_reached.max(phi);
        let turning = loading && phi >= d.phi_target;
        let record = sim.steps.is_multiple_of(sc.output.series_every) || turning;
        if record {
            let fp = fp_acc / nacc as f64;
            let ff = ff_acc / nacc as f64;
            (fp_acc, ff_acc, nacc) = (0.0, 0.0, 0);
            let h = sim.walls[1].pos - sim.walls[0].pos;
            let ms = dg::mean_stress(&sim.p, |i| {
                let y = sim.p.x[i][1] - sim.walls[0].pos;
                y > h / 3.0 && y < 2.0 * h / 3.0
            });
            let lateral = -ms[(0, 0)];
            let mp = -ms.trace() / 3.0;
            // Whole-column volume means: in linear elasticity they follow the mean strain
            // exactly, whatever elastic waves run up and down the column.
            let col = dg::mean_stress(&sim.p, |_| true);
            let yielded = yielded_fraction(&sim.p);
            series.push(vec![
                sim.t,
                phi,
                fp / area,
                ff / area,
                lateral,
                mp,
                expected(phi),
                fp,
                if loading { 1.0 } else { 0.0 },
                1.0 - h / d.height_m,
                -col[(1, 1)],
                -col.trace() / 3.0,
                col[(0, 0)] - col[(1, 1)],
                yielded,
            ]);
            if loading {
                if let Some((phi0, p0, l0)) = prev {
                    for (k, &target) in d.report_phi.iter().enumerate() {
                        if reports[k].is_none() && phi0 < target && phi >= target {
                            let t = (target - phi0) / (phi - phi0);
                            reports[k] = Some((p0 + t * (fp / area - p0), l0 + t * (lateral - l0)));
                        }
                    }
                }
                prev = Some((phi, fp / area, lateral));
            } else if fp <= 0.0 && residual_phi.is_none() {
                residual_phi = Some(phi);
            }
        }
        snaps.after_step(&sim)?;
        if loading && phi >= d.phi_target {
            loading = false;
            sim.walls[1].vel = d.piston_speed_m_s;
            if !d.unload {
                break;
            }
        }
        if !loading && (residual_phi.is_some() || phi < d.phi0) {
            break;
        }
        if sim.steps >= step_limit(sc) {
            break;
        }
    }
    snaps.end(&sim)?;
    let e = dg::energies(&sim.p);
    let mut sum = common_summary(sc, &warnings);
    sum.insert("phi0".into(), json!(d.phi0));
    sum.insert("phi_max_reached".into(), json!(max_phi_reached));
    for (k, &target) in d.report_phi.iter().enumerate() {
        if let Some((p, l)) = reports[k] {
            sum.insert(format!("piston_stress_Pa_at_phi_{target}"), json!(p));
            sum.insert(format!("lateral_stress_Pa_at_phi_{target}"), json!(l));
            sum.insert(format!("lateral_over_piston_at_phi_{target}"), json!(l / p));
            sum.insert(
                format!("expected_piston_stress_Pa_at_phi_{target}"),
                json!(expected(target)),
            );
        }
    }
    if let Some(r) = residual_phi {
        sum.insert("residual_phi".into(), json!(r));
    }
    let extra = [
        ("compaction_work", e.compaction),
        ("wall_work", sim.wall_work),
    ];
    work_keys(&mut sum, eu, &e, &extra);
    Ok(finish_run(sc, &sim, sum, series, ck, start))
}

/// S2b: Brazilian disk (2D plane strain) between flat frictionless platens.
fn brazilian<const D: usize>(
    sc: &Scene,
    out: Option<&Path>,
    ck: &mut Checkpointer,
) -> Result<RunResult, SphError> {
    let start = Instant::now();
    let b = sc.brazilian.clone().unwrap_or_default();
    let r = 0.5 * b.diameter_m;
    let c = Vector3::new(0.0, r, 0.0);
    let pos = lattice(
        D,
        [-r, 0.0, 0.0],
        [r, 2.0 * r, 0.0],
        sc.numerics.dx_m,
        |x| (x - c).norm() < r,
    );
    let walls = plane_walls(0.0, 2.0 * r, -b.platen_speed_m_s);
    let (mut sim, mat, warnings) =
        build_sim::<D>(sc, b.phi, pos, Vector3::zeros(), walls, Periodic::default())?;
    let rho_s = mat.rho_s();
    let y0 = fresh_yield(&mat, b.phi);
    let rho0 = b.phi * rho_s;
    let centre = |sim: &Sim<D>, i: usize| (sim.p.x[i] - c).norm() < 0.15 * r;
    let mut series = Series::new(&[
        "time_s",
        "displacement_m",
        "load_N_per_m",
        "apparent_tensile_stress_Pa",
        "centre_vm_over_Y",
        "centre_sigma_xx_Pa",
        "centre_sigma_yy_Pa",
    ]);
    let mut peak: f64 = 0.0;
    let mut centre_yield: Option<f64> = None;
    let (mut f_acc, mut nacc) = (0.0, 0usize);
    type Loop = (
        SimState,
        crate::output::Series,
        f64,
        Option<f64>,
        f64,
        usize,
    );
    if let Some((st, s, pk, cy, f, n)) = ck.take_resume::<Loop>()? {
        ck.restore(&mut sim, st)?;
        (series, peak, centre_yield, f_acc, nacc) = (s, pk, cy, f, n);
    }
    let mut snaps = snapshots(sc, out, "");
    snaps.begin(&sim)?;
    loop {
        checkpoint_if_due(ck, &sim, || {
            (state_of(&sim), &series, peak, centre_yield, f_acc, nacc)
        })?;
        let info = sim.step()?;
        f_acc += 0.5 * (info.wall_force[1] - info.wall_force[0]);
        nacc += 1;
        let disp = 2.0 * r - (sim.walls[1].pos - sim.walls[0].pos);
        let done = disp >= b.displacement_end * b.diameter_m || sim.steps >= step_limit(sc);
        if sim.steps.is_multiple_of(sc.output.series_every) || done {
            let f = f_acc / nacc as f64;
            (f_acc, nacc) = (0.0, 0);
            peak = peak.max(f);
            let ratio = dg::max_yield_ratio(&sim.p, |i| centre(&sim, i));
            let ms = dg::mean_stress(&sim.p, |i| centre(&sim, i));
            if centre_yield.is_none() && ratio >= 0.999 {
                centre_yield = Some(f);
            }
            series.push(vec![
                sim.t,
                disp,
                f,
                2.0 * f / (std::f64::consts::PI * b.diameter_m),
                ratio,
                ms[(0, 0)],
                ms[(1, 1)],
            ]);
        }
        snaps.after_step(&sim)?;
        if done {
            break;
        }
    }
    snaps.end(&sim)?;
    // Failure pattern: plastic strain at the centre versus under the platens.
    let mean_eps = |sel: &dyn Fn(usize) -> bool| {
        let v: Vec<f64> = (0..sim.p.n_free)
            .filter(|&i| sel(i))
            .map(|i| sim.p.eps_p[i])
            .collect();
        mean(&v)
    };
    let eps_centre = mean_eps(&|i| centre(&sim, i));
    let eps_platen = mean_eps(&|i| ((sim.p.x[i] - c)[1]).abs() > 0.8 * r);
    let eps_axis = mean_eps(&|i| (sim.p.x[i][0]).abs() < 0.1 * r);
    let eps_all = mean_eps(&|_| true);
    let n_tension = (0..sim.p.n_free)
        .filter(|&i| sim.p.hist[i].rho_cm < rho0)
        .count();
    let mode = if eps_centre > 0.0 && eps_axis > 2.0 * eps_all {
        "central split (plastic zone along the loaded diameter)"
    } else if eps_platen > 2.0 * eps_centre {
        "shear under the platens"
    } else {
        "distributed shear"
    };
    let pd = std::f64::consts::PI * b.diameter_m;
    // Plane strain, ν = 2/7: √(3J2) = 3.49 · 2F/(πD) at the centre (continuum.md §3.2 S2).
    let factor = {
        let nu = 2.0 / 7.0;
        let (sx, sy): (f64, f64) = (1.0, -3.0);
        let sz = nu * (sx + sy);
        let m = (sx + sy + sz) / 3.0;
        let (a, bb, cc) = (sx - m, sy - m, sz - m);
        (1.5 * (a * a + bb * bb + cc * cc)).sqrt()
    };
    let mut sum = common_summary(sc, &warnings);
    sum.insert("phi".into(), json!(b.phi));
    sum.insert("yield_stress_Pa".into(), json!(y0));
    sum.insert("peak_load_N_per_m".into(), json!(peak));
    sum.insert(
        "apparent_tensile_strength_at_peak_Pa".into(),
        json!(2.0 * peak / pd),
    );
    if let Some(f) = centre_yield {
        sum.insert("centre_yield_load_N_per_m".into(), json!(f));
        sum.insert("apparent_tensile_strength_Pa".into(), json!(2.0 * f / pd));
    }
    sum.insert(
        "expected_apparent_tensile_strength_Pa".into(),
        json!(y0 / factor),
    );
    let tensile = strengths_at(&mat, b.phi).map_or(f64::NAN, |st| st.tensile);
    sum.insert("tensile_strength_Pa".into(), json!(tensile));
    sum.insert("failure_mode".into(), json!(mode));
    sum.insert("plastic_strain_centre".into(), json!(eps_centre));
    sum.insert("plastic_strain_platens".into(), json!(eps_platen));
    sum.insert("tension_yielded_particles".into(), json!(n_tension));
    Ok(finish_run(sc, &sim, sum, series, ck, start))
}

/// S3: aggregate (sphere in 3D, disk in 2D) hitting a rigid mirror wall.
fn impact<const D: usize>(
    sc: &Scene,
    out: Option<&Path>,
    ck: &mut Checkpointer,
) -> Result<RunResult, SphError> {
    let start = Instant::now();
    let spec = sc.impact.clone().unwrap_or_default();
    let r = 0.5 * spec.diameter_m;
    let dx = sc.numerics.dx_m;
    let support = 2.0 * sc.numerics.h_over_dx * dx;
    let (fu, eu) = units(D);
    let mut sum = Map::new();
    let mut series = Series::new(&[
        "case",
        "time_s",
        "com_y_m",
        "com_vy_m_s",
        &format!("wall_force_{fu}"),
        "contact_radius_m",
        "height_m",
        "max_phi",
        &format!("kinetic_{eu}"),
        &format!("av_heat_{eu}"),
        &format!("plastic_deviatoric_{eu}"),
        &format!("compaction_{eu}"),
    ]);
    let mut all_warnings = Vec::new();
    // Steps of the cases before this one (the checkpoint counts steps over all cases).
    let mut steps_before = 0u64;
    type Locals = (Option<f64>, Option<f64>, f64, f64, f64);
    type Loop = (
        u64,
        u64,
        SimState,
        Locals,
        String,
        Vec<String>,
        crate::output::Series,
    );
    let mut resume = ck.take_resume::<Loop>()?;
    let first_case = resume.as_ref().map_or(0, |r| r.0 as usize);
    let json_err = |e: serde_json::Error| SphError::Material(format!("summary JSON: {e}"));
    for (ci, case) in spec.cases.iter().enumerate() {
        if ci < first_case {
            continue; // finished before the checkpoint: its results are in `sum`
        }
        let c = Vector3::new(0.0, r + support, 0.0);
        let pos = lattice(D, [-r, support, -r], [r, support + 2.0 * r, r], dx, |x| {
            (x - c).norm() < r
        });
        let walls = vec![Wall::mirror(1, 0.0, 1.0, 0.0)];
        let v0 = Vector3::new(0.0, -case.speed_m_s, 0.0);
        let (mut sim, mat, warnings) =
            build_sim::<D>(sc, case.phi, pos, v0, walls, Periodic::default())?;
        all_warnings.extend(warnings);
        let rho_s = mat.rho_s();
        let rho0 = case.phi * rho_s;
        let resp = mat.eval(rho0, &mat.fresh(rho0));
        // Hertz contact time of a sphere on a rigid plane, 2.87 (m²/(R E*² v))^(1/5)
        // (Johnson 1985, Contact Mechanics §11.4), as the time scale of the stop criterion.
        let k = resp.eos.k;
        let e_mod = 9.0 * k * resp.mu / (3.0 * k + resp.mu);
        let nu = (3.0 * k - 2.0 * resp.mu) / (2.0 * (3.0 * k + resp.mu));
        let e_star = e_mod / (1.0 - nu * nu);
        let mass = dg::total_mass(&sim.p);
        let m3 = rho0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let t_c = 2.87 * (m3 * m3 / (r * e_star * e_star * case.speed_m_s)).powf(0.2);
        let ke_in = 0.5 * mass * case.speed_m_s * case.speed_m_s;
        let mut t_contact: Option<f64> = None;
        let mut t_release: Option<f64> = None;
        let mut a_max: f64 = 0.0;
        let mut min_height = f64::INFINITY;
        let mut max_force: f64 = 0.0;
        let tag = format!("_case{ci}");
        let stop_reason;
        if let Some((_, before, st, locals, js, w, s)) = resume.take() {
            ck.restore(&mut sim, st)?;
            (t_contact, t_release, a_max, min_height, max_force) = locals;
            sum = serde_json::from_str(&js).map_err(json_err)?;
            (all_warnings, series, steps_before) = (w, s, before);
        }
        let mut snaps = snapshots(sc, out, &tag);
        snaps.begin(&sim)?;
        loop {
            let step = steps_before + sim.steps;
            ck.heartbeat(step, sim.t);
            if let Some(stop) = ck.due(step) {
                let payload = (
                    ci as u64,
                    steps_before,
                    state_of(&sim),
                    (t_contact, t_release, a_max, min_height, max_force),
                    serde_json::to_string(&sum).map_err(json_err)?,
                    &all_warnings,
                    &series,
                );
                ck.save(&payload, step, sim.t, stop)?;
            }
            let info = sim.step()?;
            let fw = -info.wall_force[0];
            max_force = max_force.max(fw);
            let in_contact = fw != 0.0;
            if in_contact && t_contact.is_none() {
                t_contact = Some(sim.t);
            }
            let (xc, vc) = dg::com(&sim.p);
            let n = sim.p.n_free;
            let ymin = (0..n).map(|i| sim.p.x[i][1]).fold(f64::INFINITY, f64::min);
            let ymax = (0..n)
                .map(|i| sim.p.x[i][1])
                .fold(f64::NEG_INFINITY, f64::max);
            min_height = min_height.min(ymax - ymin);
            let a = (0..n)
                .filter(|&i| sim.p.x[i][1] < sim.walls[0].pos + dx)
                .map(|i| {
                    let d = sim.p.x[i] - xc;
                    (d[0] * d[0] + d[2] * d[2]).sqrt() + 0.5 * dx
                })
                .fold(0.0, f64::max);
            a_max = a_max.max(a);
            if t_contact.is_some() && !in_contact && t_release.is_none() && vc[1] > 0.0 {
                t_release = Some(sim.t);
            }
            if in_contact {
                t_release = None;
            }
            if sim.steps.is_multiple_of(sc.output.series_every) {
                let e = dg::energies(&sim.p);
                let max_phi = (0..n).map(|i| sim.p.rho[i]).fold(0.0, f64::max) / rho_s;
                series.push(vec![
                    ci as f64,
                    sim.t,
                    xc[1],
                    vc[1],
                    fw,
                    a,
                    ymax - ymin,
                    max_phi,
                    e.kinetic,
                    e.av_heat,
                    e.plastic_deviatoric,
                    e.compaction,
                ]);
            }
            snaps.after_step(&sim)?;
            // Separated by more than one support: the bounce is over.
            if t_release.is_some() && ymin - sim.walls[0].pos > support {
                stop_reason = "separated";
                break;
            }
            if let Some(t0) = t_contact
                && sim.t - t0 > spec.contact_times * t_c
            {
                stop_reason = "time limit (contact times)";
                break;
            }
            if sim.t > 10.0 * (support / case.speed_m_s + spec.contact_times * t_c) {
                stop_reason = "time limit";
                break;
            }
            if sim.steps >= step_limit(sc) {
                stop_reason = "step limit";
                break;
            }
        }
        snaps.end(&sim)?;
        steps_before += sim.steps;
        let (_, vc) = dg::com(&sim.p);
        let e = dg::energies(&sim.p);
        let restitution = (vc[1] / case.speed_m_s).max(0.0);
        let bounced = stop_reason == "separated";
        let groups = dg::fof_masses(&sim.p, support, D, &Periodic::default());
        let n = sim.p.n_free;
        let ymin = (0..n).map(|i| sim.p.x[i][1]).fold(f64::INFINITY, f64::min);
        let depth = (0..n)
            .filter(|&i| sim.p.rho[i] > 1.05 * rho0)
            .map(|i| sim.p.x[i][1] - ymin + 0.5 * dx)
            .fold(0.0, f64::max);
        let max_phi = (0..n).map(|i| sim.p.rho[i]).fold(0.0, f64::max) / rho_s;
        let sfx = format!("_phi_{}_v_{}", case.phi, case.speed_m_s);
        let mut put = |k: &str, v: Value| {
            sum.insert(format!("{k}{sfx}"), v);
        };
        put("restitution", json!(restitution));
        put("bounced", json!(bounced));
        put("stop_reason", json!(stop_reason));
        put("contact_radius_max_m", json!(a_max));
        put("flattening", json!(1.0 - min_height / spec.diameter_m));
        put("max_phi", json!(max_phi));
        put("compaction_depth_m", json!(depth));
        put(&format!("max_wall_force_{fu}"), json!(max_force));
        put(
            "contact_time_s",
            json!(t_release.or(Some(sim.t)).zip(t_contact).map(|(a, b)| a - b)),
        );
        put("hertz_time_estimate_s", json!(t_c));
        put(&format!("kinetic_in_{eu}"), json!(ke_in));
        put(&format!("kinetic_out_{eu}"), json!(e.kinetic));
        // Σ m u: the work of the stress (elastic energy, plastic and compaction work,
        // artificial stress) and the AV heat together; with a resting mirror wall,
        // kinetic_in = kinetic_out + internal up to the integration and ghost errors.
        put(&format!("internal_{eu}"), json!(e.internal));
        put(&format!("av_heat_{eu}"), json!(e.av_heat));
        put(
            &format!("plastic_deviatoric_{eu}"),
            json!(e.plastic_deviatoric),
        );
        put(&format!("compaction_{eu}"), json!(e.compaction));
        put(
            "largest_fragment_mass_fraction",
            json!(groups.first().copied().unwrap_or(0.0) / mass),
        );
        put(
            "second_fragment_mass_fraction",
            json!(groups.get(1).copied().unwrap_or(0.0) / mass),
        );
        put("fragments", json!(groups.len()));
        put("particles", json!(n));
        put("steps", json!(sim.steps));
    }
    // The per-case keys carry a case suffix: none of them is a common key.
    sum.extend(common_summary(sc, &all_warnings));
    sum.insert(
        "wall_seconds".into(),
        json!(ck.wall_before() + start.elapsed().as_secs_f64()),
    );
    Ok(RunResult {
        summary: sum,
        series,
        // One simulation per case: no single final state.
        final_state: None,
    })
}

/// T10: constant-volume simple shear of a periodic layer between driven no-slip plates
/// (continuum.md §5 T10). The plates stay at fixed height (constant volume), the top one moves
/// at +v and the bottom one at −v along x; the initial velocity is the linear profile, so the
/// run starts without a shear wave. Under von Mises the plateau shear traction is the
/// pure-shear yield stress k = Y/√3.
fn shear<const D: usize>(
    sc: &Scene,
    out: Option<&Path>,
    ck: &mut Checkpointer,
) -> Result<RunResult, SphError> {
    let start = Instant::now();
    let sh = sc.shear.clone().unwrap_or_default();
    let (w, hgt, v) = (sh.width_m, sh.height_m, sh.plate_speed_m_s);
    let pos = lattice(D, [0.0; 3], [w, hgt, w], sc.numerics.dx_m, |_| true);
    let walls = vec![
        Wall::no_slip(1, 0.0, 1.0, Vector3::new(-v, 0.0, 0.0)),
        Wall::no_slip(1, hgt, -1.0, Vector3::new(v, 0.0, 0.0)),
    ];
    let per = periodic_xz::<D>(w);
    let (mut sim, mat, warnings) = build_sim::<D>(sc, sh.phi, pos, Vector3::zeros(), walls, per)?;
    let gdot = 2.0 * v / hgt;
    for i in 0..sim.p.n_free {
        sim.p.v[i][0] = gdot * (sim.p.x[i][1] - 0.5 * hgt);
    }
    let rho_s = mat.rho_s();
    let area = if D == 2 { w } else { w * w };
    let st0 = strengths_at(&mat, sh.phi).expect("scenes use the Sirono material");
    let (fu, eu) = units(D);
    let mut series = Series::new(&[
        "time_s",
        "shear_strain",
        "wall_shear_stress_Pa",
        "gauge_shear_stress_Pa",
        "gauge_normal_stress_yy_Pa",
        "mean_pressure_Pa",
        "mean_phi",
        "yielded_fraction",
        &format!("top_wall_force_x_{fu}"),
    ]);
    let mut plateau_gauge = Vec::new();
    let mut plateau_wall = Vec::new();
    let (mut f_acc, mut ft_acc, mut nacc) = (0.0, 0.0, 0usize);
    type Loop = (
        SimState,
        crate::output::Series,
        Vec<f64>,
        Vec<f64>,
        (f64, f64, usize),
    );
    if let Some((st, s, g, w, acc)) = ck.take_resume::<Loop>()? {
        ck.restore(&mut sim, st)?;
        (series, plateau_gauge, plateau_wall) = (s, g, w);
        (f_acc, ft_acc, nacc) = acc;
    }
    let mut snaps = snapshots(sc, out, "");
    snaps.begin(&sim)?;
    loop {
        checkpoint_if_due(ck, &sim, || {
            (
                state_of(&sim),
                &series,
                &plateau_gauge,
                &plateau_wall,
                (f_acc, ft_acc, nacc),
            )
        })?;
        let info = sim.step()?;
        // Force of the material on the bottom wall is +τA, on the top wall −τA along x.
        f_acc += 0.5 * (info.wall_force_vec[0][0] - info.wall_force_vec[1][0]);
        ft_acc += info.wall_force_vec[1][0];
        nacc += 1;
        let gamma = gdot * sim.t;
        let done = gamma >= sh.strain_end || sim.steps >= step_limit(sc);
        if sim.steps.is_multiple_of(sc.output.series_every) || done {
            let tau_wall = f_acc / nacc as f64 / area;
            let ft = ft_acc / nacc as f64;
            (f_acc, ft_acc, nacc) = (0.0, 0.0, 0);
            // The plates stay at y = 0 and y = hgt.
            let ms = gauge_stress(&sim.p, 0.0, hgt);
            let all = dg::mean_stress(&sim.p, |_| true);
            let yielded = yielded_fraction(&sim.p);
            series.push(vec![
                sim.t,
                gamma,
                tau_wall,
                ms[(0, 1)],
                ms[(1, 1)],
                -all.trace() / 3.0,
                dg::mean_phi(&sim.p, rho_s),
                yielded,
                ft,
            ]);
            if gamma >= sh.plateau_from_strain {
                plateau_gauge.push(ms[(0, 1)]);
                plateau_wall.push(tau_wall);
            }
        }
        snaps.after_step(&sim)?;
        if done {
            break;
        }
    }
    snaps.end(&sim)?;
    let expected = st0.yield_y / 3f64.sqrt();
    let e = dg::energies(&sim.p);
    let mut sum = common_summary(sc, &warnings);
    sum.insert("wall_kind".into(), json!(WallKind::NoSlip));
    sum.insert("phi".into(), json!(sh.phi));
    sum.insert("yield_stress_Pa".into(), json!(st0.yield_y));
    sum.insert(
        "shear_strength_md_Pa".into(),
        json!(dustcal_calibration::laws::shear_md_pa(sh.phi)),
    );
    // Von Mises: the pure-shear yield stress is Y/√3 (continuum.md §1.5).
    sum.insert("expected_plateau_shear_stress_Pa".into(), json!(expected));
    sum.insert(
        "plateau_shear_stress_Pa".into(),
        json!(mean(&plateau_gauge)),
    );
    sum.insert(
        "plateau_wall_shear_stress_Pa".into(),
        json!(mean(&plateau_wall)),
    );
    sum.insert(
        "plateau_over_expected".into(),
        json!(mean(&plateau_gauge) / expected),
    );
    sum.insert("shear_rate_per_s".into(), json!(gdot));
    sum.insert("strain_end".into(), json!(sh.strain_end));
    sum.insert("phi_final_mean".into(), json!(dg::mean_phi(&sim.p, rho_s)));
    work_keys(&mut sum, eu, &e, &[("wall_work", sim.wall_work)]);
    Ok(finish_run(sc, &sim, sum, series, ck, start))
}
