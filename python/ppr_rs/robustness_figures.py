"""Figures of the robustness study (matplotlib, Agg canvas, no pyplot state).

:func:`figures` builds them (``{file name: Figure}``), :func:`write_figures` saves them. Box plots
state their convention on the figure (box: quartiles, black line: median, whiskers: 5–95 %) and
say under a box how many samples it holds when that is fewer than were drawn (the others
diverged); log-scale error panels stop at the round-off floor ``plotting.ERROR_FLOOR``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from .monte_carlo import VALUE_METRICS
from .plotting import ERROR_FLOOR, mark_error_floor, reaches_floor
from .study import COLORS, CONTROLLERS, LABELS, METRIC_LABELS, success_rate

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .robustness import CellResult, StudyConfig
    from .robustness_hardware import HardwareCell

__all__ = [
    "BOX_CONVENTION",
    "DIST_XLABEL",
    "ERROR_METRICS",
    "figures",
    "hardware_figures",
    "write_figures",
    "write_hardware_figures",
]

FloatArray = npt.NDArray[np.float64]

DIST_XLABEL = "disturbance amplitude A [N; torque A/2 N·m]"
#: The box plot convention, printed on every figure with box plots.
BOX_CONVENTION = "box: quartiles, black line: median, whiskers: 5–95 % (no outliers drawn)"
#: Metrics that are tracking errors (drawn no lower than the round-off floor).
ERROR_METRICS: tuple[str, ...] = ("rms_error", "max_error", "final_error")
_WHIS = (5.0, 95.0)
_MEDIAN: dict[str, Any] = {"color": "k", "lw": 1.8}


def _boxes(
    ax: Axes,
    data: Sequence[FloatArray],
    positions: Sequence[float],
    n_drawn: int,
    *,
    width: float,
    color: str | None,
) -> None:
    """Box plots of ``data`` at ``positions``; ``n=k`` under each box holding fewer than drawn."""
    shown = [v if v.size else np.array([np.nan]) for v in data]
    bp = ax.boxplot(
        shown,
        positions=list(positions),
        widths=width,
        whis=_WHIS,
        showfliers=False,
        patch_artist=True,
        medianprops=_MEDIAN,
    )
    for patch in bp["boxes"]:
        patch.set_facecolor(color if color is not None else "0.8")
        patch.set_alpha(0.6)
    for line in bp["medians"]:
        line.set_gid("median")
    for x, v in zip(positions, data, strict=True):
        if v.size < n_drawn:
            ax.text(
                x,
                0.015,
                f"n={v.size}",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize="x-small",
                gid="box_count",
            )


def _room_below(ax: Axes) -> None:
    """Widen a log axis downwards so the ``n=`` labels sit under the boxes."""
    lo, hi = ax.get_ylim()
    if lo > 0 and hi > lo:
        ax.set_ylim(lo / (hi / lo) ** 0.12, hi)


def figures(cells: list[CellResult], cfg: StudyConfig) -> dict[str, Figure]:
    """The study's figures by file name (``uncertainty_distributions.png``, ...)."""
    from matplotlib.figure import Figure

    traj = cfg.scenario.trajectory()
    motion = (traj.t0, traj.t1)
    out: dict[str, Figure] = {}

    for sweep, xlabel, fname in (
        ("uncertainty", "parametric uncertainty ±L [%]", "uncertainty_distributions.png"),
        ("disturbance", DIST_XLABEL, "disturbance_distributions.png"),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        fig = Figure(figsize=(13, 7.5), layout="constrained")
        axes = fig.subplots(2, 3).ravel()
        for ax, metric in zip(axes, VALUE_METRICS, strict=True):
            floored = False
            for j, k in enumerate(CONTROLLERS):
                data = []
                for c in sel:
                    v = c.runs[k].metrics[metric]
                    v = v[~c.runs[k].diverged & np.isfinite(v) & (v > 0)]
                    if metric in ERROR_METRICS:
                        floored = floored or reaches_floor(v)
                        v = np.maximum(v, ERROR_FLOOR)
                    data.append(v)
                pos = np.arange(len(sel)) + (j - 0.5) * 0.36
                if sel:
                    _boxes(ax, data, list(pos), cfg.n, width=0.32, color=COLORS[k])
                ax.plot([], [], color=COLORS[k], lw=6, alpha=0.6, label=LABELS[k])
            ax.set_xticks(np.arange(len(sel)))
            scale = 100.0 if sweep == "uncertainty" else 1.0
            ax.set_xticklabels([f"{scale * c.condition.level:g}" for c in sel])
            ax.set_yscale("log")
            if floored:
                mark_error_floor(ax)
            _room_below(ax)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(METRIC_LABELS[metric])
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best")
        fig.suptitle(
            f"Metric distributions by {sweep} level: non-diverged samples of n = {cfg.n} per "
            "box (n=k under a box: k samples left)"
        )
        fig.supxlabel(BOX_CONVENTION, fontsize="small")
        out[fname] = fig

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axs = fig.subplots(1, 2)
    for ax, sweep, xlabel in (
        (axs[0], "uncertainty", "parametric uncertainty ±L [%]"),
        (axs[1], "disturbance", DIST_XLABEL),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        x = np.array([c.condition.level * (100 if sweep == "uncertainty" else 1) for c in sel])
        for k in CONTROLLERS:
            succ = [100 * success_rate(c.runs[k], cfg.success_tol) for c in sel]
            alive = [100 * (1 - c.runs[k].divergence_rate) for c in sel]
            ax.plot(x, succ, "o-", color=COLORS[k], label=f"{LABELS[k]}: success")
            ax.plot(x, alive, "s--", color=COLORS[k], alpha=0.6, label=f"{LABELS[k]}: not diverged")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("rate [%]")
        ax.set_ylim(-3, 103)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(
        f"Success (final_error ≤ {cfg.success_tol:g}, not diverged) and divergence, "
        f"n = {cfg.n} per point"
    )
    out["success_rate.png"] = fig

    for sweep, fname in (
        ("uncertainty", "error_bands_uncertainty.png"),
        ("disturbance", "error_bands_disturbance.png"),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        ncol = max(1, min(3, len(sel)))
        nrow = max(1, math.ceil(len(sel) / ncol))
        fig = Figure(figsize=(4.6 * ncol, 3.4 * nrow), layout="constrained")
        axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False).ravel())
        for ax, c in zip(axes, sel, strict=False):
            near_floor = False
            for k in CONTROLLERS:
                e = c.bands[k]
                near_floor = near_floor or reaches_floor(e)
                with np.errstate(all="ignore"):
                    med = np.maximum(_nanq(e, 0.5), ERROR_FLOOR)
                    lo = np.maximum(_nanq(e, 0.1), ERROR_FLOOR)
                    hi = np.maximum(_nanq(e, 0.9), ERROR_FLOOR)
                ax.fill_between(c.band_t, lo, hi, color=COLORS[k], alpha=0.25, lw=0)
                ax.plot(c.band_t, med, color=COLORS[k], label=f"{LABELS[k]} median")
            ax.set_yscale("log")
            if near_floor:
                mark_error_floor(ax)
            ax.set_xlabel("time t [s]")
            ax.set_ylabel("|e(t)| [m, rad]")
            ax.set_title(f"{sweep} {c.condition.label} ({c.bands['pbc'].shape[0]} samples)")
            ax.axvspan(*motion, color="0.9", zorder=0)
            ax.grid(True, alpha=0.3)
        for ax in axes[len(sel) :]:
            ax.set_visible(False)
        if sel:
            axes[0].legend(loc="best", fontsize=8)
        fig.suptitle("Flat-output tracking error: median and 10–90 % band (grey: planned motion)")
        out[fname] = fig

    fig = Figure(figsize=(9, 4.6), layout="constrained")
    ax = fig.subplots()
    data = []
    names = []
    for c in cells:
        a, b = c.runs["pbc"], c.runs["flatness"]
        ok = ~a.diverged & ~b.diverged
        r = b.metrics["rms_error"][ok] / a.metrics["rms_error"][ok]
        data.append(r[np.isfinite(r) & (r > 0)])
        tag = "unc." if c.condition.sweep == "uncertainty" else "dist."
        names.append(f"{tag} {c.condition.label}")
    if data:
        _boxes(ax, data, list(np.arange(1, len(data) + 1)), cfg.n, width=0.5, color=None)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(1, len(names) + 1))
    ax.set_xticklabels(names, rotation=30, ha="right")
    ax.set_yscale("log")
    _room_below(ax)
    ax.set_ylabel("rms_error ratio flatness / PBC [–]")
    ax.set_title(
        f"Paired per-sample ratio (below 1: flatness tracks better); pairs where neither "
        f"diverged, of n = {cfg.n}"
    )
    ax.grid(True, alpha=0.3)
    fig.supxlabel(BOX_CONVENTION + "; n=k under a box: k pairs left", fontsize="small")
    out["paired_ratio.png"] = fig
    return out


def write_figures(cells: list[CellResult], cfg: StudyConfig, outdir: Path) -> None:
    """Write the study's figures into ``outdir`` (PNG, 110 dpi)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for name, fig in figures(cells, cfg).items():
        FigureCanvasAgg(fig)
        fig.savefig(outdir / name, dpi=110)


def _nanq(e: FloatArray, q: float) -> FloatArray:
    out = np.full(e.shape[1], np.nan)
    cols = np.any(np.isfinite(e), axis=0)
    if np.any(cols):
        out[cols] = np.nanquantile(e[:, cols], q, axis=0)
    return out


def hardware_figures(cells: list[HardwareCell], cfg: StudyConfig) -> dict[str, Figure]:
    """One figure per hardware sweep that ran (``sweep_rate.png``, ``sweep_noise.png``,
    ``sweep_limits.png``): success rate (left) and rms_error median (solid) and 95th percentile
    (dashed) over the non-diverged samples (right) against the swept quantity, both controllers,
    with the continuous law on the same samples (the ``"baseline"`` cell, dash-dotted) for
    reference; log x axes (a noise level of 0 is drawn at the left edge, marked), log error
    axis."""
    from matplotlib.figure import Figure

    from .robustness_hardware import HW_SWEEPS, SWEEP_INFO, THRESHOLD_RATE

    out: dict[str, Figure] = {}
    for sweep in HW_SWEEPS:
        sel = sorted((c for c in cells if c.sweep == sweep), key=lambda c: c.level)
        if not sel:
            continue
        info = SWEEP_INFO[sweep]
        x = np.array([c.level for c in sel], dtype=np.float64)
        pos = x[x > 0]
        zero_at = float(pos.min()) / 3.0 if pos.size else 1.0
        xs = np.where(x > 0, x, zero_at)
        fig = Figure(figsize=(11, 4.2), layout="constrained")
        ax_s, ax_e = fig.subplots(1, 2)
        floored = False
        for k in CONTROLLERS:
            succ = [100 * success_rate(c.runs[k], cfg.success_tol) for c in sel]
            ax_s.plot(xs, succ, "o-", color=COLORS[k], label=LABELS[k], gid=f"success_{k}")
            med, p95 = [], []
            for c in sel:
                v = c.runs[k].metrics["rms_error"]
                v = v[~c.runs[k].diverged & np.isfinite(v)]
                floored = floored or reaches_floor(v)
                med.append(max(float(np.quantile(v, 0.5)), ERROR_FLOOR) if v.size else np.nan)
                p95.append(max(float(np.quantile(v, 0.95)), ERROR_FLOOR) if v.size else np.nan)
            ax_e.plot(xs, med, "o-", color=COLORS[k], label=f"{LABELS[k]} median", gid=f"p50_{k}")
            ax_e.plot(
                xs, p95, "s--", color=COLORS[k], alpha=0.7, label=f"{LABELS[k]} p95", gid=f"p95_{k}"
            )
        base = next((c for c in cells if c.sweep == "baseline"), None)
        for k in CONTROLLERS if base is not None else ():
            assert base is not None
            mc = base.runs[k]
            v = mc.metrics["rms_error"][~mc.diverged]
            ax_s.axhline(
                100 * success_rate(mc, cfg.success_tol),
                color=COLORS[k],
                lw=1.0,
                ls="-.",
                alpha=0.6,
                label=f"{LABELS[k]}, continuous law",
                gid=f"baseline_{k}",
            )
            if v.size:
                ax_e.axhline(
                    max(float(np.median(v)), ERROR_FLOOR),
                    color=COLORS[k],
                    lw=1.0,
                    ls="-.",
                    alpha=0.6,
                    label=f"{LABELS[k]} median, continuous law",
                    gid=f"baseline_{k}",
                )
        ax_s.axhline(100 * THRESHOLD_RATE, color="0.4", lw=0.8, ls=":")
        ax_s.set_ylim(-3, 103)
        ax_s.set_ylabel("success rate [%]")
        ax_e.set_ylabel(METRIC_LABELS["rms_error"])
        ax_e.set_yscale("log")
        if floored:
            mark_error_floor(ax_e)
        for ax in (ax_s, ax_e):
            ax.set_xscale("log")
            ax.set_xticks(xs)
            ax.set_xticklabels(["0" if v == 0 else f"{v:g}" for v in x])
            ax.minorticks_off()
            ax.set_xlabel(info["axis"])
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=8)
            if info["larger_is_easier"]:
                ax.invert_xaxis()  # easiest on the left, as for noise
        fig.suptitle(
            f"{info['title']}: success (final_error ≤ {cfg.success_tol:g}, not diverged; dotted: "
            f"{100 * THRESHOLD_RATE:g} %) and rms_error, n = {cfg.hw_n} per point"
        )
        out[info["figure"]] = fig
    return out


def write_hardware_figures(cells: list[HardwareCell], cfg: StudyConfig, outdir: Path) -> None:
    """Write the hardware sweeps' figures into ``outdir`` (PNG, 110 dpi)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for name, fig in hardware_figures(cells, cfg).items():
        FigureCanvasAgg(fig)
        fig.savefig(outdir / name, dpi=110)
