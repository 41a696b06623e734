"""Soak: mixed ``simulate`` and ``monte_carlo`` calls from 8 Python threads at once give bitwise
what the same calls give one after another.

Bounded: about ``PPR_RS_SOAK_SECONDS`` (default 3) seconds of concurrent work; set it higher for
a longer soak on demand (``PPR_RS_SOAK_SECONDS=300 pytest tests/test_soak.py``).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import ppr_rs

SOAK_SECONDS = float(os.environ.get("PPR_RS_SOAK_SECONDS", "3"))
N_THREADS = 8


def _jobs() -> list[tuple[str, Callable[[], Any]]]:
    params = ppr_rs.RobotParams()
    traj = ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.7, 0.6, 0.9), t0=0.2, t1=1.2
    )
    pbc = ppr_rs.PassivityController(params, traj)
    flat = ppr_rs.FlatnessController(params, traj, poles=(-2, -2.5, -3, -3.5))
    mismatch = params.replace(K=2.4, m=0.55)
    # Poles far beyond what RK4 at dt = 10 ms can integrate: the run diverges.
    too_fast = ppr_rs.FlatnessController(params, traj, poles=(-400, -400, -400, -400))
    dist = ppr_rs.Disturbance(constant=(0.05, 0.0, 0.01))
    plant = {"M": (4.5, 5.5), "K": (1.6, 2.4)}
    return [
        ("sim-pbc", lambda: ppr_rs.simulate(pbc, t_final=1.5, dt=1e-3)),
        ("sim-flat", lambda: ppr_rs.simulate(flat, t_final=1.5, dt=1e-3, plant=mismatch)),
        ("sim-dist", lambda: ppr_rs.simulate(pbc, t_final=1.0, dt=2e-3, disturbance=dist)),
        # A run that diverges: the finite prefix and the status must be the same every time.
        (
            "sim-diverge",
            lambda: ppr_rs.simulate(too_fast, t_final=1.5, dt=1e-2),
        ),
        (
            "mc-pbc",
            lambda: ppr_rs.monte_carlo(
                pbc, n=9, seed=3, plant=plant, t_final=1.0, threads=2, progress=False
            ),
        ),
        (
            "mc-flat",
            lambda: ppr_rs.monte_carlo(
                flat, n=7, seed=4, plant=plant, t_final=1.0, chunk_size=3, progress=False
            ),
        ),
    ]


def _digest(value: Any) -> tuple[Any, ...]:
    """Everything a result holds, as exact bytes (NaN-safe, bitwise)."""
    if isinstance(value, ppr_rs.SimResult):
        arrays = [value.t, value.q, value.qdot, value.u, value.q_ref]
        return (value.status, value.t_diverged, *(np.asarray(a).tobytes() for a in arrays))
    metrics = value.metrics
    return tuple((k, np.asarray(metrics[k]).tobytes()) for k in sorted(metrics))


def test_threads_mixed_calls_bitwise_equal_serial() -> None:
    jobs = _jobs()
    serial = {name: _digest(fn()) for name, fn in jobs}
    deadline = time.monotonic() + SOAK_SECONDS
    mismatches: list[str] = []
    errors: list[BaseException] = []
    counts = [0] * N_THREADS
    lock = threading.Lock()
    start = threading.Barrier(N_THREADS)

    def worker(i: int) -> None:
        start.wait()
        k = i  # each thread walks the job list from its own offset, so calls mix
        while time.monotonic() < deadline or counts[i] == 0:
            name, fn = jobs[k % len(jobs)]
            k += 1
            try:
                got = _digest(fn())
            except BaseException as exc:  # reported below, with the job's name
                with lock:
                    errors.append(exc)
                return
            counts[i] += 1
            if got != serial[name]:
                with lock:
                    mismatches.append(name)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(N_THREADS)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    assert not mismatches, f"results differ from the serial run: {sorted(set(mismatches))}"
    assert all(c > 0 for c in counts)


def test_diverging_job_really_diverges() -> None:
    # The soak's divergence case must exercise the diverged path, or it checks nothing there.
    name, fn = next(j for j in _jobs() if j[0] == "sim-diverge")
    res = fn()
    if res.status != "diverged":
        pytest.fail(f"{name} was expected to diverge, got status {res.status!r}")
