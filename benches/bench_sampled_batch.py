"""The batch's sampled-data mode piece by piece: ``monte_carlo`` per trajectory and RK4 step,
continuous against sampled-data with no hardware model, with limits, lag, delay and quantised
positions, with sensor noise alone, and with all of it, at 1 kHz and 100 Hz.

The paper scenario's plan (``benches/suite.py``), ``n`` samples from perturbed initial states,
1 thread, metrics only, process CPU time; repetitions interleaved, medians reported.

Run:  python benches/bench_sampled_batch.py [--n 128] [--t-final 20] [--reps 3]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import ppr_rs
from suite import make_controller, sample_x0
from suite_modes import ACTUATOR, HW

QUIET = ppr_rs.Sensor(resolution_q=(1e-4, 1e-4, 1e-3, 1e-3))
NOISE = ppr_rs.Sensor(noise_q=(1e-3, 1e-3, 2e-3, 2e-3), noise_qdot=(1e-2, 1e-2, 2e-2, 2e-2))


def cases() -> dict[str, dict[str, Any]]:
    """The modes compared, as ``monte_carlo`` keywords."""
    out: dict[str, dict[str, Any]] = {"continuous": {}}
    for rate in (1000.0, 100.0):
        hz = f"{rate:g} Hz"
        out[f"{hz}, no hardware model"] = {"control_rate": rate}
        out[f"{hz}, limits, lag, delay, quantisation"] = {
            "control_rate": rate,
            "sensor": QUIET,
            "actuator": ACTUATOR,
            "control_delay": 1,
        }
        out[f"{hz}, sensor noise only"] = {"control_rate": rate, "sensor": NOISE}
        out[f"{hz}, all (hw)"] = {"control_rate": rate, **HW}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=128, help="samples per call")
    ap.add_argument("--t-final", type=float, default=20.0, help="horizon [s]")
    ap.add_argument("--reps", type=int, default=3, help="interleaved repetitions")
    args = ap.parse_args()
    dt = 1e-3
    steps = round(args.t_final / dt)
    modes = cases()
    print(f"n = {args.n}, {args.t_final:g} s at dt = {dt:g} s, 1 thread; medians of {args.reps}")
    print()
    print("| controller | mode | ns / RK4 step / trajectory | vs continuous |")
    print("|---|---|---:|---:|")
    for kind in ("pbc", "flatness"):
        ctrl = make_controller(kind)
        mc = {
            "n": args.n,
            "x0": sample_x0(args.n, 0),
            "t_final": args.t_final,
            "dt": dt,
            "threads": 1,
            "progress": False,
        }
        cpu: dict[str, list[float]] = {name: [] for name in modes}
        for _ in range(args.reps):
            for name, kw in modes.items():
                c0 = time.process_time()
                ppr_rs.monte_carlo(ctrl, **mc, **kw)
                cpu[name].append(time.process_time() - c0)
        ns = {k: statistics.median(v) / (args.n * steps) * 1e9 for k, v in cpu.items()}
        for name in modes:
            ratio = ns[name] / ns["continuous"]
            print(f"| {kind} | {name} | {ns[name]:.0f} | {ratio:.2f}x |")


if __name__ == "__main__":
    main()
