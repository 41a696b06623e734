"""Tests of the robustness study (``ppr_rs.robustness.main``, ``ppr-rs robustness``)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import robustness as rb
from ppr_rs import robustness_cli
from ppr_rs.monte_carlo import SUMMARY_METRICS, MCResult

pytest.importorskip("matplotlib")
pytest.importorskip("scipy")


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("study") / "out" / "nested"
    assert rb.main(["--out", str(out), "--quick", "--threads", "2"]) == 0
    return out


def test_quick_writes_all_files(quick: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in rb.OUTPUT_FILES:
        assert (quick / name).is_file(), name
        assert (quick / name).stat().st_size > 0
    for name in rb.OUTPUT_FILES:
        if name.endswith(".png"):
            assert (quick / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(quick.parent.glob(".robustness-*"))  # temp dir moved, not left behind
    umask = os.umask(0)
    os.umask(umask)
    assert quick.stat().st_mode & 0o777 == 0o777 & ~umask  # not mkdtemp's private mode


def test_report_json_content(quick: Path) -> None:
    data = json.loads((quick / "report.json").read_text())
    cfg = rb.QUICK
    assert data["config"]["n"] == cfg.n and data["config"]["threads"] == 2
    conds = data["conditions"]
    assert [c["sweep"] for c in conds] == ["uncertainty"] * len(cfg.levels) + ["disturbance"] * len(
        cfg.disturbance_levels
    )
    for c in conds:
        for k in ("pbc", "flatness"):
            s = c["controllers"][k]
            assert 0.0 <= s["divergence_rate"] <= 1.0
            assert 0.0 <= s["success_rate"] <= 1.0 - s["divergence_rate"] + 1e-12
            assert set(s["metrics"]) == set(SUMMARY_METRICS)
        for m, p in c["paired_flatness_vs_pbc"].items():
            assert p["n_pairs"] <= cfg.n, m
            if p["n_pairs"]:
                total = p["frac_b_better"] + p["frac_a_better"] + p["frac_tie"]
                assert total == pytest.approx(1.0)
    aspects = {(f["sweep"], f["aspect"]) for f in data["findings"]}
    assert ("uncertainty", "divergence") in aspects and ("disturbance", "rms_error") in aspects
    md = (quick / "report.md").read_text()
    assert "# Robustness" in md and "median ratio flatness/PBC" in md
    for f in data["findings"]:
        assert f["text"] in md


def test_report_numbers_are_computed(quick: Path) -> None:
    """The paired statistics in the report equal those recomputed from fresh runs."""
    data = json.loads((quick / "report.json").read_text())
    cfg = rb.QUICK
    traj = ppr_rs.plan.rest_to_rest()
    nominal = ppr_rs.RobotParams()
    cond = rb.conditions(cfg, nominal)[1]
    runs = [
        ppr_rs.monte_carlo(
            c,
            n=cfg.n,
            seed=cfg.seed,
            plant=cond.plant,
            x0=rb.x0_spec(cfg),
            disturbance=cond.disturbance,
            progress=False,
        )
        for c in (
            ppr_rs.PassivityController(nominal, traj),
            ppr_rs.FlatnessController(nominal, traj),
        )
    ]
    a, b = runs
    ok = ~a.diverged & ~b.diverged
    ratio = b.metrics["rms_error"][ok] / a.metrics["rms_error"][ok]
    row = data["conditions"][1]
    p = row["paired_flatness_vs_pbc"]["rms_error"]
    assert p["median_ratio"] == pytest.approx(float(np.exp(np.median(np.log(ratio)))), rel=1e-12)
    assert p["frac_b_better"] == pytest.approx(float(np.mean(ratio < 1)))
    assert row["controllers"]["flatness"]["divergence_rate"] == pytest.approx(b.divergence_rate)
    assert row["divergence_pairs"]["only_flatness"] == int(np.sum(b.diverged & ~a.diverged))


def _fake(values: list[float], diverged: list[bool]) -> MCResult:
    n = len(values)
    v = np.array(values, dtype=float)
    d = np.array(diverged)
    v[d] = np.nan
    metrics: dict[str, Any] = {name: v.copy() for name in ppr_rs.metrics.METRIC_NAMES[:6]}
    metrics["diverged"] = d
    metrics["t_diverged"] = np.where(d, 1.0, np.nan)
    return MCResult(
        metrics=metrics,
        plant=np.ones((n, 5)),
        x0=np.zeros((n, 8)),
        disturbance=None,
        seed=0,
        n=n,
        controller="pbc",
        t_final=1.0,
        dt=0.1,
        n_steps=10,
        state_bound=1e6,
    )


def test_paired_stats() -> None:
    a = _fake([1.0, 2.0, 4.0, 1.0, 3.0, 5.0], [False, False, False, False, True, False])
    b = _fake([0.5, 4.0, 2.0, 1.0, 1.0, 5.0], [False, False, False, False, False, True])
    s = rb.paired_stats(a, b, "rms_error", np.random.default_rng(0), n_boot=200)
    assert s["n_pairs"] == 4  # samples 4 and 5 have a divergence
    # ratios 0.5, 2, 0.5, 1: the median of the log ratios is halfway between log 0.5 and log 1
    assert s["median_ratio"] == pytest.approx(math.sqrt(0.5))
    assert s["frac_b_better"] == pytest.approx(0.5)
    assert s["frac_a_better"] == pytest.approx(0.25)
    assert s["frac_tie"] == pytest.approx(0.25)
    # over all samples, a divergence counts as worse
    assert s["frac_b_better_all"] == pytest.approx(3 / 6)
    assert s["frac_a_better_all"] == pytest.approx(2 / 6)
    lo, hi = s["ratio_ci"]
    assert lo <= s["median_ratio"] <= hi
    none = rb.paired_stats(a, _fake([1.0] * 6, [True] * 6), "rms_error", np.random.default_rng(0))
    assert none["n_pairs"] == 0 and math.isnan(none["median_ratio"])


def test_sign_test_matches_scipy() -> None:
    st = pytest.importorskip("scipy.stats")
    for w, l_ in ((0, 0), (3, 1), (10, 10), (2, 30), (400, 350)):
        got = rb._sign_test(w, l_)
        if w + l_ == 0:
            assert math.isnan(got)
        else:
            assert got == pytest.approx(st.binomtest(w, w + l_).pvalue, rel=1e-9)


def test_existing_directory_keeps_other_files(tmp_path: Path) -> None:
    out = tmp_path / "existing"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    argv = ["--out", str(out), "--quick", "--n", "4", "--levels", "20", "--disturbance-levels", ""]
    assert rb.main(argv) == 0
    assert (out / "notes.txt").read_text() == "keep me"
    assert (out / "report.md").is_file()
    data = json.loads((out / "report.json").read_text())
    assert [c["label"] for c in data["conditions"]] == ["±20 %"]
    assert not list(tmp_path.glob(".robustness-*"))


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["--quick"],
        ["--out", "X", "--n", "0"],
        ["--out", "X", "--n", "ten"],
        ["--out", "X", "--seed", "-1"],
        ["--out", "X", "--threads", "0"],
        ["--out", "X", "--levels", "abc"],
        ["--out", "X", "--levels", "150"],
        ["--out", "X", "--levels", "-5"],
        ["--out", "X", "--levels", "nan"],
        ["--out", "X", "--disturbance-levels", "-1"],
        ["--out", "X", "--bogus"],
    ],
)
def test_bad_arguments(
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    assert rb.main(argv) == 2
    assert "error" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_out_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert rb.main(["--out", str(f), "--quick"]) == 2
    assert f.read_text() == "x"


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert rb.main(["--help"]) == 0
    assert "--out" in capsys.readouterr().out


@pytest.mark.parametrize(("exc", "code"), [(RuntimeError("boom"), 1), (KeyboardInterrupt(), 130)])
def test_failure_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exc: BaseException, code: int
) -> None:
    def fail(*args: Any, **kwargs: Any) -> None:
        raise exc

    monkeypatch.setattr(robustness_cli, "write_figures", fail)
    out = tmp_path / "out"
    argv = ["--out", str(out), "--quick", "--n", "2", "--levels", "10", "--disturbance-levels", ""]
    assert rb.main(argv) == code
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
