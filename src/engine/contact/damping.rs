//! Normal damping of a contact (docs/model.md §2): F_d = (c_v a + c_0) v_n, with v_n the
//! backward difference (δ − δ_stored)/Δt of the overlap over the last step, c_v a the
//! viscoelastic coefficient (Krijt et al. 2013: proportional to the contact radius a) and
//! c_0 the constant one; the effect set makes one of them zero.

use crate::engine::lanes::Real;

/// The damping force [dyn] (positive = repulsive) and v_n [cm s⁻¹] of a contact of radius
/// `a` [cm] whose overlap went from `stored` to `delta` [cm] in `dt` [s], on every lane.
#[inline]
pub fn force<T: Real>(visco: f64, constant: f64, a: T, delta: T, stored: T, dt: f64) -> (T, T) {
    let vn = (delta - stored) / dt;
    ((a * visco + constant) * vn, vn)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::lanes::F4;

    /// A closing contact is pushed apart, an opening one held together, in proportion to
    /// the rate; the lane form gives the scalar bits.
    #[test]
    fn damping_opposes_the_normal_motion_at_the_given_rate() {
        let (visco, constant, dt) = (3.0e-3, 0.0, 2.0e-10);
        let a = 1.0e-5;
        let (f, vn) = force(visco, constant, a, 1.0e-7 + 2.0e-10, 1.0e-7, dt);
        assert!((vn - 1.0).abs() < 1e-6, "v_n = {vn} cm/s");
        assert!(f > 0.0 && (f / (visco * a * vn) - 1.0).abs() < 1e-12);
        let (f_open, _) = force(visco, constant, a, 1.0e-7, 1.0e-7 + 2.0e-10, dt);
        assert!(f_open < 0.0);
        let d = F4([1e-7, 2e-7, -3e-8, 0.0]);
        let s = F4([0.9e-7, 2.1e-7, -3e-8, 1e-9]);
        let r = F4([1e-5, 2e-5, 3e-6, 0.0]);
        let (f4, v4) = force(visco, 1e-2, r, d, s, dt);
        for l in 0..4 {
            let (f1, v1) = force(visco, 1e-2, r.0[l], d.0[l], s.0[l], dt);
            assert_eq!(
                (f4.0[l].to_bits(), v4.0[l].to_bits()),
                (f1.to_bits(), v1.to_bits())
            );
        }
    }
}
