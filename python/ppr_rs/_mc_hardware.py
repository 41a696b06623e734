"""Monte-Carlo sampling of the sampled-data hardware: the per-sample sensor and actuator table
and the seed of the sensor noise streams.

The table has one row of ``HARDWARE_LEN`` = 17 values per sample, in the order of
``Sensor.as_array()`` then ``Actuator.as_array()`` (columns ``HARDWARE_NAMES``). Every column
but ``velocity_difference`` may be sampled by name, like the plant, each name from its own
stream (``"hardware.<name>"``) of the run's seed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from ._mc_sampling import draw_named, stream_seed
from ._sampled import SampledConfig
from .hardware import Actuator, Sensor

__all__ = [
    "HARDWARE_LEN",
    "HARDWARE_NAMES",
    "SAMPLED_HARDWARE_NAMES",
    "hardware_row_to_sensor_actuator",
    "hardware_table",
    "noise_seed",
]

FloatArray = npt.NDArray[np.float64]

_COORDS = ("xB", "yB", "theta", "theta2")
#: Columns of the hardware table (``MCResult.hardware``), in the core's order.
HARDWARE_NAMES: tuple[str, ...] = (
    *(f"noise_q_{c}" for c in _COORDS),
    *(f"noise_qdot_{c}" for c in _COORDS),
    *(f"resolution_q_{c}" for c in _COORDS),
    "velocity_difference",
    "limit_F1",
    "limit_F2",
    "limit_T",
    "time_constant",
)
#: Values per sample in the hardware table.
HARDWARE_LEN = len(HARDWARE_NAMES)
#: The names ``monte_carlo(hardware={...})`` may sample (all columns but the velocity mode).
SAMPLED_HARDWARE_NAMES: tuple[str, ...] = tuple(
    k for k in HARDWARE_NAMES if k != "velocity_difference"
)
# Key of the stream the noise seed is derived from (the same scheme as every sampled name).
_NOISE_KEY = "sensor_noise"


def noise_seed(root: np.random.SeedSequence) -> int:
    """The 64-bit seed of the sensor noise streams of a run rooted at ``root``.

    The first 64-bit word of ``SeedSequence(root.entropy, spawn_key=(*root.spawn_key, TAG, h))``
    with ``h`` the 64-bit BLAKE2b hash of ``"sensor_noise"`` (the scheme of every sampled name):
    a pure function of the seed that shares no stream with any sampled quantity. Sample ``i``
    then draws its noise from the counter-based stream keyed by ``(noise_seed, i)``.
    """
    return int(stream_seed(root, _NOISE_KEY).generate_state(1, np.uint64)[0])


def _rule(name: str) -> tuple[float, bool, str]:
    """``(lower bound, strict, what)`` of a hardware quantity."""
    if name.startswith("limit_"):
        return 0.0, True, "an actuator limit"
    if name.startswith("noise_"):
        return 0.0, False, "a noise level"
    if name.startswith("resolution_"):
        return 0.0, False, "a resolution"
    return 0.0, False, "a time constant"


def hardware_table(
    sc: SampledConfig | None,
    spec: Any,
    n: int,
    root: np.random.SeedSequence,
) -> FloatArray | None:
    """The read-only ``(n, 17)`` hardware table, or None in continuous mode.

    Rows start from the nominal ``sc.sensor`` and ``sc.actuator``; ``spec`` (a mapping from
    ``SAMPLED_HARDWARE_NAMES`` to a spec as for ``plant``) samples some columns. Raises
    ValueError or TypeError naming ``hardware`` and the quantity.
    """
    if spec is not None and not isinstance(spec, Mapping):
        raise TypeError(
            "hardware must be None or a dict from a hardware name to a distribution, "
            f"got {type(spec).__name__}"
        )
    if sc is None:
        if spec:
            raise ValueError("hardware: sampled sensor or actuator quantities need a control_rate")
        return None
    nominal = np.concatenate([sc.sensor.as_array(), sc.actuator.as_array()])
    if spec and sc.sensor.velocity == "difference":
        rates = sorted(k for k in spec if isinstance(k, str) and k.startswith("noise_qdot_"))
        if rates:
            raise ValueError(
                f'hardware: {rates} must not be sampled with velocity="difference" (the '
                "rates are differenced positions and carry their noise)"
            )
    out = draw_named(
        "hardware", dict(spec or {}), HARDWARE_NAMES, SAMPLED_HARDWARE_NAMES, nominal, n, root
    )
    for name in spec or {}:
        j = HARDWARE_NAMES.index(name)
        lower, strict, what = _rule(name)
        label = f"hardware[{name!r}]"
        s = spec[name]
        if isinstance(s, (tuple, list)) and len(s) == 2:
            low = float(s[0])
            if (low <= lower) if strict else (low < lower):
                op = ">" if strict else ">="
                raise ValueError(
                    f"{label}: {what} must be {op} {lower:g}, so the range needs low {op} "
                    f"{lower:g}, got ({s[0]}, {s[1]})"
                )
        col = out[:, j]
        bad = (col <= lower) if strict else (col < lower)
        if np.any(bad):
            op = ">" if strict else ">="
            raise ValueError(
                f"{label}: {what} must be {op} {lower:g}; {int(np.sum(bad))} sampled value(s) "
                f"are not (min {float(np.min(col)):.6g})"
            )
    out.setflags(write=False)
    return out


def hardware_row_to_sensor_actuator(row: npt.ArrayLike) -> tuple[Sensor, Actuator]:
    """The ``Sensor`` and ``Actuator`` whose arrays make up the 17 values ``row``."""
    r = np.asarray(row, dtype=np.float64)
    if r.shape != (HARDWARE_LEN,):
        raise ValueError(f"hardware row must have shape ({HARDWARE_LEN},), got {r.shape}")
    sensor = Sensor(
        noise_q=tuple(r[0:4].tolist()),
        noise_qdot=tuple(r[4:8].tolist()),
        resolution_q=tuple(r[8:12].tolist()),
        velocity="difference" if r[12] == 1.0 else "measured",
    )
    limit = tuple(float(v) for v in r[13:16])
    return sensor, Actuator(limit=limit, time_constant=float(r[16]))
