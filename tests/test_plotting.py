"""Figures: returned as Figure objects, labelled with units, drawing the result's data."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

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


# ----------------------------------------------------------------------------- readability


def _line(ax: object, label: str) -> Any:
    (line,) = _lines(ax, label)
    return line


def _assert_on_top(desired: Any, actual: Any) -> None:
    from matplotlib.colors import to_rgba

    assert desired.get_zorder() > actual.get_zorder()
    assert desired.get_linestyle() == "--" and actual.get_linestyle() == "-"
    assert to_rgba(desired.get_color()) != to_rgba(actual.get_color())


def test_desired_is_drawn_on_top_dashed(runs: dict[str, SimResult]) -> None:
    res = runs["flatness"]
    ff = ppr_rs.plan.rest_to_rest(t0=1.0, t1=3.0).feedforward(ppr_rs.RobotParams(), res.t)
    for ax in plotting.plot_states(res, label="F").axes:
        _assert_on_top(_line(ax, "desired"), _line(ax, "F"))
    for ax in plotting.plot_inputs(res, feedforward=ff, label="F").axes:
        _assert_on_top(_line(ax, "feedforward (plan, model)"), _line(ax, "F"))
    fig = plotting.plot_result(res, feedforward=ff, label="F")
    for ax in fig.axes[:4]:
        _assert_on_top(_line(ax, "desired"), _line(ax, "F"))
    _assert_on_top(_line(fig.axes[7], "feedforward"), _line(fig.axes[7], "F"))
    cmp = plotting.plot_comparison(runs)
    for name in runs:
        _assert_on_top(_line(cmp.axes[0], r"desired $\theta_2^*$"), _line(cmp.axes[0], name))
    (ax,) = plotting.plot_path(runs).axes
    for name in runs:
        _assert_on_top(_line(ax, "desired"), _line(ax, name))


def test_error_panel_has_a_round_off_floor() -> None:
    p, traj = ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest(t0=1.0, t1=3.0)
    x0 = ppr_rs.flatness.matched_state(traj, p, 0.0)
    ctl = ppr_rs.FlatnessController(p, traj)
    exact = ppr_rs.simulate(ctl, x0=x0, t_final=4.0)  # tracks to round-off from the start
    err = np.linalg.norm(exact.flat_error, axis=1)
    assert np.min(err) < plotting.ERROR_FLOOR  # the staircase the floor replaces
    ax = plotting.plot_comparison({"exact": exact}).axes[2]
    (floor,) = [ln for ln in ax.get_lines() if ln.get_gid() == "error_floor"]
    np.testing.assert_array_equal(floor.get_ydata(), [plotting.ERROR_FLOOR] * 2)
    assert "round-off" in str(floor.get_label())
    texts = [t.get_text() for t in ax.texts if t.get_gid() == "error_floor"]
    assert texts and "round-off level" in texts[0]
    y = np.asarray(_line(ax, "exact").get_ydata())
    assert np.all(y >= plotting.ERROR_FLOOR) and np.any(y == plotting.ERROR_FLOOR)
    np.testing.assert_array_equal(y, np.maximum(err, plotting.ERROR_FLOOR))
    assert ax.get_ylim()[0] < plotting.ERROR_FLOOR


def test_error_far_from_the_floor_is_not_floored(runs: dict[str, SimResult]) -> None:
    ax = plotting.plot_comparison({"pbc": runs["pbc"]}).axes[2]
    assert not [ln for ln in ax.get_lines() if ln.get_gid() == "error_floor"]


def _marks(fig: Figure) -> list[Any]:
    return list(fig.findobj(lambda a: a.get_gid() == "disturbance"))


@pytest.fixture(scope="module")
def disturbed() -> SimResult:
    from ppr_rs.scenario import Scenario

    scen = Scenario.from_dict(
        {
            "t_final": 4.0,
            "plan": {
                "kind": "rest_to_rest",
                "start": [0.5, 0.5, 0.7],
                "goal": [0.7, 0.6, 0.7],
                "t0": 1.0,
                "t1": 3.0,
            },
            "controllers": {"pbc": {}},
            "disturbance": {
                "step": [0.05, 0.05, 0.0],
                "step_time": 2.0,
                "sin_amp": [0, 0, 0.02],
                "sin_freq": 2.0,
            },
        }
    )
    return scen.run()["pbc"]


def test_disturbance_is_marked_and_u_is_labelled(disturbed: SimResult) -> None:
    dist = ppr_rs.Disturbance(
        step=(0.05, 0.05, 0.0), step_time=2.0, sin_amp=(0, 0, 0.02), sin_freq=2.0
    )
    figs = [
        plotting.plot_states(disturbed),
        plotting.plot_inputs(disturbed),
        plotting.plot_result(disturbed),
        plotting.plot_comparison({"pbc": disturbed}),
    ]
    for fig in figs:
        marks = _marks(fig)
        steps = [
            m
            for m in marks
            if hasattr(m, "get_xdata") and m.get_label() != "u + d (input at the plant)"
        ]
        assert steps and all(np.all(np.asarray(m.get_xdata()) == 2.0) for m in steps)
        (caption,) = [m for m in marks if hasattr(m, "get_text")]
        text = caption.get_text()
        assert "F1, F2: step +0.05 N at t = 2 s" in text
        assert "T: sine 0.02 N·m at 2 rad/s" in text
        assert ("disturbance not included" in text) == (fig is not figs[0])  # figs[0]: no u
    inputs = figs[1]
    for j, ax in enumerate(inputs.axes):
        u = _line(ax, "pbc: u (controller, disturbance not included)")
        np.testing.assert_array_equal(u.get_ydata(), disturbed.u[:, j])
        plant = _line(ax, "u + d (input at the plant)")
        d = np.array([dist(t)[j] for t in disturbed.t])
        np.testing.assert_allclose(plant.get_ydata(), disturbed.u[:, j] + d, rtol=0, atol=1e-15)


def test_disturbance_given_explicitly() -> None:
    p, traj = ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest(t0=1.0, t1=3.0)
    dist = ppr_rs.Disturbance(constant=(0.0, 0.0, 0.01))
    res = ppr_rs.simulate(ppr_rs.PassivityController(p, traj), t_final=4.0, disturbance=dist)
    assert res.meta["disturbance"] == dist  # simulate records it, so the figure marks it
    assert _marks(plotting.plot_inputs(res))
    res = dataclasses.replace(res, meta={})
    assert not _marks(plotting.plot_inputs(res))  # nothing recorded in meta: nothing claimed
    fig = plotting.plot_inputs(res, disturbance=dist)
    (caption,) = [m for m in _marks(fig) if hasattr(m, "get_text")]
    assert "T: constant +0.01 N·m" in caption.get_text()
    assert len([m for m in _marks(fig) if hasattr(m, "get_xdata")]) == 1  # u + d on T only
    assert "not disturbed" in fig.axes[0].get_title()
    with pytest.raises(TypeError, match="disturbance"):
        plotting.plot_inputs(res, disturbance="step")  # type: ignore[arg-type]


def test_undisturbed_run_has_no_disturbance_marks(runs: dict[str, SimResult]) -> None:
    res = runs["pbc"]
    for fig in (
        plotting.plot_states(res),
        plotting.plot_inputs(res),
        plotting.plot_result(res),
        plotting.plot_comparison(runs),
        plotting.plot_inputs(res, disturbance=ppr_rs.Disturbance()),  # all zero: inactive
    ):
        assert not _marks(fig)
        assert all("disturbance" not in str(ln.get_label()) for ax in fig.axes for ln in ax.lines)
