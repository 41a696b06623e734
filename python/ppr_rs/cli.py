"""The ``ppr-rs`` command line (see ``docs/cli.md``).

``ppr-rs paper [--out DIR]``
    Reproduce the paper's Section 5 with both controllers: figures 2-4, a comparison figure,
    ``report.json`` and ``report.md`` (the paper's claims checked against the numbers).
``ppr-rs simulate [FILE ...] [--out DIR]``
    Run scenario files (default: the paper scenario), print the feedforward peaks and a
    metrics table; with ``--out``, write the figures and the report as well.
``ppr-rs animate RESULT.npz [...] --out FILE.gif``
    Animate saved results (``SimResult.save``), several side by side; ``paper --animate``
    writes ``paper.gif`` with both controllers.
``ppr-rs robustness ...``
    The robustness study (``ppr_rs.robustness``).
``ppr-rs compare ...``
    The fair comparison by Pareto fronts (``ppr_rs.compare``).

Every error a user can fix (bad arguments, an invalid or unreadable scenario file, a missing
extra, an unusable ``--out``) is one line on stderr and exit status 2; an unexpected failure is
one line and status 1; Ctrl-C is status 130. No traceback is printed. Outputs are written into a
temporary directory and installed into ``--out`` only when the whole run succeeded
(``ppr_rs._io.output_dir``): a failed run leaves the previous outputs whole.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ._format import fmt
from ._io import check_out_dir, output_dir
from .scenario import Scenario, ScenarioError, load_scenario, paper_scenario

__all__ = ["CliError", "main", "metrics_table", "run_study"]

PROG = "ppr-rs"
_TABLE_METRICS: tuple[str, ...] = (
    "status",
    "rms_error",
    "max_error",
    "final_error",
    "effort_l2",
    "effort_peak",
    "max_deflection",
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
    for key in _TABLE_METRICS:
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


def _study(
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


def _print_written(written: list[tuple[str, str]], where: Path, w: TextIO) -> None:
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
        report, written = _study(scenario, None, **opts)
    else:
        with output_dir(out) as tmp:
            report, written = _study(scenario, tmp, **opts)
        _print_written(written, Path(out), w)
    print(f"done in {time.perf_counter() - t_start:.2f} s", file=w)
    report["written"] = [str(Path(out) / name) for name, _ in written] if out else []
    return report


# ---------------------------------------------------------------------- the command line
def _parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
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
    p_paper.add_argument(
        "--animate",
        action="store_true",
        help=f"also write {PAPER_GIF}: both controllers side by side "
        f"({PAPER_GIF_FPS:g} frames/s, {PAPER_GIF_SPEED:g}x speed)",
    )

    p_sim = sub.add_parser(
        "simulate",
        help="run scenario files (default: the paper scenario) and print their metrics",
        description="Run TOML scenarios (docs/scenarios.md), one after the other. Without FILE, "
        "the paper scenario with both controllers. Prints the feedforward peaks and the metrics; "
        "with --out, writes figures and report into DIR (with several files, into DIR/<name>, "
        "one folder per file, named after the file without .toml).",
    )
    p_sim.add_argument("files", nargs="*", metavar="FILE", help="scenario file (TOML)")
    p_sim.add_argument(
        "--out", metavar="DIR", help="write figures, report.json and report.md into DIR"
    )
    p_sim.add_argument(
        "--controller",
        metavar="LABEL",
        action="append",
        help="run only this controller (repeatable)",
    )
    p_sim.add_argument(
        "--save-results", action="store_true", help="with --out, also write <label>.npz"
    )
    p_sim.add_argument(
        "--claims",
        action="store_true",
        help="check the paper's claims even when the scenario is not the paper's "
        "(they are then labelled as checked on a different scenario)",
    )

    p_anim = sub.add_parser(
        "animate",
        help="animate saved results (GIF, or MP4 with ffmpeg)",
        description="Animate results saved with --save-results (SimResult.save): the base to "
        "scale, the arm, the spring, the desired configuration as a ghost, trails and a clock. "
        "Several files are drawn side by side with one clock. A .gif needs only Pillow; an "
        ".mp4 needs ffmpeg on PATH.",
    )
    p_anim.add_argument("results", nargs="+", metavar="RESULT", help="a .npz SimResult file")
    p_anim.add_argument("--out", metavar="FILE", required=True, help="FILE.gif or FILE.mp4")
    p_anim.add_argument(
        "--fps", type=float, default=30.0, help="frames per second (default: %(default)g)"
    )
    p_anim.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per second of video (default: %(default)g)",
    )

    p_rob = sub.add_parser(
        "robustness",
        help="robustness study (ppr_rs.robustness); arguments are passed on",
        add_help=False,
    )
    p_tune = sub.add_parser(
        "tune",
        help="tune one controller of a scenario file (ppr_rs.tune); arguments are passed on",
        add_help=False,
    )
    p_cmp = sub.add_parser(
        "compare",
        help="Pareto fronts of PBC and flatness control (ppr_rs.compare); arguments are passed on",
        add_help=False,
    )
    return parser, {
        "paper": p_paper,
        "simulate": p_sim,
        "animate": p_anim,
        "robustness": p_rob,
        "tune": p_tune,
        "compare": p_cmp,
    }


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _check_out(out: str | None) -> None:
    if out is not None:
        problem = check_out_dir(out, "--out")
        if problem:
            raise CliError(problem)


def _load_all(files: Sequence[str]) -> list[tuple[str, Scenario]]:
    if not files:
        return [("paper", paper_scenario())]
    return [(Path(f).stem, load_scenario(f)) for f in files]


def _simulate(args: argparse.Namespace) -> None:
    if args.save_results and args.out is None:
        raise CliError("--save-results needs --out DIR")
    _check_out(args.out)
    if args.out is not None and not _have_matplotlib():
        raise CliError(_PLOT_EXTRA)
    scenarios = _load_all(args.files)
    for _, scen in scenarios:
        unknown = [c for c in args.controller or () if c not in scen.labels]
        if unknown:
            where = f"{scen.source}: " if scen.source else ""
            raise CliError(
                f"--controller: {where}no controller {unknown[0]!r} in "
                f"the scenario (have {', '.join(scen.labels)})"
            )
    several = len(scenarios) > 1
    if several and args.out is not None:
        stems = [stem for stem, _ in scenarios]
        dup = next((s for s in stems if stems.count(s) > 1), None)
        if dup is not None:
            raise CliError(
                f"--out {args.out}: two scenario files are named {dup!r}; each file's outputs go "
                "into a folder named after it, so the names must differ"
            )
    claims: bool | None = True if args.claims else None
    t_start = time.perf_counter()
    w = sys.stdout
    opts: dict[str, Any] = {
        "paper_names": False,
        "save_results": args.save_results,
        "labels": args.controller,
        "claims": claims,
        "w": w,
    }
    if args.out is None:
        for i, (_, scen) in enumerate(scenarios):
            if i:
                print(file=w)
            _run_file(scen, None, None, opts)
    else:
        out = Path(args.out)
        done: list[tuple[Path, list[tuple[str, str]]]] = []
        try:
            with output_dir(out) as tmp:
                for i, (stem, scen) in enumerate(scenarios):
                    if i:
                        print(file=w)
                    dest = tmp / stem if several else tmp
                    done.append((out / stem if several else out, _run_file(scen, dest, out, opts)))
        except OSError as exc:  # creating the temporary folder or installing the outputs
            raise _write_error(out, exc) from None
        for folder, written in done:
            _print_written(written, folder, w)
    print(f"done in {time.perf_counter() - t_start:.2f} s", file=w)


def _write_error(out: Path, exc: OSError) -> CliError:
    name = Path(exc.filename).name if exc.filename else ""
    what = f"cannot write {name}" if name else "cannot write the outputs"
    return CliError(
        f"--out {out}: {what} ({exc.strerror or exc}); the previous outputs are kept as they were"
    )


def _run_file(
    scen: Scenario, dest: Path | None, out: Path | None, opts: dict[str, Any]
) -> list[tuple[str, str]]:
    """One scenario's study; a failure becomes a one-line :class:`CliError` naming its file."""
    where = f"{scen.source}: " if scen.source else f"scenario {scen.name!r}: "
    try:
        _, written = _study(scen, dest, **opts)
    except (CliError, ScenarioError, KeyboardInterrupt, BrokenPipeError):
        raise
    except ImportError as exc:
        raise CliError(f"{where}a missing extra: {exc} (pip install 'ppr_rs[plot]')") from None
    except OSError as exc:
        if out is None:
            raise CliError(f"{where}{exc.strerror or exc}") from None
        raise _write_error(out, exc) from None
    except (ValueError, TypeError) as exc:
        raise CliError(f"{where}{exc}") from None
    except OverflowError as exc:
        raise CliError(
            f"{where}a number overflows ({exc}); choose values of moderate size"
        ) from None
    except MemoryError:
        raise CliError(f"{where}out of memory; shorten the run or raise record_every") from None
    except Exception as exc:
        raise CliError(f"{where}internal error: {type(exc).__name__}: {exc}", status=1) from None
    return written


def _paper(args: argparse.Namespace) -> None:
    _check_out(args.out)
    if not _have_matplotlib():
        raise CliError(_PLOT_EXTRA)
    t_start = time.perf_counter()
    opts: dict[str, Any] = {
        "paper_names": True,
        "save_results": args.save_results,
        "labels": None,
        "claims": True,
        "w": sys.stdout,
        "animate": args.animate,
    }
    out = Path(args.out)
    try:
        with output_dir(out) as tmp:
            written = _run_file(paper_scenario(), tmp, out, opts)
    except OSError as exc:  # creating the temporary folder or installing the outputs
        raise _write_error(out, exc) from None
    _print_written(written, out, sys.stdout)
    print(f"done in {time.perf_counter() - t_start:.2f} s")


def _animate(args: argparse.Namespace) -> None:
    from .result import SimResult

    if not _have_matplotlib():
        raise CliError("animations need matplotlib and Pillow: pip install 'ppr_rs[plot]'")
    for opt, value in (("--fps", args.fps), ("--speed", args.speed)):
        if not (np.isfinite(value) and value > 0):
            raise CliError(f"{opt} must be a finite number > 0, got {value:g}")
    results: dict[str, SimResult] = {}
    for name in args.results:
        try:
            res = SimResult.load(name)
        except OSError as exc:
            raise CliError(f"{name}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise CliError(str(exc)) from None
        label = str(res.meta.get("controller") or res.meta.get("kind") or Path(name).stem)
        while label in results:
            label += "'"
        results[label] = res
    from .animation import animate

    out = Path(args.out)
    t_start = time.perf_counter()
    try:
        animate(results, out, fps=args.fps, speed=args.speed)
    except (ValueError, TypeError, RuntimeError, ImportError) as exc:
        msg = str(exc)
        raise CliError("--out " + msg[5:] if msg.startswith("path ") else msg) from None
    except OSError as exc:
        raise CliError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    size = out.stat().st_size / 1e6
    print(f"wrote {out} ({size:.2f} MB) in {time.perf_counter() - t_start:.2f} s")


def _main(args_list: list[str]) -> int:
    if args_list and args_list[0] == "robustness":
        try:
            from .robustness import main as robustness_main
        except ImportError as exc:
            raise CliError(f"the robustness study is not available ({exc})") from None
        status = robustness_main(args_list[1:])
        return int(status or 0)
    if args_list and args_list[0] == "tune":
        from .cli_tune import main as tune_main

        return tune_main(args_list[1:])
    if args_list and args_list[0] == "compare":
        from .compare import main as compare_main

        return int(compare_main(args_list[1:]) or 0)
    parser, subs = _parser()
    args, extra = parser.parse_known_args(args_list)
    if extra:
        subs[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    if args.command == "paper":
        _paper(args)
    elif args.command == "animate":
        _animate(args)
    else:
        _simulate(args)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ppr-rs``; returns the exit status.

    0 on success, 2 for an error the user can fix (one line on stderr), 1 for an unexpected
    failure (one line), 130 when interrupted.
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    try:
        # Extreme but valid settings overflow to inf, which the tables and reports print as
        # such; numpy's warnings about it would only add lines to stderr.
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return _main(args_list)
    except SystemExit as exc:  # argparse: --help, --version (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except CliError as exc:
        print(f"{PROG}: error: {_one_line(str(exc))}", file=sys.stderr)
        return exc.status
    except ScenarioError as exc:
        print(f"{PROG}: error: {_one_line(str(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; the previous outputs are kept", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (``ppr-rs simulate | head``): stop quietly
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 1
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{PROG}: error: {where}{_one_line(exc.strerror or str(exc))}", file=sys.stderr)
        return 2
    except Exception as exc:
        print(
            f"{PROG}: internal error: {type(exc).__name__}: {_one_line(str(exc))}",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
