"""Marks that make figures honest: the round-off floor of log error panels, input disturbances.

Used by :mod:`ppr_rs.plotting` and the study figures; matplotlib objects come in as arguments,
so importing this module needs no matplotlib.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .disturbance import DISTURBANCE_FIELDS, Disturbance
from .result import SimResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "ERROR_FLOOR",
    "active_channels",
    "describe_disturbance",
    "mark_disturbance",
    "mark_error_floor",
    "plant_input_into",
    "reaches_floor",
    "run_disturbance",
]

FloatArray = npt.NDArray[np.float64]

#: Log-scale error panels draw errors no lower than this [m, rad]: below it the error of a double
#: precision simulation is round-off (the clipped values sit on the marked floor line).
ERROR_FLOOR = 1e-12
_DIST_COLOR = "tab:red"
_INPUT_UNITS = ("N", "N", "N·m")
_INPUT_NAMES = ("F1", "F2", "T")


def active_channels(dist: Disturbance | None) -> tuple[bool, ...]:
    if dist is None:
        return (False, False, False)
    tab = dist.as_array().reshape(3, 6)
    return tuple(bool(np.any(tab[j, [0, 1, 3]] != 0.0)) for j in range(3))


def mark_error_floor(ax: Axes, floor: float = ERROR_FLOOR) -> None:
    """Mark ``floor`` on a log-scale error panel as the round-off level; call after the data.

    Panels whose error comes near the floor (:func:`reaches_floor`) mark it. Draw the error
    clipped to the floor (``np.maximum(err, floor)``, NaN kept) so that values below it sit on
    the line; the y axis then starts just below the floor.
    """
    ax.axhline(
        floor,
        color="0.35",
        ls=":",
        lw=1.0,
        zorder=1.5,
        gid="error_floor",
        label=f"round-off level ({floor:.0e})",
    )
    ax.text(
        0.99,
        floor,
        f"round-off level ({floor:.0e})",
        transform=ax.get_yaxis_transform(),
        ha="right",
        va="bottom",
        fontsize="x-small",
        color="0.35",
        gid="error_floor",
    )
    ax.set_ylim(bottom=floor / 3.0)


def reaches_floor(err: npt.ArrayLike, floor: float = ERROR_FLOOR) -> bool:
    """Whether an error comes within a factor 10 of ``floor`` (then the floor is marked)."""
    e = np.asarray(err, dtype=np.float64)
    return bool(np.any(e[np.isfinite(e)] < 10.0 * floor))


def run_disturbance(result: SimResult, given: Disturbance | None) -> Disturbance | None:
    """The active disturbance of a run: ``given``, else the one its metadata records."""
    if given is not None:
        if not isinstance(given, Disturbance):
            raise TypeError(
                f"disturbance must be a ppr_rs.Disturbance or None, got {type(given).__name__}"
            )
        return given if given.active else None
    raw = result.meta.get("disturbance")
    if raw is None and isinstance(result.meta.get("scenario"), Mapping):
        raw = result.meta["scenario"].get("disturbance")
    dist: Disturbance | None = None
    if isinstance(raw, Disturbance):
        dist = raw
    elif isinstance(raw, Mapping):
        try:
            dist = Disturbance(**{k: raw[k] for k in DISTURBANCE_FIELDS if k in raw})
        except (TypeError, ValueError):
            dist = None
    return dist if dist is not None and dist.active else None


def _disturbance_values(dist: Disturbance, t: FloatArray) -> FloatArray:
    """d(t), shape (n, 3): the disturbance added to the command at the plant."""
    tab = dist.as_array().reshape(3, 6)  # per input: constant, step, step_time, sin_*
    tt = np.asarray(t, dtype=np.float64)[:, None]
    out: FloatArray = (
        tab[:, 0]
        + np.where(tt >= tab[:, 2], tab[:, 1], 0.0)
        + tab[:, 3] * np.sin(tab[:, 4] * tt + tab[:, 5])
    )
    return out


def _channel_text(row: FloatArray, unit: str) -> str:
    c, step, t_step, amp, freq, _ = (float(v) for v in row)
    items = []
    if c != 0.0:
        items.append(f"constant {c:+.3g} {unit}")
    if step != 0.0:
        items.append(f"step {step:+.3g} {unit} at t = {t_step:g} s")
    if amp != 0.0:
        items.append(f"sine {amp:.3g} {unit} at {freq:g} rad/s")
    return ", ".join(items)


def describe_disturbance(dist: Disturbance) -> str:
    """Each disturbed input with its kinds and sizes, e.g. ``F1, F2: step +0.05 N at t = 15 s``."""
    tab = dist.as_array().reshape(3, 6)
    groups: dict[str, list[str]] = {}
    for j in range(3):
        text = _channel_text(tab[j], _INPUT_UNITS[j])
        if text:
            groups.setdefault(text, []).append(_INPUT_NAMES[j])
    return "; ".join(f"{', '.join(names)}: {text}" for text, names in groups.items())


def _step_times(dist: Disturbance) -> list[float]:
    tab = dist.as_array().reshape(3, 6)
    return sorted({float(tab[j, 2]) for j in range(3) if tab[j, 1] != 0.0})


def mark_disturbance(
    fig: Figure, axes: Sequence[Axes], dists: Sequence[Disturbance], *, inputs: bool = True
) -> None:
    """Dotted lines at the step times on every panel and a caption naming each disturbance."""
    times = sorted({ts for d in dists for ts in _step_times(d)})
    for i, ax in enumerate(axes):
        for k, ts in enumerate(times):
            ax.axvline(
                ts,
                color=_DIST_COLOR,
                ls=":",
                lw=1.3,
                zorder=2.5,
                gid="disturbance",
                label="disturbance step" if i == 0 and k == 0 else None,
            )
    texts = list(dict.fromkeys(describe_disturbance(d) for d in dists))
    fig.supxlabel(
        "input disturbance at the plant: "
        + " | ".join(texts)
        + (". Solid u: the controller's command (disturbance not included)." if inputs else "."),
        fontsize="small",
        color=_DIST_COLOR,
        gid="disturbance",
    )


def plant_input_into(axes: Sequence[Axes], result: SimResult, dist: Disturbance | None) -> None:
    """The input at the plant ``u + d`` on each disturbed input panel."""
    if dist is None:
        return
    d = _disturbance_values(dist, result.t)
    for j, (ax, active) in enumerate(zip(axes, active_channels(dist), strict=True)):
        if active:
            ax.plot(
                result.t,
                result.u[:, j] + d[:, j],
                color=_DIST_COLOR,
                lw=1.0,
                ls="-.",
                zorder=2.2,
                gid="disturbance",
                label="u + d (input at the plant)",
            )
