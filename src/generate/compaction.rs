//! Static compaction (model.md §6.4; [P] §3.1), stabilisation of compact samples
//! (model.md §6.5; [P] §3.1) and the expansion test after unloading ([P] §3.1: samples
//! above φ ≈ 0.45 expand once the walls are removed).
//!
//! Compaction: the base sample (an RBD cake by default) is put into a box of six plane
//! walls fitted to it (`engine::box_walls::fit_box`, wall plane = outermost grain
//! surface + gap). `uniaxial`: only the top wall moves down at the wall speed ([P] §3.1
//! speaks of "the compacting wall" and of the compaction direction; `main_wall_compactor`
//! and the CUDA tool do the same); `isotropic`: all six walls move inward
//! (`main_compactor`). Wall modifiers: compression 1, rolling = sliding = 0.001 on all walls
//! (model.md §4.6), configurable. At each target φ (ascending) the walls stop, optionally
//! hold for `hold_steps`, the state is taken as a sample (stabilised when φ exceeds
//! `stabilisation.above_phi` and `stabilise` is on), optionally written to a file, and the
//! compaction goes on in the same box (the original re-fits a fresh box at the same place).
//!
//! φ of the stop test (`measure`): `bulk` (default) = the project's one definition,
//! centres in the centre bounding box shrunk by 2r ([`observe::phi_bulk_of`]); `box` =
//! N V_p / V_interior of the wall box (the original `main_compactor` criterion).

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::ProgressBar;
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::relax::{OnMaxSteps, RelaxOutcome, RelaxParams, relax, relax_keyed};
use super::{GeneratorSpec, random_unit_vector};
use crate::engine::box_walls::{self, BOTTOM, TOP};
use crate::engine::effects::Effects;
use crate::engine::walls::{Wall, WallModifiers};
use crate::engine::{DEFAULT_DT_FRACTION, Simulation, time_step};
use crate::error::{InputError, RunError};
use crate::material::{CM_PER_NM, Material};
use crate::observe::{self, DEFAULT_INSET_RADII};
use crate::sample::{Provenance, Sample};

type V3 = Vector3<f64>;

/// Highest target φ accepted (random close packing ≈ 0.64; the box stops at 4r anyway).
pub const MAX_TARGET_PHI: f64 = 0.70;
/// Default wall speed [cm s⁻¹] ([P] §3.1: "a typical speed of the compacting wall is 1 cm/s").
pub const DEFAULT_WALL_SPEED_CM_S: f64 = 1.0;
/// Default wall rolling and sliding modifiers of the compaction box (model.md §4.6).
pub const DEFAULT_WALL_FRICTION: f64 = 0.001;
/// Stabilise above this φ by default ([P] §3.1: elastic loading above ≈ 0.45).
pub const DEFAULT_STABILISE_ABOVE_PHI: f64 = 0.45;
/// Smallest disturbance amplitude δ_max in radii (model.md §6.5; the original takes it on
/// the command line, no default exists, §10.11): 0.005 r = 3 nm for r = 0.6 µm.
pub const DEFAULT_DISTURBANCE_RADII: f64 = 0.005;
/// δ_max is at least this many times the largest pair overlap of the loaded sample: the
/// shifts must be comparable to the overlaps that carry the load to break the force chains
/// (measured, docs/generators.md: 1.6 × the largest overlap leaves 1.3 % of the load,
/// 0.002 r = 1.2 nm against overlaps of up to 7.7 nm leaves 30 %).
pub const DEFAULT_DISTURBANCE_OVERLAPS: f64 = 3.0;
/// Largest δ_max of a later round, in radii: bigger shifts make overlaps the time step
/// does not resolve (and rearrange the sample rather than unload it).
pub const MAX_DISTURBANCE_RADII: f64 = 0.1;
/// Most disturbance rounds; δ_max doubles after a round that left the sample loaded.
pub const DEFAULT_MAX_ROUNDS: u32 = 4;
/// A stabilised sample counts as unloaded when no box wall carries more than this
/// fraction of the adhesive pressure scale p_c = F_c/(2r)² (3.9·10⁴ Pa for silicate,
/// r = 0.6 µm); measured: |p| ≲ 100 Pa unloaded, ≳ 2·10⁴ Pa when the chains survived.
pub const DEFAULT_RESIDUAL_PRESSURE_PC: f64 = 0.01;
/// Default time in the static box with contact damping [s] (model.md §6.5 step 5; §10.11):
/// ≈ 10⁴ steps of P_slide/40.
pub const DEFAULT_DAMPING_TIME_S: f64 = 2e-6;
/// Steps with velocity damping at the end of the stabilisation (model.md §6.5 step 6).
pub const DEFAULT_FINAL_STEPS: u64 = 8000;
/// Velocity-damping factor of those steps (model.md §6.5 step 6: 0.999).
pub const DEFAULT_FINAL_VELOCITY_FACTOR: f64 = 0.999;
/// Test φ every this many steps during compaction (39 pm of wall travel at 1 cm/s, Δt = 0.2 ns).
pub const CHECK_EVERY: u64 = 20;

/// Which walls move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CompactionMode {
    /// Only the top wall moves down (−y); side walls and floor stay.
    #[default]
    Uniaxial,
    /// All six walls move inward along their normals.
    Isotropic,
}

/// Which φ the stop test uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PhiMeasure {
    /// Centres in the centre bounding box shrunk by 2r (the project's φ).
    #[default]
    Bulk,
    /// N V_p / V of the wall-box interior (the original criterion).
    Box,
}

/// `[sample.stabilisation]` (model.md §6.5; defaults documented in docs/generators.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StabiliseParams {
    /// Stabilise only the targets with φ above this.
    pub above_phi: f64,
    /// Smallest δ_max in radii: grains with > 3 contacts move by U[0, δ_max) along a
    /// random direction.
    pub disturbance_radii: f64,
    /// δ_max ≥ this × the largest pair overlap of the sample to stabilise.
    pub disturbance_overlaps: f64,
    /// Rounds of disturbance and damping at most; δ_max doubles after each round that
    /// leaves a wall pressure above `residual_pressure_pc`.
    pub max_rounds: u32,
    /// Unloaded: every box wall below this × p_c = F_c/(2r)².
    pub residual_pressure_pc: f64,
    /// Time in the static frictionless adhesive box with contact damping [s].
    pub damping_time_s: f64,
    /// Gravity (−y, 981 cm s⁻²) during that time (the original switches it on).
    pub gravity: bool,
    /// Steps with velocity damping after a second contact reset.
    pub final_steps: u64,
    pub final_velocity_factor: f64,
    /// Gap between the outermost grain surface and the static box walls, in radii.
    pub gap_radii: f64,
}

impl Default for StabiliseParams {
    fn default() -> Self {
        Self {
            above_phi: DEFAULT_STABILISE_ABOVE_PHI,
            disturbance_radii: DEFAULT_DISTURBANCE_RADII,
            disturbance_overlaps: DEFAULT_DISTURBANCE_OVERLAPS,
            max_rounds: DEFAULT_MAX_ROUNDS,
            residual_pressure_pc: DEFAULT_RESIDUAL_PRESSURE_PC,
            damping_time_s: DEFAULT_DAMPING_TIME_S,
            gravity: true,
            final_steps: DEFAULT_FINAL_STEPS,
            final_velocity_factor: DEFAULT_FINAL_VELOCITY_FACTOR,
            gap_radii: box_walls::DEFAULT_GAP_RADII,
        }
    }
}

/// `[sample.expansion]`: how the expansion after unloading is measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpansionParams {
    /// Free steps without walls, contact damping only (the elastic spring-back).
    pub free_steps: u64,
    /// Then relaxed to rest (velocity damping by default; warns at max_steps).
    pub relax: RelaxParams,
}

impl Default for ExpansionParams {
    fn default() -> Self {
        Self {
            free_steps: 20_000,
            relax: RelaxParams {
                on_max_steps: OnMaxSteps::Warn,
                max_steps: 50_000,
                ..RelaxParams::default()
            },
        }
    }
}

fn default_speed() -> f64 {
    DEFAULT_WALL_SPEED_CM_S
}
fn default_friction() -> f64 {
    DEFAULT_WALL_FRICTION
}
fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn default_gap() -> f64 {
    box_walls::DEFAULT_GAP_RADII
}
fn default_dt_fraction() -> f64 {
    DEFAULT_DT_FRACTION
}
fn prep_effects() -> Effects {
    Effects::default()
}

/// `[sample] method = "compaction"` (TOML keys = field names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompactionSpec {
    /// The sample to compact (`[sample.base]`, e.g. `method = "rbd"`).
    pub base: GeneratorSpec,
    #[serde(default)]
    pub mode: CompactionMode,
    #[serde(default = "default_speed")]
    pub wall_speed_cm_s: f64,
    /// Target filling factors, reached in ascending order; the last one is the sample built.
    pub targets_phi: Vec<f64>,
    #[serde(default)]
    pub measure: PhiMeasure,
    /// Rolling and sliding modifiers of all compaction walls (model.md §4.6: 0.001).
    #[serde(default = "default_friction")]
    pub wall_rolling: f64,
    #[serde(default = "default_friction")]
    pub wall_sliding: f64,
    #[serde(default = "one")]
    pub wall_twisting: f64,
    #[serde(default = "one")]
    pub wall_compression: f64,
    /// Gap between outermost grain surface and the fitted walls, in radii.
    #[serde(default = "default_gap")]
    pub gap_radii: f64,
    /// Steps with the walls at rest at each target before the sample is taken.
    #[serde(default)]
    pub hold_steps: u64,
    /// Stabilise targets above `stabilisation.above_phi` (model.md §6.5).
    #[serde(default = "yes")]
    pub stabilise: bool,
    #[serde(default)]
    pub stabilisation: StabiliseParams,
    /// Measure the expansion after unloading of every target (and of its stabilised form).
    #[serde(default)]
    pub measure_expansion: bool,
    #[serde(default)]
    pub expansion: ExpansionParams,
    /// Write each target's sample to `{save_prefix}phi{φ:.3}.dcs` and a table
    /// `{save_prefix}targets.csv` (relative paths: from the working directory).
    #[serde(default)]
    pub save_prefix: Option<PathBuf>,
    /// Δt as a fraction of P_slide for the preparation runs.
    #[serde(default = "default_dt_fraction")]
    pub dt_fraction: f64,
    /// Effects of the preparation runs (default: the paper's model, no gravity).
    #[serde(default = "prep_effects")]
    pub effects: Effects,
}

/// `[sample] method = "relax"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RelaxSpec {
    pub base: GeneratorSpec,
    #[serde(default)]
    pub relax: RelaxParams,
    #[serde(default = "default_dt_fraction")]
    pub dt_fraction: f64,
    #[serde(default = "prep_effects")]
    pub effects: Effects,
}

fn modifier(key: &str, v: f64) -> Result<(), InputError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(InputError::invalid(
            format!("sample.{key}"),
            format!(
                "{v} is not allowed: give a non-negative wall modifier (compaction default 0.001)"
            ),
        ))
    }
}

impl CompactionSpec {
    pub fn validate(&self, material: &Material) -> Result<(), InputError> {
        self.base.validate(material)?;
        super::check_positive(
            "wall_speed_cm_s",
            self.wall_speed_cm_s,
            "give the wall speed in cm/s ([P]: 1 cm/s)",
        )?;
        if self.targets_phi.is_empty() {
            return Err(InputError::invalid(
                "sample.targets_phi",
                "give at least one target filling factor, e.g. targets_phi = [0.3, 0.4]",
            ));
        }
        for &t in &self.targets_phi {
            if !(t > 0.0 && t <= MAX_TARGET_PHI) {
                return Err(InputError::invalid(
                    "sample.targets_phi",
                    format!("{t} is not reachable: give targets in (0, {MAX_TARGET_PHI}]"),
                ));
            }
        }
        for (k, v) in [
            ("wall_rolling", self.wall_rolling),
            ("wall_sliding", self.wall_sliding),
            ("wall_twisting", self.wall_twisting),
            ("wall_compression", self.wall_compression),
            ("gap_radii", self.gap_radii),
        ] {
            modifier(k, v)?;
        }
        let s = &self.stabilisation;
        modifier("stabilisation.disturbance_radii", s.disturbance_radii)?;
        modifier("stabilisation.disturbance_overlaps", s.disturbance_overlaps)?;
        modifier("stabilisation.residual_pressure_pc", s.residual_pressure_pc)?;
        if s.max_rounds == 0 {
            return Err(InputError::invalid(
                "sample.stabilisation.max_rounds",
                "give at least 1 round of disturbance and damping (default 4)",
            ));
        }
        modifier("stabilisation.damping_time_s", s.damping_time_s)?;
        modifier("stabilisation.gap_radii", s.gap_radii)?;
        if !(s.final_velocity_factor > 0.0 && s.final_velocity_factor <= 1.0) {
            return Err(InputError::invalid(
                "sample.stabilisation.final_velocity_factor",
                "give a damping factor in (0, 1] (docs/model.md §6.5: 0.999)",
            ));
        }
        self.expansion.relax.validate("sample.expansion.relax")?;
        self.effects.validate()?;
        time_step(material, self.dt_fraction).map(|_| ())
    }

    /// How the box's walls move and stop.
    pub fn drive(&self) -> WallDrive {
        WallDrive {
            mode: self.mode,
            wall_speed_cm_s: self.wall_speed_cm_s,
            measure: self.measure,
            hold_steps: self.hold_steps,
        }
    }

    fn modifiers(&self) -> WallModifiers {
        WallModifiers {
            compression: self.wall_compression,
            rolling: self.wall_rolling,
            sliding: self.wall_sliding,
            twisting: self.wall_twisting,
        }
    }
}

impl RelaxSpec {
    pub fn validate(&self, material: &Material) -> Result<(), InputError> {
        self.base.validate(material)?;
        self.relax.validate("sample.relax")?;
        self.effects.validate()?;
        time_step(material, self.dt_fraction).map(|_| ())
    }
}

/// Engine errors of a preparation run as input errors of the `[sample]` table.
pub(crate) fn as_input(e: RunError) -> InputError {
    match e {
        RunError::Input(i) => i,
        RunError::Unstable { step, message } => InputError::invalid(
            "sample",
            format!(
                "the preparation run became unstable at step {step}: {message} (lower dt_fraction)"
            ),
        ),
        RunError::Io { path, source } => InputError::file(path, source.to_string()),
        e @ RunError::Interrupted { .. } => InputError::invalid(
            "sample",
            format!(
                "the preparation run was stopped: {e} (sample generation does not resume from checkpoints: run it again)"
            ),
        ),
    }
}

/// JKR overlap at a repulsive normal force `f` ≥ 0 [dyn] for the pair constants [cm]:
/// F/F_c = 4[(a/a₀)³ − (a/a₀)^{3/2}], δ/δ₀ = 3(a/a₀)² − 2(a/a₀)^{1/2} (Johnson et al. 1971;
/// Wada et al. 2007 Eqs. 4–5), solved for a ≥ a₀ by bisection.
pub fn jkr_overlap_at_force(material: &Material, f: f64) -> f64 {
    let p = &material.pair;
    let target = f.max(0.0) / (4.0 * p.f_c * material.normal_modifier.max(f64::MIN_POSITIVE));
    let g = |x: f64| x * x * x - x.powf(1.5);
    let (mut lo, mut hi) = (1.0, 2.0);
    while g(hi) < target {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let x = 0.5 * (lo + hi);
    p.delta0 * (3.0 * x * x - 2.0 * x.sqrt())
}

/// What one target reached (one row of `{save_prefix}targets.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetReport {
    pub target_phi: f64,
    /// φ of the stop measure when reached (with the walls in place) [-].
    pub phi_reached: f64,
    pub phi_bulk: f64,
    pub phi_box: f64,
    /// Coordination number of the whole sample at the target [-].
    pub n_c: f64,
    /// Largest normal pressure on any wall at the target [Pa].
    pub max_wall_pressure_pa: f64,
    /// Largest normal force on any wall at the target [dyn].
    pub max_wall_force_dyn: f64,
    /// Largest pair overlap at the target [cm].
    pub max_overlap_cm: f64,
    /// Compaction steps up to this target (holds included).
    pub steps: u64,
    /// Whether the sample taken was stabilised.
    pub stabilised: bool,
    /// What the stabilisation left (stabilised targets).
    pub stabilisation: Option<StabiliseOutcome>,
    /// n_c and largest overlap of the sample taken (after stabilisation if any).
    pub n_c_final: f64,
    pub max_overlap_final_cm: f64,
    pub expansion_raw: Option<Expansion>,
    pub expansion_stabilised: Option<Expansion>,
    pub file: Option<PathBuf>,
}

/// Expansion after unloading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Expansion {
    pub phi_bulk_before: f64,
    pub phi_bulk_after: f64,
    /// φ afterwards in the measuring cuboid of the loaded sample, fixed in space (robust
    /// to single grains flying off) [-].
    pub phi_fixed_after: f64,
    /// Volume of the grain-surface bounding box after / before [-].
    pub volume_ratio: f64,
    /// Its y extent after / before [-].
    pub height_ratio: f64,
    pub steps: u64,
    pub relaxed: bool,
}

impl Expansion {
    /// Relative volume expansion V_after/V_before − 1 [-].
    pub fn volume_expansion(&self) -> f64 {
        self.volume_ratio - 1.0
    }
}

fn box_size(walls: &[Wall]) -> V3 {
    box_walls::interior(walls, (0.0, 0.0))
}

/// Sets every wall's modifiers.
fn with_modifiers(mut walls: Vec<Wall>, m: WallModifiers) -> Vec<Wall> {
    for w in &mut walls {
        w.modifiers = m;
    }
    walls
}

/// A copy of the simulation's state as a sample at rest-of-walls: forces and torques
/// cleared (they included the walls), so a new simulation recomputes them.
fn snapshot(sim: &Simulation, provenance: Provenance) -> Sample {
    let mut s = sim.to_sample(provenance);
    s.forces.clear();
    s.torques.clear();
    s
}

fn prov(seed: u64, params: serde_json::Value) -> Provenance {
    Provenance {
        generator: "compaction".into(),
        seed,
        params,
        software: Provenance::this_software(),
    }
}

/// Stabilises a compact sample (model.md §6.5, in its order): a static six-wall box
/// fitted to the compacted grains, frictionless and adhesive (compression 1, rolling =
/// sliding = 0, twisting 1); contacts reset (model.md §7.1); every grain with more than
/// 3 contacts shifted by U[0, δ_max) along an isotropic direction and the contacts
/// re-detected; `damping_time_s` with contact damping (gravity per `p.gravity`); contacts
/// reset again; `final_steps` with velocity damping, still in the box. Velocities start
/// at zero.
///
/// δ_max = max(`disturbance_radii`·r, `disturbance_overlaps` × the largest pair overlap).
/// A round (steps 3–6) that leaves a wall pressure above `residual_pressure_pc`·F_c/(2r)²
/// is repeated with twice the δ_max (at most 0.1 r), up to `max_rounds` (our addition: the
/// original runs one round with the amplitude given on its command line). A shift that
/// would bring a grain closer than r to a box wall is not made.
///
/// Why (measured, docs/generators.md "Stabilisation"): a sample compacted past its jamming
/// point holds its load in force chains with overlaps of 10–50 δ₀ that the rigid box
/// keeps; shifts much smaller than those overlaps only add energy to them. Shifts of a
/// few times the largest overlap break the chains, and the damped grains settle into a
/// configuration that fills the same box without load: the wall pressure drops from
/// 10⁵–10⁶ Pa to ~10² Pa and the normal energy to the adhesive (negative) value of
/// contacts near equilibrium.
pub fn stabilise(
    sample: &Sample,
    material: &Material,
    effects: Effects,
    dt: f64,
    p: &StabiliseParams,
    seed: u64,
    progress: Option<&ProgressBar>,
) -> Result<(Sample, StabiliseOutcome), RunError> {
    let mut st = Stabiliser::start(sample, material, effects, dt, p, seed)?;
    while st.advance(material, progress)? {}
    Ok(st.finish(sample.provenance.clone()))
}

/// Stage of a stabilisation round (model.md §6.5 steps 5 and 6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum StabStage {
    /// Step 5: contact damping in the static box (gravity per the parameters).
    Damping,
    /// Step 6: after the second contact reset, velocity damping in the box.
    Final,
    /// The last round is over; the largest wall pressure it left [Pa].
    Done { pressure_pa: f64 },
}

/// [`stabilise`] as resumable state: the rounds one after the other, each in its own
/// simulation, one time step per [`Stabiliser::advance`], so that a checkpoint saved
/// between two calls continues bit for bit (`docs/checkpoints.md`, "The sample build").
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stabiliser {
    p: StabiliseParams,
    /// Effects of the damping stage (the preparation effects, gravity per `p.gravity`).
    effects: Effects,
    /// Time step [s].
    dt: f64,
    /// The static frictionless box fitted to the undisturbed grains (model.md §6.5 step 2).
    walls: Vec<Wall>,
    /// Unloaded below this wall pressure [Pa].
    limit_pa: f64,
    /// δ_max of the current round [cm].
    dmax: f64,
    /// The disturbance RNG (ChaCha8 of `rng_seed`) and its position in its stream
    /// [32-bit words]: the shifts of a later round continue the same stream.
    rng_seed: u64,
    rng_word_pos: u128,
    /// Steps of the damping stage: ⌈damping_time_s / Δt⌉.
    damping_steps: u64,
    /// Rounds begun.
    rounds: u32,
    stage: StabStage,
    /// Steps done in the current stage.
    done: u64,
    /// The simulation of the current round.
    sim: Simulation,
}

impl Stabiliser {
    /// Fits the box to `sample` (at rest, forces cleared) and begins the first round.
    pub fn start(
        sample: &Sample,
        material: &Material,
        effects: Effects,
        dt: f64,
        p: &StabiliseParams,
        seed: u64,
    ) -> Result<Self, RunError> {
        let r = material.radius;
        let mut s = sample.clone();
        s.forces.clear();
        s.torques.clear();
        s.velocities.iter_mut().for_each(|v| *v = V3::zeros());
        s.angular_velocities
            .iter_mut()
            .for_each(|v| *v = V3::zeros());
        let frictionless = WallModifiers {
            compression: 1.0,
            rolling: 0.0,
            sliding: 0.0,
            twisting: 1.0,
        };
        // model.md §6.5 step 2: the box around the compacted (undisturbed) grains.
        let bx = box_walls::fit_box(&s.positions, material, p.gap_radii, true, frictionless)?;
        let walls = with_modifiers(bx.walls, frictionless);
        // Pressure scale of adhesive contacts, p_c = F_c/(2r)² [Ba → Pa].
        let p_c = material.pair.f_c / (4.0 * r * r) * crate::material::PA_PER_BA;
        let dmax =
            (p.disturbance_radii * r).max(p.disturbance_overlaps * observe::max_overlap(&s, r));
        let effects = Effects {
            gravity: p.gravity,
            ..effects
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sim = disturbed(&mut s, material, effects, dt, &walls, dmax, &mut rng)?;
        Ok(Self {
            p: *p,
            effects,
            dt,
            walls,
            limit_pa: p.residual_pressure_pc * p_c,
            dmax,
            rng_seed: seed,
            rng_word_pos: rng.get_word_pos(),
            damping_steps: (p.damping_time_s / dt).ceil() as u64,
            rounds: 1,
            stage: StabStage::Damping,
            done: 0,
            sim,
        })
    }

    /// One time step of the current round (with the stage and round changes before it);
    /// `false` once the last round is over (no step done).
    pub fn advance(
        &mut self,
        material: &Material,
        progress: Option<&ProgressBar>,
    ) -> Result<bool, RunError> {
        loop {
            match self.stage {
                StabStage::Damping if self.done < self.damping_steps => {
                    let k = self.done;
                    self.sim.step()?;
                    self.done += 1;
                    if let Some(pb) = progress
                        && k.is_multiple_of(1000)
                    {
                        pb.set_message(format!(
                            "stabilising: round {}, damping step {k}/{}",
                            self.rounds, self.damping_steps
                        ));
                        pb.tick();
                    }
                    return Ok(true);
                }
                StabStage::Damping => {
                    // Step 6: contacts reset again, velocity-damped steps (still in the box).
                    self.sim.reset_contacts()?;
                    self.sim.effects.gravity = false;
                    self.sim.velocity_damping = Some(self.p.final_velocity_factor);
                    self.stage = StabStage::Final;
                    self.done = 0;
                }
                StabStage::Final if self.done < self.p.final_steps => {
                    self.sim.step()?;
                    self.done += 1;
                    return Ok(true);
                }
                StabStage::Final => {
                    let pressure_pa = max_wall_load(&self.sim).0;
                    if pressure_pa <= self.limit_pa || self.rounds >= self.p.max_rounds {
                        self.stage = StabStage::Done { pressure_pa };
                        continue;
                    }
                    // Still loaded: the next round starts from the damped state, at rest,
                    // with twice the amplitude.
                    let mut s = snapshot(&self.sim, Provenance::default());
                    s.velocities.iter_mut().for_each(|v| *v = V3::zeros());
                    s.angular_velocities
                        .iter_mut()
                        .for_each(|v| *v = V3::zeros());
                    self.dmax = (2.0 * self.dmax).min(MAX_DISTURBANCE_RADII * material.radius);
                    let mut rng = ChaCha8Rng::seed_from_u64(self.rng_seed);
                    rng.set_word_pos(self.rng_word_pos);
                    self.rounds += 1;
                    self.sim = disturbed(
                        &mut s,
                        material,
                        self.effects,
                        self.dt,
                        &self.walls,
                        self.dmax,
                        &mut rng,
                    )?;
                    self.rng_word_pos = rng.get_word_pos();
                    self.stage = StabStage::Damping;
                    self.done = 0;
                }
                StabStage::Done { .. } => return Ok(false),
            }
        }
    }

    /// The stabilised sample (with `provenance`) and what the stabilisation left, once
    /// [`Stabiliser::advance`] returned `false`.
    pub fn finish(self, provenance: Provenance) -> (Sample, StabiliseOutcome) {
        let pressure = match self.stage {
            StabStage::Done { pressure_pa } => pressure_pa,
            // Not finished: what the current state leaves.
            _ => max_wall_load(&self.sim).0,
        };
        let out = snapshot(&self.sim, provenance);
        let outcome = StabiliseOutcome {
            rounds: self.rounds,
            disturbance_cm: self.dmax,
            max_wall_pressure_pa: pressure,
            unloaded: pressure <= self.limit_pa,
            max_overlap_cm: observe::max_overlap(&out, self.sim.material.radius),
        };
        // The box is gone with the sample: forces are recomputed by whoever resumes it.
        (out, outcome)
    }
}

/// model.md §6.5 steps 3–5 set up: contacts of `s` reset, every grain with more than 3
/// contacts shifted by U[0, `dmax`) along an isotropic direction (unless that brings it
/// closer than r to a wall), contacts re-detected; the simulation of the damping stage in
/// the static box `walls`.
fn disturbed(
    s: &mut Sample,
    material: &Material,
    effects: Effects,
    dt: f64,
    walls: &[Wall],
    dmax: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Simulation, RunError> {
    let r = material.radius;
    s.detect_contacts(r);
    let counts = observe::contact_counts(s);
    if dmax > 0.0 {
        for (k, x) in s.positions.iter_mut().enumerate() {
            if counts[k] > 3 {
                let d: f64 = rng.random_range(0.0..dmax);
                let y = *x + d * random_unit_vector(rng);
                // A shift that would press the grain into a box wall is not made (an
                // overlap with a wall of up to δ_max would kick it through the wall).
                if walls.iter().all(|w| w.distance(&y) >= r) {
                    *x = y;
                }
            }
        }
    }
    s.detect_contacts(r);
    let mut sim = Simulation::new(material.clone(), effects, dt, s)?;
    sim.set_walls(walls.to_vec())?;
    Ok(sim)
}

/// What a stabilisation left (measured in its static box after the final steps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StabiliseOutcome {
    /// Rounds of disturbance and damping run.
    pub rounds: u32,
    /// δ_max of the last round [cm].
    pub disturbance_cm: f64,
    /// Largest normal pressure on a box wall after the last round [Pa]: ≈ 0 when the
    /// load is gone, of the order of the compaction's when the force chains survived.
    pub max_wall_pressure_pa: f64,
    /// Whether that pressure is below the `residual_pressure_pc` limit.
    pub unloaded: bool,
    /// Largest pair overlap [cm].
    pub max_overlap_cm: f64,
}

/// Largest normal pressure [Pa] and force [dyn] on any wall of a fitted box.
fn max_wall_load(sim: &Simulation) -> (f64, f64) {
    let size = box_size(&sim.walls);
    let (mut max_p, mut max_f) = (0.0f64, 0.0f64);
    for (k, w) in sim.walls.iter().enumerate() {
        max_p = max_p.max(w.normal_pressure_pa(face_area(k, &size)));
        max_f = max_f.max(-w.force.dot(&w.normal));
    }
    (max_p, max_f)
}

/// Expansion of a sample once its walls are gone (see [`ExpansionParams`]).
pub fn expansion(
    sample: &Sample,
    material: &Material,
    effects: Effects,
    dt: f64,
    p: &ExpansionParams,
    progress: Option<&ProgressBar>,
) -> Result<Expansion, RunError> {
    let r = material.radius;
    let mut s = sample.clone();
    s.forces.clear();
    s.torques.clear();
    // Start at rest: only the stored elastic energy drives the expansion.
    s.velocities.iter_mut().for_each(|v| *v = V3::zeros());
    s.angular_velocities
        .iter_mut()
        .for_each(|v| *v = V3::zeros());
    let before_box = observe::surface_bounding_box(&s.positions, r);
    let phi_before = observe::phi_bulk(&s, material, DEFAULT_INSET_RADII);
    let fixed = observe::measuring_cuboid(&s.positions, DEFAULT_INSET_RADII * r);
    let mut sim = Simulation::new(material.clone(), effects, dt, &s)?;
    for _ in 0..p.free_steps {
        sim.step()?;
    }
    let RelaxOutcome {
        steps, converged, ..
    } = relax_keyed(&mut sim, &p.relax, "sample.expansion.relax", progress)?;
    let after_box = observe::surface_bounding_box(&sim.pos, r);
    let phi_after = observe::phi_bulk_of(&sim.pos, material, DEFAULT_INSET_RADII);
    let phi_fixed_after =
        fixed.map_or(f64::NAN, |c| observe::phi_in_cuboid(&sim.pos, material, &c));
    let (vr, hr) = match (before_box, after_box) {
        (Some(b), Some(a)) if b.volume() > 0.0 => {
            (a.volume() / b.volume(), a.size().y / b.size().y)
        }
        _ => (f64::NAN, f64::NAN),
    };
    Ok(Expansion {
        phi_bulk_before: phi_before,
        phi_bulk_after: phi_after,
        phi_fixed_after,
        volume_ratio: vr,
        height_ratio: hr,
        steps: p.free_steps + steps,
        relaxed: converged,
    })
}

/// The compaction's current φ by `measure`.
fn phi_now(sim: &Simulation, material: &Material, measure: PhiMeasure) -> f64 {
    match measure {
        PhiMeasure::Bulk => observe::phi_bulk_of(&sim.pos, material, DEFAULT_INSET_RADII),
        PhiMeasure::Box => box_walls::phi_box(sim.len(), material, &box_size(&sim.walls)),
    }
}

/// Area of the face of wall `k` in the box of interior `size` [cm²].
fn face_area(k: usize, size: &V3) -> f64 {
    match k {
        BOTTOM | TOP => size.x * size.z,
        2 | 3 => size.y * size.z,
        _ => size.x * size.y,
    }
}

/// Compacts `base` (see the module docs); returns the last target's sample and the reports
/// of every target. A thin wrapper over the resumable [`Compactor`].
pub fn compact(
    spec: &CompactionSpec,
    material: &Material,
    base: &Sample,
    seed: u64,
    progress: Option<&ProgressBar>,
) -> Result<(Sample, Vec<TargetReport>), InputError> {
    spec.validate(material)?;
    (|| -> Result<(Sample, Vec<TargetReport>), RunError> {
        let t0 = Instant::now();
        let mut c = Compactor::start(spec, material, base, seed, progress)?;
        while c.advance(spec, material, progress)? {}
        c.finish(t0.elapsed().as_secs_f64())
    })()
    .map_err(as_input)
}

/// What the compaction measured at a target once the walls stopped (and the hold steps
/// were done), with the state taken there.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Taken {
    target: f64,
    phi_reached: f64,
    phi_bulk: f64,
    phi_box: f64,
    /// Largest wall pressure [Pa] and force [dyn].
    max_p: f64,
    max_f: f64,
    /// Largest pair overlap [cm] and coordination number [-] of the raw state.
    max_overlap: f64,
    n_c: f64,
    stabilised: bool,
    /// The state at the target (forces cleared), provenance included.
    #[serde(with = "crate::checkpoint::sample_serde")]
    raw: Sample,
}

/// How the walls of a compaction box move and when they stop: what a static compaction
/// needs besides the box itself. The sample generator's compaction (one leg per target)
/// and the precompaction of a plate test (one leg) share it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallDrive {
    pub mode: CompactionMode,
    /// Speed of the moving walls [cm s⁻¹].
    pub wall_speed_cm_s: f64,
    /// Which φ the stop test reads.
    pub measure: PhiMeasure,
    /// Steps with the walls at rest once φ reached the target.
    pub hold_steps: u64,
}

impl WallDrive {
    /// Sets the wall velocities of the box: at rest, or moving in at the wall speed
    /// (uniaxial: the top wall along −y; isotropic: every wall along its inward normal).
    pub fn set_motion(&self, sim: &mut Simulation, on: bool) {
        let speed = self.wall_speed_cm_s;
        for (k, w) in sim.walls.iter_mut().enumerate() {
            w.velocity = match (on, self.mode) {
                (false, _) => V3::zeros(),
                (true, CompactionMode::Uniaxial) if k == TOP => V3::new(0.0, -speed, 0.0),
                (true, CompactionMode::Uniaxial) => V3::zeros(),
                (true, CompactionMode::Isotropic) => speed * w.normal,
            };
        }
    }
}

/// One leg of a static compaction (docs/model.md §6.4): the walls of the box move in until
/// φ (by the drive's measure, tested every [`CHECK_EVERY`] steps of the simulation) reaches
/// the target, then rest for the drive's hold steps. Resumable state: a checkpoint between
/// two [`CompactionLeg::advance`] calls continues bit for bit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompactionLeg {
    target: f64,
    /// φ of the stop measure when the target was reached, and the hold steps done.
    held: Option<(f64, u64)>,
}

/// What one [`CompactionLeg::advance`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LegStep {
    /// One time step, the walls moving or at rest.
    Stepped,
    /// The leg is over (no step done): φ by the drive's measure when the target was reached.
    Reached(f64),
    /// The box became thinner than 4 r before the target (no step done): φ there.
    TooThin(f64),
}

impl CompactionLeg {
    /// A leg to `target`; the caller has set the walls in motion ([`WallDrive::set_motion`]).
    pub fn new(target: f64) -> Self {
        Self { target, held: None }
    }

    pub fn target(&self) -> f64 {
        self.target
    }

    /// One step of the leg (with the stop test before it), or its end.
    pub fn advance(
        &mut self,
        sim: &mut Simulation,
        drive: &WallDrive,
        progress: Option<&ProgressBar>,
    ) -> Result<LegStep, RunError> {
        match &mut self.held {
            None => {
                // The box stops at 4 r along the directions the walls close (docs/model.md
                // §6.4): the height (uniaxial) or every edge (isotropic).
                let size = box_size(&sim.walls);
                let closing = match drive.mode {
                    CompactionMode::Uniaxial => size.y,
                    CompactionMode::Isotropic => size.min(),
                };
                if closing < 4.0 * sim.material.radius {
                    return Ok(LegStep::TooThin(phi_now(sim, &sim.material, drive.measure)));
                }
                if sim.steps.is_multiple_of(CHECK_EVERY) {
                    let phi = phi_now(sim, &sim.material, drive.measure);
                    if phi >= self.target {
                        drive.set_motion(sim, false);
                        self.held = Some((phi, 0));
                        return self.advance(sim, drive, progress);
                    }
                    if let Some(pb) = progress
                        && sim.steps.is_multiple_of(50 * CHECK_EVERY)
                    {
                        pb.set_position(sim.steps);
                        pb.set_message(format!(
                            "compaction: φ = {phi:.4} → {} ({} grains)",
                            self.target,
                            sim.len()
                        ));
                    }
                }
                sim.step()?;
                Ok(LegStep::Stepped)
            }
            Some((_, done)) if *done < drive.hold_steps => {
                sim.step()?;
                *done += 1;
                Ok(LegStep::Stepped)
            }
            &mut Some((phi_reached, _)) => Ok(LegStep::Reached(phi_reached)),
        }
    }
}

/// Phase of a compaction ([`Compactor`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
enum Phase {
    /// The walls move to the current target and rest there.
    Compressing(CompactionLeg),
    /// The sample taken at the target is being stabilised (round k, its stage and step
    /// inside the [`Stabiliser`]).
    Stabilising {
        taken: Box<Taken>,
        stab: Box<Stabiliser>,
    },
    /// Every target is done; the last one's sample.
    Done(Box<Product>),
}

/// The sample a compaction finishes with.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Product {
    #[serde(with = "crate::checkpoint::sample_serde")]
    sample: Sample,
}

/// The compaction generator as resumable state: every piece of its loop state (phase,
/// target index, the reports so far, the stabilisation in progress and the simulations),
/// advanced one time step per [`Compactor::advance`], so that a checkpoint saved between
/// two calls continues bit for bit to the sample [`compact`] builds
/// (`docs/checkpoints.md`, "The sample build"). The spec and the material are not part of
/// the state: every call gets them (the checkpoint's scene identity guarantees they are the
/// same).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Compactor {
    seed: u64,
    /// Time step of the preparation runs [s].
    dt: f64,
    /// The targets in ascending order, and the index of the current one.
    targets: Vec<f64>,
    ti: usize,
    /// φ_box of the fitted box at the start [-].
    phi0_box: f64,
    /// Rough number of steps to the last target (progress bars).
    estimate: u64,
    /// Time steps of every simulation of the build so far (compaction, stabilisation,
    /// expansion) [-].
    steps: u64,
    reports: Vec<TargetReport>,
    phase: Phase,
    /// The simulation in the compaction box.
    sim: Simulation,
}

impl Compactor {
    /// The simulation in the compaction box (read-only).
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// Puts `base` into its box and starts the walls (`spec` validated by the caller).
    pub fn start(
        spec: &CompactionSpec,
        material: &Material,
        base: &Sample,
        seed: u64,
        progress: Option<&ProgressBar>,
    ) -> Result<Self, RunError> {
        let dt = time_step(material, spec.dt_fraction)?;
        let mut start = base.clone();
        start.forces.clear();
        start.torques.clear();
        let mut sim = Simulation::new(material.clone(), spec.effects, dt, &start)?;
        let bx = box_walls::fit_box(&sim.pos, material, spec.gap_radii, true, spec.modifiers())?;
        sim.set_walls(with_modifiers(bx.walls, spec.modifiers()))?;
        let mut targets = spec.targets_phi.clone();
        targets.sort_by(f64::total_cmp);
        let size0 = box_size(&sim.walls);
        let phi0_box = box_walls::phi_box(sim.len(), material, &size0);
        // Rough number of steps to the last target from the box φ (progress bar only).
        let last = *targets.last().ok_or_else(|| {
            InputError::invalid(
                "sample.targets_phi",
                "give at least one target filling factor",
            )
        })?;
        let travel = match spec.mode {
            CompactionMode::Uniaxial => size0.y * (1.0 - phi0_box / last).max(0.0),
            CompactionMode::Isotropic => {
                0.5 * size0.min() * (1.0 - (phi0_box / last).cbrt()).max(0.0)
            }
        };
        let estimate = (travel / (spec.wall_speed_cm_s * dt)).ceil() as u64;
        if let Some(pb) = progress {
            pb.set_length(estimate);
        }
        spec.drive().set_motion(&mut sim, true);
        let first = CompactionLeg::new(targets[0]);
        Ok(Self {
            seed,
            dt,
            targets,
            ti: 0,
            phi0_box,
            estimate,
            steps: 0,
            reports: Vec::new(),
            phase: Phase::Compressing(first),
            sim,
        })
    }

    /// Time steps done by the build so far, all its simulations together [-].
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Simulated time of the compaction box [s].
    pub fn time(&self) -> f64 {
        self.sim.time
    }

    /// Rough number of compaction steps to the last target (progress bars) [-].
    pub fn estimate(&self) -> u64 {
        self.estimate
    }

    /// One time step of the build (with the phase changes before it: target reached,
    /// sample taken, stabilisation begun or ended, expansion measured, file written);
    /// `false` once the last target is done (no step done).
    pub fn advance(
        &mut self,
        spec: &CompactionSpec,
        material: &Material,
        progress: Option<&ProgressBar>,
    ) -> Result<bool, RunError> {
        let r = material.radius;
        loop {
            match &mut self.phase {
                Phase::Compressing(leg) => {
                    match leg.advance(&mut self.sim, &spec.drive(), progress)? {
                        LegStep::Stepped => {
                            self.steps += 1;
                            return Ok(true);
                        }
                        LegStep::TooThin(phi) => {
                            return Err(InputError::invalid(
                            "sample.targets_phi",
                            format!(
                                "the box is thinner than 4 r (docs/model.md §6.4 stop) at φ = {phi:.4} before target {} was reached: give a lower target or a thicker base sample",
                                leg.target()
                            ),
                        )
                        .into());
                        }
                        LegStep::Reached(phi_reached) => {
                            let taken = self.take(spec, material, phi_reached);
                            if taken.stabilised {
                                let stab_seed = self.seed ^ 0x57ab_1115_e000_0000 ^ self.ti as u64;
                                let stab = Stabiliser::start(
                                    &taken.raw,
                                    material,
                                    spec.effects,
                                    self.dt,
                                    &spec.stabilisation,
                                    stab_seed,
                                )?;
                                self.phase = Phase::Stabilising {
                                    taken: Box::new(taken),
                                    stab: Box::new(stab),
                                };
                            } else {
                                let product = taken.raw.clone();
                                self.target_done(spec, material, taken, product, None, progress)?;
                            }
                        }
                    }
                }
                Phase::Stabilising { stab, .. } => {
                    if stab.advance(material, progress)? {
                        self.steps += 1;
                        return Ok(true);
                    }
                    let Phase::Stabilising { taken, stab } = std::mem::replace(
                        &mut self.phase,
                        Phase::Compressing(CompactionLeg::new(f64::NAN)),
                    ) else {
                        unreachable!("matched above")
                    };
                    let (product, o) = stab.finish(taken.raw.provenance.clone());
                    if !o.unloaded {
                        eprintln!(
                            "warning: sample.stabilisation: the stabilised φ = {} sample still presses on its box with {:.3e} Pa after {} rounds (δ_max = {:.4} radii; {:.3e} Pa at the target): raise max_rounds or disturbance_overlaps",
                            taken.target,
                            o.max_wall_pressure_pa,
                            o.rounds,
                            o.disturbance_cm / r,
                            taken.max_p,
                        );
                    }
                    self.target_done(spec, material, *taken, product, Some(o), progress)?;
                }
                Phase::Done(_) => return Ok(false),
            }
        }
    }

    /// The state at the current target, with the walls at rest: measured and taken as a
    /// sample (forces cleared).
    fn take(&self, spec: &CompactionSpec, material: &Material, phi_reached: f64) -> Taken {
        let target = self.targets[self.ti];
        let sim = &self.sim;
        let r = material.radius;
        let size = box_size(&sim.walls);
        let (max_p, max_f) = max_wall_load(sim);
        let phi_bulk = observe::phi_bulk_of(&sim.pos, material, DEFAULT_INSET_RADII);
        let phi_box = box_walls::phi_box(sim.len(), material, &size);
        let params = serde_json::json!({
            "target_phi": target,
            "phi_reached": phi_reached,
            "phi_bulk_loaded": phi_bulk,
            "phi_box_loaded": phi_box,
            "max_wall_pressure_pa": max_p,
            "mode": spec.mode,
            "wall_speed_cm_s": spec.wall_speed_cm_s,
            "compaction_steps": sim.steps,
        });
        let raw = snapshot(sim, prov(self.seed, params));
        Taken {
            target,
            phi_reached,
            phi_bulk,
            phi_box,
            max_p,
            max_f,
            max_overlap: observe::max_overlap(&raw, r),
            n_c: raw.coordination_number(),
            stabilised: spec.stabilise && target > spec.stabilisation.above_phi,
            raw,
        }
    }

    /// The end of a target: the expansion measurements (one call each, not resumable
    /// inside), the sample file, the report; then the walls move on to the next target,
    /// or the build is done.
    fn target_done(
        &mut self,
        spec: &CompactionSpec,
        material: &Material,
        taken: Taken,
        product: Sample,
        stab: Option<StabiliseOutcome>,
        progress: Option<&ProgressBar>,
    ) -> Result<(), RunError> {
        let r = material.radius;
        let target = taken.target;
        let (expansion_raw, expansion_stabilised) = if spec.measure_expansion {
            let e_raw = expansion(
                &taken.raw,
                material,
                spec.effects,
                self.dt,
                &spec.expansion,
                progress,
            )?;
            self.steps += e_raw.steps;
            let e_stab = if taken.stabilised {
                let e = expansion(
                    &product,
                    material,
                    spec.effects,
                    self.dt,
                    &spec.expansion,
                    progress,
                )?;
                self.steps += e.steps;
                Some(e)
            } else {
                None
            };
            (Some(e_raw), e_stab)
        } else {
            (None, None)
        };
        let file = match &spec.save_prefix {
            Some(prefix) => {
                let path = PathBuf::from(format!("{}phi{target:.3}.dcs", prefix.display()));
                if let Some(dir) = path.parent()
                    && !dir.as_os_str().is_empty()
                {
                    std::fs::create_dir_all(dir).map_err(|e| RunError::Io {
                        path: dir.to_path_buf(),
                        source: e,
                    })?;
                }
                crate::io::sample_file::write_sample(&path, &product)?;
                Some(path)
            }
            None => None,
        };
        self.reports.push(TargetReport {
            target_phi: target,
            phi_reached: taken.phi_reached,
            phi_bulk: taken.phi_bulk,
            phi_box: taken.phi_box,
            n_c: taken.n_c,
            max_wall_pressure_pa: taken.max_p,
            max_wall_force_dyn: taken.max_f,
            max_overlap_cm: taken.max_overlap,
            steps: self.sim.steps,
            stabilised: taken.stabilised,
            stabilisation: stab,
            n_c_final: product.coordination_number(),
            max_overlap_final_cm: observe::max_overlap(&product, r),
            expansion_raw,
            expansion_stabilised,
            file,
        });
        spec.drive().set_motion(&mut self.sim, true);
        self.ti += 1;
        self.phase = if self.ti < self.targets.len() {
            Phase::Compressing(CompactionLeg::new(self.targets[self.ti]))
        } else {
            if let Some(prefix) = &spec.save_prefix {
                write_targets_csv(
                    &PathBuf::from(format!("{}targets.csv", prefix.display())),
                    &self.reports,
                    material,
                )?;
            }
            Phase::Done(Box::new(Product { sample: product }))
        };
        Ok(())
    }

    /// The last target's sample and the reports of every target, once
    /// [`Compactor::advance`] returned `false`; `wall_seconds` [s] is the wall time the
    /// build took (recorded in the provenance).
    pub fn finish(self, wall_seconds: f64) -> Result<(Sample, Vec<TargetReport>), RunError> {
        let Phase::Done(product) = self.phase else {
            return Err(InputError::invalid(
                "sample",
                "the compaction was asked for its sample before its last target was reached (a bug: please report it)",
            )
            .into());
        };
        let mut sample = product.sample;
        sample.provenance.params = serde_json::json!({
            "targets": self.reports,
            "phi_box_start": self.phi0_box,
            "wall_seconds": wall_seconds,
        });
        Ok((sample, self.reports))
    }
}

fn write_targets_csv(
    path: &Path,
    reports: &[TargetReport],
    material: &Material,
) -> Result<(), RunError> {
    let nm = |x: f64| x / CM_PER_NM;
    let mut out = dustcal_persist::Table::new(&[
        "target_phi",
        "phi_reached",
        "phi_bulk",
        "phi_box",
        "n_c",
        "max_wall_pressure_Pa",
        "max_overlap_nm",
        "steps",
        "stabilised",
        "wall_pressure_stabilised_Pa",
        "n_c_final",
        "max_overlap_final_nm",
        "expansion_raw",
        "phi_fixed_after_raw",
        "expansion_stabilised",
        "phi_fixed_after_stabilised",
        "file",
    ]);
    out.describe(format!(
        "static compaction targets; phi_reached by the stop measure with the walls in place; expansion = surface bounding-box volume after/before - 1 once the walls are removed; delta0 = {:.4} nm",
        nm(material.pair.delta0)
    ));
    out.meta.insert(
        "dustcal_version".into(),
        serde_json::Value::from(env!("CARGO_PKG_VERSION")),
    );
    let e = |x: &Option<Expansion>| {
        x.map_or((f64::NAN, f64::NAN), |e| {
            (e.volume_expansion(), e.phi_fixed_after)
        })
    };
    for t in reports {
        let (er, pr) = e(&t.expansion_raw);
        let (es, ps) = e(&t.expansion_stabilised);
        out.push(vec![
            format!("{}", t.target_phi),
            format!("{:.6}", t.phi_reached),
            format!("{:.6}", t.phi_bulk),
            format!("{:.6}", t.phi_box),
            format!("{:.4}", t.n_c),
            format!("{:.4e}", t.max_wall_pressure_pa),
            format!("{:.4}", nm(t.max_overlap_cm)),
            t.steps.to_string(),
            u8::from(t.stabilised).to_string(),
            format!(
                "{:.4e}",
                t.stabilisation.map_or(f64::NAN, |o| o.max_wall_pressure_pa)
            ),
            format!("{:.4}", t.n_c_final),
            format!("{:.4}", nm(t.max_overlap_final_cm)),
            format!("{er:.6}"),
            format!("{pr:.6}"),
            format!("{es:.6}"),
            format!("{ps:.6}"),
            t.file
                .as_ref()
                .map_or(String::new(), |f| f.display().to_string()),
        ]);
    }
    out.write(path).map_err(|e| RunError::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

/// Relaxes `base` per `spec` (see [`super::relax`]); the sample comes back at rest-of-
/// forces (forces cleared) with its relaxation outcome.
pub fn relax_sample(
    spec: &RelaxSpec,
    material: &Material,
    base: &Sample,
    progress: Option<&ProgressBar>,
) -> Result<(Sample, RelaxOutcome), InputError> {
    spec.validate(material)?;
    (|| -> Result<(Sample, RelaxOutcome), RunError> {
        let dt = time_step(material, spec.dt_fraction)?;
        let mut s = base.clone();
        s.forces.clear();
        s.torques.clear();
        let mut sim = Simulation::new(material.clone(), spec.effects, dt, &s)?;
        let out = relax(&mut sim, &spec.relax, progress)?;
        let mut p = base.provenance.clone();
        p.generator = format!("{}+relax", p.generator);
        Ok((snapshot(&sim, p), out))
    })()
    .map_err(as_input)
}
