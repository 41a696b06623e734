"""The core under resource limits: a refused allocation is a MemoryError, a refused thread an
ordinary exception, and the worker threads stay few whatever ``threads`` is asked; each time the
process stays usable."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

import ppr_rs
from ppr_rs import _core

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="Linux rlimits and /proc")

PYTHON_DIR = str(Path(ppr_rs.__file__).resolve().parent.parent)

PRELUDE = """
import re, resource, sys
import numpy as np
import ppr_rs

def vm_size():
    status = open("/proc/self/status").read()
    return int(re.search(r"VmSize:\\s+(\\d+) kB", status).group(1)) * 1024

def limit_address_space(headroom):
    resource.setrlimit(resource.RLIMIT_AS, (vm_size() + headroom, resource.RLIM_INFINITY))

def unlimit():
    resource.setrlimit(resource.RLIMIT_AS, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))

pbc = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
"""


def run_script(body: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``body`` (after the prelude) in a fresh interpreter; return the finished process."""
    full_env = {**os.environ, "PYTHONPATH": PYTHON_DIR, **(env or {})}
    full_env.pop("RUST_BACKTRACE", None)
    return subprocess.run(
        [sys.executable, "-c", PRELUDE + textwrap.dedent(body)],
        capture_output=True,
        text=True,
        env=full_env,
        timeout=300,
        check=False,
    )


def assert_clean(out: subprocess.CompletedProcess[str], *lines: str) -> None:
    """Exit status 0, nothing on stderr (no abort message, no panic), ``lines`` printed."""
    assert out.returncode == 0, f"status {out.returncode}\n{out.stdout}\n{out.stderr}"
    assert out.stderr == "", out.stderr
    assert out.stdout.split("\n")[: len(lines)] == list(lines), out.stdout


def test_simulate_out_of_address_space_raises_memory_error() -> None:
    # 19 million records (about 2.4 GB) with 0.5 GB to spare: the output cannot be allocated.
    out = run_script(
        """
        assert ppr_rs.simulate(pbc, t_final=0.5).status == "ok"   # pool and imports warm
        limit_address_space(500_000_000)
        try:
            ppr_rs.simulate(pbc, t_final=19_000.0, dt=1e-3)
        except MemoryError as exc:
            print("MemoryError", "could not allocate" in str(exc))
        res = ppr_rs.simulate(pbc, t_final=1.0)
        print(res.status, len(res))
        unlimit()
        print(ppr_rs.simulate(pbc, t_final=1.0).status)
        """
    )
    assert_clean(out, "MemoryError True", "ok 1001", "ok")


def test_batch_out_of_address_space_raises_memory_error() -> None:
    # The recorded batch asks the core for about 0.9 GB in one call, with 0.5 GB to spare.
    out = run_script(
        """
        ctrl = pbc
        core = ppr_rs.sim.core_controller(ctrl)
        n = 20
        plants = np.tile(ctrl.params.as_array(), (n, 1))
        x0 = np.tile(np.array(ppr_rs.PAPER_X0), (n, 1))
        assert ppr_rs.simulate(ctrl, t_final=0.5).status == "ok"
        limit_address_space(500_000_000)
        try:
            core.batch_record(plants, x0, 1e-3, 500_000, 1e6, 2, 1)
        except MemoryError as exc:
            print("MemoryError", "could not allocate" in str(exc))
        mc = ppr_rs.monte_carlo(ctrl, n=8, t_final=0.2, threads=2, progress=False)
        print(int(np.sum(mc.diverged)))
        """
    )
    assert_clean(out, "MemoryError True", "0")


def test_refused_thread_is_an_ordinary_exception() -> None:
    # The pool is started after the limit leaves no room for a 2 MB thread stack: the system
    # refuses the thread (EAGAIN), as it does at a process-count limit.
    out = run_script(
        """
        np.random.default_rng(0)   # load what monte_carlo loads, before the limit
        limit_address_space(1_000_000)
        errors = []
        for call in (
            lambda: ppr_rs.monte_carlo(pbc, n=8, t_final=0.1, threads=2, progress=False),
            lambda: ppr_rs.monte_carlo(pbc, n=8, t_final=0.1, threads=1, progress=False),
        ):
            try:
                call()
                errors.append("no error")
            except Exception as exc:  # a BaseException (PanicException) would escape
                errors.append(f"{type(exc).__name__}: {exc}")
        # One trajectory, and a batch on one thread, run on the calling thread: they need
        # no worker.
        single = ppr_rs.simulate(pbc, t_final=0.1).status
        unlimit()
        for e in errors:
            print(e.split(" (")[0])
        print(single)
        print(ppr_rs.simulate(pbc, t_final=0.1).status)
        """
    )
    refused = "RuntimeError: threads: the system refused a worker thread"
    assert_clean(out, refused, "no error", "ok", "ok")


def test_refused_thread_by_stack_size_is_an_ordinary_exception() -> None:
    # Every thread asks for a 16 TB stack (RUST_MIN_STACK): the system refuses each one.
    out = run_script(
        """
        for _ in range(2):
            try:
                ppr_rs.monte_carlo(pbc, n=4, t_final=0.1, threads=2, progress=False)
            except RuntimeError as exc:
                print("RuntimeError", "threads" in str(exc))
        # One trajectory, and a batch on one thread, run on the calling thread: they need
        # no worker.
        print(ppr_rs.simulate(pbc, t_final=0.1).status)
        mc = ppr_rs.monte_carlo(pbc, n=4, t_final=0.1, threads=1, progress=False)
        print(int(np.isfinite(mc.metrics["rms_error"]).sum()))
        print(ppr_rs.RobotParams().M)
        """,
        env={"RUST_MIN_STACK": str(1 << 44)},
    )
    assert_clean(out, "RuntimeError True", "RuntimeError True", "ok", "4", "5.0")


def test_a_forked_child_builds_its_own_workers() -> None:
    # A child made by fork inherits the parent's pool but none of its threads: it must not wait
    # for them forever (multiprocessing's default start method on Linux is fork).
    out = run_script(
        """
        import os, time
        mc = ppr_rs.monte_carlo(pbc, n=8, t_final=0.2, threads=2, progress=False)
        pid = os.fork()
        if pid == 0:
            ok = False
            try:
                ok = ppr_rs.simulate(pbc, t_final=0.2).status == "ok"
                again = ppr_rs.monte_carlo(pbc, n=8, t_final=0.2, threads=2, progress=False)
                same = np.array_equal(again.metrics["rms_error"], mc.metrics["rms_error"])
                ok = ok and bool(same)
            finally:
                os._exit(0 if ok else 3)
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                print("child exit", os.waitstatus_to_exitcode(status))
                break
            time.sleep(0.05)
        else:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            print("child hung")
        print(ppr_rs.simulate(pbc, t_final=0.2).status)
        """
    )
    assert_clean(out, "child exit 0", "ok")


def os_threads() -> int:
    status = Path("/proc/self/status").read_text()
    match = re.search(r"Threads:\s+(\d+)", status)
    assert match is not None
    return int(match.group(1))


def pool_threads() -> int:
    fn = getattr(_core, "pool_threads", None)
    return 0 if fn is None else int(fn())


def test_thread_count_stays_bounded_over_many_thread_counts() -> None:
    ctrl = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
    ppr_rs.simulate(ctrl, t_final=0.05)
    base = os_threads() - pool_threads()
    bound = base + max(25, os.cpu_count() or 1)
    for threads in range(2, 26):
        # Up to 8 samples per SIMD group: every one of the `threads` workers gets work.
        mc = ppr_rs.monte_carlo(ctrl, n=8 * threads, t_final=0.02, threads=threads, progress=False)
        assert not mc.diverged.any()
        ppr_rs.simulate(ctrl, t_final=0.02)
    # Replaced pools end their threads asynchronously: wait for them to go (a bound, not a time).
    deadline = time.monotonic() + 30.0
    while os_threads() > bound and time.monotonic() < deadline:
        time.sleep(0.05)
    assert os_threads() <= bound
    assert 25 <= pool_threads() <= bound - base
    # The pool serves smaller requests without growing.
    size = pool_threads()
    ppr_rs.monte_carlo(ctrl, n=40, t_final=0.02, threads=3, progress=False)
    ppr_rs.simulate(ctrl, t_final=0.02)
    assert pool_threads() == size


def test_simulate_uses_the_pool_not_a_fresh_thread_per_call() -> None:
    ctrl = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
    ppr_rs.simulate(ctrl, t_final=0.02)
    known = set(os.listdir("/proc/self/task"))
    seen: set[str] = set()
    stop = threading.Event()

    def watch() -> None:
        known.add(str(threading.get_native_id()))
        while not stop.is_set():
            seen.update(os.listdir("/proc/self/task"))

    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        for _ in range(40):
            ppr_rs.simulate(ctrl, t_final=2.0)
    finally:
        stop.set()
        watcher.join()
    assert seen, "the watcher saw no thread"
    assert seen <= known, f"threads started per call: {sorted(seen - known)}"
