"""Bad input raises ValueError/TypeError naming the field, never a panic; the process stays
usable."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan


@pytest.fixture
def traj() -> ppr_rs.Trajectory:
    return plan.rest_to_rest()


def _still_works(traj: ppr_rs.Trajectory) -> None:
    res = ppr_rs.simulate(ppr_rs.PassivityController(ppr_rs.RobotParams(), traj), t_final=0.1)
    assert res.status == "ok" and len(res) == 101


@pytest.mark.parametrize("field", ["M", "m", "l", "I", "K"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_bad_params_raise_value_error_naming_field(
    field: str, value: float, traj: ppr_rs.Trajectory
) -> None:
    with pytest.raises(ValueError, match=rf"^{field} "):
        ppr_rs.RobotParams(**{field: value})
    _still_works(traj)


@pytest.mark.parametrize("field", ["M", "K"])
def test_non_numeric_params_raise_type_error(field: str) -> None:
    with pytest.raises(TypeError, match=field):
        ppr_rs.RobotParams(**{field: "5"})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=field):
        ppr_rs.RobotParams(**{field: True})


@pytest.mark.parametrize(
    ("kwargs", "exc", "field"),
    [
        ({"dt": 0.0}, ValueError, "dt"),
        ({"dt": -1e-3}, ValueError, "dt"),
        ({"dt": math.nan}, ValueError, "dt"),
        ({"dt": math.inf}, ValueError, "dt"),
        ({"dt": "0.001"}, TypeError, "dt"),
        ({"t_final": 0.0}, ValueError, "t_final"),
        ({"t_final": -5.0}, ValueError, "t_final"),
        ({"t_final": math.nan}, ValueError, "t_final"),
        ({"t_final": 1e12, "dt": 1e-3}, ValueError, "steps"),
        ({"t_final": 1e4, "dt": 1e-5}, ValueError, "record"),
        ({"x0": (0.0,) * 7}, ValueError, "x0"),
        ({"x0": (0.0,) * 9}, ValueError, "x0"),
        ({"x0": (0.0,) * 7 + (math.nan,)}, ValueError, "x0"),
        ({"x0": (0.0,) * 7 + (math.inf,)}, ValueError, "x0"),
        ({"x0": "abcdefgh"}, TypeError, "x0"),
        ({"record_every": 0}, ValueError, "record_every"),
        ({"record_every": -3}, ValueError, "record_every"),
        ({"record_every": 1.5}, TypeError, "record_every"),
        ({"plant": "heavy"}, TypeError, "plant"),
        ({"state_bound": -1.0}, ValueError, "state_bound"),
    ],
)
@pytest.mark.parametrize("kind", ["pbc", "flatness", "reference"])
def test_bad_simulate_arguments(
    kwargs: dict[str, object], exc: type[Exception], field: str, kind: str, traj: ppr_rs.Trajectory
) -> None:
    params = ppr_rs.RobotParams()
    if kind == "flatness":
        ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController = ppr_rs.FlatnessController(
            params, traj
        )
    else:
        ctrl = ppr_rs.PassivityController(params, traj)
    run = ppr_rs.reference.simulate if kind == "reference" else ppr_rs.simulate
    with pytest.raises(exc, match=field):
        run(ctrl, **kwargs)  # type: ignore[arg-type]
    _still_works(traj)


def test_step_cap_refuses_before_allocating(traj: ppr_rs.Trajectory) -> None:
    ctrl = ppr_rs.PassivityController(ppr_rs.RobotParams(), traj)
    # Within the step cap but far beyond the record cap: refused up front, nothing allocated.
    with pytest.raises(ValueError, match="record_every"):
        ppr_rs.simulate(ctrl, t_final=1e5, dt=1e-3)
    # The same horizon decimated is accepted by validation (not run here: too long for a test).
    _still_works(traj)


def test_non_controller_rejected() -> None:
    with pytest.raises(TypeError, match="controller"):
        ppr_rs.simulate("pbc")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("lam", "kv", "field"),
    [
        ((1, 1, 0, 1), (10, 10, 2), "lam"),
        ((1, 1, -1, 1), (10, 10, 2), "lam"),
        ((1, 1, 1, math.nan), (10, 10, 2), "lam"),
        ((1, 1, 1), (10, 10, 2), "lam"),
        ((1, 1, 1, 1), (10, -1, 2), "kv"),
        ((1, 1, 1, 1), (10, 10), "kv"),
        ((1, 1, 1, 1), (10, 10, 2, 0), "kv"),
        ((1, 1, 1, 1), (10, math.inf, 2), "kv"),
    ],
)
def test_bad_pbc_gains(
    lam: tuple[float, ...], kv: tuple[float, ...], field: str, traj: ppr_rs.Trajectory
) -> None:
    with pytest.raises(ValueError, match=field):
        ppr_rs.PassivityController(ppr_rs.RobotParams(), traj, lam=lam, kv=kv)
    _still_works(traj)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"poles": (-2, -2, -2, 1)}, "poles"),
        ({"poles": (-2, -2, -2, 0)}, "poles"),
        ({"poles": (-2, -2, -2)}, "poles"),
        ({"poles": (-1 + 1j, -1 + 1j, -2, -2)}, "conjugate"),
        ({"poles": np.full((2, 4), -2.0)}, "poles"),
        ({"beta": (1, 1, 1, 1)}, "Hurwitz"),
        ({"beta": (-16, 32, 24, 8)}, "Hurwitz"),
        ({"beta": (16, 32, 24)}, "beta"),
        ({"beta": np.full((3, 5), 1.0)}, "beta"),
        ({"beta": (16, 32, 24, math.nan)}, "beta"),
        ({"poles": (-2, -2, -2, -2), "beta": (16, 32, 24, 8)}, "not both"),
        ({"extension0": (0, 0, 0)}, "extension0"),
        ({"extension0": (0, 0, 0, math.nan)}, "extension0"),
    ],
)
def test_bad_flatness_gains(kwargs: dict[str, object], field: str, traj: ppr_rs.Trajectory) -> None:
    with pytest.raises(ValueError, match=field):
        ppr_rs.FlatnessController(ppr_rs.RobotParams(), traj, **kwargs)  # type: ignore[arg-type]
    _still_works(traj)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"t0": 5.0, "t1": 5.0}, "t1"),
        ({"t0": 5.0, "t1": 4.0}, "t1"),
        ({"t0": math.nan}, "t0"),
        ({"t1": math.inf}, "t1"),
        ({"start": (0.0, math.nan, 0.0)}, "start"),
        ({"goal": (0.0, 0.0, math.inf)}, "goal"),
        ({"goal": (0.0, 0.0)}, "goal"),
    ],
)
def test_bad_rest_to_rest(kwargs: dict[str, object], field: str, traj: ppr_rs.Trajectory) -> None:
    with pytest.raises(ValueError, match=field):
        plan.rest_to_rest(**kwargs)  # type: ignore[arg-type]
    _still_works(traj)


def test_bad_waypoints(traj: ppr_rs.Trajectory) -> None:
    with pytest.raises(ValueError, match="times"):
        plan.waypoints([(0, 0, 0), (1, 1, 1)], times=[1.0, 1.0])
    with pytest.raises(ValueError, match="times"):
        plan.waypoints([(0, 0, 0), (1, 1, 1)], times=[1.0])
    with pytest.raises(ValueError, match="points"):
        plan.waypoints([(0, 0, 0), (1, math.nan, 1)], times=[0.0, 1.0])
    with pytest.raises(ValueError, match="points"):
        plan.waypoints([(0, 0, 0)], times=[0.0])
    with pytest.raises(ValueError, match="breaks"):
        ppr_rs.Trajectory(np.array([0.0, 0.0]), np.zeros((1, 3, 10)))
    with pytest.raises(ValueError, match="coeffs"):
        ppr_rs.Trajectory(np.array([0.0, 1.0]), np.zeros((2, 3, 10)))
    _still_works(traj)


def test_core_rejects_bad_arrays_with_value_error() -> None:
    """The compiled functions validate too (never a PanicException)."""
    from ppr_rs import _core

    good = ppr_rs.RobotParams().as_array()
    with pytest.raises(ValueError, match="params"):
        _core.mass_matrix(np.ones(4), np.zeros(4))
    with pytest.raises(ValueError, match="M"):
        _core.mass_matrix(np.array([-1.0, 1, 1, 1, 1]), np.zeros(4))
    with pytest.raises(ValueError, match="q"):
        _core.mass_matrix(good, np.zeros(3))
    with pytest.raises(ValueError, match="flat"):
        _core.theta_d(good, np.zeros((4, 3)))
    tr = plan.rest_to_rest()
    args = (good, tr.breaks, tr.coeffs, tr.start, tr.goal)
    with pytest.raises(ValueError, match="lam"):
        _core.CoreController.pbc(*args, np.array([1.0, 1, 1, 0]), np.ones(3))
    with pytest.raises(ValueError, match="beta"):
        _core.CoreController.flatness(*args, np.ones((3, 4)), np.zeros(4))
    with pytest.raises(ValueError, match="breaks"):
        _core.CoreController.pbc(
            good, np.array([1.0, 0.0]), tr.coeffs, tr.start, tr.goal, np.ones(4), np.ones(3)
        )
    core = _core.CoreController.pbc(*args, np.ones(4), np.ones(3))
    with pytest.raises(ValueError, match="dt"):
        core.simulate(good, np.zeros(8), -1.0, 10, 1, 1e6)
    with pytest.raises(ValueError, match="t_final"):
        core.simulate(good, np.zeros(8), 1e-3, 0, 1, 1e6)
    with pytest.raises(ValueError, match="record_every"):
        core.simulate(good, np.zeros(8), 1e-3, 10, 0, 1e6)
    with pytest.raises(ValueError, match="x0"):
        core.simulate(good, np.full(8, np.nan), 1e-3, 10, 1, 1e6)
    with pytest.raises(ValueError, match="z"):
        core.control(0.0, np.zeros(12))
    with pytest.raises(ValueError, match="plant"):
        core.batch(np.ones((2, 4)), np.zeros((2, 8)), 1e-3, 10, 1e6, 1)
    with pytest.raises(ValueError, match="threads"):
        core.batch(np.ones((2, 5)), np.zeros((2, 8)), 1e-3, 10, 1e6, 0)
    with pytest.raises(ValueError, match="disturbance"):
        core.simulate(good, np.zeros(8), 1e-3, 10, 1, 1e6, np.zeros(5))
    assert core.simulate(good, np.zeros(8), 1e-3, 10, 1, 1e6)["status"] == "ok"


def test_trajectory_survives_pickling_read_only() -> None:
    import pickle

    traj = plan.waypoints([(0, 0, 0), (1, 0.5, 1.0), (0.2, 0.1, -0.5)], times=[0.0, 1.0, 2.5])
    copy = pickle.loads(pickle.dumps(traj))
    for name in ("breaks", "coeffs", "start", "goal"):
        arr = getattr(copy, name)
        np.testing.assert_array_equal(arr, getattr(traj, name))
        assert not arr.flags.writeable
    np.testing.assert_array_equal(
        copy.eval(np.linspace(-1, 3, 9)), traj.eval(np.linspace(-1, 3, 9))
    )
