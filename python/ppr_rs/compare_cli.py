"""``ppr-rs compare [SCENARIO] --out DIR``: the command line of :mod:`ppr_rs.compare`.

Arguments are checked, then ``--out``, the scenario file and ``--storage``, before any work; the
studies run into a temporary directory installed into ``--out`` when the figures and the report
are written (``ppr_rs.study.run_cli``). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .compare import PAIRS, CompareConfig, figure_name, objective_metrics, run_compare
from .scenario import load_scenario
from .study import (
    StudyInputError,
    StudyJob,
    add_seed_and_threads,
    arg_positive_int,
    run_cli,
    study_parser,
)

__all__ = ["build_parser", "config_from_args", "main"]


def build_parser(prog: str = "ppr-rs compare") -> argparse.ArgumentParser:
    """The argument parser of ``ppr-rs compare``."""
    d = CompareConfig.__dataclass_fields__
    p = study_parser(
        prog,
        "The fair comparison of PBC and flatness control: multi-objective tuning of both "
        "controllers (effort_l2 against rms_error and against t_settle_theta2, nominal and "
        "under ±20 % parametric uncertainty); writes the Pareto-front figures, report.md "
        "and report.json into --out.",
        "scenario file (TOML, as for 'ppr-rs simulate'): plan, model, plant, x0, t_final, "
        "dt and the base gains of both controllers (default: the paper's Section 5)",
    )
    p.add_argument(
        "--trials",
        type=arg_positive_int,
        default=None,
        metavar="N",
        help=(
            f"trials per study, nominal and under uncertainty (default "
            f"{d['trials'].default} nominal, {d['trials_uncertain'].default} under uncertainty)"
        ),
    )
    p.add_argument(
        "--samples",
        type=arg_positive_int,
        default=None,
        metavar="N",
        help=f"samples per trial under uncertainty ({d['n'].default})",
    )
    p.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="Optuna storage (sqlite:///tune.db) keeping the studies; a second run continues them",
    )
    add_seed_and_threads(p)
    p.add_argument(
        "--performance",
        type=_arg_performance,
        default=None,
        metavar="METRICS",
        help=(
            "performance metrics tuned against effort_l2, comma-separated, one figure each "
            f"({','.join(p[1] for p in PAIRS)})"
        ),
    )
    return p


def _arg_performance(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(v for v in text.replace(" ", "").split(",") if v))
    choices = [m for m in objective_metrics() if m != "effort_l2"]
    bad = [v for v in names if v not in choices]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"expected metrics among {','.join(choices)}, got {text!r}"
        )
    return names


def config_from_args(args: argparse.Namespace) -> CompareConfig:
    """The ``CompareConfig`` for parsed arguments.

    Raises
    ------
    ppr_rs.scenario.ScenarioError
        The scenario file is missing or invalid.
    StudyInputError
        A setting is refused.
    """
    changes: dict[str, Any] = {}
    if args.trials is not None:
        changes["trials"] = args.trials
        changes["trials_uncertain"] = args.trials
    for opt, field in (("samples", "n"), ("seed", "seed"), ("threads", "threads")):
        if getattr(args, opt) is not None:
            changes[field] = getattr(args, opt)
    if args.storage is not None:
        changes["storage"] = args.storage
    if args.performance is not None:
        changes["pairs"] = tuple(("effort_l2", m) for m in args.performance)
    if args.scenario is not None:
        changes["scenario"] = load_scenario(args.scenario)
    try:
        return CompareConfig(**changes)
    except (TypeError, ValueError) as exc:
        raise StudyInputError(str(exc)) from None


def _check_storage(url: str) -> None:
    import optuna

    try:
        optuna.storages.get_storage(url)
    except Exception as exc:  # sqlalchemy's errors for a bad URL or an unreachable database
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise StudyInputError(f"--storage {url}: cannot open it ({first})") from None


def _job(args: argparse.Namespace, command: str) -> StudyJob:
    from .compare_figures import write_figures
    from .compare_report import report_data, summary_lines, write_report

    cfg = config_from_args(args)
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise StudyInputError("the tuning needs optuna: pip install 'ppr_rs[tune]'") from None
    scen = cfg.scenario
    where = f"scenario {scen.name!r} ({scen.source})" if scen.source else "the paper's scenario"
    n_st = len(cfg.pairs) * 2
    announce = (
        f"comparison on {where}: {n_st} nominal studies x {cfg.trials} trials, {n_st} under "
        f"±{100 * cfg.uncertainty:g} % uncertainty x {cfg.trials_uncertain} trials x {cfg.n} "
        f"samples ({scen.t_final:g} s, dt {scen.dt:g} s), seed {cfg.seed}"
        + (f", storage {cfg.storage}" if cfg.storage else "")
    )
    if cfg.storage is not None:
        _check_storage(cfg.storage)
    state = {"interrupted": False}
    outputs = ("report.md", "report.json", *(figure_name(p) for p in cfg.pairs))

    def produce(outdir: Path, log: Callable[[str], None]) -> list[str]:
        def progress(line: str) -> None:
            print(line, file=sys.stderr, flush=True)

        result = run_compare(cfg, log=progress)
        state["interrupted"] = result.interrupted
        data = report_data(result, command)
        write_figures(result, outdir)
        write_report(data, outdir)
        return summary_lines(data)

    return StudyJob(
        announce=announce,
        produce=produce,
        outputs=outputs,
        interrupted=lambda: state["interrupted"],
    )


def main(argv: list[str] | None = None) -> int:
    """``ppr-rs compare``: run the comparison and write its outputs into ``--out``.

    Returns 0 on success, 2 for bad arguments, a bad ``--out``, scenario file or storage URL or
    a missing extra (one line on stderr), 1 on an unexpected failure and 130 when interrupted
    (a Ctrl-C during a tuning study still writes the outputs, from the trials done, marked as
    interrupted; a second Ctrl-C, or one outside the studies, writes nothing).
    """
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = " ".join(["ppr-rs compare", *argv_list])
    return run_cli("ppr-rs compare", build_parser(), argv_list, lambda a: _job(a, command))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
