"""The skeleton every paired Monte-Carlo study of ppr_rs is built on.

A study compares controllers on common random numbers (the same sampled plants, initial states
and disturbances for each controller, so every sample is a pair), then writes figures and a
report into an output directory, atomically. This module holds what does not depend on the
study:

* configuration: :class:`StudyConfigBase`, a frozen keyword-only dataclass with validation in
  ``__post_init__`` and :meth:`StudyConfigBase.replace`; field checks (:func:`check_count`,
  :func:`check_seed`, :func:`check_threads`, :func:`check_positive`) and ``argparse`` types
  (:func:`arg_positive_int`, :func:`arg_seed`, :func:`arg_percentages`, :func:`arg_amplitudes`);
* paired statistics: :func:`paired_stats` (median ratio with a bootstrap interval, win fractions,
  :func:`sign_test`), :func:`paired_success` (the paired difference of success rates with a
  bootstrap interval), :func:`success_rate`, :func:`same_samples` (the common-random-numbers
  check) and :func:`error_bands` (full trajectories of a few samples for time-resolved figures);
* outputs: :func:`jsonable`, :func:`write_json`, :func:`write_text` (atomic single files),
  :func:`fmt` and :func:`pct` (report numbers), and :func:`run_cli`, the command-line skeleton:
  arguments parsed, ``--out`` checked before any work, the study run into a temporary directory
  that replaces the outputs in ``--out`` only when complete (``ppr_rs._io.output_dir``), and
  the exit status of every CLI of ppr_rs (0 done, 2 a problem the user can fix, 1 an unexpected
  failure, 130 interrupted).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from ._format import EFFORT_L2_UNIT
from ._format import fmt as format_number
from ._io import atomic_file, check_out_dir, output_dir
from ._validate import steps_for
from .control import FlatnessController, PassivityController
from .monte_carlo import MCResult
from .sim import simulate

__all__ = [
    "COLORS",
    "CONTROLLERS",
    "LABELS",
    "METRIC_LABELS",
    "StudyConfigBase",
    "StudyInputError",
    "StudyJob",
    "arg_amplitudes",
    "arg_percentages",
    "arg_positive_int",
    "arg_seed",
    "check_count",
    "check_positive",
    "check_seed",
    "check_threads",
    "error_bands",
    "fmt",
    "jsonable",
    "paired_stats",
    "paired_success",
    "pct",
    "resolve_threads",
    "run_cli",
    "same_samples",
    "sign_test",
    "success_rate",
    "write_json",
    "write_text",
]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController
_C = TypeVar("_C", bound="StudyConfigBase")

#: The two controllers of the paper, in report order (the first is the reference of ratios).
CONTROLLERS: tuple[str, ...] = ("pbc", "flatness")
LABELS: dict[str, str] = {"pbc": "PBC", "flatness": "flatness"}
COLORS: dict[str, str] = {"pbc": "tab:blue", "flatness": "tab:orange"}

#: Axis labels with units, per metric.
METRIC_LABELS: dict[str, str] = {
    "rms_error": "RMS flat-output error [m, rad]",
    "max_error": "max flat-output error [m, rad]",
    "final_error": "final flat-output error [m, rad]",
    "effort_l2": f"effort sqrt(∫|u|² dt) [{EFFORT_L2_UNIT}]",
    "effort_peak": "peak input max|F1|,|F2|,|T| [N, N·m]",
    "max_deflection": "max arm deflection |θ2 − θ| [rad]",
    "t_settle_theta2": "θ2 settling time (absolute band) [s]",
}


# ----------------------------------------------------------------------------- configuration


def check_count(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``; TypeError/ValueError naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {int(value)}")
    return int(value)


def check_seed(name: str, value: Any) -> int:
    """A root seed: an int >= 0."""
    return check_count(name, value, 0)


def check_threads(name: str, value: Any) -> int | None:
    """A thread count >= 1, or None (all cores)."""
    return None if value is None else check_count(name, value, 1)


def check_positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """A finite real number > 0 (>= 0 with ``allow_zero``)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise ValueError(f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got {v}")
    return v


@dataclasses.dataclass(frozen=True, kw_only=True)
class StudyConfigBase:
    """Settings every paired study has; subclasses add theirs and extend :meth:`validate`.

    Parameters
    ----------
    n : int
        Samples per condition; every controller integrates the same ``n`` samples.
    seed : int
        Root seed (common random numbers across controllers).
    threads : int or None
        Rayon threads (None: all cores).
    success_tol : float
        ``final_error`` at or below which a non-diverged sample counts as a success [m, rad].
    bootstrap : int
        Bootstrap resamples for the confidence interval of the median ratio.
    """

    n: int = 500
    seed: int = 0
    threads: int | None = None
    success_tol: float = 1e-2
    bootstrap: int = 1000

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError/TypeError naming the first invalid field."""
        check_count("n", self.n)
        check_seed("seed", self.seed)
        check_threads("threads", self.threads)
        check_positive("success_tol", self.success_tol)
        check_count("bootstrap", self.bootstrap)

    def replace(self: _C, **changes: Any) -> _C:
        """A copy with ``changes`` applied (and validated)."""
        return dataclasses.replace(self, **changes)


def resolve_threads(threads: int | None) -> int:
    """``threads``, or the number of cores when None."""
    return threads if threads is not None else max(1, os.cpu_count() or 1)


def _number_list(text: str, example: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers such as {example}, got {text!r}"
        ) from exc


def arg_percentages(text: str) -> tuple[float, ...]:
    """``argparse`` type: comma-separated percentages in [0, 100), returned as fractions."""
    vals = _number_list(text, "5,10,20,50")
    if not vals or not all(math.isfinite(v) and 0.0 <= v < 100.0 for v in vals):
        raise argparse.ArgumentTypeError(f"levels must be percentages in [0, 100), got {text!r}")
    return tuple(v / 100.0 for v in vals)


def arg_amplitudes(text: str) -> tuple[float, ...]:
    """``argparse`` type: comma-separated finite amplitudes >= 0 ('' for none)."""
    vals = _number_list(text, "0.05,0.2,0.5")
    if not all(math.isfinite(v) and v >= 0.0 for v in vals):
        raise argparse.ArgumentTypeError(f"amplitudes must be finite and >= 0, got {text!r}")
    return vals


def _arg_int(text: str, minimum: int) -> int:
    try:
        v = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
    if v < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {v}")
    return v


def arg_positive_int(text: str) -> int:
    """``argparse`` type: an int >= 1."""
    return _arg_int(text, 1)


def arg_seed(text: str) -> int:
    """``argparse`` type: an int >= 0."""
    return _arg_int(text, 0)


def study_parser(prog: str, description: str, scenario_help: str) -> argparse.ArgumentParser:
    """The parser a study's command starts from: an optional ``SCENARIO`` file and ``--out``."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument(
        "scenario", nargs="?", type=Path, default=None, metavar="SCENARIO", help=scenario_help
    )
    p.add_argument(
        "--out", required=True, type=Path, metavar="DIR", help="output directory (created)"
    )
    return p


def add_seed_and_threads(p: argparse.ArgumentParser) -> None:
    """A study command's ``--seed`` (root seed) and ``--threads``."""
    p.add_argument("--seed", type=arg_seed, default=None, metavar="S", help="root seed (0)")
    p.add_argument(
        "--threads", type=arg_positive_int, default=None, metavar="N", help="threads (all cores)"
    )


# ----------------------------------------------------------------------------- statistics


def paired_stats(
    a: MCResult,
    b: MCResult,
    metric: str,
    rng: np.random.Generator,
    n_boot: int = 1000,
) -> dict[str, Any]:
    """Paired comparison of ``metric`` between two runs on the same samples (lower is better).

    Parameters
    ----------
    a, b : MCResult
        Runs of two controllers with identical samples (``a`` the reference, PBC in the study).
    metric : str
        A real-valued metric name.
    rng : numpy.random.Generator
        For the bootstrap.
    n_boot : int
        Bootstrap resamples.

    Returns
    -------
    dict
        ``n_pairs`` (neither diverged), ``median_ratio`` of ``b / a`` (the exponential of the
        median log ratio: for an even count, the geometric mean of the two middle ratios) with a
        bootstrap 95 % ``ratio_ci``, ``median_diff`` (``b - a``), ``frac_b_better``,
        ``frac_a_better`` and ``frac_tie`` over those pairs, ``frac_b_better_all`` /
        ``frac_a_better_all`` over all samples counting a divergence as worse, and
        ``sign_test_p`` (two-sided, on the pairs).
    """
    va, vb = a.metrics[metric], b.metrics[metric]
    both = ~a.diverged & ~b.diverged & np.isfinite(va) & np.isfinite(vb)
    xa, xb = va[both], vb[both]
    k = int(xa.size)
    out: dict[str, Any] = {"n_pairs": k}
    b_better = xb < xa
    a_better = xa < xb
    only_a_div = a.diverged & ~b.diverged
    only_b_div = b.diverged & ~a.diverged
    n = a.n
    out["frac_b_better_all"] = float((np.sum(b_better) + np.sum(only_a_div)) / n)
    out["frac_a_better_all"] = float((np.sum(a_better) + np.sum(only_b_div)) / n)
    if k == 0:
        out.update(
            median_ratio=math.nan,
            ratio_ci=[math.nan, math.nan],
            median_diff=math.nan,
            frac_b_better=math.nan,
            frac_a_better=math.nan,
            frac_tie=math.nan,
            sign_test_p=math.nan,
            n_ratio=0,
        )
        return out
    pos = (xa > 0) & (xb > 0)
    logr = np.log(xb[pos] / xa[pos])
    out["n_ratio"] = int(logr.size)
    if logr.size:
        out["median_ratio"] = float(np.exp(np.median(logr)))
        idx = rng.integers(0, logr.size, size=(n_boot, logr.size))
        meds = np.median(logr[idx], axis=1)
        lo, hi = np.quantile(meds, [0.025, 0.975])
        out["ratio_ci"] = [float(np.exp(lo)), float(np.exp(hi))]
    else:
        out["median_ratio"] = math.nan
        out["ratio_ci"] = [math.nan, math.nan]
    out["median_diff"] = float(np.median(xb - xa))
    nb, na = int(np.sum(b_better)), int(np.sum(a_better))
    out["frac_b_better"] = nb / k
    out["frac_a_better"] = na / k
    out["frac_tie"] = (k - nb - na) / k
    out["sign_test_p"] = sign_test(nb, na)
    return out


def paired_success(
    a: MCResult, b: MCResult, tol: float, rng: np.random.Generator, n_boot: int = 1000
) -> dict[str, Any]:
    """Paired difference of the success rates of two runs on the same samples.

    Parameters
    ----------
    a, b : MCResult
        Runs of two controllers with identical samples (``a`` the reference, PBC in the study).
    tol : float
        Success tolerance on ``final_error`` (as :func:`success_rate`).
    rng : numpy.random.Generator
        For the bootstrap.
    n_boot : int
        Bootstrap resamples.

    Returns
    -------
    dict
        ``diff`` (success rate of ``b`` minus that of ``a``, a fraction in [-1, 1]), ``ci`` its
        95 % bootstrap interval over the samples (resampling the pairs), ``only_a`` and
        ``only_b`` (samples where only that run succeeded) and ``sign_test_p`` on those.
    """
    sa, sb = _successes(a, tol), _successes(b, tol)
    d = sb.astype(np.float64) - sa.astype(np.float64)
    idx = rng.integers(0, d.size, size=(n_boot, d.size))
    lo, hi = np.quantile(np.mean(d[idx], axis=1), [0.025, 0.975])
    only_a, only_b = int(np.sum(sa & ~sb)), int(np.sum(sb & ~sa))
    return {
        "diff": float(np.mean(d)),
        "ci": [float(lo), float(hi)],
        "only_a": only_a,
        "only_b": only_b,
        "sign_test_p": sign_test(only_b, only_a),
    }


def _successes(mc: MCResult, tol: float) -> npt.NDArray[np.bool_]:
    ok: npt.NDArray[np.bool_] = ~mc.diverged & (
        np.nan_to_num(mc.metrics["final_error"], nan=np.inf) <= tol
    )
    return ok


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact binomial sign test p-value (ties dropped); NaN without any pair."""
    m = wins + losses
    if m == 0:
        return math.nan
    kk = min(wins, losses)
    # P(X <= kk) for X ~ Bin(m, 1/2), doubled; in log space to stay finite for large m.
    logs = [
        math.lgamma(m + 1) - math.lgamma(i + 1) - math.lgamma(m - i + 1) - m * math.log(2.0)
        for i in range(kk + 1)
    ]
    top = max(logs)
    tail = math.exp(top) * sum(math.exp(v - top) for v in logs)
    return float(min(1.0, 2.0 * tail))


def success_rate(mc: MCResult, tol: float) -> float:
    """Fraction of samples that did not diverge and ended within ``tol`` of the goal."""
    return float(np.mean(_successes(mc, tol)))


def same_samples(a: MCResult, b: MCResult) -> bool:
    """Whether two runs integrated exactly the same plants, initial states and disturbances."""
    same = np.array_equal(a.plant, b.plant) and np.array_equal(a.x0, b.x0)
    if a.disturbance is None or b.disturbance is None:
        return same and a.disturbance is None and b.disturbance is None
    return same and np.array_equal(a.disturbance, b.disturbance)


def error_bands(
    ctrl: Controller,
    mc: MCResult,
    idx: Sequence[int],
    *,
    record_every: int,
    threads: int,
) -> tuple[FloatArray, FloatArray]:
    """The flat-output error norm over time of the samples ``idx`` of ``mc``, re-simulated.

    Parameters
    ----------
    ctrl : PassivityController or FlatnessController
        The controller ``mc`` was run with.
    mc : MCResult
        The run whose samples are re-simulated (same horizon, step and divergence bound).
    idx : sequence of int
        Sample indices.
    record_every : int
        Recording decimation of the re-simulations.
    threads : int
        Simulations run concurrently.

    Returns
    -------
    t : ndarray, shape (n_rec,)
        Time [s].
    e : ndarray, shape (len(idx), n_rec)
        ``|e(t)|`` [m, rad]; NaN after a divergence.
    """
    n_rec = steps_for(mc.t_final, mc.dt) // record_every + 1

    def one(i: int) -> FloatArray:
        res = simulate(
            ctrl,
            t_final=mc.t_final,
            dt=mc.dt,
            record_every=record_every,
            state_bound=mc.state_bound,
            **mc.sample_kwargs(i),
        )
        e = np.full(n_rec, np.nan)
        err = np.linalg.norm(res.flat_error, axis=1)
        e[: min(n_rec, err.size)] = err[:n_rec]
        return e

    with ThreadPoolExecutor(max_workers=threads) as pool:  # simulate releases the GIL
        rows = list(pool.map(one, idx))
    t = np.arange(n_rec, dtype=np.float64) * (mc.dt * record_every)
    if not rows:
        return t, np.zeros((0, n_rec))
    return t, np.vstack(rows).astype(np.float64)


# ----------------------------------------------------------------------------- outputs


def fmt(v: float) -> str:
    """A report number in the package's one format (:func:`ppr_rs._format.fmt`), ``n/a`` when
    not finite."""
    return "n/a" if not math.isfinite(v) else format_number(v)


def pct(v: float) -> str:
    """A fraction as a percentage with three significant digits, ``n/a`` when not finite."""
    return "n/a" if not math.isfinite(v) else f"{100 * v:.3g} %"


def jsonable(v: Any) -> Any:
    """``v`` with numpy scalars and arrays made plain, non-finite floats as None."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, complex):
        return [v.real, v.imag]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    return v


def write_json(data: Any, path: Path) -> None:
    """Write ``jsonable(data)`` as indented JSON, atomically."""
    with atomic_file(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(jsonable(data), fh, indent=2, allow_nan=False)
            fh.write("\n")


def write_text(text: str, path: Path) -> None:
    """Write ``text`` (UTF-8), atomically."""
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


class StudyInputError(ValueError):
    """A problem with the study's input the user can fix (exit status 2, one line)."""


@dataclasses.dataclass(frozen=True)
class StudyJob:
    """What :func:`run_cli` runs once the arguments are accepted.

    Attributes
    ----------
    announce : str
        Printed before the work starts.
    produce : callable
        ``produce(outdir, log)`` writes every output into the (temporary) ``outdir`` and returns
        the lines to print once they are installed; ``log`` prints one progress line.
    outputs : tuple of str
        The files written, for the final message.
    interrupted : callable or None
        Called once the outputs are installed: True when ``produce`` stopped early on Ctrl-C
        and wrote what it had (the outputs say so); :func:`run_cli` then returns 130. None:
        ``produce`` never does.
    """

    announce: str
    produce: Callable[[Path, Callable[[str], None]], list[str]]
    outputs: tuple[str, ...]
    interrupted: Callable[[], bool] | None = None


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def run_cli(
    prog: str,
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None,
    prepare: Callable[[argparse.Namespace], StudyJob],
    *,
    needs_matplotlib: bool = True,
) -> int:
    """The command-line skeleton of a study writing into ``--out DIR``.

    Parameters
    ----------
    prog : str
        Prefix of the error messages (``"ppr-rs robustness"``).
    parser : argparse.ArgumentParser
        Must define ``--out`` (stored as ``out``).
    argv : sequence of str or None
        The arguments (None: ``sys.argv[1:]``).
    prepare : callable
        Turns the parsed arguments into a :class:`StudyJob`; raises :class:`StudyInputError`
        (or any ValueError/TypeError) for input the user can fix. Runs after ``--out`` is
        checked and before any simulation. ``produce`` may raise :class:`StudyInputError`
        too (status 2, nothing written), for a problem found only once the work started.
    needs_matplotlib : bool
        Refuse (exit 2) when matplotlib is missing.

    Returns
    -------
    int
        0 when every output was installed, 2 for bad arguments, a bad ``--out`` or input file or
        a missing extra (one line on stderr), 1 for an unexpected failure and 130 on Ctrl-C; in
        the last two cases ``--out`` is left as it was, unless the job handled the Ctrl-C
        itself and wrote partial outputs (:attr:`StudyJob.interrupted`): then they are
        installed and the status is 130.
    """
    args_list = list(sys.argv[1:] if argv is None else argv)

    def error(message: str, status: int = 2) -> int:
        print(f"{prog}: error: {' '.join(message.split())}", file=sys.stderr)
        return status

    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:  # argparse: --help (0) or bad arguments (2)
        return int(exc.code) if isinstance(exc.code, int) else 2
    problem = check_out_dir(args.out, "--out")
    if problem:
        return error(problem)
    try:
        job = prepare(args)
    except (ValueError, TypeError) as exc:
        return error(str(exc))
    if needs_matplotlib and not _have_matplotlib():
        return error("the figures need matplotlib: pip install 'ppr_rs[plot]'")
    print(job.announce, flush=True)
    try:
        with output_dir(args.out) as tmp:
            lines = job.produce(tmp, lambda s: print(s, flush=True))
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; nothing written", file=sys.stderr)
        return 130
    except StudyInputError as exc:  # found only once the work started (a stored study, ...)
        return error(str(exc))
    except OSError as exc:
        where = exc.filename or args.out
        return error(f"cannot write the outputs into {where}: {exc.strerror or exc}")
    except Exception as exc:
        return error(f"{type(exc).__name__}: {exc}", 1)
    for line in lines:
        print(line)
    print(f"wrote {', '.join(job.outputs)} to {args.out}", flush=True)
    if job.interrupted is not None and job.interrupted():
        print(f"{prog}: interrupted; the outputs hold the work done until then", file=sys.stderr)
        return 130
    return 0
