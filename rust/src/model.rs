//! The Euler-Lagrange model (2.2): D(q) qdd + C(q, qd) qd + K q = Q.
//!
//! q = [xB, yB, theta, theta2], Q = [F1, F2, T, 0]. The theta row decouples from the rest:
//! I thetadd + K (theta - theta2) = T; the (xB, yB, theta2) block of D is 3x3 SPD and is solved
//! in closed form by its Schur complement.

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::params::Params;

/// The symmetric positive-definite 3x3 block of D on (xB, yB, theta2):
/// `[[a, 0, f1], [0, a, f2], [f1, f2, b]]` with a = M+m, f = (-ml sin theta2, ml cos theta2),
/// b = ml^2.
#[derive(Clone, Copy, Debug)]
pub struct Block {
    a: f64,
    f1: f64,
    f2: f64,
    inv_a: f64,
    inv_schur: f64,
}

impl Block {
    /// The block at arm angle theta2 given `(sin theta2, cos theta2)`.
    #[inline]
    pub fn new(p: &Params, s: f64, c: f64) -> Self {
        let a = p.total_mass();
        let ml = p.ml();
        let inv_a = 1.0 / a;
        // Schur complement b - |f|^2 / a = ml^2 - (ml)^2/(M+m) = ml^2 M/(M+m) > 0.
        let schur = p.ml2() * p.mass_base * inv_a;
        Block {
            a,
            f1: -ml * s,
            f2: ml * c,
            inv_a,
            inv_schur: 1.0 / schur,
        }
    }

    /// Solve the block system for `(xB, yB, theta2)` components.
    #[inline]
    pub fn solve(&self, r1: f64, r2: f64, r3: f64) -> (f64, f64, f64) {
        let x3 = (r3 - (self.f1 * r1 + self.f2 * r2) * self.inv_a) * self.inv_schur;
        let x1 = (r1 - self.f1 * x3) * self.inv_a;
        let x2 = (r2 - self.f2 * x3) * self.inv_a;
        (x1, x2, x3)
    }

    /// M + m.
    #[inline]
    pub fn a(&self) -> f64 {
        self.a
    }
}

/// (2.2) D(q), the inertia matrix.
pub fn mass_matrix(p: &Params, q: &Vector4<f64>) -> Matrix4<f64> {
    let (s, c) = q[3].sin_cos();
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
    let (s, c) = q[3].sin_cos();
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
    let (s, c) = q[3].sin_cos();
    forward_dynamics_sc(p, q, qd, u, s, c)
}

/// [`forward_dynamics`] with `(sin theta2, cos theta2)` supplied by the caller.
#[inline]
pub fn forward_dynamics_sc(
    p: &Params,
    q: &Vector4<f64>,
    qd: &Vector4<f64>,
    u: &Vector3<f64>,
    s: f64,
    c: f64,
) -> Vector4<f64> {
    let ml = p.ml();
    let w2 = qd[3] * qd[3];
    let spring = p.stiffness * (q[2] - q[3]); // K (theta - theta2)
    let blk = Block::new(p, s, c);
    // Right-hand side Q - C qd - K q on (xB, yB, theta2).
    let (xdd, ydd, th2dd) = blk.solve(u[0] + ml * c * w2, u[1] + ml * s * w2, spring);
    let thdd = (u[2] - spring) / p.inertia;
    Vector4::new(xdd, ydd, thdd, th2dd)
}

/// Total energy: kinetic 1/2 qd^T D qd plus spring 1/2 K (theta - theta2)^2 [J].
pub fn energy(p: &Params, q: &Vector4<f64>, qd: &Vector4<f64>) -> f64 {
    let (s, c) = q[3].sin_cos();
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
