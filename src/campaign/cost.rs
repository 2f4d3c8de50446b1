//! The expected cost of a run before it runs: grains × steps at a measured rate. Good to a
//! factor of two or so (the grain count of a sliced cake is estimated from its φ label, an
//! early stop shortens a pull), which is what a batch scheduler's time and memory requests
//! need; the requests add a margin.

use crate::generate::GeneratorSpec;
use crate::generate::rbd::deposit_grains;
use crate::material::{CM_PER_UM, Material};
use crate::scene::{Experiment, Scene};

/// Grain-steps per second of one run on one core, measured here with two runs side by side
/// on the quick sweeps (`reports/quick`: 2.9–3.3·10⁶ on 700–3 300-grain cakes).
pub const DEFAULT_RATE: f64 = 3.0e6;

/// Grain radius [µm].
fn radius_um(m: &Material) -> f64 {
    m.radius / CM_PER_UM
}

/// Volume of one grain [µm³].
fn grain_volume_um3(m: &Material) -> f64 {
    let r = radius_um(m);
    4.0 / 3.0 * std::f64::consts::PI * r * r * r
}

/// The expected grains and the grain-steps of a sample build (static compaction moves walls).
fn sample(g: &GeneratorSpec, m: &Material, phi_label: f64, dt: f64) -> (f64, f64) {
    let vp = grain_volume_um3(m);
    let built = built_grains(g, m);
    match g {
        // A slice keeps what lies inside it: RBD at its bulk φ, BAM at the φ label.
        GeneratorSpec::Rbd {
            slice_um: Some(s), ..
        } => (
            built.min(deposit_grains(radius_um(m), s[0], s[1], s[2])),
            0.0,
        ),
        GeneratorSpec::Bam {
            slice_um: Some(s), ..
        } => ((phi_label * s[0] * s[1] * s[2] / vp).min(built), 0.0),
        GeneratorSpec::Compaction(c) => {
            let (n, _) = sample(&c.base, m, 0.15, dt);
            // The walls close from φ ≈ 0.15 to the last target: each travels about a third
            // of the cake's edge times (1 − (0.15/φ)^(1/3)) at the wall speed.
            let target = c.targets_phi.iter().copied().fold(0.15, f64::max);
            let edge_um = (n * vp / 0.15).cbrt();
            let travel_cm = edge_um * (1.0 - (0.15 / target).cbrt()) * CM_PER_UM;
            let steps = travel_cm / c.wall_speed_cm_s.max(1e-9) / dt;
            (n, n * steps)
        }
        GeneratorSpec::Relax(r) => sample(&r.base, m, phi_label, dt),
        _ => (built, 0.0),
    }
}

/// The grains a sample build holds before any slice: RBD at its bulk φ over the footprint
/// and height, BAM its particle count, a lattice its sites at the occupancy. What the
/// build's memory and time scale with.
pub fn built_grains(g: &GeneratorSpec, m: &Material) -> f64 {
    match g {
        GeneratorSpec::Rbd {
            particles,
            footprint_x_um,
            footprint_z_um,
            height_um,
            ..
        } => particles.map(|n| n as f64).unwrap_or_else(|| {
            deposit_grains(
                radius_um(m),
                *footprint_x_um,
                *footprint_z_um,
                height_um.unwrap_or(10.0),
            )
        }),
        GeneratorSpec::Bam { particles, .. } => *particles as f64,
        GeneratorSpec::Lattice {
            size_um,
            occupancy,
            target_phi,
            ..
        } => {
            let phi = target_phi.unwrap_or(0.74 * occupancy.unwrap_or(1.0));
            phi * size_um[0] * size_um[1] * size_um[2] / grain_volume_um3(m)
        }
        GeneratorSpec::Compaction(c) => built_grains(&c.base, m),
        GeneratorSpec::Relax(r) => built_grains(&r.base, m),
        GeneratorSpec::Import { .. } | GeneratorSpec::Load { .. } => 1000.0,
    }
}

/// Expected grains, grain-steps (sample build included) and memory [MB] of a run.
pub fn estimate(scene: &Scene, phi_label: f64) -> (f64, f64, f64) {
    let Ok(m) = Material::new(scene.material.clone()) else {
        return (0.0, 0.0, 200.0);
    };
    let dt = scene.integrator.dt_fraction * m.sliding_period;
    let r_um = radius_um(&m);
    let (n, build) = scene
        .sample
        .as_ref()
        .map(|g| sample(g, &m, phi_label.max(0.1), dt))
        .unwrap_or((2.0, 0.0));
    let push = |p: &crate::experiment::Push| {
        let d_um = p
            .distance_radii
            .unwrap_or(if phi_label < 0.2 { 1.0 } else { 0.5 })
            * r_um;
        d_um * CM_PER_UM / p.speed_cm_s.max(1e-9) / dt + p.hold_steps as f64
    };
    let steps = match &scene.experiment {
        Experiment::Tensile(t) => {
            push(&t.push)
                + (t.pull_distance_um + t.pull_ramp_um) * CM_PER_UM
                    / t.pull_speed_cm_s.max(1e-9)
                    / dt
        }
        Experiment::Shear(s) => {
            push(&s.push)
                + s.steps.map(|k| k as f64).unwrap_or(
                    (s.shear_distance_um + s.shear_ramp_um) * CM_PER_UM
                        / s.shear_speed_cm_s.max(1e-9)
                        / dt,
                )
        }
        Experiment::Compression(c) => {
            // The top wall travels from the deposit's height at φ ≈ 0.15 to φ_stop.
            let h_um = match scene.sample.as_ref() {
                Some(GeneratorSpec::Rbd {
                    footprint_x_um,
                    footprint_z_um,
                    ..
                }) => n * grain_volume_um3(&m) / (0.15 * footprint_x_um * footprint_z_um),
                _ => (n * grain_volume_um3(&m) / 0.15).cbrt(),
            };
            h_um * (1.0 - 0.15 / c.phi_stop.max(0.16)) * CM_PER_UM
                / c.wall_speed_cm_s.max(1e-9)
                / dt
        }
        Experiment::Free { steps, .. } => *steps as f64,
        _ => 0.0,
    };
    // Resident memory: about 1 kB per grain (the engine's state, contacts and lists) plus
    // the series and the binary.
    // The build holds the unsliced sample.
    let held = scene
        .sample
        .as_ref()
        .map_or(n, |g| built_grains(g, &m).max(n));
    let mem_mb = 64.0 + held * 2.0e-3;
    (n, n * steps + build, mem_mb)
}
