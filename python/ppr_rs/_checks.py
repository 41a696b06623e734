"""Argument checks shared by every public function: one rule for what a real number is.

Strings are never parsed, booleans are not numbers, complex values are refused (never their real
part taken), ``None`` and classes are refused, and huge Python ints are refused or converted
without an ``OverflowError``. Every failure is a ``TypeError`` (wrong kind of value) or a
``ValueError`` (right kind, wrong value or shape) whose message starts with the argument's name.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["check_positive", "check_real", "real_array"]

FloatArray = npt.NDArray[np.float64]


def _kind(value: Any) -> str:
    if isinstance(value, type):
        return f"the class {value.__name__} (an instance is needed)"
    return type(value).__name__


def check_real(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise naming ``name``.

    Accepts Python and NumPy ints and floats (and 0-d real arrays); refuses bool, str, complex,
    None and everything else with ``TypeError``; an int too large for a float is a
    ``ValueError``. NaN and infinities pass (callers decide whether they are allowed).
    """
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise TypeError(f"{name} must be a real number, got {_kind(value)}")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name} is too large for a float ({len(str(value))} digits)") from None


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a finite, strictly positive float or raise naming ``name``."""
    v = check_real(name, value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    return v


def real_array(
    name: str,
    value: Any,
    shape: tuple[int | None, ...] | None = None,
    *,
    finite: bool = True,
    what: str = "real numbers",
) -> FloatArray:
    """Return ``value`` as a new C-contiguous float64 array, or raise naming ``name``.

    Parameters
    ----------
    name : str
        The argument's name, used in every message.
    value : array_like
        Real numbers (ints or floats, any nesting of sequences or an array).
    shape : tuple of int or None, optional
        Required shape; ``None`` entries accept any length on that axis.
    finite : bool
        Refuse NaN and infinities (default).
    what : str
        How the expected value is described in messages, e.g. ``"4 real numbers"``.
    """
    if value is None or isinstance(value, (str, bytes, type)):
        raise TypeError(f"{name} must be {what}, got {_kind(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{name} must be {what}, got {_kind(value)}") from None
    kind = arr.dtype.kind
    if kind == "O":
        flat = [check_real(f"{name} entry", v) for v in arr.reshape(-1)]
        out = np.array(flat, dtype=np.float64).reshape(arr.shape)
    elif kind in "iuf":
        out = np.array(arr, dtype=np.float64, order="C", copy=True)
    elif kind == "c":
        raise TypeError(f"{name} must be {what}, got complex values")
    elif kind == "b":
        raise TypeError(f"{name} must be {what}, got booleans")
    else:
        raise TypeError(f"{name} must be {what}, got an array of {arr.dtype}")
    if shape is not None:
        got: tuple[int, ...] = out.shape
        ok = len(got) == len(shape) and all(
            want_n is None or want_n == got_n for want_n, got_n in zip(shape, got, strict=True)
        )
        if not ok:
            dims = ["n" if s is None else str(s) for s in shape]
            want = f"({dims[0]},)" if len(dims) == 1 else "(" + ", ".join(dims) + ")"
            raise ValueError(f"{name} must have shape {want}, got {out.shape}")
    if finite and not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite, got {out.tolist()}")
    return out
