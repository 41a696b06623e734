"""Hypothesis strategies shared by the tests."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

import ppr_rs
from ppr_rs import plan


def finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def robot_params(draw: st.DrawFn) -> ppr_rs.RobotParams:
    """Physically sensible parameters over two decades."""
    return ppr_rs.RobotParams(
        M=draw(finite(0.5, 20.0)),
        m=draw(finite(0.05, 5.0)),
        l=draw(finite(0.1, 2.0)),
        I=draw(finite(0.02, 5.0)),
        K=draw(finite(0.5, 50.0)),
    )


def vec(n: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(finite(lo, hi), min_size=n, max_size=n).map(
        lambda v: np.array(v, dtype=np.float64)
    )


def q_states() -> st.SearchStrategy[np.ndarray]:
    return vec(4, -math.pi, math.pi)


def rates() -> st.SearchStrategy[np.ndarray]:
    return vec(4, -3.0, 3.0)


@st.composite
def plans(draw: st.DrawFn, horizon: float = 2.0) -> ppr_rs.Trajectory:
    """A rest-to-rest plan (theta2 moving too) or a two-leg waypoint tour within ``horizon``."""
    start = draw(vec(3, -1.0, 1.0))
    goal = draw(vec(3, -1.0, 1.0))
    t0 = draw(finite(-0.5, 0.5 * horizon))
    t1 = t0 + draw(finite(0.5, 2.0 * horizon))
    if draw(st.booleans()):
        return plan.rest_to_rest(start=start, goal=goal, t0=t0, t1=t1)
    mid = draw(vec(3, -1.0, 1.0))
    return plan.waypoints([start, mid, goal], times=[t0, 0.5 * (t0 + t1), t1])


@st.composite
def flat_derivs(draw: st.DrawFn) -> np.ndarray:
    """Arbitrary flat-output derivatives, shape (5, 3)."""
    return np.array([draw(vec(3, -2.0, 2.0)) for _ in range(5)])
