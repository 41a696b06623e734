"""``ppr-rs tune SCENARIO --controller LABEL``: tune one controller of a scenario file and print
its best gains as a TOML snippet for the file's ``[controllers]`` table."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._format import fmt
from .compare_gains import controller_table
from .monte_carlo import relative_ranges
from .scenario import FlatnessSpec, PassivitySpec, Scenario, ScenarioError, load_scenario
from .study import arg_positive_int, arg_seed

__all__ = ["build_parser", "main"]

PROG = "ppr-rs tune"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``ppr-rs tune``."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Tune the gains of one controller of a scenario file with Optuna on the "
        "batch engine (ppr_rs.tune) and print the best gains as a TOML snippet for the file's "
        "[controllers] table. The file's own gains are the first trial.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (TOML)")
    p.add_argument(
        "--controller",
        metavar="LABEL",
        required=True,
        help="the controller to tune: its label in the file, or 'pbc' / 'flatness' (the first "
        "of that kind)",
    )
    p.add_argument(
        "--objective",
        metavar="OBJ",
        action="append",
        help="metric to minimise, optionally prefixed mean:/p95:/max: (repeatable; default "
        "rms_error, or p95:rms_error with --samples)",
    )
    p.add_argument(
        "--constraint",
        metavar="KEY=BOUND",
        action="append",
        default=[],
        help="upper bound on a metric statistic, e.g. max:effort_peak=5 (repeatable)",
    )
    p.add_argument(
        "--trials", type=arg_positive_int, default=100, help="trials (default: %(default)s)"
    )
    p.add_argument(
        "--samples",
        type=lambda s: 0 if s.strip() == "0" else arg_positive_int(s),
        default=0,
        help="0: the scenario's plant alone (default); N: N plants drawn once within "
        "--uncertainty of it, the same for every trial",
    )
    p.add_argument(
        "--uncertainty",
        type=float,
        default=20.0,
        metavar="PCT",
        help="with --samples: uniform ±PCT %% on M, m, l, I, K (default: %(default)g)",
    )
    p.add_argument("--seed", type=arg_seed, default=0, help="seed (default: %(default)s)")
    p.add_argument("--storage", metavar="URL", help="Optuna storage, e.g. sqlite:///tune.db")
    p.add_argument("--study-name", metavar="NAME", help="study name in --storage")
    p.add_argument(
        "--space",
        metavar="NAME=LOW,HIGH",
        action="append",
        default=[],
        help="search-range override, e.g. kv=1,100 or p_xB=0.5,5 (repeatable); "
        "--space poles=pair for a flatness controller's pole pairs",
    )
    return p


def _pick(scen: Scenario, which: str) -> PassivitySpec | FlatnessSpec:
    for spec in scen.controllers:
        if spec.label == which:
            return spec
    for spec in scen.controllers:
        if spec.kind == which:
            return spec
    labels = ", ".join(s.label for s in scen.controllers)
    raise ValueError(f"--controller: the scenario has no controller {which!r} (it has {labels})")


def _key_value(option: str, text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise ValueError(f"{option}: expected NAME=VALUE, got {text!r}")
    return key.strip(), value.strip()


def _constraints(items: Sequence[str]) -> dict[str, float] | None:
    out: dict[str, float] = {}
    for text in items:
        key, value = _key_value("--constraint", text)
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"--constraint {text}: the bound must be a number") from None
    return out or None


def _space(items: Sequence[str]) -> dict[str, Any] | None:
    out: dict[str, Any] = {}
    for text in items:
        key, value = _key_value("--space", text)
        if key == "poles":
            out[key] = value
            continue
        parts = value.split(",")
        try:
            out[key] = tuple(float(v) for v in parts)
        except ValueError:
            raise ValueError(f"--space {text}: expected NAME=LOW,HIGH with numbers") from None
        if len(parts) != 2:
            raise ValueError(f"--space {text}: expected NAME=LOW,HIGH")
    return out or None


def _run(args: argparse.Namespace) -> int:
    from . import tune as tuning

    scen = load_scenario(args.scenario)
    spec = _pick(scen, args.controller)
    ctrl = scen.build_controllers()[spec.label]
    objectives = tuple(args.objective or (("p95:rms_error",) if args.samples else ("rms_error",)))
    if not (math.isfinite(args.uncertainty) and 0.0 <= args.uncertainty < 100.0):
        raise ValueError(f"--uncertainty must be in [0, 100), got {args.uncertainty:g}")
    plant: Any = scen.plant_params
    if args.samples:
        plant = relative_ranges(scen.plant_params, args.uncertainty / 100.0)
    t0 = time.perf_counter()
    res = tuning.tune(
        ctrl,
        objectives=objectives,
        n_trials=args.trials,
        samples=args.samples,
        plant=plant,
        x0=scen.initial_state(),
        constraints=_constraints(args.constraint),
        seed=args.seed,
        storage=args.storage,
        study_name=args.study_name,
        space=_space(args.space),
        **scen.batch_kwargs(),
    )
    wall = time.perf_counter() - t0
    on = (
        "the scenario's plant"
        if not args.samples
        else (f"{args.samples} plants within ±{args.uncertainty:g} %")
    )
    vals = ", ".join(f"{k} {fmt(v)}" for k, v in res.values.items())
    base = ", ".join(f"{k} {fmt(v)}" for k, v in res.base["values"].items())
    state = " (interrupted)" if res.interrupted else ""
    print(
        f"# ppr-rs tune {args.scenario} --controller {spec.label}: {res.n_trials} trials on {on}"
        f"{state}, {wall:.1f} s"
    )
    print(f"# best (trial {res.pareto[0]['trial'] if res.pareto else '?'}): {vals}")
    print(f"# the file's gains (trial 0): {base}")
    if len(res.objectives) > 1:
        print(f"# {len(res.pareto)} Pareto points; this one has the least {res.objectives[0]}")
    print(controller_table(res.controller, spec.label))
    return 130 if res.interrupted else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``ppr-rs tune``: 0 on success, 2 for an error the user can fix (one line on stderr), 1
    for an unexpected failure, 130 when interrupted (the best of the trials done is printed)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2

    def error(message: str, status: int = 2) -> int:
        print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)
        return status

    try:
        with np.errstate(all="ignore"):
            return _run(args)
    except ImportError as exc:
        return error(str(exc))
    except (ScenarioError, ValueError, TypeError) as exc:
        return error(str(exc))
    except KeyboardInterrupt:
        return error("interrupted before a trial finished", 130)
    except Exception as exc:
        return error(f"{type(exc).__name__}: {exc}", 1)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
