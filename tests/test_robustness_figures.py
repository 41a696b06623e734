"""The robustness figures read well: box counts, whisker convention, medians, round-off floor."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plotting, robustness_figures
from ppr_rs import robustness as rb
from ppr_rs.monte_carlo import MCResult

matplotlib = pytest.importorskip("matplotlib")
from matplotlib.colors import to_rgba  # noqa: E402

N = 10


def _fake(controller: str, diverged: list[int], seed: int) -> MCResult:
    rng = np.random.default_rng(seed)
    d = np.zeros(N, dtype=bool)
    d[diverged] = True
    metrics: dict[str, Any] = {}
    for name in ppr_rs.metrics.METRIC_NAMES[:6]:
        v = rng.uniform(0.01, 1.0, N)
        if name == "final_error":
            v[:3] = [1e-16, 3e-15, 2e-13]  # round-off for some samples
        v[d] = np.nan
        metrics[name] = v
    metrics["diverged"] = d
    metrics["t_diverged"] = np.where(d, 1.0, np.nan)
    return MCResult(
        metrics=metrics,
        plant=np.ones((N, 5)),
        x0=np.zeros((N, 8)),
        disturbance=None,
        seed=0,
        n=N,
        controller=controller,
        t_final=40.0,
        dt=1e-3,
        n_steps=40_000,
        state_bound=1e6,
    )


def _cell(sweep: str, level: float, div_pbc: list[int], div_flat: list[int]) -> rb.CellResult:
    cond = rb.Condition(sweep, level, f"{sweep} {level:g}", {}, None)
    t = np.linspace(0.0, 40.0, 81)
    band = np.vstack([np.exp(-t), 2 * np.exp(-t), np.full_like(t, 1e-3)])  # down to 1e-18
    band[2, 60:] = np.nan  # a divergence
    return rb.CellResult(
        condition=cond,
        runs={"pbc": _fake("pbc", div_pbc, 1), "flatness": _fake("flatness", div_flat, 2)},
        band_t=t,
        bands={"pbc": band, "flatness": band * 0.5},
        paired={},
    )


@pytest.fixture(scope="module")
def figs() -> dict[str, Any]:
    cells = [
        _cell("uncertainty", 0.1, [], []),
        _cell("uncertainty", 0.5, [0, 4, 5], [7]),
        _cell("disturbance", 0.2, [], []),
    ]
    return robustness_figures.figures(cells, rb.QUICK.replace(n=N))


def _texts(fig: Any) -> list[str]:
    return [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))]


def test_box_counts_under_boxes_with_divergences(figs: dict[str, Any]) -> None:
    fig = figs["uncertainty_distributions.png"]
    for ax in fig.axes:
        counts = sorted(t.get_text() for t in ax.texts if t.get_gid() == "box_count")
        # at ±50 %: PBC keeps 7 of 10, flatness 9; full boxes are not labelled
        assert counts == ["n=7", "n=9"], ax.get_ylabel()
    assert not [
        t
        for ax in figs["disturbance_distributions.png"].axes
        for t in ax.texts
        if t.get_gid() == "box_count"
    ]
    ratio = [t.get_text() for t in figs["paired_ratio.png"].axes[0].texts]
    assert ratio == ["n=6"]  # pairs where neither diverged


def test_whisker_convention_is_stated(figs: dict[str, Any]) -> None:
    for name in (
        "uncertainty_distributions.png",
        "disturbance_distributions.png",
        "paired_ratio.png",
    ):
        assert any("whiskers: 5–95 %" in t for t in _texts(figs[name])), name


def test_median_contrasts_with_the_box(figs: dict[str, Any]) -> None:
    from matplotlib.patches import PathPatch

    ax = figs["uncertainty_distributions.png"].axes[0]
    boxes = [p for p in ax.patches if isinstance(p, PathPatch)]
    faces = {to_rgba(p.get_facecolor())[:3] for p in boxes}
    medians = [ln for ln in ax.lines if ln.get_gid() == "median"]
    assert len(medians) == len(boxes) == 4
    for m in medians:
        assert to_rgba(m.get_color())[:3] not in faces
        assert m.get_zorder() >= boxes[0].get_zorder()


def test_error_panels_are_floored(figs: dict[str, Any]) -> None:
    for name in ("error_bands_uncertainty.png", "uncertainty_distributions.png"):
        fig = figs[name]
        axes = fig.axes if name.startswith("error") else [fig.axes[2]]  # final_error panel
        for ax in [a for a in axes if a.get_visible()]:
            floors = [ln for ln in ax.get_lines() if ln.get_gid() == "error_floor"]
            assert len(floors) == 1, name
            np.testing.assert_array_equal(floors[0].get_ydata(), [plotting.ERROR_FLOOR] * 2)
            for ln in ax.get_lines():
                y = np.asarray(ln.get_ydata(), dtype=float)
                y = y[np.isfinite(y)]
                assert np.all(y >= plotting.ERROR_FLOOR), (name, ln.get_label())
            for coll in ax.collections:  # the 10-90 % bands
                for path in coll.get_paths():
                    v = path.vertices[:, 1]
                    assert np.all(v[np.isfinite(v)] >= plotting.ERROR_FLOOR)
    # the effort panel is no error: no floor there
    ax = figs["uncertainty_distributions.png"].axes[3]
    assert not [ln for ln in ax.get_lines() if ln.get_gid() == "error_floor"]


def test_figures_render(figs: dict[str, Any], tmp_path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for name, fig in figs.items():
        FigureCanvasAgg(fig)
        fig.savefig(tmp_path / name, dpi=60)
        assert (tmp_path / name).stat().st_size > 5000
