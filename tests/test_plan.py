"""The rest-to-rest steps: the paper's degree-10 step (the default) and the symmetric degree 9."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from numpy.polynomial import Polynomial

import ppr_rs
from ppr_rs import plan

G = Polynomial([0.0, 1.0])  # g
ONE = Polynomial([1.0])

PAPER = Polynomial(plan.PAPER_STEP)
SYMMETRIC = Polynomial(plan.SYMMETRIC_STEP)


def same_polynomial(a: Polynomial, b: Polynomial) -> bool:
    """Exactly equal coefficients (integers in floating point: every operation here is exact)."""
    n = max(a.coef.size, b.coef.size)
    ca, cb = np.zeros(n), np.zeros(n)
    ca[: a.coef.size], cb[: b.coef.size] = a.coef, b.coef
    return bool(np.array_equal(ca, cb))


def test_paper_step_is_the_papers_printed_coefficients_with_alternating_signs() -> None:
    r = [252, 1050, 1800, 1575, 700, 126]
    restored = G**5 * sum(((-1) ** j * r[j]) * G**j for j in range(6))
    assert same_polynomial(PAPER, restored)
    assert PAPER.degree() == 10
    assert plan.PAPER_STEP.tolist()[5:] == [252.0, -1050.0, 1800.0, -1575.0, 700.0, -126.0]


def test_paper_step_values_and_derivative() -> None:
    assert PAPER(0.0) == 0.0 and PAPER(1.0) == 1.0
    assert same_polynomial(PAPER.deriv(), 1260 * G**4 * (ONE - G) ** 5)
    for k in range(1, 5):  # four vanishing derivatives at both ends
        assert PAPER.deriv(k)(0.0) == 0.0 and PAPER.deriv(k)(1.0) == 0.0
    assert PAPER.deriv(5)(1.0) == 0.0 and PAPER.deriv(5)(0.0) != 0.0  # and a fifth at the end
    assert PAPER(0.5) == 319 / 512


def test_symmetric_step_values_and_derivative() -> None:
    assert same_polynomial(SYMMETRIC, 126 * G**5 - 420 * G**6 + 540 * G**7 - 315 * G**8 + 70 * G**9)
    assert SYMMETRIC(0.0) == 0.0 and SYMMETRIC(1.0) == 1.0 and SYMMETRIC(0.5) == 0.5
    assert same_polynomial(SYMMETRIC.deriv(), 630 * G**4 * (ONE - G) ** 4)
    for k in range(1, 5):
        assert SYMMETRIC.deriv(k)(0.0) == 0.0 and SYMMETRIC.deriv(k)(1.0) == 0.0
    assert SYMMETRIC.deriv(5)(0.0) != 0.0 and SYMMETRIC.deriv(5)(1.0) != 0.0


def test_steps_are_immutable_constants_and_rest_step_is_the_default() -> None:
    assert plan.REST_STEP is plan.PAPER_STEP
    assert plan.PROFILES == {"paper": plan.PAPER_STEP, "symmetric": plan.SYMMETRIC_STEP}
    for step in (plan.PAPER_STEP, plan.SYMMETRIC_STEP):
        with pytest.raises(ValueError):
            step[5] = 0.0
        with pytest.raises(ValueError):
            step.setflags(write=True)


@pytest.mark.parametrize(
    ("profile", "step"),
    [(None, plan.PAPER_STEP), ("paper", plan.PAPER_STEP), ("symmetric", plan.SYMMETRIC_STEP)],
)
def test_rest_to_rest_uses_the_profile_step(profile: str | None, step: np.ndarray) -> None:
    a, b = np.array([0.5, -0.25, 0.7]), np.array([1.5, 1.25, -0.3])
    kw = {} if profile is None else {"profile": profile}
    tr = plan.rest_to_rest(a, b, 10.0, 30.0, **kw)
    want = a[:, None] * np.eye(1, step.size)[0] + (b - a)[:, None] * step
    np.testing.assert_array_equal(tr.coeffs[0], want)
    poly = Polynomial(step)
    for t in (10.0, 13.7, 20.0, 29.2):
        g = (t - 10.0) / 20.0
        got = tr.eval(t, order=1)
        np.testing.assert_allclose(got[0], a + (b - a) * poly(g), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(got[1], (b - a) * poly.deriv()(g) / 20.0, atol=1e-12)
    np.testing.assert_array_equal(tr.eval(9.0, 4), np.vstack([a, np.zeros((4, 3))]))
    np.testing.assert_array_equal(tr.eval(30.0, 4), np.vstack([b, np.zeros((4, 3))]))


@pytest.mark.parametrize("profile", ["paper", "symmetric"])
def test_waypoints_take_the_same_profile(profile: str) -> None:
    pts = [(0.0, 0.0, 0.0), (1.0, 2.0, 0.5), (-1.0, 0.0, 1.0)]
    tour = plan.waypoints(pts, [0.0, 1.0, 3.0], profile=profile)  # type: ignore[arg-type]
    for k in range(2):
        leg = plan.rest_to_rest(
            pts[k], pts[k + 1], [0.0, 1.0, 3.0][k], [0.0, 1.0, 3.0][k + 1], profile=profile
        )  # type: ignore[arg-type]
        np.testing.assert_array_equal(tour.coeffs[k], leg.coeffs[0])
    assert plan.waypoints(pts, [0.0, 1.0, 3.0]) == plan.waypoints(pts, [0, 1, 3], profile="paper")


def test_unknown_profile_is_refused_naming_profile() -> None:
    for call in (
        lambda p: plan.rest_to_rest(profile=p),
        lambda p: plan.waypoints([(0, 0, 0), (1, 1, 1)], [0, 1], profile=p),
    ):
        for bad in ("Paper", "degree9", ""):
            with pytest.raises(ValueError, match="profile") as exc:
                call(bad)
            assert "paper" in str(exc.value) and "symmetric" in str(exc.value)
        for bad_type in (None, 1, ["paper"], plan.PAPER_STEP):
            with pytest.raises(TypeError, match="profile"):
                call(bad_type)


def test_default_plan_tracks_and_ends_at_rest() -> None:
    """Behaviour on the default (paper) step: from the plan's own start both controllers end on
    the goal at rest, and the flatness map of the paper scenario has no deflection."""
    tr = plan.rest_to_rest(t0=1.0, t1=4.0)
    p = ppr_rs.RobotParams()
    x0 = np.concatenate([tr.eval(0.0, 0)[0][[0, 1, 2, 2]], np.zeros(4)])
    goal = np.array([1.5, 1.5, math.pi / 4, math.pi / 4])
    for ctrl in (ppr_rs.PassivityController(p, tr), ppr_rs.FlatnessController(p, tr)):
        res = ppr_rs.simulate(ctrl, x0=x0, t_final=6.0, dt=1e-3)
        assert res.status == "ok"
        np.testing.assert_allclose(res.q[-1], goal, atol=1e-9)
        np.testing.assert_allclose(res.qdot[-1], 0.0, atol=1e-9)
    ff = tr.feedforward(p)
    assert ff.peaks()["phi"] < 1e-12 and ff.peaks()["T"] < 1e-9


def test_trajectory_is_an_immutable_value() -> None:
    a = plan.rest_to_rest()
    b = plan.rest_to_rest(start=[0.5, 0.5, math.pi / 4])
    assert a == b and hash(a) == hash(b) and a is not b
    assert a != plan.rest_to_rest(profile="symmetric")
    assert a != plan.rest_to_rest(t1=31.0)
    c = pickle.loads(pickle.dumps(a))
    assert c == a
    for arr in (a.breaks, a.coeffs, a.start, a.goal, c.coeffs):
        with pytest.raises(ValueError):
            arr.setflags(write=True)
    with pytest.raises(AttributeError):
        a.breaks = np.array([0.0, 1.0])  # type: ignore[misc]
    assert "t0=10.0" in repr(a) and "ncoef=11" in repr(a)


def test_eval_is_bitwise_the_rust_core() -> None:
    """The Python evaluator rounds in the order of the Rust core's tables."""
    rng = np.random.default_rng(7)
    for profile in ("paper", "symmetric"):
        for _ in range(30):
            a, b = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
            t0 = float(rng.uniform(-1, 1))
            t1 = t0 + float(rng.uniform(0.2, 5))
            tr = plan.waypoints([a, (a + b) / 2 + 0.3, b], [t0, (t0 + t1) / 2, t1], profile=profile)  # type: ignore[arg-type]
            t = rng.uniform(t0 - 0.1, t1 + 0.1, 40)
            rust = ppr_rs._core.trajectory_eval(tr.breaks, tr.coeffs, tr.start, tr.goal, t)
            assert np.asarray(rust).tobytes() == tr.eval(t, order=4).tobytes()


def test_eval_higher_orders_are_the_polynomial_derivatives() -> None:
    tr = plan.rest_to_rest(start=(0, 0, 0), goal=(1, 2, 3), t0=0.0, t1=2.0)
    for order in (5, 8):
        got = tr.eval(0.7, order=order)
        assert got.shape == (order + 1, 3)
        for k in range(order + 1):
            want = PAPER.deriv(k)(0.35) / 2.0**k if k else PAPER(0.35)
            np.testing.assert_allclose(got[k], np.array([1, 2, 3]) * want, rtol=1e-12, atol=1e-12)
