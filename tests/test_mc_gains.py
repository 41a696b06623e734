"""``monte_carlo(gains=...)``: per-sample controller gains, equal to fresh controllers run one
by one, bitwise across threads, chunks and a process pool, in continuous and sampled-data mode."""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs.monte_carlo import MCResult

T_FINAL = 1.5
DT = 2e-3
NOMINAL = ppr_rs.RobotParams()
PLANT = {"M": (4.5, 5.5), "K": (1.8, 2.2)}
N = 7


@pytest.fixture(scope="module")
def traj() -> ppr_rs.Trajectory:
    return ppr_rs.plan.rest_to_rest(
        start=(0.5, 0.5, math.pi / 4), goal=(0.8, 0.7, 1.0), t0=0.2, t1=1.2
    )


@pytest.fixture(scope="module")
def pbc(traj: ppr_rs.Trajectory) -> ppr_rs.PassivityController:
    return ppr_rs.PassivityController(NOMINAL, traj, lam=(2.0, 2.0, 1.5, 1.0), kv=(3.0, 3.0, 2.0))


@pytest.fixture(scope="module")
def flat(traj: ppr_rs.Trajectory) -> ppr_rs.FlatnessController:
    return ppr_rs.FlatnessController(NOMINAL, traj, poles=(-2, -2.5, -3, -3.5))


def _pbc_gains() -> dict[str, Any]:
    # Samples 2 and 3 share their gains (one batch call for both), the others differ.
    lam = np.array([[1.0 + 0.3 * i, 1.5, 1.0 + 0.1 * i, 0.8] for i in range(N)])
    lam[3] = lam[2]
    kv = np.array([[1.0 + 0.5 * i, 2.0, 1.0] for i in range(N)])
    kv[3] = kv[2]
    return {"lam": lam, "kv": kv}


def _flat_gains() -> dict[str, Any]:
    poles = np.array([[-2.0 - 0.2 * i, -2.5, -3.0 + 0.1j * i, -3.0 - 0.1j * i] for i in range(N)])
    poles[4] = poles[3]
    return {"poles": poles}


@pytest.fixture(params=["pbc", "flat"])
def case(request: pytest.FixtureRequest, pbc: Any, flat: Any) -> tuple[Any, dict[str, Any]]:
    return (pbc, _pbc_gains()) if request.param == "pbc" else (flat, _flat_gains())


def _mc(ctrl: Any, n: int = N, **kw: Any) -> MCResult:
    args: dict[str, Any] = {"n": n, "seed": 5, "plant": PLANT, "t_final": T_FINAL, "dt": DT}
    args.update(kw)
    return ppr_rs.monte_carlo(ctrl, **args)


def _bits(mc: MCResult) -> dict[str, bytes]:
    return {k: np.asarray(v, dtype=np.float64).tobytes() for k, v in mc.metrics.items()}


def _fresh(ctrl: Any, gains: dict[str, Any], i: int) -> Any:
    """A controller built from scratch with sample ``i``'s gains."""
    if isinstance(ctrl, ppr_rs.PassivityController):
        return ppr_rs.PassivityController(
            ctrl.params, ctrl.traj, lam=gains["lam"][i], kv=gains["kv"][i]
        )
    return ppr_rs.FlatnessController(ctrl.params, ctrl.traj, poles=gains["poles"][i])


def test_sweep_equals_fresh_controllers_one_by_one(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, gains = case
    mc = _mc(ctrl, gains=gains, threads=1)
    assert not mc.diverged.any()
    plain = _mc(ctrl, threads=1)
    # The gains matter.
    assert mc.metrics["rms_error"].tobytes() != plain.metrics["rms_error"].tobytes()
    for i in range(N):
        one = _mc(_fresh(ctrl, gains, i), n=1, plant=mc.plant[i : i + 1], x0=mc.x0[i : i + 1])
        for name, v in one.metrics.items():
            assert np.asarray(v).tobytes() == mc.metrics[name][i : i + 1].tobytes(), (i, name)


def test_sample_gains_reproduce_sample_with_simulate(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, gains = case
    mc = _mc(ctrl, gains=gains, record_every=1, chunk_size=3)
    assert mc.gains is not None and mc.trajectories is not None
    for name, arr in mc.gains.items():
        assert arr.shape[0] == N and not arr.flags.writeable
        np.testing.assert_array_equal(arr.reshape(N, -1)[:, :4], np.asarray(gains[name])[:, :4])
    for i in (0, 3, 6):
        sim_ctrl = ctrl.replace(**mc.sample_gains(i))
        assert sim_ctrl == ctrl.replace(**mc.sample_gains(i))
        res = ppr_rs.simulate(sim_ctrl, **mc.sample_kwargs(i), t_final=mc.t_final, dt=mc.dt)
        assert res.status == "ok"
        np.testing.assert_array_equal(res.q, mc.trajectories.q[i])
        np.testing.assert_array_equal(res.qdot, mc.trajectories.qdot[i])
        np.testing.assert_array_equal(res.u, mc.trajectories.u[i])
        fresh = ppr_rs.simulate(
            _fresh(ctrl, gains, i), **mc.sample_kwargs(i), t_final=T_FINAL, dt=DT
        )
        np.testing.assert_array_equal(fresh.q, mc.trajectories.q[i])
        m = ppr_rs.metrics.compute(res)
        assert m["rms_error"] == pytest.approx(mc.metrics["rms_error"][i], rel=1e-12)
    assert _mc(ctrl).gains is None and _mc(ctrl, n=2).sample_gains(1) == {}


def test_only_some_gains_given_keeps_the_others(pbc: Any) -> None:
    kv = np.array([[1.0, 1.0, 1.0], [4.0, 4.0, 4.0], list(pbc.kv)])
    mc = _mc(pbc, n=3, gains={"kv": kv}, threads=1)
    for i in range(3):
        one = _mc(pbc.replace(kv=kv[i]), n=1, plant=mc.plant[i : i + 1])
        assert one.metrics["rms_error"].tobytes() == mc.metrics["rms_error"][i : i + 1].tobytes()
    # A constant table is the controller itself.
    same = _mc(pbc, n=3, gains={"kv": np.tile(pbc.kv, (3, 1))})
    assert _bits(same) == _bits(_mc(pbc, n=3))


def test_beta_rows_of_4_and_3x4(flat: Any) -> None:
    beta = np.tile(flat.beta, (4, 1, 1))
    beta[1] = flat.beta * np.array([1.2, 1.1, 1.0, 1.0])
    row4 = np.tile(flat.beta[0], (4, 1))
    a = _mc(flat, n=4, gains={"beta": beta})
    assert a.gains is not None and a.gains["beta"].shape == (4, 3, 4)
    assert _bits(_mc(flat, n=4, gains={"beta": row4})) == _bits(_mc(flat, n=4))
    one = _mc(flat.replace(beta=beta[1]), n=1, plant=a.plant[1:2])
    assert one.metrics["max_error"].tobytes() == a.metrics["max_error"][1:2].tobytes()


def test_bitwise_across_threads_chunks_and_a_process_pool(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, gains = case
    ref = _mc(ctrl, gains=gains, threads=1)
    for kw in ({"threads": 2}, {"threads": 2, "chunk_size": 1}, {"chunk_size": 3}, {"threads": 3}):
        assert _bits(_mc(ctrl, gains=gains, **kw)) == _bits(ref), kw
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(2, mp_context=ctx) as ex:
        other = _mc(ctrl, gains=gains, executor=ex, chunk_size=2)
    assert _bits(other) == _bits(ref)


def test_sampled_mode_with_gains(case: tuple[Any, dict[str, Any]]) -> None:
    ctrl, gains = case
    sensor = ppr_rs.Sensor(noise_q=2e-4, resolution_q=1e-4)
    kw: dict[str, Any] = {"control_rate": 250.0, "control_delay": 1, "sensor": sensor}
    ref = _mc(ctrl, gains=gains, threads=1, record_every=1, **kw)
    assert not ref.diverged.any() and ref.trajectories is not None
    assert _bits(_mc(ctrl, gains=gains, threads=2, chunk_size=2, **kw)) == _bits(ref)
    assert ref.metrics["rms_error"].tobytes() != _mc(ctrl, **kw).metrics["rms_error"].tobytes()
    for i in (1, 5):
        res = ppr_rs.simulate(
            _fresh(ctrl, gains, i), **ref.sample_kwargs(i), t_final=ref.t_final, dt=ref.dt
        )
        np.testing.assert_array_equal(res.q, ref.trajectories.q[i])
        np.testing.assert_array_equal(res.u, ref.trajectories.u[i])


@pytest.mark.parametrize(
    ("which", "gains", "exc", "needle"),
    [
        ("pbc", {"lam": np.ones((N, 3))}, ValueError, "gains['lam'] must have shape (7, 4)"),
        ("pbc", {"lam": np.ones((N + 1, 4))}, ValueError, "gains['lam'] must have shape (7, 4)"),
        ("pbc", {"kv": np.ones(N)}, ValueError, "gains['kv'] must have shape (7, 3)"),
        ("pbc", {"lam": [["a"] * 4] * N}, TypeError, "gains['lam']"),
        ("pbc", {"lam": np.r_[np.ones((6, 4)), [[1, 1, -1, 1]]]}, ValueError, "gains['lam'][6]"),
        (
            "pbc",
            {"kv": np.r_[np.ones((5, 3)), [[1, -1, 1]], np.ones((1, 3))]},
            ValueError,
            "gains['kv'][5]: kv",
        ),
        ("pbc", {"kv": np.r_[[[np.nan, 1, 1]], np.ones((6, 3))]}, ValueError, "gains['kv'][0]"),
        ("pbc", {"Kv": np.ones((N, 3))}, ValueError, "valid names: lam, kv"),
        ("pbc", {"beta": np.ones((N, 4))}, ValueError, "valid names: lam, kv"),
        ("flat", {"lam": np.ones((N, 4))}, ValueError, "valid names: beta, poles"),
        (
            "flat",
            {"poles": np.r_[-np.ones((4, 4)), [[-1, 1, -1, -1]], -np.ones((2, 4))]},
            ValueError,
            "gains['poles'][4]",
        ),
        ("flat", {"poles": -np.ones((N, 3, 4)), "beta": np.ones((N, 4))}, ValueError, "not both"),
        (
            "flat",
            {"beta": np.r_[[[1.0, -4, 6, 4]], np.ones((6, 4))]},
            ValueError,
            "gains['beta'][0]",
        ),
        ("flat", {"poles": -np.ones((N, 2, 4))}, ValueError, "gains['poles'] must have shape"),
        ("flat", [("beta", 1)], TypeError, "gains must be a dict"),
    ],
)
def test_bad_gains_name_the_field(
    pbc: Any, flat: Any, which: str, gains: Any, exc: type, needle: str
) -> None:
    ctrl = pbc if which == "pbc" else flat
    with pytest.raises(exc) as info:
        _mc(ctrl, gains=gains)
    assert needle in str(info.value)


def test_sample_gains_index_checked(pbc: Any) -> None:
    mc = _mc(pbc, n=2, gains={"kv": np.ones((2, 3))})
    with pytest.raises(IndexError):
        mc.sample_gains(2)
    with pytest.raises(TypeError, match="i must be an int"):
        mc.sample_gains(1.0)  # type: ignore[arg-type]
    np.testing.assert_array_equal(mc.sample_gains(-1)["kv"], [1.0, 1.0, 1.0])
