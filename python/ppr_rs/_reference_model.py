"""The pure-Python reference's model (2.2) and flatness maps (Section 4); see
:mod:`ppr_rs.reference`."""

from __future__ import annotations

import numpy as np

from ._checks import check_instance, real_array
from ._reference_jets import (
    _THETA2,
    ArrayLike,
    FloatArray,
    _flat_map,
    _generalized_forces,
    _Jet,
)
from .params import RobotParams

# ============================================================================ the model (2.2)


def _check_q(name: str, v: ArrayLike, n: int) -> FloatArray:
    """``v`` as ``n`` real numbers (non-finite values pass: divergence is the caller's test)."""
    return real_array(name, v, (n,), finite=False, what=f"{n} real numbers")


def _check_params(params: RobotParams) -> RobotParams:
    p: RobotParams = check_instance("params", params, RobotParams, "a RobotParams")
    return p


def _tip_jacobian(params: RobotParams, theta2: float) -> tuple[FloatArray, FloatArray]:
    """Jacobian of the tip position w.r.t. q, and its derivative w.r.t. theta2, both (2, 4)."""
    s, c = np.sin(theta2), np.cos(theta2)  # NaN, not an exception, for a non-finite angle
    l = params.l  # noqa: E741
    jac = np.array([[1.0, 0.0, 0.0, -l * s], [0.0, 1.0, 0.0, l * c]])
    djac = np.array([[0.0, 0.0, 0.0, -l * c], [0.0, 0.0, 0.0, -l * s]])
    return jac, djac


def mass_matrix(params: RobotParams, q: ArrayLike) -> FloatArray:
    """Mass matrix ``D(q)`` of (2.2): ``T_kin = ½ q̇ᵀ D(q) q̇``.

    Built from the point-mass Jacobians, ``D = M J_Bᵀ J_B + m J_tipᵀ J_tip + I e_θ e_θᵀ``.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    q : array_like, shape (4,)
        ``(xB [m], yB [m], theta [rad], theta2 [rad])``.

    Returns
    -------
    ndarray, shape (4, 4)
        Symmetric positive definite [kg, kg·m, kg·m²].
    """
    _check_params(params)
    qa = _check_q("q", q, 4)
    j_base = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    j_tip, _ = _tip_jacobian(params, float(qa[_THETA2]))
    e_theta = np.array([0.0, 0.0, 1.0, 0.0])
    d: FloatArray = (
        params.M * j_base.T @ j_base
        + params.m * j_tip.T @ j_tip
        + params.I * np.outer(e_theta, e_theta)
    )
    return d


def mass_matrix_partials(params: RobotParams, q: ArrayLike) -> FloatArray:
    """Partial derivatives ``∂D/∂q_i``, shape (4, 4, 4) indexed ``[i, row, col]``.

    Only ``i = 3`` (theta2) is non-zero: ``∂D/∂θ2 = m (J'ᵀ J + Jᵀ J')`` with ``J' = ∂J_tip/∂θ2``.
    """
    _check_params(params)
    qa = _check_q("q", q, 4)
    j_tip, dj_tip = _tip_jacobian(params, float(qa[_THETA2]))
    out = np.zeros((4, 4, 4))
    out[_THETA2] = params.m * (dj_tip.T @ j_tip + j_tip.T @ dj_tip)
    return out


def coriolis(params: RobotParams, q: ArrayLike, qdot: ArrayLike) -> FloatArray:
    """Coriolis/centrifugal matrix ``C(q, q̇)`` of (2.2) from the Christoffel symbols of ``D``.

    ``C_kj = Σ_i ½ (∂D_kj/∂q_i + ∂D_ki/∂q_j - ∂D_ij/∂q_k) q̇_i``; with this choice
    ``Ḋ - 2C`` is skew-symmetric. It equals the paper's ``C`` (only the ``ḟ(θ2)`` column).

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    q, qdot : array_like, shape (4,)
        Coordinates [m, m, rad, rad] and rates [m/s, m/s, rad/s, rad/s].

    Returns
    -------
    ndarray, shape (4, 4)
        [kg/s, kg·m/s, kg·m²/s].
    """
    qd = _check_q("qdot", qdot, 4)
    dd = mass_matrix_partials(params, q)  # dd[i, k, j] = ∂D_kj/∂q_i
    term1 = np.einsum("ikj,i->kj", dd, qd)
    term2 = np.einsum("jki,i->kj", dd, qd)
    term3 = np.einsum("kij,i->kj", dd, qd)
    return np.asarray(0.5 * (term1 + term2 - term3), dtype=np.float64)


def stiffness_matrix(params: RobotParams) -> FloatArray:
    """Stiffness matrix 𝒦 of ``V = ½ qᵀ 𝒦 q = ½ K (θ - θ2)²``, shape (4, 4) [N·m/rad]."""
    _check_params(params)
    g = np.array([0.0, 0.0, 1.0, -1.0])  # ∂(θ - θ2)/∂q
    return np.asarray(params.K * np.outer(g, g), dtype=np.float64)


def forward_dynamics(
    params: RobotParams, q: ArrayLike, qdot: ArrayLike, u: ArrayLike
) -> FloatArray:
    """Accelerations from (2.2): solve ``D(q) q̈ = Q - C(q, q̇) q̇ - 𝒦 q``, ``Q = (F1, F2, T, 0)``.

    Parameters
    ----------
    params : RobotParams
        Plant parameters.
    q, qdot : array_like, shape (4,)
        Coordinates and rates.
    u : array_like, shape (3,)
        ``(F1 [N], F2 [N], T [N·m])``.

    Returns
    -------
    ndarray, shape (4,)
        ``q̈`` [m/s², m/s², rad/s², rad/s²].
    """
    _check_params(params)
    qa = _check_q("q", q, 4)
    qd = _check_q("qdot", qdot, 4)
    ua = _check_q("u", u, 3)
    gen_force = np.array([ua[0], ua[1], ua[2], 0.0])
    rhs = gen_force - coriolis(params, qa, qd) @ qd - stiffness_matrix(params) @ qa
    return np.asarray(np.linalg.solve(mass_matrix(params, qa), rhs), dtype=np.float64)


def energy(params: RobotParams, x: ArrayLike) -> float:
    """Total energy ``½ q̇ᵀ D(q) q̇ + ½ K (θ - θ2)²`` [J] of the state ``x = [q, q̇]`` (8,)."""
    _check_params(params)
    xa = _check_q("x", x, 8)
    q, qd = xa[:4], xa[4:]
    kinetic = 0.5 * qd @ mass_matrix(params, q) @ qd
    spring = 0.5 * q @ stiffness_matrix(params) @ q
    return float(kinetic + spring)


def plant_rhs(params: RobotParams, x: ArrayLike, u: ArrayLike) -> FloatArray:
    """Open-loop state derivative ``[q̇, q̈]`` (8,) of the plant under inputs ``u`` (3,)."""
    xa = _check_q("x", x, 8)
    return np.concatenate([xa[4:], forward_dynamics(params, xa[:4], xa[4:], u)])


# ============================================================================ flatness (Section 4)


def theta_d(params: RobotParams, flat: ArrayLike) -> FloatArray:
    """(4.2) The body angle and its first two derivatives from the flat outputs.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    flat : array_like, shape (5, 3) or (..., 5, 3)
        Derivatives 0..4 of ``(xB, yB, theta2)`` (row k = k-th derivative), e.g.
        ``Trajectory.eval(t, order=4)``.

    Returns
    -------
    ndarray, shape (3,) or (..., 3)
        ``(theta_d [rad], theta_d' [rad/s], theta_d'' [rad/s²])``.
    """
    theta, _ = _flat_map(params, flat)
    return np.moveaxis(theta.derivatives(), 0, -1)


def desired_q(params: RobotParams, flat: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Desired coordinates for the PBC, ``q_d = (xBd, yBd, theta_d, theta2d)``, from a plan.

    Parameters
    ----------
    params : RobotParams
        Model parameters (``theta_d`` depends on them through (4.2)).
    flat : array_like, shape (5, 3)
        Derivatives 0..4 of the planned flat outputs.

    Returns
    -------
    qd, qd_dot, qd_ddot : ndarray, shape (4,) each
        ``q_d`` and its first two time derivatives.
    """
    f = np.asarray(flat, dtype=np.float64)
    th = theta_d(params, f)
    rows = [np.array([f[k, 0], f[k, 1], th[k], f[k, 2]]) for k in range(3)]
    return rows[0], rows[1], rows[2]


def flat_from_state(params: RobotParams, x: ArrayLike, ext: ArrayLike) -> FloatArray:
    """Derivatives 0..3 of the flat outputs from the plant and dynamic-extension states.

    Derivatives 0 and 1 are read from ``x``; the second derivatives come from the equations of
    motion (:func:`forward_dynamics` with ``(F1, F2)`` from ``ext``; the rows of ``xB``, ``yB``
    and ``theta2`` do not involve ``T`` because ``D`` couples ``theta`` to nothing); the third
    derivatives by differentiating ``D q̈ + C q̇ + 𝒦 q = Q`` once along the motion:
    ``D q⃛ = Q̇ - r`` with ``r`` the rest of the derivative, evaluated here by Taylor arithmetic
    on ``q(t + τ) ≈ q + q̇ τ + q̈ τ²/2`` (the ``q⃛`` term of the derivative is exactly ``D q⃛``).
    ``Ṫ`` only enters the ``theta`` row and is set to zero.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    x : array_like, shape (8,)
        ``[q, q̇]``.
    ext : array_like, shape (4,)
        ``(F1 [N], F1' [N/s], F2 [N], F2' [N/s])``.

    Returns
    -------
    ndarray, shape (4, 3)
        Row k = k-th derivative of ``(xB, yB, theta2)``.
    """
    xa = _check_q("x", x, 8)
    ea = _check_q("ext", ext, 4)
    q, qd = xa[:4], xa[4:]
    qdd = forward_dynamics(params, q, qd, (ea[0], ea[2], 0.0))
    # Jets of q with a zero third derivative: the first-order coefficient of Q(q(t)) is then
    # dQ/dt minus D q⃛.
    q_jets = [_Jet(np.array([q[i], qd[i], 0.5 * qdd[i], 0.0])) for i in range(4)]
    rest = np.array([g.c[1] for g in _generalized_forces(params, q_jets)])
    q_dot_input = np.array([ea[1], ea[3], 0.0, 0.0])
    jerk = np.linalg.solve(mass_matrix(params, q), q_dot_input - rest)
    cols = [0, 1, _THETA2]
    return np.stack([q[cols], qd[cols], qdd[cols], jerk[cols]])


def extension_inverse(params: RobotParams, flat: ArrayLike) -> FloatArray:
    """(4.3, corrected) ``(F1'', F2'', T)`` from the flat derivatives 0..4.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    flat : array_like, shape (5, 3) or (..., 5, 3)
        Derivatives 0..4 of ``(xB, yB, theta2)``.

    Returns
    -------
    ndarray, shape (3,) or (..., 3)
        ``(F1'' [N/s²], F2'' [N/s²], T [N·m])``.
    """
    _, forces = _flat_map(params, flat)
    f1, f2, torque = forces[0].derivatives(), forces[1].derivatives(), forces[2].derivatives()
    return np.stack([f1[2], f2[2], torque[0]], axis=-1)


def feedforward(params: RobotParams, flat: ArrayLike) -> FloatArray:
    """(4.1, corrected) ``(theta, F1, F2, T)`` from the flat derivatives 0..4.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    flat : array_like, shape (5, 3) or (..., 5, 3)
        Derivatives 0..4 of ``(xB, yB, theta2)``.

    Returns
    -------
    ndarray, shape (4,) or (..., 4)
        ``(theta [rad], F1 [N], F2 [N], T [N·m])``.
    """
    theta, forces = _flat_map(params, flat)
    return np.stack([theta.c[0], forces[0].c[0], forces[1].c[0], forces[2].c[0]], axis=-1)
