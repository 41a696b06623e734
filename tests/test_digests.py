"""Results keep their bits: ``simulate`` and ``monte_carlo`` on fixed cases against digests
recorded before any speed work (``tests/digests.py``). A case is skipped on a platform that differs
from the recording one in what its bits depend on (``digests.needed``: sin/cos, vector code, and
for the plans solved by linear algebra the CPU's BLAS/LAPACK kernels)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import digests

RECORDED = json.loads(digests.PATH.read_text())
CASES = digests.cases()


def test_every_recorded_case_exists() -> None:
    assert set(RECORDED["digests"]) == set(CASES)
    assert digests.LAPACK_CASES <= set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_results_have_the_recorded_bits(name: str) -> None:
    recorded = digests.needed(RECORDED["fingerprint"], name)
    here = digests.needed(digests.fingerprint(), name)
    if here != recorded:
        pytest.skip(f"digests recorded on {recorded}, this is {here}")
    assert CASES[name]() == RECORDED["digests"][name]
