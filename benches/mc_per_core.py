"""``monte_carlo`` per core of whichever ``ppr_rs`` this process imports, with only the API that
commit 032195e already had, so that an old build and a new one are measured alike (one build per
process, alternated by the caller: ``PYTHONPATH=<build dir>`` holding its ``ppr_rs``).

The paper plan (``plan.rest_to_rest()``'s default), the suite's gains (PBC lam = (1, 1, 1, 1),
kv = (10, 10, 2); flatness poles -2 x4), ``n`` samples from the suite's perturbed initial states
(``PAPER_X0`` first, then uniform perturbations, seed 0), 40 s at dt = 1 ms, 1 thread, metrics
only. Prints the CPU ns per trajectory and RK4 step of each timed run (after one untimed) and
their median.

Run:  PYTHONPATH=<build> python benches/mc_per_core.py <pbc|flatness> [--n 256] [--runs 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import numpy.typing as npt

import ppr_rs

#: Initial-state perturbation half-widths of the batch samples here and in the suite
#: (``benches/suite.py`` imports them; q [m, rad], qdot [m/s, rad/s]).
X0_SPREAD = (0.05, 0.05, 0.05, 0.05, 0.02, 0.02, 0.02, 0.02)
#: Horizon [s] and RK4 step [s] (``monte_carlo``'s default step).
T_FINAL = 40.0
DT = 1e-3
STEPS = round(T_FINAL / DT)


def sample_x0(n: int, seed: int) -> npt.NDArray[np.float64]:
    """``n`` initial states: ``PAPER_X0`` first, then uniform perturbations of it (the suite's
    batch samples)."""
    rng = np.random.default_rng(seed)
    base = np.asarray(ppr_rs.PAPER_X0, dtype=np.float64)
    x0 = base + rng.uniform(-1.0, 1.0, size=(n, 8)) * np.asarray(X0_SPREAD)
    x0[0] = base
    return np.ascontiguousarray(x0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("law", choices=("pbc", "flatness"))
    ap.add_argument("--n", type=int, default=256, help="samples per call (default 256)")
    ap.add_argument("--runs", type=int, default=3, help="timed runs (default 3)")
    args = ap.parse_args(argv)
    if args.n < 1 or args.runs < 1:
        ap.error("--n and --runs must be >= 1")
    params = ppr_rs.RobotParams()
    traj = ppr_rs.plan.rest_to_rest()
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController
    if args.law == "pbc":
        ctrl = ppr_rs.PassivityController(params, traj, lam=(1, 1, 1, 1), kv=(10, 10, 2))
    else:
        ctrl = ppr_rs.FlatnessController(params, traj, poles=(-2, -2, -2, -2))
    x0 = sample_x0(args.n, 0)
    times: list[float] = []
    for r in range(args.runs + 1):
        c0 = time.process_time()
        ppr_rs.monte_carlo(
            ctrl, n=args.n, x0=x0, threads=1, progress=False, seed=0, t_final=T_FINAL, dt=DT
        )
        if r:
            times.append((time.process_time() - c0) / (args.n * STEPS) * 1e9)
    runs = " ".join(f"{t:.1f}" for t in times)
    print(f"{args.law}: {runs} ns per trajectory-step, median {statistics.median(times):.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
