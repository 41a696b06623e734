"""The hardware around a digital controller: the sensor it reads and the actuator it drives.

Both are frozen, validated values with ``replace()``, used by ``simulate``, ``monte_carlo`` and
``reference.simulate`` when a ``control_rate`` is given (see ``docs/sampled_data.md``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from ._checks import check_real, real_array

__all__ = ["VELOCITY_MODES", "Actuator", "Sensor"]

#: How the sensor obtains the rates: measured (with their own noise) or differenced positions.
VELOCITY_MODES: tuple[str, ...] = ("measured", "difference")


def _channels(name: str, value: Any, n: int, *, lower: float, strict: bool) -> tuple[float, ...]:
    """One value for every channel, or ``n`` values; each finite (inf allowed when lower > 0)
    and ``>= lower`` (``> lower`` when ``strict``)."""
    arr = real_array(name, value, finite=False, what=f"one or {n} real numbers")
    if arr.shape == ():
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be one value or {n}, got shape {arr.shape}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} must not be NaN, got {arr.tolist()}")
    bad = arr <= lower if strict else arr < lower
    if np.any(bad):
        op = ">" if strict else ">="
        raise ValueError(f"{name} must be {op} {lower:g}, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


def _finite(name: str, values: tuple[float, ...]) -> tuple[float, ...]:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} must be finite, got {list(values)}")
    return values


@dataclasses.dataclass(frozen=True)
class Sensor:
    """What the digital controller measures at each sampling instant ``t_k = k / control_rate``.

    The measurement is ``q_meas = round_to(q + noise_q * z_q, resolution_q)`` and
    ``qdot_meas = qdot + noise_qdot * z_qdot``, with ``z`` independent standard normals per channel
    and instant (drawn from the counter-based stream of ``seed``, see :mod:`ppr_rs.noise`);
    ``round_to(v, r) = r * round(v / r)`` (half to even), exact when ``r = 0``.
    With ``velocity="difference"`` the rates are instead the backward difference of the measured
    positions over one period, ``(q_meas[k] - q_meas[k-1]) * control_rate`` (zero at ``k = 0``),
    and ``noise_qdot`` must be zero.

    Parameters
    ----------
    noise_q : float or 4 floats, >= 0
        Standard deviation of the position noise on ``(xB, yB, theta, theta2)`` [m, m, rad, rad].
    noise_qdot : float or 4 floats, >= 0
        Standard deviation of the rate noise [m/s, m/s, rad/s, rad/s] (``velocity="measured"``).
    resolution_q : float or 4 floats, >= 0
        Quantisation step of the positions (encoder resolution) [m, m, rad, rad]; 0 is exact.
    velocity : {"measured", "difference"}
        Where the rates come from.
    """

    noise_q: Sequence[float] | float = (0.0, 0.0, 0.0, 0.0)
    noise_qdot: Sequence[float] | float = (0.0, 0.0, 0.0, 0.0)
    resolution_q: Sequence[float] | float = (0.0, 0.0, 0.0, 0.0)
    velocity: Literal["measured", "difference"] = "measured"

    def __post_init__(self) -> None:
        for name in ("noise_q", "noise_qdot", "resolution_q"):
            v = _channels(name, getattr(self, name), 4, lower=0.0, strict=False)
            object.__setattr__(self, name, _finite(name, v))
        if not isinstance(self.velocity, str) or self.velocity not in VELOCITY_MODES:
            raise ValueError(
                f"velocity must be one of {', '.join(map(repr, VELOCITY_MODES))}, "
                f"got {self.velocity!r}"
            )
        if self.velocity == "difference" and any(self.noise_qdot):  # type: ignore[arg-type]
            raise ValueError(
                'noise_qdot must be 0 with velocity="difference" (the rates are differenced '
                "positions and carry their noise)"
            )

    @property
    def noisy(self) -> bool:
        """Whether any channel has noise."""
        return any(self.noise_q) or any(self.noise_qdot)  # type: ignore[arg-type]

    @property
    def exact(self) -> bool:
        """Whether the measurement equals the state (no noise, no quantisation, measured rates)."""
        return (
            not self.noisy
            and not any(self.resolution_q)  # type: ignore[arg-type]
            and self.velocity == "measured"
        )

    def as_array(self) -> npt.NDArray[np.float64]:
        """Shape (13,): ``noise_q`` (4), ``noise_qdot`` (4), ``resolution_q`` (4), then
        1.0 for ``velocity="difference"`` or 0.0."""
        out = np.array(
            [*self.noise_q, *self.noise_qdot, *self.resolution_q],  # type: ignore[misc]
            dtype=np.float64,
        )
        return np.append(out, 1.0 if self.velocity == "difference" else 0.0)

    def replace(self, **changes: Any) -> Sensor:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class Actuator:
    """What stands between the held command and the plant.

    The command in force is clipped to ``±limit`` per input; with ``time_constant`` tau > 0 the
    applied input follows ``tau u_a' = clip(u_cmd) - u_a`` from ``u_a(0) = 0`` (a first-order lag,
    integrated as extra plant states by the same RK4), otherwise ``u_a = clip(u_cmd)``.

    Parameters
    ----------
    limit : float or 3 floats, > 0 (inf allowed)
        Saturation of ``(F1 [N], F2 [N], T [N·m])``.
    time_constant : float, >= 0
        Lag tau [s] of every input; 0 is none.
    """

    limit: Sequence[float] | float = (math.inf, math.inf, math.inf)
    time_constant: float = 0.0

    def __post_init__(self) -> None:
        lim = _channels("limit", self.limit, 3, lower=0.0, strict=True)
        object.__setattr__(self, "limit", lim)
        tau = check_real("time_constant", self.time_constant)
        if not math.isfinite(tau) or tau < 0:
            raise ValueError(f"time_constant must be finite and >= 0, got {tau!r}")
        object.__setattr__(self, "time_constant", tau)

    @property
    def ideal(self) -> bool:
        """Whether the actuator passes the command through unchanged."""
        return self.time_constant == 0.0 and all(
            math.isinf(v)
            for v in self.limit  # type: ignore[union-attr]
        )

    def as_array(self) -> npt.NDArray[np.float64]:
        """Shape (4,): ``limit`` (3) then ``time_constant``."""
        return np.array([*self.limit, self.time_constant], dtype=np.float64)  # type: ignore[misc]

    def replace(self, **changes: Any) -> Actuator:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
