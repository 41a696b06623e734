"""Plan specifications of scenario files: the ``[plan]`` table and the ``[limits]`` it may be
time-scaled to (see ``docs/scenarios.md``), with their parser."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, Literal

from ._toml import ScenarioError, Table, type_name, vector
from .params import RobotParams
from .plan import (
    PROFILES,
    Profile,
    Trajectory,
    rest_to_rest,
    through,
    time_scaled,
    waypoints,
)

__all__ = [
    "BasePlanSpec",
    "Limits",
    "PlanSpec",
    "RestToRestPlan",
    "ThroughPlan",
    "TimeScaledPlan",
    "WaypointsPlan",
    "parse_plan",
]

_PI_4 = math.pi / 4
PLAN_KEYS = {
    "rest_to_rest": ("kind", "start", "goal", "t0", "t1", "profile", "time_scale_to_limits"),
    "waypoints": ("kind", "points", "times", "profile", "time_scale_to_limits"),
    "through": ("kind", "points", "times", "velocities", "time_scale_to_limits"),
}
LIMIT_KEYS = ("F1", "F2", "T", "phi")


@dataclasses.dataclass(frozen=True)
class RestToRestPlan:
    """``plan.kind = "rest_to_rest"``: ``ppr_rs.plan.rest_to_rest(start, goal, t0, t1)``.

    ``start``, ``goal``: ``(xB [m], yB [m], theta2 [rad])``; ``t0 < t1`` [s].
    """

    start: tuple[float, float, float] = (0.5, 0.5, _PI_4)
    goal: tuple[float, float, float] = (1.5, 1.5, _PI_4)
    t0: float = 10.0
    t1: float = 30.0
    profile: Profile = "paper"
    kind: Literal["rest_to_rest"] = "rest_to_rest"

    def build(self) -> Trajectory:
        """The plan as a :class:`ppr_rs.Trajectory`."""
        return rest_to_rest(self.start, self.goal, self.t0, self.t1, profile=self.profile)

    def to_dict(self) -> dict[str, Any]:
        """TOML-ready description."""
        return {
            "kind": self.kind,
            "start": list(self.start),
            "goal": list(self.goal),
            "t0": self.t0,
            "t1": self.t1,
            "profile": self.profile,
        }


@dataclasses.dataclass(frozen=True)
class WaypointsPlan:
    """``plan.kind = "waypoints"``: ``ppr_rs.plan.waypoints(points, times)``, at rest at each point.

    ``points``: ``k >= 2`` rows ``(xB [m], yB [m], theta2 [rad])``; ``times``: ``k`` increasing [s].
    """

    points: tuple[tuple[float, float, float], ...]
    times: tuple[float, ...]
    profile: Profile = "paper"
    kind: Literal["waypoints"] = "waypoints"

    def build(self) -> Trajectory:
        """The plan as a :class:`ppr_rs.Trajectory`."""
        return waypoints(self.points, self.times, profile=self.profile)

    def to_dict(self) -> dict[str, Any]:
        """TOML-ready description."""
        return {
            "kind": self.kind,
            "points": [list(p) for p in self.points],
            "times": list(self.times),
            "profile": self.profile,
        }


@dataclasses.dataclass(frozen=True)
class ThroughPlan:
    """``plan.kind = "through"``: ``ppr_rs.plan.through(points, times, velocities=...)``.

    A C4 spline through every point, at rest only at the first and the last. ``points``:
    ``k >= 2`` rows ``(xB [m], yB [m], theta2 [rad])``; ``times``: ``k`` increasing [s];
    ``velocities``: ``k - 2`` rows of rates at the interior points, or None (free).
    """

    points: tuple[tuple[float, float, float], ...]
    times: tuple[float, ...]
    velocities: tuple[tuple[float, float, float], ...] | None = None
    kind: Literal["through"] = "through"

    def build(self) -> Trajectory:
        """The plan as a :class:`ppr_rs.Trajectory`."""
        return through(self.points, self.times, velocities=self.velocities)

    def to_dict(self) -> dict[str, Any]:
        """TOML-ready description."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "points": [list(p) for p in self.points],
            "times": list(self.times),
        }
        if self.velocities is not None:
            out["velocities"] = [list(v) for v in self.velocities]
        return out


BasePlanSpec = RestToRestPlan | WaypointsPlan | ThroughPlan


@dataclasses.dataclass(frozen=True)
class TimeScaledPlan:
    """``plan.time_scale_to_limits = true``: ``ppr_rs.plan.time_scaled`` of another plan.

    The plan of ``base`` slowed (or sped up) uniformly to the shortest duration whose
    feedforward with the model ``params`` meets ``limits`` (the scenario's ``[limits]``; ``F1``,
    ``F2``, ``T`` not given are unlimited, ``phi`` is the deflection limit).
    """

    base: BasePlanSpec
    params: RobotParams
    limits: Limits

    @property
    def kind(self) -> str:
        """The kind of the plan that is scaled."""
        return self.base.kind

    def build(self) -> Trajectory:
        """The time-scaled plan as a :class:`ppr_rs.Trajectory`."""
        lim = tuple(
            math.inf if v is None else v for v in (self.limits.F1, self.limits.F2, self.limits.T)
        )
        return time_scaled(self.base.build(), self.params, lim, max_deflection=self.limits.phi)

    def to_dict(self) -> dict[str, Any]:
        """TOML-ready description (the base plan's, with ``time_scale_to_limits = true``)."""
        return {**self.base.to_dict(), "time_scale_to_limits": True}


PlanSpec = RestToRestPlan | WaypointsPlan | ThroughPlan | TimeScaledPlan


@dataclasses.dataclass(frozen=True)
class Limits:
    """Optional actuator/deflection limits checked against the plan's feedforward peaks.

    ``F1``, ``F2`` [N], ``T`` [N·m], ``phi`` [rad]; ``None`` means unchecked.
    """

    F1: float | None = None
    F2: float | None = None
    T: float | None = None
    phi: float | None = None

    def check(self, peaks: Mapping[str, float]) -> dict[str, bool]:
        """For each limited quantity, whether the peak exceeds the limit."""
        out: dict[str, bool] = {}
        for name in ("F1", "F2", "T", "phi"):
            lim = getattr(self, name)
            if lim is not None:
                out[name] = bool(peaks[name] > lim)
        return out

    def to_dict(self) -> dict[str, float]:
        """TOML-ready table of the limits that are set."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


def parse_plan(top: Table, params: RobotParams, limits: Limits | None) -> PlanSpec:
    """The ``[plan]`` table (time-scaled to ``limits`` when it asks to)."""
    tab = top.table("plan")
    if tab is None:
        top.fail("plan", "required table is missing")
    kind = tab.string("kind")
    if kind in PLAN_KEYS:
        tab.allow(*PLAN_KEYS[kind])
    plan: BasePlanSpec
    if kind == "rest_to_rest":
        start = tab.vector("start", 3)
        goal = tab.vector("goal", 3)
        t0 = tab.number("t0")
        t1 = tab.number("t1")
        if not t1 > t0:
            tab.fail("t1", f"must be > plan.t0 ({t0:g} s), got {t1:g}")
        plan = RestToRestPlan(
            start=_xyz(start), goal=_xyz(goal), t0=t0, t1=t1, profile=_profile(tab)
        )
    elif kind == "waypoints":
        points, times = _points_times(tab)
        plan = WaypointsPlan(points=points, times=times, profile=_profile(tab))
    elif kind == "through":
        points, times = _points_times(tab)
        velocities = None
        if tab.has("velocities"):
            raw = tab.get("velocities")
            n_int = len(points) - 2
            if not isinstance(raw, list) or len(raw) != n_int:
                tab.fail(
                    "velocities",
                    f"expected an array of {n_int} rates [xB_dot, yB_dot, theta2_dot], one per "
                    f"interior point, got {type_name(raw)}"
                    + (f" of length {len(raw)}" if isinstance(raw, list) else ""),
                )
            velocities = tuple(
                _xyz(vector(f"{tab.key('velocities')}[{i}]", v, 3)) for i, v in enumerate(raw)
            )
        plan = ThroughPlan(points=points, times=times, velocities=velocities)
    else:
        tab.fail("kind", f'expected "rest_to_rest", "waypoints" or "through", got {kind!r}')
    scale = False
    if tab.has("time_scale_to_limits"):
        scale = tab.get("time_scale_to_limits")
        if not isinstance(scale, bool):
            tab.fail("time_scale_to_limits", f"expected true or false, got {type_name(scale)}")
    tab.finish()
    if not scale:
        return plan
    if limits is None or all(getattr(limits, k) is None for k in LIMIT_KEYS):
        tab.fail("time_scale_to_limits", "needs a [limits] table with F1, F2, T and/or phi")
    return TimeScaledPlan(base=plan, params=params, limits=limits)


def _points_times(tab: Table) -> tuple[tuple[tuple[float, float, float], ...], tuple[float, ...]]:
    pts_raw = tab.get("points")
    if not isinstance(pts_raw, list) or len(pts_raw) < 2:
        tab.fail(
            "points",
            "expected an array of at least 2 points [xB, "
            f"yB, theta2], got {type_name(pts_raw)}"
            + (f" of length {len(pts_raw)}" if isinstance(pts_raw, list) else ""),
        )
    points = tuple(_xyz(vector(f"{tab.key('points')}[{i}]", p, 3)) for i, p in enumerate(pts_raw))
    times_raw = tab.get("times")
    times = vector(tab.key("times"), times_raw, len(points))
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise ScenarioError(
                f"{tab.key('times')}[{i}]",
                f"times must increase, got {times[i]:g} after {times[i - 1]:g}",
            )
    return points, times


def _profile(tab: Table) -> Profile:
    value = tab.string("profile", "paper")
    if value == "paper":
        return "paper"
    if value == "symmetric":
        return "symmetric"
    tab.fail("profile", f"expected one of {', '.join(map(repr, PROFILES))}, got {value!r}")


def _xyz(v: tuple[float, ...]) -> tuple[float, float, float]:
    return (v[0], v[1], v[2])
