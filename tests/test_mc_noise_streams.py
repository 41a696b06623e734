"""``monte_carlo(noise_streams=...)``: each sample's sensor noise stream, chosen by the caller
(common random numbers), bitwise across threads, chunks and an executor."""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs.monte_carlo import MCResult, run_chunk

T_FINAL = 1.0
DT = 2e-3
NOMINAL = ppr_rs.RobotParams()
SAMPLED: dict[str, Any] = {
    "control_rate": 250.0,
    "sensor": ppr_rs.Sensor(noise_q=5e-4, noise_qdot=2e-3),
}


@pytest.fixture(scope="module")
def pbc() -> ppr_rs.PassivityController:
    traj = ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.2, t1=0.9
    )
    return ppr_rs.PassivityController(NOMINAL, traj, lam=(2.0, 2.0, 1.5, 1.0), kv=(3.0, 3.0, 2.0))


def _mc(ctrl: Any, n: int, **kw: Any) -> MCResult:
    args: dict[str, Any] = {"n": n, "seed": 8, "t_final": T_FINAL, "dt": DT, **SAMPLED}
    args.update(kw)
    return ppr_rs.monte_carlo(ctrl, **args)


def _col(mc: MCResult, i: int) -> bytes:
    return b"".join(
        np.asarray(v, dtype=np.float64)[i : i + 1].tobytes() for v in mc.metrics.values()
    )


def test_shared_streams_give_the_same_noise(pbc: Any) -> None:
    # Identical inputs for every sample: only the noise stream tells them apart.
    default = _mc(pbc, 4)
    assert len({_col(default, i) for i in range(4)}) == 4
    mc = _mc(pbc, 5, noise_streams=[3, 3, 0, 3, 1])
    for i, stream in enumerate([3, 3, 0, 3, 1]):
        assert _col(mc, i) == _col(default, stream), i
    assert mc.noise_streams is not None and not mc.noise_streams.flags.writeable
    assert mc.noise_streams.dtype == np.uint64 and mc.noise_streams.tolist() == [3, 3, 0, 3, 1]
    assert default.noise_streams is None


def test_default_is_arange_and_results_do_not_depend_on_chunks(pbc: Any) -> None:
    n = 9
    plant = {"M": (4.5, 5.5)}
    ref = _mc(pbc, n, plant=plant, threads=1)
    streams = np.arange(n)
    same = _mc(pbc, n, plant=plant, noise_streams=streams, threads=2, chunk_size=2)
    assert [_col(same, i) for i in range(n)] == [_col(ref, i) for i in range(n)]
    # Streams reversed: the chunking and the executor keep each sample on its own stream.
    rev = streams[::-1].copy()
    a = _mc(pbc, n, plant=plant, noise_streams=rev, threads=1)
    b = _mc(pbc, n, plant=plant, noise_streams=rev, threads=3, chunk_size=4, record_every=5)
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(2, mp_context=ctx) as ex:
        c = _mc(pbc, n, plant=plant, noise_streams=rev, executor=ex, chunk_size=3)
    for other in (b, c):
        assert [_col(other, i) for i in range(n)] == [_col(a, i) for i in range(n)]
    assert [_col(a, i) for i in range(n)] != [_col(ref, i) for i in range(n)]


def test_sample_kwargs_follow_the_stream(pbc: Any) -> None:
    mc = _mc(pbc, 3, noise_streams=np.array([7, 2**64 - 1, 7], dtype=np.uint64), record_every=1)
    assert mc.trajectories is not None
    assert [mc.sample_kwargs(i)["noise_sample"] for i in range(3)] == [7, 2**64 - 1, 7]
    assert mc.sample_kwargs(-1)["noise_sample"] == 7
    for i in range(3):
        res = ppr_rs.simulate(pbc, **mc.sample_kwargs(i), t_final=mc.t_final, dt=mc.dt)
        np.testing.assert_array_equal(res.q, mc.trajectories.q[i])
        np.testing.assert_array_equal(res.u, mc.trajectories.u[i])
    np.testing.assert_array_equal(mc.trajectories.q[0], mc.trajectories.q[2])


def test_common_random_numbers_across_trials_of_gains(pbc: Any) -> None:
    # Two trials of three samples: trial j's sample s sees the noise of sample s.
    kv = np.repeat([[3.0, 3.0, 2.0], [5.0, 4.0, 2.0]], 3, axis=0)
    plant = np.tile(
        np.array([[5.0, 0.5, 0.4, 0.2, 2.0], [5.3, 0.5, 0.4, 0.2, 2.1]])[[0, 1, 0]], (2, 1)
    )
    mc = _mc(pbc, 6, plant=plant, gains={"kv": kv}, noise_streams=np.tile(np.arange(3), 2))
    base = _mc(pbc, 3, plant=plant[:3])
    other = _mc(pbc.replace(kv=kv[3]), 3, plant=plant[:3])
    for s in range(3):
        assert _col(mc, s) == _col(base, s)
        assert _col(mc, 3 + s) == _col(other, s)


@pytest.mark.parametrize(
    ("value", "exc", "needle"),
    [
        ([0, -1, 2, 3], ValueError, "noise_streams must be >= 0, got -1 at sample 1"),
        ([0, 1, 2], ValueError, "noise_streams must have shape (4,)"),
        (np.zeros((4, 1), dtype=np.int64), ValueError, "noise_streams must have shape (4,)"),
        ([0.0, 1.0, 2.0, 3.0], TypeError, "noise_streams must be an array of ints"),
        ([0, 1, 2, 2**64], TypeError, "noise_streams must be an array of ints"),
        ([True, False, True, False], TypeError, "noise_streams must be an array of ints"),
        ("0123", TypeError, "noise_streams"),
    ],
)
def test_bad_noise_streams_name_the_argument(pbc: Any, value: Any, exc: type, needle: str) -> None:
    with pytest.raises(exc) as info:
        _mc(pbc, 4, noise_streams=value)
    assert needle in str(info.value)


def test_noise_streams_need_a_control_rate(pbc: Any) -> None:
    with pytest.raises(ValueError, match="noise_streams needs a control_rate"):
        ppr_rs.monte_carlo(pbc, n=2, t_final=0.1, noise_streams=[0, 1])


def test_run_chunk_noise_index_needs_the_sampled_mode(pbc: Any) -> None:
    plants = np.tile(NOMINAL.as_array(), (2, 1))
    x0 = np.tile(np.asarray(ppr_rs.PAPER_X0, dtype=np.float64), (2, 1))
    idx = np.zeros(2, dtype=np.uint64)
    with pytest.raises(ValueError, match="noise_index needs the sampled-data mode"):
        run_chunk(pbc, plants, x0, None, DT, 10, 1e6, noise_index=idx)
