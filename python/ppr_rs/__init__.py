"""ppr_rs: modelling, planning, control and fast simulation of the PPR mobile robot with a
flexible joint (passivity-based and flatness-based control), with a Rust core.

Units are SI throughout. ``q = [xB, yB, theta, theta2]``, ``x = [q, qdot]``,
``u = [F1, F2, T]``.
"""

from __future__ import annotations

from . import plan
from ._validate import MAX_RECORDS, MAX_STEPS, PAPER_X0, STATE_BOUND
from .control import FlatnessController, PassivityController, beta_from_poles
from .disturbance import Disturbance
from .model import coriolis, energy, forward_dynamics, mass_matrix, stiffness_matrix
from .params import RobotParams
from .plan import Trajectory
from .result import SimResult, SimulationDiverged
from .sim import simulate

__version__ = "0.1.0"

__all__ = [
    "MAX_RECORDS",
    "MAX_STEPS",
    "PAPER_X0",
    "STATE_BOUND",
    "Disturbance",
    "FlatnessController",
    "PassivityController",
    "RobotParams",
    "SimResult",
    "SimulationDiverged",
    "Trajectory",
    "beta_from_poles",
    "coriolis",
    "energy",
    "forward_dynamics",
    "mass_matrix",
    "plan",
    "simulate",
    "stiffness_matrix",
]


def __getattr__(name: str) -> object:
    # Submodules with optional dependencies or a heavier import load on first use.
    if name in {"reference", "monte_carlo", "plotting", "interop", "flatness", "metrics"}:
        import importlib

        mod = importlib.import_module(f".{name}", __name__)
        if name == "monte_carlo":
            return mod.monte_carlo
        return mod
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
