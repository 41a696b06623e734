"""Controller specifications of scenario files: the ``[controllers.<label>]`` tables (see
``docs/scenarios.md``), with their parser."""

from __future__ import annotations

import dataclasses
import re
from typing import Any, Literal

import numpy as np

from ._toml import MISSING, ScenarioError, Table, number, pole, type_name
from .control import FlatnessController, PassivityController
from .params import RobotParams
from .plan import Trajectory

__all__ = [
    "RESERVED_LABELS",
    "ControllerSpec",
    "FlatnessSpec",
    "PassivitySpec",
    "parse_controllers",
]

#: Controller labels that would collide with other entries of ``report.json``.
RESERVED_LABELS: frozenset[str] = frozenset(
    {
        "scenario",
        "setup",
        "comparison",
        "claims",
        "feedforward",
        "thresholds",
        "summary",
        "figures",
        "notes",
        "version",
        "runs",
    }
)
_LABEL_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,39}$")


@dataclasses.dataclass(frozen=True)
class PassivitySpec:
    """A ``[controllers.<label>]`` table of kind ``"pbc"``: :class:`ppr_rs.PassivityController`.

    ``lam``: Λ for ``(xB, yB, theta, theta2)`` [1/s], > 0; ``kv``: damping on ``(xB, yB, theta)``.
    """

    label: str = "pbc"
    lam: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    kv: tuple[float, float, float] = (10.0, 10.0, 2.0)
    kind: Literal["pbc"] = "pbc"

    def build(self, params: RobotParams, traj: Trajectory) -> PassivityController:
        """The controller for the model ``params`` and the plan ``traj``."""
        return PassivityController(params, traj, lam=self.lam, kv=self.kv)

    def gains(self) -> dict[str, Any]:
        """The gains as a TOML-ready table."""
        return {"lam": list(self.lam), "kv": list(self.kv)}


@dataclasses.dataclass(frozen=True)
class FlatnessSpec:
    """A ``[controllers.<label>]`` table of kind ``"flatness"``: :class:`ppr_rs.FlatnessController`.

    Either ``poles`` (4 values, or 3 rows of 4, one per flat output; complex poles as strings
    such as ``"-1+0.5j"``) or ``beta`` (``b0..b3``, 4 values or 3 rows); ``extension0`` the
    initial ``(F1 [N], F1dot [N/s], F2 [N], F2dot [N/s])``.
    """

    label: str = "flatness"
    poles: tuple[tuple[complex, ...], ...] | None = ((-2.0, -2.0, -2.0, -2.0),)
    beta: tuple[tuple[float, ...], ...] | None = None
    extension0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    kind: Literal["flatness"] = "flatness"

    def build(self, params: RobotParams, traj: Trajectory) -> FlatnessController:
        """The controller for the model ``params`` and the plan ``traj``."""
        if self.beta is not None:
            beta = np.array(self.beta[0] if len(self.beta) == 1 else self.beta, dtype=np.float64)
            return FlatnessController(params, traj, beta=beta, extension0=self.extension0)
        assert self.poles is not None
        poles = np.array(self.poles[0] if len(self.poles) == 1 else self.poles, dtype=np.complex128)
        return FlatnessController(params, traj, poles, extension0=self.extension0)

    def gains(self) -> dict[str, Any]:
        """The gains as a TOML-ready table (complex poles as strings)."""
        out: dict[str, Any] = {}
        if self.beta is not None:
            rows: list[list[Any]] = [list(r) for r in self.beta]
            out["beta"] = rows[0] if len(rows) == 1 else rows
        elif self.poles is not None:
            prows = [[_pole_out(z) for z in r] for r in self.poles]
            out["poles"] = prows[0] if len(prows) == 1 else prows
        out["extension0"] = list(self.extension0)
        return out


ControllerSpec = PassivitySpec | FlatnessSpec


def _pole_out(z: complex) -> float | str:
    z = complex(z)
    if z.imag == 0.0:
        return float(z.real)
    return f"{z.real!r}{z.imag:+}j"


CONTROLLER_KEYS = {
    "pbc": ("kind", "lam", "kv"),
    "flatness": ("kind", "poles", "beta", "extension0"),
}


def parse_controllers(
    tab: Table, params: RobotParams, traj: Trajectory
) -> tuple[ControllerSpec, ...]:
    if not tab.data:
        raise ScenarioError(
            "controllers",
            "no controller given (add [controllers.pbc] and/or [controllers.flatness])",
        )
    specs: list[ControllerSpec] = []
    for label in list(tab.data):
        if not _LABEL_RE.match(label):
            raise ScenarioError(
                tab.key(label),
                "labels must start with a letter and use letters, digits, '_' or '-'",
            )
        if label in RESERVED_LABELS:
            raise ScenarioError(tab.key(label), f"the label {label!r} is reserved; choose another")
        sub = tab.table(label)
        assert sub is not None
        default_kind = label if label in ("pbc", "flatness") else MISSING
        kind = sub.string("kind", default_kind)
        if kind in CONTROLLER_KEYS:
            sub.allow(*CONTROLLER_KEYS[kind])
        spec: ControllerSpec
        if kind == "pbc":
            lam = sub.vector("lam", 4, [1.0, 1.0, 1.0, 1.0])
            kv = sub.vector("kv", 3, [10.0, 10.0, 2.0])
            for i, v in enumerate(lam):
                if v <= 0:
                    raise ScenarioError(f"{sub.key('lam')}[{i}]", f"must be > 0, got {v:g}")
            for i, v in enumerate(kv):
                if v < 0:
                    raise ScenarioError(f"{sub.key('kv')}[{i}]", f"must be >= 0, got {v:g}")
            spec = PassivitySpec(
                label=label, lam=(lam[0], lam[1], lam[2], lam[3]), kv=(kv[0], kv[1], kv[2])
            )
        elif kind == "flatness":
            if sub.has("poles") and sub.has("beta"):
                sub.fail("beta", "give poles or beta, not both")
            ext = sub.vector("extension0", 4, [0.0, 0.0, 0.0, 0.0])
            extension0 = (ext[0], ext[1], ext[2], ext[3])
            if sub.has("beta"):
                beta = _rows(sub, "beta", real=True)
                spec = FlatnessSpec(label=label, poles=None, beta=beta, extension0=extension0)
            else:
                poles = (
                    _rows(sub, "poles", real=False)
                    if sub.has("poles")
                    else ((-2.0, -2.0, -2.0, -2.0),)
                )
                spec = FlatnessSpec(label=label, poles=poles, extension0=extension0)
        else:
            sub.fail("kind", f'expected "pbc" or "flatness", got {kind!r}')
        sub.finish()
        field = "beta" if isinstance(spec, FlatnessSpec) and spec.beta is not None else "poles"
        key = sub.key(field) if isinstance(spec, FlatnessSpec) else sub.path
        try:
            ctrl = spec.build(params, traj)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(key, str(exc)) from None
        if isinstance(ctrl, FlatnessController) and not np.all(np.isfinite(ctrl.beta)):
            raise ScenarioError(
                key, "the feedback coefficients (beta) overflow; choose poles of moderate size"
            )
        specs.append(spec)
    tab.finish()
    return tuple(specs)


def _rows(tab: Table, name: str, *, real: bool) -> tuple[tuple[Any, ...], ...]:
    value = tab.get(name)
    key = tab.key(name)
    if not isinstance(value, list):
        tab.fail(name, f"expected 4 values or 3 rows of 4, got {type_name(value)}")
    rows = value if value and isinstance(value[0], list) else [value]
    if len(rows) not in (1, 3):
        tab.fail(name, f"expected 4 values or 3 rows of 4 (xB, yB, theta2), got {len(rows)} rows")
    out: list[tuple[Any, ...]] = []
    for r, row in enumerate(rows):
        rkey = key if len(rows) == 1 else f"{key}[{r}]"
        if not isinstance(row, list) or len(row) != 4:
            raise ScenarioError(
                rkey,
                f"expected 4 values, got {type_name(row)}"
                + (f" of length {len(row)}" if isinstance(row, list) else ""),
            )
        if real:
            out.append(tuple(number(f"{rkey}[{i}]", v) for i, v in enumerate(row)))
        else:
            out.append(tuple(pole(f"{rkey}[{i}]", v) for i, v in enumerate(row)))
    if not real:
        # Keep real poles as floats so that scenarios compare equal after a round trip.
        return tuple(tuple(float(z.real) if z.imag == 0 else z for z in row) for row in out)
    return tuple(out)
