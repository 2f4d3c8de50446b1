//! Four-lane `f64` arithmetic for the pair kernel's batch path ([`crate::engine::kernel`]).
//!
//! Each operation is the scalar IEEE 754 operation applied lane by lane, so a lane gives
//! exactly the bits the scalar code gives for the same expression written in the same
//! order. The types are plain arrays: inside a function compiled for AVX2 the compiler
//! turns each operation into one 256-bit instruction (four pairs at once), in the
//! baseline build into two 128-bit ones; no `unsafe` is involved.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

use nalgebra::Vector3;

/// Four `f64` lanes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct F4(pub [f64; 4]);

/// Four lane flags, each all ones (set) or all zeros (clear), the form of a vector
/// comparison's result, so that a select is one blend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct M4([u64; 4]);

#[inline(always)]
fn map2(a: [f64; 4], b: [f64; 4], f: impl Fn(f64, f64) -> f64) -> [f64; 4] {
    [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])]
}

#[inline(always)]
fn cmp(a: [f64; 4], b: [f64; 4], f: impl Fn(f64, f64) -> bool) -> M4 {
    M4::from_bools([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
}

macro_rules! lane_op {
    ($tr:ident, $m:ident, $op:tt) => {
        impl $tr for F4 {
            type Output = F4;
            #[inline(always)]
            fn $m(self, o: F4) -> F4 {
                F4(map2(self.0, o.0, |a, b| a $op b))
            }
        }
        impl $tr<f64> for F4 {
            type Output = F4;
            #[inline(always)]
            fn $m(self, o: f64) -> F4 {
                F4(self.0.map(|a| a $op o))
            }
        }
        impl $tr<F4> for f64 {
            type Output = F4;
            #[inline(always)]
            fn $m(self, o: F4) -> F4 {
                F4(o.0.map(|b| self $op b))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        F4(self.0.map(|a| -a))
    }
}

impl F4 {
    pub const ZERO: F4 = F4([0.0; 4]);

    #[inline(always)]
    pub fn splat(x: f64) -> F4 {
        F4([x; 4])
    }
    #[inline(always)]
    pub fn sqrt(self) -> F4 {
        F4(self.0.map(f64::sqrt))
    }
    #[inline(always)]
    pub fn floor(self) -> F4 {
        F4(self.0.map(f64::floor))
    }
    #[inline(always)]
    pub fn abs(self) -> F4 {
        F4(self.0.map(f64::abs))
    }
    /// Lane-wise [`f64::max`].
    #[inline(always)]
    pub fn max(self, o: F4) -> F4 {
        F4(map2(self.0, o.0, f64::max))
    }
    #[inline(always)]
    pub fn gt(self, o: F4) -> M4 {
        cmp(self.0, o.0, |a, b| a > b)
    }
    #[inline(always)]
    pub fn ge(self, o: F4) -> M4 {
        cmp(self.0, o.0, |a, b| a >= b)
    }
    #[inline(always)]
    pub fn le(self, o: F4) -> M4 {
        cmp(self.0, o.0, |a, b| a <= b)
    }
    #[inline(always)]
    pub fn lt(self, o: F4) -> M4 {
        cmp(self.0, o.0, |a, b| a < b)
    }
    /// `a` where `m` is set, else `b` (bit for bit).
    #[inline(always)]
    pub fn select(m: M4, a: F4, b: F4) -> F4 {
        F4(std::array::from_fn(|l| {
            f64::from_bits((a.0[l].to_bits() & m.0[l]) | (b.0[l].to_bits() & !m.0[l]))
        }))
    }
}

impl M4 {
    pub const NONE: M4 = M4([0; 4]);

    #[inline(always)]
    pub fn from_bools(b: [bool; 4]) -> M4 {
        M4(b.map(|x| if x { u64::MAX } else { 0 }))
    }
    /// Whether lane `l` is set.
    #[inline(always)]
    pub fn lane(self, l: usize) -> bool {
        self.0[l] != 0
    }
    #[inline(always)]
    pub fn any(self) -> bool {
        (self.0[0] | self.0[1] | self.0[2] | self.0[3]) != 0
    }
    #[inline(always)]
    pub fn all(self) -> bool {
        (self.0[0] & self.0[1] & self.0[2] & self.0[3]) != 0
    }
}

impl BitOr for M4 {
    type Output = M4;
    #[inline(always)]
    fn bitor(self, o: M4) -> M4 {
        M4([
            self.0[0] | o.0[0],
            self.0[1] | o.0[1],
            self.0[2] | o.0[2],
            self.0[3] | o.0[3],
        ])
    }
}

impl BitAnd for M4 {
    type Output = M4;
    #[inline(always)]
    fn bitand(self, o: M4) -> M4 {
        M4([
            self.0[0] & o.0[0],
            self.0[1] & o.0[1],
            self.0[2] & o.0[2],
            self.0[3] & o.0[3],
        ])
    }
}

impl Not for M4 {
    type Output = M4;
    #[inline(always)]
    fn not(self) -> M4 {
        M4(self.0.map(|a| !a))
    }
}

/// Four 3-vectors, one per lane, stored by component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V4 {
    pub x: F4,
    pub y: F4,
    pub z: F4,
}

impl V4 {
    pub const ZERO: V4 = V4 {
        x: F4::ZERO,
        y: F4::ZERO,
        z: F4::ZERO,
    };

    /// The four vectors `get(0) .. get(3)`, transposed into lanes.
    #[inline(always)]
    pub fn gather(get: impl Fn(usize) -> Vector3<f64>) -> V4 {
        let v = [get(0), get(1), get(2), get(3)];
        V4 {
            x: F4([v[0].x, v[1].x, v[2].x, v[3].x]),
            y: F4([v[0].y, v[1].y, v[2].y, v[3].y]),
            z: F4([v[0].z, v[1].z, v[2].z, v[3].z]),
        }
    }

    /// The vector of lane `l`.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> Vector3<f64> {
        Vector3::new(self.x.0[l], self.y.0[l], self.z.0[l])
    }

    /// (x·x + y·y) + z·z, nalgebra's order for `norm_squared` of a 3-vector.
    #[inline(always)]
    pub fn norm_squared(&self) -> F4 {
        self.x * self.x + self.y * self.y + self.z * self.z
    }

    /// (a_x b_x + a_y b_y) + a_z b_z, nalgebra's order for `dot`.
    #[inline(always)]
    pub fn dot(&self, o: &V4) -> F4 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    /// The cross product, each component in nalgebra's order (a_y b_z − a_z b_y, …).
    #[inline(always)]
    pub fn cross(&self, o: &V4) -> V4 {
        V4 {
            x: self.y * o.z - self.z * o.y,
            y: self.z * o.x - self.x * o.z,
            z: self.x * o.y - self.y * o.x,
        }
    }

    /// Each lane's vector times that lane's scalar.
    #[inline(always)]
    pub fn scale(&self, s: F4) -> V4 {
        V4 {
            x: self.x * s,
            y: self.y * s,
            z: self.z * s,
        }
    }
}

impl Add for V4 {
    type Output = V4;
    #[inline(always)]
    fn add(self, o: V4) -> V4 {
        V4 {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
}

impl Sub for V4 {
    type Output = V4;
    #[inline(always)]
    fn sub(self, o: V4) -> V4 {
        V4 {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vecs() -> [Vector3<f64>; 8] {
        [
            Vector3::new(0.3, -1.7e-4, 2.9),
            Vector3::new(-0.7, 0.1, 1e-9),
            Vector3::new(1.0 / 3.0, 2.0 / 7.0, -5.0 / 11.0),
            Vector3::new(1e8, -3e-8, 0.5),
            Vector3::new(0.1, 0.2, 0.3),
            Vector3::new(-2.5, 1.25, 9.75e-3),
            Vector3::new(7.0, -0.0, 0.0),
            Vector3::new(1e-300, 3.0, -4.0),
        ]
    }

    /// The lane forms must give nalgebra's bits (the batch path of the pair kernel relies
    /// on it); a reordered sum fails here.
    #[test]
    fn lane_vector_operations_give_nalgebras_bits() {
        let v = vecs();
        let a = V4::gather(|l| v[l]);
        let b = V4::gather(|l| v[l + 4]);
        let bits = |x: Vector3<f64>| x.map(f64::to_bits);
        for l in 0..4 {
            let (p, q) = (v[l], v[l + 4]);
            assert_eq!(
                a.dot(&b).0[l].to_bits(),
                p.dot(&q).to_bits(),
                "dot, lane {l}"
            );
            assert_eq!(
                a.norm_squared().0[l].to_bits(),
                p.norm_squared().to_bits(),
                "norm², lane {l}"
            );
            assert_eq!(
                bits(a.cross(&b).lane(l)),
                bits(p.cross(&q)),
                "cross, lane {l}"
            );
            assert_eq!(bits((a - b).lane(l)), bits(p - q), "difference, lane {l}");
            assert_eq!(
                bits(a.scale(F4::splat(0.37)).lane(l)),
                bits(p * 0.37),
                "scaling, lane {l}"
            );
        }
    }

    #[test]
    fn select_and_masks_pick_lanes() {
        let a = F4([1.0, 2.0, 3.0, 4.0]);
        let b = F4::splat(2.5);
        let m = a.gt(b);
        assert_eq!(m, M4::from_bools([false, false, true, true]));
        assert!(m.lane(2) && !m.lane(1));
        assert!(m.any() && !m.all() && (m | !m).all() && !(m & !m).any());
        assert_eq!(F4::select(m, a, b), F4([2.5, 2.5, 3.0, 4.0]));
    }
}
