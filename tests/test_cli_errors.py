"""The command line never shows a traceback, checks --out first and never loses outputs."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import ppr_rs
from ppr_rs import cli, cli_run
from ppr_rs._format import fmt
from ppr_rs._io import MANIFEST
from ppr_rs.cli import main
from ppr_rs.report import EFFORT_L2_UNIT, METRIC_UNITS
from ppr_rs.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PAPER_TOML = (EXAMPLES / "paper.toml").read_text(encoding="utf-8")
PBC_ONLY = """
t_final = 2.0
[plan]
kind = "rest_to_rest"
start = [0.5, 0.5, 0.7853981633974483]
goal = [1.5, 1.5, 0.7853981633974483]
t0 = 0.5
t1 = 1.5
[controllers.pbc]
"""


def _unreadable(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path.write_text(PBC_ONLY, encoding="utf-8")
    path.chmod(0)
    real = Path.read_bytes

    def read_bytes(self: Path) -> bytes:  # root can read anything: refuse as the OS would
        if self == path:
            raise PermissionError(errno.EACCES, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", read_bytes)


# name -> (file content, or None for special set-up; words expected in the message)
PATHOLOGICAL: dict[str, tuple[str | bytes | None, str]] = {
    "deep_arrays": ("x0 = " + "[" * 20000 + "]" * 20000 + "\n", "nested too deeply"),
    "deep_inline_tables": ("x0 = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n", "nested"),
    "deep_dotted_table": ("[" + ".".join(["a"] * 5000) + "]\n" + PBC_ONLY, "unknown key"),
    "float_overflow": (PBC_ONLY.replace("t_final = 2.0", "t_final = 1e400"), "finite"),
    "huge_int": (PBC_ONLY.replace("t_final = 2.0", "t_final = 1" + "0" * 400), "too large"),
    "huge_int_param": (PBC_ONLY + "[params]\nK = 1" + "0" * 400 + "\n", "params.K"),
    "huge_record_every": ("record_every = 1" + "0" * 400 + "\n" + PBC_ONLY, "record_every"),
    "tiny_dt": (PBC_ONLY.replace("t_final = 2.0", "t_final = 2.0\ndt = 1e-300"), "steps"),
    "huge_poles": (PAPER_TOML.replace("[-2.0, -2.0, -2.0, -2.0]", "[-1e300, -1e300, -1, -1]"), ""),
    "zero_pole": (PAPER_TOML.replace("[-2.0, -2.0, -2.0, -2.0]", "[0, -2, -2, -2]"), "poles"),
    "string_for_number": (PBC_ONLY.replace("t_final = 2.0", 't_final = "2"'), "t_final"),
    "string_pole": (PAPER_TOML.replace("[-2.0, -2.0, -2.0, -2.0]", '["x", -2, -2, -2]'), "poles"),
    "negative_gain": (PBC_ONLY + "lam = [1, -1, 1, 1]\n", "lam[1]"),
    "binary": (bytes(range(256)) * 4, "not a text file"),
    "not_utf8": ('name = "caf\xe9"\n'.encode("latin-1"), "UTF-8"),
    "invalid_toml": ("t_final = = 2\n", "invalid TOML"),
    "directory": (None, "directory"),
    "missing": (None, "not found"),
    "unreadable": (None, "permission denied"),
}


@pytest.mark.parametrize("case", sorted(PATHOLOGICAL))
def test_pathological_file_is_one_line_and_status_2(
    tmp_path: Path,
    case: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    content, words = PATHOLOGICAL[case]
    path = tmp_path / f"{case}.toml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content, encoding="utf-8")
    elif case == "directory":
        path.mkdir()
    elif case == "unreadable":
        _unreadable(path, monkeypatch)
    out = tmp_path / "out"
    rc = main(["simulate", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2, captured.err
    assert "Traceback" not in captured.err + captured.out
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"ppr-rs: error: {path}: "), lines[0]
    assert words in lines[0] and len(lines[0]) < 500, lines[0]
    assert not out.exists()


def test_a_bad_file_among_several_stops_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    good = tmp_path / "good.toml"
    good.write_text(PBC_ONLY, encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text("dt = -1\n" + PBC_ONLY, encoding="utf-8")
    monkeypatch.setattr(Scenario, "run", _never)
    assert main(["simulate", str(good), str(bad)]) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [f"ppr-rs: error: {bad}: dt: must be > 0, got -1"]
    assert captured.out == ""


def _never(*args: Any, **kwargs: Any) -> Any:
    raise AssertionError("no work may start")


def test_internal_failure_is_one_line_and_status_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "s.toml"
    path.write_text(PBC_ONLY, encoding="utf-8")

    def boom(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("something unforeseen\nsecond line")

    monkeypatch.setattr(Scenario, "run", boom)
    assert main(["simulate", str(path)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.splitlines() == [
        f"ppr-rs: error: {path}: internal error: RuntimeError: something unforeseen second line"
    ]


def test_interrupt_is_status_130(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(Scenario, "run", interrupted)
    assert main(["simulate"]) == 130
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "interrupted" in err[0]


def test_a_bad_runtime_value_is_status_2_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "s.toml"
    path.write_text(PBC_ONLY, encoding="utf-8")

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise ValueError("x0 leaves the state bound")

    monkeypatch.setattr(Scenario, "run", refuse)
    assert main(["simulate", str(path)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"ppr-rs: error: {path}: x0 leaves the state bound"
    ]


# ---------------------------------------------------------------------- --out
def _out_problems(tmp_path: Path) -> list[tuple[Path, str]]:
    a_file = tmp_path / "file"
    a_file.write_text("x", encoding="utf-8")
    return [
        (a_file, f"--out {a_file}: exists and is not a directory"),
        (a_file / "sub", f"--out {a_file / 'sub'}: {a_file} is not a directory"),
    ]


@pytest.mark.parametrize("command", [["paper"], ["simulate"], ["simulate", "--save-results"]])
def test_out_is_checked_before_any_work(
    tmp_path: Path,
    command: list[str],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(Scenario, "run", _never)
    monkeypatch.setattr(Scenario, "feedforward", _never)
    for out, message in _out_problems(tmp_path):
        assert main([*command, "--out", str(out)]) == 2
        captured = capsys.readouterr()
        assert captured.err.splitlines() == [f"ppr-rs: error: {message}"]
        assert captured.out == ""


def test_out_not_writable_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(Scenario, "run", _never)
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if Path(p) == tmp_path else real(p, mode)
    )
    assert main(["paper", "--out", str(tmp_path / "new")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"ppr-rs: error: --out {tmp_path / 'new'}: {tmp_path} is not writable"]


def _snapshot(directory: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.iterdir())
        if p.is_file()
    }


def _failing_savefig(monkeypatch: pytest.MonkeyPatch, after: int) -> list[str]:
    from ppr_rs import plotting

    real = plotting.savefig
    calls: list[str] = []

    def savefig(fig: Any, path: Any, **kw: Any) -> Path:
        calls.append(Path(path).name)
        if len(calls) > after:
            # A full disk part-way through the figure: a partial file, then the error.
            Path(path).write_bytes(b"\x89PNG partial")
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(fig, path, **kw)

    monkeypatch.setattr(plotting, "savefig", savefig)
    return calls


def _temp_leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]


@pytest.mark.parametrize("command", [["paper"], ["simulate", str(EXAMPLES / "turning_arm.toml")]])
def test_a_failed_run_leaves_the_previous_outputs_whole(
    tmp_path: Path,
    command: list[str],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "out"
    assert main([*command, "--out", str(out)]) == 0
    before = _snapshot(out)
    assert "report.json" in before and MANIFEST in before
    capsys.readouterr()
    calls = _failing_savefig(monkeypatch, after=2)
    assert main([*command, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert len(calls) == 3  # the third figure failed
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err
    assert lines[0].startswith(f"ppr-rs: error: --out {out}: cannot write {calls[-1]} ")
    assert "No space left on device" in lines[0] and "previous outputs are kept" in lines[0]
    assert _snapshot(out) == before
    assert [p.name for p in out.iterdir() if p.is_dir()] == []
    assert _temp_leftovers(tmp_path) == [] and _temp_leftovers(out) == [MANIFEST]


def test_a_reused_out_holds_exactly_the_new_outputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "out"
    path = str(EXAMPLES / "turning_arm.toml")
    assert main(["simulate", path, "--out", str(out), "--save-results"]) == 0
    (out / "notes.txt").write_text("mine", encoding="utf-8")  # not written by ppr_rs: kept
    assert main(["simulate", path, "--out", str(out), "--controller", "pbc"]) == 0
    names = sorted(p.name for p in out.iterdir())
    new = ("path.png", "pbc_inputs.png", "pbc_states.png", "report.json", "report.md")
    assert names == sorted([MANIFEST, "notes.txt", *new])
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert report["runs"] == ["pbc"]


def test_several_files_run_each_with_one_folder_per_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(PBC_ONLY, encoding="utf-8")
    b.write_text(PBC_ONLY.replace("t_final = 2.0", "t_final = 3.0"), encoding="utf-8")
    assert main(["simulate", str(a), str(b)]) == 0
    stdout = capsys.readouterr().out
    assert stdout.count("scenario 'a'") == 1 and stdout.count("scenario 'b'") == 1
    assert stdout.index("scenario 'a'") < stdout.index("scenario 'b'")
    out = tmp_path / "out"
    assert main(["simulate", str(a), str(b), "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "a", "b"])
    for stem, t_final in (("a", 2.0), ("b", 3.0)):
        report = json.loads((out / stem / "report.json").read_text(encoding="utf-8"))
        assert report["scenario"]["t_final"] == t_final
        assert (out / stem / "pbc_states.png").is_file()
        assert f"to {out / stem}:" in stdout
    # The same file name twice cannot share one folder.
    other = tmp_path / "sub"
    other.mkdir()
    (other / "a.toml").write_text(PBC_ONLY, encoding="utf-8")
    assert main(["simulate", str(a), str(other / "a.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "'a'" in err[0]


# ---------------------------------------------------------------------- usage and extras
@pytest.mark.parametrize("command", ["simulate", "paper"])
def test_a_bad_option_prints_the_subcommands_usage(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([command, "--bogus"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: ppr-rs {command} ")
    assert f"ppr-rs {command}: error: unrecognized arguments: --bogus" in err
    assert "Traceback" not in err


def test_help_says_dir_everywhere(capsys: pytest.CaptureFixture[str]) -> None:
    for command in ("paper", "simulate"):
        assert main([command, "--help"]) == 0
        text = capsys.readouterr().out
        assert "--out DIR" in text and "OUT" not in text.replace("--out", "")


def test_python_dash_m_ppr_rs(tmp_path: Path) -> None:
    # The interpreter's own ppr_rs (installed or editable): the source tree alone has no
    # compiled core.
    env = dict(os.environ)
    proc = subprocess.run(
        [sys.executable, "-m", "ppr_rs", "--version"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert proc.returncode == 0 and ppr_rs.__version__ in proc.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "ppr_rs", "simulate", "--bogus"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
    )
    assert proc.returncode == 2 and "usage: ppr-rs simulate" in proc.stderr
    assert "Traceback" not in proc.stderr


def _no_matplotlib(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cli, "_have_matplotlib", lambda: False)


def _import_fails_in_plotting(monkeypatch: pytest.MonkeyPatch) -> None:
    from ppr_rs import plotting

    def missing(*args: Any, **kwargs: Any) -> Any:
        raise ModuleNotFoundError("No module named 'matplotlib'")

    monkeypatch.setattr(plotting, "plot_states", missing)


@pytest.mark.parametrize("setup", [_no_matplotlib, _import_fails_in_plotting])
@pytest.mark.parametrize("command", [["paper"], ["simulate", str(EXAMPLES / "turning_arm.toml")]])
def test_a_missing_extra_is_status_2(
    tmp_path: Path,
    command: list[str],
    setup: Callable[[pytest.MonkeyPatch], None],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("matplotlib")
    setup(monkeypatch)
    out = tmp_path / "out"
    assert main([*command, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "matplotlib" in err[0] and "ppr_rs[plot]" in err[0]
    assert not out.exists() and _temp_leftovers(tmp_path) == []


# ---------------------------------------------------------------------- what is printed
def test_table_has_units_and_one_number_format(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate"]) == 0
    stdout = capsys.readouterr().out
    lines = stdout.splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("metric "))
    rows = lines[head + 2 : head + 9]
    assert [r.split()[0] for r in rows] == list(cli_run.TABLE_METRICS)
    for r in rows:
        key = r.split()[0]
        assert r[len(key) :].lstrip().startswith(METRIC_UNITS[key]), r
    assert next(r for r in rows if r.startswith("effort_l2")).split()[1] == EFFORT_L2_UNIT
    # The plan of the paper needs no torque: its round-off peak prints as 0.
    assert "|T| = 0 N·m" in stdout
    report = ppr_rs.report.build_report(
        ppr_rs.scenario.paper_scenario(), cli.paper_scenario().run()
    )
    for key in ("rms_error", "final_error", "effort_peak"):
        row = next(r for r in rows if r.startswith(key + " "))
        assert row.split()[-2:] == [fmt(report["pbc"][key]), fmt(report["flatness"][key])]


def test_claims_only_for_the_paper_unless_asked(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(EXAMPLES / "paper.toml")]) == 0
    stdout = capsys.readouterr().out
    assert "claim pbc_tracking: " in stdout and "different scenario" not in stdout
    disturbed = str(EXAMPLES / "disturbed_pbc.toml")
    assert main(["simulate", disturbed]) == 0
    stdout = capsys.readouterr().out
    assert "claim " not in stdout and "does not hold" not in stdout
    assert "not the paper's Section 5 scenario" in stdout and "--claims" in stdout
    assert main(["simulate", disturbed, "--claims"]) == 0
    stdout = capsys.readouterr().out
    assert "checked on a different scenario" in stdout
    assert (
        "claim pbc_theta2_poorly_damped [different scenario]: inconclusive (xB and yB do not "
        "settle within the horizon" in stdout
    )
    assert "does not hold" not in stdout
