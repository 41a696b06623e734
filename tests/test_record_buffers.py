"""The arrays of a recorded run are written into buffers that earlier, freed results gave back
(memory already touched, so no page faults on the first write), and reuse never shares memory
between live arrays nor changes a value."""

from __future__ import annotations

import gc
import math
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import _core

DT = 1e-3
T_CONT = 1.237
T_SAMPLED = 0.853
ARRAYS = ("t", "q", "qdot", "u", "q_ref")
SAMPLED_ARRAYS = (*ARRAYS, "u_cmd", "q_meas", "qdot_meas")


@pytest.fixture(autouse=True)
def empty_pool() -> None:
    """Each test starts with no freed buffers of other tests in the process's pool."""
    gc.collect()
    _core.release_record_buffers()
    assert _core.record_pool_bytes() == 0


@pytest.fixture(scope="module")
def ctrl() -> ppr_rs.PassivityController:
    traj = ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.9, 0.8, 1.0), t0=0.1, t1=0.9
    )
    return ppr_rs.PassivityController(ppr_rs.RobotParams(), traj)


def _run(ctrl: Any, sampled: bool) -> ppr_rs.SimResult:
    if sampled:
        return ppr_rs.simulate(
            ctrl,
            ppr_rs.PAPER_X0,
            T_SAMPLED,
            DT,
            control_rate=200.0,
            sensor=ppr_rs.Sensor(noise_q=1e-4),
        )
    return ppr_rs.simulate(ctrl, ppr_rs.PAPER_X0, T_CONT, DT)


def _names(sampled: bool) -> tuple[str, ...]:
    return SAMPLED_ARRAYS if sampled else ARRAYS


def _addresses(res: ppr_rs.SimResult, names: tuple[str, ...]) -> set[int]:
    return {int(getattr(res, n).__array_interface__["data"][0]) for n in names}


def _snapshot(res: ppr_rs.SimResult, names: tuple[str, ...]) -> dict[str, bytes]:
    return {n: np.asarray(getattr(res, n)).tobytes() for n in names}


@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled"])
def test_a_freed_result_lends_its_memory_to_the_next_run(ctrl: Any, sampled: bool) -> None:
    names = _names(sampled)
    first = _run(ctrl, sampled)
    want = _snapshot(first, names)
    used = _addresses(first, names)
    held = sum(getattr(first, n).nbytes for n in names)
    assert _core.record_pool_bytes() == 0
    del first
    gc.collect()
    assert _core.record_pool_bytes() == held
    again = _run(ctrl, sampled)
    assert _addresses(again, names) == used
    assert _core.record_pool_bytes() == 0
    # Written afresh: the same bits as the first run, in the memory it used.
    assert _snapshot(again, names) == want


@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled"])
def test_live_results_and_views_never_share_memory(ctrl: Any, sampled: bool) -> None:
    names = _names(sampled)
    a = _run(ctrl, sampled)
    want = _snapshot(a, names)
    view = a.q[:, 1]
    view_want = view.copy()
    view_at = int(a.q.__array_interface__["data"][0])
    b = _run(ctrl, sampled)
    assert not _addresses(a, names) & _addresses(b, names)
    assert _snapshot(b, names) == want
    # Writing into one result touches nothing of another.
    b.q[:] = np.nan
    b.u[:] = 7.0
    assert _snapshot(a, names) == want
    # A view alone keeps its buffer out of the next run's reach.
    del a, b
    gc.collect()
    c = _run(ctrl, sampled)
    assert view_at not in _addresses(c, names)
    np.testing.assert_array_equal(view, view_want)
    assert _snapshot(c, names) == want


def test_record_arrays_are_ordinary_writeable_float64_arrays(ctrl: Any) -> None:
    res = _run(ctrl, False)
    n = len(res.t)
    assert n == round(T_CONT / DT) + 1
    for name, cols in (("q", 4), ("qdot", 4), ("u", 3), ("q_ref", 4)):
        a = getattr(res, name)
        assert a.shape == (n, cols) and a.dtype == np.float64, name
        assert a.flags.c_contiguous and a.flags.writeable and a.flags.aligned, name
    assert res.t.shape == (n,) and res.t.flags.writeable
    assert np.array_equal(res.t, np.arange(n) * DT)
    # Pickling and copying carry the values, not the buffer.
    import pickle

    back = pickle.loads(pickle.dumps(res.q))
    assert back.tobytes() == res.q.tobytes()
    assert back.__array_interface__["data"][0] != res.q.__array_interface__["data"][0]


def test_released_buffers_are_freed_and_runs_go_on(ctrl: Any) -> None:
    first = _run(ctrl, False)
    used = _addresses(first, ARRAYS)
    want = _snapshot(first, ARRAYS)
    del first
    gc.collect()
    freed = _core.release_record_buffers()
    assert freed > 0 and _core.record_pool_bytes() == 0
    again = _run(ctrl, False)
    assert _snapshot(again, ARRAYS) == want
    assert len(used) == len(ARRAYS)


def test_the_pool_keeps_at_most_64_mib(ctrl: Any) -> None:
    results = [ppr_rs.simulate(ctrl, ppr_rs.PAPER_X0, 40.0, 2e-3) for _ in range(30)]
    size = sum(getattr(results[0], n).nbytes for n in ARRAYS)
    del results
    gc.collect()
    assert 0 < _core.record_pool_bytes() <= 64 << 20
    assert _core.record_pool_bytes() >= (64 << 20) - size


def test_a_diverged_run_keeps_what_it_computed_in_reused_memory(ctrl: Any) -> None:
    """A run that stops early reports only its recorded points, even in a buffer that held a
    longer run's."""
    _run(ctrl, False)  # freed at once: its buffers are in the pool
    x0 = np.array(ppr_rs.PAPER_X0, dtype=np.float64)
    x0[7] = 1e3
    res = ppr_rs.simulate(ctrl, x0, T_CONT, DT, state_bound=1e3)
    assert res.status == "diverged"
    n = len(res.t)
    assert n < round(T_CONT / DT) + 1
    assert res.q.shape == (n, 4) and np.isfinite(res.q).all()
    assert np.array_equal(res.t, np.arange(n) * DT)
