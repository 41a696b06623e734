"""How ppr_rs prints a measured number: one rule for every table and report.

:func:`fmt` gives :data:`DIGITS` significant digits, trailing zeros kept so that every entry of
a column has the same precision (``0.9999999999999998`` prints as ``1.000``), and prints a
magnitude below :data:`ROUND_OFF` as ``0``: in SI units such a value is the round-off of the
double-precision computation, not a measurement (a torque of ``8.7e-19`` N·m along a plan that
needs none is 0 to the printed precision).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["DIGITS", "EFFORT_L2_UNIT", "METRIC_UNITS", "ROUND_OFF", "fmt"]

#: Significant digits of every printed measured number.
DIGITS = 4
#: Magnitudes below this (in SI units) print as 0: the round-off level of the computation.
ROUND_OFF = 1e-12

#: Unit of ``effort_l2`` = sqrt(integral of (F1² + F2² + T²) dt): N·s^0.5, counting the torque
#: T [N·m] as if it were a force (the norm mixes units, like the error norm).
EFFORT_L2_UNIT = "N·s^0.5"
#: The unit of each reported quantity, as printed in every table (``-``: no unit).
METRIC_UNITS: dict[str, str] = {
    "status": "-",
    "rms_error": "m, rad",
    "max_error": "m, rad",
    "final_error": "m, rad",
    "effort_l2": EFFORT_L2_UNIT,
    "effort_peak": "N, N·m",
    "max_deflection": "rad",
    "peak_F1": "N",
    "peak_F2": "N",
    "peak_T": "N·m",
    "rms_error_theta2": "rad",
    "settling_time_xB": "s",
    "settling_time_yB": "s",
    "settling_time_theta2": "s",
    "t_settle_theta2": "s",
    "overshoots_theta2": "-",
}


def fmt(value: Any, digits: int = DIGITS) -> str:
    """A measured number as text, with ``digits`` significant digits.

    Parameters
    ----------
    value : float, int, bool or None
        The number (any unit). ``None`` prints as ``-``, booleans as ``yes``/``no``, integers
        exactly, NaN as ``nan`` and infinities as ``inf``/``-inf``.
    digits : int
        Significant digits (default :data:`DIGITS`).

    Returns
    -------
    str
        ``0`` when ``|value| < ROUND_OFF``; otherwise ``digits`` significant digits with
        trailing zeros kept (``1.000``, ``0.03357``, ``1.235e+05``).
    """
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if not isinstance(value, (float, np.floating)):
        return str(value)
    v = float(value)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if abs(v) < ROUND_OFF:
        return "0"
    text = format(v, f"#.{digits}g")
    mantissa, sep, exponent = text.partition("e")
    return mantissa.rstrip(".") + sep + exponent
