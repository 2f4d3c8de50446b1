//! SPH smoothing kernels with compact support 2h, in D = 1, 2, 3 dimensions.
//!
//! Convention (both kernels): `h` is the smoothing length, the support radius is `2h`
//! (miluphcuda's "sml" is this support radius). Lengths in m, W in m^-D.

use std::f64::consts::PI;

/// A radially symmetric kernel W(r, h) with support 2h.
pub trait Kernel: Copy + Send + Sync + 'static {
    /// Name used in scene files and outputs.
    const NAME: &'static str;
    /// W(r, h) in D dimensions (m^-D).
    fn w<const D: usize>(r: f64, h: f64) -> f64;
    /// dW/dr (m^-D-1).
    fn dw<const D: usize>(r: f64, h: f64) -> f64;
}

/// M4 cubic spline (Monaghan & Lattanzio 1985, A&A 149, 135; Monaghan 1992 Eq. 2.6).
#[derive(Debug, Clone, Copy, Default)]
pub struct CubicSpline;

/// Wendland C2 (Wendland 1995; Dehnen & Aly 2012, MNRAS 425, 1068, Table 1), support H = 2h.
#[derive(Debug, Clone, Copy, Default)]
pub struct WendlandC2;

#[inline(always)]
fn cubic_sigma<const D: usize>() -> f64 {
    // Monaghan & Lattanzio 1985: 2/3, 10/(7π), 1/π for D = 1, 2, 3.
    match D {
        1 => 2.0 / 3.0,
        2 => 10.0 / (7.0 * PI),
        _ => 1.0 / PI,
    }
}

#[inline(always)]
fn hpow<const D: usize>(h: f64) -> f64 {
    match D {
        1 => h,
        2 => h * h,
        _ => h * h * h,
    }
}

impl Kernel for CubicSpline {
    const NAME: &'static str = "cubic-spline";
    #[inline(always)]
    fn w<const D: usize>(r: f64, h: f64) -> f64 {
        let q = r / h;
        let f = if q < 1.0 {
            1.0 - 1.5 * q * q + 0.75 * q * q * q
        } else if q < 2.0 {
            let t = 2.0 - q;
            0.25 * t * t * t
        } else {
            0.0
        };
        cubic_sigma::<D>() / hpow::<D>(h) * f
    }
    #[inline(always)]
    fn dw<const D: usize>(r: f64, h: f64) -> f64 {
        let q = r / h;
        let f = if q < 1.0 {
            -3.0 * q + 2.25 * q * q
        } else if q < 2.0 {
            let t = 2.0 - q;
            -0.75 * t * t
        } else {
            0.0
        };
        cubic_sigma::<D>() / (hpow::<D>(h) * h) * f
    }
}

impl Kernel for WendlandC2 {
    const NAME: &'static str = "wendland-c2";
    #[inline(always)]
    fn w<const D: usize>(r: f64, h: f64) -> f64 {
        let big_h = 2.0 * h;
        let q = r / big_h;
        if q >= 1.0 {
            return 0.0;
        }
        let t = 1.0 - q;
        match D {
            // Dehnen & Aly 2012 Table 1: 1D C2 = (5/4)(1−q)^3(1+3q)/H.
            1 => 1.25 / big_h * t * t * t * (1.0 + 3.0 * q),
            // 2D: 7/(πH²)(1−q)^4(1+4q); 3D: 21/(2πH³)(1−q)^4(1+4q).
            2 => 7.0 / (PI * big_h * big_h) * t * t * t * t * (1.0 + 4.0 * q),
            _ => 21.0 / (2.0 * PI * big_h * big_h * big_h) * t * t * t * t * (1.0 + 4.0 * q),
        }
    }
    #[inline(always)]
    fn dw<const D: usize>(r: f64, h: f64) -> f64 {
        let big_h = 2.0 * h;
        let q = r / big_h;
        if q >= 1.0 {
            return 0.0;
        }
        let t = 1.0 - q;
        match D {
            1 => 1.25 / (big_h * big_h) * (-12.0 * q * t * t),
            2 => 7.0 / (PI * big_h * big_h * big_h) * (-20.0 * q * t * t * t),
            _ => 21.0 / (2.0 * PI * big_h.powi(4)) * (-20.0 * q * t * t * t),
        }
    }
}

/// Kernel choice in a scene file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum KernelKind {
    /// [`CubicSpline`]
    #[default]
    CubicSpline,
    /// [`WendlandC2`]
    WendlandC2,
}

impl KernelKind {
    /// Scene-file name.
    pub fn name(self) -> &'static str {
        match self {
            Self::CubicSpline => CubicSpline::NAME,
            Self::WendlandC2 => WendlandC2::NAME,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫W dV over the support by the radial quadrature ∫ W(r) S_D r^(D-1) dr.
    fn integral<K: Kernel, const D: usize>(h: f64) -> f64 {
        let n = 20000;
        let dr = 2.0 * h / n as f64;
        let shell = |r: f64| match D {
            1 => 2.0,
            2 => 2.0 * PI * r,
            _ => 4.0 * PI * r * r,
        };
        (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                K::w::<D>(r, h) * shell(r) * dr
            })
            .sum()
    }

    #[test]
    fn t1_kernels_integrate_to_one_in_1d_2d_3d() {
        for h in [0.3, 1.7e-4] {
            for (got, name) in [
                (integral::<CubicSpline, 1>(h), "M4 1D"),
                (integral::<CubicSpline, 2>(h), "M4 2D"),
                (integral::<CubicSpline, 3>(h), "M4 3D"),
                (integral::<WendlandC2, 1>(h), "C2 1D"),
                (integral::<WendlandC2, 2>(h), "C2 2D"),
                (integral::<WendlandC2, 3>(h), "C2 3D"),
            ] {
                assert!((got - 1.0).abs() < 1e-6, "{name} h={h}: ∫W = {got}");
            }
        }
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let h = 0.7;
        for i in 1..28 {
            let r = i as f64 * 0.05;
            let e = 1e-6;
            let fd3 = (CubicSpline::w::<3>(r + e, h) - CubicSpline::w::<3>(r - e, h)) / (2.0 * e);
            assert!((fd3 - CubicSpline::dw::<3>(r, h)).abs() < 1e-6, "M4 r={r}");
            let fd2 = (WendlandC2::w::<2>(r + e, h) - WendlandC2::w::<2>(r - e, h)) / (2.0 * e);
            assert!((fd2 - WendlandC2::dw::<2>(r, h)).abs() < 1e-6, "C2 r={r}");
        }
        assert_eq!(CubicSpline::w::<3>(2.0 * h, h), 0.0);
        assert_eq!(WendlandC2::dw::<3>(2.0 * h + 1e-9, h), 0.0);
    }
}
