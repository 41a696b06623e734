"""Validation of simulation arguments, shared by the Rust facade and the reference."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_real
from .params import RobotParams

__all__ = ["MAX_RECORDS", "MAX_STEPS", "PAPER_X0", "STATE_BOUND", "SimConfig", "sim_config"]

#: The paper's initial condition (Section 5): xB = yB = 0.4 m, theta = theta2 = 0.6 rad, at rest.
PAPER_X0: tuple[float, ...] = (0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0)
#: Largest number of RK4 steps one run may take.
MAX_STEPS = 2_000_000_000
#: Largest number of recorded samples one run may hold (about 0.2 GB per million).
MAX_RECORDS = 20_000_000
#: Default divergence bound: a run diverges when any state entry exceeds it in magnitude.
STATE_BOUND = 1.0e6


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Validated simulation settings."""

    x0: npt.NDArray[np.float64]
    t_final: float
    dt: float
    record_every: int
    n_steps: int
    n_records: int
    state_bound: float
    plant: RobotParams


def check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an int >= ``minimum``, or raise TypeError/ValueError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def horizon(t_final: Any, dt: Any, state_bound: Any) -> tuple[float, float, int, float]:
    """Check the horizon, the step and the divergence bound; return
    ``(t_final, dt, n_steps, state_bound)``. Raises ValueError/TypeError naming the field."""
    tf = check_real("t_final", t_final)
    if not math.isfinite(tf) or tf <= 0:
        raise ValueError(f"t_final must be finite and > 0, got {tf}")
    h = check_real("dt", dt)
    if not math.isfinite(h) or h <= 0:
        raise ValueError(f"dt must be finite and > 0, got {h}")
    bound = check_real("state_bound", state_bound)
    if not bound > 0:
        raise ValueError(f"state_bound must be > 0, got {bound}")
    ratio = tf / h
    if ratio > MAX_STEPS:
        raise ValueError(
            f"t_final/dt = {ratio:.3g} steps exceeds the cap of {MAX_STEPS:.3g} steps; raise dt"
        )
    return tf, h, steps_for(tf, h), bound


def steps_for(t_final: float, dt: float) -> int:
    """Number of RK4 steps covering ``[0, t_final]``: ``ceil(t_final/dt)`` up to rounding."""
    ratio = t_final / dt
    n = round(ratio)
    if abs(ratio - n) <= 1e-9 * max(1.0, ratio):
        return int(n)
    return math.ceil(ratio)


def sim_config(
    params: RobotParams,
    x0: Any,
    t_final: Any,
    dt: Any,
    plant: Any,
    record_every: Any,
    state_bound: Any = STATE_BOUND,
) -> SimConfig:
    """Check and normalise the arguments of ``simulate``.

    Raises ValueError or TypeError naming the field.
    """
    try:
        x = np.array(x0, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            "x0 must be 8 real numbers (xB, yB, theta, theta2 and their rates)"
        ) from exc
    if x.shape != (8,):
        raise ValueError(f"x0 must have 8 values (q and qdot), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be finite, got {x.tolist()}")
    tf, h, n_steps, bound = horizon(t_final, dt, state_bound)
    rec = check_int("record_every", record_every, 1)
    n_records = n_steps // rec + 1
    if n_records > MAX_RECORDS:
        raise ValueError(
            f"the run would record {n_records} samples, over the cap of {MAX_RECORDS}; "
            "raise record_every or dt"
        )
    if plant is None:
        plant_p = params
    elif isinstance(plant, RobotParams):
        plant_p = plant
    else:
        raise TypeError(f"plant must be a RobotParams or None, got {type(plant).__name__}")
    return SimConfig(x, tf, h, rec, n_steps, n_records, bound, plant_p)
