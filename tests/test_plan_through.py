"""``plan.through``: a C4 degree-9 spline through waypoints, at rest only at its ends."""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan

P = ppr_rs.RobotParams()
POINTS = np.array([(0.0, 0.0, 0.0), (1.0, 0.5, 1.2), (0.5, 1.0, -0.4), (1.5, 1.5, 0.3)])
TIMES = np.array([1.0, 4.0, 6.5, 10.0])
VELOCITIES = np.array([(0.2, 0.1, -0.3), (0.0, 0.4, 0.5)])


def _plans() -> list[ppr_rs.Trajectory]:
    return [plan.through(POINTS, TIMES), plan.through(POINTS, TIMES, velocities=VELOCITIES)]


@pytest.mark.parametrize("vel", [None, VELOCITIES], ids=["free", "velocities"])
def test_passes_through_every_point_at_its_time(vel: Any) -> None:
    traj = plan.through(POINTS, TIMES, velocities=vel)
    assert traj.coeffs.shape == (3, 3, 10)
    np.testing.assert_array_equal(traj.breaks, TIMES)
    np.testing.assert_allclose(traj(TIMES), POINTS, rtol=0, atol=1e-12)
    if vel is not None:
        np.testing.assert_allclose(traj.eval(TIMES[1:-1], order=1)[:, 1], vel, rtol=0, atol=1e-11)


def _segment_derivs(traj: ppr_rs.Trajectory, k: int, g: float) -> np.ndarray:
    """Derivatives 0..4 (5, 3) of segment ``k``'s own polynomial at normalised time ``g``."""
    h = traj.breaks[k + 1] - traj.breaks[k]
    c = traj.coeffs[k]  # (3, ncoef)
    out = np.zeros((5, 3))
    for d in range(5):
        for j in range(d, c.shape[1]):
            out[d] += math.perm(j, d) * c[:, j] * g ** (j - d) / h**d
    return out


@pytest.mark.parametrize("idx", [0, 1], ids=["free", "velocities"])
def test_derivatives_0_to_4_continuous_at_every_break(idx: int) -> None:
    traj = _plans()[idx]
    nseg = traj.breaks.size - 1
    at_rest_start = np.vstack([traj.start, np.zeros((4, 3))])
    at_rest_goal = np.vstack([traj.goal, np.zeros((4, 3))])
    lefts = [at_rest_start] + [_segment_derivs(traj, k, 1.0) for k in range(nseg)]
    rights = [_segment_derivs(traj, k, 0.0) for k in range(nseg)] + [at_rest_goal]
    scale = np.max(np.abs(traj.eval(np.linspace(TIMES[0], TIMES[-1], 400), order=4)), axis=0)
    for tk, left, right in zip(traj.breaks, lefts, rights, strict=True):
        assert np.all(np.abs(left - right) <= 1e-10 * (scale + 1.0)), (tk, left - right)


@pytest.mark.parametrize("idx", [0, 1], ids=["free", "velocities"])
def test_at_rest_at_first_and_last_point(idx: int) -> None:
    traj = _plans()[idx]
    for tk, point in ((TIMES[0], POINTS[0]), (TIMES[-1], POINTS[-1])):
        d = traj.eval(tk, order=4)
        np.testing.assert_allclose(d[0], point, atol=1e-12)
        assert np.max(np.abs(d[1:])) <= 1e-9
    # ... and the start and goal it holds are the end points.
    np.testing.assert_array_equal(traj.start, POINTS[0])
    np.testing.assert_array_equal(traj.goal, POINTS[-1])
    # It does not stop in between (the difference from plan.waypoints).
    assert np.linalg.norm(traj.eval(TIMES[1], order=1)[1]) > 0.05


def test_agrees_with_scipy_spline_evaluation() -> None:
    interpolate = pytest.importorskip("scipy.interpolate")
    rest = [(j, np.zeros(3)) for j in (1, 2, 3, 4)]
    spl = interpolate.make_interp_spline(TIMES, POINTS, k=9, bc_type=(rest, rest))
    traj = plan.through(POINTS, TIMES)
    t = np.linspace(TIMES[0], TIMES[-1] - 1e-9, 997)
    d = traj.eval(t, order=4)
    for j in range(5):
        ref = spl(t, nu=j)
        scale = np.max(np.abs(ref)) + 1.0
        np.testing.assert_allclose(d[:, j], ref, rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize("idx", [0, 1], ids=["free", "velocities"])
@pytest.mark.parametrize("ctrl_kind", ["pbc", "flatness"])
def test_exact_tracking_from_matched_initial_conditions(idx: int, ctrl_kind: str) -> None:
    traj = _plans()[idx]
    ctrl: Any = (
        ppr_rs.PassivityController(P, traj)
        if ctrl_kind == "pbc"
        else ppr_rs.FlatnessController(P, traj)
    )
    res = ppr_rs.simulate(ctrl, x0="matched", t_final=TIMES[-1] + 1.0, dt=1e-3)
    assert res.status == "ok"
    assert np.max(np.abs(res.flat_error)) <= 1e-8
    assert np.ptp(res.q_ref[:, 0]) > 1.0 and np.ptp(res.q_ref[:, 3]) > 1.0


def test_two_points_is_a_rest_to_rest_step() -> None:
    traj = plan.through([(0, 0, 0), (1, 2, 3)], [0.0, 2.0])
    assert plan.through([(0, 0, 0), (1, 2, 3)], [0.0, 2.0], velocities=[]) == traj
    assert traj.coeffs.shape == (1, 3, 10)
    np.testing.assert_allclose(traj(1.0), [0.5, 1.0, 1.5], atol=1e-12)  # symmetric step
    # The unique degree-9 rest-to-rest step is the symmetric profile.
    ref = plan.rest_to_rest((0, 0, 0), (1, 2, 3), 0.0, 2.0, profile="symmetric")
    t = np.linspace(-0.5, 2.5, 301)
    np.testing.assert_allclose(traj.eval(t), ref.eval(t), atol=1e-10)


BAD: list[tuple[str, dict[str, Any], type[Exception], str]] = [
    ("one-point", {"points": [(0, 0, 0)], "times": [0.0]}, ValueError, "points"),
    ("no-points", {"points": np.zeros((0, 3)), "times": []}, ValueError, "points"),
    ("wrong-width", {"points": [(0, 0), (1, 1)], "times": [0, 1]}, ValueError, "points"),
    ("1-d-points", {"points": [0, 1, 2], "times": [0, 1, 2]}, ValueError, "points"),
    ("nan-point", {"points": [(0, 0, math.nan), (1, 1, 1)], "times": [0, 1]}, ValueError, "points"),
    ("inf-point", {"points": [(0, 0, 0), (math.inf, 1, 1)], "times": [0, 1]}, ValueError, "points"),
    ("text-points", {"points": "abc", "times": [0, 1]}, TypeError, "points"),
    ("unsorted", {"points": POINTS, "times": [0, 2, 1, 3]}, ValueError, "times"),
    ("repeated", {"points": POINTS, "times": [0, 1, 1, 3]}, ValueError, "times"),
    ("nan-time", {"points": POINTS, "times": [0, 1, math.nan, 3]}, ValueError, "times"),
    ("short-times", {"points": POINTS, "times": [0, 1, 2]}, ValueError, "times"),
    ("text-times", {"points": POINTS, "times": None}, TypeError, "times"),
    ("bool-times", {"points": POINTS[:2], "times": [False, True]}, TypeError, "times"),
    (
        "velocity-shape",
        {"points": POINTS, "times": TIMES, "velocities": np.zeros((4, 3))},
        ValueError,
        "velocities",
    ),
    (
        "velocity-nan",
        {"points": POINTS, "times": TIMES, "velocities": [(0, 0, 0), (0, math.nan, 0)]},
        ValueError,
        "velocities",
    ),
    (
        "velocity-text",
        {"points": POINTS, "times": TIMES, "velocities": "fast"},
        TypeError,
        "velocities",
    ),
]


@pytest.mark.parametrize(("label", "kwargs", "exc", "name"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_the_argument(
    label: str, kwargs: dict[str, Any], exc: type[Exception], name: str
) -> None:
    points = kwargs.pop("points")
    times = kwargs.pop("times")
    with pytest.raises(exc, match=name):
        plan.through(points, times, **kwargs)


def test_without_scipy_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "scipy", None)
    monkeypatch.setitem(sys.modules, "scipy.interpolate", None)
    with pytest.raises(ImportError, match=r"ppr_rs\[mc\]"):
        plan.through(POINTS, TIMES)


# ---------------------------------------------------------------------- scenario files
THROUGH_TOML = """
x0 = "matched"
t_final = 12.0
[plan]
kind = "through"
points = [[0.0, 0.0, 0.0], [1.0, 0.5, 1.2], [0.5, 1.0, -0.4], [1.5, 1.5, 0.3]]
times = [1.0, 4.0, 6.5, 10.0]
{extra}
[controllers.flatness]
"""


def _scenario(extra: str = "") -> Any:
    from ppr_rs.scenario import Scenario, tomllib

    return Scenario.from_dict(tomllib.loads(THROUGH_TOML.format(extra=extra)))


@pytest.mark.parametrize(
    ("extra", "vel"),
    [("", None), ("velocities = [[0.2, 0.1, -0.3], [0.0, 0.4, 0.5]]", VELOCITIES)],
    ids=["free", "velocities"],
)
def test_scenario_plan_kind_through(extra: str, vel: Any) -> None:
    from ppr_rs.scenario import Scenario, ThroughPlan

    scen = _scenario(extra)
    assert isinstance(scen.plan, ThroughPlan)
    assert scen.trajectory() == plan.through(POINTS, TIMES, velocities=vel)
    assert Scenario.from_dict(scen.to_dict()) == scen
    res = scen.run()["flatness"]
    assert np.max(np.abs(res.flat_error)) <= 1e-8


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ("velocities = [[0.0, 0.0, 0.0]]", "plan.velocities: expected an array of 2 rates"),
        ("velocities = [[0.0, 0.0], [0.0, 0.0, 0.0]]", r"plan.velocities\[0\]"),
        ("velocities = 3", "plan.velocities"),
        ("profile = 'paper'", "profile"),
        ("t0 = 1.0", "t0"),
    ],
)
def test_scenario_through_bad_keys_are_named(extra: str, match: str) -> None:
    from ppr_rs.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=match):
        _scenario(extra)


def test_scenario_through_times_must_increase() -> None:
    from ppr_rs.scenario import Scenario, ScenarioError, tomllib

    data = tomllib.loads(THROUGH_TOML.format(extra=""))
    data["plan"]["times"] = [1.0, 4.0, 4.0, 10.0]
    with pytest.raises(ScenarioError, match=r"plan.times\[2\]"):
        Scenario.from_dict(data)
