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

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from . import _core
from ._checks import check_finite, check_instance, real_array
from .params import RobotParams

if TYPE_CHECKING:
    from .plan import Trajectory

__all__ = ["feedforward_from_flat", "matched_state"]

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
    TypeError
        ``params`` is not a ``RobotParams`` or ``derivs`` not real numbers.
    ValueError
        ``derivs`` has the wrong shape or is not finite.
    """
    p: RobotParams = check_instance("params", params, RobotParams, "a RobotParams")
    d = real_array("derivs", derivs, what="finite real numbers, shape (..., k, 3)")
    if d.ndim < 2 or d.shape[-1] != 3 or d.shape[-2] < 5:
        raise ValueError(
            f"derivs must have shape (..., k, 3) with k >= 5 (derivatives 0..4), got {d.shape}"
        )
    lead = d.shape[:-2]
    flat = np.ascontiguousarray(d[..., :5, :].reshape(-1, 5, 3))
    out = np.asarray(_core.feedforward(p.as_array(), flat)).reshape(*lead, 4)
    return out[..., 0], out[..., 1], out[..., 2], out[..., 3]


def matched_state(traj: Trajectory, params: RobotParams, t: float = 0.0) -> FloatArray:
    """The state that lies exactly on the plan at time ``t``.

    ``q = (xB*, yB*, theta*, theta2*)`` with ``theta*`` from (4.2) and ``qdot`` their rates
    (``theta*dot`` is the time derivative of (4.2), which needs the third derivatives of the
    plan). Started from this state with the feedforward inputs, the model follows the plan.

    Parameters
    ----------
    traj : Trajectory
        The plan.
    params : RobotParams
        The model (``m``, ``l``, ``K`` enter (4.2)).
    t : float
        Time [s].

    Returns
    -------
    ndarray, shape (8,)
        ``[xB, yB, theta, theta2, xB_dot, yB_dot, theta_dot, theta2_dot]``.

    Raises
    ------
    TypeError, ValueError
        ``traj``, ``params`` or ``t`` of the wrong kind, or ``t`` not finite.
    """
    from .plan import Trajectory

    check_instance("traj", traj, Trajectory, "a Trajectory (see ppr_rs.plan)")
    p: RobotParams = check_instance("params", params, RobotParams, "a RobotParams")
    d = traj.eval(check_finite("t", t), order=4)
    x, y, w = d[:, 0], d[:, 1], d[:, 2]
    _, m, l, _, k = p.as_tuple()  # noqa: E741
    ml = m * l
    s, c = math.sin(w[0]), math.cos(w[0])
    g = ml * l * w[2] - ml * s * x[2] + ml * c * y[2]  # (4.2) numerator
    g_dot = ml * l * w[3] - ml * (c * w[1] * x[2] + s * x[3]) + ml * (-s * w[1] * y[2] + c * y[3])
    theta = w[0] + g / k
    theta_dot = w[1] + g_dot / k
    return np.array([x[0], y[0], theta, w[0], x[1], y[1], theta_dot, w[1]], dtype=np.float64)
