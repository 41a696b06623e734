"""The paper's Section 5 claims, checked against measured numbers with stated thresholds.

:func:`check_claims` takes the per-controller summaries of ``ppr_rs.report.controller_summary``
and gives one verdict per claim: ``holds`` or ``does not hold`` when its criterion could be
applied; ``inconclusive`` when a precondition of the criterion failed (a run diverged, xB and yB
never settle, ...), with the reason; ``not checked`` when a controller the claim is about is
missing. The claims belong to the paper's scenario (``Scenario.is_paper``); the report checks
them elsewhere only when asked, labelled as checked on a different scenario.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from ._format import EFFORT_L2_UNIT, fmt

__all__ = [
    "DEFAULT_THRESHOLDS",
    "FAILS",
    "HOLDS",
    "INCONCLUSIVE",
    "ON_OTHER",
    "ON_PAPER",
    "UNCHECKED",
    "VERDICTS",
    "Thresholds",
    "check_claims",
]

HOLDS, FAILS, UNCHECKED = "holds", "does not hold", "not checked"
INCONCLUSIVE = "inconclusive"
ON_PAPER, ON_OTHER = "the paper's scenario", "a different scenario"
VERDICTS = (HOLDS, FAILS, INCONCLUSIVE, UNCHECKED)


@dataclasses.dataclass(frozen=True)
class Thresholds:
    """The thresholds behind the verdicts (all stated in the report).

    Attributes
    ----------
    track_tol : float
        "Tracking achieved": the final flat-output error norm ``final_error`` is at most this
        [m, rad mixed].
    settle_fraction, settle_floor : float
        Settling band ``max(settle_fraction * max|e|, settle_floor)`` [m or rad].
    poor_damping_overshoots : int
        "Poorly damped theta2": at least this many overshoots of the theta2 error ...
    poor_damping_slowdown : float
        ... and theta2 settles at least this many times later than the slower of xB and yB
        (or not at all within the horizon).
    better_settling_factor : float
        "Better theta2 transient under flatness": its theta2 settling time is at most this
        fraction of the PBC's (and it overshoots no more often).
    effort_ratio_band : (float, float)
        "Almost twice the effort": ``effort_l2`` (flatness) / ``effort_l2`` (PBC) in this band.
    """

    track_tol: float = 1e-2
    settle_fraction: float = 0.02
    settle_floor: float = 1e-4
    poor_damping_overshoots: int = 3
    poor_damping_slowdown: float = 3.0
    better_settling_factor: float = 0.5
    effort_ratio_band: tuple[float, float] = (1.5, 2.5)


#: The thresholds used when none are given.
DEFAULT_THRESHOLDS = Thresholds()


def _claim(
    cid: str, quote: str, criterion: str, verdict: str, evidence: str, reason: str = ""
) -> dict[str, str]:
    return {
        "id": cid,
        "claim": quote,
        "criterion": criterion,
        "verdict": verdict,
        "reason": reason,
        "evidence": evidence,
    }


def _ts(value: Any) -> str:
    return "not settled within the horizon" if value is None else f"{fmt(value)} s"


def _ts_short(value: Any) -> str:
    return "not settled" if value is None else f"{fmt(value)} s"


def _ts_value(value: Any) -> float:
    return math.inf if value is None else float(value)


def _diverged(summary: Mapping[str, Any], what: str) -> str:
    msg = summary.get("message") or ""
    return f"the {what} run diverged before t_final" + (f" ({msg})" if msg else "")


def check_claims(
    summaries: Mapping[str, Mapping[str, Any]],
    kinds: Mapping[str, str],
    thresholds: Thresholds = DEFAULT_THRESHOLDS,
) -> list[dict[str, str]]:
    """Check the paper's Section 5 claims against measured numbers.

    Parameters
    ----------
    summaries : mapping of label to :func:`controller_summary` output
    kinds : mapping of label to ``"pbc"`` or ``"flatness"``
        The first controller of each kind is the one checked.
    thresholds : Thresholds

    Returns
    -------
    list of dict
        One entry per claim: ``id``, ``claim`` (the paper's words), ``criterion``, ``verdict``,
        ``reason`` and ``evidence`` (the numbers). The verdict is ``"holds"`` or
        ``"does not hold"`` when the criterion could be applied; ``"inconclusive"`` when a
        precondition of the criterion failed (a run diverged, xB and yB never settle, ...);
        ``"not checked"`` when a controller the claim is about is missing. ``reason`` says why
        for the last two (empty otherwise).
    """
    th = thresholds
    pbc = next((summaries[k] for k, v in kinds.items() if v == "pbc"), None)
    flat = next((summaries[k] for k, v in kinds.items() if v == "flatness"), None)
    claims: list[dict[str, str]] = []
    no_pbc = "no PBC controller in this scenario"
    missing = (
        "neither" if pbc is None and flat is None else "no PBC" if pbc is None else "no flatness"
    )
    no_pair = f"needs a PBC and a flatness controller; this scenario has {missing} controller"

    # 1. Tracking achieved under PBC.
    quote = 'Under the PBC, "the tracking objective is achieved" (Section 5, Figure 2).'
    crit = (
        "the PBC run reaches t_final and its final flat-output error "
        f"|e(t_final)| <= {th.track_tol:g}"
    )
    if pbc is None:
        claims.append(_claim("pbc_tracking", quote, crit, UNCHECKED, "", no_pbc))
    elif pbc["status"] != "ok":
        # Reaching t_final is part of the criterion: a diverged run does not track.
        claims.append(_claim("pbc_tracking", quote, crit, FAILS, _diverged(pbc, "PBC")))
    else:
        fe = float(pbc["final_error"])
        ok = fe <= th.track_tol
        claims.append(
            _claim(
                "pbc_tracking",
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"final_error = {fmt(fe)} ({'<=' if ok else '>'} {th.track_tol:g}); "
                f"rms_error = {fmt(pbc['rms_error'])}, max_error = {fmt(pbc['max_error'])}",
            )
        )

    # 2. theta2 poorly damped under PBC.
    quote = (
        'Under the PBC, "coordinate theta2 shows a very poor performance": no damping can be '
        "injected there (zero entry of Kv) (Section 5)."
    )
    crit = (
        f"under the PBC the theta2 error overshoots its settling band at least "
        f"{th.poor_damping_overshoots} times and settles "
        f"at least {th.poor_damping_slowdown:g} times "
        "later than the slower of xB, yB (or not within the horizon); "
        "precondition: xB and yB settle within the horizon"
    )
    cid = "pbc_theta2_poorly_damped"
    if pbc is None:
        claims.append(_claim(cid, quote, crit, UNCHECKED, "", no_pbc))
    elif pbc["status"] != "ok":
        claims.append(_claim(cid, quote, crit, INCONCLUSIVE, "", _diverged(pbc, "PBC")))
    else:
        n_os = int(pbc["overshoots_theta2"])
        ts2 = pbc["settling_time_theta2"]
        ts_base = max(_ts_value(pbc["settling_time_xB"]), _ts_value(pbc["settling_time_yB"]))
        evidence = (
            f"theta2 error: {n_os} overshoots of the "
            f"±{fmt(pbc['settling_band_theta2'])} rad band; "
            f"settling times: theta2 {_ts_short(ts2)}"
            + (
                f" ({fmt(_ts_value(ts2) / ts_base)} x)"
                if ts2 is not None and math.isfinite(ts_base) and ts_base > 0
                else ""
            )
            + f", xB {_ts_short(pbc['settling_time_xB'])}, "
            f"yB {_ts_short(pbc['settling_time_yB'])} (horizon {fmt(pbc['t_end'])} s)"
        )
        if not math.isfinite(ts_base):
            unsettled = [y for y in ("xB", "yB") if pbc[f"settling_time_{y}"] is None]
            reason = (
                f"{' and '.join(unsettled)} {'does' if len(unsettled) == 1 else 'do'} not "
                "settle within the horizon, so theta2's settling cannot be compared with theirs"
            )
            claims.append(_claim(cid, quote, crit, INCONCLUSIVE, evidence, reason))
        else:
            slow = ts2 is None or _ts_value(ts2) >= th.poor_damping_slowdown * max(ts_base, 1e-12)
            ok = n_os >= th.poor_damping_overshoots and slow
            claims.append(_claim(cid, quote, crit, HOLDS if ok else FAILS, evidence))

    # 3. Better theta2 transient under flatness control.
    quote = (
        'Under flatness control the more complex structure "is compensated by a considerably '
        'better performance in coordinate theta2" (Section 5, Figure 4).'
    )
    crit = (
        "the flatness controller's theta2 settling time "
        f"is at most {th.better_settling_factor:g} x the "
        "PBC's (a PBC that never settles counts as "
        "infinitely slow) and its theta2 error overshoots "
        "no more often"
    )
    cid = "flatness_better_theta2"
    if pbc is None or flat is None:
        claims.append(_claim(cid, quote, crit, UNCHECKED, "", no_pair))
    elif pbc["status"] != "ok" or flat["status"] != "ok":
        which = pbc if pbc["status"] != "ok" else flat
        what = "PBC" if which is pbc else "flatness"
        claims.append(_claim(cid, quote, crit, INCONCLUSIVE, "", _diverged(which, what)))
    else:
        ts_p, ts_f = pbc["settling_time_theta2"], flat["settling_time_theta2"]
        faster = ts_f is not None and _ts_value(ts_f) <= th.better_settling_factor * _ts_value(ts_p)
        calmer = int(flat["overshoots_theta2"]) <= int(pbc["overshoots_theta2"])
        ok = faster and calmer
        rms_note = "lower" if flat["rms_error_theta2"] < pbc["rms_error_theta2"] else "not lower"
        claims.append(
            _claim(
                cid,
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"theta2 settling time: flatness {_ts(ts_f)} vs PBC {_ts(ts_p)}; overshoots: "
                f"flatness {flat['overshoots_theta2']} vs PBC {pbc['overshoots_theta2']}. "
                "For information, the theta2 rms error under "
                f"flatness ({fmt(flat['rms_error_theta2'])} rad) "
                f"is {rms_note} than under the PBC ({fmt(pbc['rms_error_theta2'])} rad)",
            )
        )

    # 4. Effort almost twice.
    quote = (
        '"The control effort required under the flatness approach is almost twice of the required '
        'under the passivity approach" (Section 5).'
    )
    lo, hi = th.effort_ratio_band
    crit = f"effort_l2(flatness) / effort_l2(PBC) lies in [{lo:g}, {hi:g}]"
    cid = "flatness_effort_twice"
    if pbc is None or flat is None:
        claims.append(_claim(cid, quote, crit, UNCHECKED, "", no_pair))
    elif pbc["status"] != "ok" or flat["status"] != "ok":
        which = pbc if pbc["status"] != "ok" else flat
        what = "PBC" if which is pbc else "flatness"
        claims.append(_claim(cid, quote, crit, INCONCLUSIVE, "", _diverged(which, what)))
    elif not float(pbc["effort_l2"]) > 0:
        claims.append(
            _claim(cid, quote, crit, INCONCLUSIVE, "", "the PBC's effort_l2 is 0: no ratio")
        )
    else:
        r_l2 = float(flat["effort_l2"]) / float(pbc["effort_l2"])
        r_pk = (
            fmt(float(flat["effort_peak"]) / float(pbc["effort_peak"]))
            if pbc["effort_peak"] > 0
            else "-"
        )
        ok = lo <= r_l2 <= hi
        more = "more" if r_l2 > 1 else "less"
        claims.append(
            _claim(
                cid,
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"effort_l2: flatness {fmt(flat['effort_l2'])} vs PBC {fmt(pbc['effort_l2'])} "
                f"{EFFORT_L2_UNIT}, ratio {fmt(r_l2)} (the flatness controller uses "
                f"{more} effort); effort_peak ratio {r_pk} "
                f"({fmt(flat['effort_peak'])} vs {fmt(pbc['effort_peak'])})",
            )
        )
    return claims
