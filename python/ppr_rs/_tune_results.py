"""The results of ``ppr_rs.tune``: the trials read back from the study, the Pareto set and
the best point."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._tune_space import Space
from .control import FlatnessController, PassivityController

__all__ = ["TuneInfeasible", "TuneResult", "gains_jsonable", "make_controller", "read_result"]

Controller = PassivityController | FlatnessController


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes
    ----------
    controller : PassivityController or FlatnessController
        The base controller with the best gains (several objectives: the Pareto point with the
        least first objective).
    gains : dict
        The best gains: ``lam`` (4,) and ``kv`` (3,) for a PBC; ``poles`` (3, 4) complex [1/s]
        (None for the base trial of a controller given by ``beta``) and ``beta`` (3, 4) for a
        flatness controller.
    values : dict of str to float
        The objectives (keys as given) at the best trial.
    study : optuna.Study
        The Optuna study (every trial, with its gains and values in ``user_attrs``).
    pareto : list of dict
        The feasible non-dominated trials with finite objectives, by increasing first objective,
        each ``{"trial", "gains", "values", "controller"}`` (one objective: the best alone).
    trials : list of dict
        Every finished trial of the study, as ``pareto``'s entries plus ``"feasible"`` and
        ``"constraints"`` (each constraint's value minus its bound; <= 0 is met).
    objectives : tuple of str
        The objectives as given.
    samples : int
        Samples per trial (0: the nominal plant).
    n_trials : int
        Finished trials in the study.
    interrupted : bool
        Ctrl-C ended the study before ``n_trials``.
    base : dict
        The first trial (the base controller's own gains), as a ``trials`` entry.
    """

    controller: Controller
    gains: dict[str, Any]
    values: dict[str, float]
    study: Any
    pareto: list[dict[str, Any]]
    trials: list[dict[str, Any]]
    objectives: tuple[str, ...]
    samples: int
    n_trials: int
    interrupted: bool
    base: dict[str, Any]


class TuneInfeasible(ValueError):
    """No finished trial met the constraints; ``study`` holds every trial."""

    def __init__(self, message: str, study: Any = None) -> None:
        super().__init__(message)
        self.study = study


def gains_jsonable(gains: Mapping[str, Any]) -> dict[str, Any]:
    """``gains`` as JSON-able lists (a complex pole as ``[re, im]``)."""
    out: dict[str, Any] = {}
    for k, v in gains.items():
        if v is None:
            out[k] = None
            continue
        arr = np.asarray(v)
        if np.iscomplexobj(arr):
            out[k] = np.stack([arr.real, arr.imag], axis=-1).tolist()
        else:
            out[k] = arr.astype(np.float64).tolist()
    return out


def _gains_from_json(kind: str, data: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        if v is None:
            out[k] = None
        elif k == "poles":
            a = np.asarray(v, dtype=np.float64)
            out[k] = a[..., 0] + 1j * a[..., 1]
        else:
            out[k] = np.asarray(v, dtype=np.float64)
    return out


def make_controller(ctrl: Controller, gains: Mapping[str, Any]) -> Controller:
    """``ctrl`` with ``gains`` (``TuneResult.gains`` form)."""
    if isinstance(ctrl, PassivityController):
        return ctrl.replace(lam=gains["lam"], kv=gains["kv"])
    if gains.get("poles") is not None:
        return ctrl.replace(poles=gains["poles"])
    return ctrl.replace(beta=gains["beta"])


def _entry(ctrl: Controller, kind: str, t: Any, keys: tuple[str, ...]) -> dict[str, Any]:
    gains = _gains_from_json(kind, t.user_attrs["gains"])
    cons = list(t.user_attrs.get("constraints", []))
    return {
        "trial": t.number,
        "gains": gains,
        "values": dict(zip(keys, (float(v) for v in t.values), strict=True)),
        "controller": make_controller(ctrl, gains),
        "feasible": all(c <= 0.0 for c in cons),
        "constraints": cons,
    }


def _pareto(entries: list[dict[str, Any]], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    cand = [
        e for e in entries if e["feasible"] and all(math.isfinite(e["values"][k]) for k in keys)
    ]
    front = []
    for e in cand:
        v = [e["values"][k] for k in keys]
        dominated = False
        for o in cand:
            w = [o["values"][k] for k in keys]
            if all(a <= b for a, b in zip(w, v, strict=True)) and any(
                a < b for a, b in zip(w, v, strict=True)
            ):
                dominated = True
                break
        if not dominated:
            front.append(e)
    # One entry per distinct point (a repeated point is kept once, the earliest trial).
    seen: set[tuple[float, ...]] = set()
    out = []
    for e in sorted(front, key=lambda e: ([e["values"][k] for k in keys], e["trial"])):
        key = tuple(e["values"][k] for k in keys)
        if key not in seen:
            seen.add(key)
            out.append(e)
    return out


def read_result(
    optuna: Any,
    ctrl: Controller,
    spc: Space,
    study: Any,
    keys: tuple[str, ...],
    n_samples: int,
    interrupted: bool,
) -> TuneResult:
    """The :class:`TuneResult` of the finished trials of ``study``."""
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not done:
        raise KeyboardInterrupt if interrupted else RuntimeError("tune: no trial finished")
    entries = [_entry(ctrl, spc.kind, t, keys) for t in done]
    base = next(
        (e for e, t in zip(entries, done, strict=True) if t.user_attrs.get("base")), entries[0]
    )
    feasible = [e for e in entries if e["feasible"]]
    if not feasible:
        closest = min(entries, key=lambda e: sum(max(c, 0.0) for c in e["constraints"]))
        raise TuneInfeasible(
            f"constraints: no trial of {len(entries)} met the constraints; the closest "
            f"(trial {closest['trial']}) exceeds the bounds by {closest['constraints']} "
            "(constraint value minus bound, in constraint order); loosen the bounds or widen "
            "the search space",
            study,
        )
    if len(keys) == 1:
        best = min(feasible, key=lambda e: (e["values"][keys[0]], e["trial"]))
        pareto = [best]
    else:
        pareto = _pareto(entries, keys)
        best = (
            pareto[0] if pareto else min(feasible, key=lambda e: (e["values"][keys[0]], e["trial"]))
        )
    return TuneResult(
        controller=best["controller"],
        gains=best["gains"],
        values=best["values"],
        study=study,
        pareto=pareto,
        trials=entries,
        objectives=keys,
        samples=n_samples,
        n_trials=len(done),
        interrupted=interrupted,
        base=base,
    )
