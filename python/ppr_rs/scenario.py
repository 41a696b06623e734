"""Scenario files: one TOML document describing a complete study (see ``docs/scenarios.md``).

A scenario fixes the model parameters, an optional plant that differs from the model, the plan of
the flat outputs, one or more controllers with their gains, the initial state, the horizon and
step, an optional input disturbance and optional input limits for the feasibility check.
:func:`load_scenario` reads a file; :meth:`Scenario.from_dict` validates a mapping (the parsed
TOML, or ``Scenario.to_dict()`` output). Every problem is reported as a :class:`ScenarioError`
whose message is one line naming the offending key (``plan.goal: ...``). Unknown keys are
rejected.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from ._sampled import sampled_config
from ._toml import ScenarioError, Table, number, vector
from ._validate import PAPER_X0, STATE_NAMES, sim_config
from .control import FlatnessController, PassivityController
from .disturbance import DISTURBANCE_FIELDS, Disturbance
from .flatness import matched_state
from .params import PARAM_NAMES, RobotParams
from .plan import (
    Feedforward,
    Trajectory,
)
from .result import SimResult
from .scenario_controllers import (
    RESERVED_LABELS,
    ControllerSpec,
    FlatnessSpec,
    PassivitySpec,
    parse_controllers,
)
from .scenario_digital import DigitalSpec, parse_digital
from .scenario_plan import (
    LIMIT_KEYS,
    Limits,
    PlanSpec,
    RestToRestPlan,
    ThroughPlan,
    TimeScaledPlan,
    WaypointsPlan,
    parse_plan,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

__all__ = [
    "RESERVED_LABELS",
    "STATE_NAMES",
    "FlatnessSpec",
    "Limits",
    "PassivitySpec",
    "RestToRestPlan",
    "Scenario",
    "ScenarioError",
    "ThroughPlan",
    "TimeScaledPlan",
    "WaypointsPlan",
    "load_scenario",
    "matched_state",
    "paper_scenario",
]

FloatArray = npt.NDArray[np.float64]


# ---------------------------------------------------------------------- specifications


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A complete study: model, plant, plan, controllers, initial state and horizon.

    Attributes
    ----------
    plan : RestToRestPlan, WaypointsPlan, ThroughPlan or TimeScaledPlan
        The flat-output plan.
    controllers : tuple of PassivitySpec / FlatnessSpec
        One or more controllers, each with a unique label (file names, report keys).
    name, description : str
        Free text for the report.
    params : RobotParams
        The model the controllers use (and plan with).
    plant : RobotParams or None
        The simulated plant when it differs from ``params`` (model mismatch).
    x0 : tuple of 8 floats, or "matched"
        Initial state ``[q, qdot]`` (m, rad, m/s, rad/s); ``"matched"`` starts exactly on the
        plan at ``t = 0`` (see :func:`matched_state`).
    t_final, dt : float
        Horizon and RK4 step [s].
    record_every : int
        Recording decimation.
    disturbance : Disturbance or None
        Additive input disturbance at the plant.
    limits : Limits or None
        Limits for the feasibility check of the feedforward.
    digital : DigitalSpec or None
        Sampled-data control (``[sampling]``, ``[sensor]``, ``[actuator]``); None: continuous.
    source : str or None
        The file the scenario came from (not compared).
    """

    plan: PlanSpec = dataclasses.field(default_factory=RestToRestPlan)
    controllers: tuple[ControllerSpec, ...] = (PassivitySpec(), FlatnessSpec())
    name: str = "scenario"
    description: str = ""
    params: RobotParams = dataclasses.field(default_factory=RobotParams)
    plant: RobotParams | None = None
    x0: tuple[float, ...] | Literal["matched"] = PAPER_X0
    t_final: float = 40.0
    dt: float = 1e-3
    record_every: int = 1
    disturbance: Disturbance | None = None
    limits: Limits | None = None
    digital: DigitalSpec | None = None
    source: str | None = dataclasses.field(default=None, compare=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str | None = None, name: str | None = None
    ) -> Scenario:
        """Validate a mapping (parsed TOML) and build the scenario.

        Parameters
        ----------
        data : mapping
            The document; see ``docs/scenarios.md`` for the keys.
        source : str, optional
            Where it came from, prefixed to error messages.
        name : str, optional
            Default for a missing ``name`` key.

        Raises
        ------
        ScenarioError
            Any problem, with the dotted key in ``.key`` and a one-line message.
        """
        try:
            return _parse(data, name)._with_source(source)
        except ScenarioError as exc:
            raise ScenarioError(exc.key, exc.problem, source) from None

    def _with_source(self, source: str | None) -> Scenario:
        return dataclasses.replace(self, source=source)

    def to_dict(self) -> dict[str, Any]:
        """A plain mapping that :meth:`from_dict` turns back into an equal scenario."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        out["t_final"] = self.t_final
        out["dt"] = self.dt
        if self.record_every != 1:
            out["record_every"] = self.record_every
        out["x0"] = self.x0 if isinstance(self.x0, str) else list(self.x0)
        out["params"] = dataclasses.asdict(self.params)
        if self.plant is not None:
            out["plant"] = {
                k: getattr(self.plant, k)
                for k in PARAM_NAMES
                if getattr(self.plant, k) != getattr(self.params, k)
            }
        out["plan"] = self.plan.to_dict()
        out["controllers"] = {c.label: {"kind": c.kind, **c.gains()} for c in self.controllers}
        if self.disturbance is not None:
            out["disturbance"] = {k: list(getattr(self.disturbance, k)) for k in DISTURBANCE_FIELDS}
        if self.limits is not None:
            out["limits"] = self.limits.to_dict()
        if self.digital is not None:
            out.update(self.digital.to_dict())
        return out

    # ------------------------------------------------------------------ use
    def is_paper(self) -> bool:
        """Whether the runs are those of the paper's Section 5 study (:func:`paper_scenario`).

        Every setting that changes a run must be the paper scenario's: ``params``, no ``plant``,
        the plan, ``x0``, ``t_final``, ``dt``, ``record_every``, no disturbance, and each
        controller one of the paper scenario's two (a passivity-based controller with
        ``lam = (1, 1, 1, 1)``, ``kv = (10, 10, 2)``, and a flatness controller whose
        feedback coefficients are those of the poles ``(-2, -2, -2, -2)``, from a zero
        dynamic extension), each at most once. The name, description, labels, controller order
        and ``[limits]`` (which only check the plan's feedforward) do not matter.
        """
        ref = paper_scenario()
        same = dataclasses.replace(
            self,
            name=ref.name,
            description=ref.description,
            limits=ref.limits,
            controllers=ref.controllers,
            plant=None if self.plant == self.params else self.plant,
        )
        if same != ref:
            return False
        traj = ref.trajectory()

        def key(spec: ControllerSpec) -> tuple[Any, ...]:
            ctrl = spec.build(ref.params, traj)
            ext = tuple(ctrl.extension0.tolist()) if isinstance(ctrl, FlatnessController) else ()
            return (ctrl.kind, tuple(ctrl.gains().tolist()), ext)

        mine = [key(c) for c in self.controllers]
        return len(set(mine)) == len(mine) and set(mine) <= {key(c) for c in ref.controllers}

    @property
    def plant_params(self) -> RobotParams:
        """The parameters actually simulated (``plant`` or, if None, ``params``)."""
        return self.params if self.plant is None else self.plant

    @property
    def labels(self) -> tuple[str, ...]:
        """Controller labels, in file order."""
        return tuple(c.label for c in self.controllers)

    def trajectory(self) -> Trajectory:
        """The plan."""
        return self.plan.build()

    def build_controllers(
        self, traj: Trajectory | None = None
    ) -> dict[str, PassivityController | FlatnessController]:
        """The controllers by label, each using the model ``params``."""
        tr = self.trajectory() if traj is None else traj
        return {c.label: c.build(self.params, tr) for c in self.controllers}

    def initial_state(self, traj: Trajectory | None = None) -> FloatArray:
        """``x0`` as an (8,) array (``"matched"`` resolved on the model ``params``)."""
        if isinstance(self.x0, str):
            return matched_state(self.trajectory() if traj is None else traj, self.params, 0.0)
        return np.array(self.x0, dtype=np.float64)

    def batch_kwargs(self) -> dict[str, Any]:
        """``t_final, dt, disturbance`` and the sampled-data settings as ``monte_carlo`` (and
        ``tune``) keywords; the plant (``plant_params``) and ``x0`` (``initial_state()``) are
        given separately. The noise seed is not included: a batch derives it from its own
        ``seed``."""
        out: dict[str, Any] = {
            "t_final": self.t_final,
            "dt": self.dt,
            "disturbance": self.disturbance,
        }
        if self.digital is not None:
            kw = self.digital.kwargs()
            kw.pop("seed", None)
            out.update(kw)
        return out

    def time_grid(self) -> FloatArray:
        """The recorded time grid ``t[i] = i * dt * record_every`` [s], shape (n,)."""
        cfg = sim_config(self.params, np.zeros(8), self.t_final, self.dt, None, self.record_every)
        return np.arange(cfg.n_records, dtype=np.float64) * (cfg.dt * cfg.record_every)

    def feedforward(self) -> Feedforward:
        """Open-loop inputs and deflection the plan asks of the model, on the simulation grid."""
        return self.trajectory().feedforward(self.params, self.time_grid())

    def run(self, labels: Sequence[str] | None = None) -> dict[str, SimResult]:
        """Simulate the chosen controllers (default all) with the Rust core.

        Returns
        -------
        dict of str to SimResult
            By label, in file order; each ``meta`` holds ``scenario`` (``to_dict()``),
            ``controller`` (label), ``kind`` and ``gains``.
        """
        from .sim import simulate

        traj = self.trajectory()
        ctrls = self.build_controllers(traj)
        chosen = list(ctrls) if labels is None else list(labels)
        for lab in chosen:
            if lab not in ctrls:
                raise KeyError(f"no controller labelled {lab!r}; the scenario has {list(ctrls)}")
        x0 = self.initial_state(traj)
        scen = self.to_dict()
        out: dict[str, SimResult] = {}
        for lab in chosen:
            ctl = ctrls[lab]
            res = simulate(
                ctl,
                x0=x0,
                t_final=self.t_final,
                dt=self.dt,
                plant=self.plant,
                record_every=self.record_every,
                disturbance=self.disturbance,
                **({} if self.digital is None else self.digital.kwargs()),
            )
            res.meta.update(
                {"scenario": scen, "controller": lab, "kind": ctl.kind, "gains": ctl.describe()}
            )
            out[lab] = res
        return out


def paper_scenario() -> Scenario:
    """Section 5 of the paper with the defaults of the public API (both controllers).

    ``RobotParams()`` defaults, ``plan.rest_to_rest()`` defaults, ``x0 = PAPER_X0``,
    ``t_final = 40``, ``dt = 1e-3``, ``PassivityController`` and ``FlatnessController`` defaults.
    """
    return Scenario(
        name="paper",
        description="Section 5: rest-to-rest line from (0.5, 0.5) to (1.5, 1.5) m with the arm at "
        "pi/4, from the paper's initial deviation; both controllers.",
    )


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a TOML scenario file.

    Raises
    ------
    ScenarioError
        The file is missing, is not valid TOML, or fails validation (one-line message naming the
        key).
    """
    p = Path(path)
    src = str(path)
    if p.is_dir():
        raise ScenarioError("", "is a directory, not a scenario file", src)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ScenarioError("", "scenario file not found", src) from None
    except PermissionError:
        raise ScenarioError("", "cannot read the file (permission denied)", src) from None
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ScenarioError("", f"cannot read the file ({why})", src) from None
    if b"\0" in raw:
        raise ScenarioError("", "not a text file (it contains NUL bytes)", src)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("", "not UTF-8 text", src) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"invalid TOML: {' '.join(str(exc).split())}", src) from None
    except RecursionError:
        raise ScenarioError("", "invalid TOML: arrays or tables nested too deeply", src) from None
    try:
        return Scenario.from_dict(data, source=src, name=p.stem)
    except RecursionError:
        raise ScenarioError("", "arrays or tables nested too deeply", src) from None


# ---------------------------------------------------------------------- parsing
_TOP_KEYS = (
    "name",
    "description",
    "t_final",
    "dt",
    "record_every",
    "x0",
    "params",
    "plant",
    "plan",
    "controllers",
    "disturbance",
    "limits",
    "sampling",
    "sensor",
    "actuator",
)


def _parse(data: Mapping[str, Any], default_name: str | None) -> Scenario:
    top = Table(data, "")
    top.allow(*_TOP_KEYS)
    name = top.string("name", default_name or "scenario")
    description = top.string("description", "")
    t_final = top.number("t_final", 40.0, positive=True)
    dt = top.number("dt", 1e-3, positive=True)
    record_every = top.integer("record_every", 1)
    if dt > t_final:
        top.fail("dt", f"must not exceed t_final ({t_final:g} s), got {dt:g}")
    n_steps = round(t_final / dt)
    if record_every > max(n_steps, 1):
        got = (
            str(record_every)
            if record_every < 10**15
            else f"a {len(str(record_every))}-digit number"
        )
        top.fail(
            "record_every", f"must not exceed the number of steps t_final/dt = {n_steps}, got {got}"
        )

    params = _params(top.table("params"), RobotParams(), "params")
    plant_tab = top.table("plant")
    plant = None if plant_tab is None else _params(plant_tab, params, "plant")

    x0 = _x0(top)
    lim_tab = top.table("limits")
    limits = None
    if lim_tab is not None:
        lim_tab.allow(*LIMIT_KEYS)
        vals = {
            k: lim_tab.number(k, positive=True) for k in ("F1", "F2", "T", "phi") if lim_tab.has(k)
        }
        lim_tab.finish()
        limits = Limits(**vals)
    plan = parse_plan(top, params, limits)
    try:
        traj = plan.build()
    except (TypeError, ValueError) as exc:
        raise ScenarioError("plan", str(exc)) from None
    except ImportError as exc:
        raise ScenarioError("plan.kind", str(exc)) from None

    ctrl_tab = top.table("controllers")
    if ctrl_tab is None:
        top.fail(
            "controllers",
            "required table is missing (add [controllers.pbc] and/or [controllers.flatness])",
        )
    controllers = parse_controllers(ctrl_tab, params, traj)

    dist_tab = top.table("disturbance")
    disturbance = None
    if dist_tab is not None:
        dist_tab.allow(*DISTURBANCE_FIELDS)
        fields = {}
        for f in DISTURBANCE_FIELDS:
            if dist_tab.has(f):
                v = dist_tab.get(f)
                fields[f] = (
                    vector(dist_tab.key(f), v, 3)
                    if isinstance(v, list)
                    else number(dist_tab.key(f), v)
                )
        dist_tab.finish()
        disturbance = Disturbance(**fields)

    digital = parse_digital(top)
    if digital is not None:
        try:
            sampled_config(dt, **digital.kwargs())
        except (TypeError, ValueError) as exc:
            raise ScenarioError("sampling.control_rate", str(exc)) from None
    top.finish()

    scen = Scenario(
        plan=plan,
        controllers=controllers,
        name=name,
        description=description,
        params=params,
        plant=plant,
        x0=x0,
        t_final=t_final,
        dt=dt,
        record_every=record_every,
        disturbance=disturbance,
        limits=limits,
        digital=digital,
    )
    try:
        sim_config(params, scen.initial_state(traj), t_final, dt, plant, record_every)
    except (TypeError, ValueError) as exc:
        raise ScenarioError("t_final", str(exc)) from None
    return scen


def _params(tab: Table | None, base: RobotParams, path: str) -> RobotParams:
    if tab is None:
        return base
    tab.allow(*PARAM_NAMES)
    values = {k: tab.number(k, positive=True) for k in PARAM_NAMES if tab.has(k)}
    tab.finish()
    return base.replace(**values)


def _x0(top: Table) -> tuple[float, ...] | Literal["matched"]:
    if not top.has("x0"):
        top.used.add("x0")
        return PAPER_X0
    value = top.get("x0")
    if isinstance(value, str):
        if value != "matched":
            top.fail("x0", f'expected 8 numbers, a table or "matched", got the string {value!r}')
        return "matched"
    if isinstance(value, Mapping):
        # A partial table: the names not given keep the paper's initial state (PAPER_X0).
        tab = Table(value, "x0")
        tab.allow(*STATE_NAMES)
        vals = tuple(tab.number(n, d) for n, d in zip(STATE_NAMES, PAPER_X0, strict=True))
        tab.finish()
        return vals
    return vector("x0", value, 8)
