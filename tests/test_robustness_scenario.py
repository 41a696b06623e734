"""``ppr-rs robustness SCENARIO``: the study on a user's own manoeuvre, and its command line."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import robustness as rb
from ppr_rs import robustness_cli, study
from ppr_rs.monte_carlo import relative_ranges
from ppr_rs.scenario import load_scenario

pytest.importorskip("matplotlib")

SCENARIO = """\
name = "short_hop"
description = "A short diagonal hop with a quarter turn of the arm."
t_final = 6.0
dt = 2e-3
x0 = "matched"

[params]
M = 4.0
K = 3.0

[plant]
M = 4.4

[plan]
kind = "rest_to_rest"
start = [0.2, 0.1, 0.0]
goal = [0.6, 0.4, 0.5]
t0 = 1.0
t1 = 4.0

[controllers.soft]
kind = "pbc"
lam = [2.0, 2.0, 1.5, 1.5]
kv = [8.0, 8.0, 3.0]

[controllers.flatness]
poles = [-3.0, -3.0, -3.0, -3.0]
"""


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scen") / "short_hop.toml"
    path.write_text(SCENARIO)
    return path


@pytest.fixture(scope="module")
def scenario_run(scenario_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("robust") / "out"
    argv = [
        str(scenario_file),
        "--out",
        str(out),
        "--samples",
        "5",
        "--levels",
        "0,20",
        "--disturbance-levels",
        "0.1",
        "--threads",
        "2",
        "--seed",
        "3",
    ]
    assert rb.main(argv) == 0
    return out


def test_report_states_the_scenario(scenario_run: Path, scenario_file: Path) -> None:
    scen = load_scenario(scenario_file)
    data = json.loads((scenario_run / "report.json").read_text())
    assert data["config"]["n"] == 5
    assert data["config"]["t_final"] == 6.0 and data["config"]["dt"] == 2e-3
    assert data["config"]["scenario"] == json.loads(json.dumps(scen.to_dict()))
    assert data["scenario"]["source"] == str(scenario_file)
    assert data["scenario"]["name"] == "short_hop" and not data["scenario"]["paper"]
    assert data["controller_labels"] == {"pbc": "soft", "flatness": "flatness"}
    assert data["controllers"]["pbc"]["kv"] == [8.0, 8.0, 3.0]
    assert data["nominal_params"]["M"] == 4.0 and data["plant_params"]["M"] == pytest.approx(4.4)
    # the unperturbed condition runs the scenario's plant, not the controllers' model
    assert data["conditions"][0]["plant_ranges"]["M"] == [4.4, 4.4]
    # the disturbance steps fall in the planned motion
    assert data["conditions"][2]["disturbance_ranges"]["step_time_F1"] == [1.0, 4.0]
    md = (scenario_run / "report.md").read_text()
    assert "`short_hop`" in md and str(scenario_file) in md
    assert "A short diagonal hop" in md
    assert "between t = 1 s and 4 s" in md
    assert "PBC: `soft` from the scenario" in md
    assert "the paper's Section 5" not in md


def test_scenario_numbers_are_computed(scenario_run: Path, scenario_file: Path) -> None:
    """The report's numbers are those of the scenario's controllers, plan, x0 and horizon."""
    scen = load_scenario(scenario_file)
    traj = scen.trajectory()
    x = scen.initial_state(traj)
    ctrls: list[ppr_rs.PassivityController | ppr_rs.FlatnessController] = [
        ppr_rs.PassivityController(scen.params, traj, lam=(2, 2, 1.5, 1.5), kv=(8, 8, 3)),
        ppr_rs.FlatnessController(scen.params, traj, poles=(-3, -3, -3, -3)),
    ]
    x0: dict[str, Any] = {
        "xB": (x[0] - 0.1, x[0] + 0.1),
        "yB": (x[1] - 0.1, x[1] + 0.1),
        "theta": (x[2] - 0.1, x[2] + 0.1),
        "theta2": (x[3] - 0.1, x[3] + 0.1),
    }
    plant = relative_ranges(scen.plant_params, 0.2)
    a, b = (
        ppr_rs.monte_carlo(c, n=5, seed=3, plant=plant, x0=x0, t_final=6.0, dt=2e-3, progress=False)
        for c in ctrls
    )
    data = json.loads((scenario_run / "report.json").read_text())
    row = data["conditions"][1]
    for name, mc in (("pbc", a), ("flatness", b)):
        got = row["controllers"][name]["metrics"]["rms_error"]["p50"]
        ok = ~mc.diverged
        assert got == pytest.approx(float(np.median(mc.metrics["rms_error"][ok])), rel=1e-12)
    assert data["x0_ranges"]["xB"] == pytest.approx([0.1, 0.3])  # around the plan's start
    assert data["x0_ranges"]["theta2"] == pytest.approx([-0.1, 0.1])


def test_scenario_without_one_kind_uses_default_gains(tmp_path: Path) -> None:
    path = tmp_path / "pbc_only.toml"
    text = SCENARIO.split("[controllers.flatness]")[0]
    path.write_text(text + "\n[disturbance]\nstep = 0.1\nstep_time = 2.0\n")
    cfg = rb.StudyConfig(scenario=load_scenario(path))
    ctrls, origin = rb.study_controllers(cfg.scenario)
    assert origin == {"pbc": "soft", "flatness": ""}
    flat = ctrls["flatness"]
    assert isinstance(flat, ppr_rs.FlatnessController)
    assert np.array_equal(
        flat.beta,
        ppr_rs.FlatnessController(cfg.scenario.params, cfg.scenario.trajectory()).beta,
    )
    out = tmp_path / "out"
    argv = [str(path), "--out", str(out), "--samples", "2", "--levels", "10"]
    assert rb.main([*argv, "--disturbance-levels", "", "--threads", "1"]) == 0
    data = json.loads((out / "report.json").read_text())
    assert any("no flatness controller" in n for n in data["notes"])
    assert any("[disturbance] is not used" in n for n in data["notes"])
    md = (out / "report.md").read_text()
    for note in data["notes"]:
        assert note in md


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        (SCENARIO.replace("t1 = 4.0", "t1 = 0.5"), "plan.t1"),
        (SCENARIO + "\nbogus = 1\n", "bogus"),
        ("not = [valid", "invalid TOML"),
        (None, "not found"),
    ],
)
def test_bad_scenario_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | None, expect: str
) -> None:
    path = tmp_path / "bad.toml"
    if content is not None:
        path.write_text(content)
    out = tmp_path / "out"
    assert rb.main([str(path), "--out", str(out), "--samples", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("ppr-rs robustness: error: ")
    assert str(path) in err and expect in err
    assert not out.exists()


def test_out_checked_before_the_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert rb.main([str(tmp_path / "missing.toml"), "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--out {f}" in err and "missing.toml" not in err
    assert f.read_text() == "x"


def test_samples_option_and_its_alias() -> None:
    parser = rb.build_parser()
    for opt in ("--samples", "--n"):
        cfg = rb.config_from_args(parser.parse_args(["--out", "x", opt, "7"]))
        assert cfg.n == 7
    assert rb.config_from_args(parser.parse_args(["--out", "x"])).n == rb.StudyConfig().n


def test_help_names_scenario_samples_and_dir(capsys: pytest.CaptureFixture[str]) -> None:
    assert rb.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "SCENARIO" in text and "--samples N" in text and "--out DIR" in text


def test_missing_matplotlib_is_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(study, "_have_matplotlib", lambda: False)
    out = tmp_path / "out"
    assert rb.main(["--out", str(out), "--quick"]) == 2
    err = capsys.readouterr().err
    assert "matplotlib" in err and "ppr_rs[plot]" in err and err.count("\n") == 1
    assert not out.exists()


def test_unwritable_output_is_one_line_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def full_disk(*args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device", "report.json")

    monkeypatch.setattr(robustness_cli, "write_report", full_disk)
    out = tmp_path / "out"
    argv = ["--out", str(out), "--quick", "--n", "2", "--levels", "10", "--disturbance-levels", ""]
    assert rb.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and "report.json" in err
    assert not out.exists()


def test_config_is_frozen_validated_and_replaceable() -> None:
    cfg = rb.StudyConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n = 3  # type: ignore[misc]
    new = cfg.replace(n=3, levels=(0.1,))
    assert new.n == 3 and new.levels == (0.1,) and cfg.n == 500
    assert new.t_final == 40.0 and new.dt == 1e-3  # the paper's scenario
    for bad, field in (
        ({"n": 0}, "n"),
        ({"n": 2.5}, "n"),
        ({"seed": -1}, "seed"),
        ({"threads": 0}, "threads"),
        ({"levels": (1.5,)}, "levels"),
        ({"levels": (float("nan"),)}, "levels[0]"),
        ({"disturbance_levels": (-1.0,)}, "disturbance_levels[0]"),
        ({"levels": (), "disturbance_levels": ()}, "levels"),
        ({"band_every": 0}, "band_every"),
        ({"x0_spread": (0.1,)}, "x0_spread"),
        ({"success_tol": 0.0}, "success_tol"),
        ({"scenario": "paper.toml"}, "scenario"),
    ):
        with pytest.raises((TypeError, ValueError), match=field.replace("[", r"\[")):
            cfg.replace(**bad)
