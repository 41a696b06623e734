"""Additive input disturbances on ``(F1, F2, T)``, applied at the plant."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_finite, real_array

__all__ = ["DISTURBANCE_FIELDS", "Disturbance"]

#: Per-input fields, in the order the core stores them.
DISTURBANCE_FIELDS: tuple[str, ...] = (
    "constant",
    "step",
    "step_time",
    "sin_amp",
    "sin_freq",
    "sin_phase",
)


def _triple(name: str, value: Any) -> tuple[float, float, float]:
    label = f"disturbance {name}"
    if not isinstance(value, (list, tuple, np.ndarray)) or np.ndim(value) == 0:
        v = check_finite(label, value)
        return (v, v, v)
    arr = real_array(label, value, (3,), what="one real number or 3 (F1, F2, T)")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """Input disturbance, for each input i:

    ``d_i(t) = constant_i + step_i [t >= step_time_i] + sin_amp_i sin(sin_freq_i t + sin_phase_i)``.

    Each field is one value (the same for every input) or three, for ``(F1 [N], F2 [N], T [N·m])``.
    ``step_time`` is in s, ``sin_freq`` in rad/s, ``sin_phase`` in rad. The disturbance is added to
    the controller's command at the plant; ``SimResult.u`` records the command.
    """

    constant: Sequence[float] | float = 0.0
    step: Sequence[float] | float = 0.0
    step_time: Sequence[float] | float = 0.0
    sin_amp: Sequence[float] | float = 0.0
    sin_freq: Sequence[float] | float = 0.0
    sin_phase: Sequence[float] | float = 0.0

    def __post_init__(self) -> None:
        for name in DISTURBANCE_FIELDS:
            object.__setattr__(self, name, _triple(name, getattr(self, name)))

    def as_array(self) -> npt.NDArray[np.float64]:
        """Shape (18,): for each input, the six fields in ``DISTURBANCE_FIELDS`` order."""
        table = np.array([getattr(self, f) for f in DISTURBANCE_FIELDS], dtype=np.float64)  # (6, 3)
        out: npt.NDArray[np.float64] = np.ascontiguousarray(table.T.reshape(-1))
        return out

    def __call__(self, t: float) -> npt.NDArray[np.float64]:
        """d(t), shape (3,)."""
        tab = self.as_array().reshape(3, 6)
        out: npt.NDArray[np.float64] = tab[:, 0].copy()
        out += np.where(t >= tab[:, 2], tab[:, 1], 0.0)
        out += tab[:, 3] * np.sin(tab[:, 4] * t + tab[:, 5])
        return out

    @property
    def active(self) -> bool:
        """Whether any channel is non-zero."""
        tab = self.as_array().reshape(3, 6)
        return bool(np.any(tab[:, [0, 1, 3]] != 0.0))
