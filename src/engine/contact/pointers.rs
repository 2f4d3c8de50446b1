//! Contact pointers (Wada et al. 2007 §2.2): unit vectors fixed in each grain's body
//! frame, pointing at the contact when it was made; stored in the space frame here.

use nalgebra::{Matrix3, Vector3};

/// Rotates a body-fixed unit vector over one step by the grain's rotation
/// θ = ωΔt + ½ω̇Δt² (second-order Taylor of q̇ = ½(0, ω)⊗q; model.md §3.1), then
/// renormalises.
#[inline]
pub fn rotate(
    n: &Vector3<f64>,
    omega: &Vector3<f64>,
    omega_dot: &Vector3<f64>,
    dt: f64,
) -> Vector3<f64> {
    let wn = omega.cross(n);
    let m = n + dt * wn + 0.5 * dt * dt * (omega_dot.cross(n) + omega.cross(&wn));
    m / m.norm()
}

/// The same rotation as a linear map, M = I + Δt[ω]× + ½Δt²([ω̇]× + [ω]×[ω]×), built once
/// per grain and step and applied to each of its contact pointers with [`apply`].
#[inline]
pub fn step_rotation(omega: &Vector3<f64>, omega_dot: &Vector3<f64>, dt: f64) -> Matrix3<f64> {
    step_rotation_from(&rotation_vector(omega, omega_dot, dt), &(dt * omega))
}

/// The step rotation from θ = Δt ω + ½Δt² ω̇ and u = Δt ω: M = I + [θ]× + ½[u]×², written
/// out with [u]×² = u uᵀ − |u|² I (the same map as [`step_rotation`]'s series, without
/// the 3×3 matrix products).
#[inline]
pub fn step_rotation_from(theta: &Vector3<f64>, u: &Vector3<f64>) -> Matrix3<f64> {
    let h = 0.5 * u;
    let d = 1.0 - h.dot(u);
    let (hxy, hxz, hyz) = (h.x * u.y, h.x * u.z, h.y * u.z);
    Matrix3::new(
        d + h.x * u.x,
        hxy - theta.z,
        hxz + theta.y,
        hxy + theta.z,
        d + h.y * u.y,
        hyz - theta.x,
        hxz - theta.y,
        hyz + theta.x,
        d + h.z * u.z,
    )
}

/// The rotation vector of one step, θ = Δt ω + ½Δt² ω̇ [rad] (the same Taylor series).
#[inline]
pub fn rotation_vector(omega: &Vector3<f64>, omega_dot: &Vector3<f64>, dt: f64) -> Vector3<f64> {
    dt * (omega + 0.5 * dt * omega_dot)
}

/// The rotation of a grain in a step, as the contact kernels read it: θ and u = Δt ω
/// (48 B). The 3×3 step rotation is rebuilt from them where it is applied
/// ([`GrainRotation::matrix`]), the same function of the same numbers and so the same
/// bits as storing it. Positions are read from the grains' position array: the record
/// once held position, θ and the matrix in 128 B, which at 200,000 grains no longer fit
/// the caches (`docs/performance.md`, "Layout").
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct GrainRotation {
    /// Rotation vector of the step θ = Δt ω + ½Δt² ω̇ [rad] (zero for a frozen evaluation
    /// and for prescribed grains' ω̇).
    pub theta: Vector3<f64>,
    /// u = Δt ω [rad], the second input of [`step_rotation_from`].
    pub spin: Vector3<f64>,
}

impl GrainRotation {
    /// No rotation in the step (θ = u = 0: the identity, exactly).
    pub const NONE: Self = Self {
        theta: Vector3::new(0.0, 0.0, 0.0),
        spin: Vector3::new(0.0, 0.0, 0.0),
    };

    /// The step rotation of the grain's contact pointers ([`step_rotation_from`]).
    #[inline]
    pub fn matrix(&self) -> Matrix3<f64> {
        step_rotation_from(&self.theta, &self.spin)
    }
}

/// Applies a step rotation to a pointer and renormalises.
#[inline]
pub fn apply(m: &Matrix3<f64>, n: &Vector3<f64>) -> Vector3<f64> {
    let v = m * n;
    v * (1.0 / v.norm())
}

/// The Wada et al. 2007 (appendix) factor α = 1/(1 − (n·c)²/|c|²) that compensates for
/// the part of a pointer correction c lost in the renormalisation.
#[inline]
pub fn correction_factor(n: &Vector3<f64>, c: &Vector3<f64>) -> f64 {
    let c2 = c.norm_squared();
    let nc = n.dot(c);
    1.0 / (1.0 - nc * nc / c2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_about_z_matches_the_exact_angle_to_third_order() {
        let n = Vector3::new(1.0, 0.0, 0.0);
        let omega = Vector3::new(0.0, 0.0, 1e6); // rad/s
        let dt = 1e-9;
        let m = rotate(&n, &omega, &Vector3::zeros(), dt);
        let angle = m.y.atan2(m.x);
        assert!((angle - 1e-3).abs() < 1e-9, "angle {angle}");
        assert!((m.norm() - 1.0).abs() < 1e-15);
        let w_dot = Vector3::new(3e14, -1e14, 2e14);
        let a = rotate(&n, &omega, &w_dot, dt);
        let b = apply(&step_rotation(&omega, &w_dot, dt), &n);
        assert!(
            (a - b).norm() < 1e-15,
            "matrix and vector forms differ: {a:?} {b:?}"
        );
    }
}
