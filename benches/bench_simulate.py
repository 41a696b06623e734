"""Side-by-side: the Rust core's ``simulate`` against the pure-Python ``reference.simulate``.

Paper Section 5 scenario, dt = 1 ms. The Rust core runs the full 40 s horizon; the reference a
short one (it is ~1000x slower), and both are reported per RK4 step. Repetitions are interleaved
and medians reported, since the machine is shared and noisy.

Run:  python benches/bench_simulate.py [--reps 7] [--ref-horizon 0.5]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable

import ppr_rs
from ppr_rs import plan


def _time(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--ref-horizon", type=float, default=0.5)
    args = ap.parse_args()
    params = ppr_rs.RobotParams()
    traj = plan.rest_to_rest()
    dt = 1e-3
    rows = []
    for name, ctrl in (
        ("PBC", ppr_rs.PassivityController(params, traj)),
        ("flatness", ppr_rs.FlatnessController(params, traj)),
    ):
        rust_t: list[float] = []
        ref_t: list[float] = []
        ppr_rs.simulate(ctrl, t_final=40.0, dt=dt)  # warm-up (builds the core controller)
        for _ in range(args.reps):
            rust_t.append(_time(lambda c=ctrl: ppr_rs.simulate(c, t_final=40.0, dt=dt)))
            ref_t.append(
                _time(lambda c=ctrl: ppr_rs.reference.simulate(c, t_final=args.ref_horizon, dt=dt))
            )
        n_rust = round(40.0 / dt)
        n_ref = round(args.ref_horizon / dt)
        ns_rust = statistics.median(rust_t) / n_rust * 1e9
        ns_ref = statistics.median(ref_t) / n_ref * 1e9
        rows.append((name, ns_rust, ns_ref, ns_ref / ns_rust, 1.0 / statistics.median(rust_t)))
    print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}"
    )
    print(
        f"medians of {args.reps} interleaved repetitions; "
        f"Rust 40 s horizon, reference {args.ref_horizon} s\n"
    )
    print(
        "| controller | Rust ns/step | reference ns/step | reference / Rust "
        "| Rust trajectories/s (40 s) |"
    )
    print("|---|---:|---:|---:|---:|")
    for name, a, b, r, tps in rows:
        print(f"| {name} | {a:,.0f} | {b:,.0f} | {r:,.0f}x | {tps:,.1f} |")


if __name__ == "__main__":
    main()
