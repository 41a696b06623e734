"""Tracking and effort metrics, with one definition used everywhere they are reported.

With ``e(t) = (xB - xB*, yB - yB*, theta2 - theta2*)`` the flat-output error and
``u = (F1, F2, T)``:

- ``rms_error`` = sqrt(mean over the time grid of |e|²); ``max_error`` = max |e|;
  ``final_error`` = |e(t_final)| (Euclidean norms) [mixed m / rad];
- ``effort_l2`` = sqrt(∫ |u|² dt) by the trapezoid rule on the grid;
  ``effort_peak`` = max over t of max(|F1|, |F2|, |T|);
- ``max_deflection`` = max |theta2 - theta| [rad];
- ``diverged``: the state became non-finite or left the bound before ``t_final``;
  ``t_diverged`` [s] when it did (NaN otherwise);
- ``t_settle_theta2`` [s] = the first grid time after which |theta2 - theta2*| <= ``settle_band``
  at every grid point up to ``t_final``: the time of the grid point following the last point
  where |theta2 - theta2*| > ``settle_band`` (0.0 if never outside), ``+inf`` if
  |theta2 - theta2*| > ``settle_band`` at ``t_final`` (not settled within the horizon).
  ``settle_band`` [rad] is finite and > 0, default :data:`SETTLE_BAND` = 0.01 rad. The band is
  absolute on purpose, so that an optimiser cannot widen it: the study report's
  ``settling_time_theta2`` (``ppr_rs.report``) instead uses a band relative to the run's own
  peak error, ``max(settle_fraction * max|e|, settle_floor)``, and ``None`` when not settled.

For a diverged run every metric but ``diverged`` and ``t_diverged`` is NaN (undefined over the
horizon).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._checks import check_instance, check_positive
from .result import SimResult

__all__ = ["METRIC_NAMES", "SETTLE_BAND", "check_settle_band", "compute"]

#: Default band of ``t_settle_theta2`` on |theta2 - theta2*| [rad].
SETTLE_BAND = 0.01

#: Metric names, in the order the core returns them.
METRIC_NAMES: tuple[str, ...] = (
    "rms_error",
    "max_error",
    "final_error",
    "effort_l2",
    "effort_peak",
    "max_deflection",
    "diverged",
    "t_diverged",
    "t_settle_theta2",
)


def check_settle_band(value: object) -> float:
    """``value`` as a settling band [rad]: a finite float > 0.

    Raises
    ------
    TypeError
        Not a real number.
    ValueError
        NaN, infinite or <= 0.
    """
    return check_positive("settle_band", value)


def compute(result: SimResult, settle_band: float = SETTLE_BAND) -> dict[str, float | bool]:
    """The metrics of one simulation, on its recorded grid (use ``record_every=1`` for the
    definitions above to match ``monte_carlo`` exactly).

    Parameters
    ----------
    result : SimResult
        The run.
    settle_band : float
        Band of ``t_settle_theta2`` on |theta2 - theta2*| [rad], finite and > 0.

    Returns
    -------
    dict
        Every name of :data:`METRIC_NAMES`, floats but ``diverged`` (bool).

    Raises
    ------
    TypeError
        ``result`` is not a ``SimResult``, or ``settle_band`` is not a real number.
    ValueError
        ``settle_band`` is not finite and > 0.
    """
    check_instance("result", result, SimResult, "a SimResult")
    band = check_settle_band(settle_band)
    if result.status != "ok":
        out: dict[str, float | bool] = {name: float("nan") for name in METRIC_NAMES}
        out["diverged"] = True
        out["t_diverged"] = float("nan") if result.t_diverged is None else float(result.t_diverged)
        return out
    e = np.linalg.norm(result.flat_error, axis=1)
    u2 = np.sum(result.u**2, axis=1)
    return {
        "rms_error": float(np.sqrt(np.mean(e**2))),
        "max_error": float(np.max(e)),
        "final_error": float(e[-1]),
        "effort_l2": float(np.sqrt(_trapezoid(u2, result.t))),
        "effort_peak": float(np.max(np.abs(result.u))),
        "max_deflection": float(np.max(np.abs(result.phi))),
        "diverged": False,
        "t_diverged": float("nan"),
        "t_settle_theta2": _settling_time(result, band),
    }


def _settling_time(result: SimResult, band: float) -> float:
    """``t_settle_theta2`` [s] of a run that did not diverge, on its recorded grid."""
    outside = np.flatnonzero(np.abs(result.flat_error[:, 2]) > band)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == len(result) - 1:
        return float("inf")
    return float(result.t[last + 1])


def _trapezoid(y: npt.NDArray[np.float64], t: npt.NDArray[np.float64]) -> float:
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))
