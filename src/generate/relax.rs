//! Relaxation of a sample until its kinetic energy is damped away (model.md §5.3, §6.6).
//!
//! Two damping channels can remove the energy: the global velocity damping v, ω ← f·v,
//! f·ω after each step (model.md §5.3; the cake preparator uses f = 0.999, the CUDA relax
//! 0.99), or only the contacts' own viscoelastic normal damping (the engine's `effects`).
//! The run stops once the kinetic energy per grain (translational plus rotational) falls
//! below `ke_per_grain_fcdc`·F_c δ_c; a guard of `max_steps` either fails with a message
//! naming the keys to change, or warns and returns the state reached.

use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

use crate::engine::Simulation;
use crate::engine::effects::Damping;
use crate::error::{InputError, RunError};

/// Default kinetic-energy threshold per grain, in units of F_c δ_c (≈ v_rms 0.008 cm/s
/// for silicate r = 0.6 µm, i.e. ~1 % of the 1 cm/s compaction speed).
pub const DEFAULT_KE_PER_GRAIN_FCDC: f64 = 1e-6;
/// Default velocity-damping factor per step (model.md §6.6: CUDA relaxation uses 0.99).
pub const DEFAULT_VELOCITY_FACTOR: f64 = 0.99;
/// Default most steps of one relaxation.
pub const DEFAULT_MAX_STEPS: u64 = 200_000;

/// Which channel removes the kinetic energy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RelaxDamping {
    /// Global velocity damping v, ω ← f·v, f·ω per step (model.md §5.3).
    #[default]
    Velocity,
    /// Only the contact damping of the effects (viscoelastic by default); no global factor.
    Viscoelastic,
}

/// What happens when `max_steps` pass before the threshold is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnMaxSteps {
    /// Fail with an error naming the keys to change.
    #[default]
    Error,
    /// Print a warning on stderr and keep the state reached (recorded as not converged).
    Warn,
}

/// `[sample.relax]` (and the relaxation inside the stabilisation and expansion runs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RelaxParams {
    pub damping: RelaxDamping,
    /// Velocity-damping factor f per step (only for `damping = "velocity"`), in (0, 1).
    pub velocity_factor: f64,
    /// Stop when E_kin / N < this × F_c δ_c [-].
    pub ke_per_grain_fcdc: f64,
    /// Steps before the threshold is first tested.
    pub min_steps: u64,
    /// Most steps; then `on_max_steps` decides.
    pub max_steps: u64,
    /// Test the threshold every this many steps.
    pub check_every: u64,
    /// Reset the contacts (model.md §7.1) every this many steps (0 = never; the CUDA
    /// relax uses 250, model.md §6.6).
    pub reset_every: u64,
    pub on_max_steps: OnMaxSteps,
}

impl Default for RelaxParams {
    fn default() -> Self {
        Self {
            damping: RelaxDamping::Velocity,
            velocity_factor: DEFAULT_VELOCITY_FACTOR,
            ke_per_grain_fcdc: DEFAULT_KE_PER_GRAIN_FCDC,
            min_steps: 0,
            max_steps: DEFAULT_MAX_STEPS,
            check_every: 10,
            reset_every: 0,
            on_max_steps: OnMaxSteps::Error,
        }
    }
}

impl RelaxParams {
    pub fn validate(&self, key: &str) -> Result<(), InputError> {
        if !(self.velocity_factor > 0.0 && self.velocity_factor < 1.0) {
            return Err(InputError::invalid(
                format!("{key}.velocity_factor"),
                format!(
                    "{} is not a damping factor: give f in (0, 1) (docs/model.md §5.3: 0.999 cake preparator, 0.99 CUDA relax)",
                    self.velocity_factor
                ),
            ));
        }
        if !(self.ke_per_grain_fcdc.is_finite() && self.ke_per_grain_fcdc > 0.0) {
            return Err(InputError::invalid(
                format!("{key}.ke_per_grain_fcdc"),
                "give a positive kinetic-energy threshold per grain in units of F_c δ_c (default 1e-6)",
            ));
        }
        if self.max_steps == 0 || self.check_every == 0 || self.min_steps > self.max_steps {
            return Err(InputError::invalid(
                format!("{key}.max_steps"),
                "give max_steps ≥ min_steps, max_steps ≥ 1 and check_every ≥ 1",
            ));
        }
        Ok(())
    }
}

/// What a relaxation reached.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelaxOutcome {
    pub steps: u64,
    /// Kinetic energy per grain at the start and the end [F_c δ_c].
    pub ke_start_fcdc: f64,
    pub ke_final_fcdc: f64,
    pub converged: bool,
}

/// Kinetic energy per grain in units of F_c δ_c (pair constants).
pub fn ke_per_grain_fcdc(sim: &Simulation) -> f64 {
    if sim.is_empty() {
        return 0.0;
    }
    sim.kinetic_energy() / sim.len() as f64 / sim.material.energy_unit()
}

/// Relaxes `sim` in place until E_kin/N < threshold (see module docs). The simulation's
/// own `velocity_damping` is restored afterwards.
pub fn relax(
    sim: &mut Simulation,
    p: &RelaxParams,
    progress: Option<&ProgressBar>,
) -> Result<RelaxOutcome, RunError> {
    relax_keyed(sim, p, "sample.relax", progress)
}

/// [`relax`] with messages naming the table `key` (e.g. "sample.expansion.relax").
pub fn relax_keyed(
    sim: &mut Simulation,
    p: &RelaxParams,
    key: &str,
    progress: Option<&ProgressBar>,
) -> Result<RelaxOutcome, RunError> {
    p.validate(key)?;
    if p.damping == RelaxDamping::Viscoelastic && sim.effects.damping == Damping::None {
        return Err(InputError::invalid(
            format!("{key}.damping"),
            "\"viscoelastic\" relaxation needs contact damping in the effects (damping = \"viscoelastic\" or \"constant\"); or use damping = \"velocity\"",
        )
        .into());
    }
    let saved = sim.velocity_damping;
    sim.velocity_damping = match p.damping {
        RelaxDamping::Velocity => Some(p.velocity_factor),
        RelaxDamping::Viscoelastic => None,
    };
    let ke_start = ke_per_grain_fcdc(sim);
    let mut steps = 0u64;
    let mut ke = ke_start;
    let mut converged = false;
    let result = (|| -> Result<(), RunError> {
        while steps < p.max_steps {
            sim.step()?;
            steps += 1;
            if p.reset_every > 0 && steps.is_multiple_of(p.reset_every) {
                sim.reset_contacts()?;
            }
            if steps.is_multiple_of(p.check_every) || steps == p.max_steps {
                ke = ke_per_grain_fcdc(sim);
                if steps >= p.min_steps && ke < p.ke_per_grain_fcdc {
                    converged = true;
                    break;
                }
            }
            if let Some(pb) = progress
                && steps.is_multiple_of(1000)
            {
                pb.set_message(format!(
                    "relaxing: step {steps}, E_kin/N = {ke:.2e} F_c δ_c (target {:.1e})",
                    p.ke_per_grain_fcdc
                ));
                pb.tick();
            }
        }
        Ok(())
    })();
    sim.velocity_damping = saved;
    result?;
    let out = RelaxOutcome {
        steps,
        ke_start_fcdc: ke_start,
        ke_final_fcdc: ke,
        converged,
    };
    if !converged {
        let msg = format!(
            "the kinetic energy per grain is still {ke:.3e} F_c δ_c after {steps} steps (threshold {:.1e}): raise max_steps, raise ke_per_grain_fcdc, or use damping = \"velocity\" with a smaller velocity_factor",
            p.ke_per_grain_fcdc
        );
        match p.on_max_steps {
            OnMaxSteps::Error => {
                return Err(InputError::invalid(format!("{key}.max_steps"), msg).into());
            }
            OnMaxSteps::Warn => eprintln!("warning: {key}.max_steps: {msg}"),
        }
    }
    Ok(out)
}
