"""A degree-9 interpolating spline through waypoints, at rest at both ends (``plan.through``).

The spline is scipy's B-spline interpolation of degree 9 with the end conditions "derivatives
1..4 zero" (``make_interp_spline(..., k=9, bc_type=...)``): its knots are the waypoint times,
each interior one simple, so the curve is C8 there. With given interior velocities each interior
knot is doubled (C7) and the extra condition is the velocity there; that linear system is solved
on the same B-spline basis. The result is converted to the per-segment normalised-time power
basis the core takes from the spline's own derivatives at each segment's start (Taylor
coefficients ``s^(j)(t_k) h^j / j!``); ``PPoly.from_spline`` goes through FITPACK, which
supports degrees up to 5 only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import real_array

FloatArray = npt.NDArray[np.float64]

#: Degree of the spline: C4 with four vanishing derivatives at each end needs an odd degree >= 9.
DEGREE = 9

#: Derivatives set to zero at the first and last point.
REST_ORDERS = (1, 2, 3, 4)


def _scipy_interpolate() -> Any:
    try:
        from scipy import interpolate
    except ImportError:
        raise ImportError(
            "plan.through needs scipy: pip install 'ppr_rs[mc]' (or the 'interop' or 'test' extra)"
        ) from None
    return interpolate


def check_inputs(
    points: Any, times: Any, velocities: Any
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Validate and convert the arguments of ``plan.through``."""
    pts = real_array("points", points, finite=False, what="waypoints (k, 3) of real numbers")
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
        raise ValueError(f"points must have shape (k, 3) with k >= 2, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or infinity)")
    tms = real_array("times", times, finite=False, what="passing times [s]")
    if tms.shape != (pts.shape[0],):
        raise ValueError(f"times must have shape ({pts.shape[0]},), one per point, got {tms.shape}")
    if not np.all(np.isfinite(tms)):
        raise ValueError("times must be finite (no NaN or infinity)")
    steps = np.diff(tms)
    if not np.all(steps > 0):
        k = int(np.argmax(~(steps > 0)))
        raise ValueError(
            f"times must be strictly increasing, got times[{k}] = {tms[k]} and "
            f"times[{k + 1}] = {tms[k + 1]}"
        )
    if not np.all(np.isfinite(steps)):
        raise ValueError("times must span less than 1.8e308 s")
    vel = None
    if velocities is not None:
        n_int = pts.shape[0] - 2
        vel = real_array(
            "velocities", velocities, finite=False, what="interior velocities (k - 2, 3)"
        )
        if n_int == 0 and vel.size == 0:
            return pts, tms, None  # two points: no interior rates to give
        if vel.shape != (n_int, 3):
            raise ValueError(
                f"velocities must have shape ({n_int}, 3), one row (xB_dot [m/s], yB_dot [m/s], "
                f"theta2_dot [rad/s]) per interior point, got {vel.shape}"
            )
        if not np.all(np.isfinite(vel)):
            raise ValueError("velocities must be finite (no NaN or infinity)")
    return pts, tms, vel


def spline(points: FloatArray, times: FloatArray, velocities: FloatArray | None) -> Any:
    """The interpolating ``scipy.interpolate.BSpline`` of degree 9 (values of shape (3,))."""
    interp = _scipy_interpolate()
    k = DEGREE
    rest = [(j, np.zeros(3)) for j in REST_ORDERS]
    if velocities is None or velocities.shape[0] == 0:
        return interp.make_interp_spline(times, points, k=k, bc_type=(rest, rest))
    # Hermite conditions at the interior points: a double knot there, one more unknown each.
    interior = times[1:-1]
    knots = np.concatenate(
        [np.full(k + 1, times[0]), np.repeat(interior, 2), np.full(k + 1, times[-1])]
    )
    ncoef = knots.size - k - 1
    basis = interp.BSpline(knots, np.eye(ncoef), k, extrapolate=False)
    rows = [basis(times)]  # values at every point
    rhs = [points]
    for j in REST_ORDERS:
        rows.append(basis(times[[0, -1]], nu=j))
        rhs.append(np.zeros((2, 3)))
    rows.append(basis(interior, nu=1))
    rhs.append(velocities)
    a = np.vstack(rows)
    b = np.vstack(rhs)
    assert a.shape == (ncoef, ncoef)
    try:
        coef = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        raise ValueError("points, times and velocities give a singular interpolation") from None
    return interp.BSpline(knots, coef, k)


def normalised_coeffs(spl: Any, times: FloatArray) -> FloatArray:
    """Coefficients ``(k - 1, 3, 10)`` of ``spl`` in each segment's normalised time."""
    h = np.diff(times)
    start = times[:-1]
    coeffs = np.empty((start.size, 3, DEGREE + 1))
    for j in range(DEGREE + 1):
        with np.errstate(over="ignore", invalid="ignore"):
            coeffs[:, :, j] = spl(start, nu=j) * (h**j / math.factorial(j))[:, None]
    if not np.all(np.isfinite(coeffs)):
        raise ValueError("points or times give a plan whose coefficients overflow")
    return coeffs
