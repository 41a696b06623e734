"""Running scenarios for the command line: the metrics table, the printed setup lines, the
figures and the report of ``ppr-rs paper`` and ``ppr-rs simulate`` (:func:`run_study`), and the
error type every subcommand reports in one line (:class:`CliError`)."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from ._format import fmt
from ._io import output_dir
from .metrics import METRIC_NAMES
from .scenario import Scenario

__all__ = [
    "PROG",
    "CliError",
    "metrics_table",
    "print_written",
    "run_scenario",
    "run_study",
]

PROG = "ppr-rs"
#: The run table's columns: the status, then the metrics up to max_deflection.
TABLE_METRICS: tuple[str, ...] = (
    "status",
    *METRIC_NAMES[: METRIC_NAMES.index("max_deflection") + 1],
)
_PLOT_EXTRA = "the figures need matplotlib: pip install 'ppr_rs[plot]'"
#: The animation ``ppr-rs paper --animate`` writes, and its rate and speed (a 40 s run in 10 s).
PAPER_GIF = "paper.gif"
PAPER_GIF_FPS = 20.0
PAPER_GIF_SPEED = 4.0


class CliError(Exception):
    """A failure to report as one line on stderr with exit status ``status``."""

    def __init__(self, message: str, status: int = 2) -> None:
        super().__init__(message)
        self.status = status


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def metrics_table(summaries: dict[str, dict[str, Any]]) -> str:
    """A plain-text table of the API metrics with their units, one column per controller.

    Numbers are printed by ``ppr_rs._format.fmt`` (4 significant digits, round-off as 0).
    """
    from .report import METRIC_UNITS

    labels = list(summaries)
    rows = [("metric", "unit", *labels)]
    for key in TABLE_METRICS:
        rows.append((key, METRIC_UNITS[key], *(fmt(summaries[lab].get(key)) for lab in labels)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for k, r in enumerate(rows):
        lines.append(
            "  ".join(
                c.ljust(w) if i < 2 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in lines)


def _feedforward_line(scenario: Scenario) -> tuple[str, Any]:
    from .report import limit_margins

    ff = scenario.feedforward()
    pk = ff.peaks()
    text = (
        f"feedforward peaks along the plan (flatness map, model params): |F1| = {fmt(pk['F1'])} N, "
        f"|F2| = {fmt(pk['F2'])} N, |T| = {fmt(pk['T'])} N·m, |phi| = {fmt(pk['phi'])} rad"
    )
    if scenario.limits is not None:
        over = [k for k, v in scenario.limits.check(pk).items() if v]
        lim = scenario.limits.to_dict()
        margin = limit_margins(pk, lim)
        text += (
            "\n  WARNING: the plan exceeds the limit(s) "
            + ", ".join(f"{k} ({fmt(pk[k])} > {lim[k]:g})" for k in over)
            if over
            else "\n  within the limits " + ", ".join(f"{k} <= {v:g}" for k, v in lim.items())
        )
        text += "\n  peak/limit: " + ", ".join(f"{k} {r:.3g}" for k, r in margin.items())
    return text, ff


def _scaled_text(scenario: Scenario) -> str:
    if not scenario.plan.to_dict().get("time_scale_to_limits"):
        return ""
    traj = scenario.trajectory()
    return f" time-scaled to the limits ({traj.t0:g} to {traj.t1:.4g} s)"


def _setup_line(scenario: Scenario) -> str:
    p = scenario.params
    plant = "" if scenario.plant is None else f"; plant {scenario.plant}"
    x0 = (
        scenario.x0
        if isinstance(scenario.x0, str)
        else "(" + ", ".join(f"{v:g}" for v in scenario.x0) + ")"
    )
    return (
        f"scenario {scenario.name!r}: params M={p.M:g} "
        f"m={p.m:g} l={p.l:g} I={p.I:g} K={p.K:g}{plant}; "
        f"plan {scenario.plan.kind}{_scaled_text(scenario)}; x0 {x0}; t_final "
        f"{scenario.t_final:g} s, dt {scenario.dt:g} s; "
        f"controllers {', '.join(scenario.labels)}{_digital_text(scenario)}"
    )


def _digital_text(scenario: Scenario) -> str:
    """The sampled-data settings in a few words ('' for a continuous scenario)."""
    d = scenario.digital
    if d is None:
        return ""
    parts = [f"sampled at {d.control_rate:g} Hz"]
    if d.control_delay:
        parts.append(f"delay {d.control_delay} period(s)")
    if d.sensor is not None and not d.sensor.exact:
        parts.append(f"sensor {d.sensor.velocity} rates (seed {d.seed})")
    if d.actuator is not None and not d.actuator.ideal:
        lim = ", ".join(f"{v:g}" for v in d.actuator.limit)  # type: ignore[union-attr]
        parts.append(f"actuator limit ({lim}), lag {d.actuator.time_constant:g} s")
    return "; " + ", ".join(parts)


def _figures(
    scenario: Scenario, results: dict[str, Any], ff: Any, dest: Path, paper_names: bool
) -> list[tuple[str, str]]:
    """Draw and write the figures into ``dest``; return (file name, description) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plotting

    traj = scenario.trajectory()
    motion = (traj.t0, traj.t1)
    written: list[tuple[str, str]] = []

    def save(fig: Any, name: str, what: str) -> None:
        try:
            plotting.savefig(fig, dest / name)
        finally:
            plt.close(fig)
        written.append((name, what))

    kinds = {c.label: c.kind for c in scenario.controllers if c.label in results}
    if paper_names:
        pbc = next(k for k, v in kinds.items() if v == "pbc")
        flat = next(k for k, v in kinds.items() if v == "flatness")
        save(
            plotting.plot_states(
                results[pbc],
                label="PBC",
                title="PBC: states and desired trajectories",
                motion=motion,
            ),
            "fig2_pbc_states.png",
            "PBC: xB, yB, theta, theta2 against desired (paper Figure 2)",
        )
        save(
            plotting.plot_inputs(
                results[pbc],
                feedforward=ff,
                label="PBC",
                title="PBC: control inputs",
                motion=motion,
            ),
            "fig3_pbc_inputs.png",
            "PBC: F1, F2, T (paper Figure 3)",
        )
        save(
            plotting.plot_result(
                results[flat],
                feedforward=ff,
                label="flatness",
                title="Flatness control: states and inputs",
                motion=motion,
            ),
            "fig4_flatness.png",
            "flatness controller: states and inputs (paper Figure 4)",
        )
        save(
            plotting.plot_comparison(
                {"PBC": results[pbc], "flatness": results[flat]},
                title="PBC vs flatness control",
                motion=motion,
            ),
            "comparison.png",
            "both controllers: theta2, deflection phi, error, inputs",
        )
        return written
    for lab, res in results.items():
        save(
            plotting.plot_states(
                res, label=lab, title=f"{lab}: states and desired trajectories", motion=motion
            ),
            f"{lab}_states.png",
            f"{lab}: xB, yB, theta, theta2 against desired",
        )
        save(
            plotting.plot_inputs(
                res, feedforward=ff, label=lab, title=f"{lab}: control inputs", motion=motion
            ),
            f"{lab}_inputs.png",
            f"{lab}: F1, F2, T with the plan's feedforward",
        )
    if len(results) >= 2:
        save(
            plotting.plot_comparison(results, title="controllers side by side", motion=motion),
            "comparison.png",
            "all controllers: theta2, deflection phi, error, inputs",
        )
    save(
        plotting.plot_path(results, traj=traj, title=scenario.name),
        "path.png",
        "base path in the plane",
    )
    return written


def _print_claims(report: dict[str, Any], w: TextIO) -> None:
    from . import report as rpt

    claims = report["claims"]
    if not claims:
        print(
            "the paper's claims are not checked: this is not the paper's Section 5 scenario "
            "(--claims checks them anyway)",
            file=w,
        )
        return
    other = report["claims_checked_on"] == rpt.ON_OTHER
    if other:
        print(
            "the paper's claims, checked on a different scenario than the paper's Section 5 "
            "(a verdict describes these runs, not the paper):",
            file=w,
        )
    for c in claims:
        if c["verdict"] == rpt.UNCHECKED and not other:
            continue
        why = f" ({c['reason']})" if c.get("reason") else ""
        tag = " [different scenario]" if other else ""
        print(f"claim {c['id']}{tag}: {c['verdict']}{why}", file=w)


def run_scenario(
    scenario: Scenario,
    dest: Path | None,
    *,
    paper_names: bool,
    save_results: bool,
    labels: Sequence[str] | None,
    claims: bool | None,
    w: TextIO,
    animate: bool = False,
) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """Run, print and (with ``dest``) write into ``dest``; return the report and the files."""
    from . import report as rpt

    print(_setup_line(scenario), file=w)
    ff_text, ff = _feedforward_line(scenario)
    print(ff_text, file=w)
    t_sim = time.perf_counter()
    results = scenario.run(labels)
    sim_s = time.perf_counter() - t_sim
    for lab, res in results.items():
        if not res.ok:
            print(f"WARNING: {lab}: {res.message}", file=w)
    print(f"simulated {len(results)} controller(s) in {sim_s:.2f} s", file=w)

    written: list[tuple[str, str]] = []
    if dest is not None:
        dest.mkdir(parents=True, exist_ok=True)
        written += _figures(scenario, results, ff, dest, paper_names)
        if save_results:
            for lab, res in results.items():
                res.save(dest / f"{lab}.npz")
                written.append((f"{lab}.npz", f"{lab}: SimResult (SimResult.load)"))
        if animate:
            from .animation import animate as write_animation

            write_animation(results, dest / PAPER_GIF, fps=PAPER_GIF_FPS, speed=PAPER_GIF_SPEED)
            written.append((PAPER_GIF, "animation: " + ", ".join(results) + " side by side"))
    figures = [name for name, _ in written if name.endswith(".png")]
    report = rpt.build_report(scenario, results, feedforward=ff, figures=figures, claims=claims)
    print(metrics_table({lab: report[lab] for lab in results}), file=w)
    comp = report["comparison"]
    if comp.get("effort_ratio_flatness_pbc") is not None:
        print(f"effort_l2 ratio flatness/PBC: {fmt(comp['effort_ratio_flatness_pbc'])}", file=w)
    _print_claims(report, w)
    if dest is not None:
        rpt.write_report(report, dest)
        written += [
            ("report.json", "metrics, claims and scenario (JSON)"),
            ("report.md", "the report for people"),
        ]
    return report, written


def print_written(written: list[tuple[str, str]], where: Path, w: TextIO) -> None:
    """Print the files written into ``where`` with what each holds."""
    print(f"wrote {len(written)} file(s) to {where}:", file=w)
    width = max(len(name) for name, _ in written)
    for name, what in written:
        print(f"  {name.ljust(width)}  {what}", file=w)


def run_study(
    scenario: Scenario,
    out: str | Path | None,
    *,
    paper_names: bool = False,
    save_results: bool = False,
    labels: Sequence[str] | None = None,
    stream: TextIO | None = None,
    claims: bool | None = None,
) -> dict[str, Any]:
    """Run a scenario, print what it asks and what it measured, and write figures and report.

    Parameters
    ----------
    scenario : Scenario
        What to run.
    out : path or None
        Output folder; None prints only. The outputs are written into a temporary directory
        and installed into ``out`` only on success (``out`` then holds exactly them; see
        ``ppr_rs._io.output_dir``); on a failure ``out`` is unchanged.
    paper_names : bool
        Name the figures as the paper does (``fig2_pbc_states.png``, ``fig3_pbc_inputs.png``,
        ``fig4_flatness.png``, ``comparison.png``); needs a ``pbc`` and a ``flatness``
        controller. Otherwise ``<label>_states.png``, ``<label>_inputs.png``, ``path.png``
        and, for two or more controllers, ``comparison.png``.
    save_results : bool
        Also write each run as ``<label>.npz`` (``SimResult.save``).
    labels : sequence of str, optional
        Run only these controllers.
    stream : text stream, optional
        Where to print (default stdout).
    claims : bool, optional
        Check the paper's claims: None on the paper's scenario only, True always (labelled as
        checked on a different scenario when it is not the paper's), False never.

    Returns
    -------
    dict
        The report (``ppr_rs.report.build_report``) with ``"written"``: the files written.
    """
    w = sys.stdout if stream is None else stream
    t_start = time.perf_counter()
    opts: dict[str, Any] = {
        "paper_names": paper_names,
        "save_results": save_results,
        "labels": labels,
        "claims": claims,
        "w": w,
    }
    if out is None:
        report, written = run_scenario(scenario, None, **opts)
    else:
        with output_dir(out) as tmp:
            report, written = run_scenario(scenario, tmp, **opts)
        print_written(written, Path(out), w)
    print(f"done in {time.perf_counter() - t_start:.2f} s", file=w)
    report["written"] = [str(Path(out) / name) for name, _ in written] if out else []
    return report
