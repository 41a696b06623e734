"""Validation of simulation arguments, shared by the Rust facade and the reference."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt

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


def _real(name: str, value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    return float(value)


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
    tf = _real("t_final", t_final)
    if not math.isfinite(tf) or tf <= 0:
        raise ValueError(f"t_final must be finite and > 0, got {tf}")
    h = _real("dt", dt)
    if not math.isfinite(h) or h <= 0:
        raise ValueError(f"dt must be finite and > 0, got {h}")
    if isinstance(record_every, (bool, np.bool_)) or not isinstance(
        record_every, (int, np.integer)
    ):
        raise TypeError(f"record_every must be an int, got {type(record_every).__name__}")
    rec = int(record_every)
    if rec < 1:
        raise ValueError(f"record_every must be >= 1, got {rec}")
    bound = _real("state_bound", state_bound)
    if not bound > 0:
        raise ValueError(f"state_bound must be > 0, got {bound}")
    ratio = tf / h
    if ratio > MAX_STEPS:
        raise ValueError(
            f"t_final/dt = {ratio:.3g} steps exceeds the cap of {MAX_STEPS:.3g} steps; raise dt"
        )
    n_steps = steps_for(tf, h)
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
