//! The set of effects a scene calls for, and the choice of the force kernel specialised
//! for exactly that set (docs/engine.md "Effects a scene calls for").
//!
//! The tangential springs, normal damping and the energy ledger are compile-time
//! parameters of the pair and wall kernels ([`crate::engine::kernel`]): one `match` per step
//! picks the monomorphised kernel, so a disabled one has no code in the inner loop,
//! no per-contact state (its arrays have length zero) and no diagnostics. Glue is a
//! run-time branch per pair (`Option<Glue>`, read by every pair; κ = 1 without it) and
//! has no per-contact state of its own. Gravity, walls and snapshots are per-step (not
//! per-contact) effects and cost nothing when off.

use serde::{Deserialize, Serialize};

use crate::error::InputError;

/// A tangential spring: off, elastic only, or elastic with its inelastic limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Spring {
    Off = 0,
    Elastic = 1,
    Inelastic = 2,
}

impl Spring {
    pub fn on(self) -> bool {
        self != Spring::Off
    }
}

/// Normal damping model (model.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Damping {
    None,
    /// F += c_v a v_n with c_v = 2 T_vis E*/ν² (Krijt et al. 2013).
    Viscoelastic,
    /// F += c v_n with the material's constant coefficient.
    Constant,
}

/// What the stored overlap of a new contact starts at (model.md §8.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingStart {
    /// The overlap at creation: no spurious kick (our default).
    Overlap,
    /// Zero, as the original code: a kick c_v a δ on the first step.
    Zero,
}

/// Where the glue factor κ is evaluated (paper §4.1; model.md §4.5, §10.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GlueReference {
    /// Pair midpoint: symmetric in i and j (default).
    Midpoint,
    /// The higher-index grain only, as the original code.
    HigherIndex,
}

/// The glue factor κ(d) = 1 + (κ_max − 1) max(0, 1 − d/(L r)) on the pair's JKR
/// normal force and potential near the glue plates (paper §4.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Glue {
    /// κ_max at the plate (paper: 2; 1.5–3 tested).
    pub kappa_max: f64,
    /// Ramp length L in grain radii (paper: 8).
    pub distance_radii: f64,
    /// Where d is measured from: the distance of that point to the closest glue plate
    /// surface.
    pub reference: GlueReference,
    /// Multiplier of the glue plates' own adhesion (1 = unchanged; the original code used 3).
    pub wall_multiplier: f64,
}

impl Default for Glue {
    fn default() -> Self {
        Self {
            kappa_max: 2.0,
            distance_radii: 8.0,
            reference: GlueReference::Midpoint,
            wall_multiplier: 1.0,
        }
    }
}

impl Glue {
    /// κ at distance `d` [cm] from the closest plate, for grain radius `radius` [cm].
    #[inline]
    pub fn kappa(&self, d: f64, radius: f64) -> f64 {
        1.0 + (self.kappa_max - 1.0) * (1.0 - d / (self.distance_radii * radius)).max(0.0)
    }

    pub fn validate(&self) -> Result<(), InputError> {
        if !(self.kappa_max.is_finite() && self.kappa_max >= 1.0) {
            return Err(InputError::invalid(
                "effects.glue.kappa_max",
                "must be ≥ 1 (1 = no glue; the paper uses 2)",
            ));
        }
        if !(self.distance_radii.is_finite() && self.distance_radii > 0.0) {
            return Err(InputError::invalid(
                "effects.glue.distance_radii",
                "must be a positive number of radii (paper: 8)",
            ));
        }
        if !(self.wall_multiplier.is_finite() && self.wall_multiplier > 0.0) {
            return Err(InputError::invalid(
                "effects.glue.wall_multiplier",
                "must be positive (1 = unchanged)",
            ));
        }
        Ok(())
    }
}

/// The effects of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Effects {
    pub rolling: Spring,
    pub sliding: Spring,
    pub twisting: Spring,
    pub damping: Damping,
    pub damping_start: DampingStart,
    /// Gravity along −y, g = 981 cm s⁻² (model.md §1.1).
    pub gravity: bool,
    /// Energy ledger by channel (costs a potential-energy evaluation per contact).
    pub ledger: bool,
    /// Glue near the plates flagged `glue` (tensile and shear tests).
    pub glue: Option<Glue>,
}

impl Default for Effects {
    /// Everything of the paper's model on: all springs with inelastic limits,
    /// viscoelastic damping; no gravity, no ledger, no glue.
    fn default() -> Self {
        Self {
            rolling: Spring::Inelastic,
            sliding: Spring::Inelastic,
            twisting: Spring::Inelastic,
            damping: Damping::Viscoelastic,
            damping_start: DampingStart::Overlap,
            gravity: false,
            ledger: false,
            glue: None,
        }
    }
}

impl Effects {
    /// The glue of a plate test: `[effects.glue]` if the scene sets it, else the paper's
    /// (κ_max = 2 over 8 r; [P] §4.1).
    pub fn plate_glue(&self) -> Glue {
        self.glue.unwrap_or_default()
    }

    /// Nothing but JKR.
    pub fn none() -> Self {
        Self {
            rolling: Spring::Off,
            sliding: Spring::Off,
            twisting: Spring::Off,
            damping: Damping::None,
            damping_start: DampingStart::Overlap,
            gravity: false,
            ledger: false,
            glue: None,
        }
    }

    /// Whether contacts carry pointers (rolling or sliding on).
    pub fn pointers(&self) -> bool {
        self.rolling.on() || self.sliding.on()
    }

    pub fn damped(&self) -> bool {
        self.damping != Damping::None
    }

    /// The list of effect names that run, for summaries.
    pub fn names(&self) -> Vec<String> {
        let mut v = vec!["jkr".to_string()];
        let spring = |name: &str, s: Spring, v: &mut Vec<String>| match s {
            Spring::Off => {}
            Spring::Elastic => v.push(name.to_string()),
            Spring::Inelastic => {
                v.push(name.to_string());
                v.push(format!("{name}_inelastic"));
            }
        };
        spring("rolling", self.rolling, &mut v);
        spring("sliding", self.sliding, &mut v);
        spring("twisting", self.twisting, &mut v);
        match self.damping {
            Damping::None => {}
            Damping::Viscoelastic => v.push("damping_viscoelastic".into()),
            Damping::Constant => v.push("damping_constant".into()),
        }
        if self.gravity {
            v.push("gravity".into());
        }
        if self.ledger {
            v.push("ledger".into());
        }
        if self.glue.is_some() {
            v.push("glue".into());
        }
        v
    }

    pub fn validate(&self) -> Result<(), InputError> {
        if let Some(g) = &self.glue {
            g.validate()?;
        }
        Ok(())
    }
}
