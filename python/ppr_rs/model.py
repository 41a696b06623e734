"""The robot model evaluated by the Rust core: D(q), C(q, qdot), stiffness, dynamics, energy.

Every function takes a ``RobotParams`` and finite real arrays (``q``, ``qdot`` of 4 values,
``u`` of 3); anything else is a ``TypeError`` or ``ValueError`` naming the argument.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from . import _core
from ._checks import check_instance, real_array
from .params import RobotParams

__all__ = ["coriolis", "energy", "forward_dynamics", "mass_matrix", "stiffness_matrix"]

FloatArray = npt.NDArray[np.float64]


def _vec(name: str, v: Any, n: int) -> FloatArray:
    return real_array(name, v, (n,), what=f"{n} finite real numbers")


def _p(params: RobotParams) -> FloatArray:
    p: RobotParams = check_instance("params", params, RobotParams, "a RobotParams")
    return p.as_array()


def mass_matrix(params: RobotParams, q: npt.ArrayLike) -> FloatArray:
    """D(q) of (2.2), shape (4, 4) [kg, kg·m, kg·m²]; ``q = (xB, yB, theta, theta2)``."""
    return np.asarray(_core.mass_matrix(_p(params), _vec("q", q, 4)))


def coriolis(params: RobotParams, q: npt.ArrayLike, qdot: npt.ArrayLike) -> FloatArray:
    """C(q, qdot) of (2.2) (Christoffel form), shape (4, 4)."""
    return np.asarray(_core.coriolis(_p(params), _vec("q", q, 4), _vec("qdot", qdot, 4)))


def stiffness_matrix(params: RobotParams) -> FloatArray:
    """The spring's stiffness matrix (potential ``½ qᵀ K q``), shape (4, 4) [N·m/rad]."""
    return np.asarray(_core.stiffness_matrix(_p(params)))


def forward_dynamics(
    params: RobotParams, q: npt.ArrayLike, qdot: npt.ArrayLike, u: npt.ArrayLike
) -> FloatArray:
    """Accelerations ``qddot`` (4,) for inputs ``u = (F1 [N], F2 [N], T [N·m])``."""
    return np.asarray(
        _core.forward_dynamics(_p(params), _vec("q", q, 4), _vec("qdot", qdot, 4), _vec("u", u, 3))
    )


def energy(params: RobotParams, q: npt.ArrayLike, qdot: npt.ArrayLike) -> float:
    """Kinetic plus spring energy [J]."""
    return float(_core.energy(_p(params), _vec("q", q, 4), _vec("qdot", qdot, 4)))
