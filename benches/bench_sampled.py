"""Sampled-data control per RK4 step, side by side with the continuous loop, and the cost of a
law written in Python per call.

Paper Section 5 scenario (40 s at dt = 1 ms). For each controller: the continuous loop and the
sampled loop at 1000, 100 and 20 Hz (the law once per period, the plant still RK4 at dt), every
step recorded and metrics only (``record_every`` = 1000), ideal hardware ("ideal") and with
the full hardware model ("hw": sensor noise on all eight channels, quantised positions, a
one-period delay, input limits and a 20 ms actuator lag: ``suite_modes.HW``);
then a ``PythonController`` whose law returns a constant array, continuous (4 calls per step)
and at 1000 and 100 Hz, and a bare Python loop making the same number of calls of the same law
(40 000 and 4 000): the difference is what the core adds per call. Repetitions are interleaved
and medians reported (the machine is shared).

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
from suite_modes import HW

N_STEPS = 40_000


def _time(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _sim(ctrl: Any, rate: float | None, every: int, kw: dict[str, Any]) -> Callable[[], Any]:
    """The paper run of ``ctrl`` at ``rate`` (None: continuous), recording every ``every``."""
    return lambda: ppr_rs.simulate(ctrl, t_final=40.0, control_rate=rate, record_every=every, **kw)


def _calls(law: Callable[..., Any], q: np.ndarray, m: int) -> Callable[[], Any]:
    """``m`` bare calls of ``law`` with fresh arrays, as the core makes them."""
    return lambda: [law(0.0, q.copy(), q.copy()) for _ in range(m)]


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
            for rate, hw in (
                (None, False),
                (1000.0, False),
                (1000.0, True),
                (100.0, False),
                (100.0, True),
                (20.0, False),
            ):
                mode = "continuous" if rate is None else f"{rate:g} Hz {'hw' if hw else 'ideal'}"
                label = f"{name:8s} {mode:>16s} " + ("recorded" if rec == 1 else "metrics ")
                kw: dict[str, Any] = {**HW, "seed": 3} if hw else {}
                cases.append((label, _sim(ctrl, rate, rec, kw)))
    py = ppr_rs.PythonController(params, law)
    for rate in (None, 1000.0, 100.0):
        mode = "continuous" if rate is None else f"{rate:g} Hz"
        label = f"{'Python':8s} {mode:>16s} recorded"
        cases.append((label, _sim(py, rate, 1, {})))
    q = np.zeros(4)
    for calls in (N_STEPS, N_STEPS // 10):
        cases.append((f"bare law calls, x{calls} (per step)", _calls(law, q, calls)))
    times: dict[str, list[float]] = {label: [] for label, _ in cases}
    for _ in range(args.reps):
        for label, fn in cases:
            times[label].append(_time(fn))
    print(f"{platform.processor() or platform.machine()}, {args.reps} interleaved repetitions")
    print(f"{'case':42s} {'ns/step (median)':>18s}")
    med = {label: statistics.median(ts) / N_STEPS * 1e9 for label, ts in times.items()}
    for label, ns in med.items():
        print(f"{label:42s} {ns:18.0f}")
    # Per call: the 1 kHz and 100 Hz runs take the same steps and records and differ only in
    # the number of law calls (40 000 against 4 000), so their difference is the cost of a call
    # inside the run; the bare loops' difference is the Python call alone.
    calls = N_STEPS - N_STEPS // 10
    run = (
        med[f"{'Python':8s} {'1000 Hz':>16s} recorded"]
        - med[f"{'Python':8s} {'100 Hz':>16s} recorded"]
    ) * (N_STEPS / calls)
    bare = (
        med[f"bare law calls, x{N_STEPS} (per step)"]
        - med[f"bare law calls, x{N_STEPS // 10} (per step)"]
    ) * (N_STEPS / calls)
    print(
        f"PythonController: {run:.0f} ns per law call inside a run, {bare:.0f} ns per bare "
        f"Python call, {run - bare:.0f} ns added by the core per call"
    )


if __name__ == "__main__":
    main()
