"""Every argument of the planning and controller APIs, given the wrong kind of value: a
``ValueError`` or ``TypeError`` whose message names the argument, never a silent coercion
(strings parsed, imaginary parts or booleans taken as numbers), never another exception."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan
from ppr_rs.control import FlatnessController, PassivityController, beta_from_poles

P = ppr_rs.RobotParams()
TRAJ = plan.rest_to_rest(t0=0.1, t1=0.5)
PBC = PassivityController(P, TRAJ)
FLAT = FlatnessController(P, TRAJ)

NAN, INF = math.nan, math.inf


def _vector_bad(n: int) -> list[tuple[str, Any]]:
    """Wrong values for an argument of ``n`` real numbers."""
    ones = [1.0] * n
    return [
        ("str", "1.0"),
        ("str-list", ["1.0"] * n),
        ("str-in-list", ["1.0", *ones[1:]]),
        ("bytes", b"\x00" * 8 * n),
        ("complex-scalar", 1 + 2j),
        ("complex-list", [1 + 2j, *ones[1:]]),
        ("complex-zero-imag", np.ones(n, dtype=complex)),
        ("bool", True),
        ("bool-array", np.ones(n, dtype=bool)),
        ("none", None),
        ("none-in-list", [None, *ones[1:]]),
        ("int-2**64-scalar", 2**64),
        ("int-10**400", [10**400, *ones[1:]]),
        ("class", ppr_rs.RobotParams),
        ("class-in-list", [ppr_rs.RobotParams, *ones[1:]]),
        ("instance", P),
        ("dict", {"a": 1.0}),
        ("object", object()),
        ("scalar", 1.0),
        ("too-short", ones[:-1]),
        ("too-long", [*ones, 1.0]),
        ("nested", [ones]),
        ("ragged", [ones, [1.0]]),
        ("empty", []),
        ("nan", [NAN, *ones[1:]]),
        ("inf", [*ones[:-1], INF]),
        ("-inf", [-INF, *ones[1:]]),
    ]


def _scalar_bad() -> list[tuple[str, Any]]:
    """Wrong values for one finite real number."""
    return [
        ("str", "1.0"),
        ("bytes", b"1"),
        ("complex", 1 + 2j),
        ("complex-zero-imag", complex(1.0, 0.0)),
        ("np-complex", np.complex128(1.0)),
        ("bool", True),
        ("np-bool", np.bool_(False)),
        ("none", None),
        ("int-10**400", 10**400),
        ("-int-10**400", -(10**400)),
        ("class", ppr_rs.RobotParams),
        ("instance", P),
        ("list", [1.0]),
        ("array-1", np.array([1.0])),
        ("nan", NAN),
        ("inf", INF),
        ("-inf", -INF),
    ]


def _poles_bad() -> list[tuple[str, Any]]:
    """Wrong values for poles (complex values are right here; None means the default)."""
    return [
        ("str", "-2"),
        ("str-list", ["-2"] * 4),
        ("str-complex-list", ["-1+1j", "-1-1j", "-2", "-2"]),
        ("bytes", b"\x00" * 64),
        ("bool", True),
        ("bool-array", np.ones(4, dtype=bool)),
        ("none-in-list", [None, -2, -2, -2]),
        ("int-2**64-scalar", 2**64),
        ("int-10**400", [-(10**400), -2, -2, -2]),
        ("huge-overflow", [-1e100] * 4),
        ("class", ppr_rs.RobotParams),
        ("class-in-list", [ppr_rs.RobotParams, -2, -2, -2]),
        ("dict", {"a": -2}),
        ("object", object()),
        ("scalar", -2.0),
        ("too-short", [-2.0] * 3),
        ("too-long", [-2.0] * 5),
        ("wrong-rows", np.full((2, 4), -2.0)),
        ("ragged", [[-2, -2, -2, -2], [-2]]),
        ("empty", []),
        ("nan", [NAN, -2, -2, -2]),
        ("complex-nan", [complex(-1, NAN), complex(-1, -NAN), -2, -2]),
        ("-inf", [-INF, -2, -2, -2]),
        ("unstable", [1.0, -2, -2, -2]),
        ("on-axis", [0.0, -2, -2, -2]),
        ("not-conjugate", [-1 + 1j, -1 + 1j, -2, -2]),
    ]


def _beta_bad() -> list[tuple[str, Any]]:
    return [
        *[(k, v) for k, v in _vector_bad(4) if k != "none"],
        ("complex-ok-looking", [16 + 0j, 32, 24, 8]),
        ("wrong-rows", np.full((2, 4), 1.0)),
        ("not-hurwitz", [1.0, 1.0, 1.0, 1.0]),
        ("negative", [-16.0, 32, 24, 8]),
        ("huge", [1e300, 1e300, 1e300, 1e300]),
    ]


def _params_bad() -> list[tuple[str, Any]]:
    return [
        ("class", ppr_rs.RobotParams),
        ("none", None),
        ("str", "RobotParams()"),
        ("tuple", (5.0, 0.5, 0.4, 0.2, 2.0)),
        ("array", np.array([5.0, 0.5, 0.4, 0.2, 2.0])),
        ("dict", {"M": 5.0}),
        ("trajectory", TRAJ),
    ]


def _traj_bad() -> list[tuple[str, Any]]:
    return [
        ("class", ppr_rs.Trajectory),
        ("none", None),
        ("str", "rest_to_rest"),
        ("function", plan.rest_to_rest),
        ("params", P),
        ("dict", TRAJ.to_dict()),
        ("array", np.zeros((1, 3, 11))),
    ]


def _profile_bad() -> list[tuple[str, Any]]:
    return [
        ("unknown", "Paper"),
        ("empty", ""),
        ("degree", "degree9"),
        ("bytes", b"paper"),
        ("none", None),
        ("int", 10),
        ("bool", True),
        ("list", ["paper"]),
        ("array", plan.PAPER_STEP),
        ("class", str),
    ]


def _points_bad() -> list[tuple[str, Any]]:
    good = [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]
    return [
        ("str", "0 0 0; 1 1 1"),
        ("str-entry", [["0", 0.0, 0.0], [1.0, 1.0, 1.0]]),
        ("complex-entry", [[1j, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        ("complex-zero-imag", np.array(good, dtype=complex)),
        ("bool-array", np.ones((2, 3), dtype=bool)),
        ("none", None),
        ("none-entry", [[None, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        ("int-2**64-scalar", 2**64),
        ("int-10**400", [[10**400, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        ("class", ppr_rs.RobotParams),
        ("one-point", [[0.0, 0.0, 0.0]]),
        ("flat", [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]),
        ("two-columns", [[0.0, 0.0], [1.0, 1.0]]),
        ("ragged", [[0.0, 0.0, 0.0], [1.0, 1.0]]),
        ("nan", [[NAN, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        ("inf", [[0.0, 0.0, 0.0], [1.0, INF, 1.0]]),
        ("overflowing", [[-1e308, 0.0, 0.0], [1e308, 1.0, 1.0]]),
    ]


def _times_bad() -> list[tuple[str, Any]]:
    return [
        ("str", "0 1"),
        ("str-list", ["0", "1"]),
        ("complex", [0.0, 1j]),
        ("complex-zero-imag", np.array([0.0, 1.0], dtype=complex)),
        ("bool-array", np.array([False, True])),
        ("none", None),
        ("none-entry", [0.0, None]),
        ("int-10**400", [0.0, 10**400]),
        ("class", ppr_rs.RobotParams),
        ("scalar", 1.0),
        ("too-short", [0.0]),
        ("too-long", [0.0, 1.0, 2.0]),
        ("nested", [[0.0, 1.0]]),
        ("equal", [1.0, 1.0]),
        ("decreasing", [1.0, 0.0]),
        ("nan", [0.0, NAN]),
        ("inf", [0.0, INF]),
    ]


def _eval_t_bad(none: bool = True) -> list[tuple[str, Any]]:
    bad = [
        ("str", "1.0"),
        ("str-list", ["1.0", "2.0"]),
        ("complex", 1 + 2j),
        ("complex-zero-imag", complex(1.0, 0.0)),
        ("complex-array", np.array([0.5, 1.0], dtype=complex)),
        ("bool", True),
        ("bool-array", np.array([True, False])),
        ("none", None),
        ("none-in-list", [0.5, None]),
        ("int-10**400", 10**400),
        ("int-10**400-in-list", [0.5, 10**400]),
        ("class", ppr_rs.RobotParams),
        ("instance", P),
        ("dict", {"t": 1.0}),
        ("2-d", [[0.5, 1.0]]),
        ("ragged", [[0.5], [0.5, 1.0]]),
        ("nan", NAN),
        ("inf", INF),
        ("-inf", -INF),
        ("nan-in-array", [0.5, NAN]),
    ]
    return bad if none else [(k, v) for k, v in bad if k != "none"]  # None: the default times


def _order_bad() -> list[tuple[str, Any]]:
    return [
        ("negative", -1),
        ("np-negative", np.int64(-1)),
        ("too-high", 9),
        ("int-2**64", 2**64),
        ("int-10**400", 10**400),
        ("float", 4.0),
        ("nan", NAN),
        ("str", "4"),
        ("bool", True),
        ("np-bool", np.bool_(True)),
        ("complex", 4 + 0j),
        ("none", None),
        ("list", [4]),
        ("class", int),
    ]


def _start_goal_bad() -> list[tuple[str, Any]]:
    return [(k, v) for k, v in _vector_bad(3) if k != "none"]  # None: the polynomials' ends


def _coeffs_bad() -> list[tuple[str, Any]]:
    good = np.zeros((1, 3, 2))
    return [
        ("str", "0"),
        ("str-array", good.astype(str)),
        ("complex", good.astype(complex)),
        ("bool-array", good.astype(bool)),
        ("none", None),
        ("class", ppr_rs.RobotParams),
        ("object-entries", np.array([[[None, 0.0]] * 3], dtype=object)),
        ("int-10**400", [[[10**400, 0.0], [0.0, 0.0], [0.0, 0.0]]]),
        ("2-d", np.zeros((3, 2))),
        ("two-segments", np.zeros((2, 3, 2))),
        ("two-outputs", np.zeros((1, 2, 2))),
        ("no-coefficients", np.zeros((1, 3, 0))),
        ("too-many", np.zeros((1, 3, 17))),
        ("nan", np.full((1, 3, 2), NAN)),
        ("inf", np.full((1, 3, 2), INF)),
        ("overflowing-sum", np.full((1, 3, 2), 1e308)),
    ]


def _breaks_bad() -> list[tuple[str, Any]]:
    return [
        ("str", "0 1"),
        ("str-list", ["0", "1"]),
        ("complex", [0.0, 1j]),
        ("bool-array", np.array([False, True])),
        ("none", None),
        ("none-entry", [0.0, None]),
        ("int-10**400", [0.0, 10**400]),
        ("class", ppr_rs.RobotParams),
        ("scalar", 1.0),
        ("one-time", [0.0]),
        ("2-d", [[0.0, 1.0]]),
        ("equal", [1.0, 1.0]),
        ("decreasing", [1.0, 0.0]),
        ("nan", [0.0, NAN]),
        ("inf", [0.0, INF]),
        ("overflowing-span", [-1e308, 1e308]),
    ]


# ----------------------------------------------------------------------------- the table

Call = Callable[[Any], object]


def _pbc(name: str) -> Call:
    return lambda v: PassivityController(**{"params": P, "traj": TRAJ, name: v})


def _flat(name: str) -> Call:
    return lambda v: FlatnessController(**{"params": P, "traj": TRAJ, name: v})


def _replace(ctrl: PassivityController | FlatnessController, name: str) -> Call:
    return lambda v: ctrl.replace(**{name: v})


def _trajectory(name: str) -> Call:
    good: dict[str, Any] = {"breaks": [0.0, 1.0], "coeffs": np.zeros((1, 3, 2))}
    return lambda v: ppr_rs.Trajectory(**{**good, name: v})


TABLE: list[tuple[str, str, Call, list[tuple[str, Any]]]] = [
    ("rest_to_rest", "start", lambda v: plan.rest_to_rest(start=v), _vector_bad(3)),
    ("rest_to_rest", "goal", lambda v: plan.rest_to_rest(goal=v), _vector_bad(3)),
    ("rest_to_rest", "t0", lambda v: plan.rest_to_rest(t0=v), _scalar_bad()),
    ("rest_to_rest", "t1", lambda v: plan.rest_to_rest(t1=v), _scalar_bad()),
    ("rest_to_rest", "profile", lambda v: plan.rest_to_rest(profile=v), _profile_bad()),
    ("waypoints", "points", lambda v: plan.waypoints(v, [0.0, 1.0]), _points_bad()),
    ("waypoints", "times", lambda v: plan.waypoints([(0, 0, 0), (1, 1, 1)], v), _times_bad()),
    (
        "waypoints",
        "profile",
        lambda v: plan.waypoints([(0, 0, 0), (1, 1, 1)], [0, 1], profile=v),
        _profile_bad(),
    ),
    ("Trajectory", "breaks", _trajectory("breaks"), _breaks_bad()),
    ("Trajectory", "coeffs", _trajectory("coeffs"), _coeffs_bad()),
    ("Trajectory", "start", _trajectory("start"), _start_goal_bad()),
    ("Trajectory", "goal", _trajectory("goal"), _start_goal_bad()),
    ("Trajectory.eval", "t", lambda v: TRAJ.eval(v), _eval_t_bad()),
    ("Trajectory.eval", "order", lambda v: TRAJ.eval(0.3, order=v), _order_bad()),
    ("Trajectory.__call__", "t", lambda v: TRAJ(v), _eval_t_bad()),
    ("plan.feedforward", "traj", lambda v: plan.feedforward(v, P), _traj_bad()),
    ("plan.feedforward", "params", lambda v: plan.feedforward(TRAJ, v), _params_bad()),
    ("plan.feedforward", "t", lambda v: plan.feedforward(TRAJ, P, v), _eval_t_bad(none=False)),
    ("Trajectory.feedforward", "params", lambda v: TRAJ.feedforward(v), _params_bad()),
    ("Trajectory.feedforward", "t", lambda v: TRAJ.feedforward(P, v), _eval_t_bad(none=False)),
    ("PassivityController", "params", _pbc("params"), _params_bad()),
    ("PassivityController", "traj", _pbc("traj"), _traj_bad()),
    ("PassivityController", "lam", _pbc("lam"), [*_vector_bad(4), ("zero", [1, 1, 0, 1])]),
    ("PassivityController", "kv", _pbc("kv"), [*_vector_bad(3), ("negative", [1, -1, 1])]),
    ("FlatnessController", "params", _flat("params"), _params_bad()),
    ("FlatnessController", "traj", _flat("traj"), _traj_bad()),
    ("FlatnessController", "poles", _flat("poles"), _poles_bad()),
    ("FlatnessController", "beta", _flat("beta"), _beta_bad()),
    ("FlatnessController", "extension0", _flat("extension0"), _vector_bad(4)),
    ("PassivityController.replace", "params", _replace(PBC, "params"), _params_bad()),
    ("PassivityController.replace", "traj", _replace(PBC, "traj"), _traj_bad()),
    ("PassivityController.replace", "lam", _replace(PBC, "lam"), _vector_bad(4)),
    ("PassivityController.replace", "kv", _replace(PBC, "kv"), _vector_bad(3)),
    ("FlatnessController.replace", "params", _replace(FLAT, "params"), _params_bad()),
    ("FlatnessController.replace", "traj", _replace(FLAT, "traj"), _traj_bad()),
    ("FlatnessController.replace", "poles", _replace(FLAT, "poles"), _poles_bad()),
    ("FlatnessController.replace", "beta", _replace(FLAT, "beta"), _beta_bad()),
    ("FlatnessController.replace", "extension0", _replace(FLAT, "extension0"), _vector_bad(4)),
    ("beta_from_poles", "poles", beta_from_poles, [*_poles_bad(), ("none", None)]),
]

CASES = [
    pytest.param(call, name, value, id=f"{func}-{name}-{label}")
    for func, name, call, bad in TABLE
    for label, value in bad
]


@pytest.mark.parametrize(("call", "name", "value"), CASES)
def test_bad_argument_raises_naming_it(call: Call, name: str, value: Any) -> None:
    with pytest.raises((TypeError, ValueError)) as exc:
        call(value)
    assert type(exc.value) in (TypeError, ValueError), repr(exc.value)  # not a subclass
    assert name in str(exc.value), f"{type(exc.value).__name__}: {exc.value}"


def test_failures_leave_the_process_usable() -> None:
    for _func, _name, call, bad in TABLE:
        for _label, value in bad:
            with pytest.raises((TypeError, ValueError)):
                call(value)
    res = ppr_rs.simulate(PBC, t_final=0.2)
    assert res.status == "ok" and len(res) == 201


# ----------------------------------------------------------------------------- not errors


def test_huge_but_finite_values_are_taken_exactly() -> None:
    """2**64 is a real number that a float holds: accepted where a real number belongs."""
    tr = plan.rest_to_rest(t1=2**64)
    assert tr.t1 == float(2**64)
    np.testing.assert_array_equal(TRAJ.eval(2**64, order=2), TRAJ.eval(1e300, order=2))
    np.testing.assert_array_equal(TRAJ.eval(1e300, order=0)[0], TRAJ.goal)
    np.testing.assert_array_equal(TRAJ.eval(-1e300, order=0)[0], TRAJ.start)
    np.testing.assert_array_equal(TRAJ(np.array([2**63, -(2**63)]))[0], TRAJ.goal)
    c = PassivityController(P, TRAJ, lam=[2**64, 1, 1, 1], kv=np.array([2**63, 0, 0], np.uint64))
    assert c.lam[0] == float(2**64) and c.kv[0] == float(2**63)


def test_numbers_of_every_real_kind_are_accepted() -> None:
    ints = PassivityController(P, TRAJ, lam=np.array([1, 2, 3, 4], np.int8), kv=[10, 10, 2])
    floats = PassivityController(P, TRAJ, lam=np.array([1, 2, 3, 4], np.float32), kv=(10.0, 10, 2))
    assert ints == floats
    assert plan.rest_to_rest(t0=np.int32(10), t1=np.float32(30)) == plan.rest_to_rest()
    assert plan.rest_to_rest(t0=np.array(10.0)) == plan.rest_to_rest()
    for order in (0, np.int64(3), np.uint8(8)):
        assert TRAJ.eval(0.3, order=order).shape == (int(order) + 1, 3)  # type: ignore[arg-type]


def test_complex_poles_are_allowed_and_kept_exactly() -> None:
    poles = (-1 + 2j, -1 - 2j, -3, -0.5)
    f = FlatnessController(P, TRAJ, poles)
    assert f.poles is not None
    np.testing.assert_array_equal(f.poles, np.tile(np.array(poles, dtype=complex), (3, 1)))
    np.testing.assert_allclose(f.beta[0], np.poly(poles)[::-1][:4].real)
    np.testing.assert_array_equal(beta_from_poles(poles), f.beta[0])
    assert f == FlatnessController(P, TRAJ, poles=[complex(p) for p in poles])
