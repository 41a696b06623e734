"""Trajectory planning on the flat outputs ``(xB, yB, theta2)``.

A plan is a piecewise polynomial: on segment ``k`` (``breaks[k] <= t < breaks[k+1]``) each flat
output is ``sum_j coeffs[k, i, j] * g**j`` with the normalised time
``g = (t - breaks[k]) / (breaks[k+1] - breaks[k])`` in ``[0, 1]``. Before ``breaks[0]`` the plan
holds its start, after ``breaks[-1]`` its goal, with all derivatives zero. Rust receives exactly
these arrays and evaluates positions and derivatives 0..4 itself.

The rest-to-rest step (paper, Section 5) is the degree-9 polynomial

    p(g) = 126 g^5 - 420 g^6 + 540 g^7 - 315 g^8 + 70 g^9,   p'(g) = 630 g^4 (1 - g)^4,

the unique polynomial of least degree with ``p(0) = 0``, ``p(1) = 1`` and four vanishing
derivatives at both ends. The paper's printed formula is garbled (see ``docs/errata.md``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from .params import RobotParams

__all__ = ["REST_STEP", "Feedforward", "Trajectory", "feedforward", "rest_to_rest", "waypoints"]

FloatArray = npt.NDArray[np.float64]

#: Power-basis coefficients (g^0 .. g^9) of the rest-to-rest step p(g).
REST_STEP: FloatArray = np.array(
    [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0], dtype=np.float64
)

#: Largest number of polynomial coefficients per segment the Rust core accepts.
MAX_COEFFS = 16


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """A piecewise-polynomial plan for the flat outputs ``(xB, yB, theta2)``.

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
        breaks = np.array(self.breaks, dtype=np.float64, copy=True)
        coeffs = np.array(self.coeffs, dtype=np.float64, copy=True)
        if breaks.ndim != 1 or breaks.size < 2:
            raise ValueError(
                f"breaks must be a 1-D array of at least 2 times, got shape {breaks.shape}"
            )
        if not np.all(np.isfinite(breaks)):
            raise ValueError("breaks must be finite")
        if not np.all(np.diff(breaks) > 0):
            raise ValueError("breaks must be strictly increasing (each t1 > t0)")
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
        goal = coeffs[-1].sum(axis=1) if self.goal is None else _point("goal", self.goal)
        for name, arr in (("breaks", breaks), ("coeffs", coeffs), ("start", start), ("goal", goal)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuild through __init__ on unpickling, so the copy is validated and read-only too.
        return (Trajectory, (self.breaks, self.coeffs, self.start, self.goal))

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
            Time(s) [s].
        order : int
            Highest derivative, 0..8.

        Returns
        -------
        ndarray
            Shape ``(order + 1, 3)`` for a scalar ``t`` (row k = k-th derivative of
            ``(xB, yB, theta2)``), or ``(n, order + 1, 3)`` for an array.
        """
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
            raise TypeError("order must be an int")
        if not 0 <= order <= 8:
            raise ValueError(f"order must be in 0..8, got {order}")
        tt = np.asarray(t, dtype=np.float64)
        scalar = tt.ndim == 0
        tv = np.atleast_1d(tt)
        if tv.ndim != 1:
            raise ValueError("t must be a scalar or a 1-D array")
        out = np.zeros((tv.size, order + 1, 3))
        nseg = self.breaks.size - 1
        ncoef = self.coeffs.shape[2]
        before = tv < self.breaks[0]
        after = tv >= self.breaks[-1]
        assert self.start is not None and self.goal is not None
        out[before, 0, :] = self.start
        out[after, 0, :] = self.goal
        inside = ~(before | after) & np.isfinite(tv)
        if np.any(inside):
            ti = tv[inside]
            k = np.clip(np.searchsorted(self.breaks, ti, side="right") - 1, 0, nseg - 1)
            dur = self.breaks[k + 1] - self.breaks[k]
            g = (ti - self.breaks[k]) / dur
            c = self.coeffs[k]  # (m, 3, ncoef)
            res = np.zeros((ti.size, order + 1, 3))
            for d in range(order + 1):
                acc = np.zeros((ti.size, 3))
                # Horner on the d-th derivative coefficients j!/(j-d)! c_j.
                for j in range(ncoef - 1, d - 1, -1):
                    fac = math.perm(j, d)
                    acc = acc * g[:, None] + fac * c[:, :, j]
                res[:, d, :] = acc / dur[:, None] ** d
            out[inside] = res
        out[~np.isfinite(tv)] = np.nan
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
        t : array_like, shape (n,), optional
            Times [s]; default 2001 points over the motion widened by 5 % of its
            duration on each side.
        """
        from . import flatness

        if t is None:
            span = self.t1 - self.t0
            t = np.linspace(self.t0 - 0.05 * span, self.t1 + 0.05 * span, 2001)
        tv = np.asarray(t, dtype=np.float64).reshape(-1)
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


def _point(name: str, value: Any) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must be 3 values (xB, yB, theta2), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _time(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def rest_to_rest(
    start: Sequence[float] | npt.ArrayLike = (0.5, 0.5, math.pi / 4),
    goal: Sequence[float] | npt.ArrayLike = (1.5, 1.5, math.pi / 4),
    t0: float = 10.0,
    t1: float = 30.0,
) -> Trajectory:
    """A rest-to-rest motion of the flat outputs (paper, Section 5).

    Each flat output moves as ``start + (goal - start) * p(g)``, ``g = (t - t0)/(t1 - t0)``,
    with the degree-9 step ``p`` (four vanishing derivatives at both ends).

    Parameters
    ----------
    start, goal : sequence of 3 floats
        ``(xB [m], yB [m], theta2 [rad])`` held before ``t0`` and after ``t1``.
    t0, t1 : float
        Start and end of the motion [s]; ``t1 > t0``.
    """
    a = _point("start", start)
    b = _point("goal", goal)
    t0f, t1f = _time("t0", t0), _time("t1", t1)
    if not t1f > t0f:
        raise ValueError(f"t1 must be > t0, got t0={t0f}, t1={t1f}")
    coeffs = a[:, None] * np.eye(1, REST_STEP.size)[0] + (b - a)[:, None] * REST_STEP[None, :]
    return Trajectory(np.array([t0f, t1f]), coeffs[None, :, :], start=a, goal=b)


def waypoints(
    points: Sequence[Sequence[float]] | npt.ArrayLike, times: Sequence[float] | npt.ArrayLike
) -> Trajectory:
    """A tour through waypoints, coming to rest at each one.

    Parameters
    ----------
    points : array_like, shape (k, 3)
        Waypoints ``(xB [m], yB [m], theta2 [rad])``, ``k >= 2``.
    times : array_like, shape (k,)
        Strictly increasing arrival times [s]; the plan rests at ``points[0]`` before
        ``times[0]`` and moves rest-to-rest between consecutive points.
    """
    pts = np.asarray(points, dtype=np.float64)
    tms = np.asarray(times, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
        raise ValueError(f"points must have shape (k, 3) with k >= 2, got {pts.shape}")
    if tms.shape != (pts.shape[0],):
        raise ValueError(f"times must have shape ({pts.shape[0]},), one per point, got {tms.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    if not np.all(np.isfinite(tms)):
        raise ValueError("times must be finite")
    if not np.all(np.diff(tms) > 0):
        raise ValueError("times must be strictly increasing")
    e0 = np.eye(1, REST_STEP.size)[0]
    coeffs = np.stack(
        [
            pts[k][:, None] * e0 + (pts[k + 1] - pts[k])[:, None] * REST_STEP[None, :]
            for k in range(pts.shape[0] - 1)
        ]
    )
    return Trajectory(tms, coeffs, start=pts[0], goal=pts[-1])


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
        raise TypeError(f"traj must be a Trajectory, got {type(traj).__name__}")
    return traj.feedforward(params, t)
