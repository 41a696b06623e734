"""Fuzz: the public API driven with wide inputs keeps its promises.

Whatever the arguments (valid, extreme-but-valid, or garbage), every call

- raises nothing but ``ValueError``, ``TypeError``, ``MemoryError`` or ``SimulationDiverged``;
- returns status ``"ok"`` only with every recorded array finite;
- keeps, when a run diverges, a prefix that is finite in every recorded array (u and q_ref too);
- leaves the process usable (a reference run afterwards gives the same numbers as before).

Hypothesis's ``ci`` profile keeps this to a few seconds; ``HYPOTHESIS_PROFILE=thorough`` runs many
more cases.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import ppr_rs

# More cases than the suite's default profile: the point here is breadth. The profile's other
# settings (derandomized in CI) still apply; HYPOTHESIS_PROFILE=thorough raises this further.
EXAMPLES = 1000 if os.environ.get("HYPOTHESIS_PROFILE") == "thorough" else 250
fuzz = settings(max_examples=EXAMPLES)

ALLOWED = (ValueError, TypeError, MemoryError, ppr_rs.SimulationDiverged)

# Values that are not real numbers at all, or real but hostile.
GARBAGE: list[Any] = [
    None,
    True,
    "1.0",
    b"1",
    1 + 2j,
    2**64,
    10**400,
    float("nan"),
    float("inf"),
    -float("inf"),
    -1.0,
    0.0,
    1e300,
    -1e300,
    5e-324,
    ppr_rs.RobotParams,
    object(),
    [],
    [[1.0, 2.0], [3.0]],
    np.array([1j, 2j]),
    np.array(["a", "b"]),
    {"a": 1},
]


def wide_float(lo: float, hi: float) -> st.SearchStrategy[Any]:
    """Mostly sensible values in [lo, hi], sometimes extreme floats, sometimes garbage."""
    return st.one_of(
        st.floats(lo, hi, allow_nan=False, allow_infinity=False),
        st.floats(lo, hi, allow_nan=False, allow_infinity=False),
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from(GARBAGE),
    )


def wide_vector(n: int, lo: float, hi: float) -> st.SearchStrategy[Any]:
    sensible = st.lists(st.floats(lo, hi, allow_nan=False), min_size=n, max_size=n)
    return st.one_of(
        sensible,
        sensible,
        st.lists(wide_float(lo, hi), min_size=0, max_size=n + 1),
        st.sampled_from(GARBAGE),
    )


def _finite(res: ppr_rs.SimResult) -> bool:
    arrays = [res.t, res.q, res.qdot, res.u, res.q_ref]
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


def _check_result(res: Any) -> None:
    assert isinstance(res, ppr_rs.SimResult)
    assert res.status in ("ok", "diverged"), res.status
    assert _finite(res), f"status {res.status!r} with non-finite recorded values"
    n = len(res.t)
    for a in (res.q, res.qdot, res.u, res.q_ref):
        assert len(a) == n


def _call(fn: Any, *args: Any, **kwargs: Any) -> Any:
    try:
        return fn(*args, **kwargs)
    except ppr_rs.SimulationDiverged as exc:
        _check_result(exc.result)
        return None
    except ALLOWED as exc:
        assert str(exc), f"{type(exc).__name__} without a message"
        return None


BASELINE_TRAJ = ppr_rs.plan.rest_to_rest(
    start=(0.5, 0.5, math.pi / 4), goal=(0.7, 0.6, 1.0), t0=0.1, t1=0.8
)
BASELINE = ppr_rs.simulate(
    ppr_rs.PassivityController(ppr_rs.RobotParams(), BASELINE_TRAJ), t_final=0.5, dt=1e-2
)


def _still_usable() -> None:
    again = ppr_rs.simulate(
        ppr_rs.PassivityController(ppr_rs.RobotParams(), BASELINE_TRAJ), t_final=0.5, dt=1e-2
    )
    assert again == BASELINE


@st.composite
def params_args(draw: st.DrawFn) -> dict[str, Any]:
    return {
        "M": draw(wide_float(0.1, 20.0)),
        "m": draw(wide_float(0.01, 5.0)),
        "l": draw(wide_float(0.05, 2.0)),
        "I": draw(wide_float(0.01, 5.0)),
        "K": draw(wide_float(1e-3, 100.0)),
    }


@st.composite
def plan_args(draw: st.DrawFn) -> dict[str, Any]:
    t0 = draw(wide_float(-1.0, 1.0))
    return {
        "start": draw(wide_vector(3, -2.0, 2.0)),
        "goal": draw(wide_vector(3, -2.0, 2.0)),
        "t0": t0,
        "t1": draw(wide_float(0.05, 2.0)),
    }


@fuzz
@given(params_args())
def test_robot_params(kwargs: dict[str, Any]) -> None:
    p = _call(ppr_rs.RobotParams, **kwargs)
    if p is not None:
        assert all(math.isfinite(v) and v > 0 for v in p.as_tuple())


@fuzz
@given(plan_args(), st.one_of(wide_float(-1.0, 3.0), st.lists(wide_float(-1, 3), max_size=3)))
def test_plan_and_eval(kwargs: dict[str, Any], t: Any) -> None:
    traj = _call(ppr_rs.plan.rest_to_rest, **kwargs)
    if traj is None:
        return
    d = _call(traj.eval, t, order=4)
    if d is not None:
        assert np.all(np.isfinite(d))


@fuzz
@given(
    params_args(),
    st.sampled_from(["pbc", "flatness"]),
    wide_vector(4, 0.01, 50.0),
    wide_vector(3, 0.0, 100.0),
    wide_vector(4, -60.0, -0.05),
)
def test_controllers(pkw: dict[str, Any], kind: str, lam: Any, kv: Any, poles: Any) -> None:
    params = _call(ppr_rs.RobotParams, **pkw)
    if params is None:
        return
    if kind == "pbc":
        _call(ppr_rs.PassivityController, params, BASELINE_TRAJ, lam=lam, kv=kv)
    else:
        _call(ppr_rs.FlatnessController, params, BASELINE_TRAJ, poles=poles)


@st.composite
def sim_case(draw: st.DrawFn) -> tuple[Any, dict[str, Any]]:
    """A valid controller (possibly extreme) and wide simulate arguments that stay cheap."""
    params = ppr_rs.RobotParams(
        M=draw(st.floats(0.05, 50.0)),
        m=draw(st.floats(1e-3, 10.0)),
        l=draw(st.floats(1e-2, 5.0)),
        I=draw(st.floats(1e-3, 10.0)),
        K=draw(st.floats(1e-6, 1e4)),
    )
    if draw(st.booleans()):
        ctrl: Any = ppr_rs.PassivityController(
            params,
            BASELINE_TRAJ,
            lam=draw(st.lists(st.floats(1e-3, 1e3), min_size=4, max_size=4)),
            kv=draw(st.lists(st.floats(0.0, 1e4), min_size=3, max_size=3)),
        )
    else:
        pole = draw(st.floats(-500.0, -0.01))
        ctrl = ppr_rs.FlatnessController(params, BASELINE_TRAJ, poles=(pole,) * 4)
    # Horizons and steps that are either cheap and valid or refused up front: never a long run.
    t_final = draw(st.one_of(st.floats(1e-3, 1.0), st.sampled_from(GARBAGE)))
    dt = draw(st.one_of(st.floats(2e-3, 0.2), st.sampled_from(GARBAGE)))
    kwargs: dict[str, Any] = {"t_final": t_final, "dt": dt}
    if draw(st.booleans()):
        kwargs["x0"] = draw(wide_vector(8, -2.0, 2.0))
    if draw(st.booleans()):
        kwargs["state_bound"] = draw(
            st.one_of(st.sampled_from([1e-3, 1.0, 1e6, 1e300, float("inf")]), wide_float(1, 1e9))
        )
    if draw(st.booleans()):
        kwargs["record_every"] = draw(
            st.one_of(st.integers(1, 50), st.sampled_from([0, -1, 2**64, 1.5, True, None]))
        )
    if draw(st.booleans()):
        kwargs["plant"] = draw(
            st.one_of(
                st.builds(
                    ppr_rs.RobotParams,
                    M=st.floats(0.05, 50.0),
                    K=st.floats(1e-6, 1e4),
                ),
                st.sampled_from(GARBAGE),
            )
        )
    if draw(st.booleans()):
        kwargs["strict"] = draw(st.sampled_from([True, False]))
    return ctrl, kwargs


@fuzz
@given(sim_case())
def test_simulate(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, kwargs = case
    res = _call(ppr_rs.simulate, ctrl, **kwargs)
    if res is not None:
        _check_result(res)


@fuzz
@given(sim_case(), st.integers(1, 6), st.sampled_from([None, 1, 2, 3]))
def test_monte_carlo(case: tuple[Any, dict[str, Any]], n: int, chunk: int | None) -> None:
    ctrl, kwargs = case
    kwargs.pop("strict", None)
    rec = kwargs.pop("record_every", None)
    plant = kwargs.pop("plant", None)
    mc = _call(
        ppr_rs.monte_carlo,
        ctrl,
        n=n,
        seed=0,
        plant={"K": (0.5, 4.0)} if plant is None else plant,
        chunk_size=chunk,
        record_every=rec,
        progress=False,
        threads=1,
        **kwargs,
    )
    if mc is None:
        return
    m = mc.metrics
    assert m["diverged"].dtype == bool
    for name, values in m.items():
        if name in ("diverged", "t_diverged"):
            continue
        ok = ~m["diverged"]
        if name == "t_settle_theta2":
            # +inf (not settled) is a value; NaN exactly for the diverged samples.
            assert np.all(values[ok] >= 0.0), "t_settle_theta2 NaN or < 0 on a sample not diverged"
            assert np.all(np.isnan(values[~ok])), "t_settle_theta2 not NaN on a diverged sample"
            continue
        assert np.all(np.isfinite(values[ok])), f"{name} not finite on a sample not diverged"


def test_process_still_usable() -> None:
    _still_usable()
