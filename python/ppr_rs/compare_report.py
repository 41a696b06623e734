"""The report of the fair comparison: ``report.json`` and ``report.md``.

:func:`report_data` turns a :class:`ppr_rs.compare.CompareResult` into the JSON-ready data of
``report.json`` (the verdicts of :mod:`ppr_rs.compare_verdicts` per objective pair and
condition, the fronts with the gains of every point from :mod:`ppr_rs.compare_gains`);
:func:`write_report` writes it and ``report.md`` (:func:`markdown`); :func:`summary_lines` gives
the lines ``ppr-rs compare`` prints at the end.
"""

from __future__ import annotations

import datetime
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._format import METRIC_UNITS
from .claims import ON_OTHER, ON_PAPER
from .compare_fronts import front_summary
from .compare_gains import at_bounds, controller_toml, short_gains
from .compare_verdicts import compare_pair, effort_claim, matched
from .study import LABELS, fmt, pct, write_json, write_text

if TYPE_CHECKING:
    from .compare import CompareResult, FrontResult

__all__ = [
    "CLAIM_QUOTE",
    "UNITS",
    "markdown",
    "report_data",
    "summary_lines",
    "write_report",
]

Points = tuple[Sequence[float], Sequence[float]]

CLAIM_QUOTE = (
    '"The control effort required under the flatness approach is almost twice of the required '
    'under the passivity approach" (Section 5).'
)
#: Units of the objectives, as printed (those of every table of ppr_rs).
UNITS: dict[str, str] = METRIC_UNITS
_KINDS = ("pbc", "flatness")


def _unit(metric: str) -> str:
    return UNITS.get(metric, "")


# ----------------------------------------------------------------------------- report data


def _point_data(
    p: dict[str, Any], label: str, space: Mapping[str, Sequence[float]]
) -> dict[str, Any]:
    ctrl = p["controller"]
    return {
        "trial": p["trial"],
        "effort": p["effort"],
        "perf": p["perf"],
        "gains": ctrl.describe(),
        "short": short_gains(ctrl),
        "toml": controller_toml(ctrl, label),
        "at_bounds": at_bounds(ctrl, space),
    }


def _label(kind: str, f: FrontResult, trial: int) -> str:
    return f"{kind}_{f.pair[1]}_{f.condition}_t{trial}"


def _front_data(f: FrontResult, space: Mapping[str, Sequence[float]]) -> dict[str, Any]:
    d = f.default
    return {
        "kind": f.kind,
        "pair": list(f.pair),
        "condition": f.condition,
        "objectives": list(f.objectives),
        "study_name": f.study_name,
        "status": f.status,
        "message": f.message,
        "n_trials": f.n_trials,
        "interrupted": f.interrupted,
        "wall_time_s": f.wall_time,
        "default": None
        if d is None
        else {"effort": d["effort"], "perf": d["perf"], "feasible": d["feasible"]},
        "summary": front_summary(list(f.effort), list(f.perf)),
        "points": [_point_data(p, _label(f.kind, f, p["trial"]), space) for p in f.points],
    }


def _defaults(result: CompareResult, pair: tuple[str, str], cond: str) -> dict[str, Any]:
    out: dict[str, tuple[float, float] | None] = {}
    for kind in _KINDS:
        d = result.fronts[(kind, pair, cond)].default
        out[kind] = None if d is None or not d["feasible"] else (d["effort"], d["perf"])
    return out


def report_data(result: CompareResult, command: str) -> dict[str, Any]:
    """The JSON-ready data of ``report.json`` (see ``docs/compare.md``)."""
    from . import __version__

    try:
        import optuna

        optuna_version: str | None = optuna.__version__
    except ImportError:  # pragma: no cover - the study needs it
        optuna_version = None
    from ._tune_space import build_space

    cfg = result.cfg
    spaces: dict[str, dict[str, list[float]]] = {
        kind: build_space(ctrl, None).describe()["params"]
        for kind, ctrl in result.controllers.items()
    }
    comparisons = []
    for cond in ("nominal", "uncertain"):
        for pair in cfg.pairs:
            fr = {k: result.fronts[(k, pair, cond)] for k in _KINDS}
            pts: dict[str, Points] = {k: (list(fr[k].effort), list(fr[k].perf)) for k in _KINDS}
            m = matched(pts, _defaults(result, pair, cond))
            for entry in m.values():
                for k in _KINDS:
                    if entry.get(k) is not None:
                        pt = fr[k].points[entry[k].pop("index")]
                        entry[k]["trial"] = pt["trial"]
                        entry[k]["at_bounds"] = at_bounds(pt["controller"], spaces[k])
            comparisons.append(
                {
                    "pair": list(pair),
                    "condition": cond,
                    "objectives": list(fr["pbc"].objectives),
                    "matched": m,
                    **compare_pair(pts),
                }
            )
    claim: dict[str, Any] = {
        "quote": CLAIM_QUOTE,
        "scenario": ON_PAPER if cfg.scenario.is_paper() else ON_OTHER,
    }
    for c in comparisons:
        if c["pair"] == ["effort_l2", "rms_error"]:
            claim[c["condition"]] = effort_claim(c["matched"], c["ratio"])
    changes = []
    for pair in cfg.pairs:
        mine = {c["condition"]: c for c in comparisons if c["pair"] == list(pair)}
        ans = {k: c["answer"] for k, c in mine.items()}
        known = "inconclusive" not in ans.values()
        changes.append(
            {
                "pair": list(pair),
                "nominal": ans["nominal"],
                "uncertain": ans["uncertain"],
                "changes": (ans["nominal"] != ans["uncertain"]) if known else None,
                "ratio_median": {
                    k: None if c["ratio"] is None else c["ratio"]["median"] for k, c in mine.items()
                },
            }
        )
    default_gains = {
        kind: {
            "label": result.origin[kind],
            "gains": ctrl.describe(),
            "toml": controller_toml(ctrl, result.origin[kind] or kind),
        }
        for kind, ctrl in result.controllers.items()
    }
    data: dict[str, Any] = {
        "generated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "ppr_rs_version": __version__,
        "optuna_version": optuna_version,
        "numpy_version": np.__version__,
        "settings": cfg.to_dict() | {"threads": result.threads, "search_space": spaces},
        "interrupted": result.interrupted,
        "wall_time_s": result.wall_time,
        "default_gains": default_gains,
        "fronts": [_front_data(f, spaces[f.kind]) for f in result.fronts.values()],
        "comparisons": comparisons,
        "effort_claim": claim,
        "uncertainty_changes": changes,
    }
    data["findings"] = _findings(data)
    return data


# ----------------------------------------------------------------------------- text


def _cond_text(cond: str, data: dict[str, Any]) -> str:
    if cond == "nominal":
        return "nominal plant"
    s = data["settings"]
    return f"±{100 * s['uncertainty']:g} % uncertainty, p95 over {s['samples']} samples"


def _matched_text(c: dict[str, Any], target: str) -> str:
    m = c["matched"][target]
    perf = c["pair"][1]
    ref = LABELS[m["reference"]]
    where = "best" if target.startswith("best") else "default-gain"
    if m["target"] is None:
        return f"at the {where} {ref} {perf}: no ratio ({m['reason']})"
    head = f"at the {where} {ref} {perf} ({fmt(m['target'])} {_unit(perf)})"
    if m["ratio"] is None:
        return f"{head}: no ratio ({m['reason']})"
    p, f = m["pbc"], m["flatness"]
    text = (
        f"{head}: PBC needs {fmt(p['effort'])}, flatness {fmt(f['effort'])} "
        f"{_unit(c['pair'][0])}, ratio flatness/PBC {fmt(m['ratio'])}"
    )
    bounds = [
        f"{LABELS[k]}'s point has {', '.join(m[k]['at_bounds'])}"
        for k in _KINDS
        if m[k].get("at_bounds")
    ]
    if bounds:
        text += " — at the edge of the search space (" + "; ".join(bounds) + ")"
    return text


def _last_cut(intervals: list[dict[str, Any]]) -> float:
    closed = [v["to"] for v in intervals if v["to"] is not None]
    return float(closed[-1]) if closed else float(intervals[-1]["from"])


def _where_text(c: dict[str, Any]) -> str:
    env, dom, perf = c["envelope"], c["dominance"], c["pair"][1]
    if env["common_from"] is None:
        return "no comparison: a front is empty"
    parts = []
    iv = env["intervals"]
    if env["lower_everywhere"] in _KINDS:
        parts.append(
            f"{LABELS[env['lower_everywhere']]} needs less effort at every {perf} both reach "
            f"(>= {fmt(env['common_from'])} {_unit(perf)})"
        )
    elif env["lower_everywhere"] == "tie":
        parts.append(f"equal efforts at every {perf} both reach")
    else:
        spans = ", ".join(
            f"{'tie' if v['lower'] == 'tie' else LABELS[v['lower']]} on [{fmt(v['from'])}, "
            f"{'inf' if v['to'] is None else fmt(v['to'])})"
            for v in iv
        )
        sh = env["shares"]
        share = (
            ""
            if sh is None
            else " ("
            + ", ".join(
                f"{'tie' if k == 'tie' else LABELS[k]} lower on {pct(v)}"
                for k, v in sh.items()
                if v > 0
            )
            + f" of [{fmt(iv[0]['from'])}, {fmt(_last_cut(iv))}) on a "
            f"{env['shares_scale']} scale; beyond it each front's least-effort point)"
        )
        parts.append(f"less effort by {perf} range{share}: {spans}")
    if env["only"] is not None:
        o = env["only"]
        parts.append(
            f"only {LABELS[o['name']]} reaches {perf} in [{fmt(o['from'])}, {fmt(o['to'])})"
        )
    rt = c["ratio"]
    if rt is not None:
        parts.append(
            f"flatness/PBC least-effort ratio over the common range: median {fmt(rt['median'])} "
            f"(from {fmt(rt['min'])} to {fmt(rt['max'])}), below 1 on {pct(rt['below_one'])} "
            "of it"
        )
    parts.append(
        f"{dom['pbc']['dominated']} of {dom['pbc']['points']} PBC points are dominated by a "
        f"flatness point, {dom['flatness']['dominated']} of {dom['flatness']['points']} "
        "flatness points by a PBC point"
    )
    return "; ".join(parts)


def _answer_text(a: str) -> str:
    return {
        "pbc": "PBC needs less effort at every performance both reach",
        "flatness": "flatness needs less effort at every performance both reach",
        "mixed": "neither front needs less effort everywhere (mixed)",
        "tie": "both need the same effort",
        "inconclusive": "no comparison (a front is empty)",
    }[a]


def _change_texts(data: dict[str, Any]) -> list[str]:
    out = []
    for ch in data["uncertainty_changes"]:
        pair = f"{ch['pair'][0]} vs {ch['pair'][1]}"
        if ch["changes"] is None:
            out.append(
                f"{pair}: inconclusive whether uncertainty changes the answer (a front is "
                f"empty): nominal {ch['nominal']}, uncertain {ch['uncertain']}"
            )
        else:
            verb = "changes" if ch["changes"] else "does not change"
            med = ch["ratio_median"]
            meds = (
                ""
                if None in med.values()
                else f"; median flatness/PBC effort ratio {fmt(med['nominal'])} nominally, "
                f"{fmt(med['uncertain'])} under uncertainty"
            )
            out.append(
                f"{pair}: nominally {_answer_text(ch['nominal'])}; under uncertainty "
                f"{_answer_text(ch['uncertain'])} (uncertainty {verb} the answer{meds})"
            )
    return out


def _findings(data: dict[str, Any]) -> list[str]:
    out = []
    for cond in ("nominal", "uncertain"):
        cl = data["effort_claim"].get(cond)
        if cl is not None:
            r = cl["ratios"]
            txt = ", ".join(
                f"{fmt(v)} at the best {LABELS[t.split('_', 1)[1]]} error"
                for t, v in r.items()
                if v is not None
            )
            rng = cl["over_range"]
            band = f"[{cl['band'][0]:g}, {cl['band'][1]:g}]"
            over = (
                ""
                if rng is None
                else f"; over every rms_error both fronts reach the ratio is in {band} on "
                f"{pct(rng['in_band'])} of the range"
            )
            out.append(
                f"Effort claim, {_cond_text(cond, data)}: {cl['verdict']}"
                + (f" (flatness/PBC effort ratio {txt})" if txt else "")
                + (f"; {cl['reason']}" if cl["reason"] else "")
                + over
            )
    for c in data["comparisons"]:
        rt = c["ratio"]
        if rt is None:
            continue
        out.append(
            f"{c['pair'][0]} vs {c['pair'][1]}, {_cond_text(c['condition'], data)}: at matched "
            f"{c['pair'][1]}, flatness needs {fmt(rt['median'])} times the PBC's effort (median "
            f"over the range both fronts reach; from {fmt(rt['min'])} to {fmt(rt['max'])})"
        )
    out += _change_texts(data)
    return out


def _md_front(f: dict[str, Any], data: dict[str, Any]) -> list[str]:
    e, p = f["pair"]
    head = (
        f"#### {LABELS[f['kind']]}, {e} vs {p}, {_cond_text(f['condition'], data)} "
        f"({f['n_trials']} trials, {len(f['points'])} Pareto points, study `{f['study_name']}`)"
    )
    lines = [head, ""]
    if f["status"] != "done":
        lines += [f"Status: {f['status']}" + (f" — {f['message']}" if f["message"] else ""), ""]
    if not f["points"]:
        return [*lines, "No Pareto point.", ""]
    lines += [
        f"| trial | {f['objectives'][0]} [{_unit(e)}] | {f['objectives'][1]} [{_unit(p)}] "
        "| gains | at a bound of the search space |",
        "|---:|---:|---:|---|---|",
    ]
    for pt in f["points"]:
        lines.append(
            f"| {pt['trial']} | {fmt(pt['effort'])} | {fmt(pt['perf'])} | {pt['short']} | "
            f"{', '.join(pt['at_bounds']) or '-'} |"
        )
    lines += ["", "```toml", "[controllers]", *(pt["toml"] for pt in f["points"]), "```"]
    return [*lines, ""]


def _x0_text(x0: Any) -> str:
    if isinstance(x0, str):
        return f'"{x0}"'
    return "(" + ", ".join(f"{v:g}" for v in x0) + ")"


def _setup_text(scen: Mapping[str, Any]) -> str:
    parts = []
    if "sampling" in scen:
        smp = scen["sampling"]
        hw = [t for t in ("sensor", "actuator") if t in scen]
        parts.append(
            f"sampled-data control at {smp['control_rate']:g} Hz, delay "
            f"{smp.get('control_delay', 0)} period(s)"
            + (f", the scenario's [{'], ['.join(hw)}]" if hw else "")
        )
    else:
        parts.append("continuous-time control")
    parts.append(
        "the scenario's input disturbance" if "disturbance" in scen else "no input disturbance"
    )
    return "; ".join(parts)


def markdown(data: dict[str, Any]) -> str:
    """The text of ``report.md``."""
    s = data["settings"]
    lines = [
        "# The fair comparison: Pareto fronts of PBC and flatness control",
        "",
        f"Generated by `{data['command']}` ({data['generated']}; ppr_rs "
        f"{data['ppr_rs_version']}, optuna {data['optuna_version']}, numpy "
        f"{data['numpy_version']}; {s['threads']} thread(s); {data['wall_time_s']:.1f} s).",
        "",
    ]
    if data["interrupted"]:
        lines += [
            "**Interrupted**: a study was stopped by Ctrl-C; its trials done are reported, the "
            "studies after it were not run (their fronts are empty). "
            + (
                f"Run again with `--storage {s['storage']}` to continue."
                if s["storage"]
                else "The studies were in memory: run again, with `--storage` to keep the "
                "trials of an interrupted run."
            ),
            "",
        ]
    src = s["scenario_source"] or "the paper's Section 5 (`ppr_rs.scenario.paper_scenario()`)"
    lines += [
        "## Settings",
        "",
        f"- scenario: {s['scenario']['name']!s} from {src}; horizon {s['t_final']:g} s, "
        f"step {s['dt']:g} s",
        f"- initial state {_x0_text(s['scenario']['x0'])} for every trial and sample; "
        + _setup_text(s["scenario"]),
        f"- trials per study: {s['trials']} nominal, {s['trials_uncertain']} under uncertainty "
        f"(NSGA-II; trial 0 is the scenario's gains); seed {s['seed']}; population "
        f"{s['population'] if s['population'] is not None else 'default'}",
        f"- uncertainty: every plant parameter (M, m, l, I, K) uniform in nominal × "
        f"[{1 - s['uncertainty']:g}, {1 + s['uncertainty']:g}], {s['samples']} samples drawn "
        "once (the same for every trial and both controllers), scored by the 95th percentile; "
        "constraint: no sample diverges (`max:diverged <= 0`), nominally too",
        f"- t_settle_theta2: time after which |theta2 - theta2*| stays within "
        f"{s['settle_band']:g} rad until the end (inf: never; such a point is on no front)",
        "- search spaces (log-uniform, the tuner's defaults widened to hold the default "
        "gains): "
        + "; ".join(
            f"{LABELS[k]} " + ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, (lo, hi) in sp.items())
            for k, sp in s["search_space"].items()
        )
        + ". A front ends where its space ends: a range only one front reaches is a range the "
        "other does not reach within its space",
        f"- storage: {s['storage'] or 'in memory (not kept)'}",
        "",
        "## The paper's effort claim at matched performance",
        "",
        f"> {CLAIM_QUOTE}",
        "",
        f"Checked on {data['effort_claim']['scenario']}"
        + ("." if data["effort_claim"]["scenario"] == ON_PAPER else " (the claim is the paper's)."),
        "",
        "Each front is read as a step function: the least effort a controller needs to reach a "
        "tracking error is the least effort among its Pareto points with an error at most that "
        "(no interpolation between tuned points).",
        "",
    ]
    comps = data["comparisons"]
    for cond in ("nominal", "uncertain"):
        cl = data["effort_claim"].get(cond)
        if cl is None:
            continue
        c = next(x for x in comps if x["condition"] == cond and x["pair"][1] == "rms_error")
        lines += [
            f"**{_cond_text(cond, data)}** — verdict: **{cl['verdict']}** ({cl['criterion']})"
            + (f"; {cl['reason']}" if cl["reason"] else ""),
            "",
        ]
        for t in ("best_pbc", "best_flatness", "default_pbc", "default_flatness"):
            lines.append(f"- {_matched_text(c, t)}")
        rng = cl["over_range"]
        if rng is not None:
            lines.append(
                "- over every rms_error both fronts reach (from "
                f"{fmt(c['envelope']['common_from'])} m, rad): ratio from {fmt(rng['min'])} "
                f"to {fmt(rng['max'])}, median "
                f"{fmt(rng['median'])} (weighted by log error), in [{cl['band'][0]:g}, "
                f"{cl['band'][1]:g}] on {pct(rng['in_band'])} and below 1 on "
                f"{pct(rng['below_one'])} of that range"
            )
        lines.append("")
    lines += ["## Where each front needs less effort", ""]
    for c in comps:
        lines.append(
            f"- {c['pair'][0]} vs {c['pair'][1]}, {_cond_text(c['condition'], data)}: "
            f"**{_answer_text(c['answer'])}** — {_where_text(c)}"
        )
        if c["pair"][1] != "rms_error":
            for t in ("best_pbc", "best_flatness"):
                lines.append(f"  - {_matched_text(c, t)}")
    lines += ["", "## Does uncertainty change the answer?", ""]
    lines += [f"- {t}" for t in _change_texts(data)]
    lines += ["", "## Default gains (trial 0 of every study)", ""]
    for kind, g in data["default_gains"].items():
        origin = f"the scenario's `{g['label']}`" if g["label"] else "the default gains"
        lines.append(f"- {LABELS[kind]} ({origin}): `{g['toml']}`")
    for f in data["fronts"]:
        if f["default"] is not None:
            d = f["default"]
            lines.append(
                f"  - {LABELS[f['kind']]}, {f['pair'][0]} vs {f['pair'][1]}, {f['condition']}: "
                f"{f['objectives'][0]} {fmt(d['effort'])}, {f['objectives'][1]} "
                f"{fmt(d['perf'])}" + ("" if d["feasible"] else " (infeasible: a sample diverged)")
            )
    lines += [
        "",
        "## Pareto points and their gains",
        "",
        "Each line in the last column goes as is under a scenario's `[controllers]` table "
        "(`docs/scenarios.md`).",
        "",
    ]
    for f in data["fronts"]:
        lines += _md_front(f, data)
    return "\n".join(lines).rstrip() + "\n"


def write_report(data: dict[str, Any], outdir: Path) -> None:
    """Write ``report.json`` and ``report.md`` into ``outdir``."""
    write_json(data, outdir / "report.json")
    write_text(markdown(data), outdir / "report.md")


def summary_lines(data: dict[str, Any]) -> list[str]:
    """The lines printed after the outputs are written."""
    return ["  " + t for t in data["findings"]]
