"""The report of the robustness study: computed findings, ``report.md`` and ``report.json``.

:func:`report_data` turns the study's cells into JSON-ready data with computed statements
(``findings``, each with its text); :func:`write_report` writes both files. Numbers in the text
come from the data, never typed in.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .control import FlatnessController, PassivityController
from .metrics import METRIC_NAMES
from .monte_carlo import VALUE_METRICS
from .robustness_hardware import (
    HW_SWEEPS,
    SWEEP_INFO,
    hardware_markdown,
    threshold_text,
    usable_rates,
)
from .scenario import paper_scenario
from .study import CONTROLLERS, LABELS, fmt, pct, success_rate, write_json, write_text

if TYPE_CHECKING:
    from .robustness import CellResult, StudyConfig

__all__ = ["SIMILAR", "report_data", "write_report"]

Controller = PassivityController | FlatnessController

#: Growth factors within this ratio of each other count as equally sensitive.
SIMILAR = 1.1


def report_data(
    cfg: StudyConfig,
    cells: list[CellResult],
    ctrls: dict[str, Controller],
    origin: dict[str, str],
    wall: float,
    threads: int,
    x0_ranges: dict[str, Any],
    hardware: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON-ready report data of a finished study.

    Parameters
    ----------
    cfg : StudyConfig
        The settings.
    cells : list of CellResult
        Every condition's runs, in order.
    ctrls : dict
        The compared controllers by kind; ``origin`` gives each one's label in the scenario
        (``""``: default gains, the scenario has no controller of that kind).
    wall : float
        Wall time of the simulations [s].
    threads : int
        Threads used.
    x0_ranges : dict
        The initial-state specification (``x0_spec``).
    hardware : dict, optional
        The hardware sweeps (``robustness_hardware.hardware_data``).

    Returns
    -------
    dict
        ``config``, ``scenario``, ``nominal_params``, ``plant_params``, ``controllers``,
        ``conditions`` (per condition and controller the rates and metric quantiles, and the
        paired statistics), ``hardware_sweeps`` (per sweep of rate, noise and limits: the rows
        and per controller the threshold), ``findings`` (computed statements with their
        ``text``) and ``notes`` (what of the scenario the study did not use).
    """
    from . import __version__

    scen = cfg.scenario
    cond_rows = []
    for cell in cells:
        c = cell.condition
        row: dict[str, Any] = {
            "sweep": c.sweep,
            "level": c.level,
            "label": c.label,
            "plant_ranges": c.plant,
            "disturbance_ranges": c.disturbance,
            "controllers": {},
            "paired_flatness_vs_pbc": cell.paired,
        }
        for name, mc in cell.runs.items():
            s = mc.summary()
            row["controllers"][name] = {
                "divergence_rate": s["divergence_rate"],
                "n_diverged": s["n_diverged"],
                "success_rate": success_rate(mc, cfg.success_tol),
                "metrics": s["metrics"],
                "t_diverged": s["t_diverged"],
                "wall_time_s": mc.wall_time,
            }
        a, b = cell.runs["pbc"], cell.runs["flatness"]
        row["divergence_pairs"] = {
            "both": int(np.sum(a.diverged & b.diverged)),
            "only_pbc": int(np.sum(a.diverged & ~b.diverged)),
            "only_flatness": int(np.sum(b.diverged & ~a.diverged)),
        }
        cond_rows.append(row)
    data: dict[str, Any] = {
        "generated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "ppr_rs_version": __version__,
        "numpy_version": np.__version__,
        "config": cfg.to_dict() | {"threads": threads},
        "scenario": {
            "name": scen.name,
            "source": scen.source,
            "description": scen.description,
            "paper": scen == paper_scenario(),
            "plan": scen.plan.to_dict(),
            "motion": [scen.trajectory().t0, scen.trajectory().t1],
            "x0": scen.x0 if isinstance(scen.x0, str) else list(scen.x0),
        },
        "nominal_params": dataclasses.asdict(scen.params),
        "plant_params": dataclasses.asdict(scen.plant_params),
        "controllers": {k: v.describe() for k, v in ctrls.items()},
        "controller_labels": dict(origin),
        "x0_ranges": x0_ranges,
        "metric_names": list(METRIC_NAMES),
        "conditions": cond_rows,
        "hardware_sweeps": hardware or {},
        "wall_time_s": wall,
    }
    data["findings"] = _findings(data) + _hardware_findings(data["hardware_sweeps"])
    data["notes"] = _notes(cfg, origin)
    return data


def _hardware_findings(hw: dict[str, Any]) -> list[dict[str, Any]]:
    """One computed statement per hardware sweep: the thresholds and the paired comparison."""
    out = []
    for sweep in HW_SWEEPS:
        if sweep not in hw:
            continue
        thr = hw[sweep]["thresholds"]
        out.append(
            {
                "sweep": sweep,
                "aspect": "threshold",
                "levels": {k: thr[k]["level"] for k in CONTROLLERS},
                "text": threshold_text(sweep, hw[sweep]),
            }
        )
    return out


def _notes(cfg: StudyConfig, origin: dict[str, str]) -> list[str]:
    """What the study did not take from the scenario, one sentence each."""
    scen = cfg.scenario
    out = []
    for kind in CONTROLLERS:
        if not origin[kind]:
            out.append(
                f"The scenario has no {LABELS[kind]} controller: {LABELS[kind]} runs with its "
                "default gains."
            )
    if scen.disturbance is not None:
        out.append(
            "The scenario's [disturbance] is not used: the disturbance sweep draws its own "
            "disturbances and the uncertainty sweep runs undisturbed."
        )
    if scen.limits is not None:
        out.append("The scenario's [limits] are not used by this study.")
    left_out = [r for r in cfg.rates if r not in usable_rates(cfg)]
    if "rate" in cfg.active_sweeps and left_out:
        out.append(
            "Control rates left out of the rate sweep (period not a whole number of RK4 steps "
            f"of dt = {scen.dt:g} s): " + ", ".join(f"{r:g} Hz" for r in left_out) + "."
        )
    if scen.record_every != 1:
        out.append("The scenario's record_every is not used: metrics use every RK4 step.")
    return out


def _verdict(ratios: list[float], cis: list[list[float]]) -> tuple[str, int, int]:
    """Who is lower in most conditions, counting only CIs that exclude 1."""
    fb = sum(1 for ci in cis if ci[1] < 1.0)
    pb = sum(1 for ci in cis if ci[0] > 1.0)
    if fb > pb and fb > len(ratios) / 2:
        return "flatness", fb, pb
    if pb > fb and pb > len(ratios) / 2:
        return "pbc", fb, pb
    return "neither", fb, pb


def _findings(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Computed statements for the report, per sweep and aspect."""
    out: list[dict[str, Any]] = []
    for sweep in ("uncertainty", "disturbance"):
        rows = [r for r in data["conditions"] if r["sweep"] == sweep]
        if not rows:
            continue
        labels = [r["label"] for r in rows]
        div = {k: [r["controllers"][k]["divergence_rate"] for r in rows] for k in CONTROLLERS}
        only = {
            "pbc": sum(r["divergence_pairs"]["only_pbc"] for r in rows),
            "flatness": sum(r["divergence_pairs"]["only_flatness"] for r in rows),
        }
        if only["pbc"] < only["flatness"]:
            who = "PBC"
        elif only["flatness"] < only["pbc"]:
            who = "flatness"
        else:
            who = "neither"
        rates = "; ".join(
            f"{lab}: PBC {100 * p:.3g} %, flatness {100 * f:.3g} %"
            for lab, p, f in zip(labels, div["pbc"], div["flatness"], strict=True)
        )
        out.append(
            {
                "sweep": sweep,
                "aspect": "divergence",
                "more_robust": who,
                "text": (
                    f"Divergence ({sweep}): {rates}. Samples where only one controller "
                    f"diverged: PBC {only['pbc']}, flatness {only['flatness']}; fewer "
                    f"divergences: {who}."
                ),
            }
        )
        succ = {k: [r["controllers"][k]["success_rate"] for r in rows] for k in CONTROLLERS}
        n_p = sum(1 for p, f in zip(succ["pbc"], succ["flatness"], strict=True) if p > f)
        n_f = sum(1 for p, f in zip(succ["pbc"], succ["flatness"], strict=True) if f > p)
        higher = "pbc" if n_p > n_f else "flatness" if n_f > n_p else "neither"
        rates = "; ".join(
            f"{lab}: PBC {100 * p:.3g} %, flatness {100 * f:.3g} %"
            for lab, p, f in zip(labels, succ["pbc"], succ["flatness"], strict=True)
        )
        out.append(
            {
                "sweep": sweep,
                "aspect": "success",
                "higher": higher,
                "text": (
                    f"Success rate ({sweep}; not diverged and final_error within tolerance): "
                    f"{rates}. Higher in {n_p} condition(s) for PBC and {n_f} for flatness."
                ),
            }
        )
        for metric in VALUE_METRICS:
            ps = [r["paired_flatness_vs_pbc"][metric] for r in rows]
            ratios = [p["median_ratio"] for p in ps]
            cis = [p["ratio_ci"] for p in ps]
            who_m, fb, pb = _verdict(ratios, cis)
            parts = ", ".join(
                f"{lab}: {fmt(p['median_ratio'])} "
                f"(flatness lower in {pct(p['frac_b_better'])} of pairs)"
                for lab, p in zip(labels, ps, strict=True)
            )
            name = {"flatness": "flatness", "pbc": "PBC", "neither": "neither controller"}[who_m]
            out.append(
                {
                    "sweep": sweep,
                    "aspect": metric,
                    "lower": who_m,
                    "conditions_flatness_lower": fb,
                    "conditions_pbc_lower": pb,
                    "text": (
                        f"{metric} ({sweep}), median ratio flatness/PBC — {parts}. The 95 % CI "
                        f"excludes 1 in favour of flatness in {fb} and of PBC in {pb} of "
                        f"{len(rows)} conditions: {name} is lower in most conditions."
                    ),
                }
            )
        if len(rows) >= 2:
            first, last = rows[0], rows[-1]
            growth = {}
            for k in CONTROLLERS:
                m0 = first["controllers"][k]["metrics"]["rms_error"]["p50"]
                m1 = last["controllers"][k]["metrics"]["rms_error"]["p50"]
                growth[k] = m1 / m0 if m0 > 0 else math.nan
            finite = {k: v for k, v in growth.items() if math.isfinite(v)}
            if len(finite) < 2:
                less = "neither"
            elif max(finite.values()) <= SIMILAR * min(finite.values()):
                less = "similar"
            else:
                less = min(finite, key=lambda k: finite[k])
            out.append(
                {
                    "sweep": sweep,
                    "aspect": "sensitivity",
                    "less_sensitive": less,
                    "growth": growth,
                    "text": (
                        f"Sensitivity ({sweep}): from {first['label']} to {last['label']} the "
                        f"median rms_error grows by a factor {fmt(growth['pbc'])} for PBC and "
                        f"{fmt(growth['flatness'])} for flatness; less sensitive: "
                        + (
                            f"neither (factors within {100 * (SIMILAR - 1):g} % of each other)"
                            if less == "similar"
                            else f"{LABELS.get(less, less)}"
                        )
                        + "."
                    ),
                }
            )
    return out


def write_report(data: dict[str, Any], outdir: Path, command: str) -> None:
    """Write ``report.md`` and ``report.json`` into ``outdir``."""
    write_json(data, outdir / "report.json")
    cfg = data["config"]
    lines = [
        "# Robustness of passivity-based and flatness-based control (Monte-Carlo)",
        "",
        f"Generated by `{command}` ({data['generated']}, ppr_rs {data['ppr_rs_version']}, "
        f"{cfg['threads']} thread(s), {data['wall_time_s']:.1f} s). {cfg['n']} samples per "
        f"condition and controller"
        + (
            f", {cfg['hw_n']} per cell and controller in the hardware sweeps"
            if data["hardware_sweeps"]
            else ""
        )
        + f", seed {cfg['seed']}.",
        "",
        "## Setup",
        "",
        _scenario_line(data["scenario"]),
        f"- Manoeuvre: {_manoeuvre(data['scenario'])}; horizon {cfg['t_final']:g} s, RK4 step "
        f"{cfg['dt']:g} s.",
        f"- Controllers ({_origin(data['scenario'], data['controller_labels'])}): "
        f"{_describe(data['controllers'])}. Both use the model "
        + _params_text(data["nominal_params"])
        + "; only the plant is sampled"
        + (
            ""
            if data["plant_params"] == data["nominal_params"]
            else ", around the scenario's plant " + _params_text(data["plant_params"])
        )
        + ".",
        "- Initial state: "
        + ", ".join(_spec_text(k, v) for k, v in data["x0_ranges"].items())
        + " (m, rad; rates not listed are 0), in every condition.",
        "- Uncertainty level ±L: each of M, m, l, I, K independently uniform in "
        "nominal × [1 − L, 1 + L] (nominal: the scenario's plant), no disturbance.",
        "- Disturbance level A (unperturbed plant): constant biases F1, F2 ~ U(−A, A) N and "
        "T ~ U(−A/2, A/2) N·m; steps on F1, F2 of U(−A, A) N at "
        f"U({data['scenario']['motion'][0]:g}, {data['scenario']['motion'][1]:g}) s (the "
        "planned motion); a torque sinusoid of amplitude U(0, A/2) N·m, frequency "
        "U(0.5, 5) rad/s, phase U(0, 2π) rad.",
        "- Common random numbers: both controllers integrate exactly the same sampled plants, "
        "initial states and disturbances (checked for every condition); each sample is a pair.",
        "- Metrics (flat-output error e = (xB − xB*, yB − yB*, theta2 − theta2*), "
        "u = (F1, F2, T), on every RK4 step): rms_error = sqrt(mean |e|²), max_error = max |e|, "
        "final_error = |e(t_final)|, effort_l2 = sqrt(∫|u|² dt), effort_peak = max "
        "max(|F1|, |F2|, |T|), max_deflection = max |theta2 − theta|. Lower is better for all.",
        f"- Success: not diverged and final_error ≤ {cfg['success_tol']:g}. Divergence: a "
        "non-finite state or an entry beyond the state bound before t_final.",
        "- Paired comparison over the samples where neither diverged: the median of the "
        "per-sample ratio flatness/PBC (95 % bootstrap interval), the fraction of pairs where "
        "each controller is lower, and a two-sided sign test.",
        *(f"- Note: {note}" for note in data["notes"]),
        "",
        "## Findings",
        "",
    ]
    for f in data["findings"]:
        lines.append(f"- {f['text']}")
    lines.append("")
    titles = (("uncertainty", "Parametric uncertainty"), ("disturbance", "Disturbances"))
    for sweep, title in titles:
        rows = [r for r in data["conditions"] if r["sweep"] == sweep]
        if not rows:
            continue
        lines += [
            f"## {title}",
            "",
            "| condition | diverged PBC | diverged flatness | success PBC | success flatness "
            "| median rms_error PBC | median rms_error flatness |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in rows:
            p, f = r["controllers"]["pbc"], r["controllers"]["flatness"]
            lines.append(
                f"| {r['label']} | {pct(p['divergence_rate'])} | {pct(f['divergence_rate'])} "
                f"| {pct(p['success_rate'])} | {pct(f['success_rate'])} "
                f"| {fmt(p['metrics']['rms_error']['p50'])} "
                f"| {fmt(f['metrics']['rms_error']['p50'])} |"
            )
        lines += [
            "",
            "Paired median ratio flatness/PBC [95 % CI] and share of pairs where flatness is "
            "lower (below 1 and above 50 %: flatness better):",
            "",
            "| condition | " + " | ".join(VALUE_METRICS) + " |",
            "|---|" + "---:|" * len(VALUE_METRICS),
        ]
        for r in rows:
            cells = []
            for m in VALUE_METRICS:
                ps = r["paired_flatness_vs_pbc"][m]
                lo, hi = ps["ratio_ci"]
                cells.append(
                    f"{fmt(ps['median_ratio'])} [{fmt(lo)}, {fmt(hi)}], {pct(ps['frac_b_better'])}"
                )
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "Quantiles over the non-diverged samples (5 / 50 / 95 %):",
            "",
            "| condition | controller | " + " | ".join(VALUE_METRICS) + " |",
            "|---|---|" + "---:|" * len(VALUE_METRICS),
        ]
        for r in rows:
            for k in CONTROLLERS:
                ms = r["controllers"][k]["metrics"]
                vals = [
                    f"{fmt(ms[m]['p5'])} / {fmt(ms[m]['p50'])} / {fmt(ms[m]['p95'])}"
                    for m in VALUE_METRICS
                ]
                lines.append(f"| {r['label']} | {LABELS[k]} | " + " | ".join(vals) + " |")
        lines.append("")
    lines += hardware_markdown(data["hardware_sweeps"], cfg)
    classic = bool(data["conditions"])
    hw_figs = [
        (SWEEP_INFO[s]["figure"], SWEEP_INFO[s]["title"])
        for s in HW_SWEEPS
        if s in data["hardware_sweeps"]
    ]
    lines += ["## Figures", ""]
    lines += [
        f"- `{f}`: {t.lower()} sweep — success rate (left) and rms_error median and 95th "
        "percentile over the non-diverged samples (right) against the swept quantity, both "
        "controllers."
        for f, t in hw_figs
    ]
    if not classic:
        lines.append("")
        write_text("\n".join(lines), outdir / "report.md")
        return
    lines += [
        "- `uncertainty_distributions.png`, `disturbance_distributions.png`: metric "
        "distributions per level (box: quartiles, whiskers: 5–95 %), non-diverged samples.",
        "- `success_rate.png`: success and non-divergence rates versus uncertainty and "
        "disturbance level.",
        f"- `error_bands_uncertainty.png`, `error_bands_disturbance.png`: |e(t)| median and "
        f"10–90 % band over the first {cfg['band_samples']} samples of each condition "
        f"(simulated with record_every = {cfg['band_every']}).",
        "- `paired_ratio.png`: distribution of the per-sample ratio rms_error flatness/PBC.",
        "",
        "![metric distributions under parametric uncertainty](uncertainty_distributions.png)",
        "![metric distributions under disturbances](disturbance_distributions.png)",
        "![success rate](success_rate.png)",
        "![error bands, uncertainty](error_bands_uncertainty.png)",
        "![error bands, disturbances](error_bands_disturbance.png)",
        "![paired ratio](paired_ratio.png)",
        "",
    ]
    write_text("\n".join(lines), outdir / "report.md")


def _describe(ctrls: dict[str, dict[str, Any]]) -> str:
    p, f = ctrls["pbc"], ctrls["flatness"]
    lam = ", ".join(f"{v:g}" for v in p["lam"])
    kv = ", ".join(f"{v:g}" for v in p["kv"])
    rows = [tuple(float(v) for v in row) for row in f["beta"]]
    if len(set(rows)) == 1:
        beta = "(" + ", ".join(f"{v:g}" for v in rows[0]) + ") for each flat output"
    else:
        beta = "; ".join("(" + ", ".join(f"{v:g}" for v in r) + ")" for r in rows)
    return (
        f"PBC with Λ = diag({lam}) 1/s and Kv = diag({kv}); flatness with Hurwitz "
        f"coefficients (b0, b1, b2, b3) = {beta}"
    )


def _params_text(p: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in p.items()) + " (kg, kg, m, kg·m², N·m/rad)"


def _spec_text(name: str, spec: Any) -> str:
    if isinstance(spec, (tuple, list)):
        return f"{name} ~ U({spec[0]:g}, {spec[1]:g})"
    return f"{name} = {float(spec):g}"


def _scenario_line(s: dict[str, Any]) -> str:
    if s["source"] is None and s["paper"]:
        return "- Scenario: the paper's Section 5 (no scenario file given)."
    where = f" from `{s['source']}`" if s["source"] else ""
    text = f"- Scenario: `{s['name']}`{where}"
    return text + (f": {s['description']}" if s["description"] else ".")


def _point(p: list[float]) -> str:
    return f"({p[0]:g} m, {p[1]:g} m, theta2 {p[2]:.4g} rad)"


def _manoeuvre(s: dict[str, Any]) -> str:
    plan = s["plan"]
    if s["paper"]:
        return (
            "the paper's Section 5 rest-to-rest motion of the flat outputs from "
            "(0.5 m, 0.5 m) to (1.5 m, 1.5 m) between t = 10 s and 30 s, theta2 held at pi/4"
        )
    if plan["kind"] == "rest_to_rest":
        return (
            f"rest-to-rest motion of the flat outputs from {_point(plan['start'])} to "
            f"{_point(plan['goal'])} between t = {plan['t0']:g} s and {plan['t1']:g} s"
        )
    pts = " → ".join(_point(p) for p in plan["points"])
    times = ", ".join(f"{t:g}" for t in plan["times"])
    return f"waypoints {pts} reached at t = {times} s, at rest at each"


def _origin(scenario: dict[str, Any], labels: dict[str, str]) -> str:
    if all(not v for v in labels.values()) or (scenario["paper"] and not scenario["source"]):
        return "default gains"
    return "; ".join(
        f"{LABELS[k]}: `{v}` from the scenario" if v else f"{LABELS[k]}: default gains"
        for k, v in labels.items()
    )
