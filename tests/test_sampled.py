"""Sampled-data control, sensing and actuation in ``simulate`` (the Rust core) and in
``reference.simulate``: agreement, an independent solve_ivp check over 40 s, convergence to the
continuous loop, limits, noise statistics, the Python law, and bad input."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ppr_rs
from ppr_rs import reference as ref

from sampled_check import held_command_solution
from strategies import finite, robot_params

PARAMS = ppr_rs.RobotParams()
TRAJ = ppr_rs.plan.rest_to_rest(start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.2, t1=1.5)
X0 = (0.45, 0.55, 0.7, 0.75, 0.0, 0.0, 0.0, 0.0)
PBC = ppr_rs.PassivityController(PARAMS, TRAJ)
FLAT = ppr_rs.FlatnessController(PARAMS, TRAJ, poles=(-2, -2.5, -3, -3.5))
FIELDS = ("q", "qdot", "u", "u_cmd", "q_meas", "qdot_meas", "q_ref")


def _max_diff(a: ppr_rs.SimResult, b: ppr_rs.SimResult) -> float:
    assert len(a) == len(b)
    return max(float(np.max(np.abs(getattr(a, f) - getattr(b, f)))) for f in FIELDS)


# ------------------------------------------------------------------ core vs reference


@st.composite
def sampled_case(draw: st.DrawFn) -> tuple[Any, dict[str, Any]]:
    params = draw(robot_params())
    if draw(st.booleans()):
        ctrl: Any = ppr_rs.PassivityController(
            params,
            TRAJ,
            lam=draw(st.lists(finite(0.3, 5.0), min_size=4, max_size=4)),
            kv=draw(st.lists(finite(0.0, 30.0), min_size=3, max_size=3)),
        )
    else:
        pole = draw(finite(-4.0, -1.0))
        ctrl = ppr_rs.FlatnessController(params, TRAJ, poles=(pole, pole, 1.1 * pole, 1.2 * pole))
    n_per = draw(st.sampled_from([1, 2, 5, 10]))
    velocity = draw(st.sampled_from(["measured", "difference"]))
    sensor = ppr_rs.Sensor(
        noise_q=draw(st.lists(finite(0.0, 2e-3), min_size=4, max_size=4)),
        noise_qdot=(
            draw(st.lists(finite(0.0, 1e-2), min_size=4, max_size=4))
            if velocity == "measured"
            else 0.0
        ),
        resolution_q=draw(st.sampled_from([0.0, 1e-4, 1e-3])),
        velocity=velocity,
    )
    actuator = ppr_rs.Actuator(
        limit=draw(st.lists(finite(0.2, 50.0), min_size=3, max_size=3)),
        time_constant=draw(st.sampled_from([0.0, 0.01, 0.05])),
    )
    kwargs = {
        "x0": X0,
        "t_final": 0.3,
        "dt": 1e-3,
        "control_rate": 1000.0 / n_per,
        "control_delay": draw(st.integers(0, 3)),
        "sensor": sensor,
        "actuator": actuator,
        "seed": draw(st.integers(0, 2**64 - 1)),
        "plant": params.replace(K=params.K * draw(finite(0.8, 1.2))),
    }
    return ctrl, kwargs


@given(sampled_case())
def test_core_matches_reference_in_sampled_mode(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, kwargs = case
    a = ppr_rs.simulate(ctrl, **kwargs)
    b = ref.simulate(ctrl, **kwargs)
    assert a.status == b.status == "ok"
    assert _max_diff(a, b) < 1e-9
    # The noise is the same stream: at t = 0 both measure x0 exactly, so the measurements
    # (noise and quantisation included) agree bitwise there.
    assert np.array_equal(a.q_meas[0], b.q_meas[0])
    assert np.array_equal(a.qdot_meas[0], b.qdot_meas[0])


def test_continuous_mode_is_unchanged() -> None:
    for ctrl in (PBC, FLAT):
        a = ppr_rs.simulate(ctrl, x0=X0, t_final=1.0)
        b = ppr_rs.simulate(ctrl, x0=X0, t_final=1.0, control_rate=None, sensor=None)
        assert a == b
        assert np.array_equal(a.u_cmd, a.u) and np.array_equal(a.q_meas, a.q)


# ------------------------------------------------------------------ independent check


@pytest.mark.parametrize("ctrl", [PBC, FLAT], ids=["pbc", "flatness"])
@pytest.mark.parametrize(
    ("t_final", "delay", "limit"), [(40.0, 0, math.inf), (40.0, 1, 0.4)], ids=["40s", "delay+limit"]
)
def test_core_against_solve_ivp_between_samples(
    ctrl: Any, t_final: float, delay: int, limit: float
) -> None:
    res = ppr_rs.simulate(
        ctrl,
        x0=X0,
        t_final=t_final,
        dt=1e-3,
        control_rate=100.0,
        control_delay=delay,
        actuator=ppr_rs.Actuator(limit=limit),
        record_every=10,
    )
    states, _ = held_command_solution(ctrl, X0, 100.0, t_final, delay, limit)
    assert res.status == "ok"
    np.testing.assert_allclose(np.hstack([res.q, res.qdot]), states, rtol=0, atol=1e-7)
    if limit < math.inf:
        assert np.all(np.abs(res.u) <= limit)
        assert np.any(np.abs(res.u_cmd) > limit), "the limit should bind"


# ------------------------------------------------------------------ properties


@pytest.mark.parametrize("ctrl", [PBC, FLAT], ids=["pbc", "flatness"])
def test_sampled_loop_converges_to_continuous_linearly_in_the_period(ctrl: Any) -> None:
    cont = ppr_rs.simulate(ctrl, x0=X0, t_final=2.0)
    errs = []
    for rate in (62.5, 125.0, 250.0, 500.0):  # periods of 16, 8, 4 and 2 steps
        s = ppr_rs.simulate(ctrl, x0=X0, t_final=2.0, control_rate=rate)
        errs.append(float(np.max(np.abs(s.q - cont.q))))
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(1.6 < r < 2.6 for r in ratios), (errs, ratios)


def test_recorded_inputs_respect_the_limits_with_lag() -> None:
    act = ppr_rs.Actuator(limit=(0.3, 0.2, 0.05), time_constant=0.02)
    for ctrl in (PBC, FLAT):
        r = ppr_rs.simulate(ctrl, x0=X0, t_final=3.0, control_rate=200.0, actuator=act)
        assert np.all(np.abs(r.u) <= np.array(act.limit) * (1 + 1e-12))
        assert r.u[0].tolist() == [0.0, 0.0, 0.0]  # the lag starts from rest


def test_noise_statistics_and_seed() -> None:
    sensor = ppr_rs.Sensor(noise_q=(1e-3, 2e-3, 3e-3, 4e-3), noise_qdot=(1e-2, 1e-2, 2e-2, 2e-2))
    kw: dict[str, Any] = {"x0": X0, "t_final": 8.0, "control_rate": 500.0, "record_every": 2}
    a = ppr_rs.simulate(PBC, sensor=sensor, seed=3, **kw)
    b = ppr_rs.simulate(PBC, sensor=sensor, seed=3, **kw)
    c = ppr_rs.simulate(PBC, sensor=sensor, seed=4, **kw)
    assert a == b and not np.array_equal(a.q, c.q)
    # Records fall on the sampling instants (record_every = steps per period).
    for meas, true, sd in (
        (a.q_meas, a.q, sensor.noise_q),
        (a.qdot_meas, a.qdot, sensor.noise_qdot),
    ):
        e = meas - true
        n = e.shape[0]
        assert np.all(np.abs(e.mean(axis=0)) < 5 * np.array(sd) / math.sqrt(n))
        np.testing.assert_allclose(e.std(axis=0), sd, rtol=5 / math.sqrt(2 * n))


def test_zero_noise_sensor_equals_no_sensor() -> None:
    kw: dict[str, Any] = {"x0": X0, "t_final": 2.0, "control_rate": 100.0}
    for ctrl in (PBC, FLAT):
        a = ppr_rs.simulate(ctrl, **kw)
        b = ppr_rs.simulate(ctrl, sensor=ppr_rs.Sensor(noise_q=0.0), seed=99, **kw)
        assert a == b


# ------------------------------------------------------------------ your own law


def test_python_law_equal_to_pbc_reproduces_it() -> None:
    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        u, _ = ref.pbc_control(PBC, t, np.concatenate([q, qdot]))
        return u

    mine = ppr_rs.PythonController(PARAMS, law, traj=TRAJ)
    for rate in (None, 100.0):
        a = ppr_rs.simulate(mine, x0=X0, t_final=0.5, control_rate=rate)
        b = ppr_rs.simulate(PBC, x0=X0, t_final=0.5, control_rate=rate)
        assert np.max(np.abs(a.q - b.q)) < 1e-10
        np.testing.assert_allclose(a.q_ref, b.q_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("rate", [None, 1000.0, 100.0, 40.0])
def test_python_law_q_ref_is_the_plans_bit_for_bit(rate: float | None) -> None:
    # Before, in and after the motion (0.2 s to 1.5 s): the desired q a Python law's run
    # records, four times at once where the plan moves, is the built-in laws' bit for bit.
    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    mine = ppr_rs.PythonController(PARAMS, law, traj=TRAJ)
    kw: dict[str, Any] = {"x0": X0, "t_final": 1.7, "control_rate": rate}
    a = ppr_rs.simulate(mine, **kw)
    b = ppr_rs.simulate(PBC, **kw)
    assert a.status == b.status == "ok" and a.q_ref.shape == (1701, 4)
    np.testing.assert_array_equal(a.q_ref, b.q_ref)
    assert np.ptp(a.q_ref[:, 2]) > 0.1  # theta_d moved


def test_python_law_exception_stops_with_partial_result() -> None:
    class Boom(RuntimeError):
        pass

    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float, float]:
        if t >= 0.25:
            raise Boom("stop here")
        return (0.0, 0.0, 0.0)

    with pytest.raises(Boom, match="stop here") as info:
        ppr_rs.simulate(
            ppr_rs.PythonController(PARAMS, law), x0=X0, t_final=1.0, control_rate=100.0
        )
    partial = info.value.result  # type: ignore[attr-defined]
    assert isinstance(partial, ppr_rs.SimResult) and partial.status == "diverged"
    assert 0.2 <= partial.t[-1] < 0.25
    assert np.all(np.isfinite(partial.q)) and np.all(np.isfinite(partial.u))
    ok = ppr_rs.simulate(PBC, x0=X0, t_final=0.1)  # the process is usable afterwards
    assert ok.status == "ok"


@pytest.mark.parametrize("sim", [ppr_rs.simulate, ref.simulate], ids=["core", "reference"])
def test_a_non_finite_measurement_ends_the_kept_records(sim: Any) -> None:
    # A law that ignores its measurement keeps the command finite while a quantisation step
    # too fine for xB makes the measured xB infinite (x / 1e-320 overflows): the records end
    # before the first point where that measurement is in force (one period of delay here),
    # in the core and in the reference alike.
    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return np.zeros(3)

    sensor = ppr_rs.Sensor(resolution_q=(1e-320, 0.0, 0.0, 0.0))
    kw: dict[str, Any] = {"x0": X0, "t_final": 0.1, "control_rate": 100.0}
    mine = ppr_rs.PythonController(PARAMS, law)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # handled divergence, not a numerical warning
        res = sim(mine, sensor=sensor, control_delay=1, **kw)
    assert res.status == "diverged" and len(res) == 10
    assert res.t_diverged == pytest.approx(0.01)
    for f in FIELDS:
        assert np.all(np.isfinite(getattr(res, f))), f
    # The same run with a representable step keeps every point.
    fine = ppr_rs.Sensor(resolution_q=(1e-300, 0.0, 0.0, 0.0))
    ok = sim(mine, sensor=fine, control_delay=1, **kw)
    assert ok.status == "ok" and len(ok) == 101


@pytest.mark.parametrize(
    ("law", "exc"),
    [
        (lambda t, q, qd: (1.0, 2.0), ValueError),
        (lambda t, q, qd: "abc", TypeError),
        (lambda t, q, qd: None, TypeError),
        (lambda t, q, qd: (math.nan, 0.0, 0.0), ValueError),
    ],
    ids=["shape", "str", "none", "nan"],
)
def test_python_law_bad_return_names_law(law: Any, exc: type[Exception]) -> None:
    with pytest.raises(exc, match="law"):
        ppr_rs.simulate(ppr_rs.PythonController(PARAMS, law), x0=X0, t_final=0.1)


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"control_rate": 0.0}, "control_rate"),
        ({"control_rate": -100.0}, "control_rate"),
        ({"control_rate": 300.0}, "control_rate"),
        ({"control_rate": math.nan}, "control_rate"),
        ({"control_rate": "100"}, "control_rate"),
        ({"control_rate": 100.0, "control_delay": -1}, "control_delay"),
        ({"control_delay": 1}, "control_delay"),
        ({"sensor": ppr_rs.Sensor(noise_q=1e-3)}, "control_rate"),
        ({"control_rate": 100.0, "sensor": 1e-3}, "sensor"),
        ({"control_rate": 100.0, "actuator": (1, 1, 1)}, "actuator"),
        ({"control_rate": 100.0, "seed": -1}, "seed"),
        ({"control_rate": 100.0, "seed": "0"}, "seed"),
    ],
)
def test_bad_sampled_keywords_name_the_field(kwargs: dict[str, Any], field: str) -> None:
    for fn in (ppr_rs.simulate, ref.simulate):
        with pytest.raises((ValueError, TypeError), match=field):
            fn(PBC, x0=X0, t_final=0.1, **kwargs)
    assert ppr_rs.simulate(PBC, x0=X0, t_final=0.05).status == "ok"
