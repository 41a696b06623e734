"""Physics invariants of the Rust core: energy, RK4 order, exact tracking, PBC storage function."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan
from ppr_rs.sim import core_controller

P = ppr_rs.RobotParams()


def _rk4_free(params: ppr_rs.RobotParams, x0: np.ndarray, dt: float, n: int) -> np.ndarray:
    """Unforced plant integrated by RK4 over the Rust forward dynamics; returns energies (n+1,)."""

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[4:], ppr_rs.forward_dynamics(params, x[:4], x[4:], np.zeros(3))])

    x = x0.copy()
    energies = [ppr_rs.energy(params, x[:4], x[4:])]
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        energies.append(ppr_rs.energy(params, x[:4], x[4:]))
    return np.array(energies)


def test_unforced_energy_conserved_with_fourth_order_drift() -> None:
    # A fast-spinning arm: the O(dt^4) energy error dominates over 1 s.
    x0 = np.array([0.0, 0.0, 0.3, -0.4, 0.2, -0.1, 0.5, 8.0])
    e1 = _rk4_free(P, x0, 0.002, 500)
    e2 = _rk4_free(P, x0, 0.001, 1000)
    d1 = np.max(np.abs(e1 - e1[0]))
    d2 = np.max(np.abs(e2 - e2[0]))
    assert d1 < 1e-8 * e1[0]
    assert 14.0 < d1 / d2 < 18.0, d1 / d2


def turning_plan() -> ppr_rs.Trajectory:
    return plan.rest_to_rest(start=(0.2, -0.1, 0.3), goal=(1.0, 0.6, 1.4), t0=0.0, t1=2.0)


def _controllers(
    traj: ppr_rs.Trajectory,
) -> list[ppr_rs.PassivityController | ppr_rs.FlatnessController]:
    return [
        ppr_rs.PassivityController(P, traj),
        ppr_rs.FlatnessController(P, traj, poles=(-3, -3, -4, -4)),
    ]


@pytest.mark.parametrize("idx", [0, 1], ids=["pbc", "flatness"])
def test_closed_loop_rk4_order_is_four(idx: int) -> None:
    ctrl = _controllers(turning_plan())[idx]
    x0 = (0.15, -0.05, 0.4, 0.2, 0.1, 0.0, 0.0, 0.3)
    t_final = 2.0

    def final(dt: float) -> np.ndarray:
        r = ppr_rs.simulate(ctrl, x0=x0, t_final=t_final, dt=dt)
        assert r.t[-1] == pytest.approx(t_final)
        return r.x[-1]

    exact = final(0.0005)
    errs = [np.max(np.abs(final(dt) - exact)) for dt in (0.01, 0.005)]
    order = math.log2(errs[0] / errs[1])
    assert abs(order - 4.0) <= 0.2, (errs, order)


@pytest.mark.parametrize(
    "traj",
    [
        turning_plan(),
        plan.rest_to_rest(),
        plan.waypoints([(0, 0, 0), (1, 0.5, 1.2), (0.5, 1.0, -0.4)], [0.5, 3.0, 6.0]),
    ],
    ids=["turning", "paper", "tour"],
)
@pytest.mark.parametrize("idx", [0, 1], ids=["pbc", "flatness"])
def test_exact_tracking_from_matched_initial_conditions(traj: ppr_rs.Trajectory, idx: int) -> None:
    ctrl = _controllers(traj)[idx]
    start = traj.start
    assert traj.t0 >= 0.0
    # At rest on the plan: theta = theta2 (no spring torque), all rates zero, extension zero.
    x0 = (start[0], start[1], start[2], start[2], 0, 0, 0, 0)
    res = ppr_rs.simulate(ctrl, x0=x0, t_final=traj.t1 + 1.0, dt=1e-3)
    assert res.status == "ok"
    assert np.max(np.abs(res.flat_error)) <= 1e-8
    assert np.max(np.abs(res.q - res.q_ref)) <= 1e-8
    # And the plan really moved (a still plan would make this vacuous).
    assert np.ptp(res.q_ref[:, 3]) > 0.5 or np.ptp(res.q_ref[:, 0]) > 0.5


def test_flatness_converges_from_paper_initial_condition() -> None:
    res = ppr_rs.simulate(ppr_rs.FlatnessController(P, plan.rest_to_rest()))
    e = np.linalg.norm(res.flat_error, axis=1)
    assert e[0] > 0.2
    assert e[-1] < 1e-9
    # Exponential decay at rate >= 2/s before the maneuver: |e(8)| << |e(0)|.
    assert e[8000] < 1e-3 * e[0]


def test_pbc_converges_from_paper_initial_condition() -> None:
    res = ppr_rs.simulate(ppr_rs.PassivityController(P, plan.rest_to_rest()))
    err = res.q - res.q_ref
    pos = np.linalg.norm(err[:, :2], axis=1)
    assert pos[0] > 0.1
    assert pos[-1] < 1e-3
    # theta2 is only indirectly damped: it converges, but slowly.
    th2 = np.abs(err[:, 3])
    assert th2[-5000:].max() < 0.1 * th2[:5000].max()


@pytest.mark.parametrize("idx", [0, 1], ids=["pbc", "flatness"])
def test_closed_loop_energy_balance(idx: int) -> None:
    """E(t) - E(0) equals the work of the applied inputs: the recorded u is what the plant got."""
    traj = turning_plan()
    ctrl = _controllers(traj)[idx]
    res = ppr_rs.simulate(ctrl, x0=(0.1, 0.0, 0.5, 0.2, 0.0, 0.3, 0.0, 0.0), t_final=3.0, dt=1e-3)
    energy = np.array([ppr_rs.energy(P, q, qd) for q, qd in zip(res.q, res.qdot, strict=True)])
    power = np.sum(res.qdot[:, :3] * res.u, axis=1)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(res.t))])
    scale = np.max(np.abs(work)) + np.max(np.abs(energy - energy[0]))
    assert scale > 1e-2
    assert np.max(np.abs(energy - energy[0] - work)) < 1e-5 * scale


def test_pbc_storage_function_balance() -> None:
    """Along the PBC loop, H = 1/2 s^T D(q) s obeys dH/dt = -s^T Kv s - s4 Q4 (Section 3, with the
    unapplied 4th component Q4 of (3.2)); on a consistent plan from matched conditions H stays 0."""
    traj = turning_plan()
    ctrl = ppr_rs.PassivityController(P, traj, lam=(1.5, 1.0, 2.0, 1.0), kv=(8.0, 6.0, 3.0))
    core = core_controller(ctrl)
    res = ppr_rs.simulate(ctrl, x0=(0.3, -0.2, 0.6, 0.1, 0.0, 0.2, 0.0, -0.1), t_final=3.0, dt=1e-3)
    kv = np.array([*ctrl.kv, 0.0])
    h = np.empty(len(res))
    rate = np.empty(len(res))
    for i, (t, q, qd) in enumerate(zip(res.t, res.q, res.qdot, strict=True)):
        big_q, s = core.pbc_full_law(t, q, qd)
        h[i] = 0.5 * s @ ppr_rs.mass_matrix(P, q) @ s
        rate[i] = -s @ (kv * s) - s[3] * big_q[3]
    dh = np.gradient(h, res.t)
    inner = slice(2, -2)
    assert np.max(np.abs(rate)) > 1e-2
    assert np.max(np.abs(dh[inner] - rate[inner])) < 1e-4 * np.max(np.abs(rate))


def test_pbc_storage_function_zero_on_consistent_plan() -> None:
    traj = turning_plan()
    ctrl = ppr_rs.PassivityController(P, traj)
    core = core_controller(ctrl)
    s0 = traj.start
    res = ppr_rs.simulate(ctrl, x0=(s0[0], s0[1], s0[2], s0[2], 0, 0, 0, 0), t_final=3.0, dt=1e-3)
    rows = zip(res.t, res.q, res.qdot, strict=True)
    q4 = np.array([core.pbc_full_law(t, q, qd)[0][3] for t, q, qd in rows])
    # The constraint (3.4) holds along q_d, so the unapplied component vanishes (to rounding).
    assert np.max(np.abs(q4)) < 1e-7
