"""Trajectory planning on the flat outputs ``(xB, yB, theta2)``.

A plan is a piecewise polynomial: on segment ``k`` (``breaks[k] <= t < breaks[k+1]``) each flat
output is ``sum_j coeffs[k, i, j] * g**j`` with the normalised time
``g = (t - breaks[k]) / (breaks[k+1] - breaks[k])`` in ``[0, 1]``. Before ``breaks[0]`` the plan
holds its start, after ``breaks[-1]`` its goal, with all derivatives zero. Rust receives exactly
these arrays and evaluates positions and derivatives 0..4 itself.

Two rest-to-rest steps ``p(g)`` are available (``profile=``):

* ``"paper"`` (the default), the paper's Section 5 step with its printed coefficients
  ``r1..r6 = 252, 1050, 1800, 1575, 700, 126`` and the alternating signs the print dropped::

      p(g) = g^5 (252 - 1050 g + 1800 g^2 - 1575 g^3 + 700 g^4 - 126 g^5),
      p'(g) = 1260 g^4 (1 - g)^5

  (degree 10; four vanishing derivatives at the start, five at the end);
* ``"symmetric"``, the polynomial of least degree with ``p(0) = 0``, ``p(1) = 1`` and four
  vanishing derivatives at both ends::

      p(g) = 126 g^5 - 420 g^6 + 540 g^7 - 315 g^8 + 70 g^9,   p'(g) = 630 g^4 (1 - g)^4.

``docs/errata.md`` (erratum 10) shows how the printed formula lost its signs.

:func:`through` passes through waypoints without stopping (a degree-9 spline, C4 everywhere, at
rest only at its ends) and :func:`time_scaled` stretches any plan uniformly to the shortest
duration whose feedforward respects actuator and deflection limits.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from ._checks import check_real, real_array

if TYPE_CHECKING:
    from .params import RobotParams

__all__ = [
    "PAPER_STEP",
    "PROFILES",
    "REST_STEP",
    "SYMMETRIC_STEP",
    "Feedforward",
    "Trajectory",
    "feedforward",
    "rest_to_rest",
    "through",
    "time_scaled",
    "waypoints",
]

FloatArray = npt.NDArray[np.float64]

#: A step profile's name, see :data:`PROFILES`.
Profile = Literal["paper", "symmetric"]


def frozen_array(values: Any) -> FloatArray:
    """A float64 copy of ``values`` that can never be written to.

    Its memory belongs to an immutable ``bytes`` object, so ``setflags(write=True)`` fails too
    (a plain read-only array can be made writeable again by whoever holds it).
    """
    arr = np.ascontiguousarray(values, dtype=np.float64)
    return np.frombuffer(arr.tobytes(), dtype=np.float64).reshape(arr.shape)


#: Power-basis coefficients (g^0 .. g^10) of the paper's step (Section 5, signs restored):
#: p(g) = g^5 (252 - 1050 g + 1800 g^2 - 1575 g^3 + 700 g^4 - 126 g^5).
PAPER_STEP: FloatArray = frozen_array(
    [0.0, 0.0, 0.0, 0.0, 0.0, 252.0, -1050.0, 1800.0, -1575.0, 700.0, -126.0]
)

#: Power-basis coefficients (g^0 .. g^9) of the least-degree symmetric step
#: p(g) = 126 g^5 - 420 g^6 + 540 g^7 - 315 g^8 + 70 g^9.
SYMMETRIC_STEP: FloatArray = frozen_array(
    [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0]
)

#: The step of each ``profile`` of :func:`rest_to_rest` and :func:`waypoints`.
PROFILES: dict[str, FloatArray] = {"paper": PAPER_STEP, "symmetric": SYMMETRIC_STEP}

#: The default step (``profile="paper"``).
REST_STEP: FloatArray = PAPER_STEP

#: Largest number of polynomial coefficients per segment the Rust core accepts.
MAX_COEFFS = 16

#: Highest derivative :meth:`Trajectory.eval` computes.
MAX_ORDER = 8


def _step(profile: Any) -> FloatArray:
    if not isinstance(profile, str):
        raise TypeError(
            f"profile must be one of {sorted(PROFILES)} (a string), got {type(profile).__name__}"
        )
    try:
        return PROFILES[profile]
    except KeyError:
        raise ValueError(f"profile must be one of {sorted(PROFILES)}, got {profile!r}") from None


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Trajectory:
    """A piecewise-polynomial plan for the flat outputs ``(xB, yB, theta2)``.

    Immutable: its arrays can never be written to. Two plans are equal when their arrays are.

    Parameters
    ----------
    breaks : array_like, shape (nseg + 1,)
        Strictly increasing, finite segment boundaries [s].
    coeffs : array_like, shape (nseg, 3, ncoef)
        Coefficients in the normalised time of each segment (see the module docstring);
        ``ncoef <= 16``. Units: m for xB, yB and rad for theta2.
    start, goal : array_like, shape (3,), optional
        Flat outputs held before ``breaks[0]`` and after ``breaks[-1]``; by default the
        polynomials' end values.
    """

    breaks: FloatArray
    coeffs: FloatArray
    start: FloatArray | None = None
    goal: FloatArray | None = None

    def __post_init__(self) -> None:
        breaks = real_array("breaks", self.breaks, finite=False, what="times [s]")
        coeffs = real_array("coeffs", self.coeffs, finite=False)
        if breaks.ndim != 1 or breaks.size < 2:
            raise ValueError(
                f"breaks must be a 1-D array of at least 2 times, got shape {breaks.shape}"
            )
        if not np.all(np.isfinite(breaks)):
            raise ValueError("breaks must be finite")
        with np.errstate(over="ignore"):
            steps = np.diff(breaks)
        if not np.all(steps > 0):
            raise ValueError("breaks must be strictly increasing (each t1 > t0)")
        if not np.all(np.isfinite(steps)):
            raise ValueError("breaks must be finite and span less than 1.8e308 s")
        nseg = breaks.size - 1
        if coeffs.ndim != 3 or coeffs.shape[0] != nseg or coeffs.shape[1] != 3:
            raise ValueError(
                f"coeffs must have shape ({nseg}, 3, ncoef) for {nseg} segment(s), "
                f"got {coeffs.shape}"
            )
        if not 1 <= coeffs.shape[2] <= MAX_COEFFS:
            raise ValueError(f"coeffs must have 1..{MAX_COEFFS} coefficients per segment")
        if not np.all(np.isfinite(coeffs)):
            raise ValueError("coeffs must be finite (check the plan's points)")
        start = coeffs[0, :, 0].copy() if self.start is None else _point("start", self.start)
        with np.errstate(over="ignore", invalid="ignore"):
            ends = coeffs[-1].sum(axis=1)
        if not np.all(np.isfinite(ends)):
            raise ValueError("coeffs are too large: the polynomials' end values overflow")
        goal = ends if self.goal is None else _point("goal", self.goal)
        for name, arr in (("breaks", breaks), ("coeffs", coeffs), ("start", start), ("goal", goal)):
            object.__setattr__(self, name, frozen_array(arr))

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through __init__ on unpickling, so the copy is validated and immutable too.
        return (Trajectory, (self.breaks, self.coeffs, self.start, self.goal))

    def _key(self) -> tuple[Any, ...]:
        assert self.start is not None and self.goal is not None
        return (
            self.coeffs.shape,
            tuple(self.breaks.tolist()),
            tuple(self.coeffs.reshape(-1).tolist()),
            tuple(self.start.tolist()),
            tuple(self.goal.tolist()),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Trajectory):
            return NotImplemented
        return self is other or self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        assert self.start is not None and self.goal is not None
        return (
            f"Trajectory(t0={self.t0!r}, t1={self.t1!r}, segments={self.breaks.size - 1}, "
            f"ncoef={self.coeffs.shape[2]}, start={self.start.tolist()}, "
            f"goal={self.goal.tolist()})"
        )

    # ------------------------------------------------------------------ properties
    @property
    def t0(self) -> float:
        """Start time of the motion [s]."""
        return float(self.breaks[0])

    @property
    def t1(self) -> float:
        """End time of the motion [s]."""
        return float(self.breaks[-1])

    # ------------------------------------------------------------------ evaluation
    def eval(self, t: float | npt.ArrayLike, order: int = 4) -> FloatArray:
        """Evaluate the plan and its time derivatives.

        Parameters
        ----------
        t : float or array_like, shape (n,)
            Finite time(s) [s].
        order : int
            Highest derivative, 0..8.

        Returns
        -------
        ndarray
            Shape ``(order + 1, 3)`` for a scalar ``t`` (row k = k-th derivative of
            ``(xB, yB, theta2)``), or ``(n, order + 1, 3)`` for an array.

        Raises
        ------
        TypeError
            ``t`` is not real numbers, ``order`` not an int.
        ValueError
            ``t`` is non-finite or not a scalar or 1-D; ``order`` is outside 0..8.
        """
        if isinstance(order, (bool, np.bool_)) or not isinstance(order, (int, np.integer)):
            raise TypeError(f"order must be an int, got {type(order).__name__}")
        if not 0 <= order <= MAX_ORDER:
            raise ValueError(f"order must be in 0..{MAX_ORDER}, got {order}")
        order = int(order)
        tt = real_array("t", t, what="times [s]")
        scalar = tt.ndim == 0
        tv = np.atleast_1d(tt)
        if tv.ndim != 1:
            raise ValueError(f"t must be a scalar or a 1-D array, got shape {tt.shape}")
        out = np.zeros((tv.size, order + 1, 3))
        nseg = self.breaks.size - 1
        ncoef = self.coeffs.shape[2]
        before = tv < self.breaks[0]
        after = tv >= self.breaks[-1]
        assert self.start is not None and self.goal is not None
        out[before, 0, :] = self.start
        out[after, 0, :] = self.goal
        inside = ~(before | after)
        if np.any(inside):
            ti = tv[inside]
            k = np.clip(np.searchsorted(self.breaks, ti, side="right") - 1, 0, nseg - 1)
            dur = self.breaks[k + 1] - self.breaks[k]
            g = (ti - self.breaks[k]) / dur
            inv_t = 1.0 / dur
            c = self.coeffs[k]  # (m, 3, ncoef)
            res = np.zeros((ti.size, order + 1, 3))
            for d in range(order + 1):
                # Horner on the d-th derivative's coefficients j!/(j-d)! (1/T)^d c_j, rounded
                # in the same order as the Rust core's tables (rust/src/trajectory.rs).
                scale = _powi(inv_t, d)[:, None]
                acc = np.zeros((ti.size, 3))
                for j in range(ncoef - 1, d - 1, -1):
                    fall = float(math.perm(j, d))
                    acc = acc * g[:, None] + (fall * scale) * c[:, :, j]
                res[:, d, :] = acc
            out[inside] = res
        return out[0] if scalar else out

    def __call__(self, t: float | npt.ArrayLike) -> FloatArray:
        """Positions only: shape (3,) or (n, 3)."""
        v = self.eval(t, order=0)
        return v[0] if v.ndim == 2 else v[:, 0, :]

    def feedforward(self, params: RobotParams, t: npt.ArrayLike | None = None) -> Feedforward:
        """Open-loop inputs and body angle along the plan from the flatness map (4.1).

        Parameters
        ----------
        params : RobotParams
            The model to invert.
        t : float or array_like, shape (n,), optional
            Finite times [s]; default 2001 points over the motion widened by 5 % of its
            duration on each side.

        Raises
        ------
        TypeError
            ``params`` is not a ``RobotParams`` instance, ``t`` not real numbers.
        ValueError
            ``t`` is non-finite or not a scalar or 1-D.
        """
        from . import flatness
        from .params import RobotParams

        if not isinstance(params, RobotParams):
            what = (
                f"the class {params.__name__} (an instance is needed)"
                if isinstance(params, type)
                else type(params).__name__
            )
            raise TypeError(f"params must be a RobotParams, got {what}")
        if t is None:
            span = self.t1 - self.t0
            t = np.linspace(self.t0 - 0.05 * span, self.t1 + 0.05 * span, 2001)
        tv = real_array("t", t, what="times [s]")
        if tv.ndim > 1:
            raise ValueError(f"t must be a scalar or a 1-D array, got shape {tv.shape}")
        tv = tv.reshape(-1)
        derivs = self.eval(tv, order=4)
        theta, f1, f2, torque = flatness.feedforward_from_flat(params, derivs)
        return Feedforward(t=tv, theta=theta, phi=derivs[:, 0, 2] - theta, F1=f1, F2=f2, T=torque)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python description (``breaks`` and ``coeffs`` as nested lists)."""
        assert self.start is not None and self.goal is not None
        return {
            "breaks": self.breaks.tolist(),
            "coeffs": self.coeffs.tolist(),
            "start": self.start.tolist(),
            "goal": self.goal.tolist(),
        }


@dataclasses.dataclass(frozen=True)
class Feedforward:
    """Open-loop quantities along a plan (flatness map (4.1)); all arrays shape (n,).

    ``t`` [s], ``theta`` body angle [rad], ``phi = theta2 - theta`` arm deflection [rad],
    ``F1``, ``F2`` [N], ``T`` [N·m].
    """

    t: FloatArray
    theta: FloatArray
    phi: FloatArray
    F1: FloatArray
    F2: FloatArray
    T: FloatArray

    def peaks(self) -> dict[str, float]:
        """Largest absolute value of each input and of the deflection."""
        return {
            "F1": float(np.max(np.abs(self.F1))),
            "F2": float(np.max(np.abs(self.F2))),
            "T": float(np.max(np.abs(self.T))),
            "phi": float(np.max(np.abs(self.phi))),
        }


def _powi(x: FloatArray, n: int) -> FloatArray:
    """``x**n`` by binary powering, the rounding of the Rust core's ``f64::powi``."""
    r = np.ones_like(x)
    while n:
        if n & 1:
            r = r * x
        n >>= 1
        if n:
            x = x * x
    return r


def _point(name: str, value: Any) -> FloatArray:
    return real_array(name, value, (3,), what="3 real numbers (xB [m], yB [m], theta2 [rad])")


def _time(name: str, value: Any) -> float:
    v = check_real(name, value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def _legs(points: FloatArray, step: FloatArray, names: str) -> FloatArray:
    """Coefficients ``(k - 1, 3, step.size)`` of rest-to-rest legs between consecutive points."""
    e0 = np.eye(1, step.size)[0]
    with np.errstate(over="ignore", invalid="ignore"):
        legs = [
            points[k][:, None] * e0 + (points[k + 1] - points[k])[:, None] * step[None, :]
            for k in range(points.shape[0] - 1)
        ]
        out = np.stack(legs)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{names} are too far apart: the plan's coefficients overflow")
    return out


def rest_to_rest(
    start: Sequence[float] | npt.ArrayLike = (0.5, 0.5, math.pi / 4),
    goal: Sequence[float] | npt.ArrayLike = (1.5, 1.5, math.pi / 4),
    t0: float = 10.0,
    t1: float = 30.0,
    *,
    profile: Profile = "paper",
) -> Trajectory:
    """A rest-to-rest motion of the flat outputs (paper, Section 5).

    Each flat output moves as ``start + (goal - start) * p(g)``, ``g = (t - t0)/(t1 - t0)``,
    with the step ``p`` of ``profile`` (see the module docstring).

    Parameters
    ----------
    start, goal : sequence of 3 floats
        ``(xB [m], yB [m], theta2 [rad])`` held before ``t0`` and after ``t1``.
    t0, t1 : float
        Start and end of the motion [s]; ``t1 > t0``.
    profile : {"paper", "symmetric"}
        ``"paper"``: the paper's degree-10 step, ``p'(g) = 1260 g^4 (1 - g)^5`` (default);
        ``"symmetric"``: the least-degree step of degree 9, ``p'(g) = 630 g^4 (1 - g)^4``.

    Raises
    ------
    TypeError
        An argument is not of the right kind (numbers, a string for ``profile``).
    ValueError
        Wrong shape, non-finite values, ``t1 <= t0`` or an unknown ``profile``.
    """
    step = _step(profile)
    a = _point("start", start)
    b = _point("goal", goal)
    t0f, t1f = _time("t0", t0), _time("t1", t1)
    if not t1f > t0f:
        raise ValueError(f"t1 must be > t0, got t0={t0f}, t1={t1f}")
    coeffs = _legs(np.stack([a, b]), step, "start and goal")
    return Trajectory(np.array([t0f, t1f]), coeffs, start=a, goal=b)


def waypoints(
    points: Sequence[Sequence[float]] | npt.ArrayLike,
    times: Sequence[float] | npt.ArrayLike,
    *,
    profile: Profile = "paper",
) -> Trajectory:
    """A tour through waypoints, coming to rest at each one.

    Parameters
    ----------
    points : array_like, shape (k, 3)
        Waypoints ``(xB [m], yB [m], theta2 [rad])``, ``k >= 2``.
    times : array_like, shape (k,)
        Strictly increasing arrival times [s]; the plan rests at ``points[0]`` before
        ``times[0]`` and moves rest-to-rest between consecutive points.
    profile : {"paper", "symmetric"}
        The step of every leg, as in :func:`rest_to_rest`.

    Raises
    ------
    TypeError
        An argument is not of the right kind.
    ValueError
        Wrong shapes, non-finite values, times not increasing or an unknown ``profile``.
    """
    step = _step(profile)
    pts = real_array("points", points, finite=False, what="waypoints (k, 3) of real numbers")
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
        raise ValueError(f"points must have shape (k, 3) with k >= 2, got {pts.shape}")
    tms = real_array("times", times, finite=False, what="arrival times [s]")
    if tms.shape != (pts.shape[0],):
        raise ValueError(f"times must have shape ({pts.shape[0]},), one per point, got {tms.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    if not np.all(np.isfinite(tms)):
        raise ValueError("times must be finite")
    if not np.all(np.diff(tms) > 0):
        raise ValueError("times must be strictly increasing")
    return Trajectory(tms, _legs(pts, step, "points"), start=pts[0], goal=pts[-1])


def feedforward(
    traj: Trajectory, params: RobotParams, t: npt.ArrayLike | None = None
) -> Feedforward:
    """Open-loop inputs and deflection along ``traj``: the same as ``traj.feedforward(params, t)``.

    Parameters
    ----------
    traj : Trajectory
        The plan of the flat outputs.
    params : RobotParams
        The model to invert (flatness map (4.1)).
    t : array_like, shape (n,), optional
        Times [s]; by default 2001 points over the motion with a 5 % margin on each side.

    Returns
    -------
    Feedforward
        ``theta``, ``phi`` [rad], ``F1``, ``F2`` [N], ``T`` [N·m] at ``t``; ``.peaks()`` gives
        the largest magnitudes, a quick check of whether a maneuver asks too much.
    """
    if not isinstance(traj, Trajectory):
        what = (
            f"the class {traj.__name__} (an instance is needed)"
            if isinstance(traj, type)
            else type(traj).__name__
        )
        raise TypeError(f"traj must be a Trajectory, got {what}")
    return traj.feedforward(params, t)


def through(
    points: Sequence[Sequence[float]] | npt.ArrayLike,
    times: Sequence[float] | npt.ArrayLike,
    *,
    velocities: Sequence[Sequence[float]] | npt.ArrayLike | None = None,
) -> Trajectory:
    """A smooth plan through every waypoint, at rest only at the first and the last.

    The flat outputs follow scipy's degree-9 interpolating B-spline with derivatives 1..4 zero
    at both ends; derivatives 0..4 (those the controllers use) are continuous everywhere,
    including at ``times[0]`` and ``times[-1]``, where the plan joins its resting start and goal.
    Each segment ``[times[k], times[k+1]]`` becomes one polynomial of degree 9 in the
    normalised time (10 coefficients).

    Parameters
    ----------
    points : array_like, shape (k, 3)
        Waypoints ``(xB [m], yB [m], theta2 [rad])``, ``k >= 2``.
    times : array_like, shape (k,)
        Strictly increasing passing times [s]; the plan rests at ``points[0]`` before
        ``times[0]`` and at ``points[-1]`` after ``times[-1]``.
    velocities : array_like, shape (k - 2, 3), optional
        Rates ``(xB_dot [m/s], yB_dot [m/s], theta2_dot [rad/s])`` at the interior points. By
        default they are free (the spline's own, C8 at the interior points); when given, each
        interior knot is doubled and the plan is C7 there.

    Returns
    -------
    Trajectory
        ``breaks = times``, ``coeffs`` of shape ``(k - 1, 3, 10)``.

    Raises
    ------
    ImportError
        scipy is not installed (extras ``mc``, ``interop`` or ``test``).
    TypeError
        An argument is not real numbers.
    ValueError
        Wrong shapes, fewer than 2 points, non-finite values or times not strictly increasing.

    Examples
    --------
    >>> traj = through([(0, 0, 0), (1, 0.5, 0.8), (2, 0, 0)], [0.0, 4.0, 8.0])
    >>> traj.eval(4.0, order=1)[0].round(12).tolist()
    [1.0, 0.5, 0.8]
    """
    from . import _through

    pts, tms, vel = _through.check_inputs(points, times, velocities)
    spl = _through.spline(pts, tms, vel)
    coeffs = _through.normalised_coeffs(spl, tms)
    return Trajectory(tms, coeffs, start=pts[0], goal=pts[-1])


def time_scaled(
    traj: Trajectory,
    params: RobotParams,
    limit: Sequence[float],
    max_deflection: float | None = None,
) -> Trajectory:
    """The same path, slowed (or sped up) uniformly to the shortest admissible duration.

    The plan's breaks ``b`` become ``t0 + s (b - t0)`` with the smallest factor ``s`` for which
    the feedforward (4.1) along the scaled plan keeps ``|F1| <= F1max``, ``|F2| <= F2max``,
    ``|T| <= Tmax`` and, if given, ``|theta2 - theta| <= max_deflection``. The inputs do not scale
    as a single power of ``s`` (``T`` has fourth derivatives, ``F1``, ``F2`` squared rates), so
    ``s`` is found by bisection (relative width 1e-10) on the exact feedforward, sampled at 2001
    points per segment; the result's largest peak-to-limit ratio is 1 within that tolerance.
    Feasibility is assumed to grow with the duration (true when, as here, there is no gravity
    and every term vanishes as the motion slows).

    Parameters
    ----------
    traj : Trajectory
        The plan to rescale (start time ``t0`` kept).
    params : RobotParams
        The model whose feedforward must meet the limits.
    limit : sequence of 3 floats
        ``(F1max [N], F2max [N], Tmax [N·m])``, each > 0 (``math.inf``: no limit).
    max_deflection : float, optional
        Largest arm deflection ``|phi|`` [rad], > 0.

    Returns
    -------
    Trajectory
        The rescaled plan: same start, goal, coefficients and path.

    Raises
    ------
    TypeError
        ``traj`` or ``params`` of the wrong kind, limits not numbers.
    ValueError
        A limit is not > 0, all are infinite, ``traj`` does not move, or no duration up to a
        million times the plan's (or down to a millionth) meets the limits.
    """
    from . import _time_scaling

    return _time_scaling.time_scaled(traj, params, limit, max_deflection)
