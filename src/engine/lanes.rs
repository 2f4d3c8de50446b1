//! Four-lane `f64` arithmetic for the pair kernel's batch path ([`crate::engine::kernel`]).
//!
//! Each operation is the scalar IEEE 754 operation applied lane by lane, so a lane gives
//! exactly the bits the scalar code gives for the same expression written in the same
//! order. The types are plain arrays: inside a function compiled for AVX2 the compiler
//! turns each operation into one 256-bit instruction (four pairs at once), in the
//! baseline build into two 128-bit ones; no `unsafe` is involved.
//!
//! [`Real`] and [`Vector`] name what the contact arithmetic needs of a number and a
//! 3-vector; `f64` with nalgebra's `Vector3<f64>` (one pair) and [`F4`] with [`V4`] (four
//! pairs) implement them. A sub-model written once over them gives the scalar path and the
//! lane path of the pair kernel the same bits.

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

/// A number of the contact arithmetic: one pair's `f64` or four pairs' [`F4`]. Every
/// operation is the IEEE 754 one, lane by lane. Literals enter through [`Real::lit`] on the
/// right of an operator or through the `f64` operators (`x * 2.0`): products and sums are
/// commutative bit for bit, so `x * c` gives the bits of `c * x`.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// Lane flags: `bool` for one lane, [`M4`] for four.
    type Mask: Copy
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// Every lane `x`.
    fn lit(x: f64) -> Self;
    /// No lane set.
    fn none() -> Self::Mask;
    fn sqrt(self) -> Self;
    /// Lane-wise [`f64::max`].
    fn max(self, o: Self) -> Self;
    fn abs(self) -> Self;
    fn le(self, o: Self) -> Self::Mask;
    /// `a` where `m` is set, else `b` (bit for bit).
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// Whether every lane of `m` is set.
    fn all(m: Self::Mask) -> bool;
    /// Linear interpolation in `table` at fractional index `pos` ≥ 0 on the lanes with
    /// `pos < nodes`, `otherwise` on the others. Lane by lane, the bits of
    /// `table[k] + f (table[k + 1] − table[k])` with k = ⌊pos⌋, f = pos − k.
    fn interpolate(pos: Self, table: &[f64], nodes: usize, otherwise: Self) -> Self;
}

impl Real for f64 {
    type Mask = bool;
    #[inline(always)]
    fn lit(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn none() -> bool {
        false
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64::max(self, o)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
    #[inline(always)]
    fn all(m: bool) -> bool {
        m
    }
    #[inline(always)]
    fn interpolate(pos: Self, table: &[f64], nodes: usize, otherwise: Self) -> Self {
        if pos < nodes as f64 {
            let k = pos as usize;
            let f = pos - k as f64;
            table[k] + f * (table[k + 1] - table[k])
        } else {
            otherwise
        }
    }
}

impl Real for F4 {
    type Mask = M4;
    #[inline(always)]
    fn lit(x: f64) -> Self {
        F4::splat(x)
    }
    #[inline(always)]
    fn none() -> M4 {
        M4::NONE
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F4::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        F4::max(self, o)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        F4::abs(self)
    }
    #[inline(always)]
    fn le(self, o: Self) -> M4 {
        F4::le(self, o)
    }
    #[inline(always)]
    fn select(m: M4, a: Self, b: Self) -> Self {
        F4::select(m, a, b)
    }
    #[inline(always)]
    fn all(m: M4) -> bool {
        m.all()
    }
    #[inline(always)]
    fn interpolate(pos: Self, table: &[f64], nodes: usize, otherwise: Self) -> Self {
        let in_table = pos.lt(F4::splat(nodes as f64));
        // floor = the scalar's truncation `pos as usize` (pos ≥ 0), so `frac` has its bits.
        let node = pos.floor();
        let frac = pos - node;
        let (mut lo, mut hi) = (F4::ZERO, F4::ZERO);
        for l in 0..4 {
            if in_table.lane(l) {
                // 0 ≤ node < 2³²: adding 2⁵² puts the integer in the low mantissa bits.
                let k = ((node.0[l] + 4_503_599_627_370_496.0).to_bits() & 0xffff_ffff) as usize;
                (lo.0[l], hi.0[l]) = (table[k], table[k + 1]);
            }
        }
        F4::select(in_table, lo + frac * (hi - lo), otherwise)
    }
}

/// A 3-vector of the contact arithmetic: nalgebra's `Vector3<f64>` for one pair, [`V4`]
/// for four (whose operations give nalgebra's bits).
pub trait Vector: Copy + Add<Output = Self> + Sub<Output = Self> {
    /// Its number type.
    type Real: Real;
    fn dot(&self, o: &Self) -> Self::Real;
    fn cross(&self, o: &Self) -> Self;
    /// The vector times `s` (component × s).
    fn scale(&self, s: Self::Real) -> Self;
    fn norm_squared(&self) -> Self::Real;
}

impl Vector for Vector3<f64> {
    type Real = f64;
    #[inline(always)]
    fn dot(&self, o: &Self) -> f64 {
        Vector3::dot(self, o)
    }
    #[inline(always)]
    fn cross(&self, o: &Self) -> Self {
        Vector3::cross(self, o)
    }
    #[inline(always)]
    fn scale(&self, s: f64) -> Self {
        self * s
    }
    #[inline(always)]
    fn norm_squared(&self) -> f64 {
        Vector3::norm_squared(self)
    }
}

impl Vector for V4 {
    type Real = F4;
    #[inline(always)]
    fn dot(&self, o: &Self) -> F4 {
        V4::dot(self, o)
    }
    #[inline(always)]
    fn cross(&self, o: &Self) -> Self {
        V4::cross(self, o)
    }
    #[inline(always)]
    fn scale(&self, s: F4) -> Self {
        V4::scale(self, s)
    }
    #[inline(always)]
    fn norm_squared(&self) -> F4 {
        V4::norm_squared(self)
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
