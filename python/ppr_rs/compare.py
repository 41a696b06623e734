"""The fair comparison of PBC and flatness control: their Pareto fronts of effort and performance.

The paper compares one PBC tuning with one flatness tuning and concludes that flatness control
costs about twice the effort. That is a statement about two sets of gains. This study compares
the best each controller can do: for both controllers of a scenario it tunes the gains by
multi-objective optimisation (NSGA-II, :func:`ppr_rs.tune.tune`) for

* ``effort_l2`` against ``rms_error`` (tracking), and ``effort_l2`` against
  ``t_settle_theta2`` (the time after which the arm angle stays within ``settle_band`` of its
  plan),
* on the nominal plant, and under parametric uncertainty (every plant parameter uniform in
  nominal × [1 - u, 1 + u], u = 20 % by default), scored by the 95th percentile over the samples
  with the constraint that no sample diverges,

then compares the fronts: the paper's effort claim at matched performance, where each front needs
less effort, and whether the answer changes under uncertainty
(:mod:`ppr_rs.compare_report`), with one figure per objective pair
(:mod:`ppr_rs.compare_figures`).

``ppr-rs compare [SCENARIO] --out DIR`` (:func:`main`, :mod:`ppr_rs.compare_cli`) runs it.
With ``--storage sqlite:///tune.db`` every one of the tuning studies is stored under its own
name (:func:`study_name`) and a second run continues them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .compare_fronts import pareto_arrays
from .control import FlatnessController, PassivityController
from .monte_carlo import relative_ranges
from .robustness import study_controllers
from .scenario import Scenario, paper_scenario
from .study import (
    CONTROLLERS,
    LABELS,
    StudyConfigBase,
    StudyInputError,
    check_count,
    check_positive,
    resolve_threads,
)

__all__ = [
    "CONDITIONS",
    "CONSTRAINTS",
    "OUTPUT_FILES",
    "PAIRS",
    "CompareConfig",
    "CompareResult",
    "FrontResult",
    "figure_name",
    "main",
    "objective_metrics",
    "objectives_for",
    "run_compare",
    "study_name",
]

Controller = PassivityController | FlatnessController

#: The objective pairs: (effort, performance), both minimised.
PAIRS: tuple[tuple[str, str], ...] = (("effort_l2", "rms_error"), ("effort_l2", "t_settle_theta2"))
#: The two conditions, in run order: the nominal plant alone, then the sampled plants.
CONDITIONS: tuple[str, ...] = ("nominal", "uncertain")
#: Every trial must keep every sample from diverging.
CONSTRAINTS: dict[str, float] = {"max:diverged": 0.0}
#: Settle band of ``t_settle_theta2`` by default [rad].
SETTLE_BAND = 0.01


def figure_name(pair: tuple[str, str]) -> str:
    """The figure file of an objective pair (``front_rms_error.png``)."""
    return f"front_{pair[1]}.png"


#: Files the study writes with the default pairs.
OUTPUT_FILES: tuple[str, ...] = ("report.md", "report.json", *(figure_name(p) for p in PAIRS))


_NOT_OBJECTIVES = ("diverged", "t_diverged")


def objective_metrics() -> list[str]:
    """The metrics an objective pair may name (``METRIC_NAMES`` but ``diverged`` and
    ``t_diverged``)."""
    from .metrics import METRIC_NAMES

    return [m for m in METRIC_NAMES if m not in _NOT_OBJECTIVES]


def _check_pairs(pairs: Any) -> tuple[tuple[str, str], ...]:
    choices = objective_metrics()
    if not isinstance(pairs, tuple) or not pairs:
        raise TypeError("pairs must be a non-empty tuple of (effort, performance) metric names")
    for i, pr in enumerate(pairs):
        if not (isinstance(pr, tuple) and len(pr) == 2 and all(isinstance(v, str) for v in pr)):
            raise TypeError(f"pairs[{i}] must be a tuple of two metric names, got {pr!r}")
        bad = [v for v in pr if v not in choices]
        if bad:
            raise ValueError(
                f"pairs[{i}]: unknown metric {bad[0]!r}; choose among {', '.join(choices)}"
            )
        if pr[0] == pr[1]:
            raise ValueError(f"pairs[{i}]: the two objectives must differ, got {pr!r}")
    if len(set(pairs)) != len(pairs):
        raise ValueError("pairs: a pair is given twice")
    return pairs


@dataclasses.dataclass(frozen=True, kw_only=True)
class CompareConfig(StudyConfigBase):
    """Settings of the comparison (frozen; ``cfg.replace(trials=50)`` gives a new one).

    Parameters
    ----------
    n : int
        Samples per trial under uncertainty (the same samples for every trial and both
        controllers: common random numbers).
    seed : int
        Root seed of the samplers (NSGA-II) and of the sampled plants.
    threads : int or None
        Rayon threads of the batch runs (None: all cores).
    trials : int
        Trials of each nominal study (the first is the scenario's own gains).
    trials_uncertain : int
        Trials of each study under uncertainty.
    uncertainty : float
        Relative half-width of the uniform plant parameters, in (0, 1) (0.2 for ±20 %).
    settle_band : float
        Band of ``t_settle_theta2`` [rad].
    storage : str or None
        Optuna storage URL (``"sqlite:///tune.db"``) holding the studies, named by
        :func:`study_name`; None keeps them in memory.
    pairs : tuple of (str, str)
        The objective pairs, (effort, performance) metric names.
    population : int or None
        NSGA-II population (trials scored per batch call); None: the tuner's default.
    scenario : Scenario
        Plan, model, plant, initial state, horizon, step, digital control and disturbance; its
        first PBC and first flatness controllers give the base gains (trial 0), a kind it lacks
        the default gains. Its ``[limits]`` are not used.
    """

    n: int = 16
    trials: int = 600
    trials_uncertain: int = 300
    uncertainty: float = 0.2
    settle_band: float = SETTLE_BAND
    storage: str | None = None
    pairs: tuple[tuple[str, str], ...] = PAIRS
    population: int | None = None
    scenario: Scenario = dataclasses.field(default_factory=paper_scenario)

    def validate(self) -> None:
        """Raise ValueError/TypeError naming the first invalid field."""
        super().validate()
        check_count("trials", self.trials)
        check_count("trials_uncertain", self.trials_uncertain)
        u = check_positive("uncertainty", self.uncertainty)
        if u >= 1.0:
            raise ValueError(f"uncertainty must be a fraction in (0, 1), got {u}")
        check_positive("settle_band", self.settle_band)
        if self.storage is not None and not isinstance(self.storage, str):
            raise TypeError(f"storage must be a URL string or None, got {type(self.storage)}")
        _check_pairs(self.pairs)
        if self.population is not None:
            check_count("population", self.population, 2)
        if not isinstance(self.scenario, Scenario):
            raise TypeError(
                f"scenario must be a ppr_rs.scenario.Scenario, got {type(self.scenario).__name__}"
            )

    def trials_for(self, condition: str) -> int:
        """Trials of a study under ``condition``."""
        return self.trials if condition == "nominal" else self.trials_uncertain

    def samples_for(self, condition: str) -> int:
        """Samples per trial under ``condition`` (0: the nominal plant alone)."""
        return 0 if condition == "nominal" else self.n

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (the scenario as ``Scenario.to_dict()``)."""
        out = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "scenario"
        }
        out["pairs"] = [list(p) for p in self.pairs]
        out.pop("success_tol")
        out.pop("bootstrap")
        out["samples"] = out.pop("n")
        out["constraints"] = dict(CONSTRAINTS)
        out.update(t_final=self.scenario.t_final, dt=self.scenario.dt)
        out["scenario"] = self.scenario.to_dict()
        out["scenario_source"] = self.scenario.source
        return out


def objectives_for(pair: tuple[str, str], condition: str) -> tuple[str, str]:
    """The tuner's objectives: the metric itself nominally, its 95th percentile under
    uncertainty (``"p95:effort_l2"``)."""
    return pair if condition == "nominal" else (f"p95:{pair[0]}", f"p95:{pair[1]}")


def study_name(cfg: CompareConfig, kind: str, pair: tuple[str, str], condition: str) -> str:
    """The storage name of one tuning study.

    ``compare-<kind>-<effort>-<perf>-<condition>-<digest>``, the digest (8 hex digits) a hash of
    everything that changes a trial's score: the scenario (model, plant, plan, base gains,
    initial state, horizon, step), the samples, the uncertainty, the seed, the settle band and
    the objectives. A study is continued only by a run that scores its trials the same way;
    other settings start a new study. The trial count is not part of it: a larger ``--trials``
    continues the study.
    """
    key = {
        "scenario": cfg.scenario.to_dict(),
        "kind": kind,
        "objectives": list(objectives_for(pair, condition)),
        "constraints": CONSTRAINTS,
        "samples": cfg.samples_for(condition),
        "uncertainty": cfg.uncertainty if condition != "nominal" else 0.0,
        "seed": cfg.seed,
        "settle_band": cfg.settle_band,
        "population": cfg.population,
    }
    digest = hashlib.sha256(
        json.dumps(key, sort_keys=True, default=str).encode("utf-8")
    ).hexdigest()[:8]
    return f"compare-{kind}-{pair[0]}-{pair[1]}-{condition}-{digest}"


# ----------------------------------------------------------------------------- running


@dataclasses.dataclass(frozen=True)
class FrontResult:
    """One tuning study: a controller, an objective pair, a condition.

    Attributes
    ----------
    kind : str
        ``"pbc"`` or ``"flatness"``.
    pair : (str, str)
        The metrics (effort, performance).
    condition : str
        ``"nominal"`` or ``"uncertain"``.
    objectives : (str, str)
        The tuner's objective strings (``"p95:effort_l2"``, ...).
    study_name : str
        See :func:`study_name`.
    points : list of dict
        The Pareto points, performance ascending: ``trial``, ``effort``, ``perf``,
        ``controller``; only finite, mutually non-dominated points.
    default : dict or None
        The scenario's gains (trial 0 of a new study): ``trial``, ``effort``, ``perf``,
        ``feasible``, ``controller``.
    n_trials : int
        Finished trials in the study.
    interrupted : bool
        Ctrl-C ended the study early (the trials done are kept).
    status : str
        ``"done"``, ``"interrupted"``, ``"infeasible"`` (no trial met the constraint) or
        ``"not run"`` (an earlier study was interrupted).
    message : str
        Why the front is empty, when it is.
    wall_time : float
        Wall time of the study [s].
    """

    kind: str
    pair: tuple[str, str]
    condition: str
    objectives: tuple[str, str]
    study_name: str
    points: list[dict[str, Any]]
    default: dict[str, Any] | None
    n_trials: int
    interrupted: bool
    status: str
    message: str
    wall_time: float

    @property
    def effort(self) -> np.ndarray[Any, np.dtype[np.float64]]:
        """Efforts of the points, shape (k,)."""
        return np.array([p["effort"] for p in self.points], dtype=np.float64)

    @property
    def perf(self) -> np.ndarray[Any, np.dtype[np.float64]]:
        """Performances of the points, shape (k,)."""
        return np.array([p["perf"] for p in self.points], dtype=np.float64)


@dataclasses.dataclass(frozen=True)
class CompareResult:
    """Every front of a comparison, with the controllers and the timing.

    Attributes
    ----------
    fronts : dict
        ``{(kind, pair, condition): FrontResult}``.
    controllers : dict
        The base controllers by kind; ``origin``: the scenario's label of each (``""``: the
        default gains).
    interrupted : bool
        A study was interrupted (the later ones were not run).
    wall_time : float
        Total wall time [s].
    threads : int
        Threads of the batch runs.
    """

    cfg: CompareConfig
    fronts: dict[tuple[str, tuple[str, str], str], FrontResult]
    controllers: dict[str, Controller]
    origin: dict[str, str]
    interrupted: bool
    wall_time: float
    threads: int


def _value(values: dict[str, Any], key: str) -> float:
    v = values.get(key)
    return float(v) if v is not None else float("nan")


def _front(
    res: Any,
    kind: str,
    pair: tuple[str, str],
    condition: str,
    name: str,
    wall: float,
) -> FrontResult:
    obj = objectives_for(pair, condition)
    raw = [
        (int(p["trial"]), _value(p["values"], obj[0]), _value(p["values"], obj[1]), p)
        for p in res.pareto
    ]
    effort, perf, idx = pareto_arrays([r[1] for r in raw], [r[2] for r in raw])
    points = [
        {
            "trial": raw[i][0],
            "effort": float(e),
            "perf": float(q),
            "controller": raw[i][3]["controller"],
        }
        for e, q, i in zip(effort, perf, idx, strict=True)
    ]
    base = res.base
    default = {
        "trial": int(base["trial"]),
        "effort": _value(base["values"], obj[0]),
        "perf": _value(base["values"], obj[1]),
        "feasible": bool(base["feasible"]),
        "controller": base["controller"],
    }
    interrupted = bool(res.interrupted)
    return FrontResult(
        kind,
        pair,
        condition,
        obj,
        name,
        points,
        default,
        int(res.n_trials),
        interrupted,
        "interrupted" if interrupted else "done",
        "" if points else "no finite Pareto point",
        wall,
    )


def _empty(
    kind: str,
    pair: tuple[str, str],
    condition: str,
    name: str,
    status: str,
    message: str,
    wall: float = 0.0,
) -> FrontResult:
    obj = objectives_for(pair, condition)
    return FrontResult(kind, pair, condition, obj, name, [], None, 0, False, status, message, wall)


def run_compare(cfg: CompareConfig, log: Callable[[str], None] = print) -> CompareResult:
    """Run every tuning study of the comparison.

    Studies run in the order nominal then uncertain, pair by pair, PBC then flatness. When one
    is interrupted (Ctrl-C; its trials are kept) the later ones are not run.

    Parameters
    ----------
    cfg : CompareConfig
        The settings.
    log : callable
        Receives one progress line per study started and finished.

    Returns
    -------
    CompareResult

    Raises
    ------
    ImportError
        Optuna is missing (``pip install 'ppr_rs[tune]'``).
    """
    from . import tune as tune_mod

    t_start = time.perf_counter()
    scen = cfg.scenario
    ctrls, origin = study_controllers(scen)
    threads = resolve_threads(cfg.threads)
    x0: Any = scen.x0 if isinstance(scen.x0, str) else scen.initial_state()
    sim_kwargs: dict[str, Any] = {
        **scen.batch_kwargs(),
        "threads": cfg.threads,
        "settle_band": cfg.settle_band,
    }
    fronts: dict[tuple[str, tuple[str, str], str], FrontResult] = {}
    jobs = [(c, p, k) for c in CONDITIONS for p in cfg.pairs for k in CONTROLLERS]
    interrupted = False
    for i, (condition, pair, kind) in enumerate(jobs):
        name = study_name(cfg, kind, pair, condition)
        key = (kind, pair, condition)
        if interrupted:
            fronts[key] = _empty(
                kind, pair, condition, name, "not run", "not run: an earlier study was interrupted"
            )
            continue
        samples = cfg.samples_for(condition)
        plant: Any = relative_ranges(scen.plant_params, cfg.uncertainty) if samples else scen.plant
        n_trials = cfg.trials_for(condition)
        what = f"{LABELS[kind]} {pair[0]} vs {pair[1]}, {condition}"
        log(
            f"[{time.perf_counter() - t_start:6.1f} s] {i + 1}/{len(jobs)} {what}: {n_trials} "
            f"trials x {max(samples, 1)} sample(s)"
        )
        t0 = time.perf_counter()
        try:
            res = tune_mod.tune(
                ctrls[kind],
                objectives=objectives_for(pair, condition),
                n_trials=n_trials,
                samples=samples,
                plant=plant,
                x0=x0,
                constraints=dict(CONSTRAINTS),
                seed=cfg.seed,
                storage=cfg.storage,
                study_name=name,
                population=cfg.population,
                **sim_kwargs,
            )
        except tune_mod.TuneInfeasible as exc:
            fronts[key] = _empty(
                kind,
                pair,
                condition,
                name,
                "infeasible",
                " ".join(str(exc).split()),
                time.perf_counter() - t0,
            )
            log(f"           {what}: no trial met the constraint (no divergence)")
            continue
        except KeyboardInterrupt:
            interrupted = True
            fronts[key] = _empty(
                kind,
                pair,
                condition,
                name,
                "interrupted",
                "interrupted before any trial of this study finished",
                time.perf_counter() - t0,
            )
            log(f"           {what}: interrupted")
            continue
        except ValueError as exc:
            if str(exc).startswith("storage:"):  # a stored study that cannot be continued
                raise StudyInputError(str(exc)) from None
            raise
        front = _front(res, kind, pair, condition, name, time.perf_counter() - t0)
        fronts[key] = front
        interrupted = front.interrupted
        log(
            f"[{time.perf_counter() - t_start:6.1f} s] {what}: {front.n_trials} trials, "
            f"{len(front.points)} Pareto points" + (" (interrupted)" if interrupted else "")
        )
    return CompareResult(
        cfg, fronts, ctrls, origin, interrupted, time.perf_counter() - t_start, threads
    )


# ----------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> int:
    """``ppr-rs compare``: run the comparison and write its outputs into ``--out`` (see
    :func:`ppr_rs.compare_cli.main`)."""
    from .compare_cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
