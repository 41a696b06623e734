"""Counter-based sensor noise, the same stream as the Rust core's (``rust/src/noise.rs``).

The noise of sample ``sample`` at control period ``k`` is a pure function of
``(seed, sample, k, channel)``: Philox4x64-10 (NumPy's ``numpy.random.Philox``) keyed by
``(seed, sample)`` with the counter ``(block, k, SENSOR_STREAM, 0)`` for blocks 1 and 2, and
Box–Muller normals from its eight 64-bit words. The reference draws the bits from NumPy's own
Philox, so the stream is the core's by construction; the Box–Muller step uses the platform's
``log``, ``cos`` and ``sin`` in the same order of operations as the core.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["CHANNELS", "SENSOR_STREAM", "normals", "raw_words"]

#: Stream word of the counter for sensor noise (ASCII "SENS").
SENSOR_STREAM = 0x53454E53
#: Normals per measurement: four position channels, then four rate channels.
CHANNELS = 8
_SCALE = 1.0 / 9_007_199_254_740_992.0  # 2**-53
_U64 = (1 << 64) - 1


def raw_words(seed: int, sample: int, period: int) -> npt.NDArray[np.uint64]:
    """The eight 64-bit Philox words behind the normals of ``(seed, sample, period)``."""
    for name, v in (("seed", seed), ("sample", sample), ("period", period)):
        if not 0 <= v <= _U64:
            raise ValueError(f"{name} must be in 0..2**64-1, got {v}")
    gen = np.random.Philox(
        key=np.array([seed, sample], dtype=np.uint64),
        counter=np.array([0, period, SENSOR_STREAM, 0], dtype=np.uint64),
    )
    words: npt.NDArray[np.uint64] = gen.random_raw(CHANNELS)
    return words


def normals(seed: int, sample: int, period: int) -> npt.NDArray[np.float64]:
    """Eight independent standard normals for ``(seed, sample, period)``, shape (8,)."""
    w = [int(v) for v in raw_words(seed, sample, period)]
    z = np.empty(CHANNELS, dtype=np.float64)
    for i in range(CHANNELS // 2):
        u1 = float((w[2 * i] >> 11) + 1) * _SCALE
        u2 = float(w[2 * i + 1] >> 11) * _SCALE
        r = math.sqrt(-2.0 * math.log(u1))
        a = math.tau * u2
        z[2 * i] = r * math.cos(a)
        z[2 * i + 1] = r * math.sin(a)
    return z
