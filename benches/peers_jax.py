"""JAX peer: ``jit(vmap(...))`` RK4 of the paper's closed loops on the CPU, in float64.

The batch case: one trajectory is an RK4 ``lax.fori_loop`` over the steps with the control law
evaluated at every stage; ``vmap`` maps it over samples (plant parameters and initial states),
``jit`` compiles the whole batch for a given shape and step count. Compilation is done ahead of
time (``lower(...).compile()``) so that it can be reported apart from the run time.

Each sample returns its final closed-loop state and the metrics the Rust core's batch reports
(definitions in ppr_rs.metrics), accumulated on the fly. Only the single-segment rest-to-rest
plan is supported (see ``peers_numba.pack_plan``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt

try:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from jax import lax

    HAVE_JAX = True
except ImportError:  # pragma: no cover - exercised only without jax
    jax = None
    HAVE_JAX = False

import ppr_rs
from peers_numba import N_METRICS, pack_plan

__all__ = ["HAVE_JAX", "JaxPeer"]

FloatArray = npt.NDArray[np.float64]


def _rest_step(g: Any) -> tuple[Any, Any, Any, Any, Any]:
    """The rest-to-rest step ``p(g)`` and its g-derivatives 1..4 (Horner)."""
    g2 = g * g
    p0 = g2 * g2 * g * (126.0 + g * (-420.0 + g * (540.0 + g * (-315.0 + g * 70.0))))
    p1 = g2 * g2 * (630.0 + g * (-2520.0 + g * (3780.0 + g * (-2520.0 + g * 630.0))))
    p2 = g2 * g * (2520.0 + g * (-12600.0 + g * (22680.0 + g * (-17640.0 + g * 5040.0))))
    p3 = g2 * (7560.0 + g * (-50400.0 + g * (113400.0 + g * (-105840.0 + g * 35280.0))))
    p4 = g * (15120.0 + g * (-151200.0 + g * (453600.0 + g * (-529200.0 + g * 211680.0))))
    return p0, p1, p2, p3, p4


def _make_plan(plan: FloatArray) -> Any:
    """``ref(t) -> list of 5 rows of 3``: flat outputs and derivatives 0..4 at a traced ``t``."""
    t0, t1 = float(plan[0]), float(plan[1])
    start, goal = [float(v) for v in plan[2:5]], [float(v) for v in plan[5:8]]
    dur = t1 - t0
    inv = 1.0 / dur

    def ref(t: Any) -> list[list[Any]]:
        inside = (t >= t0) & (t < t1)
        g = jnp.clip((t - t0) / dur, 0.0, 1.0)
        p = _rest_step(g)
        scale = (1.0, inv, inv * inv, inv * inv * inv, (inv * inv) * (inv * inv))
        rows: list[list[Any]] = []
        for k in range(5):
            row = []
            for i in range(3):
                d = goal[i] - start[i]
                if k == 0:
                    held = jnp.where(t < t0, start[i], goal[i])
                    row.append(jnp.where(inside, start[i] + d * p[0], held))
                else:
                    row.append(jnp.where(inside, d * p[k] * scale[k], 0.0))
            rows.append(row)
        return rows

    return ref


def _plant_qdd(
    pp: Any, q2: Any, q3: Any, w: Any, s: Any, c: Any, f1: Any, f2: Any, tq: Any
) -> tuple[Any, Any, Any, Any]:
    """(2.2) accelerations with the closed-form 3x3 block solve (plant parameters ``pp``)."""
    big_m, m, length, inertia, k = pp[0], pp[1], pp[2], pp[3], pp[4]
    ml = m * length
    a = big_m + m
    inv_a = 1.0 / a
    inv_schur = 1.0 / (ml * length * big_m * inv_a)
    spring = k * (q2 - q3)
    r1 = f1 + ml * c * w * w
    r2 = f2 + ml * s * w * w
    b1 = -ml * s
    b2 = ml * c
    x3 = (spring - (b1 * r1 + b2 * r2) * inv_a) * inv_schur
    x1 = (r1 - b1 * x3) * inv_a
    x2 = (r2 - b2 * x3) * inv_a
    return x1, x2, (tq - spring) / inertia, x3


def _make_pbc(pc: FloatArray, gains: FloatArray, ref: Any) -> Any:
    """PBC (3.2) closed loop: ``rhs(t, z, pp) -> (dz, u, flat_ref)``."""
    big_m, m, length, inertia, k = (float(v) for v in pc)
    ml = m * length
    ml2 = ml * length
    inv_k = 1.0 / k
    a = big_m + m
    lam = [float(v) for v in gains[:4]]
    kv = [float(v) for v in gains[4:7]]

    def rhs(t: Any, z: Any, pp: Any) -> tuple[Any, Any, Any]:
        r = ref(t)
        x2, y2, w2 = r[2]
        x3, y3, w3 = r[3]
        x4, y4, w4 = r[4]
        w = r[1][2]
        sd = jnp.sin(r[0][2])
        cd = jnp.cos(r[0][2])
        # (4.2) theta_d and its derivatives.
        gq = ml2 * w2 - ml * sd * x2 + ml * cd * y2
        gd = ml2 * w3 - ml * (cd * w * x2 + sd * x3) + ml * (-sd * w * y2 + cd * y3)
        gdd = (
            ml2 * w4
            + ml * (sd * w * w * x2 - cd * w2 * x2 - 2.0 * cd * w * x3 - sd * x4)
            + ml * (-cd * w * w * y2 - sd * w2 * y2 - 2.0 * sd * w * y3 + cd * y4)
        )
        qd = (r[0][0], r[0][1], r[0][2] + gq * inv_k, r[0][2])
        vd = (r[1][0], r[1][1], w + gd * inv_k, w)
        ad = (x2, y2, w2 + gdd * inv_k, w2)
        xi = [vd[i] - lam[i] * (z[i] - qd[i]) for i in range(4)]
        xid = [ad[i] - lam[i] * (z[4 + i] - vd[i]) for i in range(4)]
        sv = [z[4 + i] - xi[i] for i in range(3)]
        s = jnp.sin(z[3])
        c = jnp.cos(z[3])
        spring = k * (z[2] - z[3])
        f1 = a * xid[0] - ml * s * xid[3] - ml * c * z[7] * xi[3] - kv[0] * sv[0]
        f2 = a * xid[1] + ml * c * xid[3] - ml * s * z[7] * xi[3] - kv[1] * sv[1]
        tq = inertia * xid[2] + spring - kv[2] * sv[2]
        a0, a1, a2, a3 = _plant_qdd(pp, z[2], z[3], z[7], s, c, f1, f2, tq)
        dz = jnp.stack([z[4], z[5], z[6], z[7], a0, a1, a2, a3])
        return dz, (f1, f2, tq), (r[0][0], r[0][1], r[0][2])

    return rhs


def _make_flat(pc: FloatArray, beta: FloatArray, ref: Any) -> Any:
    """Flatness closed loop (Proposition 4.1) with the dynamic extension, 12 states."""
    big_m, m, length, inertia, k = (float(v) for v in pc)
    ml = m * length
    ml2 = ml * length
    a = big_m + m
    inv_a = 1.0 / a
    inv_schur = 1.0 / (ml2 * big_m * inv_a)
    b = [[float(v) for v in row] for row in np.asarray(beta).reshape(3, 4)]

    def rhs(t: Any, z: Any, pp: Any) -> tuple[Any, Any, Any]:
        r = ref(t)
        s = jnp.sin(z[3])
        c = jnp.cos(z[3])
        w = z[7]
        ww = w * w
        b1 = -ml * s
        b2 = ml * c
        r1 = z[8] + ml * c * ww
        r2 = z[10] + ml * s * ww
        r3 = k * (z[2] - z[3])
        w2 = (r3 - (b1 * r1 + b2 * r2) * inv_a) * inv_schur
        x2 = (r1 - b1 * w2) * inv_a
        y2 = (r2 - b2 * w2) * inv_a
        r1 = z[9] + 3.0 * ml * c * w * w2 - ml * s * ww * w
        r2 = z[11] + 3.0 * ml * s * w * w2 + ml * c * ww * w
        r3 = ml * c * w * x2 + ml * s * w * y2 + k * (z[6] - z[7])
        w3 = (r3 - (b1 * r1 + b2 * r2) * inv_a) * inv_schur
        x3 = (r1 - b1 * w3) * inv_a
        y3 = (r2 - b2 * w3) * inv_a
        y = [(z[0], z[4], x2, x3), (z[1], z[5], y2, y3), (z[3], w, w2, w3)]
        v = [
            r[4][i]
            - b[i][0] * (y[i][0] - r[0][i])
            - b[i][1] * (y[i][1] - r[1][i])
            - b[i][2] * (y[i][2] - r[2][i])
            - b[i][3] * (y[i][3] - r[3][i])
            for i in range(3)
        ]
        vx, vy, vw = v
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
        a0, a1, a2, a3 = _plant_qdd(pp, z[2], z[3], w, s, c, z[8], z[10], tq)
        dz = jnp.stack([z[4], z[5], z[6], z[7], a0, a1, a2, a3, z[9], f1dd, z[11], f2dd])
        return dz, (z[8], z[10], tq), (r[0][0], r[0][1], r[0][2])

    return rhs


class JaxPeer:
    """``jit(vmap(rk4 trajectory))`` for one controller, step count and step size.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        Gains, plan (single-segment rest-to-rest) and the controller's model (baked into the
        compiled function as constants).
    n_steps : int
        RK4 steps per trajectory.
    dt : float
        Step [s].
    state_bound : float
        A sample diverges when an entry is non-finite or beyond this magnitude; its state then
        stays at the last good value and its metrics are NaN.
    """

    def __init__(
        self,
        controller: ppr_rs.PassivityController | ppr_rs.FlatnessController,
        n_steps: int,
        dt: float,
        state_bound: float = ppr_rs.STATE_BOUND,
    ) -> None:
        if not HAVE_JAX:
            raise ImportError("jax is not installed")
        ref = _make_plan(pack_plan(controller.traj))
        pc = controller.params.as_array()
        if isinstance(controller, ppr_rs.FlatnessController):
            self.dim = 12
            self.ext0: FloatArray = np.asarray(controller.extension0, dtype=np.float64)
            rhs = _make_flat(pc, controller.beta, ref)
        else:
            self.dim = 8
            self.ext0 = np.zeros(0)
            rhs = _make_pbc(pc, np.concatenate([controller.lam, controller.kv]), ref)
        self.n_steps = int(n_steps)
        h = float(dt)
        half = 0.5 * h
        sixth = h / 6.0
        bound = float(state_bound)
        n = self.n_steps

        def metrics_push(acc: tuple[Any, ...], z: Any, u: Any, r: Any) -> tuple[Any, ...]:
            npts, sum_e2, max_e, _, effort, last_u2, peak, max_phi = acc
            e0, e1, e2 = z[0] - r[0], z[1] - r[1], z[3] - r[2]
            ee = e0 * e0 + e1 * e1 + e2 * e2
            en = jnp.sqrt(ee)
            u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
            effort = jnp.where(npts > 0, effort + 0.5 * h * (last_u2 + u2), effort)
            peak = jnp.maximum(
                jnp.maximum(peak, jnp.abs(u[0])), jnp.maximum(jnp.abs(u[1]), jnp.abs(u[2]))
            )
            return (
                npts + 1,
                sum_e2 + ee,
                jnp.maximum(max_e, en),
                en,
                effort,
                u2,
                peak,
                jnp.maximum(max_phi, jnp.abs(z[3] - z[2])),
            )

        def one(z0: Any, pp: Any) -> tuple[Any, Any]:
            zero = jnp.zeros((), dtype=jnp.float64)
            acc0 = (jnp.zeros((), dtype=jnp.int64), zero, zero, zero, zero, zero, zero, zero)

            def body(k: Any, carry: tuple[Any, ...]) -> tuple[Any, ...]:
                z, ok, t_div, acc = carry
                t = k.astype(jnp.float64) * h
                k1, u, r = rhs(t, z, pp)
                acc = jax.tree_util.tree_map(
                    lambda new, old: jnp.where(ok, new, old), metrics_push(acc, z, u, r), acc
                )
                k2, _, _ = rhs(t + half, z + k1 * half, pp)
                k3, _, _ = rhs(t + half, z + k2 * half, pp)
                k4, _, _ = rhs(t + h, z + k3 * h, pp)
                z_new = z + (k1 + (k2 + k3) * 2.0 + k4) * sixth
                good = ok & jnp.all(jnp.abs(z_new) <= bound)
                t_div = jnp.where(ok & ~good, (k + 1).astype(jnp.float64) * h, t_div)
                return jnp.where(good, z_new, z), good, t_div, acc

            z, ok, t_div, acc = lax.fori_loop(0, n, body, (z0, jnp.bool_(True), jnp.nan, acc0))
            _, u, r = rhs(jnp.float64(n * h), z, pp)
            npts, sum_e2, max_e, last_e, effort, _, peak, max_phi = metrics_push(acc, z, u, r)
            vals = jnp.stack(
                [
                    jnp.sqrt(sum_e2 / npts.astype(jnp.float64)),
                    max_e,
                    last_e,
                    jnp.sqrt(effort),
                    peak,
                    max_phi,
                ]
            )
            metrics = jnp.concatenate(
                [
                    jnp.where(ok, vals, jnp.nan),
                    jnp.stack([jnp.where(ok, 0.0, 1.0), t_div]),
                ]
            )
            return z, metrics

        self._fn = jax.jit(jax.vmap(one))
        self._compiled: dict[int, Any] = {}
        assert N_METRICS == 8

    def initial(self, x0: FloatArray) -> FloatArray:
        """Closed-loop initial states ``(n, dim)`` from plant states ``(n, 8)``."""
        ext = np.broadcast_to(self.ext0, (x0.shape[0], self.ext0.size))
        return np.ascontiguousarray(np.concatenate([x0, ext], axis=1), dtype=np.float64)

    def compile(self, n: int) -> float:
        """Compile for a batch of ``n`` samples ahead of time; return the seconds taken."""
        t0 = time.perf_counter()
        spec_z = jax.ShapeDtypeStruct((n, self.dim), jnp.float64)
        spec_p = jax.ShapeDtypeStruct((n, 5), jnp.float64)
        self._compiled[n] = self._fn.lower(spec_z, spec_p).compile()
        return time.perf_counter() - t0

    def batch(self, plants: FloatArray, x0: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Final states ``(n, dim)`` and metrics ``(n, 8)``; compiles first if needed."""
        n = plants.shape[0]
        if n not in self._compiled:
            self.compile(n)
        z, m = self._compiled[n](jnp.asarray(self.initial(x0)), jnp.asarray(plants))
        return np.asarray(jax.block_until_ready(z)), np.asarray(m)
