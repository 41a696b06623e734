"""Your own control law on the Rust plant: :class:`PythonController`.

The law is a Python callable ``law(t, q, qdot) -> (F1, F2, T)``. ``simulate`` calls it at every
RK4 stage (continuous mode) or once per sampling instant (``control_rate``), on the measured
state; the plant, the sensor, the actuator, the delay line and the recording stay in Rust, and
the GIL is taken only around each call. A call costs a few microseconds beyond the law's own
work (``docs/sampled_data.md``), so a sampled law at 100-1000 Hz adds little to a run.

An exception in the law stops the run and propagates, with the partial ``SimResult`` attached as
``exc.result``; a law that returns anything but three finite numbers stops the run with a
``ValueError`` or ``TypeError`` naming ``law``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from .params import RobotParams
from .plan import Trajectory

__all__ = ["Law", "PythonController"]

#: ``law(t [s], q (4,), qdot (4,)) -> (F1 [N], F2 [N], T [N·m])``.
Law = Callable[[float, npt.NDArray[np.float64], npt.NDArray[np.float64]], Any]


@dataclasses.dataclass(frozen=True, eq=False)
class PythonController:
    """A control law written in Python, run on the Rust plant.

    Parameters
    ----------
    params : RobotParams
        The model the law is designed with; the default plant of ``simulate``.
    law : callable
        ``law(t, q, qdot) -> (F1, F2, T)`` with ``t`` in s, ``q = (xB, yB, theta, theta2)`` and
        ``qdot`` as float64 arrays of shape (4,) (the measured state in sampled mode); returns 3
        finite numbers [N, N, N·m].
    traj : Trajectory, optional
        A plan for the flat outputs: gives ``q_ref`` (theta from (4.2)) and the tracking metrics;
        without one ``q_ref`` is zero.
    """

    params: RobotParams
    law: Law
    traj: Trajectory | None = None

    kind = "python"

    def __post_init__(self) -> None:
        if not isinstance(self.params, RobotParams):
            raise TypeError(f"params must be a RobotParams, got {type(self.params).__name__}")
        if isinstance(self.law, type) or not callable(self.law):
            raise TypeError(
                f"law must be a callable law(t, q, qdot), got {type(self.law).__name__}"
            )
        if self.traj is not None and not isinstance(self.traj, Trajectory):
            raise TypeError(
                f"traj must be a Trajectory (see ppr_rs.plan) or None, got "
                f"{type(self.traj).__name__}"
            )

    def replace(self, **changes: Any) -> PythonController:
        """A copy with ``params``, ``law`` or ``traj`` changed (validated again)."""
        unknown = set(changes) - {"params", "law", "traj"}
        if unknown:
            raise TypeError(f"unknown field(s) for PythonController: {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    def with_params(self, params: RobotParams) -> PythonController:
        """The same law designed with other model parameters."""
        return self.replace(params=params)

    def describe(self) -> dict[str, Any]:
        """A plain-Python description of the configuration."""
        name = getattr(self.law, "__qualname__", type(self.law).__name__)
        return {"kind": self.kind, "law": name}

    def __repr__(self) -> str:
        return f"PythonController(params={self.params!r}, law={self.describe()['law']})"
