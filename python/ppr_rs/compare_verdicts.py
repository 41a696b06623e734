"""The two controllers' fronts of one objective pair compared: matched performance, who needs
less effort where, and the paper's effort claim.

:func:`matched` gives each controller's least effort at the performance of a reference point
(the best point of either front, the default gains of either controller), :func:`compare_pair`
where each front needs less effort and the point-by-point dominance, :func:`effort_claim` the
verdict on the paper's "almost twice the effort". The arithmetic is :mod:`ppr_rs.compare_fronts`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .claims import DEFAULT_THRESHOLDS, FAILS, HOLDS, INCONCLUSIVE
from .compare_fronts import (
    dominance_counts,
    envelope_intervals,
    least_effort_at,
    ratio_curve,
    ratio_summary,
)
from .study import LABELS, fmt

__all__ = ["KINDS", "compare_pair", "effort_claim", "matched"]

#: The two controllers, PBC first (the denominator of every ratio).
KINDS: tuple[str, str] = ("pbc", "flatness")
_KINDS = KINDS
Points = tuple[Sequence[float], Sequence[float]]


def _at(front: Points, target: float) -> dict[str, Any] | None:
    hit = least_effort_at(front[0], front[1], target)
    if hit is None:
        return None
    effort, j = hit
    return {"effort": effort, "perf": float(front[1][j]), "index": j}


def matched(
    fronts: Mapping[str, Points],
    defaults: Mapping[str, tuple[float, float] | None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Each controller's least effort at the performance of a reference point of one of them.

    The fronts are read as step functions (:func:`ppr_rs.compare_fronts.least_effort_at`: the
    least effort among the points whose performance is at most the target).

    Parameters
    ----------
    fronts : mapping
        ``{"pbc": (effort, perf), "flatness": (effort, perf)}``.
    defaults : mapping, optional
        ``{kind: (effort, perf)}`` of each controller's default gains (or None), for the
        targets ``default_<kind>``.

    Returns
    -------
    dict
        By target, ``best_pbc`` and ``best_flatness`` (the least performance value on that
        front) then ``default_pbc`` and ``default_flatness``: ``target`` (None when the
        reference point does not exist), ``pbc`` and ``flatness`` (``effort``, ``perf`` and
        ``index`` of the point giving the least effort, or None when that front does not reach
        the target), ``ratio`` = flatness / PBC effort (None when either is missing or PBC's
        effort is 0) and ``reason`` (why there is no ratio; ``""`` otherwise).
    """
    out: dict[str, dict[str, Any]] = {}
    refs: list[tuple[str, str, float | None]] = []
    for kind in _KINDS:
        p = np.asarray(fronts[kind][1], dtype=np.float64)
        e = np.asarray(fronts[kind][0], dtype=np.float64)
        fin = np.isfinite(p) & np.isfinite(e)
        refs.append((f"best_{kind}", kind, float(np.min(p[fin])) if np.any(fin) else None))
    for kind in _KINDS:
        d = None if defaults is None else defaults.get(kind)
        ok = d is not None and math.isfinite(d[0]) and math.isfinite(d[1])
        refs.append((f"default_{kind}", kind, float(d[1]) if ok and d is not None else None))
    for name, ref_kind, target in refs:
        entry: dict[str, Any] = {"target": target, "reference": ref_kind}
        if target is None:
            what = "front is empty" if name.startswith("best") else "default gains have no value"
            entry.update(pbc=None, flatness=None, ratio=None)
            entry["reason"] = f"the {LABELS[ref_kind]} {what}"
            out[name] = entry
            continue
        got = {k: _at(fronts[k], target) for k in _KINDS}
        entry.update(got)
        entry["ratio"] = None
        entry["reason"] = ""
        missing = [k for k in _KINDS if got[k] is None]
        if missing:
            k = missing[0]
            reach = [float(v) for v in fronts[k][1] if math.isfinite(float(v))]
            entry["reason"] = (
                f"the {LABELS[k]} front is empty"
                if not reach
                else f"the {LABELS[k]} front does not reach {fmt(target)} (its best is "
                f"{fmt(min(reach))}): the target is out of its range"
            )
        else:
            gp, gf = got["pbc"], got["flatness"]
            assert gp is not None and gf is not None
            if gp["effort"] > 0:
                entry["ratio"] = gf["effort"] / gp["effort"]
            else:
                entry["reason"] = "the PBC's effort there is 0: no ratio"
        out[name] = entry
    return out


def compare_pair(fronts: Mapping[str, Points]) -> dict[str, Any]:
    """Where each front needs less effort, and point-by-point dominance.

    Returns
    -------
    dict
        ``envelope`` (:func:`ppr_rs.compare_fronts.envelope_intervals`), ``dominance``
        (:func:`ppr_rs.compare_fronts.dominance_counts`) and ``answer``: ``"pbc"`` or
        ``"flatness"`` (that front needs less effort at every performance both reach and reaches
        at least as far), ``"mixed"``, ``"tie"`` or ``"inconclusive"`` (a front is empty);
        ``ratio``: the flatness / PBC least-effort ratio over the common range
        (:func:`ppr_rs.compare_fronts.ratio_summary`; None when a front is empty).
    """
    fr = {k: fronts[k] for k in _KINDS}
    env = envelope_intervals(fr)
    dom = dominance_counts(fr)
    ratio = ratio_summary(
        *ratio_curve(fr["flatness"], fr["pbc"]), band=DEFAULT_THRESHOLDS.effort_ratio_band
    )
    low = env["lower_everywhere"]
    if env["common_from"] is None:
        answer = "inconclusive"
    elif low in _KINDS and (env["only"] is None or env["only"]["name"] == low):
        answer = low
    elif low == "tie" and env["only"] is None:
        answer = "tie"
    else:
        answer = "mixed"
    return {"envelope": env, "dominance": dom, "answer": answer, "ratio": ratio}


def effort_claim(
    matches: Mapping[str, Mapping[str, Any]], over_range: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The paper's claim checked on the two matched-performance ratios of the tracking fronts.

    ``holds`` when both ratios (at the best PBC error and at the best flatness error) lie in
    the claims' band (``ppr_rs.claims.Thresholds.effort_ratio_band``), ``does not hold`` when
    none of those available does, ``inconclusive`` when neither ratio exists or they disagree.
    ``over_range`` (the ``ratio`` of :func:`compare_fronts`, the ratio over every error both
    fronts reach) is reported beside the verdict as ``over_range``.
    """
    lo, hi = DEFAULT_THRESHOLDS.effort_ratio_band
    ratios = {t: matches[t]["ratio"] for t in ("best_pbc", "best_flatness")}
    have = {t: r for t, r in ratios.items() if r is not None}
    inside = {t: lo <= r <= hi for t, r in have.items()}
    crit = (
        f"effort_l2(flatness) / effort_l2(PBC) at matched rms_error lies in [{lo:g}, {hi:g}] "
        "(at the best PBC error and at the best flatness error)"
    )
    reasons = [f"{t}: {matches[t]['reason']}" for t in ratios if ratios[t] is None]
    if not have:
        verdict, why = INCONCLUSIVE, "; ".join(reasons)
    elif all(inside.values()) and len(have) == 2:
        verdict, why = HOLDS, ""
    elif not any(inside.values()):
        verdict, why = FAILS, "; ".join(reasons)
    else:
        verdict = INCONCLUSIVE
        why = "the ratio is in the band at one matched error and not at the other" + (
            "; " + "; ".join(reasons) if reasons else ""
        )
    return {
        "criterion": crit,
        "band": [lo, hi],
        "verdict": verdict,
        "ratios": ratios,
        "reason": why,
        "over_range": None if over_range is None else dict(over_range),
    }
