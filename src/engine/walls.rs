//! Plane walls with prescribed motion (model.md §4).
//!
//! A wall is an infinite plane through `position` with inward unit normal `normal`;
//! its surface is the plane itself (a grain touches it when its centre is closer than
//! r). The distance is signed, so a grain can never be pulled through a wall from the
//! far side (the absolute-distance pitfall of model.md §8.3): a grain found behind a
//! wall is reported, not attracted back.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::InputError;

/// Per-wall interaction modifiers (model.md §4.6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WallModifiers {
    /// Multiplies the JKR wall force (the original `compression_modifier`).
    pub compression: f64,
    pub rolling: f64,
    pub sliding: f64,
    pub twisting: f64,
}

impl Default for WallModifiers {
    fn default() -> Self {
        Self {
            compression: 1.0,
            rolling: 1.0,
            sliding: 1.0,
            twisting: 1.0,
        }
    }
}

/// A plane wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    pub name: String,
    /// A point of the plane [cm].
    pub position: Vector3<f64>,
    /// Inward unit normal.
    pub normal: Vector3<f64>,
    /// Prescribed velocity [cm s⁻¹].
    pub velocity: Vector3<f64>,
    pub modifiers: WallModifiers,
    /// Whether pairs near this wall are glued (a plate of the tensile/shear tests).
    pub glue: bool,
    /// Force the grains exert on the wall this step (JKR + sliding, damping excluded) [dyn].
    #[serde(default)]
    pub force: Vector3<f64>,
    /// Total force on the grains from this wall this step, damping included [dyn].
    #[serde(default)]
    pub force_on_grains: Vector3<f64>,
}

impl Wall {
    pub fn new(
        name: &str,
        position: Vector3<f64>,
        normal: Vector3<f64>,
    ) -> Result<Self, InputError> {
        let n = normal.norm();
        if !(n.is_finite() && n > 0.0 && position.iter().all(|v| v.is_finite())) {
            return Err(InputError::invalid(
                format!("walls.{name}"),
                "position and normal must be finite and the normal non-zero",
            ));
        }
        Ok(Self {
            name: name.to_string(),
            position,
            normal: normal / n,
            velocity: Vector3::zeros(),
            modifiers: WallModifiers::default(),
            glue: false,
            force: Vector3::zeros(),
            force_on_grains: Vector3::zeros(),
        })
    }

    /// Signed distance of a point from the wall surface along the inward normal [cm].
    #[inline]
    pub fn distance(&self, x: &Vector3<f64>) -> f64 {
        (x - self.position).dot(&self.normal)
    }

    /// Pressure the grains exert on the wall along its normal, positive when pushing
    /// the wall outward (compression), for area `area` [cm²]; in Pa.
    pub fn normal_pressure_pa(&self, area: f64) -> f64 {
        -self.force.dot(&self.normal) / area * crate::material::PA_PER_BA
    }
}
