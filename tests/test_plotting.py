"""Figures: returned as Figure objects, labelled with units, drawing the result's data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ppr_rs
from ppr_rs.result import SimResult

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.image import imread  # noqa: E402

from ppr_rs import plotting  # noqa: E402


@pytest.fixture(scope="module")
def runs() -> dict[str, SimResult]:
    p, traj = ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest(t0=1.0, t1=3.0)
    x0 = (0.45, 0.45, 0.7, 0.7, 0, 0, 0, 0)
    return {
        "pbc": ppr_rs.simulate(ppr_rs.PassivityController(p, traj), x0=x0, t_final=4.0),
        "flatness": ppr_rs.simulate(ppr_rs.FlatnessController(p, traj), x0=x0, t_final=4.0),
    }


def _lines(ax: object, label: str) -> list[object]:
    return [ln for ln in ax.get_lines() if ln.get_label() == label]  # type: ignore[attr-defined]


def test_plot_states_draws_actual_and_desired(runs: dict[str, SimResult]) -> None:
    res = runs["pbc"]
    fig = plotting.plot_states(res, label="PBC", title="t", motion=(1.0, 3.0))
    assert isinstance(fig, Figure)
    axes = fig.axes
    assert len(axes) == 4
    units = ["[m]", "[m]", "[rad]", "[rad]"]
    for j, ax in enumerate(axes):
        assert units[j] in ax.get_ylabel()
        (actual,) = _lines(ax, "PBC")
        (desired,) = _lines(ax, "desired")
        np.testing.assert_array_equal(actual.get_ydata(), res.q[:, j])  # type: ignore[attr-defined]
        np.testing.assert_array_equal(desired.get_ydata(), res.q_ref[:, j])  # type: ignore[attr-defined]
    assert axes[-1].get_xlabel() == "time $t$ [s]"
    assert axes[0].get_legend() is not None


def test_plot_inputs_with_feedforward(runs: dict[str, SimResult]) -> None:
    res = runs["flatness"]
    ff = ppr_rs.plan.rest_to_rest(t0=1.0, t1=3.0).feedforward(ppr_rs.RobotParams(), res.t)
    fig = plotting.plot_inputs(res, feedforward=ff)
    assert len(fig.axes) == 3
    for j, (ax, unit) in enumerate(zip(fig.axes, ["[N]", "[N]", "[N$\\cdot$m]"], strict=True)):
        assert unit in ax.get_ylabel()
        (line,) = _lines(ax, "flatness")  # no label given: the kind simulate recorded in meta
        np.testing.assert_array_equal(line.get_ydata(), res.u[:, j])  # type: ignore[attr-defined]
        assert _lines(ax, "feedforward (plan, model)")


def test_plot_result_and_comparison(runs: dict[str, SimResult]) -> None:
    fig = plotting.plot_result(runs["flatness"], label="flat")
    assert len(fig.axes) == 8
    (phi,) = _lines(fig.axes[7], "flat")
    np.testing.assert_array_equal(phi.get_ydata(), runs["flatness"].phi)  # type: ignore[attr-defined]
    cmp = plotting.plot_comparison(runs)
    assert len(cmp.axes) == 6
    for ax in cmp.axes:
        assert _lines(ax, "pbc") and _lines(ax, "flatness")
    labels = [t.get_text() for t in cmp.axes[0].get_legend().get_texts()]
    assert "pbc" in labels and "flatness" in labels
    assert cmp.axes[2].get_yscale() == "log"


def test_plot_path(runs: dict[str, SimResult]) -> None:
    fig = plotting.plot_path(runs, traj=ppr_rs.plan.rest_to_rest(t0=1.0, t1=3.0))
    (ax,) = fig.axes
    (line,) = _lines(ax, "pbc")
    np.testing.assert_array_equal(line.get_xdata(), runs["pbc"].q[:, 0])  # type: ignore[attr-defined]
    assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()


def test_long_runs_are_thinned_for_drawing() -> None:
    ctl = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
    res = ppr_rs.simulate(ctl)
    fig = plotting.plot_states(res)
    (line,) = _lines(fig.axes[0], "pbc")
    x = np.asarray(line.get_xdata())  # type: ignore[attr-defined]
    assert x.size <= plotting.MAX_POINTS + 1
    assert x[0] == res.t[0] and x[-1] == res.t[-1]


def test_empty_input_is_rejected() -> None:
    with pytest.raises(ValueError):
        plotting.plot_comparison({})
    with pytest.raises(ValueError):
        plotting.plot_path({})


def test_savefig_writes_a_real_png(tmp_path: Path, runs: dict[str, SimResult]) -> None:
    path = plotting.savefig(plotting.plot_comparison(runs), tmp_path / "c.png")
    assert path.stat().st_size > 10_000
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300
    assert float(np.std(img)) > 0.01
