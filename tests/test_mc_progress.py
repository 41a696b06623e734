"""``monte_carlo(progress=...)`` with and without tqdm, on a terminal and off it."""

from __future__ import annotations

import io
import sys
from typing import Any

import pytest

import ppr_rs

CTRL = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())


class FakeTerminal(io.StringIO):
    """A stderr that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def fake_terminal(monkeypatch: pytest.MonkeyPatch) -> FakeTerminal:
    """Make stderr a fake terminal for the rest of the test (set in the test body: pytest's
    capture installs its own stderr between fixture setup and the test call)."""
    term = FakeTerminal()
    monkeypatch.setattr(sys, "stderr", term)
    return term


@pytest.fixture
def no_tqdm(monkeypatch: pytest.MonkeyPatch) -> None:
    # A None entry in sys.modules makes every import of the module raise ImportError.
    for name in [m for m in sys.modules if m == "tqdm" or m.startswith("tqdm.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    with pytest.raises(ImportError):
        import tqdm.auto  # noqa: F401


def long_enough(**kw: Any) -> ppr_rs.MCResult:
    # About a second of single-thread work: long enough for a bar by any rule.
    return ppr_rs.monte_carlo(CTRL, n=1000, t_final=3.0, threads=1, **kw)


def test_default_on_a_terminal_without_tqdm_runs_without_a_bar(
    no_tqdm: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    terminal = fake_terminal(monkeypatch)
    mc = long_enough()
    assert mc.n == 1000 and not mc.diverged.any()
    assert terminal.getvalue() == ""


def test_progress_true_without_tqdm_names_the_extra_before_any_work(
    no_tqdm: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ppr_rs import _mc_running

    def must_not_run(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the run started")

    monkeypatch.setattr(_mc_running, "run", must_not_run)
    monkeypatch.setattr("ppr_rs.monte_carlo.run", must_not_run, raising=False)
    with pytest.raises(ImportError, match=r"pip install 'ppr_rs\[mc\]'"):
        ppr_rs.monte_carlo(CTRL, n=4, t_final=0.1, progress=True)


def test_progress_false_without_tqdm_is_silent(
    no_tqdm: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    terminal = fake_terminal(monkeypatch)
    ppr_rs.monte_carlo(CTRL, n=4, t_final=0.1, progress=False)
    assert terminal.getvalue() == ""


def test_default_on_a_terminal_with_tqdm_shows_a_bar(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("tqdm")
    terminal = fake_terminal(monkeypatch)
    ppr_rs.monte_carlo(CTRL, n=4, t_final=0.1)
    assert "monte_carlo[pbc]" in terminal.getvalue()


def test_default_off_a_terminal_is_silent(capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("tqdm")
    ppr_rs.monte_carlo(CTRL, n=4, t_final=0.1)
    assert capsys.readouterr().err == ""


def test_progress_false_on_a_terminal_is_silent(monkeypatch: pytest.MonkeyPatch) -> None:
    terminal = fake_terminal(monkeypatch)
    ppr_rs.monte_carlo(CTRL, n=4, t_final=0.1, progress=False)
    assert terminal.getvalue() == ""
