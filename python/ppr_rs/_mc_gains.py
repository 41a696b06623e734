"""Per-sample controller gains of a Monte-Carlo run: checking the table and applying a row.

``monte_carlo(..., gains={name: array})`` gives each sample its own gains: ``lam`` (n, 4) and
``kv`` (n, 3) for a ``PassivityController``; ``beta`` or ``poles``, (n, 4) or (n, 3, 4), for a
``FlatnessController``. Each distinct row is checked by the controller's own constructor
(``ctrl.replace(name=row)``), so a sample's gains are exactly those of a fresh controller built
with them, and the packed core gains of every sample (``controller.gains()`` layout: ``lam`` then
``kv``, or ``beta`` row-major) go with the samples to the core's batch runner, which carries
each sample's gains in its SIMD lanes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from .control import FlatnessController, PassivityController

__all__ = ["GAIN_NAMES", "GainTable", "check_gains"]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController

#: Gain names accepted per controller kind, with the row shapes they accept.
GAIN_NAMES: dict[str, dict[str, tuple[tuple[int, ...], ...]]] = {
    "pbc": {"lam": ((4,),), "kv": ((3,),)},
    "flatness": {"beta": ((4,), (3, 4)), "poles": ((4,), (3, 4))},
}


class GainTable:
    """The checked per-sample gains.

    Attributes
    ----------
    given : dict of str to ndarray
        The gains as given, one row per sample (read-only): ``lam`` (n, 4), ``kv`` (n, 3),
        ``beta`` (n, 3, 4) float, ``poles`` (n, 3, 4) complex [1/s].
    packed : ndarray, shape (n, 7) or (n, 12)
        Each sample's whole gain vector in the ``controller.gains()`` layout (read-only).
    """

    def __init__(self, given: dict[str, npt.NDArray[Any]], packed: FloatArray) -> None:
        self.given = given
        self.packed = packed


def _as_rows(name: str, value: Any, n: int, shapes: tuple[tuple[int, ...], ...]) -> Any:
    dtype = np.complex128 if name == "poles" else np.float64
    try:
        arr = np.array(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"gains[{name!r}] must be an array of numbers, one row per sample") from exc
    if arr.ndim < 1 or arr.shape[0] != n or arr.shape[1:] not in shapes:
        want = " or ".join(str((n, *s)) for s in shapes)
        raise ValueError(
            f"gains[{name!r}] must have shape {want} (one row per sample), got {arr.shape}"
        )
    if arr.shape[1:] == (4,) and name in ("beta", "poles"):
        arr = np.repeat(arr[:, None, :], 3, axis=1)  # one row for all three flat outputs
    return arr


def check_gains(
    controller: Controller, gains: Mapping[str, Any] | None, n: int
) -> GainTable | None:
    """Check ``monte_carlo``'s ``gains`` against ``controller`` and ``n`` samples.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The base controller (its other gains stay).
    gains : mapping of str to array, or None
        Gain name to an array with one row per sample.
    n : int
        Number of samples.

    Returns
    -------
    GainTable or None
        None when ``gains`` is None.

    Raises
    ------
    TypeError, ValueError
        Not a mapping, an unknown name, both ``beta`` and ``poles``, a wrong shape, or a row the
        controller's constructor refuses (the message names the field and the sample index).
    """
    if gains is None:
        return None
    if not isinstance(gains, Mapping):
        raise TypeError(
            f"gains must be a dict from a gain name to an array, got {type(gains).__name__}"
        )
    kind = str(controller.kind)
    if kind not in GAIN_NAMES:
        raise TypeError(
            "gains: per-sample gains need a PassivityController or FlatnessController, "
            f"got {type(controller).__name__}"
        )
    allowed = GAIN_NAMES[kind]
    for name in gains:
        if name not in allowed:
            raise ValueError(
                f"gains: unknown gain name {name!r} for a {type(controller).__name__}; "
                f"valid names: {', '.join(allowed)}"
            )
    if "beta" in gains and "poles" in gains:
        raise ValueError("gains: give 'beta' or 'poles', not both")
    packed = np.tile(controller.gains(), (n, 1))
    given: dict[str, npt.NDArray[Any]] = {}
    for name, value in gains.items():
        arr = _as_rows(name, value, n, allowed[name])
        flat = arr.reshape(n, -1)
        _, first, inverse = np.unique(flat, axis=0, return_index=True, return_inverse=True)
        cols = np.empty((first.shape[0], 7 if kind == "pbc" else 12))
        for k, i in enumerate(first.tolist()):
            try:
                ctrl = controller.replace(**{name: arr[i]})
            except (TypeError, ValueError) as exc:
                raise ValueError(f"gains[{name!r}][{i}]: {exc}") from None
            cols[k] = ctrl.gains()
        sel = cols[inverse.reshape(-1)]
        if name == "lam":
            packed[:, :4] = sel[:, :4]
        elif name == "kv":
            packed[:, 4:] = sel[:, 4:]
        else:
            packed[:] = sel
        arr.setflags(write=False)
        given[name] = arr
    packed.setflags(write=False)
    return GainTable(given, packed)
