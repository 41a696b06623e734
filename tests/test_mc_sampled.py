"""``monte_carlo`` in sampled-data mode: per-sample noise streams, sampled hardware, bitwise
reproducibility and agreement with ``simulate``."""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import math
import multiprocessing
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import metrics as mmetrics
from ppr_rs.monte_carlo import HARDWARE_NAMES, SAMPLED_HARDWARE_NAMES, MCResult

st = pytest.importorskip("scipy.stats")

T_FINAL = 2.0
DT = 1e-3
NOMINAL = ppr_rs.RobotParams()
PLANT = {"M": (4.5, 5.5), "K": st.norm(2.0, 0.05)}
SENSOR = ppr_rs.Sensor(noise_q=2e-4, resolution_q=1e-4, velocity="difference")
ACTUATOR = ppr_rs.Actuator(limit=(3.0, 3.0, 1.0), time_constant=0.005)
HARDWARE = {"noise_q_theta2": (0.0, 1e-3), "limit_T": (0.2, 0.6), "limit_F1": st.uniform(1, 2)}


@pytest.fixture(scope="module")
def traj() -> ppr_rs.Trajectory:
    return ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.2, t1=1.5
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


def _mc(ctrl: Any, n: int = 9, **kw: Any) -> MCResult:
    args: dict[str, Any] = {
        "n": n,
        "seed": 3,
        "plant": PLANT,
        "t_final": T_FINAL,
        "dt": DT,
        "control_rate": 200.0,
        "control_delay": 1,
        "sensor": SENSOR,
        "actuator": ACTUATOR,
        "hardware": HARDWARE,
    }
    args.update(kw)
    return ppr_rs.monte_carlo(ctrl, **args)


def _bits(mc: MCResult) -> dict[str, bytes]:
    return {k: np.asarray(v, dtype=np.float64).tobytes() for k, v in mc.metrics.items()}


def test_bitwise_across_threads_chunks_and_a_process_pool(ctrl: Any) -> None:
    ref = _mc(ctrl, threads=1)
    assert not ref.diverged.any()
    for kw in ({"threads": 2}, {"threads": 2, "chunk_size": 1}, {"chunk_size": 4}):
        assert _bits(_mc(ctrl, **kw)) == _bits(ref), kw
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(2, mp_context=ctx) as ex:
        other = _mc(ctrl, executor=ex, chunk_size=2)
    assert _bits(other) == _bits(ref)
    # The noise matters: without it (same plants) the metrics change.
    quiet = _mc(ctrl, sensor=SENSOR.replace(noise_q=0.0), hardware={"limit_T": (0.2, 0.6)})
    assert quiet.metrics["rms_error"].tobytes() != ref.metrics["rms_error"].tobytes()


def test_each_sample_is_simulate_of_its_kwargs(ctrl: Any) -> None:
    mc = _mc(ctrl, n=5, record_every=1, chunk_size=2)
    assert mc.trajectories is not None
    for i in (0, 3, 4):
        kw = mc.sample_kwargs(i)
        assert kw["noise_sample"] == i and kw["seed"] == mc.noise_seed
        res = ppr_rs.simulate(ctrl, **kw, t_final=mc.t_final, dt=mc.dt)
        assert res.status == "ok"
        np.testing.assert_array_equal(res.q, mc.trajectories.q[i])
        np.testing.assert_array_equal(res.qdot, mc.trajectories.qdot[i])
        np.testing.assert_array_equal(res.u, mc.trajectories.u[i])
        m = mmetrics.compute(res)
        for name in ("rms_error", "max_error", "final_error", "effort_l2", "effort_peak"):
            assert m[name] == pytest.approx(mc.metrics[name][i], rel=1e-12, abs=1e-14), name
    # Another sample's stream gives another run.
    kw = mc.sample_kwargs(3)
    other = ppr_rs.simulate(ctrl, **{**kw, "noise_sample": 2}, t_final=mc.t_final, dt=mc.dt)
    assert not np.array_equal(other.q, mc.trajectories.q[3])
    # Negative indices name the same sample.
    assert mc.sample_kwargs(-1)["noise_sample"] == 4


def test_hardware_table_and_limits_respected(pbc: Any) -> None:
    mc = _mc(pbc, n=8, record_every=5)
    assert mc.hardware is not None and mc.hardware.shape == (8, len(HARDWARE_NAMES))
    hw = mc.hardware
    col = {k: hw[:, j] for j, k in enumerate(HARDWARE_NAMES)}
    assert np.all((col["limit_T"] >= 0.2) & (col["limit_T"] < 0.6))
    assert np.all((col["limit_F1"] >= 1.0) & (col["limit_F1"] <= 3.0))
    assert np.all(col["limit_F2"] == 3.0) and np.all(col["time_constant"] == 0.005)
    assert np.all(col["noise_q_xB"] == 2e-4) and np.all(col["velocity_difference"] == 1.0)
    assert len(set(col["noise_q_theta2"].tolist())) == 8
    assert mc.trajectories is not None
    u = mc.trajectories.u
    lim = hw[:, 13:16]
    assert np.all(np.abs(u) <= lim[:, None, :])
    # The torque limit binds for some samples (else the test would prove nothing).
    peak_t = np.max(np.abs(u[:, :, 2]), axis=1)
    assert np.any(peak_t >= 0.999 * col["limit_T"])
    df = mc.to_dataframe()
    for k in HARDWARE_NAMES:
        np.testing.assert_array_equal(df[f"hw_{k}"].to_numpy(), col[k])
    with pytest.raises(ValueError, match="read-only"):
        hw[0, 0] = 1.0


def test_noise_level_effect_is_monotone(ctrl: Any) -> None:
    rms: list[float] = []
    effort: list[float] = []
    for level in (0.0, 1e-4, 5e-4, 2e-3):
        mc = _mc(
            ctrl,
            n=8,
            plant=None,
            x0="matched",
            sensor=ppr_rs.Sensor(velocity="difference"),
            actuator=None,
            hardware={f"noise_q_{c}": float(level) for c in ("xB", "yB", "theta", "theta2")},
        )
        assert np.all(mc.hardware[:, 3] == level)  # type: ignore[index]
        rms.append(float(np.median(mc.metrics["rms_error"])))
        effort.append(float(np.median(mc.metrics["effort_l2"])))
    # Differenced noisy positions cost effort at every level, and accuracy at the larger ones.
    assert all(a < b for a, b in itertools.pairwise(effort)), effort
    assert rms[0] < rms[2] < rms[3], rms


def test_common_random_numbers(pbc: Any) -> None:
    base = ppr_rs.monte_carlo(pbc, n=6, seed=5, plant=PLANT, t_final=0.5, dt=DT)
    sampled = _mc(pbc, n=6, seed=5, t_final=0.5)
    more = _mc(pbc, n=6, seed=5, t_final=0.5, hardware={**HARDWARE, "resolution_q_xB": (0, 1e-4)})
    np.testing.assert_array_equal(base.plant, sampled.plant)
    np.testing.assert_array_equal(base.plant, more.plant)
    np.testing.assert_array_equal(base.x0, more.x0)
    assert sampled.hardware is not None and more.hardware is not None
    # Adding a hardware name changes no other hardware column either.
    j = HARDWARE_NAMES.index("resolution_q_xB")
    keep = [k for k in range(len(HARDWARE_NAMES)) if k != j]
    np.testing.assert_array_equal(sampled.hardware[:, keep], more.hardware[:, keep])
    assert np.any(more.hardware[:, j] != sampled.hardware[:, j])
    # The noise seed depends on the seed only.
    assert sampled.noise_seed == more.noise_seed
    assert _mc(pbc, n=2, seed=6, t_final=0.1).noise_seed != sampled.noise_seed


def test_continuous_mode_unchanged(pbc: Any) -> None:
    a = ppr_rs.monte_carlo(pbc, n=5, seed=1, plant=PLANT, t_final=0.5, dt=DT)
    b = ppr_rs.monte_carlo(
        pbc, n=5, seed=1, plant=PLANT, t_final=0.5, dt=DT, control_rate=None, sensor=None
    )
    assert _bits(a) == _bits(b)
    assert a.hardware is None and a.control_rate is None and a.noise_seed is None
    assert set(a.sample_kwargs(0)) == {"plant", "x0", "disturbance"}
    # An ideal sampled loop at the RK4 rate is a different (sampled) loop: the mode is honoured.
    c = ppr_rs.monte_carlo(pbc, n=5, seed=1, plant=PLANT, t_final=0.5, dt=DT, control_rate=1e3)
    assert c.hardware is not None and _bits(c) != _bits(a)


@pytest.mark.parametrize(
    ("kw", "exc", "needle"),
    [
        ({"hardware": {"noise_q_phi": (0, 1)}}, ValueError, "noise_q_phi"),
        ({"hardware": {"velocity_difference": 1.0}}, ValueError, "velocity_difference"),
        ({"hardware": {"noise_q_xB": (-1e-3, 1e-3)}}, ValueError, "noise_q_xB"),
        ({"hardware": {"noise_q_xB": -1e-3}}, ValueError, "noise_q_xB"),
        ({"hardware": {"resolution_q_theta": (-1.0, 0.0)}}, ValueError, "resolution_q_theta"),
        ({"hardware": {"limit_T": (0.0, 1.0)}}, ValueError, "limit_T"),
        ({"hardware": {"limit_F2": st.norm(0.0, 1.0)}}, ValueError, "limit_F2"),
        ({"hardware": {"time_constant": (-0.1, 0.1)}}, ValueError, "time_constant"),
        ({"hardware": {"limit_T": "big"}}, TypeError, "limit_T"),
        ({"hardware": {"noise_qdot_xB": (0, 1e-3)}}, ValueError, "noise_qdot_xB"),
        ({"hardware": [1, 2]}, TypeError, "hardware"),
        ({"control_rate": None, "control_delay": 0, "actuator": None}, ValueError, "control_rate"),
        ({"control_rate": 300.0}, ValueError, "control_rate"),
        ({"control_delay": -1}, ValueError, "control_delay"),
        ({"sensor": "noisy"}, TypeError, "sensor"),
    ],
)
def test_bad_input_names_the_field(pbc: Any, kw: dict[str, Any], exc: type, needle: str) -> None:
    with pytest.raises(exc, match=needle):
        _mc(pbc, n=3, t_final=0.1, **kw)


def test_noise_without_a_rate_is_refused(pbc: Any) -> None:
    with pytest.raises(ValueError, match="control_rate"):
        ppr_rs.monte_carlo(pbc, n=2, t_final=0.1, sensor=ppr_rs.Sensor(noise_q=1e-3))
    with pytest.raises(ValueError, match=r"hardware.*control_rate"):
        ppr_rs.monte_carlo(pbc, n=2, t_final=0.1, hardware={"noise_q_xB": (0, 1e-3)})


def test_simulate_noise_sample_keyword(pbc: Any) -> None:
    kw: dict[str, Any] = {"t_final": 0.3, "control_rate": 100.0, "sensor": SENSOR, "seed": 9}
    a = ppr_rs.simulate(pbc, **kw)
    b = ppr_rs.simulate(pbc, **kw, noise_sample=0)
    c = ppr_rs.simulate(pbc, **kw, noise_sample=1)
    np.testing.assert_array_equal(a.q_meas, b.q_meas)
    assert not np.array_equal(a.q_meas, c.q_meas)
    with pytest.raises(ValueError, match="noise_sample"):
        ppr_rs.simulate(pbc, t_final=0.3, noise_sample=1)
    with pytest.raises(ValueError, match="noise_sample"):
        ppr_rs.simulate(pbc, **kw, noise_sample=-1)
    with pytest.raises(TypeError, match="noise_sample"):
        ppr_rs.simulate(pbc, **kw, noise_sample=1.5)


def test_sampled_names_cover_the_table() -> None:
    assert len(HARDWARE_NAMES) == 17
    assert set(HARDWARE_NAMES) - set(SAMPLED_HARDWARE_NAMES) == {"velocity_difference"}
    arr = np.concatenate([SENSOR.as_array(), ACTUATOR.as_array()])
    assert arr.shape == (17,)


def test_core_kernels_agree_in_sampled_mode(flat: Any) -> None:
    from ppr_rs.sim import core_controller

    core = core_controller(flat)
    n = 6
    plants = np.tile(NOMINAL.as_array(), (n, 1))
    plants[:, 0] *= np.linspace(0.9, 1.1, n)
    x0 = np.tile(np.array(ppr_rs.PAPER_X0), (n, 1))
    hw = np.tile(np.concatenate([SENSOR.as_array(), ACTUATOR.as_array()]), (n, 1))
    hw[::2, 16] = 0.0  # a lag on every other lane only
    hw[:, 15] = np.linspace(0.2, 1.0, n)
    args = (plants, x0, DT, 1500, 1e6, 1, None)
    smp = {"hardware": hw, "steps_per_period": 5, "rate": 200.0, "delay": 1, "seed": 4}
    out = {k: core.batch(*args, k, **smp, first_sample=10) for k in ("scalar", "lanes")}
    assert out["scalar"].tobytes() == out["lanes"].tobytes()
    # The first sample's index keys the noise: another index, other results.
    other = core.batch(*args, "lanes", **smp, first_sample=11)
    assert all(a.tobytes() != b.tobytes() for a, b in zip(other, out["lanes"], strict=True))
    with pytest.raises(ValueError, match="hardware"):
        core.batch(*args, "lanes", **{**smp, "hardware": hw[:, :16]})
    bad = hw.copy()
    bad[3, 14] = -1.0
    with pytest.raises(ValueError, match=r"limit.*sample 13"):
        core.batch(*args, "lanes", **{**smp, "hardware": bad}, first_sample=10)
