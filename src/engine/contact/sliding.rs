//! Sliding spring (Wada et al. 2007 §2.3; model.md §3.2), particle–particle.

use nalgebra::Vector3;

use super::pointers::correction_factor;
use crate::engine::lanes::{Real, Vector};

/// Tangential part ζ of Δn = n1 − n2 with respect to the contact normal n_c; the
/// sliding displacement is ξ_s = r ζ.
#[inline]
pub fn zeta<V: Vector>(n1: &V, n2: &V, nc: &V) -> (V, V::Real) {
    let dn = *n1 - *n2;
    let dn_n = dn.dot(nc);
    (dn - nc.scale(dn_n), dn_n)
}

/// Inelastic limit: if |ξ_s| = r|ζ| > ξ_crit, moves both pointers so that the
/// displacement returns to the threshold (model.md §3.5 step 1). Returns the slip
/// |ξ_s| − ξ_crit if it fired (the energy dissipated is k_s ξ_crit × slip).
/// Kept out of line: it fires on few contacts per step.
#[cold]
#[inline(never)]
pub fn limit(
    n1: &mut Vector3<f64>,
    n2: &mut Vector3<f64>,
    nc: &Vector3<f64>,
    radius: f64,
    xi_crit: f64,
) -> Option<f64> {
    let (z, _) = zeta(n1, n2, nc);
    let d = radius * z;
    let dn = d.norm();
    if dn <= xi_crit {
        return None;
    }
    let c = (1.0 - xi_crit / dn) * d;
    let a1 = correction_factor(n1, &c);
    let a2 = correction_factor(n2, &c);
    *n1 -= a1 / (2.0 * radius) * c;
    *n2 += a2 / (2.0 * radius) * c;
    n1.normalize_mut();
    n2.normalize_mut();
    Some(dn - xi_crit)
}

/// ζ after the inelastic limit (if `inelastic`; model.md §3.5 step 1), computed once; returns
/// (ζ, Δn·n_c, slip) with slip > 0 if the limit fired.
#[inline(always)]
pub fn limited_zeta(
    inelastic: bool,
    n1: &mut Vector3<f64>,
    n2: &mut Vector3<f64>,
    nc: &Vector3<f64>,
    radius: f64,
    xi_crit: f64,
) -> (Vector3<f64>, f64, f64) {
    let (z, dn_n) = zeta(n1, n2, nc);
    if inelastic && radius * radius * z.norm_squared() > xi_crit * xi_crit {
        let slip = limit(n1, n2, nc, radius, xi_crit).unwrap_or(0.0);
        let (z, dn_n) = zeta(n1, n2, nc);
        return (z, dn_n, slip);
    }
    (z, dn_n, 0.0)
}

/// Force on grain i and torques on i and j for a given ζ (see [`force_torque`]).
#[inline]
pub fn force_torque_from<V: Vector>(
    k_s: f64,
    radius: f64,
    n1: &V,
    n2: &V,
    z: &V,
    dn_n: V::Real,
    dist: V::Real,
) -> (V, V, V) {
    let kr2 = k_s * radius * radius;
    (
        z.scale(dn_n * kr2 / dist),
        n1.cross(z).scale(V::Real::lit(-kr2)),
        n2.cross(z).scale(V::Real::lit(kr2)),
    )
}

/// Force on grain i, torque on i and torque on j from U_s = ½ k_s r² |ζ|²
/// (model.md §3.2): F_i = k_s r² (Δn·n_c)/d ζ, τ_i = −k_s r² n1×ζ, τ_j = k_s r² n2×ζ.
#[inline]
pub fn force_torque(
    k_s: f64,
    radius: f64,
    n1: &Vector3<f64>,
    n2: &Vector3<f64>,
    nc: &Vector3<f64>,
    dist: f64,
) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let (z, dn_n) = zeta(n1, n2, nc);
    force_torque_from(k_s, radius, n1, n2, &z, dn_n, dist)
}

/// Elastic energy ½ k_s r² |ζ|² [erg].
#[inline]
pub fn potential(
    k_s: f64,
    radius: f64,
    n1: &Vector3<f64>,
    n2: &Vector3<f64>,
    nc: &Vector3<f64>,
) -> f64 {
    0.5 * k_s * radius * radius * zeta(n1, n2, nc).0.norm_squared()
}
