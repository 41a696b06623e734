"""Atomic outputs: a file or a set of files replaces the previous one whole, or not at all.

Everything ppr_rs writes goes through this module: ``SimResult.save`` and every file the CLI
writes. A write that fails part-way (a full disk, a signal, an exception while plotting) leaves
the previous outputs as they were.

- :func:`atomic_file` yields a temporary path in the target's directory; on success the file is
  flushed to disk and renamed over the target (``os.replace``, atomic on POSIX and Windows).
- :func:`output_dir` yields a temporary directory next to ``out``; on success its files are
  moved into ``out`` one ``os.replace`` each, and the files of the previous run of ppr_rs into
  the same directory (listed in its manifest, ``.ppr_rs-outputs``) that the new run did not
  write are removed, so ``out`` ends up holding exactly the new outputs. Files in ``out`` that
  ppr_rs never wrote are left alone.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["MANIFEST", "atomic_file", "check_out_dir", "output_dir"]

#: Name of the file, inside an output directory, that lists what ppr_rs wrote there last.
MANIFEST = ".ppr_rs-outputs"


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):  # not every platform or file system allows it
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Write ``path`` atomically: yield a temporary path beside it, rename it on success.

    On an exception (``KeyboardInterrupt`` included) the temporary file is removed, ``path`` is
    untouched, and the exception propagates.
    """
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _default_mode())  # mkstemp made it private
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(directory)


def check_out_dir(out: str | os.PathLike[str], option: str = "--out") -> str | None:
    """Why ``out`` cannot receive outputs (a one-line reason naming ``option``), or None.

    ``out`` may not exist yet; then its nearest existing ancestor must be a writable directory.
    """
    path = Path(out)
    if path.exists() and not path.is_dir():
        return f"{option} {path}: exists and is not a directory"
    anc = path if path.exists() else path.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        return f"{option} {path}: {anc} is not a directory"
    if not os.access(anc, os.W_OK | os.X_OK):
        return f"{option} {path}: {anc} is not writable"
    return None


def _previous_outputs(out: Path) -> set[str]:
    try:
        names = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()
    if not isinstance(names, list):
        return set()
    # Only plain file names inside ``out``: a manifest never reaches outside it.
    return {n for n in names if isinstance(n, str) and n and Path(n).name == n}


@contextlib.contextmanager
def output_dir(out: str | os.PathLike[str]) -> Iterator[Path]:
    """Collect a run's outputs in a temporary directory and install them into ``out`` on success.

    The yielded directory is empty and on the same file system as ``out``. On success its
    files replace their namesakes in ``out`` (created if needed), the previous run's outputs that
    were not written again are removed, and the manifest is updated. On an exception nothing in
    ``out`` changes and the temporary directory is removed.
    """
    target = Path(out)
    anc = target.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name or 'out'}-", dir=anc))
    try:
        yield tmp
        target.mkdir(parents=True, exist_ok=True)
        new = sorted(p.name for p in tmp.iterdir() if p.name != MANIFEST)
        stale = _previous_outputs(target) - set(new)
        with atomic_file(target / MANIFEST) as manifest:
            manifest.write_text(json.dumps(new), encoding="utf-8")
        mode = _default_mode()
        for name in new:
            src = tmp / name
            if src.is_file():
                os.chmod(src, mode)
            dst = target / name
            if src.is_dir() and dst.is_dir():
                shutil.rmtree(dst)
            os.replace(src, dst)
        for name in stale:
            old = target / name
            with contextlib.suppress(OSError):
                if old.is_dir() and not old.is_symlink():
                    shutil.rmtree(old)
                else:
                    old.unlink()
        _fsync_dir(target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
