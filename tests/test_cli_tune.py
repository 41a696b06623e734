"""``ppr-rs tune``: the printed TOML snippet is the best controller; errors exit 2 in one line."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomllib

pytest.importorskip("optuna")

import ppr_rs
from ppr_rs import metrics
from ppr_rs.cli import main
from ppr_rs.scenario import Scenario

SCENARIO = """
name = "short"
t_final = 14.0
dt = 2e-3

[plan]
kind = "rest_to_rest"
start = [0.5, 0.5, 0.7853981633974483]
goal = [1.5, 1.5, 0.7853981633974483]
t0 = 10.0
t1 = 30.0

[controllers.soft]
kind = "pbc"
lam = [1.0, 1.0, 1.0, 1.0]
kv = [10.0, 10.0, 2.0]

[controllers.flatness]
poles = [-2.0, -2.0, -2.0, -2.0]
"""


@pytest.fixture()
def scenario_file(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text(SCENARIO)
    return p


def _snippet(out: str) -> tuple[dict[str, Any], float]:
    lines = out.splitlines()
    best = next(line for line in lines if line.startswith("# best"))
    table = tomllib.loads("\n".join(line for line in lines if not line.startswith("# ")))
    return table, float(best.rsplit(" ", 1)[1])


@pytest.mark.parametrize("label", ["soft", "flatness"])
def test_snippet_is_the_best_controller(
    label: str, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["tune", str(scenario_file), "--controller", label, "--trials", "12"]) == 0
    out = capsys.readouterr().out
    table, best = _snippet(out)
    assert list(table["controllers"]) == [label]
    doc = tomllib.loads(SCENARIO)
    doc["controllers"] = table["controllers"]
    scen = Scenario.from_dict(doc)
    ctrl = scen.build_controllers()[label]
    r = ppr_rs.simulate(ctrl, x0=scen.initial_state(), t_final=14.0, dt=2e-3)
    rms = metrics.compute(r)["rms_error"]
    assert rms == pytest.approx(best, rel=1e-3)  # the printed value has 4 significant digits
    base = ppr_rs.simulate(
        Scenario.from_dict(tomllib.loads(SCENARIO)).build_controllers()[label],
        t_final=14.0,
        dt=2e-3,
    )
    assert rms <= metrics.compute(base)["rms_error"]


def test_kind_selects_the_first_controller_of_that_kind(
    scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["tune", str(scenario_file), "--controller", "pbc", "--trials", "2"]) == 0
    out = capsys.readouterr().out
    assert "[controllers.soft]" in out and 'kind = "pbc"' in out


def test_pareto_with_samples_and_constraint(
    scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["tune", str(scenario_file), "--controller", "flatness", "--trials", "8"]
    args += ["--samples", "2", "--objective", "p95:effort_l2", "--objective", "p95:rms_error"]
    args += ["--constraint", "max:diverged=0", "--space", "p=0.5,4"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "2 plants within ±20 %" in out and "Pareto points" in out
    table, _ = _snippet(out)
    poles = np.array(table["controllers"]["flatness"]["poles"], dtype=float)
    assert poles.shape in ((4,), (3, 4)) and np.all((poles <= -0.5) & (poles >= -4.0))


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--controller", "stiff"], "no controller 'stiff'"),
        (["--controller", "soft", "--space", "kv=1"], "NAME=LOW,HIGH"),
        (["--controller", "soft", "--space", "kv=3,1"], "empty or inverted"),
        (["--controller", "soft", "--constraint", "effort_l2"], "NAME=VALUE"),
        (["--controller", "soft", "--constraint", "effort_l2=x"], "must be a number"),
        (["--controller", "soft", "--objective", "p99:rms_error"], "unknown statistic"),
        (["--controller", "soft", "--trials", "0"], "--trials"),
        (["--controller", "soft", "--storage", "nosuch://x"], "storage"),
        (["--controller", "soft", "--samples", "2", "--uncertainty", "120"], "--uncertainty"),
    ],
)
def test_errors_exit_2_with_one_error_line(
    extra: list[str], match: str, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["tune", str(scenario_file), *extra]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    lines = err.strip().splitlines()
    # One error line (argparse prints its usage above a bad option's error).
    assert lines[-1].startswith("ppr-rs tune: error:") and len(lines) == 1 + (
        "usage" in lines[0]
    ) * (len(lines) - 1)


def test_missing_file_and_missing_optuna(
    tmp_path: Path,
    scenario_file: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    assert main(["tune", str(tmp_path / "nope.toml"), "--controller", "pbc"]) == 2
    assert "not found" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "optuna", None)
    assert main(["tune", str(scenario_file), "--controller", "soft", "--trials", "2"]) == 2
    assert "ppr_rs[tune]" in capsys.readouterr().err
