//! Scalars the model and control laws are written over: `f64` for one trajectory, [`F4`] and
//! [`F8`] for four or eight trajectories in SIMD lanes. Every operation is lane-wise IEEE arithmetic in the same
//! order as the scalar code, so both paths give bitwise-identical results.

// The sin/cos constants are kept at the precision they are published with (Cephes).
#![allow(clippy::excessive_precision)]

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
    /// Number of lanes.
    const WIDTH: usize;
    /// Lane `i` (`i < WIDTH`).
    fn lane(&self, i: usize) -> f64;
    /// Set lane `i` (`i < WIDTH`).
    fn set_lane(&mut self, i: usize, v: f64);
}

impl Real for f64 {
    #[inline(always)]
    fn splat(v: f64) -> f64 {
        v
    }
    #[inline(always)]
    fn sin_cos(self) -> (f64, f64) {
        sin_cos(self)
    }
    const WIDTH: usize = 1;
    #[inline(always)]
    fn lane(&self, _i: usize) -> f64 {
        *self
    }
    #[inline(always)]
    fn set_lane(&mut self, _i: usize, v: f64) {
        *self = v;
    }
}

/// Beyond this magnitude [`sin_cos`] defers to the C library's range reduction.
const SINCOS_DIRECT: f64 = 1.0e8;
/// pi/2 split in three parts for Cody-Waite reduction (twice Cephes' DP1..DP3), so that
/// j * PIO2_1 is exact for the quadrant counts reached below SINCOS_DIRECT: the first part.
pub const PIO2_1: f64 = 1.570_796_251_296_997_070_31;
/// The second part of pi/2 ([`PIO2_1`]).
pub const PIO2_2: f64 = 7.549_789_415_861_596_353_36e-8;
/// The third part of pi/2 ([`PIO2_1`]).
pub const PIO2_3: f64 = 5.390_302_858_158_119_052_90e-15;
/// 2 / pi.
pub const TWO_OVER_PI: f64 = std::f64::consts::FRAC_2_PI;
/// 1.5 * 2^52: adding it rounds a double below 2^51 to the nearest integer, whose low bits
/// then sit in the low bits of the sum's representation.
pub const ROUNDER: f64 = 6_755_399_441_055_744.0;
/// Minimax polynomial of sin on [-pi/4, pi/4] (Cephes sin.c), highest power first.
pub const SIN_C: [f64; 6] = [
    1.589_623_015_765_465_680_60e-10,
    -2.505_074_776_285_780_728_66e-8,
    2.755_731_362_138_572_452_13e-6,
    -1.984_126_982_958_953_859_96e-4,
    8.333_333_333_322_118_588_78e-3,
    -1.666_666_666_666_663_072_95e-1,
];
/// Minimax polynomial of cos on [-pi/4, pi/4] (Cephes sin.c), highest power first.
pub const COS_C: [f64; 6] = [
    -1.135_853_652_138_768_173_00e-11,
    2.087_570_084_197_473_167_78e-9,
    -2.755_731_417_929_673_881_12e-7,
    2.480_158_728_885_170_453_48e-5,
    -1.388_888_888_887_305_641_16e-3,
    4.166_666_666_666_659_292_18e-2,
];

/// `(sin x, cos x)` to within about one ulp, without the C library for |x| <= 1e8 (no libm
/// `floor`, no integer conversion; branch-free on lanes so that four lanes vectorize, the
/// quadrant of one value near zero from a branch: [`sin_cos_direct`]); larger or non-finite
/// arguments use the C library.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if in_direct_range(x) {
        sin_cos_direct(x)
    } else {
        f64::sin_cos(x)
    }
}

/// Whether [`sin_cos_direct`] is accurate for `x` (false for NaN and infinities).
#[inline(always)]
fn in_direct_range(x: f64) -> bool {
    x.abs() <= SINCOS_DIRECT
}

/// The part of [`sin_cos`] for |x| <= 1e8 on one value: [`sin_cos_direct_lanes`]'s
/// operations on one lane, except that the quadrant count j of the two quadrants nearest zero
/// (|x| 2/pi <= 0.5 and < 1.5, where j rounds to 0 and 1) is taken from a branch rather than
/// from the rounding. j * pi/2 is then exactly 0 or exactly the three parts of pi/2, so z and
/// the quadrant are bitwise the rounding's, and the CPU, predicting the branch, starts the
/// polynomials on |x| without waiting for the rounding: along a trajectory the angle stays in
/// a quadrant for many steps, and the reduction is on each RK4 stage's dependency chain.
#[inline(always)]
fn sin_cos_direct(x: f64) -> (f64, f64) {
    let ax = x.abs();
    // As [`reduce_lanes`]'s: ax 2/pi + ROUNDER rounds to ROUNDER (j = 0) when the product is
    // at most 0.5 (a tie goes to even: ROUNDER), and to ROUNDER + 1 (j = 1) when it is above
    // 0.5 and below 1.5.
    let p = ax * TWO_OVER_PI;
    let (z, quad) = if p <= 0.5 {
        (ax, [0])
    } else if p < 1.5 {
        (((ax - PIO2_1) - PIO2_2) - PIO2_3, [1])
    } else {
        reduce_lanes::<f64, 1>(ax)
    };
    finish_lanes::<f64, 1>(x, z, quad)
}

/// Horner's rule on every lane of `x`: `c[0] x^5 + c[1] x^4 + ... + c[5]`.
#[inline(always)]
fn horner<L: Real>(c: &[f64; 6], x: L) -> L {
    let mut acc = L::splat(c[0]);
    for &ci in &c[1..] {
        acc = acc * x + L::splat(ci);
    }
    acc
}

/// The branch-free part of [`sin_cos`] on every lane of `x` (valid for |x| <= 1e8), written
/// as lane-wise operations: the same IEEE operations in the same order for one lane or many.
#[inline(always)]
fn sin_cos_direct_lanes<L: Pack<N> + Default, const N: usize>(x: L) -> (L, L) {
    let xl = x.lanes();
    let ax = L::from_fn(|i| xl[i].abs());
    let (z, quad) = reduce_lanes::<L, N>(ax);
    finish_lanes::<L, N>(x, z, quad)
}

/// Cody-Waite reduction of every lane of `ax = |x|`: z = |x| - j pi/2 in [-pi/4, pi/4] with
/// j = round(|x| 2/pi), and j's two low bits (the quadrant).
#[inline(always)]
fn reduce_lanes<L: Pack<N> + Default, const N: usize>(ax: L) -> (L, [u64; N]) {
    let sp = L::splat;
    let t = ax * sp(TWO_OVER_PI) + sp(ROUNDER);
    let j = t - sp(ROUNDER);
    let tl = t.lanes();
    let quad: [u64; N] = array_of(|i| tl[i].to_bits() & 3);
    let z = ((ax - j * sp(PIO2_1)) - j * sp(PIO2_2)) - j * sp(PIO2_3);
    (z, quad)
}

/// (sin x, cos x) on every lane from the reduced argument `z` and the quadrant
/// ([`reduce_lanes`]).
#[inline(always)]
fn finish_lanes<L: Pack<N> + Default, const N: usize>(x: L, z: L, quad: [u64; N]) -> (L, L) {
    let sp = L::splat;
    let xl = x.lanes();
    let zz = z * z;
    let ps = z + z * zz * horner(&SIN_C, zz);
    let pc = sp(1.0) - sp(0.5) * zz + zz * zz * horner(&COS_C, zz);
    let (psl, pcl) = (ps.lanes(), pc.lanes());
    // Odd quadrants swap sin and cos; the signs follow the quadrant and the sign of x.
    let s = L::from_fn(|i| {
        let v = if quad[i] & 1 == 1 { pcl[i] } else { psl[i] };
        if (quad[i] >= 2) != (xl[i] < 0.0) {
            -v
        } else {
            v
        }
    });
    let c = L::from_fn(|i| {
        let v = if quad[i] & 1 == 1 { psl[i] } else { pcl[i] };
        if quad[i] == 1 || quad[i] == 2 {
            -v
        } else {
            v
        }
    });
    (s, c)
}

/// Whether this x86-64 CPU has AVX2 and FMA, so that the builds compiled for them may run
/// (detected once by the standard library, then cached).
#[cfg(target_arch = "x86_64")]
#[inline]
pub fn has_avx2_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// Whether this x86-64 CPU has AVX-512F besides AVX2 and FMA, so that the builds compiled for
/// 512-bit vectors may run.
#[cfg(target_arch = "x86_64")]
#[inline]
pub fn has_avx512f() -> bool {
    has_avx2_fma() && std::is_x86_feature_detected!("avx512f")
}

/// A fixed number `N` of f64 lanes, operated on lane-wise ([`F4`], [`F8`]): what the lane
/// kernels are written over, whatever their width.
pub trait Pack<const N: usize>: Real + Default + PartialEq + std::fmt::Debug {
    /// The lanes as an array.
    fn lanes(&self) -> &[f64; N];
    /// The lanes as a mutable array.
    fn lanes_mut(&mut self) -> &mut [f64; N];
    /// Lane `i` of the result is `f(i)`.
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        let mut v = Self::default();
        *v.lanes_mut() = array_of(f);
        v
    }
}

/// One value as one lane, so that code written over lanes serves a single run too.
impl Pack<1> for f64 {
    #[inline(always)]
    fn lanes(&self) -> &[f64; 1] {
        std::array::from_ref(self)
    }
    #[inline(always)]
    fn lanes_mut(&mut self) -> &mut [f64; 1] {
        std::array::from_mut(self)
    }
}

/// `[f(0), f(1), ...]`, like `std::array::from_fn` but always inlined, so that it takes the
/// instruction set of the SIMD build it is called from (an out-of-line copy would not).
#[inline(always)]
pub fn array_of<T: Copy + Default, const M: usize>(mut f: impl FnMut(usize) -> T) -> [T; M] {
    let mut a = [T::default(); M];
    for (i, v) in a.iter_mut().enumerate() {
        *v = f(i);
    }
    a
}

/// Defines a lane type of `$n` f64 lanes aligned to `$align` bytes (one AVX2 or AVX-512
/// register).
macro_rules! lane_type {
    ($name:ident, $n:expr, $align:literal, $doc:literal) => {
        #[doc = $doc]
        #[derive(Clone, Copy, Debug, PartialEq, Default)]
        #[repr(C, align($align))]
        pub struct $name(pub [f64; $n]);

        lane_type!(@op $name, Add, add, +);
        lane_type!(@op $name, Sub, sub, -);
        lane_type!(@op $name, Mul, mul, *);
        lane_type!(@op $name, Div, div, /);

        impl Neg for $name {
            type Output = $name;
            #[inline(always)]
            fn neg(self) -> $name {
                let a = &self.0;
                $name(array_of(|i| -a[i]))
            }
        }

        impl Real for $name {
            #[inline(always)]
            fn splat(v: f64) -> $name {
                $name([v; $n])
            }
            const WIDTH: usize = $n;
            #[inline(always)]
            fn lane(&self, i: usize) -> f64 {
                self.0[i]
            }
            #[inline(always)]
            fn set_lane(&mut self, i: usize, v: f64) {
                self.0[i] = v;
            }
            #[inline(always)]
            fn sin_cos(self) -> ($name, $name) {
                // Branch-free over all lanes (so it vectorizes); rare out-of-range lanes
                // fixed after. Four lanes go one lane-wise operation at a time (the loop over
                // lanes of the scalar function did not vectorize in the 4-lane kernels' AVX2
                // build: PBC 57 against 42 ns per trajectory-step); eight lanes keep that loop
                // (the lane-wise form measured 15 % slower for the flatness law there), each
                // lane's quadrant from the scalar path's branch (the lanes' angles are close:
                // 1.04x faster than the branch-free lane for the flatness law's batch, with
                // about 19 more instructions per trajectory-step).
                let (s, c) = if $n <= LANES {
                    sin_cos_direct_lanes(self)
                } else {
                    let mut s = [0.0; $n];
                    let mut c = [0.0; $n];
                    for i in 0..$n {
                        (s[i], c[i]) = sin_cos_direct(self.0[i]);
                    }
                    ($name(s), $name(c))
                };
                if !self.0.iter().all(|x| in_direct_range(*x)) {
                    let (mut s, mut c) = (s.0, c.0);
                    for i in 0..$n {
                        (s[i], c[i]) = sin_cos(self.0[i]);
                    }
                    return ($name(s), $name(c));
                }
                (s, c)
            }
        }

        impl Pack<$n> for $name {
            #[inline(always)]
            fn lanes(&self) -> &[f64; $n] {
                &self.0
            }
            #[inline(always)]
            fn lanes_mut(&mut self) -> &mut [f64; $n] {
                &mut self.0
            }
        }
    };
    (@op $name:ident, $tr:ident, $f:ident, $op:tt) => {
        impl $tr for $name {
            type Output = $name;
            #[inline(always)]
            fn $f(self, o: $name) -> $name {
                let (a, b) = (&self.0, &o.0);
                $name(array_of(|i| a[i] $op b[i]))
            }
        }
    };
}

/// Number of lanes in [`F4`].
pub const LANES: usize = 4;
/// Number of lanes in [`F8`].
pub const LANES8: usize = 8;

lane_type!(F4, LANES, 32, "Four f64 lanes (one AVX2 register).");
lane_type!(F8, LANES8, 64, "Eight f64 lanes (one AVX-512 register).");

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
            assert_eq!(r.0[i].to_bits(), sin_cos(x * y + x / y - -x).0.to_bits());
        }
    }

    #[test]
    fn four_and_eight_lanes_sin_cos_are_the_scalar_one_bitwise() {
        // Arguments over every quadrant at scales from 1e-8 to 1e8 (the direct range), both
        // signs: a 64-bit LCG's top bits as the mantissa of a uniform draw.
        let mut state = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..20_000 {
            let xs: [f64; LANES8] = std::array::from_fn(|_| {
                let scale = 10f64.powf(16.0 * next() - 8.0);
                (2.0 * next() - 1.0) * scale
            });
            let (s8, c8) = F8(xs).sin_cos();
            let lo = F4(std::array::from_fn(|i| xs[i])).sin_cos();
            let hi = F4(std::array::from_fn(|i| xs[4 + i])).sin_cos();
            for (i, &x) in xs.iter().enumerate() {
                let (se, ce) = sin_cos(x);
                let (s4, c4) = if i < 4 {
                    (lo.0 .0[i], lo.1 .0[i])
                } else {
                    (hi.0 .0[i - 4], hi.1 .0[i - 4])
                };
                for (got, want) in [(s8.0[i], se), (c8.0[i], ce), (s4, se), (c4, ce)] {
                    assert_eq!(got.to_bits(), want.to_bits(), "x = {x}");
                }
            }
        }
    }

    #[test]
    fn the_quadrants_taken_from_a_branch_are_the_roundings_bitwise() {
        // Every argument within 300 ulps of the quadrant edges (|x| 2/pi = 0.5, 1.5) and of
        // 0, pi/2, pi, both signs, and a sweep over the first two quadrants: the scalar path,
        // whose quadrants 0 and 1 come from a branch, against the rounding's (one lane).
        let step = |x: f64, k: i64| f64::from_bits((x.to_bits() as i64 + k) as u64);
        let mut xs = vec![0.0, f64::MIN_POSITIVE, 5e-324, 1e-300];
        for edge in [0.25, 0.5, 0.75, 1.0, 1.5] {
            let e = edge * std::f64::consts::PI;
            xs.extend((-300..=300).map(|k| step(e, k)));
        }
        // The largest x whose product with 2/pi is at most 0.5 and the smallest above it:
        // the branch's edge itself.
        let mut x = std::f64::consts::FRAC_PI_4;
        while x * TWO_OVER_PI <= 0.5 {
            x = step(x, 1);
        }
        while x * TWO_OVER_PI > 0.5 {
            x = step(x, -1);
        }
        xs.extend([x, step(x, 1)]);
        xs.extend((0..20_000).map(|k| 2.5 * k as f64 / 20_000.0));
        for x in xs {
            for x in [x, -x] {
                let (s, c) = sin_cos(x);
                let (sl, cl) = sin_cos_direct_lanes::<f64, 1>(x);
                assert_eq!(s.to_bits(), sl.to_bits(), "sin, x = {x:e}");
                assert_eq!(c.to_bits(), cl.to_bits(), "cos, x = {x:e}");
            }
        }
    }

    #[test]
    fn eight_lanes_match_scalars_bitwise() {
        // Quadrant edges, both signs, tiny, huge (library fallback) and non-finite lanes.
        let xs = [
            std::f64::consts::FRAC_PI_4,
            -3.0 * std::f64::consts::FRAC_PI_4,
            1e-300,
            -0.0,
            123_456.789,
            -9.9e7,
            3.0,
            -5.5,
        ];
        let ys = [1.0, -1.0, 2.0, 0.5, 1e3, 3.0, f64::INFINITY, f64::NAN];
        // Bits, except that every NaN counts as one: Rust leaves the sign and payload of a NaN
        // an operation makes unspecified (an optimised build may make another one than a plain
        // build, or than the C library), and a non-finite value ends a run whatever its bits.
        let bits = |x: f64| {
            if x.is_nan() {
                f64::NAN.to_bits()
            } else {
                x.to_bits()
            }
        };
        for v in [F8(xs), F8(ys), F8(xs) * F8(ys) - F8(xs) / F8(ys)] {
            let (s, c) = (-v).sin_cos();
            for i in 0..LANES8 {
                let (se, ce) = sin_cos(-v.0[i]);
                assert_eq!(bits(s.0[i]), bits(se), "{}", v.0[i]);
                assert_eq!(bits(c.0[i]), bits(ce), "{}", v.0[i]);
            }
            let lo = F4(std::array::from_fn(|i| v.0[i]));
            let hi = F4(std::array::from_fn(|i| v.0[4 + i]));
            let (l, h) = ((-lo).sin_cos(), (-hi).sin_cos());
            let four = [l.0 .0, l.1 .0, h.0 .0, h.1 .0].concat();
            let eight = [&s.0[..4], &c.0[..4], &s.0[4..], &c.0[4..]].concat();
            let all = |a: &[f64]| a.iter().map(|x| bits(*x)).collect::<Vec<_>>();
            assert_eq!(all(&four), all(&eight));
        }
    }

    #[test]
    fn sin_cos_is_accurate_to_an_ulp() {
        // Dense sweep over several periods, both signs, and a few large arguments.
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for k in 0..n {
            let x = -40.0 + 80.0 * (k as f64) / (n as f64) + 1e-7 * (k % 7) as f64;
            for x in [x, x * 1e4, x * 2.4e6] {
                let (s, c) = sin_cos(x);
                let (se, ce) = x.sin_cos();
                worst = worst.max((s - se).abs()).max((c - ce).abs());
            }
        }
        assert!(worst <= 3.0 * f64::EPSILON, "worst abs error {worst:e}");
        for x in [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            1e-300,
            1e9,
            -3e12,
            f64::INFINITY,
            f64::NAN,
        ] {
            let (s, c) = sin_cos(x);
            let (se, ce) = x.sin_cos();
            assert!(
                s.to_bits() == se.to_bits()
                    || (s - se).abs() <= 2.0 * f64::EPSILON * se.abs().max(1e-300),
                "{x}"
            );
            assert!(
                c.to_bits() == ce.to_bits() || (c - ce).abs() <= 2.0 * f64::EPSILON,
                "{x}"
            );
        }
    }
}
