"""``SimResult.save`` replaces a file whole or not at all; ``SimResult.load`` refuses every file
that is not a consistent result, with a ValueError naming the file and the problem."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan
from ppr_rs.result import SimResult

TRAJ = plan.rest_to_rest()


@pytest.fixture(scope="module")
def good() -> SimResult:
    return ppr_rs.simulate(ppr_rs.FlatnessController(ppr_rs.RobotParams(), TRAJ), t_final=0.5)


@pytest.fixture(scope="module")
def other() -> SimResult:
    return ppr_rs.simulate(ppr_rs.PassivityController(ppr_rs.RobotParams(), TRAJ), t_final=0.3)


# ---------------------------------------------------------------------- atomic save
def _failing_savez(after_bytes: int, exc: BaseException) -> Callable[..., None]:
    def savez(file: Any, *args: Any, **kwargs: Any) -> None:
        file.write(b"PK\x03\x04" + b"\0" * after_bytes)  # a partial archive, then the failure
        file.flush()
        raise exc

    return savez


@pytest.mark.parametrize(
    "exc",
    [OSError(28, "No space left on device"), KeyboardInterrupt(), RuntimeError("signal")],
    ids=["disk-full", "ctrl-c", "error"],
)
def test_failed_save_keeps_the_previous_file_and_leaves_no_temp(
    tmp_path: Path,
    good: SimResult,
    other: SimResult,
    exc: BaseException,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    target = good.save(tmp_path / "run.npz")
    before = target.read_bytes()
    monkeypatch.setattr(np, "savez_compressed", _failing_savez(1000, exc))
    with pytest.raises(type(exc)):
        other.save(target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert SimResult.load(target) == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_failed_first_save_leaves_nothing(
    tmp_path: Path, good: SimResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(np, "savez_compressed", _failing_savez(10, OSError(28, "disk full")))
    with pytest.raises(OSError):
        good.save(tmp_path / "new.npz")
    assert list(tmp_path.iterdir()) == []


def test_save_replaces_a_previous_file_whole(
    tmp_path: Path, good: SimResult, other: SimResult
) -> None:
    target = other.save(tmp_path / "run.npz")
    good.save(target)
    assert SimResult.load(target) == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


# ---------------------------------------------------------------------- unreadable files
def _check_refused(path: Path, *words: str) -> None:
    with pytest.raises(ValueError) as info:
        SimResult.load(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for w in words:
        assert w in msg, msg
    assert "Traceback" not in msg


def test_truncated_file(tmp_path: Path, good: SimResult) -> None:
    data = good.save(tmp_path / "a.npz").read_bytes()
    for cut in (10, len(data) // 2, len(data) - 30):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(data[:cut])
        _check_refused(path, "not a ppr_rs SimResult file")


def test_corrupted_file(tmp_path: Path, good: SimResult) -> None:
    data = bytearray(good.save(tmp_path / "a.npz").read_bytes())
    for start in (200, len(data) // 2):
        bad = bytearray(data)
        bad[start : start + 40] = bytes(40)  # zeroed block inside a compressed member
        path = tmp_path / f"bad{start}.npz"
        path.write_bytes(bytes(bad))
        _check_refused(path, "not a ppr_rs SimResult file")


@pytest.mark.parametrize(
    ("writer", "words"),
    [
        (lambda p: np.savez(p, a=np.zeros(3)), ("no header",)),
        (lambda p: p.write_text("t,q\n0,1\n"), ("not a ppr_rs SimResult file",)),
        (lambda p: p.write_bytes(b""), ("not a ppr_rs SimResult file",)),
        (
            lambda p: (
                np.save(p.with_suffix(".npy"), np.zeros(3)) or p.with_suffix(".npy").rename(p)
            ),
            (".npy",),
        ),
        (lambda p: np.savez(p, header=np.array(b"{}")), ("header",)),
        (lambda p: np.savez(p, header=np.arange(3.0)), ("header",)),
        (lambda p: np.savez(p, header=np.array("{not json")), ("header",)),
        (lambda p: np.savez(p, header=np.array('{"format": "other/1"}')), ("format",)),
    ],
    ids=[
        "npz-no-header",
        "text",
        "empty",
        "npy",
        "bytes-header",
        "number-header",
        "bad-json",
        "other-format",
    ],
)
def test_foreign_file(
    tmp_path: Path, writer: Callable[[Path], Any], words: tuple[str, ...]
) -> None:
    path = tmp_path / "foreign.npz"
    writer(path)
    _check_refused(path, *words)


# ---------------------------------------------------------------------- inconsistent files
def _parts(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with np.load(path) as data:
        header = json.loads(str(data["header"][()]))
        arrays = {k: data[k] for k in data.files if k != "header"}
    return header, arrays


def _nan_first(a: np.ndarray) -> np.ndarray:
    b = a.copy()
    b[3, 0] = np.nan
    return b


def _inf_last(a: np.ndarray) -> np.ndarray:
    b = a.copy()
    b[-1, -1] = np.inf
    return b


EDITS: list[tuple[str, Callable[[dict[str, Any], dict[str, np.ndarray]], None], str]] = [
    ("q-shape", lambda h, a: a.update(q=a["q"][:, :3]), "'q' has shape"),
    ("u-rows", lambda h, a: a.update(u=a["u"][:-1]), "'u' has shape"),
    ("t-2d", lambda h, a: a.update(t=a["t"][:, None]), "'t' has shape"),
    ("q-float32", lambda h, a: a.update(q=a["q"].astype(np.float32)), "dtype float32"),
    ("t-int", lambda h, a: a.update(t=np.arange(len(a["t"]))), "'t' has dtype"),
    ("qdot-complex", lambda h, a: a.update(qdot=a["qdot"].astype(complex)), "'qdot' has dtype"),
    ("unknown-status", lambda h, a: h.update(status="finished"), "unknown status 'finished'"),
    ("nan-labelled-ok", lambda h, a: a.update(q=_nan_first(a["q"])), "non-finite"),
    ("inf-u-labelled-ok", lambda h, a: a.update(u=_inf_last(a["u"])), "non-finite"),
    ("nan-extension", lambda h, a: a.update(extension=_nan_first(a["extension"])), "non-finite"),
    ("missing-q_ref", lambda h, a: a.pop("q_ref"), "missing"),
    ("missing-extension", lambda h, a: a.pop("extension"), "missing"),
    ("extension-shape", lambda h, a: a.update(extension=a["extension"][:, :2]), "'extension'"),
    ("t-not-dt", lambda h, a: a.update(t=a["t"] * 2.0), "dt * record_every"),
    ("t-shifted", lambda h, a: a.update(t=a["t"] + 0.5), "dt * record_every"),
    ("record_every-mismatch", lambda h, a: h.update(record_every=2), "dt * record_every"),
    ("record_every-zero", lambda h, a: h.update(record_every=0), "record_every"),
    ("record_every-text", lambda h, a: h.update(record_every="1"), "record_every"),
    ("dt-negative", lambda h, a: h.update(dt=-1e-3), "dt"),
    ("dt-text", lambda h, a: h.update(dt="0.001"), "dt"),
    ("ok-with-t_diverged", lambda h, a: h.update(t_diverged=0.2), "t_diverged"),
    ("diverged-without-time", lambda h, a: h.update(status="diverged"), "t_diverged"),
    ("has_extension-text", lambda h, a: h.update(has_extension="yes"), "has_extension"),
    ("meta-list", lambda h, a: h.update(meta=[1, 2]), "meta"),
    ("bad-tag", lambda h, a: h.update(meta={"p": {"__RobotParams__": {"M": -1}}}), "header"),
]


@pytest.mark.parametrize(("edit", "words"), [e[1:] for e in EDITS], ids=[e[0] for e in EDITS])
def test_inconsistent_file(
    tmp_path: Path,
    good: SimResult,
    edit: Callable[[dict[str, Any], dict[str, np.ndarray]], None],
    words: str,
) -> None:
    header, arrays = _parts(good.save(tmp_path / "good.npz"))
    edit(header, arrays)
    path = tmp_path / "edited.npz"
    np.savez_compressed(path, header=np.array(json.dumps(header)), **arrays)
    _check_refused(path, words)


def test_unedited_rewrite_loads(tmp_path: Path, good: SimResult) -> None:
    """The helper above only changes what each case edits."""
    header, arrays = _parts(good.save(tmp_path / "good.npz"))
    path = tmp_path / "same.npz"
    np.savez_compressed(path, header=np.array(json.dumps(header)), **arrays)
    assert SimResult.load(path) == good


def test_missing_file_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        SimResult.load(tmp_path / "nowhere.npz")


def test_empty_diverged_result_round_trips(tmp_path: Path) -> None:
    p = ppr_rs.RobotParams(K=1e-320)
    res = ppr_rs.simulate(ppr_rs.PassivityController(p, TRAJ), t_final=0.1, dt=0.01)
    assert res.status == "diverged" and len(res) == 0
    assert SimResult.load(res.save(tmp_path / "empty.npz")) == res


def test_open_loop_result_without_a_plan_round_trips(tmp_path: Path) -> None:
    """q_ref is all NaN when no plan was recorded: that is not a non-finite sample."""
    from ppr_rs import interop

    res = interop.simulate_open_loop(ppr_rs.RobotParams(), (0.0, 0.1, 0.0), t_final=0.1, dt=0.01)
    assert np.all(np.isnan(res.q_ref))
    assert SimResult.load(res.save(tmp_path / "open.npz")) == res


@pytest.mark.parametrize("path", [None, 3, b"x.npz", Path], ids=["none", "int", "bytes", "class"])
def test_path_must_be_a_file_name(good: SimResult, path: Any) -> None:
    with pytest.raises(TypeError, match="path"):
        good.save(path)
    with pytest.raises(TypeError, match="path"):
        SimResult.load(path)
