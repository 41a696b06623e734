"""Controller configurations: the passivity-based controller and the flatness controller.

These are validated, immutable descriptions; the control laws themselves are evaluated by the
Rust core (``ppr_rs.simulate``) or by the pure-Python ``ppr_rs.reference``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from .params import RobotParams
from .plan import Trajectory

__all__ = ["Controller", "FlatnessController", "PassivityController", "beta_from_poles"]

FloatArray = npt.NDArray[np.float64]


def _vector(name: str, value: Any, n: int) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be {n} real numbers") from exc
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _state_without_core(state: dict[str, Any]) -> dict[str, Any]:
    out = dict(state)
    out.pop("_core_cache", None)
    return out


def _restore_state(obj: object, state: dict[str, Any]) -> None:
    # Serialisers with out-of-band buffers (Dask) may hand back arrays that are unaligned, not
    # contiguous or writeable: restore C-contiguous, read-only copies. (The plan rebuilds itself
    # through its constructor, see Trajectory.__reduce__.)
    for key, value in state.items():
        if key == "_core_cache":
            continue
        if isinstance(value, np.ndarray):
            value = np.array(value, order="C", copy=True)
            value.setflags(write=False)
        obj.__dict__[key] = value


def _check_types(params: Any, traj: Any) -> None:
    if not isinstance(params, RobotParams):
        raise TypeError(f"params must be a RobotParams, got {type(params).__name__}")
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj must be a Trajectory (see ppr_rs.plan), got {type(traj).__name__}")


class PassivityController:
    """Passivity-based tracking controller (3.2) with the reference made feasible by (4.2).

    ``Q = D(q) xi_dot + C(q, qdot) xi + K q - Kv s`` with ``xi = qd_dot - Lam (q - qd)`` and
    ``s = qdot - xi``; the applied input ``(F1, F2, T)`` is the first three components of ``Q``
    (theta2 is unactuated). ``qd = (xBd, yBd, theta_d, theta2d)`` where ``theta_d`` comes from
    the flat outputs through (4.2).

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
    """

    kind = "pbc"

    def __init__(
        self,
        params: RobotParams,
        traj: Trajectory,
        lam: Sequence[float] | npt.ArrayLike = (1.0, 1.0, 1.0, 1.0),
        kv: Sequence[float] | npt.ArrayLike = (10.0, 10.0, 2.0),
    ) -> None:
        _check_types(params, traj)
        lam_a = _vector("lam", lam, 4)
        if not np.all(lam_a > 0):
            raise ValueError(f"lam must be > 0 (Lambda positive definite), got {lam_a.tolist()}")
        kv_a = _vector("kv", kv, 3)
        if not np.all(kv_a >= 0):
            raise ValueError(f"kv must be >= 0, got {kv_a.tolist()}")
        lam_a.setflags(write=False)
        kv_a.setflags(write=False)
        self.params = params
        self.traj = traj
        self.lam: FloatArray = lam_a
        self.kv: FloatArray = kv_a

    def gains(self) -> FloatArray:
        """Gains packed for the core: ``lam`` (4) then ``kv`` (3)."""
        return np.concatenate([self.lam, self.kv])

    def with_params(self, params: RobotParams) -> PassivityController:
        """The same controller using other model parameters."""
        return PassivityController(params, self.traj, lam=self.lam, kv=self.kv)

    def describe(self) -> dict[str, Any]:
        """A plain-Python description of the configuration."""
        return {"kind": self.kind, "lam": self.lam.tolist(), "kv": self.kv.tolist()}

    def __getstate__(self) -> dict[str, Any]:
        # The compiled core (cached by ppr_rs.sim.core_controller) is not picklable; drop it and
        # let the receiving process rebuild it on first use.
        return _state_without_core(self.__dict__)

    def __setstate__(self, state: dict[str, Any]) -> None:
        _restore_state(self, state)

    def __repr__(self) -> str:
        lam, kv = self.lam.tolist(), self.kv.tolist()
        return f"PassivityController(params={self.params!r}, lam={lam}, kv={kv})"


def beta_from_poles(poles: Sequence[complex] | npt.ArrayLike) -> FloatArray:
    """Hurwitz coefficients ``(b0, b1, b2, b3)`` of ``prod(s - p)`` for four poles.

    Raises ``ValueError`` when a pole has a non-negative real part or the set is not closed under
    complex conjugation.
    """
    p = np.asarray(poles, dtype=np.complex128)
    if p.shape != (4,):
        raise ValueError(f"poles must be 4 values per flat output, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poles must be finite")
    if not np.all(p.real < 0):
        raise ValueError(f"poles must all have negative real part, got {p.tolist()}")
    if not np.allclose(np.sort_complex(p), np.sort_complex(np.conj(p)), rtol=1e-9, atol=1e-12):
        raise ValueError("complex poles must come in conjugate pairs (real coefficients)")
    c = np.poly(p)  # [1, b3, b2, b1, b0]
    return np.ascontiguousarray(np.real(c[::-1][:4]), dtype=np.float64)


def _check_hurwitz(row: FloatArray) -> None:
    roots = np.roots(np.concatenate([[1.0], row[::-1]]))
    if not np.all(roots.real < 0):
        raise ValueError(
            f"beta {row.tolist()} is not Hurwitz: s^4 + b3 s^3 + b2 s^2 + b1 s + b0 has roots "
            f"{np.round(roots, 6).tolist()}"
        )


class FlatnessController:
    """Flatness-based dynamic feedback linearization (Proposition 4.1).

    The inputs ``F1``, ``F2`` are extended by two integrators each (states
    ``(F1, F1dot, F2, F2dot)``), after which ``(F1ddot, F2ddot, T)`` is chosen from (4.3) so that
    each flat output obeys ``y^(4) = v``, ``v = y*^(4) - b3 e^(3) - b2 e'' - b1 e' - b0 e``.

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
    """

    kind = "flatness"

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
        if beta is None:
            p = np.asarray(
                (-2.0, -2.0, -2.0, -2.0) if poles is None else poles, dtype=np.complex128
            )
            if p.shape == (4,):
                p = np.tile(p, (3, 1))
            if p.shape != (3, 4):
                raise ValueError(f"poles must be 4 values or a (3, 4) array, got shape {p.shape}")
            b = np.stack([beta_from_poles(row) for row in p])
            self.poles: npt.NDArray[np.complex128] | None = p
        else:
            try:
                b = np.asarray(beta, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise TypeError("beta must be real numbers") from exc
            if b.shape == (4,):
                b = np.tile(b, (3, 1))
            if b.shape != (3, 4):
                raise ValueError(f"beta must be 4 values or a (3, 4) array, got shape {b.shape}")
            if not np.all(np.isfinite(b)):
                raise ValueError("beta must be finite")
            for row in b:
                _check_hurwitz(row)
            self.poles = None
        b = np.ascontiguousarray(b, dtype=np.float64)
        b.setflags(write=False)
        ext = _vector("extension0", extension0, 4)
        ext.setflags(write=False)
        self.params = params
        self.traj = traj
        self.beta: FloatArray = b
        self.extension0: FloatArray = ext

    def gains(self) -> FloatArray:
        """Gains packed for the core: ``beta`` row-major, (3, 4) -> 12."""
        out: FloatArray = self.beta.reshape(-1).copy()
        return out

    def with_params(self, params: RobotParams) -> FlatnessController:
        """The same controller using other model parameters."""
        return FlatnessController(params, self.traj, beta=self.beta, extension0=self.extension0)

    def describe(self) -> dict[str, Any]:
        """A plain-Python description of the configuration."""
        d: dict[str, Any] = {"kind": self.kind, "beta": self.beta.tolist()}
        if self.poles is not None:
            d["poles"] = [
                [complex(z) if z.imag else float(z.real) for z in row] for row in self.poles
            ]
        d["extension0"] = self.extension0.tolist()
        return d

    def __getstate__(self) -> dict[str, Any]:
        # The compiled core (cached by ppr_rs.sim.core_controller) is not picklable; drop it and
        # let the receiving process rebuild it on first use.
        return _state_without_core(self.__dict__)

    def __setstate__(self, state: dict[str, Any]) -> None:
        _restore_state(self, state)

    def __repr__(self) -> str:
        return f"FlatnessController(params={self.params!r}, beta={self.beta.tolist()})"


Controller = PassivityController | FlatnessController
