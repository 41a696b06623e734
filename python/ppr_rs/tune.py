"""Gain tuning on the batch engine with Optuna (extra ``tune``: ``pip install 'ppr_rs[tune]'``).

``tune(ctrl, objectives=...)`` searches the gains of a ``PassivityController`` or a
``FlatnessController`` (search spaces in ``ppr_rs._tune_space``: log-uniform ``lam``/``kv`` for
the PBC, the error poles of each flat output for the flatness controller). One objective uses
Optuna's TPE sampler, several its NSGA-II sampler; both are seeded, so a seed gives the same
trials. The controller's own gains are the first trial, so the result is never worse than them.

Every trial is scored on the same samples (common random numbers): ``samples=0`` is the nominal
plant alone; ``samples=N`` draws ``N`` plants, initial states (and disturbances, sensors and
actuators) once, exactly as ``monte_carlo(ctrl, n=N, seed=seed, plant=plant, x0=x0, ...)``
draws them, and gives every trial those samples and their noise streams. Trials are asked from
Optuna in populations and a whole population is one ``monte_carlo`` call with per-sample gains.

Objectives and constraints are metrics with a statistic over the samples (``"p95:rms_error"``;
``ppr_rs._tune_objectives``); a diverged sample counts ``+inf``. A constraint is an upper bound;
trials that break one are kept in the study but are not candidates for the best or the Pareto
set.

``storage="sqlite:///tune.db"`` stores the study: calling ``tune`` again with the same
``storage`` and ``study_name`` continues it up to ``n_trials`` finished trials (it re-scores the
controller's own gains first, to redraw the samples, and refuses a study made with other
settings). ``optuna-dashboard sqlite:///tune.db`` shows a stored study in a browser. Ctrl-C ends
the study cleanly: the trials done are kept and the result says ``interrupted``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from ._checks import check_instance
from ._mc_running import want_progress
from ._tune_objectives import Objective, parse_constraints, parse_objectives
from ._tune_results import (
    TuneInfeasible,
    TuneResult,
    gains_jsonable,
    make_controller,
    read_result,
)
from ._tune_space import build_space
from ._validate import PAPER_X0
from .control import FlatnessController, PassivityController
from .monte_carlo import MCResult, monte_carlo
from .params import RobotParams

__all__ = ["TuneInfeasible", "TuneResult", "gains_jsonable", "tune"]

Controller = PassivityController | FlatnessController
FloatArray = npt.NDArray[np.float64]

_MISSING = "ppr_rs.tune needs Optuna: pip install 'ppr_rs[tune]'"
#: monte_carlo keywords that ``tune`` passes through (the others it sets itself).
PASSED_KWARGS: tuple[str, ...] = (
    "t_final",
    "dt",
    "threads",
    "disturbance",
    "state_bound",
    "control_rate",
    "control_delay",
    "sensor",
    "actuator",
    "hardware",
    "settle_band",
)
_META = "ppr_rs.tune"

# Public objects say they live here (help, repr and pickles name the public module).
for _obj in (TuneResult, TuneInfeasible, gains_jsonable):
    _obj.__module__ = __name__
del _obj


def _optuna() -> Any:
    try:
        import optuna
    except ImportError as exc:
        raise ImportError(_MISSING) from exc
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _own_gains(ctrl: Controller) -> dict[str, Any]:
    if isinstance(ctrl, PassivityController):
        return {"lam": np.array(ctrl.lam), "kv": np.array(ctrl.kv)}
    poles = None if ctrl.poles is None else np.array(ctrl.poles)
    return {"poles": poles, "beta": np.array(ctrl.beta)}


@dataclasses.dataclass(frozen=True)
class _Bench:
    """What every trial is scored on: the controller, the samples and the run settings."""

    ctrl: Controller
    objectives: tuple[Objective, ...]
    constraints: tuple[tuple[Objective, float], ...]
    n: int
    seed: int
    tables: dict[str, FloatArray | None]
    kwargs: dict[str, Any]

    def score(self, ctrls: list[Controller]) -> list[tuple[list[float], list[float]]]:
        """(objective values, constraint values minus bounds) of each controller."""
        k, n = len(ctrls), self.n
        gains: dict[str, Any] = {}
        for name in ("lam", "kv") if isinstance(self.ctrl, PassivityController) else ("beta",):
            gains[name] = np.repeat(np.stack([getattr(c, name) for c in ctrls]), n, axis=0)
        tiled: dict[str, Any] = {
            name: None if t is None else np.tile(t, (k, 1)) for name, t in self.tables.items()
        }
        extra: dict[str, Any] = {}
        if self.kwargs.get("control_rate") is not None:
            extra["noise_streams"] = np.tile(np.arange(n, dtype=np.int64), k)
        mc = monte_carlo(
            self.ctrl,
            n=k * n,
            seed=self.seed,
            plant=tiled["plant"],
            x0=tiled["x0"],
            progress=False,
            gains=gains,
            **{**self.kwargs, **extra, **_table_kwargs(tiled)},
        )
        return self.values(mc, k)

    def values(self, mc: MCResult, k: int) -> list[tuple[list[float], list[float]]]:
        """Objective and constraint values of ``k`` trials of ``self.n`` samples each in ``mc``."""
        objs = [o.values(mc.metrics, k, self.n) for o in self.objectives]
        cons = [o.values(mc.metrics, k, self.n) - b for o, b in self.constraints]
        return [([float(v[j]) for v in objs], [float(c[j]) for c in cons]) for j in range(k)]


def _table_kwargs(tables: Mapping[str, FloatArray | None]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if tables.get("disturbance") is not None:
        out["disturbance"] = tables["disturbance"]
    if tables.get("hardware") is not None:
        out["hardware"] = tables["hardware"]
    return out


def _check_kwargs(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(kwargs) - set(PASSED_KWARGS))
    if unknown:
        raise TypeError(
            f"tune() got unexpected keyword argument(s) {unknown}; it passes these to "
            f"monte_carlo: {', '.join(PASSED_KWARGS)}"
        )
    return dict(kwargs)


def _nominal_inputs(ctrl: Controller, plant: Any, x0: Any) -> tuple[Any, Any]:
    if plant is not None and not isinstance(plant, RobotParams):
        raise ValueError(
            "plant: samples=0 scores the nominal plant alone (a RobotParams or None); give "
            "samples > 0 to draw plants from ranges"
        )
    if isinstance(x0, Mapping):
        raise ValueError(
            "x0: samples=0 scores one initial state (8 values or 'matched'); give samples > 0 "
            "to draw initial states"
        )
    return (ctrl.params if plant is None else plant), x0


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _digest(bench: _Bench) -> str:
    h = hashlib.sha256()
    for name in ("plant", "x0", "disturbance", "hardware"):
        t = bench.tables[name]
        h.update(name.encode())
        if t is not None:
            h.update(np.ascontiguousarray(t, dtype=np.float64).tobytes())
    # Everything that changes a score (the thread count does not).
    kept = sorted((k, repr(v)) for k, v in bench.kwargs.items() if k != "threads")
    h.update(repr(kept).encode())
    h.update(repr(bench.ctrl).encode())
    return h.hexdigest()


def _open_study(
    optuna: Any,
    storage: Any,
    study_name: Any,
    meta: dict[str, Any],
    n_obj: int,
    sampler: Any,
) -> Any:
    if storage is not None and not isinstance(storage, str):
        raise TypeError(
            f"storage must be a database URL such as 'sqlite:///tune.db', got "
            f"{type(storage).__name__}"
        )
    if study_name is not None and not isinstance(study_name, str):
        raise TypeError(f"study_name must be a str, got {type(study_name).__name__}")
    if storage is not None and study_name is None:
        study_name = (
            "ppr_rs-" + hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:12]
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            study = optuna.create_study(
                storage=storage,
                study_name=study_name,
                directions=["minimize"] * n_obj,
                sampler=sampler,
                load_if_exists=True,
            )
    except ValueError as exc:
        raise ValueError(f"storage: {exc}") from None
    except Exception as exc:  # sqlalchemy's errors for a bad URL or an unreachable database
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"storage: cannot open {storage!r} ({first})") from None
    stored = study.user_attrs.get(_META)
    if stored is None:
        if study.trials:
            raise ValueError(
                f"storage: study {study.study_name!r} in {storage!r} exists and was not made by "
                "ppr_rs.tune; choose another study_name"
            )
        study.set_user_attr(_META, meta)
    elif stored != meta:
        diff = sorted(k for k in set(stored) | set(meta) if stored.get(k) != meta.get(k))
        raise ValueError(
            f"storage: study {study.study_name!r} was made with other settings (differs in "
            f"{', '.join(diff)}); use another study_name to start a new study"
        )
    return study


def _sampler(optuna: Any, n_obj: int, seed: int, population: int, n_done: int, cons: bool) -> Any:
    s = int(np.random.SeedSequence([seed, n_done]).generate_state(1)[0])
    cf = _constraint_values if cons else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constraints_func / constant_liar are "experimental"
        if n_obj == 1:
            return optuna.samplers.TPESampler(seed=s, constraints_func=cf, constant_liar=True)
        return optuna.samplers.NSGAIISampler(
            seed=s, population_size=population, constraints_func=cf
        )


def _constraint_values(trial: Any) -> list[float]:
    return list(trial.user_attrs.get("constraints", []))


def tune(
    ctrl: Controller,
    objectives: Any = ("rms_error",),
    n_trials: int = 100,
    samples: int = 0,
    plant: Any = None,
    x0: Any = None,
    constraints: Mapping[str, float] | None = None,
    seed: int = 0,
    storage: str | None = None,
    study_name: str | None = None,
    *,
    space: Mapping[str, Any] | None = None,
    population: int | None = None,
    progress: bool | None = None,
    **simulate_kwargs: Any,
) -> TuneResult:
    """Tune the gains of ``ctrl`` for ``objectives`` on the batch engine.

    Parameters
    ----------
    ctrl : PassivityController or FlatnessController
        The base controller: its plan, model and other settings stay; its gains are trial 0.
    objectives : str or sequence of str
        Metrics to minimise, each optionally prefixed ``"mean:"`` (default), ``"p95:"`` or
        ``"max:"`` (statistic over the samples), e.g. ``("effort_l2", "p95:rms_error")``. One
        objective: TPE; several: NSGA-II.
    n_trials : int
        Finished trials wanted in the study (>= 1; a resumed study runs only the missing ones).
    samples : int
        0: the nominal plant alone; N >= 1: N samples drawn once (see the module docstring).
    plant, x0
        As for ``monte_carlo`` (None: the controller's params and ``PAPER_X0``). With
        ``samples=0`` only a fixed plant (``RobotParams``) and a fixed x0 (8 values or
        ``"matched"``).
    constraints : dict, optional
        ``{objective-like key: upper bound}``, e.g. ``{"max:diverged": 0.0}``.
    seed : int
        Seed of the samples (as ``monte_carlo``'s) and of the sampler.
    storage : str, optional
        An Optuna storage URL (``"sqlite:///tune.db"``) to keep and resume the study.
    study_name : str, optional
        Name of the study in ``storage`` (default: derived from the settings).
    space : dict, optional
        Search-space overrides (``ppr_rs._tune_space.build_space``): ``{name: (low, high)}``,
        ``"poles": "real" | "pair"`` for a flatness controller.
    population : int, optional
        Trials asked at once and scored in one batch call (>= 1; default 8 for one objective,
        16 for several — then also NSGA-II's population size).
    progress : bool, optional
        A bar over trials on stderr (None: with tqdm on a terminal).
    **simulate_kwargs
        Passed to ``monte_carlo``: ``t_final, dt, threads, disturbance, state_bound,
        control_rate, control_delay, sensor, actuator, hardware, settle_band``.

    Returns
    -------
    TuneResult

    Raises
    ------
    ImportError
        Optuna is not installed (extra ``tune``).
    TypeError, ValueError
        A bad argument (named in the message), nothing run; a study in ``storage`` made with
        other settings.
    TuneInfeasible
        No trial met the constraints (a ``ValueError``; the message gives the closest trial).
    """
    optuna = _optuna()
    check_instance(
        "ctrl",
        ctrl,
        (PassivityController, FlatnessController),
        "a PassivityController or FlatnessController",
    )
    objs = parse_objectives(objectives)
    cons = parse_constraints(constraints)
    n_want = _check_int("n_trials", n_trials, 1)
    n_samples = _check_int("samples", samples, 0)
    seed_i = _check_int("seed", seed, 0)
    pop = None if population is None else _check_int("population", population, 1)
    pop = pop if pop is not None else (8 if len(objs) == 1 else 16)
    kwargs = _check_kwargs(simulate_kwargs)
    spc = build_space(ctrl, space)
    show = want_progress(progress)
    x0_arg = PAPER_X0 if x0 is None else x0
    if n_samples == 0:
        plant_arg, x0_arg = _nominal_inputs(ctrl, plant, x0_arg)
    else:
        plant_arg = plant

    # The base gains, scored by a plain monte_carlo call, which also draws the samples.
    mc0 = monte_carlo(
        ctrl,
        n=max(1, n_samples),
        seed=seed_i,
        plant=plant_arg,
        x0=x0_arg,
        progress=False,
        **kwargs,
    )
    tables = {
        "plant": mc0.plant,
        "x0": mc0.x0,
        "disturbance": mc0.disturbance,
        "hardware": mc0.hardware,
    }
    bench = _Bench(ctrl, objs, cons, max(1, n_samples), seed_i, tables, kwargs)
    base_score = bench.values(mc0, 1)[0]
    keys = tuple(o.key for o in objs)
    meta = {
        "controller": spc.kind,
        "objectives": [f"{o.stat}:{o.metric}" for o in objs],
        "constraints": [[f"{o.stat}:{o.metric}", b] for o, b in cons],
        "samples": n_samples,
        "space": spc.describe(),
        "seed": seed_i,
        "population": pop,
        "inputs": _digest(bench),
    }
    study = _open_study(optuna, storage, study_name, meta, len(objs), None)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    study.sampler = _sampler(optuna, len(objs), seed_i, pop, len(study.trials), bool(cons))
    have_base = any(t.user_attrs.get("base") for t in done)
    if not have_base:
        study.enqueue_trial(spc.first, user_attrs={"base": True}, skip_if_exists=False)
    interrupted = False
    todo = n_want - len(done)
    bar = _bar(show, max(todo, 0), f"tune[{spc.kind}]")
    try:
        while todo > 0:
            k = min(pop, todo)
            asked = [study.ask() for _ in range(k)]
            ctrls, gains = [], []
            try:
                for t in asked:
                    vals = {
                        p.name: t.suggest_float(p.name, p.low, p.high, log=True) for p in spc.params
                    }
                    if t.user_attrs.get("base"):
                        g = _own_gains(ctrl)
                        ctrls.append(ctrl)
                    else:
                        g = spc.gains(vals)
                        c = make_controller(ctrl, g)
                        if isinstance(c, FlatnessController):
                            g = {"poles": g["poles"], "beta": np.array(c.beta)}
                        ctrls.append(c)
                    gains.append(g)
                is_base = [bool(t.user_attrs.get("base")) for t in asked]
                rest = [c for c, b in zip(ctrls, is_base, strict=True) if not b]
                fresh = iter(bench.score(rest) if rest else [])
                scores = [base_score if b else next(fresh) for b in is_base]
            except BaseException:
                for t in asked:
                    study.tell(t, state=optuna.trial.TrialState.FAIL)
                raise
            for t, g, (vals_o, vals_c) in zip(asked, gains, scores, strict=True):
                t.set_user_attr("gains", gains_jsonable(g))
                t.set_user_attr("constraints", vals_c)
                study.tell(t, vals_o if len(vals_o) > 1 else vals_o[0])
            todo -= k
            bar.update(k)
    except KeyboardInterrupt:
        interrupted = True
        warnings.warn("tune: interrupted; the trials done are kept", RuntimeWarning, stacklevel=2)
    finally:
        bar.close()
    return read_result(optuna, ctrl, spc, study, keys, n_samples, interrupted)


def _bar(show: bool, total: int, desc: str) -> Any:
    if show:
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit="trial", file=sys.stderr, dynamic_ncols=True)

    class _No:
        def update(self, k: int) -> None:
            pass

        def close(self) -> None:
            pass

    return _No()
