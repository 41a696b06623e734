"""The ``ppr-rs`` command line (see ``docs/cli.md``).

``ppr-rs paper --out DIR``
    Reproduce the paper's Section 5 with both controllers: figures 2-4, a comparison figure,
    ``report.json`` and ``report.md`` (the paper's claims checked against the numbers).
``ppr-rs simulate [FILE] [--out DIR]``
    Run a scenario file (default: the paper scenario), print the feedforward peaks and a
    metrics table; with ``--out``, write the figures and the report as well.
``ppr-rs robustness ...``
    The robustness study (``ppr_rs.robustness``).

Invalid scenario files give a one-line error on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from .scenario import Scenario, ScenarioError, load_scenario, paper_scenario

__all__ = ["main", "metrics_table", "run_study"]

PROG = "ppr-rs"
_TABLE_METRICS: tuple[tuple[str, str], ...] = (
    ("rms_error", "m,rad"),
    ("max_error", "m,rad"),
    ("final_error", "m,rad"),
    ("effort_l2", ""),
    ("effort_peak", "N,N·m"),
    ("max_deflection", "rad"),
)


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "nan" if value != value else f"{value:.4g}"
    return str(value)


def metrics_table(summaries: dict[str, dict[str, Any]]) -> str:
    """A plain-text table of the API metrics, one column per controller label."""
    labels = list(summaries)
    rows = [("metric", "unit", *labels)]
    rows.append(("status", "", *(str(summaries[lab].get("status", "")) for lab in labels)))
    for key, unit in _TABLE_METRICS:
        rows.append((key, unit, *(_fmt(summaries[lab].get(key)) for lab in labels)))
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
    ff = scenario.feedforward()
    pk = ff.peaks()
    text = (
        f"feedforward peaks along the plan (flatness map, model params): |F1| = {pk['F1']:.4g} N, "
        f"|F2| = {pk['F2']:.4g} N, |T| = {pk['T']:.4g} N·m, |phi| = {pk['phi']:.4g} rad"
    )
    if scenario.limits is not None:
        over = [k for k, v in scenario.limits.check(pk).items() if v]
        lim = scenario.limits.to_dict()
        text += (
            "\n  WARNING: the plan exceeds the limit(s) "
            + ", ".join(f"{k} ({pk[k]:.4g} > {lim[k]:g})" for k in over)
            if over
            else "\n  within the limits " + ", ".join(f"{k} <= {v:g}" for k, v in lim.items())
        )
    return text, ff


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
        f"plan {scenario.plan.kind}; x0 {x0}; t_final "
        f"{scenario.t_final:g} s, dt {scenario.dt:g} s; "
        f"controllers {', '.join(scenario.labels)}"
    )


def run_study(
    scenario: Scenario,
    out: str | Path | None,
    *,
    paper_names: bool = False,
    save_results: bool = False,
    labels: Sequence[str] | None = None,
    stream: TextIO | None = None,
) -> dict[str, Any]:
    """Run a scenario, print what it asks and what it measured, and write figures and report.

    Parameters
    ----------
    scenario : Scenario
        What to run.
    out : path or None
        Output folder (created); None prints only.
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

    Returns
    -------
    dict
        The report (``ppr_rs.report.build_report``) with ``"written"``: the files written.
    """
    from . import report as rpt

    w = sys.stdout if stream is None else stream
    t_start = time.perf_counter()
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

    traj = scenario.trajectory()
    motion = (traj.t0, traj.t1)
    written: list[tuple[Path, str]] = []
    figures: list[str] = []
    if out is not None:
        outdir = Path(out)
        outdir.mkdir(parents=True, exist_ok=True)
        import matplotlib

        matplotlib.use("Agg")
        from . import plotting

        def save(fig: Any, name: str, what: str) -> None:
            path = plotting.savefig(fig, outdir / name)
            written.append((path, what))
            figures.append(name)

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
        else:
            for lab, res in results.items():
                save(
                    plotting.plot_states(
                        res,
                        label=lab,
                        title=f"{lab}: states and desired trajectories",
                        motion=motion,
                    ),
                    f"{lab}_states.png",
                    f"{lab}: xB, yB, theta, theta2 against desired",
                )
                save(
                    plotting.plot_inputs(
                        res,
                        feedforward=ff,
                        label=lab,
                        title=f"{lab}: control inputs",
                        motion=motion,
                    ),
                    f"{lab}_inputs.png",
                    f"{lab}: F1, F2, T with the plan's feedforward",
                )
            if len(results) >= 2:
                save(
                    plotting.plot_comparison(
                        results, title="controllers side by side", motion=motion
                    ),
                    "comparison.png",
                    "all controllers: theta2, deflection phi, error, inputs",
                )
            save(
                plotting.plot_path(results, traj=traj, title=scenario.name),
                "path.png",
                "base path in the plane",
            )
        if save_results:
            for lab, res in results.items():
                written.append(
                    (res.save(outdir / f"{lab}.npz"), f"{lab}: SimResult (SimResult.load)")
                )

    report = rpt.build_report(scenario, results, feedforward=ff, figures=figures)
    summaries = {lab: report[lab] for lab in results}
    print(metrics_table(summaries), file=w)
    comp = report["comparison"]
    if comp.get("effort_ratio_flatness_pbc") is not None:
        print(f"effort_l2 ratio flatness/PBC: {comp['effort_ratio_flatness_pbc']:.3g}", file=w)
    for c in report["claims"]:
        if c["verdict"] != rpt.UNCHECKED:
            print(f"claim {c['id']}: {c['verdict']}", file=w)
    if out is not None:
        jpath, mpath = rpt.write_report(report, out)
        written += [
            (jpath, "metrics, claims and scenario (JSON)"),
            (mpath, "the report for people"),
        ]
        print(f"wrote {len(written)} file(s) to {Path(out)}:", file=w)
        width = max(len(p.name) for p, _ in written)
        for path, what in written:
            print(f"  {path.name.ljust(width)}  {what}", file=w)
    print(f"done in {time.perf_counter() - t_start:.2f} s", file=w)
    report["written"] = [str(p) for p, _ in written]
    return report


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="PPR mobile robot with a flexible joint: passivity-based and flatness control.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p_paper = sub.add_parser(
        "paper",
        help="reproduce the paper's Section 5 (figures, report.json, report.md)",
        description="Run Section 5 with both controllers and the API defaults; write figures 2-4, "
        "comparison.png, report.json and report.md into DIR.",
    )
    p_paper.add_argument(
        "--out", metavar="DIR", default="ppr-paper", help="output folder (default: %(default)s)"
    )
    p_paper.add_argument(
        "--save-results", action="store_true", help="also write pbc.npz and flatness.npz"
    )

    p_sim = sub.add_parser(
        "simulate",
        help="run a scenario file (default: the paper scenario) and print its metrics",
        description="Run a TOML scenario (docs/scenarios.md). Without FILE, the paper scenario "
        "with "
        "both controllers. Prints the feedforward peaks and the metrics; with --out, writes "
        "figures and report.",
    )
    p_sim.add_argument("file", nargs="?", metavar="FILE", help="scenario file (TOML)")
    p_sim.add_argument("--out", metavar="DIR", help="write figures, report.json and report.md here")
    p_sim.add_argument(
        "--controller",
        metavar="LABEL",
        action="append",
        help="run only this controller (repeatable)",
    )
    p_sim.add_argument(
        "--save-results", action="store_true", help="with --out, also write <label>.npz"
    )

    sub.add_parser(
        "robustness",
        help="robustness study (ppr_rs.robustness); arguments are passed on",
        add_help=False,
    )
    return parser


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _error(message: str) -> int:
    print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ppr-rs``; returns the exit status (0 ok, 2 bad input)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] == "robustness":
        try:
            from .robustness import main as robustness_main
        except ImportError as exc:
            return _error(f"the robustness study is not available ({exc})")
        status = robustness_main(args_list[1:])
        return int(status or 0)
    args = _parser().parse_args(args_list)
    if (args.command == "paper" or args.out is not None) and not _have_matplotlib():
        return _error("the figures need matplotlib: pip install 'ppr_rs[plot]'")
    try:
        if args.command == "paper":
            run_study(paper_scenario(), args.out, paper_names=True, save_results=args.save_results)
            return 0
        scenario = paper_scenario() if args.file is None else load_scenario(args.file)
        if args.controller:
            unknown = [c for c in args.controller if c not in scenario.labels]
            if unknown:
                return _error(
                    f"--controller: no controller {unknown[0]!r} in "
                    f"the scenario (have {', '.join(scenario.labels)})"
                )
        if args.save_results and args.out is None:
            return _error("--save-results needs --out DIR")
        run_study(scenario, args.out, save_results=args.save_results, labels=args.controller)
        return 0
    except ScenarioError as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(f"{exc.filename or ''}: {exc.strerror or exc}")


if __name__ == "__main__":
    raise SystemExit(main())
