"""The robustness study the paper leaves open: PBC versus flatness control under uncertainty.

``ppr-rs robustness --out DIR`` (``main``) runs both controllers of the paper on common random
numbers — the same sampled plants, initial states and disturbances for both — at several levels
of parametric uncertainty and of additive input disturbance, then writes figures, ``report.md``
and ``report.json`` with the paired comparison. Everything is produced in a temporary directory
and moved into ``DIR`` only when complete.

Study design (the defaults; see ``StudyConfig``):

* the paper's Section 5 manoeuvre: rest-to-rest from (0.5, 0.5) m to (1.5, 1.5) m between
  t = 10 s and 30 s with theta2 held at pi/4, simulated over 40 s with dt = 1 ms;
* both controllers with their default gains and the nominal model ``RobotParams()``; the plant
  is sampled, the controllers are not (the mismatch);
* initial state around the paper's ``(0.4, 0.4, 0.6, 0.6, 0, 0, 0, 0)``: xB, yB uniform in
  0.4 ± 0.1 m and theta, theta2 uniform in 0.6 ± 0.1 rad, at rest, in every condition;
* uncertainty level L: each of M, m, l, I, K independently uniform in nominal × [1 - L, 1 + L];
* disturbance level A (nominal plant): constant biases on F1, F2 uniform in ±A N and on T in
  ±A/2 N·m, steps on F1, F2 of amplitude uniform in ±A N at a time uniform in [10, 30] s, and a
  sinusoidal torque of amplitude uniform in [0, A/2] N·m, frequency uniform in [0.5, 5] rad/s
  and phase uniform in [0, 2 pi) rad;
* success: the sample did not diverge and ``final_error <= 0.01``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from . import plan
from ._validate import PAPER_X0, steps_for
from .control import FlatnessController, PassivityController
from .metrics import METRIC_NAMES
from .monte_carlo import VALUE_METRICS, MCResult, monte_carlo, relative_ranges
from .params import RobotParams
from .sim import simulate

__all__ = ["Condition", "StudyConfig", "build_parser", "main", "paired_stats", "run_study"]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController

CONTROLLERS: tuple[str, ...] = ("pbc", "flatness")
LABELS: dict[str, str] = {"pbc": "PBC", "flatness": "flatness"}
COLORS: dict[str, str] = {"pbc": "tab:blue", "flatness": "tab:orange"}

#: Axis labels with units, per metric.
METRIC_LABELS: dict[str, str] = {
    "rms_error": "RMS flat-output error [m, rad]",
    "max_error": "max flat-output error [m, rad]",
    "final_error": "final flat-output error [m, rad]",
    "effort_l2": "effort sqrt(∫|u|² dt) [N·s^½]",
    "effort_peak": "peak input max|F1|,|F2|,|T| [N, N·m]",
    "max_deflection": "max arm deflection |θ2 − θ| [rad]",
}

#: Growth factors within this ratio of each other count as equally sensitive.
SIMILAR = 1.1

DIST_XLABEL = "disturbance amplitude A [N; torque A/2 N·m]"

#: Files the study writes.
OUTPUT_FILES: tuple[str, ...] = (
    "report.md",
    "report.json",
    "uncertainty_distributions.png",
    "disturbance_distributions.png",
    "success_rate.png",
    "error_bands_uncertainty.png",
    "error_bands_disturbance.png",
    "paired_ratio.png",
)


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Settings of the study.

    Parameters
    ----------
    n : int
        Samples per condition (both controllers integrate the same ``n`` samples).
    seed : int
        Root seed; every condition uses it (common random numbers across controllers and,
        for the uniform ranges, across levels).
    threads : int or None
        Rayon threads (None: all cores).
    levels : tuple of float
        Parametric uncertainty half-widths as fractions (0.2 for ±20 %).
    disturbance_levels : tuple of float
        Disturbance amplitudes A [N; torques A/2 N·m].
    t_final, dt : float
        Horizon and RK4 step [s].
    band_samples : int
        Samples per condition simulated in full for the error bands.
    band_every : int
        ``record_every`` of those simulations.
    success_tol : float
        ``final_error`` below which a non-diverged sample counts as a success [m, rad].
    x0_spread : tuple of float
        Half-widths of the uniform initial (xB, yB) [m] and (theta, theta2) [rad] around the
        paper's initial condition.
    bootstrap : int
        Bootstrap resamples for the confidence interval of the median ratio.
    """

    n: int = 500
    seed: int = 0
    threads: int | None = None
    levels: tuple[float, ...] = (0.0, 0.05, 0.10, 0.20, 0.50)
    disturbance_levels: tuple[float, ...] = (0.05, 0.2, 0.5)
    t_final: float = 40.0
    dt: float = 1e-3
    band_samples: int = 20
    band_every: int = 50
    success_tol: float = 1e-2
    x0_spread: tuple[float, float] = (0.1, 0.1)
    bootstrap: int = 1000


QUICK = StudyConfig(
    n=12, levels=(0.1, 0.5), disturbance_levels=(0.2,), band_samples=3, bootstrap=200
)


@dataclasses.dataclass(frozen=True)
class Condition:
    """One cell of the study: a sweep, its level and the sampling specs."""

    sweep: str  # "uncertainty" or "disturbance"
    level: float
    label: str
    plant: dict[str, tuple[float, float]]
    disturbance: dict[str, tuple[float, float]] | None


def conditions(cfg: StudyConfig, nominal: RobotParams) -> list[Condition]:
    """The study's conditions, uncertainty levels first."""
    out = [
        Condition(
            "uncertainty",
            lev,
            f"±{100 * lev:g} %",
            relative_ranges(nominal, lev) if lev > 0 else {},
            None,
        )
        for lev in cfg.levels
    ]
    for a in cfg.disturbance_levels:
        d = {
            "constant_F1": (-a, a),
            "constant_F2": (-a, a),
            "constant_T": (-a / 2, a / 2),
            "step_F1": (-a, a),
            "step_time_F1": (10.0, 30.0),
            "step_F2": (-a, a),
            "step_time_F2": (10.0, 30.0),
            "sin_amp_T": (0.0, a / 2),
            "sin_freq_T": (0.5, 5.0),
            "sin_phase_T": (0.0, 2 * math.pi),
        }
        out.append(Condition("disturbance", a, f"A = {a:g}", {}, d))
    return out


def x0_spec(cfg: StudyConfig) -> dict[str, tuple[float, float]]:
    """Uniform initial positions and angles around the paper's initial condition."""
    dp, da = cfg.x0_spread
    x = PAPER_X0
    return {
        "xB": (x[0] - dp, x[0] + dp),
        "yB": (x[1] - dp, x[1] + dp),
        "theta": (x[2] - da, x[2] + da),
        "theta2": (x[3] - da, x[3] + da),
    }


# ----------------------------------------------------------------------------- statistics


def paired_stats(
    a: MCResult,
    b: MCResult,
    metric: str,
    rng: np.random.Generator,
    n_boot: int = 1000,
) -> dict[str, Any]:
    """Paired comparison of ``metric`` between two runs on the same samples (lower is better).

    Parameters
    ----------
    a, b : MCResult
        Runs of two controllers with identical samples (``a`` the reference, PBC in the study).
    metric : str
        A real-valued metric name.
    rng : numpy.random.Generator
        For the bootstrap.
    n_boot : int
        Bootstrap resamples.

    Returns
    -------
    dict
        ``n_pairs`` (neither diverged), ``median_ratio`` of ``b / a`` (the exponential of the
        median log ratio: for an even count, the geometric mean of the two middle ratios) with a
        bootstrap 95 % ``ratio_ci``, ``median_diff`` (``b - a``), ``frac_b_better``,
        ``frac_a_better`` and ``frac_tie`` over those pairs, ``frac_b_better_all`` /
        ``frac_a_better_all`` over all samples counting a divergence as worse, and
        ``sign_test_p`` (two-sided, on the pairs).
    """
    va, vb = a.metrics[metric], b.metrics[metric]
    both = ~a.diverged & ~b.diverged & np.isfinite(va) & np.isfinite(vb)
    xa, xb = va[both], vb[both]
    k = int(xa.size)
    out: dict[str, Any] = {"n_pairs": k}
    b_better = xb < xa
    a_better = xa < xb
    only_a_div = a.diverged & ~b.diverged
    only_b_div = b.diverged & ~a.diverged
    n = a.n
    out["frac_b_better_all"] = float((np.sum(b_better) + np.sum(only_a_div)) / n)
    out["frac_a_better_all"] = float((np.sum(a_better) + np.sum(only_b_div)) / n)
    if k == 0:
        out.update(
            median_ratio=math.nan,
            ratio_ci=[math.nan, math.nan],
            median_diff=math.nan,
            frac_b_better=math.nan,
            frac_a_better=math.nan,
            frac_tie=math.nan,
            sign_test_p=math.nan,
            n_ratio=0,
        )
        return out
    pos = (xa > 0) & (xb > 0)
    logr = np.log(xb[pos] / xa[pos])
    out["n_ratio"] = int(logr.size)
    if logr.size:
        out["median_ratio"] = float(np.exp(np.median(logr)))
        idx = rng.integers(0, logr.size, size=(n_boot, logr.size))
        meds = np.median(logr[idx], axis=1)
        lo, hi = np.quantile(meds, [0.025, 0.975])
        out["ratio_ci"] = [float(np.exp(lo)), float(np.exp(hi))]
    else:
        out["median_ratio"] = math.nan
        out["ratio_ci"] = [math.nan, math.nan]
    out["median_diff"] = float(np.median(xb - xa))
    nb, na = int(np.sum(b_better)), int(np.sum(a_better))
    out["frac_b_better"] = nb / k
    out["frac_a_better"] = na / k
    out["frac_tie"] = (k - nb - na) / k
    out["sign_test_p"] = _sign_test(nb, na)
    return out


def _sign_test(wins: int, losses: int) -> float:
    """Two-sided exact binomial sign test p-value (ties dropped)."""
    m = wins + losses
    if m == 0:
        return math.nan
    kk = min(wins, losses)
    # P(X <= kk) for X ~ Bin(m, 1/2), doubled; in log space to stay finite for large m.
    logs = [
        math.lgamma(m + 1) - math.lgamma(i + 1) - math.lgamma(m - i + 1) - m * math.log(2.0)
        for i in range(kk + 1)
    ]
    top = max(logs)
    tail = math.exp(top) * sum(math.exp(v - top) for v in logs)
    return float(min(1.0, 2.0 * tail))


def success_rate(mc: MCResult, tol: float) -> float:
    """Fraction of samples that did not diverge and ended within ``tol`` of the goal."""
    ok = ~mc.diverged & (np.nan_to_num(mc.metrics["final_error"], nan=np.inf) <= tol)
    return float(np.mean(ok))


# ----------------------------------------------------------------------------- the study


@dataclasses.dataclass
class CellResult:
    """Both controllers' runs of one condition, plus their error bands."""

    condition: Condition
    runs: dict[str, MCResult]
    band_t: FloatArray
    bands: dict[str, FloatArray]  # (k, n_records) |e(t)|, NaN after divergence
    paired: dict[str, dict[str, Any]]


def _error_band(
    ctrl: Controller, mc: MCResult, idx: Sequence[int], cfg: StudyConfig, threads: int
) -> tuple[FloatArray, FloatArray]:
    n_rec = steps_for(cfg.t_final, cfg.dt) // cfg.band_every + 1

    def one(i: int) -> FloatArray:
        res = simulate(
            ctrl,
            t_final=cfg.t_final,
            dt=cfg.dt,
            record_every=cfg.band_every,
            state_bound=mc.state_bound,
            **mc.sample_kwargs(i),
        )
        e = np.full(n_rec, np.nan)
        err = np.linalg.norm(res.flat_error, axis=1)
        e[: min(n_rec, err.size)] = err[:n_rec]
        return e

    with ThreadPoolExecutor(max_workers=threads) as pool:  # simulate releases the GIL
        rows = list(pool.map(one, idx))
    t = np.arange(n_rec, dtype=np.float64) * (cfg.dt * cfg.band_every)
    return t, np.vstack(rows).astype(np.float64)


def run_study(cfg: StudyConfig, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run every condition for both controllers; return the cells and the computed report data.

    Parameters
    ----------
    cfg : StudyConfig
        The study settings.
    log : callable
        Receives one progress line at a time.

    Returns
    -------
    dict
        ``cells`` (list of ``CellResult``), ``data`` (the JSON-ready report data), ``controllers``.
    """
    t_start = time.perf_counter()
    nominal = RobotParams()
    traj = plan.rest_to_rest()
    ctrls: dict[str, Controller] = {
        "pbc": PassivityController(nominal, traj),
        "flatness": FlatnessController(nominal, traj),
    }
    threads = cfg.threads if cfg.threads is not None else max(1, os.cpu_count() or 1)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0xB007]))
    conds = conditions(cfg, nominal)
    cells: list[CellResult] = []
    for ci, cond in enumerate(conds):
        runs: dict[str, MCResult] = {}
        for name, ctrl in ctrls.items():
            mc = monte_carlo(
                ctrl,
                n=cfg.n,
                seed=cfg.seed,
                plant=cond.plant,
                x0=x0_spec(cfg),
                t_final=cfg.t_final,
                dt=cfg.dt,
                threads=threads,
                disturbance=cond.disturbance,
                progress=False,
            )
            runs[name] = mc
            log(
                f"[{time.perf_counter() - t_start:6.1f} s] {ci + 1}/{len(conds)} "
                f"{cond.sweep} {cond.label}: {LABELS[name]:8s} {cfg.n} samples in "
                f"{mc.wall_time:.1f} s, {int(np.sum(mc.diverged))} diverged"
            )
        a, b = runs["pbc"], runs["flatness"]
        same = np.array_equal(a.plant, b.plant) and np.array_equal(a.x0, b.x0)
        if a.disturbance is None or b.disturbance is None:
            same = same and a.disturbance is None and b.disturbance is None
        else:
            same = same and np.array_equal(a.disturbance, b.disturbance)
        if not same:  # pragma: no cover - guaranteed by the sampling design
            raise RuntimeError("the two controllers did not see the same samples")
        idx = list(range(min(cfg.band_samples, cfg.n)))
        bands: dict[str, FloatArray] = {}
        band_t = np.zeros(0)
        for name, ctrl in ctrls.items():
            band_t, bands[name] = _error_band(ctrl, runs[name], idx, cfg, threads)
        paired = {m: paired_stats(a, b, m, rng, cfg.bootstrap) for m in VALUE_METRICS}
        cells.append(CellResult(cond, runs, band_t, bands, paired))
    wall = time.perf_counter() - t_start
    log(f"[{wall:6.1f} s] simulations done")
    data = _report_data(cfg, cells, ctrls, nominal, wall, threads)
    return {"cells": cells, "data": data, "controllers": ctrls}


def _report_data(
    cfg: StudyConfig,
    cells: list[CellResult],
    ctrls: dict[str, Controller],
    nominal: RobotParams,
    wall: float,
    threads: int,
) -> dict[str, Any]:
    from . import __version__

    cond_rows = []
    for cell in cells:
        c = cell.condition
        row: dict[str, Any] = {
            "sweep": c.sweep,
            "level": c.level,
            "label": c.label,
            "plant_ranges": c.plant,
            "disturbance_ranges": c.disturbance,
            "controllers": {},
            "paired_flatness_vs_pbc": cell.paired,
        }
        for name, mc in cell.runs.items():
            s = mc.summary()
            row["controllers"][name] = {
                "divergence_rate": s["divergence_rate"],
                "n_diverged": s["n_diverged"],
                "success_rate": success_rate(mc, cfg.success_tol),
                "metrics": s["metrics"],
                "t_diverged": s["t_diverged"],
                "wall_time_s": mc.wall_time,
            }
        a, b = cell.runs["pbc"], cell.runs["flatness"]
        row["divergence_pairs"] = {
            "both": int(np.sum(a.diverged & b.diverged)),
            "only_pbc": int(np.sum(a.diverged & ~b.diverged)),
            "only_flatness": int(np.sum(b.diverged & ~a.diverged)),
        }
        cond_rows.append(row)
    data: dict[str, Any] = {
        "generated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "ppr_rs_version": __version__,
        "numpy_version": np.__version__,
        "config": dataclasses.asdict(cfg) | {"threads": threads},
        "nominal_params": dataclasses.asdict(nominal),
        "controllers": {k: v.describe() for k, v in ctrls.items()},
        "x0_ranges": x0_spec(cfg),
        "metric_names": list(METRIC_NAMES),
        "conditions": cond_rows,
        "wall_time_s": wall,
    }
    data["findings"] = _findings(data)
    return data


def _verdict(ratios: list[float], cis: list[list[float]]) -> tuple[str, int, int]:
    """Who is lower in most conditions, counting only CIs that exclude 1."""
    fb = sum(1 for ci in cis if ci[1] < 1.0)
    pb = sum(1 for ci in cis if ci[0] > 1.0)
    if fb > pb and fb > len(ratios) / 2:
        return "flatness", fb, pb
    if pb > fb and pb > len(ratios) / 2:
        return "pbc", fb, pb
    return "neither", fb, pb


def _findings(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Computed statements for the report, per sweep and aspect."""
    out: list[dict[str, Any]] = []
    for sweep in ("uncertainty", "disturbance"):
        rows = [r for r in data["conditions"] if r["sweep"] == sweep]
        if not rows:
            continue
        labels = [r["label"] for r in rows]
        div = {k: [r["controllers"][k]["divergence_rate"] for r in rows] for k in CONTROLLERS}
        only = {
            "pbc": sum(r["divergence_pairs"]["only_pbc"] for r in rows),
            "flatness": sum(r["divergence_pairs"]["only_flatness"] for r in rows),
        }
        if only["pbc"] < only["flatness"]:
            who = "PBC"
        elif only["flatness"] < only["pbc"]:
            who = "flatness"
        else:
            who = "neither"
        rates = "; ".join(
            f"{lab}: PBC {100 * p:.3g} %, flatness {100 * f:.3g} %"
            for lab, p, f in zip(labels, div["pbc"], div["flatness"], strict=True)
        )
        out.append(
            {
                "sweep": sweep,
                "aspect": "divergence",
                "more_robust": who,
                "text": (
                    f"Divergence ({sweep}): {rates}. Samples where only one controller "
                    f"diverged: PBC {only['pbc']}, flatness {only['flatness']}; fewer "
                    f"divergences: {who}."
                ),
            }
        )
        succ = {k: [r["controllers"][k]["success_rate"] for r in rows] for k in CONTROLLERS}
        n_p = sum(1 for p, f in zip(succ["pbc"], succ["flatness"], strict=True) if p > f)
        n_f = sum(1 for p, f in zip(succ["pbc"], succ["flatness"], strict=True) if f > p)
        higher = "pbc" if n_p > n_f else "flatness" if n_f > n_p else "neither"
        rates = "; ".join(
            f"{lab}: PBC {100 * p:.3g} %, flatness {100 * f:.3g} %"
            for lab, p, f in zip(labels, succ["pbc"], succ["flatness"], strict=True)
        )
        out.append(
            {
                "sweep": sweep,
                "aspect": "success",
                "higher": higher,
                "text": (
                    f"Success rate ({sweep}; not diverged and final_error within tolerance): "
                    f"{rates}. Higher in {n_p} condition(s) for PBC and {n_f} for flatness."
                ),
            }
        )
        for metric in VALUE_METRICS:
            ps = [r["paired_flatness_vs_pbc"][metric] for r in rows]
            ratios = [p["median_ratio"] for p in ps]
            cis = [p["ratio_ci"] for p in ps]
            who_m, fb, pb = _verdict(ratios, cis)
            parts = ", ".join(
                f"{lab}: {_fmt(p['median_ratio'])} "
                f"(flatness lower in {_pct(p['frac_b_better'])} of pairs)"
                for lab, p in zip(labels, ps, strict=True)
            )
            name = {"flatness": "flatness", "pbc": "PBC", "neither": "neither controller"}[who_m]
            out.append(
                {
                    "sweep": sweep,
                    "aspect": metric,
                    "lower": who_m,
                    "conditions_flatness_lower": fb,
                    "conditions_pbc_lower": pb,
                    "text": (
                        f"{metric} ({sweep}), median ratio flatness/PBC — {parts}. The 95 % CI "
                        f"excludes 1 in favour of flatness in {fb} and of PBC in {pb} of "
                        f"{len(rows)} conditions: {name} is lower in most conditions."
                    ),
                }
            )
        if len(rows) >= 2:
            first, last = rows[0], rows[-1]
            growth = {}
            for k in CONTROLLERS:
                m0 = first["controllers"][k]["metrics"]["rms_error"]["p50"]
                m1 = last["controllers"][k]["metrics"]["rms_error"]["p50"]
                growth[k] = m1 / m0 if m0 > 0 else math.nan
            finite = {k: v for k, v in growth.items() if math.isfinite(v)}
            if len(finite) < 2:
                less = "neither"
            elif max(finite.values()) <= SIMILAR * min(finite.values()):
                less = "similar"
            else:
                less = min(finite, key=lambda k: finite[k])
            out.append(
                {
                    "sweep": sweep,
                    "aspect": "sensitivity",
                    "less_sensitive": less,
                    "growth": growth,
                    "text": (
                        f"Sensitivity ({sweep}): from {first['label']} to {last['label']} the "
                        f"median rms_error grows by a factor {_fmt(growth['pbc'])} for PBC and "
                        f"{_fmt(growth['flatness'])} for flatness; less sensitive: "
                        + (
                            f"neither (factors within {100 * (SIMILAR - 1):g} % of each other)"
                            if less == "similar"
                            else f"{LABELS.get(less, less)}"
                        )
                        + "."
                    ),
                }
            )
    return out


def _fmt(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.3g}"


def _pct(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{100 * v:.3g} %"


# ----------------------------------------------------------------------------- outputs


def write_report(data: dict[str, Any], outdir: Path, command: str) -> None:
    """Write ``report.md`` and ``report.json`` into ``outdir``."""
    with open(outdir / "report.json", "w", encoding="utf-8") as fh:
        json.dump(_jsonable(data), fh, indent=2, allow_nan=False)
        fh.write("\n")
    cfg = data["config"]
    lines = [
        "# Robustness of passivity-based and flatness-based control (Monte-Carlo)",
        "",
        f"Generated by `{command}` ({data['generated']}, ppr_rs {data['ppr_rs_version']}, "
        f"{cfg['threads']} thread(s), {data['wall_time_s']:.1f} s). {cfg['n']} samples per "
        f"condition and controller, seed {cfg['seed']}.",
        "",
        "## Setup",
        "",
        "- Manoeuvre: the paper's Section 5 rest-to-rest motion of the flat outputs from "
        "(0.5 m, 0.5 m) to (1.5 m, 1.5 m) between t = 10 s and 30 s, theta2 held at pi/4; "
        f"horizon {cfg['t_final']:g} s, RK4 step {cfg['dt']:g} s.",
        f"- Controllers (default gains): {_describe(data['controllers'])}. Both use the "
        "nominal model "
        + ", ".join(f"{k} = {v:g}" for k, v in data["nominal_params"].items())
        + " (kg, kg, m, kg·m², N·m/rad); only the plant is sampled.",
        "- Initial state: "
        + ", ".join(f"{k} ~ U({lo:g}, {hi:g})" for k, (lo, hi) in data["x0_ranges"].items())
        + " (m, rad), at rest, in every condition.",
        "- Uncertainty level ±L: each of M, m, l, I, K independently uniform in "
        "nominal × [1 − L, 1 + L], no disturbance.",
        "- Disturbance level A (nominal plant): constant biases F1, F2 ~ U(−A, A) N and "
        "T ~ U(−A/2, A/2) N·m; steps on F1, F2 of U(−A, A) N at U(10, 30) s; a torque "
        "sinusoid of amplitude U(0, A/2) N·m, frequency U(0.5, 5) rad/s, phase U(0, 2π) rad.",
        "- Common random numbers: both controllers integrate exactly the same sampled plants, "
        "initial states and disturbances (checked for every condition); each sample is a pair.",
        "- Metrics (flat-output error e = (xB − xB*, yB − yB*, theta2 − theta2*), "
        "u = (F1, F2, T), on every RK4 step): rms_error = sqrt(mean |e|²), max_error = max |e|, "
        "final_error = |e(t_final)|, effort_l2 = sqrt(∫|u|² dt), effort_peak = max "
        "max(|F1|, |F2|, |T|), max_deflection = max |theta2 − theta|. Lower is better for all.",
        f"- Success: not diverged and final_error ≤ {cfg['success_tol']:g}. Divergence: a "
        "non-finite state or an entry beyond the state bound before t_final.",
        "- Paired comparison over the samples where neither diverged: the median of the "
        "per-sample ratio flatness/PBC (95 % bootstrap interval), the fraction of pairs where "
        "each controller is lower, and a two-sided sign test.",
        "",
        "## Findings",
        "",
    ]
    for f in data["findings"]:
        lines.append(f"- {f['text']}")
    lines.append("")
    titles = (("uncertainty", "Parametric uncertainty"), ("disturbance", "Disturbances"))
    for sweep, title in titles:
        rows = [r for r in data["conditions"] if r["sweep"] == sweep]
        if not rows:
            continue
        lines += [
            f"## {title}",
            "",
            "| condition | diverged PBC | diverged flatness | success PBC | success flatness "
            "| median rms_error PBC | median rms_error flatness |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for r in rows:
            p, f = r["controllers"]["pbc"], r["controllers"]["flatness"]
            lines.append(
                f"| {r['label']} | {_pct(p['divergence_rate'])} | {_pct(f['divergence_rate'])} "
                f"| {_pct(p['success_rate'])} | {_pct(f['success_rate'])} "
                f"| {_fmt(p['metrics']['rms_error']['p50'])} "
                f"| {_fmt(f['metrics']['rms_error']['p50'])} |"
            )
        lines += [
            "",
            "Paired median ratio flatness/PBC [95 % CI] and share of pairs where flatness is "
            "lower (below 1 and above 50 %: flatness better):",
            "",
            "| condition | " + " | ".join(VALUE_METRICS) + " |",
            "|---|" + "---:|" * len(VALUE_METRICS),
        ]
        for r in rows:
            cells = []
            for m in VALUE_METRICS:
                ps = r["paired_flatness_vs_pbc"][m]
                lo, hi = ps["ratio_ci"]
                cells.append(
                    f"{_fmt(ps['median_ratio'])} [{_fmt(lo)}, {_fmt(hi)}], "
                    f"{_pct(ps['frac_b_better'])}"
                )
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "Quantiles over the non-diverged samples (5 / 50 / 95 %):",
            "",
            "| condition | controller | " + " | ".join(VALUE_METRICS) + " |",
            "|---|---|" + "---:|" * len(VALUE_METRICS),
        ]
        for r in rows:
            for k in CONTROLLERS:
                ms = r["controllers"][k]["metrics"]
                vals = [
                    f"{_fmt(ms[m]['p5'])} / {_fmt(ms[m]['p50'])} / {_fmt(ms[m]['p95'])}"
                    for m in VALUE_METRICS
                ]
                lines.append(f"| {r['label']} | {LABELS[k]} | " + " | ".join(vals) + " |")
        lines.append("")
    lines += [
        "## Figures",
        "",
        "- `uncertainty_distributions.png`, `disturbance_distributions.png`: metric "
        "distributions per level (box: quartiles, whiskers: 5–95 %), non-diverged samples.",
        "- `success_rate.png`: success and non-divergence rates versus uncertainty and "
        "disturbance level.",
        f"- `error_bands_uncertainty.png`, `error_bands_disturbance.png`: |e(t)| median and "
        f"10–90 % band over the first {cfg['band_samples']} samples of each condition "
        f"(simulated with record_every = {cfg['band_every']}).",
        "- `paired_ratio.png`: distribution of the per-sample ratio rms_error flatness/PBC.",
        "",
        "![metric distributions under parametric uncertainty](uncertainty_distributions.png)",
        "![metric distributions under disturbances](disturbance_distributions.png)",
        "![success rate](success_rate.png)",
        "![error bands, uncertainty](error_bands_uncertainty.png)",
        "![error bands, disturbances](error_bands_disturbance.png)",
        "![paired ratio](paired_ratio.png)",
        "",
    ]
    (outdir / "report.md").write_text("\n".join(lines), encoding="utf-8")


def _describe(ctrls: dict[str, dict[str, Any]]) -> str:
    p, f = ctrls["pbc"], ctrls["flatness"]
    lam = ", ".join(f"{v:g}" for v in p["lam"])
    kv = ", ".join(f"{v:g}" for v in p["kv"])
    rows = [tuple(float(v) for v in row) for row in f["beta"]]
    if len(set(rows)) == 1:
        beta = "(" + ", ".join(f"{v:g}" for v in rows[0]) + ") for each flat output"
    else:
        beta = "; ".join("(" + ", ".join(f"{v:g}" for v in r) + ")" for r in rows)
    return (
        f"PBC with Λ = diag({lam}) 1/s and Kv = diag({kv}); flatness with Hurwitz "
        f"coefficients (b0, b1, b2, b3) = {beta}"
    )


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, complex):
        return [v.real, v.imag]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    return v


def write_figures(cells: list[CellResult], cfg: StudyConfig, outdir: Path) -> None:
    """Write the study's figures (matplotlib, Agg canvas, no pyplot state) into ``outdir``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def save(fig: Figure, name: str) -> None:
        FigureCanvasAgg(fig)
        fig.savefig(outdir / name, dpi=110)

    for sweep, xlabel, fname in (
        ("uncertainty", "parametric uncertainty ±L [%]", "uncertainty_distributions.png"),
        ("disturbance", DIST_XLABEL, "disturbance_distributions.png"),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        fig = Figure(figsize=(13, 7.5), layout="constrained")
        axes = fig.subplots(2, 3).ravel()
        for ax, metric in zip(axes, VALUE_METRICS, strict=True):
            for j, k in enumerate(CONTROLLERS):
                data = []
                for c in sel:
                    v = c.runs[k].metrics[metric]
                    v = v[~c.runs[k].diverged & np.isfinite(v) & (v > 0)]
                    data.append(v if v.size else np.array([np.nan]))
                pos = np.arange(len(sel)) + (j - 0.5) * 0.36
                if sel:
                    bp = ax.boxplot(
                        data,
                        positions=pos,
                        widths=0.32,
                        whis=(5, 95),
                        showfliers=False,
                        patch_artist=True,
                    )
                    for patch in bp["boxes"]:
                        patch.set_facecolor(COLORS[k])
                        patch.set_alpha(0.6)
                ax.plot([], [], color=COLORS[k], lw=6, alpha=0.6, label=LABELS[k])
            ax.set_xticks(np.arange(len(sel)))
            scale = 100.0 if sweep == "uncertainty" else 1.0
            ax.set_xticklabels([f"{scale * c.condition.level:g}" for c in sel])
            ax.set_yscale("log")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(METRIC_LABELS[metric])
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best")
        fig.suptitle(f"Metric distributions by {sweep} level (non-diverged samples, n = {cfg.n})")
        save(fig, fname)

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axs = fig.subplots(1, 2)
    for ax, sweep, xlabel in (
        (axs[0], "uncertainty", "parametric uncertainty ±L [%]"),
        (axs[1], "disturbance", DIST_XLABEL),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        x = np.array([c.condition.level * (100 if sweep == "uncertainty" else 1) for c in sel])
        for k in CONTROLLERS:
            succ = [100 * success_rate(c.runs[k], cfg.success_tol) for c in sel]
            alive = [100 * (1 - c.runs[k].divergence_rate) for c in sel]
            ax.plot(x, succ, "o-", color=COLORS[k], label=f"{LABELS[k]}: success")
            ax.plot(x, alive, "s--", color=COLORS[k], alpha=0.6, label=f"{LABELS[k]}: not diverged")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("rate [%]")
        ax.set_ylim(-3, 103)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"Success (final_error ≤ {cfg.success_tol:g}, not diverged) and divergence")
    save(fig, "success_rate.png")

    for sweep, fname in (
        ("uncertainty", "error_bands_uncertainty.png"),
        ("disturbance", "error_bands_disturbance.png"),
    ):
        sel = [c for c in cells if c.condition.sweep == sweep]
        ncol = max(1, min(3, len(sel)))
        nrow = max(1, math.ceil(len(sel) / ncol))
        fig = Figure(figsize=(4.6 * ncol, 3.4 * nrow), layout="constrained")
        axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False).ravel())
        for ax, c in zip(axes, sel, strict=False):
            for k in CONTROLLERS:
                e = c.bands[k]
                with np.errstate(all="ignore"):
                    med = _nanq(e, 0.5)
                    lo, hi = _nanq(e, 0.1), _nanq(e, 0.9)
                ax.fill_between(c.band_t, lo, hi, color=COLORS[k], alpha=0.25, lw=0)
                ax.plot(c.band_t, med, color=COLORS[k], label=f"{LABELS[k]} median")
            ax.set_yscale("log")
            ax.set_xlabel("time t [s]")
            ax.set_ylabel("|e(t)| [m, rad]")
            ax.set_title(f"{sweep} {c.condition.label} ({c.bands['pbc'].shape[0]} samples)")
            ax.axvspan(10.0, 30.0, color="0.9", zorder=0)
            ax.grid(True, alpha=0.3)
        for ax in axes[len(sel) :]:
            ax.set_visible(False)
        if sel:
            axes[0].legend(loc="best", fontsize=8)
        fig.suptitle("Flat-output tracking error: median and 10–90 % band (grey: planned motion)")
        save(fig, fname)

    fig = Figure(figsize=(9, 4.2), layout="constrained")
    ax = fig.subplots()
    data = []
    names = []
    for c in cells:
        a, b = c.runs["pbc"], c.runs["flatness"]
        ok = ~a.diverged & ~b.diverged
        r = b.metrics["rms_error"][ok] / a.metrics["rms_error"][ok]
        r = r[np.isfinite(r) & (r > 0)]
        data.append(r if r.size else np.array([np.nan]))
        tag = "unc." if c.condition.sweep == "uncertainty" else "dist."
        names.append(f"{tag} {c.condition.label}")
    if data:
        ax.boxplot(data, whis=(5, 95), showfliers=False)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(1, len(names) + 1))
    ax.set_xticklabels(names, rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("rms_error ratio flatness / PBC [–]")
    ax.set_title("Paired per-sample ratio (below 1: flatness tracks better)")
    ax.grid(True, alpha=0.3)
    save(fig, "paired_ratio.png")


def _nanq(e: FloatArray, q: float) -> FloatArray:
    out = np.full(e.shape[1], np.nan)
    cols = np.any(np.isfinite(e), axis=0)
    if np.any(cols):
        out[cols] = np.nanquantile(e[:, cols], q, axis=0)
    return out


# ----------------------------------------------------------------------------- CLI


def _levels(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated percentages such as 5,10,20,50, got {text!r}"
        ) from exc
    if not vals or not all(math.isfinite(v) and 0.0 <= v < 100.0 for v in vals):
        raise argparse.ArgumentTypeError(f"levels must be percentages in [0, 100), got {text!r}")
    return tuple(v / 100.0 for v in vals)


def _amplitudes(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated amplitudes such as 0.05,0.2,0.5, got {text!r}"
        ) from exc
    if not all(math.isfinite(v) and v >= 0.0 for v in vals):
        raise argparse.ArgumentTypeError(f"amplitudes must be finite and >= 0, got {text!r}")
    return vals


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def build_parser(prog: str = "ppr-rs robustness") -> argparse.ArgumentParser:
    """The argument parser of ``ppr-rs robustness``."""
    p = argparse.ArgumentParser(
        prog=prog,
        description=(
            "Monte-Carlo robustness study: PBC versus flatness control on common random numbers "
            "under parametric uncertainty and input disturbances; writes figures, report.md "
            "and report.json into --out."
        ),
    )
    p.add_argument("--out", required=True, type=Path, help="output directory (created)")
    p.add_argument("--n", type=_positive_int, default=None, help="samples per condition (500)")
    p.add_argument("--seed", type=_seed, default=None, help="root seed (0)")
    p.add_argument("--threads", type=_positive_int, default=None, help="threads (all cores)")
    p.add_argument(
        "--levels",
        type=_levels,
        default=None,
        help="parametric uncertainty levels in percent, comma-separated (0,5,10,20,50)",
    )
    p.add_argument(
        "--disturbance-levels",
        type=_amplitudes,
        default=None,
        help="disturbance amplitudes A in N, comma-separated (0.05,0.2,0.5); '' for none",
    )
    p.add_argument("--quick", action="store_true", help="a tiny study (for tests)")
    return p


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    """The ``StudyConfig`` for parsed arguments (``--quick`` sets the base)."""
    base = QUICK if args.quick else StudyConfig()
    changes: dict[str, Any] = {}
    if args.n is not None:
        changes["n"] = args.n
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.threads is not None:
        changes["threads"] = args.threads
    if args.levels is not None:
        changes["levels"] = args.levels
    if args.disturbance_levels is not None:
        changes["disturbance_levels"] = args.disturbance_levels
    return dataclasses.replace(base, **changes)


def _check_out(out: Path) -> str | None:
    """Why ``out`` cannot receive the results, or None."""
    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a directory"
    anc = out if out.exists() else out.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK | os.X_OK):
        return f"--out {out}: {anc} is not a writable directory"
    return None


def _install(tmp: Path, out: Path) -> None:
    """Move the finished outputs from ``tmp`` into ``out``."""
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(tmp, out)
        except OSError:
            out.mkdir()
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(out, 0o777 & ~umask)  # mkdtemp made it private
            return
    for name in sorted(os.listdir(tmp)):
        shutil.move(str(tmp / name), str(out / name))
    shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """``ppr-rs robustness``: run the study and write its outputs into ``--out``.

    Returns 0 on success, 2 for bad arguments, 1 on failure and 130 when interrupted; nothing
    is written to ``--out`` unless the study completes.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:  # argparse: --help (0) or bad arguments (2)
        return int(exc.code) if isinstance(exc.code, int) else 2
    cfg = config_from_args(args)
    out: Path = args.out
    problem = _check_out(out)
    if problem:
        print(f"ppr-rs robustness: error: {problem}", file=sys.stderr)
        return 2
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(
            "ppr-rs robustness: error: the figures need matplotlib (pip install 'ppr_rs[plot]')",
            file=sys.stderr,
        )
        return 1
    argv_list = sys.argv[1:] if argv is None else argv
    command = "ppr-rs robustness " + " ".join(argv_list)
    n_cond = len(cfg.levels) + len(cfg.disturbance_levels)
    print(
        f"robustness study: {n_cond} conditions x 2 controllers x {cfg.n} samples "
        f"({cfg.t_final:g} s, dt {cfg.dt:g} s), seed {cfg.seed}",
        flush=True,
    )
    parent = out.parent if out.parent.exists() else None
    tmp = Path(tempfile.mkdtemp(prefix=".robustness-", dir=parent))
    try:
        study = run_study(cfg, log=lambda s: print(s, flush=True))
        write_figures(study["cells"], cfg, tmp)
        write_report(study["data"], tmp, command)
        _install(tmp, out)
    except KeyboardInterrupt:
        shutil.rmtree(tmp, ignore_errors=True)
        print("ppr-rs robustness: interrupted; nothing written", file=sys.stderr)
        return 130
    except Exception as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        print(f"ppr-rs robustness: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    for f in study["data"]["findings"]:
        if f["aspect"] in ("divergence", "success", "rms_error", "sensitivity"):
            print("  " + f["text"])
    print(f"wrote {', '.join(OUTPUT_FILES)} to {out}", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
