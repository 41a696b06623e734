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
(``M, m, l, I, K``), ``PAPER_X0`` for the initial state (``xB, yB, theta, theta2, xB_dot,
yB_dot, theta_dot, theta2_dot``; the former spellings ``xBdot``, ``thetadot``, ... are refused
with the new name) and zero for the disturbance (names ``<field>_<input>`` with ``field`` in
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
promised to stay bitwise stable. The rates keep the stream keys of their former spellings
(``"x0.thetadot"``, ...), so a seed draws for ``theta_dot`` what it drew for ``thetadot``.

Sampled-data control
--------------------
``control_rate``, ``control_delay``, ``sensor`` and ``actuator`` are ``simulate``'s keywords,
checked by the same rule (``docs/sampled_data.md``). ``hardware`` samples the sensor and the
actuator per sample like the plant: a dict from a name of ``SAMPLED_HARDWARE_NAMES``
(``noise_q_<c>``, ``noise_qdot_<c>``, ``resolution_q_<c>`` with ``c`` in ``xB, yB, theta,
theta2``; ``limit_F1``, ``limit_F2``, ``limit_T``; ``time_constant``) to a spec, the other
columns keeping ``sensor``'s and ``actuator``'s values; each name draws from its own stream
``"hardware.<name>"``. The table is ``MCResult.hardware`` (columns ``HARDWARE_NAMES``). Sample
``i`` draws its sensor noise from the counter-based stream keyed by ``(noise_seed, i)``, ``i``
the global sample index, with ``noise_seed`` (``MCResult.noise_seed``) the first 64-bit word
of the stream ``"sensor_noise"`` of ``seed`` (see ``ppr_rs._mc_hardware.noise_seed``): it
shares no stream with any sampled quantity, so turning the noise on changes no plant draw.
``noise_streams`` (an (n,) array of ints >= 0, default ``arange(n)``) chooses the stream of
each sample instead: sample ``i`` draws from ``(noise_seed, noise_streams[i])``, so samples
given the same stream and the same inputs see the same noise, bit for bit (common random
numbers across the trials of a tuning run, say); it is kept as ``MCResult.noise_streams``.
The core's SIMD lanes kernel runs sampled-data samples four or eight (the faster on this
CPU) at a time, bitwise each sample's own run; results stay bitwise the same whatever
threads, chunks or executor.

``x0="matched"`` starts every sample at rest on the controller's plan at t = 0 (the exact
flatness state, ``ppr_rs.flatness.matched_state``).

Per-sample gains
----------------
``gains={name: array}`` gives each sample its own controller gains, the other gains staying
the controller's: ``lam`` (n, 4) and ``kv`` (n, 3) for a ``PassivityController``; ``beta`` or
``poles`` (n, 4) or (n, 3, 4) for a ``FlatnessController`` (poles are turned into ``beta`` by
the constructor's rule, ``beta_from_poles`` per flat output). Every distinct row is checked by
the controller's constructor (``ctrl.replace(name=row)``); a refused row raises a ValueError
naming the field and the sample index (``gains['kv'][7]: ...``), as do an unknown name (the
message lists the valid ones, ``GAIN_NAMES``), a wrong shape or a row count other than ``n``.
The table is ``MCResult.gains`` (the arrays as given, read-only; ``beta`` and ``poles`` as
(n, 3, 4)), and ``MCResult.sample_gains(i)`` is sample ``i``'s row of each, so that
``simulate(ctrl.replace(**mc.sample_gains(i)), **mc.sample_kwargs(i), ...)`` is sample ``i``
bit for bit. The packed gains of each sample go with the sample to the core, whose SIMD lanes
kernel carries each lane's own gains: distinct gains per sample cost nothing over the
controller's own, and the results stay bitwise the same whatever threads, chunks or executor.

Divergence
----------
A sample diverges when a state entry leaves ``state_bound`` or when anything it would record
(state, input, desired q) or accumulate into a metric is not finite, whatever the bound, an
infinite one included: its metrics are NaN, ``diverged`` is True and ``t_diverged`` says when;
its recorded trajectory is finite up to then and NaN after.

Reproducibility
---------------
Every sample is integrated alone by the same compiled code, so the same seed gives bitwise
identical results whatever ``threads``, ``chunk_size`` or ``executor`` (on workers running the
same build of the extension on the same platform), recorded trajectories included.

Layout
------
This module is the public face; the work is split by concept: ``ppr_rs._mc_sampling`` (the
sampled tables), ``ppr_rs._mc_running`` (the job record ``MCJob`` and the local and executor
runners), ``ppr_rs._mc_hardware`` (the sampled sensor and actuator table and the noise seed) and
``ppr_rs._mc_results`` (``MCResult``, ``Trajectories``). Every public name is
importable from here.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import os
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from ._mc_gains import GAIN_NAMES, check_gains
from ._mc_hardware import (
    HARDWARE_LEN,
    HARDWARE_NAMES,
    SAMPLED_HARDWARE_NAMES,
    hardware_table,
    noise_seed,
)
from ._mc_results import SUMMARY_METRICS, VALUE_METRICS, MCResult, Trajectories
from ._mc_running import (
    MAX_RECORD_VALUES,
    MAX_THREADS,
    MCJob,
    RunSettings,
    progress_bar,
    run,
    run_chunk,
    run_job,
    want_progress,
)
from ._mc_sampling import (
    DISTURBANCE_INPUTS,
    DISTURBANCE_NAMES,
    MAX_SAMPLES,
    X0_NAMES,
    DisturbanceArg,
    PlantArg,
    SampleTables,
    X0Arg,
    check_samples,
    disturbance_from_array,
    relative_ranges,
    sample_inputs,
    sample_tables,
    seed_sequence,
)
from ._sampled import sampled_config
from ._validate import PAPER_X0, STATE_BOUND, check_int, horizon
from .control import FlatnessController, PassivityController
from .hardware import Actuator, Sensor
from .metrics import METRIC_NAMES, SETTLE_BAND, check_settle_band
from .sim import check_controller

__all__ = [
    "DISTURBANCE_INPUTS",
    "DISTURBANCE_NAMES",
    "GAIN_NAMES",
    "HARDWARE_LEN",
    "HARDWARE_NAMES",
    "MAX_RECORD_VALUES",
    "MAX_SAMPLES",
    "MAX_THREADS",
    "SAMPLED_HARDWARE_NAMES",
    "SUMMARY_METRICS",
    "VALUE_METRICS",
    "X0_NAMES",
    "MCJob",
    "MCResult",
    "RunSettings",
    "SampleTables",
    "Trajectories",
    "disturbance_from_array",
    "monte_carlo",
    "relative_ranges",
    "run_chunk",
    "run_job",
    "sample_inputs",
]

Controller = PassivityController | FlatnessController

# Public objects say they live here (help, repr and pickles name the public module).
for _obj in (MCResult, Trajectories, MCJob, RunSettings, SampleTables, run_chunk, run_job):
    _obj.__module__ = __name__
del _obj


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
    control_rate: float | None = None,
    control_delay: int = 0,
    sensor: Sensor | None = None,
    actuator: Actuator | None = None,
    hardware: Mapping[str, Any] | npt.NDArray[np.float64] | None = None,
    gains: Mapping[str, Any] | None = None,
    settle_band: float = SETTLE_BAND,
    noise_streams: npt.ArrayLike | None = None,
) -> MCResult:
    """Run ``n`` closed-loop simulations on sampled plants, initial states and disturbances.

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law; it keeps its own (nominal) ``params`` whatever the sampled plant.
    n : int
        Number of samples, in ``1..=MAX_SAMPLES``.
    seed : int >= 0, numpy.random.SeedSequence or None
        Root of every draw (see the module docstring); None draws fresh entropy, recorded in
        ``MCResult.seed``.
    plant : RobotParams, 5 values, array (n, 5), dict or None
        Plant parameters ``M [kg], m [kg], l [m], I [kg·m²], K [N·m/rad]``: fixed, one row per
        sample, or a dict ``{name: spec}`` (others nominal). None means the controller's params.
    x0 : 8 values, array (n, 8), dict or "matched"
        Initial state ``(xB [m], yB [m], theta [rad], theta2 [rad], xB_dot [m/s],
        yB_dot [m/s], theta_dot [rad/s], theta2_dot [rad/s])``; a dict samples the names it
        gives, the others keep ``PAPER_X0``'s values (the default); ``"matched"`` is at rest on
        the controller's plan at t = 0.
    t_final : float
        Horizon [s], > 0.
    dt : float
        RK4 step [s], > 0; ``ceil(t_final / dt)`` steps per sample.
    threads : int, optional
        Rayon threads per batch call, >= 1. Default: all cores (``os.cpu_count()``) for a local
        run, 1 per task with an executor (the executor's workers supply the parallelism). With
        1 the samples run on the calling thread itself (no worker thread is started).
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
        Show a tqdm progress bar on stderr. Default (None): a bar when tqdm is importable and
        stderr is a terminal, none otherwise. ``True`` needs tqdm (the ``mc`` extra:
        ``pip install 'ppr_rs[mc]'``) and raises ImportError without it.
    state_bound : float
        A sample diverges when a state entry exceeds this magnitude (> 0, may be infinite), or
        when anything it records or accumulates is not finite, whatever the bound.
    record_every : int, optional
        Also keep every ``record_every``-th grid point of every trajectory
        (``MCResult.trajectories``; 11 values per sample and record, capped at
        ``MAX_RECORD_VALUES``). Metrics are computed on every step either way.
    control_rate : float, optional
        Sampled-data control at this rate [Hz], as in ``simulate``; None (default) is the
        continuous loop, bitwise unchanged.
    control_delay : int
        Whole periods of delay (needs ``control_rate``).
    sensor : Sensor, optional
        Nominal sensor of every sample (needs ``control_rate`` unless exact).
    actuator : Actuator, optional
        Nominal actuator of every sample (needs ``control_rate`` unless ideal).
    hardware : dict or ndarray (n, 17), optional
        Per-sample sensor and actuator quantities, ``{name: spec}`` with names among
        ``SAMPLED_HARDWARE_NAMES`` (noise levels and resolutions >= 0, limits > 0,
        ``time_constant`` >= 0; specs as for ``plant``), or the whole table (an earlier
        ``MCResult.hardware``, rerun exactly); needs ``control_rate``. Sample ``i``'s
        noise comes from the stream ``(MCResult.noise_seed, i)``, ``noise_seed`` derived from
        ``seed`` (module docstring).
    gains : dict, optional
        Per-sample controller gains, a dict from a gain name of the controller to an array
        with one row per sample; the other gains stay the controller's. Names: ``lam`` (n, 4)
        and ``kv`` (n, 3) for a ``PassivityController``; ``beta`` or ``poles`` [1/s], (n, 4)
        (one row for the three flat outputs) or (n, 3, 4), for a ``FlatnessController``. Each
        row is checked as the controller's constructor checks it (module docstring,
        "Per-sample gains").
    settle_band : float
        Band of the ``t_settle_theta2`` metric on |theta2 - theta2*| [rad], finite and > 0
        (``ppr_rs.metrics``); kept as ``MCResult.settle_band``.
    noise_streams : array of int, shape (n,), optional
        Sensor noise stream of each sample, ints in ``0 .. 2**64 - 1``: sample ``i`` draws its
        noise from ``(MCResult.noise_seed, noise_streams[i])``; default ``arange(n)`` (each
        sample its own). Samples sharing a stream (and their inputs) see the same noise. Needs
        ``control_rate`` (only the sampled-data loop has sensor noise).

    Returns
    -------
    MCResult
        ``metrics`` (dict of (n,) arrays), ``plant`` (n, 5), ``x0`` (n, 8), ``disturbance``
        (n, 18) or None, ``hardware`` (n, 17) or None, ``gains`` (dict) or None,
        ``trajectories`` or None, ``summary()``, ``sample_kwargs(i)``, ``sample_gains(i)``.

    Raises
    ------
    TypeError, ValueError
        A bad argument (the message names it); nothing has run.
    ImportError
        ``progress=True`` without tqdm; nothing has run.
    MemoryError
        The output cannot be allocated.
    KeyboardInterrupt
        Ctrl-C; the run stops after the chunk in flight (pending executor tasks are cancelled).
    """
    check_controller(controller)
    nn = check_samples(n)
    root, seed_used = seed_sequence(seed)
    tf, h, n_steps, bound = horizon(t_final, dt, state_bound)
    if n_steps < 1:
        raise ValueError(f"dt: t_final/dt = {tf / h:.3g} gives no RK4 step; lower dt")
    if executor is not None and (
        isinstance(executor, type) or not callable(getattr(executor, "submit", None))
    ):
        kind = f"the class {executor.__name__}" if isinstance(executor, type) else None
        raise TypeError(
            "executor must be a concurrent.futures.Executor instance, "
            f"got {kind or type(executor).__name__}"
        )
    if threads is None:
        nthreads = 1 if executor is not None else max(1, os.cpu_count() or 1)
    else:
        nthreads = check_int("threads", threads, 1)
        if nthreads > MAX_THREADS:
            raise ValueError(f"threads must be <= {MAX_THREADS}, got {nthreads}")
    chunk = None if chunk_size is None else check_int("chunk_size", chunk_size, 1)
    rec_every = None if record_every is None else check_int("record_every", record_every, 1)
    band = check_settle_band(settle_band)
    settings = RunSettings(h, n_steps, bound, rec_every, nthreads, chunk, settle_band=band)
    n_rec = settings.n_records
    if n_rec is not None and nn * n_rec * 11 > MAX_RECORD_VALUES:
        raise ValueError(
            f"record_every: {nn} samples x {n_rec} records would hold more than "
            f"{MAX_RECORD_VALUES:,} values; raise record_every or lower n"
        )
    n_seed = noise_seed(root)
    sc = sampled_config(h, control_rate, control_delay, sensor, actuator, n_seed)
    hw = hardware_table(sc, hardware, nn, root)
    settings = dataclasses.replace(settings, sampled=sc)
    gtab = check_gains(controller, gains, nn)
    streams = _check_noise_streams(noise_streams, nn, sc is not None)
    show = want_progress(progress)

    tables = sample_tables(controller, nn, root, plant, x0, disturbance)
    tables = dataclasses.replace(
        tables,
        hardware=hw,
        gains=None if gtab is None else gtab.packed,
        noise_index=streams,
    ).freeze()
    job = MCJob(controller, tables, settings)
    t_start = time.perf_counter()
    with progress_bar(show, nn, f"monte_carlo[{controller.kind}]") as bar:
        sink = run(job, executor, bar)
    wall = time.perf_counter() - t_start

    out = sink.metrics
    metrics: dict[str, npt.NDArray[Any]] = {}
    for j, name in enumerate(METRIC_NAMES):
        metrics[name] = out[j] != 0.0 if name == "diverged" else out[j]
    for arr in metrics.values():
        arr.setflags(write=False)
    return MCResult(
        metrics=metrics,
        plant=job.samples.plant,
        x0=job.samples.x0,
        disturbance=job.samples.disturbance,
        hardware=hw,
        gains=None if gtab is None else gtab.given,
        control_rate=None if sc is None else sc.control_rate,
        control_delay=0 if sc is None else sc.delay,
        noise_seed=None if sc is None else sc.seed,
        noise_streams=streams,
        seed=seed_used,
        n=nn,
        controller=str(controller.kind),
        t_final=tf,
        dt=h,
        n_steps=n_steps,
        state_bound=bound,
        settle_band=band,
        wall_time=wall,
        trajectories=sink.trajectories(),
    )


def _check_noise_streams(
    noise_streams: npt.ArrayLike | None, n: int, sampled: bool
) -> npt.NDArray[np.uint64] | None:
    """``noise_streams`` as a read-only uint64 array of shape (n,), or None; raises naming it."""
    if noise_streams is None:
        return None
    if not sampled:
        raise ValueError(
            "noise_streams needs a control_rate (it selects the sensor noise stream of each "
            "sample in the sampled-data loop)"
        )
    try:
        arr = np.asarray(noise_streams)
    except (TypeError, ValueError) as exc:
        raise TypeError("noise_streams must be an array of ints, one per sample") from exc
    if arr.dtype.kind not in "iu":
        raise TypeError(
            f"noise_streams must be an array of ints in 0 .. 2**64 - 1, got dtype {arr.dtype}"
        )
    if arr.shape != (n,):
        raise ValueError(f"noise_streams must have shape ({n},), one per sample, got {arr.shape}")
    if arr.dtype.kind == "i" and n and int(arr.min()) < 0:
        i = int(np.argmin(arr))
        raise ValueError(f"noise_streams must be >= 0, got {int(arr[i])} at sample {i}")
    out = arr.astype(np.uint64)  # always a copy: the caller's array may change later
    out.setflags(write=False)
    return out
