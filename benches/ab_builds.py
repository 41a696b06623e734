"""Two builds of the extension side by side in one process: ns per RK4 step and their ratio.

Each build is a directory holding a ``ppr_rs`` package with its compiled ``_core`` (a copy of
``python/ppr_rs`` with the ``.so`` of one build in it). Both are imported into one process under
other names and their ``simulate`` calls alternate, round by round (the order of the two calls
swapped every round), so that the machine's drifts of speed fall on both alike: the ratio of
each round's two times is the measurement, its median and quartiles the report. The results of
the two builds are compared bit for bit first.

    cargo build --release --features python --lib
    cp -r python/ppr_rs /tmp/b/ && cp target/release/lib_core.so /tmp/b/ppr_rs/_core.abi3.so
    python benches/ab_builds.py /tmp/a /tmp/b --law pbc --rounds 30 [--rate 100]

``--law python`` runs a ``PythonController`` on the paper plan (a constant law). ``--batch N``
times ``monte_carlo`` on N samples instead (one thread, metrics only, compared bit for bit).
``--rate`` runs the sampled-data loop at that control rate with the suite's full
hardware model;
``--no-noise`` leaves the sensor's noise out of it (its quantisation kept).
``--unrecorded`` keeps one point (``record_every`` = the step count). CPU time per call. With
``--modes`` one build runs both loops instead: A the continuous loop, B the sampled-data loop at
``--rate`` (``python benches/ab_builds.py /tmp/a --modes --rate 100``).
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import statistics
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

import suite_modes

FIELDS = ("t", "q", "qdot", "u", "q_ref")


def load(build: Path, name: str, into: Path) -> ModuleType:
    """The ``ppr_rs`` package of ``build`` imported as ``name`` (copied into ``into``)."""
    src = build / "ppr_rs"
    if not (src / "__init__.py").is_file():
        raise ValueError(f"build: {build} holds no ppr_rs package")
    shutil.copytree(src, into / name)
    return importlib.import_module(name)


def controller(kind: str, m: Any) -> Any:
    """The controller of ``kind`` from the package ``m``: the suite's paper-scenario PBC or
    flatness law, or (``"python"``) a ``PythonController`` on the same plan whose law returns a
    constant array (as ``bench_sampled.py``'s), so that its run is the core's work per step and
    per call."""
    if kind != "python":
        return suite_modes.paper_controller(kind, m)
    u = np.zeros(3)

    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return u

    traj = m.plan.rest_to_rest(profile="symmetric")
    return m.PythonController(m.RobotParams(), law, traj=traj)


def options(m: Any, args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of ``simulate`` for ``args``, built from the package ``m``."""
    kw: dict[str, Any] = {"t_final": args.t_final, "dt": args.dt}
    if args.unrecorded:
        kw["record_every"] = round(args.t_final / args.dt)
    if args.rate is not None:
        # The suite's "hw" case.
        kw |= {"control_rate": args.rate, "seed": 3, **suite_modes.hardware(m)}
        if args.no_noise:
            kw["sensor"] = m.Sensor(resolution_q=kw["sensor"].resolution_q)
    return kw


def run(m: Any, ctrl: Any, kw: dict[str, Any]) -> Any:
    """One ``simulate`` call of the package ``m`` from the paper's initial state."""
    return m.simulate(ctrl, m.PAPER_X0, **kw)


def run_batch(m: Any, ctrl: Any, kw: dict[str, Any], n: int) -> Any:
    """One ``monte_carlo`` call of the package ``m``: ``n`` samples of the nominal plant from
    the paper's initial state, one thread, metrics only."""
    kw = {"seed": 0, **{k: v for k, v in kw.items() if k != "record_every"}}
    x0 = np.tile(np.asarray(m.PAPER_X0, dtype=np.float64), (n, 1))
    return m.monte_carlo(ctrl, n=n, x0=x0, threads=1, progress=False, **kw)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; print one line; 0 when both builds gave the same bits, else 1."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="directory of build A (holds ppr_rs/)")
    ap.add_argument("b", type=Path, nargs="?", help="directory of build B (holds ppr_rs/)")
    ap.add_argument("--law", choices=("pbc", "flatness", "python"), default="pbc")
    ap.add_argument("--rounds", type=int, default=30, help="rounds of two calls (default 30)")
    ap.add_argument("--rate", type=float, default=None, help="control rate [Hz] (sampled-data)")
    ap.add_argument("--unrecorded", action="store_true", help="keep one recorded point")
    ap.add_argument(
        "--no-noise", action="store_true", help="with --rate: the hardware model without its noise"
    )
    ap.add_argument("--t-final", type=float, default=40.0, help="horizon [s] (default 40)")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 0.001)")
    ap.add_argument(
        "--modes", action="store_true", help="build a alone: continuous (A) vs --rate (B)"
    )
    ap.add_argument(
        "--batch", type=int, default=None, metavar="N", help="monte_carlo of N samples instead"
    )
    args = ap.parse_args(argv)
    if args.rounds < 2:
        ap.error("--rounds must be >= 2")
    if args.modes and (args.rate is None or args.b is not None):
        ap.error("--modes takes one build and a --rate")
    if not args.modes and args.b is None:
        ap.error("two builds to compare (or one with --modes)")
    if args.no_noise and args.rate is None:
        ap.error("--no-noise needs a --rate")
    if args.batch is not None and args.batch < 1:
        ap.error("--batch must be >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, tmp)
        try:
            mods = [load(args.a, "ppr_ab_a", Path(tmp))]
            if not args.modes:
                mods.append(load(args.b, "ppr_ab_b", Path(tmp)))
        except ValueError as e:
            ap.error(str(e))
        finally:
            sys.path.remove(tmp)
        one = run if args.batch is None else partial(run_batch, n=args.batch)
        if args.modes:
            m = mods[0]
            ctrl = controller(args.law, m)
            continuous = options(m, argparse.Namespace(**{**vars(args), "rate": None}))
            calls = [partial(one, m, ctrl, continuous), partial(one, m, ctrl, options(m, args))]
        else:
            calls = [partial(one, m, controller(args.law, m), options(m, args)) for m in mods]
        first = [f() for f in calls]
        if args.modes:
            same = True
        elif args.batch is None:
            same = all(np.array_equal(getattr(first[0], f), getattr(first[1], f)) for f in FIELDS)
        else:
            ma, mb = first[0].metrics, first[1].metrics
            same = ma.keys() == mb.keys() and all(
                np.array_equal(ma[k], mb[k], equal_nan=ma[k].dtype.kind == "f") for k in ma
            )
        steps = round(args.t_final / args.dt) * (args.batch or 1)
        times: list[list[float]] = [[], []]
        for r in range(args.rounds):
            for i in (0, 1) if r % 2 == 0 else (1, 0):
                c0 = time.process_time()
                res = calls[i]()
                times[i].append((time.process_time() - c0) / steps * 1e9)
                del res
    ratios = [x / y for x, y in zip(times[0], times[1], strict=True)]
    q1, _, q3 = statistics.quantiles(ratios, n=4)
    mode = "continuous" if args.rate is None else f"{args.rate:g} Hz hw"
    if args.no_noise:  # given only with a --rate
        mode += " without noise"
    if args.modes:
        mode = f"A continuous, B {mode}"
    if args.batch is not None:
        mode = f"monte_carlo n = {args.batch}, {mode}, per trajectory-step"
    print(
        f"{args.law}, {mode}{', unrecorded' if args.unrecorded else ''}: "
        f"A {statistics.median(times[0]):.1f} ns/step, B {statistics.median(times[1]):.1f}; "
        f"A/B per round: median {statistics.median(ratios):.3f} (quartiles {q1:.3f}..{q3:.3f}), "
        f"{args.rounds} rounds" + ("" if args.modes else f"; bitwise the same: {same}")
    )
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
