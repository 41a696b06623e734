"""Figures of the fair comparison (matplotlib, Agg canvas, no pyplot state).

One figure per objective pair, three panels sharing the performance axis: the nominal plant
(left) and the 95th percentile under parametric uncertainty (middle), each with the Pareto
fronts of both controllers, performance on the x axis and effort on the y axis, drawn as the
step functions the report reads them as (the least effort reaching a performance), the points
marked, the default gains (the scenario's gains, trial 0) as a star (hollow when they break
the constraint; the legend says when their value is not finite); and (right) the ratio
flatness / PBC of those least efforts at matched performance, nominal solid and under
uncertainty dashed, with the band of the paper's claim ("almost twice") shaded.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .claims import DEFAULT_THRESHOLDS
from .compare_fronts import ratio_curve
from .compare_report import UNITS
from .study import COLORS, CONTROLLERS, LABELS, METRIC_LABELS

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .compare import CompareResult, FrontResult

__all__ = ["AXIS_LABELS", "figures", "write_figures"]

#: Axis labels with units.
AXIS_LABELS: dict[str, str] = METRIC_LABELS


def _label(metric: str) -> str:
    return AXIS_LABELS.get(metric, f"{metric} [{UNITS.get(metric, '-')}]")


def _use_log(values: list[float]) -> bool:
    v = [x for x in values if math.isfinite(x) and x > 0]
    return (
        bool(v)
        and len(v) == len([x for x in values if math.isfinite(x)])
        and (max(v) / min(v) > 5.0)
    )


def _draw(ax: Axes, front: FrontResult, x_right: float) -> None:
    kind = front.kind
    color = COLORS[kind]
    if front.points:
        p, e = front.perf, front.effort
        xs = np.append(p, max(x_right, float(p[-1])))
        ys = np.append(e, e[-1])
        ax.step(xs, ys, where="post", color=color, lw=1.4, gid=f"front_{kind}")
        ax.plot(
            p,
            e,
            "o",
            ms=4,
            color=color,
            label=f"{LABELS[kind]} ({len(p)} points)",
            gid=f"points_{kind}",
        )
    else:
        ax.plot([], [], "o", color=color, label=f"{LABELS[kind]}: no front ({front.status})")
    d = front.default
    if d is not None and math.isfinite(d["effort"]) and math.isfinite(d["perf"]):
        ax.plot(
            [d["perf"]],
            [d["effort"]],
            "*",
            ms=14,
            mec="k",
            mfc=color if d["feasible"] else "none",
            label=f"{LABELS[kind]} default gains" + ("" if d["feasible"] else " (diverged)"),
            gid=f"default_{kind}",
            zorder=5,
        )
    elif d is not None:
        ax.plot(
            [],
            [],
            "*",
            ms=10,
            mec="k",
            mfc="none",
            label=f"{LABELS[kind]} default gains: not finite (off the axes)",
        )


def _ratio_panel(
    ax: Axes, fronts: dict[tuple[str, str], FrontResult], pair: tuple[str, str], x_right: float
) -> None:
    from .compare import CONDITIONS

    lo, hi = DEFAULT_THRESHOLDS.effort_ratio_band
    ax.axhspan(lo, hi, color="0.85", alpha=0.6, label=f"paper's claim: ratio in [{lo:g}, {hi:g}]")
    ax.axhline(1.0, color="0.4", lw=0.8, ls=":")
    drawn = False
    for cond, ls in zip(CONDITIONS, ("-", "--"), strict=True):
        f, p = fronts[("flatness", cond)], fronts[("pbc", cond)]
        x, r = ratio_curve((f.effort, f.perf), (p.effort, p.perf))
        ok = np.isfinite(r)
        if not np.any(ok):
            continue
        drawn = True
        xs = np.append(x[ok], max(x_right, float(x[ok][-1])))
        ys = np.append(r[ok], r[ok][-1])
        what = "nominal" if cond == "nominal" else "p95 under uncertainty"
        ax.step(xs, ys, where="post", color="k", ls=ls, lw=1.4, label=what, gid=f"ratio_{cond}")
    if not drawn:
        ax.text(0.5, 0.5, "no common range: a front is empty", transform=ax.transAxes, ha="center")
    ax.set_title("effort ratio flatness / PBC at matched performance")
    ax.set_xlabel(_label(pair[1]) + " reached")
    ax.set_ylabel(f"least {pair[0]} of flatness / least {pair[0]} of PBC [–]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def figures(result: CompareResult) -> dict[str, Figure]:
    """The comparison's figures by file name (``front_<performance>.png``)."""
    from matplotlib.figure import Figure

    from .compare import CONDITIONS, figure_name

    cfg = result.cfg
    out: dict[str, Any] = {}
    for pair in cfg.pairs:
        fronts = {(k, c): result.fronts[(k, pair, c)] for k in CONTROLLERS for c in CONDITIONS}
        perfs: list[float] = []
        efforts: list[float] = []
        for f in fronts.values():
            perfs += list(f.perf)
            efforts += list(f.effort)
            if f.default is not None:
                perfs.append(f.default["perf"])
                efforts.append(f.default["effort"])
        fin = [v for v in perfs if math.isfinite(v)]
        x_right = max(fin) * 1.1 if fin else 1.0
        fig = Figure(figsize=(17.0, 5.5), layout="constrained")
        axes = fig.subplots(1, 3, sharex=True)
        axes[1].sharey(axes[0])
        for ax, cond in zip(axes[:2], CONDITIONS, strict=True):
            for k in CONTROLLERS:
                _draw(ax, fronts[(k, cond)], x_right)
            obj = fronts[(CONTROLLERS[0], cond)].objectives
            title = (
                "nominal plant"
                if cond == "nominal"
                else f"±{100 * cfg.uncertainty:g} % parametric uncertainty: p95 over {cfg.n} "
                "samples"
            )
            ax.set_title(title)
            ax.set_xlabel(("" if cond == "nominal" else "p95 of ") + _label(obj[1].split(":")[-1]))
            ax.set_ylabel(("" if cond == "nominal" else "p95 of ") + _label(pair[0]))
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        _ratio_panel(axes[2], fronts, pair, x_right)
        if _use_log(perfs):
            axes[0].set_xscale("log")
        if _use_log(efforts):
            axes[0].set_yscale("log")
        fig.suptitle(
            f"Pareto fronts of {pair[0]} against {pair[1]} (lower left is better), each as the "
            "least effort reaching a performance; stars: the default gains"
            + (" — interrupted" if result.interrupted else "")
        )
        out[figure_name(pair)] = fig
    return out


def write_figures(result: CompareResult, outdir: Path) -> None:
    """Write the figures into ``outdir`` (PNG, 110 dpi)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for name, fig in figures(result).items():
        FigureCanvasAgg(fig)
        fig.savefig(outdir / name, dpi=110)
