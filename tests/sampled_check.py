"""An independent check of sampled-data control for the tests: the law (the reference's) at the
sampling instants, the command held, delayed, clipped and lagged, the plant integrated between
samples by scipy's solve_ivp (DOP853, 1e-12), written apart from both simulators' loops."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import integrate

import ppr_rs
from ppr_rs import reference as ref


def held_command_solution(
    ctrl: Any,
    x0: Any,
    rate: float,
    t_final: float,
    delay: int = 0,
    limit: float = math.inf,
    tau: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """States ``[q, qdot]`` at the sampling instants (n + 1, 8) and the command in force on each
    period (n, 3), the plant being the controller's own model."""
    period = 1.0 / rate
    flat = isinstance(ctrl, ppr_rs.FlatnessController)
    p = ctrl.params.as_array()
    x = np.array(x0, dtype=float)
    ua = np.zeros(3)
    ext = np.array(ctrl.extension0, dtype=float) if flat else np.zeros(4)
    commands: list[np.ndarray] = []
    forced: list[np.ndarray] = []
    states = [x.copy()]
    for j in range(round(t_final * rate)):
        t_j = j * period
        if flat:
            u, ext_dot, _ = ref.flatness_control(ctrl, t_j, x, ext)
            dd = (ext_dot[1], ext_dot[3])
        else:
            u, _ = ref.pbc_control(ctrl, t_j, x)
            dd = (0.0, 0.0)
        commands.append(u)
        cmd = commands[j - delay] if j >= delay else np.zeros(3)
        forced.append(cmd)
        target = np.clip(cmd, -limit, limit)

        def rhs(t: float, z: np.ndarray, target: np.ndarray = target, dd: Any = dd) -> np.ndarray:
            u_plant = z[8:11] if tau > 0 else target
            qdd = ppr_rs._core.forward_dynamics(p, z[:4], z[4:8], np.ascontiguousarray(u_plant))
            lag = (target - z[8:11]) / tau if tau > 0 else np.zeros(3)
            return np.concatenate([z[4:8], qdd, lag, [z[12], dd[0], z[14], dd[1]]])

        sol = integrate.solve_ivp(
            rhs,
            (t_j, t_j + period),
            np.concatenate([x, ua, ext]),
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        z = sol.y[:, -1]
        x, ua, ext = z[:8], z[8:11], z[11:15]
        states.append(x.copy())
    return np.array(states), np.array(forced)
