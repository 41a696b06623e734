"""The flatness parametrisation (4.1) of the inputs along a plan, evaluated by the Rust core.

Used by :meth:`ppr_rs.plan.Trajectory.feedforward`. The formulas are the paper's (4.1) with the
printed typos corrected (``docs/errata.md``): with ``s = sin θ2``, ``c = cos θ2``, ``a = M + m``
and ``g = m l² θ̈2 - m l s ẍB + m l c ÿB``,

* ``θ = θ2 + g / K``                                      (4.2)
* ``F1 = a ẍB - m l s θ̈2 - m l c θ̇2²``
* ``F2 = a ÿB + m l c θ̈2 - m l s θ̇2²``
* ``T = I θ̈ + K (θ - θ2) = (I + m l²) θ̈2 - m l s ẍB + m l c ÿB``
  ``+ (m l I / K) [ l θ2⁽⁴⁾ - s (xB⁽⁴⁾ - θ̇2² ẍB + θ̈2 ÿB + 2 θ̇2 yB⁽³⁾)``
  ``+ c (yB⁽⁴⁾ - θ̇2² ÿB - θ̈2 ẍB - 2 θ̇2 xB⁽³⁾) ]``.

(``rust/src/flatness.rs``; ``ppr_rs.reference.feedforward`` is the independent check.)
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import _core
from .params import RobotParams

__all__ = ["feedforward_from_flat"]

FloatArray = npt.NDArray[np.float64]


def feedforward_from_flat(
    params: RobotParams, derivs: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Body angle and open-loop inputs from the flat-output derivatives (4.1).

    Parameters
    ----------
    params : RobotParams
        The model to invert.
    derivs : array_like, shape (..., k, 3) with k >= 5
        Derivatives of ``(xB, yB, theta2)``: ``derivs[..., j, :]`` is the ``j``-th time
        derivative (``j = 0..4`` are used), e.g. ``Trajectory.eval(t, order=4)`` for an array
        of times, shape ``(n, 5, 3)``.

    Returns
    -------
    theta, F1, F2, T : ndarray, shape ``derivs.shape[:-2]``
        Body angle [rad], forces [N] and torque [N·m].

    Raises
    ------
    ValueError
        ``derivs`` has the wrong shape.
    """
    d = np.asarray(derivs, dtype=np.float64)
    if d.ndim < 2 or d.shape[-1] != 3 or d.shape[-2] < 5:
        raise ValueError(
            f"derivs must have shape (..., k, 3) with k >= 5 (derivatives 0..4), got {d.shape}"
        )
    lead = d.shape[:-2]
    flat = np.ascontiguousarray(d[..., :5, :].reshape(-1, 5, 3))
    out = np.asarray(_core.feedforward(params.as_array(), flat)).reshape(*lead, 4)
    return out[..., 0], out[..., 1], out[..., 2], out[..., 3]
