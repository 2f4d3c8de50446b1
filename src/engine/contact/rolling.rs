//! Rolling spring (Dominik & Tielens 1997; Wada et al. 2007 §2.4; model.md §3.3).

use nalgebra::Vector3;

use super::pointers::correction_factor;
use crate::engine::lanes::{Real, Vector};

/// The pointer correction c = (1 − ξ_crit/|D|) D for D = lever·(n1 + n_other), or
/// `None` below the threshold (model.md §3.5 step 2).
#[inline]
fn correction(
    n1: &Vector3<f64>,
    n_other: &Vector3<f64>,
    lever: f64,
    xi_crit: f64,
) -> Option<(Vector3<f64>, f64)> {
    let d = lever * (n1 + n_other);
    let dn = d.norm();
    (dn > xi_crit).then(|| ((1.0 - xi_crit / dn) * d, dn - xi_crit))
}

/// Inelastic limit of a pair: ξ_r = R(n1 + n2); each pointer moves by −α c / r (r = 2R),
/// so ξ_r drops by c. Returns the slip |ξ_r| − ξ_crit if it fired (dissipating
/// k_r ξ_crit × slip).
#[inline(always)]
pub fn limit_pair(
    n1: &mut Vector3<f64>,
    n2: &mut Vector3<f64>,
    reduced_radius: f64,
    xi_crit: f64,
) -> Option<f64> {
    // Cheap test first: most contacts of a step stay below the threshold.
    if reduced_radius * reduced_radius * (*n1 + *n2).norm_squared() <= xi_crit * xi_crit {
        return None;
    }
    limit_pair_slow(n1, n2, reduced_radius, xi_crit)
}

#[cold]
#[inline(never)]
fn limit_pair_slow(
    n1: &mut Vector3<f64>,
    n2: &mut Vector3<f64>,
    reduced_radius: f64,
    xi_crit: f64,
) -> Option<f64> {
    let (c, slip) = correction(n1, n2, reduced_radius, xi_crit)?;
    let radius = 2.0 * reduced_radius;
    *n1 -= correction_factor(n1, &c) / radius * c;
    *n2 -= correction_factor(n2, &c) / radius * c;
    n1.normalize_mut();
    n2.normalize_mut();
    Some(slip)
}

/// Inelastic limit of a wall contact: ξ_r = r(n1 + n_w) with the wall pointer n_w
/// fixed; n1 moves by −α c / r. Returns the change of n1 and the slip, or `None`.
#[inline]
pub fn limit_wall(
    n1: &mut Vector3<f64>,
    n_wall: &Vector3<f64>,
    radius: f64,
    xi_crit: f64,
) -> Option<(Vector3<f64>, f64)> {
    let (c, slip) = correction(n1, n_wall, radius, xi_crit)?;
    let old = *n1;
    *n1 -= correction_factor(n1, &c) / radius * c;
    n1.normalize_mut();
    Some((*n1 - old, slip))
}

/// Torque on grain i from U_r = ½ k_r R² |n1 + n2|²: τ_i = −k_r R² n1×n2 (j gets −τ_i).
#[inline]
pub fn torque<V: Vector>(k_r: f64, lever: f64, n1: &V, n2: &V) -> V {
    n1.cross(n2).scale(V::Real::lit(-k_r * lever * lever))
}

/// Elastic energy ½ k_r R² |n1 + n2|² [erg].
#[inline]
pub fn potential(k_r: f64, lever: f64, n1: &Vector3<f64>, n2: &Vector3<f64>) -> f64 {
    0.5 * k_r * lever * lever * (n1 + n2).norm_squared()
}
