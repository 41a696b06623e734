"""``plan.time_scaled``: the same path at the shortest duration that meets the limits."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ppr_rs
from ppr_rs import plan
from ppr_rs._time_scaling import scaled

from strategies import finite

P = ppr_rs.RobotParams()
TURNING = plan.rest_to_rest((0.0, 0.0, 0.0), (1.0, 0.5, 1.5), 2.0, 6.0)
TOUR = plan.through([(0, 0, 0), (1, 0.5, 1.2), (0.5, 1.0, -0.4)], [1.0, 4.0, 7.0])


def _dense_ratios(traj: ppr_rs.Trajectory, limit: Any, max_deflection: float | None) -> np.ndarray:
    """Peak-to-limit ratios on a grid independent of the one the search uses."""
    t = np.linspace(traj.t0, traj.t1, 30011)
    peaks = traj.feedforward(P, t).peaks()
    lims = [*limit, math.inf if max_deflection is None else max_deflection]
    return np.array([peaks[n] / lim for n, lim in zip(("F1", "F2", "T", "phi"), lims, strict=True)])


CASES = [
    ("paper-forces", plan.rest_to_rest(), (0.5, 0.5, 0.1), None),
    ("paper-sped-up", plan.rest_to_rest(), (2.0, 2.0, 1.0), None),
    ("turning-torque", TURNING, (5.0, 5.0, 0.05), None),
    ("turning-deflection", TURNING, (5.0, 5.0, 5.0), 0.02),
    ("tour-forces", TOUR, (0.3, 0.4, math.inf), 0.5),
]


@pytest.mark.parametrize(("label", "traj", "limit", "phimax"), CASES, ids=[c[0] for c in CASES])
def test_result_touches_a_limit_and_respects_all(
    label: str, traj: ppr_rs.Trajectory, limit: Any, phimax: float | None
) -> None:
    out = plan.time_scaled(traj, P, limit, max_deflection=phimax)
    # The same path: start time, coefficients and end points kept, every break scaled alike.
    assert out.t0 == traj.t0
    np.testing.assert_array_equal(out.coeffs, traj.coeffs)
    np.testing.assert_array_equal(out.start, traj.start)
    np.testing.assert_array_equal(out.goal, traj.goal)
    factor = (out.t1 - out.t0) / (traj.t1 - traj.t0)
    np.testing.assert_allclose(out.breaks - out.t0, factor * (traj.breaks - traj.t0), rtol=1e-12)
    ratios = _dense_ratios(out, limit, phimax)
    assert np.max(ratios) <= 1.0 + 1e-6  # respects all (to the grid's resolution)
    assert np.max(ratios) >= 1.0 - 1e-4  # touches one
    # Any shorter duration breaks a limit.
    faster = scaled(out, 0.999)
    assert np.max(_dense_ratios(faster, limit, phimax)) > 1.0
    if label == "paper-sped-up":
        assert out.t1 - out.t0 < traj.t1 - traj.t0


@settings(max_examples=25, deadline=None)
@given(
    start=st.tuples(finite(-2, 2), finite(-2, 2)),
    delta=st.tuples(finite(-2, 2), finite(-2, 2)).filter(lambda d: math.hypot(*d) > 1e-2),
    theta2=finite(-3, 3),
    duration=finite(0.5, 30.0),
    s=finite(0.1, 10.0),
    profile=st.sampled_from(["paper", "symmetric"]),
)
def test_scaling_a_fixed_heading_plan_by_s_scales_peak_forces_by_inverse_square(
    start: tuple[float, float],
    delta: tuple[float, float],
    theta2: float,
    duration: float,
    s: float,
    profile: Any,
) -> None:
    """With theta2 constant, F1 = (M+m) xB'' and F2 = (M+m) yB'' are linear in accelerations."""
    a = (start[0], start[1], theta2)
    b = (start[0] + delta[0], start[1] + delta[1], theta2)
    traj = plan.rest_to_rest(a, b, 1.0, 1.0 + duration, profile=profile)
    slow = scaled(traj, s)
    g = np.linspace(0.0, 1.0, 2001)
    p0 = traj.feedforward(P, traj.t0 + duration * g).peaks()
    p1 = slow.feedforward(P, slow.t0 + s * duration * g).peaks()
    for name in ("F1", "F2"):
        assert p1[name] == pytest.approx(p0[name] / s**2, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("limit", "phimax", "exc", "match"),
    [
        ((0.0, 1.0, 1.0), None, ValueError, r"limit\[0\] \(F1max\) must be > 0"),
        ((1.0, -1.0, 1.0), None, ValueError, r"limit\[1\] \(F2max\)"),
        ((1.0, 1.0, math.nan), None, ValueError, r"limit\[2\] \(Tmax\)"),
        ((1.0, 1.0, 1.0), 0.0, ValueError, "max_deflection must be > 0"),
        ((1.0, 1.0, 1.0), -0.1, ValueError, "max_deflection"),
        ((math.inf, math.inf, math.inf), None, ValueError, "all infinite"),
        ((1.0, 1.0), None, ValueError, "limit must be 3"),
        (5.0, None, TypeError, "limit must be 3"),
        ("abc", None, TypeError, "limit must be 3"),
        ((1.0, "x", 1.0), None, TypeError, r"limit\[1\]"),
        ((1.0, 1.0, 1.0), "big", TypeError, "max_deflection"),
        # Limits no duration within a million times the plan's meets.
        ((1e-16, 1.0, 1.0), None, ValueError, "no duration up to"),
        ((1.0, 1.0, 1.0), 1e-300, ValueError, "no duration up to"),
    ],
)
def test_impossible_or_bad_limits_raise_clearly(
    limit: Any, phimax: Any, exc: type[Exception], match: str
) -> None:
    with pytest.raises(exc, match=match):
        plan.time_scaled(TURNING, P, limit, max_deflection=phimax)


def test_bad_traj_or_params_and_still_plan() -> None:
    with pytest.raises(TypeError, match="traj"):
        plan.time_scaled("plan", P, (1, 1, 1))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="params"):
        plan.time_scaled(TURNING, (5, 0.5, 0.4, 0.2, 2), (1, 1, 1))  # type: ignore[arg-type]
    still = plan.rest_to_rest((1, 1, 1), (1, 1, 1), 0.0, 2.0)
    with pytest.raises(ValueError, match="does not move"):
        plan.time_scaled(still, P, (1, 1, 1))


def test_simulate_report_shows_the_margin_against_the_limits(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    """``ppr-rs simulate`` prints and writes peak/limit for every limit of ``[limits]``."""
    import json
    from pathlib import Path

    from ppr_rs import cli

    example = Path(__file__).resolve().parents[1] / "examples" / "turning_arm.toml"
    out = tmp_path / "out"
    assert cli.main(["simulate", str(example), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    # turning_arm.toml: F1 <= 1 N, T <= 0.5 N m, phi <= 0.2 rad; peaks 0.2640 N, 0.02457 N m, ...
    line = next(ln for ln in text.splitlines() if "peak/limit" in ln)
    report = json.loads((out / "report.json").read_text())
    ff = report["feedforward"]
    assert set(ff["margin"]) == {"F1", "F2", "T", "phi"}
    for k, lim in ff["limits"].items():
        ratio = ff["peaks"][k] / lim
        assert ff["margin"][k] == pytest.approx(ratio, rel=1e-12)
        assert f"{k} {ratio:.3g}" in line
    assert 0.2 < ff["margin"]["F1"] < 0.3
    md = (out / "report.md").read_text()
    assert f"(peak/limit {ff['margin']['T']:.3g})" in md


# ---------------------------------------------------------------------- scenario files
def test_example_scenario_is_timed_to_its_limits() -> None:
    from pathlib import Path

    from ppr_rs.scenario import Scenario, ThroughPlan, TimeScaledPlan, load_scenario

    path = Path(__file__).resolve().parents[1] / "examples" / "through_limits.toml"
    scen = load_scenario(path)
    assert isinstance(scen.plan, TimeScaledPlan)
    assert isinstance(scen.plan.base, ThroughPlan)
    assert scen.plan.kind == "through"
    lim = scen.limits
    assert lim is not None
    traj = scen.trajectory()
    base = scen.plan.base.build()
    assert traj == plan.time_scaled(base, scen.params, (lim.F1, lim.F2, lim.T), lim.phi)
    assert traj.t1 - traj.t0 > base.t1 - base.t0  # the given times ask too much: slowed
    assert traj.t1 < scen.t_final
    assert Scenario.from_dict(scen.to_dict()) == scen
    res = scen.run()
    for r in res.values():  # matched start: the loop follows the scaled plan exactly
        assert np.max(np.abs(r.flat_error)) <= 1e-8


def _limited(extra: str, limits: str) -> Any:
    from ppr_rs.scenario import Scenario, tomllib

    text = f"""
[plan]
kind = "rest_to_rest"
start = [0.0, 0.0, 0.0]
goal = [1.0, 0.5, 1.5]
t0 = 2.0
t1 = 6.0
{extra}
[controllers.pbc]
{limits}
"""
    return Scenario.from_dict(tomllib.loads(text))


def test_time_scale_to_limits_on_any_plan_kind_with_partial_limits() -> None:
    scen = _limited("time_scale_to_limits = true", "[limits]\nT = 0.05")
    traj = scen.trajectory()
    assert traj == plan.time_scaled(TURNING, P, (math.inf, math.inf, 0.05))
    assert scen.feedforward().peaks()["T"] == pytest.approx(0.05, rel=1e-4)
    # false, or absent, leaves the plan as written.
    assert _limited("time_scale_to_limits = false", "[limits]\nT = 0.05").trajectory() == TURNING


@pytest.mark.parametrize(
    ("extra", "limits", "match"),
    [
        ("time_scale_to_limits = true", "", "plan.time_scale_to_limits: needs a \\[limits\\]"),
        ("time_scale_to_limits = 1", "[limits]\nT = 0.05", "expected true or false"),
        ("time_scale_to_limits = true", "[limits]\nphi = 1e-300", "plan: no duration up to"),
    ],
)
def test_time_scale_to_limits_errors_name_the_key(extra: str, limits: str, match: str) -> None:
    from ppr_rs.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=match):
        _limited(extra, limits)


@settings(max_examples=15, deadline=None)
@given(
    goal=st.tuples(finite(-2, 2), finite(-2, 2), finite(-3, 3)),
    duration=finite(0.5, 20.0),
    limit=st.tuples(finite(0.01, 10), finite(0.01, 10), finite(0.001, 1)),
    phimax=st.one_of(st.none(), finite(0.001, 0.5)),
)
def test_any_moving_plan_is_timed_to_touch_its_tightest_limit(
    goal: tuple[float, float, float],
    duration: float,
    limit: tuple[float, float, float],
    phimax: float | None,
) -> None:
    traj = plan.rest_to_rest((0.0, 0.0, 0.0), goal, 1.0, 1.0 + duration)
    if max(traj.feedforward(P).peaks().values()) < 1e-9:
        return  # hypothesis may draw a goal at the start
    out = plan.time_scaled(traj, P, limit, max_deflection=phimax)
    ratios = _dense_ratios(out, limit, phimax)
    assert 1.0 - 1e-4 <= np.max(ratios) <= 1.0 + 1e-6
