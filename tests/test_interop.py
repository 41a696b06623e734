"""python-control interop and the open-loop simulator: both agree and follow the plan."""

from __future__ import annotations

import numpy as np
import pytest

import ppr_rs
from ppr_rs import interop
from ppr_rs.scenario import matched_state

control = pytest.importorskip("control")

PARAMS = ppr_rs.RobotParams(M=4.5, m=0.6, l=0.35, I=0.25, K=2.5)
# A maneuver that needs torque and deflects the spring: the base turns a corner, the arm turns.
TRAJ = ppr_rs.plan.rest_to_rest(start=(0.2, 0.1, 0.3), goal=(1.4, 0.8, 1.5), t0=2.0, t1=14.0)
T_FINAL = 16.0


def test_iosys_signals_are_named() -> None:
    sys_ = interop.to_iosys(PARAMS)
    assert isinstance(sys_, control.NonlinearIOSystem)
    assert sys_.input_labels == ["F1", "F2", "T"]
    names = ["xB", "yB", "theta", "theta2", "xB_dot", "yB_dot", "theta_dot", "theta2_dot"]
    assert sys_.state_labels == names
    assert sys_.output_labels == names
    assert sys_.isctime()
    assert sys_.params == {"M": 4.5, "m": 0.6, "l": 0.35, "I": 0.25, "K": 2.5}


def test_iosys_rhs_is_the_model() -> None:
    sys_ = interop.to_iosys(PARAMS)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(size=8)
        u = rng.normal(size=3)
        rhs = sys_.updfcn(0.0, x, u, sys_.params)
        qdd = ppr_rs.forward_dynamics(PARAMS, x[:4], x[4:], u)
        np.testing.assert_array_equal(rhs[:4], x[4:])
        np.testing.assert_array_equal(rhs[4:], qdd)
        np.testing.assert_array_equal(sys_.outfcn(0.0, x, u, sys_.params), x)


def test_feedforward_input_matches_plan_feedforward() -> None:
    u = interop.feedforward_input(TRAJ, PARAMS)
    t = np.linspace(0, T_FINAL, 50)
    ff = ppr_rs.plan.feedforward(TRAJ, PARAMS, t)
    np.testing.assert_array_equal(u(t), np.stack([ff.F1, ff.F2, ff.T], axis=1))
    assert u(3.0).shape == (3,)
    method = TRAJ.feedforward(PARAMS, t)
    np.testing.assert_array_equal(method.T, ff.T)


def test_open_loop_feedforward_follows_the_plan() -> None:
    x0 = matched_state(TRAJ, PARAMS, 0.0)
    res = interop.simulate_open_loop(
        PARAMS, interop.feedforward_input(TRAJ, PARAMS), x0, T_FINAL, 1e-3, traj=TRAJ
    )
    assert res.ok and res.meta["open_loop"] is True
    assert float(np.max(np.abs(res.phi))) > 1e-3  # the maneuver really deflects the spring
    np.testing.assert_allclose(res.q, res.q_ref, rtol=0, atol=1e-8)
    # With a different plant the same inputs miss the plan: the check can fail.
    other = interop.simulate_open_loop(
        PARAMS.replace(K=2.0), interop.feedforward_input(TRAJ, PARAMS), x0, T_FINAL, 1e-3, traj=TRAJ
    )
    assert float(np.max(np.abs(other.q - other.q_ref))) > 1e-4


def test_python_control_agrees_with_open_loop_rk4() -> None:
    x0 = matched_state(TRAJ, PARAMS, 0.0)
    t_grid = np.linspace(0.0, T_FINAL, 801)  # 0.02 s: a multiple of the RK4 step
    u_grid = interop.feedforward_input(TRAJ, PARAMS)(t_grid)
    sys_ = interop.to_iosys(PARAMS)
    resp = control.input_output_response(
        sys_,
        t_grid,
        u_grid.T,
        x0,
        solve_ivp_method="DOP853",
        solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-12},
    )
    assert resp.success
    x_ct = np.asarray(resp.states).T  # (n, 8)
    ours = interop.simulate_open_loop(PARAMS, (t_grid, u_grid), x0, T_FINAL, 1e-3, traj=TRAJ)
    x_ours = ours.x[::20]
    assert x_ours.shape == x_ct.shape
    np.testing.assert_allclose(x_ct, x_ours, rtol=0, atol=1e-6)
    # Both follow the plan (the piecewise-linear input differs from the exact feedforward
    # by O(h²)).
    np.testing.assert_allclose(x_ct[:, :4], ours.q_ref[::20], rtol=0, atol=1e-4)
    np.testing.assert_allclose(x_ours[:, :4], ours.q_ref[::20], rtol=0, atol=1e-4)


def test_iosys_params_override() -> None:
    sys_ = interop.to_iosys(PARAMS)
    t = np.linspace(0, 2, 21)
    u = np.tile([[0.5], [0.0], [0.1]], (1, t.size))
    a = control.input_output_response(sys_, t, u, np.zeros(8)).states
    b = control.input_output_response(sys_, t, u, np.zeros(8), params={"M": 9.0}).states
    assert not np.allclose(a, b)


def test_constant_force_moves_the_centre_of_mass_uniformly() -> None:
    # (M + m) x_c'' = F1 exactly, with x_c = xB + m l cos(theta2) / (M + m).
    f1 = 0.3
    x0 = np.array([0.0, 0.0, 0.2, 0.5, 0.0, 0.0, 0.0, 0.1])
    res = interop.simulate_open_loop(PARAMS, [f1, 0.0, 0.0], x0, 5.0, 1e-3)
    mass = PARAMS.M + PARAMS.m
    xc = res.q[:, 0] + PARAMS.m * PARAMS.l * np.cos(res.q[:, 3]) / mass
    xc0 = xc[0] + (PARAMS.m * PARAMS.l * -np.sin(x0[3]) * x0[7] / mass) * res.t
    np.testing.assert_allclose(xc, xc0 + 0.5 * f1 / mass * res.t**2, rtol=0, atol=1e-9)


def test_open_loop_bad_inputs() -> None:
    with pytest.raises(ValueError, match="3 values"):
        interop.simulate_open_loop(PARAMS, [1.0, 2.0], np.zeros(8), 1.0)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        interop.simulate_open_loop(PARAMS, lambda t: np.zeros(len(t)), np.zeros(8), 1.0)
    with pytest.raises(TypeError, match="RobotParams"):
        interop.simulate_open_loop("params", [0, 0, 0], np.zeros(8), 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x0"):
        interop.simulate_open_loop(PARAMS, [0, 0, 0], np.zeros(7), 1.0)


def test_open_loop_divergence_is_reported() -> None:
    res = interop.simulate_open_loop(
        PARAMS, [1e3, 0.0, 0.0], np.zeros(8), 10.0, 1e-2, state_bound=10.0
    )
    assert res.status == "diverged"
    assert res.t_diverged is not None and res.t_diverged < 10.0
    assert np.all(np.isfinite(res.q)) and len(res) < 1001
