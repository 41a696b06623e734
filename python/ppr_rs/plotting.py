"""Figures of simulation results (needs the ``plot`` extra: matplotlib).

Every function returns a :class:`matplotlib.figure.Figure` built without ``pyplot``, so nothing
accumulates in a global figure list: in a notebook the returned figure displays itself, in a
script call ``fig.savefig(path)`` (or :func:`savefig`). Axes carry units. Desired trajectories
(and the plan's feedforward) are drawn dashed in black on top of the solid actual ones, so they
stay visible where tracking is exact. Log-scale error panels stop at :data:`ERROR_FLOOR`, marked
as the round-off level. A disturbed run (``disturbance=``, or the scenario a result came from)
marks the disturbance: a dotted line at each step time, a caption with each channel's kind and
size, and in the input panels the input at the plant ``u + d`` beside the controller's ``u``.

The figures of the paper's Section 5 are :func:`plot_states` (Figure 2), :func:`plot_inputs`
(Figure 3) and :func:`plot_result` (Figure 4, states and inputs together);
:func:`plot_comparison` sets several controllers side by side and :func:`plot_path` shows the
base path in the plane. :func:`animate` (from :mod:`ppr_rs.animation`) writes the robot's motion
as a GIF or MP4.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ._figure_marks import (
    ERROR_FLOOR,
    active_channels,
    mark_disturbance,
    mark_error_floor,
    plant_input_into,
    reaches_floor,
    run_disturbance,
)
from .animation import animate
from .disturbance import Disturbance
from .result import SimResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .plan import Feedforward, Trajectory

__all__ = [
    "COLORS",
    "ERROR_FLOOR",
    "MAX_POINTS",
    "animate",
    "mark_error_floor",
    "plot_comparison",
    "plot_inputs",
    "plot_path",
    "plot_result",
    "plot_states",
    "reaches_floor",
    "savefig",
]

FloatArray = npt.NDArray[np.float64]

#: Colour of each controller kind (other labels cycle through the default colours).
COLORS: dict[str, str] = {"pbc": "tab:blue", "flatness": "tab:orange"}
_CYCLE = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")

_STATE_LABELS = (r"$x_B$ [m]", r"$y_B$ [m]", r"$\theta$ [rad]", r"$\theta_2$ [rad]")
_STATE_TITLES = (
    "base position $x_B$",
    "base position $y_B$",
    r"body angle $\theta$",
    r"arm angle $\theta_2$",
)
_INPUT_LABELS = (r"$F_1$ [N]", r"$F_2$ [N]", r"$T$ [N$\cdot$m]")
_INPUT_TITLES = ("force $F_1$", "force $F_2$", "torque $T$")
_TIME = "time $t$ [s]"

#: Style of desired trajectories and references: dashed, black, above the actual lines.
_DESIRED: dict[str, Any] = {"color": "k", "ls": "--", "lw": 1.2, "zorder": 3.0}
#: Style of actual (simulated) lines.
_ACTUAL_Z = 2.0


#: Lines are drawn with at most about this many points (a stride over the samples; the first and
#: last samples are always kept), which keeps figures fast without visible loss.
MAX_POINTS = 5000


def _idx(n: int) -> npt.NDArray[np.intp]:
    stride = max(1, -(-n // MAX_POINTS))
    idx = np.arange(0, n, stride)
    if n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def _thin(result: SimResult) -> SimResult:
    """A view of ``result`` with at most about ``MAX_POINTS`` samples (for drawing only)."""
    n = len(result)
    if n <= MAX_POINTS:
        return result
    i = _idx(n)
    return SimResult(
        t=result.t[i],
        q=result.q[i],
        qdot=result.qdot[i],
        u=result.u[i],
        q_ref=result.q_ref[i],
        status=result.status,
        t_diverged=result.t_diverged,
        message=result.message,
        dt=result.dt,
        record_every=result.record_every,
        meta=result.meta,
    )


def _thin_ff(ff: Feedforward | None) -> Feedforward | None:
    if ff is None or ff.t.size <= MAX_POINTS:
        return ff
    import dataclasses

    i = _idx(ff.t.size)
    return dataclasses.replace(
        ff, t=ff.t[i], theta=ff.theta[i], phi=ff.phi[i], F1=ff.F1[i], F2=ff.F2[i], T=ff.T[i]
    )


def _figure(figsize: tuple[float, float]) -> Figure:
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        raise ImportError("ppr_rs.plotting needs matplotlib: pip install 'ppr_rs[plot]'") from exc
    return Figure(figsize=figsize, dpi=110, layout="constrained")


def _color(label: str, result: SimResult | None, index: int) -> str:
    kind = None if result is None else result.meta.get("kind")
    if label in COLORS:
        return COLORS[label]
    if isinstance(kind, str) and kind in COLORS and index == 0:
        return COLORS[kind]
    return _CYCLE[index % len(_CYCLE)]


def _motion(ax: Axes, motion: tuple[float, float] | None, *, label: bool) -> None:
    if motion is not None:
        ax.axvspan(
            motion[0], motion[1], color="0.92", zorder=0, label="plan in motion" if label else None
        )


def _finish_axes(ax: Axes, ylabel: str, title: str) -> None:
    ax.set_xlabel(_TIME)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize="medium")
    ax.grid(True, alpha=0.35)


def _name(result: SimResult, label: str | None) -> str:
    if label is not None:
        return label
    lab = result.meta.get("controller") or result.meta.get("kind")
    return str(lab) if lab else "actual"


def _states_into(
    axes: Sequence[Axes],
    result: SimResult,
    name: str,
    color: str,
    motion: tuple[float, float] | None,
) -> None:
    for j, ax in enumerate(axes):
        _motion(ax, motion, label=j == 0)
        ax.plot(result.t, result.q[:, j], color=color, lw=1.8, zorder=_ACTUAL_Z, label=name)
        ax.plot(result.t, result.q_ref[:, j], label="desired", **_DESIRED)
        title = _STATE_TITLES[j] + (r" (desired $\theta_d$ from (4.2))" if j == 2 else "")
        _finish_axes(ax, _STATE_LABELS[j], title)
    axes[0].legend(loc="best", fontsize="small")


def _inputs_into(
    axes: Sequence[Axes],
    result: SimResult,
    name: str,
    color: str,
    feedforward: Feedforward | None,
    motion: tuple[float, float] | None,
    dist: Disturbance | None = None,
) -> None:
    label = name if dist is None else f"{name}: u (controller, disturbance not included)"
    for j, ax in enumerate(axes):
        _motion(ax, motion, label=j == 0)
        if feedforward is not None:
            ff = (feedforward.F1, feedforward.F2, feedforward.T)[j]
            ax.plot(feedforward.t, ff, label="feedforward (plan, model)", **_DESIRED)
        ax.plot(result.t, result.u[:, j], color=color, lw=1.8, zorder=_ACTUAL_Z, label=label)
        ax.axhline(0.0, color="0.6", lw=0.8)
        _finish_axes(ax, _INPUT_LABELS[j], _input_title(j, dist))
    plant_input_into(axes, result, dist)
    axes[0].legend(loc="best", fontsize="small")


def _input_title(j: int, dist: Disturbance | None) -> str:
    if dist is None:
        return _INPUT_TITLES[j]
    if active_channels(dist)[j]:
        return _INPUT_TITLES[j] + ": u and u + d"
    return _INPUT_TITLES[j] + " (not disturbed)"


def _bottom_labels_only(grid: Any) -> None:
    """Keep the time label on the bottom row of a (rows, cols) grid of axes with shared x."""
    for ax in np.asarray(grid, dtype=object)[:-1].ravel():
        ax.set_xlabel("")


def _suptitle(fig: Figure, title: str | None, result: SimResult | None = None) -> None:
    if title:
        text = title
        if result is not None and result.status != "ok":
            text += f"  [{result.message}]"
        fig.suptitle(text)


def plot_states(
    result: SimResult,
    *,
    label: str | None = None,
    title: str | None = None,
    motion: tuple[float, float] | None = None,
    disturbance: Disturbance | None = None,
) -> Figure:
    """``xB, yB, theta, theta2`` against their desired trajectories (paper, Figure 2).

    Parameters
    ----------
    result : SimResult
        A closed-loop run; ``q`` (n, 4) is drawn solid, ``q_ref`` (n, 4) dashed.
    label : str, optional
        Legend entry of the actual trajectory (default: the controller in ``result.meta``).
    title : str, optional
        Figure title.
    motion : (t0, t1), optional
        Shade the interval [s] where the plan moves.
    disturbance : Disturbance, optional
        The input disturbance of the run, marked on the figure (default: the one recorded in
        ``result.meta``, e.g. by ``Scenario.run``; nothing is marked for an undisturbed run).

    Returns
    -------
    matplotlib.figure.Figure
        Four panels (2 x 2).
    """
    result = _thin(result)
    dist = run_disturbance(result, disturbance)
    fig = _figure((10.5, 6.8))
    axes = fig.subplots(2, 2, sharex=True).ravel()
    _states_into(
        list(axes), result, _name(result, label), _color(_name(result, label), result, 0), motion
    )
    if dist is not None:
        mark_disturbance(fig, list(axes), [dist], inputs=False)
        axes[0].legend(loc="best", fontsize="small")
    _bottom_labels_only(axes.reshape(2, 2))
    _suptitle(fig, title, result)
    return fig


def plot_inputs(
    result: SimResult,
    *,
    feedforward: Feedforward | None = None,
    label: str | None = None,
    title: str | None = None,
    motion: tuple[float, float] | None = None,
    disturbance: Disturbance | None = None,
) -> Figure:
    """The inputs ``F1, F2, T`` of a run (paper, Figure 3).

    Parameters
    ----------
    result : SimResult
        A closed-loop run; ``u`` (n, 3) is drawn.
    feedforward : Feedforward, optional
        The plan's open-loop inputs (``Trajectory.feedforward``), drawn dashed for reference.
    label, title, motion, disturbance
        As in :func:`plot_states`. ``result.u`` is the controller's command; for a disturbed
        run the input at the plant ``u + d`` is drawn too (dash-dot) and the legend says so.

    Returns
    -------
    matplotlib.figure.Figure
        Three stacked panels.
    """
    result, feedforward = _thin(result), _thin_ff(feedforward)
    dist = run_disturbance(result, disturbance)
    fig = _figure((9.5, 7.2))
    axes = fig.subplots(3, 1, sharex=True)
    name = _name(result, label)
    _inputs_into(list(axes), result, name, _color(name, result, 0), feedforward, motion, dist)
    if dist is not None:
        mark_disturbance(fig, list(axes), [dist])
        axes[0].legend(loc="best", fontsize="small")
    _bottom_labels_only(axes.reshape(3, 1))
    _suptitle(fig, title, result)
    return fig


def plot_result(
    result: SimResult,
    *,
    feedforward: Feedforward | None = None,
    label: str | None = None,
    title: str | None = None,
    motion: tuple[float, float] | None = None,
    disturbance: Disturbance | None = None,
) -> Figure:
    """States, arm deflection and inputs of one run in one figure (paper, Figure 4).

    Top row: ``xB, yB, theta, theta2`` with their desired trajectories; bottom row:
    ``F1, F2, T`` and the deflection ``phi = theta2 - theta``.

    Parameters
    ----------
    result, feedforward, label, title, motion, disturbance
        As in :func:`plot_states` and :func:`plot_inputs`.

    Returns
    -------
    matplotlib.figure.Figure
        Eight panels (2 x 4).
    """
    result, feedforward = _thin(result), _thin_ff(feedforward)
    dist = run_disturbance(result, disturbance)
    fig = _figure((15.0, 6.8))
    axes = fig.subplots(2, 4, sharex=True)
    name = _name(result, label)
    color = _color(name, result, 0)
    _states_into(list(axes[0]), result, name, color, motion)
    _inputs_into(list(axes[1, :3]), result, name, color, feedforward, motion, dist)
    ax = axes[1, 3]
    _motion(ax, motion, label=False)
    if feedforward is not None:
        ax.plot(feedforward.t, feedforward.phi, label="feedforward", **_DESIRED)
    ax.plot(result.t, result.phi, color=color, lw=1.8, zorder=_ACTUAL_Z, label=name)
    ax.axhline(0.0, color="0.6", lw=0.8)
    _finish_axes(ax, r"$\phi$ [rad]", r"arm deflection $\phi = \theta_2 - \theta$")
    if dist is not None:
        mark_disturbance(fig, list(axes.ravel()), [dist])
        axes[0, 0].legend(loc="best", fontsize="small")
        axes[1, 0].legend(loc="best", fontsize="x-small")
    _bottom_labels_only(axes)
    _suptitle(fig, title, result)
    return fig


def plot_comparison(
    results: Mapping[str, SimResult],
    *,
    title: str | None = None,
    motion: tuple[float, float] | None = None,
    disturbance: Disturbance | None = None,
) -> Figure:
    """Several controllers side by side: ``theta2``, deflection ``phi``, tracking error, inputs.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs by label (legend entries), e.g. ``{"pbc": ..., "flatness": ...}``.
    title, motion
        As in :func:`plot_states`.
    disturbance : Disturbance, optional
        The input disturbance of every run (default: each run's own, from its ``meta``); the
        inputs drawn are the controllers' commands, without it.

    Returns
    -------
    matplotlib.figure.Figure
        Six panels (2 x 3): ``theta2`` with its desired trajectory, ``phi``, the flat-output
        error norm ``|e|`` (log scale, from :data:`ERROR_FLOOR`), ``F1``, ``F2``, ``T``.
    """
    if not results:
        raise ValueError("plot_comparison needs at least one result")
    results = {k: _thin(v) for k, v in results.items()}
    fig = _figure((15.0, 7.5))
    axes = fig.subplots(2, 3, sharex=True)
    first = next(iter(results.values()))
    for ax in axes.ravel():
        _motion(ax, motion, label=False)
    axes[0, 0].plot(first.t, first.q_ref[:, 3], label=r"desired $\theta_2^*$", **_DESIRED)
    near_floor = False
    for i, (name, res) in enumerate(results.items()):
        color = _color(name, res, i)
        axes[0, 0].plot(res.t, res.q[:, 3], color=color, lw=1.8, zorder=_ACTUAL_Z, label=name)
        axes[0, 1].plot(res.t, res.phi, color=color, lw=1.5, label=name)
        err = np.linalg.norm(res.flat_error, axis=1)
        near_floor = near_floor or reaches_floor(err)
        axes[0, 2].semilogy(res.t, np.maximum(err, ERROR_FLOOR), color=color, lw=1.5, label=name)
        for j in range(3):
            axes[1, j].plot(res.t, res.u[:, j], color=color, lw=1.5, label=name)
    _finish_axes(axes[0, 0], _STATE_LABELS[3], _STATE_TITLES[3])
    _finish_axes(axes[0, 1], r"$\phi$ [rad]", r"arm deflection $\phi = \theta_2 - \theta$")
    _finish_axes(
        axes[0, 2], r"$|e|$ [m, rad]", r"flat-output error $|(e_x, e_y, e_{\theta_2})|$ (log scale)"
    )
    if near_floor:
        mark_error_floor(axes[0, 2])
    dists = [
        d for d in (run_disturbance(r, disturbance) for r in results.values()) if d is not None
    ]
    for j in range(3):
        axes[1, j].axhline(0.0, color="0.6", lw=0.8)
        title_j = _INPUT_TITLES[j] + (
            " (controllers' u, disturbance not included)" if dists else ""
        )
        _finish_axes(axes[1, j], _INPUT_LABELS[j], title_j)
    if dists:
        mark_disturbance(fig, list(axes.ravel()), dists)
    axes[0, 0].legend(loc="best", fontsize="small")
    axes[0, 1].axhline(0.0, color="0.6", lw=0.8)
    _bottom_labels_only(axes)
    _suptitle(fig, title)
    return fig


def plot_path(
    results: Mapping[str, SimResult],
    *,
    traj: Trajectory | None = None,
    title: str | None = None,
) -> Figure:
    """The base path ``(xB, yB)`` in the plane, desired and actual.

    Parameters
    ----------
    results : mapping of str to SimResult
        Runs by label.
    traj : Trajectory, optional
        The plan; its waypoints (segment ends) are marked.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        One panel with equal axis scales [m].
    """
    if not results:
        raise ValueError("plot_path needs at least one result")
    results = {k: _thin(v) for k, v in results.items()}
    fig = _figure((7.0, 6.5))
    ax = fig.subplots()
    first = next(iter(results.values()))
    ax.plot(first.q_ref[:, 0], first.q_ref[:, 1], label="desired", **_DESIRED)
    for i, (name, res) in enumerate(results.items()):
        ax.plot(
            res.q[:, 0],
            res.q[:, 1],
            color=_color(name, res, i),
            lw=1.8,
            zorder=_ACTUAL_Z,
            label=name,
        )
        ax.plot(res.q[0, 0], res.q[0, 1], "o", color=_color(name, res, i), ms=5)
    if traj is not None:
        pts = traj(np.asarray(traj.breaks))
        ax.plot(pts[:, 0], pts[:, 1], "s", color="0.15", ms=6, mfc="white", label="plan waypoints")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("$x_B$ [m]")
    ax.set_ylabel("$y_B$ [m]")
    ax.set_title("base path (circles: initial positions)", fontsize="medium")
    ax.grid(True, alpha=0.35)
    ax.legend(loc="best", fontsize="small")
    _suptitle(fig, title)
    return fig


def savefig(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 130, **kwargs: Any) -> Path:
    """Write ``fig`` (PNG, SVG, PDF, ... by suffix) and return the path."""
    target = Path(path)
    fig.savefig(target, dpi=dpi, **kwargs)
    return target
