"""Distinct per-sample gains in one batch call: the core's SIMD lanes carry each sample's gains,
and every sample is bitwise the run of a controller built with its gains, continuous and
sampled-data (with noise), whatever threads, chunks, kernel or executor."""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs.monte_carlo import MCResult, run_chunk
from ppr_rs.sim import core_controller

T_FINAL = 1.2
DT = 2e-3
N = 9  # two full SIMD groups of four and a partial one
NOMINAL = ppr_rs.RobotParams()
PLANT = {"M": (4.5, 5.5), "K": (1.8, 2.2)}
X0 = {"xB": (0.45, 0.55), "theta2_dot": (-0.1, 0.1)}
SAMPLED: dict[str, Any] = {
    "control_rate": 250.0,
    "control_delay": 1,
    "sensor": ppr_rs.Sensor(noise_q=3e-4, noise_qdot=1e-3, resolution_q=1e-4),
}


@pytest.fixture(scope="module")
def traj() -> ppr_rs.Trajectory:
    return ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.2, t1=1.0
    )


def _gains(kind: str) -> dict[str, Any]:
    """Gains that differ in every sample."""
    i = np.arange(N, dtype=np.float64)
    if kind == "pbc":
        lam = np.stack([1.0 + 0.3 * i, 1.5 + 0.05 * i, 1.0 + 0.1 * i, 0.8 + 0.02 * i], axis=1)
        kv = np.stack([1.0 + 0.5 * i, 2.0 + 0.1 * i, 1.0 + 0.05 * i], axis=1)
        return {"lam": lam, "kv": kv}
    poles = np.stack([-2.0 - 0.2 * i, -2.5 - 0.01 * i, -3.0 + 0.1j * i, -3.0 - 0.1j * i], axis=1)
    return {"poles": poles}


@pytest.fixture(params=["pbc", "flat"])
def case(request: pytest.FixtureRequest, traj: ppr_rs.Trajectory) -> tuple[Any, dict[str, Any]]:
    if request.param == "pbc":
        ctrl: Any = ppr_rs.PassivityController(
            NOMINAL, traj, lam=(2.0, 2.0, 1.5, 1.0), kv=(3.0, 3.0, 2.0)
        )
        return ctrl, _gains("pbc")
    return ppr_rs.FlatnessController(NOMINAL, traj, poles=(-2, -2.5, -3, -3.5)), _gains("flat")


def _mc(ctrl: Any, n: int = N, **kw: Any) -> MCResult:
    args: dict[str, Any] = {
        "n": n,
        "seed": 3,
        "plant": PLANT,
        "x0": X0,
        "t_final": T_FINAL,
        "dt": DT,
        "disturbance": {"step_T": (0.0, 0.05), "step_time_T": 0.5},
    }
    args.update(kw)
    return ppr_rs.monte_carlo(ctrl, **args)


def _bits(mc: MCResult) -> dict[str, bytes]:
    return {k: np.asarray(v, dtype=np.float64).tobytes() for k, v in mc.metrics.items()}


@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled"])
def test_every_sample_is_its_own_controller(
    case: tuple[Any, dict[str, Any]], sampled: bool
) -> None:
    ctrl, gains = case
    kw = SAMPLED if sampled else {}
    mc = _mc(ctrl, gains=gains, threads=1, record_every=1, **kw)
    assert mc.trajectories is not None and not mc.diverged.any()
    assert len(set(mc.metrics["rms_error"].tolist())) == N
    for i in range(N):
        own = ctrl.replace(**mc.sample_gains(i))
        res = ppr_rs.simulate(own, **mc.sample_kwargs(i), t_final=mc.t_final, dt=mc.dt)
        assert res.status == "ok"
        for name in ("q", "qdot", "u"):
            np.testing.assert_array_equal(getattr(res, name), getattr(mc.trajectories, name)[i])
        # The metrics of a one-sample run of that controller, on the same noise stream.
        more: dict[str, Any] = {}
        if sampled:
            more = {**SAMPLED, "hardware": mc.hardware[i : i + 1], "noise_streams": [i]}
        one = _mc(
            own,
            n=1,
            plant=mc.plant[i : i + 1],
            x0=mc.x0[i : i + 1],
            disturbance=mc.disturbance[i : i + 1],
            **more,
        )
        for name, v in one.metrics.items():
            assert np.asarray(v).tobytes() == mc.metrics[name][i : i + 1].tobytes(), (i, name)


@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled"])
def test_bitwise_across_threads_and_chunks(case: tuple[Any, dict[str, Any]], sampled: bool) -> None:
    ctrl, gains = case
    kw = SAMPLED if sampled else {}
    ref = _mc(ctrl, gains=gains, threads=1, **kw)
    for more in ({"threads": 2}, {"threads": 3, "chunk_size": 5}, {"chunk_size": 1}):
        assert _bits(_mc(ctrl, gains=gains, **kw, **more)) == _bits(ref), more
    rec = _mc(ctrl, gains=gains, threads=2, chunk_size=4, record_every=7, **kw)
    assert _bits(rec) == _bits(ref)


def test_bitwise_with_an_executor(traj: ppr_rs.Trajectory) -> None:
    pbc = ppr_rs.PassivityController(NOMINAL, traj, lam=(2.0, 2.0, 1.5, 1.0), kv=(3.0, 3.0, 2.0))
    flat = ppr_rs.FlatnessController(NOMINAL, traj, poles=(-2, -2.5, -3, -3.5))
    runs = [(pbc, _gains("pbc"), {}), (flat, _gains("flat"), SAMPLED)]
    refs = [_mc(c, gains=g, threads=1, **kw) for c, g, kw in runs]
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(2, mp_context=ctx) as ex:
        for (c, g, kw), ref in zip(runs, refs, strict=True):
            assert _bits(_mc(c, gains=g, executor=ex, chunk_size=3, **kw)) == _bits(ref)


def _core_inputs(n: int) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    plants = np.tile(NOMINAL.as_array(), (n, 1))
    plants[:, 0] += 0.1 * np.arange(n)
    x0 = np.tile(np.asarray(ppr_rs.PAPER_X0, dtype=np.float64), (n, 1))
    return plants, x0


def test_run_chunk_takes_packed_gains(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, gains = case
    plants, x0 = _core_inputs(N)
    fresh = [ctrl.replace(**{k: v[i] for k, v in gains.items()}) for i in range(N)]
    packed = np.stack([c.gains() for c in fresh])
    got = run_chunk(ctrl, plants, x0, None, DT, 400, 1e6, 2, gains=packed)
    for i, c in enumerate(fresh):
        one = run_chunk(c, plants[i : i + 1], x0[i : i + 1], None, DT, 400, 1e6)
        assert one.tobytes() == got[i : i + 1].tobytes(), i
    # The scalar kernel agrees with the lanes bit for bit.
    core = core_controller(ctrl)
    lanes = core.batch(plants, x0, DT, 400, 1e6, 1, gains=packed)
    scalar = core.batch(plants, x0, DT, 400, 1e6, 1, kernel="scalar", gains=packed)
    assert np.asarray(lanes).tobytes() == np.asarray(scalar).tobytes()
    # The controller's own gains in every row are the controller itself.
    own = np.tile(ctrl.gains(), (N, 1))
    same = run_chunk(ctrl, plants, x0, None, DT, 400, 1e6, gains=own)
    assert same.tobytes() == run_chunk(ctrl, plants, x0, None, DT, 400, 1e6).tobytes()


def test_run_chunk_kernels_are_bitwise_the_default(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, _ = case
    plants, x0 = _core_inputs(N)
    want = run_chunk(ctrl, plants, x0, None, DT, 400, 1e6).tobytes()
    for kernel in ("lanes4", "lanes8", "scalar"):
        got = run_chunk(ctrl, plants, x0, None, DT, 400, 1e6, kernel=kernel)
        assert got.tobytes() == want, kernel
    with pytest.raises(ValueError, match="kernel"):
        run_chunk(ctrl, plants, x0, None, DT, 400, 1e6, record_every=10, kernel="lanes8")
    with pytest.raises(ValueError, match="kernel"):
        run_chunk(ctrl, plants, x0, None, DT, 400, 1e6, kernel="lanes16")


def test_core_refuses_bad_gains_naming_the_sample(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, _ = case
    core = core_controller(ctrl)
    plants, x0 = _core_inputs(5)
    g = np.tile(ctrl.gains(), (5, 1))
    width = g.shape[1]
    bad = g.copy()
    bad[3, 1] = -1.0
    with pytest.raises(ValueError, match="gains: sample 13: "):
        core.batch(plants, x0, DT, 10, 1e6, 1, gains=bad, first_sample=10)
    with pytest.raises(ValueError, match="gains: sample 3: "):
        core.batch_record(plants, x0, DT, 10, 1e6, 1, 1, gains=bad)
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="gains: sample 3"):
        core.batch(plants, x0, DT, 10, 1e6, 1, gains=bad)
    other = 12 if width == 7 else 7
    for shape in [(4, width), (5, other)]:
        with pytest.raises(ValueError, match="gains"):
            core.batch(plants, x0, DT, 10, 1e6, 1, gains=np.ones(shape))
    with pytest.raises(ValueError, match=rf"gains: .* got shape \[{5 * width}\]"):
        core.batch(plants, x0, DT, 10, 1e6, 1, gains=np.ones(5 * width))
    with pytest.raises(TypeError, match="gains: expected a 2-D float64 array"):
        core.batch(plants, x0, DT, 10, 1e6, 1, gains=[[1.0] * width] * 5)
    with pytest.raises(TypeError, match="noise_index"):
        core.batch(plants, x0, DT, 10, 1e6, 1, noise_index=np.zeros(5, dtype=np.int64))
    for shape in [(4,), (5, 1)]:
        with pytest.raises(ValueError, match="noise_index"):
            core.batch(plants, x0, DT, 10, 1e6, 1, noise_index=np.zeros(shape, dtype=np.uint64))


def test_a_python_law_has_no_gains() -> None:
    law = ppr_rs.PythonController(NOMINAL, lambda t, q, qd: (0.0, 0.0, 0.0))
    core = core_controller(law)
    plants, x0 = _core_inputs(2)
    with pytest.raises(ValueError, match=r"gains: .*Python"):
        core.batch(plants, x0, DT, 10, 1e6, 1, gains=np.ones((2, 7)))
