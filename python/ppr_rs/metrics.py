"""Tracking and effort metrics, with one definition used everywhere they are reported.

With ``e(t) = (xB - xB*, yB - yB*, theta2 - theta2*)`` the flat-output error and
``u = (F1, F2, T)``:

- ``rms_error`` = sqrt(mean over the time grid of |e|²); ``max_error`` = max |e|;
  ``final_error`` = |e(t_final)| (Euclidean norms) [mixed m / rad];
- ``effort_l2`` = sqrt(∫ |u|² dt) by the trapezoid rule on the grid;
  ``effort_peak`` = max over t of max(|F1|, |F2|, |T|);
- ``max_deflection`` = max |theta2 - theta| [rad];
- ``diverged``: the state became non-finite or left the bound before ``t_final``.

For a diverged run every metric but ``diverged`` and ``t_diverged`` is NaN (undefined over the
horizon).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._checks import check_instance
from .result import SimResult

__all__ = ["METRIC_NAMES", "compute"]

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
)


def compute(result: SimResult) -> dict[str, float | bool]:
    """The metrics of one simulation, on its recorded grid (use ``record_every=1`` for the
    definitions above to match ``monte_carlo`` exactly).

    Raises
    ------
    TypeError
        ``result`` is not a ``SimResult``.
    """
    check_instance("result", result, SimResult, "a SimResult")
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
    }


def _trapezoid(y: npt.NDArray[np.float64], t: npt.NDArray[np.float64]) -> float:
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))
