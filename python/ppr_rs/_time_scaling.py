"""Uniform time scaling of a plan to actuator and deflection limits (``plan.time_scaled``).

Scaling by ``s`` maps the plan's breaks ``b`` to ``t0 + s (b - t0)`` and keeps its coefficients
(they are in each segment's normalised time), so the ``d``-th derivative of every flat output is
the original one divided by ``s**d`` at the corresponding time. The feedforward (4.1) mixes
second derivatives, squared first derivatives and (in ``T``) fourth derivatives, so the peaks do
not scale as one power of ``s``: the shortest admissible duration is searched by bisection on the
exact feedforward, evaluated on a fine grid of every segment (each peak refined by a parabola
through the three highest samples).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ._checks import check_instance, check_real

if TYPE_CHECKING:
    from .params import RobotParams
    from .plan import Trajectory

FloatArray = npt.NDArray[np.float64]

#: Grid points per segment on which the feedforward's peaks are taken.
SAMPLES_PER_SEGMENT = 2001

#: Largest and smallest factor the search tries on the plan's duration.
MAX_FACTOR = 1e6
MIN_FACTOR = 1e-6

#: Relative width of the final bracket on the scale factor.
RTOL = 1e-10

LIMIT_NAMES = ("F1", "F2", "T")


def _limits(limit: Any, max_deflection: Any) -> FloatArray:
    """The four limits ``(F1max, F2max, Tmax, phimax)`` (``inf`` where none), validated."""
    if isinstance(limit, (str, bytes)) or not hasattr(limit, "__len__"):
        raise TypeError(
            f"limit must be 3 positive numbers (F1max [N], F2max [N], Tmax [N·m]), "
            f"got {type(limit).__name__}"
        )
    if len(limit) != 3:
        raise ValueError(
            f"limit must be 3 positive numbers (F1max [N], F2max [N], Tmax [N·m]), "
            f"got {len(limit)} value(s)"
        )
    out = np.empty(4)
    for i, (name, value) in enumerate(zip(LIMIT_NAMES, limit, strict=True)):
        v = check_real(f"limit[{i}] ({name}max)", value)
        if not v > 0:
            raise ValueError(f"limit[{i}] ({name}max) must be > 0, got {v}")
        out[i] = v
    if max_deflection is None:
        out[3] = math.inf
    else:
        v = check_real("max_deflection", max_deflection)
        if not v > 0:
            raise ValueError(f"max_deflection must be > 0 [rad], got {v}")
        out[3] = v
    if not np.any(np.isfinite(out)):
        raise ValueError("limit and max_deflection are all infinite: there is nothing to meet")
    return out


def scaled(traj: Trajectory, factor: float) -> Trajectory:
    """``traj`` with its duration multiplied by ``factor`` (start time kept)."""
    from .plan import Trajectory

    breaks = traj.t0 + factor * (traj.breaks - traj.t0)
    return Trajectory(breaks, traj.coeffs, start=traj.start, goal=traj.goal)


class _Peaks:
    """Peak ``|F1|, |F2|, |T|, |phi|`` of ``traj`` scaled by ``s``, from one evaluation."""

    def __init__(self, traj: Trajectory, params: RobotParams) -> None:
        g = np.linspace(0.0, 1.0, SAMPLES_PER_SEGMENT)
        t = (traj.breaks[:-1, None] + np.diff(traj.breaks)[:, None] * g[None, :]).reshape(-1)
        self.t = t
        self.derivs = traj.eval(t, order=4)  # (n, 5, 3) at s = 1
        self.params = params

    def __call__(self, factor: float) -> FloatArray:
        from . import flatness

        powers = factor ** -np.arange(5.0)
        d = self.derivs * powers[None, :, None]
        theta, f1, f2, torque = flatness.feedforward_from_flat(self.params, d)
        phi = d[:, 0, 2] - theta
        return np.array([_peak(np.abs(v)) for v in (f1, f2, torque, phi)])


def _peak(v: FloatArray) -> float:
    """Largest value of the sampled smooth ``v``, refined by a parabola through its top three."""
    i = int(np.argmax(v))
    top = float(v[i])
    if 0 < i < v.size - 1:
        a, b, c = float(v[i - 1]), top, float(v[i + 1])
        curv = a - 2.0 * b + c
        if curv < 0.0:
            top = max(top, b - (c - a) ** 2 / (8.0 * curv))
    return top


def time_scaled(
    traj: Trajectory, params: RobotParams, limit: Any, max_deflection: Any = None
) -> Trajectory:
    """Implementation of :func:`ppr_rs.plan.time_scaled` (documented there)."""
    from .params import RobotParams
    from .plan import Trajectory

    check_instance("traj", traj, Trajectory, "a Trajectory (see ppr_rs.plan)")
    check_instance("params", params, RobotParams, "a RobotParams")
    lim = _limits(limit, max_deflection)
    peaks = _Peaks(traj, params)

    def ratio(factor: float) -> float:
        return float(np.max(peaks(factor) / lim))

    r1 = ratio(1.0)
    if not r1 > 0.0:
        raise ValueError(
            "traj does not move (its feedforward and deflection are zero): every duration "
            "meets the limits"
        )
    lo, hi = 1.0, 1.0
    if r1 > 1.0:
        while ratio(hi) > 1.0:
            lo = hi
            hi *= 2.0
            if hi > MAX_FACTOR:
                raise ValueError(
                    f"no duration up to {MAX_FACTOR:g} times the plan's meets the limits "
                    f"(limit={tuple(lim[:3].tolist())}, max_deflection={max_deflection}); "
                    "they are too small for this path"
                )
    else:
        while ratio(lo) <= 1.0:
            hi = lo
            lo /= 2.0
            if lo < MIN_FACTOR:
                raise ValueError(
                    f"the plan meets the limits even {1 / MIN_FACTOR:g} times faster; "
                    "check the limits' units"
                )
    # ratio(lo) > 1 >= ratio(hi): bisect (geometrically) and keep the admissible end.
    while hi - lo > RTOL * hi:
        mid = math.sqrt(lo * hi)
        if ratio(mid) <= 1.0:
            hi = mid
        else:
            lo = mid
    return scaled(traj, hi)
