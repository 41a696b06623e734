"""Every argument of the core API, tried with the wrong kind of value.

Strings where numbers belong, complex values, booleans, None, huge ints, classes where instances
belong, wrong shapes and non-finite values: each is a ``TypeError`` (wrong kind) or a
``ValueError`` (wrong value or shape) whose message names the argument, and nothing is coerced
(no string parsed, no imaginary part dropped, no bool taken as a number).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import flatness, metrics, model, plan
from ppr_rs import reference as ref
from ppr_rs.result import SimResult

P = ppr_rs.RobotParams()
TRAJ = plan.rest_to_rest()
PBC = ppr_rs.PassivityController(P, TRAJ)
FLAT = ppr_rs.FlatnessController(P, TRAJ)

Case = tuple[str, Callable[[], Any], type[Exception], str]


def _scalars(*, finite: bool = True) -> Iterator[tuple[str, Any, type[Exception]]]:
    """Bad values for a real scalar argument."""
    yield "str", "1.5", TypeError
    yield "complex", 1.5 + 1e-3j, TypeError
    yield "complex0", complex(1.5, 0.0), TypeError
    yield "npcomplex", np.complex128(1.5), TypeError
    yield "bool", True, TypeError
    yield "npbool", np.bool_(True), TypeError
    yield "none", None, TypeError
    yield "huge", 10**400, ValueError
    yield "class", ppr_rs.RobotParams, TypeError
    yield "list", [1.5], TypeError
    if finite:
        yield "nan", math.nan, ValueError
        yield "inf", math.inf, ValueError


def _arrays(n: int, *, rows: int | None = None) -> Iterator[tuple[str, Any, type[Exception]]]:
    """Bad values for an array argument of shape ``(n,)`` (or ``(rows, n)``)."""

    def shaped(row: list[Any]) -> Any:
        return row if rows is None else [row] * rows

    good = 0.5
    rest = [good] * (n - 1)
    yield "str", "abcdefgh"[:n], TypeError
    yield "str_entries", shaped(["0.5"] * n), TypeError
    yield "complex", shaped([good + 1e-3j] * n), TypeError
    yield "complex0", np.array(shaped([good] * n), dtype=complex), TypeError
    yield "bool", shaped([True] * n), TypeError
    yield "bool_entry", shaped([True, *rest]), TypeError
    yield "npbool_entry", shaped([np.bool_(False), *rest]), TypeError
    yield "none", None, TypeError
    yield "none_entry", shaped([None, *rest]), TypeError
    yield "huge", shaped([10**400] * n), ValueError
    yield "class", ppr_rs.RobotParams, TypeError
    yield "scalar", good, ValueError
    yield "short", shaped(rest), ValueError
    yield "long", shaped([good, *rest, good]), ValueError
    yield "nested", [shaped([good] * n)], ValueError
    yield "nan", shaped([math.nan, *rest]), ValueError
    yield "inf", shaped([math.inf, *rest]), ValueError


def _instances(kind: str) -> Iterator[tuple[str, Any, type[Exception]]]:
    """Bad values where an object of the package is needed."""
    yield "none", None, TypeError
    yield "str", kind, TypeError
    yield "number", 1.0, TypeError
    yield "dict", {"M": 5.0}, TypeError
    yield "class_params", ppr_rs.RobotParams, TypeError
    yield "class_pbc", ppr_rs.PassivityController, TypeError


def _cases() -> Iterator[Case]:
    # ------------------------------------------------------------------ RobotParams
    for field in ("M", "m", "l", "I", "K"):
        for label, v, exc in _scalars():
            yield (
                f"RobotParams-{field}-{label}",
                lambda f=field, v=v: ppr_rs.RobotParams(**{f: v}),
                exc,
                field,
            )
            yield (f"replace-{field}-{label}", lambda f=field, v=v: P.replace(**{f: v}), exc, field)
        yield (
            f"RobotParams-{field}-zero",
            lambda f=field: ppr_rs.RobotParams(**{f: 0}),
            ValueError,
            field,
        )
    yield "replace-unknown", lambda: P.replace(X=1.0), ValueError, "X"
    yield "replace-old-name", lambda: P.replace(mass=1.0), ValueError, "mass"
    for label, v, exc in _arrays(5):
        yield f"from_array-{label}", lambda v=v: ppr_rs.RobotParams.from_array(v), exc, "values"
    yield (
        "from_array-nonpositive",
        lambda: ppr_rs.RobotParams.from_array([5, 0.5, 0.4, 0.2, -2]),
        ValueError,
        "K",
    )
    for label, v, exc in _instances("M=5"):
        if label != "dict":
            yield (
                f"from_mapping-{label}",
                lambda v=v: ppr_rs.RobotParams.from_mapping(v),
                exc,
                ("values"),
            )
    yield "from_mapping-list", lambda: ppr_rs.RobotParams.from_mapping([5.0]), TypeError, "values"
    yield (
        "from_mapping-unknown",
        lambda: ppr_rs.RobotParams.from_mapping({"M": 5.0, "Mass": 1.0}),
        ValueError,
        "Mass",
    )
    yield (
        "from_mapping-key",
        lambda: ppr_rs.RobotParams.from_mapping({1: 5.0}),
        TypeError,
        "values",
    )
    for label, v, exc in _scalars():
        yield (
            f"from_mapping-value-{label}",
            lambda v=v: ppr_rs.RobotParams.from_mapping({"l": v}),
            exc,
            "l",
        )

    # ------------------------------------------------------------------ Disturbance
    for field in ppr_rs.Disturbance.__dataclass_fields__:
        for label, v, exc in _scalars():
            if label == "list":
                continue  # one value in a list is a shape error, covered below
            yield (
                f"Disturbance-{field}-{label}",
                lambda f=field, v=v: ppr_rs.Disturbance(**{f: v}),
                exc,
                field,
            )
        for label, v, exc in _arrays(3):
            if label == "scalar":
                continue  # one value for all three inputs is allowed
            yield (
                f"Disturbance-{field}-arr-{label}",
                lambda f=field, v=v: ppr_rs.Disturbance(**{f: v}),
                exc,
                field,
            )

    # ------------------------------------------------------------------ simulate / reference
    for run_name, run in (("simulate", ppr_rs.simulate), ("reference", ref.simulate)):
        yield from _simulate_cases(run_name, run)

    # ------------------------------------------------------------------ model functions
    q4, v4, u3 = [0.4, 0.4, 0.6, 0.6], [0.1, 0.0, 0.0, 0.2], [0.0, 0.0, 0.0]
    model_calls: dict[str, Callable[..., Any]] = {
        "mass_matrix": lambda p=P, q=q4: model.mass_matrix(p, q),
        "coriolis": lambda p=P, q=q4, qdot=v4: model.coriolis(p, q, qdot),
        "stiffness_matrix": lambda p=P: model.stiffness_matrix(p),
        "forward_dynamics": lambda p=P, q=q4, qdot=v4, u=u3: model.forward_dynamics(p, q, qdot, u),
        "energy": lambda p=P, q=q4, qdot=v4: model.energy(p, q, qdot),
    }
    sizes = {"q": 4, "qdot": 4, "u": 3}
    for fname, call in model_calls.items():
        for label, v, exc in _instances("params"):
            yield f"{fname}-params-{label}", lambda c=call, v=v: c(p=v), exc, "params"
        for arg, n in sizes.items():
            if arg not in call.__code__.co_varnames:
                continue
            for label, v, exc in _arrays(n):
                yield (f"{fname}-{arg}-{label}", lambda c=call, a=arg, v=v: c(**{a: v}), exc, arg)

    # ------------------------------------------------------------------ the reference's model
    x8 = q4 + v4
    ref_calls: dict[str, Callable[..., Any]] = {
        "mass_matrix": lambda p=P, q=q4: ref.mass_matrix(p, q),
        "coriolis": lambda p=P, q=q4, qdot=v4: ref.coriolis(p, q, qdot),
        "stiffness_matrix": lambda p=P: ref.stiffness_matrix(p),
        "forward_dynamics": lambda p=P, q=q4, qdot=v4, u=u3: ref.forward_dynamics(p, q, qdot, u),
        "energy": lambda p=P, x=x8: ref.energy(p, x),
    }
    for fname, call in ref_calls.items():
        for label, v, exc in _instances("params"):
            yield f"reference.{fname}-params-{label}", lambda c=call, v=v: c(p=v), exc, "params"
        for arg, n in {**sizes, "x": 8}.items():
            if arg not in call.__code__.co_varnames:
                continue
            for label, v, exc in _arrays(n):
                if label in ("nan", "inf"):
                    continue  # evaluated as they are (NaN out), as inside a diverging run
                yield (
                    f"reference.{fname}-{arg}-{label}",
                    lambda c=call, a=arg, v=v: c(**{a: v}),
                    exc,
                    arg,
                )

    # ------------------------------------------------------------------ flatness maps
    derivs = TRAJ.eval(12.0, order=4)
    for label, v, exc in _instances("params"):
        yield (
            f"feedforward_from_flat-params-{label}",
            lambda v=v: flatness.feedforward_from_flat(v, derivs),
            exc,
            "params",
        )
        yield (
            f"matched_state-params-{label}",
            lambda v=v: flatness.matched_state(TRAJ, v, 0.0),
            exc,
            "params",
        )
    for label, v, exc in _instances("traj"):
        yield (
            f"matched_state-traj-{label}",
            lambda v=v: flatness.matched_state(v, P, 0.0),
            exc,
            "traj",
        )
    yield (
        "matched_state-traj-class",
        lambda: flatness.matched_state(ppr_rs.Trajectory, P, 0.0),
        TypeError,
        "traj",
    )
    for label, v, exc in _scalars():
        yield f"matched_state-t-{label}", lambda v=v: flatness.matched_state(TRAJ, P, v), exc, "t"
    for label, v, exc in _arrays(3, rows=5):
        if label == "nested":
            continue  # (1, 5, 3) is a valid batch
        yield (
            f"feedforward_from_flat-derivs-{label}",
            lambda v=v: flatness.feedforward_from_flat(P, v),
            exc,
            "derivs",
        )
    yield (
        "feedforward_from_flat-derivs-few-rows",
        lambda: flatness.feedforward_from_flat(P, derivs[:4]),
        ValueError,
        "derivs",
    )

    # ------------------------------------------------------------------ metrics
    for label, v, exc in _instances("result"):
        yield f"metrics-result-{label}", lambda v=v: metrics.compute(v), exc, "result"
    yield "metrics-result-class", lambda: metrics.compute(SimResult), TypeError, "result"


def _simulate_cases(run_name: str, run: Callable[..., Any]) -> Iterator[Case]:
    pre = run_name
    for label, v, exc in _instances("pbc"):
        yield f"{pre}-controller-{label}", lambda v=v: run(v, t_final=0.01), exc, "controller"
    yield (
        f"{pre}-controller-class-flat",
        lambda: run(ppr_rs.FlatnessController, t_final=0.01),
        TypeError,
        "controller",
    )
    for label, v, exc in _arrays(8):
        yield f"{pre}-x0-{label}", lambda v=v: run(PBC, x0=v, t_final=0.01), exc, "x0"
    yield f"{pre}-x0-word", lambda: run(PBC, x0="paper", t_final=0.01), TypeError, "x0"
    for label, v, exc in _scalars():
        yield f"{pre}-t_final-{label}", lambda v=v: run(PBC, t_final=v), exc, "t_final"
        yield f"{pre}-dt-{label}", lambda v=v: run(PBC, t_final=0.01, dt=v), exc, "dt"
    yield f"{pre}-t_final-2**64", lambda: run(PBC, t_final=2**64), ValueError, "t_final"
    yield f"{pre}-dt-2**64", lambda: run(PBC, t_final=1.0, dt=2**64), ValueError, "dt"
    # Combinations that give no step at all or an absurd number of steps.
    yield f"{pre}-zero-steps", lambda: run(PBC, t_final=1e-300, dt=1.0), ValueError, "dt"
    yield f"{pre}-dt-over-t_final", lambda: run(PBC, t_final=0.1, dt=0.3), ValueError, "dt"
    yield f"{pre}-absurd-steps", lambda: run(PBC, t_final=1e300, dt=1e-300), ValueError, "dt"
    for label, v, exc in _instances("plant"):
        if label not in ("class_pbc", "none"):  # None is the controller's own model
            yield f"{pre}-plant-{label}", lambda v=v: run(PBC, t_final=0.01, plant=v), exc, "plant"
    for label, v, exc in [
        ("float", 1.5, TypeError),
        ("float_whole", 2.0, TypeError),
        ("npfloat", np.float64(2.0), TypeError),
        ("str", "2", TypeError),
        ("bool", True, TypeError),
        ("none", None, TypeError),
        ("complex", 2 + 0j, TypeError),
        ("2**64", 2**64, ValueError),
        ("huge", 10**400, ValueError),
        ("class", int, TypeError),
        ("zero", 0, ValueError),
        ("longer-than-run", 11, ValueError),
    ]:
        yield (
            f"{pre}-record_every-{label}",
            lambda v=v: run(PBC, t_final=0.01, dt=1e-3, record_every=v),
            exc,
            "record_every",
        )
    for label, v, exc in _scalars(finite=False):
        yield (
            f"{pre}-state_bound-{label}",
            lambda v=v: run(PBC, t_final=0.01, state_bound=v),
            exc,
            "state_bound",
        )
    for label, v in (("nan", math.nan), ("zero", 0.0), ("negative", -1.0), ("-inf", -math.inf)):
        yield (
            f"{pre}-state_bound-{label}",
            lambda v=v: run(PBC, t_final=0.01, state_bound=v),
            ValueError,
            "state_bound",
        )
    for label, v, exc in _instances("step"):
        if label == "none":
            continue  # no disturbance
        yield (
            f"{pre}-disturbance-{label}",
            lambda v=v: run(PBC, t_final=0.01, disturbance=v),
            exc,
            "disturbance",
        )
    yield (
        f"{pre}-disturbance-class",
        lambda: run(PBC, t_final=0.01, disturbance=ppr_rs.Disturbance),
        TypeError,
        "disturbance",
    )
    for label, v in (("str", "no"), ("int", 1), ("none", None), ("float", 0.0)):
        yield (
            f"{pre}-strict-{label}",
            lambda v=v: run(PBC, t_final=0.01, strict=v),
            TypeError,
            "strict",
        )
    yield f"{pre}-unknown-keyword", lambda: run(PBC, t_final=0.01, tfinal=1.0), TypeError, "tfinal"


CASES = list(_cases())


def test_case_ids_are_unique() -> None:
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize(("call", "exc", "name"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_argument_names_itself(
    call: Callable[[], Any], exc: type[Exception], name: str
) -> None:
    with pytest.raises((TypeError, ValueError)) as info:
        call()
    assert isinstance(info.value, exc), f"{type(info.value).__name__}: {info.value}"
    assert name in str(info.value), str(info.value)


def test_process_still_usable_after_bad_arguments() -> None:
    for _, call, _, _ in CASES[::7]:
        with pytest.raises((TypeError, ValueError)):
            call()
    res = ppr_rs.simulate(PBC, t_final=0.1)
    assert res.ok and len(res) == 101


# ---------------------------------------------------------------------- valid edge values
@pytest.mark.parametrize("run", [ppr_rs.simulate, ref.simulate], ids=["simulate", "reference"])
def test_numpy_scalars_and_exact_ints_are_accepted(run: Callable[..., SimResult]) -> None:
    a = run(PBC, t_final=0.01, dt=1e-3, record_every=2)
    b = run(
        PBC,
        x0=np.array(ppr_rs.PAPER_X0),
        t_final=np.float32(0.01).item(),
        dt=np.float64(1e-3),
        record_every=np.int64(2),
        state_bound=np.int32(10**6),
        strict=np.bool_(False),
    )
    assert a.ok and b.ok
    np.testing.assert_array_equal(a.q, b.q)


@pytest.mark.parametrize("run", [ppr_rs.simulate, ref.simulate], ids=["simulate", "reference"])
def test_infinite_state_bound_is_allowed(run: Callable[..., SimResult]) -> None:
    res = run(PBC, t_final=0.01, state_bound=math.inf)
    assert res.ok and len(res) == 11


def test_huge_but_finite_params_are_values_not_errors() -> None:
    p = ppr_rs.RobotParams(M=2**64)
    assert p.M == float(2**64)
    assert ppr_rs.RobotParams.from_array([2**64, 0.5, 0.4, 0.2, 2.0]).M == float(2**64)
    assert ppr_rs.Disturbance(constant=2**64).constant == (float(2**64),) * 3


@pytest.mark.parametrize(
    "kw",
    [
        {"t_final": 1e-300, "dt": 1.0},
        {"t_final": 0.1, "dt": 0.3},
        {"t_final": 1e300, "dt": 1e-300},
        {"t_final": 1.0, "dt": 2**64},
    ],
    ids=["zero-steps", "dt-over-t_final", "absurd-steps", "huge-dt"],
)
def test_one_horizon_rule_for_simulate_reference_and_monte_carlo(kw: dict[str, float]) -> None:
    messages = []
    for run in (
        lambda: ppr_rs.simulate(PBC, **kw),
        lambda: ref.simulate(PBC, **kw),
        lambda: ppr_rs.monte_carlo(PBC, n=2, progress=False, **kw),
    ):
        with pytest.raises(ValueError, match="dt") as info:
            run()
        messages.append(str(info.value))
    assert messages[0] == messages[1] == messages[2]
