//! Classical fixed-step fourth-order Runge-Kutta.

use std::ops::{Add, Mul};

use crate::real::Real;

/// One classical RK4 step of `zdot = f(t, z)` from `(t, z)` with step `h`.
///
/// `k1` is supplied by the caller (it is usually computed together with outputs at `(t, z)`).
#[inline]
pub fn rk4_step_with_k1<S, F>(f: &mut F, t: f64, z: &S, h: f64, k1: S) -> S
where
    S: Copy + Add<Output = S> + Mul<f64, Output = S>,
    F: FnMut(f64, &S) -> S,
{
    let half = 0.5 * h;
    let k2 = f(t + half, &(*z + k1 * half));
    let k3 = f(t + half, &(*z + k2 * half));
    let k4 = f(t + h, &(*z + k3 * h));
    *z + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// One classical RK4 step of `zdot = f(t, z)`.
#[inline]
pub fn rk4_step<S, F>(f: &mut F, t: f64, z: &S, h: f64) -> S
where
    S: Copy + Add<Output = S> + Mul<f64, Output = S>,
    F: FnMut(f64, &S) -> S,
{
    let k1 = f(t, z);
    rk4_step_with_k1(f, t, z, h, k1)
}

/// The RK4 stage argument `z + k h` of a state held as an array of lanes.
///
/// Lane kernels update arrays of several hundred bytes at every stage: these helpers write
/// each entry once, so that no copy of a whole state (a `memcpy` call, which also empties the
/// vector registers' upper halves) sits in the step.
#[inline(always)]
pub fn lanes_axpy<L: Real + Default, const M: usize>(z: &[L; M], k: &[L; M], h: f64) -> [L; M] {
    let h = L::splat(h);
    let mut out = [L::default(); M];
    for (j, o) in out.iter_mut().enumerate() {
        *o = z[j] + k[j] * h;
    }
    out
}

/// RK4's step of a lanes state `z` over `h` from its stage derivatives `ks`, in place:
/// `z + (k1 + 2 (k2 + k3) + k4) h / 6`, in the order of [`rk4_step_with_k1`].
#[inline(always)]
pub fn lanes_rk4_update<L: Real, const M: usize>(z: &mut [L; M], ks: [&[L; M]; 4], h: f64) {
    let [k1, k2, k3, k4] = ks;
    let (two, h6) = (L::splat(2.0), L::splat(h / 6.0));
    for (j, v) in z.iter_mut().enumerate() {
        *v = *v + (k1[j] + (k2[j] + k3[j]) * two + k4[j]) * h6;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn exact_for_cubic_in_time() {
        // z' = 3 t^2 + 2 t + 1 integrates exactly (RK4 is exact for polynomials of degree <= 3 in t).
        let mut f = |t: f64, _z: &f64| 3.0 * t * t + 2.0 * t + 1.0;
        let z1 = rk4_step(&mut f, 0.5, &0.0, 0.3);
        let exact = |t: f64| t * t * t + t * t + t;
        assert!((z1 - (exact(0.8) - exact(0.5))).abs() < 1e-15);
    }

    #[test]
    fn fourth_order_on_harmonic_oscillator() {
        let mut f = |_t: f64, z: &Vector2<f64>| Vector2::new(z[1], -z[0]);
        let mut err = |n: usize| {
            let h = 1.0 / n as f64;
            let mut z = Vector2::new(1.0, 0.0);
            for k in 0..n {
                z = rk4_step(&mut f, k as f64 * h, &z, h);
            }
            (z[0] - 1.0f64.cos()).abs()
        };
        let (e20, e40) = (err(20), err(40));
        let order = (e20 / e40).log2();
        assert!((order - 4.0).abs() < 0.1, "order {order}");
    }
}
