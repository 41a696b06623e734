"""The ``[sampling]``, ``[sensor]`` and ``[actuator]`` tables of a scenario file: digital control.

```toml
[sampling]
control_rate = 100.0     # Hz; 1/(control_rate dt) must be a whole number
control_delay = 1        # whole periods (default 0)
seed = 0                 # sensor-noise seed (default 0)

[sensor]                 # optional; each value one number or four (xB, yB, theta, theta2)
noise_q = [1e-3, 1e-3, 2e-3, 2e-3]
noise_qdot = 0.0
resolution_q = 0.0
velocity = "measured"    # or "difference"

[actuator]               # optional
limit = [5.0, 5.0, 1.0]  # N, N, N·m; one number or three
time_constant = 0.02     # s
```

``[sensor]`` and ``[actuator]`` need ``[sampling]``. Semantics: ``docs/sampled_data.md``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from ._toml import ScenarioError, Table, number, type_name
from .hardware import VELOCITY_MODES, Actuator, Sensor

__all__ = ["DigitalSpec", "parse_digital"]

_SENSOR_KEYS = ("noise_q", "noise_qdot", "resolution_q", "velocity")
_ACTUATOR_KEYS = ("limit", "time_constant")


@dataclasses.dataclass(frozen=True)
class DigitalSpec:
    """Sampled-data settings of a scenario: the keywords of ``simulate`` they stand for."""

    control_rate: float
    control_delay: int = 0
    seed: int = 0
    sensor: Sensor | None = None
    actuator: Actuator | None = None

    def kwargs(self) -> dict[str, Any]:
        """``control_rate, control_delay, sensor, actuator, seed`` for ``simulate``."""
        return {
            "control_rate": self.control_rate,
            "control_delay": self.control_delay,
            "sensor": self.sensor,
            "actuator": self.actuator,
            "seed": self.seed,
        }

    def to_dict(self) -> dict[str, Any]:
        """The tables, as :func:`parse_digital` reads them."""
        out: dict[str, Any] = {
            "sampling": {
                "control_rate": self.control_rate,
                "control_delay": self.control_delay,
                "seed": self.seed,
            }
        }
        if self.sensor is not None:
            s = self.sensor
            out["sensor"] = {
                "noise_q": list(s.noise_q),  # type: ignore[arg-type]
                "noise_qdot": list(s.noise_qdot),  # type: ignore[arg-type]
                "resolution_q": list(s.resolution_q),  # type: ignore[arg-type]
                "velocity": s.velocity,
            }
        if self.actuator is not None:
            a = self.actuator
            out["actuator"] = {
                "limit": [v if math.isfinite(v) else "inf" for v in a.limit],  # type: ignore[union-attr]
                "time_constant": a.time_constant,
            }
        return out


def _channels(tab: Table, name: str, n: int) -> Any:
    value = tab.get(name)
    key = tab.key(name)
    if isinstance(value, list):
        if len(value) not in (1, n):
            raise ScenarioError(key, f"expected one number or {n}, got {len(value)}")
        return tuple(_limit_or_number(f"{key}[{i}]", v) for i, v in enumerate(value))
    return _limit_or_number(key, value)


def _limit_or_number(key: str, value: Any) -> float:
    # TOML has inf; a string "inf" is accepted too for an absent limit.
    if value == "inf":
        return math.inf
    if isinstance(value, float) and math.isinf(value) and value > 0:
        return math.inf
    return number(key, value)


def _build(cls: type, tab: Table, keys: tuple[str, ...], sizes: dict[str, int]) -> Any:
    tab.allow(*keys)
    fields: dict[str, Any] = {}
    for k in keys:
        if not tab.has(k):
            continue
        if k == "velocity":
            v = tab.get(k)
            if not isinstance(v, str) or v not in VELOCITY_MODES:
                tab.fail(k, f"expected one of {', '.join(map(repr, VELOCITY_MODES))}, got {v!r}")
            fields[k] = v
        elif k == "time_constant":
            fields[k] = tab.number(k)
        else:
            fields[k] = _channels(tab, k, sizes[k])
    tab.finish()
    try:
        return cls(**fields)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        field = next((k for k in keys if msg.startswith(k)), "")
        raise ScenarioError(tab.key(field) if field else tab.path, msg) from None


def parse_digital(top: Table) -> DigitalSpec | None:
    """Read the three tables from the top-level table (None without ``[sampling]``)."""
    samp = top.table("sampling")
    sensor_tab = top.table("sensor")
    act_tab = top.table("actuator")
    if samp is None:
        for tab in (sensor_tab, act_tab):
            if tab is not None:
                raise ScenarioError(tab.path, "needs a [sampling] table with control_rate")
        return None
    samp.allow("control_rate", "control_delay", "seed")
    rate = samp.number("control_rate", positive=True)
    delay = samp.integer("control_delay", 0, minimum=0)
    seed_v = samp.get("seed", 0)
    if isinstance(seed_v, bool) or not isinstance(seed_v, int) or not 0 <= seed_v < 2**64:
        samp.fail("seed", f"expected an integer in 0 .. 2**64 - 1, got {type_name(seed_v)}")
    samp.finish()
    sensor = (
        None
        if sensor_tab is None
        else _build(
            Sensor, sensor_tab, _SENSOR_KEYS, {"noise_q": 4, "noise_qdot": 4, "resolution_q": 4}
        )
    )
    actuator = None if act_tab is None else _build(Actuator, act_tab, _ACTUATOR_KEYS, {"limit": 3})
    return DigitalSpec(
        control_rate=rate, control_delay=delay, seed=int(seed_v), sensor=sensor, actuator=actuator
    )
