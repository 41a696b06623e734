"""The core's batch kernels (``kernel=`` of the batch binding: ``"scalar"``, ``"lanes4"``,
``"lanes8"`` and ``"lanes"``, the faster lanes kernel on this CPU) give bitwise the same metrics
per sample, continuous and sampled-data with noise (on some lanes of a group, not on others),
delay, limits and lags, with and without per-sample gains, for every group size up to 17; the
recorded batch agrees with them."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs.sim import core_controller

N = 17
DT = 2e-3
STEPS = 150
KERNELS = ("lanes4", "lanes8", "lanes")
NOMINAL = ppr_rs.RobotParams()


@pytest.fixture(scope="module")
def traj() -> ppr_rs.Trajectory:
    return ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.05, t1=0.25
    )


def _inputs() -> dict[str, Any]:
    """Distinct plants, initial states and disturbances; sample 9 diverges."""
    i = np.arange(N, dtype=np.float64)
    plants = np.tile(NOMINAL.as_array(), (N, 1))
    plants[:, 0] *= 1.0 + 0.03 * i
    plants[:, 4] *= 1.0 - 0.02 * i
    x0 = np.tile(np.asarray(ppr_rs.PAPER_X0, dtype=np.float64), (N, 1))
    x0[:, 3] -= 0.01 * i
    x0[9, 7] = 1e7
    dist = np.zeros((N, 18))
    dist[::3, 0] = 0.05
    return {"plants": plants, "x0": x0, "disturbance": dist}


def _hardware() -> np.ndarray[Any, Any]:
    """Noise on all samples but 5 and 11, quantisation, differenced rates, limits and lags on
    some."""
    hw = np.zeros((N, 17))
    hw[:, :4] = 1e-4 * (1 + np.arange(N) % 5)[:, None]
    hw[::2, 4:8] = 1e-3
    hw[5::6, :8] = 0.0
    hw[1::2, 12] = 1.0
    hw[::4, 8:12] = 1e-4
    hw[:, 13:16] = [3.0, 2.0, 0.4]
    hw[1::3, 16] = 0.01
    return hw


def _gains(ctrl: Any) -> np.ndarray[Any, Any]:
    rows = np.tile(np.asarray(ctrl.gains(), dtype=np.float64), (N, 1))
    if isinstance(ctrl, ppr_rs.PassivityController):
        rows[:, 0] *= 1.0 + 0.05 * np.arange(N)
        rows[:, 4] *= 1.0 + 0.1 * np.arange(N)
        return rows
    a = 2.0 + 0.1 * np.arange(N)
    rows[:, :4] = np.stack([a**4, 4 * a**3, 6 * a**2, 4 * a], axis=1)
    return rows


@pytest.mark.parametrize("kind", ["pbc", "flatness"])
@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled"])
@pytest.mark.parametrize("per_sample_gains", [False, True], ids=["own", "gains"])
def test_every_kernel_is_bitwise_the_scalar_runs(
    traj: ppr_rs.Trajectory, kind: str, sampled: bool, per_sample_gains: bool
) -> None:
    if kind == "pbc":
        ctrl: Any = ppr_rs.PassivityController(NOMINAL, traj)
    else:
        ctrl = ppr_rs.FlatnessController(NOMINAL, traj)
    core = core_controller(ctrl)
    inp = _inputs()
    kw: dict[str, Any] = {}
    if sampled:
        kw = {"hardware": _hardware(), "steps_per_period": 2, "rate": 250.0, "delay": 1}
        kw["seed"] = 4
    if per_sample_gains:
        kw["gains"] = _gains(ctrl)

    def run(n: int, kernel: str, threads: int = 1) -> bytes:
        args = {k: v[:n] for k, v in inp.items()}
        extra = {k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
        out = core.batch(
            args["plants"],
            args["x0"],
            DT,
            STEPS,
            1e6,
            threads,
            disturbance=args["disturbance"],
            kernel=kernel,
            **extra,
        )
        return np.asarray(out).tobytes()

    full = np.asarray(
        core.batch(inp["plants"], inp["x0"], DT, STEPS, 1e6, 1, inp["disturbance"], "scalar", **kw)
    )
    assert full[9, 6] == 1.0 and not full[:9, 6].any()  # sample 9 diverged, alone
    for n in range(1, N + 1):
        want = full[:n].tobytes()
        assert run(n, "scalar") == want, n
        for kernel in KERNELS:
            assert run(n, kernel) == want, (kernel, n)
    assert run(N, "lanes", threads=2) == full.tobytes()
    rec = core.batch_record(
        inp["plants"], inp["x0"], DT, STEPS, 1e6, 2, 10, inp["disturbance"], **kw
    )
    assert np.asarray(rec["metrics"]).tobytes() == full.tobytes()


def test_an_unknown_kernel_is_refused_by_name(traj: ppr_rs.Trajectory) -> None:
    core = core_controller(ppr_rs.PassivityController(NOMINAL, traj))
    inp = _inputs()
    with pytest.raises(ValueError, match="kernel") as e:
        core.batch(inp["plants"][:2], inp["x0"][:2], DT, 10, 1e6, 1, kernel="lanes16")
    assert "lanes8" in str(e.value) and "lanes4" in str(e.value)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_non_finite_command_in_force_ends_a_lane_in_every_kernel(
    traj: ppr_rs.Trajectory, delay: int
) -> None:
    # kv = 1e308 on every other sample: its command overflows to infinity once |s| > ~1.8,
    # while the limits clip what the plant receives to a finite input. Only the check of the
    # command in force can end those samples, at the step the delay line releases it.
    ctrl = ppr_rs.PassivityController(NOMINAL, traj)
    core = core_controller(ctrl)
    n = 11
    plants = np.tile(NOMINAL.as_array(), (n, 1))
    x0 = np.tile(np.asarray(ppr_rs.PAPER_X0, dtype=np.float64), (n, 1))
    x0[:, 4] += 0.3 * np.arange(n)
    hw = np.zeros((n, 17))
    hw[:, 13:16] = [3.0, 2.0, 0.4]
    gains = np.tile(np.asarray(ctrl.gains(), dtype=np.float64), (n, 1))
    gains[::2, 4] = 1e308
    period = 2 * DT

    def run(kernel: str) -> np.ndarray[Any, Any]:
        return np.asarray(
            core.batch(
                plants,
                x0,
                DT,
                300,
                math.inf,
                1,
                np.zeros((n, 18)),
                kernel,
                hardware=hw,
                steps_per_period=2,
                rate=1.0 / period,
                delay=delay,
                seed=1,
                gains=gains,
            )
        )

    want = run("scalar")
    assert want[::2, 6].all() and not want[1::2, 6].any()
    # The command comes into force `delay` periods after it was computed.
    assert np.all(want[::2, 7] >= delay * period - 1e-12)
    for kernel in KERNELS:
        assert run(kernel).tobytes() == want.tobytes(), kernel
