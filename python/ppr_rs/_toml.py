"""Strict reading of parsed TOML tables with one-line errors naming the dotted key.

Used by the scenario files (``ppr_rs.scenario``): a :class:`Table` remembers which keys were read
so that the rest can be rejected as unknown, and every problem is a :class:`ScenarioError` whose
message is one line, ``key: problem``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NoReturn

import numpy as np

__all__ = ["MISSING", "ScenarioError", "Table", "number", "pole", "type_name", "vector"]


class ScenarioError(ValueError):
    """A scenario is invalid; ``key`` is the dotted path of the offending entry ('' if none)."""

    def __init__(self, key: str, problem: str, source: str | None = None) -> None:
        self.key = key
        self.problem = problem
        self.source = source
        where = f"{key}: " if key else ""
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}{where}{problem}")


MISSING: Any = object()


def type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "an array"
    if isinstance(value, Mapping):
        return "a table"
    return f"a {type(value).__name__}"


class Table:
    """A mapping being read; remembers the keys used so the rest can be rejected as unknown."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, Mapping):
            raise ScenarioError(path, f"expected a table, got {type_name(data)}")
        for k in data:
            if not isinstance(k, str):
                raise ScenarioError(path, f"keys must be strings, got {k!r}")
        self.data: Mapping[str, Any] = data
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name: str, problem: str) -> NoReturn:
        raise ScenarioError(self.key(name), problem)

    def has(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, default: Any = MISSING) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is MISSING:
                self.fail(name, "required key is missing")
            return default
        return self.data[name]

    def number(self, name: str, default: Any = MISSING, *, positive: bool = False) -> float:
        value = self.get(name, default)
        return number(self.key(name), value, positive=positive)

    def integer(self, name: str, default: Any = MISSING, *, minimum: int = 1) -> int:
        value = self.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(name, f"expected an integer, got {type_name(value)}")
        if value < minimum:
            self.fail(name, f"must be >= {minimum}, got {value}")
        return int(value)

    def string(self, name: str, default: Any = MISSING) -> str:
        value = self.get(name, default)
        if not isinstance(value, str):
            self.fail(name, f"expected a string, got {type_name(value)}")
        return value

    def vector(
        self, name: str, n: int | tuple[int, ...], default: Any = MISSING
    ) -> tuple[float, ...]:
        value = self.get(name, default)
        return vector(self.key(name), value, n)

    def table(self, name: str) -> Table | None:
        value = self.get(name, None)
        if value is None:
            return None
        return Table(value, self.key(name))

    def allow(self, *names: str) -> None:
        """Reject any key not in ``names`` at once (before reporting missing or invalid ones)."""
        unknown = [k for k in self.data if k not in names]
        if unknown:
            allowed = ", ".join(names) or "none"
            raise ScenarioError(self.key(unknown[0]), f"unknown key (allowed here: {allowed})")

    def finish(self) -> None:
        """Reject the keys that were never read."""
        self.allow(*(k for k in self.data if k in self.used))


def number(key: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ScenarioError(key, f"expected a number, got {type_name(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ScenarioError(
            key, f"too large for a float ({len(str(abs(int(value))))} digits)"
        ) from None
    if not math.isfinite(v):
        raise ScenarioError(key, f"must be finite, got {v}")
    if positive and v <= 0.0:
        raise ScenarioError(key, f"must be > 0, got {v:g}")
    return v


def vector(key: str, value: Any, n: int | tuple[int, ...]) -> tuple[float, ...]:
    sizes = (n,) if isinstance(n, int) else n
    want = " or ".join(str(k) for k in sizes)
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(key, f"expected an array of {want} numbers, got {type_name(value)}")
    if len(value) not in sizes:
        raise ScenarioError(key, f"expected {want} numbers, got {len(value)}")
    return tuple(number(f"{key}[{i}]", v) for i, v in enumerate(value))


def pole(key: str, value: Any) -> complex:
    if isinstance(value, str):
        try:
            z = complex(value.replace(" ", ""))
        except ValueError:
            raise ScenarioError(
                key, f"expected a number or a complex string like '-1+2j', got {value!r}"
            ) from None
        if not (math.isfinite(z.real) and math.isfinite(z.imag)):
            raise ScenarioError(key, f"must be finite, got {value!r}")
        return z
    return complex(number(key, value))
