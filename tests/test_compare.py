"""The fair comparison: ``ppr_rs.compare`` and ``ppr-rs compare`` on small trial counts."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("optuna")

from ppr_rs import FlatnessController, PassivityController, tune
from ppr_rs.claims import VERDICTS
from ppr_rs.compare import (
    CompareConfig,
    CompareResult,
    FrontResult,
    figure_name,
    main,
    objectives_for,
    run_compare,
    study_name,
)
from ppr_rs.compare_fronts import non_dominated
from ppr_rs.compare_gains import at_bounds, controller_toml
from ppr_rs.compare_report import markdown, report_data
from ppr_rs.monte_carlo import monte_carlo
from ppr_rs.scenario import Scenario, load_scenario, paper_scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SHORT = """\
name = "short"
t_final = 3.0
dt = 2e-3

[plan]
kind = "rest_to_rest"
start = [0.5, 0.5, 0.7853981633974483]
goal = [0.8, 0.7, 0.7853981633974483]
t0 = 0.5
t1 = 2.0

[controllers.mine]
kind = "pbc"
lam = [1.5, 1.0, 1.0, 2.0]
kv = [8.0, 10.0, 2.0]

[controllers.flatness]
poles = [-1.5, -1.5, -1.5, -1.5]
"""
RMS = (("effort_l2", "rms_error"),)


@pytest.fixture(scope="module")
def short_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("compare") / "short.toml"
    path.write_text(SHORT, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def small(short_file: Path) -> CompareResult:
    cfg = CompareConfig(
        trials=12,
        trials_uncertain=8,
        n=2,
        population=4,
        pairs=RMS,
        scenario=load_scenario(short_file),
    )
    return run_compare(cfg, log=lambda s: None)


# ----------------------------------------------------------------------------- configuration


def test_config_refuses_bad_fields_by_name() -> None:
    cfg = CompareConfig(pairs=RMS)
    with pytest.raises(ValueError, match="trials"):
        cfg.replace(trials=0)
    with pytest.raises(TypeError, match="trials_uncertain"):
        cfg.replace(trials_uncertain=2.5)
    with pytest.raises(ValueError, match="uncertainty"):
        cfg.replace(uncertainty=1.0)
    with pytest.raises(ValueError, match=r"pairs\[0\]: unknown metric 'rms'"):
        cfg.replace(pairs=(("effort_l2", "rms"),))
    with pytest.raises(ValueError, match="differ"):
        cfg.replace(pairs=(("effort_l2", "effort_l2"),))
    with pytest.raises(TypeError, match="storage"):
        cfg.replace(storage=3)
    assert cfg.replace(trials=5).trials == 5 and cfg.trials == 600


def test_objectives_and_study_names() -> None:
    pair = ("effort_l2", "rms_error")
    assert objectives_for(pair, "nominal") == pair
    assert objectives_for(pair, "uncertain") == ("p95:effort_l2", "p95:rms_error")
    cfg = CompareConfig(pairs=RMS)
    names = {study_name(cfg, k, pair, c) for k in ("pbc", "flatness") for c in ("nominal", "x")}
    assert len(names) == 4
    # More trials continue the same study; other samples start another under uncertainty only.
    assert study_name(cfg.replace(trials=7), "pbc", pair, "nominal") == study_name(
        cfg, "pbc", pair, "nominal"
    )
    more = cfg.replace(n=5)
    assert study_name(more, "pbc", pair, "nominal") == study_name(cfg, "pbc", pair, "nominal")
    assert study_name(more, "pbc", pair, "uncertain") != study_name(cfg, "pbc", pair, "uncertain")
    assert study_name(cfg.replace(seed=1), "pbc", pair, "nominal") != study_name(
        cfg, "pbc", pair, "nominal"
    )


def test_controller_toml_builds_the_same_controller() -> None:
    scen = paper_scenario()
    traj = scen.trajectory()
    ctrls = [
        PassivityController(scen.params, traj, lam=(0.3, 1.7, 2.0, 9.5), kv=(1.25, 150.0, 0.5)),
        FlatnessController(
            scen.params,
            traj,
            [[-1.5] * 4, [-0.7] * 4, [-3.25] * 4],
            extension0=(0.1, 0.0, -0.2, 0.0),
        ),
        FlatnessController(scen.params, traj, [-1 + 0.5j, -1 - 0.5j, -2 + 1j, -2 - 1j]),
        FlatnessController(scen.params, traj, beta=[1.0, 4.0, 6.0, 4.0]),
    ]
    for i, c in enumerate(ctrls):
        line = controller_toml(c, f"tuned{i}")
        doc = tomllib.loads(f"[controllers]\n{line}\n")
        data = {**scen.to_dict(), "controllers": doc["controllers"]}
        built = Scenario.from_dict(data).build_controllers()[f"tuned{i}"]
        assert built.kind == c.kind
        np.testing.assert_array_equal(built.gains(), c.gains())
        if isinstance(c, FlatnessController):
            assert isinstance(built, FlatnessController)
            np.testing.assert_array_equal(built.extension0, c.extension0)


def test_points_at_a_bound_of_the_search_space() -> None:
    scen = paper_scenario()
    traj = scen.trajectory()
    space = {"lam0": [0.05, 20.0], "kv0": [0.1, 200.0], "kv1": [0.1, 200.0], "p_xB": [0.1, 20.0]}
    pbc = PassivityController(scen.params, traj, lam=(0.05, 1, 1, 1), kv=(200.0, 10.0, 2.0))
    assert at_bounds(pbc, space) == ["lam0 = 0.05000 (lower bound)", "kv0 = 200.0 (upper bound)"]
    flat = FlatnessController(scen.params, traj, [[-20.0] * 4, [-2.0] * 4, [-2.0] * 4])
    assert at_bounds(flat, space) == ["p_xB = 20.00 (upper bound)"]
    pair = FlatnessController(scen.params, traj, [-20 + 1j, -20 - 1j, -2.0, -2.0])
    assert at_bounds(pair, space) == []  # not of the real-pole form: no parameter to check


# ----------------------------------------------------------------------------- a small run


def test_every_reported_point_is_non_dominated(small: CompareResult) -> None:
    assert len(small.fronts) == 4
    for f in small.fronts.values():
        assert f.status == "done" and f.n_trials == small.cfg.trials_for(f.condition)
        assert f.points, f.study_name
        assert non_dominated(f.effort, f.perf).all()
        assert np.all(np.diff(f.perf) >= 0)


def test_points_are_the_values_of_their_gains(small: CompareResult) -> None:
    scen = small.cfg.scenario
    for kind in ("pbc", "flatness"):
        f = small.fronts[(kind, RMS[0], "nominal")]
        for p in (f.points[0], f.points[-1]):
            mc = monte_carlo(
                p["controller"],
                n=1,
                x0=scen.initial_state(),
                t_final=scen.t_final,
                dt=scen.dt,
                progress=False,
            )
            assert mc.metrics["effort_l2"][0] == pytest.approx(p["effort"], rel=1e-12)
            assert mc.metrics["rms_error"][0] == pytest.approx(p["perf"], rel=1e-12)


def test_default_gains_are_the_scenarios_and_marked(small: CompareResult) -> None:
    scen = small.cfg.scenario
    own = scen.build_controllers()
    assert small.origin == {"pbc": "mine", "flatness": "flatness"}
    for kind, label in small.origin.items():
        np.testing.assert_array_equal(small.controllers[kind].gains(), own[label].gains())
        f = small.fronts[(kind, RMS[0], "uncertain")]
        assert f.default is not None and f.default["trial"] == 0
        np.testing.assert_array_equal(f.default["controller"].gains(), own[label].gains())
        # The default's p95 values are those of a fresh monte_carlo on the same samples.
        mc = monte_carlo(
            own[label],
            n=small.cfg.n,
            seed=small.cfg.seed,
            plant={k: v for k, v in _ranges(small).items()},
            x0=scen.initial_state(),
            t_final=scen.t_final,
            dt=scen.dt,
            progress=False,
        )
        assert f.default["effort"] == pytest.approx(
            float(np.percentile(mc.metrics["effort_l2"], 95)), rel=1e-12
        )
    from ppr_rs.compare_figures import figures

    figs = figures(small)
    assert list(figs) == [figure_name(RMS[0])]
    ax_nom, ax_unc, ax_ratio = figs[figure_name(RMS[0])].axes
    for ax in (ax_nom, ax_unc):
        gids = {line.get_gid() for line in ax.get_lines()}
        assert {"default_pbc", "default_flatness", "front_pbc", "front_flatness"} <= gids
        assert "m, rad" in ax.get_xlabel() and "N·s^0.5" in ax.get_ylabel()
    assert {line.get_gid() for line in ax_ratio.get_lines()} >= {"ratio_nominal"}


def _ranges(small: CompareResult) -> dict[str, tuple[float, float]]:
    from ppr_rs.monte_carlo import relative_ranges

    return relative_ranges(small.cfg.scenario.plant_params, small.cfg.uncertainty)


def test_report_fields(small: CompareResult) -> None:
    data = json.loads(json.dumps(report_data(small, "test")))
    for key in (
        "settings",
        "default_gains",
        "fronts",
        "comparisons",
        "effort_claim",
        "uncertainty_changes",
        "findings",
        "wall_time_s",
        "ppr_rs_version",
        "optuna_version",
        "interrupted",
    ):
        assert key in data, key
    s = data["settings"]
    assert (s["trials"], s["trials_uncertain"], s["samples"], s["seed"]) == (12, 8, 2, 0)
    assert s["storage"] is None and s["scenario_source"].endswith("short.toml")
    assert data["interrupted"] is False
    assert set(s["search_space"]) == {"pbc", "flatness"}
    assert s["search_space"]["flatness"]["p_xB"] == [0.1, 20.0]
    assert all(isinstance(p["at_bounds"], list) for f in data["fronts"] for p in f["points"])
    assert data["default_gains"]["pbc"]["toml"].startswith('mine = { kind = "pbc"')
    assert len(data["fronts"]) == 4
    for f in data["fronts"]:
        assert f["points"] and all(p["toml"] and p["gains"] for p in f["points"])
        e = [p["effort"] for p in f["points"]]
        q = [p["perf"] for p in f["points"]]
        assert non_dominated(e, q).all()
    for c in data["comparisons"]:
        m = c["matched"]["best_pbc"]
        assert m["target"] == min(
            p["perf"]
            for f in data["fronts"]
            if f["kind"] == "pbc" and f["condition"] == c["condition"]
            for p in f["points"]
        )
        if m["ratio"] is not None:
            assert m["ratio"] == pytest.approx(m["flatness"]["effort"] / m["pbc"]["effort"])
        else:
            assert m["reason"]
        assert c["answer"] in ("pbc", "flatness", "mixed", "tie", "inconclusive")
    for cond in ("nominal", "uncertain"):
        assert data["effort_claim"][cond]["verdict"] in VERDICTS
    assert data["effort_claim"]["scenario"] == "a different scenario"
    assert data["uncertainty_changes"][0]["changes"] in (True, False)
    md = markdown(data)
    assert "matched performance" in md and "[controllers]" in md and "Interrupted" not in md
    assert "continuous-time control; no input disturbance" in md


def test_an_empty_front_gives_inconclusive_verdicts(small: CompareResult) -> None:
    fronts = dict(small.fronts)
    key = ("flatness", RMS[0], "uncertain")
    old = fronts[key]
    fronts[key] = FrontResult(
        old.kind,
        old.pair,
        old.condition,
        old.objectives,
        old.study_name,
        [],
        None,
        8,
        False,
        "infeasible",
        "constraints: no trial met the constraints",
        0.0,
    )
    res = CompareResult(
        small.cfg, fronts, small.controllers, small.origin, False, 1.0, small.threads
    )
    data = report_data(res, "test")
    assert data["effort_claim"]["uncertain"]["verdict"] == "inconclusive"
    unc = next(c for c in data["comparisons"] if c["condition"] == "uncertain")
    assert unc["answer"] == "inconclusive"
    assert data["uncertainty_changes"][0]["changes"] is None
    assert "infeasible" in markdown(data)


def test_interrupted_study_keeps_its_trials_and_stops_the_rest(
    short_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = tune.tune
    calls = {"n": 0}

    def fake(*args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 2:
            res = real(*args, **{**kwargs, "n_trials": 3})
            return dataclasses.replace(res, interrupted=True)
        return real(*args, **kwargs)

    monkeypatch.setattr(tune, "tune", fake)
    cfg = CompareConfig(
        trials=6, trials_uncertain=4, n=2, pairs=RMS, scenario=load_scenario(short_file)
    )
    res = run_compare(cfg, log=lambda s: None)
    assert calls["n"] == 2 and res.interrupted
    statuses = [f.status for f in res.fronts.values()]
    assert statuses == ["done", "interrupted", "not run", "not run"]
    assert res.fronts[("flatness", RMS[0], "nominal")].n_trials == 3
    data = report_data(res, "test")
    md = markdown(data)
    assert data["interrupted"] is True and "Interrupted" in md and "with `--storage`" in md


# ----------------------------------------------------------------------------- CLI


def _cli(*args: str | Path) -> int:
    return main([str(a) for a in args])


@pytest.mark.parametrize("bad", ["0", "-3", "many"])
def test_cli_bad_trials(tmp_path: Path, bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert _cli("--out", out, "--trials", bad) == 2
    assert not out.exists()
    assert "--trials" in capsys.readouterr().err


def test_cli_bad_performance_and_storage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert _cli("--out", out, "--performance", "rms") == 2
    assert "--performance" in capsys.readouterr().err
    assert _cli("--out", out, "--storage", "nosuchdb://x", "--trials", "2") == 2
    assert "--storage" in capsys.readouterr().err
    assert not out.exists()


def test_cli_unwritable_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _cli("--out", blocker / "sub", "--trials", "2") == 2
    assert "--out" in capsys.readouterr().err
    assert blocker.read_text() == "x" and list(tmp_path.iterdir()) == [blocker]


def test_cli_tiny_run_writes_the_outputs(
    tmp_path: Path, short_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    db = tmp_path / "tune.db"
    args = [short_file, "--out", out, "--samples", "2", "--performance", "rms_error"]
    assert _cli(*args, "--trials", "5", "--storage", f"sqlite:///{db}") == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "front_rms_error.png",
        "report.json",
        "report.md",
    ]
    data = json.loads((out / "report.json").read_text())
    assert all(f["n_trials"] == 5 for f in data["fronts"])
    names = [f["study_name"] for f in data["fronts"]]
    # A second run with more trials continues every stored study.
    assert _cli(*args, "--trials", "9", "--storage", f"sqlite:///{db}") == 0
    again = json.loads((out / "report.json").read_text())
    assert [f["study_name"] for f in again["fronts"]] == names
    assert all(f["n_trials"] == 9 for f in again["fronts"])
    assert again["settings"]["storage"] == f"sqlite:///{db}"
    cap = capsys.readouterr()
    assert "1/4 PBC" in cap.err and "Effort claim" in cap.out


def test_cli_interrupt_writes_partial_outputs(
    tmp_path: Path, short_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = tune.tune
    calls = {"n": 0}

    def fake(*args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tune, "tune", fake)
    out = tmp_path / "out"
    args = [short_file, "--out", out, "--samples", "2", "--performance", "rms_error"]
    assert _cli(*args, "--trials", "4") == 130
    data = json.loads((out / "report.json").read_text())
    assert data["interrupted"] is True
    assert [f["status"] for f in data["fronts"]] == ["done", "done", "interrupted", "not run"]
    assert (out / "front_rms_error.png").exists()


def test_cli_default_pairs(tmp_path: Path, short_file: Path) -> None:
    out = tmp_path / "out"
    assert _cli(short_file, "--out", out, "--samples", "2", "--trials", "6") == 0
    assert (out / "front_t_settle_theta2.png").exists() and (out / "front_rms_error.png").exists()
    data = json.loads((out / "report.json").read_text())
    assert len(data["fronts"]) == 8
    assert {tuple(c["pair"]) for c in data["comparisons"]} == {
        ("effort_l2", "rms_error"),
        ("effort_l2", "t_settle_theta2"),
    }


def test_cli_refuses_a_stored_study_it_cannot_continue(
    tmp_path: Path, short_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import optuna

    db = f"sqlite:///{tmp_path / 'tune.db'}"
    cfg = CompareConfig(n=2, pairs=RMS, scenario=load_scenario(short_file))
    foreign = optuna.create_study(
        storage=db,
        study_name=study_name(cfg, "pbc", RMS[0], "nominal"),
        directions=["minimize", "minimize"],
    )
    foreign.optimize(lambda t: (t.suggest_float("x", 0.0, 1.0), 1.0), n_trials=1)
    out = tmp_path / "out"
    args = [short_file, "--out", out, "--samples", "2", "--performance", "rms_error"]
    assert _cli(*args, "--trials", "3", "--storage", db) == 2
    assert "storage" in capsys.readouterr().err
    assert not out.exists()


def test_cli_without_optuna_exits_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna raises ImportError
    out = tmp_path / "out"
    assert _cli("--out", out, "--trials", "2") == 2
    assert "pip install 'ppr_rs[tune]'" in capsys.readouterr().err
    assert not out.exists()


def test_ppr_rs_compare_subcommand(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ppr_rs.cli import main as ppr_rs_main

    out = tmp_path / "out"
    assert ppr_rs_main(["compare", "--out", str(out), "--trials", "0"]) == 2
    assert "ppr-rs compare: error" in capsys.readouterr().err
    assert ppr_rs_main(["compare", "--help"]) == 0
    assert "--performance" in capsys.readouterr().out
    assert not out.exists()


def test_same_seed_same_fronts(short_file: Path) -> None:
    cfg = CompareConfig(
        trials=8, trials_uncertain=4, n=2, pairs=RMS, scenario=load_scenario(short_file)
    )
    a = run_compare(cfg, log=lambda s: None)
    b = run_compare(cfg.replace(threads=1), log=lambda s: None)
    c = run_compare(cfg.replace(seed=3), log=lambda s: None)
    for key, fa in a.fronts.items():
        pa = [(p["trial"], p["effort"], p["perf"]) for p in fa.points]
        assert pa == [(p["trial"], p["effort"], p["perf"]) for p in b.fronts[key].points]
    assert any(
        [p["perf"] for p in fa.points] != [p["perf"] for p in c.fronts[key].points]
        for key, fa in a.fronts.items()
    )
