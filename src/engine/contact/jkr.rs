//! JKR normal interaction (Johnson, Kendall & Roberts 1971; Dominik & Tielens 1997;
//! Wada et al. 2007): contact radius from overlap, force and potential.

use crate::engine::lanes::Real;
use crate::material::JkrConstants;

/// Maximum Newton iterations of the a(δ) solve (a guard: from the table seed one or two
/// iterations suffice everywhere, the pull-off point included).
pub const MAX_NEWTON_ITERATIONS: u32 = 60;
/// Relative Newton step below which the iteration stops; quadratic convergence puts the
/// iterate after such a step at ~1e-14.
pub const NEWTON_TOLERANCE: f64 = 1e-7;

/// Overlap for a given contact radius, δ/δ₀ = 3α² − 2α^{1/2} with α = a/a₀
/// (Wada et al. 2007 Eq. 4; model.md §2).
#[inline]
pub fn overlap_from_radius(c: &JkrConstants, a: f64) -> f64 {
    let alpha = a / c.a0;
    c.delta0 * (3.0 * alpha * alpha - 2.0 * alpha.sqrt())
}

/// s_c = √(a_c/a₀) = 6^{−1/3}, the turning point of δ(a) at the pull-off point
/// (a constant: `powf` is not evaluated at compile time; checked in the tests).
const S_C: f64 = 0.550_321_208_149_104_5;

#[inline]
fn s_c() -> f64 {
    S_C
}

/// Newton for w = s − s_c ≥ 0, s = √(a/a₀), from the JKR relation
/// δ/δ₀ = 3s⁴ − 2s (Wada et al. 2007 Eq. 4; model.md §2's quartic in x = √a divided by
/// a₀²), expanded exactly about the double root s_c:
/// q(w) = 3w⁴ + 12 s_c w³ + 18 s_c² w² = Δu with Δu = (δ + δ_c)/δ₀ ≥ 0.
/// In w the root is simple for Δu > 0 and w = 0 at Δu = 0, so the solve stays
/// well-conditioned right up to the pull-off point (in s it is a double root, determined
/// only to √ε). q is convex on w ≥ 0: from the right Newton descends monotonically.
#[inline]
fn newton(du: f64, mut w: f64) -> (f64, u32) {
    if du <= 0.0 {
        return (0.0, 0);
    }
    let sc = s_c();
    let (c3, c2) = (12.0 * sc, 18.0 * sc * sc);
    let mut it = 0;
    while it < MAX_NEWTON_ITERATIONS {
        it += 1;
        let q = ((3.0 * w + c3) * w + c2) * w * w - du;
        let qp = ((12.0 * w + 3.0 * c3) * w + 2.0 * c2) * w;
        if qp <= 0.0 {
            w = (du / c2).sqrt();
            continue;
        }
        let next = (w - q / qp).max(0.0);
        let done = (next - w).abs() <= NEWTON_TOLERANCE * next;
        w = next;
        if done {
            break;
        }
    }
    (w, it)
}

/// Seed table: w at t = √(Δu/(1 − u_c)) on a uniform grid, t ∈ [0, SEED_T_MAX]
/// (δ up to ≈ 115 δ₀), with u_c = −δ_c/δ₀. Linear interpolation is accurate to ~1e-8, so
/// one Newton step reaches round-off. Universal: the normalised relation has no material
/// constant.
const SEED_NODES: usize = 4096;
const SEED_T_MAX: f64 = 8.0;

/// 1 − u_c = 1 + δ_c/δ₀ = 1 + 3/(2·6^{1/3}) (checked in the tests).
const SPAN: f64 = 1.825_481_812_223_656_7;

/// 6^{1/3} (checked in the tests).
const CBRT_6: f64 = 1.817_120_592_832_139_7;

#[inline]
fn span() -> f64 {
    SPAN
}

/// Seed without the table: w₀ = √(Δu/(18 s_c²)) (the leading term), which lies right of
/// the root.
#[inline]
fn quadratic_seed(du: f64) -> f64 {
    let sc = s_c();
    (du / (18.0 * sc * sc)).sqrt()
}

fn seed_table() -> &'static [f64] {
    static TABLE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        (0..=SEED_NODES)
            .map(|k| {
                let t = SEED_T_MAX * k as f64 / SEED_NODES as f64;
                let du = span() * t * t;
                let mut w = newton(du, quadratic_seed(du)).0;
                for _ in 0..2 {
                    w = newton(du, w).0;
                }
                w
            })
            .collect()
    })
}

/// s = √(a/a₀) for the overlap `delta` (clamped to δ ≥ −δ_c) on every lane, seeded by the
/// interpolated table (or the leading-order seed beyond it), then Newton as in [`newton`],
/// each lane stopping at its own convergence. Also returns the lanes whose Newton
/// derivative vanished (they need [`newton`]'s fallback seed, never seen from the table
/// seed; their s is not final) and the iterations of the slowest lane.
#[inline(always)]
pub fn solve_lanes<T: Real>(c: &JkrConstants, delta: T) -> (T, T::Mask, u32) {
    let du = ((delta + c.delta_c) / c.delta0).max(T::lit(0.0));
    let pos = (du / span()).sqrt() * (SEED_NODES as f64 / SEED_T_MAX);
    let sc = s_c();
    let quadratic = (du / (18.0 * sc * sc)).sqrt();
    let mut w = T::interpolate(pos, seed_table(), SEED_NODES, quadratic);
    let (c3, c2) = (12.0 * sc, 18.0 * sc * sc);
    let zero = du.le(T::lit(0.0));
    w = T::select(zero, T::lit(0.0), w);
    let mut done = zero;
    let mut fallback = T::none();
    let mut it = 0;
    while it < MAX_NEWTON_ITERATIONS && !T::all(done) {
        it += 1;
        let q = ((w * 3.0 + c3) * w + c2) * w * w - du;
        let qp = ((w * 12.0 + 3.0 * c3) * w + 2.0 * c2) * w;
        fallback = fallback | (!done & qp.le(T::lit(0.0)));
        let next = (w - q / qp).max(T::lit(0.0));
        let converged = (next - w).abs().le(next * NEWTON_TOLERANCE);
        let frozen = done | fallback;
        w = T::select(frozen, w, next);
        done = frozen | converged;
    }
    (w + sc, fallback, it)
}

/// s = √(a/a₀) for the overlap `delta`, clamped to δ ≥ −δ_c, and the Newton iterations
/// used: [`solve_lanes`] at width one, and [`newton`] with its fallback seed where the
/// derivative vanished.
#[inline(always)]
pub fn solve(c: &JkrConstants, delta: f64) -> (f64, u32) {
    let (s, fallback, it) = solve_lanes(c, delta);
    if fallback {
        return solve_with_fallback(c, delta);
    }
    (s, it)
}

/// The scalar solve from the same seed with [`newton`]'s fallback (a vanished derivative
/// reseeds at the leading-order w).
#[cold]
#[inline(never)]
fn solve_with_fallback(c: &JkrConstants, delta: f64) -> (f64, u32) {
    let du = ((delta + c.delta_c) / c.delta0).max(0.0);
    let pos = (du / span()).sqrt() * (SEED_NODES as f64 / SEED_T_MAX);
    let (w, it) = newton(
        du,
        f64::interpolate(pos, seed_table(), SEED_NODES, quadratic_seed(du)),
    );
    (s_c() + w, it)
}

/// The table alone, linearly interpolated, without a Newton step: s = √(a/a₀) (for the
/// accuracy-versus-time measurement; the engine always takes the Newton step).
pub fn solve_table_only(c: &JkrConstants, delta: f64) -> f64 {
    let du = ((delta + c.delta_c) / c.delta0).max(0.0);
    let pos =
        ((du / span()).sqrt() * (SEED_NODES as f64 / SEED_T_MAX)).min(SEED_NODES as f64 - 1e-9);
    let table = seed_table();
    let k = pos as usize;
    let f = pos - k as f64;
    s_c() + table[k] + f * (table[k + 1] - table[k])
}

/// The solver without the seed table (the leading-order seed and Newton), kept for the
/// accuracy-versus-time measurement.
pub fn contact_radius_untabulated(c: &JkrConstants, delta: f64) -> (f64, u32) {
    let du = ((delta + c.delta_c) / c.delta0).max(0.0);
    let (w, it) = newton(du, quadratic_seed(du));
    let s = s_c() + w;
    (c.a0 * s * s, it)
}

/// Contact radius a(δ) [cm] on the stable branch, δ clamped to ≥ −δ_c (see [`solve`]).
#[inline]
pub fn contact_radius(c: &JkrConstants, delta: f64) -> f64 {
    contact_radius_counted(c, delta).0
}

/// As [`contact_radius`], also returning the number of Newton iterations used.
#[inline]
pub fn contact_radius_counted(c: &JkrConstants, delta: f64) -> (f64, u32) {
    let (s, it) = solve(c, delta);
    (c.a0 * s * s, it)
}

/// Normal force from s = √(a/a₀): F = 4F_c(s⁶ − s³) (Wada et al. 2007 Eq. 3), on every
/// lane.
#[inline(always)]
pub fn force_s<T: Real>(c: &JkrConstants, s: T) -> T {
    let s3 = s * s * s;
    s3 * (4.0 * c.f_c) * (s3 - 1.0)
}

/// Potential from s = √(a/a₀) (see [`potential`]).
#[inline]
pub fn potential_s(c: &JkrConstants, s: f64) -> f64 {
    // U = 4·6^{1/3} F_c δ_c α²[(4/5)α³ − (4/3)α^{3/2} + 1/3] with α = s².
    let s2 = s * s;
    let s3 = s2 * s;
    4.0 * CBRT_6 * c.f_c * c.delta_c * s2 * s2 * (0.8 * s3 * s3 - 4.0 / 3.0 * s3 + 1.0 / 3.0)
}

/// Normal force F(a) = F_c(4α³ − 4α^{3/2}) [dyn], positive = repulsive
/// (Wada et al. 2007 Eq. 3; model.md §2).
#[inline]
pub fn force(c: &JkrConstants, a: f64) -> f64 {
    let alpha = a / c.a0;
    let s = alpha.sqrt();
    4.0 * c.f_c * alpha * (alpha * alpha - s)
}

/// Potential U(a) = 4·6^{1/3} F_c δ_c [(4/5)α⁵ − (4/3)α^{7/2} + (1/3)α²] [erg], zero at
/// a = 0, with dU/dδ = F (Wada et al. 2007 Eq. 9; model.md §2).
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
    use crate::engine::lanes::F4;
    use crate::material::Material;

    fn pair() -> JkrConstants {
        Material::silicate().pair
    }

    /// The four-lane solve gives the scalar solve's bits for every overlap, from beyond
    /// pull-off over the table's end to the leading-order seed, and its force too.
    #[test]
    fn four_lane_solve_gives_the_scalar_bits() {
        let c = pair();
        let table_end = SEED_T_MAX * SEED_T_MAX * span() * c.delta0 - c.delta_c;
        let mut deltas = vec![
            -2.0 * c.delta_c,
            -c.delta_c,
            -c.delta_c * (1.0 - 1e-15),
            -c.delta_c * (1.0 - 1e-9),
            0.0,
            c.delta0,
            table_end * (1.0 - 1e-12),
            table_end,
            table_end * (1.0 + 1e-12),
            3.0 * table_end,
            f64::NAN,
        ];
        deltas.extend((0..997).map(|k| -c.delta_c + (k as f64).powf(1.7) * 1e-3 * c.delta0));
        while deltas.len() % 4 != 0 {
            deltas.push(c.delta0);
        }
        let mut fallback = 0;
        for quad in deltas.chunks(4) {
            let d = F4([quad[0], quad[1], quad[2], quad[3]]);
            let (s4, scalar, _) = solve_lanes(&c, d);
            let f4 = force_s(&c, s4);
            for (l, &delta) in quad.iter().enumerate() {
                if scalar.lane(l) {
                    fallback += 1;
                    continue;
                }
                let s = solve(&c, delta).0;
                assert_eq!(s4.0[l].to_bits(), s.to_bits(), "s at δ = {delta:e}");
                // The lane form's Newton at width one is the classic scalar Newton from
                // the same seed, iteration count included.
                assert_eq!(
                    solve_with_fallback(&c, delta),
                    solve(&c, delta),
                    "scalar Newton at δ = {delta:e}"
                );
                assert_eq!(f4.0[l].to_bits(), force_s(&c, s).to_bits());
            }
        }
        assert_eq!(fallback, 0, "lanes sent to the scalar solve");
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
    fn table_seed_needs_about_one_newton_step_and_agrees_with_the_reference() {
        let c = pair();
        let mut total = 0u32;
        let n = 10_000;
        for k in 0..n {
            let delta = -c.delta_c + (k as f64 / n as f64) * (3.0 * c.delta0 + c.delta_c);
            let (a, it) = contact_radius_counted(&c, delta);
            let (b, _) = contact_radius_untabulated(&c, delta);
            assert!(
                (a - b).abs() <= 1e-12 * c.a0,
                "δ = {delta:e}: {a:e} vs {b:e}"
            );
            let s = (a / c.a0).sqrt();
            assert!((force_s(&c, s) - force(&c, a)).abs() <= 1e-12 * c.f_c);
            assert!((potential_s(&c, s) - potential(&c, a)).abs() <= 1e-12 * c.energy_unit());
            total += it;
        }
        let mean = total as f64 / n as f64;
        assert!(
            mean <= 1.6,
            "mean Newton iterations from the table seed: {mean}"
        );
    }

    #[test]
    fn hard_coded_constants_match_their_formulas() {
        assert!((S_C - 6f64.powf(-1.0 / 3.0)).abs() < 1e-16);
        assert!((CBRT_6 - 6f64.cbrt()).abs() < 1e-15);
        assert!((SPAN - (1.0 + 1.5 / 6f64.cbrt())).abs() < 1e-15);
        let c = pair();
        assert!((SPAN - (1.0 + c.delta_c / c.delta0)).abs() < 1e-14);
    }

    #[test]
    fn break_energy_matches_spec() {
        let c = pair();
        let e =
            (potential(&c, contact_radius(&c, -c.delta_c)) - potential(&c, c.a0)) / c.energy_unit();
        assert!((e - 1.5426).abs() < 1e-4, "E_break = {e}");
    }
}
