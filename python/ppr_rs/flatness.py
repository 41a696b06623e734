"""The flatness parametrisation (4.1) of the inputs, vectorised in NumPy.

Used by :meth:`ppr_rs.plan.Trajectory.feedforward`. The formulas are the paper's (4.1) with the
printed typos corrected (``docs/errata.md``): with ``s = sin θ2``, ``c = cos θ2``, ``a = M + m``
and ``g = m l² θ̈2 - m l s ẍB + m l c ÿB``,

* ``θ = θ2 + g / K``                                      (4.2)
* ``F1 = a ẍB - m l s θ̈2 - m l c θ̇2²``
* ``F2 = a ÿB + m l c θ̈2 - m l s θ̇2²``
* ``T = I θ̈ + K (θ - θ2) = (I + m l²) θ̈2 - m l s ẍB + m l c ÿB``
  ``+ (m l I / K) [ l θ2⁽⁴⁾ - s (xB⁽⁴⁾ - θ̇2² ẍB + θ̈2 ÿB + 2 θ̇2 yB⁽³⁾)``
  ``+ c (yB⁽⁴⁾ - θ̇2² ÿB - θ̈2 ẍB - 2 θ̇2 xB⁽³⁾) ]``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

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
    x1, x2, x3, x4 = (d[..., k, 0] for k in range(1, 5))
    y1, y2, y3, y4 = (d[..., k, 1] for k in range(1, 5))
    w0, w1, w2, w3, w4 = (d[..., k, 2] for k in range(5))
    del x1, y1, w3  # not needed: (4.1) involves no first derivative of xB, yB nor θ2⁽³⁾
    M, m, l, inertia, k_s = params.as_tuple()  # noqa: E741
    ml = m * l
    s, c = np.sin(w0), np.cos(w0)
    g = ml * l * w2 - ml * s * x2 + ml * c * y2  # arm's inertial torque
    theta = w0 + g / k_s  # (4.2)
    f1 = (M + m) * x2 - ml * s * w2 - ml * c * w1**2
    f2 = (M + m) * y2 + ml * c * w2 - ml * s * w1**2
    # d²g/dt² = m l² θ2⁽⁴⁾
    #         + m l [-s (x4 - θ̇2² ẍ + θ̈2 ÿ + 2 θ̇2 y3) + c (y4 - θ̇2² ÿ - θ̈2 ẍ - 2 θ̇2 x3)]
    g_ddot = ml * l * w4 + ml * (
        -s * (x4 - w1**2 * x2 + w2 * y2 + 2.0 * w1 * y3)
        + c * (y4 - w1**2 * y2 - w2 * x2 - 2.0 * w1 * x3)
    )
    # T = I θ̈ + K (θ - θ2), θ̈ = θ̈2 + g̈ / K, K (θ - θ2) = g.
    torque = inertia * (w2 + g_ddot / k_s) + g
    return (
        np.asarray(theta, dtype=np.float64),
        np.asarray(f1, dtype=np.float64),
        np.asarray(f2, dtype=np.float64),
        np.asarray(torque, dtype=np.float64),
    )
