"""Controller configurations: the passivity-based controller and the flatness controller.

These are validated, immutable descriptions, like ``RobotParams``: assigning or deleting an
attribute raises ``AttributeError``; ``ctrl.replace(kv=...)`` returns a new controller (validated
as the constructor validates). The control laws themselves are evaluated by the Rust core
(``ppr_rs.simulate``, which compiles a controller once and keeps the compiled form on it) or by
the pure-Python ``ppr_rs.reference``.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Sequence
from typing import Any, NoReturn

import numpy as np
import numpy.typing as npt

from ._checks import real_array
from .params import RobotParams
from .plan import Trajectory, frozen_array

__all__ = ["Controller", "FlatnessController", "PassivityController", "beta_from_poles"]

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: Attribute the compiled core is kept under (set once by ``ppr_rs.sim.core_controller``).
CORE_CACHE = "_core_cache"


def _kind(value: Any) -> str:
    if isinstance(value, type):
        return f"the class {value.__name__} (an instance is needed)"
    return type(value).__name__


def _check_types(params: Any, traj: Any) -> None:
    if not isinstance(params, RobotParams):
        raise TypeError(f"params must be a RobotParams, got {_kind(params)}")
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj must be a Trajectory (see ppr_rs.plan), got {_kind(traj)}")


def _complex_array(name: str, value: Any) -> ComplexArray:
    """``value`` as a new complex128 array of finite numbers, or raise naming ``name``.

    The complex counterpart of ``_checks.real_array``: no string parsing, no booleans, no
    ``None`` or classes, and ints too large for a float are a ``ValueError``.
    """
    what = "real or complex numbers"
    if value is None or isinstance(value, (str, bytes, type)):
        raise TypeError(f"{name} must be {what}, got {_kind(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{name} must be {what}, got {_kind(value)}") from None
    kind = arr.dtype.kind
    if kind == "O":
        flat: list[complex] = []
        for v in arr.reshape(-1):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Number, np.number)):
                raise TypeError(f"{name} entry must be a real or complex number, got {_kind(v)}")
            try:
                flat.append(complex(v))  # type: ignore[arg-type]
            except OverflowError:
                raise ValueError(f"{name} entry is too large for a float") from None
        out = np.array(flat, dtype=np.complex128).reshape(arr.shape)
    elif kind in "iufc":
        out = np.array(arr, dtype=np.complex128, order="C", copy=True)
    elif kind == "b":
        raise TypeError(f"{name} must be {what}, got booleans")
    else:
        raise TypeError(f"{name} must be {what}, got an array of {arr.dtype}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite, got {out.tolist()}")
    return out


def _per_output(name: str, arr: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """One row of 4 for all three flat outputs, or a (3, 4) array: always (3, 4)."""
    if arr.shape == (4,):
        arr = np.tile(arr, (3, 1))
    if arr.shape != (3, 4):
        raise ValueError(f"{name} must be 4 values or a (3, 4) array, got shape {arr.shape}")
    return arr


def _frozen_complex(values: ComplexArray) -> ComplexArray:
    arr = np.ascontiguousarray(values, dtype=np.complex128)
    return np.frombuffer(arr.tobytes(), dtype=np.complex128).reshape(arr.shape)


def _unknown(cls: type, changes: dict[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(changes) - set(allowed))
    if unknown:
        raise TypeError(
            f"{cls.__name__}.replace() got unknown argument(s) {', '.join(unknown)}; "
            f"expected among {', '.join(allowed)}"
        )


def _rebuild(cls: type, kwargs: dict[str, Any]) -> Any:
    """Unpickling: rebuild through the constructor (validated, immutable, no compiled core)."""
    return cls(**kwargs)


class _Frozen:
    """Attribute assignment and deletion raise; subclasses set fields with ``_set``."""

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    def __setattr__(self, name: str, value: Any) -> NoReturn:
        raise dataclasses.FrozenInstanceError(
            f"cannot assign to {name!r}: {type(self).__name__} is immutable; "
            f"use ctrl.replace({name}=...) for a changed copy"
        )

    def __delattr__(self, name: str) -> NoReturn:
        raise dataclasses.FrozenInstanceError(
            f"cannot delete {name!r}: {type(self).__name__} is immutable; "
            "use ctrl.replace(...) for a changed copy"
        )

    def _fields(self) -> dict[str, Any]:  # pragma: no cover - overridden
        raise NotImplementedError

    def _key(self) -> tuple[Any, ...]:
        out: list[Any] = [type(self)]
        for name, v in self._fields().items():
            if isinstance(v, np.ndarray):
                out.append((name, v.shape, tuple(v.reshape(-1).tolist())))
            else:
                out.append((name, v))
        return tuple(out)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        assert isinstance(other, _Frozen)
        return self is other or self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __reduce__(self) -> tuple[Any, ...]:
        # The compiled core is not picklable: rebuild from the fields (ProcessPool, Dask), and
        # let the receiving process compile again on first use.
        return (_rebuild, (type(self), self._fields()))


class PassivityController(_Frozen):
    """Passivity-based tracking controller (3.2) with the reference made feasible by (4.2).

    ``Q = D(q) xi_dot + C(q, qdot) xi + K q - Kv s`` with ``xi = qd_dot - Lam (q - qd)`` and
    ``s = qdot - xi``; the applied input ``(F1, F2, T)`` is the first three components of ``Q``
    (theta2 is unactuated). ``qd = (xBd, yBd, theta_d, theta2d)`` where ``theta_d`` comes from
    the flat outputs through (4.2).

    Immutable: use :meth:`replace` for other gains, model or plan.

    Parameters
    ----------
    params : RobotParams
        The model the controller uses (the plant may differ, see ``simulate(plant=...)``).
    traj : Trajectory
        Plan for the flat outputs ``(xB, yB, theta2)``.
    lam : sequence of 4 floats, > 0
        Diagonal of Lambda for ``(xB, yB, theta, theta2)`` [1/s].
    kv : sequence of 3 floats, >= 0
        Damping on ``(xB, yB, theta)`` [N·s/m, N·s/m, N·m·s/rad]; theta2 gets none.

    Raises
    ------
    TypeError
        An argument is not of the right kind (e.g. a string, complex values, a class).
    ValueError
        Wrong shape, non-finite values, ``lam <= 0`` or ``kv < 0``.
    """

    kind = "pbc"
    params: RobotParams
    traj: Trajectory
    lam: FloatArray
    kv: FloatArray

    def __init__(
        self,
        params: RobotParams,
        traj: Trajectory,
        lam: Sequence[float] | npt.ArrayLike = (1.0, 1.0, 1.0, 1.0),
        kv: Sequence[float] | npt.ArrayLike = (10.0, 10.0, 2.0),
    ) -> None:
        _check_types(params, traj)
        lam_a = real_array("lam", lam, (4,), what="4 real numbers")
        if not np.all(lam_a > 0):
            raise ValueError(f"lam must be > 0 (Lambda positive definite), got {lam_a.tolist()}")
        kv_a = real_array("kv", kv, (3,), what="3 real numbers")
        if not np.all(kv_a >= 0):
            raise ValueError(f"kv must be >= 0, got {kv_a.tolist()}")
        self._set("params", params)
        self._set("traj", traj)
        self._set("lam", frozen_array(lam_a))
        self._set("kv", frozen_array(kv_a))

    def _fields(self) -> dict[str, Any]:
        return {"params": self.params, "traj": self.traj, "lam": self.lam, "kv": self.kv}

    def replace(self, **changes: Any) -> PassivityController:
        """A new controller with some of ``params``, ``traj``, ``lam``, ``kv`` changed.

        Validated as the constructor validates; unknown names raise ``TypeError``.
        """
        _unknown(type(self), changes, ("params", "traj", "lam", "kv"))
        return PassivityController(**{**self._fields(), **changes})

    def gains(self) -> FloatArray:
        """Gains packed for the core: ``lam`` (4) then ``kv`` (3)."""
        return np.concatenate([self.lam, self.kv])

    def with_params(self, params: RobotParams) -> PassivityController:
        """The same controller using other model parameters (``replace(params=params)``)."""
        return self.replace(params=params)

    def describe(self) -> dict[str, Any]:
        """A plain-Python description of the configuration."""
        return {"kind": self.kind, "lam": self.lam.tolist(), "kv": self.kv.tolist()}

    def __repr__(self) -> str:
        lam, kv = self.lam.tolist(), self.kv.tolist()
        return (
            f"PassivityController(params={self.params!r}, traj={self.traj!r}, lam={lam}, kv={kv})"
        )


def _poles4(name: str, poles: Any) -> ComplexArray:
    p = _complex_array(name, poles)
    if p.shape != (4,):
        raise ValueError(f"{name} must be 4 values per flat output, got shape {p.shape}")
    return p


def _beta_from_valid_poles(name: str, p: ComplexArray) -> FloatArray:
    if not np.all(p.real < 0):
        raise ValueError(f"{name} must all have negative real part, got {p.tolist()}")
    # Real poles are their own conjugates: the pairing test is for complex ones only.
    if p.imag.any() and not np.allclose(
        np.sort_complex(p), np.sort_complex(np.conj(p)), rtol=1e-9, atol=1e-12
    ):
        raise ValueError(f"{name}: complex poles must come in conjugate pairs (real coefficients)")
    with np.errstate(all="ignore"):
        # np.poly's own arithmetic (the same convolutions in the same order, so bitwise its
        # coefficients) without its per-call checks: [1, b3, b2, b1, b0].
        c = np.ones(1, dtype=np.complex128)
        for z in p:
            c = np.convolve(c, np.array([1, -z], dtype=np.complex128))
    beta = np.ascontiguousarray(np.real(c[::-1][:4]), dtype=np.float64)
    if not np.all(np.isfinite(beta)):
        raise ValueError(f"{name} are too large: the coefficients of prod(s - p) overflow")
    return beta


def beta_from_poles(poles: Sequence[complex] | npt.ArrayLike) -> FloatArray:
    """Hurwitz coefficients ``(b0, b1, b2, b3)`` of ``prod(s - p)`` for four poles.

    Parameters
    ----------
    poles : 4 real or complex values [1/s]
        All with negative real part, complex ones in conjugate pairs.

    Returns
    -------
    ndarray, shape (4,)
        ``(b0, b1, b2, b3)`` with ``prod(s - p) = s^4 + b3 s^3 + b2 s^2 + b1 s + b0``.

    Raises
    ------
    TypeError
        ``poles`` is not numbers.
    ValueError
        Wrong shape, non-finite, a non-negative real part, or not closed under conjugation.
    """
    return _beta_from_valid_poles("poles", _poles4("poles", poles))


def _check_hurwitz(row: FloatArray) -> None:
    with np.errstate(all="ignore"):
        roots = np.roots(np.concatenate([[1.0], row[::-1]]))
    if not (np.all(np.isfinite(roots)) and np.all(roots.real < 0)):
        raise ValueError(
            f"beta {row.tolist()} is not Hurwitz: s^4 + b3 s^3 + b2 s^2 + b1 s + b0 has roots "
            f"{np.round(roots, 6).tolist()}"
        )


class FlatnessController(_Frozen):
    """Flatness-based dynamic feedback linearization (Proposition 4.1).

    The inputs ``F1``, ``F2`` are extended by two integrators each (states
    ``(F1, F1dot, F2, F2dot)``), after which ``(F1ddot, F2ddot, T)`` is chosen from (4.3) so that
    each flat output obeys ``y^(4) = v``, ``v = y*^(4) - b3 e^(3) - b2 e'' - b1 e' - b0 e``.

    Immutable: use :meth:`replace` for other gains, model, plan or initial extension.

    Parameters
    ----------
    params : RobotParams
        The model the controller uses.
    traj : Trajectory
        Plan for the flat outputs.
    poles : 4 values, or a (3, 4) array, optional
        Closed-loop error poles [1/s] (negative real parts, conjugate pairs), one set for all
        flat outputs or one row per output ``(xB, yB, theta2)``. Default ``(-2, -2, -2, -2)``.
    beta : 4 values ``(b0, b1, b2, b3)``, or a (3, 4) array, optional
        Hurwitz coefficients instead of poles (give one or the other).
    extension0 : 4 floats
        Initial ``(F1 [N], F1dot [N/s], F2 [N], F2dot [N/s])`` of the dynamic extension.

    Attributes
    ----------
    poles : ndarray (3, 4) complex, or None
        The poles given (None when ``beta`` was given).
    beta : ndarray (3, 4)
        The coefficients the law uses, one row ``(b0, b1, b2, b3)`` per flat output.

    Raises
    ------
    TypeError
        An argument is not of the right kind (e.g. a string, complex ``beta``, a class).
    ValueError
        Wrong shape, non-finite values, unstable poles or ``beta``, or both given.
    """

    kind = "flatness"
    params: RobotParams
    traj: Trajectory
    poles: ComplexArray | None
    beta: FloatArray
    extension0: FloatArray

    def __init__(
        self,
        params: RobotParams,
        traj: Trajectory,
        poles: npt.ArrayLike | None = None,
        *,
        beta: npt.ArrayLike | None = None,
        extension0: Sequence[float] | npt.ArrayLike = (0.0, 0.0, 0.0, 0.0),
    ) -> None:
        _check_types(params, traj)
        if poles is not None and beta is not None:
            raise ValueError("give poles or beta, not both")
        p: ComplexArray | None
        if beta is None:
            p = _per_output(
                "poles",
                _complex_array("poles", (-2.0, -2.0, -2.0, -2.0) if poles is None else poles),
            )
            b = np.stack([_beta_from_valid_poles("poles", row) for row in p])
        else:
            p = None
            b = _per_output("beta", real_array("beta", beta, what="real numbers (b0, b1, b2, b3)"))
            for row in b:
                _check_hurwitz(row)
        ext = real_array(
            "extension0", extension0, (4,), what="4 real numbers (F1, F1dot, F2, F2dot)"
        )
        self._set("params", params)
        self._set("traj", traj)
        self._set("poles", None if p is None else _frozen_complex(p))
        self._set("beta", frozen_array(b))
        self._set("extension0", frozen_array(ext))

    def _fields(self) -> dict[str, Any]:
        gains = {"beta": self.beta} if self.poles is None else {"poles": self.poles}
        return {"params": self.params, "traj": self.traj, **gains, "extension0": self.extension0}

    def replace(self, **changes: Any) -> FlatnessController:
        """A new controller with some of ``params``, ``traj``, ``poles`` or ``beta``,
        ``extension0`` changed.

        Giving ``poles`` drops the current ``beta`` and the other way round (giving both raises,
        as in the constructor). Validated as the constructor validates; unknown names raise
        ``TypeError``.
        """
        _unknown(type(self), changes, ("params", "traj", "poles", "beta", "extension0"))
        fields = self._fields()
        if "poles" in changes or "beta" in changes:
            fields.pop("poles", None)
            fields.pop("beta", None)
        return FlatnessController(**{**fields, **changes})

    def gains(self) -> FloatArray:
        """Gains packed for the core: ``beta`` row-major, (3, 4) -> 12."""
        out: FloatArray = self.beta.reshape(-1).copy()
        return out

    def with_params(self, params: RobotParams) -> FlatnessController:
        """The same controller using other model parameters (``replace(params=params)``)."""
        return self.replace(params=params)

    def _poles_out(self) -> list[list[float | complex]] | None:
        if self.poles is None:
            return None
        return [[complex(z) if z.imag else float(z.real) for z in row] for row in self.poles]

    def describe(self) -> dict[str, Any]:
        """A plain-Python description of the configuration."""
        d: dict[str, Any] = {"kind": self.kind, "beta": self.beta.tolist()}
        poles = self._poles_out()
        if poles is not None:
            d["poles"] = poles
        d["extension0"] = self.extension0.tolist()
        return d

    def __repr__(self) -> str:
        poles = self._poles_out()
        shown = "" if poles is None else f"poles={poles}, "
        return (
            f"FlatnessController(params={self.params!r}, traj={self.traj!r}, {shown}"
            f"beta={self.beta.tolist()}, extension0={self.extension0.tolist()})"
        )


Controller = PassivityController | FlatnessController
