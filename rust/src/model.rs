//! The Euler-Lagrange model (2.2): D(q) qdd + C(q, qd) qd + K q = Q.
//!
//! q = [xB, yB, theta, theta2], Q = [F1, F2, T, 0]. The theta row decouples from the rest:
//! I thetadd + K (theta - theta2) = T; the (xB, yB, theta2) block of D is 3x3 SPD and is solved
//! in closed form by its Schur complement.

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::params::Params;
use crate::real::{sin_cos, Pack, Real};

/// Constants of one parameter set used by the equations of motion, computed once.
///
/// The (xB, yB, theta2) block of D is `[[a, 0, f1], [0, a, f2], [f1, f2, b]]` with a = M+m,
/// f = (-ml sin theta2, ml cos theta2), b = ml^2; it is solved in closed form with its Schur
/// complement b - |f|^2 / a = ml^2 M / (M+m) > 0.
#[derive(Clone, Copy, Debug)]
pub struct Consts<T> {
    /// M + m.
    pub a: T,
    /// m l.
    pub ml: T,
    /// m l^2.
    pub ml2: T,
    /// 1 / (M + m).
    pub inv_a: T,
    /// 1 / (ml^2 M / (M + m)).
    pub inv_schur: T,
    /// K.
    pub k: T,
    /// I.
    pub inertia: T,
    /// m l I / K, the gain of the 4th-derivative terms in T of (4.1).
    pub mli_over_k: T,
    /// l.
    pub length: T,
}

impl Consts<f64> {
    /// The constants of `p`.
    pub fn new(p: &Params) -> Self {
        let a = p.total_mass();
        let inv_a = 1.0 / a;
        let schur = p.ml2() * p.mass_base * inv_a;
        Consts {
            a,
            ml: p.ml(),
            ml2: p.ml2(),
            inv_a,
            inv_schur: 1.0 / schur,
            k: p.stiffness,
            inertia: p.inertia,
            mli_over_k: p.ml() * p.inertia / p.stiffness,
            length: p.length,
        }
    }

    /// Whether `self` and `o` hold the same constants, bit for bit.
    pub fn same_bits(&self, o: &Consts<f64>) -> bool {
        let bits = |c: &Consts<f64>| {
            [
                c.a,
                c.ml,
                c.ml2,
                c.inv_a,
                c.inv_schur,
                c.k,
                c.inertia,
                c.mli_over_k,
                c.length,
            ]
            .map(f64::to_bits)
        };
        bits(self) == bits(o)
    }
}

impl<L: Real> Consts<L> {
    /// `N` parameter sets side by side, lane `i` holding `c[i]`.
    #[inline(always)]
    pub fn lanes<const N: usize>(c: &[Consts<f64>; N]) -> Self
    where
        L: Pack<N>,
    {
        let g = |f: fn(&Consts<f64>) -> f64| L::from_fn(|i| f(&c[i]));
        Consts {
            a: g(|c| c.a),
            ml: g(|c| c.ml),
            ml2: g(|c| c.ml2),
            inv_a: g(|c| c.inv_a),
            inv_schur: g(|c| c.inv_schur),
            k: g(|c| c.k),
            inertia: g(|c| c.inertia),
            mli_over_k: g(|c| c.mli_over_k),
            length: g(|c| c.length),
        }
    }
}

impl<T: Real> Consts<T> {
    /// Scalar constants broadcast to every lane.
    pub fn splat(c: &Consts<f64>) -> Self {
        Consts {
            a: T::splat(c.a),
            ml: T::splat(c.ml),
            ml2: T::splat(c.ml2),
            inv_a: T::splat(c.inv_a),
            inv_schur: T::splat(c.inv_schur),
            k: T::splat(c.k),
            inertia: T::splat(c.inertia),
            mli_over_k: T::splat(c.mli_over_k),
            length: T::splat(c.length),
        }
    }

    /// Solve the (xB, yB, theta2) block at `(sin theta2, cos theta2) = (s, c)` for the
    /// right-hand side `r`.
    #[inline(always)]
    pub fn solve_block(&self, s: T, c: T, r1: T, r2: T, r3: T) -> (T, T, T) {
        let f1 = -self.ml * s;
        let f2 = self.ml * c;
        let x3 = (r3 - (f1 * r1 + f2 * r2) * self.inv_a) * self.inv_schur;
        let x1 = (r1 - f1 * x3) * self.inv_a;
        let x2 = (r2 - f2 * x3) * self.inv_a;
        (x1, x2, x3)
    }

    /// Accelerations from (2.2): the theta row decouples, the 3x3 block is solved in closed
    /// form. `u = (F1, F2, T)`, `(s, c)` = (sin, cos) of theta2.
    #[inline(always)]
    pub fn accel(&self, q: &[T; 4], qd: &[T; 4], u: &[T; 3], s: T, c: T) -> [T; 4] {
        let w2 = qd[3] * qd[3];
        let spring = self.k * (q[2] - q[3]); // K (theta - theta2)
                                             // Right-hand side Q - C qd - K q on (xB, yB, theta2).
        let (xdd, ydd, th2dd) = self.solve_block(
            s,
            c,
            u[0] + self.ml * c * w2,
            u[1] + self.ml * s * w2,
            spring,
        );
        let thdd = (u[2] - spring) / self.inertia;
        [xdd, ydd, thdd, th2dd]
    }
}

/// (2.2) D(q), the inertia matrix.
pub fn mass_matrix(p: &Params, q: &Vector4<f64>) -> Matrix4<f64> {
    let (s, c) = sin_cos(q[3]);
    let a = p.total_mass();
    let ml = p.ml();
    Matrix4::new(
        a,
        0.0,
        0.0,
        -ml * s, //
        0.0,
        a,
        0.0,
        ml * c, //
        0.0,
        0.0,
        p.inertia,
        0.0, //
        -ml * s,
        ml * c,
        0.0,
        p.ml2(),
    )
}

/// (2.2) C(q, qd), the Christoffel-symbol Coriolis matrix (only the column of theta2 rates in
/// the xB, yB rows is non-zero: fdot(theta2)).
pub fn coriolis(p: &Params, q: &Vector4<f64>, qd: &Vector4<f64>) -> Matrix4<f64> {
    let (s, c) = sin_cos(q[3]);
    let ml = p.ml();
    let mut m = Matrix4::zeros();
    m[(0, 3)] = -ml * c * qd[3];
    m[(1, 3)] = -ml * s * qd[3];
    m
}

/// The stiffness matrix of V(q) = 1/2 q^T K q = 1/2 K (theta - theta2)^2.
pub fn stiffness_matrix(p: &Params) -> Matrix4<f64> {
    let k = p.stiffness;
    let mut m = Matrix4::zeros();
    m[(2, 2)] = k;
    m[(2, 3)] = -k;
    m[(3, 2)] = -k;
    m[(3, 3)] = k;
    m
}

/// Accelerations qdd from (2.2) for inputs u = (F1, F2, T), using the decoupled theta row and
/// the closed-form 3x3 block solve.
#[inline]
pub fn forward_dynamics(
    p: &Params,
    q: &Vector4<f64>,
    qd: &Vector4<f64>,
    u: &Vector3<f64>,
) -> Vector4<f64> {
    let (s, c) = sin_cos(q[3]);
    Vector4::from(Consts::new(p).accel(&(*q).into(), &(*qd).into(), &(*u).into(), s, c))
}

/// Total energy: kinetic 1/2 qd^T D qd plus spring 1/2 K (theta - theta2)^2 [J].
pub fn energy(p: &Params, q: &Vector4<f64>, qd: &Vector4<f64>) -> f64 {
    let (s, c) = sin_cos(q[3]);
    let ml = p.ml();
    let kin = 0.5 * p.total_mass() * (qd[0] * qd[0] + qd[1] * qd[1])
        + 0.5 * p.inertia * qd[2] * qd[2]
        + 0.5 * p.ml2() * qd[3] * qd[3]
        + ml * qd[3] * (-s * qd[0] + c * qd[1]);
    let d = q[2] - q[3];
    kin + 0.5 * p.stiffness * d * d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (Params, Vector4<f64>, Vector4<f64>, Vector3<f64>) {
        let p = Params::new(3.0, 0.7, 0.55, 0.3, 4.0).unwrap();
        let q = Vector4::new(0.3, -0.2, 0.9, -1.3);
        let qd = Vector4::new(0.4, -0.8, 1.1, 2.3);
        let u = Vector3::new(1.5, -0.7, 0.25);
        (p, q, qd, u)
    }

    #[test]
    fn forward_dynamics_satisfies_equations_of_motion() {
        let (p, q, qd, u) = sample();
        let qdd = forward_dynamics(&p, &q, &qd, &u);
        let lhs = mass_matrix(&p, &q) * qdd + coriolis(&p, &q, &qd) * qd + stiffness_matrix(&p) * q;
        let rhs = Vector4::new(u[0], u[1], u[2], 0.0);
        assert!(
            (lhs - rhs).amax() < 1e-12,
            "residual {}",
            (lhs - rhs).amax()
        );
    }

    #[test]
    fn mass_matrix_is_spd() {
        let (p, q, _, _) = sample();
        let d = mass_matrix(&p, &q);
        assert_eq!(d, d.transpose());
        assert!(d.cholesky().is_some());
    }

    #[test]
    fn ddot_minus_two_c_is_skew() {
        let (p, q, qd, _) = sample();
        // Ddot by central difference of D along q(t) = q + t qd.
        let h = 1e-6;
        let ddot = (mass_matrix(&p, &(q + qd * h)) - mass_matrix(&p, &(q - qd * h))) / (2.0 * h);
        let n = ddot - coriolis(&p, &q, &qd) * 2.0;
        assert!((n + n.transpose()).amax() < 1e-8);
    }

    #[test]
    fn energy_rate_equals_input_power() {
        // dE/dt = qd^T Q along the motion.
        let (p, q, qd, u) = sample();
        let qdd = forward_dynamics(&p, &q, &qd, &u);
        let h = 1e-6;
        let e1 = energy(&p, &(q + qd * h + qdd * (0.5 * h * h)), &(qd + qdd * h));
        let e0 = energy(&p, &(q - qd * h + qdd * (0.5 * h * h)), &(qd - qdd * h));
        let rate = (e1 - e0) / (2.0 * h);
        let power = qd[0] * u[0] + qd[1] * u[1] + qd[2] * u[2];
        assert!((rate - power).abs() < 1e-6, "{rate} vs {power}");
    }

    #[test]
    fn energy_matches_quadratic_form() {
        let (p, q, qd, _) = sample();
        let e = 0.5 * (qd.transpose() * mass_matrix(&p, &q) * qd)[0]
            + 0.5 * (q.transpose() * stiffness_matrix(&p) * q)[0];
        assert!((energy(&p, &q, &qd) - e).abs() < 1e-12);
    }
}
