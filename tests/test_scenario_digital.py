"""Scenario files: the [sampling], [sensor] and [actuator] tables (strict keys, one-line errors,
round trip, and the runs they stand for)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs.scenario import Scenario, ScenarioError, load_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

BASE: dict[str, Any] = {
    "t_final": 1.0,
    "dt": 1e-3,
    "plan": {
        "kind": "rest_to_rest",
        "start": [0.5, 0.5, 0.7],
        "goal": [0.7, 0.6, 0.9],
        "t0": 0.1,
        "t1": 0.8,
    },
    "controllers": {"pbc": {}, "flatness": {}},
}


def scen(**tables: Any) -> Scenario:
    return Scenario.from_dict({**BASE, **tables})


def test_tables_build_the_simulate_keywords_and_round_trip() -> None:
    s = scen(
        sampling={"control_rate": 100.0, "control_delay": 2, "seed": 5},
        sensor={"noise_q": [1e-3, 1e-3, 2e-3, 2e-3], "resolution_q": 1e-4},
        actuator={"limit": [1.0, 1.0, 0.2], "time_constant": 0.01},
    )
    d = s.digital
    assert d is not None
    assert d.kwargs()["control_rate"] == 100.0 and d.control_delay == 2 and d.seed == 5
    assert d.sensor == ppr_rs.Sensor(noise_q=(1e-3, 1e-3, 2e-3, 2e-3), resolution_q=1e-4)
    assert d.actuator == ppr_rs.Actuator(limit=(1.0, 1.0, 0.2), time_constant=0.01)
    assert Scenario.from_dict(s.to_dict()) == s
    assert not s.is_paper()


def test_a_scenario_run_equals_simulate_with_the_same_keywords() -> None:
    s = scen(
        sampling={"control_rate": 200.0, "seed": 3},
        sensor={"noise_q": 1e-3},
        actuator={"limit": 0.5},
    )
    runs = s.run()
    traj = s.trajectory()
    for label, ctrl in s.build_controllers(traj).items():
        direct = ppr_rs.simulate(
            ctrl,
            x0=s.initial_state(traj),
            t_final=1.0,
            dt=1e-3,
            control_rate=200.0,
            sensor=ppr_rs.Sensor(noise_q=1e-3),
            actuator=ppr_rs.Actuator(limit=0.5),
            seed=3,
        )
        assert np.array_equal(runs[label].q, direct.q)
        assert np.array_equal(runs[label].u_cmd, direct.u_cmd)
        assert np.all(np.abs(runs[label].u) <= 0.5)


def test_infinite_limit_and_continuous_default() -> None:
    s = scen(sampling={"control_rate": 100.0}, actuator={"limit": [math.inf, 1.0, "inf"]})
    assert s.digital is not None and s.digital.actuator is not None
    assert s.digital.actuator.limit == (math.inf, 1.0, math.inf)
    assert Scenario.from_dict(s.to_dict()) == s
    assert scen().digital is None


@pytest.mark.parametrize(
    ("tables", "key"),
    [
        ({"sensor": {"noise_q": 1e-3}}, "sensor"),
        ({"actuator": {"limit": 1.0}}, "actuator"),
        ({"sampling": {}}, "sampling.control_rate"),
        ({"sampling": {"control_rate": -1.0}}, "sampling.control_rate"),
        ({"sampling": {"control_rate": 300.0}}, "sampling.control_rate"),  # not whole steps
        ({"sampling": {"control_rate": 100.0, "rate": 1}}, "sampling.rate"),
        ({"sampling": {"control_rate": 100.0, "control_delay": -1}}, "sampling.control_delay"),
        ({"sampling": {"control_rate": 100.0, "seed": -3}}, "sampling.seed"),
        ({"sampling": {"control_rate": 100.0}, "sensor": {"noise_q": -1.0}}, "sensor.noise_q"),
        ({"sampling": {"control_rate": 100.0}, "sensor": {"noise_q": [1, 2]}}, "sensor.noise_q"),
        (
            {"sampling": {"control_rate": 100.0}, "sensor": {"velocity": "kalman"}},
            "sensor.velocity",
        ),
        ({"sampling": {"control_rate": 100.0}, "sensor": {"gain": 1}}, "sensor.gain"),
        ({"sampling": {"control_rate": 100.0}, "actuator": {"limit": 0.0}}, "actuator.limit"),
        (
            {"sampling": {"control_rate": 100.0}, "actuator": {"time_constant": -0.1}},
            "actuator.time_constant",
        ),
        ({"sampling": {"control_rate": 100.0}, "actuator": {"limit": "big"}}, "actuator.limit"),
    ],
)
def test_bad_tables_name_the_key(tables: dict[str, Any], key: str) -> None:
    with pytest.raises(ScenarioError) as info:
        scen(**tables)
    assert info.value.key == key, str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("name", ["sampled_100hz", "noisy_encoders", "limited_actuators"])
def test_example_files_load_and_run(name: str) -> None:
    s = load_scenario(EXAMPLES / f"{name}.toml")
    assert s.digital is not None
    short = dataclasses.replace(s, t_final=2.0)
    for res in short.run().values():
        assert res.status == "ok"
        assert res.sampled


@pytest.mark.parametrize("kind", ["rest_to_rest", "waypoints"])
def test_plan_profile_key(kind: str) -> None:
    plan: dict[str, Any] = (
        {"kind": kind, "start": [0.5, 0.5, 0.7], "goal": [0.7, 0.6, 0.9], "t0": 0.1, "t1": 0.8}
        if kind == "rest_to_rest"
        else {"kind": kind, "points": [[0.5, 0.5, 0.7], [0.7, 0.6, 0.9]], "times": [0.1, 0.8]}
    )
    default = Scenario.from_dict({**BASE, "plan": plan})
    sym = Scenario.from_dict({**BASE, "plan": {**plan, "profile": "symmetric"}})
    assert default.plan.profile == "paper" and sym.plan.profile == "symmetric"
    g = 0.3 * 0.1 + 0.1  # a time inside the motion
    a, b = default.trajectory().eval(g), sym.trajectory().eval(g)
    assert not np.array_equal(a, b)
    assert Scenario.from_dict(sym.to_dict()) == sym
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict({**BASE, "plan": {**plan, "profile": "cubic"}})
    assert info.value.key == "plan.profile"
