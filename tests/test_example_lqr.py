"""examples/lqr_pose.py: an LQR law designed with python-control on the linearisation from
interop.to_iosys, run as a PythonController on the Rust plant, regulates the robot at a pose."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import ppr_rs

pytest.importorskip("control")

PATH = Path(__file__).resolve().parent.parent / "examples" / "lqr_pose.py"


def _module():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("lqr_pose", PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["lqr_pose"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_lqr_law_regulates_at_the_pose_continuous_and_sampled() -> None:
    mod = _module()
    pose = (1.0, 1.0, math.pi / 4)
    ctrl = mod.lqr_controller(ppr_rs.RobotParams(), pose)
    x0 = (0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0)
    for kwargs in ({}, {"control_rate": 100.0, "actuator": ppr_rs.Actuator(limit=2.0)}):
        res = ppr_rs.simulate(ctrl, x0=x0, t_final=20.0, **kwargs)
        assert res.status == "ok"
        start = np.linalg.norm(res.flat_error[0])
        end = np.linalg.norm(res.flat_error[-1])
        assert start > 0.5 and end < 1e-3 * start
        np.testing.assert_allclose(res.q[-1, :3], pose, atol=1e-3)


def test_example_script_runs(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The arguments are the script's own, not the test runner's (whose "-q" once became a
    # figure "-q.png" in the working directory).
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["pytest", "-q"])
    assert _module().main([]) == 0
    out = capsys.readouterr().out
    assert out.count("status ok") == 2
    assert list(tmp_path.iterdir()) == []


def test_example_script_saves_its_figure_where_asked(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    target = tmp_path / "lqr.png"
    assert _module().main([str(target)]) == 0
    assert target.stat().st_size > 0
