"""Monte-Carlo results: ``MCResult`` (metrics and samples) and ``Trajectories``."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ._mc_hardware import HARDWARE_NAMES, hardware_row_to_sensor_actuator
from ._mc_sampling import DISTURBANCE_NAMES, X0_NAMES, disturbance_from_array
from .metrics import METRIC_NAMES, SETTLE_BAND
from .params import PARAM_NAMES, RobotParams

__all__ = ["SUMMARY_METRICS", "VALUE_METRICS", "MCResult", "Trajectories"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Metrics that are real-valued (``diverged`` is bool, ``t_diverged`` only set when diverged).
VALUE_METRICS: tuple[str, ...] = METRIC_NAMES[:6]
#: Metrics that ``MCResult.summary`` reports: the value metrics and ``t_settle_theta2`` (whose
#: ``+inf``, not settled within the horizon, is a value, not a failure).
SUMMARY_METRICS: tuple[str, ...] = (*VALUE_METRICS, "t_settle_theta2")
#: Metrics for which ``+inf`` is a legitimate value of a sample that did not diverge.
_INF_VALUED: frozenset[str] = frozenset({"t_settle_theta2"})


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
        Inputs ``F1 [N], F2 [N], T [N·m]``: commanded by the controller in continuous mode,
        received by the plant (after delay, limit and lag) with a ``control_rate``.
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
        ``max_deflection`` [rad], ``diverged`` (bool), ``t_diverged`` [s, NaN when the sample
        did not diverge] and ``t_settle_theta2`` [s, band ``settle_band``; ``+inf`` when not
        settled at ``t_final``]. The real-valued metrics are NaN for diverged samples and
        finite for the others (a non-finite state, input or metric always counts as
        divergence), but for the ``+inf`` of ``t_settle_theta2``.
    plant : ndarray, shape (n, 5)
        Sampled plant parameters ``M [kg], m [kg], l [m], I [kg·m²], K [N·m/rad]``.
    x0 : ndarray, shape (n, 8)
        Sampled initial states ``(xB, yB, theta, theta2, xB_dot, yB_dot, theta_dot, theta2_dot)``.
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
    hardware : ndarray, shape (n, 17), or None
        Sensor and actuator of each sample (columns ``HARDWARE_NAMES``: ``noise_q_*`` (4),
        ``noise_qdot_*`` (4), ``resolution_q_*`` (4), ``velocity_difference`` (0/1),
        ``limit_F1, limit_F2, limit_T``, ``time_constant``) with a ``control_rate``, else None.
    control_rate : float or None
        Control rate [Hz] of the sampled-data loop, None for the continuous loop.
    control_delay : int
        Delay in whole control periods.
    noise_seed : int or None
        Seed of the sensor noise streams (derived from ``seed``); sample ``i`` uses the stream
        ``(noise_seed, i)``, or ``(noise_seed, noise_streams[i])``. None in continuous mode.
    noise_streams : ndarray of uint64, shape (n,), or None
        The noise stream of each sample given to ``monte_carlo`` (read-only), None for the
        default ``arange(n)``.
    gains : dict of str to ndarray, or None
        The per-sample gains given to ``monte_carlo`` (read-only, one row per sample: ``lam``
        (n, 4), ``kv`` (n, 3), ``beta`` (n, 3, 4), ``poles`` (n, 3, 4) complex [1/s]), None
        when every sample ran the controller's own gains.
    settle_band : float
        Band of ``t_settle_theta2`` on |theta2 - theta2*| [rad].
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
    hardware: FloatArray | None = None
    control_rate: float | None = None
    control_delay: int = 0
    noise_seed: int | None = None
    gains: dict[str, npt.NDArray[Any]] | None = None
    settle_band: float = SETTLE_BAND
    noise_streams: npt.NDArray[np.uint64] | None = None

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

        Non-finite values of samples that did not diverge (which the core does not produce, but a
        result built by hand may hold) are left out of the statistics and counted in
        ``dropped``, never dropped silently. The exception is ``+inf`` in ``t_settle_theta2``
        (not settled within the horizon), a value like any other: it counts in ``count``, is
        also counted in ``n_inf``, and ranks above every finite time, so that ``max`` and a
        quantile are ``inf`` when their rank falls on (or interpolates towards) an unsettled
        sample, the others are the finite quantiles numpy's linear rule gives; ``mean`` is
        ``inf`` and ``std`` NaN when any sample did not settle.

        Parameters
        ----------
        quantiles : sequence of float in [0, 1]
            Quantiles to report; key ``"p<100 q>"`` (``"p5"``, ``"p50"``, ``"p2.5"``, ...).

        Returns
        -------
        dict
            ``n``, ``n_diverged``, ``divergence_rate``, ``metrics`` (for each real-valued metric a
            dict with ``count``, ``dropped`` (non-finite values left out), ``mean``, ``std``,
            ``min``, the quantiles and ``max``; NaN when no value is left; ``n_inf`` for
            ``t_settle_theta2``, left out when a hand-built result lacks it) and ``t_diverged``
            (``count``, ``min``, ``median``, ``max`` over the diverged samples).
        """
        qs = _check_quantiles(quantiles)
        ok = ~self.diverged
        out_metrics: dict[str, dict[str, float]] = {}
        for name in SUMMARY_METRICS:
            if name not in self.metrics:
                continue
            v = np.asarray(self.metrics[name][ok], dtype=np.float64)
            inf_ok = name in _INF_VALUED
            kept = np.isfinite(v) | (inf_ok & (v == np.inf))
            v = v[kept]
            row: dict[str, float] = {"count": float(v.size), "dropped": float(np.sum(~kept))}
            if inf_ok:
                row["n_inf"] = float(np.sum(v == np.inf))
            if v.size:
                n_inf = int(np.sum(v == np.inf))
                row["mean"] = float("inf") if n_inf else float(np.mean(v))
                row["std"] = float("nan") if n_inf else float(np.std(v))
                row["min"] = float(np.min(v))
                for q, val in zip(qs, _quantiles(v, qs), strict=True):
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
            f"({100.0 * s['divergence_rate']:.3g} %) and are left out."
        )
        dropped = {k: int(r["dropped"]) for k, r in s["metrics"].items() if r["dropped"]}
        if dropped:
            lines.append(
                "Non-finite values left out of samples that did not diverge: "
                + ", ".join(f"{k} {v}" for k, v in dropped.items())
                + "."
            )
        return "\n".join(lines)

    def sample_kwargs(self, i: int) -> dict[str, Any]:
        """Arguments reproducing sample ``i`` with ``ppr_rs.simulate``.

        ``simulate(controller, **mc.sample_kwargs(i), t_final=mc.t_final, dt=mc.dt)`` integrates
        the same plant, initial state and disturbance (pass ``state_bound=mc.state_bound`` too
        when it is not the default). In sampled-data mode it also gives ``control_rate``,
        ``control_delay``, the sample's ``sensor`` and ``actuator``, ``seed`` (the noise seed)
        and ``noise_sample`` (the sample's noise stream: its global index, or
        ``noise_streams[i]`` when those were given), so the
        run is sample ``i`` bit for bit. With per-sample ``gains``, run the controller
        ``controller.replace(**mc.sample_gains(i))``.
        """
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"i must be an int, got {type(i).__name__}")
        if not -self.n <= int(i) < self.n:
            raise IndexError(f"sample index {i} out of range for n={self.n}")
        dist = None if self.disturbance is None else disturbance_from_array(self.disturbance[i])
        out: dict[str, Any] = {
            "plant": RobotParams.from_array(self.plant[i]),
            "x0": self.x0[i].copy(),
            "disturbance": dist,
        }
        if self.control_rate is not None and self.hardware is not None:
            sensor, actuator = hardware_row_to_sensor_actuator(self.hardware[i])
            out.update(
                control_rate=self.control_rate,
                control_delay=self.control_delay,
                sensor=sensor,
                actuator=actuator,
                seed=self.noise_seed,
                noise_sample=(
                    int(i) % self.n
                    if self.noise_streams is None
                    else int(self.noise_streams[int(i)])
                ),
            )
        return out

    def sample_gains(self, i: int) -> dict[str, npt.NDArray[Any]]:
        """Sample ``i``'s per-sample gains, ``{name: row}`` (empty without ``gains``).

        ``simulate(controller.replace(**mc.sample_gains(i)), **mc.sample_kwargs(i),
        t_final=mc.t_final, dt=mc.dt)`` reproduces sample ``i`` bit for bit.
        """
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"i must be an int, got {type(i).__name__}")
        if not -self.n <= int(i) < self.n:
            raise IndexError(f"sample index {i} out of range for n={self.n}")
        if self.gains is None:
            return {}
        return {name: arr[i].copy() for name, arr in self.gains.items()}

    def to_dataframe(self) -> Any:
        """A ``pandas.DataFrame`` with one row per sample: metrics, ``plant_*``, ``x0_*`` (and
        ``d_*`` for the disturbance, ``hw_<name>`` for the hardware, ``HARDWARE_NAMES``)."""
        import pandas as pd

        cols: dict[str, Any] = dict(self.metrics)
        cols.update({f"plant_{k}": self.plant[:, j] for j, k in enumerate(PARAM_NAMES)})
        cols.update({f"x0_{k}": self.x0[:, j] for j, k in enumerate(X0_NAMES)})
        if self.disturbance is not None:
            cols.update({f"d_{k}": self.disturbance[:, j] for j, k in enumerate(DISTURBANCE_NAMES)})
        if self.hardware is not None:
            cols.update({f"hw_{k}": self.hardware[:, j] for j, k in enumerate(HARDWARE_NAMES)})
        return pd.DataFrame(cols)


def _quantiles(v: FloatArray, qs: list[float]) -> list[float]:
    """numpy's linear quantiles of ``v`` (finite values and possibly ``+inf``), ``inf`` where a
    quantile's rank ``q * (n - 1)`` lies past the last finite value."""
    finite = v[np.isfinite(v)]
    if finite.size == v.size:
        return [float(x) for x in np.quantile(v, qs)]
    # +inf replaced by the largest finite value keeps the order, so the quantiles that only
    # involve finite ranks are unchanged.
    top = float(np.max(finite)) if finite.size else 0.0
    vals = np.quantile(np.where(np.isfinite(v), v, top), qs)
    last = finite.size - 1
    return [
        float("inf") if q * (v.size - 1) > last else float(x) for q, x in zip(qs, vals, strict=True)
    ]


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
