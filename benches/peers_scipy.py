"""SciPy peer: ``scipy.integrate.solve_ivp`` (adaptive RK45) on the paper's closed loops.

The right-hand side is plain Python on floats with NumPy in and out, the way a SciPy user writes
it: the plant (2.2) with the closed-form 3x3 block solve, and either the passivity-based law
(3.2) with ``theta_d`` from (4.2), or the flatness controller with its dynamic extension (a
12-state closed loop). The rest-to-rest plan is evaluated by Horner like the other peers
(calling ``Trajectory.eval`` from the right-hand side would dominate its cost).

An adaptive integrator does not land on the fixed grid; its accuracy is set by ``rtol``/``atol``.
The suite picks them so that the error at ``t_final`` is of the order of RK4's at dt = 1 ms.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp

import ppr_rs
from peers_numba import pack_plan

__all__ = ["DEFAULT_TOLERANCES", "ScipyPeer"]

FloatArray = npt.NDArray[np.float64]

#: ``(rtol, atol)`` per controller kind giving, on the paper scenario (40 s), an error at
#: ``t_final`` of the order of RK4 at dt = 1 ms (checked and reported by the suite; see
#: ``suite.py --calibrate``).
DEFAULT_TOLERANCES: dict[str, tuple[float, float]] = {
    "pbc": (1e-11, 1e-13),
    "flatness": (1e-11, 1e-13),
}


class ScipyPeer:
    """``solve_ivp`` on the closed loop of one controller.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        Gains, plan (single-segment rest-to-rest) and the controller's model.
    plant : RobotParams, optional
        Plant parameters; default the controller's.
    """

    def __init__(
        self,
        controller: ppr_rs.PassivityController | ppr_rs.FlatnessController,
        plant: ppr_rs.RobotParams | None = None,
    ) -> None:
        self.controller = controller
        self.kind: str = controller.kind
        plan = pack_plan(controller.traj)
        self._t0, self._t1 = float(plan[0]), float(plan[1])
        self._start = [float(v) for v in plan[2:5]]
        self._goal = [float(v) for v in plan[5:8]]
        self._pc = controller.params.as_tuple()
        self._pp = (plant or controller.params).as_tuple()
        if isinstance(controller, ppr_rs.FlatnessController):
            self.ext0: FloatArray = np.asarray(controller.extension0, dtype=np.float64)
            self._beta = [[float(v) for v in row] for row in controller.beta]
            self.rhs = self._rhs_flat
        else:
            self.ext0 = np.zeros(0)
            self._lam = [float(v) for v in controller.lam]
            self._kv = [float(v) for v in controller.kv]
            self.rhs = self._rhs_pbc

    # ------------------------------------------------------------------ pieces
    def _ref(self, t: float) -> list[list[float]]:
        """Flat outputs and derivatives 0..4 at ``t`` (rows), rest-to-rest step by Horner."""
        if t < self._t0 or t >= self._t1:
            held = self._start if t < self._t0 else self._goal
            return [list(held)] + [[0.0, 0.0, 0.0] for _ in range(4)]
        dur = self._t1 - self._t0
        g = (t - self._t0) / dur
        g2 = g * g
        p = (
            g2 * g2 * g * (126.0 + g * (-420.0 + g * (540.0 + g * (-315.0 + g * 70.0)))),
            g2 * g2 * (630.0 + g * (-2520.0 + g * (3780.0 + g * (-2520.0 + g * 630.0)))),
            g2 * g * (2520.0 + g * (-12600.0 + g * (22680.0 + g * (-17640.0 + g * 5040.0)))),
            g2 * (7560.0 + g * (-50400.0 + g * (113400.0 + g * (-105840.0 + g * 35280.0)))),
            g * (15120.0 + g * (-151200.0 + g * (453600.0 + g * (-529200.0 + g * 211680.0)))),
        )
        inv = 1.0 / dur
        scale = (1.0, inv, inv * inv, inv * inv * inv, (inv * inv) * (inv * inv))
        d = [b - a for a, b in zip(self._start, self._goal, strict=True)]
        rows = [[self._start[i] + d[i] * p[0] for i in range(3)]]
        rows += [[d[i] * p[k] * scale[k] for i in range(3)] for k in range(1, 5)]
        return rows

    def _qdd(
        self, q2: float, q3: float, w: float, s: float, c: float, f1: float, f2: float, tq: float
    ) -> tuple[float, float, float, float]:
        """(2.2) plant accelerations, 3x3 block solved by its Schur complement."""
        big_m, m, length, inertia, k = self._pp
        ml = m * length
        a = big_m + m
        schur = ml * length * big_m / a
        spring = k * (q2 - q3)
        r1 = f1 + ml * c * w * w
        r2 = f2 + ml * s * w * w
        b1, b2 = -ml * s, ml * c
        x3 = (spring - (b1 * r1 + b2 * r2) / a) / schur
        return (r1 - b1 * x3) / a, (r2 - b2 * x3) / a, (tq - spring) / inertia, x3

    # ------------------------------------------------------------------ right-hand sides
    def _rhs_pbc(self, t: float, z: FloatArray) -> FloatArray:
        """PBC (3.2) closed loop, 8 states."""
        x = z.tolist()
        big_m, m, length, inertia, k = self._pc
        ml = m * length
        ml2 = ml * length
        r = self._ref(t)
        x2, y2, w2 = r[2]
        x3, y3, w3 = r[3]
        x4, y4, w4 = r[4]
        w = r[1][2]
        sd, cd = math.sin(r[0][2]), math.cos(r[0][2])
        gq = ml2 * w2 - ml * sd * x2 + ml * cd * y2
        gd = ml2 * w3 - ml * (cd * w * x2 + sd * x3) + ml * (-sd * w * y2 + cd * y3)
        gdd = (
            ml2 * w4
            + ml * (sd * w * w * x2 - cd * w2 * x2 - 2.0 * cd * w * x3 - sd * x4)
            + ml * (-cd * w * w * y2 - sd * w2 * y2 - 2.0 * sd * w * y3 + cd * y4)
        )
        qd = (r[0][0], r[0][1], r[0][2] + gq / k, r[0][2])  # (4.2)
        vd = (r[1][0], r[1][1], w + gd / k, w)
        ad = (x2, y2, w2 + gdd / k, w2)
        lam, kv = self._lam, self._kv
        xi = [vd[i] - lam[i] * (x[i] - qd[i]) for i in range(4)]
        xid = [ad[i] - lam[i] * (x[4 + i] - vd[i]) for i in range(4)]
        sv = [x[4 + i] - xi[i] for i in range(3)]
        s, c = math.sin(x[3]), math.cos(x[3])
        a = big_m + m
        spring = k * (x[2] - x[3])
        f1 = a * xid[0] - ml * s * xid[3] - ml * c * x[7] * xi[3] - kv[0] * sv[0]
        f2 = a * xid[1] + ml * c * xid[3] - ml * s * x[7] * xi[3] - kv[1] * sv[1]
        tq = inertia * xid[2] + spring - kv[2] * sv[2]
        acc = self._qdd(x[2], x[3], x[7], s, c, f1, f2, tq)
        return np.array([x[4], x[5], x[6], x[7], *acc])

    def _rhs_flat(self, t: float, z: FloatArray) -> FloatArray:
        """Flatness controller (Proposition 4.1) closed loop with the extension, 12 states."""
        x = z.tolist()
        big_m, m, length, inertia, k = self._pc
        ml = m * length
        ml2 = ml * length
        a = big_m + m
        schur = ml2 * big_m / a
        s, c = math.sin(x[3]), math.cos(x[3])
        w = x[7]
        ww = w * w
        b1, b2 = -ml * s, ml * c

        def solve(r1: float, r2: float, r3: float) -> tuple[float, float, float]:
            t3 = (r3 - (b1 * r1 + b2 * r2) / a) / schur
            return (r1 - b1 * t3) / a, (r2 - b2 * t3) / a, t3

        x2, y2, w2 = solve(x[8] + ml * c * ww, x[10] + ml * s * ww, k * (x[2] - x[3]))
        x3, y3, w3 = solve(
            x[9] + 3.0 * ml * c * w * w2 - ml * s * ww * w,
            x[11] + 3.0 * ml * s * w * w2 + ml * c * ww * w,
            ml * c * w * x2 + ml * s * w * y2 + k * (x[6] - x[7]),
        )
        y = ((x[0], x[4], x2, x3), (x[1], x[5], y2, y3), (x[3], w, w2, w3))
        r = self._ref(t)
        vx, vy, vw = (
            r[4][i] - sum(self._beta[i][j] * (y[i][j] - r[j][i]) for j in range(4))
            for i in range(3)
        )
        along = vw - 6.0 * ww * w2
        across = 4.0 * w * w3 + 3.0 * w2 * w2 - ww * ww
        f1dd = a * vx - ml * s * along - ml * c * across
        f2dd = a * vy + ml * c * along - ml * s * across
        tq = (
            (inertia + ml2) * w2
            - ml * s * x2
            + ml * c * y2
            + ml
            * inertia
            / k
            * (
                length * vw
                - s * (vx - ww * x2 + w2 * y2 + 2.0 * w * y3)
                + c * (vy - ww * y2 - w2 * x2 - 2.0 * w * x3)
            )
        )
        acc = self._qdd(x[2], x[3], w, s, c, x[8], x[10], tq)
        return np.array([x[4], x[5], x[6], x[7], *acc, x[9], f1dd, x[11], f2dd])

    # ------------------------------------------------------------------ integration
    def simulate(
        self,
        x0: npt.ArrayLike,
        t_final: float,
        rtol: float | None = None,
        atol: float | None = None,
        t_eval: npt.ArrayLike | None = None,
    ) -> Any:
        """``solve_ivp(method="RK45")`` from ``x0`` (8,) over ``[0, t_final]``.

        Returns the ``OdeResult``; ``.y[:, -1]`` is the closed-loop state at ``t_final``.
        ``rtol``/``atol`` default to :data:`DEFAULT_TOLERANCES` for the controller's kind.
        """
        d_rtol, d_atol = DEFAULT_TOLERANCES[self.kind]
        z0 = np.concatenate([np.asarray(x0, dtype=np.float64), self.ext0])
        return solve_ivp(
            self.rhs,
            (0.0, float(t_final)),
            z0,
            method="RK45",
            rtol=d_rtol if rtol is None else rtol,
            atol=d_atol if atol is None else atol,
            t_eval=None if t_eval is None else np.asarray(t_eval, dtype=np.float64),
        )
