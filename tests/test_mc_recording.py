"""Recorded Monte-Carlo runs (``record_every``) and the job record: results never depend on
chunking, threads or executor, bitwise, trajectories included."""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import multiprocessing
import pickle
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import metrics as mmetrics
from ppr_rs.monte_carlo import MCResult

NOMINAL = ppr_rs.RobotParams()
TRAJ = ppr_rs.plan.rest_to_rest(start=(0.5, 0.5, 0.3), goal=(0.7, 0.6, 0.8), t0=0.05, t1=0.3)
T_FINAL = 0.4
PLANT = {"M": (4.0, 6.0), "K": (1.5, 2.5)}
X0 = {"xB": (0.4, 0.6), "theta_dot": (-0.2, 0.2)}
DIST = {"step_T": (-0.1, 0.1), "step_time_T": (0.05, 0.3)}


@pytest.fixture(scope="module", params=["pbc", "flatness"])
def ctrl(request: pytest.FixtureRequest) -> Any:
    if request.param == "pbc":
        return ppr_rs.PassivityController(NOMINAL, TRAJ)
    return ppr_rs.FlatnessController(NOMINAL, TRAJ)


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def run(ctrl: Any, n: int, record_every: int | None, **kw: Any) -> MCResult:
    x0 = kw.pop("x0", X0)
    return ppr_rs.monte_carlo(
        ctrl,
        n,
        seed=5,
        plant=PLANT,
        x0=x0,
        disturbance=DIST,
        t_final=T_FINAL,
        record_every=record_every,
        progress=False,
        **kw,
    )


def assert_bitwise(a: MCResult, b: MCResult) -> None:
    for name in mmetrics.METRIC_NAMES:
        np.testing.assert_array_equal(bits(a.metrics[name]), bits(b.metrics[name]), err_msg=name)
    np.testing.assert_array_equal(bits(a.x0), bits(b.x0))
    assert (a.trajectories is None) == (b.trajectories is None)
    if a.trajectories is not None and b.trajectories is not None:
        for name in ("t", "q", "qdot", "u", "q_ref"):
            x, y = getattr(a.trajectories, name), getattr(b.trajectories, name)
            assert x.shape == y.shape, name
            np.testing.assert_array_equal(bits(x), bits(y), err_msg=name)


@pytest.mark.parametrize("n", [1, 5, 13])
@pytest.mark.parametrize("record_every", [1, 7, 50, 400, 10**6])
def test_recorded_runs_do_not_depend_on_chunks_or_threads(
    ctrl: Any, n: int, record_every: int
) -> None:
    # Sample 2 starts with an absurd rate and diverges: its NaN tail must not move either.
    x0 = np.tile(np.array(ppr_rs.PAPER_X0), (n, 1))
    x0[:, 0] += np.linspace(0.0, 0.1, n)
    if n > 2:
        x0[2, 7] = 1e7
    ref = run(ctrl, n, record_every, x0=x0, threads=1, chunk_size=n)
    assert ref.trajectories is not None
    assert ref.trajectories.q.shape == (n, 400 // record_every + 1, 4)
    for threads in (1, 2):
        for chunk in (1, 2, 3, 4, 5, 8, None):
            if chunk is not None and chunk >= n and threads == 1:
                continue
            assert_bitwise(
                ref, run(ctrl, n, record_every, x0=x0, threads=threads, chunk_size=chunk)
            )
    plain = run(ctrl, n, None, x0=x0, threads=2, chunk_size=2)
    for name in mmetrics.METRIC_NAMES:
        np.testing.assert_array_equal(bits(plain.metrics[name]), bits(ref.metrics[name]))


def test_recorded_runs_on_executors(ctrl: Any) -> None:
    ref = run(ctrl, 11, 20, threads=1, chunk_size=11)
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        for chunk in (1, 3, 4, None):
            assert_bitwise(ref, run(ctrl, 11, 20, executor=ex, chunk_size=chunk))
    mp = multiprocessing.get_context("spawn")  # no fork of a process that ran rayon threads
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=mp) as ex:
        for chunk in (2, 5, None):
            assert_bitwise(ref, run(ctrl, 11, 20, executor=ex, chunk_size=chunk))


def test_the_issue_example_runs() -> None:
    pbc = ppr_rs.PassivityController(NOMINAL, ppr_rs.plan.rest_to_rest())
    one = ppr_rs.monte_carlo(pbc, n=20, t_final=1.0, record_every=50, progress=False)
    many = ppr_rs.monte_carlo(pbc, n=20, t_final=1.0, record_every=50, chunk_size=4, progress=False)
    assert_bitwise(one, many)
    assert many.trajectories is not None and many.trajectories.t.shape == (21,)
    assert not many.trajectories.q.flags.writeable


def test_job_record_is_frozen_picklable_and_sliceable(ctrl: Any) -> None:
    from ppr_rs.monte_carlo import MCJob, RunSettings, SampleTables, run_job

    mc = run(ctrl, 6, None, threads=1)
    tables = SampleTables(mc.plant, mc.x0, mc.disturbance)
    job = MCJob(ctrl, tables, RunSettings(mc.dt, mc.n_steps, mc.state_bound, threads=1))
    assert job.n == 6 and len(job.samples) == 6
    with pytest.raises(dataclasses.FrozenInstanceError):
        job.settings = RunSettings(1e-3, 10, 1e6)  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        job.settings.dt = 1.0  # type: ignore[misc]
    part = job.rows(2, 5)
    assert part.n == 3 and part.settings is job.settings
    assert np.shares_memory(part.samples.plant, job.samples.plant)
    out = pickle.loads(pickle.dumps(run_job))(pickle.loads(pickle.dumps(part)))
    np.testing.assert_array_equal(bits(out[:, 0]), bits(mc.metrics["rms_error"][2:5]))
    assert RunSettings(1e-3, 100, 1e6, record_every=30).n_records == 4
    assert RunSettings(1e-3, 100, 1e6).n_records is None
    # The tables a run returns are the job's, read-only.
    assert not mc.plant.flags.writeable and not mc.x0.flags.writeable
    assert math.isfinite(mc.metrics["rms_error"][0])
