"""Pareto fronts of effort against performance, and how two of them compare.

A front is a set of points ``(effort, perf)`` where both are to be minimised: ``effort`` is a
control effort (``effort_l2`` [N·s^0.5] in the comparison study) and ``perf`` a performance
measure (``rms_error`` [m, rad] or ``t_settle_theta2`` [s]). Pure NumPy; no optimisation here.

Matched performance reads a front as a step function: the least effort the front needs to reach
a performance ``target`` is the least effort among its points with ``perf <= target`` (no
interpolation between points: a point between two tuned points was not measured). A target
below the front's best performance is out of its range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "TIE_RTOL",
    "dominance_counts",
    "envelope_intervals",
    "front_summary",
    "least_effort_at",
    "non_dominated",
    "pareto_arrays",
    "ratio_curve",
    "ratio_summary",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Relative difference below which two efforts count as equal in :func:`envelope_intervals`.
TIE_RTOL = 1e-9


def _pair(effort: npt.ArrayLike, perf: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    e = np.asarray(effort, dtype=np.float64).reshape(-1)
    p = np.asarray(perf, dtype=np.float64).reshape(-1)
    if e.shape != p.shape:
        raise ValueError(f"effort and perf must have the same length, got {e.size} and {p.size}")
    return e, p


def _two_finite_fronts(
    fronts: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]],
) -> tuple[list[str], dict[str, tuple[FloatArray, FloatArray]]]:
    """The names of exactly two fronts and each front's finite points ``(effort, perf)``."""
    if len(fronts) != 2:
        raise ValueError(f"fronts must hold exactly two fronts, got {len(fronts)}")
    names = list(fronts)
    arr = {}
    for k in names:
        e, p = _pair(*fronts[k])
        fin = np.isfinite(e) & np.isfinite(p)
        arr[k] = (e[fin], p[fin])
    return names, arr


def non_dominated(effort: npt.ArrayLike, perf: npt.ArrayLike) -> BoolArray:
    """Which points are finite and dominated by no other point (both coordinates minimised).

    Parameters
    ----------
    effort, perf : array_like, shape (k,)
        The two objectives of each point.

    Returns
    -------
    ndarray of bool, shape (k,)
        True where the point is finite and no finite point is ``<=`` in both coordinates and
        ``<`` in one. Identical points are all kept.
    """
    e, p = _pair(effort, perf)
    fin: BoolArray = np.isfinite(e) & np.isfinite(p)
    keep: BoolArray = fin.copy()
    for i in np.flatnonzero(fin):
        le = fin & (e <= e[i]) & (p <= p[i])
        lt = (e < e[i]) | (p < p[i])
        if np.any(le & lt):
            keep[i] = False
    return keep


def pareto_arrays(
    effort: npt.ArrayLike, perf: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.intp]]:
    """The non-dominated points sorted by ``perf`` (then effort), with their indices.

    Returns
    -------
    effort, perf : ndarray, shape (m,)
        The front, ``perf`` ascending (so ``effort`` descending).
    index : ndarray of int, shape (m,)
        Positions of those points in the input.
    """
    e, p = _pair(effort, perf)
    idx = np.flatnonzero(non_dominated(e, p))
    idx = idx[np.lexsort((e[idx], p[idx]))]
    return e[idx], p[idx], idx


def least_effort_at(
    effort: npt.ArrayLike, perf: npt.ArrayLike, target: float
) -> tuple[float, int] | None:
    """The least effort among the points whose ``perf`` is at most ``target``.

    Parameters
    ----------
    effort, perf : array_like, shape (k,)
        The points (non-finite ones are ignored).
    target : float
        The performance to reach (same unit as ``perf``).

    Returns
    -------
    (effort, index) or None
        The least effort and the position of its point (the first on a tie); None when no
        finite point reaches ``target`` (it is below the front's best performance).
    """
    e, p = _pair(effort, perf)
    ok = np.isfinite(e) & np.isfinite(p) & (p <= target)
    if not np.any(ok):
        return None
    cand = np.flatnonzero(ok)
    j = int(cand[np.argmin(e[cand])])
    return float(e[j]), j


def _step(e: FloatArray, p: FloatArray, x: float) -> float:
    ok = p <= x
    return float(np.min(e[ok])) if np.any(ok) else math.inf


def envelope_intervals(
    fronts: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]],
) -> dict[str, Any]:
    """Where each of two fronts needs less effort, as intervals of performance.

    Each front is read as the step function ``E(x)`` = least effort among its points with
    ``perf <= x`` (:func:`least_effort_at`). Over performances both fronts reach (``x`` at
    least the worse of the two best performances) the two functions are compared on every
    interval between consecutive breakpoints (the points' ``perf`` values).

    Parameters
    ----------
    fronts : dict
        Exactly two entries ``name: (effort, perf)``.

    Returns
    -------
    dict
        ``common_from``: the lowest performance both reach (None when a front is empty);
        ``only``: ``{"name", "from", "to"}`` when one front alone reaches the performances in
        ``[from, to)`` (None otherwise); ``intervals``: a list of ``{"from", "to", "lower"}``
        with ``lower`` a front name or ``"tie"`` (efforts within :data:`TIE_RTOL`), adjacent
        intervals with the same ``lower`` merged, the last one open (``to`` None);
        ``shares``: for each name and ``"tie"``, the fraction of the closed part of the common
        range (from ``common_from`` to the last breakpoint) where it is lower, measured on a
        log scale when every breakpoint is > 0 (None when that part is empty), and
        ``shares_scale``, ``"log"`` or ``"linear"``;
        ``lower_everywhere``: the name that needs less effort on every interval (ties
        allowed, at least one interval strictly lower), ``"tie"`` or None (mixed or no
        common range).
    """
    names, arr = _two_finite_fronts(fronts)
    out: dict[str, Any] = {
        "common_from": None,
        "only": None,
        "intervals": [],
        "shares": None,
        "shares_scale": None,
        "lower_everywhere": None,
    }
    if any(arr[k][0].size == 0 for k in names):
        return out
    best = {k: float(np.min(arr[k][1])) for k in names}
    start = max(best.values())
    out["common_from"] = start
    a, b = names
    if best[a] != best[b]:
        first = a if best[a] < best[b] else b
        out["only"] = {"name": first, "from": best[first], "to": start}
    cuts = np.unique(np.concatenate([arr[a][1], arr[b][1]]))
    cuts = cuts[cuts >= start]
    intervals: list[dict[str, Any]] = []
    for i, x in enumerate(cuts):
        ea, eb = _step(*arr[a], float(x)), _step(*arr[b], float(x))
        if abs(ea - eb) <= TIE_RTOL * max(abs(ea), abs(eb)):
            lower = "tie"
        else:
            lower = a if ea < eb else b
        to = float(cuts[i + 1]) if i + 1 < cuts.size else None
        if intervals and intervals[-1]["lower"] == lower:
            intervals[-1]["to"] = to
        else:
            intervals.append({"from": float(x), "to": to, "lower": lower})
    out["intervals"] = intervals
    out["shares"] = _shares(intervals, names)
    out["shares_scale"] = "log" if all(iv["from"] > 0 for iv in intervals) else "linear"
    lowers = {iv["lower"] for iv in intervals}
    if lowers == {"tie"}:
        out["lower_everywhere"] = "tie"
    elif len(lowers - {"tie"}) == 1:
        out["lower_everywhere"] = next(iter(lowers - {"tie"}))
    return out


def _shares(intervals: list[dict[str, Any]], names: list[str]) -> dict[str, float] | None:
    closed = [iv for iv in intervals if iv["to"] is not None]
    if not closed:
        return None
    log = all(iv["from"] > 0 for iv in closed)

    def width(iv: dict[str, Any]) -> float:
        a, b = float(iv["from"]), float(iv["to"])
        return math.log(b / a) if log else b - a

    total = sum(width(iv) for iv in closed)
    if not total > 0:
        return None
    out = {k: 0.0 for k in (*names, "tie")}
    for iv in closed:
        out[iv["lower"]] += width(iv) / total
    return out


def ratio_curve(
    num: tuple[npt.ArrayLike, npt.ArrayLike], den: tuple[npt.ArrayLike, npt.ArrayLike]
) -> tuple[FloatArray, FloatArray]:
    """The ratio of two fronts' least efforts at matched performance, as a step function.

    Parameters
    ----------
    num, den : (effort, perf)
        The fronts (the ratio is ``E_num(x) / E_den(x)``, each the least effort reaching
        ``x``, :func:`least_effort_at`).

    Returns
    -------
    x : ndarray, shape (m,)
        The breakpoints from the lowest performance both reach, ascending; the ratio holds on
        ``[x[i], x[i + 1])`` (the last value from ``x[-1]`` on).
    ratio : ndarray, shape (m,)
        ``E_num / E_den`` there (inf where ``E_den`` is 0). Empty when a front is empty.
    """
    en, pn = _pair(*num)
    ed, pd = _pair(*den)
    fn, fd = np.isfinite(en) & np.isfinite(pn), np.isfinite(ed) & np.isfinite(pd)
    en, pn, ed, pd = en[fn], pn[fn], ed[fd], pd[fd]
    if en.size == 0 or ed.size == 0:
        return np.zeros(0), np.zeros(0)
    start = max(float(np.min(pn)), float(np.min(pd)))
    x = np.unique(np.concatenate([pn, pd]))
    x = x[x >= start]
    with np.errstate(divide="ignore"):
        r = np.array(
            [np.divide(_step(en, pn, float(v)), _step(ed, pd, float(v))) for v in x],
            dtype=np.float64,
        )
    return x.astype(np.float64), r.astype(np.float64)


def ratio_summary(
    x: npt.ArrayLike, ratio: npt.ArrayLike, band: tuple[float, float] | None = None
) -> dict[str, Any] | None:
    """Minimum, maximum and median of a step-function ratio over its closed range.

    Parameters
    ----------
    x, ratio : array_like, shape (m,)
        As returned by :func:`ratio_curve`: ``ratio[i]`` holds on ``[x[i], x[i + 1])``.
    band : (float, float), optional
        A closed interval of ratios; its share of the range is ``in_band``.

    Returns
    -------
    dict or None
        ``min``, ``max`` and ``median`` over ``[x[0], x[-1])``, the median weighted by the
        width of each interval (on a log scale when ``x[0] > 0``, linear otherwise), and
        ``below_one``, the fraction of that range where the ratio is below 1 (and ``in_band``
        the fraction where it lies in ``band``); with a single breakpoint, its value for
        ``min``, ``max`` and ``median`` and 0 or 1 for the fractions. None when ``x`` is empty.
    """
    xs = np.asarray(x, dtype=np.float64).reshape(-1)
    rs = np.asarray(ratio, dtype=np.float64).reshape(-1)
    if xs.size == 0:
        return None
    if xs.size == 1:
        v = float(rs[0])
        one = {"min": v, "max": v, "median": v, "below_one": float(v < 1.0)}
        if band is not None:
            one["in_band"] = float(band[0] <= v <= band[1])
        return one
    w = np.log(xs[1:] / xs[:-1]) if xs[0] > 0 else np.diff(xs)
    r = rs[:-1]
    order = np.argsort(r, kind="stable")
    cum = np.cumsum(w[order])
    med = float(r[order][int(np.searchsorted(cum, 0.5 * cum[-1]))])
    out: dict[str, Any] = {
        "min": float(np.min(r)),
        "max": float(np.max(r)),
        "median": med,
        "below_one": float(np.sum(w[r < 1.0]) / np.sum(w)),
    }
    if band is not None:
        inside = (r >= band[0]) & (r <= band[1])
        out["in_band"] = float(np.sum(w[inside]) / np.sum(w))
    return out


def dominance_counts(
    fronts: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike]],
) -> dict[str, dict[str, int]]:
    """Point-by-point dominance between two fronts.

    Returns
    -------
    dict
        For each front ``name``: ``points`` (finite points), ``dominated`` (how many of them a
        point of the other front dominates: ``<=`` in both objectives and ``<`` in one).
    """
    names, arr = _two_finite_fronts(fronts)
    out: dict[str, dict[str, int]] = {}
    for k, other in ((names[0], names[1]), (names[1], names[0])):
        e, p = arr[k]
        eo, po = arr[other]
        n_dom = 0
        for ei, pi in zip(e, p, strict=True):
            le = (eo <= ei) & (po <= pi)
            lt = (eo < ei) | (po < pi)
            n_dom += int(np.any(le & lt))
        out[k] = {"points": int(e.size), "dominated": n_dom}
    return out


def front_summary(effort: Sequence[float], perf: Sequence[float]) -> dict[str, Any]:
    """Size and ranges of a front: ``points``, ``effort`` and ``perf`` ``[min, max]`` (None
    when empty)."""
    e, p = _pair(effort, perf)
    fin = np.isfinite(e) & np.isfinite(p)
    if not np.any(fin):
        return {"points": 0, "effort": None, "perf": None}
    return {
        "points": int(np.sum(fin)),
        "effort": [float(np.min(e[fin])), float(np.max(e[fin]))],
        "perf": [float(np.min(p[fin])), float(np.max(p[fin]))],
    }
