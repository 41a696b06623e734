//! Scalars the model and control laws are written over: `f64` for one trajectory, [`F4`] for
//! four trajectories in SIMD lanes. Every operation is lane-wise IEEE arithmetic in the same
//! order as the scalar code, so both paths give bitwise-identical results.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A real number, or a bundle of them operated on lane-wise.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Send
    + Sync
{
    /// The same value in every lane.
    fn splat(v: f64) -> Self;
    /// (sin, cos), lane-wise.
    fn sin_cos(self) -> (Self, Self);
}

impl Real for f64 {
    #[inline(always)]
    fn splat(v: f64) -> f64 {
        v
    }
    #[inline(always)]
    fn sin_cos(self) -> (f64, f64) {
        f64::sin_cos(self)
    }
}

/// Number of lanes in [`F4`].
pub const LANES: usize = 4;

/// Four f64 lanes (structure-of-arrays batch element).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[repr(C, align(32))]
pub struct F4(pub [f64; LANES]);

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F4 {
            type Output = F4;
            #[inline(always)]
            fn $f(self, o: F4) -> F4 {
                let (a, b) = (self.0, o.0);
                F4([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);
lanewise!(Div, div, /);

impl Neg for F4 {
    type Output = F4;
    #[inline(always)]
    fn neg(self) -> F4 {
        let a = self.0;
        F4([-a[0], -a[1], -a[2], -a[3]])
    }
}

impl Real for F4 {
    #[inline(always)]
    fn splat(v: f64) -> F4 {
        F4([v; LANES])
    }
    #[inline(always)]
    fn sin_cos(self) -> (F4, F4) {
        let mut s = [0.0; LANES];
        let mut c = [0.0; LANES];
        for i in 0..LANES {
            (s[i], c[i]) = self.0[i].sin_cos();
        }
        (F4(s), F4(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_match_scalars_bitwise() {
        let a = F4([1.5, -2.25, 3.0e-7, 9.0]);
        let b = F4([0.3, 7.0, -1.0, 1.0e10]);
        let r = (a * b + a / b - -a).sin_cos().0;
        for i in 0..LANES {
            let (x, y) = (a.0[i], b.0[i]);
            assert_eq!(r.0[i].to_bits(), (x * y + x / y - -x).sin().to_bits());
        }
    }
}
