"""Interoperability with python-control, and open-loop simulation of the plant.

* :func:`to_iosys` gives the plant (2.2) as a ``control.NonlinearIOSystem`` (needs the
  ``interop`` extra), with the dynamics evaluated by the Rust core, so that python-control's
  tools (``input_output_response``, ``find_operating_point``, ``linearize``, interconnections)
  apply to it.
* :func:`simulate_open_loop` integrates the plant under given inputs with the same fixed-step
  classical RK4 as ``ppr_rs.simulate`` and returns a :class:`ppr_rs.SimResult`.
* :func:`feedforward_input` turns a plan into the open-loop inputs of the flatness map (4.1);
  from :func:`ppr_rs.flatness.matched_state` they drive the model along the plan.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from . import _core
from ._validate import PAPER_X0, STATE_BOUND, sim_config
from .flatness import matched_state
from .params import RobotParams
from .plan import Trajectory
from .result import SimResult
from .scenario import STATE_NAMES

if TYPE_CHECKING:
    import control

__all__ = [
    "INPUT_NAMES",
    "STATE_NAMES",
    "feedforward_input",
    "matched_state",
    "simulate_open_loop",
    "to_iosys",
]

FloatArray = npt.NDArray[np.float64]
#: Input names of the I/O system, in order: forces [N] and torque [N·m].
INPUT_NAMES: tuple[str, ...] = ("F1", "F2", "T")

InputSpec = Callable[[FloatArray], Any] | tuple[npt.ArrayLike, npt.ArrayLike] | npt.ArrayLike


def _check_params(params: Any) -> RobotParams:
    if not isinstance(params, RobotParams):
        raise TypeError(f"params must be a RobotParams, got {type(params).__name__}")
    return params


def to_iosys(params: RobotParams | None = None, *, name: str = "ppr") -> control.NonlinearIOSystem:
    """The plant (2.2) as a python-control nonlinear I/O system.

    Parameters
    ----------
    params : RobotParams, optional
        Physical parameters (default ``RobotParams()``). They become the system's default
        ``params`` dict ``{"M", "m", "l", "I", "K"}``, so
        ``control.input_output_response(sys, ..., params={"M": 6.0})`` simulates a variant.
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Continuous time; inputs ``F1, F2, T``; states and outputs
        ``xB, yB, theta, theta2, xB_dot, yB_dot, theta_dot, theta2_dot`` (m, rad, m/s, rad/s).
        The right-hand side is ``(qdot, forward_dynamics(params, q, qdot, u))``.
    """
    try:
        import control
    except ImportError as exc:  # pragma: no cover - exercised only without python-control
        raise ImportError(
            "ppr_rs.interop.to_iosys needs python-control: pip install 'ppr_rs[interop]'"
        ) from exc
    base = _check_params(RobotParams() if params is None else params)
    cache: dict[tuple[float, ...], FloatArray] = {}

    def _param_array(p: dict[str, Any]) -> FloatArray:
        key = tuple(float(p[k]) for k in ("M", "m", "l", "I", "K"))
        arr = cache.get(key)
        if arr is None:
            arr = RobotParams(*key).as_array()  # validated once per parameter set
            cache[key] = arr
        return arr

    def updfcn(t: float, x: FloatArray, u: FloatArray, p: dict[str, Any]) -> FloatArray:
        xv = np.ascontiguousarray(x, dtype=np.float64)
        uv = np.ascontiguousarray(u, dtype=np.float64).reshape(3)
        qdd = np.asarray(_core.forward_dynamics(_param_array(p), xv[:4].copy(), xv[4:].copy(), uv))
        return np.concatenate([xv[4:], qdd])

    def outfcn(t: float, x: FloatArray, u: FloatArray, p: dict[str, Any]) -> FloatArray:
        return np.asarray(x, dtype=np.float64)

    return control.nlsys(
        updfcn,
        outfcn,
        inputs=list(INPUT_NAMES),
        outputs=list(STATE_NAMES),
        states=list(STATE_NAMES),
        params=dataclasses.asdict(base),
        name=name,
    )


def feedforward_input(
    traj: Trajectory, params: RobotParams
) -> Callable[[npt.ArrayLike], FloatArray]:
    """The open-loop inputs of the plan from the flatness map (4.1), as a vectorised function.

    Parameters
    ----------
    traj : Trajectory
        The plan.
    params : RobotParams
        The model inverted.

    Returns
    -------
    callable
        ``u(t)`` for times ``t`` (n,) [s] returns ``(F1, F2, T)``, shape (n, 3) [N, N, N·m]
        (shape (3,) for a scalar ``t``).
    """
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj must be a Trajectory, got {type(traj).__name__}")
    p = _check_params(params)

    def u(t: npt.ArrayLike) -> FloatArray:
        tv = np.asarray(t, dtype=np.float64)
        ff = traj.feedforward(p, tv.reshape(-1))
        out = np.stack([ff.F1, ff.F2, ff.T], axis=1)
        return out[0] if tv.ndim == 0 else out

    return u


def _input_table(u: InputSpec, times: FloatArray) -> FloatArray:
    """Inputs at ``times`` (m,), shape (m, 3), from any accepted input form."""
    if callable(u):
        vals = np.asarray(u(times), dtype=np.float64)
        if vals.shape != (times.size, 3):
            raise ValueError(
                "the input function must map times (n,) to an array "
                f"(n, 3) of (F1, F2, T); got shape {vals.shape}"
            )
        return vals
    if isinstance(u, tuple) and len(u) == 2:
        tg = np.asarray(u[0], dtype=np.float64)
        ug = np.asarray(u[1], dtype=np.float64)
        if tg.ndim != 1 or tg.size < 2 or not np.all(np.diff(tg) > 0):
            raise ValueError(
                "input times must be a strictly increasing 1-D array of at least 2 values"
            )
        if ug.shape == (3, tg.size) and tg.size != 3:
            ug = ug.T  # python-control layout (inputs, times)
        if ug.shape != (tg.size, 3):
            raise ValueError(f"input values must have shape ({tg.size}, 3), got {ug.shape}")
        table: FloatArray = np.stack([np.interp(times, tg, ug[:, j]) for j in range(3)], axis=1)
        return table
    arr = np.asarray(u, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"a constant input must be 3 values (F1, F2, T), got shape {arr.shape}")
    const: FloatArray = np.broadcast_to(arr, (times.size, 3)).copy()
    return const


def simulate_open_loop(
    params: RobotParams,
    u: InputSpec,
    x0: npt.ArrayLike = PAPER_X0,
    t_final: float = 40.0,
    dt: float = 1e-3,
    *,
    traj: Trajectory | None = None,
    record_every: int = 1,
    state_bound: float = STATE_BOUND,
) -> SimResult:
    """Integrate the plant under prescribed inputs (no feedback) with fixed-step classical RK4.

    Parameters
    ----------
    params : RobotParams
        Plant parameters.
    u : callable, (t, u) arrays, or 3 values
        The inputs ``(F1 [N], F2 [N], T [N·m])``: a vectorised function of time
        (``(n,) -> (n, 3)``, e.g. :func:`feedforward_input`), a pair ``(t (m,), u (m, 3))``
        interpolated linearly (held constant outside ``t``; ``u`` may also be ``(3, m)`` as
        python-control takes it), or a constant.
    x0 : array_like, shape (8,)
        Initial state ``[q, qdot]`` (m, rad, m/s, rad/s).
    t_final, dt : float
        Horizon and step [s]; ``ceil(t_final / dt)`` steps as in ``ppr_rs.simulate``.
    traj : Trajectory, optional
        A plan to record as ``q_ref`` (``theta*`` from (4.2) with ``params``); NaN otherwise.
    record_every : int
        Keep every ``record_every``-th step.
    state_bound : float
        The run stops as diverged when a state entry becomes non-finite or exceeds this.

    Returns
    -------
    SimResult
        ``u`` holds the inputs at the recorded times; ``meta["open_loop"]`` is True.
    """
    p = _check_params(params)
    cfg = sim_config(p, x0, t_final, dt, None, record_every, state_bound)
    h = cfg.dt
    n = cfg.n_steps
    u_half = _input_table(u, np.arange(2 * n + 1, dtype=np.float64) * (0.5 * h))
    pa = p.as_array()
    fd = _core.forward_dynamics

    def rhs(x: FloatArray, uk: FloatArray) -> FloatArray:
        return np.concatenate([x[4:], np.asarray(fd(pa, x[:4].copy(), x[4:].copy(), uk))])

    rec = cfg.record_every
    xs = np.empty((cfg.n_records, 8))
    xs[0] = cfg.x0
    x = cfg.x0.copy()
    status, t_div, kept = "ok", None, cfg.n_records
    for i in range(n):
        u0, um, u1 = u_half[2 * i], u_half[2 * i + 1], u_half[2 * i + 2]
        k1 = rhs(x, u0)
        k2 = rhs(x + 0.5 * h * k1, um)
        k3 = rhs(x + 0.5 * h * k2, um)
        k4 = rhs(x + h * k3, u1)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not (np.all(np.isfinite(x)) and float(np.max(np.abs(x))) <= cfg.state_bound):
            status, t_div = "diverged", (i + 1) * h
            kept = i // rec + 1
            break
        if (i + 1) % rec == 0:
            xs[(i + 1) // rec] = x
    xs = xs[:kept]
    t = np.arange(kept, dtype=np.float64) * (h * rec)
    u_rec = u_half[0 : 2 * n + 1 : 2 * rec][:kept].copy()
    if traj is not None:
        ff = traj.feedforward(p, t)
        pos = traj(t)
        q_ref = np.stack([pos[:, 0], pos[:, 1], ff.theta, pos[:, 2]], axis=1)
    else:
        q_ref = np.full((kept, 4), math.nan)
    msg = (
        "reached t_final"
        if status == "ok"
        else f"diverged at t = {t_div:.6g} s: the state became non-finite or left the bound"
    )
    return SimResult(
        t=t,
        q=xs[:, :4].copy(),
        qdot=xs[:, 4:].copy(),
        u=u_rec,
        q_ref=q_ref,
        status=status,
        t_diverged=t_div,
        message=msg,
        dt=h,
        record_every=rec,
        meta={"plant": p, "t_final": cfg.t_final, "open_loop": True},
    )
