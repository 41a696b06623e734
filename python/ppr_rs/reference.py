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

import sys
from collections.abc import Callable

import numpy as np

from ._checks import check_bool, check_instance
from ._reference_control import (
    _evaluate,
    closed_loop_rhs,
    flatness_control,
    pbc_control,
    pbc_law,
    python_control,
    rk4,
    rk4_step,
)
from ._reference_jets import ArrayLike, Controller, FloatArray
from ._reference_model import (
    coriolis,
    desired_q,
    energy,
    extension_inverse,
    feedforward,
    flat_from_state,
    forward_dynamics,
    mass_matrix,
    mass_matrix_partials,
    plant_rhs,
    stiffness_matrix,
    theta_d,
)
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
    "python_control",
    "rk4",
    "rk4_step",
    "simulate",
    "stiffness_matrix",
    "theta_d",
]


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
