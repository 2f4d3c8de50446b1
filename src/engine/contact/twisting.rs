//! Twisting spring (Dominik & Tielens 1997; Wada et al. 2007 §2.5; model.md §3.4).

use crate::engine::lanes::Vector;

/// Integrates the twisting angle over one step: φ += Δt (Δω^n + ½Δt Δω̇^n)·n_c^{n+1}
/// (model.md §3.4, the new normal on both ends: it turns by O(Δt) per step), written with
/// the grains' rotation vectors of the step θ = Δt ω + ½Δt² ω̇
/// ([`crate::engine::contact::pointers::rotation_vector`]): φ += (θ_i − θ_j)·n_c.
#[inline]
pub fn advance_by<V: Vector>(phi: V::Real, theta_i: &V, theta_j: &V, n: &V) -> V::Real {
    phi + (*theta_i - *theta_j).dot(n)
}

/// Torque on grain i from U_t = ½ k_t φ²: τ_i = −k_t φ n_c (j gets −τ_i).
#[inline]
pub fn torque<V: Vector>(k_t: f64, phi: V::Real, n: &V) -> V {
    n.scale(phi * -k_t)
}

/// Inelastic limit on |φ| (both signs; the original code limits only φ > 0, a bug,
/// model.md §3.5 step 4). Returns the limited angle.
#[inline]
pub fn limit(phi: f64, phi_crit: f64) -> f64 {
    if phi.abs() > phi_crit {
        phi_crit.copysign(phi)
    } else {
        phi
    }
}

/// Energy dissipated by a limit: the work k_t φ_crit (|φ| − φ_crit) of the yield torque
/// over the slip (model.md §3.5 note 5).
#[inline]
pub fn dissipation(k_t: f64, phi: f64, phi_crit: f64) -> f64 {
    k_t * phi_crit * (phi.abs() - phi_crit).max(0.0)
}

/// Elastic energy ½ k_t φ² [erg].
#[inline]
pub fn potential(k_t: f64, phi: f64) -> f64 {
    0.5 * k_t * phi * phi
}
