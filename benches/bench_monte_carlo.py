"""Benchmark of ``ppr_rs.monte_carlo`` (not a test): throughput, speed-up over a Python loop and
memory.

Measures, side by side in one process with interleaved repetitions (medians reported):

1. trajectories per second on the paper scenario (40 s, dt = 1 ms, metrics only, ±10 % uniform
   parametric uncertainty) for both controllers with 1 and 2 threads, and ns per RK4 step; on
   one thread also with distinct per-sample gains and sampled-data control at 1 kHz with
   sensor noise;
2. ``monte_carlo`` with 2 threads against a Python loop over ``ppr_rs.simulate`` +
   ``ppr_rs.metrics.compute`` for the same samples;
3. peak memory of ``monte_carlo`` for many short runs (default n = 100,000, t_final = 0.05 s),
   measured in a fresh subprocess: the tracemalloc peak of Python-side allocations and the
   growth of the resident-set high-water mark (``resource.getrusage``), against the size of the
   result arrays.

Run from the repository root::

    python benches/bench_monte_carlo.py                 # the full run (a few minutes)
    python benches/bench_monte_carlo.py --quick         # a smoke run (seconds)

It prints a Markdown table and the command that produced it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from typing import Any

import numpy as np

import ppr_rs
from ppr_rs.monte_carlo import relative_ranges

PAPER_T = 40.0
DT = 1e-3


def controllers() -> dict[str, Any]:
    traj = ppr_rs.plan.rest_to_rest()
    p = ppr_rs.RobotParams()
    return {
        "pbc": ppr_rs.PassivityController(p, traj),
        "flatness": ppr_rs.FlatnessController(p, traj),
    }


def timed(fn: Any) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def variant_kwargs(name: str, variant: str, n: int) -> dict[str, Any]:
    """Extra ``monte_carlo`` arguments of a throughput variant: ``""`` (none), ``"gains"``
    (distinct per-sample gains) or ``"sampled"`` (1 kHz sampled-data control, sensor noise)."""
    if variant == "sampled":
        return {
            "control_rate": 1000.0,
            "sensor": ppr_rs.Sensor(noise_q=1e-4, noise_qdot=1e-3),
        }
    if variant != "gains":
        return {}
    i = np.arange(n, dtype=np.float64) / max(n - 1, 1)
    if name == "pbc":
        lam = 1.0 + 0.5 * np.outer(i, np.ones(4))
        return {"gains": {"lam": lam, "kv": 8.0 + 4.0 * np.outer(i, np.ones(3))}}
    poles = -(2.0 + np.outer(i, [0.0, 0.5, 1.0, 1.5]))
    return {"gains": {"poles": poles}}


def bench_throughput(n: int, reps: int, t_final: float) -> list[dict[str, Any]]:
    ctrls = controllers()
    plant = relative_ranges(ppr_rs.RobotParams(), 0.1)
    configs = [(name, threads, "") for name in ctrls for threads in (1, 2)]
    configs += [(name, 1, v) for name in ctrls for v in ("gains", "sampled")]
    extra = {c: variant_kwargs(c[0], c[2], n) for c in configs}
    times: dict[tuple[str, int, str], list[float]] = {c: [] for c in configs}
    for name in ctrls:  # warm-up: build the compiled controllers
        ppr_rs.monte_carlo(ctrls[name], n=2, t_final=0.1, progress=False)
    for _ in range(reps):
        for c in configs:
            times[c].append(
                timed(
                    lambda c=c: ppr_rs.monte_carlo(
                        ctrls[c[0]],
                        n=n,
                        seed=1,
                        plant=plant,
                        t_final=t_final,
                        dt=DT,
                        threads=c[1],
                        progress=False,
                        **extra[c],
                    )
                )
            )
    steps = round(t_final / DT)
    rows = []
    labels = {"": "", "gains": ", per-sample gains", "sampled": ", sampled 1 kHz + noise"}
    for name, threads, variant in configs:
        med = statistics.median(times[(name, threads, variant)])
        rows.append(
            {
                "what": f"monte_carlo {name}{labels[variant]}, {threads} thread(s), n={n}, "
                f"{t_final:g} s",
                "median_s": med,
                "traj_per_s": n / med,
                "ns_per_step": med / (n * steps) * 1e9 * threads,
            }
        )
    return rows


def bench_vs_loop(n: int, reps: int, t_final: float) -> list[dict[str, Any]]:
    ctrls = controllers()
    plant = relative_ranges(ppr_rs.RobotParams(), 0.1)
    rows = []
    for name, ctrl in ctrls.items():
        mc = ppr_rs.monte_carlo(ctrl, n=n, seed=2, plant=plant, t_final=t_final, progress=False)
        kwargs = [mc.sample_kwargs(i) for i in range(n)]

        def loop(ctrl: Any = ctrl, kwargs: list[dict[str, Any]] = kwargs) -> None:
            for kw in kwargs:
                ppr_rs.metrics.compute(ppr_rs.simulate(ctrl, t_final=t_final, dt=DT, **kw))

        def batch(ctrl: Any = ctrl) -> None:
            ppr_rs.monte_carlo(
                ctrl, n=n, seed=2, plant=plant, t_final=t_final, threads=2, progress=False
            )

        tl, tb = [], []
        for _ in range(reps):
            tl.append(timed(loop))
            tb.append(timed(batch))
        ml, mb = statistics.median(tl), statistics.median(tb)
        rows.append(
            {
                "what": f"{name}: Python loop over simulate vs monte_carlo(threads=2), n={n}",
                "loop_s": ml,
                "mc_s": mb,
                "speedup": ml / mb,
            }
        )
    return rows


def memory_child(n: int, t_final: float) -> dict[str, Any]:
    ctrl = controllers()["pbc"]
    ppr_rs.monte_carlo(ctrl, n=2, t_final=t_final, progress=False)  # imports, compiled core
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    mc = ppr_rs.monte_carlo(
        ctrl,
        n=n,
        plant=relative_ranges(ctrl.params, 0.1),
        t_final=t_final,
        threads=2,
        progress=False,
    )
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    unit = 1 if sys.platform == "darwin" else 1024  # ru_maxrss: bytes on macOS, KiB on Linux
    metrics_bytes = sum(v.nbytes for v in mc.metrics.values())
    inputs_bytes = mc.plant.nbytes + mc.x0.nbytes
    return {
        "n": n,
        "t_final": t_final,
        "tracemalloc_peak_bytes": peak,
        "maxrss_growth_bytes": (rss1 - rss0) * unit,
        "metrics_bytes": metrics_bytes,
        "inputs_bytes": inputs_bytes,
    }


def bench_memory(n: int, t_final: float) -> dict[str, Any]:
    out = subprocess.run(
        [sys.executable, __file__, "--memory-child", str(n), "--memory-t-final", repr(t_final)],
        check=True,
        capture_output=True,
        text=True,
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def mib(b: float) -> str:
    return f"{b / 2**20:.1f} MiB"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="samples per throughput measurement")
    ap.add_argument("--loop-n", type=int, default=40, help="samples for the loop comparison")
    ap.add_argument("--reps", type=int, default=5, help="interleaved repetitions")
    ap.add_argument("--mem-n", type=int, default=100_000, help="samples for the memory run")
    ap.add_argument("--quick", action="store_true", help="smoke run: tiny sizes, short horizon")
    ap.add_argument("--memory-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--memory-t-final", type=float, default=0.05, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child is not None:
        print(json.dumps(memory_child(args.memory_child, args.memory_t_final)))
        return 0
    t_final = PAPER_T
    if args.quick:
        args.n, args.loop_n, args.reps, args.mem_n, t_final = 8, 4, 2, 2000, 2.0
    command = "python benches/bench_monte_carlo.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    thr = bench_throughput(args.n, args.reps, t_final)
    loop = bench_vs_loop(args.loop_n, args.reps, t_final)
    mem = bench_memory(args.mem_n, 0.05)

    print(f"`{command.strip()}`\n")
    print(
        f"{platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} logical CPUs, Python {platform.python_version()}, "
        f"numpy {np.__version__}, "
        f"ppr_rs {ppr_rs.__version__}; medians of {args.reps} interleaved repetitions.\n"
    )
    print("| measurement | median time | trajectories/s | ns per RK4 step (per thread) |")
    print("|---|---:|---:|---:|")
    for r in thr:
        print(
            f"| {r['what']} | {r['median_s']:.3f} s | {r['traj_per_s']:.1f} "
            f"| {r['ns_per_step']:.0f} |"
        )
    print()
    print("| comparison | Python loop | monte_carlo | speed-up |")
    print("|---|---:|---:|---:|")
    for r in loop:
        print(f"| {r['what']} | {r['loop_s']:.3f} s | {r['mc_s']:.3f} s | {r['speedup']:.1f}x |")
    print()
    print("| memory, n = {n}, t_final = {t_final} s | bytes |".format(**mem))
    print("|---|---:|")
    print(f"| metric arrays (8 x n float64/bool) | {mib(mem['metrics_bytes'])} |")
    print(f"| sampled inputs (plant + x0) | {mib(mem['inputs_bytes'])} |")
    print(f"| tracemalloc peak (Python-side) | {mib(mem['tracemalloc_peak_bytes'])} |")
    print(f"| max RSS growth (process) | {mib(mem['maxrss_growth_bytes'])} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
