"""Validation of simulation arguments, shared by the Rust facade, the reference and the batch.

One rule for each argument, so that ``simulate``, ``reference.simulate`` and ``monte_carlo``
accept and refuse the same values with the same messages:

- :func:`horizon`: ``t_final`` and ``dt`` finite and > 0, at least one whole step
  (``dt <= t_final``) and at most ``MAX_STEPS`` steps; ``state_bound`` > 0 (``inf`` allowed);
- :func:`record_count`: ``record_every`` an int in ``1..n_steps``, at most ``MAX_RECORDS``
  recorded samples;
- :func:`initial_state`: ``x0`` as 8 numbers, a mapping from :data:`STATE_NAMES` (the names
  not given keep their value in :data:`PAPER_X0`) or ``"matched"`` (at rest on the plan).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ._checks import check_finite, check_instance, check_int, check_positive, check_real, real_array
from .params import RobotParams

if TYPE_CHECKING:
    from .plan import Trajectory

__all__ = [
    "MAX_RECORDS",
    "MAX_STEPS",
    "PAPER_X0",
    "STATE_BOUND",
    "STATE_NAMES",
    "SimConfig",
    "check_int",
    "horizon",
    "initial_state",
    "record_count",
    "sim_config",
    "state_from_mapping",
    "steps_for",
]

#: The paper's initial condition (Section 5): xB = yB = 0.4 m, theta = theta2 = 0.6 rad, at rest.
PAPER_X0: tuple[float, ...] = (0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0)
#: Names of the state entries, in ``x0`` order (m, m, rad, rad, m/s, m/s, rad/s, rad/s).
STATE_NAMES: tuple[str, ...] = (
    "xB",
    "yB",
    "theta",
    "theta2",
    "xB_dot",
    "yB_dot",
    "theta_dot",
    "theta2_dot",
)
#: Largest number of RK4 steps one run may take.
MAX_STEPS = 2_000_000_000
#: Largest number of recorded samples one run may hold (about 0.2 GB per million).
MAX_RECORDS = 20_000_000
#: Default divergence bound: a run diverges when any state entry exceeds it in magnitude.
STATE_BOUND = 1.0e6

_X0_WHAT = '8 real numbers (xB, yB, theta, theta2 and their rates), a mapping or "matched"'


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


def horizon(t_final: Any, dt: Any, state_bound: Any) -> tuple[float, float, int, float]:
    """Check the horizon, the step and the divergence bound.

    Returns
    -------
    (t_final, dt, n_steps, state_bound) : (float, float, int, float)
        ``n_steps = ceil(t_final / dt)`` (exact multiples not rounded up), ``1 <= n_steps <=
        MAX_STEPS``.

    Raises
    ------
    TypeError, ValueError
        Naming the argument: ``t_final`` or ``dt`` not finite and > 0, ``dt > t_final`` (no
        whole step), more than ``MAX_STEPS`` steps, ``state_bound`` NaN or <= 0.
    """
    tf = check_positive("t_final", t_final)
    h = check_positive("dt", dt)
    bound = check_real("state_bound", state_bound)
    if not bound > 0:
        raise ValueError(f"state_bound must be > 0 (inf allowed), got {bound}")
    if h > tf * (1.0 + 1e-12):
        raise ValueError(
            f"dt = {h:g} s is longer than t_final = {tf:g} s: the run would not hold one "
            "whole step; lower dt"
        )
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
        return max(1, int(n))
    return math.ceil(ratio)


def record_count(record_every: Any, n_steps: int) -> tuple[int, int]:
    """Check ``record_every`` against a run of ``n_steps`` steps.

    Returns
    -------
    (record_every, n_records) : (int, int)
        ``n_records = n_steps // record_every + 1``.

    Raises
    ------
    TypeError, ValueError
        ``record_every`` not an int >= 1, larger than the run (only ``t = 0`` would be
        recorded), or more than ``MAX_RECORDS`` samples.
    """
    rec = check_int("record_every", record_every, 1)
    if rec > n_steps:
        raise ValueError(
            f"record_every = {rec} is larger than the run ({n_steps} step(s)): only t = 0 would "
            "be recorded; lower record_every"
        )
    n_records = n_steps // rec + 1
    if n_records > MAX_RECORDS:
        raise ValueError(
            f"the run would record {n_records} samples, over the cap of {MAX_RECORDS}; "
            "raise record_every or dt"
        )
    return rec, n_records


def _suggest(name: str) -> str:
    """``" (did you mean 'xB_dot'?)"`` for an old-style rate name such as ``xBdot``."""
    if name.endswith("dot") and not name.endswith("_dot"):
        fixed = name[:-3] + "_dot"
        if fixed in STATE_NAMES:
            return f" (did you mean {fixed!r}?)"
    return ""


def state_from_mapping(
    name: str, values: Mapping[Any, Any], default: Any = PAPER_X0
) -> npt.NDArray[np.float64]:
    """An (8,) state from a mapping of some of :data:`STATE_NAMES` to numbers.

    The names not given keep their value in ``default`` (the paper's initial state).

    Raises
    ------
    ValueError
        An unknown name (the message lists the valid ones and suggests the ``_dot`` spelling
        for ``xBdot``-style names) or a non-finite value.
    TypeError
        A key is not a string or a value is not a real number.
    """
    out = np.array(default, dtype=np.float64)
    for key, value in values.items():
        if not isinstance(key, str):
            raise TypeError(f"{name} names must be strings, got {key!r}")
        if key not in STATE_NAMES:
            raise ValueError(
                f"{name}: unknown state name {key!r}{_suggest(key)}; "
                f"expected among {list(STATE_NAMES)}"
            )
        out[STATE_NAMES.index(key)] = check_finite(f"{name} {key}", value)
    return out


def initial_state(
    x0: Any, traj: Trajectory | None = None, params: RobotParams | None = None
) -> npt.NDArray[np.float64]:
    """``x0`` as a new (8,) float array.

    Parameters
    ----------
    x0 : array_like of 8 floats, mapping or "matched"
        ``[xB, yB, theta, theta2, xB_dot, yB_dot, theta_dot, theta2_dot]`` (m, rad, m/s,
        rad/s); a mapping from some of these names (the others from ``PAPER_X0``); or
        ``"matched"``: at rest on ``traj`` at ``t = 0``
        (:func:`ppr_rs.flatness.matched_state` on ``params``).
    traj, params : Trajectory and RobotParams, optional
        The controller's plan and model, needed by ``"matched"``.

    Raises
    ------
    TypeError, ValueError
        Naming ``x0`` (or ``x0 <name>``).
    """
    if isinstance(x0, str):
        if x0 != "matched":
            raise TypeError(f"x0 must be {_X0_WHAT}, got the string {x0!r}")
        if traj is None or params is None:
            raise ValueError('x0="matched" needs a controller with a plan')
        from .flatness import matched_state

        x = matched_state(traj, params, 0.0)
        if not np.all(np.isfinite(x)):
            raise ValueError(f'x0="matched" is not finite on this plan and model: {x.tolist()}')
        return x
    if isinstance(x0, Mapping):
        return state_from_mapping("x0", x0)
    return real_array("x0", x0, (8,), what=_X0_WHAT)


def sim_config(
    params: RobotParams,
    x0: Any,
    t_final: Any,
    dt: Any,
    plant: Any,
    record_every: Any,
    state_bound: Any = STATE_BOUND,
    *,
    traj: Trajectory | None = None,
) -> SimConfig:
    """Check and normalise the arguments of ``simulate``.

    ``traj`` (the controller's plan) is needed for ``x0="matched"``. Raises ValueError or
    TypeError naming the field.
    """
    tf, h, n_steps, bound = horizon(t_final, dt, state_bound)
    x = initial_state(x0, traj, params)
    rec, n_records = record_count(record_every, n_steps)
    plant_p = params if plant is None else check_instance("plant", plant, RobotParams,
                                                          "a RobotParams or None")  # fmt: skip
    return SimConfig(x, tf, h, rec, n_steps, n_records, bound, plant_p)
