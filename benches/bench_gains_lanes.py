"""What per-sample gains cost the batch: carrying them, against lanes that differ.

``python benches/bench_gains_lanes.py <pbc|flatness> [--n 256] [--reps 7] [--t-final 40]``

``monte_carlo`` (one thread, metrics only, every sample from the paper's initial state) is timed
four ways, interleaved round by round, CPU time per trajectory-step, medians over the rounds:

* one gain set (the controller's own);
* the controller's own gains given per sample (the per-sample path, the same values: the cost
  of carrying gains per lane; its metrics are checked bit for bit against the first);
* distinct gains per sample (``benches/suite_modes.py``'s ``gains_for``: the suite's row);
* every eighth of those rows, each given to eight consecutive samples: gains as distinct across
  the batch, but the samples of one vector of eight lanes alike.

The last two differ only in whether the lanes of one vector hold different trajectories.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import ppr_rs
import suite_modes

LANES = 8
#: RK4 step [s] (``monte_carlo``'s default), passed and used for the step count.
DT = 1e-3


def cases(kind: str, n: int, t_final: float) -> dict[str, Callable[[], Any]]:
    """The four calls of ``monte_carlo`` on ``n`` samples of ``kind``'s suite controller."""
    ctrl = suite_modes.paper_controller(kind, ppr_rs)
    distinct = suite_modes.gains_for(kind, n)
    name, rows = next(iter(distinct.items()))
    grouped = {name: np.repeat(rows[::LANES], LANES, axis=0)[:n]}
    # The controller's own gains, one row per sample (``kv`` (n, 3); ``beta`` (n, 3, 4)).
    own_name = "kv" if kind == "pbc" else "beta"
    own = {own_name: np.repeat(getattr(ctrl, own_name)[None], n, axis=0)}
    x0 = np.tile(np.asarray(ppr_rs.PAPER_X0, dtype=np.float64), (n, 1))
    kw: dict[str, Any] = {
        "n": n,
        "x0": x0,
        "seed": 0,
        "t_final": t_final,
        "dt": DT,
        "threads": 1,
        "progress": False,
    }

    def call(**gains: Any) -> Callable[[], Any]:
        return lambda: ppr_rs.monte_carlo(ctrl, **gains, **kw)

    return {
        "one gain set": call(),
        "own gains given per sample": call(gains=own),
        "distinct gains per sample": call(gains=distinct),
        f"distinct gains, alike in each vector of {LANES} lanes": call(gains=grouped),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("law", choices=("pbc", "flatness"))
    ap.add_argument("--n", type=int, default=256, help="samples per call (default 256)")
    ap.add_argument("--reps", type=int, default=7, help="interleaved rounds (default 7)")
    ap.add_argument("--t-final", type=float, default=40.0, help="horizon [s] (default 40)")
    args = ap.parse_args(argv)
    if args.n < 1 or args.reps < 1 or not args.t_final > 0:
        ap.error("--n and --reps must be >= 1 and --t-final > 0")
    calls = cases(args.law, args.n, args.t_final)
    first = {name: f() for name, f in calls.items()}  # warm-up, and the bitwise check
    a, b = (first[k].metrics for k in ("one gain set", "own gains given per sample"))
    same = a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    steps = args.n * round(args.t_final / DT)
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(args.reps):
        for name, f in calls.items():
            c0 = time.process_time()
            f()
            times[name].append((time.process_time() - c0) / steps * 1e9)
    med = {name: statistics.median(v) for name, v in times.items()}
    base = med["one gain set"]
    print(f"{args.law}, n = {args.n}, {args.t_final:g} s, medians of {args.reps}:")
    for name, v in med.items():
        print(f"  {name}: {v:.2f} ns per trajectory-step, {v / base:.3f}x one gain set")
    print(f"  own gains given per sample bitwise one gain set's metrics: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
