"""Tests of the ``t_settle_theta2`` metric: the core's on-the-fly value equals
``metrics.compute`` on the recorded grid, in every loop and kernel, and bad bands are refused."""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as hst

import ppr_rs
from ppr_rs import metrics
from ppr_rs.monte_carlo import MCResult
from ppr_rs.sim import core_array, core_controller

T_FINAL = 3.0
DT = 1e-3
N_STEPS = 3000
NOMINAL = ppr_rs.RobotParams()
X0 = {"theta2": (0.70, 0.90), "xB": (0.45, 0.55)}
PLANT = {"K": (1.8, 2.2), "M": (4.5, 5.5)}


@pytest.fixture(scope="module")
def traj() -> ppr_rs.Trajectory:
    return ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.5, t1=2.0
    )


@pytest.fixture(scope="module")
def pbc(traj: ppr_rs.Trajectory) -> ppr_rs.PassivityController:
    return ppr_rs.PassivityController(NOMINAL, traj)


@pytest.fixture(scope="module")
def flat(traj: ppr_rs.Trajectory) -> ppr_rs.FlatnessController:
    return ppr_rs.FlatnessController(NOMINAL, traj, poles=(-4, -5, -6, -7))


@pytest.fixture(params=["pbc", "flat"])
def ctrl(request: pytest.FixtureRequest, pbc: Any, flat: Any) -> Any:
    return pbc if request.param == "pbc" else flat


def _mc(ctrl: Any, band: float, n: int = 5, **kw: Any) -> MCResult:
    args: dict[str, Any] = dict(seed=3, plant=PLANT, x0=X0, t_final=T_FINAL, dt=DT)
    args.update(kw)
    return ppr_rs.monte_carlo(ctrl, n, progress=False, settle_band=band, **args)


def _bands(res: ppr_rs.SimResult) -> list[float]:
    """Bands spanning the run's |theta2 - theta2*|: never settled, settled inside the horizon at
    several times, and always inside."""
    e = np.abs(res.flat_error[:, 2])
    final, peak = float(e[-1]), float(np.max(e))
    assert peak > final  # the error decays: interior settling times exist
    inner = [final + f * (peak - final) for f in (0.02, 0.2, 0.6)]
    return [final * 0.5 if final > 0 else 1e-300, *inner, 2.0 * peak, 1e6]


def _bits(a: Any) -> Any:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


# --------------------------------------------------------------------------- core == compute


def test_core_equals_compute_over_bands(ctrl: Any) -> None:
    nominal = ppr_rs.simulate(ctrl, x0=[0.5, 0.5, 0.7, 0.8, 0, 0, 0, 0], t_final=T_FINAL, dt=DT)
    bands = _bands(nominal)
    seen = set()
    for band in bands:
        mc = _mc(ctrl, band)
        assert mc.settle_band == band
        got = mc.metrics["t_settle_theta2"]
        for i in range(mc.n):
            res = ppr_rs.simulate(
                ctrl, t_final=T_FINAL, dt=DT, record_every=1, **mc.sample_kwargs(i)
            )
            want = metrics.compute(res, settle_band=band)["t_settle_theta2"]
            assert got[i] == want, (band, i)
            seen.add("inf" if want == math.inf else "zero" if want == 0.0 else "inner")
    # The band sweep covered all three cases.
    assert seen == {"inf", "zero", "inner"}
    assert np.all(_mc(ctrl, 1e6).metrics["t_settle_theta2"] == 0.0)


def test_settled_time_is_a_grid_time_after_the_last_point_outside(flat: Any) -> None:
    res = ppr_rs.simulate(flat, x0=[0.5, 0.5, 0.7, 0.8, 0, 0, 0, 0], t_final=T_FINAL, dt=DT)
    band = _bands(res)[2]
    t = metrics.compute(res, settle_band=band)["t_settle_theta2"]
    assert isinstance(t, float) and 0.0 < t < T_FINAL
    e = np.abs(res.flat_error[:, 2])
    k = int(np.flatnonzero(res.t == t)[0])
    assert e[k - 1] > band and np.all(e[k:] <= band)


def test_lanes_and_scalar_kernels_agree(ctrl: Any) -> None:
    mc = _mc(ctrl, 0.01, n=7)
    core = core_controller(ctrl)
    out = {}
    for kernel in ("lanes", "scalar"):
        for band in (1e-6, 0.004, 0.03, 1.0):
            m = core.batch(
                core_array(mc.plant),
                core_array(mc.x0),
                DT,
                N_STEPS,
                1e6,
                2,
                None,
                kernel=kernel,
                settle_band=band,
            )
            assert m.shape == (7, len(metrics.METRIC_NAMES))
            out[kernel, band] = _bits(m)
    for band in (1e-6, 0.004, 0.03, 1.0):
        np.testing.assert_array_equal(out["lanes", band], out["scalar", band])
    # The band reaches the core: different bands, different settling times.
    assert not np.array_equal(out["lanes", 1e-6][:, -1], out["lanes", 1.0][:, -1])


@pytest.mark.parametrize("delay", [0, 1])
def test_sampled_mode_equals_compute(ctrl: Any, delay: int) -> None:
    for band in (1e-9, 0.003, 0.02, 10.0):
        kw: dict[str, Any] = dict(control_rate=200.0, control_delay=delay)
        kw["sensor"] = ppr_rs.Sensor(noise_q=(1e-4, 1e-4, 1e-4, 1e-4))
        mc = _mc(ctrl, band, n=6, **kw)
        for i in range(mc.n):
            res = ppr_rs.simulate(
                ctrl, t_final=T_FINAL, dt=DT, record_every=1, **mc.sample_kwargs(i)
            )
            want = metrics.compute(res, settle_band=band)["t_settle_theta2"]
            assert mc.metrics["t_settle_theta2"][i] == want, (band, i)


def test_recorded_batch_and_executor_keep_the_band(flat: Any) -> None:
    ref = _mc(flat, 0.004, n=6)
    assert np.all(np.isfinite(ref.metrics["t_settle_theta2"]))
    rec = _mc(flat, 0.004, n=6, record_every=10)
    np.testing.assert_array_equal(
        _bits(ref.metrics["t_settle_theta2"]), _bits(rec.metrics["t_settle_theta2"])
    )
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
        remote = _mc(flat, 0.004, n=6, executor=ex, chunk_size=4)
    np.testing.assert_array_equal(
        _bits(ref.metrics["t_settle_theta2"]), _bits(remote.metrics["t_settle_theta2"])
    )
    assert remote.settle_band == 0.004
    assert not np.array_equal(
        _bits(ref.metrics["t_settle_theta2"]),
        _bits(_mc(flat, 0.05, n=6).metrics["t_settle_theta2"]),
    )


def test_diverged_sample_is_nan(pbc: Any) -> None:
    mc = ppr_rs.monte_carlo(
        pbc,
        n=3,
        x0=[
            [0.5, 0.5, 0.7, 0.8, 0, 0, 0, 0],
            [0, 0, 0, 0, 1e4, 0, 0, 0],
            [0.5, 0.5, 0.7, 0.8, 0, 0, 0, 0],
        ],
        state_bound=10.0,
        t_final=0.5,
        progress=False,
    )
    np.testing.assert_array_equal(mc.diverged, [False, True, False])
    t = mc.metrics["t_settle_theta2"]
    assert math.isnan(t[1]) and not np.any(np.isnan(t[[0, 2]]))
    res = ppr_rs.simulate(pbc, state_bound=10.0, t_final=0.5, **mc.sample_kwargs(1))
    assert res.status == "diverged"
    assert math.isnan(metrics.compute(res)["t_settle_theta2"])


# --------------------------------------------------------------------------- bad bands


BAD_BANDS: list[tuple[Any, type[Exception]]] = [
    (0.0, ValueError),
    (-0.01, ValueError),
    (float("nan"), ValueError),
    (float("inf"), ValueError),
    ("0.01", TypeError),
    (True, TypeError),
    (None, TypeError),
]


@pytest.mark.parametrize(("band", "exc"), BAD_BANDS)
def test_bad_band_is_refused_naming_it(pbc: Any, band: Any, exc: type[Exception]) -> None:
    res = ppr_rs.simulate(pbc, t_final=0.1)
    with pytest.raises(exc, match="settle_band"):
        metrics.compute(res, settle_band=band)
    with pytest.raises(exc, match="settle_band"):
        ppr_rs.monte_carlo(pbc, 2, t_final=0.1, progress=False, settle_band=band)
    # Nothing was half-done: the next call works.
    assert ppr_rs.monte_carlo(pbc, 2, t_final=0.1, progress=False).n == 2


@pytest.mark.parametrize("band", [0.0, -1.0, float("nan"), float("inf"), "x"])
def test_core_refuses_bad_band(pbc: Any, band: Any) -> None:
    core = core_controller(pbc)
    plants = core_array(np.tile(NOMINAL.as_array(), (2, 1)))
    x0 = core_array(np.zeros((2, 8)))
    exc = TypeError if isinstance(band, str) else ValueError
    with pytest.raises(exc, match="settle_band"):
        core.batch(plants, x0, DT, 10, 1e6, 1, settle_band=band)
    with pytest.raises(exc, match="settle_band"):
        core.batch_record(plants, x0, DT, 10, 1e6, 1, 5, settle_band=band)


# --------------------------------------------------------------------------- properties


@pytest.fixture(scope="module")
def recorded(pbc: Any) -> tuple[ppr_rs.SimResult, Any]:
    x0 = np.array([0.48, 0.52, 0.7, 0.85, 0.0, 0.0, 0.1, 0.0])
    return ppr_rs.simulate(pbc, x0=x0, t_final=T_FINAL, dt=DT), x0


@given(
    b1=hst.floats(min_value=1e-6, max_value=0.5, allow_nan=False),
    b2=hst.floats(min_value=1e-6, max_value=0.5, allow_nan=False),
)
def test_settling_time_is_non_increasing_in_the_band(
    recorded: tuple[ppr_rs.SimResult, Any], b1: float, b2: float
) -> None:
    res = recorded[0]
    lo, hi = min(b1, b2), max(b1, b2)
    t_lo = metrics.compute(res, settle_band=lo)["t_settle_theta2"]
    t_hi = metrics.compute(res, settle_band=hi)["t_settle_theta2"]
    assert t_lo >= t_hi


@given(band=hst.floats(min_value=1e-5, max_value=0.3, allow_nan=False))
def test_core_equals_compute_for_any_band(
    pbc: Any, recorded: tuple[ppr_rs.SimResult, Any], band: float
) -> None:
    res, x0 = recorded
    m = core_controller(pbc).batch(
        core_array(NOMINAL.as_array()[None, :]),
        core_array(x0[None, :]),
        DT,
        N_STEPS,
        1e6,
        1,
        settle_band=band,
    )
    assert m[0, -1] == metrics.compute(res, settle_band=band)["t_settle_theta2"]


# --------------------------------------------------------------------------- summary with inf


def _fake(t_settle: list[float], diverged: list[bool]) -> MCResult:
    n = len(t_settle)
    d = np.array(diverged)
    m: dict[str, Any] = {name: np.where(d, np.nan, 1.0) for name in metrics.METRIC_NAMES[:6]}
    m["diverged"] = d
    m["t_diverged"] = np.where(d, 1.0, np.nan)
    m["t_settle_theta2"] = np.array(t_settle, dtype=float)
    return MCResult(
        metrics=m,
        plant=np.ones((n, 5)),
        x0=np.zeros((n, 8)),
        disturbance=None,
        seed=0,
        n=n,
        controller="pbc",
        t_final=5.0,
        dt=0.1,
        n_steps=50,
        state_bound=1e6,
    )


def test_summary_keeps_unsettled_samples_as_inf() -> None:
    mc = _fake([1.0, 2.0, 3.0, math.inf, math.nan], [False, False, False, False, True])
    row = mc.summary(quantiles=(0.0, 0.5, 0.6, 2 / 3, 0.95, 1.0))["metrics"]["t_settle_theta2"]
    assert row["count"] == 4 and row["dropped"] == 0 and row["n_inf"] == 1
    assert row["min"] == 1.0 and row["max"] == math.inf
    assert row["mean"] == math.inf and math.isnan(row["std"])
    assert row["p0"] == 1.0 and row["p50"] == pytest.approx(np.quantile([1.0, 2.0, 3.0], 0.75))
    assert row["p60"] == pytest.approx(2.8) and row["p66.6667"] == 3.0
    assert row["p95"] == math.inf and row["p100"] == math.inf
    table = mc.summary_table()
    assert "| t_settle_theta2 |" in table and "inf" in table
    settled = _fake([0.0, 0.5, 1.5], [False, False, False]).summary()["metrics"]["t_settle_theta2"]
    assert settled["n_inf"] == 0 and settled["mean"] == pytest.approx(2.0 / 3.0)
    assert settled["p50"] == 0.5 and settled["std"] == pytest.approx(np.std([0.0, 0.5, 1.5]))
    none_settled = _fake([math.inf, math.inf], [False, False]).summary()["metrics"]
    assert none_settled["t_settle_theta2"]["p50"] == math.inf
    assert none_settled["t_settle_theta2"]["min"] == math.inf


def test_summary_drops_a_nan_that_is_not_a_divergence() -> None:
    mc = _fake([1.0, math.nan, math.inf], [False, False, False])
    row = mc.summary()["metrics"]["t_settle_theta2"]
    assert row["count"] == 2 and row["dropped"] == 1 and row["n_inf"] == 1


def test_dataframe_has_the_column(pbc: Any) -> None:
    pd = pytest.importorskip("pandas")
    df = _mc(pbc, 0.02, n=3).to_dataframe()
    assert isinstance(df, pd.DataFrame) and "t_settle_theta2" in df.columns


def test_metric_is_last_and_has_a_unit() -> None:
    from ppr_rs._format import METRIC_UNITS

    assert metrics.METRIC_NAMES[-1] == "t_settle_theta2"
    assert metrics.METRIC_NAMES[:8][-1] == "t_diverged"
    assert METRIC_UNITS["t_settle_theta2"] == "s"
    assert metrics.SETTLE_BAND == 0.01


# --------------------------------------------------------------------------- pure-Python reference


def test_core_equals_the_pure_python_reference(ctrl: Any) -> None:
    """The core's batch metric equals ``metrics.compute`` of ``ppr_rs.reference.simulate`` (the
    two loops agree to about 1e-9, so bands are kept 1e-6 away from every |e_theta2| value)."""
    from ppr_rs import reference

    dt, t_final = 5e-3, 3.0
    x0 = np.array([0.5, 0.5, 0.7, 0.82, 0.0, 0.0, 0.0, 0.0])
    py = reference.simulate(ctrl, x0=x0, t_final=t_final, dt=dt)
    e = np.abs(py.flat_error[:, 2])
    bands = [b for b in _bands(py) if np.min(np.abs(e - b)) > 1e-6]
    assert len(bands) >= 4
    for band in bands:
        m = core_controller(ctrl).batch(
            core_array(NOMINAL.as_array()[None, :]),
            core_array(x0[None, :]),
            dt,
            round(t_final / dt),
            1e6,
            1,
            settle_band=band,
        )
        assert m[0, -1] == metrics.compute(py, settle_band=band)["t_settle_theta2"], band


# --------------------------------------------------------------------------- the study report


def test_paper_report_lists_the_metric() -> None:
    from ppr_rs.report import build_report, render_markdown
    from ppr_rs.scenario import paper_scenario

    s = paper_scenario()
    results = s.run()
    rep = build_report(s, results)
    md = render_markdown(rep)
    row = next(line for line in md.splitlines() if line.startswith("| t_settle_theta2 | s |"))
    for label, res in results.items():
        t = metrics.compute(res)["t_settle_theta2"]
        assert rep[label]["t_settle_theta2"] == (None if t == math.inf else t)
        assert ("not settled" if t == math.inf else ppr_rs.report.fmt(t)) in row
    assert "absolute band 0.01 rad" in md
