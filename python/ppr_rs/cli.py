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
``ppr-rs tune SCENARIO --controller LABEL ...``
    Tune one controller of a scenario file and print its gains as TOML (``ppr_rs.cli_tune``).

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
from typing import Any

import numpy as np

from ._io import check_out_dir, output_dir
from .scenario import Scenario, ScenarioError, load_scenario, paper_scenario

__all__ = ["CliError", "main", "metrics_table", "run_study"]

from .cli_run import (
    _PLOT_EXTRA,
    PAPER_GIF,
    PAPER_GIF_FPS,
    PAPER_GIF_SPEED,
    PROG,
    CliError,
    _one_line,
    metrics_table,
    print_written,
    run_scenario,
    run_study,
)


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
            print_written(written, folder, w)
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
        _, written = run_scenario(scen, dest, **opts)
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
    print_written(written, out, sys.stdout)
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
