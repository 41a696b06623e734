"""``x0`` in ``simulate`` and ``reference.simulate``: 8 numbers, a partial mapping, "matched"."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan
from ppr_rs import reference as ref
from ppr_rs.flatness import matched_state
from ppr_rs.result import SimResult

# A plan of the user's own (not the paper's manoeuvre), moving from t = 0.
TRAJ = plan.rest_to_rest(start=(-0.3, 0.2, 0.1), goal=(0.6, 1.1, 1.3), t0=0.0, t1=3.0)
P = ppr_rs.RobotParams(M=3.0, m=0.8, l=0.5, I=0.15, K=4.0)
NAMES = ("xB", "yB", "theta", "theta2", "xB_dot", "yB_dot", "theta_dot", "theta2_dot")


def _controllers() -> list[ppr_rs.PassivityController | ppr_rs.FlatnessController]:
    return [ppr_rs.PassivityController(P, TRAJ), ppr_rs.FlatnessController(P, TRAJ)]


@pytest.mark.parametrize("ctrl", _controllers(), ids=["pbc", "flatness"])
def test_matched_start_tracks_a_custom_plan_exactly(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController,
) -> None:
    res = ppr_rs.simulate(ctrl, x0="matched", t_final=4.0, dt=1e-3)
    assert res.ok
    np.testing.assert_array_equal(res.x[0], matched_state(TRAJ, P, 0.0))
    # On the plan from the first instant: the error is RK4's rounding, not a transient.
    assert np.max(np.abs(res.flat_error)) < 1e-9
    np.testing.assert_allclose(res.q, res.q_ref, atol=1e-8, rtol=0)
    # The paper's default start is far from this plan: a transient of order 1.
    off = ppr_rs.simulate(ctrl, t_final=4.0, dt=1e-3)
    assert np.max(np.abs(off.flat_error)) > 0.1


@pytest.mark.parametrize("ctrl", _controllers(), ids=["pbc", "flatness"])
def test_reference_accepts_matched_and_agrees_with_the_core(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController,
) -> None:
    a = ref.simulate(ctrl, x0="matched", t_final=0.6, dt=0.01)
    b = ppr_rs.simulate(ctrl, x0="matched", t_final=0.6, dt=0.01)
    assert a.ok and b.ok
    np.testing.assert_array_equal(a.x[0], matched_state(TRAJ, P, 0.0))
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(a.flat_error)) < 1e-7  # RK4 at dt = 0.01


@pytest.mark.parametrize("run", [ppr_rs.simulate, ref.simulate], ids=["simulate", "reference"])
def test_matched_uses_the_controllers_model_not_the_plant(run: Callable[..., SimResult]) -> None:
    # In motion at t = 0, so theta* of (4.2) depends on the model.
    moving = plan.rest_to_rest(start=(-0.3, 0.2, 0.1), goal=(0.6, 1.1, 1.3), t0=-1.0, t1=3.0)
    ctrl = ppr_rs.PassivityController(P, moving)
    plant = P.replace(K=9.0, m=0.3)
    res = run(ctrl, x0="matched", plant=plant, t_final=0.1, dt=0.01)
    np.testing.assert_array_equal(res.x[0], matched_state(moving, P, 0.0))
    assert not np.array_equal(res.x[0], matched_state(moving, plant, 0.0))
    # Without mismatch the PBC tracks that moving plan exactly from there.
    same = run(ctrl, x0="matched", t_final=0.5, dt=0.01)
    assert np.max(np.abs(same.flat_error)) < 1e-7


@pytest.mark.parametrize("run", [ppr_rs.simulate, ref.simulate], ids=["simulate", "reference"])
@pytest.mark.parametrize(
    "given",
    [
        {"xB": 0.1},
        {"theta_dot": -0.3, "theta2": 0.2},
        {name: 0.05 * i for i, name in enumerate(NAMES)},
        {},
    ],
    ids=["one", "two", "all", "none"],
)
def test_mapping_x0_equals_the_explicit_vector(
    run: Callable[..., SimResult], given: dict[str, float]
) -> None:
    ctrl = ppr_rs.PassivityController(P, TRAJ)
    explicit = list(ppr_rs.PAPER_X0)
    for name, value in given.items():
        explicit[NAMES.index(name)] = value
    a = run(ctrl, x0=given, t_final=0.05, dt=0.01)
    b = run(ctrl, x0=explicit, t_final=0.05, dt=0.01)
    assert a == b
    np.testing.assert_array_equal(a.x[0], explicit)


@pytest.mark.parametrize("run", [ppr_rs.simulate, ref.simulate], ids=["simulate", "reference"])
@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("xBdot", "xB_dot"),
        ("yBdot", "yB_dot"),
        ("thetadot", "theta_dot"),
        ("theta2dot", "theta2_dot"),
    ],
)
def test_old_rate_spelling_is_refused_with_the_new_name(
    run: Callable[..., SimResult], old: str, new: str
) -> None:
    ctrl = ppr_rs.PassivityController(P, TRAJ)
    with pytest.raises(ValueError, match=f"'{old}'") as info:
        run(ctrl, x0={old: 0.1}, t_final=0.05, dt=0.01)
    assert f"did you mean '{new}'" in str(info.value)
    for name in NAMES:
        assert f"'{name}'" in str(info.value)


@pytest.mark.parametrize(
    ("x0", "exc", "text"),
    [
        ({"x": 1.0}, ValueError, "expected among"),
        ({"xB": "1.0"}, TypeError, "x0 xB"),
        ({"xB": float("nan")}, ValueError, "x0 xB"),
        ({"xB": 1j}, TypeError, "x0 xB"),
        ({1: 1.0}, TypeError, "x0"),
        ("Matched", TypeError, "x0"),
        ("", TypeError, "x0"),
    ],
)
def test_bad_mapping_or_word(x0: object, exc: type[Exception], text: str) -> None:
    ctrl = ppr_rs.PassivityController(P, TRAJ)
    with pytest.raises(exc, match=text):
        ppr_rs.simulate(ctrl, x0=x0, t_final=0.05, dt=0.01)
