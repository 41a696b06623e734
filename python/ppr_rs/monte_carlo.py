"""Monte-Carlo runs of the closed loop: sampled plants, initial states and input disturbances.

``monte_carlo(controller, n, seed, plant=..., x0=..., disturbance=...)`` draws ``n`` samples in
Python from one seed, then integrates every sample with the Rust batch runner (rayon, GIL
released, metrics accumulated on every RK4 step in constant memory), locally in chunks or on any
``concurrent.futures.Executor`` (a Dask ``Client.get_executor()`` included). The controller
keeps its nominal parameters: sampled plants model the mismatch.

Sampling
--------
``plant``, ``x0`` and ``disturbance`` each accept a fixed value, an array with one row per
sample, or a dict from a name to a *spec*. A spec is

* a ``(low, high)`` tuple or list: uniform on ``[low, high)`` (``low == high`` gives a constant);
* a frozen ``scipy.stats`` distribution, e.g. ``scipy.stats.norm(5.0, 0.1)`` or
  ``scipy.stats.Uniform(a=4, b=6)``;
* a real number: a fixed value;
* a NumPy array of shape ``(n,)``: the values themselves, one per sample.

Names not in the dict keep their nominal values: the controller's ``params`` for the plant
(``M, m, l, I, K``), ``PAPER_X0`` for the initial state (``xB, yB, theta, theta2, xBdot, yBdot,
thetadot, theta2dot``) and zero for the disturbance (names ``<field>_<input>`` with ``field`` in
``constant, step, step_time, sin_amp, sin_freq, sin_phase`` and ``input`` in ``F1, F2, T``,
e.g. ``"constant_F1"``, ``"step_T"``, ``"step_time_T"``, ``"sin_amp_F2"``, ``"sin_freq_F2"``;
see ``DISTURBANCE_NAMES``).

Each named quantity draws from its own stream, a ``numpy.random.SeedSequence`` derived from the
seed and a stable hash of the quantity's group and name (``"plant.M"``, ``"x0.theta2"``,
``"disturbance.step_T"``). So adding a distribution on one name leaves the draws of every other
name unchanged, and two controllers run with the same seed and the same specs see the same
samples (common random numbers). Uniform ranges draw ``low + (high - low) U`` from the same
``U``, so the same seed gives the same quantiles at every range width. The drawn values are
returned (``MCResult.plant``, ``.x0``, ``.disturbance``): passing them back as arrays reruns
exactly the same samples even under other numpy or scipy versions, whose generators are not
promised to stay bitwise stable.

Reproducibility
---------------
Every sample is integrated alone by the same compiled code, so the same seed gives bitwise
identical results whatever ``threads``, ``chunk_size`` or ``executor`` (on workers running the
same build of the extension on the same platform).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import hashlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from ._checks import check_real
from ._validate import PAPER_X0, STATE_BOUND, check_int, horizon
from .control import FlatnessController, PassivityController
from .disturbance import DISTURBANCE_FIELDS, Disturbance
from .metrics import METRIC_NAMES
from .params import PARAM_NAMES, RobotParams
from .sim import check_controller, core_array, core_controller

__all__ = [
    "DISTURBANCE_INPUTS",
    "DISTURBANCE_NAMES",
    "MAX_RECORD_VALUES",
    "X0_NAMES",
    "MCResult",
    "Trajectories",
    "disturbance_from_array",
    "monte_carlo",
    "relative_ranges",
    "run_chunk",
    "sample_inputs",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Controller = PassivityController | FlatnessController
#: What ``plant=`` accepts (see the module docstring for the dict specs).
PlantArg = RobotParams | Mapping[str, Any] | npt.ArrayLike | None
#: What ``x0=`` accepts.
X0Arg = Mapping[str, Any] | npt.ArrayLike
#: What ``disturbance=`` accepts.
DisturbanceArg = Disturbance | Mapping[str, Any] | npt.ArrayLike | None

#: Names of the initial-state entries, in ``x0`` column order.
X0_NAMES: tuple[str, ...] = (
    "xB",
    "yB",
    "theta",
    "theta2",
    "xBdot",
    "yBdot",
    "thetadot",
    "theta2dot",
)
#: Disturbed inputs, in the core's row order.
DISTURBANCE_INPUTS: tuple[str, ...] = ("F1", "F2", "T")
#: Names of the 18 disturbance values, in the column order of ``MCResult.disturbance``
#: (``Disturbance.as_array``): ``<field>_<input>``, inputs outer, fields inner.
DISTURBANCE_NAMES: tuple[str, ...] = tuple(
    f"{field}_{inp}" for inp in DISTURBANCE_INPUTS for field in DISTURBANCE_FIELDS
)

#: Metrics that are real-valued (``diverged`` is bool, ``t_diverged`` only set when diverged).
VALUE_METRICS: tuple[str, ...] = METRIC_NAMES[:6]

# Wall time of one RK4 step of one sample on one thread [s] (about 0.3 µs measured for both
# controllers, with a margin); only used to size the first chunk and to decide on a progress bar.
_STEP_COST_S = 4.0e-7
# Target wall time of one local chunk [s]: Ctrl-C is handled between chunks.
_LOCAL_CHUNK_S = 0.25
# Target single-thread work per executor task [s], and the number of tasks to aim for at least.
_TASK_S = 1.0
_MIN_TASKS = 16
# Samples the core's batch kernel integrates together (SIMD lanes); chunks are sized in
# multiples of it. Results do not depend on it.
_LANES = 4
#: Largest ``threads`` accepted (more threads than cores only adds overhead).
MAX_THREADS = 1024
#: Largest number of recorded values one ``monte_carlo(record_every=...)`` call may hold
#: (about 2 GB); the core enforces the same cap per call.
MAX_RECORD_VALUES = 250_000_000
_MAX_CHUNK = 1 << 14  # bounds the core's per-call copies (about 0.5 kB per sample)
# Tag mixed into every stream's spawn key, so these streams never coincide with a user's own
# ``SeedSequence(seed).spawn(k)`` children.
_STREAM_TAG = 0x5050_525F_4D43  # "PPR_MC"


# ----------------------------------------------------------------------------- results


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectories:
    """Decimated closed-loop trajectories of every sample (``monte_carlo(record_every=...)``).

    Attributes
    ----------
    t : ndarray, shape (n_rec,)
        Times [s], ``t[r] = r * record_every * dt``.
    q, qdot : ndarray, shape (n, n_rec, 4)
        Coordinates ``xB [m], yB [m], theta [rad], theta2 [rad]`` and their rates per sample;
        NaN after a sample diverged.
    u : ndarray, shape (n, n_rec, 3)
        Inputs ``F1 [N], F2 [N], T [N·m]`` commanded by the controller.
    q_ref : ndarray, shape (n_rec, 4)
        The controller's desired ``q`` (the same for every sample).
    """

    t: FloatArray
    q: FloatArray
    qdot: FloatArray
    u: FloatArray
    q_ref: FloatArray

    @property
    def flat_error(self) -> FloatArray:
        """Flat-output error ``(xB - xB*, yB - yB*, theta2 - theta2*)``, shape (n, n_rec, 3)."""
        out: FloatArray = self.q[:, :, [0, 1, 3]] - self.q_ref[None, :, [0, 1, 3]]
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class MCResult:
    """The outcome of ``monte_carlo``.

    Attributes
    ----------
    metrics : dict of str to ndarray, each shape (n,)
        ``rms_error``, ``max_error``, ``final_error`` (flat-output error norm, m and rad
        combined), ``effort_l2`` [sqrt(∫|u|² dt)], ``effort_peak`` [N or N·m],
        ``max_deflection`` [rad], ``diverged`` (bool) and ``t_diverged`` [s, NaN when the sample
        did not diverge]. The real-valued metrics are NaN for diverged samples.
    plant : ndarray, shape (n, 5)
        Sampled plant parameters ``M [kg], m [kg], l [m], I [kg·m²], K [N·m/rad]``.
    x0 : ndarray, shape (n, 8)
        Sampled initial states ``(xB, yB, theta, theta2, xBdot, yBdot, thetadot, theta2dot)``.
    disturbance : ndarray, shape (n, 18), or None
        Sampled disturbance parameters (columns ``DISTURBANCE_NAMES``), None when undisturbed.
    seed : int or numpy.random.SeedSequence
        The seed the samples were drawn from (the drawn entropy when ``seed=None`` was given).
    n : int
        Number of samples.
    controller : str
        ``"pbc"`` or ``"flatness"``.
    t_final, dt : float
        Horizon and RK4 step [s]; ``n_steps`` steps were taken.
    n_steps : int
        RK4 steps per sample.
    state_bound : float
        Divergence bound on the state entries.
    wall_time : float
        Wall-clock time of the integration [s].
    trajectories : Trajectories or None
        Decimated trajectories when ``record_every`` was given.
    """

    metrics: dict[str, npt.NDArray[Any]]
    plant: FloatArray
    x0: FloatArray
    disturbance: FloatArray | None
    seed: int | np.random.SeedSequence
    n: int
    controller: str
    t_final: float
    dt: float
    n_steps: int
    state_bound: float
    wall_time: float = float("nan")
    trajectories: Trajectories | None = None

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return (
            f"MCResult(controller={self.controller!r}, n={self.n}, seed={self.seed!r}, "
            f"t_final={self.t_final}, dt={self.dt}, divergence_rate={self.divergence_rate:.4g})"
        )

    @property
    def diverged(self) -> BoolArray:
        """Per-sample divergence flags, shape (n,)."""
        return self.metrics["diverged"]

    @property
    def divergence_rate(self) -> float:
        """Fraction of samples that diverged."""
        return float(np.mean(self.diverged))

    def summary(self, quantiles: Sequence[float] = (0.05, 0.25, 0.5, 0.75, 0.95)) -> dict[str, Any]:
        """Distribution of each metric over the samples that did not diverge.

        Parameters
        ----------
        quantiles : sequence of float in [0, 1]
            Quantiles to report; key ``"p<100 q>"`` (``"p5"``, ``"p50"``, ``"p2.5"``, ...).

        Returns
        -------
        dict
            ``n``, ``n_diverged``, ``divergence_rate``, ``metrics`` (for each real-valued metric a
            dict with ``count``, ``mean``, ``std``, ``min``, the quantiles and ``max``; NaN when
            every sample diverged) and ``t_diverged`` (``count``, ``min``, ``median``, ``max``
            over the diverged samples).
        """
        qs = _check_quantiles(quantiles)
        ok = ~self.diverged
        out_metrics: dict[str, dict[str, float]] = {}
        for name in VALUE_METRICS:
            v = self.metrics[name][ok]
            v = v[np.isfinite(v)]
            row: dict[str, float] = {"count": float(v.size)}
            if v.size:
                row["mean"] = float(np.mean(v))
                row["std"] = float(np.std(v))
                row["min"] = float(np.min(v))
                for q, val in zip(qs, np.quantile(v, qs), strict=True):
                    row[_qkey(q)] = float(val)
                row["max"] = float(np.max(v))
            else:
                for key in ("mean", "std", "min", *(_qkey(q) for q in qs), "max"):
                    row[key] = float("nan")
            out_metrics[name] = row
        td = self.metrics["t_diverged"][self.diverged]
        return {
            "n": self.n,
            "n_diverged": int(np.sum(self.diverged)),
            "divergence_rate": self.divergence_rate,
            "metrics": out_metrics,
            "t_diverged": {
                "count": int(td.size),
                "min": float(np.min(td)) if td.size else float("nan"),
                "median": float(np.median(td)) if td.size else float("nan"),
                "max": float(np.max(td)) if td.size else float("nan"),
            },
        }

    def summary_table(self, quantiles: Sequence[float] = (0.05, 0.5, 0.95)) -> str:
        """``summary`` as a Markdown table (one row per metric)."""
        s = self.summary(quantiles)
        keys = ["mean", *(_qkey(q) for q in _check_quantiles(quantiles))]
        lines = [
            "| metric | " + " | ".join(keys) + " |",
            "|---|" + "---:|" * len(keys),
        ]
        for name, row in s["metrics"].items():
            lines.append(f"| {name} | " + " | ".join(f"{row[k]:.4g}" for k in keys) + " |")
        lines.append(
            f"\n{s['n_diverged']} of {s['n']} samples diverged "
            f"({100.0 * s['divergence_rate']:.3g} %)."
        )
        return "\n".join(lines)

    def sample_kwargs(self, i: int) -> dict[str, Any]:
        """Arguments reproducing sample ``i`` with ``ppr_rs.simulate``.

        ``simulate(controller, **mc.sample_kwargs(i), t_final=mc.t_final, dt=mc.dt)`` integrates
        the same plant, initial state and disturbance (pass ``state_bound=mc.state_bound`` too
        when it is not the default).
        """
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"i must be an int, got {type(i).__name__}")
        if not -self.n <= int(i) < self.n:
            raise IndexError(f"sample index {i} out of range for n={self.n}")
        dist = None if self.disturbance is None else disturbance_from_array(self.disturbance[i])
        return {
            "plant": RobotParams.from_array(self.plant[i]),
            "x0": self.x0[i].copy(),
            "disturbance": dist,
        }

    def to_dataframe(self) -> Any:
        """A ``pandas.DataFrame`` with one row per sample: metrics, plant, x0 (and disturbance)."""
        import pandas as pd

        cols: dict[str, Any] = dict(self.metrics)
        cols.update({f"plant_{k}": self.plant[:, j] for j, k in enumerate(PARAM_NAMES)})
        cols.update({f"x0_{k}": self.x0[:, j] for j, k in enumerate(X0_NAMES)})
        if self.disturbance is not None:
            cols.update({f"d_{k}": self.disturbance[:, j] for j, k in enumerate(DISTURBANCE_NAMES)})
        return pd.DataFrame(cols)


def _qkey(q: float) -> str:
    return f"p{100.0 * q:g}"


def _check_quantiles(quantiles: Sequence[float]) -> list[float]:
    try:
        qs = [float(q) for q in quantiles]
    except (TypeError, ValueError) as exc:
        raise TypeError("quantiles must be a sequence of numbers in [0, 1]") from exc
    if not all(0.0 <= q <= 1.0 for q in qs):
        raise ValueError(f"quantiles must lie in [0, 1], got {qs}")
    return qs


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


# ----------------------------------------------------------------------------- validation


def _seed_sequence(seed: Any) -> tuple[np.random.SeedSequence, int | np.random.SeedSequence]:
    if seed is None:
        ss = np.random.SeedSequence()
        assert isinstance(ss.entropy, int)
        return ss, ss.entropy
    if isinstance(seed, np.random.SeedSequence):
        return seed, seed
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(
            f"seed must be a non-negative int, a numpy.random.SeedSequence or None, "
            f"got {type(seed).__name__}"
        )
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {int(seed)}")
    return np.random.SeedSequence(int(seed)), int(seed)


def _stream(root: np.random.SeedSequence, key: str) -> np.random.Generator:
    """The generator of quantity ``key`` (``"plant.M"``, ...): a function of seed and name only."""
    digest = hashlib.blake2b(key.encode("utf-8"), digest_size=8).digest()
    h = int.from_bytes(digest, "little")
    ss = np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, _STREAM_TAG, h))
    return np.random.Generator(np.random.PCG64(ss))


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
    if isinstance(spec, (bool, np.bool_, str, bytes)):
        raise TypeError(f"{label} must be {kinds}; got {type(spec).__name__}")
    if isinstance(spec, (int, float, np.integer, np.floating)):
        v = float(spec)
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
        try:
            arr = spec.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{label}: array values must be real numbers") from exc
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
                lambda name=name: _stream(root, f"{arg}.{name}"),  # type: ignore[misc]
                positive,
            )
    return out


def _as_table(arg: str, value: Any, width: int, n: int, what: str) -> FloatArray:
    """A fixed row ``(width,)`` tiled to ``(n, width)``, or an ``(n, width)`` array as given."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{arg} must be {what}; got {type(value).__name__}") from exc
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


def _x0_table(x0: Any, n: int, root: np.random.SeedSequence) -> FloatArray:
    what = "8 values, an (n, 8) array or a dict of distributions"
    if isinstance(x0, Mapping):
        return _sample_named("x0", x0, X0_NAMES, np.array(PAPER_X0), n, root, False)
    if isinstance(x0, (str, bytes)):
        raise TypeError(f"x0 must be {what}; got {type(x0).__name__}")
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
    nn = check_int("n", n, 1)
    root, _ = _seed_sequence(seed)
    return (
        _plant_table(plant, controller.params, nn, root),
        _x0_table(x0, nn, root),
        _disturbance_table(disturbance, nn, root),
    )


# ----------------------------------------------------------------------------- running


def run_chunk(
    controller: Controller,
    plant: FloatArray,
    x0: FloatArray,
    disturbance: FloatArray | None,
    dt: float,
    n_steps: int,
    state_bound: float,
    threads: int = 1,
    record_every: int | None = None,
) -> Any:
    """Integrate one chunk of samples with the Rust batch runner (picklable: executor tasks).

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law (pickled to workers without its compiled core, rebuilt there).
    plant : ndarray, shape (k, 5)
        Plant parameters per sample.
    x0 : ndarray, shape (k, 8)
        Initial states.
    disturbance : ndarray, shape (k, 18), or None
        Disturbance parameters.
    dt : float
        RK4 step [s].
    n_steps : int
        Number of steps.
    state_bound : float
        Divergence bound.
    threads : int
        Rayon threads for this chunk.
    record_every : int, optional
        Also keep every ``record_every``-th point of each trajectory.

    Returns
    -------
    ndarray, shape (k, 8), or dict
        Metrics in ``ppr_rs.metrics.METRIC_NAMES`` order (``diverged`` as 0.0 / 1.0); with
        ``record_every``, a dict with those ``metrics`` and the arrays ``t (n_rec,)``,
        ``q (k, n_rec, 4)``, ``qdot (k, n_rec, 4)``, ``u (k, n_rec, 3)``, ``q_ref (n_rec, 4)``.
    """
    core = core_controller(controller)
    dist = None if disturbance is None else core_array(disturbance)
    if record_every is not None:
        rec: dict[str, Any] = core.batch_record(
            core_array(plant),
            core_array(x0),
            float(dt),
            int(n_steps),
            float(state_bound),
            int(threads),
            int(record_every),
            dist,
        )
        return rec
    out = core.batch(
        core_array(plant),
        core_array(x0),
        float(dt),
        int(n_steps),
        float(state_bound),
        int(threads),
        dist,
    )
    return np.asarray(out, dtype=np.float64)


class _Progress(Protocol):
    def update(self, n: int) -> Any: ...

    def close(self) -> Any: ...


class _NoProgress:
    def update(self, n: int) -> None:
        return None

    def close(self) -> None:
        return None


@contextmanager
def _progress_bar(enabled: bool, total: int, desc: str) -> Iterator[_Progress]:
    bar: _Progress = _NoProgress()
    if enabled:
        try:
            from tqdm.auto import tqdm
        except ImportError as exc:  # pragma: no cover - tqdm is in the mc extra
            raise ImportError("progress=True needs tqdm (pip install 'ppr_rs[mc]')") from exc
        bar = tqdm(total=total, desc=desc, unit="traj", file=sys.stderr, dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()


class _Sink:
    """Where chunk results go: metrics (metric-major) and, when recording, trajectories."""

    def __init__(self, n: int, n_rec: int | None) -> None:
        # Metric-major, so that each metric is a contiguous row: no copy when splitting.
        self.metrics = np.empty((len(METRIC_NAMES), n), dtype=np.float64)
        self.n_rec = n_rec
        self.traj: dict[str, FloatArray] = {}
        if n_rec is not None:
            self.traj = {
                "q": np.empty((n, n_rec, 4)),
                "qdot": np.empty((n, n_rec, 4)),
                "u": np.empty((n, n_rec, 3)),
            }

    def put(self, a: int, b: int, res: Any) -> None:
        if isinstance(res, dict):
            for name, arr in self.traj.items():
                arr[a:b] = res[name]
            self.traj.setdefault("t", np.asarray(res["t"]))
            self.traj.setdefault("q_ref", np.asarray(res["q_ref"]))
            res = res["metrics"]
        res = np.asarray(res, dtype=np.float64)
        if res.shape != (b - a, len(METRIC_NAMES)):
            raise RuntimeError(
                f"batch for samples {a}..{b} returned shape {res.shape}, "
                f"expected {(b - a, len(METRIC_NAMES))}"
            )
        self.metrics[:, a:b] = res.T

    def trajectories(self) -> Trajectories | None:
        if self.n_rec is None:
            return None
        for arr in self.traj.values():
            arr.setflags(write=False)
        t = self.traj
        return Trajectories(t=t["t"], q=t["q"], qdot=t["qdot"], u=t["u"], q_ref=t["q_ref"])


def _run_local(
    controller: Controller,
    plant: FloatArray,
    x0: FloatArray,
    dist: FloatArray | None,
    dt: float,
    n_steps: int,
    state_bound: float,
    threads: int,
    chunk_size: int | None,
    bar: _Progress,
    sink: _Sink,
    record_every: int | None,
) -> None:
    n = plant.shape[0]
    # Samples per second across the threads; refined from each chunk's wall time.
    rate = threads / (n_steps * _STEP_COST_S)
    last = 0
    pos = 0
    while pos < n:
        if chunk_size is not None:
            size = chunk_size
        else:
            size = int(rate * _LOCAL_CHUNK_S)
            if last:
                size = min(size, 2 * last)
            # Whole SIMD groups for every thread (the core integrates samples in groups).
            group = _LANES * threads
            size = max(group, min(size, _MAX_CHUNK) // group * group)
        stop = min(n, pos + size)
        t0 = time.perf_counter()
        res = run_chunk(
            controller,
            plant[pos:stop],
            x0[pos:stop],
            None if dist is None else dist[pos:stop],
            dt,
            n_steps,
            state_bound,
            threads,
            record_every,
        )
        sink.put(pos, stop, res)
        elapsed = time.perf_counter() - t0
        if elapsed > 0:
            rate = (stop - pos) / elapsed
        last = stop - pos
        bar.update(stop - pos)
        pos = stop


def _run_executor(
    executor: cf.Executor,
    controller: Controller,
    plant: FloatArray,
    x0: FloatArray,
    dist: FloatArray | None,
    dt: float,
    n_steps: int,
    state_bound: float,
    threads: int,
    chunk_size: int | None,
    bar: _Progress,
    sink: _Sink,
    record_every: int | None,
) -> None:
    n = plant.shape[0]
    if chunk_size is None:
        by_work = max(1, int(_TASK_S / (n_steps * _STEP_COST_S)))
        chunk_size = max(1, min(by_work, math.ceil(n / _MIN_TASKS), _MAX_CHUNK))
        if chunk_size > _LANES:
            chunk_size = chunk_size // _LANES * _LANES
    futures: dict[cf.Future[Any], tuple[int, int]] = {}
    pending: set[cf.Future[Any]] = set()
    try:
        for a in range(0, n, chunk_size):
            b = min(n, a + chunk_size)
            fut = executor.submit(
                run_chunk,
                controller,
                plant[a:b],
                x0[a:b],
                None if dist is None else dist[a:b],
                dt,
                n_steps,
                state_bound,
                threads,
                record_every,
            )
            futures[fut] = (a, b)
            pending.add(fut)
        while pending:
            # A timeout keeps the main thread responsive to Ctrl-C while waiting.
            done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                a, b = futures[fut]
                sink.put(a, b, fut.result())
                bar.update(b - a)
    except BaseException:
        for fut in pending:
            fut.cancel()
        raise


def monte_carlo(
    controller: Controller,
    n: int = 10_000,
    seed: int | np.random.SeedSequence | None = 0,
    plant: PlantArg = None,
    x0: X0Arg = PAPER_X0,
    t_final: float = 40.0,
    dt: float = 1e-3,
    threads: int | None = None,
    executor: cf.Executor | None = None,
    *,
    disturbance: DisturbanceArg = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    state_bound: float = STATE_BOUND,
    record_every: int | None = None,
) -> MCResult:
    """Run ``n`` closed-loop simulations on sampled plants, initial states and disturbances.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law; it keeps its own (nominal) ``params`` whatever the sampled plant.
    n : int
        Number of samples, >= 1.
    seed : int >= 0, numpy.random.SeedSequence or None
        Root of every draw (see the module docstring); None draws fresh entropy, recorded in
        ``MCResult.seed``.
    plant : RobotParams, 5 values, array (n, 5), dict or None
        Plant parameters ``M [kg], m [kg], l [m], I [kg·m²], K [N·m/rad]``: fixed, one row per
        sample, or a dict ``{name: spec}`` (others nominal). None means the controller's params.
    x0 : 8 values, array (n, 8) or dict
        Initial state ``(xB [m], yB [m], theta [rad], theta2 [rad], xBdot, yBdot, thetadot,
        theta2dot)``; a dict samples around ``PAPER_X0``, the default.
    t_final : float
        Horizon [s], > 0.
    dt : float
        RK4 step [s], > 0; ``ceil(t_final / dt)`` steps per sample.
    threads : int, optional
        Rayon threads per batch call, >= 1. Default: all cores (``os.cpu_count()``) for a local
        run, 1 per task with an executor (the executor's workers supply the parallelism).
    executor : concurrent.futures.Executor, optional
        Run chunks as tasks on this executor (a ``ProcessPoolExecutor``, a Dask
        ``Client.get_executor()``, ...); the workers need ``ppr_rs`` installed.
    disturbance : None, Disturbance, 18 values, array (n, 18) or dict
        Additive input disturbance on ``(F1, F2, T)``; dict names ``<field>_<input>``
        (``DISTURBANCE_NAMES``), unnamed values zero.
    chunk_size : int, optional
        Samples per batch call (local) or per task (executor). Default: local chunks of about
        0.25 s wall time, adapted as the run goes (Ctrl-C is handled between chunks); executor
        tasks of about 1 s of single-thread work, at least 16 tasks when ``n`` allows.
    progress : bool, optional
        Show a tqdm progress bar on stderr. Default (None): only when stderr is a terminal and
        the run is expected to take more than about a second.
    state_bound : float
        A sample diverges when a state entry exceeds this magnitude or becomes non-finite.
    record_every : int, optional
        Also keep every ``record_every``-th grid point of every trajectory
        (``MCResult.trajectories``; 11 values per sample and record, capped at
        ``MAX_RECORD_VALUES``). Metrics are computed on every step either way.

    Returns
    -------
    MCResult
        ``metrics`` (dict of (n,) arrays), ``plant`` (n, 5), ``x0`` (n, 8), ``disturbance``
        (n, 18) or None, ``trajectories`` or None, ``summary()``.

    Raises
    ------
    TypeError, ValueError
        A bad argument (the message names it); nothing has run.
    KeyboardInterrupt
        Ctrl-C; the run stops after the chunk in flight (pending executor tasks are cancelled).
    """
    check_controller(controller)
    nn = check_int("n", n, 1)
    root, seed_used = _seed_sequence(seed)
    tf, h, n_steps, bound = horizon(t_final, dt, state_bound)
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise TypeError(
            f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}"
        )
    if threads is None:
        nthreads = 1 if executor is not None else max(1, os.cpu_count() or 1)
    else:
        nthreads = check_int("threads", threads, 1)
        if nthreads > MAX_THREADS:
            raise ValueError(f"threads must be <= {MAX_THREADS}, got {nthreads}")
    chunk = None if chunk_size is None else check_int("chunk_size", chunk_size, 1)
    rec_every = None if record_every is None else check_int("record_every", record_every, 1)
    n_rec = None if rec_every is None else n_steps // rec_every + 1
    if n_rec is not None and nn * n_rec * 11 > MAX_RECORD_VALUES:
        raise ValueError(
            f"record_every: {nn} samples x {n_rec} records would hold more than "
            f"{MAX_RECORD_VALUES:,} values; raise record_every or lower n"
        )
    if progress is not None and not isinstance(progress, (bool, np.bool_)):
        raise TypeError(f"progress must be True, False or None, got {type(progress).__name__}")

    plant_arr = _plant_table(plant, controller.params, nn, root)
    x0_arr = _x0_table(x0, nn, root)
    dist_arr = _disturbance_table(disturbance, nn, root)

    if progress is None:
        est = nn * n_steps * _STEP_COST_S / (nthreads if executor is None else 1)
        isatty = getattr(sys.stderr, "isatty", None)
        show = bool(callable(isatty) and isatty() and est > 1.0)
    else:
        show = bool(progress)

    sink = _Sink(nn, n_rec)
    t_start = time.perf_counter()
    with _progress_bar(show, nn, f"monte_carlo[{controller.kind}]") as bar:
        if executor is None:
            _run_local(
                controller,
                plant_arr,
                x0_arr,
                dist_arr,
                h,
                n_steps,
                bound,
                nthreads,
                chunk,
                bar,
                sink,
                rec_every,
            )
        else:
            _run_executor(
                executor,
                controller,
                plant_arr,
                x0_arr,
                dist_arr,
                h,
                n_steps,
                bound,
                nthreads,
                chunk,
                bar,
                sink,
                rec_every,
            )
    wall = time.perf_counter() - t_start

    out = sink.metrics
    metrics: dict[str, npt.NDArray[Any]] = {}
    for j, name in enumerate(METRIC_NAMES):
        metrics[name] = out[j] != 0.0 if name == "diverged" else out[j]
    for arr in (*metrics.values(), plant_arr, x0_arr, *(() if dist_arr is None else (dist_arr,))):
        arr.setflags(write=False)
    return MCResult(
        metrics=metrics,
        plant=plant_arr,
        x0=x0_arr,
        disturbance=dist_arr,
        seed=seed_used,
        n=nn,
        controller=str(controller.kind),
        t_final=tf,
        dt=h,
        n_steps=n_steps,
        state_bound=bound,
        wall_time=wall,
        trajectories=sink.trajectories(),
    )
