"""The suite's section on the newer modes: sampled-data control with the full hardware model,
per-sample gains and a control law written in Python (used by ``benches/suite.py``).

Every row is ns per RK4 step (per trajectory for ``monte_carlo``, one thread) of the paper
scenario beside the continuous loop of the same call, and the fraction of the stated
floating-point bound reached: the FP instructions per step counted from the code (the method and
the numbers of ``docs/benchmarks.md``, "Floating-point work per RK4 step and the lower bound"),
at two FP instructions per cycle and :data:`CLOCK_GHZ`. That is a bound for a core whose FP
operations share two ports; where additions and multiplications have a pair each (AMD Zen 3:
``benches/fp_ports.c``), the true limit is lower and 'of bound' overstates how near it a path is.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

import ppr_rs

#: The clock the bound assumes [GHz]: the development machine's under load (independent FMA
#: chains issue 7.0 vector FMAs per ns there, two ports at 3.5 GHz; its nominal clock is 2.6).
CLOCK_GHZ = 3.5
#: FP instructions per RK4 step, one trajectory, continuous loop (docs/benchmarks.md: the PBC's
#: 650 on the paper scenario; the flatness law adds about 150 per stage).
FP_CONTINUOUS = {"pbc": 650.0, "flatness": 1250.0}
#: The same per trajectory in the SIMD lanes kernel with four lanes (four trajectories per
#: vector operation), of which :data:`FP_LANES_SCALAR` are per lane (the metrics).
FP_LANES = {"pbc": 200.0, "flatness": 350.0}
FP_LANES_SCALAR = 25.0


def lanes_width() -> int:
    """The lanes kernel's width here: eight on x86-64 CPUs with AVX-512F, four otherwise."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            return 8 if " avx512f" in f.read() else 4
    except OSError:
        return 4


def fp_lanes(kind: str, width: int) -> float:
    """FP instructions per trajectory-step of the continuous lanes kernel ``width`` wide."""
    return (FP_LANES[kind] - FP_LANES_SCALAR) * 4.0 / width + FP_LANES_SCALAR


#: Sampled-data loop, per RK4 step: four plant stages (sincos 38 + plant 24), RK4 on the 8
#: plant states (96) and the 3 lag states (36).
FP_SAMPLED_STEP = 4 * 62 + 96 + 36
#: The law's whole reference at one time (336 in motion, half the paper's 40 s: 168): at every
#: grid point with one step per period, else at each sampling instant.
FP_SAMPLED_REF = 168.0
#: The desired q alone at one time, at every grid point with more than one step per period: the
#: plan's orders 0..2 (9 Horner chains, 168), sincos 38, theta_d 9 (215 in motion: 108).
FP_SAMPLED_Q_REF = 108.0
#: Per control period: the law (sincos 38 + (3.2) 54, flatness 150 more), quantisation (12)
#: and the noise's Box-Muller (per pair: log about 25, sqrt, sincos about 45, 5 products).
FP_SAMPLED_LAW = {"pbc": 92.0, "flatness": 242.0}
FP_QUANTISE = 12.0
FP_NOISE_PAIR = 76.0


#: The "hw" cases: noise on all eight channels, quantised positions, a one-period delay,
#: limits and a 20 ms actuator lag.
def hardware(m: Any = ppr_rs) -> dict[str, Any]:
    """The "hw" keywords of ``simulate`` / ``monte_carlo``, built from the package ``m`` (this
    ``ppr_rs``, or another build of it loaded under another name: ``benches/ab_builds.py``)."""
    sensor = m.Sensor(
        noise_q=(1e-3, 1e-3, 2e-3, 2e-3),
        noise_qdot=(1e-2, 1e-2, 2e-2, 2e-2),
        resolution_q=(1e-4, 1e-4, 1e-3, 1e-3),
    )
    actuator = m.Actuator(limit=(5.0, 5.0, 2.0), time_constant=0.02)
    return {"sensor": sensor, "actuator": actuator, "control_delay": 1}


def paper_controller(kind: str, m: Any = ppr_rs) -> Any:
    """The suite's paper-scenario controller of ``kind`` (``"pbc"`` or ``"flatness"``) from the
    package ``m``: PBC lam = (1, 1, 1, 1), kv = (10, 10, 2); flatness poles -2 x4."""
    params = m.RobotParams()
    traj = m.plan.rest_to_rest(profile="symmetric")  # the step the peers hard-code
    if kind == "pbc":
        return m.PassivityController(params, traj, lam=(1, 1, 1, 1), kv=(10, 10, 2))
    return m.FlatnessController(params, traj, poles=(-2, -2, -2, -2))


HW: dict[str, Any] = hardware()
SENSOR = HW["sensor"]
ACTUATOR = HW["actuator"]
RATES = (1000.0, 100.0)


def fp_sampled(kind: str, steps_per_period: int, width: int = 1) -> float:
    """FP instructions per RK4 step (per trajectory) of the sampled loop with the "hw" hardware.

    The lanes kernel (``width`` > 1) runs the state work and the law ``width`` trajectories to
    a vector operation and shares the reference; each lane draws its own noise with scalar code.
    """
    if steps_per_period == 1:
        refs = FP_SAMPLED_REF
    else:
        refs = FP_SAMPLED_Q_REF + FP_SAMPLED_REF / steps_per_period
    vector = FP_SAMPLED_STEP + refs + (FP_SAMPLED_LAW[kind] + FP_QUANTISE) / steps_per_period
    noise = 4 * FP_NOISE_PAIR / steps_per_period
    return vector / width + noise


def bound_ns(fp: float) -> float:
    """The throughput bound [ns] of ``fp`` FP instructions at two per cycle."""
    return fp / (2.0 * CLOCK_GHZ)


def gains_for(kind: str, n: int) -> dict[str, Any]:
    """Distinct gains per sample around the suite controllers' own."""
    if kind == "pbc":
        return {"kv": np.linspace([5.0, 5.0, 1.0], [20.0, 20.0, 4.0], n)}
    return {"poles": -np.linspace(1.5, 2.5, n)[:, None].repeat(4, axis=1)}


def modes_section(
    cfg: Any,
    rep: Any,
    make_controller: Callable[[str], Any],
    interleaved: Callable[[dict[str, Callable[[], Any]], int], Any],
    fmt_int: Callable[[float], str],
) -> dict[str, Any]:
    """Time the newer modes and add their tables to ``rep``; returns the numbers."""
    n_steps, h, t_final = cfg.n_steps, cfg.dt, cfg.t_final
    n_mc = min(max(cfg.batch_sizes), 256)
    out: dict[str, Any] = {"n_mc": n_mc}
    rep.add("## Sampled-data control, per-sample gains, Python laws", "")
    rep.add(
        f"ns per RK4 step of the paper scenario (`monte_carlo`: per trajectory, n = {n_mc}, "
        "1 thread, metrics only; `simulate`: every step recorded, the sampled mode's "
        "`u_cmd`, `q_meas`, `qdot_meas` included). 'hw': noise on all eight channels, "
        "quantised positions, a one-period delay, limits and a 20 ms lag. 'bound': the FP "
        f"instructions per step counted from the code at 2 per cycle and {CLOCK_GHZ} GHz "
        f"(docs/benchmarks.md; the lanes kernel {lanes_width()} wide here); 'of bound': "
        "bound / measured.",
        "",
    )
    rows: list[list[str]] = []
    width = lanes_width()
    for kind in ("pbc", "flatness"):
        ctrl = make_controller(kind)
        x0s = np.tile(np.asarray(ppr_rs.PAPER_X0), (n_mc, 1))
        mc: dict[str, Any] = {
            "n": n_mc,
            "seed": cfg.seed,
            "x0": x0s,
            "t_final": t_final,
            "dt": h,
            "threads": 1,
            "progress": False,
        }
        tasks: dict[str, Callable[[], Any]] = {
            "simulate, continuous": partial(ppr_rs.simulate, ctrl, t_final=t_final, dt=h),
            "monte_carlo, continuous": partial(ppr_rs.monte_carlo, ctrl, **mc),
            "monte_carlo, gains per sample": partial(
                ppr_rs.monte_carlo, ctrl, gains=gains_for(kind, n_mc), **mc
            ),
        }
        fp: dict[str, float] = {
            "simulate, continuous": FP_CONTINUOUS[kind],
            "monte_carlo, continuous": fp_lanes(kind, width),
            "monte_carlo, gains per sample": fp_lanes(kind, width),
        }
        for rate in RATES:
            per = round(1.0 / (rate * h))
            tasks[f"simulate, {rate:g} Hz hw"] = partial(
                ppr_rs.simulate, ctrl, t_final=t_final, dt=h, control_rate=rate, seed=3, **HW
            )
            tasks[f"monte_carlo, {rate:g} Hz hw"] = partial(
                ppr_rs.monte_carlo, ctrl, control_rate=rate, **HW, **mc
            )
            fp[f"simulate, {rate:g} Hz hw"] = fp_sampled(kind, per)
            fp[f"monte_carlo, {rate:g} Hz hw"] = fp_sampled(kind, per, width)
        tm = interleaved(tasks, cfg.reps)
        ns: dict[str, float] = {}
        for name in tasks:
            per_traj = n_mc if name.startswith("monte_carlo") else 1
            ns[name] = tm.median[name] / (n_steps * per_traj) * 1e9
        for name in tasks:
            base = (
                "simulate, continuous" if name.startswith("simulate") else "monte_carlo, continuous"
            )
            b = bound_ns(fp[name])
            rows.append(
                [
                    kind,
                    name,
                    fmt_int(ns[name]),
                    f"{ns[name] / ns[base]:.2f}x",
                    f"{fp[name]:.0f}",
                    f"{b:.0f}",
                    f"{b / ns[name]:.0%}",
                ]
            )
        out[kind] = {"ns_per_step": ns, "fp_per_step": fp}
    rep.table(
        [
            "controller",
            "path",
            "ns / RK4 step",
            "vs the continuous loop of the call",
            "FP instructions / step",
            "bound [ns]",
            "of bound",
        ],
        rows,
        "llrrrrr",
    )
    out["python"] = python_cost(cfg, rep, interleaved)
    return out


def bare_calls(law: Callable[..., Any], q: np.ndarray, m: int) -> list[Any]:
    """``m`` calls of ``law`` as a run makes them: ``(0.0, q, q)`` with fresh arrays."""
    return [law(0.0, q.copy(), q.copy()) for _ in range(m)]


def python_cost(
    cfg: Any, rep: Any, interleaved: Callable[[dict[str, Callable[[], Any]], int], Any]
) -> dict[str, float]:
    """A ``PythonController`` at 1000 and 100 Hz against bare loops of the same calls."""
    h, t_final, n_steps = cfg.dt, cfg.t_final, cfg.n_steps
    zero = np.zeros(3)

    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return zero

    py = ppr_rs.PythonController(ppr_rs.RobotParams(), law)
    q = np.zeros(4)
    calls = {rate: round(t_final * rate) + 1 for rate in RATES}
    tasks: dict[str, Callable[[], Any]] = {}
    for rate in RATES:
        tasks[f"run {rate:g}"] = partial(
            ppr_rs.simulate, py, t_final=t_final, dt=h, control_rate=rate
        )
        tasks[f"bare {rate:g}"] = partial(bare_calls, law, q, calls[rate])
    tm = interleaved(tasks, cfg.reps)
    med = tm.median
    fast, slow = RATES
    extra = calls[fast] - calls[slow]
    # The two runs take the same steps and records; they differ in the number of calls only.
    in_run = (med[f"run {fast:g}"] - med[f"run {slow:g}"]) / extra * 1e9
    bare = (med[f"bare {fast:g}"] - med[f"bare {slow:g}"]) / extra * 1e9
    res = {
        "ns_per_call_in_run": in_run,
        "ns_per_bare_call": bare,
        "ns_added_per_call": in_run - bare,
        "ns_per_step_1000": med[f"run {fast:g}"] / n_steps * 1e9,
        "ns_per_step_100": med[f"run {slow:g}"] / n_steps * 1e9,
    }
    rep.add(
        "A `PythonController` (law returning a constant array) costs one Python call per "
        f"control sample: at {fast:g} Hz {res['ns_per_step_1000']:,.0f} ns per step, at "
        f"{slow:g} Hz {res['ns_per_step_100']:,.0f}. The difference per extra call is "
        f"{in_run:,.0f} ns per call, of which the bare Python call (a loop making the same "
        f"calls with fresh arrays) is {bare:,.0f} ns: the core adds "
        f"{in_run - bare:,.0f} ns per call (GIL, two arrays in, the result read back).",
        "",
    )
    if not all(math.isfinite(v) for v in res.values()):
        rep.note("PythonController cost: a timing was not finite.")
    return res
