"""One rule for printed numbers: fixed significant digits, round-off printed as 0."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppr_rs._format import DIGITS, ROUND_OFF, fmt


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (0.9999999999999998, "1.000"),
        (1.0, "1.000"),
        (0.8, "0.8000"),
        (0.03357, "0.03357"),
        (-0.5, "-0.5000"),
        (100.0, "100.0"),
        (1000.0, "1000"),
        (123456.0, "1.235e+05"),
        (3.959e-5, "3.959e-05"),
        (8.674e-19, "0"),
        (-3e-14, "0"),
        (0.0, "0"),
        (math.nan, "nan"),
        (math.inf, "inf"),
        (-math.inf, "-inf"),
        (None, "-"),
        (True, "yes"),
        (7, "7"),
        (np.float64(0.25), "0.2500"),
        (np.int64(39), "39"),
    ],
)
def test_fmt(value: object, text: str) -> None:
    assert fmt(value) == text


def test_every_printed_number_has_the_same_precision() -> None:
    rng = np.random.default_rng(0)
    for v in 10.0 ** rng.uniform(-11, 11, 500):
        text = fmt(float(v))
        mantissa = text.split("e")[0]
        digits = mantissa.replace(".", "").replace("-", "").lstrip("0")
        assert len(digits) == DIGITS or (len(digits) < DIGITS and "." not in mantissa), text
        assert math.isclose(float(text), v, rel_tol=10.0 ** (1 - DIGITS))
    assert fmt(ROUND_OFF) != "0" and fmt(ROUND_OFF * 0.999) == "0"
