//! Strength experiments on a sample: tensile ([P] §4.1; model.md §7.2), shear ([P] §5.1;
//! model.md §7.3) and compression (Σ(φ); model.md §7.4), the box fitting they share and
//! the strength extraction. Choices where the spec is open are listed in
//! `docs/experiments.md`.

pub mod bench;
pub mod compression;
pub(crate) mod free;
pub(crate) mod pair_pulloff;
pub(crate) mod plates;
pub mod precompact;
pub mod shear;
pub mod strength;
pub mod tensile;

use std::path::Path;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::engine::Simulation;
use crate::engine::box_walls::{BOTTOM, TOP};
use crate::error::{InputError, RunError};
use crate::material::CM_PER_UM;
use crate::output::{Series, Summary};

pub use bench::BenchParams;
pub use compression::CompressionParams;
pub use precompact::Precompact;
pub use shear::ShearParams;
pub use strength::PlateChoice;
pub use tensile::TensileParams;

type V3 = Vector3<f64>;

/// What an experiment hands back to the scene runner.
#[derive(Debug, Default)]
pub struct Outcome {
    pub summary: Summary,
    pub series: Series,
    /// Extra tables: (file name, table, header comment).
    pub tables: Vec<(String, Series, String)>,
}

/// How the push distance is split between the plates (model.md §10.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PushMode {
    /// Each plate moves the push distance (the original code; the gap closes by twice it).
    #[default]
    PerWall,
    /// The gap closes by the push distance (each plate moves half).
    Total,
}

/// The push phase that fixes the plates to the sample ([P] §4.1; model.md §7.2 step 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Push {
    /// Push distance in grain radii; default 1 for φ < 0.2 and 0.5 above ([P] §4.1).
    pub distance_radii: Option<f64>,
    pub mode: PushMode,
    /// Plate speed while pushing [cm s⁻¹] (the original hard-codes 1).
    pub speed_cm_s: f64,
    /// Steps to hold the plates still after the push, before the contact reset.
    pub hold_steps: u64,
}

impl Default for Push {
    fn default() -> Self {
        Self {
            distance_radii: None,
            mode: PushMode::PerWall,
            speed_cm_s: 1.0,
            hold_steps: 0,
        }
    }
}

impl Push {
    /// Distance each plate moves [cm] for a sample of filling factor `phi`.
    pub fn per_wall(&self, phi: f64, radius: f64) -> f64 {
        // [P] §4.1: 1 r below φ = 0.2, 0.5 r above.
        let d = self
            .distance_radii
            .unwrap_or(if phi < 0.2 { 1.0 } else { 0.5 })
            * radius;
        match self.mode {
            PushMode::PerWall => d,
            PushMode::Total => 0.5 * d,
        }
    }

    /// Steps the push phase takes at Δt = `dt` (travel `per_wall` [cm], then the hold).
    pub fn estimated_steps(&self, per_wall: f64, dt: f64) -> u64 {
        (per_wall / (self.speed_cm_s * dt)).round() as u64 + self.hold_steps
    }

    pub fn validate(&self, key: &str) -> Result<(), InputError> {
        if let Some(d) = self.distance_radii
            && !(d.is_finite() && d >= 0.0)
        {
            return Err(InputError::invalid(
                format!("{key}.distance_radii"),
                "must be a non-negative number of grain radii (paper: 1 for φ < 0.2, 0.5–0.1 above)",
            ));
        }
        if !(self.speed_cm_s.is_finite() && self.speed_cm_s > 0.0) {
            return Err(InputError::invalid(
                format!("{key}.speed_cm_s"),
                "must be a positive plate speed in cm/s (the original uses 1)",
            ));
        }
        Ok(())
    }
}

/// What a resumable experiment sees besides the simulation.
pub struct Cx<'a> {
    /// The scene's name (`[scene] name`).
    pub name: &'a str,
    /// The scene's seed (`[scene] seed`).
    pub seed: u64,
    /// Steps between two series rows (`[output] series_every`).
    pub series_every: u64,
    /// Output directory (experiments that write files mid-run, e.g. samples at given φ).
    pub out: &'a Path,
    /// Wall time of the run so far, over all its resumed parts [s].
    pub wall_seconds: f64,
}

impl Cx<'_> {
    /// The summary keys every run shares, after `steps` steps of `sim`.
    pub fn base_summary(&self, sim: &Simulation, steps: u64) -> Summary {
        base_summary(self.name, self.seed, sim, steps, self.wall_seconds)
    }
}

/// Common summary keys of every run: scene name and seed, grains, steps, Δt, wall time
/// [s] and throughput, effects, version and build, threads, contacts and n_c.
pub fn base_summary(name: &str, seed: u64, sim: &Simulation, steps: u64, wall: f64) -> Summary {
    let mut s = Summary::default();
    s.set("scene", name.to_string());
    s.set("seed", seed);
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
    s.set("dustcal_version", env!("CARGO_PKG_VERSION"));
    s.set("build_fingerprint", crate::checkpoint::build_fingerprint());
    s.set("threads", rayon::current_num_threads() as u64);
    s.set("contacts", sim.contacts() as u64);
    s.set("coordination_number", sim.coordination_number());
    s
}

/// Isotropic random velocities of magnitude `speed` [cm s⁻¹], net momentum removed; each
/// experiment salts the scene's seed with its own constant (`rng_seed`).
pub(crate) fn random_velocities(n: usize, speed: f64, rng_seed: u64) -> Vec<V3> {
    let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
    let mut vel: Vec<V3> = (0..n)
        .map(|_| {
            // Uniform on the sphere: cos θ uniform in [−1, 1], φ uniform in [0, 2π).
            let cos_t: f64 = rng.random_range(-1.0..1.0);
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let sin_t = (1.0 - cos_t * cos_t).sqrt();
            speed * V3::new(sin_t * phi.cos(), sin_t * phi.sin(), cos_t)
        })
        .collect();
    let mean = vel.iter().fold(V3::zeros(), |a, v| a + v) / n.max(1) as f64;
    vel.iter_mut().for_each(|v| *v -= mean);
    vel
}

/// A resumable experiment: all of its loop state lives in the (serialisable) driver, the
/// rest in the [`Simulation`], so that the pair (driver, simulation) saved between two
/// calls of `advance` continues bit for bit (`docs/checkpoints.md`).
pub trait Driver: Serialize + DeserializeOwned {
    /// Does one time step (plus the instantaneous phase changes around it); `false` when
    /// the experiment is finished (no step done).
    fn advance(&mut self, sim: &mut Simulation, cx: &Cx) -> Result<bool, RunError>;
    /// Current estimate of the total steps (progress bars).
    fn estimate(&self) -> u64;
    /// The results, once `advance` returned `false`.
    fn finish(self, sim: &Simulation, cx: &Cx) -> Result<Outcome, RunError>;
}

/// The push phase ([P] §4.1; model.md §7.2 step 1) as resumable state: the bottom plate
/// moves up and the top plate down by `per_wall` each at `speed`, then both hold still for
/// `hold` steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct PushPhase {
    travel: u64,
    hold: u64,
    done: u64,
}

impl PushPhase {
    /// Sets the plate velocities; `per_wall` [cm], `speed` [cm s⁻¹].
    pub(crate) fn start(sim: &mut Simulation, per_wall: f64, speed: f64, hold: u64) -> Self {
        let travel = (per_wall / (speed * sim.dt)).round() as u64;
        if travel > 0 {
            // The speed is trimmed so that each plate moves exactly `per_wall`.
            let v = per_wall / (travel as f64 * sim.dt);
            sim.walls[BOTTOM].velocity = V3::new(0.0, v, 0.0);
            sim.walls[TOP].velocity = V3::new(0.0, -v, 0.0);
        } else {
            Self::stop_walls(sim);
        }
        Self {
            travel,
            hold,
            done: 0,
        }
    }

    fn stop_walls(sim: &mut Simulation) {
        for w in sim.walls.iter_mut() {
            w.velocity = V3::zeros();
        }
    }

    /// Steps of the whole phase (travel + hold).
    pub(crate) fn steps(&self) -> u64 {
        self.travel + self.hold
    }

    pub(crate) fn finished(&self) -> bool {
        self.done >= self.steps()
    }

    /// One step; the plates stop after the last travel step.
    pub(crate) fn step(&mut self, sim: &mut Simulation) -> Result<(), RunError> {
        sim.step()?;
        self.done += 1;
        if self.done == self.travel {
            Self::stop_walls(sim);
        }
        Ok(())
    }
}

/// Validates the plate-force averaging window and the peak smoothing width shared by the
/// tensile and shear tests.
pub(crate) fn validate_averaging(
    window_steps: u64,
    peak_smoothing_um: f64,
) -> Result<(), InputError> {
    if window_steps == 0 {
        return Err(InputError::invalid(
            "experiment.window_steps",
            "must be at least 1 step",
        ));
    }
    if !(peak_smoothing_um.is_finite() && peak_smoothing_um >= 0.0) {
        return Err(InputError::invalid(
            "experiment.peak_smoothing_um",
            "must be a non-negative width in µm (0 = no smoothing)",
        ));
    }
    Ok(())
}

/// Checks a positive finite quantity.
pub(crate) fn positive(key: &str, v: f64, fix: &str) -> Result<(), InputError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(InputError::invalid(
            key,
            format!("{v} is not allowed: {fix}"),
        ))
    }
}

/// µm from cm.
pub(crate) fn um(x: f64) -> f64 {
    x / CM_PER_UM
}

/// Dissipated energy columns of the ledger (F_c δ_c units, relative to a baseline).
pub(crate) const DISSIPATION_COLUMNS: [&str; 9] = [
    "dissipated_rolling_FcDc",
    "dissipated_sliding_FcDc",
    "dissipated_twisting_FcDc",
    "dissipated_damping_FcDc",
    "dissipated_contact_FcDc",
    "dissipated_wall_FcDc",
    "dissipated_total_FcDc",
    "external_work_FcDc",
    "glue_work_FcDc",
];

/// The ledger's dissipation channels [erg], in the order of [`DISSIPATION_COLUMNS`].
pub(crate) fn dissipation(l: &crate::engine::ledger::Ledger) -> [f64; 9] {
    [
        l.dissipated_rolling,
        l.dissipated_sliding,
        l.dissipated_twisting,
        l.dissipated_damping,
        l.dissipated_contact,
        l.dissipated_wall,
        l.dissipated(),
        l.external_work,
        l.glue_work,
    ]
}

/// Default speed ramp of a moving plate [µm] (tensile pull and shear): t_r = 6 µs at
/// 10 cm/s, ≈ 10× the wave transit of a 15 µm cake (measured in
/// `sweeps/tensile-pull-start.toml`).
pub const DEFAULT_RAMP_UM: f64 = 0.3;

/// Speed of a plate during its step `k` (0-based) at Δt = `dt` [cm s⁻¹]: `speed`, or a
/// linear ramp from rest over the first `ramp_um` of travel (ramp time t_r = 2 d_r / v),
/// evaluated at the step's mid-time so that the ramp travels d_r to within one step.
/// A velocity step would launch a stress wave of ρ c v (docs/experiments.md, "Start of
/// the pull").
pub(crate) fn ramped_speed(speed: f64, ramp_um: f64, k: u64, dt: f64) -> f64 {
    if speed <= 0.0 || ramp_um <= 0.0 {
        return speed;
    }
    let ramp_time = 2.0 * ramp_um * crate::material::CM_PER_UM / speed;
    speed * ((k as f64 + 0.5) * dt / ramp_time).min(1.0)
}

/// Steps for a plate ramped over `ramp_um` to travel `distance_um` at `speed` [cm s⁻¹].
/// With t_r = 2 d_r / v the plate has travelled v t² / (2 t_r) at t ≤ t_r and
/// v (t − t_r / 2) after, so D takes (D + d_r) / v when D ≥ d_r, else 2 √(d_r D) / v.
pub(crate) fn ramped_steps(distance_um: f64, ramp_um: f64, speed: f64, dt: f64) -> u64 {
    let (d, dr) = (distance_um, ramp_um.max(0.0));
    let equivalent_um = if d >= dr {
        d + dr
    } else {
        2.0 * (dr * d).sqrt()
    };
    (equivalent_um * crate::material::CM_PER_UM / (speed * dt)).ceil() as u64
}

/// Checks a ramp length: finite and ≥ 0.
pub(crate) fn validate_ramp(key: &str, ramp_um: f64) -> Result<(), InputError> {
    if ramp_um.is_finite() && ramp_um >= 0.0 {
        Ok(())
    } else {
        Err(InputError::invalid(
            key,
            "must be a non-negative displacement in µm (0 = full speed from the first step)",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_starts_from_rest_and_is_linear() {
        let dt = 2e-10; // [s]
        // d_r = 0.5 µm at 10 cm/s: t_r = 2 d_r / v = 1e-5 s = 50 000 steps.
        let v0 = ramped_speed(10.0, 0.5, 0, dt);
        assert!(v0 > 0.0 && v0 < 1e-3, "first step at {v0} cm/s");
        let mid = ramped_speed(10.0, 0.5, 24_999, dt);
        assert!((mid - 5.0).abs() < 1e-3, "half the ramp: {mid} cm/s");
        assert_eq!(ramped_speed(10.0, 0.5, 50_000, dt), 10.0);
        assert_eq!(
            ramped_speed(10.0, 0.0, 0, dt),
            10.0,
            "no ramp: full speed at once"
        );
        assert_eq!(
            ramped_speed(0.0, 0.5, 7, dt),
            0.0,
            "a plate at rest stays at rest"
        );
    }

    #[test]
    fn ramped_travel_is_the_distance_plus_nothing() {
        let dt = 2e-10;
        // 2 µm > D: the plate never reaches full speed.
        for ramp in [0.0, 0.1, 0.3, 1.5, 2.0] {
            let n = ramped_steps(1.5, ramp, 10.0, dt);
            let d: f64 = (0..n)
                .map(|k| ramped_speed(10.0, ramp, k, dt) * dt)
                .sum::<f64>()
                / crate::material::CM_PER_UM;
            assert!((d - 1.5).abs() < 5e-5, "ramp {ramp} µm: travelled {d} µm");
        }
        assert!(validate_ramp("k", -0.1).is_err());
        assert!(validate_ramp("k", f64::NAN).is_err());
        assert!(validate_ramp("k", 0.0).is_ok());
    }
}
