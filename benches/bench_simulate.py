"""One trajectory: ``ppr_rs.simulate`` against the numba peer and the pure-Python reference.

The suite's scenario (``benches/suite.py``: the symmetric rest-to-rest plan the peers hard-code,
40 s, dt = 1 ms, every step recorded, the Python call and its returned arrays included). The
numba peer (``benches/peers_numba.py``, needs numba) runs the same loop; the reference a short
horizon (it is ~1000x slower), reported per RK4 step. Repetitions are interleaved and medians
reported, of the wall time and of the process CPU time (steadier on a shared machine).

A second table splits ``simulate``'s CPU time per step into the loop at rest (the plan holds
until 10 s), the loop in motion (10 s to 30 s) and the recording (every step against one
record per run), with the fixed cost of a call (a 1-step run) removed.

A third table (with numba) times ``simulate`` in a loop of its own calls and with numba's loop
run between its calls (wall time, medians), with the minor page faults of each ``simulate``
call after the first: what the interleaving of a side-by-side run costs it.

Run:  python benches/bench_simulate.py [--reps 7] [--ref-horizon 0.5] [--no-reference]
"""

from __future__ import annotations

import argparse
import platform
import resource
import statistics
import time
from collections.abc import Callable
from functools import partial

import peers_numba
import ppr_rs
from suite import make_controller


def _time(fn: Callable[[], object]) -> tuple[float, float]:
    """Wall and CPU seconds of one call of ``fn``."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def _phases(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController, reps: int
) -> dict[str, float]:
    """CPU ns per step at rest, in motion and for recording; the 1-step call [us] (minima)."""
    dt, x0 = 1e-3, ppr_rs.PAPER_X0
    cases = {"rest": (10.0, 1), "rest_norec": (10.0, 10_000), "to30": (30.0, 1)}
    cases["to30_norec"] = (30.0, 30_000)
    cases["one"] = (dt, 1)
    cpu: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(reps):
        for key, (t_final, every) in cases.items():
            c0 = time.process_time()
            ppr_rs.simulate(ctrl, x0, t_final, dt, record_every=every)
            cpu[key].append(time.process_time() - c0)
    m = {k: min(v) for k, v in cpu.items()}
    return {
        "rest": (m["rest_norec"] - m["one"]) / 1e4 * 1e9,
        "motion": (m["to30_norec"] - m["rest_norec"]) / 2e4 * 1e9,
        "record": ((m["rest"] - m["rest_norec"]) + (m["to30"] - m["to30_norec"])) / 4e4 * 1e9,
        "call_us": m["one"] * 1e6,
    }


def _interleaving(
    sim: Callable[[], object], numba: Callable[[], object], n: int, reps: int
) -> dict[str, float]:
    """Wall ns per step of ``sim`` (``n`` steps) alone and with ``numba`` between its calls.

    Also the largest number of minor page faults of one ``sim`` call (after the first).
    """
    out: dict[str, float] = {"faults": 0.0}
    for mode in ("alone", "with numba"):
        wall = []
        for i in range(reps + 1):
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            t0 = time.perf_counter()
            sim()
            wall.append(time.perf_counter() - t0)
            if i > 0:
                faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
                out["faults"] = max(out["faults"], float(faults))
            if mode == "with numba":
                numba()
        out[mode] = statistics.median(wall[1:]) / n * 1e9
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--ref-horizon", type=float, default=0.5)
    ap.add_argument("--no-reference", action="store_true", help="leave the reference out")
    args = ap.parse_args()
    dt, t_final = 1e-3, 40.0
    n = round(t_final / dt)
    n_ref = round(args.ref_horizon / dt)
    x0 = ppr_rs.PAPER_X0
    rows = []
    phases = []
    between = []
    for kind in ("pbc", "flatness"):
        ctrl = make_controller(kind)
        tasks: dict[str, tuple[Callable[[], object], int]] = {
            "simulate": (partial(ppr_rs.simulate, ctrl, x0, t_final, dt), n),
            "one step": (partial(ppr_rs.simulate, ctrl, x0, dt, dt), 1),
        }
        if peers_numba.HAVE_NUMBA:
            peer = peers_numba.NumbaPeer(ctrl)
            peer.compile(parallel=False)
            tasks["numba"] = (partial(peer.simulate, x0, n, dt), n)
        if not args.no_reference:
            slow = partial(ppr_rs.reference.simulate, ctrl, x0, args.ref_horizon, dt)
            tasks["reference"] = (slow, n_ref)
        for fn, _ in tasks.values():
            fn()  # warm-up (builds the core controller, compiles numba)
        wall: dict[str, list[float]] = {k: [] for k in tasks}
        cpu: dict[str, list[float]] = {k: [] for k in tasks}
        for _ in range(args.reps):
            for key, (fn, _) in tasks.items():
                w, c = _time(fn)
                wall[key].append(w)
                cpu[key].append(c)
        per = {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in tasks}
        rows.append((kind, {k: (w / tasks[k][1], c / tasks[k][1]) for k, (w, c) in per.items()}))
        phases.append((kind, _phases(ctrl, args.reps)))
        if "numba" in tasks:
            sim, nb = tasks["simulate"][0], tasks["numba"][0]
            between.append((kind, _interleaving(sim, nb, n, args.reps)))
    print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}; medians of {args.reps} interleaved repetitions\n"
    )
    print(
        "| controller | simulate ns/step (wall / CPU) | numba ns/step (wall / CPU) "
        "| numba / simulate (wall / CPU) | 1-step call µs (wall) | reference / simulate |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for kind, r in rows:
        sw, sc = (v * 1e9 for v in r["simulate"])
        if "numba" in r:
            nw, nc = (v * 1e9 for v in r["numba"])
            numba, ratio = f"{nw:,.0f} / {nc:,.0f}", f"{nw / sw:.2f}x / {nc / sc:.2f}x"
        else:
            numba, ratio = "not installed", "-"
        ref = f"{r['reference'][0] * 1e9 / sw:,.0f}x" if "reference" in r else "-"
        one = r["one step"][0] * 1e6
        print(f"| {kind} | {sw:,.0f} / {sc:,.0f} | {numba} | {ratio} | {one:,.0f} | {ref} |")
    print(
        "\n| controller | CPU ns/step at rest | in motion | recording (every step) "
        "| 1-step call µs (CPU) |"
    )
    print("|---|---:|---:|---:|---:|")
    for kind, p in phases:
        print(
            f"| {kind} | {p['rest']:,.0f} | {p['motion']:,.0f} | {p['record']:,.0f} "
            f"| {p['call_us']:,.0f} |"
        )
    if between:
        print(
            "\n| controller | simulate alone, ns/step (wall) | with numba's loop between calls "
            "| with / alone | minor page faults per call (max) |"
        )
        print("|---|---:|---:|---:|---:|")
        for kind, b in between:
            print(
                f"| {kind} | {b['alone']:,.0f} | {b['with numba']:,.0f} "
                f"| {b['with numba'] / b['alone']:.2f}x | {b['faults']:,.0f} |"
            )


if __name__ == "__main__":
    main()
