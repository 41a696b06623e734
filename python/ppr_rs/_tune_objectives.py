"""Objectives and constraints of ``ppr_rs.tune``: a metric and its statistic over the samples.

An objective (or a constraint key) is a metric name of ``ppr_rs.metrics.METRIC_NAMES``
(``t_diverged`` excepted), optionally prefixed by its statistic over the samples: ``"mean:"``
(default), ``"p95:"`` (95th percentile, linear interpolation) or ``"max:"``. ``diverged`` counts
0 or 1 per sample, so ``"mean:diverged"`` is the divergence rate and ``{"max:diverged": 0}`` as a
constraint asks that no sample diverges. A diverged sample counts ``+inf`` in every other metric,
so a statistic that depends on it is ``+inf``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_real
from .metrics import METRIC_NAMES

__all__ = ["STATISTICS", "Objective", "parse_constraints", "parse_objectives"]

FloatArray = npt.NDArray[np.float64]

#: Statistics over the samples an objective may use.
STATISTICS: tuple[str, ...] = ("mean", "p95", "max")


def _metric_names() -> tuple[str, ...]:
    return tuple(m for m in METRIC_NAMES if m != "t_diverged")


class Objective:
    """A parsed objective: ``key`` (as given), ``stat`` and ``metric``."""

    __slots__ = ("key", "metric", "stat")

    def __init__(self, key: str, stat: str, metric: str) -> None:
        self.key = key
        self.stat = stat
        self.metric = metric

    def __repr__(self) -> str:
        return f"Objective({self.stat}:{self.metric})"

    @classmethod
    def parse(cls, field: str, key: Any) -> Objective:
        """Parse ``"[stat:]metric"``; ValueError/TypeError naming ``field``."""
        if not isinstance(key, str):
            raise TypeError(f"{field}: an objective is a metric name (str), got {key!r}")
        stat, sep, metric = key.partition(":")
        if not sep:
            stat, metric = "mean", key
        if stat not in STATISTICS:
            raise ValueError(
                f"{field}: unknown statistic prefix {stat!r} in {key!r}; use one of "
                + ", ".join(f"'{s}:'" for s in STATISTICS)
            )
        names = _metric_names()
        if metric not in names:
            raise ValueError(
                f"{field}: unknown metric {metric!r} in {key!r}; valid metrics: " + ", ".join(names)
            )
        return cls(key, stat, metric)

    def values(self, metrics: Mapping[str, npt.NDArray[Any]], k: int, n: int) -> FloatArray:
        """The statistic of each of ``k`` trials whose ``n`` samples follow one another in
        ``metrics`` (arrays of shape (k * n,)): shape (k,)."""
        raw = np.asarray(metrics[self.metric], dtype=np.float64).reshape(k, n)
        if self.metric != "diverged":
            diverged = np.asarray(metrics["diverged"], dtype=bool).reshape(k, n)
            raw = np.where(diverged | np.isnan(raw), np.inf, raw)
        return np.array([statistic(row, self.stat) for row in raw])


def statistic(values: FloatArray, stat: str) -> float:
    """``mean``, ``p95`` (linear interpolation) or ``max`` of ``values``; ``+inf`` when an
    infinite value takes part (``p95`` interpolating towards an infinite sample included)."""
    if stat == "max":
        return float(np.max(values))
    if stat == "mean":
        return float(np.inf) if np.isinf(values).any() else float(np.mean(values))
    v = np.sort(values)
    pos = 0.95 * (v.size - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, v.size - 1)
    w = pos - lo
    if math.isinf(v[lo]) or (w > 0.0 and math.isinf(v[hi])):
        return float(np.inf)
    return float(v[lo] + (v[hi] - v[lo]) * w)


def parse_objectives(objectives: Any) -> tuple[Objective, ...]:
    """Parse ``tune``'s ``objectives``: a str or a non-empty sequence of distinct strs."""
    if isinstance(objectives, str):
        objectives = (objectives,)
    if not isinstance(objectives, Sequence) or len(objectives) == 0:
        raise ValueError(
            f"objectives must be a metric name or a non-empty sequence of them, got {objectives!r}"
        )
    out = tuple(Objective.parse("objectives", key) for key in objectives)
    seen = [(o.stat, o.metric) for o in out]
    if len(set(seen)) != len(seen):
        raise ValueError(f"objectives: the same objective is given twice in {list(objectives)}")
    return out


def parse_constraints(constraints: Any) -> tuple[tuple[Objective, float], ...]:
    """Parse ``tune``'s ``constraints``: a mapping ``{objective key: upper bound}``."""
    if constraints is None:
        return ()
    if not isinstance(constraints, Mapping):
        raise TypeError(
            "constraints must be a dict from a metric (optionally 'mean:', 'p95:' or 'max:' "
            f"prefixed) to its upper bound, got {type(constraints).__name__}"
        )
    out = []
    for key, bound in constraints.items():
        obj = Objective.parse("constraints", key)
        b = check_real(f"constraints[{key!r}]", bound)
        if math.isnan(b):
            raise ValueError(f"constraints[{key!r}]: the bound must be a number, got nan")
        out.append((obj, b))
    return tuple(out)
