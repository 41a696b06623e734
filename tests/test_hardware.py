"""``ppr_rs.hardware``: the Sensor and Actuator values (validation, broadcasting, replace)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from ppr_rs.hardware import Actuator, Sensor


def test_defaults_are_ideal() -> None:
    assert Sensor().exact and not Sensor().noisy
    assert Actuator().ideal
    assert Sensor().as_array().shape == (13,)
    assert np.array_equal(Actuator().as_array()[:3], [math.inf] * 3)


def test_one_value_broadcasts_to_every_channel() -> None:
    s = Sensor(noise_q=1e-3, resolution_q=(1e-4, 1e-4, 2e-3, 2e-3))
    assert s.noise_q == (1e-3,) * 4
    assert s.noisy and not s.exact
    a = Actuator(limit=5.0, time_constant=0.02)
    assert a.limit == (5.0, 5.0, 5.0) and not a.ideal


def test_frozen_and_replace_validates() -> None:
    s = Sensor(noise_q=1e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.noise_q = (0.0,) * 4  # type: ignore[misc]
    assert s.replace(velocity="difference").velocity == "difference"
    with pytest.raises(ValueError, match="noise_q"):
        s.replace(noise_q=-1.0)
    a = Actuator(limit=(1.0, 2.0, 3.0))
    assert a.replace(time_constant=0.1).limit == (1.0, 2.0, 3.0)


BAD: list[tuple[type, str, Any, type[Exception]]] = [
    (Sensor, "noise_q", -1e-3, ValueError),
    (Sensor, "noise_q", float("nan"), ValueError),
    (Sensor, "noise_q", float("inf"), ValueError),
    (Sensor, "noise_q", (1, 2, 3), ValueError),
    (Sensor, "noise_q", "0.1", TypeError),
    (Sensor, "noise_q", 1j, TypeError),
    (Sensor, "noise_q", None, TypeError),
    (Sensor, "noise_qdot", [True] * 4, TypeError),
    (Sensor, "resolution_q", -1.0, ValueError),
    (Sensor, "resolution_q", 10**400, ValueError),
    (Sensor, "velocity", "estimated", ValueError),
    (Sensor, "velocity", None, ValueError),
    (Actuator, "limit", 0.0, ValueError),
    (Actuator, "limit", -1.0, ValueError),
    (Actuator, "limit", float("nan"), ValueError),
    (Actuator, "limit", (1.0, 2.0), ValueError),
    (Actuator, "limit", "5", TypeError),
    (Actuator, "time_constant", -0.1, ValueError),
    (Actuator, "time_constant", float("inf"), ValueError),
    (Actuator, "time_constant", "0.1", TypeError),
    (Actuator, "time_constant", True, TypeError),
    (Actuator, "time_constant", Sensor, TypeError),
]


@pytest.mark.parametrize(("cls", "field", "value", "exc"), BAD)
def test_bad_values_name_the_field(cls: type, field: str, value: Any, exc: type[Exception]) -> None:
    with pytest.raises(exc, match=field):
        cls(**{field: value})


def test_difference_velocity_refuses_rate_noise() -> None:
    with pytest.raises(ValueError, match="noise_qdot"):
        Sensor(noise_qdot=1e-3, velocity="difference")
