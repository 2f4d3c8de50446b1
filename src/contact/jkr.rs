//! JKR normal interaction (Johnson, Kendall & Roberts 1971; Dominik & Tielens 1997;
//! Wada et al. 2007): contact radius from overlap, force and potential.

use crate::material::JkrConstants;

/// Maximum Newton iterations of the a(δ) solve. Near the double root at δ = −δ_c the
/// convergence is only linear; 60 iterations reach round-off even there.
pub const MAX_NEWTON_ITERATIONS: u32 = 60;
/// Relative Newton step below which the iteration stops: with quadratic convergence the
/// iterate after such a step is accurate to ~(1e-7)² = 1e-14 (near the double root at
/// −δ_c the overlap residual is quadratic in the error of a, so it stays below 1e-12).
pub const NEWTON_TOLERANCE: f64 = 1e-7;

/// Overlap for a given contact radius, δ/δ₀ = 3α² − 2α^{1/2} with α = a/a₀
/// (Wada et al. 2007 Eq. 4; md-model §2).
#[inline]
pub fn overlap_from_radius(c: &JkrConstants, a: f64) -> f64 {
    let alpha = a / c.a0;
    c.delta0 * (3.0 * alpha * alpha - 2.0 * alpha.sqrt())
}

/// Contact radius a(δ) on the stable branch, δ clamped to ≥ −δ_c.
///
/// Newton on x = √a for f(x) = x⁴ − (2/3) a₀^{3/2} x − δR = 0 (md-model §2), seeded
/// with a_guess = a_c + (a₀ − a_c)√((δ+δ_c)/(δ₀+δ_c)) (the original GPU seed). f is
/// convex for x > 0, so from the right of the root Newton descends monotonically.
#[inline]
pub fn contact_radius(c: &JkrConstants, delta: f64) -> f64 {
    contact_radius_counted(c, delta).0
}

/// As [`contact_radius`], also returning the number of Newton iterations used.
#[inline]
pub fn contact_radius_counted(c: &JkrConstants, delta: f64) -> (f64, u32) {
    let delta = delta.max(-c.delta_c);
    let a0_32 = c.a0 * c.a0.sqrt();
    let rhs = delta * c.reduced_radius;
    let seed = c.a_c + (c.a0 - c.a_c) * ((delta + c.delta_c) / (c.delta0 + c.delta_c)).sqrt();
    // The seed lies left of the root for δ < δ₀; the first Newton step then overshoots
    // to the right, after which the iteration is monotone. Start from max(seed, x_c).
    let x_c = c.a_c.sqrt();
    let mut x = seed.sqrt().max(x_c);
    let mut it = 0;
    while it < MAX_NEWTON_ITERATIONS {
        it += 1;
        let x3 = x * x * x;
        let fp = 4.0 * x3 - 2.0 / 3.0 * a0_32;
        let f = x3 * x - 2.0 / 3.0 * a0_32 * x - rhs;
        if fp <= 0.0 {
            // At (or numerically below) the turning point x_c: the double root.
            x = x_c;
            break;
        }
        let step = f / fp;
        let next = (x - step).max(x_c);
        let done = (next - x).abs() <= NEWTON_TOLERANCE * next;
        x = next;
        if done {
            break;
        }
    }
    (x * x, it)
}

/// Normal force F(a) = F_c(4α³ − 4α^{3/2}) [dyn], positive = repulsive
/// (Wada et al. 2007 Eq. 3; md-model §2).
#[inline]
pub fn force(c: &JkrConstants, a: f64) -> f64 {
    let alpha = a / c.a0;
    let s = alpha.sqrt();
    4.0 * c.f_c * alpha * (alpha * alpha - s)
}

/// Potential U(a) = 4·6^{1/3} F_c δ_c [(4/5)α⁵ − (4/3)α^{7/2} + (1/3)α²] [erg], zero at
/// a = 0, with dU/dδ = F (Wada et al. 2007 Eq. 9; md-model §2).
#[inline]
pub fn potential(c: &JkrConstants, a: f64) -> f64 {
    let alpha = a / c.a0;
    let a2 = alpha * alpha;
    let s = alpha.sqrt();
    4.0 * 6f64.cbrt()
        * c.f_c
        * c.delta_c
        * a2
        * (0.8 * a2 * alpha - 4.0 / 3.0 * alpha * s + 1.0 / 3.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::Material;

    fn pair() -> JkrConstants {
        Material::silicate().pair
    }

    #[test]
    fn force_vanishes_at_equilibrium_overlap() {
        let c = pair();
        let a = contact_radius(&c, c.delta0);
        assert!((a / c.a0 - 1.0).abs() < 1e-13, "a(δ₀) = {a}, a₀ = {}", c.a0);
        assert!(force(&c, a).abs() < 1e-12 * c.f_c);
    }

    #[test]
    fn minimum_force_is_minus_fc_at_two_to_minus_two_thirds_a0() {
        let c = pair();
        let alpha_min = 2f64.powf(-2.0 / 3.0);
        assert!((force(&c, alpha_min * c.a0) / c.f_c + 1.0).abs() < 1e-14);
        // and it is the minimum over the stable branch
        let fmin = (0..=10_000)
            .map(|k| {
                let d = -c.delta_c + (c.delta0 + c.delta_c) * k as f64 / 10_000.0;
                force(&c, contact_radius(&c, d))
            })
            .fold(f64::INFINITY, f64::min);
        assert!((fmin / c.f_c + 1.0).abs() < 1e-6, "min F = {fmin}");
    }

    #[test]
    fn force_at_pull_off_point_is_five_ninths_fc() {
        let c = pair();
        let a = contact_radius(&c, -c.delta_c);
        assert!((a / c.a_c - 1.0).abs() < 1e-7, "a(−δc)/a_c = {}", a / c.a_c);
        assert!((force(&c, a) / c.f_c + 5.0 / 9.0).abs() < 1e-10);
    }

    #[test]
    fn residual_is_at_round_off_over_the_whole_range() {
        let c = pair();
        let mut worst = 0.0f64;
        for k in 0..=200_000 {
            // dense near −δc, then out to 100 δ₀
            let t = k as f64 / 200_000.0;
            let delta = -c.delta_c + t * t * (100.0 * c.delta0 + c.delta_c);
            let (a, it) = contact_radius_counted(&c, delta);
            assert!(it <= MAX_NEWTON_ITERATIONS);
            let res = (overlap_from_radius(&c, a) - delta).abs() / c.delta0.max(delta.abs());
            worst = worst.max(res);
        }
        assert!(worst <= 1e-12, "worst relative residual {worst:e}");
    }

    #[test]
    fn potential_matches_tabulated_values_and_integrates_force() {
        let c = pair();
        let unit = c.energy_unit();
        let u = |d: f64| potential(&c, contact_radius(&c, d)) / unit;
        assert!(
            (u(c.delta0) + 1.4537).abs() < 1e-4,
            "U(δ0) = {}",
            u(c.delta0)
        );
        assert!((u(0.0) + 0.8466).abs() < 1e-4, "U(0) = {}", u(0.0));
        assert!(
            (u(-c.delta_c) - 0.0889).abs() < 1e-4,
            "U(-δc) = {}",
            u(-c.delta_c)
        );
        // dU/dδ = F, by central differences
        for d in [-0.9 * c.delta_c, 0.0, c.delta0, 5.0 * c.delta0] {
            let h = 1e-6 * c.delta0;
            let dudd = (potential(&c, contact_radius(&c, d + h))
                - potential(&c, contact_radius(&c, d - h)))
                / (2.0 * h);
            let f = force(&c, contact_radius(&c, d));
            assert!(
                (dudd - f).abs() < 1e-6 * c.f_c,
                "δ = {d}: dU/dδ = {dudd}, F = {f}"
            );
        }
    }

    #[test]
    fn break_energy_matches_spec() {
        let c = pair();
        let e =
            (potential(&c, contact_radius(&c, -c.delta_c)) - potential(&c, c.a0)) / c.energy_unit();
        assert!((e - 1.5426).abs() < 1e-4, "E_break = {e}");
    }
}
