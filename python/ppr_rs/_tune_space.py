"""Search spaces of ``ppr_rs.tune``: the tuned parameters of each controller and their gains.

Every parameter is log-uniform on ``(low, high)``.

PassivityController
    ``lam0 .. lam3``: Λ on ``(xB, yB, theta, theta2)`` [1/s], default ``(0.05, 20)``;
    ``kv0 .. kv2``: damping on ``(xB, yB, theta)``, default ``(0.1, 200)``.

FlatnessController, ``poles="real"`` (default)
    ``p_xB, p_yB, p_theta2`` [1/s], default ``(0.1, 20)``: the error poles of each flat output are
    ``-p`` with multiplicity 4.

FlatnessController, ``poles="pair"``
    ``wn_<out>`` [rad/s], default ``(0.1, 20)``, and ``zeta_<out>`` [-], default ``(0.3, 3)``: a
    double pair of natural frequency ``wn`` and damping ratio ``zeta``, i.e. the error polynomial
    ``(s² + 2 zeta wn s + wn²)²``.

``beta`` follows from the poles. A range is widened to hold the controller's own value, so that
the first trial (the controller's own gains) lies in the space.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_real
from .control import FlatnessController, PassivityController

__all__ = ["FLAT_OUTPUTS", "Param", "Space", "build_space"]

Controller = PassivityController | FlatnessController
FLAT_OUTPUTS: tuple[str, ...] = ("xB", "yB", "theta2")

_PBC_DEFAULTS: dict[str, tuple[float, float]] = {
    **{f"lam{i}": (0.05, 20.0) for i in range(4)},
    **{f"kv{i}": (0.1, 200.0) for i in range(3)},
}
_REAL_DEFAULTS: dict[str, tuple[float, float]] = {f"p_{o}": (0.1, 20.0) for o in FLAT_OUTPUTS}
_PAIR_DEFAULTS: dict[str, tuple[float, float]] = {
    **{f"wn_{o}": (0.1, 20.0) for o in FLAT_OUTPUTS},
    **{f"zeta_{o}": (0.3, 3.0) for o in FLAT_OUTPUTS},
}
#: Group names that set the range of every parameter they prefix.
_GROUPS = {"lam": "lam", "kv": "kv", "p": "p_", "wn": "wn_", "zeta": "zeta_"}


@dataclasses.dataclass(frozen=True)
class Param:
    """One tuned parameter: log-uniform on ``[low, high]``."""

    name: str
    low: float
    high: float


@dataclasses.dataclass(frozen=True)
class Space:
    """The search space of one controller.

    Attributes
    ----------
    kind : str
        ``"pbc"`` or ``"flatness"``.
    poles : str or None
        ``"real"`` or ``"pair"`` for a flatness controller, None for a PBC.
    params : tuple of Param
        The tuned parameters, in suggestion order.
    first : dict of str to float
        The base controller's own values (the first trial).
    """

    kind: str
    poles: str | None
    params: tuple[Param, ...]
    first: dict[str, float]

    def describe(self) -> dict[str, Any]:
        """A JSON-able description (stored with the study, checked when it is resumed)."""
        return {
            "kind": self.kind,
            "poles": self.poles,
            "params": {p.name: [p.low, p.high] for p in self.params},
        }

    def gains(self, values: Mapping[str, float]) -> dict[str, Any]:
        """The controller gains for the parameter ``values``: PBC ``lam`` (4,) and ``kv`` (3,);
        flatness ``poles`` (3, 4) complex [1/s]."""
        if self.kind == "pbc":
            return {
                "lam": np.array([values[f"lam{i}"] for i in range(4)]),
                "kv": np.array([values[f"kv{i}"] for i in range(3)]),
            }
        rows = []
        for o in FLAT_OUTPUTS:
            if self.poles == "real":
                rows.append(np.full(4, -values[f"p_{o}"], dtype=np.complex128))
            else:
                rows.append(_pair_poles(values[f"wn_{o}"], values[f"zeta_{o}"]))
        return {"poles": np.array(rows)}


def _pair_poles(wn: float, zeta: float) -> npt.NDArray[np.complex128]:
    """The roots of ``(s² + 2 zeta wn s + wn²)²``, each pair twice."""
    if zeta < 1.0:
        w = wn * math.sqrt(1.0 - zeta * zeta)
        a, b = complex(-zeta * wn, w), complex(-zeta * wn, -w)
    else:
        r = wn * math.sqrt(zeta * zeta - 1.0)
        a, b = complex(-zeta * wn + r), complex(-zeta * wn - r)
    return np.array([a, b, a, b], dtype=np.complex128)


def _own_values(ctrl: Controller, poles: str | None) -> dict[str, float]:
    if isinstance(ctrl, PassivityController):
        out = {f"lam{i}": float(v) for i, v in enumerate(ctrl.lam)}
        out.update({f"kv{i}": float(v) for i, v in enumerate(ctrl.kv)})
        return out
    out = {}
    for o, b in zip(FLAT_OUTPUTS, ctrl.beta, strict=True):
        # (s + p)^4: b3 = 4p, b2 = 6p², b1 = 4p³, b0 = p⁴.
        # (s² + 2 zeta wn s + wn²)²: b0 = wn⁴, b3 = 4 zeta wn.
        b0, b3 = float(b[0]), float(b[3])
        if poles == "real":
            p = b3 / 4.0
            want = np.array([p**4, 4 * p**3, 6 * p**2, 4 * p])
            if not np.allclose(want, b, rtol=1e-9, atol=0.0):
                raise ValueError(
                    f"space: the controller's poles for {o} are not one real pole of multiplicity "
                    "4, so its own gains are not in the 'real' space; pass space={'poles': "
                    "'pair'} or start from poles of that form"
                )
            out[f"p_{o}"] = p
        else:
            wn = b0**0.25
            zeta = b3 / (4.0 * wn)
            want = np.array([wn**4, 4 * zeta * wn**3, (4 * zeta**2 + 2) * wn**2, 4 * zeta * wn])
            if not np.allclose(want, b, rtol=1e-9, atol=0.0):
                raise ValueError(
                    f"space: the controller's poles for {o} are not a double pair "
                    "(s² + 2 zeta wn s + wn²)², so its own gains are not in the 'pair' space; "
                    "start from poles of that form"
                )
            out[f"wn_{o}"] = wn
            out[f"zeta_{o}"] = zeta
    return out


def _range(name: str, value: Any) -> tuple[float, float]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 2:
        raise TypeError(f"space[{name!r}] must be a (low, high) pair, got {value!r}")
    low = check_real(f"space[{name!r}] low", value[0])
    high = check_real(f"space[{name!r}] high", value[1])
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"space[{name!r}]: the range must be finite, got ({low}, {high})")
    if not 0.0 < low:
        raise ValueError(f"space[{name!r}]: a log-uniform range needs low > 0, got ({low}, {high})")
    if not low < high:
        raise ValueError(
            f"space[{name!r}]: empty or inverted range ({low}, {high}); need low < high"
        )
    return low, high


def build_space(ctrl: Controller, space: Mapping[str, Any] | None) -> Space:
    """The search space of ``ctrl`` with the overrides ``space``.

    Parameters
    ----------
    ctrl : PassivityController or FlatnessController
        The base controller; its own gains are the first trial.
    space : mapping, optional
        ``{name: (low, high)}`` for a parameter (``lam0``, ``p_xB``, ...) or a group (``lam``,
        ``kv``, ``p``, ``wn``, ``zeta``: every parameter of the group); for a flatness controller
        also ``"poles": "real" | "pair"``.

    Raises
    ------
    TypeError, ValueError
        Not a mapping, an unknown name (the message lists the valid ones), a bad pole form, an
        empty, inverted, non-positive or infinite range, or a controller whose own gains have no
        point in the space.
    """
    if space is None:
        space = {}
    if not isinstance(space, Mapping):
        raise TypeError(f"space must be a dict, got {type(space).__name__}")
    poles: str | None = None
    if isinstance(ctrl, PassivityController):
        defaults = dict(_PBC_DEFAULTS)
        if "poles" in space:
            raise ValueError("space: 'poles' is for a FlatnessController")
    else:
        poles = space.get("poles", "real")
        if poles not in ("real", "pair"):
            raise ValueError(f"space['poles'] must be 'real' or 'pair', got {poles!r}")
        defaults = dict(_REAL_DEFAULTS if poles == "real" else _PAIR_DEFAULTS)
    groups = {g: pre for g, pre in _GROUPS.items() if any(k.startswith(pre) for k in defaults)}
    ranges = dict(defaults)
    for name, value in space.items():
        if name == "poles":
            continue
        if not isinstance(name, str) or (name not in defaults and name not in groups):
            valid = [*groups, *defaults] + ([] if poles is None else ["poles"])
            raise ValueError(
                f"space: unknown name {name!r} for a {type(ctrl).__name__}"
                f"{'' if poles is None else f' (poles={poles!r})'}; valid names: "
                + ", ".join(valid)
            )
        rng = _range(name, value)
        if name in groups:
            for k in defaults:
                if k.startswith(groups[name]):
                    ranges[k] = rng
        else:
            ranges[name] = rng
    first = _own_values(ctrl, poles)
    params = []
    for name, (low, high) in ranges.items():
        v = first[name]
        if not v > 0.0:
            raise ValueError(
                f"space: the controller's own {name} = {v} has no point in a log-uniform range; "
                "start from a positive value"
            )
        params.append(Param(name, min(low, v), max(high, v)))
    return Space(str(ctrl.kind), poles, tuple(params), first)
