//! Error type of the SPH crate.

use std::path::PathBuf;

/// Errors of scene loading, validation and running.
#[derive(Debug, thiserror::Error)]
pub enum SphError {
    /// A scene key is invalid; the message names the key and the fix.
    #[error("scene {path}: {key}: {msg}")]
    Scene {
        /// Scene file.
        path: String,
        /// Offending key (dotted).
        key: String,
        /// What is wrong and how to fix it.
        msg: String,
    },
    /// The scene file does not parse.
    #[error("scene {path}: {msg}")]
    Parse {
        /// Scene file.
        path: String,
        /// Parser message.
        msg: String,
    },
    /// Time step collapsed.
    #[error(
        "time step {dt:e} s below the floor at t = {t:e} s (step {step}): the run is unstable; lower cfl, switch on artificial stress or raise dx"
    )]
    TimeStep {
        /// Proposed dt (s).
        dt: f64,
        /// Time (s).
        t: f64,
        /// Step number.
        step: u64,
    },
    /// The state became non-finite (e.g. a fixed Δt far above the CFL limit).
    #[error(
        "particle {particle} has a non-finite state at t = {t:e} s (step {step}): the run is unstable; use the CFL step (remove numerics.dt_fixed) or lower it"
    )]
    NonFinite {
        /// First offending particle.
        particle: usize,
        /// Time (s).
        t: f64,
        /// Step number.
        step: u64,
    },
    /// A density left the physical range 0 < ρ ≤ ρ_max, i.e. 0 < φ ≤ 1 with φ = ρ/ρ_s for
    /// the porous material (no denser than its solid matrix); ρ_max is unbounded for the
    /// elastic test material ([`crate::material::Material::rho_max`]).
    #[error(
        "particle {particle} has density {rho:e} kg/m³ (filling factor φ = ρ/ρ_s = {phi:e}) at t = {t:e} s (step {step}), outside the physical range {}: a step compressed or expanded it further than the material allows; lower numerics.cfl (or numerics.dt_fixed), or check the material (rho_s_kg_m3, k0_Pa, sigma_cap_Pa)",
        physical_range(.rho_max)
    )]
    Density {
        /// First offending particle.
        particle: usize,
        /// Its density (kg/m³).
        rho: f64,
        /// Its filling factor ρ/ρ_s.
        phi: f64,
        /// Largest physical density (kg/m³).
        rho_max: f64,
        /// Time (s).
        t: f64,
        /// Step number.
        step: u64,
    },
    /// A fixed time step exceeds the Courant limit of the current state.
    #[error(
        "numerics.dt_fixed = {dt:e} s exceeds the Courant-number-1 limit {limit:e} s at step {step}: the run would be unstable; lower dt_fixed or remove it to use the CFL step"
    )]
    FixedDtUnstable {
        /// The fixed step (s).
        dt: f64,
        /// The limit (s).
        limit: f64,
        /// Step number.
        step: u64,
    },
    /// A Courant number above 1: the CFL step would exceed the signal crossing time of h.
    #[error(
        "numerics.cfl = {cfl} is above the Courant limit 1 (the step would outrun the sound signal across h): use 0.3"
    )]
    CourantAboveLimit {
        /// The Courant number given.
        cfl: f64,
    },
    /// A periodic box is shorter than two neighbour-search radii (or shrank below that).
    #[error(
        "periodic axis {axis} has length {len:e} m at step {step}, below two search radii ({need:e} m): minimum image is ambiguous; widen the periodic box, lower numerics.dx_m, or stop the box deformation earlier"
    )]
    PeriodTooShort {
        /// Axis (0, 1, 2).
        axis: usize,
        /// Current period (m).
        len: f64,
        /// Shortest allowed period (m).
        need: f64,
        /// Step number.
        step: u64,
    },
    /// The material check failed.
    #[error("{0}")]
    Material(String),
    /// A command-line flag is invalid; the message says the fix.
    #[error("{flag}: {msg}")]
    Flag {
        /// The flag, e.g. `--checkpoint-every`.
        flag: String,
        /// What is wrong and how to fix it.
        msg: String,
    },
    /// Stopped by Ctrl-C / SIGTERM (or a test's step limit) after writing a checkpoint.
    #[error("interrupted at step {step}; checkpoint written to {}", checkpoint.display())]
    Interrupted {
        /// Steps done.
        step: u64,
        /// The checkpoint written.
        checkpoint: PathBuf,
    },
    /// A checkpoint refused, a locked run directory, a durable write failed.
    #[error(transparent)]
    Persist(#[from] dustcal_persist::PersistError),
    /// I/O failure.
    // The cause is part of the message, not an error source: a chain printer would repeat it.
    #[error("{path}: {cause}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
}

/// The physical density range of [`SphError::Density`] in words.
fn physical_range(rho_max: &f64) -> String {
    if rho_max.is_finite() {
        format!("0 < ρ ≤ {rho_max:e} kg/m³ (0 < φ ≤ 1: never denser than the solid matrix)")
    } else {
        "ρ > 0".into()
    }
}
