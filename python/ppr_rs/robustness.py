"""The robustness study the paper leaves open: PBC versus flatness control under uncertainty.

``ppr-rs robustness [SCENARIO] --out DIR`` (``main``) runs both controllers on common random
numbers — the same sampled plants, initial states and disturbances for both — at several levels
of parametric uncertainty and of additive input disturbance, then writes figures, ``report.md``
and ``report.json`` with the paired comparison. Everything is produced in a temporary directory
and installed into ``DIR`` only when complete.

Study design (the defaults; see ``StudyConfig``):

* the manoeuvre, model, gains, initial state, horizon and step of a scenario (``SCENARIO``, the
  TOML format of ``ppr-rs simulate``, see ``docs/scenarios.md``); without one, the paper's
  Section 5: rest-to-rest from (0.5, 0.5) m to (1.5, 1.5) m between t = 10 s and 30 s with theta2
  held at pi/4, simulated over 40 s with dt = 1 ms, both controllers with their default gains;
* the controllers use the scenario's model ``params``; the plant is sampled around the scenario's
  plant (its ``[plant]`` table, else the model), the controllers are not (the mismatch);
* initial state around the scenario's ``x0`` (the paper's ``(0.4, 0.4, 0.6, 0.6, 0, 0, 0, 0)``):
  xB, yB uniform in ± 0.1 m and theta, theta2 uniform in ± 0.1 rad, rates as given, in every
  condition;
* uncertainty level L: each of M, m, l, I, K independently uniform in nominal × [1 - L,
  1 + L];
* disturbance level A (nominal plant): constant biases on F1, F2 uniform in ±A N and on T in
  ±A/2 N·m, steps on F1, F2 of amplitude uniform in ±A N at a time uniform over the planned motion
  ([10, 30] s for the paper), and a sinusoidal torque of amplitude uniform in [0, A/2] N·m,
  frequency uniform in [0.5, 5] rad/s and phase uniform in [0, 2 pi) rad;
* the digital-hardware sweeps (:mod:`ppr_rs.robustness_hardware`), on the same ``hw_n``
  samples (±10 % parametric uncertainty) in every cell: control rate 1000 .. 20 Hz with one
  period of delay; encoder noise up to 3 mrad (and mm) with differenced velocities at 500 Hz;
  input limits from 2x down to 0.25x each controller's unconstrained peaks at 500 Hz; per
  controller the lowest rate, highest noise and tightest limit at which success stays >= 95 %;
* success: the sample did not diverge and ``final_error <= 0.01``.

``--sweeps`` selects sweeps (``uncertainty,disturbance,rate,noise,limits``).

The pieces shared with other studies (configuration base, paired statistics, atomic outputs, the
CLI skeleton) live in :mod:`ppr_rs.study`; the report in :mod:`ppr_rs.robustness_report`, the
figures in :mod:`ppr_rs.robustness_figures`.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from .control import FlatnessController, PassivityController
from .monte_carlo import VALUE_METRICS, X0_NAMES, MCResult, monte_carlo, relative_ranges
from .params import PARAM_NAMES, RobotParams
from .robustness_figures import write_figures
from .robustness_hardware import (
    HW_SWEEPS,
    SWEEP_INFO,
    HardwareCell,
    hardware_data,
    run_hardware,
    usable_rates,
    validate_hardware,
)
from .robustness_report import report_data, write_report
from .scenario import Scenario, paper_scenario
from .study import (
    CONTROLLERS,
    LABELS,
    StudyConfigBase,
    check_count,
    check_positive,
    error_bands,
    paired_stats,
    resolve_threads,
    same_samples,
    sign_test,
    success_rate,
)

__all__ = [
    "CLASSIC_FIGURES",
    "OUTPUT_FILES",
    "QUICK",
    "SWEEPS",
    "CellResult",
    "Condition",
    "HardwareCell",
    "StudyConfig",
    "build_parser",  # noqa: F822 (from robustness_cli, see __getattr__)
    "conditions",
    "config_from_args",  # noqa: F822
    "main",
    "output_files",
    "paired_stats",
    "run_study",
    "study_controllers",
    "success_rate",
    "write_figures",
    "write_report",
    "x0_spec",
]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController

#: The two-sided sign test (kept under its historical private name too).
_sign_test = sign_test

#: Every sweep of the study, in report order.
SWEEPS: tuple[str, ...] = ("uncertainty", "disturbance", *HW_SWEEPS)

#: The figures of the uncertainty and disturbance sweeps (written when either runs).
CLASSIC_FIGURES: tuple[str, ...] = (
    "uncertainty_distributions.png",
    "disturbance_distributions.png",
    "success_rate.png",
    "error_bands_uncertainty.png",
    "error_bands_disturbance.png",
    "paired_ratio.png",
)

#: Files the study writes with every sweep (see :func:`output_files`).
OUTPUT_FILES: tuple[str, ...] = (
    "report.md",
    "report.json",
    "uncertainty_distributions.png",
    "disturbance_distributions.png",
    "success_rate.png",
    "error_bands_uncertainty.png",
    "error_bands_disturbance.png",
    "paired_ratio.png",
    *(SWEEP_INFO[s]["figure"] for s in HW_SWEEPS),
)


def _fractions(name: str, values: Any, *, below_one: bool) -> tuple[float, ...]:
    if not isinstance(values, tuple):
        raise TypeError(f"{name} must be a tuple of numbers, got {type(values).__name__}")
    out = tuple(check_positive(f"{name}[{i}]", v, allow_zero=True) for i, v in enumerate(values))
    if below_one and any(v >= 1.0 for v in out):
        raise ValueError(f"{name} must be fractions in [0, 1), got {values}")
    return out


@dataclasses.dataclass(frozen=True, kw_only=True)
class StudyConfig(StudyConfigBase):
    """Settings of the robustness study (frozen; ``cfg.replace(n=100)`` gives a new one).

    Parameters
    ----------
    n, seed, threads, success_tol, bootstrap
        As in :class:`ppr_rs.study.StudyConfigBase` (``n``: samples per condition and controller).
    levels : tuple of float
        Parametric uncertainty half-widths as fractions in [0, 1) (0.2 for ±20 %).
    disturbance_levels : tuple of float
        Disturbance amplitudes A >= 0 [N; torques A/2 N·m].
    band_samples : int
        Samples per condition simulated in full for the error bands.
    band_every : int
        ``record_every`` of those simulations.
    x0_spread : tuple of float
        Half-widths of the uniform initial (xB, yB) [m] and (theta, theta2) [rad] around the
        scenario's initial state.
    scenario : Scenario
        Plan, model, plant, gains, initial state, horizon and step (default: the paper's
        Section 5, ``ppr_rs.scenario.paper_scenario()``). Its first PBC and first flatness
        controller are compared (a kind it lacks takes the default gains); its ``[disturbance]``
        and ``[limits]`` are not used (the study draws its own disturbances).
    sweeps : tuple of str
        The sweeps to run, among ``SWEEPS`` (``"uncertainty"``, ``"disturbance"``, ``"rate"``,
        ``"noise"``, ``"limits"``); the first two also need their levels.
    hw_n : int
        Samples per cell and controller of the hardware sweeps (rate, noise, limits).
    hw_uncertainty : float
        Parametric uncertainty half-width of the hardware sweeps, a fraction in [0, 1).
    rates : tuple of float
        Control rates of the rate sweep [Hz]; each period a whole number of RK4 steps.
    rate_delay : int
        Delay of the rate sweep [control periods].
    noise_levels : tuple of float
        Position noise standard deviations of the noise sweep [rad on theta, theta2; the same
        number in m on xB, yB], rates from differenced positions.
    noise_rate : float
        Control rate of the noise sweep [Hz].
    limit_factors : tuple of float
        Input limits of the limits sweep as factors of the unconstrained peaks [–].
    limit_rate : float
        Control rate of the limits sweep [Hz].
    limit_reference : {"own", "common"}
        Peaks the limit factors multiply: each controller's own nominal closed-loop peaks, or
        the larger of the two controllers' for both.
    hw_delay : int
        Delay of the noise and limits sweeps [control periods].
    """

    n: int = 500
    levels: tuple[float, ...] = (0.0, 0.05, 0.10, 0.20, 0.50)
    disturbance_levels: tuple[float, ...] = (0.05, 0.2, 0.5)
    band_samples: int = 20
    band_every: int = 50
    x0_spread: tuple[float, float] = (0.1, 0.1)
    scenario: Scenario = dataclasses.field(default_factory=paper_scenario)
    sweeps: tuple[str, ...] = SWEEPS
    hw_n: int = 100
    hw_uncertainty: float = 0.10
    rates: tuple[float, ...] = (1000.0, 500.0, 200.0, 100.0, 50.0, 20.0)
    rate_delay: int = 1
    noise_levels: tuple[float, ...] = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3)
    noise_rate: float = 500.0
    limit_factors: tuple[float, ...] = (2.0, 1.5, 1.0, 0.75, 0.5, 0.35, 0.25)
    limit_rate: float = 500.0
    limit_reference: str = "own"
    hw_delay: int = 1

    def validate(self) -> None:
        """Raise ValueError/TypeError naming the first invalid field."""
        super().validate()
        _fractions("levels", self.levels, below_one=True)
        _fractions("disturbance_levels", self.disturbance_levels, below_one=False)
        if not isinstance(self.sweeps, tuple):
            raise TypeError(f"sweeps must be a tuple of names, got {type(self.sweeps).__name__}")
        bad = [s for s in self.sweeps if s not in SWEEPS]
        if bad:
            raise ValueError(f"sweeps: unknown sweep {bad[0]!r}; choose from {', '.join(SWEEPS)}")
        if {"uncertainty", "disturbance"} <= set(self.sweeps) and not (
            self.levels or self.disturbance_levels
        ):
            raise ValueError(
                "levels and disturbance_levels are both empty: nothing to study in the "
                "uncertainty and disturbance sweeps (leave them out of sweeps to run only the "
                "hardware sweeps)"
            )
        if not self.active_sweeps:
            raise ValueError(
                "nothing to study: no sweep selected (sweeps), or levels and disturbance_levels "
                "both empty for the only sweeps selected"
            )
        check_count("band_samples", self.band_samples, 0)
        check_count("band_every", self.band_every)
        spread = _fractions("x0_spread", self.x0_spread, below_one=False)
        if len(spread) != 2:
            raise ValueError(f"x0_spread must be 2 half-widths, got {len(spread)}")
        if not isinstance(self.scenario, Scenario):
            raise TypeError(
                f"scenario must be a ppr_rs.scenario.Scenario, got {type(self.scenario).__name__}"
            )
        validate_hardware(self)

    @property
    def active_sweeps(self) -> tuple[str, ...]:
        """The sweeps that will run: selected, and with levels to run."""
        levels = {"uncertainty": self.levels, "disturbance": self.disturbance_levels}
        return tuple(s for s in SWEEPS if s in self.sweeps and levels.get(s, (1,)))

    @property
    def n_hardware_cells(self) -> int:
        """Cells of the hardware sweeps that will run."""
        counts = {
            "rate": len(usable_rates(self)),
            "noise": len(self.noise_levels),
            "limits": len(self.limit_factors),
        }
        return sum(counts[s] for s in HW_SWEEPS if s in self.active_sweeps)

    @property
    def t_final(self) -> float:
        """Horizon [s] (the scenario's)."""
        return self.scenario.t_final

    @property
    def dt(self) -> float:
        """RK4 step [s] (the scenario's)."""
        return self.scenario.dt

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (the scenario as ``Scenario.to_dict()``)."""
        out = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "scenario"
        }
        out.update(t_final=self.t_final, dt=self.dt)
        out["scenario"] = self.scenario.to_dict()
        out["scenario_source"] = self.scenario.source
        return out


QUICK = StudyConfig(
    n=12,
    levels=(0.1, 0.5),
    disturbance_levels=(0.2,),
    band_samples=3,
    bootstrap=200,
    hw_n=8,
    rates=(500.0, 100.0, 20.0),
    noise_levels=(1e-4, 3e-3),
    limit_factors=(2.0, 0.25),
)


def output_files(cfg: StudyConfig) -> tuple[str, ...]:
    """The files a study with ``cfg`` writes (the classic figures always, a hardware sweep's
    figure when it runs)."""
    skip = {SWEEP_INFO[s]["figure"] for s in HW_SWEEPS if s not in cfg.active_sweeps}
    if not {"uncertainty", "disturbance"} & set(cfg.active_sweeps):
        skip |= set(CLASSIC_FIGURES)
    return tuple(f for f in OUTPUT_FILES if f not in skip)


@dataclasses.dataclass(frozen=True)
class Condition:
    """One cell of the study: a sweep, its level and the sampling specs."""

    sweep: str  # "uncertainty" or "disturbance"
    level: float
    label: str
    plant: dict[str, tuple[float, float]]
    disturbance: dict[str, tuple[float, float]] | None


def conditions(cfg: StudyConfig, nominal: RobotParams | None = None) -> list[Condition]:
    """The study's conditions, uncertainty levels first.

    ``nominal`` is the centre of the parametric ranges (default: the scenario's plant). When it
    is the controllers' model the unperturbed conditions leave the plant to ``monte_carlo``'s
    default (the model); otherwise they fix it to ``nominal``.
    """
    scen = cfg.scenario
    centre = scen.plant_params if nominal is None else nominal
    fixed: dict[str, tuple[float, float]] = (
        {}
        if centre == scen.params
        else {k: (getattr(centre, k), getattr(centre, k)) for k in PARAM_NAMES}
    )
    traj = scen.trajectory()
    out = [
        Condition(
            "uncertainty",
            lev,
            f"±{100 * lev:g} %",
            relative_ranges(centre, lev) if lev > 0 else dict(fixed),
            None,
        )
        for lev in (cfg.levels if "uncertainty" in cfg.active_sweeps else ())
    ]
    for a in cfg.disturbance_levels if "disturbance" in cfg.active_sweeps else ():
        d = {
            "constant_F1": (-a, a),
            "constant_F2": (-a, a),
            "constant_T": (-a / 2, a / 2),
            "step_F1": (-a, a),
            "step_time_F1": (traj.t0, traj.t1),
            "step_F2": (-a, a),
            "step_time_F2": (traj.t0, traj.t1),
            "sin_amp_T": (0.0, a / 2),
            "sin_freq_T": (0.5, 5.0),
            "sin_phase_T": (0.0, 2 * math.pi),
        }
        out.append(Condition("disturbance", a, f"A = {a:g}", dict(fixed), d))
    return out


def x0_spec(cfg: StudyConfig) -> dict[str, Any]:
    """Uniform initial positions and angles around the scenario's initial state.

    Rates are fixed at the scenario's values (given only where they are non-zero).
    """
    dp, da = cfg.x0_spread
    x = cfg.scenario.initial_state()
    out: dict[str, Any] = {
        "xB": (x[0] - dp, x[0] + dp),
        "yB": (x[1] - dp, x[1] + dp),
        "theta": (x[2] - da, x[2] + da),
        "theta2": (x[3] - da, x[3] + da),
    }
    for name, v in zip(X0_NAMES[4:], x[4:], strict=True):
        if v != 0.0:
            out[name] = float(v)
    return out


def study_controllers(scenario: Scenario) -> tuple[dict[str, Controller], dict[str, str]]:
    """The controllers compared: the scenario's first of each kind, by kind.

    Returns
    -------
    controllers : dict
        ``{"pbc": ..., "flatness": ...}`` on the scenario's model and plan.
    origin : dict
        For each kind, the scenario's label, or ``""`` when the scenario has none of that kind
        (then the default gains are used).
    """
    traj = scenario.trajectory()
    built = scenario.build_controllers(traj)
    ctrls: dict[str, Controller] = {}
    origin: dict[str, str] = {}
    for kind in CONTROLLERS:
        label = next((c.label for c in scenario.controllers if c.kind == kind), "")
        origin[kind] = label
        if label:
            ctrls[kind] = built[label]
        elif kind == "pbc":
            ctrls[kind] = PassivityController(scenario.params, traj)
        else:
            ctrls[kind] = FlatnessController(scenario.params, traj)
    return ctrls, origin


# ----------------------------------------------------------------------------- the study


@dataclasses.dataclass
class CellResult:
    """Both controllers' runs of one condition, plus their error bands."""

    condition: Condition
    runs: dict[str, MCResult]
    band_t: FloatArray
    bands: dict[str, FloatArray]  # (k, n_records) |e(t)|, NaN after divergence
    paired: dict[str, dict[str, Any]]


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
        ``cells`` (list of ``CellResult``), ``hardware_cells`` (list of ``HardwareCell``),
        ``data`` (the JSON-ready report data), ``controllers``.
    """
    t_start = time.perf_counter()
    ctrls, origin = study_controllers(cfg.scenario)
    threads = resolve_threads(cfg.threads)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0xB007]))
    conds = conditions(cfg)
    x0 = x0_spec(cfg)
    cells: list[CellResult] = []
    for ci, cond in enumerate(conds):
        runs: dict[str, MCResult] = {}
        for name, ctrl in ctrls.items():
            mc = monte_carlo(
                ctrl,
                n=cfg.n,
                seed=cfg.seed,
                plant=cond.plant,
                x0=x0,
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
        if not same_samples(a, b):  # pragma: no cover - guaranteed by the sampling design
            raise RuntimeError("the two controllers did not see the same samples")
        idx = list(range(min(cfg.band_samples, cfg.n)))
        bands: dict[str, FloatArray] = {}
        band_t = np.zeros(0)
        for name, ctrl in ctrls.items():
            band_t, bands[name] = error_bands(
                ctrl, runs[name], idx, record_every=cfg.band_every, threads=threads
            )
        paired = {m: paired_stats(a, b, m, rng, cfg.bootstrap) for m in VALUE_METRICS}
        cells.append(CellResult(cond, runs, band_t, bands, paired))
    hw_cells, peaks = run_hardware(cfg, ctrls, x0, threads, log, t_start)
    hw_rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x4857]))
    hw = hardware_data(cfg, hw_cells, peaks, hw_rng)
    wall = time.perf_counter() - t_start
    log(f"[{wall:6.1f} s] simulations done")
    data = report_data(cfg, cells, ctrls, origin, wall, threads, x0, hw)
    return {"cells": cells, "hardware_cells": hw_cells, "data": data, "controllers": ctrls}


# ----------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> int:
    """``ppr-rs robustness``: run the study and write its outputs into ``--out``
    (:func:`ppr_rs.robustness_cli.main`)."""
    from .robustness_cli import main as cli_main

    return cli_main(argv)


def __getattr__(name: str) -> Any:
    # The command line's parser and its configuration, from their own module.
    if name in ("build_parser", "config_from_args"):
        from . import robustness_cli

        return getattr(robustness_cli, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
