//! Flatness maps (Section 4), with the printed typos corrected (see docs/errata.md).
//!
//! Flat outputs y = (xB, yB, theta2). With s = sin theta2, c = cos theta2 and
//! g = ml^2 theta2'' - ml s xB'' + ml c yB'' (the arm's inertial torque), the theta2 equation of
//! (2.2) gives theta = theta2 + g / K.

use nalgebra::{Vector3, Vector4};

use crate::model::Consts;
use crate::params::Params;
use crate::real::{sin_cos, Real};
use crate::trajectory::Flat;

/// Derivatives 0..=3 of the flat outputs: `[k][i]`.
pub type Flat3 = [[f64; 3]; 4];

/// (4.2) theta_d and its first two time derivatives from flat derivatives 0..=4.
#[inline(always)]
pub fn theta_d(p: &Params, f: &Flat) -> [f64; 3] {
    let (s, c) = sin_cos(f[0][2]);
    theta_d_sc(p, f, s, c)
}

/// [`theta_d`] with `(sin theta2, cos theta2)` supplied.
#[inline(always)]
pub fn theta_d_sc(p: &Params, f: &Flat, s: f64, c: f64) -> [f64; 3] {
    theta_d_g(&ThetaConsts::new(p), f, s, c)
}

/// The model constants (4.2) takes: `ml`, `ml^2` and `1 / K`.
#[derive(Clone, Copy, Debug)]
pub struct ThetaConsts<T> {
    ml: T,
    ml2: T,
    inv_k: T,
}

impl ThetaConsts<f64> {
    /// The constants of `p`.
    #[inline(always)]
    pub fn new(p: &Params) -> Self {
        ThetaConsts {
            ml: p.ml(),
            ml2: p.ml2(),
            inv_k: 1.0 / p.stiffness,
        }
    }

    /// The same constants in every lane of `T`.
    #[inline(always)]
    pub fn splat<T: Real>(&self) -> ThetaConsts<T> {
        ThetaConsts {
            ml: T::splat(self.ml),
            ml2: T::splat(self.ml2),
            inv_k: T::splat(self.inv_k),
        }
    }
}

/// [`theta_d_sc`] over any [`Real`] (one time, or one time per lane), with its constants
/// precomputed: the same IEEE operations in the same order whatever `T`.
#[inline(always)]
pub fn theta_d_g<T: Real>(k: &ThetaConsts<T>, f: &[[T; 3]; 5], s: T, c: T) -> [T; 3] {
    let (ml, ml2, inv_k) = (k.ml, k.ml2, k.inv_k);
    let two = T::splat(2.0);
    let [x2, y2, w2] = [f[2][0], f[2][1], f[2][2]];
    let [x3, y3, w3] = [f[3][0], f[3][1], f[3][2]];
    let [x4, y4, w4] = [f[4][0], f[4][1], f[4][2]];
    let w = f[1][2];
    // g and its first two derivatives.
    let g = arm_torque(k, x2, y2, w2, s, c);
    let gd = ml2 * w3 - ml * (c * w * x2 + s * x3) + ml * (-s * w * y2 + c * y3);
    let gdd = ml2 * w4
        + ml * (s * w * w * x2 - c * w2 * x2 - two * c * w * x3 - s * x4)
        + ml * (-c * w * w * y2 - s * w2 * y2 - two * s * w * y3 + c * y4);
    [f[0][2] + g * inv_k, f[1][2] + gd * inv_k, w2 + gdd * inv_k]
}

/// g (the arm's inertial torque, see the module) from the flat outputs' second derivatives
/// `x2, y2, w2` and `(s, c)` of theta2.
#[inline(always)]
fn arm_torque<T: Real>(k: &ThetaConsts<T>, x2: T, y2: T, w2: T, s: T, c: T) -> T {
    k.ml2 * w2 - k.ml * s * x2 + k.ml * c * y2
}

/// theta_d (4.2) alone from the flat derivatives 0..=2 `f` and `(s, c)` of theta2: the first
/// entry of [`theta_d_g`], bitwise (the same operations), without its two derivatives.
#[inline(always)]
pub fn theta_d0_g<T: Real>(k: &ThetaConsts<T>, f: &[[T; 3]; 3], s: T, c: T) -> T {
    f[0][2] + arm_torque(k, f[2][0], f[2][1], f[2][2], s, c) * k.inv_k
}

/// Desired generalized coordinates (q_d, qd_d, qdd_d) from the flat plan (4.2).
#[inline(always)]
pub fn desired_q(p: &Params, f: &Flat) -> [Vector4<f64>; 3] {
    desired_q_th(f, &theta_d(p, f))
}

/// [`desired_q`] with theta_d and its two derivatives `th` already evaluated.
#[inline(always)]
pub fn desired_q_th(f: &Flat, th: &[f64; 3]) -> [Vector4<f64>; 3] {
    [
        Vector4::new(f[0][0], f[0][1], th[0], f[0][2]),
        Vector4::new(f[1][0], f[1][1], th[1], f[1][2]),
        Vector4::new(f[2][0], f[2][1], th[2], f[2][2]),
    ]
}

/// Flat-output derivatives 0..=3 from the plant state (q, qd) and the dynamic-extension state
/// `ext = (F1, F1', F2, F2')`: second derivatives from (2.2) (T does not enter), third ones by
/// differentiating (2.2) once along the motion.
#[inline]
pub fn flat_from_state(
    p: &Params,
    q: &Vector4<f64>,
    qd: &Vector4<f64>,
    ext: &Vector4<f64>,
    s: f64,
    c: f64,
) -> Flat3 {
    flat_from_state_g(
        &Consts::new(p),
        &(*q).into(),
        &(*qd).into(),
        &(*ext).into(),
        s,
        c,
    )
}

/// [`flat_from_state`] over any [`Real`], with precomputed model constants.
#[inline(always)]
pub fn flat_from_state_g<T: Real>(
    k: &Consts<T>,
    q: &[T; 4],
    qd: &[T; 4],
    ext: &[T; 4],
    s: T,
    c: T,
) -> [[T; 3]; 4] {
    let ml = k.ml;
    let three = T::splat(3.0);
    let w = qd[3];
    let w2 = w * w;
    let (x2, y2, th2) = k.solve_block(
        s,
        c,
        ext[0] + ml * c * w2,
        ext[2] + ml * s * w2,
        k.k * (q[2] - q[3]),
    );
    let (x3, y3, th3) = k.solve_block(
        s,
        c,
        ext[1] + three * ml * c * w * th2 - ml * s * w2 * w,
        ext[3] + three * ml * s * w * th2 + ml * c * w2 * w,
        ml * c * w * x2 + ml * s * w * y2 + k.k * (qd[2] - qd[3]),
    );
    [
        [q[0], q[1], q[3]],
        [qd[0], qd[1], qd[3]],
        [x2, y2, th2],
        [x3, y3, th3],
    ]
}

/// The torque T of (4.1) from flat derivatives 0..=4 (theta from (4.2)).
#[inline(always)]
fn torque<T: Real>(k: &Consts<T>, f: &[[T; 3]; 5], s: T, c: T) -> T {
    let ml = k.ml;
    let two = T::splat(2.0);
    let [x2, y2, w2] = [f[2][0], f[2][1], f[2][2]];
    let [x3, y3] = [f[3][0], f[3][1]];
    let [x4, y4, w4] = [f[4][0], f[4][1], f[4][2]];
    let w = f[1][2];
    let ww = w * w;
    (k.inertia + k.ml2) * w2 - ml * s * x2
        + ml * c * y2
        + k.mli_over_k
            * (k.length * w4 - s * (x4 - ww * x2 + w2 * y2 + two * w * y3)
                + c * (y4 - ww * y2 - w2 * x2 - two * w * x3))
}

/// (4.3) corrected: the dynamic-extension inverse (F1'', F2'', T) from flat derivatives 0..=4.
#[inline]
pub fn extension_inverse(p: &Params, f: &Flat, s: f64, c: f64) -> Vector3<f64> {
    Vector3::from(extension_inverse_g(&Consts::new(p), f, s, c))
}

/// [`extension_inverse`] over any [`Real`], with precomputed model constants.
#[inline(always)]
pub fn extension_inverse_g<T: Real>(k: &Consts<T>, f: &[[T; 3]; 5], s: T, c: T) -> [T; 3] {
    let ml = k.ml;
    let a = k.a;
    let w = f[1][2];
    let ww = w * w;
    let w2 = f[2][2];
    let w3 = f[3][2];
    let w4 = f[4][2];
    // theta2'''' - 6 theta2'^2 theta2''
    let along = w4 - T::splat(6.0) * ww * w2;
    // 4 theta2' theta2''' + 3 theta2''^2 - theta2'^4
    let across = T::splat(4.0) * w * w3 + T::splat(3.0) * w2 * w2 - ww * ww;
    [
        a * f[4][0] - ml * s * along - ml * c * across,
        a * f[4][1] + ml * c * along - ml * s * across,
        torque(k, f, s, c),
    ]
}

/// (4.1) corrected: open-loop (theta, F1, F2, T) along the flat plan.
#[inline]
pub fn feedforward(p: &Params, f: &Flat) -> [f64; 4] {
    let (s, c) = sin_cos(f[0][2]);
    let ml = p.ml();
    let a = p.total_mass();
    let th = theta_d_sc(p, f, s, c)[0];
    let w = f[1][2];
    let w2 = f[2][2];
    [
        th,
        a * f[2][0] - ml * s * w2 - ml * c * w * w,
        a * f[2][1] + ml * c * w2 - ml * s * w * w,
        torque(&Consts::new(p), f, s, c),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::forward_dynamics;

    fn flat_sample() -> Flat {
        [
            [0.3, -0.4, 0.8],
            [0.5, 0.2, -1.1],
            [-0.7, 0.9, 0.6],
            [1.3, -0.2, 0.4],
            [0.1, 0.8, -0.9],
        ]
    }

    #[test]
    fn feedforward_reproduces_planned_accelerations() {
        // Plugging (theta, F1, F2, T) of (4.1) with thetadot from (4.2) into (2.2) gives back the
        // planned xB'', yB'', theta2'' and theta_d''.
        let p = Params::new(2.0, 0.8, 0.6, 0.35, 3.0).unwrap();
        let f = flat_sample();
        let ff = feedforward(&p, &f);
        let th = theta_d(&p, &f);
        let q = Vector4::new(f[0][0], f[0][1], ff[0], f[0][2]);
        let qd = Vector4::new(f[1][0], f[1][1], th[1], f[1][2]);
        let qdd = forward_dynamics(&p, &q, &qd, &Vector3::new(ff[1], ff[2], ff[3]));
        let want = [f[2][0], f[2][1], th[2], f[2][2]];
        for i in 0..4 {
            assert!(
                (qdd[i] - want[i]).abs() < 1e-11,
                "{i}: {} vs {}",
                qdd[i],
                want[i]
            );
        }
    }

    #[test]
    fn flat_from_state_inverts_the_extension() {
        // Build a consistent state from flat derivatives, then recover them.
        let p = Params::new(2.0, 0.8, 0.6, 0.35, 3.0).unwrap();
        let f = flat_sample();
        let th = theta_d(&p, &f);
        let ml = p.ml();
        let a = p.total_mass();
        let (s, c) = sin_cos(f[0][2]);
        let (w, w2, w3) = (f[1][2], f[2][2], f[3][2]);
        let f1 = a * f[2][0] - ml * s * w2 - ml * c * w * w;
        let f2 = a * f[2][1] + ml * c * w2 - ml * s * w * w;
        let f1d = a * f[3][0] - ml * s * w3 - 3.0 * ml * c * w * w2 + ml * s * w * w * w;
        let f2d = a * f[3][1] + ml * c * w3 - 3.0 * ml * s * w * w2 - ml * c * w * w * w;
        let q = Vector4::new(f[0][0], f[0][1], th[0], f[0][2]);
        let qd = Vector4::new(f[1][0], f[1][1], th[1], f[1][2]);
        let got = flat_from_state(&p, &q, &qd, &Vector4::new(f1, f1d, f2, f2d), s, c);
        for k in 0..4 {
            for i in 0..3 {
                assert!((got[k][i] - f[k][i]).abs() < 1e-11, "k={k} i={i}");
            }
        }
    }

    #[test]
    fn extension_inverse_torque_matches_feedforward() {
        let p = Params::default();
        let f = flat_sample();
        let (s, c) = sin_cos(f[0][2]);
        assert_eq!(extension_inverse(&p, &f, s, c)[2], feedforward(&p, &f)[3]);
    }
}
