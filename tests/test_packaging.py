"""Packaging metadata: the licence, its SPDX declaration and the classifiers.

The release wheel itself (manylinux2014 tags, glibc symbols, install into a fresh venv) is
built and checked by ``.ci/wheel``, which is too slow for the test suite.
"""

from __future__ import annotations

import importlib.metadata
import re
import sys
from pathlib import Path
from typing import Any

import pytest

import ppr_rs

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PYTHON_VERSIONS = ("3.10", "3.11", "3.12", "3.13")


def _toml(name: str) -> dict[str, Any]:
    with open(ROOT / name, "rb") as f:
        return tomllib.load(f)


def _project() -> dict[str, Any]:
    project: dict[str, Any] = _toml("pyproject.toml")["project"]
    return project


def test_license_file_is_mit() -> None:
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 the ppr_rs developers" in text
    assert "Permission is hereby granted, free of charge, to any person obtaining a copy" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND' in text


def test_pyproject_declares_spdx_license_and_ships_the_file() -> None:
    project = _project()
    assert project["license"] == "MIT"  # a PEP 639 SPDX expression, not a table
    assert project["license-files"] == ["LICENSE"]
    build = _toml("pyproject.toml")["build-system"]["requires"]
    # maturin supports PEP 639 (License-Expression, licence files in the sdist) from 1.9.
    assert any(re.fullmatch(r"maturin>=1\.(9|\d\d)(\.\d+)?,<2", r) for r in build), build


def test_no_license_classifier_beside_the_expression() -> None:
    # PEP 639: a licence expression replaces the "License ::" classifiers; build tools and
    # the package index reject the two together.
    assert not [c for c in _project()["classifiers"] if c.startswith("License ::")]


def test_classifiers() -> None:
    classifiers = set(_project()["classifiers"])
    for version in PYTHON_VERSIONS:
        assert f"Programming Language :: Python :: {version}" in classifiers
    for expected in (
        "Typing :: Typed",
        "Operating System :: POSIX :: Linux",
        "Programming Language :: Rust",
        "Programming Language :: Python :: 3 :: Only",
    ):
        assert expected in classifiers


def test_python_versions_agree() -> None:
    # The oldest classifier version, requires-python and the abi3 floor of the extension.
    assert _project()["requires-python"] == f">={PYTHON_VERSIONS[0]}"
    pyo3 = _toml("Cargo.toml")["dependencies"]["pyo3"]
    assert "abi3-py310" in pyo3["features"]


def test_typed_marker_and_cargo_license() -> None:
    assert (ROOT / "python" / "ppr_rs" / "py.typed").is_file()
    assert _toml("Cargo.toml")["package"]["license"] == "MIT"


def test_installed_metadata_carries_the_license() -> None:
    try:
        dist = importlib.metadata.distribution("ppr_rs")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("ppr_rs is not installed (run from the source tree)")
    installed = Path(str(dist.locate_file("ppr_rs/__init__.py"))).resolve()
    if installed != Path(ppr_rs.__file__).resolve():
        pytest.skip("the imported ppr_rs is not the installed distribution's")
    meta = dist.metadata
    assert meta["License-Expression"] == "MIT"
    assert "LICENSE" in (meta.get_all("License-File") or [])
    assert "Typing :: Typed" in (meta.get_all("Classifier") or [])
    licenses = [f for f in dist.files or [] if f.name == "LICENSE"]
    assert licenses, "the installed distribution has no LICENSE file"
    assert licenses[0].read_text(encoding="utf-8").startswith("MIT License")
