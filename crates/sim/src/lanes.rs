//! Lane arithmetic for structure-of-arrays rollouts: [`Lanes<L>`] holds one
//! value of each of L rollouts flown in lock-step, and every operation acts
//! lane by lane with the same IEEE operation a scalar rollout would do, so
//! lane i of a batch is bit for bit the rollout flown alone. The loops over
//! lanes have no branches (selection is by mask), so the compiler keeps them
//! in vector registers. `Lanes<1>` is the scalar case.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// One `f64` per rollout of a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const L: usize>(pub [f64; L]);

/// One `bool` per rollout of a batch.
pub type Mask<const L: usize> = [bool; L];

/// Element i is `v[from[i]]`: a batch's per-lane array narrowed to some of
/// its lanes.
#[inline]
pub fn gather<T: Clone, const L: usize, const M: usize>(v: &[T; L], from: &[usize; M]) -> [T; M] {
    from.map(|l| v[l].clone())
}

impl<const L: usize> Lanes<L> {
    /// Every lane `v`.
    #[inline(always)]
    pub const fn splat(v: f64) -> Self {
        Self([v; L])
    }

    /// Lane i is lane `from[i]` of `self` (a batch narrowed to some of its
    /// lanes; a lane may be taken twice).
    #[inline]
    pub fn gather<const M: usize>(&self, from: &[usize; M]) -> Lanes<M> {
        Lanes(gather(&self.0, from))
    }

    /// Lane i is `f(i)`.
    #[inline(always)]
    pub fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let mut out = [0.0; L];
        for (i, o) in out.iter_mut().enumerate() {
            *o = f(i);
        }
        Self(out)
    }

    // Plain loops over a copy, not `array::map` or `array::from_fn`, whose
    // temporaries the optimiser does not always keep in registers.
    #[inline(always)]
    fn map(mut self, f: impl Fn(f64) -> f64) -> Self {
        for v in &mut self.0 {
            *v = f(*v);
        }
        self
    }

    #[inline(always)]
    fn zip(mut self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        for i in 0..L {
            self.0[i] = f(self.0[i], other.0[i]);
        }
        self
    }

    /// Lane-wise `sqrt`.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    /// Lane-wise `f64::max` (a NaN lane takes the other operand).
    #[inline(always)]
    pub fn max(self, other: Self) -> Self {
        self.zip(other, f64::max)
    }

    /// Lane-wise `f64::min` (a NaN lane takes the other operand).
    #[inline(always)]
    pub fn min(self, other: Self) -> Self {
        self.zip(other, f64::min)
    }

    /// Lane-wise `abs`.
    #[inline(always)]
    pub fn abs(self) -> Self {
        self.map(f64::abs)
    }

    /// Lane-wise `cos` (libm; off the hot path).
    #[inline]
    pub fn cos(self) -> Self {
        self.map(f64::cos)
    }

    /// Lane i is `f(self_i, other_i)`.
    #[inline(always)]
    pub fn test(self, other: Self, f: impl Fn(f64, f64) -> bool) -> Mask<L> {
        let mut m = [false; L];
        for (m, (a, b)) in m.iter_mut().zip(self.0.iter().zip(&other.0)) {
            *m = f(*a, *b);
        }
        m
    }

    /// Lane i is `if mask[i] { a_i } else { b_i }`.
    #[inline(always)]
    pub fn select(mask: Mask<L>, a: Self, mut b: Self) -> Self {
        for ((b, a), m) in b.0.iter_mut().zip(a.0).zip(mask) {
            if m {
                *b = a;
            }
        }
        b
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const L: usize> $trait for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                self.zip(rhs, |a, b| a $op b)
            }
        }
        impl<const L: usize> $trait<f64> for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: f64) -> Self {
                self.map(|a| a $op rhs)
            }
        }
        impl<const L: usize> $trait<Lanes<L>> for f64 {
            type Output = Lanes<L>;
            #[inline(always)]
            fn $method(self, rhs: Lanes<L>) -> Lanes<L> {
                rhs.map(|b| self $op b)
            }
        }
    };
}

lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

impl<const L: usize> AddAssign for Lanes<L> {
    #[inline(always)]
    fn add_assign(&mut self, rhs: Self) {
        *self = *self + rhs;
    }
}

/// Lane-wise `a & b`.
#[inline(always)]
pub fn and<const L: usize>(mut a: Mask<L>, b: Mask<L>) -> Mask<L> {
    for i in 0..L {
        a[i] &= b[i];
    }
    a
}

/// Clamping anti-windup's rule, lane by lane: hold an integrator whose
/// `push` (gain times error) has the same nonzero sign as the actuator's
/// `shortfall` (commanded minus delivered), when `on`. NaN anywhere
/// compares false, as `signum`'s would.
#[inline(always)]
pub fn windup_held<const L: usize>(push: Lanes<L>, shortfall: Lanes<L>, on: bool) -> Mask<L> {
    let zero = Lanes::splat(0.0);
    let pushes_further = or(
        and(
            push.test(zero, |p, z| p > z),
            shortfall.test(zero, |s, z| s > z),
        ),
        and(
            push.test(zero, |p, z| p < z),
            shortfall.test(zero, |s, z| s < z),
        ),
    );
    and(pushes_further, [on; L])
}

/// Lane-wise `a | b`.
#[inline(always)]
pub fn or<const L: usize>(mut a: Mask<L>, b: Mask<L>) -> Mask<L> {
    for i in 0..L {
        a[i] |= b[i];
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_are_independent_scalar_operations() {
        let a = Lanes([1.5, -2.0, f64::NAN, 4.0]);
        let b = Lanes([0.5, 3.0, 1.0, -0.0]);
        let sum = a * b + a / b - 2.0 * a;
        for i in 0..4 {
            let s = a.0[i] * b.0[i] + a.0[i] / b.0[i] - 2.0 * a.0[i];
            assert_eq!(sum.0[i].to_bits(), s.to_bits(), "lane {i}");
        }
        assert_eq!(
            a.max(b).0[2],
            1.0,
            "max takes the number over NaN, as f64::max"
        );
        let m = a.test(b, |x, y| x > y);
        assert_eq!(m, [true, false, false, true]);
        assert_eq!(Lanes::select(m, a, b).0[..2], [1.5, 3.0]);
    }
}
