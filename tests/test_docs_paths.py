"""The documentation stands on its own: it cites the paper by title and points only inside the
repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TITLE = (
    "Regulation of the PPR Mobile Robot with a Flexible Joint: a combined passivity and "
    "flatness approach"
)
# A path that leaves the repository: a parent-directory hop into a sibling tree, or an absolute
# path of a particular machine.
OUTSIDE = re.compile(r"\.\./shared|\bshared/paper\b|(?<![\w.])/(?:work|tmp|home|root|mnt)/")
SCANNED = sorted(
    {
        ROOT / "README.md",
        *(ROOT / "docs").glob("*.md"),
        *(ROOT / "python" / "ppr_rs").glob("*.py"),
        *(ROOT / "python" / "ppr_rs").glob("*.pyi"),
        *(ROOT / "tests").glob("*.py"),
        *(ROOT / "examples").glob("*.toml"),
    }
    - {Path(__file__).resolve()}
)


def _flat(text: str) -> str:
    """The text with line breaks and markup emphasis folded, as a reader sees it."""
    return re.sub(r"\s+", " ", text.replace("*", ""))


@pytest.mark.parametrize("path", SCANNED, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_path_outside_the_repository(path: Path) -> None:
    hits = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not hits, "\n".join(hits)


def test_pattern_catches_outside_paths() -> None:
    for bad in (
        "see ../shared/API.md",
        "`shared/paper/x.md`",
        "Command: `/work/venv/bin/python`",
        "--out /tmp/bench/suite.md",
    ):
        assert OUTSIDE.search(bad), bad
    for good in ("docs/errata.md", "ppr-rs paper --out results/paper", "N/m", "rad/s"):
        assert not OUTSIDE.search(good), good


@pytest.mark.parametrize("doc", ["README.md", "docs/benchmarks.md"])
def test_paper_cited_by_title(doc: str) -> None:
    assert TITLE.lower() in _flat((ROOT / doc).read_text(encoding="utf-8")).lower()
