"""Monte-Carlo and batch divergence: non-finite is divergence whatever ``state_bound`` (an
infinite one included), the kept prefix of a diverged sample is finite in every recorded array,
and ``summary()`` says what it leaves out."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import metrics as mmetrics
from ppr_rs.sim import core_controller

NOMINAL = ppr_rs.RobotParams()
TRAJ = ppr_rs.plan.rest_to_rest(t0=0.0, t1=1.0)
T_FINAL = 1.0
DT = 1e-3
# Initial theta2 rates from harmless to absurd (finite, valid) values.
RATES = (0.0, 1e50, 1e100, 1e150, 1e200, 1e300)


def controllers(params: ppr_rs.RobotParams = NOMINAL) -> list[Any]:
    return [ppr_rs.PassivityController(params, TRAJ), ppr_rs.FlatnessController(params, TRAJ)]


def rate_table() -> np.ndarray:
    x0 = np.tile(np.array(ppr_rs.PAPER_X0), (len(RATES), 1))
    x0[:, 7] = RATES
    return x0


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def assert_finite_prefixes(mc: ppr_rs.MCResult) -> None:
    """Every recorded array is finite before a sample diverged and NaN from then on."""
    tr = mc.trajectories
    assert tr is not None
    assert np.all(np.isfinite(tr.t)) and np.all(np.isfinite(tr.q_ref))
    for i in range(mc.n):
        td = mc.metrics["t_diverged"][i]
        kept = tr.t < td if mc.diverged[i] else np.ones(tr.t.shape, dtype=bool)
        for name in ("q", "qdot", "u"):
            arr = getattr(tr, name)[i]
            assert np.all(np.isfinite(arr[kept])), (i, name)
            assert np.all(np.isnan(arr[~kept])), (i, name)


@pytest.mark.parametrize("bound", [math.inf, 1e300, 1e6])
@pytest.mark.parametrize("kind", [0, 1])
def test_absurd_rates_diverge_with_finite_prefixes(bound: float, kind: int) -> None:
    ctrl = controllers()[kind]
    mc = ppr_rs.monte_carlo(
        ctrl,
        n=len(RATES),
        x0=rate_table(),
        t_final=T_FINAL,
        dt=DT,
        state_bound=bound,
        record_every=1,
        threads=2,
        progress=False,
    )
    np.testing.assert_array_equal(mc.diverged, [False, True, True, True, True, True])
    for name in mmetrics.METRIC_NAMES[:6]:
        assert np.all(np.isfinite(mc.metrics[name][~mc.diverged]))
        assert np.all(np.isnan(mc.metrics[name][mc.diverged]))
    assert np.all(np.isfinite(mc.metrics["t_diverged"][mc.diverged]))
    assert_finite_prefixes(mc)
    s = mc.summary()
    assert s["n_diverged"] == 5
    assert all(row["dropped"] == 0 and row["count"] == 1 for row in s["metrics"].values())
    # simulate agrees on when each sample diverged and keeps only finite points.
    for i in range(mc.n):
        res = ppr_rs.simulate(
            ctrl, t_final=T_FINAL, dt=DT, state_bound=bound, **mc.sample_kwargs(i)
        )
        for arr in (res.q, res.qdot, res.u, res.q_ref):
            assert np.all(np.isfinite(arr))
        if mc.diverged[i]:
            assert res.status == "diverged" and res.t_diverged is not None
            assert res.t_diverged == mc.metrics["t_diverged"][i]
            assert mc.trajectories is not None
            assert len(res) == int(np.sum(mc.trajectories.t < res.t_diverged))
        else:
            assert res.status == "ok"


@pytest.mark.parametrize("kind", [0, 1])
def test_extreme_controller_parameters_never_end_ok_with_infinities(kind: int) -> None:
    # A controller whose model has an absurdly soft spring: its law asks for inputs so large
    # that |u|^2 overflows although every number it returns is finite.
    ctrl = controllers(NOMINAL.replace(K=1e-300))[kind]
    mc = ppr_rs.monte_carlo(
        ctrl,
        n=3,
        plant={"M": (4.0, 6.0)},
        t_final=T_FINAL,
        dt=DT,
        state_bound=math.inf,
        record_every=10,
        progress=False,
    )
    assert mc.diverged.all()
    for name in mmetrics.METRIC_NAMES[:6]:
        assert np.all(np.isnan(mc.metrics[name]))
    assert_finite_prefixes(mc)
    assert mc.summary()["n_diverged"] == 3
    res = ppr_rs.simulate(ctrl, t_final=T_FINAL, dt=DT, state_bound=math.inf)
    assert res.status == "diverged"
    assert all(np.all(np.isfinite(a)) for a in (res.q, res.qdot, res.u, res.q_ref))


@pytest.mark.parametrize("kind", [0, 1])
def test_lanes_and_scalar_kernels_agree_on_non_finite_divergence(kind: int) -> None:
    ctrl = controllers()[kind]
    core = core_controller(ctrl)
    plants = np.tile(NOMINAL.as_array(), (len(RATES) + 1, 1))
    plants[-1, 4] = 1e12  # a stiff plant: RK4 at 1 ms blows up without any absurd input
    x0 = np.vstack([rate_table(), np.array(ppr_rs.PAPER_X0)])
    n_steps = round(T_FINAL / DT)
    for bound in (math.inf, 1e300):
        scalar = core.batch(plants, x0, DT, n_steps, bound, 1, None, "scalar")
        lanes = core.batch(plants, x0, DT, n_steps, bound, 2, None, "lanes")
        np.testing.assert_array_equal(bits(scalar), bits(lanes))
        assert np.all(scalar[1:, 6] == 1.0) and scalar[0, 6] == 0.0
        assert np.all(np.isnan(scalar[1:, :6])) and np.all(np.isfinite(scalar[0, :6]))
        # At 1e300 rad/s, |u|^2 overflows at the first grid point: nothing can be kept.
        assert scalar[5, 7] == 0.0


def test_summary_reports_non_finite_values_it_leaves_out() -> None:
    mc = ppr_rs.monte_carlo(controllers()[0], n=4, t_final=0.2, progress=False)
    effort = mc.metrics["effort_l2"].copy()
    effort[1] = math.inf
    rms = mc.metrics["rms_error"].copy()
    rms[2] = math.nan
    bad = dataclasses.replace(mc, metrics={**mc.metrics, "effort_l2": effort, "rms_error": rms})
    s = bad.summary()
    assert s["metrics"]["effort_l2"]["dropped"] == 1 and s["metrics"]["effort_l2"]["count"] == 3
    assert s["metrics"]["rms_error"]["dropped"] == 1
    assert s["metrics"]["max_error"]["dropped"] == 0 and s["metrics"]["max_error"]["count"] == 4
    table = bad.summary_table()
    assert "left out of samples that did not diverge: rms_error 1, effort_l2 1" in table
    assert "Non-finite" not in mc.summary_table()
