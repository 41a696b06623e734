"""The result of a closed-loop simulation."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["SimResult", "SimulationDiverged"]

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(eq=False)
class SimResult:
    """Recorded closed-loop trajectory.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time [s], ``t[i] = i * dt * record_every``.
    q : ndarray, shape (n, 4)
        ``xB [m], yB [m], theta [rad], theta2 [rad]``.
    qdot : ndarray, shape (n, 4)
        Their rates.
    u : ndarray, shape (n, 3)
        ``F1 [N], F2 [N], T [N·m]`` applied at ``t[i]``.
    q_ref : ndarray, shape (n, 4)
        The controller's desired ``q`` at ``t[i]`` (``theta_d`` from the flatness map (4.2)).
    status : str
        ``"ok"`` or ``"diverged"``.
    t_diverged : float or None
        Time of the first RK4 step whose result was non-finite or left ``state_bound``.
    extension : ndarray, shape (n, 4) or None
        Flatness controller only: ``(F1, F1dot, F2, F2dot)`` of the dynamic extension.
    message : str
        Human-readable detail on the status.
    dt, record_every : float, int
        Integration step [s] and recording decimation.
    """

    t: FloatArray
    q: FloatArray
    qdot: FloatArray
    u: FloatArray
    q_ref: FloatArray
    status: str = "ok"
    t_diverged: float | None = None
    extension: FloatArray | None = None
    message: str = ""
    dt: float = float("nan")
    record_every: int = 1
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the run reached ``t_final``."""
        return self.status == "ok"

    @property
    def x(self) -> FloatArray:
        """Full state ``[q, qdot]``, shape (n, 8)."""
        return np.hstack([self.q, self.qdot])

    @property
    def phi(self) -> FloatArray:
        """Arm deflection ``theta2 - theta`` [rad], shape (n,)."""
        return self.q[:, 3] - self.q[:, 2]

    @property
    def flat_error(self) -> FloatArray:
        """Flat-output error ``(xB - xB*, yB - yB*, theta2 - theta2*)``, shape (n, 3)."""
        return self.q[:, [0, 1, 3]] - self.q_ref[:, [0, 1, 3]]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __repr__(self) -> str:
        tail = f", t_diverged={self.t_diverged}" if self.t_diverged is not None else ""
        return f"SimResult(n={len(self)}, t_end={self.t[-1] if len(self) else None}, status={self.status!r}{tail})"


class SimulationDiverged(RuntimeError):
    """Raised by ``simulate(..., strict=True)`` when the run diverges; ``.result`` keeps the finite prefix."""

    def __init__(self, message: str, result: SimResult) -> None:
        super().__init__(message)
        self.result = result
