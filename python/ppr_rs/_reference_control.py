"""The pure-Python reference's control laws (3.2) and Proposition 4.1, the closed loop and
its RK4 step; see :mod:`ppr_rs.reference`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ._reference_jets import ArrayLike, Controller, FloatArray
from ._reference_model import (
    _check_q,
    coriolis,
    desired_q,
    extension_inverse,
    flat_from_state,
    mass_matrix,
    plant_rhs,
    stiffness_matrix,
)
from .control import FlatnessController, PassivityController
from .disturbance import Disturbance
from .law import PythonController
from .params import RobotParams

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
