"""The study report: metrics per controller and the paper's claims checked against them.

:func:`build_report` turns a scenario and its results into a JSON-ready dictionary;
:func:`render_markdown` writes it up for people and :func:`write_report` stores both
(``report.json``, ``report.md``). The paper's claims are checked by ``ppr_rs.claims`` (its names
are re-exported here); every verdict is derived from the measured numbers with the thresholds of
:class:`Thresholds`, stated in the report; nothing is hard-coded.

Definitions used beyond the API metrics (``ppr_rs.metrics``), for a flat output with error
``e(t)``:

* settling band ``b = max(settle_fraction * max|e|, settle_floor)``;
* settling time: the first recorded time after which ``|e| <= b`` for the rest of the run
  (``None`` when ``|e| > b`` at ``t_final``: not settled within the horizon); unlike the API
  metric ``t_settle_theta2`` (``ppr_rs.metrics``, absolute band ``settle_band`` [rad], ``inf``
  when not settled), this band grows with the run's own peak error;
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
from ._format import EFFORT_L2_UNIT, METRIC_UNITS, fmt
from ._io import atomic_file
from .claims import (
    DEFAULT_THRESHOLDS,
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    ON_OTHER,
    ON_PAPER,
    UNCHECKED,
    VERDICTS,
    Thresholds,
    check_claims,
)
from .plan import Feedforward
from .result import SimResult
from .scenario import Scenario

__all__ = [
    "DEFAULT_THRESHOLDS",
    "EFFORT_L2_UNIT",
    "FAILS",
    "HOLDS",
    "INCONCLUSIVE",
    "METRIC_UNITS",
    "ON_OTHER",
    "ON_PAPER",
    "UNCHECKED",
    "VERDICTS",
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


# ---------------------------------------------------------------------- signal measures
def settling_band(e: npt.ArrayLike, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> float:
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
def controller_summary(
    result: SimResult, thresholds: Thresholds = DEFAULT_THRESHOLDS
) -> dict[str, Any]:
    """The API metrics of one run plus the measures the claims need.

    Returns
    -------
    dict
        ``metrics.compute(result)`` (``rms_error``, ``max_error``, ``final_error``,
        ``effort_l2``, ``effort_peak``, ``max_deflection``, ``diverged``, ``t_diverged``,
        ``t_settle_theta2`` in the default band ``metrics.SETTLE_BAND``, None when inf) and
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


# ---------------------------------------------------------------------- the report
def build_report(
    scenario: Scenario,
    results: Mapping[str, SimResult],
    *,
    feedforward: Feedforward | None = None,
    thresholds: Thresholds = DEFAULT_THRESHOLDS,
    figures: Sequence[str] = (),
    claims: bool | None = None,
) -> dict[str, Any]:
    """The report as a JSON-ready dictionary.

    The paper's four claims belong to the paper's scenario (:meth:`Scenario.is_paper`): they
    are checked there by default, and on any other scenario only when asked (``claims=True``),
    each then marked ``"checked_on": "a different scenario"``.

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
    claims : bool, optional
        Check the paper's claims: None (default) on the paper's scenario only, True always,
        False never.

    Returns
    -------
    dict
        One entry per controller label (``controller_summary``), and ``runs`` (the labels
        run, in order), ``scenario``,
        ``feedforward`` (peaks, limits), ``comparison`` (effort ratios against the first
        controller, ``effort_ratio_flatness_pbc`` when both kinds are present),
        ``paper_scenario`` (bool), ``claims`` (empty when not checked), ``claims_checked_on``
        (``"the paper's scenario"``, ``"a different scenario"`` or None), ``claims_note``,
        ``summary`` (claim ids by verdict), ``thresholds``, ``figures``, ``notes``,
        ``version``. Non-finite numbers are ``None``.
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
    if scenario.plan.to_dict().get("time_scale_to_limits"):
        ff_entry["plan_breaks"] = scenario.trajectory().breaks.tolist()
    if scenario.limits is not None:
        ff_entry["limits"] = scenario.limits.to_dict()
        ff_entry["exceeded"] = scenario.limits.check(peaks)
        ff_entry["margin"] = limit_margins(peaks, scenario.limits.to_dict())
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
    paper = scenario.is_paper()
    checked = paper if claims is None else bool(claims)
    found = check_claims(summaries, kinds, thresholds) if checked else []
    on = (ON_PAPER if paper else ON_OTHER) if checked else None
    for c in found:
        c["checked_on"] = str(on)
    report["paper_scenario"] = paper
    report["claims"] = found
    report["claims_checked_on"] = on
    report["claims_note"] = _claims_note(paper, checked)
    report["summary"] = {v: [c["id"] for c in found if c["verdict"] == v] for v in VERDICTS}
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


def _claims_note(paper: bool, checked: bool) -> str:
    if paper:
        return (
            "This is the paper's Section 5 scenario: its claims are checked on these runs."
            if checked
            else "This is the paper's Section 5 scenario; its claims were not checked."
        )
    if checked:
        return (
            "The claims are the paper's, made for its Section 5 scenario; this scenario is a "
            "different one, so a verdict says how these runs behave, not whether the paper's "
            "statements are right."
        )
    return (
        "The paper's claims belong to its Section 5 scenario and are not checked on this "
        "different scenario (ask for them with --claims, or claims=True)."
    )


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
def _given(value: Any) -> str:
    """A setting as the scenario gives it (up to 6 significant digits, no padding)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return format(value, ".6g")
    return fmt(value)


def _vec(values: Sequence[Any]) -> str:
    return "(" + ", ".join(_given(v) if not isinstance(v, str) else v for v in values) + ")"


def _rows(values: Sequence[Any]) -> str:
    """One set of 4 gains, or 3 rows (xB, yB, theta2) of them."""
    if values and isinstance(values[0], (list, tuple)):
        return "; ".join(
            f"{y} {_vec(row)}" for y, row in zip(("xB", "yB", "theta2"), values, strict=True)
        )
    return _vec(values) + " for each of xB, yB, theta2"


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
        lines.append(f"| {k} | {desc} | {_given(params[k])} | {_given(pv)}{mark} |")
    lines.append("")
    plan = scen["plan"]
    if plan["kind"] == "rest_to_rest":
        step = (
            "the symmetric degree-9 step, p'(g) = 630 g^4 (1 - g)^4"
            if plan.get("profile") == "symmetric"
            else "the paper's degree-10 step, p'(g) = 1260 g^4 (1 - g)^5"
        )
        lines.append(
            f"- Plan: rest-to-rest ({step}) of the flat "
            "outputs (xB [m], yB [m], theta2 [rad]) from "
            f"{_vec(plan['start'])} to {_vec(plan['goal'])}, "
            f"moving from t0 = {_given(plan['t0'])} s to t1 = {_given(plan['t1'])} s."
        )
    else:
        pts = "; ".join(
            f"{_vec(p)} at {_given(t)} s"
            for p, t in zip(plan["points"], plan["times"], strict=True)
        )
        if plan["kind"] == "through":
            vel = plan.get("velocities")
            lines.append(
                "- Plan: C4 spline (degree 9) through (xB [m], yB [m], theta2 [rad]), at rest "
                f"only at its ends: {pts}"
                + ("; interior rates " + ", ".join(_vec(v) for v in vel) + "." if vel else ".")
            )
        else:
            lines.append(
                "- Plan: waypoint tour of (xB [m], yB [m], "
                f"theta2 [rad]), at rest at each point: {pts}."
            )
    if plan.get("time_scale_to_limits") and "plan_breaks" in report["feedforward"]:
        breaks = ", ".join(_given(b) for b in report["feedforward"]["plan_breaks"])
        lines.append(
            "- Time-scaled to the limits (`time_scale_to_limits`): uniformly to the shortest "
            f"duration whose feedforward meets them; the plan's times become {breaks} s."
        )
    x0 = scen["x0"]
    x0_text = (
        "matched to the plan at t = 0 (exactly on the desired trajectory)"
        if isinstance(x0, str)
        else f"(xB, yB, theta, theta2, rates) = {_vec(x0)} [m, rad, m/s, rad/s]"
    )
    lines.append(f"- Initial state: {x0_text}.")
    lines.append(
        f"- Horizon t_final = {_given(scen['t_final'])} s, "
        f"fixed-step classical RK4 with dt = {_given(scen['dt'])} s "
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
                f"Hurwitz coefficients (b0, b1, b2, b3) = {_rows(c['beta'])}"
                if "beta" in c
                else f"error poles {_rows(c['poles'])} [1/s]"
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
        f"Peak open-loop demand along the plan: |F1| = {fmt(pk['F1'])} N, "
        f"|F2| = {fmt(pk['F2'])} N, |T| = {fmt(pk['T'])} N·m, |phi| = {fmt(pk['phi'])} rad; "
        f"its effort_l2 over the horizon is {fmt(ff['effort_l2'])} {EFFORT_L2_UNIT} "
        "(what the maneuver alone "
        "costs, without correcting the initial error)."
    )
    if "limits" in ff:
        for k, lim in ff["limits"].items():
            flag = "EXCEEDS" if ff["exceeded"][k] else "within"
            ratio = limit_margins(pk, {k: lim})[k]
            lines.append(
                f"- {k}: peak {fmt(pk[k])} {flag} the limit {_given(lim)} (peak/limit {ratio:.3g})."
            )
    lines.append("")

    lines += ["## Results", ""]
    lines += ["| metric | unit | " + " | ".join(f"`{lab}`" for lab in labels) + " |"]
    lines += ["|---|---|" + "---|" * len(labels)]
    for key, unit in METRIC_UNITS.items():
        row = [fmt(report[lab].get(key)) for lab in labels]
        if key.startswith("settling_time") or key == "t_settle_theta2":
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
        "effort_l2 = sqrt(∫ |u|² dt) (trapezoid; in N·s^0.5, T counted as a force), "
        "effort_peak = max max(|F1|, |F2|, |T|); "
        "max_deflection = max |theta2 − theta|. Settling: "
        "the first time after which the error stays "
        f"within max({_given(th['settle_fraction'])} · max|e|, "
        f"{_given(th['settle_floor'])}); overshoots: "
        "passages from one side of that band to the other; t_settle_theta2: the same for "
        f"theta2 in the absolute band {_given(metrics.SETTLE_BAND)} rad."
    )
    comp = report.get("comparison", {})
    if "effort_ratio_flatness_pbc" in comp:
        lines += [
            "",
            "Effort ratio flatness / PBC: effort_l2 "
            f"{fmt(comp['effort_ratio_flatness_pbc'])}, "
            f"effort_peak {fmt(comp['effort_peak_ratio_flatness_pbc'])}.",
        ]
    lines.append("")

    claims = report.get("claims", [])
    note = str(report.get("claims_note", ""))
    if not claims:
        lines += ["## The paper's claims", "", note, ""]
    else:
        other = report.get("claims_checked_on") == ON_OTHER
        title = "checked on a different scenario" if other else "checked"
        lines += [f"## The paper's claims, {title}", ""]
        lines += [
            note + " Each claim is checked with a stated criterion, so a verdict is only as "
            "general as the scenario and its assumed parameters. A claim is inconclusive when a "
            "precondition of its criterion fails, and not checked when a controller it is about "
            "is missing.",
            "",
        ]
        for i, c in enumerate(claims, 1):
            lines += [
                f"{i}. **{c['verdict'].upper()}** — {c['claim']}",
                f"   - Criterion: {c['criterion']}.",
            ]
            if c.get("reason"):
                lines.append(f"   - Why {c['verdict']}: {c['reason']}.")
            if c.get("evidence"):
                lines.append(f"   - Measured: {c['evidence']}.")
        summ = report["summary"]
        parts = [
            f"{len(summ[v])} {v}" + (f" ({', '.join(summ[v])})" if summ[v] else "")
            for v in VERDICTS
            if summ.get(v)
        ]
        lines.append("")
        lines.append("Verdicts on these runs: " + "; ".join(parts) + ".")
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
    """Write ``report.json`` and ``report.md`` into ``out_dir``; return their paths.

    Each file is written atomically (``ppr_rs._io.atomic_file``): a failure leaves the
    previous one whole.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jpath = out / "report.json"
    text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    with atomic_file(jpath) as tmp:
        tmp.write_text(text, encoding="utf-8")
    mpath = out / "report.md"
    md = render_markdown(report)
    with atomic_file(mpath) as tmp:
        tmp.write_text(md, encoding="utf-8")
    return jpath, mpath


def limit_margins(peaks: Mapping[str, float], limits: Mapping[str, float]) -> dict[str, float]:
    """Peak-to-limit ratio of each limited quantity (``> 1``: the plan asks too much).

    Parameters
    ----------
    peaks : mapping
        Peak magnitudes, e.g. :meth:`ppr_rs.plan.Feedforward.peaks` (``F1``, ``F2`` [N],
        ``T`` [N·m], ``phi`` [rad]).
    limits : mapping
        The limits that are set, same names and units (each > 0).

    Returns
    -------
    dict
        ``{name: peak / limit}`` for every name in ``limits``.
    """
    return {k: float(peaks[k]) / float(lim) for k, lim in limits.items()}
