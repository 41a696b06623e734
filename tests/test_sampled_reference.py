"""The reference's sampled-data loop against an independent check: the law evaluated at the
sampling instants, the command held (delayed, clipped, lagged), the plant integrated between
samples by scipy's solve_ivp at tight tolerance."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs._sampled import run_reference, sampled_config
from ppr_rs.hardware import Actuator, Sensor

from sampled_check import held_command_solution

PARAMS = ppr_rs.RobotParams()
TRAJ = ppr_rs.plan.rest_to_rest(start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.2, t1=1.5)
X0 = np.array([0.45, 0.55, 0.7, 0.75, 0.0, 0.0, 0.0, 0.0])
CTRLS = {
    "pbc": ppr_rs.PassivityController(PARAMS, TRAJ),
    "flatness": ppr_rs.FlatnessController(PARAMS, TRAJ, poles=(-2, -2.5, -3, -3.5)),
}


@pytest.mark.parametrize("kind", ["pbc", "flatness"])
@pytest.mark.parametrize(
    ("delay", "limit", "tau"),
    [(0, math.inf, 0.0), (1, math.inf, 0.0), (1, 0.4, 0.0), (0, 0.5, 0.03)],
)
def test_reference_matches_held_command_integrated_by_solve_ivp(
    kind: str, delay: int, limit: float, tau: float
) -> None:
    ctrl = CTRLS[kind]
    rate, dt, t_final = 100.0, 1e-3, 2.0
    sc = sampled_config(dt, rate, delay, actuator=Actuator(limit=limit, time_constant=tau))
    assert sc is not None
    run = run_reference(ctrl, PARAMS, X0, round(t_final / dt), dt, 10, 1e6, None, sc)
    states, forced = held_command_solution(ctrl, X0, rate, t_final, delay, limit, tau)
    assert run.status == "ok"
    got = np.hstack([run.q, run.qdot])  # one record per period (record_every = 10 = n_per)
    assert got.shape == states.shape
    np.testing.assert_allclose(got, states, rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.u_cmd[:-1], forced, rtol=0, atol=1e-7)
    if limit < math.inf:
        assert np.all(np.abs(run.u) <= limit)
        assert np.any(np.abs(run.u_cmd) > limit), "the limit should bind somewhere"


def test_zero_noise_sensor_equals_no_sensor() -> None:
    ctrl = CTRLS["pbc"]
    a = sampled_config(1e-3, 50.0, 0, sensor=None)
    b = sampled_config(1e-3, 50.0, 0, sensor=Sensor(noise_q=0.0, noise_qdot=0.0), seed=5)
    assert a is not None and b is not None
    ra = run_reference(ctrl, PARAMS, X0, 500, 1e-3, 1, 1e6, None, a)
    rb = run_reference(ctrl, PARAMS, X0, 500, 1e-3, 1, 1e6, None, b)
    np.testing.assert_array_equal(ra.q, rb.q)
    np.testing.assert_array_equal(ra.u, rb.u)


def test_noise_is_seeded_and_measured_state_carries_it() -> None:
    ctrl = CTRLS["pbc"]
    sensor = Sensor(noise_q=(1e-3, 1e-3, 2e-3, 2e-3), noise_qdot=1e-2)
    runs = [
        run_reference(
            ctrl,
            PARAMS,
            X0,
            1000,
            1e-3,
            2,
            1e6,
            None,
            sampled_config(1e-3, 500.0, 0, sensor, None, s),
        )
        for s in (1, 1, 2)
    ]
    np.testing.assert_array_equal(runs[0].q, runs[1].q)
    assert not np.array_equal(runs[0].q, runs[2].q)
    err = runs[0].q_meas - runs[0].q  # record_every = 2 = n_per: each record is a sample instant
    std = err.std(axis=0)
    n = err.shape[0]
    np.testing.assert_allclose(std, sensor.noise_q, rtol=5 / math.sqrt(2 * n))


def test_difference_velocity_and_quantisation() -> None:
    ctrl = CTRLS["pbc"]
    sensor = Sensor(resolution_q=1e-3, velocity="difference")
    sc = sampled_config(1e-3, 100.0, 0, sensor)
    assert sc is not None
    run = run_reference(ctrl, PARAMS, X0, 300, 1e-3, 10, 1e6, None, sc)
    qm = run.q_meas
    np.testing.assert_allclose(qm / 1e-3, np.round(qm / 1e-3), atol=1e-9)
    np.testing.assert_array_equal(run.qdot_meas[0], np.zeros(4))
    np.testing.assert_allclose(run.qdot_meas[1:], np.diff(qm, axis=0) * 100.0, rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"control_rate": 0.0}, "control_rate"),
        ({"control_rate": -5.0}, "control_rate"),
        ({"control_rate": 300.0}, "control_rate"),  # 1/(300 * 1e-3) is not whole
        ({"control_rate": "100"}, "control_rate"),
        ({"control_rate": 100.0, "control_delay": -1}, "control_delay"),
        ({"control_rate": 100.0, "control_delay": 1.5}, "control_delay"),
        ({"control_rate": None, "control_delay": 1}, "control_delay"),
        ({"control_rate": None, "sensor": Sensor(noise_q=1e-3)}, "control_rate"),
        ({"control_rate": 100.0, "sensor": "exact"}, "sensor"),
        ({"control_rate": 100.0, "actuator": 5.0}, "actuator"),
        ({"control_rate": 100.0, "seed": -1}, "seed"),
        ({"control_rate": 100.0, "seed": 1.5}, "seed"),
    ],
)
def test_bad_sampled_settings_name_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises((ValueError, TypeError), match=field):
        sampled_config(1e-3, **kwargs)
