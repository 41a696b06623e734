"""Numba peer: the paper's closed loops as ``@njit`` RK4, written as a user of numba would.

Scalar code, Horner polynomials for the rest-to-rest plan and its derivatives, work arrays
allocated once per run (never per step), ``fastmath`` off. Both controllers:

* the passivity-based controller (3.2), ``q_d`` from the flatness map (4.2);
* the flatness controller (Proposition 4.1) with its dynamic extension ``(F1, F1', F2, F2')``
  (a 12-entry closed-loop state).

The plant is (2.2) with the theta row decoupled and the 3x3 ``(xB, yB, theta2)`` block solved by
its Schur complement. The control law is evaluated at every RK4 stage. This module is a benchmark
peer, not part of the package: it supports the single-segment rest-to-rest plan only.

The right-hand sides take and return tuples of floats, and each kernel keeps its state and RK4
stages in local arrays: an array passed to a jitted helper costs reference-count updates on
every call, and a first version that passed arrays to the right-hand side ran about 3x slower.

Entry points: :class:`NumbaPeer` (``simulate`` records the state and ``u`` at every step like
``ppr_rs.simulate``; ``batch`` runs many samples keeping the final state and the metrics that
``ppr_rs.monte_carlo`` reports, serially or over threads with ``prange``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import numpy.typing as npt

try:
    import numba
    from numba import njit, prange
    from numba.np.unsafe.ndarray import to_fixed_tuple as _to_fixed_tuple

    # The same intrinsic under a type-only cast: numba's stubs type an intrinsic by its typing
    # function ``(typingctx, array, length)`` and its Python call as ``-> Never``; in jitted code
    # it is ``(array, length) -> tuple``.
    to_fixed_tuple = cast(
        "Callable[[npt.NDArray[np.float64], int], tuple[float, ...]]", _to_fixed_tuple
    )

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None  # type: ignore[assignment, unused-ignore]  # a Module when numba is installed
    HAVE_NUMBA = False

import ppr_rs
from ppr_rs import plan as ppr_plan

__all__ = ["HAVE_NUMBA", "N_METRICS", "NumbaPeer", "pack_plan", "threading_layer"]

FloatArray = npt.NDArray[np.float64]

#: Metrics per sample, the first columns of the Rust core's batch output (t_settle_theta2 left out):
#: rms_error, max_error, final_error, effort_l2, effort_peak, max_deflection, diverged, t_diverged.
N_METRICS = 8


def pack_plan(traj: ppr_rs.Trajectory) -> FloatArray:
    """``[t0, t1, start (3), goal (3)]`` of a single-segment rest-to-rest plan.

    Raises
    ------
    ValueError
        The plan is not one rest-to-rest segment (the peer hard-codes the step polynomial).
    """
    if traj.coeffs.shape[0] != 1:
        raise ValueError("the numba peer supports single-segment rest-to-rest plans only")
    assert traj.start is not None and traj.goal is not None
    a, b = traj.start, traj.goal
    step = ppr_plan.SYMMETRIC_STEP  # the step _flat_ref hard-codes
    want = a[:, None] * np.eye(1, step.size)[0] + (b - a)[:, None] * step
    same_shape = traj.coeffs.shape[2] == want.shape[1]
    if not same_shape or not np.allclose(traj.coeffs[0], want, rtol=0, atol=1e-15):
        raise ValueError("the numba peer supports single-segment rest-to-rest plans only")
    return np.concatenate([[traj.t0, traj.t1], a, b]).astype(np.float64)


if HAVE_NUMBA:

    @njit(fastmath=False, cache=False)
    def _flat_ref(t: float, plan: Any) -> Any:
        """Flat outputs and derivatives 0..4 at ``t``: five ``(xB, yB, theta2)`` tuples.

        ``p(g) = 126 g^5 - 420 g^6 + 540 g^7 - 315 g^8 + 70 g^9`` and its g-derivatives by
        Horner; time derivatives scale by ``1/T^k``. ``plan = (t0, t1, start (3), goal (3))``.
        """
        t0 = plan[0]
        t1 = plan[1]
        zero = (0.0, 0.0, 0.0)
        if t < t0:
            return (plan[2], plan[3], plan[4]), zero, zero, zero, zero
        if t >= t1:
            return (plan[5], plan[6], plan[7]), zero, zero, zero, zero
        dur = t1 - t0
        g = (t - t0) / dur
        g2 = g * g
        inv = 1.0 / dur
        inv2 = inv * inv
        p0 = g2 * g2 * g * (126.0 + g * (-420.0 + g * (540.0 + g * (-315.0 + g * 70.0))))
        p1 = g2 * g2 * (630.0 + g * (-2520.0 + g * (3780.0 + g * (-2520.0 + g * 630.0)))) * inv
        p2 = g2 * g * (2520.0 + g * (-12600.0 + g * (22680.0 + g * (-17640.0 + g * 5040.0))))
        p2 = p2 * inv2
        p3 = g2 * (7560.0 + g * (-50400.0 + g * (113400.0 + g * (-105840.0 + g * 35280.0))))
        p3 = p3 * inv2 * inv
        p4 = g * (15120.0 + g * (-151200.0 + g * (453600.0 + g * (-529200.0 + g * 211680.0))))
        p4 = p4 * inv2 * inv2
        dx = plan[5] - plan[2]
        dy = plan[6] - plan[3]
        dw = plan[7] - plan[4]
        return (
            (plan[2] + dx * p0, plan[3] + dy * p0, plan[4] + dw * p0),
            (dx * p1, dy * p1, dw * p1),
            (dx * p2, dy * p2, dw * p2),
            (dx * p3, dy * p3, dw * p3),
            (dx * p4, dy * p4, dw * p4),
        )

    @njit(fastmath=False, cache=False)
    def _plant_qdd(
        pp: Any, q2: float, q3: float, w: float, s: float, c: float, f1: float, f2: float, tq: float
    ) -> tuple[float, float, float, float]:
        """(2.2) accelerations ``(xB'', yB'', theta'', theta2'')`` for inputs ``(F1, F2, T)``.

        ``pp = (M, m, l, I, K)`` of the plant, ``q2 = theta``, ``q3 = theta2``,
        ``w = theta2'``, ``(s, c) = (sin, cos) theta2``.
        """
        big_m = pp[0]
        ml = pp[1] * pp[2]
        a = big_m + pp[1]
        inv_a = 1.0 / a
        inv_schur = 1.0 / (ml * pp[2] * big_m * inv_a)
        spring = pp[4] * (q2 - q3)
        r1 = f1 + ml * c * w * w
        r2 = f2 + ml * s * w * w
        b1 = -ml * s
        b2 = ml * c
        x3 = (spring - (b1 * r1 + b2 * r2) * inv_a) * inv_schur
        x1 = (r1 - b1 * x3) * inv_a
        x2 = (r2 - b2 * x3) * inv_a
        return x1, x2, (tq - spring) / pp[3], x3

    @njit(fastmath=False, cache=False)
    def _pbc_rhs(t: float, z: Any, pc: Any, pp: Any, plan: Any, gains: Any) -> Any:
        """Closed loop under the PBC (3.2) at ``(t, z)``: ``(dz (8), u (3), flat ref (3))``.

        All arguments are tuples of floats: ``z = [q, qdot]``, ``pc``/``pp`` the controller's
        and the plant's ``(M, m, l, I, K)``, ``gains = (lam (4), kv (3))``.
        """
        r0, r1, r2, r3, r4 = _flat_ref(t, plan)
        ml = pc[1] * pc[2]
        ml2 = ml * pc[2]
        inv_k = 1.0 / pc[4]
        # (4.2) theta_d and its derivatives from the plan.
        x2, y2, w2 = r2
        x3, y3, w3 = r3
        x4, y4, w4 = r4
        w = r1[2]
        sd = np.sin(r0[2])
        cd = np.cos(r0[2])
        gq = ml2 * w2 - ml * sd * x2 + ml * cd * y2
        gd = ml2 * w3 - ml * (cd * w * x2 + sd * x3) + ml * (-sd * w * y2 + cd * y3)
        gdd = (
            ml2 * w4
            + ml * (sd * w * w * x2 - cd * w2 * x2 - 2.0 * cd * w * x3 - sd * x4)
            + ml * (-cd * w * w * y2 - sd * w2 * y2 - 2.0 * sd * w * y3 + cd * y4)
        )
        th0 = r0[2] + gq * inv_k
        th1 = w + gd * inv_k
        th2 = w2 + gdd * inv_k
        # xi = qd_dot - Lam e, xi' = qdd_d - Lam e', s = qdot - xi.
        xi0 = r1[0] - gains[0] * (z[0] - r0[0])
        xi1 = r1[1] - gains[1] * (z[1] - r0[1])
        xi2 = th1 - gains[2] * (z[2] - th0)
        xi3 = w - gains[3] * (z[3] - r0[2])
        xd0 = x2 - gains[0] * (z[4] - r1[0])
        xd1 = y2 - gains[1] * (z[5] - r1[1])
        xd2 = th2 - gains[2] * (z[6] - th1)
        xd3 = w2 - gains[3] * (z[7] - w)
        s0 = z[4] - xi0
        s1 = z[5] - xi1
        s2 = z[6] - xi2
        s = np.sin(z[3])
        c = np.cos(z[3])
        a = pc[0] + pc[1]
        spring = pc[4] * (z[2] - z[3])
        # Q = D xi' + C xi + K q - Kv s, first three rows.
        f1 = a * xd0 - ml * s * xd3 - ml * c * z[7] * xi3 - gains[4] * s0
        f2 = a * xd1 + ml * c * xd3 - ml * s * z[7] * xi3 - gains[5] * s1
        tq = pc[3] * xd2 + spring - gains[6] * s2
        a0, a1, a2, a3 = _plant_qdd(pp, z[2], z[3], z[7], s, c, f1, f2, tq)
        return (z[4], z[5], z[6], z[7], a0, a1, a2, a3), (f1, f2, tq), r0

    @njit(fastmath=False, cache=False)
    def _flat_rhs(t: float, z: Any, pc: Any, pp: Any, plan: Any, beta: Any) -> Any:
        """Closed loop under the flatness controller: ``(dz (12), u (3), flat ref (3))``.

        ``z = [q, qdot, F1, F1', F2, F2']``; ``beta`` is (3, 4) row-major, 12 values.
        """
        r0, r1, r2, r3, r4 = _flat_ref(t, plan)
        ml = pc[1] * pc[2]
        ml2 = ml * pc[2]
        big_k = pc[4]
        a = pc[0] + pc[1]
        inv_a = 1.0 / a
        inv_schur = 1.0 / (ml2 * pc[0] * inv_a)
        s = np.sin(z[3])
        c = np.cos(z[3])
        w = z[7]
        ww = w * w
        b1 = -ml * s
        b2 = ml * c
        # Flat derivatives 2 and 3 from the state and the extension (2.2 and its derivative).
        h1 = z[8] + ml * c * ww
        h2 = z[10] + ml * s * ww
        h3 = big_k * (z[2] - z[3])
        w2 = (h3 - (b1 * h1 + b2 * h2) * inv_a) * inv_schur
        x2 = (h1 - b1 * w2) * inv_a
        y2 = (h2 - b2 * w2) * inv_a
        h1 = z[9] + 3.0 * ml * c * w * w2 - ml * s * ww * w
        h2 = z[11] + 3.0 * ml * s * w * w2 + ml * c * ww * w
        h3 = ml * c * w * x2 + ml * s * w * y2 + big_k * (z[6] - z[7])
        w3 = (h3 - (b1 * h1 + b2 * h2) * inv_a) * inv_schur
        x3 = (h1 - b1 * w3) * inv_a
        y3 = (h2 - b2 * w3) * inv_a
        # v = y*'''' - b0 e - b1 e' - b2 e'' - b3 e''' per flat output.
        vx = (
            r4[0]
            - beta[0] * (z[0] - r0[0])
            - beta[1] * (z[4] - r1[0])
            - beta[2] * (x2 - r2[0])
            - beta[3] * (x3 - r3[0])
        )
        vy = (
            r4[1]
            - beta[4] * (z[1] - r0[1])
            - beta[5] * (z[5] - r1[1])
            - beta[6] * (y2 - r2[1])
            - beta[7] * (y3 - r3[1])
        )
        vw = (
            r4[2]
            - beta[8] * (z[3] - r0[2])
            - beta[9] * (w - r1[2])
            - beta[10] * (w2 - r2[2])
            - beta[11] * (w3 - r3[2])
        )
        # (4.3) corrected: the extension inverse (F1'', F2'', T) with fourth derivatives v.
        along = vw - 6.0 * ww * w2
        across = 4.0 * w * w3 + 3.0 * w2 * w2 - ww * ww
        f1dd = a * vx - ml * s * along - ml * c * across
        f2dd = a * vy + ml * c * along - ml * s * across
        tq = (
            (pc[3] + ml2) * w2
            - ml * s * x2
            + ml * c * y2
            + ml
            * pc[3]
            / big_k
            * (
                pc[2] * vw
                - s * (vx - ww * x2 + w2 * y2 + 2.0 * w * y3)
                + c * (vy - ww * y2 - w2 * x2 - 2.0 * w * x3)
            )
        )
        a0, a1, a2, a3 = _plant_qdd(pp, z[2], z[3], w, s, c, z[8], z[10], tq)
        dz = (z[4], z[5], z[6], z[7], a0, a1, a2, a3, z[9], f1dd, z[11], f2dd)
        return dz, (z[8], z[10], tq), r0

    def _build(rhs: Any, dim: int, ngains: int) -> tuple[Any, Any, Any]:
        """(simulate, batch, parallel batch) kernels for one closed-loop ``rhs``.

        The state and the RK4 stages live in arrays local to each kernel; the right-hand side
        takes and returns tuples, so no array crosses a function boundary inside the step loop
        (an array argument costs reference-count updates on every call).
        """

        @njit(fastmath=False, cache=False)
        def simulate(
            z0: Any,
            n_steps: int,
            h: float,
            bound: float,
            pc_a: Any,
            pp_a: Any,
            plan_a: Any,
            gains_a: Any,
            rec_z: Any,
            rec_u: Any,
        ) -> int:
            """Record ``z`` and ``u`` at every grid time; return the number of records kept."""
            pc = to_fixed_tuple(pc_a, 5)
            pp = to_fixed_tuple(pp_a, 5)
            plan = to_fixed_tuple(plan_a, 8)
            gains = to_fixed_tuple(gains_a, ngains)
            z = z0.copy()
            zt = np.empty(dim)
            k1 = np.empty(dim)
            k2 = np.empty(dim)
            k3 = np.empty(dim)
            half = 0.5 * h
            sixth = h / 6.0
            for k in range(n_steps + 1):
                t = k * h
                d, u, _ = rhs(t, to_fixed_tuple(z, dim), pc, pp, plan, gains)
                for i in range(dim):
                    rec_z[k, i] = z[i]
                for i in range(3):
                    rec_u[k, i] = u[i]
                if k == n_steps:
                    break
                # Classical RK4, the law evaluated at every stage.
                for i in range(dim):
                    k1[i] = d[i]
                    zt[i] = z[i] + d[i] * half
                d, _, _ = rhs(t + half, to_fixed_tuple(zt, dim), pc, pp, plan, gains)
                for i in range(dim):
                    k2[i] = d[i]
                    zt[i] = z[i] + d[i] * half
                d, _, _ = rhs(t + half, to_fixed_tuple(zt, dim), pc, pp, plan, gains)
                for i in range(dim):
                    k3[i] = d[i]
                    zt[i] = z[i] + d[i] * h
                d, _, _ = rhs(t + h, to_fixed_tuple(zt, dim), pc, pp, plan, gains)
                ok = True
                for i in range(dim):
                    v = z[i] + (k1[i] + (k2[i] + k3[i]) * 2.0 + d[i]) * sixth
                    z[i] = v
                    if not abs(v) <= bound:
                        ok = False
                if not ok:
                    return k + 1
            return n_steps + 1

        def make_batch(parallel: bool) -> Any:
            @njit(fastmath=False, cache=False, parallel=parallel)
            def batch(
                plants: Any,
                z0s: Any,
                n_steps: int,
                h: float,
                bound: float,
                pc_a: Any,
                plan_a: Any,
                gains_a: Any,
                final: Any,
                metrics: Any,
            ) -> None:
                """Final state and metrics (definitions in ppr_rs.metrics) for every sample."""
                pc = to_fixed_tuple(pc_a, 5)
                plan = to_fixed_tuple(plan_a, 8)
                gains = to_fixed_tuple(gains_a, ngains)
                half = 0.5 * h
                sixth = h / 6.0
                for j in prange(z0s.shape[0]):
                    pp = to_fixed_tuple(plants[j], 5)
                    z = z0s[j].copy()
                    zt = np.empty(dim)
                    k1 = np.empty(dim)
                    k2 = np.empty(dim)
                    k3 = np.empty(dim)
                    npts = 0
                    sum_e2 = 0.0
                    max_e = 0.0
                    last_e = 0.0
                    effort = 0.0
                    last_u2 = 0.0
                    peak = 0.0
                    max_phi = 0.0
                    diverged_at = -1.0
                    for k in range(n_steps + 1):
                        t = k * h
                        d, u, r = rhs(t, to_fixed_tuple(z, dim), pc, pp, plan, gains)
                        e0 = z[0] - r[0]
                        e1 = z[1] - r[1]
                        e2 = z[3] - r[2]
                        ee = e0 * e0 + e1 * e1 + e2 * e2
                        en = np.sqrt(ee)
                        u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
                        if npts > 0:
                            effort += 0.5 * h * (last_u2 + u2)
                        sum_e2 += ee
                        max_e = max(max_e, en)
                        last_e = en
                        last_u2 = u2
                        peak = max(max(peak, abs(u[0])), max(abs(u[1]), abs(u[2])))
                        max_phi = max(max_phi, abs(z[3] - z[2]))
                        npts += 1
                        if k == n_steps:
                            break
                        for i in range(dim):
                            k1[i] = d[i]
                            zt[i] = z[i] + d[i] * half
                        d, _, _ = rhs(t + half, to_fixed_tuple(zt, dim), pc, pp, plan, gains)
                        for i in range(dim):
                            k2[i] = d[i]
                            zt[i] = z[i] + d[i] * half
                        d, _, _ = rhs(t + half, to_fixed_tuple(zt, dim), pc, pp, plan, gains)
                        for i in range(dim):
                            k3[i] = d[i]
                            zt[i] = z[i] + d[i] * h
                        d, _, _ = rhs(t + h, to_fixed_tuple(zt, dim), pc, pp, plan, gains)
                        ok = True
                        for i in range(dim):
                            v = z[i] + (k1[i] + (k2[i] + k3[i]) * 2.0 + d[i]) * sixth
                            if not abs(v) <= bound:
                                ok = False
                            zt[i] = v
                        if not ok:
                            diverged_at = (k + 1) * h
                            break
                        for i in range(dim):
                            z[i] = zt[i]
                    for i in range(dim):
                        final[j, i] = z[i]
                    if diverged_at < 0.0:
                        metrics[j, 0] = np.sqrt(sum_e2 / npts)
                        metrics[j, 1] = max_e
                        metrics[j, 2] = last_e
                        metrics[j, 3] = np.sqrt(effort)
                        metrics[j, 4] = peak
                        metrics[j, 5] = max_phi
                        metrics[j, 6] = 0.0
                        metrics[j, 7] = np.nan
                    else:
                        for i in range(6):
                            metrics[j, i] = np.nan
                        metrics[j, 6] = 1.0
                        metrics[j, 7] = diverged_at

            return batch

        return simulate, make_batch(False), make_batch(True)

    _PBC = _build(_pbc_rhs, 8, 7)
    _FLAT = _build(_flat_rhs, 12, 12)


class NumbaPeer:
    """The numba closed loop for one controller of the package.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        Gains, plan (single-segment rest-to-rest) and the controller's model.
    state_bound : float
        A run diverges when a state entry leaves ``[-state_bound, state_bound]`` or is not finite.
    """

    def __init__(
        self,
        controller: ppr_rs.PassivityController | ppr_rs.FlatnessController,
        state_bound: float = ppr_rs.STATE_BOUND,
    ) -> None:
        if not HAVE_NUMBA:
            raise ImportError("numba is not installed")
        self.controller = controller
        self.plan = pack_plan(controller.traj)
        self.pc = controller.params.as_array()
        self.bound = float(state_bound)
        if isinstance(controller, ppr_rs.FlatnessController):
            self.dim = 12
            self.gains = np.ascontiguousarray(controller.beta.reshape(-1), dtype=np.float64)
            self.ext0: FloatArray = np.asarray(controller.extension0, dtype=np.float64)
            self._sim, self._batch, self._pbatch = _FLAT
        else:
            self.dim = 8
            self.gains = np.concatenate([controller.lam, controller.kv]).astype(np.float64)
            self.ext0 = np.zeros(0)
            self._sim, self._batch, self._pbatch = _PBC

    def initial(self, x0: npt.ArrayLike) -> FloatArray:
        """Closed-loop initial state(s): ``x0`` (8,) or (n, 8) with the extension appended."""
        x = np.asarray(x0, dtype=np.float64)
        ext = np.broadcast_to(self.ext0, (*x.shape[:-1], self.ext0.size))
        return np.ascontiguousarray(np.concatenate([x, ext], axis=-1))

    def compile(self, parallel: bool = True) -> float:
        """Compile the entry points (a 1-step run of each); return the seconds taken.

        Numba compiles on first call; the kernels are shared by every peer of the same
        controller kind, so only the first peer of a kind pays. ``parallel=False`` leaves the
        ``prange`` batch kernel out.
        """
        t0 = time.perf_counter()
        self.simulate(ppr_rs.PAPER_X0, 1, 1e-3)
        plants = self.pc[None, :].copy()
        x0 = np.asarray(ppr_rs.PAPER_X0)[None, :]
        self.batch(plants, x0, 1, 1e-3, parallel=False)
        if parallel:
            self.batch(plants, x0, 1, 1e-3, parallel=True)
        return time.perf_counter() - t0

    def simulate(
        self, x0: npt.ArrayLike, n_steps: int, dt: float, plant: ppr_rs.RobotParams | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """One closed-loop run with the state and ``u`` recorded at every grid time.

        Returns
        -------
        z : ndarray, shape (n_kept, dim)
            ``[q, qdot]`` (and the extension for the flatness controller) at ``t = k dt``.
        u : ndarray, shape (n_kept, 3)
            Applied ``(F1, F2, T)``.
        """
        pp = self.pc if plant is None else plant.as_array()
        rec_z = np.empty((n_steps + 1, self.dim))
        rec_u = np.empty((n_steps + 1, 3))
        kept = self._sim(
            self.initial(x0),
            int(n_steps),
            float(dt),
            self.bound,
            self.pc,
            pp,
            self.plan,
            self.gains,
            rec_z,
            rec_u,
        )
        return rec_z[:kept], rec_u[:kept]

    def batch(
        self, plants: FloatArray, x0: FloatArray, n_steps: int, dt: float, *, parallel: bool = False
    ) -> tuple[FloatArray, FloatArray]:
        """Many samples: plants (n, 5), x0 (n, 8).

        Returns
        -------
        final : ndarray, shape (n, dim)
            Final closed-loop state (the last state reached for a diverged sample).
        metrics : ndarray, shape (n, 8)
            The Rust core's batch columns (see :data:`N_METRICS`).
        """
        n = plants.shape[0]
        final = np.empty((n, self.dim))
        metrics = np.empty((n, N_METRICS))
        fn = self._pbatch if parallel else self._batch
        fn(
            np.ascontiguousarray(plants, dtype=np.float64),
            self.initial(x0),
            int(n_steps),
            float(dt),
            self.bound,
            self.pc,
            self.plan,
            self.gains,
            final,
            metrics,
        )
        return final, metrics


def threading_layer() -> str:
    """Numba's threading layer and thread count, e.g. ``"workqueue, 2 threads"``."""
    if not HAVE_NUMBA:
        return "numba not installed"
    try:
        # numba documents threading_layer but leaves it out of its __all__.
        layer: str = numba.threading_layer()  # type: ignore[attr-defined, unused-ignore]
    except ValueError:
        layer = "not yet initialised"
    return f"{layer}, {numba.get_num_threads()} threads"
