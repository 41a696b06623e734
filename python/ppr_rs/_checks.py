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

__all__ = [
    "check_bool",
    "check_finite",
    "check_instance",
    "check_int",
    "check_positive",
    "check_real",
    "real_array",
]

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


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a finite float or raise naming ``name``."""
    v = check_real(name, value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an int >= ``minimum`` (Python or NumPy int; not bool, not a float,
    even a whole one), or raise ``TypeError``/``ValueError`` naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {_kind(value)}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def check_bool(name: str, value: Any) -> bool:
    """Return ``value`` as a bool (Python or NumPy bool only), or raise ``TypeError``."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {_kind(value)}")
    return bool(value)


def check_instance(name: str, value: Any, cls: type[Any] | tuple[type[Any], ...], what: str) -> Any:
    """Return ``value`` if it is an instance of ``cls``; else ``TypeError`` naming ``name``.

    ``what`` describes the expected value (``"a RobotParams"``); a class passed where its
    instance belongs is named as such.
    """
    if not isinstance(value, cls):
        raise TypeError(f"{name} must be {what}, got {_kind(value)}")
    return value


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a finite, strictly positive float or raise naming ``name``."""
    v = check_real(name, value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    return v


def _holds_bool(value: Any) -> bool:
    """Whether a (nested) list or tuple holds a bool, which NumPy would take as 0 or 1."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return False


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
    if not isinstance(value, np.ndarray) and arr.dtype.kind in "iuf" and _holds_bool(value):
        raise TypeError(f"{name} must be {what}, got booleans")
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
