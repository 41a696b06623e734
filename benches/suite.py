"""Side-by-side benchmark suite: ppr_rs against NumPy, SciPy, numba and JAX peers.

Run from the repository root::

    python benches/suite.py [--quick] [--reps N] [--out docs/benchmarks_suite.md]

The paper scenario (Section 5): ``RobotParams()`` defaults, ``plan.rest_to_rest()`` defaults but
with ``profile="symmetric"`` (the degree-9 step the peers hard-code; the cost per step is the
same as with the default degree-10 step), ``x0 = PAPER_X0``, 40 s at dt = 1 ms (40 000 RK4
steps), the PBC with ``lam = (1, 1, 1, 1)``, ``kv = (10, 10, 2)`` and the flatness controller
with poles -2 x4 (``beta = (16, 32, 24, 8)`` per flat output).
Every peer integrates the same closed loop:

* ``ppr_rs.simulate`` (one trajectory, the Python call and its returned arrays included);
* ``ppr_rs.reference.simulate`` (pure NumPy), on a short horizon, reported per step and scaled;
* ``scipy.integrate.solve_ivp`` (RK45) with a NumPy right-hand side, tolerances chosen so that
  its error at ``t_final`` is of the order of RK4's at dt = 1 ms (both errors are measured
  against ``ppr_rs.simulate`` at dt = 0.1 ms and reported);
* a numba ``@njit`` RK4 (``benches/peers_numba.py``), one trajectory and batches (a serial loop
  over samples, and ``prange`` over threads);
* JAX ``jit(vmap(...))`` RK4 on the CPU for batches (``benches/peers_jax.py``), when installed;
* batches through ``ppr_rs.monte_carlo`` (or the compiled batch when it is not importable) with
  1 and 2 threads, and a Python loop over ``ppr_rs.simulate``.

Timing: one process run; every peer is warmed up (compiled) first, compile times are reported
apart; then the peers run in turn, ``--reps`` times interleaved (the order rotating), and the
medians are reported. Agreement: each peer's final state (and, for batches, its metrics) is
compared with ``ppr_rs``; a peer implementing the same fixed-step RK4 must agree to 1e-9
(relative to the state's scale), ``solve_ivp`` to its integration error. The exit status is 1
when an agreement check fails; the performance targets are reported, never asserted.

Options: ``--quick`` (batches of 1, 8, 64 and 3 repetitions), ``--smoke`` (0.2 s horizons, one
repetition, tiny batches: a check that the suite runs and the peers agree), ``--calibrate``
(sweep the ``solve_ivp`` tolerances), ``--sizes 1,8,64,1000`` (batch sizes), ``--no-jax``,
``--json PATH`` (machine-readable results). On a 2-core machine ``--quick`` takes a minute or
two, a full run 10 to 20 minutes (the 1000-sample batches dominate, JAX's most of all).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import inspect
import json
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt

import peers_numba
import ppr_rs
import suite_modes
from mc_per_core import sample_x0  # defined with the oldest API, for old builds' samples too
from ppr_rs import reference
from ppr_rs.metrics import METRIC_NAMES
from ppr_rs.sim import core_controller

FloatArray = npt.NDArray[np.float64]

#: Metric columns compared between batch peers (the Rust core's batch order, first 7).
METRIC_KEYS: tuple[str, ...] = METRIC_NAMES[:7]
#: Agreement tolerance for peers integrating the same fixed-step RK4 closed loop, relative to
#: ``max(1, max |reference value|)``.
EXACT_TOL = 1e-9
#: Agreement tolerance for ``solve_ivp`` (an adaptive integrator: its error, not rounding).
IVP_TOL = 1e-6
#: The tolerance sweep of ``--calibrate``: (rtol, atol).
CALIBRATION = ((1e-8, 1e-10), (1e-9, 1e-11), (1e-10, 1e-12), (1e-11, 1e-13), (1e-12, 1e-14))
#: Records kept on the accuracy grid (every ``t_final / 40``).
GRID_POINTS = 40


# ============================================================================ configuration


@dataclasses.dataclass(frozen=True)
class Config:
    """What one run measures."""

    mode: str
    t_final: float
    dt: float
    ref_horizon: float
    fine_dt: float
    batch_sizes: tuple[int, ...]
    loop_cap: int
    reps: int
    threads: int
    seed: int
    use_jax: bool
    numba_parallel: bool
    calibrate: bool

    @property
    def n_steps(self) -> int:
        """RK4 steps of the main horizon."""
        return round(self.t_final / self.dt)

    @property
    def n_ref(self) -> int:
        """RK4 steps of the reference's short horizon."""
        return round(self.ref_horizon / self.dt)


def make_config(args: argparse.Namespace) -> Config:
    """The run's configuration from the parsed command line."""
    sizes: tuple[int, ...]
    if args.smoke:
        mode, t_final, ref_h, sizes, cap, reps = "smoke", 0.2, 0.2, (3,), 3, 1
    elif args.quick:
        mode, t_final, ref_h, sizes, cap, reps = "quick", 40.0, 0.5, (1, 8, 64), 16, 3
    else:
        mode, t_final, ref_h, sizes, cap, reps = "full", 40.0, 0.5, (1, 8, 64, 1000), 64, 5
    if args.sizes is not None:
        try:
            sizes = tuple(int(v) for v in args.sizes.split(",") if v.strip())
        except ValueError as exc:
            raise SystemExit(f"--sizes must be comma-separated integers: {exc}") from exc
        if not sizes or min(sizes) < 1:
            raise SystemExit("--sizes needs at least one batch size >= 1")
    if args.reps is not None:
        if args.reps < 1:
            raise SystemExit("--reps must be >= 1")
        reps = args.reps
    return Config(
        mode=mode,
        t_final=t_final,
        dt=1e-3,
        ref_horizon=ref_h,
        fine_dt=1e-4,
        batch_sizes=sizes,
        loop_cap=cap,
        reps=reps,
        threads=2,
        seed=args.seed,
        use_jax=not args.no_jax,
        numba_parallel=not args.smoke,
        calibrate=args.calibrate,
    )


def make_controller(kind: str) -> ppr_rs.PassivityController | ppr_rs.FlatnessController:
    """The paper scenario's controller of ``kind`` (``"pbc"`` or ``"flatness"``)."""
    ctrl = suite_modes.paper_controller(kind)  # typed Any: it takes the package as an argument
    if kind != "pbc":
        assert np.allclose(ctrl.beta, [16.0, 32.0, 24.0, 8.0])
    return cast("ppr_rs.PassivityController | ppr_rs.FlatnessController", ctrl)


# ============================================================================ machine and versions


def _version(module: str) -> str:
    if importlib.util.find_spec(module) is None:
        return "not installed"
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:  # any failure only means "unknown"
        mod = importlib.import_module(module)
        return str(getattr(mod, "__version__", "unknown"))


def machine_info() -> dict[str, str]:
    """CPU model, core counts, platform, versions, commit and the command line."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor() or "unknown"
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        commit = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
            cwd=Path(__file__).resolve().parent,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return {
        "cpu": cpu,
        "cores": f"{os.cpu_count()} logical, {usable} usable by this process",
        "platform": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "ppr_rs": ppr_rs.__version__,
        "numpy": np.__version__,
        "scipy": _version("scipy"),
        "numba": _version("numba"),
        "jax": _version("jax"),
        "jaxlib": _version("jaxlib"),
        "commit": commit,
        "command": shlex.join(["python", *sys.argv]),
    }


# ============================================================================ helpers


def final_state(res: ppr_rs.SimResult) -> FloatArray:
    """The last recorded closed-loop state ``[q, qdot(, extension)]`` of a result."""
    parts = [res.q[-1], res.qdot[-1]]
    if res.extension is not None:
        parts.append(res.extension[-1])
    return np.concatenate(parts)


def grid_states(res: ppr_rs.SimResult) -> FloatArray:
    """All recorded closed-loop states, one row per record."""
    parts = [res.q, res.qdot] + ([res.extension] if res.extension is not None else [])
    return np.hstack(parts)


def max_diff(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Max abs difference; equal NaNs count as equal, a NaN against a number as infinite."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape:
        return math.inf
    both = np.isnan(x) & np.isnan(y)
    d = np.where(both, 0.0, np.abs(x - y))
    d = np.where(np.isnan(d), np.inf, d)
    return float(d.max()) if d.size else 0.0


def scale_of(b: npt.ArrayLike) -> float:
    """``max(1, max |b|)`` over the finite entries: the scale a relative tolerance applies to."""
    y = np.asarray(b, dtype=np.float64)
    finite = y[np.isfinite(y)]
    return max(1.0, float(np.abs(finite).max())) if finite.size else 1.0


@dataclasses.dataclass
class Timings:
    """Wall-clock medians, all wall-clock timings, CPU-time/wall-time ratios, last outputs."""

    median: dict[str, float]
    wall: dict[str, list[float]]
    cpu_ratio: dict[str, float]
    outputs: dict[str, Any]


def interleaved(tasks: dict[str, Callable[[], Any]], reps: int) -> Timings:
    """Run every task ``reps`` times, interleaved with a rotating order.

    The CPU-time ratio (process CPU time over wall time, summed over the repetitions) shows how
    many cores a task kept busy. A task's previous output is released before it runs again, as
    in a loop of calls that drops each result (only the last one of each task is kept), so
    that no repetition pays for fresh memory because its predecessor's is still held.
    """
    names = list(tasks)
    wall: dict[str, list[float]] = {n: [] for n in names}
    cpu: dict[str, float] = dict.fromkeys(names, 0.0)
    outputs: dict[str, Any] = {}
    for rep in range(reps):
        k = rep % len(names)
        for name in names[k:] + names[:k]:
            outputs.pop(name, None)
            c0 = time.process_time()
            t0 = time.perf_counter()
            out = tasks[name]()
            wall[name].append(time.perf_counter() - t0)
            cpu[name] += time.process_time() - c0
            outputs[name] = out
    return Timings(
        median={n: statistics.median(v) for n, v in wall.items()},
        wall=wall,
        cpu_ratio={n: cpu[n] / max(sum(wall[n]), 1e-12) for n in names},
        outputs=outputs,
    )


def fmt_int(x: float) -> str:
    """A number with thousands separators, no decimals."""
    return f"{x:,.0f}" if math.isfinite(x) else "n/a"


def fmt_rate(x: float) -> str:
    """Trajectories per second, three significant digits."""
    if not math.isfinite(x):
        return "n/a"
    return f"{x:,.0f}" if x >= 100 else f"{x:.3g}"


def fmt_e(x: float) -> str:
    """A difference or an error, in scientific notation."""
    return f"{x:.1e}" if math.isfinite(x) else str(x)


# ============================================================================ results


@dataclasses.dataclass
class Check:
    """One agreement check between a peer and ppr_rs."""

    controller: str
    peer: str
    what: str
    diff: float
    tol: float

    @property
    def ok(self) -> bool:
        """Whether the difference is within the tolerance (NaN fails)."""
        return bool(self.diff <= self.tol)


@dataclasses.dataclass
class Report:
    """Markdown lines plus the structured results of one run."""

    cfg: Config
    lines: list[str] = dataclasses.field(default_factory=list)
    checks: list[Check] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    targets: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    data: dict[str, Any] = dataclasses.field(default_factory=dict)

    def note(self, text: str) -> None:
        """Add a note once."""
        if text not in self.notes:
            self.notes.append(text)

    def add(self, *lines: str) -> None:
        """Append markdown lines."""
        self.lines.extend(lines)

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]], align: str) -> None:
        """Append a markdown table; ``align`` has one ``l`` or ``r`` per column."""
        self.add("| " + " | ".join(header) + " |")
        self.add("|" + "|".join(":---" if a == "l" else "---:" for a in align) + "|")
        for row in rows:
            self.add("| " + " | ".join(row) + " |")
        self.add("")

    def check(self, controller: str, peer: str, what: str, diff: float, tol: float) -> str:
        """Record a check; return the difference formatted for a table (marked if failed)."""
        c = Check(controller, peer, what, diff, tol)
        self.checks.append(c)
        return fmt_e(diff) if c.ok else f"**{fmt_e(diff)} DISAGREES** (tol {tol:.0e})"

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready summary."""
        return {
            "config": dataclasses.asdict(self.cfg),
            "checks": [dataclasses.asdict(c) | {"ok": c.ok} for c in self.checks],
            "targets": self.targets,
            "notes": self.notes,
            "data": self.data,
        }


# ============================================================================ peers for batches


def ppr_batch_runner(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController, cfg: Config, rep: Report
) -> tuple[str, Callable[[FloatArray, FloatArray, int], FloatArray]]:
    """``ppr_rs.monte_carlo`` as ``run(plants, x0, threads) -> metrics (n, 7)``.

    Falls back to the compiled batch (``core_controller(ctrl).batch``) when ``monte_carlo`` is
    not importable or fails on a two-sample probe (the reason goes to the notes).
    """
    core = core_controller(ctrl)

    def core_run(plants: FloatArray, x0: FloatArray, threads: int) -> FloatArray:
        out = core.batch(plants, x0, cfg.dt, cfg.n_steps, ppr_rs.STATE_BOUND, threads)
        return np.asarray(out)[:, : len(METRIC_KEYS)]

    fallback = "ppr_rs compiled batch"
    try:
        from ppr_rs.monte_carlo import monte_carlo
    except ImportError as exc:
        rep.note(f"ppr_rs.monte_carlo is not importable ({exc}); timed {fallback}.")
        return fallback, core_run
    extra: dict[str, Any] = {}
    if "progress" in inspect.signature(monte_carlo).parameters:
        extra["progress"] = False

    def mc_run(plants: FloatArray, x0: FloatArray, threads: int) -> FloatArray:
        mc = monte_carlo(
            ctrl,
            n=x0.shape[0],
            seed=cfg.seed,
            plant=plants,
            x0=x0,
            t_final=cfg.t_final,
            dt=cfg.dt,
            threads=threads,
            **extra,
        )
        return np.column_stack([np.asarray(mc.metrics[k], dtype=np.float64) for k in METRIC_KEYS])

    try:
        probe_x0 = sample_x0(2, cfg.seed)
        probe_pl = np.tile(ctrl.params.as_array(), (2, 1))
        mc_run(probe_pl, probe_x0, 1)
    except Exception as exc:  # any failure means "use the fallback"
        rep.note(
            f"ppr_rs.monte_carlo failed on a probe ({type(exc).__name__}: {exc}); timed {fallback}."
        )
        return fallback, core_run
    return "ppr_rs.monte_carlo", mc_run


# ============================================================================ sections


def single_section(kind: str, cfg: Config, rep: Report) -> dict[str, Any]:
    """One trajectory: timings, agreement, and the RK4 / solve_ivp accuracy."""
    ctrl = make_controller(kind)
    x0 = ppr_rs.PAPER_X0
    n, h = cfg.n_steps, cfg.dt
    ppr_rs.simulate(ctrl, x0, t_final=10 * h, dt=h)  # builds and caches the compiled controller
    out: dict[str, Any] = {"compile": {}}
    tasks: dict[str, Callable[[], Any]] = {
        "ppr_rs.simulate": lambda: ppr_rs.simulate(ctrl, x0, cfg.t_final, h),
        "ppr_rs.reference.simulate": lambda: reference.simulate(ctrl, x0, cfg.ref_horizon, h),
    }
    steps = {"ppr_rs.simulate": n, "ppr_rs.reference.simulate": cfg.n_ref}
    npeer = None
    if peers_numba.HAVE_NUMBA:
        npeer = peers_numba.NumbaPeer(ctrl)
        label = "numba (all kernels)" if cfg.numba_parallel else "numba (serial kernels)"
        out["compile"][label] = npeer.compile(parallel=cfg.numba_parallel)
        tasks["numba @njit RK4"] = lambda: npeer.simulate(x0, n, h)
        steps["numba @njit RK4"] = n
    else:
        rep.note("numba is not installed: its peer is skipped.")
    grid_every = n // GRID_POINTS if n % GRID_POINTS == 0 else n
    t_grid = np.arange(n // grid_every + 1) * h * grid_every
    speer = None
    ivp_name = "scipy solve_ivp RK45"
    try:
        import peers_scipy

        speer = peers_scipy.ScipyPeer(ctrl)
        rtol, atol = peers_scipy.DEFAULT_TOLERANCES[kind]
        ivp_name = f"scipy solve_ivp RK45 (rtol {rtol:.0e}, atol {atol:.0e})"
        tasks[ivp_name] = lambda: speer.simulate(x0, float(t_grid[-1]), t_eval=t_grid)
        steps[ivp_name] = n
    except ImportError:
        rep.note("scipy is not installed: the solve_ivp peer is skipped.")

    tm = interleaved(tasks, cfg.reps)
    med, outs = tm.median, tm.outputs
    out["times"] = tm.wall

    base = final_state(outs["ppr_rs.simulate"])
    ref_base = final_state(ppr_rs.simulate(ctrl, x0, cfg.ref_horizon, h))
    finals = {
        "ppr_rs.simulate": base,
        "ppr_rs.reference.simulate": final_state(outs["ppr_rs.reference.simulate"]),
    }
    if npeer is not None:
        finals["numba @njit RK4"] = outs["numba @njit RK4"][0][-1]
    if speer is not None:
        finals[ivp_name] = outs[ivp_name].y[:, -1]
    ns_ppr = med["ppr_rs.simulate"] / n * 1e9
    rows = []
    for name in tasks:
        ns = med[name] / steps[name] * 1e9
        horizon = cfg.ref_horizon if name == "ppr_rs.reference.simulate" else cfg.t_final
        if name == "ppr_rs.simulate":
            diff = "0 (itself)"
        elif name == "ppr_rs.reference.simulate":
            diff = rep.check(
                kind,
                name,
                f"final state at {horizon:g} s",
                max_diff(finals[name], ref_base),
                EXACT_TOL * scale_of(ref_base),
            )
        elif name == ivp_name:
            diff = rep.check(
                kind, name, "final state", max_diff(finals[name], base), IVP_TOL * scale_of(base)
            )
        else:
            diff = rep.check(
                kind, name, "final state", max_diff(finals[name], base), EXACT_TOL * scale_of(base)
            )
        rows.append(
            [
                name,
                f"{horizon:g} s",
                fmt_int(ns),
                fmt_rate(1e9 / (ns * n)),
                f"{ns / ns_ppr:.2f}x",
                diff,
            ]
        )
        out.setdefault("ns_per_step", {})[name] = ns
    rep.add(f"#### {kind}: one trajectory", "")
    rep.table(
        [
            "peer",
            "horizon",
            "ns / RK4 step",
            f"trajectories/s ({cfg.t_final:g} s)",
            "time vs ppr_rs.simulate",
            "max abs diff of final state vs ppr_rs.simulate",
        ],
        rows,
        "lrrrrr",
    )

    # Accuracy against a fine RK4 reference.
    fine_n = round(cfg.t_final / cfg.fine_dt)
    fine_every = fine_n // (n // grid_every)
    fine = grid_states(ppr_rs.simulate(ctrl, x0, cfg.t_final, cfg.fine_dt, record_every=fine_every))
    rk4 = grid_states(ppr_rs.simulate(ctrl, x0, cfg.t_final, h, record_every=grid_every))
    acc: dict[str, float | int | str] = {
        "rk4_final": max_diff(rk4[-1], fine[-1]),
        "rk4_grid": max_diff(rk4, fine),
    }
    if speer is not None:
        sol = outs[ivp_name]
        ys = sol.y.T
        acc |= {
            "ivp_final": max_diff(ys[-1], fine[-1]),
            "ivp_grid": max_diff(ys, fine),
            "ivp_nfev": int(sol.nfev),
            "ivp_name": ivp_name,
        }
    out["accuracy"] = acc
    if cfg.calibrate and speer is not None:
        cal = []
        for rt, at in CALIBRATION:
            t0 = time.perf_counter()
            sol = speer.simulate(x0, float(t_grid[-1]), rt, at, t_eval=t_grid)
            el = time.perf_counter() - t0
            ys = sol.y.T
            cal.append(
                [
                    f"{rt:.0e}",
                    f"{at:.0e}",
                    fmt_int(sol.nfev),
                    f"{el:.2f}",
                    fmt_e(max_diff(ys[-1], fine[-1])),
                    fmt_e(max_diff(ys, fine)),
                ]
            )
        out["calibration"] = cal
    return out


def batch_section(kind: str, cfg: Config, rep: Report, jax_mod: Any) -> dict[str, Any]:
    """Batches of samples: ppr_rs with 1 and 2 threads against the batch peers."""
    ctrl = make_controller(kind)
    n_steps, h = cfg.n_steps, cfg.dt
    ppr_name, ppr_run = ppr_batch_runner(ctrl, cfg, rep)
    thr = cfg.threads
    npeer = peers_numba.NumbaPeer(ctrl) if peers_numba.HAVE_NUMBA else None
    if npeer is not None:
        npeer.compile(parallel=cfg.numba_parallel)  # already paid in the single section
        if cfg.numba_parallel:
            rep.note(f"numba threading layer: {peers_numba.threading_layer()}.")
    jpeer = jax_mod.JaxPeer(ctrl, n_steps, h) if jax_mod is not None else None
    out: dict[str, Any] = {"sizes": {}, "jax_compile": {}}
    rows: list[list[str]] = []
    for n in cfg.batch_sizes:
        x0s = sample_x0(n, cfg.seed)
        plants = np.ascontiguousarray(np.tile(ctrl.params.as_array(), (n, 1)))
        m = min(n, cfg.loop_cap)
        names = {
            "ppr1": f"{ppr_name}, 1 thread",
            "ppr2": f"{ppr_name}, {thr} threads",
            "loop": "Python loop over ppr_rs.simulate",
            "nb1": "numba, loop over samples",
            "nb2": f"numba prange, {thr} threads",
            "jax": "JAX jit(vmap), XLA CPU",
        }

        def loop(x: FloatArray = x0s, m: int = m) -> FloatArray:
            return np.stack(
                [final_state(ppr_rs.simulate(ctrl, x[i], cfg.t_final, h)) for i in range(m)]
            )

        tasks: dict[str, Callable[[], Any]] = {
            "ppr1": partial(ppr_run, plants, x0s, 1),
            "ppr2": partial(ppr_run, plants, x0s, thr),
            "loop": loop,
        }
        counts = {"ppr1": n, "ppr2": n, "loop": m}
        threads = {"ppr1": "1", "ppr2": str(thr), "loop": "1"}
        if npeer is not None:
            tasks["nb1"] = partial(npeer.batch, plants, x0s, n_steps, h)
            counts["nb1"], threads["nb1"] = n, "1"
            if cfg.numba_parallel:
                tasks["nb2"] = partial(npeer.batch, plants, x0s, n_steps, h, parallel=True)
                counts["nb2"], threads["nb2"] = n, str(thr)
        if jpeer is not None:
            out["jax_compile"][n] = jpeer.compile(n)
            tasks["jax"] = partial(jpeer.batch, plants, x0s)
            counts["jax"], threads["jax"] = n, "XLA default"
        tm = interleaved(tasks, cfg.reps)
        outs = tm.outputs
        per_traj = {k: tm.median[k] / counts[k] for k in tasks}
        base_m = outs["ppr1"]
        loop_final = outs["loop"]
        size_out: dict[str, Any] = {
            "per_traj_s": per_traj,
            "times": tm.wall,
            "counts": counts,
            "cpu_ratio": tm.cpu_ratio,
        }
        for key in tasks:
            pt = per_traj[key]
            same = "ppr2" if threads[key] == str(thr) and key != "ppr1" else "ppr1"
            ratio = pt / per_traj[same]
            d_metrics = "—"
            d_final = "—"
            label = names[key]
            if key == "ppr2":
                d_metrics = rep.check(
                    kind,
                    f"{label} (n={n})",
                    "metrics vs 1 thread",
                    max_diff(outs[key], base_m),
                    0.0,
                )
            elif key in ("nb1", "nb2", "jax"):
                fin, met = outs[key]
                d_metrics = rep.check(
                    kind,
                    f"{label} (n={n})",
                    "metrics",
                    max_diff(met[:, : len(METRIC_KEYS)], base_m),
                    EXACT_TOL * scale_of(base_m),
                )
                d_final = rep.check(
                    kind,
                    f"{label} (n={n})",
                    f"final states of {m} samples",
                    max_diff(fin[:m], loop_final),
                    EXACT_TOL * scale_of(loop_final),
                )
            elif key == "loop" and m < n:
                label += f" ({m} of {n} timed, scaled)"
            rows.append(
                [
                    str(n),
                    label,
                    threads[key],
                    f"{tm.cpu_ratio[key]:.2f}",
                    f"{pt * n:.3g}",
                    fmt_int(pt / n_steps * 1e9),
                    fmt_rate(1.0 / pt),
                    "1 (itself)" if key in ("ppr1", "ppr2") and same == key else f"{ratio:.2f}x",
                    d_metrics,
                    d_final,
                ]
            )
        out["sizes"][n] = size_out
    rep.add(f"#### {kind}: batches", "")
    rep.table(
        [
            "n",
            "peer",
            "threads",
            "CPU / wall",
            "time for n [s]",
            "ns / step / trajectory",
            "trajectories/s",
            "time vs ppr_rs (same threads)",
            "max abs diff of metrics vs ppr_rs",
            "max abs diff of final states vs ppr_rs.simulate",
        ],
        rows,
        "rlllrrrrrr",
    )
    return out


# ============================================================================ driver


def run(cfg: Config) -> Report:
    """Measure everything ``cfg`` asks for and build the report."""
    rep = Report(cfg)
    info = machine_info()
    rep.data["machine"] = info
    jax_mod = None
    if cfg.use_jax:
        try:
            jax_mod = importlib.import_module("peers_jax")
        except ImportError:
            rep.note("JAX is not installed: its batch peer is skipped.")
        else:
            if not jax_mod.HAVE_JAX:
                rep.note("JAX is not installed: its batch peer is skipped.")
                jax_mod = None
    else:
        rep.note("JAX disabled by --no-jax.")

    rep.add(
        "# ppr_rs side-by-side benchmark suite",
        "",
        f"Command: `{info['command']}`",
        "",
        f"- machine: {info['cpu']}, {info['cores']}; {info['platform']}",
        f"- versions: Python {info['python']}, ppr_rs {info['ppr_rs']} ({info['commit']}), "
        f"numpy {info['numpy']}, scipy {info['scipy']}, numba {info['numba']}, "
        f"jax {info['jax']} (jaxlib {info['jaxlib']})",
        f"- scenario: paper Section 5, RobotParams() defaults, plan.rest_to_rest("
        'profile="symmetric"), '
        f"x0 = PAPER_X0; {cfg.t_final:g} s at dt = {cfg.dt:g} s ({cfg.n_steps:,} RK4 steps); "
        "PBC lam = (1, 1, 1, 1), kv = (10, 10, 2); flatness poles -2 x4 "
        "(beta = (16, 32, 24, 8) per flat output)",
        f"- mode: {cfg.mode}; medians of {cfg.reps} interleaved repetition(s); "
        f"batch sizes {', '.join(map(str, cfg.batch_sizes))}; batch x0: PAPER_X0, then uniform "
        f"perturbations (seed {cfg.seed})",
        "",
    )
    single: dict[str, Any] = {}
    batch: dict[str, Any] = {}
    rep.add("## One trajectory", "")
    rep.add(
        "`ppr_rs.simulate` includes the Python call and the returned arrays (t, q, qdot, u, "
        "q_ref, extension at every step); the numba peer records the state and u at every "
        "step; solve_ivp returns its accepted steps plus a 41-point grid, and its 'ns / RK4 "
        f"step' is per {cfg.dt:g} s of simulated time; the reference runs "
        f"{cfg.ref_horizon:g} s and is scaled per step.",
        "",
    )
    for kind in ("pbc", "flatness"):
        single[kind] = single_section(kind, cfg, rep)
    rep.data["single"] = single

    rep.add("## Accuracy: RK4 at dt = 1 ms and solve_ivp against RK4 at dt = 0.1 ms", "")
    rows = []
    for kind in ("pbc", "flatness"):
        acc = single[kind]["accuracy"]
        rows.append(
            [
                kind,
                fmt_e(acc["rk4_final"]),
                fmt_e(acc["rk4_grid"]),
                acc.get("ivp_name", "n/a"),
                fmt_e(acc.get("ivp_final", math.nan)),
                fmt_e(acc.get("ivp_grid", math.nan)),
                fmt_int(acc.get("ivp_nfev", math.nan)),
            ]
        )
    rep.table(
        [
            "controller",
            f"RK4 error at {cfg.t_final:g} s",
            "RK4 max error on the grid",
            "solve_ivp",
            f"solve_ivp error at {cfg.t_final:g} s",
            "solve_ivp max error on the grid",
            "solve_ivp rhs evaluations",
        ],
        rows,
        "lrrlrrr",
    )
    rep.add(
        f"Errors are max abs differences of the closed-loop state (extension included) from "
        f"`ppr_rs.simulate` at dt = {cfg.fine_dt:g} s, at t_final and on a grid of "
        f"{GRID_POINTS + 1} points.",
        "",
    )
    if cfg.calibrate:
        rep.add("### solve_ivp tolerance sweep", "")
        for kind in ("pbc", "flatness"):
            if "calibration" in single[kind]:
                rep.add(f"{kind}:", "")
                rep.table(
                    [
                        "rtol",
                        "atol",
                        "rhs evaluations",
                        "seconds",
                        f"error at {cfg.t_final:g} s",
                        "max error on the grid",
                    ],
                    single[kind]["calibration"],
                    "rrrrrr",
                )

    rep.add("## Batches", "")
    rep.add(
        "Per-trajectory figures; 'time vs ppr_rs' compares with ppr_rs at the same thread count "
        "(1 thread for the single-threaded peers and JAX, whose thread use is XLA's own: see "
        "'CPU / wall', the process CPU time over the wall time). Metrics are compared column by "
        "column with ppr_rs at 1 thread; final states with a Python loop over "
        "`ppr_rs.simulate` on the samples that loop ran.",
        "",
    )
    for kind in ("pbc", "flatness"):
        batch[kind] = batch_section(kind, cfg, rep, jax_mod)
    rep.data["batch"] = batch

    modes = suite_modes.modes_section(cfg, rep, make_controller, interleaved, fmt_int)
    rep.data["modes"] = modes

    rep.add("## Compile times (excluded from the timings)", "")
    rows = []
    for kind in ("pbc", "flatness"):
        for name, sec in single[kind]["compile"].items():
            rows.append([kind, name, "—", f"{sec:.2f}"])
        for n, sec in batch[kind]["jax_compile"].items():
            rows.append([kind, "JAX jit(vmap) lower + compile", str(n), f"{sec:.2f}"])
    rep.table(["controller", "peer", "batch size", "seconds"], rows, "llrr")

    targets_section(cfg, rep, single, batch, modes)

    rep.add("## Agreement", "")
    bad = [c for c in rep.checks if not c.ok]
    rep.add(
        f"{len(rep.checks) - len(bad)} of {len(rep.checks)} checks agree (same-RK4 peers within "
        f"{EXACT_TOL:g} relative to max(1, |value|), solve_ivp within {IVP_TOL:g}, ppr_rs "
        "2 threads bitwise against 1 thread).",
        "",
    )
    for c in bad:
        rep.add(f"- DISAGREES: {c.controller}, {c.peer}, {c.what}: {c.diff:.3e} > {c.tol:.1e}")
    if bad:
        rep.add("")
    if rep.notes:
        rep.add("## Notes", "")
        rep.add(*[f"- {n}" for n in rep.notes], "")
    return rep


def targets_section(
    cfg: Config,
    rep: Report,
    single: dict[str, Any],
    batch: dict[str, Any],
    modes: dict[str, Any] | None = None,
) -> None:
    """The project's performance targets, reported (never asserted)."""
    rep.add("## Targets (reported, not asserted)", "")
    rows = []

    def add(name: str, kind: str, value: float, goal: float, detail: str) -> None:
        met = math.isfinite(value) and value >= goal
        rep.targets.append(
            {
                "target": name,
                "controller": kind,
                "value": value,
                "goal": goal,
                "met": met,
                "detail": detail,
            }
        )
        rows.append(
            [name, kind, f"{value:.2f}x", f">= {goal:g}x", "met" if met else "not met", detail]
        )

    for kind in ("pbc", "flatness"):
        ns = single[kind]["ns_per_step"]
        if "numba @njit RK4" in ns:
            add(
                "ppr_rs.simulate vs numba, one trajectory",
                kind,
                ns["numba @njit RK4"] / ns["ppr_rs.simulate"],
                2.0,
                "numba time / ppr_rs.simulate time",
            )
        sizes = batch[kind]["sizes"]
        n = max(sizes)
        pt = sizes[n]["per_traj_s"]
        add(
            "batch throughput per core vs a Python loop over simulate",
            kind,
            pt["loop"] / pt["ppr1"],
            3.0,
            f"n = {n}, 1 thread",
        )
        add(
            "batch throughput per core vs a Python loop over simulate",
            kind,
            pt["loop"] / (pt["ppr2"] * cfg.threads),
            3.0,
            f"n = {n}, {cfg.threads} threads / {cfg.threads}",
        )
        add(f"{cfg.threads} threads vs 1", kind, pt["ppr1"] / pt["ppr2"], 1.8, f"n = {n}")
        if modes is not None:
            ns = modes[kind]["ns_per_step"]
            for call in ("simulate", "monte_carlo"):
                for rate in suite_modes.RATES:
                    add(
                        "sampled-data (hw) at least as fast per RK4 step as continuous",
                        kind,
                        ns[f"{call}, continuous"] / ns[f"{call}, {rate:g} Hz hw"],
                        1.0,
                        f"{call}, {rate:g} Hz: continuous time / sampled time",
                    )
    rep.table(["target", "controller", "measured", "goal", "status", "how"], rows, "llrrll")
    if cfg.mode == "smoke":
        rep.add("Smoke mode: horizons and batches too small for the targets to mean anything.", "")


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns 1 when an agreement check fails."""
    ap = argparse.ArgumentParser(
        description="ppr_rs side-by-side benchmark suite (see the module docstring)."
    )
    ap.add_argument("--quick", action="store_true", help="batches 1, 8, 64 and 3 repetitions")
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="0.2 s horizons, 1 repetition, tiny batches: checks, not timings",
    )
    ap.add_argument("--reps", type=int, default=None, help="interleaved repetitions (default 5)")
    ap.add_argument("--out", type=Path, default=None, help="also write the markdown here")
    ap.add_argument("--json", type=Path, default=None, help="write machine-readable results here")
    ap.add_argument(
        "--sizes",
        default=None,
        help="batch sizes, comma-separated (default 1,8,64,1000; --quick 1,8,64)",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the batch x0 perturbations")
    ap.add_argument("--no-jax", action="store_true", help="skip the JAX peer")
    ap.add_argument("--calibrate", action="store_true", help="sweep the solve_ivp tolerances")
    args = ap.parse_args(argv)
    cfg = make_config(args)
    rep = run(cfg)
    text = "\n".join(rep.lines).rstrip() + "\n"
    print(text, end="")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    if args.json is not None:
        args.json.write_text(json.dumps(rep.to_json(), indent=1, default=_json_default))
    return 0 if all(c.ok for c in rep.checks) else 1


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


if __name__ == "__main__":
    sys.exit(main())
