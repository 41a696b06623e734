"""The digital-hardware sweeps of the robustness study: control rate, encoder noise, input limits.

Each sweep runs both controllers on common random numbers: the same ``hw_n`` plants (every
parameter uniform in nominal × [1 − U, 1 + U], ``U = hw_uncertainty``, ±10 % by default, drawn
as in the parametric conditions), the same initial states and, in the noise sweep, the same noise
streams (sample ``i`` of seed ``seed``), in every cell of every sweep. What changes from cell to
cell is one hardware quantity:

* ``rate``: the control rate f [Hz] (zero-order hold, ``rate_delay`` periods of delay, exact
  measurements);
* ``noise``: Gaussian position noise of standard deviation sigma on every coordinate (sigma rad
  on theta, theta2 and the same number in m on xB, yB), rates from the backward difference of the
  measured positions, at ``noise_rate`` Hz with ``hw_delay`` periods of delay;
* ``limits``: the command clipped to ± factor × the controller's unconstrained peaks (per input,
  the peak |F1|, |F2|, |T| of its nominal continuous closed-loop run from the scenario's initial
  state; ``limit_reference="common"`` takes the larger of the two controllers' peaks for both), at
  ``limit_rate`` Hz with ``hw_delay`` periods of delay.

For each sweep and controller the report gives the *threshold*: walking from the easiest level
(highest rate, lowest noise, loosest limit) towards the hardest, the last level up to which the
success rate stays >= ``THRESHOLD_RATE`` at every level; with the paired comparison flatness vs
PBC on the same samples at that level (:func:`ppr_rs.study.paired_stats` on ``rms_error`` and
:func:`ppr_rs.study.paired_success`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from .control import FlatnessController, PassivityController
from .hardware import Actuator, Sensor
from .monte_carlo import MCResult, monte_carlo, relative_ranges
from .sim import simulate
from .study import (
    CONTROLLERS,
    LABELS,
    check_count,
    check_positive,
    fmt,
    paired_stats,
    paired_success,
    pct,
    same_samples,
    success_rate,
)

if TYPE_CHECKING:
    from .robustness import StudyConfig

__all__ = [
    "HW_SWEEPS",
    "SWEEP_INFO",
    "THRESHOLD_RATE",
    "HardwareCell",
    "hardware_data",
    "hardware_markdown",
    "realisable",
    "reference_peaks",
    "run_hardware",
    "threshold",
    "usable_rates",
    "validate_hardware",
]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController

#: The hardware sweeps, in report order.
HW_SWEEPS: tuple[str, ...] = ("rate", "noise", "limits")
#: Success rate a threshold level must keep (at it and at every easier level).
THRESHOLD_RATE = 0.95
#: Per sweep: title, axis label with units, what the threshold is called, figure file, and
#: whether a larger level is easier.
SWEEP_INFO: dict[str, dict[str, Any]] = {
    "rate": {
        "title": "Control rate",
        "axis": "control rate f [Hz]",
        "threshold": "lowest rate",
        "unit": "Hz",
        "figure": "sweep_rate.png",
        "larger_is_easier": True,
    },
    "noise": {
        "title": "Encoder noise (differenced velocities)",
        "axis": "position noise σ [rad on θ, θ2; m on xB, yB]",
        "threshold": "highest noise",
        "unit": "rad (m)",
        "figure": "sweep_noise.png",
        "larger_is_easier": False,
    },
    "limits": {
        "title": "Force and torque limits",
        "axis": "limit / unconstrained peak [–]",
        "threshold": "tightest limit",
        "unit": "× peak",
        "figure": "sweep_limits.png",
        "larger_is_easier": True,
    },
}
LIMIT_REFERENCES: tuple[str, ...] = ("own", "common")


def validate_hardware(cfg: StudyConfig) -> None:
    """Check the hardware-sweep fields of ``cfg``; ValueError/TypeError naming the field."""
    check_count("hw_n", cfg.hw_n)
    u = check_positive("hw_uncertainty", cfg.hw_uncertainty, allow_zero=True)
    if u >= 1.0:
        raise ValueError(f"hw_uncertainty must be a fraction in [0, 1), got {u}")
    check_count("rate_delay", cfg.rate_delay, 0)
    check_count("hw_delay", cfg.hw_delay, 0)
    for name in ("rates", "noise_levels", "limit_factors"):
        values = getattr(cfg, name)
        if not isinstance(values, tuple):
            raise TypeError(f"{name} must be a tuple of numbers, got {type(values).__name__}")
        if not values:
            raise ValueError(f"{name} must not be empty")
        zero_ok = name == "noise_levels"
        for i, v in enumerate(values):
            check_positive(f"{name}[{i}]", v, allow_zero=zero_ok)
        if len(set(values)) != len(values):
            raise ValueError(f"{name} must not repeat a value, got {values}")
    if cfg.limit_reference not in LIMIT_REFERENCES:
        raise ValueError(
            f"limit_reference must be one of {LIMIT_REFERENCES}, got {cfg.limit_reference!r}"
        )
    dt = cfg.scenario.dt
    for name in ("noise_rate", "limit_rate"):
        f = check_positive(name, getattr(cfg, name))
        if not realisable(f, dt):
            raise ValueError(
                f"{name} = {f:g} Hz: the control period must be a whole number of RK4 steps "
                f"of dt = {dt:g} s"
            )
    if "rate" in cfg.sweeps and not usable_rates(cfg):
        raise ValueError(
            f"rates: none of {', '.join(f'{r:g}' for r in cfg.rates)} Hz has a control period "
            f"that is a whole number of RK4 steps of dt = {dt:g} s"
        )


def realisable(rate: float, dt: float) -> bool:
    """Whether the control period ``1 / rate`` is a whole number (>= 1) of RK4 steps ``dt``."""
    ratio = 1.0 / (rate * dt)
    return ratio >= 1.0 - 1e-9 and abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio)


def usable_rates(cfg: StudyConfig) -> tuple[float, ...]:
    """The rates of the rate sweep the scenario's step can realise (the others are left out,
    and the report says so)."""
    return tuple(float(r) for r in cfg.rates if realisable(float(r), cfg.scenario.dt))


@dataclasses.dataclass
class HardwareCell:
    """Both controllers' runs of one level of one hardware sweep."""

    sweep: str
    level: float
    label: str
    settings: dict[str, dict[str, Any]]  # per controller: the sampled-data keywords (JSON-ready)
    runs: dict[str, MCResult]


def reference_peaks(cfg: StudyConfig, ctrls: dict[str, Controller]) -> dict[str, list[float]]:
    """Per controller, the peaks ``max |F1|, max |F2|, max |T|`` [N, N, N·m] of its nominal
    continuous closed-loop run (the scenario's plant and initial state, horizon and step)."""
    scen = cfg.scenario
    out: dict[str, list[float]] = {}
    for name, ctrl in ctrls.items():
        res = simulate(
            ctrl, x0=scen.initial_state(), plant=scen.plant_params, t_final=cfg.t_final, dt=cfg.dt
        )
        peaks = np.max(np.abs(res.u), axis=0) if res.u.size else np.zeros(3)
        out[name] = [float(v) for v in peaks]
    return out


def _limit_base(cfg: StudyConfig, peaks: dict[str, list[float]]) -> dict[str, list[float]]:
    """The per-input limit at factor 1 for each controller (never below 1e-6)."""
    if cfg.limit_reference == "common":
        common = [max(peaks[k][j] for k in CONTROLLERS) for j in range(3)]
        base = {k: common for k in CONTROLLERS}
    else:
        base = {k: list(peaks[k]) for k in CONTROLLERS}
    return {k: [max(v, 1e-6) for v in vals] for k, vals in base.items()}


def _levels(cfg: StudyConfig, sweep: str) -> list[float]:
    """The sweep's levels from the easiest to the hardest."""
    vals = {"rate": usable_rates(cfg), "noise": cfg.noise_levels, "limits": cfg.limit_factors}[
        sweep
    ]
    return sorted((float(v) for v in vals), reverse=SWEEP_INFO[sweep]["larger_is_easier"])


def _settings(
    cfg: StudyConfig, sweep: str, level: float, base: dict[str, list[float]]
) -> dict[str, dict[str, Any]]:
    """Per controller, the sampled-data keywords of one cell."""
    out: dict[str, dict[str, Any]] = {}
    for k in CONTROLLERS:
        if sweep == "rate":
            s: dict[str, Any] = {"control_rate": level, "control_delay": cfg.rate_delay}
        elif sweep == "noise":
            s = {
                "control_rate": float(cfg.noise_rate),
                "control_delay": cfg.hw_delay,
                "sensor": Sensor(noise_q=level, velocity="difference"),
            }
        else:
            s = {
                "control_rate": float(cfg.limit_rate),
                "control_delay": cfg.hw_delay,
                "actuator": Actuator(limit=tuple(level * v for v in base[k])),
            }
        out[k] = s
    return out


def _label(sweep: str, level: float) -> str:
    if sweep == "rate":
        return f"{level:g} Hz"
    if sweep == "noise":
        return f"σ = {level:g} rad"
    return f"{level:g} × peak"


def _run_cell(
    ctrl: Controller,
    cfg: StudyConfig,
    plant: Any,
    x0: Any,
    settings: dict[str, Any],
    threads: int,
) -> MCResult:
    """``cfg.hw_n`` samples of ``ctrl`` with the sampled-data ``settings`` (none: the
    continuous law), on the batch engine; the same samples and noise streams whatever the
    controller (``seed=cfg.seed``)."""
    return monte_carlo(
        ctrl,
        n=cfg.hw_n,
        seed=cfg.seed,
        plant=plant,
        x0=x0,
        t_final=cfg.t_final,
        dt=cfg.dt,
        threads=threads,
        progress=False,
        **settings,
    )


def run_hardware(
    cfg: StudyConfig,
    ctrls: dict[str, Controller],
    x0: dict[str, Any],
    threads: int,
    log: Callable[[str], None],
    t_start: float,
) -> tuple[list[HardwareCell], dict[str, list[float]]]:
    """Run every requested hardware sweep for both controllers.

    Returns
    -------
    cells : list of HardwareCell
        First the ``"baseline"`` cell (the continuous law on the same samples, exact states,
        no limits; level NaN), then in sweep order each sweep from its easiest level to its
        hardest (none when no hardware sweep runs).
    peaks : dict
        :func:`reference_peaks` (empty when the limits sweep is not run).
    """
    sweeps = [s for s in HW_SWEEPS if s in cfg.sweeps]
    peaks = reference_peaks(cfg, ctrls) if "limits" in sweeps else {}
    base = _limit_base(cfg, peaks) if peaks else {}
    centre = cfg.scenario.plant_params
    plant = relative_ranges(centre, cfg.hw_uncertainty) if cfg.hw_uncertainty > 0 else centre
    plan = [(s, lev) for s in sweeps for lev in _levels(cfg, s)]
    cells: list[HardwareCell] = []
    if plan:  # the baseline: the continuous law on exact states, unlimited, same samples
        runs0 = {name: _run_cell(ctrl, cfg, plant, x0, {}, threads) for name, ctrl in ctrls.items()}
        log(
            f"[{time.perf_counter() - t_start:6.1f} s] baseline (continuous law): "
            + ", ".join(
                f"{LABELS[k]} success {pct(success_rate(mc, cfg.success_tol))}"
                for k, mc in runs0.items()
            )
        )
        cells.append(
            HardwareCell("baseline", math.nan, "continuous", {k: {} for k in ctrls}, runs0)
        )
    for ci, (sweep, level) in enumerate(plan):
        settings = _settings(cfg, sweep, level, base)
        runs: dict[str, MCResult] = {}
        for name, ctrl in ctrls.items():
            mc = _run_cell(ctrl, cfg, plant, x0, settings[name], threads)
            runs[name] = mc
            log(
                f"[{time.perf_counter() - t_start:6.1f} s] {ci + 1}/{len(plan)} {sweep} "
                f"{_label(sweep, level)}: {LABELS[name]:8s} {cfg.hw_n} samples in "
                f"{mc.wall_time:.1f} s, {int(np.sum(mc.diverged))} diverged, success "
                f"{pct(success_rate(mc, cfg.success_tol))}"
            )
        if not same_samples(runs["pbc"], runs["flatness"]):  # pragma: no cover - by design
            raise RuntimeError("the two controllers did not see the same samples")
        cells.append(
            HardwareCell(
                sweep,
                level,
                _label(sweep, level),
                {k: _jsonable_settings(v) for k, v in settings.items()},
                runs,
            )
        )
    return cells, peaks


def _jsonable_settings(s: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, v in s.items():
        if isinstance(v, (Sensor, Actuator)):
            out[key] = dataclasses.asdict(v)
        else:
            out[key] = v
    return out


def threshold(success: list[float], rate: float = THRESHOLD_RATE) -> int:
    """Index of the last level (success rates ordered from the easiest level) up to which every
    success rate is >= ``rate``; -1 when the easiest level already falls short."""
    k = -1
    for i, s in enumerate(success):
        if not s >= rate:
            break
        k = i
    return k


def hardware_data(
    cfg: StudyConfig,
    cells: list[HardwareCell],
    peaks: dict[str, list[float]],
    rng: np.random.Generator,
) -> dict[str, Any]:
    """JSON-ready results of the hardware sweeps: per sweep its rows and thresholds."""
    out: dict[str, Any] = {}
    base_cell = next((c for c in cells if c.sweep == "baseline"), None)
    baseline: dict[str, Any] = {}
    if base_cell is not None:
        for k, mc in base_cell.runs.items():
            rms = mc.summary()["metrics"]["rms_error"]
            baseline[k] = {
                "success_rate": success_rate(mc, cfg.success_tol),
                "divergence_rate": mc.divergence_rate,
                "rms_error_p50": rms["p50"],
                "rms_error_p95": rms["p95"],
            }
        out["baseline"] = baseline
    for sweep in HW_SWEEPS:
        sel = [c for c in cells if c.sweep == sweep]
        if not sel:
            continue
        rows = []
        for c in sel:
            a, b = c.runs["pbc"], c.runs["flatness"]
            row: dict[str, Any] = {"level": c.level, "label": c.label, "controllers": {}}
            for k, mc in c.runs.items():
                s = mc.summary()
                rms = s["metrics"]["rms_error"]
                row["controllers"][k] = {
                    "success_rate": success_rate(mc, cfg.success_tol),
                    "divergence_rate": s["divergence_rate"],
                    "n_diverged": s["n_diverged"],
                    "rms_error_p50": rms["p50"],
                    "rms_error_p95": rms["p95"],
                    "settings": c.settings[k],
                }
            row["paired_rms_error"] = paired_stats(a, b, "rms_error", rng, cfg.bootstrap)
            row["paired_success"] = paired_success(a, b, cfg.success_tol, rng, cfg.bootstrap)
            rows.append(row)
        levels = [r["level"] for r in rows]
        thr: dict[str, Any] = {}
        for k in CONTROLLERS:
            succ = [r["controllers"][k]["success_rate"] for r in rows]
            i = threshold(succ)
            rel_rate = THRESHOLD_RATE * baseline[k]["success_rate"] if baseline else math.nan
            j = threshold(succ, rel_rate) if baseline else -1
            thr[k] = {
                "relative": {
                    "baseline_success_rate": baseline[k]["success_rate"] if baseline else None,
                    "success_rate": rel_rate,
                    "index": j,
                    "level": levels[j] if j >= 0 else None,
                    "label": rows[j]["label"] if j >= 0 else None,
                },
                "index": i,
                "level": levels[i] if i >= 0 else None,
                "label": rows[i]["label"] if i >= 0 else None,
                "holds_at_every_level": i == len(rows) - 1,
                "paired_rms_error": rows[i]["paired_rms_error"] if i >= 0 else None,
                "paired_success": rows[i]["paired_success"] if i >= 0 else None,
            }
        info = SWEEP_INFO[sweep]
        out[sweep] = {
            "title": info["title"],
            "quantity": info["axis"],
            "threshold_name": info["threshold"],
            "unit": info["unit"],
            "figure": info["figure"],
            "larger_is_easier": info["larger_is_easier"],
            "threshold_success_rate": THRESHOLD_RATE,
            "rows": rows,
            "thresholds": thr,
        }
    if peaks:
        out["limit_peaks"] = peaks
        out["limit_base"] = _limit_base(cfg, peaks)
    return out


def _ci(ps: dict[str, Any], key: str, ci: str, signed: bool = False) -> str:
    """``value [lo, hi]``: a ratio as ``fmt``, a success difference (``signed``) in percentage
    points with its sign."""

    def f(x: Any) -> str:
        v = math.nan if x is None else float(x)
        if not signed:
            return fmt(v)
        return "n/a" if not math.isfinite(v) else f"{100.0 * v:+.3g}"

    lo, hi = ps.get(ci, [math.nan, math.nan])
    return f"{f(ps.get(key, math.nan))} [{f(lo)}, {f(hi)}]"


def threshold_text(sweep: str, d: dict[str, Any]) -> str:
    """One sentence per sweep: each controller's threshold with the paired comparison there."""
    parts = []
    n_levels = len(d["rows"])
    for k in CONTROLLERS:
        t = d["thresholds"][k]
        rel = t["relative"]
        if rel["baseline_success_rate"] is None:
            rel_text = ""
        else:
            rel_text = (
                f" [relative to its continuous-time success on the same samples, "
                f"{pct(rel['baseline_success_rate'])}: ≥ {pct(THRESHOLD_RATE)} of it "
                + (f"as far as {rel['label']}" if rel["index"] >= 0 else "nowhere")
                + "]"
            )
        if t["index"] < 0:
            parts.append(
                f"{LABELS[k]}: none (success below {pct(THRESHOLD_RATE)} already at "
                f"{d['rows'][0]['label']}){rel_text}"
            )
            continue
        tail = " (every level tested)" if t["holds_at_every_level"] and n_levels > 1 else ""
        ps, pr = t["paired_success"], t["paired_rms_error"]
        parts.append(
            f"{LABELS[k]}: {t['label']}{tail}; there, success flatness − PBC "
            f"{_ci(ps, 'diff', 'ci', signed=True)} points and median rms_error ratio flatness/PBC "
            f"{_ci(pr, 'median_ratio', 'ratio_ci')} (median paired difference "
            f"{fmt(pr['median_diff'])}){rel_text}"
        )
    return (
        f"{d['title']}: {d['threshold_name']} at which success stays ≥ {pct(THRESHOLD_RATE)} — "
        + "; ".join(parts)
        + "."
    )


def hardware_markdown(hw: dict[str, Any], cfg: dict[str, Any]) -> list[str]:
    """The report's sections on the hardware sweeps (Markdown lines)."""
    sweeps = [s for s in HW_SWEEPS if s in hw]
    if not sweeps:
        return []
    lines = [
        "## Digital hardware: control rate, encoder noise, input limits",
        "",
        f"Both controllers on the same {cfg['hw_n']} samples in every cell: plant parameters "
        f"uniform in nominal × [1 − {cfg['hw_uncertainty']:g}, 1 + {cfg['hw_uncertainty']:g}], "
        "initial states as above, and in the noise sweep the same noise streams. Zero-order "
        f"hold; the rate sweep with {cfg['rate_delay']} period(s) of delay and exact "
        f"measurements; the noise sweep at {cfg['noise_rate']:g} Hz with {cfg['hw_delay']} "
        "period(s) of delay, Gaussian position noise σ (rad on θ, θ2; the same number in m on "
        "xB, yB; no quantisation) and rates from the backward difference of the measured "
        "positions; "
        f"the limits sweep at {cfg['limit_rate']:g} Hz with {cfg['hw_delay']} period(s) of delay, "
        "each input clipped to ± factor × "
        + (
            "the larger of the two controllers' unconstrained peaks"
            if cfg["limit_reference"] == "common"
            else "the controller's own unconstrained peak"
        )
        + " (the peak of its nominal continuous closed-loop run from the scenario's initial "
        "state). A threshold is the last level, walking from the easiest, up to which the "
        f"success rate stays ≥ {pct(THRESHOLD_RATE)}; the paired comparison there is over the "
        "same samples (success difference with a 95 % bootstrap interval; rms_error median ratio "
        "over the pairs where neither diverged, 95 % bootstrap interval). In brackets, the same "
        f"walk with the bar at {pct(THRESHOLD_RATE)} of the controller's own success with the "
        "continuous law on the same samples (what the hardware costs, apart from the model "
        "mismatch).",
        "",
    ]
    if "limit_peaks" in hw:
        for k in CONTROLLERS:
            p = hw["limit_peaks"][k]
            b = hw["limit_base"][k]
            lines.append(
                f"- Unconstrained peaks of {LABELS[k]}: |F1| {fmt(p[0])} N, |F2| {fmt(p[1])} N, "
                f"|T| {fmt(p[2])} N·m; limits at factor 1: {fmt(b[0])} N, {fmt(b[1])} N, "
                f"{fmt(b[2])} N·m."
            )
        lines.append("")
    if "baseline" in hw:
        lines.append(
            "- Baseline, the continuous law of the paper on the same samples (exact states, no "
            "limits): "
            + "; ".join(
                f"{LABELS[k]} success {pct(b['success_rate'])}, rms_error p50 / p95 "
                f"{fmt(b['rms_error_p50'])} / {fmt(b['rms_error_p95'])}"
                for k, b in hw["baseline"].items()
            )
            + "."
        )
        lines.append("")
    lines += ["### Thresholds", ""]
    for s in sweeps:
        lines.append(f"- {threshold_text(s, hw[s])}")
    lines.append("")
    for s in sweeps:
        d = hw[s]
        lines += [
            f"### {d['title']}",
            "",
            f"Swept quantity: {d['quantity']}. Figure: `{d['figure']}`.",
            "",
            "| level | success PBC | success flatness | diverged PBC | diverged flatness "
            "| rms_error PBC p50 / p95 | rms_error flatness p50 / p95 "
            "| success flatness − PBC [95 % CI] | rms ratio flatness/PBC [95 % CI] |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in d["rows"]:
            p, f = r["controllers"]["pbc"], r["controllers"]["flatness"]
            lines.append(
                f"| {r['label']} | {pct(p['success_rate'])} | {pct(f['success_rate'])} "
                f"| {pct(p['divergence_rate'])} | {pct(f['divergence_rate'])} "
                f"| {fmt(p['rms_error_p50'])} / {fmt(p['rms_error_p95'])} "
                f"| {fmt(f['rms_error_p50'])} / {fmt(f['rms_error_p95'])} "
                f"| {_ci(r['paired_success'], 'diff', 'ci', signed=True)} points "
                f"| {_ci(r['paired_rms_error'], 'median_ratio', 'ratio_ci')} |"
            )
        lines += ["", f"![{d['title']}]({d['figure']})", ""]
    return lines
