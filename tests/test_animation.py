"""``plotting.animate``: the robot drawn frame by frame into a GIF, and ``ppr-rs animate``."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan

pytest.importorskip("matplotlib")
Image = pytest.importorskip("PIL.Image")

from ppr_rs import animation, cli, cli_run, plotting  # noqa: E402

P = ppr_rs.RobotParams()
X0 = (0.3, 0.2, 0.5, 0.9, 0.0, 0.0, 0.0, 0.0)
TRAJ = plan.rest_to_rest((0.0, 0.0, 0.0), (0.6, 0.3, 1.0), 0.2, 1.8)
OPTS: dict[str, Any] = {"panel_inches": 2.0, "dpi": 50}  # 100 x 100 pixels per panel


@pytest.fixture(scope="module")
def runs() -> dict[str, ppr_rs.SimResult]:
    return {
        "pbc": ppr_rs.simulate(ppr_rs.PassivityController(P, TRAJ), x0=X0, t_final=2.0, dt=1e-2),
        "flatness": ppr_rs.simulate(
            ppr_rs.FlatnessController(P, TRAJ), x0=X0, t_final=2.0, dt=1e-2
        ),
    }


def _frames(path: Path) -> tuple[int, tuple[int, int]]:
    with Image.open(path) as im:
        assert im.format == "GIF"
        return int(im.n_frames), im.size


def test_gif_has_the_expected_frames_and_size(tmp_path: Path, runs: Any) -> None:
    out = plotting.animate(runs["pbc"], tmp_path / "run.gif", fps=10, speed=0.5, **OPTS)
    assert out == tmp_path / "run.gif"
    # 2 s of simulated time at half speed: 4 s of video at 10 frames/s, the last frame included.
    assert _frames(out) == (41, (100, 100))
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]  # no temporary file left


def test_side_by_side_shares_one_clock(tmp_path: Path, runs: Any) -> None:
    out = plotting.animate(runs, tmp_path / "both.gif", fps=5, speed=2.0, **OPTS)
    assert _frames(out) == (6, (200, 100))
    anim = animation.build(runs, fps=5, speed=2.0, **OPTS)
    assert [p.label for p in anim.panels] == ["pbc", "flatness"]
    np.testing.assert_allclose(anim.times, [0.0, 0.4, 0.8, 1.2, 1.6, 2.0])


def test_first_frame_shows_the_robot_at_x0(runs: Any) -> None:
    res = runs["pbc"]
    anim = animation.build(res, fps=10, **OPTS)
    panel = anim.panels[0]
    xb, yb, th, th2 = X0[:4]
    side = animation.body_side(P)
    assert side == pytest.approx(math.sqrt(6 * P.I / P.M))  # the square of the base's inertia
    body = np.asarray(panel.body.get_xy())[:4]
    np.testing.assert_allclose(body, animation.body_corners(xb, yb, th, side), atol=1e-12)
    # The square is centred on the base and turned by theta.
    np.testing.assert_allclose(body.mean(axis=0), [xb, yb], atol=1e-12)
    edge = body[0] - body[3]
    assert math.atan2(edge[1], edge[0]) == pytest.approx(th + math.pi / 2)
    arm = np.column_stack(panel.arm.get_data())
    np.testing.assert_allclose(
        arm, [(xb, yb), (xb + P.l * math.cos(th2), yb + P.l * math.sin(th2))], atol=1e-12
    )
    np.testing.assert_allclose(np.column_stack(panel.tip.get_data()), arm[1:], atol=1e-12)
    # The spring leaves the body along theta and meets the arm along theta2.
    spring = np.column_stack(panel.spring.get_data()) - [xb, yb]
    assert math.atan2(spring[0, 1], spring[0, 0]) == pytest.approx(th)
    assert math.atan2(spring[-1, 1], spring[-1, 0]) == pytest.approx(th2)
    # The ghost is the desired configuration at t = 0 (the plan's start, theta from (4.2)).
    assert panel.ghost_body is not None and panel.ghost_arm is not None
    qr = res.q_ref[0]
    np.testing.assert_allclose(
        np.asarray(panel.ghost_body.get_xy())[:4],
        animation.body_corners(qr[0], qr[1], qr[2], side),
        atol=1e-12,
    )
    assert panel.clock.get_text() == "t =   0.0 s"
    # A later frame moves every part.
    anim.update(anim.n_frames - 1)
    assert panel.clock.get_text() == "t =   2.0 s"
    q = res.q[-1]
    np.testing.assert_allclose(
        np.asarray(panel.body.get_xy())[:4], animation.body_corners(*q[:3], side), atol=1e-12
    )
    assert len(panel.tip_trail.get_segments()) > 10


def test_params_come_from_the_result_or_the_argument(runs: Any) -> None:
    big = P.replace(l=0.8)
    res = ppr_rs.simulate(
        ppr_rs.FlatnessController(P, TRAJ), x0=X0, t_final=0.5, dt=1e-2, plant=big
    )
    panel = animation.build(res, **OPTS).panels[0]
    assert panel.params == big
    arm = np.column_stack(panel.arm.get_data())
    assert np.hypot(*(arm[1] - arm[0])) == pytest.approx(0.8)
    panel = animation.build(res, params=P, **OPTS).panels[0]
    assert np.hypot(*np.diff(np.column_stack(panel.arm.get_data()), axis=0)[0]) == pytest.approx(
        0.4
    )


def test_mp4_without_ffmpeg_is_a_clear_error(
    tmp_path: Path, runs: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(animation.shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="ffmpeg"):
        plotting.animate(runs["pbc"], tmp_path / "run.mp4")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_keeps_the_previous_file(
    tmp_path: Path, runs: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "run.gif"
    target.write_bytes(b"previous")

    def broken(anim: Any, tmp: Path) -> None:
        tmp.write_bytes(b"half")
        raise OSError("disk full")

    monkeypatch.setitem(animation._WRITERS, ".gif", broken)
    with pytest.raises(OSError, match="disk full"):
        plotting.animate(runs["pbc"], target, **OPTS)
    assert target.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"path": "x.png"}, ValueError, "path must end in .gif or .mp4"),
        ({"path": 3}, TypeError, "path"),
        ({"fps": 0}, ValueError, "fps"),
        ({"fps": math.nan}, ValueError, "fps"),
        ({"speed": -1.0}, ValueError, "speed"),
        ({"speed": "fast"}, TypeError, "speed"),
        ({"trail": -1.0}, ValueError, "trail"),
        ({"res": {}}, ValueError, "res"),
        ({"res": [1, 2]}, TypeError, "res"),
        ({"res": {"a": 3}}, TypeError, "res"),
        ({"params": (1, 2)}, TypeError, "params"),
    ],
)
def test_bad_arguments(
    tmp_path: Path, runs: Any, kwargs: dict[str, Any], exc: type[Exception], match: str
) -> None:
    args: dict[str, Any] = {"res": runs["pbc"], "path": tmp_path / "a.gif", **kwargs}
    if isinstance(args["path"], str):
        args["path"] = tmp_path / args["path"]
    with pytest.raises(exc, match=match):
        plotting.animate(**args)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- the command line
def test_cli_animate_writes_a_gif(
    tmp_path: Path, runs: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    a = runs["pbc"].save(tmp_path / "pbc.npz")
    b = runs["flatness"].save(tmp_path / "flatness.npz")
    out = tmp_path / "anim.gif"
    argv = ["animate", str(a), str(b), "--out", str(out), "--fps", "4", "--speed", "2"]
    assert cli.main(argv) == 0
    assert "wrote" in capsys.readouterr().out
    n, (w, h) = _frames(out)
    assert n == 5 and w == 2 * h


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["missing.npz", "--out", "a.gif"], "missing.npz"),
        (["RES", "--out", "a.png"], "--out must end in .gif or .mp4"),
        (["RES", "--out", "a.gif", "--fps", "0"], "--fps must be"),
        (["RES", "--out", "a.gif", "--speed", "nan"], "--speed must be"),
        (["RES", "--out", "a.mp4"], "ffmpeg"),
        (["RES", "--out", "nodir/a.gif"], "--out"),
        (["NOTNPZ", "--out", "a.gif"], "not a ppr_rs SimResult"),
    ],
)
def test_cli_animate_errors_are_one_line_with_status_2(
    tmp_path: Path,
    runs: Any,
    argv: list[str],
    match: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(animation.shutil, "which", lambda name: None)
    monkeypatch.chdir(tmp_path)
    runs["pbc"].save(tmp_path / "res.npz")
    (tmp_path / "bad.npz").write_text("not an archive")
    argv = [{"RES": "res.npz", "NOTNPZ": "bad.npz"}.get(a, a) for a in argv]
    assert cli.main(["animate", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert match in err
    assert sorted(os.listdir(tmp_path)) == ["bad.npz", "res.npz"]


def test_paper_animate_writes_paper_gif_with_both_controllers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(cli_run, "PAPER_GIF_FPS", 0.25)  # a 40 s run at speed 4: 3 frames
    out = tmp_path / "paper"
    assert cli.main(["paper", "--out", str(out), "--animate"]) == 0
    assert "paper.gif" in capsys.readouterr().out
    n, (w, h) = _frames(out / "paper.gif")
    assert n == 3 and w == 2 * h


FAKE_FFMPEG = """#!{python}
import sys
data = sys.stdin.buffer.read()
with open(sys.argv[-1], "w") as fh:
    fh.write(" ".join(sys.argv[1:-1]) + "\\n" + str(len(data)))
"""


def test_mp4_goes_through_ffmpeg_when_present(
    tmp_path: Path, runs: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A stand-in ``ffmpeg`` records its arguments and the raw frames it was piped."""
    import sys

    bindir = tmp_path / "bin"
    bindir.mkdir()
    fake = bindir / "ffmpeg"
    fake.write_text(FAKE_FFMPEG.format(python=sys.executable))
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ['PATH']}")
    outdir = tmp_path / "out"
    outdir.mkdir()
    out = plotting.animate(runs["pbc"], outdir / "run.mp4", fps=5, speed=1.0, **OPTS)
    args, nbytes = out.read_text().splitlines()
    assert "-f mp4" in args and "yuv420p" in args
    # 11 frames of 100 x 100 RGBA pixels.
    assert int(nbytes) == 11 * 100 * 100 * 4
    assert [p.name for p in outdir.iterdir()] == ["run.mp4"]
