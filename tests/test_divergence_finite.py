"""Non-finite always means diverged, whatever ``state_bound``; a diverged run keeps a finite
prefix of every recorded array; the reference reports divergence where the core does (never a
math error)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan
from ppr_rs import reference as ref
from ppr_rs.result import SimResult, SimulationDiverged

RUNS = [ppr_rs.simulate, ref.simulate]
RUN_IDS = ["simulate", "reference"]
TRAJ = plan.rest_to_rest()


def _arrays(res: SimResult) -> list[np.ndarray]:
    out = [res.t, res.q, res.qdot, res.u, res.q_ref]
    return out + ([] if res.extension is None else [res.extension])


def _assert_diverged_finite(res: SimResult) -> None:
    assert res.status == "diverged" and not res.ok
    assert res.t_diverged is not None and math.isfinite(res.t_diverged)
    for a in _arrays(res):
        assert a.shape[0] == len(res) and np.all(np.isfinite(a))
    np.testing.assert_array_equal(res.t, np.arange(len(res)) * res.dt * res.record_every)


def _coasting() -> ppr_rs.PassivityController:
    """No damping and almost no stiffness of the error: started at 1.7e308 m/s the base reaches
    +inf in one step of 1 s, without a NaN (inf passes a check |z| <= inf). Lambda is small
    enough that the first input's square, which the metrics take, stays finite."""
    return ppr_rs.PassivityController(ppr_rs.RobotParams(), TRAJ, lam=(1e-160,) * 4, kv=(0, 0, 0))


COAST_X0 = (0.0, 0.0, 0.0, 0.0, 1.7e308, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("run", RUNS, ids=RUN_IDS)
def test_infinite_state_is_diverged_whatever_the_bound(run: Callable[..., SimResult]) -> None:
    res = run(_coasting(), x0=COAST_X0, t_final=8.0, dt=1.0, state_bound=math.inf)
    _assert_diverged_finite(res)
    assert res.t_diverged == 1.0 and len(res) == 1  # the first step's result is +inf


def test_core_finds_the_non_finite_step_between_records() -> None:
    # Only the core's own loop sees the state between records.
    res = ppr_rs.simulate(
        _coasting(), x0=COAST_X0, t_final=8.0, dt=1.0, state_bound=math.inf, record_every=2
    )
    _assert_diverged_finite(res)
    assert res.t_diverged == 1.0


def test_reference_finds_the_non_finite_step_between_records() -> None:
    res = ref.simulate(
        _coasting(), x0=COAST_X0, t_final=8.0, dt=1.0, state_bound=math.inf, record_every=2
    )
    _assert_diverged_finite(res)
    assert res.t_diverged == 1.0 and len(res) == 1


@pytest.mark.parametrize("run", RUNS, ids=RUN_IDS)
@pytest.mark.parametrize("kind", ["pbc", "flatness"])
@pytest.mark.parametrize("bound", [math.inf, 1e6])
def test_extreme_valid_params_keep_a_finite_prefix(
    run: Callable[..., SimResult], kind: str, bound: float
) -> None:
    # K = 1e-320 is finite and positive, but m l / K overflows: theta* of (4.2) and the input
    # are not finite from the first instant.
    p = ppr_rs.RobotParams(K=1e-320)
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController = (
        ppr_rs.PassivityController(p, TRAJ) if kind == "pbc" else ppr_rs.FlatnessController(p, TRAJ)
    )
    res = run(ctrl, t_final=0.5, dt=0.01, state_bound=bound)
    _assert_diverged_finite(res)
    assert res.t_diverged == 0.0 and len(res) == 0


@pytest.mark.parametrize("kind", ["pbc", "flatness"])
def test_extreme_params_strict_raises_with_the_finite_prefix(kind: str) -> None:
    p = ppr_rs.RobotParams(K=1e-320)
    ctrl = (
        ppr_rs.PassivityController(p, TRAJ) if kind == "pbc" else ppr_rs.FlatnessController(p, TRAJ)
    )
    with pytest.raises(SimulationDiverged) as info:
        ppr_rs.simulate(ctrl, t_final=0.5, dt=0.01, state_bound=math.inf, strict=True)
    _assert_diverged_finite(info.value.result)


def _unstable() -> ppr_rs.PassivityController:
    """Damping far beyond RK4's stability at dt = 0.01: |s| grows each step until it overflows."""
    return ppr_rs.PassivityController(ppr_rs.RobotParams(), TRAJ, kv=(2000.0, 2000.0, 2.0))


@pytest.mark.parametrize("bound", [math.inf, 1e300, 1e6])
@pytest.mark.parametrize("every", [1, 3])
def test_reference_agrees_with_the_core_on_divergence(bound: float, every: int) -> None:
    kw = {"t_final": 2.0, "dt": 0.01, "state_bound": bound, "record_every": every}
    core = ppr_rs.simulate(_unstable(), **kw)  # type: ignore[arg-type]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow warning must not escape either
        with np.errstate(all="raise"):  # nor a FloatingPointError
            mine = ref.simulate(_unstable(), **kw)  # type: ignore[arg-type]
    _assert_diverged_finite(core)
    _assert_diverged_finite(mine)
    assert mine.t_diverged == core.t_diverged
    assert len(mine) == len(core)
    # The records agree while the run is well-conditioned; past that the growth amplifies the
    # two implementations' rounding differences.
    calm = np.max(np.abs(core.x), axis=1) < 1e3
    assert calm.sum() >= 2
    np.testing.assert_allclose(mine.x[calm], core.x[calm], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("run", RUNS, ids=RUN_IDS)
def test_overflowing_gains_are_divergence_not_an_exception(run: Callable[..., SimResult]) -> None:
    big = ppr_rs.PassivityController(ppr_rs.RobotParams(), TRAJ, lam=(1e200,) * 4, kv=(1e300,) * 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            res = run(big, t_final=0.05, dt=0.01, state_bound=math.inf)
    _assert_diverged_finite(res)


def test_step_disturbance_on_a_grid_time_agrees_with_the_core() -> None:
    # 220 * 0.005 is 1.1 exactly but 219 * 0.005 + 0.005 is not: both implementations must time
    # RK4's last stage of step k at (k + 1) dt, or a step at t = 1.1 switches on a stage apart.
    dist = ppr_rs.Disturbance(step=(0.0, 0.5, 0.0), step_time=(0.0, 1.1, 0.0))
    ctrl = ppr_rs.PassivityController(ppr_rs.RobotParams(), TRAJ)
    kw = {"t_final": 1.5, "dt": 5e-3, "disturbance": dist}
    core = ppr_rs.simulate(ctrl, **kw)  # type: ignore[arg-type]
    mine = ref.simulate(ctrl, **kw)  # type: ignore[arg-type]
    np.testing.assert_allclose(mine.x, core.x, rtol=0, atol=1e-9)
