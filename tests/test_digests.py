"""Results keep their bits: ``simulate`` and ``monte_carlo`` on fixed cases against digests
recorded before any speed work (``tests/digests.py``). Skipped on a platform other than the one
they were recorded on (the bits of sin/cos and of vector code may differ there)."""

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


@pytest.mark.parametrize("name", sorted(CASES))
def test_results_have_the_recorded_bits(name: str) -> None:
    if digests.fingerprint() != RECORDED["fingerprint"]:
        pytest.skip(
            f"digests recorded on {RECORDED['fingerprint']}, this is {digests.fingerprint()}"
        )
    assert CASES[name]() == RECORDED["digests"][name]
