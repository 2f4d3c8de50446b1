//! Hypoelastic deviatoric stress: Hooke with the Jaumann rate, and the von Mises return.
//!
//! Convention: (∇v)_αβ = ∂v_α/∂x_β; S is the 3×3 deviatoric stress (Pa), tension positive.

use nalgebra::Matrix3;

/// dS/dt = 2μ(ε̇ − ⅓ tr ε̇ I) + R·S − S·R, ε̇ = sym ∇v, R = skew ∇v (continuum.md §1.1; Libersky &
/// Petschek 1991; miluphcuda writes S·Rᵀ + R·S, identical).
#[inline]
pub fn jaumann_rate(grad_v: &Matrix3<f64>, s: &Matrix3<f64>, mu: f64) -> Matrix3<f64> {
    let eps = 0.5 * (grad_v + grad_v.transpose());
    let rot = 0.5 * (grad_v - grad_v.transpose());
    let tr = eps.trace() / 3.0;
    let mut dev = eps;
    dev[(0, 0)] -= tr;
    dev[(1, 1)] -= tr;
    dev[(2, 2)] -= tr;
    2.0 * mu * dev + rot * s - s * rot
}

/// J2 = ½ S:S.
#[inline]
pub fn j2(s: &Matrix3<f64>) -> f64 {
    0.5 * s.component_mul(s).sum()
}

/// Von Mises equivalent stress √(3 J2) (Pa).
#[inline]
pub fn von_mises(s: &Matrix3<f64>) -> f64 {
    (3.0 * j2(s)).sqrt()
}

/// The form of the radial-return factor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ReturnForm {
    /// f = min(1, Y/√(3J2)): lands exactly on the yield surface (continuum.md §1.5).
    #[default]
    Sqrt,
    /// f = min(1, Y²/(3J2)) (Benz & Asphaug 1994; miluphcuda VON_MISES): compatibility only.
    Squared,
}

/// Radial return S ← f S (continuum.md §1.5); returns the factor f.
#[inline]
pub fn radial_return(s: &mut Matrix3<f64>, yield_y: f64, form: ReturnForm) -> f64 {
    let three_j2 = 3.0 * j2(s);
    if three_j2 <= yield_y * yield_y {
        return 1.0;
    }
    let f = match form {
        ReturnForm::Sqrt => yield_y / three_j2.sqrt(),
        ReturnForm::Squared => yield_y * yield_y / three_j2,
    };
    *s *= f;
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rk4(s0: Matrix3<f64>, g: &Matrix3<f64>, mu: f64, dt: f64, n: usize) -> Matrix3<f64> {
        let mut s = s0;
        for _ in 0..n {
            let k1 = jaumann_rate(g, &s, mu);
            let k2 = jaumann_rate(g, &(s + 0.5 * dt * k1), mu);
            let k3 = jaumann_rate(g, &(s + 0.5 * dt * k2), mu);
            let k4 = jaumann_rate(g, &(s + dt * k3), mu);
            s += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        s
    }

    #[test]
    fn t3_simple_shear_matches_dienes() {
        // v_x = γ̇ y: S_xy = μ sin γ, S_xx = −S_yy = μ(1 − cos γ) (Dienes 1979).
        let mu = 3.0;
        let gdot = 1.0;
        let mut g = Matrix3::zeros();
        g[(0, 1)] = gdot;
        let dt = 1e-3;
        let mut s = Matrix3::zeros();
        let mut t = 0.0;
        for _ in 0..8 {
            let n = 785; // γ advances by ≈ 0.785 per block, up to 2π
            s = rk4(s, &g, mu, dt, n);
            t += n as f64 * dt;
            let gam = gdot * t;
            assert!((s[(0, 1)] - mu * gam.sin()).abs() < 1e-9, "γ={gam}");
            assert!((s[(1, 0)] - s[(0, 1)]).abs() < 1e-12);
            assert!((s[(0, 0)] - mu * (1.0 - gam.cos())).abs() < 1e-9);
            assert!((s[(1, 1)] + mu * (1.0 - gam.cos())).abs() < 1e-9);
            assert!(s[(2, 2)].abs() < 1e-12);
        }
    }

    #[test]
    fn t3_rigid_rotation_rotates_prestress() {
        // ∇v = W (skew): S(t) = Q S0 Qᵀ with Q the rotation by ωt about z.
        let w = 0.7;
        let mut g = Matrix3::zeros();
        g[(0, 1)] = -w;
        g[(1, 0)] = w;
        let s0 = Matrix3::new(2.0, 0.5, 0.0, 0.5, -1.0, 0.3, 0.0, 0.3, -1.0);
        let t = 1.9;
        let n = 1900;
        let s = rk4(s0, &g, 5.0, t / n as f64, n);
        let (c, si) = ((w * t).cos(), (w * t).sin());
        let q = Matrix3::new(c, -si, 0.0, si, c, 0.0, 0.0, 0.0, 1.0);
        let want = q * s0 * q.transpose();
        assert!((s - want).norm() < 1e-9, "{s} vs {want}");
    }

    #[test]
    fn t4_radial_return_lands_on_y_and_keeps_direction() {
        let y = 1000.0;
        let dir = Matrix3::new(1.0, 0.3, 0.0, 0.3, -0.4, 0.1, 0.0, 0.1, -0.6);
        let scale = 2.0 * y / von_mises(&dir);
        let trial = dir * scale;
        assert!((von_mises(&trial) - 2.0 * y).abs() < 1e-9);
        let mut s = trial;
        let f = radial_return(&mut s, y, ReturnForm::Sqrt);
        assert!((f - 0.5).abs() < 1e-12);
        assert!((von_mises(&s) - y).abs() < 1e-9);
        assert!((s / s.norm() - dir / dir.norm()).norm() < 1e-12);
        let mut sq = trial;
        radial_return(&mut sq, y, ReturnForm::Squared);
        assert!(
            (von_mises(&sq) - 0.5 * y).abs() < 1e-9,
            "squared form gives Y/2"
        );
        let below = dir * (0.9 * y / von_mises(&dir));
        let mut b = below;
        assert_eq!(radial_return(&mut b, y, ReturnForm::Sqrt), 1.0);
        assert_eq!(b, below);
    }
}
