"""Truncated Taylor series ("jets") of the flat outputs, propagated through the equations of
motion by the principle of virtual work: the time derivatives the flatness maps of the
pure-Python reference (:mod:`ppr_rs.reference`) need, by Taylor arithmetic rather than by hand.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from .control import FlatnessController, PassivityController
from .law import PythonController
from .params import RobotParams

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike
Controller = PassivityController | FlatnessController | PythonController

#: Index of theta2 in q (the only coordinate D depends on).
_THETA2 = 3


# ======================================================================= truncated Taylor series


class _Jet:
    """A truncated Taylor series ``sum_k c[k] τ^k`` of a function of time around a time ``t``.

    ``c[k] = f^(k)(t) / k!`` (normalised coefficients); ``c`` has shape ``(n, *batch)`` so a jet
    carries derivatives ``0..n-1`` of a batch of functions. Products truncate to the shorter
    operand, so a result only holds the derivatives that are actually determined.
    """

    __slots__ = ("c",)

    def __init__(self, c: FloatArray) -> None:
        self.c = c

    # -------------------------------------------------------------- construction and read-out
    @staticmethod
    def _factorials(n: int, ndim: int) -> FloatArray:
        f = np.array([math.factorial(k) for k in range(n)], dtype=np.float64)
        return f.reshape((n,) + (1,) * (ndim - 1))

    @classmethod
    def from_derivatives(cls, d: FloatArray) -> _Jet:
        """Jet from derivatives ``d[k] = f^(k)(t)``, shape ``(n, *batch)``."""
        d = np.asarray(d, dtype=np.float64)
        return cls(d / cls._factorials(d.shape[0], d.ndim))

    def derivatives(self) -> FloatArray:
        """The derivatives ``f^(k)(t)``, shape ``(n, *batch)``."""
        return self.c * self._factorials(self.c.shape[0], self.c.ndim)

    def __len__(self) -> int:
        return int(self.c.shape[0])

    def deriv(self, times: int = 1) -> _Jet:
        """The jet of ``d^times f / dt^times`` (``times`` fewer coefficients)."""
        c = self.c
        for _ in range(times):
            n = c.shape[0]
            k = np.arange(1, n, dtype=np.float64).reshape((n - 1,) + (1,) * (c.ndim - 1))
            c = c[1:] * k
        return _Jet(c)

    # -------------------------------------------------------------- arithmetic
    def _pair(self, other: _Jet) -> tuple[FloatArray, FloatArray]:
        n = min(len(self), len(other))
        return self.c[:n], other.c[:n]

    def __add__(self, other: _Jet | float) -> _Jet:
        if isinstance(other, _Jet):
            a, b = self._pair(other)
            return _Jet(a + b)
        c = self.c.copy()
        c[0] = c[0] + other
        return _Jet(c)

    __radd__ = __add__

    def __neg__(self) -> _Jet:
        return _Jet(-self.c)

    def __sub__(self, other: _Jet | float) -> _Jet:
        return self + (-other)

    def __rsub__(self, other: float) -> _Jet:
        return (-self) + other

    def __mul__(self, other: _Jet | float) -> _Jet:
        if isinstance(other, _Jet):
            a, b = self._pair(other)
            # Cauchy product, truncated: (ab)_k = sum_j a_j b_{k-j}.
            out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
            for k in range(a.shape[0]):
                for j in range(k + 1):
                    out[k] = out[k] + a[j] * b[k - j]
            return _Jet(out)
        return _Jet(self.c * other)

    __rmul__ = __mul__

    def __truediv__(self, other: float) -> _Jet:
        return _Jet(self.c / other)

    def sin_cos(self) -> tuple[_Jet, _Jet]:
        """Jets of ``sin f`` and ``cos f``.

        From ``(sin f)' = cos f · f'`` and ``(cos f)' = -sin f · f'``, coefficient by
        coefficient: ``k s_k = sum_{j=1..k} j f_j c_{k-j}``, ``k c_k = -sum_j j f_j s_{k-j}``.
        """
        f = self.c
        s = np.zeros_like(f)
        c = np.zeros_like(f)
        s[0] = np.sin(f[0])
        c[0] = np.cos(f[0])
        for k in range(1, f.shape[0]):
            acc_s = np.zeros_like(f[0])
            acc_c = np.zeros_like(f[0])
            for j in range(1, k + 1):
                acc_s = acc_s + j * f[j] * c[k - j]
                acc_c = acc_c - j * f[j] * s[k - j]
            s[k] = acc_s / k
            c[k] = acc_c / k
        return _Jet(s), _Jet(c)


def _generalized_forces(params: RobotParams, q: Sequence[_Jet]) -> list[_Jet]:
    """Generalized forces needed to move along ``q(t)``, by the principle of virtual work.

    ``Q_i = M (∂p_B/∂q_i)·p̈_B + m (∂p_tip/∂q_i)·p̈_tip + I θ̈ δ_{iθ} + ∂V/∂q_i`` with the base at
    ``p_B = (xB, yB)``, the tip at ``p_tip = p_B + l (cos θ2, sin θ2)`` and
    ``V = K (θ - θ2)² / 2``. This is the Euler-Lagrange left-hand side ``D q̈ + C q̇ + 𝒦 q``
    written without matrices.

    Parameters
    ----------
    params : RobotParams
        Model parameters.
    q : sequence of 4 jets
        ``xB, yB, theta, theta2`` as functions of time.

    Returns
    -------
    list of 4 jets
        ``Q = (Q_xB, Q_yB, Q_theta, Q_theta2)`` [N, N, N·m, N·m]; each holds two derivatives
        fewer than the shortest input jet.
    """
    M, m, l, inertia, k = params.M, params.m, params.l, params.I, params.K  # noqa: E741
    x_b, y_b, th, th2 = q
    s, c = th2.sin_cos()
    tip_x = x_b + l * c
    tip_y = y_b + l * s
    a_bx, a_by = x_b.deriv(2), y_b.deriv(2)
    a_tx, a_ty = tip_x.deriv(2), tip_y.deriv(2)
    spring = k * (th - th2)  # ∂V/∂θ = K (θ - θ2) = -∂V/∂θ2
    # ∂p_tip/∂xB = (1, 0), ∂p_tip/∂yB = (0, 1), ∂p_tip/∂θ2 = l (-sin θ2, cos θ2).
    q_x = M * a_bx + m * a_tx
    q_y = M * a_by + m * a_ty
    q_th = inertia * th.deriv(2) + spring
    q_th2 = m * l * (c * a_ty - s * a_tx) - spring
    return [q_x, q_y, q_th, q_th2]


def _flat_jets(flat: ArrayLike) -> tuple[list[_Jet], tuple[int, ...]]:
    """Jets of (xB, yB, theta2) from a ``(..., 5, 3)`` array of flat derivatives 0..4."""
    f = np.asarray(flat, dtype=np.float64)
    if f.ndim < 2 or f.shape[-1] != 3 or f.shape[-2] < 5:
        raise ValueError(
            f"flat must have shape (..., k, 3) with k >= 5 derivatives (0..4), got {f.shape}"
        )
    f = np.moveaxis(f[..., :5, :], (-2, -1), (0, 1))  # (5, 3, *batch)
    return [_Jet.from_derivatives(f[:, i]) for i in range(3)], f.shape[2:]


def _flat_map(params: RobotParams, flat: ArrayLike) -> tuple[_Jet, list[_Jet]]:
    """Body angle and generalized forces along the flat outputs' Taylor expansion.

    The theta2 row of the equations of motion holds no θ̈ and is linear in θ:
    ``m l (cos θ2 ÿ_tip - sin θ2 ẍ_tip) - K (θ - θ2) = 0``, so
    ``θ = θ2 + m l (cos θ2 ÿ_tip - sin θ2 ẍ_tip) / K`` — (4.2). With θ known, the three other
    rows give ``F1, F2, T``.

    Returns
    -------
    theta : jet
        Body angle, derivatives 0..2.
    forces : list of 4 jets
        ``(F1, F2, T, Q_theta2)``: ``F1, F2`` with derivatives 0..2, ``T`` and the residual
        ``Q_theta2`` (zero up to rounding) with derivative 0 only.
    """
    (x_b, y_b, th2), _ = _flat_jets(flat)
    m, l, k = params.m, params.l, params.K  # noqa: E741
    s, c = th2.sin_cos()
    tip_x = x_b + l * c
    tip_y = y_b + l * s
    theta = th2 + (m * l / k) * (c * tip_y.deriv(2) - s * tip_x.deriv(2))  # (4.2)
    return theta, _generalized_forces(params, [x_b, y_b, theta, th2])
