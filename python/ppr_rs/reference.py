"""Pure Python/NumPy reference implementation of the model, the control laws and the simulator.

This module is written for clarity, not speed, and shares no code with the Rust core
(``ppr_rs._core``): it is the second implementation the core is tested against. Where the core
exploits structure (closed-form 3x3 block solves, hand-differentiated flatness maps), this module
takes the textbook route:

* the mass matrix is assembled from the Jacobians of the two point masses,
  ``D = M J_Bᵀ J_B + m J_tipᵀ J_tip + I e_θ e_θᵀ``; the Coriolis matrix comes from the
  Christoffel symbols of ``D``; accelerations come from ``np.linalg.solve`` on the full 4x4
  system ``D q̈ = Q - C q̇ - 𝒦 q``;
* the flatness maps ((4.1)-(4.3)) are evaluated by propagating truncated Taylor series
  ("jets") of the flat outputs through the equations of motion written by the principle of
  virtual work, so every time derivative is computed by Taylor arithmetic, not by hand.

Conventions: ``q = (xB, yB, theta, theta2)`` [m, m, rad, rad], ``x = [q, qdot]`` (8,),
``u = (F1, F2, T)`` [N, N, N·m], generalized forces ``Q = (F1, F2, T, 0)``. Flat outputs
``y = (xB, yB, theta2)``; a ``flat`` array has shape ``(k, 3)``, row ``j`` the ``j``-th time
derivative of ``y``. The dynamic extension state is ``ext = (F1, F1dot, F2, F2dot)``.
See ``docs/errata.md`` for where these equations differ from the paper's printed ones.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from ._checks import check_bool, check_instance, real_array
from ._sampled import run_reference, sampled_config
from ._validate import PAPER_X0, STATE_BOUND, sim_config
from .control import FlatnessController, PassivityController
from .disturbance import Disturbance
from .hardware import Actuator, Sensor
from .law import PythonController
from .params import RobotParams
from .result import SimResult, SimulationDiverged

__all__ = [
    "closed_loop_rhs",
    "coriolis",
    "desired_q",
    "energy",
    "extension_inverse",
    "feedforward",
    "flat_from_state",
    "flatness_control",
    "forward_dynamics",
    "mass_matrix",
    "mass_matrix_partials",
    "pbc_control",
    "pbc_law",
    "plant_rhs",
    "rk4",
    "rk4_step",
    "simulate",
    "stiffness_matrix",
    "theta_d",
]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike
Controller = PassivityController | FlatnessController | PythonController

#: Index of theta2 in q (the only coordinate D depends on).
_THETA2 = 3


# ======================================================================= truncated Taylor series


class _Jet:
    """A truncated Taylor series ``sum_k c[k] τ^k`` of a function of time around a time ``t``.

    ``c[k] = f^(k)(t) / k!`` (normalised coefficients); ``c`` has shape ``(n, *batch)`` so a jet
    carries derivatives ``0..n-1`` of a batch of functions. Products truncate to the shorter
    operand, so a result only holds the derivatives that are actually determined.
    """

    __slots__ = ("c",)

    def __init__(self, c: FloatArray) -> None:
        self.c = c

    # -------------------------------------------------------------- construction and read-out
    @staticmethod
    def _factorials(n: int, ndim: int) -> FloatArray:
        f = np.array([math.factorial(k) for k in range(n)], dtype=np.float64)
        return f.reshape((n,) + (1,) * (ndim - 1))

    @classmethod
    def from_derivatives(cls, d: FloatArray) -> _Jet:
        """Jet from derivatives ``d[k] = f^(k)(t)``, shape ``(n, *batch)``."""
        d = np.asarray(d, dtype=np.float64)
        return cls(d / cls._factorials(d.shape[0], d.ndim))

    def derivatives(self) -> FloatArray:
        """The derivatives ``f^(k)(t)``, shape ``(n, *batch)``."""
        return self.c * self._factorials(self.c.shape[0], self.c.ndim)

    def __len__(self) -> int:
        return int(self.c.shape[0])

    def deriv(self, times: int = 1) -> _Jet:
        """The jet of ``d^times f / dt^times`` (``times`` fewer coefficients)."""
        c = self.c
        for _ in range(times):
            n = c.shape[0]
            k = np.arange(1, n, dtype=np.float64).reshape((n - 1,) + (1,) * (c.ndim - 1))
            c = c[1:] * k
        return _Jet(c)

    # -------------------------------------------------------------- arithmetic
    def _pair(self, other: _Jet) -> tuple[FloatArray, FloatArray]:
        n = min(len(self), len(other))
        return self.c[:n], other.c[:n]

    def __add__(self, other: _Jet | float) -> _Jet:
        if isinstance(other, _Jet):
            a, b = self._pair(other)
            return _Jet(a + b)
        c = self.c.copy()
        c[0] = c[0] + other
        return _Jet(c)

    __radd__ = __add__

    def __neg__(self) -> _Jet:
        return _Jet(-self.c)

    def __sub__(self, other: _Jet | float) -> _Jet:
        return self + (-other)

    def __rsub__(self, other: float) -> _Jet:
        return (-self) + other

    def __mul__(self, other: _Jet | float) -> _Jet:
        if isinstance(other, _Jet):
            a, b = self._pair(other)
            # Cauchy product, truncated: (ab)_k = sum_j a_j b_{k-j}.
            out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
            for k in range(a.shape[0]):
                for j in range(k + 1):
                    out[k] = out[k] + a[j] * b[k - j]
            return _Jet(out)
        return _Jet(self.c * other)

    __rmul__ = __mul__

    def __truediv__(self, other: float) -> _Jet:
        return _Jet(self.c / other)

    def sin_cos(self) -> tuple[_Jet, _Jet]:
        """Jets of ``sin f`` and ``cos f``.

        From ``(sin f)' = cos f · f'`` and ``(cos f)' = -sin f · f'``, coefficient by
        coefficient: ``k s_k = sum_{j=1..k} j f_j c_{k-j}``, ``k c_k = -sum_j j f_j s_{k-j}``.
        """
        f = self.c
        s = np.zeros_like(f)
        c = np.zeros_like(f)
        s[0] = np.sin(f[0])
        c[0] = np.cos(f[0])
        for k in range(1, f.shape[0]):
            acc_s = np.zeros_like(f[0])
            acc_c = np.zeros_like(f[0])
            for j in range(1, k + 1):
                acc_s = acc_s + j * f[j] * c[k - j]
                acc_c = acc_c - j * f[j] * s[k - j]
            s[k] = acc_s / k
            c[k] = acc_c / k
        return _Jet(s), _Jet(c)


def _generalized_forces(params: RobotParams, q: Sequence[_Jet]) -> list[_Jet]:
    """Generalized forces needed to move along ``q(t)``, by the principle of virtual work.

    ``Q_i = M (∂p_B/∂q_i)·p̈_B + m (∂p_tip/∂q_i)·p̈_tip + I θ̈ δ_{iθ} + ∂V/∂q_i`` with the base at
    ``p_B = (xB, yB)``, the tip at ``p_tip = p_B + l (cos θ2, sin θ2)`` and
    ``V = K (θ - θ2)² / 2``. This is the Euler-Lagrange left-hand side ``D q̈ + C q̇ + 𝒦 q``
    written without matrices.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    q : sequence of 4 jets
        ``xB, yB, theta, theta2`` as functions of time.

    Returns
    -------
    list of 4 jets
        ``Q = (Q_xB, Q_yB, Q_theta, Q_theta2)`` [N, N, N·m, N·m]; each holds two derivatives
        fewer than the shortest input jet.
    """
    M, m, l, inertia, k = params.M, params.m, params.l, params.I, params.K  # noqa: E741
    x_b, y_b, th, th2 = q
    s, c = th2.sin_cos()
    tip_x = x_b + l * c
    tip_y = y_b + l * s
    a_bx, a_by = x_b.deriv(2), y_b.deriv(2)
    a_tx, a_ty = tip_x.deriv(2), tip_y.deriv(2)
    spring = k * (th - th2)  # ∂V/∂θ = K (θ - θ2) = -∂V/∂θ2
    # ∂p_tip/∂xB = (1, 0), ∂p_tip/∂yB = (0, 1), ∂p_tip/∂θ2 = l (-sin θ2, cos θ2).
    q_x = M * a_bx + m * a_tx
    q_y = M * a_by + m * a_ty
    q_th = inertia * th.deriv(2) + spring
    q_th2 = m * l * (c * a_ty - s * a_tx) - spring
    return [q_x, q_y, q_th, q_th2]


def _flat_jets(flat: ArrayLike) -> tuple[list[_Jet], tuple[int, ...]]:
    """Jets of (xB, yB, theta2) from a ``(..., 5, 3)`` array of flat derivatives 0..4."""
    f = np.asarray(flat, dtype=np.float64)
    if f.ndim < 2 or f.shape[-1] != 3 or f.shape[-2] < 5:
        raise ValueError(
            f"flat must have shape (..., k, 3) with k >= 5 derivatives (0..4), got {f.shape}"
        )
    f = np.moveaxis(f[..., :5, :], (-2, -1), (0, 1))  # (5, 3, *batch)
    return [_Jet.from_derivatives(f[:, i]) for i in range(3)], f.shape[2:]


def _flat_map(params: RobotParams, flat: ArrayLike) -> tuple[_Jet, list[_Jet]]:
    """Body angle and generalized forces along the flat outputs' Taylor expansion.

    The theta2 row of the equations of motion holds no θ̈ and is linear in θ:
    ``m l (cos θ2 ÿ_tip - sin θ2 ẍ_tip) - K (θ - θ2) = 0``, so
    ``θ = θ2 + m l (cos θ2 ÿ_tip - sin θ2 ẍ_tip) / K`` — (4.2). With θ known, the three other
    rows give ``F1, F2, T``.

    Returns
    -------
    theta : jet
        Body angle, derivatives 0..2.
    forces : list of 4 jets
        ``(F1, F2, T, Q_theta2)``: ``F1, F2`` with derivatives 0..2, ``T`` and the residual
        ``Q_theta2`` (zero up to rounding) with derivative 0 only.
    """
    (x_b, y_b, th2), _ = _flat_jets(flat)
    m, l, k = params.m, params.l, params.K  # noqa: E741
    s, c = th2.sin_cos()
    tip_x = x_b + l * c
    tip_y = y_b + l * s
    theta = th2 + (m * l / k) * (c * tip_y.deriv(2) - s * tip_x.deriv(2))  # (4.2)
    return theta, _generalized_forces(params, [x_b, y_b, theta, th2])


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
    return params.K * np.outer(g, g)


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


# ============================================================================ control laws


def pbc_law(
    params: RobotParams,
    lam: ArrayLike,
    kv: ArrayLike,
    q: ArrayLike,
    qdot: ArrayLike,
    qd: ArrayLike,
    qd_dot: ArrayLike,
    qd_ddot: ArrayLike,
) -> FloatArray:
    """(3.2) The full PBC generalized force ``Q = D ξ̇ + C ξ + 𝒦 q - Kv s``.

    ``ξ = q̇_d - Λ (q - q_d)``, ``ξ̇ = q̈_d - Λ (q̇ - q̇_d)``, ``s = q̇ - ξ``,
    ``Λ = diag(lam)``, ``Kv = diag(kv0, kv1, kv2, 0)``.

    Parameters
    ----------
    params : RobotParams
        The controller's model.
    lam : array_like, shape (4,)
        Diagonal of Λ [1/s].
    kv : array_like, shape (3,)
        Damping on ``(xB, yB, theta)``.
    q, qdot : array_like, shape (4,)
        Measured state.
    qd, qd_dot, qd_ddot : array_like, shape (4,)
        Desired coordinates and their first two derivatives.

    Returns
    -------
    ndarray, shape (4,)
        ``Q``; only ``Q[:3]`` can be applied (theta2 is unactuated).
    """
    qa, qv = _check_q("q", q, 4), _check_q("qdot", qdot, 4)
    r0, r1, r2 = (
        _check_q("qd", qd, 4),
        _check_q("qd_dot", qd_dot, 4),
        _check_q("qd_ddot", qd_ddot, 4),
    )
    lam_m = np.diag(_check_q("lam", lam, 4))
    kv_m = np.diag(np.append(_check_q("kv", kv, 3), 0.0))
    xi = r1 - lam_m @ (qa - r0)
    xi_dot = r2 - lam_m @ (qv - r1)
    s = qv - xi
    return np.asarray(
        mass_matrix(params, qa) @ xi_dot
        + coriolis(params, qa, qv) @ xi
        + stiffness_matrix(params) @ qa
        - kv_m @ s,
        dtype=np.float64,
    )


def pbc_control(
    controller: PassivityController, t: float, x: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """The passivity-based controller (3.2) at time ``t`` and state ``x``.

    Parameters
    ----------
    controller : PassivityController
        Gains, plan and the controller's model ``controller.params``.
    t : float
        Time [s].
    x : array_like, shape (8,)
        ``[q, q̇]``.

    Returns
    -------
    u : ndarray, shape (3,)
        Applied ``(F1, F2, T)`` = ``Q[:3]``.
    q_ref : ndarray, shape (4,)
        ``q_d(t)``.
    """
    xa = _check_q("x", x, 8)
    qd, qd_dot, qd_ddot = desired_q(controller.params, controller.traj.eval(t, order=4))
    big_q = pbc_law(
        controller.params, controller.lam, controller.kv, xa[:4], xa[4:], qd, qd_dot, qd_ddot
    )
    return big_q[:3].copy(), qd


def flatness_control(
    controller: FlatnessController, t: float, x: ArrayLike, ext: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The flatness-based dynamic feedback (Proposition 4.1, corrected sign of ``v``).

    With ``y`` the flat outputs and ``e^(k) = y^(k) - y*^(k)``,
    ``v = y*^(4) - b3 e''' - b2 e'' - b1 e' - b0 e`` per output, and
    ``(F1'', F2'', T) = extension_inverse(params, [y, y', y'', y''', v])``, so that
    ``y^(4) = v`` and ``e`` obeys ``p(d/dt) e = 0``.

    Parameters
    ----------
    controller : FlatnessController
        ``beta`` (3, 4), plan and model.
    t : float
        Time [s].
    x : array_like, shape (8,)
        Plant state ``[q, q̇]``.
    ext : array_like, shape (4,)
        Dynamic extension ``(F1, F1', F2, F2')``.

    Returns
    -------
    u : ndarray, shape (3,)
        Applied ``(F1, F2, T)``.
    ext_dot : ndarray, shape (4,)
        ``(F1', F1'', F2', F2'')``.
    q_ref : ndarray, shape (4,)
        ``q_d(t)`` of the plan (``theta_d`` from (4.2)).
    """
    p = controller.params
    ea = _check_q("ext", ext, 4)
    y = flat_from_state(p, x, ea)  # (4, 3)
    y_ref = controller.traj.eval(t, order=4)  # (5, 3)
    err = y - y_ref[:4]  # (4, 3): e^(k) for k = 0..3
    v = y_ref[4] - np.einsum("ik,ki->i", controller.beta, err)
    f1_dd, f2_dd, torque = extension_inverse(p, np.vstack([y, v]))
    u = np.array([ea[0], ea[2], torque])
    ext_dot = np.array([ea[1], f1_dd, ea[3], f2_dd])
    return u, ext_dot, desired_q(p, y_ref)[0]


def _evaluate(
    controller: Controller, t: float, z: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(u, controller-state derivative, q_ref)`` at closed-loop state ``z``."""
    if isinstance(controller, FlatnessController):
        return flatness_control(controller, t, z[:8], z[8:])
    if isinstance(controller, PythonController):
        u, q_ref = python_control(controller, t, z)
        return u, np.zeros(0), q_ref
    u, q_ref = pbc_control(controller, t, z)
    return u, np.zeros(0), q_ref


def python_control(
    controller: PythonController, t: float, x: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """A :class:`~ppr_rs.PythonController`'s law at ``(t, x)``: ``(u, q_ref)``.

    ``q_ref`` is the plan's desired ``q`` ((4.2) for theta), zeros without a plan. Raises
    ``TypeError``/``ValueError`` naming ``law`` when the law does not return 3 finite numbers
    (its own exceptions propagate).
    """
    xa = np.asarray(x, dtype=np.float64)
    out = controller.law(float(t), xa[:4].copy(), xa[4:8].copy())
    if out is None or isinstance(out, (str, bytes)):
        raise TypeError(f"law must return 3 real numbers (F1, F2, T), got {type(out).__name__}")
    try:
        u = np.asarray(out, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(
            f"law must return 3 real numbers (F1, F2, T), got {type(out).__name__}"
        ) from None
    if u.shape != (3,):
        raise ValueError(f"law must return 3 values (F1, F2, T), got shape {u.shape} at t = {t}")
    if not np.all(np.isfinite(u)):
        raise ValueError(f"law returned a non-finite input {u.tolist()} at t = {t}")
    if controller.traj is None:
        return u, np.zeros(4)
    return u, desired_q(controller.params, controller.traj.eval(t, order=4))[0]


def closed_loop_rhs(
    controller: Controller,
    plant: RobotParams,
    t: float,
    z: ArrayLike,
    disturbance: Disturbance | None = None,
) -> FloatArray:
    """Closed-loop state derivative.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law (evaluated with ``controller.params``).
    plant : RobotParams
        The plant's parameters (may differ from the controller's).
    t : float
        Time [s].
    z : array_like, shape (8,) or (12,)
        ``[q, q̇]`` for the PBC, ``[q, q̇, ext]`` for the flatness controller.
    disturbance : Disturbance, optional
        Added to the controller's command at the plant.

    Returns
    -------
    ndarray, same shape as ``z``
    """
    za = np.asarray(z, dtype=np.float64)
    _check_q("z", za, 12 if isinstance(controller, FlatnessController) else 8)
    u, ctrl_dot, _ = _evaluate(controller, t, za)
    if disturbance is not None:
        u = u + disturbance(t)
    return np.concatenate([plant_rhs(plant, za[:8], u), ctrl_dot])


def rk4(
    f: Callable[[float, FloatArray], FloatArray],
    t: float,
    z: ArrayLike,
    dt: float,
    t_next: float | None = None,
) -> FloatArray:
    """One classical fourth-order Runge-Kutta step of ``z' = f(t, z)`` from ``t`` to ``t + dt``.

    ``t_next`` is the time of the last stage (default ``t + dt``); the simulation loops pass
    the grid time ``(k + 1) dt``, which ``k dt + dt`` can miss by one rounding (it matters for a
    step disturbance timed on the grid).
    """
    za = np.asarray(z, dtype=np.float64)
    k1 = f(t, za)
    k2 = f(t + 0.5 * dt, za + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, za + 0.5 * dt * k2)
    k4 = f(t + dt if t_next is None else t_next, za + dt * k3)
    return np.asarray(za + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4), dtype=np.float64)


def rk4_step(
    controller: Controller,
    plant: RobotParams,
    t: float,
    z: ArrayLike,
    dt: float,
    disturbance: Disturbance | None = None,
) -> FloatArray:
    """One RK4 step of the closed loop, the control law evaluated at each of the four stages.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
    plant : RobotParams
    t : float
        Start of the step [s].
    z : array_like, shape (8,) or (12,)
        Closed-loop state at ``t`` (see :func:`closed_loop_rhs`).
    dt : float
        Step [s].

    Returns
    -------
    ndarray
        The state at ``t + dt``.
    """
    return rk4(lambda tt, zz: closed_loop_rhs(controller, plant, tt, zz, disturbance), t, z, dt)


# ============================================================================ simulation

#: What a step or an evaluation far outside the model's range may raise instead of returning
#: non-finite numbers; the simulation reports these as divergence.
_MATH_ERRORS = (ArithmeticError, np.linalg.LinAlgError)


def _step(
    f: Callable[[float, FloatArray], FloatArray], k: int, z: FloatArray, dt: float
) -> FloatArray:
    """RK4 step ``k`` (from ``k dt`` to ``(k + 1) dt``, both grid times computed as products)
    in which overflow and invalid operations give non-finite values (not warnings or
    exceptions, whatever the warning filters)."""
    try:
        with np.errstate(all="ignore"):
            return rk4(f, k * dt, z, dt, (k + 1) * dt)
    except _MATH_ERRORS:
        return np.full_like(z, np.nan)


def point_ok(q: FloatArray, u: FloatArray, q_ref: FloatArray) -> bool:
    """Whether a grid point with finite coordinates ``q`` may be kept: the inputs and the
    desired ``q_ref`` are finite, and so are the squared norms the metrics take of them
    (``|e|^2``, ``|u|^2``) and the deflection; otherwise the run has diverged there, whatever
    the state bound (the same rule as the core's)."""
    qv = [float(v) for v in q]
    uv = [float(v) for v in u]
    rv = [float(v) for v in q_ref]
    e = (qv[0] - rv[0], qv[1] - rv[1], qv[3] - rv[3])
    e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    u2 = uv[0] * uv[0] + uv[1] * uv[1] + uv[2] * uv[2]
    big = sys.float_info.max
    return e2 <= big and u2 <= big and abs(qv[3] - qv[2]) <= big and abs(rv[2]) <= big


def _record_values(
    controller: Controller, t: float, z: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``(u, q_ref)`` at a recorded instant; NaN where they cannot be evaluated."""
    try:
        with np.errstate(all="ignore"):
            u, _, q_ref = _evaluate(controller, t, z)
    except _MATH_ERRORS:
        return np.full(3, np.nan), np.full(4, np.nan)
    return u, q_ref


def simulate(
    controller: Controller,
    x0: ArrayLike = PAPER_X0,
    t_final: float = 40.0,
    dt: float = 1e-3,
    plant: RobotParams | None = None,
    record_every: int = 1,
    *,
    strict: bool = False,
    state_bound: float = STATE_BOUND,
    disturbance: Disturbance | None = None,
    control_rate: float | None = None,
    control_delay: int = 0,
    sensor: Sensor | None = None,
    actuator: Actuator | None = None,
    seed: int = 0,
) -> SimResult:
    """Closed-loop simulation with fixed-step RK4 (the reference for ``ppr_rs.simulate``).

    Step ``k`` integrates from ``k*dt`` to ``(k+1)*dt``; samples are recorded every
    ``record_every`` steps, at ``t[i] = i * dt * record_every``, with the control applied at
    that instant (the first RK4 stage).

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law; evaluated with its own ``params``.
    x0 : array_like, shape (8,), mapping or "matched"
        Initial ``[q, q̇]``; default the paper's ``(0.4, 0.4, 0.6, 0.6, 0, 0, 0, 0)``. A mapping
        from some of ``xB, yB, theta, theta2, xB_dot, yB_dot, theta_dot, theta2_dot`` keeps the
        paper's values for the others; ``"matched"`` is at rest on the controller's plan at
        ``t = 0`` (as in ``ppr_rs.simulate``).
    t_final : float
        Final time [s] (> 0).
    dt : float
        RK4 step [s] (> 0, <= ``t_final``).
    plant : RobotParams, optional
        Plant parameters; default the controller's (no mismatch).
    record_every : int
        Record one sample every this many steps (>= 1).
    strict : bool
        Raise :class:`~ppr_rs.result.SimulationDiverged` instead of returning a diverged result.
    state_bound : float
        A run diverges when a closed-loop state entry exceeds this magnitude or when a state
        entry, the recorded input or the reference is non-finite (whatever the bound). Overflow
        and invalid operations are divergence too, never an exception.
    disturbance : Disturbance, optional
        Additive input disturbance at the plant (``u`` records the controller's command).

    Returns
    -------
    SimResult
        ``status`` ``"ok"`` or ``"diverged"`` (then the records stop at the last good state and
        ``t_diverged`` is the end time of the failing step, or the recorded instant whose input
        or reference is non-finite).

    Raises
    ------
    TypeError
        ``controller`` is not a controller, or an argument has the wrong type.
    ValueError
        An argument is out of range.
    SimulationDiverged
        With ``strict=True``, when the run diverges; ``.result`` holds the partial result.
    """
    check_instance(
        "controller",
        controller,
        (PassivityController, FlatnessController, PythonController),
        "a PassivityController, FlatnessController or PythonController",
    )
    cfg = sim_config(
        controller.params, x0, t_final, dt, plant, record_every, state_bound, traj=controller.traj
    )
    if disturbance is not None:
        check_instance("disturbance", disturbance, Disturbance, "a ppr_rs.Disturbance or None")
    strict = check_bool("strict", strict)
    sc = sampled_config(cfg.dt, control_rate, control_delay, sensor, actuator, seed)
    if sc is not None:
        result = run_reference(
            controller,
            cfg.plant,
            cfg.x0,
            cfg.n_steps,
            cfg.dt,
            cfg.record_every,
            cfg.state_bound,
            disturbance,
            sc,
            meta={
                "implementation": "reference",
                "controller": controller.kind,
                "n_steps": cfg.n_steps,
            },
        )
        if strict and result.status != "ok":
            raise SimulationDiverged(result.message, result)
        return result
    with_ext = isinstance(controller, FlatnessController)
    if isinstance(controller, FlatnessController):
        z = np.concatenate([cfg.x0, controller.extension0])
    else:
        z = cfg.x0.copy()
    h, every, n_rec = cfg.dt, cfg.record_every, cfg.n_records

    q_rec = np.empty((n_rec, 4))
    qdot_rec = np.empty((n_rec, 4))
    u_rec = np.empty((n_rec, 3))
    ref_rec = np.empty((n_rec, 4))
    ext_rec = np.empty((n_rec, 4)) if with_ext else None

    def rhs(tt: float, zz: FloatArray) -> FloatArray:
        return closed_loop_rhs(controller, cfg.plant, tt, zz, disturbance)

    n_kept = 0
    status, t_div, message = (
        "ok",
        None,
        f"completed {cfg.n_steps} RK4 steps to t = {cfg.n_steps * h:g} s",
    )
    for k in range(cfg.n_steps + 1):
        # Every grid point is checked (as the core does), recorded or not.
        u, q_ref = _record_values(controller, k * h, z)
        if not point_ok(z[:4], u, q_ref):
            status, t_div = "diverged", k * h
            message = (
                f"the input or the reference became non-finite at t = {t_div:g} s "
                f"(step {k} of {cfg.n_steps}); kept {n_kept} record(s)"
            )
            break
        if k % every == 0 and n_kept < n_rec:
            q_rec[n_kept], qdot_rec[n_kept] = z[:4], z[4:8]
            u_rec[n_kept], ref_rec[n_kept] = u, q_ref
            if ext_rec is not None:
                ext_rec[n_kept] = z[8:]
            n_kept += 1
        if k == cfg.n_steps:
            break
        z_new = _step(rhs, k, z, h)
        # Finiteness first, then the bound: an infinite bound still catches inf and NaN.
        finite = bool(np.all(np.isfinite(z_new)))
        if not finite or not np.all(np.abs(z_new) <= cfg.state_bound):
            status, t_div = "diverged", (k + 1) * h
            what = (
                "became non-finite"
                if not finite
                else f"left the bound |z| <= {cfg.state_bound:g} "
                f"(max |z| = {np.max(np.abs(z_new)):.3g})"
            )
            message = (
                f"the closed-loop state {what} at t = {t_div:g} s (step {k + 1} of "
                f"{cfg.n_steps}); kept {n_kept} record(s) up to t = {(n_kept - 1) * h * every:g} s"
            )
            break
        z = z_new

    t_grid: FloatArray = np.arange(n_kept, dtype=np.float64) * h * every
    result = SimResult(
        t=t_grid,
        q=q_rec[:n_kept],
        qdot=qdot_rec[:n_kept],
        u=u_rec[:n_kept],
        q_ref=ref_rec[:n_kept],
        status=status,
        t_diverged=t_div,
        extension=None if ext_rec is None else ext_rec[:n_kept],
        message=message,
        dt=h,
        record_every=every,
        meta={"implementation": "reference", "controller": controller.kind, "n_steps": cfg.n_steps},
    )
    if strict and status != "ok":
        raise SimulationDiverged(message, result)
    return result
