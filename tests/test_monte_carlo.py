"""Tests of ``ppr_rs.monte_carlo``: sampling, reproducibility, executors, divergence, bad input."""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import pickle
import signal
import subprocess
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import metrics as mmetrics
from ppr_rs.monte_carlo import (
    DISTURBANCE_NAMES,
    SUMMARY_METRICS,
    X0_NAMES,
    MCResult,
    disturbance_from_array,
    relative_ranges,
    run_chunk,
    sample_inputs,
)

st = pytest.importorskip("scipy.stats")

T_FINAL = 3.0
DT = 1e-3
NOMINAL = ppr_rs.RobotParams()


@pytest.fixture(scope="module")
def traj() -> ppr_rs.Trajectory:
    # A short manoeuvre so that a 3 s horizon contains motion, not only rest.
    return ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.5, t1=2.5
    )


@pytest.fixture(scope="module")
def pbc(traj: ppr_rs.Trajectory) -> ppr_rs.PassivityController:
    return ppr_rs.PassivityController(NOMINAL, traj)


@pytest.fixture(scope="module")
def flat(traj: ppr_rs.Trajectory) -> ppr_rs.FlatnessController:
    return ppr_rs.FlatnessController(NOMINAL, traj, poles=(-2, -2.5, -3, -3.5))


@pytest.fixture(params=["pbc", "flat"])
def ctrl(request: pytest.FixtureRequest, pbc: Any, flat: Any) -> Any:
    return pbc if request.param == "pbc" else flat


PLANT = {"M": (4.0, 6.0), "m": st.uniform(0.4, 0.2), "l": (0.35, 0.45), "K": st.norm(2.0, 0.1)}
X0 = {"xB": (0.4, 0.6), "theta2": st.norm(0.8, 0.05), "theta_dot": (-0.2, 0.2)}
DIST = {
    "constant_F1": (-0.2, 0.2),
    "step_T": (-0.1, 0.1),
    "step_time_T": (0.5, 2.5),
    "sin_amp_F2": (0.0, 0.3),
    "sin_freq_F2": (1.0, 4.0),
    "sin_phase_F2": (0.0, 2 * math.pi),
}


def run(ctrl: Any, n: int = 12, **kw: Any) -> MCResult:
    args: dict[str, Any] = dict(
        seed=7, plant=PLANT, x0=X0, disturbance=DIST, t_final=T_FINAL, dt=DT, progress=False
    )
    args.update(kw)
    return ppr_rs.monte_carlo(ctrl, n, **args)


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def assert_bitwise(a: MCResult, b: MCResult) -> None:
    assert a.n == b.n
    for name in mmetrics.METRIC_NAMES:
        if name == "diverged":
            np.testing.assert_array_equal(a.metrics[name], b.metrics[name])
        else:
            np.testing.assert_array_equal(
                bits(a.metrics[name]), bits(b.metrics[name]), err_msg=name
            )
    np.testing.assert_array_equal(bits(a.plant), bits(b.plant))
    np.testing.assert_array_equal(bits(a.x0), bits(b.x0))
    assert (a.disturbance is None) == (b.disturbance is None)
    if a.disturbance is not None and b.disturbance is not None:
        np.testing.assert_array_equal(bits(a.disturbance), bits(b.disturbance))


def tiny_run_works(ctrl: Any) -> None:
    mc = ppr_rs.monte_carlo(ctrl, n=2, t_final=0.1, progress=False)
    assert mc.metrics["rms_error"].shape == (2,)


# --------------------------------------------------------------------------- API and results


def test_exports() -> None:
    import sys

    assert callable(ppr_rs.monte_carlo)
    assert ppr_rs.monte_carlo is sys.modules["ppr_rs.monte_carlo"].monte_carlo
    assert ppr_rs.MCResult is MCResult
    assert {"monte_carlo", "MCResult"} <= set(ppr_rs.__all__)


def test_result_fields(pbc: Any) -> None:
    mc = run(pbc, n=5)
    assert isinstance(mc, MCResult)
    assert mc.n == 5 == len(mc)
    assert mc.seed == 7
    assert mc.controller == "pbc"
    assert set(mmetrics.METRIC_NAMES) == set(mc.metrics)
    for name, v in mc.metrics.items():
        assert v.shape == (5,)
        assert v.dtype == (np.bool_ if name == "diverged" else np.float64)
        assert not v.flags.writeable
    assert mc.plant.shape == (5, 5) and mc.x0.shape == (5, 8)
    assert mc.disturbance is not None and mc.disturbance.shape == (5, 18)
    assert mc.n_steps == 3000 and mc.t_final == T_FINAL and mc.dt == DT
    assert not np.any(mc.diverged)
    assert np.all(np.isnan(mc.metrics["t_diverged"]))
    assert "MCResult" in repr(mc)


def test_metrics_equal_simulate(ctrl: Any) -> None:
    mc = run(ctrl, n=6)
    for i in range(mc.n):
        kw = mc.sample_kwargs(i)
        res = ppr_rs.simulate(ctrl, t_final=T_FINAL, dt=DT, **kw)
        ref = mmetrics.compute(res)
        for name in mmetrics.METRIC_NAMES:
            got = mc.metrics[name][i]
            if name == "diverged":
                assert bool(got) == ref[name]
            else:
                np.testing.assert_allclose(got, ref[name], rtol=1e-12, atol=0, err_msg=name)


def test_fixed_values_and_defaults(pbc: Any) -> None:
    mc = ppr_rs.monte_carlo(pbc, n=3, t_final=0.2, progress=False)
    np.testing.assert_array_equal(mc.plant, np.tile(NOMINAL.as_array(), (3, 1)))
    np.testing.assert_array_equal(mc.x0, np.tile(ppr_rs.PAPER_X0, (3, 1)))
    assert mc.disturbance is None
    # identical samples give identical metrics
    assert np.all(mc.metrics["rms_error"] == mc.metrics["rms_error"][0])
    p = NOMINAL.replace(K=3.0)
    mc2 = ppr_rs.monte_carlo(
        pbc, n=3, plant=p, x0=[0.5] * 4 + [0.0] * 4, t_final=0.2, progress=False
    )
    np.testing.assert_array_equal(mc2.plant, np.tile(p.as_array(), (3, 1)))
    np.testing.assert_array_equal(mc2.x0[:, :4], 0.5)
    rows = np.array([[5, 0.5, 0.4, 0.2, k] for k in (1.0, 2.0, 3.0)])
    x0s = np.tile(ppr_rs.PAPER_X0, (3, 1))
    mc3 = ppr_rs.monte_carlo(pbc, n=3, plant=rows, x0=x0s, t_final=0.2, progress=False)
    np.testing.assert_array_equal(mc3.plant, rows)
    np.testing.assert_array_equal(mc3.metrics["rms_error"][1], mc.metrics["rms_error"][0])
    # the same through RobotParams, the plant argument's 5-value form
    mc4 = ppr_rs.monte_carlo(pbc, n=3, plant=[5, 0.5, 0.4, 0.2, 3.0], t_final=0.2, progress=False)
    np.testing.assert_array_equal(mc4.metrics["rms_error"], mc3.metrics["rms_error"][2])


def test_dict_values_kinds(pbc: Any) -> None:
    vals = np.linspace(4.0, 6.0, 4)
    mc = ppr_rs.monte_carlo(
        pbc,
        n=4,
        plant={"M": vals, "K": 2.5, "l": (0.3, 0.3), "I": st.Uniform(a=0.15, b=0.25)},
        x0={"yB": -0.1},
        t_final=0.1,
        progress=False,
    )
    np.testing.assert_array_equal(mc.plant[:, 0], vals)
    assert np.all(mc.plant[:, 4] == 2.5) and np.all(mc.plant[:, 2] == 0.3)
    assert np.all((mc.plant[:, 3] >= 0.15) & (mc.plant[:, 3] <= 0.25))
    assert np.all(mc.plant[:, 1] == NOMINAL.m)  # unspecified: nominal
    assert np.all(mc.x0[:, 1] == -0.1) and np.all(mc.x0[:, 0] == ppr_rs.PAPER_X0[0])


# --------------------------------------------------------------------------- seeds and streams


def test_seed_reproducible_and_seeds_differ(pbc: Any) -> None:
    a, b, c = run(pbc, seed=3), run(pbc, seed=3), run(pbc, seed=4)
    assert_bitwise(a, b)
    assert not np.array_equal(a.plant, c.plant)
    assert not np.array_equal(a.x0, c.x0)
    assert not np.array_equal(a.metrics["rms_error"], c.metrics["rms_error"])


def test_seed_sequence_and_none(pbc: Any) -> None:
    ss = np.random.SeedSequence(12345)
    a = run(pbc, n=4, seed=ss, t_final=0.1)
    b = run(pbc, n=4, seed=np.random.SeedSequence(12345), t_final=0.1)
    np.testing.assert_array_equal(a.plant, b.plant)
    c = run(pbc, n=4, seed=None, t_final=0.1)
    assert isinstance(c.seed, int)
    d = run(pbc, n=4, seed=c.seed, t_final=0.1)
    assert_bitwise(c, d)


def test_streams_are_per_name(pbc: Any) -> None:
    base = sample_inputs(pbc, 50, 1, plant={"M": (4, 6)}, x0={"xB": (0, 1)})
    more = sample_inputs(
        pbc,
        50,
        1,
        plant={"M": (4, 6), "K": st.norm(2, 0.1)},
        x0={"xB": (0, 1), "yB": (0, 1)},
        disturbance={"step_T": (0, 1)},
    )
    np.testing.assert_array_equal(base[0][:, 0], more[0][:, 0])  # M unchanged by adding K
    np.testing.assert_array_equal(base[1][:, 0], more[1][:, 0])  # xB unchanged by adding yB
    assert not np.array_equal(more[0][:, 0], more[1][:, 0])
    # names are independent streams even with identical specs
    same = sample_inputs(pbc, 50, 1, plant={"M": (1, 2), "m": (1, 2)})[0]
    assert not np.array_equal(same[:, 0], same[:, 1])
    # the group is part of the stream: x0 "xB" and disturbance fields differ from plant draws
    assert more[2] is not None
    col = DISTURBANCE_NAMES.index("step_T")
    assert not np.array_equal(more[2][:, col], (more[1][:, 0]))
    # ranges are affine in one U: the same quantiles at every width
    w1 = sample_inputs(pbc, 50, 1, plant={"M": (4.5, 5.5)})[0][:, 0]
    w2 = sample_inputs(pbc, 50, 1, plant={"M": (4.0, 6.0)})[0][:, 0]
    np.testing.assert_allclose((w1 - 4.5) / 1.0, (w2 - 4.0) / 2.0, rtol=0, atol=1e-12)


def test_common_random_numbers(pbc: Any, flat: Any) -> None:
    a, b = run(pbc, n=8), run(flat, n=8)
    np.testing.assert_array_equal(a.plant, b.plant)
    np.testing.assert_array_equal(a.x0, b.x0)
    assert a.disturbance is not None and b.disturbance is not None
    np.testing.assert_array_equal(a.disturbance, b.disturbance)
    assert not np.array_equal(a.metrics["rms_error"], b.metrics["rms_error"])


# --------------------------------------------------------------------------- reproducibility


def test_bitwise_across_threads_and_chunks(ctrl: Any) -> None:
    ref = run(ctrl, n=23, threads=1)
    for threads, chunk in ((2, None), (2, 1), (1, 5), (2, 7), (2, 23), (2, 100)):
        assert_bitwise(ref, run(ctrl, n=23, threads=threads, chunk_size=chunk))


def test_bitwise_thread_pool_executor(ctrl: Any) -> None:
    ref = run(ctrl, n=17, threads=2)
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        assert_bitwise(ref, run(ctrl, n=17, executor=ex))
        assert_bitwise(ref, run(ctrl, n=17, executor=ex, chunk_size=4, threads=2))


def test_bitwise_process_pool(pbc: Any, flat: Any) -> None:
    refs = [run(c, n=20, threads=2) for c in (pbc, flat)]
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that ran rayon threads
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as ex:
        for c, ref in zip((pbc, flat), refs, strict=True):
            assert_bitwise(ref, run(c, n=20, executor=ex, chunk_size=3))
        assert_bitwise(refs[0], run(pbc, n=20, executor=ex))


def test_bitwise_dask_local_cluster(pbc: Any, flat: Any) -> None:
    distributed = pytest.importorskip("distributed")
    refs = [run(c, n=20, threads=2) for c in (pbc, flat)]
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        ex = client.get_executor()
        for c, ref in zip((pbc, flat), refs, strict=True):
            assert_bitwise(ref, run(c, n=20, executor=ex, chunk_size=6))
        assert_bitwise(refs[1], run(flat, n=20, executor=ex))


def test_run_chunk_is_picklable_task(pbc: Any) -> None:
    mc = run(pbc, n=4)
    out = pickle.loads(pickle.dumps(run_chunk))(
        pickle.loads(pickle.dumps(pbc)), mc.plant, mc.x0, mc.disturbance, DT, mc.n_steps, 1e6, 1
    )
    assert out.shape == (4, len(mmetrics.METRIC_NAMES))
    np.testing.assert_array_equal(bits(out[:, 0]), bits(mc.metrics["rms_error"]))


def test_controllers_pickle_without_core(pbc: Any, flat: Any) -> None:
    for c in (pbc, flat):
        ppr_rs.simulate(c, t_final=0.1)
        assert "_core_cache" in c.__dict__
        c2 = pickle.loads(pickle.dumps(c))
        assert "_core_cache" not in c2.__dict__
        for v in c2.__dict__.values():
            if isinstance(v, np.ndarray):
                assert not v.flags.writeable
        a, b = ppr_rs.simulate(c, t_final=0.5), ppr_rs.simulate(c2, t_final=0.5)
        np.testing.assert_array_equal(a.q, b.q)


# --------------------------------------------------------------------------- disturbances


def test_disturbance_forms(pbc: Any) -> None:
    d = ppr_rs.Disturbance(constant=(0.1, -0.1, 0.02), sin_amp=0.05, sin_freq=2.0)
    a = run(pbc, n=4, disturbance=d)
    assert a.disturbance is not None
    np.testing.assert_array_equal(a.disturbance, np.tile(d.as_array(), (4, 1)))
    b = run(pbc, n=4, disturbance=d.as_array())
    c = run(pbc, n=4, disturbance=np.tile(d.as_array(), (4, 1)))
    assert_bitwise(a, b)
    assert_bitwise(a, c)
    res = ppr_rs.simulate(
        pbc,
        t_final=T_FINAL,
        dt=DT,
        disturbance=d,
        **{k: v for k, v in a.sample_kwargs(2).items() if k != "disturbance"},
    )
    np.testing.assert_allclose(
        a.metrics["rms_error"][2], mmetrics.compute(res)["rms_error"], rtol=1e-12
    )
    # an all-zero disturbance is the undisturbed run, bitwise
    z = run(pbc, n=4, disturbance=ppr_rs.Disturbance())
    none = run(pbc, n=4, disturbance=None)
    for name in ("rms_error", "effort_l2", "max_deflection"):
        np.testing.assert_array_equal(bits(z.metrics[name]), bits(none.metrics[name]))
    # the disturbance changes the outcome
    assert not np.array_equal(a.metrics["rms_error"], none.metrics["rms_error"])


def test_disturbance_names_and_roundtrip() -> None:
    assert len(DISTURBANCE_NAMES) == 18 and len(set(DISTURBANCE_NAMES)) == 18
    assert DISTURBANCE_NAMES[0] == "constant_F1" and DISTURBANCE_NAMES[-1] == "sin_phase_T"
    d = ppr_rs.Disturbance(constant=(1, 2, 3), step=(4, 5, 6), step_time=7, sin_phase=(0, 1, 2))
    arr = d.as_array()
    assert arr[DISTURBANCE_NAMES.index("step_F2")] == 5.0
    assert arr[DISTURBANCE_NAMES.index("sin_phase_T")] == 2.0
    np.testing.assert_array_equal(disturbance_from_array(arr).as_array(), arr)
    assert X0_NAMES[3] == "theta2"


def test_relative_ranges() -> None:
    r = relative_ranges(NOMINAL, 0.2)
    assert set(r) == {"M", "m", "l", "I", "K"}
    assert r["M"] == pytest.approx((4.0, 6.0))
    assert relative_ranges(NOMINAL, 0.1, names=["K"]) == {"K": pytest.approx((1.8, 2.2))}
    with pytest.raises(ValueError, match="fraction"):
        relative_ranges(NOMINAL, 1.0)
    with pytest.raises(ValueError, match="unknown"):
        relative_ranges(NOMINAL, 0.1, names=["Q"])


# --------------------------------------------------------------------------- divergence


def test_divergence_isolation(ctrl: Any) -> None:
    good = run(ctrl, n=6, seed=11, disturbance=None)
    plants = good.plant.copy()
    x0s = good.x0.copy()
    bad_plant = NOMINAL.replace(K=1e9).as_array()  # stiff spring: RK4 at 1 ms is unstable
    bad_x0 = np.array([0.4, 0.4, 0.6, 0.6, 1e4, 0.0, 0.0, 0.0])  # beyond the bound at once
    mix_p = np.vstack([bad_plant, plants[:3], plants[0], plants[3:], bad_plant])
    mix_x = np.vstack([x0s[0], x0s[:3], bad_x0, x0s[3:], x0s[1]])
    bound = 1e3
    mixed = ppr_rs.monte_carlo(
        ctrl,
        n=9,
        plant=mix_p,
        x0=mix_x,
        t_final=T_FINAL,
        dt=DT,
        state_bound=bound,
        threads=2,
        chunk_size=4,
        progress=False,
    )
    div = mixed.diverged
    np.testing.assert_array_equal(div, [True, False, False, False, True, False, False, False, True])
    for name in mmetrics.METRIC_NAMES[:6]:
        assert np.all(np.isnan(mixed.metrics[name][div]))
        assert np.all(np.isfinite(mixed.metrics[name][~div]))
    td = mixed.metrics["t_diverged"]
    assert np.all(np.isfinite(td[div]) & (td[div] > 0) & (td[div] <= T_FINAL))
    assert td[4] == pytest.approx(DT)  # the huge velocity leaves the bound on the first step
    solo_rows = [1, 2, 3, 5, 6, 7]
    solo_good = ppr_rs.monte_carlo(
        ctrl, n=6, plant=plants, x0=x0s, t_final=T_FINAL, dt=DT, state_bound=bound, progress=False
    )
    for name in mmetrics.METRIC_NAMES:
        if name == "diverged":
            continue
        np.testing.assert_array_equal(
            bits(mixed.metrics[name][solo_rows]), bits(solo_good.metrics[name]), err_msg=name
        )
    for i in (0, 4):  # the diverged samples agree with simulate on when they diverged
        res = ppr_rs.simulate(
            ctrl, t_final=T_FINAL, dt=DT, state_bound=bound, **mixed.sample_kwargs(i)
        )
        assert res.status == "diverged"
        assert res.t_diverged == pytest.approx(td[i], rel=1e-12)
    s = mixed.summary()
    assert s["n_diverged"] == 3 and s["divergence_rate"] == pytest.approx(3 / 9)
    assert s["metrics"]["rms_error"]["count"] == 6


# --------------------------------------------------------------------------- summary


def test_summary(pbc: Any) -> None:
    mc = run(pbc, n=30)
    s = mc.summary()
    assert s["n"] == 30 and s["n_diverged"] == 0 and s["divergence_rate"] == 0.0
    v = mc.metrics["rms_error"]
    row = s["metrics"]["rms_error"]
    for q, key in ((0.05, "p5"), (0.25, "p25"), (0.5, "p50"), (0.75, "p75"), (0.95, "p95")):
        assert row[key] == pytest.approx(np.quantile(v, q), rel=1e-14)
    assert row["mean"] == pytest.approx(np.mean(v))
    assert row["min"] == np.min(v) and row["max"] == np.max(v)
    assert set(s["metrics"]) == set(SUMMARY_METRICS)
    assert "p2.5" in mc.summary(quantiles=[0.025])["metrics"]["max_error"]
    table = mc.summary_table()
    assert "| rms_error |" in table and "0 of 30 samples diverged" in table
    with pytest.raises(ValueError, match="quantiles"):
        mc.summary(quantiles=[1.5])
    with pytest.raises(IndexError):
        mc.sample_kwargs(30)


def test_summary_all_diverged(pbc: Any) -> None:
    mc = ppr_rs.monte_carlo(
        pbc, n=3, x0=[0, 0, 0, 0, 1e4, 0, 0, 0], state_bound=10.0, t_final=0.1, progress=False
    )
    s = mc.summary()
    assert s["divergence_rate"] == 1.0
    assert math.isnan(s["metrics"]["rms_error"]["p50"])
    assert s["t_diverged"]["count"] == 3


def test_to_dataframe(pbc: Any) -> None:
    pytest.importorskip("pandas")
    df = run(pbc, n=3).to_dataframe()
    assert len(df) == 3 and "plant_K" in df and "x0_theta2" in df and "d_step_time_T" in df


# --------------------------------------------------------------------------- progress, Ctrl-C


def test_progress_bar(pbc: Any, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("tqdm")
    run(pbc, n=4, progress=True)
    assert "monte_carlo[pbc]" in capsys.readouterr().err
    run(pbc, n=4, progress=None)  # auto: stderr is not a terminal under pytest
    assert capsys.readouterr().err == ""


def _sigint_after(delay: float) -> subprocess.Popen[bytes]:
    """Send this process SIGINT after ``delay`` seconds from another process, as a terminal's
    Ctrl-C comes from outside (a timer thread of this process would need the GIL to send it)."""
    return subprocess.Popen(["sh", "-c", f"sleep {delay}; kill -INT {os.getpid()}"])


@pytest.fixture()
def sigint_raises() -> Iterator[None]:
    """Python's own SIGINT handler for the test: a process started in the background by a
    non-interactive shell inherits SIGINT ignored, and Python then installs no handler."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _stop(sender: subprocess.Popen[bytes]) -> None:
    if sender.poll() is None:
        sender.kill()
    sender.wait()


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
@pytest.mark.usefixtures("sigint_raises")
def test_ctrl_c_interrupts_and_leaves_interpreter_usable(pbc: Any) -> None:
    # A run of about 30 s; SIGINT arrives after 0.5 s and must stop it within about a chunk.
    t0 = time.perf_counter()
    sender = _sigint_after(0.5)
    try:
        with pytest.raises(KeyboardInterrupt):
            ppr_rs.monte_carlo(pbc, n=30_000, t_final=T_FINAL, threads=1, progress=False)
    finally:
        _stop(sender)
    assert time.perf_counter() - t0 < 10.0
    tiny_run_works(pbc)


# --------------------------------------------------------------------------- bad input


BAD: list[tuple[dict[str, Any], type[Exception], str]] = [
    ({"n": 0}, ValueError, "n must be >= 1"),
    ({"n": -3}, ValueError, "n must be"),
    ({"n": 2.5}, TypeError, "n must be an int"),
    ({"n": True}, TypeError, "n must be an int"),
    ({"seed": -1}, ValueError, "seed"),
    ({"seed": 1.5}, TypeError, "seed"),
    ({"plant": {"M": (-1.0, 2.0)}}, ValueError, r"plant\['M'\].*low > 0"),
    ({"plant": {"M": (0.0, 2.0)}}, ValueError, r"plant\['M'\]"),
    ({"plant": {"M": (1.0, math.inf)}}, ValueError, r"plant\['M'\].*finite"),
    ({"plant": {"M": (math.nan, 1.0)}}, ValueError, r"plant\['M'\].*finite"),
    ({"plant": {"M": (3.0, 2.0)}}, ValueError, r"plant\['M'\].*low <= high"),
    ({"plant": {"M": (1.0, 2.0, 3.0)}}, ValueError, r"plant\['M'\].*\(low, high\)"),
    ({"plant": {"M": ("a", 2.0)}}, TypeError, r"plant\['M'\]"),
    ({"plant": {"Q": (1.0, 2.0)}}, ValueError, "plant: unknown name"),
    ({"plant": {"k": (1.0, 2.0)}}, ValueError, "plant: unknown name"),
    ({"plant": {"M": st.norm}}, TypeError, r"plant\['M'\].*not frozen"),
    ({"plant": {"M": "norm"}}, TypeError, r"plant\['M'\]"),
    ({"plant": {"M": lambda: 5.0}}, TypeError, r"plant\['M'\]"),
    ({"plant": {"M": np.random.default_rng(0)}}, TypeError, r"plant\['M'\]"),
    ({"plant": {"M": st.norm(5.0, 10.0)}}, ValueError, r"plant\['M'\].*<= 0"),
    ({"plant": {"M": 0.0}}, ValueError, r"plant\['M'\]"),
    ({"plant": {"M": math.nan}}, ValueError, r"plant\['M'\]"),
    ({"plant": {"M": np.ones(3)}}, ValueError, r"plant\['M'\].*shape \(4,\)"),
    ({"plant": {"M": st.multivariate_normal([5, 5])}}, (TypeError, ValueError), r"plant\['M'\]"),  # type: ignore[list-item]
    ({"plant": np.ones((4, 4))}, ValueError, r"plant.*\(4, 5\)"),
    ({"plant": np.ones((5, 5))}, ValueError, r"plant.*\(4, 5\)"),
    ({"plant": np.ones(4)}, ValueError, "plant"),
    ({"plant": -np.ones((4, 5))}, ValueError, "plant parameters must be > 0"),
    ({"plant": np.full((4, 5), np.nan)}, ValueError, "plant must be finite"),
    ({"plant": "abc"}, TypeError, "plant"),
    ({"plant": [[1, 2], [3]]}, TypeError, "plant"),
    ({"x0": {"zz": (0.0, 1.0)}}, ValueError, "x0: unknown name"),
    ({"x0": {"xB": (0.0, math.nan)}}, ValueError, r"x0\['xB'\]"),
    ({"x0": {"xB": st.norm}}, TypeError, r"x0\['xB'\]"),
    ({"x0": np.zeros(7)}, ValueError, r"x0.*\(8,\)"),
    ({"x0": np.zeros((4, 7))}, ValueError, r"x0.*\(4, 8\)"),
    ({"x0": np.zeros((5, 8))}, ValueError, r"x0.*\(4, 8\)"),
    ({"x0": [0, 0, 0, math.inf, 0, 0, 0, 0]}, ValueError, "x0 must be finite"),
    ({"x0": "abc"}, TypeError, "x0"),
    ({"disturbance": {"constant_F4": (0.0, 1.0)}}, ValueError, "disturbance: unknown name"),
    ({"disturbance": {"step": (0.0, 1.0)}}, ValueError, "disturbance: unknown name"),
    ({"disturbance": {"step_T": (1.0, 0.0)}}, ValueError, r"disturbance\['step_T'\]"),
    ({"disturbance": {"step_T": st.norm}}, TypeError, r"disturbance\['step_T'\]"),
    ({"disturbance": np.zeros((4, 17))}, ValueError, r"disturbance.*\(4, 18\)"),
    ({"disturbance": np.full(18, np.inf)}, ValueError, "disturbance must be finite"),
    ({"disturbance": "abc"}, TypeError, "disturbance"),
    ({"threads": 0}, ValueError, "threads must be >= 1"),
    ({"threads": -2}, ValueError, "threads"),
    ({"threads": 1.5}, TypeError, "threads"),
    ({"threads": 10**6}, ValueError, "threads must be <="),
    ({"chunk_size": 0}, ValueError, "chunk_size"),
    ({"chunk_size": 2.0}, TypeError, "chunk_size"),
    ({"executor": object()}, TypeError, "executor"),
    ({"t_final": 0.0}, ValueError, "t_final"),
    ({"t_final": math.nan}, ValueError, "t_final"),
    ({"t_final": "1"}, TypeError, "t_final"),
    ({"dt": 0.0}, ValueError, "dt"),
    ({"dt": -1e-3}, ValueError, "dt"),
    ({"t_final": 1e6, "dt": 1e-6}, ValueError, "steps"),
    ({"state_bound": 0.0}, ValueError, "state_bound"),
    ({"state_bound": math.nan}, ValueError, "state_bound"),
    ({"progress": "yes"}, TypeError, "progress"),
]


@pytest.mark.parametrize(("kwargs", "exc", "match"), BAD)
def test_bad_input(pbc: Any, kwargs: dict[str, Any], exc: type[Exception], match: str) -> None:
    args: dict[str, Any] = {"n": 4, "t_final": 0.1, "progress": False}
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        ppr_rs.monte_carlo(pbc, **args)


def test_bad_controller_and_usable_after(pbc: Any) -> None:
    with pytest.raises(TypeError, match="controller"):
        ppr_rs.monte_carlo("pbc", n=2)  # type: ignore[arg-type]
    for kwargs, exc, _ in BAD[:10]:
        with pytest.raises(exc):
            ppr_rs.monte_carlo(pbc, **{"n": 4, "t_final": 0.1, **kwargs})
    tiny_run_works(pbc)


# --------------------------------------------------------------------------- recorded trajectories


@pytest.mark.parametrize("kind", ["pbc", "flatness"])
def test_recorded_trajectories_match_single_runs(kind: str) -> None:
    params = ppr_rs.RobotParams()
    traj = ppr_rs.plan.rest_to_rest(start=(0.5, 0.5, 0.3), goal=(1.0, 0.8, 1.0), t0=0.2, t1=1.5)
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController
    if kind == "pbc":
        ctrl = ppr_rs.PassivityController(params, traj)
    else:
        ctrl = ppr_rs.FlatnessController(params, traj)
    kw = {"n": 9, "seed": 3, "plant": {"K": (1.5, 2.5), "m": (0.4, 0.6)}, "t_final": 2.0}
    plain = ppr_rs.monte_carlo(ctrl, **kw, threads=2)  # type: ignore[arg-type]
    rec = ppr_rs.monte_carlo(ctrl, **kw, threads=2, record_every=25)  # type: ignore[arg-type]
    assert plain.trajectories is None
    tr = rec.trajectories
    assert tr is not None
    assert tr.q.shape == (9, 81, 4) and tr.u.shape == (9, 81, 3) and tr.q_ref.shape == (81, 4)
    for name in plain.metrics:
        np.testing.assert_array_equal(plain.metrics[name], rec.metrics[name])
    for i in (0, 4, 8):
        one = ppr_rs.simulate(ctrl, **rec.sample_kwargs(i), t_final=2.0, record_every=25)
        np.testing.assert_array_equal(tr.t, one.t)
        np.testing.assert_array_equal(tr.q[i], one.q)
        np.testing.assert_array_equal(tr.qdot[i], one.qdot)
        np.testing.assert_array_equal(tr.u[i], one.u)
        np.testing.assert_array_equal(tr.q_ref, one.q_ref)
        np.testing.assert_array_equal(tr.flat_error[i], one.flat_error)


def test_recording_is_capped_and_validated() -> None:
    ctrl = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
    with pytest.raises(ValueError, match="record_every"):
        ppr_rs.monte_carlo(ctrl, n=100_000, t_final=40.0, record_every=1)
    with pytest.raises(ValueError, match="record_every"):
        ppr_rs.monte_carlo(ctrl, n=2, t_final=1.0, record_every=0)
    with pytest.raises(TypeError, match="record_every"):
        ppr_rs.monte_carlo(ctrl, n=2, t_final=1.0, record_every=2.5)  # type: ignore[arg-type]


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
@pytest.mark.parametrize("where", ["simulate", "simulate_sampled", "one_long_sample"])
@pytest.mark.usefixtures("sigint_raises")
def test_ctrl_c_stops_a_single_long_run_within_a_second(pbc: Any, where: str) -> None:
    # One run of about 20 s (2e7 steps): the core itself must notice the signal (a single
    # simulate runs on the calling thread and looks for signals from inside the run).
    t0 = time.perf_counter()
    sender = _sigint_after(0.3)
    try:
        with pytest.raises(KeyboardInterrupt):
            if where == "simulate":
                ppr_rs.simulate(pbc, t_final=20_000.0, dt=1e-3, record_every=10_000)
            elif where == "simulate_sampled":
                ppr_rs.simulate(
                    pbc, t_final=20_000.0, dt=1e-3, record_every=10_000, control_rate=100.0
                )
            else:
                ppr_rs.monte_carlo(pbc, n=1, t_final=20_000.0, threads=1, progress=False)
    finally:
        _stop(sender)
    assert time.perf_counter() - t0 < 1.3
    tiny_run_works(pbc)
    assert ppr_rs.simulate(pbc, t_final=0.5).status == "ok"
