"""Monte-Carlo sampling: the tables of plants, initial states and disturbances, one row per
sample, drawn from one seed (see ``ppr_rs.monte_carlo`` for the specs accepted).

Each named quantity draws from its own stream, a ``numpy.random.SeedSequence`` derived from the
seed and a stable hash of the quantity's group and name (``"plant.M"``, ``"x0.theta2"``,
``"disturbance.step_T"``), so adding a distribution on one name leaves the draws of every other
name unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_real, real_array
from ._validate import PAPER_X0, STATE_NAMES, check_int
from .control import FlatnessController, PassivityController
from .disturbance import DISTURBANCE_FIELDS, Disturbance
from .params import PARAM_NAMES, RobotParams
from .sim import check_controller

__all__ = [
    "DISTURBANCE_INPUTS",
    "DISTURBANCE_NAMES",
    "MAX_SAMPLES",
    "X0_NAMES",
    "SampleTables",
    "check_samples",
    "disturbance_from_array",
    "draw_named",
    "relative_ranges",
    "sample_inputs",
    "sample_tables",
    "seed_sequence",
    "stream_seed",
]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController
#: What ``plant=`` accepts (see ``ppr_rs.monte_carlo`` for the dict specs).
PlantArg = RobotParams | Mapping[str, Any] | npt.ArrayLike | None
#: What ``x0=`` accepts.
X0Arg = Mapping[str, Any] | npt.ArrayLike | str
#: What ``disturbance=`` accepts.
DisturbanceArg = Disturbance | Mapping[str, Any] | npt.ArrayLike | None

#: Names of the initial-state entries, in ``x0`` column order (the rates spelled as everywhere
#: else in ppr_rs).
X0_NAMES: tuple[str, ...] = STATE_NAMES
#: Former spellings of the rates, refused with a message naming the current one.
_OLD_X0_NAMES: dict[str, str] = {
    "xBdot": "xB_dot",
    "yBdot": "yB_dot",
    "thetadot": "theta_dot",
    "theta2dot": "theta2_dot",
}
_LEGACY_STREAM_NAMES: dict[str, str] = {new: old for old, new in _OLD_X0_NAMES.items()}
#: Disturbed inputs, in the core's row order.
DISTURBANCE_INPUTS: tuple[str, ...] = ("F1", "F2", "T")
#: Names of the 18 disturbance values, in the column order of ``MCResult.disturbance``
#: (``Disturbance.as_array``): ``<field>_<input>``, inputs outer, fields inner.
DISTURBANCE_NAMES: tuple[str, ...] = tuple(
    f"{field}_{inp}" for inp in DISTURBANCE_INPUTS for field in DISTURBANCE_FIELDS
)
#: Largest ``n`` one ``monte_carlo`` call accepts: the sampled tables and the metrics alone take
#: about 0.3 kB per sample (30 GB at this cap).
MAX_SAMPLES = 100_000_000
# Tag mixed into every stream's spawn key, so these streams never coincide with a user's own
# ``SeedSequence(seed).spawn(k)`` children.
_STREAM_TAG = 0x5050_525F_4D43  # "PPR_MC"


@dataclasses.dataclass(frozen=True, eq=False)
class SampleTables:
    """The samples a run integrates, one row each (arrays read-only).

    Attributes
    ----------
    plant : ndarray, shape (n, 5)
        Plant parameters ``M [kg], m [kg], l [m], I [kg·m²], K [N·m/rad]``.
    x0 : ndarray, shape (n, 8)
        Initial states (columns ``X0_NAMES``).
    disturbance : ndarray, shape (n, 18), or None
        Disturbance parameters (columns ``DISTURBANCE_NAMES``), None when undisturbed.
    hardware : ndarray, shape (n, 17), or None
        Sensor and actuator of each sample in sampled-data mode (columns
        ``ppr_rs.monte_carlo.HARDWARE_NAMES``), None in continuous mode.
    first : int
        Global index of the first row (keys the rows' sensor noise streams).
    gains : ndarray, shape (n, 7) or (n, 12), or None
        Each sample's controller gains packed as ``controller.gains()`` (``lam`` then ``kv``, or
        ``beta`` row-major), None when every sample runs the controller's own gains.
    noise_index : ndarray of uint64, shape (n,), or None
        Each sample's sensor noise stream in sampled-data mode, None for the global sample
        index (``first`` plus the row).
    """

    plant: FloatArray
    x0: FloatArray
    disturbance: FloatArray | None
    hardware: FloatArray | None = None
    first: int = 0
    gains: FloatArray | None = None
    noise_index: npt.NDArray[np.uint64] | None = None

    def __len__(self) -> int:
        return int(self.plant.shape[0])

    def rows(self, a: int, b: int) -> SampleTables:
        """Samples ``a`` to ``b - 1`` (views, no copy); ``first`` becomes their global index."""
        d = None if self.disturbance is None else self.disturbance[a:b]
        hw = None if self.hardware is None else self.hardware[a:b]
        g = None if self.gains is None else self.gains[a:b]
        ix = None if self.noise_index is None else self.noise_index[a:b]
        return SampleTables(self.plant[a:b], self.x0[a:b], d, hw, self.first + a, g, ix)

    def freeze(self) -> SampleTables:
        """The same tables, made read-only."""
        opt = (self.disturbance, self.hardware, self.gains, self.noise_index)
        extra = tuple(a for a in opt if a is not None)
        for arr in (self.plant, self.x0, *extra):
            arr.setflags(write=False)
        return self


def disturbance_from_array(values: npt.ArrayLike) -> Disturbance:
    """The ``Disturbance`` whose ``as_array()`` is ``values`` (18 numbers, see
    ``DISTURBANCE_NAMES``)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (18,):
        raise ValueError(f"disturbance values must have shape (18,), got {arr.shape}")
    tab = arr.reshape(3, 6)  # [input][field]
    fields: dict[str, Any] = {
        f: tuple(tab[:, j].tolist()) for j, f in enumerate(DISTURBANCE_FIELDS)
    }
    return Disturbance(**fields)


def relative_ranges(
    nominal: RobotParams, fraction: float, names: Sequence[str] = PARAM_NAMES
) -> dict[str, tuple[float, float]]:
    """Uniform ranges ``nominal * (1 ± fraction)`` for the plant parameters ``names``.

    Parameters
    ----------
    nominal : RobotParams
        Centre of each range.
    fraction : float
        Relative half-width, in ``[0, 1)`` (``0.2`` for ±20 %).
    names : sequence of str
        Parameters to perturb, among ``M, m, l, I, K``.

    Returns
    -------
    dict
        ``{name: (low, high)}``, ready for ``monte_carlo(plant=...)``.
    """
    if not isinstance(nominal, RobotParams):
        raise TypeError(f"nominal must be a RobotParams, got {type(nominal).__name__}")
    f = check_real("fraction", fraction)
    if not (math.isfinite(f) and 0.0 <= f < 1.0):
        raise ValueError(f"fraction must be in [0, 1), got {f}")
    unknown = sorted(set(names) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"unknown parameter name(s) {unknown}; expected among {list(PARAM_NAMES)}")
    return {k: (getattr(nominal, k) * (1.0 - f), getattr(nominal, k) * (1.0 + f)) for k in names}


def check_samples(n: Any) -> int:
    """``n`` as a number of samples in ``1..=MAX_SAMPLES``, or raise naming ``n``."""
    nn = check_int("n", n, 1)
    if nn > MAX_SAMPLES:
        raise ValueError(
            f"n must be <= {MAX_SAMPLES:,} (got {nn:,}): the sampled tables and metrics alone "
            f"would take about {nn * 320 / 1e9:.3g} GB (40 values per sample: plant 5, x0 8, "
            "disturbance 18, metrics 9; more with hardware or gains); run them in several calls"
        )
    return nn


def seed_sequence(seed: Any) -> tuple[np.random.SeedSequence, int | np.random.SeedSequence]:
    """The root ``SeedSequence`` of ``seed`` and the value to record as ``MCResult.seed``."""
    if seed is None:
        ss = np.random.SeedSequence()
        assert isinstance(ss.entropy, int)
        return ss, ss.entropy
    if isinstance(seed, np.random.SeedSequence):
        return seed, seed
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        kind = f"the class {seed.__name__}" if isinstance(seed, type) else type(seed).__name__
        raise TypeError(
            f"seed must be a non-negative int, a numpy.random.SeedSequence or None, got {kind}"
        )
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {int(seed)}")
    return np.random.SeedSequence(int(seed)), int(seed)


def _stream_key(group: str, name: str) -> str:
    """The key of a quantity's stream. The rates keep the key of their former spelling
    (``"x0.thetadot"``), so a seed draws the same samples as before they were renamed."""
    if group == "x0":
        name = _LEGACY_STREAM_NAMES.get(name, name)
    return f"{group}.{name}"


def stream_seed(root: np.random.SeedSequence, key: str) -> np.random.SeedSequence:
    """The ``SeedSequence`` of stream ``key``: ``root``'s entropy with the spawn key extended by
    a tag and the 64-bit BLAKE2b hash of ``key`` (a function of seed and key only)."""
    digest = hashlib.blake2b(key.encode("utf-8"), digest_size=8).digest()
    h = int.from_bytes(digest, "little")
    return np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, _STREAM_TAG, h))


def _stream(root: np.random.SeedSequence, key: str) -> np.random.Generator:
    """The generator of quantity ``key`` (``"plant.M"``, ...): a function of seed and name only."""
    return np.random.Generator(np.random.PCG64(stream_seed(root, key)))


def _is_frozen_scipy(spec: Any) -> bool:
    """A frozen ``scipy.stats`` distribution (classic ``rv_frozen`` or the newer classes)."""
    mod = type(spec).__module__
    if not mod.startswith("scipy.stats"):
        return False
    try:
        import scipy.stats as st
    except ImportError:  # pragma: no cover - scipy objects imply scipy
        return False
    if isinstance(getattr(spec, "dist", None), (st.rv_continuous, st.rv_discrete)):
        return callable(getattr(spec, "rvs", None))
    if isinstance(spec, (st.rv_continuous, st.rv_discrete)):
        return False  # the unfrozen family, e.g. scipy.stats.norm
    return callable(getattr(spec, "sample", None)) and callable(getattr(spec, "cdf", None))


def _is_unfrozen_scipy(spec: Any) -> bool:
    if not type(spec).__module__.startswith("scipy.stats"):
        return False
    import scipy.stats as st

    return isinstance(spec, (st.rv_continuous, st.rv_discrete)) and not hasattr(spec, "dist")


def _draw(
    label: str,
    spec: Any,
    n: int,
    rng: Callable[[], np.random.Generator],
    positive: bool,
) -> FloatArray:
    """``n`` values for the quantity ``label`` (e.g. ``"plant['M']"``) from ``spec``."""
    kinds = (
        "a (low, high) range, a frozen scipy.stats distribution (e.g. scipy.stats.norm(5, 0.1)), "
        f"a number or an array of shape ({n},)"
    )
    if isinstance(spec, (bool, np.bool_, str, bytes, type)) or spec is None:
        kind = f"the class {spec.__name__}" if isinstance(spec, type) else type(spec).__name__
        raise TypeError(f"{label} must be {kinds}; got {kind}")
    if isinstance(spec, (int, float, np.integer, np.floating)):
        v = check_real(label, spec)
        if not math.isfinite(v):
            raise ValueError(f"{label} must be finite, got {v}")
        if positive and v <= 0:
            raise ValueError(f"{label} must be > 0, got {v}")
        return np.full(n, v)
    if isinstance(spec, np.ndarray):
        if spec.shape != (n,):
            raise ValueError(
                f"{label}: an array of values must have shape ({n},), got {spec.shape}"
            )
        arr = real_array(label, spec, (n,), finite=False, what=f"{n} real numbers")
        _check_values(label, arr, positive, "the array has")
        return arr
    if isinstance(spec, (tuple, list)):
        if len(spec) != 2:
            raise ValueError(f"{label}: a range must be (low, high), got {len(spec)} values")
        low = check_real(f"{label} low", spec[0])
        high = check_real(f"{label} high", spec[1])
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"{label}: range bounds must be finite, got ({low}, {high})")
        if low > high:
            raise ValueError(f"{label}: range must have low <= high, got ({low}, {high})")
        if positive and low <= 0:
            raise ValueError(
                f"{label}: plant parameters must stay > 0, so the range needs low > 0, "
                f"got ({low}, {high})"
            )
        return rng().uniform(low, high, n)
    if _is_frozen_scipy(spec):
        try:
            if hasattr(spec, "rvs"):
                raw = spec.rvs(size=n, random_state=rng())
            else:
                raw = spec.sample(shape=n, rng=rng())
        except Exception as exc:  # a distribution whose sampling fails: the input is at fault
            raise ValueError(f"{label}: sampling the distribution failed: {exc}") from exc
        arr = np.asarray(raw, dtype=np.float64).reshape(-1)
        if arr.shape != (n,):
            raise ValueError(
                f"{label}: the distribution must be univariate (got {arr.size} values for n={n})"
            )
        _check_values(label, arr, positive, "the distribution produced")
        return arr
    if _is_unfrozen_scipy(spec):
        raise TypeError(
            f"{label}: {getattr(spec, 'name', 'the distribution')} is not frozen; give its "
            "parameters, e.g. scipy.stats.norm(loc, scale)"
        )
    raise TypeError(f"{label} must be {kinds}; got {type(spec).__name__}")


def _check_values(label: str, arr: FloatArray, positive: bool, what: str) -> None:
    bad = ~np.isfinite(arr)
    if np.any(bad):
        raise ValueError(f"{label}: {what} {int(np.sum(bad))} non-finite value(s)")
    if positive:
        nonpos = arr <= 0
        if np.any(nonpos):
            raise ValueError(
                f"{label}: {what} {int(np.sum(nonpos))} value(s) <= 0 "
                f"(min {float(np.min(arr)):.6g}); "
                "plant parameters must be > 0 (use a distribution with positive support, e.g. "
                "scipy.stats.truncnorm or a (low, high) range)"
            )


def _sample_named(
    arg: str,
    spec: Mapping[Any, Any],
    names: tuple[str, ...],
    nominal: FloatArray,
    n: int,
    root: np.random.SeedSequence,
    positive: bool,
) -> FloatArray:
    bad_keys = [k for k in spec if not isinstance(k, str)]
    if bad_keys:
        raise TypeError(f"{arg}: names must be strings, got {bad_keys!r}")
    old = sorted(k for k in spec if k in _OLD_X0_NAMES and k not in names)
    if arg == "x0" and old:
        hints = ", ".join(f"{k!r} is now spelled {_OLD_X0_NAMES[k]!r}" for k in old)
        raise ValueError(f"x0: {hints}")
    unknown = sorted(set(spec) - set(names))
    if unknown:
        raise ValueError(f"{arg}: unknown name(s) {unknown}; expected among {list(names)}")
    out = np.tile(nominal, (n, 1))
    for j, name in enumerate(names):
        if name in spec:
            out[:, j] = _draw(
                f"{arg}[{name!r}]",
                spec[name],
                n,
                lambda name=name: _stream(root, _stream_key(arg, name)),  # type: ignore[misc]
                positive,
            )
    return out


def draw_named(
    arg: str,
    spec: Mapping[Any, Any],
    names: tuple[str, ...],
    allowed: tuple[str, ...],
    nominal: FloatArray,
    n: int,
    root: np.random.SeedSequence,
) -> FloatArray:
    """An ``(n, len(names))`` table: ``nominal`` in every row, the columns named in ``spec``
    (among ``allowed``) drawn from their own streams ``"<arg>.<name>"`` of ``root``."""
    bad_keys = [k for k in spec if not isinstance(k, str)]
    if bad_keys:
        raise TypeError(f"{arg}: names must be strings, got {bad_keys!r}")
    unknown = sorted(set(spec) - set(allowed))
    if unknown:
        raise ValueError(f"{arg}: unknown name(s) {unknown}; expected among {list(allowed)}")
    return _sample_named(arg, spec, names, nominal, n, root, False)


def _as_table(arg: str, value: Any, width: int, n: int, what: str) -> FloatArray:
    """A fixed row ``(width,)`` tiled to ``(n, width)``, or an ``(n, width)`` array as given."""
    arr = real_array(arg, value, finite=False, what=what)
    if arr.shape == (width,):
        arr = np.tile(arr, (n, 1))
    elif arr.shape != (n, width):
        raise ValueError(
            f"{arg} must be {what}: shape ({width},) or ({n}, {width}) for n={n}, got {arr.shape}"
        )
    bad = ~np.isfinite(arr)
    if np.any(bad):
        rows = np.flatnonzero(np.any(bad, axis=1))
        raise ValueError(f"{arg} must be finite; sample(s) {rows[:5].tolist()} are not")
    return np.ascontiguousarray(arr)


def _plant_table(
    plant: Any, nominal: RobotParams, n: int, root: np.random.SeedSequence
) -> FloatArray:
    what = "a RobotParams, 5 values (M, m, l, I, K), an (n, 5) array or a dict of distributions"
    if plant is None:
        return np.tile(nominal.as_array(), (n, 1))
    if isinstance(plant, RobotParams):
        return np.tile(plant.as_array(), (n, 1))
    if isinstance(plant, Mapping):
        return _sample_named("plant", plant, PARAM_NAMES, nominal.as_array(), n, root, True)
    if isinstance(plant, (str, bytes)):
        raise TypeError(f"plant must be {what}; got {type(plant).__name__}")
    arr = _as_table("plant", plant, 5, n, what)
    nonpos = arr <= 0
    if np.any(nonpos):
        rows = np.flatnonzero(np.any(nonpos, axis=1))
        raise ValueError(f"plant parameters must be > 0; sample(s) {rows[:5].tolist()} are not")
    return arr


def _x0_table(x0: Any, n: int, root: np.random.SeedSequence, controller: Controller) -> FloatArray:
    what = '"matched", 8 values, an (n, 8) array or a dict of distributions'
    if isinstance(x0, str) and x0 == "matched":
        from .flatness import matched_state

        return np.tile(matched_state(controller.traj, controller.params, 0.0), (n, 1))
    if isinstance(x0, Mapping):
        return _sample_named("x0", x0, X0_NAMES, np.array(PAPER_X0), n, root, False)
    if isinstance(x0, (str, bytes)):
        raise TypeError(f"x0 must be {what}; got {type(x0).__name__} {x0!r}")
    return _as_table("x0", x0, 8, n, what)


def _disturbance_table(disturbance: Any, n: int, root: np.random.SeedSequence) -> FloatArray | None:
    what = "None, a Disturbance, 18 values, an (n, 18) array or a dict of distributions"
    if disturbance is None:
        return None
    if isinstance(disturbance, Disturbance):
        return np.tile(disturbance.as_array(), (n, 1))
    if isinstance(disturbance, Mapping):
        return _sample_named(
            "disturbance", disturbance, DISTURBANCE_NAMES, np.zeros(18), n, root, False
        )
    if isinstance(disturbance, (str, bytes)):
        raise TypeError(f"disturbance must be {what}; got {type(disturbance).__name__}")
    return _as_table("disturbance", disturbance, 18, n, what)


def sample_tables(
    controller: Controller,
    n: int,
    root: np.random.SeedSequence,
    plant: Any,
    x0: Any,
    disturbance: Any,
) -> SampleTables:
    """The checked, read-only tables of ``n`` samples drawn from ``root``."""
    return SampleTables(
        _plant_table(plant, controller.params, n, root),
        _x0_table(x0, n, root, controller),
        _disturbance_table(disturbance, n, root),
    ).freeze()


def sample_inputs(
    controller: Controller,
    n: int,
    seed: int | np.random.SeedSequence = 0,
    plant: PlantArg = None,
    x0: X0Arg = PAPER_X0,
    disturbance: DisturbanceArg = None,
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """The samples ``monte_carlo`` would integrate, without integrating them.

    Parameters
    ----------
    controller, n, seed, plant, x0, disturbance
        As for ``monte_carlo``; the same arguments give the same arrays.

    Returns
    -------
    plant : ndarray, shape (n, 5)
    x0 : ndarray, shape (n, 8)
    disturbance : ndarray, shape (n, 18), or None
    """
    check_controller(controller)
    nn = check_samples(n)
    root, _ = seed_sequence(seed)
    tables = sample_tables(controller, nn, root, plant, x0, disturbance)
    return tables.plant, tables.x0, tables.disturbance
