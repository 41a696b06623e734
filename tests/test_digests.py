"""Results keep their bits: ``simulate`` and ``monte_carlo`` on fixed cases against digests
recorded before any speed work (``tests/digests.py``). A case is skipped on a platform that differs
from the recording one in what its bits depend on (``digests.needed``: sin/cos, vector code, and
for the plans solved by linear algebra the BLAS/LAPACK kernels); where only OpenBLAS's choice of
kernels differs and the CPU can run the recorded ones, the case runs in a child process that
asks OpenBLAS for them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import digests

RECORDED = json.loads(digests.PATH.read_text())
CASES = digests.cases()
#: This platform's fingerprint (read once: the CPU's flags and the loaded OpenBLAS's kernels).
HERE = digests.fingerprint()


def test_every_recorded_case_exists() -> None:
    assert set(RECORDED["digests"]) == set(CASES)
    assert digests.LAPACK_CASES <= set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_results_have_the_recorded_bits(name: str) -> None:
    recorded = digests.needed(RECORDED["fingerprint"], name)
    here = digests.needed(HERE, name)
    if here == recorded:
        assert CASES[name]() == RECORDED["digests"][name]
        return
    core = recorded.get("blas_core")
    same_but_blas = digests.without_blas(here) == digests.without_blas(recorded)
    if core and same_but_blas and "avx512f" in here["cpu_flags"]:
        child = _in_child(name, core)
        assert child["blas_core"] == core, f"OpenBLAS ran {child['blas_core']}, asked {core}"
        assert child["digest"] == RECORDED["digests"][name]
        return
    pytest.skip(f"digests recorded on {recorded}, this is {here}")


def _in_child(name: str, core: str) -> dict[str, Any]:
    """Case ``name``'s digest and OpenBLAS's kernels in a child process started with
    ``OPENBLAS_CORETYPE=core`` (read by OpenBLAS when it loads, so not settable here)."""
    env = {**os.environ, "OPENBLAS_CORETYPE": core}
    script = str(digests.__file__)
    out = subprocess.run(
        [sys.executable, script, "--case", name],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_blas_core_is_read() -> None:
    # The plan's cases' fingerprint needs it wherever numpy's linear algebra is OpenBLAS (as in
    # numpy's wheels): one name per choice made by the loaded libraries.
    blas = np.__config__.CONFIG["Build Dependencies"]["blas"]["name"]
    if "openblas" not in blas:
        pytest.skip(f"numpy's BLAS is {blas}")
    core = digests.blas_core()
    assert core and all(core.split("/")), core
