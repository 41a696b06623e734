"""Smoke test of the side-by-side benchmark suite (``benches/suite.py --smoke``).

The suite runs once, in a subprocess, on 0.2 s horizons with one repetition and a 3-sample
batch; the tests then read its JSON results. They check that it starts and reports, and that
every peer agrees with ppr_rs on the final states (and, for batches, the metrics). Nothing here
looks at a timing.
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "benches" / "suite.py"
#: A same-RK4 peer's final state must match ppr_rs to this (absolute; states are O(1) here).
TOL = 1e-9


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Run the suite in smoke mode once; return its JSON results and its stdout."""
    out = tmp_path_factory.mktemp("bench_smoke") / "smoke.json"
    proc = subprocess.run(
        [sys.executable, str(SUITE), "--smoke", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, (
        f"suite --smoke exited {proc.returncode}\n"
        f"stdout:\n{proc.stdout[-6000:]}\nstderr:\n{proc.stderr[-6000:]}"
    )
    results = json.loads(out.read_text())
    return {"results": results, "stdout": proc.stdout}


def _checks(smoke: dict[str, Any], prefix: str) -> list[dict[str, Any]]:
    return [c for c in smoke["results"]["checks"] if c["peer"].startswith(prefix)]


def test_suite_starts_and_reports(smoke: dict[str, Any]) -> None:
    text = smoke["stdout"]
    for heading in (
        "# ppr_rs side-by-side benchmark suite",
        "## One trajectory",
        "## Batches",
        "## Targets (reported, not asserted)",
        "## Agreement",
    ):
        assert heading in text
    assert "suite.py --smoke" in text  # the exact command line is printed
    machine = smoke["results"]["data"]["machine"]
    assert machine["cpu"] and machine["numpy"]
    assert smoke["results"]["config"]["mode"] == "smoke"


def test_every_check_agrees(smoke: dict[str, Any]) -> None:
    checks = smoke["results"]["checks"]
    assert checks, "the suite ran no agreement check"
    bad = [c for c in checks if not c["ok"]]
    assert not bad, bad


def test_reference_agrees_with_ppr_rs(smoke: dict[str, Any]) -> None:
    checks = _checks(smoke, "ppr_rs.reference.simulate")
    assert {c["controller"] for c in checks} == {"pbc", "flatness"}
    assert all(c["diff"] <= TOL for c in checks), checks


def test_threads_do_not_change_ppr_rs_batches(smoke: dict[str, Any]) -> None:
    checks = [c for c in smoke["results"]["checks"] if c["what"] == "metrics vs 1 thread"]
    assert len(checks) == 2
    assert all(c["diff"] == 0.0 for c in checks), checks


def test_numba_agrees_with_ppr_rs(smoke: dict[str, Any]) -> None:
    pytest.importorskip("numba")
    single = [c for c in _checks(smoke, "numba @njit RK4") if c["what"] == "final state"]
    batch = _checks(smoke, "numba, loop over samples")
    assert {c["controller"] for c in single} == {"pbc", "flatness"}
    assert {c["what"] for c in batch} >= {"metrics", "final states of 3 samples"}
    assert all(c["diff"] <= TOL for c in single + batch), single + batch


def test_scipy_agrees_with_ppr_rs_to_its_tolerance(smoke: dict[str, Any]) -> None:
    pytest.importorskip("scipy")
    checks = _checks(smoke, "scipy solve_ivp")
    assert {c["controller"] for c in checks} == {"pbc", "flatness"}
    assert all(c["diff"] <= 1e-6 for c in checks), checks


@pytest.mark.skipif(importlib.util.find_spec("jax") is None, reason="jax is not installed")
def test_jax_agrees_with_ppr_rs(smoke: dict[str, Any]) -> None:
    checks = _checks(smoke, "JAX")
    assert {c["controller"] for c in checks} == {"pbc", "flatness"}
    assert all(c["diff"] <= TOL for c in checks), checks


def test_sampled_batch_bench_runs_every_mode() -> None:
    """``benches/bench_sampled_batch.py`` reports a finite time for each mode of each law."""
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benches" / "bench_sampled_batch.py"),
            "--n",
            "3",
            "--t-final",
            "0.05",
            "--reps",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    rows = [r for r in proc.stdout.splitlines() if r.startswith("| pbc") or r.startswith("| flat")]
    assert len(rows) == 2 * 9, proc.stdout
    for r in rows:
        ns = float(r.split("|")[3])
        assert ns > 0.0 and ns < 1e9, r


def test_ab_builds_compares_a_build_with_itself() -> None:
    """``benches/ab_builds.py`` loads two copies of the installed package side by side, runs
    both, finds their results bitwise the same and reports a ratio (a ``PythonController`` too);
    one build's two loops with ``--modes``; a directory without a package is refused by name."""
    import ppr_rs

    build = str(Path(ppr_rs.__file__).resolve().parents[1])

    def ab_builds(*argv: str) -> subprocess.CompletedProcess[str]:
        script = str(ROOT / "benches" / "ab_builds.py")
        cmd = [sys.executable, script, *argv]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)

    short = ["--law", "flatness", "--rounds", "2", "--t-final", "0.2"]
    for extra in ([], ["--rate", "100", "--unrecorded"], ["--batch", "3", "--rate", "100"]):
        proc = ab_builds(build, build, *short, *extra)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "bitwise the same: True" in proc.stdout
        assert "A/B per round: median" in proc.stdout
    py = ["--law", "python", "--rounds", "2", "--t-final", "0.2", "--rate", "100"]
    proc = ab_builds(build, build, *py)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("python, 100 Hz hw") and "bitwise the same: True" in proc.stdout
    proc = ab_builds(build, "--modes", "--rate", "100", *short)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "A continuous, B 100 Hz hw" in proc.stdout
    proc = ab_builds(build, "--modes", "--rate", "100", "--no-noise", *short)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "A continuous, B 100 Hz hw without noise" in proc.stdout
    proc = ab_builds(str(ROOT / "docs"), build)
    assert proc.returncode == 2
    assert "holds no ppr_rs package" in proc.stderr


@pytest.mark.parametrize("law", ["pbc", "flatness"])
def test_mc_per_core_reports_its_runs(law: str) -> None:
    """``benches/mc_per_core.py`` times ``monte_carlo`` and prints each run and the median."""
    script = str(ROOT / "benches" / "mc_per_core.py")
    cmd = [sys.executable, script, law, "--n", "2", "--runs", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    head, median = proc.stdout.strip().split(", median ")
    runs = head.removeprefix(f"{law}: ").removesuffix(" ns per trajectory-step").split()
    assert len(runs) == 2 and all(float(x) > 0.0 for x in runs), proc.stdout
    assert float(median) == pytest.approx(statistics.median(map(float, runs)), abs=0.051)
    bad = subprocess.run([*cmd[:3], "--n", "0"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "--n and --runs must be >= 1" in bad.stderr


def test_gains_lanes_bench_reports_every_case() -> None:
    """``benches/bench_gains_lanes.py`` times its four calls and checks the per-sample path."""
    script = str(ROOT / "benches" / "bench_gains_lanes.py")
    cmd = [sys.executable, script, "pbc", "--n", "9", "--reps", "1", "--t-final", "0.2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == "pbc, n = 9, 0.2 s, medians of 1:", proc.stdout
    ratios = [float(line.rsplit(", ", 1)[1].split("x")[0]) for line in lines[1:5]]
    assert ratios[0] == 1.0 and all(r > 0.0 for r in ratios), proc.stdout
    assert lines[5].endswith("bitwise one gain set's metrics: True"), proc.stdout
    bad = subprocess.run([*cmd[:3], "--n", "0"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "--n and --reps must be >= 1" in bad.stderr
