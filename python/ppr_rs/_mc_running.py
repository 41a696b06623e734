"""Running Monte-Carlo jobs: the job record, the chunked local runner and the executor runner.

A ``MCJob`` says what is run (the controller), on which samples (the sampled tables) and how
(step, horizon, bound, recording, threads, chunking); both runners take one and deliver each
chunk's results to a ``Sink``. Every sample is integrated alone by the same compiled code, so
results do not depend on threads, chunking or executor.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import math
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from ._mc_results import Trajectories
from ._mc_sampling import SampleTables
from ._sampled import SampledConfig
from .control import FlatnessController, PassivityController
from .metrics import METRIC_NAMES, SETTLE_BAND
from .sim import core_array, core_controller

__all__ = [
    "MAX_RECORD_VALUES",
    "MAX_THREADS",
    "STEP_COST_S",
    "MCJob",
    "Progress",
    "RunSettings",
    "Sink",
    "progress_bar",
    "run",
    "run_chunk",
    "run_executor",
    "run_job",
    "run_local",
    "want_progress",
]

FloatArray = npt.NDArray[np.float64]
Controller = PassivityController | FlatnessController

# Wall time of one RK4 step of one sample on one thread [s] (about 0.3 µs measured for both
# controllers, with a margin); only used to size the first chunk and the executor tasks.
STEP_COST_S = 4.0e-7
# Target wall time of one local chunk [s]: Ctrl-C is handled between chunks.
_LOCAL_CHUNK_S = 0.25
# Target single-thread work per executor task [s], and the number of tasks to aim for at least.
_TASK_S = 1.0
_MIN_TASKS = 16
# Samples the core's batch kernel integrates together (SIMD lanes); chunks are sized in
# multiples of it. Results do not depend on it.
_LANES = 8
#: Largest ``threads`` accepted (more threads than cores only adds overhead).
MAX_THREADS = 1024
#: Largest number of recorded values one ``monte_carlo(record_every=...)`` call may hold
#: (about 2 GB); the core enforces the same cap per call.
MAX_RECORD_VALUES = 250_000_000
_MAX_CHUNK = 1 << 14  # bounds the core's per-call copies (about 0.5 kB per sample)


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """How every sample is integrated and how the run is split.

    Attributes
    ----------
    dt : float
        RK4 step [s].
    n_steps : int
        Steps per sample (the horizon is ``n_steps * dt``).
    state_bound : float
        Divergence bound on the state entries (non-finite always diverges).
    record_every : int or None
        Keep every ``record_every``-th grid point of every trajectory, or record nothing.
    threads : int
        Worker threads per batch call.
    chunk_size : int or None
        Samples per batch call (local) or per task (executor); None sizes them automatically.
    sampled : SampledConfig or None
        Sampled-data settings (rate, steps per period, delay, nominal sensor and actuator, and
        the noise seed as ``sampled.seed``), None for the continuous loop. Each sample's own
        sensor and actuator are the rows of ``SampleTables.hardware``.
    settle_band : float
        Band of the ``t_settle_theta2`` metric on |theta2 - theta2*| [rad].
    """

    dt: float
    n_steps: int
    state_bound: float
    record_every: int | None = None
    threads: int = 1
    chunk_size: int | None = None
    sampled: SampledConfig | None = None
    settle_band: float = SETTLE_BAND

    @property
    def n_records(self) -> int | None:
        """Recorded grid points per sample, or None when not recording."""
        return None if self.record_every is None else self.n_steps // self.record_every + 1


@dataclasses.dataclass(frozen=True, eq=False)
class MCJob:
    """One Monte-Carlo job: what is run, on which samples, and how.

    Attributes
    ----------
    controller : PassivityController or FlatnessController
        The control law (pickled to workers without its compiled core, rebuilt there).
    samples : SampleTables
        The sampled plants, initial states and disturbances, one row per sample.
    settings : RunSettings
        Step, horizon, bound, recording, threads and chunking.
    """

    controller: Controller
    samples: SampleTables
    settings: RunSettings

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.samples)

    def rows(self, a: int, b: int) -> MCJob:
        """The same job on samples ``a`` to ``b - 1`` only (what one chunk or task runs)."""
        return dataclasses.replace(self, samples=self.samples.rows(a, b))


def run_job(job: MCJob) -> Any:
    """Integrate every sample of ``job`` in one batch call (picklable: an executor task).

    Per-sample gains and noise streams go with the samples to the core, whose SIMD lanes
    carry each sample's own gains.

    Returns
    -------
    ndarray, shape (k, 9), or dict
        As ``run_chunk``.
    """
    s, cfg = job.samples, job.settings
    rec = cfg.record_every
    if rec is not None:
        # Every grid point past the horizon is the same record: keeps the value in the core's range.
        rec = min(rec, cfg.n_steps + 1)
    return run_chunk(
        job.controller,
        s.plant,
        s.x0,
        s.disturbance,
        cfg.dt,
        cfg.n_steps,
        cfg.state_bound,
        cfg.threads,
        rec,
        hardware=s.hardware,
        sampled=cfg.sampled,
        first_sample=s.first,
        settle_band=cfg.settle_band,
        gains=s.gains,
        noise_index=s.noise_index,
    )


def run_chunk(
    controller: Controller,
    plant: FloatArray,
    x0: FloatArray,
    disturbance: FloatArray | None,
    dt: float,
    n_steps: int,
    state_bound: float,
    threads: int = 1,
    record_every: int | None = None,
    *,
    hardware: FloatArray | None = None,
    sampled: SampledConfig | None = None,
    first_sample: int = 0,
    settle_band: float = SETTLE_BAND,
    gains: FloatArray | None = None,
    noise_index: npt.NDArray[np.uint64] | None = None,
    kernel: str = "lanes",
) -> Any:
    """Integrate one chunk of samples with the Rust batch runner (picklable: executor tasks).

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law (pickled to workers without its compiled core, rebuilt there).
    plant : ndarray, shape (k, 5)
        Plant parameters per sample.
    x0 : ndarray, shape (k, 8)
        Initial states.
    disturbance : ndarray, shape (k, 18), or None
        Disturbance parameters.
    dt : float
        RK4 step [s].
    n_steps : int
        Number of steps.
    state_bound : float
        Divergence bound.
    threads : int
        Rayon threads for this chunk.
    record_every : int, optional
        Also keep every ``record_every``-th point of each trajectory.
    hardware : ndarray, shape (k, 17), optional
        Sampled-data mode (with ``sampled``): each sample's sensor and actuator.
    sampled : SampledConfig, optional
        Rate, steps per period, delay and noise seed of the sampled-data loop (with
        ``hardware``); None runs the continuous loop.
    first_sample : int
        Global index of the chunk's first sample: sample ``j`` of the chunk draws its sensor
        noise from the stream ``(sampled.seed, first_sample + j)``.
    settle_band : float
        Band of the ``t_settle_theta2`` metric [rad].
    gains : ndarray, shape (k, 7) or (k, 12), optional
        Each sample's packed controller gains (``controller.gains()`` layout: ``lam`` then
        ``kv``, or ``beta`` row-major), checked by the core as the constructor checks them;
        None runs every sample with the controller's own gains.
    noise_index : ndarray of uint64, shape (k,), optional
        Sample ``j`` draws its sensor noise from the stream ``(sampled.seed, noise_index[j])``
        instead (sampled-data mode only).
    kernel : str
        The core's batch kernel: ``"lanes"`` (the faster SIMD kernel for the law and the mode
        on this CPU), ``"lanes8"``, ``"lanes4"`` or ``"scalar"``; bitwise the same results
        (for benchmarks). Metrics-only runs: with ``record_every`` only ``"lanes"``.

    Returns
    -------
    ndarray, shape (k, 9), or dict
        Metrics in ``ppr_rs.metrics.METRIC_NAMES`` order (``diverged`` as 0.0 / 1.0); with
        ``record_every``, a dict with those ``metrics`` and the arrays ``t (n_rec,)``,
        ``q (k, n_rec, 4)``, ``qdot (k, n_rec, 4)``, ``u (k, n_rec, 3)``, ``q_ref (n_rec, 4)``.
    """
    core = core_controller(controller)
    dist = None if disturbance is None else core_array(disturbance)
    if (hardware is None) != (sampled is None):
        raise ValueError("hardware and sampled must be given together (sampled-data mode)")
    smp: dict[str, Any] = {}
    if sampled is not None and hardware is not None:
        smp = {
            "hardware": core_array(hardware),
            "steps_per_period": int(sampled.steps_per_period),
            "rate": float(sampled.control_rate),
            "delay": int(sampled.delay),
            "seed": int(sampled.seed),
            "first_sample": int(first_sample),
        }
    if noise_index is not None:
        if sampled is None:
            raise ValueError("noise_index needs the sampled-data mode (hardware and sampled)")
        smp["noise_index"] = np.require(noise_index, dtype=np.uint64, requirements=["C", "A"])
    if gains is not None:
        smp["gains"] = core_array(gains)
    if record_every is not None and kernel != "lanes":
        raise ValueError(f"kernel: runs with record_every take the default kernel, got {kernel!r}")
    if record_every is not None:
        rec: dict[str, Any] = core.batch_record(
            core_array(plant),
            core_array(x0),
            float(dt),
            int(n_steps),
            float(state_bound),
            int(threads),
            int(record_every),
            dist,
            **smp,
            settle_band=float(settle_band),
        )
        return rec
    out = core.batch(
        core_array(plant),
        core_array(x0),
        float(dt),
        int(n_steps),
        float(state_bound),
        int(threads),
        dist,
        kernel=kernel,
        **smp,
        settle_band=float(settle_band),
    )
    return np.asarray(out, dtype=np.float64)


class Progress(Protocol):
    """What the runners report progress to (a tqdm bar, or nothing)."""

    def update(self, n: int) -> Any: ...

    def close(self) -> Any: ...


class _NoProgress:
    def update(self, n: int) -> None:
        return None

    def close(self) -> None:
        return None


_TQDM_MISSING = "progress=True needs tqdm: pip install 'ppr_rs[mc]'"


def _have_tqdm() -> bool:
    try:
        import tqdm.auto  # noqa: F401
    except ImportError:
        return False
    return True


def want_progress(progress: Any) -> bool:
    """Whether to show a bar: ``True`` (tqdm required), ``False``, or ``None`` (a bar when tqdm
    is importable and stderr is a terminal). Raises up front, before any work."""
    if progress is not None and not isinstance(progress, (bool, np.bool_)):
        raise TypeError(f"progress must be True, False or None, got {type(progress).__name__}")
    if progress is None:
        isatty = getattr(sys.stderr, "isatty", None)
        return bool(callable(isatty) and isatty()) and _have_tqdm()
    if progress and not _have_tqdm():
        raise ImportError(_TQDM_MISSING)
    return bool(progress)


@contextmanager
def progress_bar(enabled: bool, total: int, desc: str) -> Iterator[Progress]:
    """A tqdm bar on stderr when ``enabled`` (see ``want_progress``), else a no-op."""
    bar: Progress = _NoProgress()
    if enabled:
        try:
            from tqdm.auto import tqdm
        except ImportError as exc:  # checked by want_progress; kept for a vanished module
            raise ImportError(_TQDM_MISSING) from exc
        bar = tqdm(total=total, desc=desc, unit="traj", file=sys.stderr, dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()


class Sink:
    """Where chunk results go: metrics (metric-major) and, when recording, trajectories."""

    def __init__(self, n: int, n_rec: int | None) -> None:
        # Metric-major, so that each metric is a contiguous row: no copy when splitting.
        self.metrics = np.empty((len(METRIC_NAMES), n), dtype=np.float64)
        self.n_rec = n_rec
        # Per-sample arrays, filled chunk by chunk.
        self.traj: dict[str, FloatArray] = {}
        # Arrays shared by every sample (the time grid and the reference), set by the first chunk.
        self.shared: dict[str, FloatArray] = {}
        if n_rec is not None:
            self.traj = {
                "q": np.empty((n, n_rec, 4)),
                "qdot": np.empty((n, n_rec, 4)),
                "u": np.empty((n, n_rec, 3)),
            }

    def put(self, a: int, b: int, res: Any) -> None:
        """Store the results of samples ``a`` to ``b - 1`` (a ``run_chunk`` return value)."""
        if isinstance(res, dict):
            for name, arr in self.traj.items():
                arr[a:b] = res[name]
            for name in ("t", "q_ref"):
                self.shared.setdefault(name, np.asarray(res[name], dtype=np.float64))
            res = res["metrics"]
        res = np.asarray(res, dtype=np.float64)
        if res.shape != (b - a, len(METRIC_NAMES)):
            raise RuntimeError(
                f"batch for samples {a}..{b} returned shape {res.shape}, "
                f"expected {(b - a, len(METRIC_NAMES))}"
            )
        self.metrics[:, a:b] = res.T

    def trajectories(self) -> Trajectories | None:
        """The recorded trajectories (read-only), or None when not recording."""
        if self.n_rec is None:
            return None
        t = {**self.traj, **self.shared}
        for arr in t.values():
            arr.setflags(write=False)
        return Trajectories(t=t["t"], q=t["q"], qdot=t["qdot"], u=t["u"], q_ref=t["q_ref"])


def run_local(job: MCJob, bar: Progress, sink: Sink) -> None:
    """Run ``job`` in this process, chunk after chunk (Ctrl-C is handled between chunks)."""
    n, cfg = job.n, job.settings
    threads = cfg.threads
    # Samples per second across the threads; refined from each chunk's wall time.
    rate = threads / (cfg.n_steps * STEP_COST_S)
    last = 0
    pos = 0
    while pos < n:
        if cfg.chunk_size is not None:
            size = cfg.chunk_size
        else:
            size = int(rate * _LOCAL_CHUNK_S)
            if last:
                size = min(size, 2 * last)
            # Whole SIMD groups for every thread (the core integrates samples in groups).
            group = _LANES * threads
            size = max(group, min(size, _MAX_CHUNK) // group * group)
        stop = min(n, pos + size)
        t0 = time.perf_counter()
        sink.put(pos, stop, run_job(job.rows(pos, stop)))
        elapsed = time.perf_counter() - t0
        if elapsed > 0:
            rate = (stop - pos) / elapsed
        last = stop - pos
        bar.update(stop - pos)
        pos = stop


def run_executor(executor: cf.Executor, job: MCJob, bar: Progress, sink: Sink) -> None:
    """Run ``job`` as tasks on ``executor``, one per chunk; pending tasks are cancelled when
    anything (Ctrl-C included) interrupts the wait."""
    n, cfg = job.n, job.settings
    chunk_size = cfg.chunk_size
    if chunk_size is None:
        by_work = max(1, int(_TASK_S / (cfg.n_steps * STEP_COST_S)))
        chunk_size = max(1, min(by_work, math.ceil(n / _MIN_TASKS), _MAX_CHUNK))
        if chunk_size > _LANES:
            chunk_size = chunk_size // _LANES * _LANES
    futures: dict[cf.Future[Any], tuple[int, int]] = {}
    pending: set[cf.Future[Any]] = set()
    try:
        for a in range(0, n, chunk_size):
            b = min(n, a + chunk_size)
            fut = executor.submit(run_job, job.rows(a, b))
            futures[fut] = (a, b)
            pending.add(fut)
        while pending:
            # A timeout keeps the main thread responsive to Ctrl-C while waiting.
            done, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                a, b = futures[fut]
                sink.put(a, b, fut.result())
                bar.update(b - a)
    except BaseException:
        for fut in pending:
            fut.cancel()
        raise


def run(job: MCJob, executor: cf.Executor | None, bar: Progress) -> Sink:
    """Run ``job`` locally or on ``executor``; the results are in the returned ``Sink``."""
    sink = Sink(job.n, job.settings.n_records)
    if executor is None:
        run_local(job, bar, sink)
    else:
        run_executor(executor, job, bar, sink)
    return sink
