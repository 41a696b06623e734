"""The batch's sampled-data mode piece by piece: ``monte_carlo`` per trajectory and RK4 step,
continuous against sampled-data with no hardware model, with limits, lag, delay and quantised
positions, with sensor noise alone, and with all of it, at 1 kHz and 100 Hz.

The paper scenario's plan (``benches/suite.py``), ``n`` samples from perturbed initial states,
1 thread, metrics only, process CPU time; repetitions interleaved, medians reported.

With ``--kernels``: the core's four- and eight-lane kernels (and ``"lanes"``, the one it
picks) alternated in one process on the continuous loop and at 100 Hz and 1 kHz with the full
hardware model, each run checked bitwise against ``monte_carlo``'s own.

Run:  python benches/bench_sampled_batch.py [--n 128] [--t-final 20] [--reps 3] [--kernels]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

import ppr_rs
from mc_per_core import sample_x0
from ppr_rs._mc_running import run_chunk
from ppr_rs._sampled import sampled_config
from ppr_rs._validate import STATE_BOUND
from ppr_rs.metrics import METRIC_NAMES
from suite import make_controller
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


def kernels(n: int, t_final: float, reps: int) -> None:
    """The lanes kernels side by side in one process (``--kernels``)."""
    dt = 1e-3
    steps = round(t_final / dt)
    modes: dict[str, dict[str, Any]] = {
        "continuous": {},
        "100 Hz, all (hw)": {"control_rate": 100.0, **HW},
        "1000 Hz, all (hw)": {"control_rate": 1000.0, **HW},
    }
    names = ("lanes4", "lanes8", "lanes")
    print(f"n = {n}, {t_final:g} s at dt = {dt:g} s, 1 thread; medians of {reps}")
    print()
    print("| controller | mode | " + " | ".join(names) + " | lanes4 / lanes8 |")
    print("|---|---|" + "---:|" * (len(names) + 1))
    for kind in ("pbc", "flatness"):
        ctrl = make_controller(kind)
        for mode, kw in modes.items():
            res = ppr_rs.monte_carlo(
                ctrl, n=n, x0=sample_x0(n, 0), t_final=t_final, dt=dt, threads=1, **kw
            )
            sc = None
            if res.control_rate is not None:
                sensor, actuator = kw["sensor"], kw["actuator"]
                sc = sampled_config(
                    dt, res.control_rate, res.control_delay, sensor, actuator, res.noise_seed
                )
            want = np.column_stack([np.asarray(res.metrics[m], dtype=float) for m in METRIC_NAMES])
            cpu: dict[str, list[float]] = {k: [] for k in names}
            for _ in range(reps):
                for k in names:
                    c0 = time.process_time()
                    got = run_chunk(
                        ctrl,
                        res.plant,
                        res.x0,
                        res.disturbance,
                        dt,
                        steps,
                        STATE_BOUND,
                        hardware=res.hardware,
                        sampled=sc,
                        kernel=k,
                    )
                    cpu[k].append(time.process_time() - c0)
                    if not np.array_equal(got, want, equal_nan=True):
                        raise AssertionError(f"{kind} {mode} {k}: not monte_carlo's metrics")
            ns = {k: statistics.median(v) / (n * steps) * 1e9 for k, v in cpu.items()}
            row = " | ".join(f"{ns[k]:.1f}" for k in names)
            print(f"| {kind} | {mode} | {row} | {ns['lanes4'] / ns['lanes8']:.2f}x |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=128, help="samples per call")
    ap.add_argument("--t-final", type=float, default=20.0, help="horizon [s]")
    ap.add_argument("--reps", type=int, default=3, help="interleaved repetitions")
    ap.add_argument("--kernels", action="store_true", help="the lanes kernels side by side")
    args = ap.parse_args()
    if args.kernels:
        kernels(args.n, args.t_final, args.reps)
        return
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
