"""A controller's gains as the comparison reports them: scenario TOML, short text, search space.

:func:`controller_toml` writes one line for a scenario's ``[controllers]`` table (exact numbers,
so the scenario builds the same controller); :func:`short_gains` a compact text for tables;
:func:`space_values` and :func:`at_bounds` place the gains in the tuner's search space
(``ppr_rs._tune_space``) and say which parameters sit at a bound of it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .control import FlatnessController, PassivityController
from .scenario import FlatnessSpec, PassivitySpec
from .study import fmt

__all__ = ["at_bounds", "controller_spec", "controller_toml", "short_gains", "space_values"]

Controller = PassivityController | FlatnessController


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def controller_spec(ctrl: Controller, label: str) -> PassivitySpec | FlatnessSpec:
    """The scenario table (``[controllers.<label>]``) of a controller's gains."""
    if isinstance(ctrl, PassivityController):
        lam, kv = (float(v) for v in ctrl.lam), (float(v) for v in ctrl.kv)
        la, kb = tuple(lam), tuple(kv)
        return PassivitySpec(
            label=label, lam=(la[0], la[1], la[2], la[3]), kv=(kb[0], kb[1], kb[2])
        )
    ext = tuple(float(v) for v in ctrl.extension0)
    ext4 = (ext[0], ext[1], ext[2], ext[3])
    if ctrl.poles is not None:
        poles = tuple(
            tuple(complex(z) if z.imag else float(z.real) for z in row) for row in ctrl.poles
        )
        if all(row == poles[0] for row in poles):
            poles = (poles[0],)
        return FlatnessSpec(label=label, poles=poles, extension0=ext4)
    beta = tuple(tuple(float(v) for v in row) for row in ctrl.beta)
    if all(row == beta[0] for row in beta):
        beta = (beta[0],)
    return FlatnessSpec(label=label, poles=None, beta=beta, extension0=ext4)


def controller_toml(ctrl: Controller, label: str) -> str:
    """One line for a scenario's ``[controllers]`` table: ``label = { kind = ..., ... }``.

    The numbers are written exactly (``repr``), complex poles as strings (``"-1.0+0.5j"``), so
    that the scenario builds the same controller.
    """
    spec = controller_spec(ctrl, label)
    body = {"kind": spec.kind, **spec.gains()}
    return f"{label} = {{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in body.items()) + " }"


def short_gains(ctrl: Controller) -> str:
    """The gains in a few words: ``lam [...], kv [...]``, ``poles xB -2; yB -2; theta2 -2``."""

    def vec(a: Any) -> str:
        return "[" + ", ".join(fmt(float(v)) for v in a) + "]"

    if isinstance(ctrl, PassivityController):
        return f"lam {vec(ctrl.lam)}, kv {vec(ctrl.kv)}"
    if ctrl.poles is not None:
        rows = []
        for out, row in zip(("xB", "yB", "theta2"), ctrl.poles, strict=True):
            uniq = sorted({complex(z) for z in row}, key=lambda z: (z.real, z.imag))
            txt = ", ".join(
                fmt(z.real)
                if z.imag == 0
                else f"{fmt(z.real)}{'+' if z.imag > 0 else '-'}{fmt(abs(z.imag))}j"
                for z in uniq
            )
            rows.append(f"{out} {txt}")
        return "poles " + "; ".join(rows)
    return "beta " + "; ".join(vec(r) for r in ctrl.beta)


def space_values(ctrl: Controller) -> dict[str, float]:
    """The tuner's search-space parameters of a controller's gains (``lam0``, ``kv2``, ``p_xB``,
    ...); empty for flatness gains not of the form of the default space (one real pole of
    multiplicity 4 per flat output)."""
    if isinstance(ctrl, PassivityController):
        return {
            **{f"lam{i}": float(v) for i, v in enumerate(ctrl.lam)},
            **{f"kv{i}": float(v) for i, v in enumerate(ctrl.kv)},
        }
    if ctrl.poles is None:
        return {}
    out = {}
    for o, row in zip(("xB", "yB", "theta2"), ctrl.poles, strict=True):
        if np.any(row.imag != 0) or np.any(row != row[0]):
            return {}
        out[f"p_{o}"] = -float(row[0].real)
    return out


def at_bounds(
    ctrl: Controller, params: Mapping[str, Sequence[float]], rtol: float = 1e-6
) -> list[str]:
    """The search-space parameters of ``ctrl`` at a bound of their range (``params``: name to
    ``[low, high]``), as ``"kv0 = 200.0 (upper bound)"``."""
    out = []
    for name, v in space_values(ctrl).items():
        if name not in params:
            continue
        lo, hi = (float(b) for b in params[name])
        if v <= lo * (1 + rtol):
            out.append(f"{name} = {fmt(v)} (lower bound)")
        elif v >= hi * (1 - rtol):
            out.append(f"{name} = {fmt(v)} (upper bound)")
    return out
