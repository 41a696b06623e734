"""``python -m ppr_rs``: the ``ppr-rs`` command line (``ppr_rs.cli``)."""

from __future__ import annotations

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
