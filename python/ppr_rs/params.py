"""Physical parameters of the PPR robot with a flexible joint."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_instance, check_positive, real_array

__all__ = ["PARAM_NAMES", "RobotParams"]

#: Order in which the parameters are stored in arrays (``RobotParams.as_array``, ``mc.plant``).
PARAM_NAMES: tuple[str, ...] = ("M", "m", "l", "I", "K")


@dataclasses.dataclass(frozen=True)
class RobotParams:
    """Physical parameters (SI units). Frozen and validated on construction.

    Parameters
    ----------
    M : float
        Base mass [kg].
    m : float
        Arm tip mass [kg] (a point mass at distance ``l`` from the base centre).
    l : float
        Arm length [m].
    I : float
        Base body moment of inertia about its centre of mass [kg·m²].
    K : float
        Torsional spring coefficient between body and arm [N·m/rad].

    Notes
    -----
    The paper gives no numerical values; the defaults are this project's documented assumption.

    Raises
    ------
    TypeError
        A field is not a real number.
    ValueError
        A field is non-finite or not strictly positive.
    """

    M: float = 5.0
    m: float = 0.5
    l: float = 0.4  # noqa: E741  (the paper's name)
    I: float = 0.2  # noqa: E741
    K: float = 2.0

    def __post_init__(self) -> None:
        for name in PARAM_NAMES:
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))

    def as_array(self) -> npt.NDArray[np.float64]:
        """The parameters as a ``(5,)`` float array in the order ``M, m, l, I, K``."""
        return np.array([self.M, self.m, self.l, self.I, self.K], dtype=np.float64)

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        """The parameters as a tuple ``(M, m, l, I, K)``."""
        return (self.M, self.m, self.l, self.I, self.K)

    def replace(self, **changes: float) -> RobotParams:
        """A copy with some fields changed (validated again).

        Raises
        ------
        ValueError
            A name is not one of ``M, m, l, I, K``.
        """
        _check_names(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_array(cls, values: Sequence[float] | npt.ArrayLike) -> RobotParams:
        """Build from five values ordered ``M, m, l, I, K``."""
        arr = real_array("values", values, (5,), what="5 real numbers (M, m, l, I, K)")
        return cls(*(float(v) for v in arr))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> RobotParams:
        """Build from a mapping with keys among ``M, m, l, I, K`` (others rejected)."""
        check_instance("values", values, Mapping, "a mapping from M, m, l, I, K to numbers")
        _check_names(values)
        return cls(**{k: values[k] for k in values})


def _check_names(names: Mapping[Any, Any]) -> None:
    bad = [k for k in names if not isinstance(k, str)]
    if bad:
        raise TypeError(f"values: parameter names must be strings, got {bad[0]!r}")
    unknown = sorted(set(names) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"unknown parameter name(s) {unknown}; expected among {list(PARAM_NAMES)}")
