"""The ``ppr-rs`` command line, end to end in temporary folders."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import cli, metrics
from ppr_rs._format import fmt
from ppr_rs._io import MANIFEST
from ppr_rs.cli import main
from ppr_rs.result import SimResult
from ppr_rs.scenario import load_scenario

matplotlib = pytest.importorskip("matplotlib")
from matplotlib.image import imread  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
API_METRICS = (
    "rms_error",
    "max_error",
    "final_error",
    "effort_l2",
    "effort_peak",
    "max_deflection",
)
PAPER_FIGURES = (
    "fig2_pbc_states.png",
    "fig3_pbc_inputs.png",
    "fig4_flatness.png",
    "comparison.png",
)


def _run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ppr_rs.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _in_process(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return rc, out.getvalue(), err.getvalue()


def _api_paper_metrics() -> dict[str, dict[str, Any]]:
    """The paper study computed directly with the public API and its defaults."""
    p, traj = ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest()
    runs = {
        "pbc": ppr_rs.simulate(ppr_rs.PassivityController(p, traj), x0=ppr_rs.PAPER_X0),
        "flatness": ppr_rs.simulate(ppr_rs.FlatnessController(p, traj), x0=ppr_rs.PAPER_X0),
    }
    return {k: dict(metrics.compute(v)) for k, v in runs.items()}


def _check_png(path: Path) -> None:
    assert path.stat().st_size > 10_000, path
    img = imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) > 300
    assert float(np.std(img[..., :3])) > 0.01, f"{path} looks blank"


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("paper") / "result"
    rc, stdout, stderr = _in_process("paper", "--out", str(out))
    assert rc == 0, stderr
    return out, stdout


def test_paper_writes_every_file(paper_out: tuple[Path, str]) -> None:
    out, stdout = paper_out
    for name in (*PAPER_FIGURES, "report.json", "report.md"):
        assert (out / name).is_file(), name
        assert name in stdout
    for name in PAPER_FIGURES:
        _check_png(out / name)
    assert str(out) in stdout


def test_paper_report_equals_the_api(paper_out: tuple[Path, str]) -> None:
    out, _ = paper_out
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    api = _api_paper_metrics()
    for label in ("pbc", "flatness"):
        for key in API_METRICS:
            assert report[label][key] == api[label][key], (label, key)
    ratio = api["flatness"]["effort_l2"] / api["pbc"]["effort_l2"]
    assert report["comparison"]["effort_ratio_flatness_pbc"] == ratio
    verdicts = {c["id"]: c["verdict"] for c in report["claims"]}
    lo, hi = report["thresholds"]["effort_ratio_band"]
    assert verdicts["flatness_effort_twice"] == ("holds" if lo <= ratio <= hi else "does not hold")
    tol = report["thresholds"]["track_tol"]
    assert verdicts["pbc_tracking"] == (
        "holds" if api["pbc"]["final_error"] <= tol else "does not hold"
    )
    assert set(report["figures"]) == set(PAPER_FIGURES)
    assert report["scenario"]["name"] == "paper"


def test_paper_markdown(paper_out: tuple[Path, str]) -> None:
    out, _ = paper_out
    md = (out / "report.md").read_text(encoding="utf-8")
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert "gives no numerical parameters" in md
    for c in report["claims"]:
        assert c["verdict"].upper() in md
        assert c["evidence"] in md
    for name in PAPER_FIGURES:
        assert f"]({name})" in md
    ratio = report["comparison"]["effort_ratio_flatness_pbc"]
    assert f"effort_l2 {fmt(ratio)}" in md


def test_simulate_without_file_prints_the_metrics_table(tmp_path: Path) -> None:
    proc = _run_cli("simulate", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    api = _api_paper_metrics()
    lines = proc.stdout.splitlines()
    for key in API_METRICS:
        (row,) = [ln for ln in lines if ln.split()[:1] == [key] and "ratio" not in ln]
        assert row.split()[-2:] == [fmt(api["pbc"][key]), fmt(api["flatness"][key])], row
    assert "feedforward peaks" in proc.stdout
    assert not list(tmp_path.iterdir())  # without --out nothing is written


def test_feedforward_peaks_are_printed_before_simulating(tmp_path: Path) -> None:
    path = ROOT / "examples" / "turning_arm.toml"
    rc, stdout, _ = _in_process("simulate", str(path))
    assert rc == 0
    s = load_scenario(path)
    peaks = s.trajectory().feedforward(s.params, s.time_grid()).peaks()
    line = next(ln for ln in stdout.splitlines() if ln.startswith("feedforward peaks"))
    for key, unit in (("F1", "N"), ("F2", "N"), ("T", "N·m"), ("phi", "rad")):
        assert f"|{key}| = {fmt(peaks[key])} {unit}" in line
    assert stdout.index("feedforward peaks") < stdout.index("simulated")


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_runs(tmp_path: Path, path: Path) -> None:
    out = tmp_path / "out"
    rc, stdout, stderr = _in_process("simulate", str(path), "--out", str(out))
    assert rc == 0, stderr
    assert f"to {out}" in stdout
    scenario = load_scenario(path)
    labels = scenario.labels
    expected = ["report.json", "report.md", "path.png"]
    for lab in labels:
        expected += [f"{lab}_states.png", f"{lab}_inputs.png"]
    if len(labels) >= 2:
        expected.append("comparison.png")
    assert sorted(p.name for p in out.iterdir() if p.name != MANIFEST) == sorted(expected)
    _check_png(out / f"{labels[0]}_states.png")
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    runs = scenario.run()
    for lab in labels:
        ref = metrics.compute(runs[lab])
        for key in API_METRICS:
            assert report[lab][key] == ref[key], (path.stem, lab, key)


def test_save_results_and_controller_filter(tmp_path: Path) -> None:
    path = ROOT / "examples" / "turning_arm.toml"
    out = tmp_path / "o"
    rc, _, err = _in_process(
        "simulate", str(path), "--out", str(out), "--controller", "pbc", "--save-results"
    )
    assert rc == 0, err
    assert (out / "pbc.npz").is_file() and not (out / "flatness.npz").exists()
    assert not (out / "flatness_states.png").exists()
    assert SimResult.load(out / "pbc.npz") == load_scenario(path).run(["pbc"])["pbc"]
    rc, _, err = _in_process("simulate", str(path), "--controller", "lqr")
    assert rc == 2 and "lqr" in err


BAD_FILES = {
    "missing_key": ('[controllers.pbc]\n[plan]\nkind = "rest_to_rest"\n', "plan.start"),
    "wrong_type": ('dt = "small"\n[controllers.pbc]\n', "dt"),
    "unknown_key": ("horizon = 40\n[controllers.pbc]\n", "horizon"),
    "non_finite": ("t_final = nan\n[controllers.pbc]\n", "t_final"),
    "negative_mass": ("[params]\nm = -0.5\n[controllers.pbc]\n", "params.m"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_subprocess(tmp_path: Path, case: str) -> None:
    text, key = BAD_FILES[case]
    (tmp_path / "bad.toml").write_text(text, encoding="utf-8")
    proc = _run_cli("simulate", "bad.toml", "--out", "o", cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("ppr-rs: error: bad.toml: ")
    assert f" {key}: " in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_in_process(tmp_path: Path, case: str, capsys: pytest.CaptureFixture[str]) -> None:
    text, key = BAD_FILES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{key}: " in err[0]
    # The process stays usable.
    assert main(["simulate", str(ROOT / "examples" / "paper.toml")]) == 0


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert "not found" in err and len(err.strip().splitlines()) == 1


def test_robustness_is_dispatched(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[list[str]] = []
    fake = types.ModuleType("ppr_rs.robustness")

    def fake_main(argv: list[str]) -> int:
        seen.append(list(argv))
        return 7

    fake.main = fake_main  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "ppr_rs.robustness", fake)
    assert main(["robustness", "--n", "5", "extra"]) == 7
    assert seen == [["--n", "5", "extra"]]


def test_robustness_unavailable(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ppr_rs.robustness", None)
    assert main(["robustness"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ppr-rs: error:")


def test_version_and_usage(tmp_path: Path) -> None:
    proc = _run_cli("--version", cwd=tmp_path)
    assert proc.returncode == 0 and ppr_rs.__version__ in proc.stdout
    proc = _run_cli("frobnicate", cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr


def test_paper_without_matplotlib_fails_cleanly(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(cli, "_have_matplotlib", lambda: False)
    assert cli.main(["paper", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "matplotlib" in err[0] and "ppr_rs[plot]" in err[0]
    assert not (tmp_path / "out").exists()
