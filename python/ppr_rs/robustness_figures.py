"""Figures of the robustness study (matplotlib, Agg canvas, no pyplot state)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .monte_carlo import VALUE_METRICS
from .study import COLORS, CONTROLLERS, LABELS, METRIC_LABELS, success_rate

if TYPE_CHECKING:
    from .robustness import CellResult, StudyConfig

__all__ = ["DIST_XLABEL", "write_figures"]

FloatArray = npt.NDArray[np.float64]

DIST_XLABEL = "disturbance amplitude A [N; torque A/2 N·m]"


def write_figures(cells: list[CellResult], cfg: StudyConfig, outdir: Path) -> None:
    """Write the study's figures (matplotlib, Agg canvas, no pyplot state) into ``outdir``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    traj = cfg.scenario.trajectory()
    motion = (traj.t0, traj.t1)

    def save(fig: Figure, name: str) -> None:
        FigureCanvasAgg(fig)
        fig.savefig(outdir / name, dpi=110)

    for sweep, xlabel, fname in (
        ("uncertainty", "parametric uncertainty ±L [%]", "uncertainty_distributions.png"),
        ("disturbance", DIST_XLABEL, "disturbance_distributions.png"),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        fig = Figure(figsize=(13, 7.5), layout="constrained")
        axes = fig.subplots(2, 3).ravel()
        for ax, metric in zip(axes, VALUE_METRICS, strict=True):
            for j, k in enumerate(CONTROLLERS):
                data = []
                for c in sel:
                    v = c.runs[k].metrics[metric]
                    v = v[~c.runs[k].diverged & np.isfinite(v) & (v > 0)]
                    data.append(v if v.size else np.array([np.nan]))
                pos = np.arange(len(sel)) + (j - 0.5) * 0.36
                if sel:
                    bp = ax.boxplot(
                        data,
                        positions=pos,
                        widths=0.32,
                        whis=(5, 95),
                        showfliers=False,
                        patch_artist=True,
                    )
                    for patch in bp["boxes"]:
                        patch.set_facecolor(COLORS[k])
                        patch.set_alpha(0.6)
                ax.plot([], [], color=COLORS[k], lw=6, alpha=0.6, label=LABELS[k])
            ax.set_xticks(np.arange(len(sel)))
            scale = 100.0 if sweep == "uncertainty" else 1.0
            ax.set_xticklabels([f"{scale * c.condition.level:g}" for c in sel])
            ax.set_yscale("log")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(METRIC_LABELS[metric])
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best")
        fig.suptitle(f"Metric distributions by {sweep} level (non-diverged samples, n = {cfg.n})")
        save(fig, fname)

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
    fig.suptitle(f"Success (final_error ≤ {cfg.success_tol:g}, not diverged) and divergence")
    save(fig, "success_rate.png")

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
            for k in CONTROLLERS:
                e = c.bands[k]
                with np.errstate(all="ignore"):
                    med = _nanq(e, 0.5)
                    lo, hi = _nanq(e, 0.1), _nanq(e, 0.9)
                ax.fill_between(c.band_t, lo, hi, color=COLORS[k], alpha=0.25, lw=0)
                ax.plot(c.band_t, med, color=COLORS[k], label=f"{LABELS[k]} median")
            ax.set_yscale("log")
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
        save(fig, fname)

    fig = Figure(figsize=(9, 4.2), layout="constrained")
    ax = fig.subplots()
    data = []
    names = []
    for c in cells:
        a, b = c.runs["pbc"], c.runs["flatness"]
        ok = ~a.diverged & ~b.diverged
        r = b.metrics["rms_error"][ok] / a.metrics["rms_error"][ok]
        r = r[np.isfinite(r) & (r > 0)]
        data.append(r if r.size else np.array([np.nan]))
        tag = "unc." if c.condition.sweep == "uncertainty" else "dist."
        names.append(f"{tag} {c.condition.label}")
    if data:
        ax.boxplot(data, whis=(5, 95), showfliers=False)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(1, len(names) + 1))
    ax.set_xticklabels(names, rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("rms_error ratio flatness / PBC [–]")
    ax.set_title("Paired per-sample ratio (below 1: flatness tracks better)")
    ax.grid(True, alpha=0.3)
    save(fig, "paired_ratio.png")


def _nanq(e: FloatArray, q: float) -> FloatArray:
    out = np.full(e.shape[1], np.nan)
    cols = np.any(np.isfinite(e), axis=0)
    if np.any(cols):
        out[cols] = np.nanquantile(e[:, cols], q, axis=0)
    return out
