"""The study report: metrics per controller and the paper's claims checked against them.

:func:`build_report` turns a scenario and its results into a JSON-ready dictionary;
:func:`render_markdown` writes it up for people and :func:`write_report` stores both
(``report.json``, ``report.md``). Every verdict is derived from the measured numbers with the
thresholds of :class:`Thresholds`, stated in the report; nothing is hard-coded.

Definitions used beyond the API metrics (``ppr_rs.metrics``), for a flat output with error
``e(t)``:

* settling band ``b = max(settle_fraction * max|e|, settle_floor)``;
* settling time: the first recorded time after which ``|e| <= b`` for the rest of the run
  (``None`` when ``|e| > b`` at ``t_final``: not settled within the horizon);
* overshoots: how many times ``e`` passes from one side of the band to the other
  (``e > b`` to ``e < -b`` or back), a count of oscillation half-cycles that ignores
  round-off chatter around zero.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from . import metrics
from .plan import Feedforward
from .result import SimResult
from .scenario import Scenario

__all__ = [
    "Thresholds",
    "build_report",
    "check_claims",
    "controller_summary",
    "overshoots",
    "render_markdown",
    "settling_time",
    "write_report",
]

FloatArray = npt.NDArray[np.float64]
_FLAT = ("xB", "yB", "theta2")
_INPUTS = ("F1", "F2", "T")
HOLDS, FAILS, UNCHECKED = "holds", "does not hold", "not checked"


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


# ---------------------------------------------------------------------- signal measures
def settling_band(e: npt.ArrayLike, thresholds: Thresholds = Thresholds()) -> float:
    """Band ``max(settle_fraction * max|e|, settle_floor)`` for an error signal ``e`` (n,)."""
    ev = np.abs(np.asarray(e, dtype=np.float64))
    peak = float(np.max(ev)) if ev.size else 0.0
    return max(thresholds.settle_fraction * peak, thresholds.settle_floor)


def settling_time(t: npt.ArrayLike, e: npt.ArrayLike, band: float) -> float | None:
    """First time [s] after which ``|e| <= band`` until the end; ``None`` if ``|e(t_end)| > band``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time grid [s].
    e : array_like, shape (n,)
        Error signal.
    band : float
        Tolerance, same unit as ``e``.
    """
    tv = np.asarray(t, dtype=np.float64)
    ev = np.abs(np.asarray(e, dtype=np.float64))
    if ev.size == 0:
        return None
    outside = np.nonzero(~(ev <= band))[0]
    if outside.size == 0:
        return float(tv[0])
    last = int(outside[-1])
    if last == ev.size - 1:
        return None
    return float(tv[last + 1])


def overshoots(e: npt.ArrayLike, band: float) -> int:
    """Number of passages of ``e`` (n,) from ``e > band`` to ``e < -band`` or back."""
    ev = np.asarray(e, dtype=np.float64)
    side = np.where(ev > band, 1, np.where(ev < -band, -1, 0))
    side = side[side != 0]
    if side.size < 2:
        return 0
    return int(np.count_nonzero(side[1:] != side[:-1]))


# ---------------------------------------------------------------------- per controller
def controller_summary(result: SimResult, thresholds: Thresholds = Thresholds()) -> dict[str, Any]:
    """The API metrics of one run plus the measures the claims need.

    Returns
    -------
    dict
        ``metrics.compute(result)`` (``rms_error``, ``max_error``, ``final_error``,
        ``effort_l2``, ``effort_peak``, ``max_deflection``, ``diverged``, ``t_diverged``) and
        ``status``, ``t_end`` (last recorded time [s]); ``peak_F1``, ``peak_F2`` [N],
        ``peak_T`` [N·m]; ``effort_l2_F1`` etc.;
        per flat output ``rms_error_<y>``, ``max_error_<y>``, ``settling_band_<y>``,
        ``settling_time_<y>`` [s or None], ``overshoots_<y>``.
    """
    out: dict[str, Any] = dict(metrics.compute(result))
    out["status"] = result.status
    out["t_end"] = float(result.t[-1]) if len(result) else 0.0
    if result.status != "ok" or len(result) == 0:
        out["message"] = result.message
        return out
    for j, name in enumerate(_INPUTS):
        out[f"peak_{name}"] = float(np.max(np.abs(result.u[:, j])))
    for j, name in enumerate(_INPUTS):
        out[f"effort_l2_{name}"] = float(np.sqrt(_trapezoid(result.u[:, j] ** 2, result.t)))
    err = result.flat_error
    for j, name in enumerate(_FLAT):
        e = err[:, j]
        band = settling_band(e, thresholds)
        out[f"rms_error_{name}"] = float(np.sqrt(np.mean(e**2)))
        out[f"max_error_{name}"] = float(np.max(np.abs(e)))
        out[f"settling_band_{name}"] = band
        out[f"settling_time_{name}"] = settling_time(result.t, e, band)
        out[f"overshoots_{name}"] = overshoots(e, band)
    return out


def _trapezoid(y: FloatArray, t: FloatArray) -> float:
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


# ---------------------------------------------------------------------- claims
def _claim(cid: str, quote: str, criterion: str, verdict: str, evidence: str) -> dict[str, str]:
    return {
        "id": cid,
        "claim": quote,
        "criterion": criterion,
        "verdict": verdict,
        "evidence": evidence,
    }


def _ts(value: Any) -> str:
    return "not settled within the horizon" if value is None else f"{value:.3g} s"


def _ts_short(value: Any) -> str:
    return "not settled" if value is None else f"{value:.3g} s"


def _ts_value(value: Any) -> float:
    return math.inf if value is None else float(value)


def check_claims(
    summaries: Mapping[str, Mapping[str, Any]],
    kinds: Mapping[str, str],
    thresholds: Thresholds = Thresholds(),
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
        One entry per claim: ``id``, ``claim`` (the paper's words), ``criterion``, ``verdict``
        (``"holds"``, ``"does not hold"`` or ``"not checked"``) and ``evidence`` (the numbers).
    """
    th = thresholds
    pbc = next((summaries[k] for k, v in kinds.items() if v == "pbc"), None)
    flat = next((summaries[k] for k, v in kinds.items() if v == "flatness"), None)
    claims: list[dict[str, str]] = []

    # 1. Tracking achieved under PBC.
    quote = 'Under the PBC, "the tracking objective is achieved" (Section 5, Figure 2).'
    crit = (
        "the PBC run reaches t_final and its final flat-output error "
        f"|e(t_final)| <= {th.track_tol:g}"
    )
    if pbc is None:
        claims.append(
            _claim("pbc_tracking", quote, crit, UNCHECKED, "no PBC controller in this scenario")
        )
    elif pbc["status"] != "ok":
        claims.append(
            _claim(
                "pbc_tracking",
                quote,
                crit,
                FAILS,
                f"the PBC run diverged ({pbc.get('message', '')})",
            )
        )
    else:
        fe = float(pbc["final_error"])
        ok = fe <= th.track_tol
        claims.append(
            _claim(
                "pbc_tracking",
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"final_error = {fe:.3g} ({'<=' if ok else '>'} {th.track_tol:g}); "
                f"rms_error = {pbc['rms_error']:.3g}, max_error = {pbc['max_error']:.3g}",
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
        "later than the slower of xB, yB (or not within the horizon)"
    )
    if pbc is None or pbc["status"] != "ok":
        why = "no PBC controller in this scenario" if pbc is None else "the PBC run diverged"
        claims.append(_claim("pbc_theta2_poorly_damped", quote, crit, UNCHECKED, why))
    else:
        n_os = int(pbc["overshoots_theta2"])
        ts2 = pbc["settling_time_theta2"]
        ts_base = max(_ts_value(pbc["settling_time_xB"]), _ts_value(pbc["settling_time_yB"]))
        slow = ts2 is None or (
            math.isfinite(ts_base)
            and _ts_value(ts2) >= th.poor_damping_slowdown * max(ts_base, 1e-12)
        )
        oscillatory = n_os >= th.poor_damping_overshoots
        ok = oscillatory and slow
        ratio = (
            ""
            if ts2 is None or not math.isfinite(ts_base) or ts_base <= 0
            else f" ({_ts_value(ts2) / ts_base:.3g} x)"
        )
        claims.append(
            _claim(
                "pbc_theta2_poorly_damped",
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"theta2 error: {n_os} overshoots of the "
                f"±{pbc['settling_band_theta2']:.3g} rad band; "
                f"settling times: theta2 {_ts_short(ts2)}{ratio}, "
                f"xB {_ts_short(pbc['settling_time_xB'])}, "
                f"yB {_ts_short(pbc['settling_time_yB'])} (horizon {pbc['t_end']:.3g} s)",
            )
        )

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
    if pbc is None or flat is None or pbc["status"] != "ok" or flat["status"] != "ok":
        why = "needs a PBC and a flatness controller that both reach t_final"
        claims.append(_claim("flatness_better_theta2", quote, crit, UNCHECKED, why))
    else:
        ts_p, ts_f = pbc["settling_time_theta2"], flat["settling_time_theta2"]
        faster = ts_f is not None and _ts_value(ts_f) <= th.better_settling_factor * _ts_value(ts_p)
        calmer = int(flat["overshoots_theta2"]) <= int(pbc["overshoots_theta2"])
        ok = faster and calmer
        rms_note = "lower" if flat["rms_error_theta2"] < pbc["rms_error_theta2"] else "not lower"
        claims.append(
            _claim(
                "flatness_better_theta2",
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"theta2 settling time: flatness {_ts(ts_f)} vs PBC {_ts(ts_p)}; overshoots: "
                f"flatness {flat['overshoots_theta2']} vs PBC {pbc['overshoots_theta2']}. "
                "For information, the theta2 rms error under "
                f"flatness ({flat['rms_error_theta2']:.3g} rad) "
                f"is {rms_note} than under the PBC ({pbc['rms_error_theta2']:.3g} rad)",
            )
        )

    # 4. Effort almost twice.
    quote = (
        '"The control effort required under the flatness approach is almost twice of the required '
        'under the passivity approach" (Section 5).'
    )
    lo, hi = th.effort_ratio_band
    crit = f"effort_l2(flatness) / effort_l2(PBC) lies in [{lo:g}, {hi:g}]"
    if pbc is None or flat is None or pbc["status"] != "ok" or flat["status"] != "ok":
        why = "needs a PBC and a flatness controller that both reach t_final"
        claims.append(_claim("flatness_effort_twice", quote, crit, UNCHECKED, why))
    else:
        r_l2 = (
            float(flat["effort_l2"]) / float(pbc["effort_l2"]) if pbc["effort_l2"] > 0 else math.inf
        )
        r_pk = (
            float(flat["effort_peak"]) / float(pbc["effort_peak"])
            if pbc["effort_peak"] > 0
            else math.inf
        )
        ok = lo <= r_l2 <= hi
        more = "more" if r_l2 > 1 else "less"
        claims.append(
            _claim(
                "flatness_effort_twice",
                quote,
                crit,
                HOLDS if ok else FAILS,
                f"effort_l2: flatness {flat['effort_l2']:.4g} vs PBC {pbc['effort_l2']:.4g}, ratio "
                f"{r_l2:.3g} (the flatness controller uses "
                f"{more} effort); effort_peak ratio {r_pk:.3g} "
                f"({flat['effort_peak']:.4g} vs {pbc['effort_peak']:.4g})",
            )
        )
    return claims


# ---------------------------------------------------------------------- the report
def build_report(
    scenario: Scenario,
    results: Mapping[str, SimResult],
    *,
    feedforward: Feedforward | None = None,
    thresholds: Thresholds = Thresholds(),
    figures: Sequence[str] = (),
) -> dict[str, Any]:
    """The report as a JSON-ready dictionary.

    Parameters
    ----------
    scenario : Scenario
        What was run.
    results : mapping of label to SimResult
        The runs (``Scenario.run()``).
    feedforward : Feedforward, optional
        The plan's open-loop demand (default ``scenario.feedforward()``).
    thresholds : Thresholds
        Behind the claim verdicts.
    figures : sequence of str
        File names of the figures written next to the report.

    Returns
    -------
    dict
        One entry per controller label (``controller_summary``), and ``runs`` (the labels
        run, in order), ``scenario``,
        ``feedforward`` (peaks, limits), ``comparison`` (effort ratios against the first
        controller, ``effort_ratio_flatness_pbc`` when both kinds are present), ``claims``,
        ``summary``, ``thresholds``, ``figures``, ``notes``, ``version``. Non-finite numbers
        are ``None``.
    """
    from . import __version__

    ff = scenario.feedforward() if feedforward is None else feedforward
    peaks = ff.peaks()
    kinds = {c.label: c.kind for c in scenario.controllers if c.label in results}
    summaries = {lab: controller_summary(res, thresholds) for lab, res in results.items()}
    report: dict[str, Any] = {
        "version": __version__,
        "scenario": scenario.to_dict(),
        "runs": list(results),
    }
    report.update(summaries)
    u_ff = np.stack([ff.F1, ff.F2, ff.T], axis=1)
    ff_entry: dict[str, Any] = {
        "peaks": peaks,
        "effort_l2": float(np.sqrt(_trapezoid(np.sum(u_ff**2, axis=1), ff.t))),
        "t": [float(ff.t[0]), float(ff.t[-1])],
    }
    if scenario.limits is not None:
        ff_entry["limits"] = scenario.limits.to_dict()
        ff_entry["exceeded"] = scenario.limits.check(peaks)
    report["feedforward"] = ff_entry

    comparison: dict[str, Any] = {}
    labels = list(summaries)
    if len(labels) >= 2:
        ref = labels[0]
        comparison["reference"] = ref
        for key in ("effort_l2", "effort_peak", "rms_error", "max_deflection"):
            base = summaries[ref].get(key)
            comparison[f"{key}_ratio"] = {
                lab: _ratio(summaries[lab].get(key), base) for lab in labels[1:]
            }
    pbc = next((k for k, v in kinds.items() if v == "pbc"), None)
    flat = next((k for k, v in kinds.items() if v == "flatness"), None)
    if pbc is not None and flat is not None:
        comparison["effort_ratio_flatness_pbc"] = _ratio(
            summaries[flat]["effort_l2"], summaries[pbc]["effort_l2"]
        )
        comparison["effort_peak_ratio_flatness_pbc"] = _ratio(
            summaries[flat]["effort_peak"], summaries[pbc]["effort_peak"]
        )
    report["comparison"] = comparison
    claims = check_claims(summaries, kinds, thresholds)
    report["claims"] = claims
    report["summary"] = {
        v: [c["id"] for c in claims if c["verdict"] == v] for v in (HOLDS, FAILS, UNCHECKED)
    }
    report["thresholds"] = dataclasses.asdict(thresholds)
    report["figures"] = list(figures)
    report["notes"] = [
        "The paper gives no numerical parameters, gains or solver settings; every number in the "
        "setup is this project's assumption (the defaults of the public API unless the scenario "
        "says otherwise).",
        "Errors mix units: |e| is the Euclidean norm of (xB - xB* [m], yB - yB* [m], "
        "theta2 - theta2* [rad]).",
    ]
    out: dict[str, Any] = _jsonable(report)
    return out


def _ratio(a: Any, b: Any) -> float | None:
    if a is None or b is None:
        return None
    fa, fb = float(a), float(b)
    if not (math.isfinite(fa) and math.isfinite(fb)) or fb == 0.0:
        return None
    return fa / fb


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


# ---------------------------------------------------------------------- markdown
def _f(value: Any, spec: str = ".4g") -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return format(value, spec)
    return str(value)


def _vec(values: Sequence[Any]) -> str:
    return "(" + ", ".join(_f(v, ".6g") if not isinstance(v, str) else v for v in values) + ")"


_METRIC_ROWS: tuple[tuple[str, str], ...] = (
    ("status", ""),
    ("rms_error", "m, rad"),
    ("max_error", "m, rad"),
    ("final_error", "m, rad"),
    ("effort_l2", "N·s^½ (mixed)"),
    ("effort_peak", "N, N·m"),
    ("max_deflection", "rad"),
    ("peak_F1", "N"),
    ("peak_F2", "N"),
    ("peak_T", "N·m"),
    ("rms_error_theta2", "rad"),
    ("settling_time_xB", "s"),
    ("settling_time_yB", "s"),
    ("settling_time_theta2", "s"),
    ("overshoots_theta2", ""),
)


def render_markdown(report: Mapping[str, Any]) -> str:
    """The report for people: setup, feasibility, metrics, each claim with its verdict, figures."""
    scen: Mapping[str, Any] = report["scenario"]
    labels = list(report.get("runs", [lab for lab in scen["controllers"] if lab in report]))
    th: Mapping[str, Any] = report["thresholds"]
    lines: list[str] = [f"# ppr_rs report: {scen['name']}", ""]
    if scen.get("description"):
        lines += [str(scen["description"]), ""]
    lines += [f"Generated by ppr_rs {report['version']}.", ""]

    lines += ["## Setup", ""]
    lines += [
        "**The paper gives no numerical parameters, gains or solver settings.** Every number below "
        "is this project's assumption: the defaults of the public API unless the scenario file "
        "says otherwise.",
        "",
    ]
    params = scen["params"]
    plant = scen.get("plant")
    lines += [
        "| parameter | meaning | model (controllers) | plant (simulated) |",
        "|---|---|---|---|",
    ]
    meaning = {
        "M": "base mass [kg]",
        "m": "arm tip mass [kg]",
        "l": "arm length [m]",
        "I": "body inertia [kg·m²]",
        "K": "torsional spring [N·m/rad]",
    }
    for k, desc in meaning.items():
        pv = params[k] if not plant or k not in plant else plant[k]
        mark = " (mismatch)" if plant and k in plant else ""
        lines.append(f"| {k} | {desc} | {_f(params[k], '.6g')} | {_f(pv, '.6g')}{mark} |")
    lines.append("")
    plan = scen["plan"]
    if plan["kind"] == "rest_to_rest":
        lines.append(
            "- Plan: rest-to-rest (the paper's degree-10 step, "
            "p'(g) = 1260 g^4 (1 - g)^5) of the flat "
            "outputs (xB [m], yB [m], theta2 [rad]) from "
            f"{_vec(plan['start'])} to {_vec(plan['goal'])}, "
            f"moving from t0 = {_f(plan['t0'])} s to t1 = {_f(plan['t1'])} s."
        )
    else:
        pts = "; ".join(
            f"{_vec(p)} at {_f(t)} s" for p, t in zip(plan["points"], plan["times"], strict=True)
        )
        lines.append(
            "- Plan: waypoint tour of (xB [m], yB [m], "
            f"theta2 [rad]), at rest at each point: {pts}."
        )
    x0 = scen["x0"]
    x0_text = (
        "matched to the plan at t = 0 (exactly on the desired trajectory)"
        if isinstance(x0, str)
        else f"(xB, yB, theta, theta2, rates) = {_vec(x0)} [m, rad, m/s, rad/s]"
    )
    lines.append(f"- Initial state: {x0_text}.")
    lines.append(
        f"- Horizon t_final = {_f(scen['t_final'])} s, "
        f"fixed-step classical RK4 with dt = {_f(scen['dt'])} s "
        "(control law evaluated at every stage), recording "
        f"every {scen.get('record_every', 1)} step(s)."
    )
    for lab in labels:
        c = scen["controllers"][lab]
        if c["kind"] == "pbc":
            lines.append(
                f"- Controller `{lab}`: passivity-based (3.2), Λ = diag{_vec(c['lam'])} [1/s] on "
                f"(xB, yB, theta, theta2), Kv = diag{_vec(c['kv'])} "
                "on (xB, yB, theta), none on theta2."
            )
        else:
            gains = (
                f"Hurwitz coefficients (b0..b3) = {c['beta']}"
                if "beta" in c
                else f"error poles {c['poles']} [1/s] (per flat output when given as 3 rows)"
            )
            lines.append(
                f"- Controller `{lab}`: flatness-based dynamic "
                "feedback linearization (Proposition 4.1), "
                f"{gains}, dynamic-extension initial state (F1, "
                f"F1dot, F2, F2dot) = {_vec(c['extension0'])}."
            )
    if "disturbance" in scen:
        d = scen["disturbance"]
        lines.append(
            "- Input disturbance at the plant (F1, F2, T): "
            + ", ".join(f"{k} = {_vec(v)}" for k, v in d.items())
            + " (constant [N, N·m], step [N, N·m] at step_time "
            "[s], sin_amp·sin(sin_freq·t + sin_phase))."
        )
    lines.append("")

    ff = report["feedforward"]
    pk = ff["peaks"]
    lines += [
        "## Feasibility of the plan (feedforward from the flatness map (4.1), model parameters)",
        "",
    ]
    lines.append(
        f"Peak open-loop demand along the plan: |F1| = {_f(pk['F1'])} N, |F2| = {_f(pk['F2'])} N, "
        f"|T| = {_f(pk['T'])} N·m, |phi| = {_f(pk['phi'])} rad; its effort_l2 over the horizon is "
        f"{_f(ff['effort_l2'])} (what the maneuver alone "
        "costs, without correcting the initial error)."
    )
    if "limits" in ff:
        for k, lim in ff["limits"].items():
            flag = "EXCEEDS" if ff["exceeded"][k] else "within"
            lines.append(f"- {k}: peak {_f(pk[k])} {flag} the limit {_f(lim)}.")
    lines.append("")

    lines += ["## Results", ""]
    lines += ["| metric | unit | " + " | ".join(f"`{lab}`" for lab in labels) + " |"]
    lines += ["|---|---|" + "---|" * len(labels)]
    for key, unit in _METRIC_ROWS:
        row = [_f(report[lab].get(key)) for lab in labels]
        if key.startswith("settling_time"):
            row = [
                "not settled"
                if report[lab].get("status") == "ok" and report[lab].get(key) is None
                else v
                for lab, v in zip(labels, row, strict=True)
            ]
        lines.append(f"| {key} | {unit} | " + " | ".join(row) + " |")
    lines.append("")
    lines.append(
        "API metrics (`ppr_rs.metrics.compute`): e = (xB − xB*, yB − yB*, theta2 − theta2*); "
        "rms_error = sqrt(mean |e|²), max_error = max |e|, final_error = |e(t_final)|; "
        "effort_l2 = sqrt(∫ |u|² dt) (trapezoid), effort_peak = max max(|F1|, |F2|, |T|); "
        "max_deflection = max |theta2 − theta|. Settling: "
        "the first time after which the error stays "
        f"within max({_f(th['settle_fraction'])} · max|e|, {_f(th['settle_floor'])}); overshoots: "
        "passages from one side of that band to the other."
    )
    comp = report.get("comparison", {})
    if "effort_ratio_flatness_pbc" in comp:
        lines += [
            "",
            "Effort ratio flatness / PBC: effort_l2 "
            f"{_f(comp['effort_ratio_flatness_pbc'], '.3g')}, "
            f"effort_peak {_f(comp['effort_peak_ratio_flatness_pbc'], '.3g')}.",
        ]
    lines.append("")

    lines += ["## The paper's claims, checked", ""]
    lines += [
        "The claims are the paper's, made for its Section 5 study; they are checked here on this "
        "scenario's runs, each with a stated criterion, so a verdict is only as general as the "
        "scenario and its assumed parameters.",
        "",
    ]
    for i, c in enumerate(report["claims"], 1):
        lines += [
            f"{i}. **{c['verdict'].upper()}** — {c['claim']}",
            f"   - Criterion: {c['criterion']}.",
            f"   - Measured: {c['evidence']}.",
        ]
    summ = report["summary"]
    lines.append("")
    lines.append(
        f"With these parameters, {len(summ[HOLDS])} claim(s) hold"
        + (f" ({', '.join(summ[HOLDS])})" if summ[HOLDS] else "")
        + f", {len(summ[FAILS])} {'does' if len(summ[FAILS]) == 1 else 'do'} not"
        + (f" ({', '.join(summ[FAILS])})" if summ[FAILS] else "")
        + (f" and {len(summ[UNCHECKED])} could not be checked" if summ[UNCHECKED] else "")
        + "."
    )
    lines.append("")
    lines.append(
        "Thresholds: "
        + ", ".join(f"{k} = {v}" for k, v in th.items())
        + " (`ppr_rs.report.Thresholds`)."
    )
    lines.append("")
    if report.get("figures"):
        lines += ["## Figures", ""]
        for name in report["figures"]:
            lines += [f"![{name}]({name})", ""]
    return "\n".join(lines).rstrip() + "\n"


def write_report(report: Mapping[str, Any], out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``report.json`` and ``report.md`` into ``out_dir``; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jpath = out / "report.json"
    jpath.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    mpath = out / "report.md"
    mpath.write_text(render_markdown(report), encoding="utf-8")
    return jpath, mpath
