"""Sampled-data control settings and the pure-Python sampled-data loop of the reference.

The semantics (``docs/sampled_data.md``): the law reads the measured state at ``t_k = k / f``
and its command is held (zero-order hold); the plant is still integrated by RK4 at ``dt`` and
the command only switches on the grid, so the hold is integrated exactly. A delay of ``d``
periods makes the command computed at ``t_k`` act on ``[t_{k+d}, t_{k+d+1})`` (zero before the
first arrives). The actuator clips the command in force and, with a time constant, lags it as
extra plant states. The flatness controller's dynamic extension is its own state, advanced
exactly over each period with ``(F1'', F2'')`` held.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from ._checks import check_real
from ._validate import check_int
from .control import FlatnessController, PassivityController
from .disturbance import Disturbance
from .hardware import Actuator, Sensor
from .law import PythonController
from .noise import normals
from .params import RobotParams
from .result import SimResult

__all__ = ["SampledConfig", "run_reference", "sampled_config"]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController | PythonController


@dataclasses.dataclass(frozen=True)
class SampledConfig:
    """Validated sampled-data settings (see :func:`sampled_config`)."""

    control_rate: float
    steps_per_period: int
    delay: int
    sensor: Sensor
    actuator: Actuator
    seed: int


def sampled_config(
    dt: float,
    control_rate: Any,
    control_delay: Any = 0,
    sensor: Any = None,
    actuator: Any = None,
    seed: Any = 0,
) -> SampledConfig | None:
    """Check the sampled-data keywords; None when ``control_rate`` is None (continuous mode).

    Raises ValueError or TypeError naming the keyword: a rate <= 0 or one whose period is not a
    whole number of steps ``dt``, a negative delay, sensor noise or a delay without a rate, a
    seed outside ``0 .. 2**64 - 1``.
    """
    if sensor is not None and not isinstance(sensor, Sensor):
        raise TypeError(f"sensor must be a ppr_rs.Sensor or None, got {type(sensor).__name__}")
    if actuator is not None and not isinstance(actuator, Actuator):
        raise TypeError(
            f"actuator must be a ppr_rs.Actuator or None, got {type(actuator).__name__}"
        )
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    seed_i = int(seed)
    if not 0 <= seed_i < 2**64:
        raise ValueError(f"seed must be in 0 .. 2**64 - 1, got {seed_i}")
    delay = check_int("control_delay", control_delay, 0)
    if control_rate is None:
        if sensor is not None and not sensor.exact:
            raise ValueError("sensor noise, quantisation or differencing needs a control_rate")
        if actuator is not None and not actuator.ideal:
            raise ValueError("actuator limits or lag need a control_rate (a sampled-data loop)")
        if delay:
            raise ValueError("control_delay needs a control_rate")
        return None
    rate = check_real("control_rate", control_rate)
    if not math.isfinite(rate) or rate <= 0:
        raise ValueError(f"control_rate must be finite and > 0 [Hz], got {rate!r}")
    ratio = 1.0 / (rate * dt)
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"control_rate = {rate:g} Hz: the period 1/control_rate = {1.0 / rate:g} s must be "
            f"a whole number of steps dt = {dt:g} s (got {ratio:.6g})"
        )
    return SampledConfig(
        control_rate=rate,
        steps_per_period=int(n),
        delay=delay,
        sensor=Sensor() if sensor is None else sensor,
        actuator=Actuator() if actuator is None else actuator,
        seed=seed_i,
    )


class _Sample(NamedTuple):
    """What one sampling instant produced: the command and what it was computed from."""

    u_cmd: FloatArray
    q_meas: FloatArray
    qdot_meas: FloatArray
    extension: FloatArray | None


def _quantize(v: FloatArray, resolution: FloatArray) -> FloatArray:
    out: FloatArray = v.copy()
    nz = resolution > 0
    out[nz] = resolution[nz] * np.round(v[nz] / resolution[nz])
    return out


def _command(
    controller: Controller,
    t: float,
    x_meas: FloatArray,
    ext: FloatArray | None,
    period: float,
) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
    """The command at sampling instant ``t`` from the measurement: ``(u, the extension it was
    computed with, the extension advanced over one period)``. Overflow gives NaN (the run then
    diverges there); a Python law's own exceptions propagate."""
    from . import reference as ref

    try:
        with np.errstate(all="ignore"):
            if isinstance(controller, FlatnessController):
                assert ext is not None
                u, ext_dot, _ = ref.flatness_control(controller, t, x_meas, ext)
                f1dd, f2dd = ext_dot[1], ext_dot[3]
                # Exact advance of the double integrators over one period, (F1'', F2'') held.
                nxt = np.array(
                    [
                        ext[0] + ext[1] * period + 0.5 * f1dd * period * period,
                        ext[1] + f1dd * period,
                        ext[2] + ext[3] * period + 0.5 * f2dd * period * period,
                        ext[3] + f2dd * period,
                    ]
                )
                return u, ext.copy(), nxt
            if isinstance(controller, PythonController):
                return ref.python_control(controller, t, x_meas)[0], None, None
            return ref.pbc_control(controller, t, x_meas)[0], None, None
    except (ArithmeticError, np.linalg.LinAlgError):
        nan4 = None if ext is None else np.full(4, np.nan)
        return np.full(3, np.nan), nan4, nan4


def _q_ref(controller: Controller, t: float) -> FloatArray:
    """The controller's desired q at ``t`` (zeros for a law without a plan)."""
    from . import reference as ref

    if controller.traj is None:
        return np.zeros(4)
    return ref.desired_q(controller.params, controller.traj.eval(t, order=4))[0]


def _rhs_held(
    rhs: Callable[[float, FloatArray, FloatArray], FloatArray],
    cmd: FloatArray,
    t: float,
    z: FloatArray,
) -> FloatArray:
    return rhs(t, z, cmd)


def run_reference(
    controller: Controller,
    plant: RobotParams,
    x0: FloatArray,
    n_steps: int,
    dt: float,
    record_every: int,
    state_bound: float,
    disturbance: Disturbance | None,
    sc: SampledConfig,
    sample: int = 0,
    meta: dict[str, Any] | None = None,
) -> SimResult:
    """The sampled-data closed loop in plain Python/NumPy (the reference for the core).

    ``sample`` selects the noise stream (the Monte-Carlo sample index; 0 for one run); ``meta``
    goes into the result.
    """
    from . import reference as ref  # the continuous reference's model and laws

    sensor, act = sc.sensor, sc.actuator
    n_per, f = sc.steps_per_period, sc.control_rate
    noise_q = np.array(sensor.noise_q, dtype=np.float64)
    noise_qdot = np.array(sensor.noise_qdot, dtype=np.float64)
    res_q = np.array(sensor.resolution_q, dtype=np.float64)
    limit = np.array(act.limit, dtype=np.float64)
    tau = float(act.time_constant)
    lag = tau > 0
    flat = isinstance(controller, FlatnessController)
    period = n_per * dt

    # Plant state [q, qdot] and, with a lag, the applied inputs u_a (3).
    z = np.concatenate([x0, np.zeros(3)]) if lag else x0.copy()
    ext = (
        np.array(controller.extension0, dtype=np.float64)
        if isinstance(controller, FlatnessController)
        else None
    )
    queue: deque[_Sample] = deque()
    # Before the first command arrives the command is zero (the measurement shown is x0's).
    in_force = _Sample(np.zeros(3), x0[:4].copy(), x0[4:8].copy(), ext)
    q_prev: FloatArray | None = None

    n_rec = n_steps // record_every + 1
    rec = {
        k: np.empty((n_rec, w))
        for k, w in (("q", 4), ("qdot", 4), ("u", 3), ("u_cmd", 3), ("qm", 4), ("qdm", 4))
    }
    rec["q_ref"] = np.empty((n_rec, 4))
    ext_rec = np.empty((n_rec, 4)) if flat else None

    def applied(zz: FloatArray, cmd: FloatArray) -> FloatArray:
        return zz[8:11] if lag else np.clip(cmd, -limit, limit)

    def rhs(tt: float, zz: FloatArray, cmd: FloatArray) -> FloatArray:
        u = applied(zz, cmd)
        if disturbance is not None:
            u = u + disturbance(tt)
        dx = ref.plant_rhs(plant, zz[:8], u)
        if lag:
            return np.concatenate([dx, (np.clip(cmd, -limit, limit) - zz[8:11]) / tau])
        return dx

    status, t_div = "ok", None
    message = f"completed {n_steps} RK4 steps to t = {n_steps * dt:g} s"
    kept = 0
    for k in range(n_steps + 1):
        if k % n_per == 0:
            j = k // n_per
            t_j = k * dt
            qm = z[:4].copy()
            qdm = z[4:8].copy()
            # A measurement that overflows is kept (as the core keeps it) and ends the records
            # where it comes into force (below), not with a warning.
            with np.errstate(all="ignore"):
                if sensor.noisy:
                    w = normals(sc.seed, sample, j)
                    qm = qm + noise_q * w[:4]
                    qdm = qdm + noise_qdot * w[4:]
                qm = _quantize(qm, res_q)
                if sensor.velocity == "difference":
                    qdm = np.zeros(4) if q_prev is None else (qm - q_prev) * f
            q_prev = qm
            x_meas = np.concatenate([qm, qdm])
            u_k, ext_k, ext = _command(controller, t_j, x_meas, ext, period)
            queue.append(_Sample(u_k, qm, qdm, ext_k))
            if len(queue) > sc.delay:
                in_force = queue.popleft()
        cmd = in_force.u_cmd
        # Every grid point is checked (as the core does), recorded or not.
        t_k = k * dt
        with np.errstate(all="ignore"):
            q_ref_k = _q_ref(controller, t_k)
        u_k_applied = applied(z, cmd)
        if not (ref.point_ok(z[:4], u_k_applied, q_ref_k) and np.all(np.isfinite(cmd))):
            status, t_div = "diverged", t_k
            message = f"the input or the reference became non-finite at t = {t_k:g} s"
            break
        if k % record_every == 0 and kept < n_rec:
            rec["q"][kept], rec["qdot"][kept] = z[:4], z[4:8]
            rec["u"][kept] = u_k_applied
            rec["u_cmd"][kept] = cmd
            rec["qm"][kept], rec["qdm"][kept] = in_force.q_meas, in_force.qdot_meas
            rec["q_ref"][kept] = q_ref_k
            if ext_rec is not None and in_force.extension is not None:
                ext_rec[kept] = in_force.extension
            kept += 1
        if k == n_steps:
            break
        z_new = ref._step(functools.partial(_rhs_held, rhs, cmd), k, z, dt)
        finite = bool(np.all(np.isfinite(z_new)))
        if not finite or not np.all(np.abs(z_new) <= state_bound):
            status, t_div = "diverged", (k + 1) * dt
            what = "became non-finite" if not finite else f"left the bound {state_bound:g}"
            message = f"the closed-loop state {what} at t = {t_div:g} s (step {k + 1})"
            break
        z = z_new
    # The loop keeps only points whose state, applied input, reference and command are finite;
    # a non-finite measurement or extension state in force ends the records too (the core's
    # rule, `ppr_rs.sim.finish`): the run diverged at the first record holding one.
    from .sim import _first_non_finite

    held = [rec["qm"][:kept], rec["qdm"][:kept]]
    if ext_rec is not None:
        held.append(ext_rec[:kept])
    cut = _first_non_finite(held)
    if cut is not None:
        t_cut = cut * dt * record_every
        kept = cut
        status, t_div = "diverged", t_cut if t_div is None else min(t_div, t_cut)
        message = f"a measurement or the extension's state became non-finite at t = {t_cut:g} s"
    t_grid: FloatArray = np.arange(kept, dtype=np.float64) * dt * record_every
    return SimResult(
        t=t_grid,
        q=rec["q"][:kept],
        qdot=rec["qdot"][:kept],
        u=rec["u"][:kept],
        q_ref=rec["q_ref"][:kept],
        status=status,
        t_diverged=t_div,
        extension=None if ext_rec is None else ext_rec[:kept],
        message=message,
        dt=dt,
        record_every=record_every,
        meta={} if meta is None else meta,
        u_cmd=rec["u_cmd"][:kept],
        q_meas=rec["qm"][:kept],
        qdot_meas=rec["qdm"][:kept],
    )
