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
from .hardware import Actuator, Sensor
from .law import PythonController
from .model import coriolis, energy, forward_dynamics, mass_matrix, stiffness_matrix

# Imported eagerly: a lazily imported submodule would shadow the function of the same name
# (the import system binds ``ppr_rs.monte_carlo`` to the module on first import).
from .monte_carlo import MCResult, monte_carlo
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
    "Actuator",
    "Disturbance",
    "FlatnessController",
    "MCResult",
    "PassivityController",
    "PythonController",
    "RobotParams",
    "Sensor",
    "SimResult",
    "SimulationDiverged",
    "Trajectory",
    "beta_from_poles",
    "coriolis",
    "energy",
    "forward_dynamics",
    "mass_matrix",
    "monte_carlo",
    "plan",
    "simulate",
    "stiffness_matrix",
]


def __getattr__(name: str) -> object:
    # Submodules with optional dependencies or a heavier import load on first use.
    if name in {
        "cli",
        "flatness",
        "interop",
        "metrics",
        "plotting",
        "reference",
        "report",
        "robustness",
        "scenario",
    }:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
