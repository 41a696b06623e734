"""Sampled-data control per RK4 step, side by side with the continuous loop, and the cost of a
law written in Python per call.

Paper Section 5 scenario (40 s at dt = 1 ms). For each controller: the continuous loop and the
sampled loop at 1000, 100 and 20 Hz (the law once per period, the plant still RK4 at dt), every
step recorded and metrics only (``record_every`` = 1000); then a ``PythonController`` whose law
returns a constant array, continuous (4 calls per step) and at 1000 and 100 Hz, and the bare
Python call it makes. Repetitions are interleaved and medians reported (the machine is shared).

Run:  python benches/bench_sampled.py [--reps 7]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import ppr_rs

N_STEPS = 40_000


def _time(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--reps", type=int, default=7)
    args = ap.parse_args()
    params = ppr_rs.RobotParams()
    traj = ppr_rs.plan.rest_to_rest()
    zero = np.zeros(3)

    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return zero

    cases: list[tuple[str, Callable[[], Any]]] = []
    for name, ctrl in (
        ("PBC", ppr_rs.PassivityController(params, traj)),
        ("flatness", ppr_rs.FlatnessController(params, traj)),
    ):
        for rec in (1, 1000):
            for rate in (None, 1000.0, 100.0, 20.0):
                label = f"{name:8s} {'continuous' if rate is None else f'{rate:g} Hz':>10s} "
                label += "recorded" if rec == 1 else "metrics "
                cases.append(
                    (
                        label,
                        lambda c=ctrl, r=rate, e=rec: ppr_rs.simulate(
                            c, t_final=40.0, control_rate=r, record_every=e
                        ),
                    )
                )
    py = ppr_rs.PythonController(params, law)
    for rate in (None, 1000.0, 100.0):
        label = f"{'Python':8s} {'continuous' if rate is None else f'{rate:g} Hz':>10s} recorded"
        cases.append((label, lambda r=rate: ppr_rs.simulate(py, t_final=40.0, control_rate=r)))
    q = np.zeros(4)
    cases.append(
        (
            "bare law call, x40000 (per step)",
            lambda: [law(0.0, q.copy(), q.copy()) for _ in range(N_STEPS)],
        )
    )
    times: dict[str, list[float]] = {label: [] for label, _ in cases}
    for _ in range(args.reps):
        for label, fn in cases:
            times[label].append(_time(fn))
    print(f"{platform.processor() or platform.machine()}, {args.reps} interleaved repetitions")
    print(f"{'case':42s} {'ns/step (median)':>18s}")
    for label, ts in times.items():
        print(f"{label:42s} {statistics.median(ts) / N_STEPS * 1e9:18.0f}")


if __name__ == "__main__":
    main()
