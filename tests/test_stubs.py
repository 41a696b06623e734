"""The hand-written ``_core.pyi`` matches the compiled module."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_core_stub_matches_runtime() -> None:
    pytest.importorskip("mypy")
    out = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "ppr_rs._core"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stdout + out.stderr
