"""The ``ppr-rs robustness`` command line: its parser, the study configuration from its
arguments, and the job that runs the study and writes its outputs
(:func:`ppr_rs.robustness.run_study`)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .robustness import (
    QUICK,
    SWEEPS,
    StudyConfig,
    conditions,
    output_files,
    run_study,
)
from .robustness_figures import write_figures, write_hardware_figures
from .robustness_report import write_report
from .scenario import load_scenario
from .study import (
    StudyInputError,
    StudyJob,
    add_seed_and_threads,
    arg_amplitudes,
    arg_percentages,
    arg_positive_int,
    run_cli,
    study_parser,
)


def build_parser(prog: str = "ppr-rs robustness") -> argparse.ArgumentParser:
    """The argument parser of ``ppr-rs robustness``."""
    p = study_parser(
        prog,
        "Monte-Carlo robustness study: PBC versus flatness control on common random numbers "
        "under parametric uncertainty and input disturbances; writes figures, report.md "
        "and report.json into --out.",
        "scenario file (TOML, as for 'ppr-rs simulate') giving the plan, model, plant, both "
        "controllers' gains, x0, t_final and dt (default: the paper's Section 5)",
    )
    p.add_argument(
        "--samples",
        "--n",
        dest="n",
        type=arg_positive_int,
        default=None,
        metavar="N",
        help=(
            "samples per condition and controller (500), and per cell of the rate, noise and "
            "limits sweeps unless --sweep-samples is given"
        ),
    )
    add_seed_and_threads(p)
    p.add_argument(
        "--levels",
        type=arg_percentages,
        default=None,
        metavar="PCTS",
        help="parametric uncertainty levels in percent, comma-separated (0,5,10,20,50)",
    )
    p.add_argument(
        "--disturbance-levels",
        type=arg_amplitudes,
        default=None,
        metavar="AMPS",
        help="disturbance amplitudes A in N, comma-separated (0.05,0.2,0.5); '' for none",
    )
    p.add_argument(
        "--sweeps",
        type=_arg_sweeps,
        default=None,
        metavar="LIST",
        help=f"sweeps to run, comma-separated, among {','.join(SWEEPS)} (all)",
    )
    p.add_argument(
        "--sweep-samples",
        type=arg_positive_int,
        default=None,
        metavar="N",
        help="samples per cell and controller of the rate, noise and limits sweeps (100)",
    )
    p.add_argument(
        "--rates",
        type=_arg_positive_list,
        default=None,
        metavar="HZ",
        help="control rates of the rate sweep in Hz, comma-separated (1000,500,200,100,50,20)",
    )
    p.add_argument(
        "--noise-levels",
        type=_arg_noise_list,
        default=None,
        metavar="SIGMAS",
        help="position noise levels in rad (and m), comma-separated (1e-5,3e-5,...,3e-3)",
    )
    p.add_argument(
        "--limit-factors",
        type=_arg_positive_list,
        default=None,
        metavar="FACTORS",
        help="input limits as factors of the unconstrained peaks, comma-separated (2,...,0.25)",
    )
    p.add_argument(
        "--limit-reference",
        choices=("own", "common"),
        default=None,
        help="peaks the limit factors multiply: each controller's own (default) or the larger",
    )
    p.add_argument("--quick", action="store_true", help="a tiny study (for tests)")
    return p


def _arg_sweeps(text: str) -> tuple[str, ...]:
    names = tuple(v for v in text.replace(" ", "").split(",") if v)
    bad = [v for v in names if v not in SWEEPS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"expected sweeps among {','.join(SWEEPS)}, got {text!r}")
    return tuple(s for s in SWEEPS if s in names)


def _numbers(text: str, allow_zero: bool) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc
    ok = all(math.isfinite(v) and (v > 0 or (allow_zero and v == 0)) for v in vals)
    if not vals or not ok:
        what = ">= 0" if allow_zero else "> 0"
        raise argparse.ArgumentTypeError(f"expected finite numbers {what}, got {text!r}")
    return vals


def _arg_positive_list(text: str) -> tuple[float, ...]:
    return _numbers(text, allow_zero=False)


def _arg_noise_list(text: str) -> tuple[float, ...]:
    return _numbers(text, allow_zero=True)


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    """The ``StudyConfig`` for parsed arguments (``--quick`` sets the base).

    Raises
    ------
    ppr_rs.scenario.ScenarioError
        The scenario file is missing or invalid (one line naming the file and the key).
    StudyInputError
        The options leave nothing to study.
    """
    base = QUICK if args.quick else StudyConfig()
    changes: dict[str, Any] = {}
    if args.n is not None:
        changes["n"] = args.n
        changes["hw_n"] = args.n  # unless --sweep-samples says otherwise, below
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.threads is not None:
        changes["threads"] = args.threads
    if args.levels is not None:
        changes["levels"] = args.levels
    if args.disturbance_levels is not None:
        changes["disturbance_levels"] = args.disturbance_levels
    for opt, field in (
        ("sweeps", "sweeps"),
        ("sweep_samples", "hw_n"),
        ("rates", "rates"),
        ("noise_levels", "noise_levels"),
        ("limit_factors", "limit_factors"),
        ("limit_reference", "limit_reference"),
    ):
        if getattr(args, opt, None) is not None:
            changes[field] = getattr(args, opt)
    if getattr(args, "scenario", None) is not None:
        changes["scenario"] = load_scenario(args.scenario)
    try:
        return base.replace(**changes)
    except (TypeError, ValueError) as exc:
        raise StudyInputError(str(exc)) from None


def _job(args: argparse.Namespace, command: str) -> StudyJob:
    cfg = config_from_args(args)
    n_cond = len(conditions(cfg))
    n_hw = cfg.n_hardware_cells
    scen = cfg.scenario
    where = f"scenario {scen.name!r} ({scen.source})" if scen.source else "the paper's scenario"
    parts = [f"{n_cond} conditions x 2 controllers x {cfg.n} samples"] if n_cond else []
    if n_hw:
        parts.append(f"{n_hw} hardware cells x 2 controllers x {cfg.hw_n} samples")
    announce = (
        f"robustness study on {where}: {', '.join(parts)} "
        f"({cfg.t_final:g} s, dt {cfg.dt:g} s), seed {cfg.seed}"
    )
    outputs = output_files(cfg)

    def produce(outdir: Path, log: Callable[[str], None]) -> list[str]:
        study = run_study(cfg, log=log)
        if n_cond:
            write_figures(study["cells"], cfg, outdir)
        write_hardware_figures(study["hardware_cells"], cfg, outdir)
        write_report(study["data"], outdir, command)
        lines = ["  " + note for note in study["data"]["notes"]]
        for f in study["data"]["findings"]:
            if f["aspect"] in ("divergence", "success", "rms_error", "sensitivity", "threshold"):
                lines.append("  " + f["text"])
        return lines

    return StudyJob(announce=announce, produce=produce, outputs=outputs)


def main(argv: list[str] | None = None) -> int:
    """``ppr-rs robustness``: run the study and write its outputs into ``--out``.

    Returns 0 on success, 2 for bad arguments, a bad ``--out`` or scenario file or a missing
    extra (one line on stderr), 1 on an unexpected failure and 130 when interrupted; nothing
    is written to ``--out`` unless the study completes.
    """
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = " ".join(["ppr-rs robustness", *argv_list])
    return run_cli("ppr-rs robustness", build_parser(), argv_list, lambda a: _job(a, command))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
