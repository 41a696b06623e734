"""Tests of the pure-NumPy reference (``ppr_rs.reference``, ``ppr_rs.flatness``).

The reference is checked against the sympy derivation in ``tests/sympy_model.py`` (itself built
from the Lagrangian), against physical invariants, and for its simulation semantics. The tests
named ``test_errata_*`` and ``test_trajectory_polynomial_*`` check the statements of
``docs/errata.md`` about the paper's printed formulas.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ppr_rs import flatness, plan
from ppr_rs import reference as ref
from ppr_rs._validate import PAPER_X0
from ppr_rs.control import FlatnessController, PassivityController, beta_from_poles
from ppr_rs.params import RobotParams
from ppr_rs.result import SimResult, SimulationDiverged

try:
    import sympy_model as sm
except ImportError:  # tests/ collected as a package
    from . import sympy_model as sm  # type: ignore[no-redef]

FloatArray = npt.NDArray[np.float64]

# ---------------------------------------------------------------------------- strategies

PI = math.pi
RTOL = 1e-10


def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


params_st = st.builds(
    RobotParams,
    M=_floats(0.1, 10.0),
    m=_floats(0.1, 10.0),
    l=_floats(0.1, 10.0),
    I=_floats(0.1, 10.0),
    K=_floats(0.1, 10.0),
)
q_st = st.tuples(_floats(-3, 3), _floats(-3, 3), _floats(-PI, PI), _floats(-PI, PI)).map(np.array)
qdot_st = arrays(np.float64, 4, elements=_floats(-3, 3))
u_st = arrays(np.float64, 3, elements=_floats(-10, 10))
ext_st = arrays(np.float64, 4, elements=_floats(-10, 10))


@st.composite
def flat_st(draw: st.DrawFn) -> FloatArray:
    """Flat derivatives 0..4 of (xB, yB, theta2), shape (5, 3)."""
    f = draw(arrays(np.float64, (5, 3), elements=_floats(-3, 3)))
    f[0, 2] = draw(_floats(-PI, PI))
    return f


@st.composite
def traj_st(draw: st.DrawFn) -> plan.Trajectory:
    """A rest-to-rest plan with random end points and timing."""
    start = (draw(_floats(-2, 2)), draw(_floats(-2, 2)), draw(_floats(-PI, PI)))
    goal = (draw(_floats(-2, 2)), draw(_floats(-2, 2)), draw(_floats(-PI, PI)))
    t0 = draw(_floats(0.0, 1.0))
    t1 = t0 + draw(_floats(1.0, 4.0))
    return plan.rest_to_rest(start=start, goal=goal, t0=t0, t1=t1)


@st.composite
def beta_st(draw: st.DrawFn) -> FloatArray:
    """A (3, 4) Hurwitz set from random negative real poles."""
    poles = draw(arrays(np.float64, (3, 4), elements=_floats(-5.0, -0.5)))
    return np.stack([beta_from_poles(row) for row in poles])


def assert_close(actual: Any, expected: Any, rtol: float = RTOL) -> None:
    """Normwise relative comparison: |a - e| <= rtol (|e| + max|e| + 1) entry by entry."""
    a = np.asarray(actual, dtype=np.float64)
    e = np.asarray(expected, dtype=np.float64)
    assert a.shape == e.shape, (a.shape, e.shape)
    scale = 1.0 + float(np.max(np.abs(e))) if e.size else 1.0
    np.testing.assert_allclose(a, e, rtol=rtol, atol=rtol * scale)


FAST = settings(deadline=None)  # example counts from the profile (tests/conftest.py)


# ============================================================================ model vs sympy


@FAST
@given(params_st, q_st)
def test_mass_matrix_matches_sympy(p: RobotParams, q: FloatArray) -> None:
    assert_close(ref.mass_matrix(p, q), sm.D(p.as_tuple(), q))


@FAST
@given(params_st, q_st, qdot_st)
def test_coriolis_matches_sympy(p: RobotParams, q: FloatArray, qd: FloatArray) -> None:
    assert_close(ref.coriolis(p, q, qd), sm.C(p.as_tuple(), q, qd))


@FAST
@given(params_st)
def test_stiffness_matrix_matches_sympy(p: RobotParams) -> None:
    assert_close(ref.stiffness_matrix(p), sm.K_matrix(p.as_tuple()))


@FAST
@given(params_st, q_st, qdot_st, u_st)
def test_forward_dynamics_matches_sympy(
    p: RobotParams, q: FloatArray, qd: FloatArray, u: FloatArray
) -> None:
    assert_close(ref.forward_dynamics(p, q, qd, u), sm.forward_dynamics(p.as_tuple(), q, qd, u))


@FAST
@given(params_st, q_st, qdot_st, u_st)
def test_forward_dynamics_satisfies_equations_of_motion(
    p: RobotParams, q: FloatArray, qd: FloatArray, u: FloatArray
) -> None:
    """D q̈ + C q̇ + 𝒦 q = Q with the sympy matrices (Christoffel C agrees with Euler-Lagrange)."""
    qdd = ref.forward_dynamics(p, q, qd, u)
    pt = p.as_tuple()
    lhs = sm.D(pt, q) @ qdd + sm.C(pt, q, qd) @ qd + sm.K_matrix(pt) @ q
    assert_close(lhs, np.append(u, 0.0))


@FAST
@given(params_st, q_st, qdot_st)
def test_energy_matches_sympy(p: RobotParams, q: FloatArray, qd: FloatArray) -> None:
    assert_close(ref.energy(p, np.concatenate([q, qd])), sm.energy(p.as_tuple(), q, qd))


@FAST
@given(params_st, flat_st())
def test_theta_d_and_desired_q_match_sympy(p: RobotParams, flat: FloatArray) -> None:
    th = sm.theta_d(p.as_tuple(), flat)
    assert_close(ref.theta_d(p, flat), th)
    qd, qd_dot, qd_ddot = ref.desired_q(p, flat)
    for k, row in enumerate((qd, qd_dot, qd_ddot)):
        assert_close(row, [flat[k, 0], flat[k, 1], th[k], flat[k, 2]])


@FAST
@given(params_st, q_st, qdot_st, ext_st)
def test_flat_from_state_matches_sympy(
    p: RobotParams, q: FloatArray, qd: FloatArray, ext: FloatArray
) -> None:
    x = np.concatenate([q, qd])
    assert_close(ref.flat_from_state(p, x, ext), sm.flat_from_state(p.as_tuple(), x, ext))


@FAST
@given(params_st, flat_st())
def test_extension_inverse_matches_sympy(p: RobotParams, flat: FloatArray) -> None:
    assert_close(ref.extension_inverse(p, flat), sm.extension_inverse(p.as_tuple(), flat))


@FAST
@given(params_st, flat_st())
def test_feedforward_matches_sympy(p: RobotParams, flat: FloatArray) -> None:
    expected = sm.feedforward(p.as_tuple(), flat)
    assert_close(ref.feedforward(p, flat), expected)
    assert_close(np.array(flatness.feedforward_from_flat(p, flat)), expected)


@FAST
@given(params_st, st.lists(flat_st(), min_size=1, max_size=6))
def test_flat_maps_vectorise_over_a_leading_axis(p: RobotParams, flats: list[FloatArray]) -> None:
    batch = np.stack(flats)  # (n, 5, 3)
    ff = ref.feedforward(p, batch)
    ff_np = np.stack(flatness.feedforward_from_flat(p, batch), axis=-1)
    th = ref.theta_d(p, batch)
    ext = ref.extension_inverse(p, batch)
    assert ff.shape == ff_np.shape == (len(flats), 4)
    assert th.shape == ext.shape == (len(flats), 3)
    for i, f in enumerate(flats):
        assert_close(ff[i], sm.feedforward(p.as_tuple(), f))
        assert_close(ff_np[i], sm.feedforward(p.as_tuple(), f))
        assert_close(th[i], sm.theta_d(p.as_tuple(), f))
        assert_close(ext[i], sm.extension_inverse(p.as_tuple(), f))


def test_flat_maps_reject_bad_shapes() -> None:
    p = RobotParams()
    for bad in (np.zeros((4, 3)), np.zeros((5, 2)), np.zeros(3)):
        with pytest.raises(ValueError):
            ref.feedforward(p, bad)
        with pytest.raises(ValueError):
            flatness.feedforward_from_flat(p, bad)


# ============================================================================ control laws vs sympy


@FAST
@given(
    params_st,
    traj_st(),
    arrays(np.float64, 4, elements=_floats(0.1, 5.0)),
    arrays(np.float64, 3, elements=_floats(0.0, 20.0)),
    q_st,
    qdot_st,
    _floats(0.0, 1.0),
)
def test_pbc_control_matches_sympy(
    p: RobotParams,
    traj: plan.Trajectory,
    lam: FloatArray,
    kv: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    frac: float,
) -> None:
    ctrl = PassivityController(p, traj, lam=lam, kv=kv)
    t = traj.t0 - 0.5 + frac * (traj.t1 - traj.t0 + 1.0)
    flat = traj.eval(t, order=4)
    th = sm.theta_d(p.as_tuple(), flat)
    des = [np.array([flat[k, 0], flat[k, 1], th[k], flat[k, 2]]) for k in range(3)]
    big_q = sm.pbc_law(p.as_tuple(), lam, kv, q, qd, *des)
    u, q_ref = ref.pbc_control(ctrl, t, np.concatenate([q, qd]))
    assert_close(u, big_q[:3])
    assert_close(q_ref, des[0])
    assert_close(ref.pbc_law(p, lam, kv, q, qd, *des), big_q)


@FAST
@given(params_st, traj_st(), beta_st(), q_st, qdot_st, ext_st, _floats(0.0, 1.0))
def test_flatness_control_matches_sympy_and_linearises(
    p: RobotParams,
    traj: plan.Trajectory,
    beta: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    ext: FloatArray,
    frac: float,
) -> None:
    """(F1'', F2'', T) from the law make every flat output obey y^(4) = v exactly."""
    ctrl = FlatnessController(p, traj, beta=beta)
    t = traj.t0 - 0.5 + frac * (traj.t1 - traj.t0 + 1.0)
    x = np.concatenate([q, qd])
    pt = p.as_tuple()
    y = sm.flat_from_state(pt, x, ext)
    y_ref = traj.eval(t, order=4)
    e = y - y_ref[:4]
    v = np.array([y_ref[4, i] - sum(beta[i, k] * e[k, i] for k in range(4)) for i in range(3)])
    expected = sm.extension_inverse(pt, np.vstack([y, v]))

    u, ext_dot, q_ref = ref.flatness_control(ctrl, t, x, ext)
    assert_close(u, [ext[0], ext[2], expected[2]])
    assert_close(ext_dot, [ext[1], expected[0], ext[3], expected[1]])
    th = sm.theta_d(pt, y_ref)
    assert_close(q_ref, [y_ref[0, 0], y_ref[0, 1], th[0], y_ref[0, 2]])
    # The closed loop's fourth derivatives, from the Lagrangian, equal v.
    y4 = sm.flat_fourth_from_state(pt, x, ext, ext_dot[1], ext_dot[3], u[2])
    assert_close(y4, v, rtol=1e-9)


# ======================================================================= structure and invariants


def test_skew_symmetry_symbolic() -> None:
    s = sm.symbolic()
    n = s["Ddot"] - 2 * s["C"]
    assert sp.simplify(n + n.T) == sp.zeros(4, 4)
    # The Christoffel C and the Euler-Lagrange equations agree.
    q, qd, qdd = s["q"], s["qdot"], s["qddot"]
    eom_matrix = s["D"] * qdd + s["C"] * qd + s["K"] * q - s["Q"]
    assert sp.simplify(eom_matrix - s["eom"]) == sp.zeros(4, 1)
    # T_kin = ½ q̇ᵀ D q̇ and V = ½ qᵀ 𝒦 q.
    assert sp.simplify(s["T_kin"] - (qd.T * s["D"] * qd)[0] / 2) == 0
    assert sp.simplify(s["V"] - (q.T * s["K"] * q)[0] / 2) == 0


@FAST
@given(params_st, q_st, qdot_st)
def test_skew_symmetry_numeric(p: RobotParams, q: FloatArray, qd: FloatArray) -> None:
    c = ref.coriolis(p, q, qd)
    ddot = sm.Ddot(p.as_tuple(), q, qd)
    n = ddot - 2.0 * c
    scale = 1.0 + float(np.max(np.abs(ddot)))
    np.testing.assert_allclose(n + n.T, 0.0, atol=1e-12 * scale)
    # dD/dt by central differences along q̇ agrees with the sympy Ddot.
    h = 1e-5
    fd = (ref.mass_matrix(p, q + h * qd) - ref.mass_matrix(p, q - h * qd)) / (2 * h)
    np.testing.assert_allclose(fd, ddot, atol=1e-8 * scale)


@FAST
@given(params_st, q_st)
def test_mass_matrix_symmetric_positive_definite(p: RobotParams, q: FloatArray) -> None:
    d = ref.mass_matrix(p, q)
    np.testing.assert_array_equal(d, d.T)
    eig = np.linalg.eigvalsh(d)
    assert np.all(eig > 0.0)
    # det D = I (M + m) M m l², independent of q.
    assert math.isclose(np.linalg.det(d), p.I * (p.M + p.m) * p.M * p.m * p.l**2, rel_tol=1e-9)


@FAST
@given(
    params_st,
    arrays(np.float64, 4, elements=_floats(0.1, 5.0)),
    arrays(np.float64, 3, elements=_floats(0.0, 20.0)),
    q_st,
    qdot_st,
    arrays(np.float64, (3, 4), elements=_floats(-3, 3)),
)
def test_pbc_storage_function_balance(
    p: RobotParams, lam: FloatArray, kv: FloatArray, q: FloatArray, qd: FloatArray, des: FloatArray
) -> None:
    """d/dt ½ sᵀ D s = -sᵀ Kv s - s_θ2 Q_θ2 along the PBC loop (Q_θ2 cannot be applied)."""
    r0, r1, r2 = des
    big_q = ref.pbc_law(p, lam, kv, q, qd, r0, r1, r2)
    qdd = ref.forward_dynamics(p, q, qd, big_q[:3])
    xi = r1 - lam * (q - r0)
    xi_dot = r2 - lam * (qd - r1)
    s = qd - xi
    s_dot = qdd - xi_dot
    d, ddot = ref.mass_matrix(p, q), sm.Ddot(p.as_tuple(), q, qd)
    kv4 = np.append(kv, 0.0)
    h_dot = s @ d @ s_dot + 0.5 * s @ ddot @ s
    expected = -s @ (kv4 * s) - s[3] * big_q[3]
    a_s = np.abs(s)
    scale = 1.0 + a_s @ np.abs(d) @ np.abs(s_dot) + a_s @ np.abs(ddot) @ a_s
    scale += a_s @ (kv4 * a_s) + a_s[3] * abs(big_q[3])
    assert abs(h_dot - expected) <= 1e-12 * scale


def _unforced_run(
    p: RobotParams, x0: FloatArray, dt: float, t_end: float
) -> tuple[FloatArray, float]:
    """Final state and largest |E - E0| of the unforced plant under the reference RK4."""
    e0 = ref.energy(p, x0)
    zero = np.zeros(3)
    x = x0.copy()
    drift = 0.0
    for k in range(round(t_end / dt)):
        x = ref.rk4(lambda _t, z: ref.plant_rhs(p, z, zero), k * dt, x, dt)
        drift = max(drift, abs(ref.energy(p, x) - e0))
    return x, drift


@pytest.mark.parametrize(
    ("p", "x0"),
    [
        (RobotParams(), np.array([0.1, -0.2, 0.5, -0.3, 0.4, -0.2, 1.0, 2.0])),
        (RobotParams(2.0, 1.0, 0.6, 0.3, 5.0), np.array([0.0, 0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0])),
        (
            RobotParams(1.0, 3.0, 0.5, 0.5, 1.0),
            np.array([1.0, 2.0, -1.0, 2.5, -0.5, 0.3, 0.7, -1.5]),
        ),
    ],
)
def test_unforced_energy_conserved_and_rk4_order(p: RobotParams, x0: FloatArray) -> None:
    """Energy is conserved up to the integration error, which shrinks with RK4's order.

    Halving dt shrinks the global state error 2⁴ = 16-fold (Richardson estimate from three
    step sizes). The energy drift shrinks at least as fast: about 16-fold for the strongly
    nonlinear third case, about 2⁵ = 32-fold for the nearly linear oscillations of the first
    two, where RK4's leading error term is nearly energy-neutral (docs/errata.md, notes).
    """
    t_end = 3.0
    x1, d1 = _unforced_run(p, x0, 0.02, t_end)
    x2, d2 = _unforced_run(p, x0, 0.01, t_end)
    x3, d3 = _unforced_run(p, x0, 0.005, t_end)
    e0 = ref.energy(p, x0)
    assert d3 < 1e-7 * (1.0 + e0)
    state_ratio = np.linalg.norm(x1 - x2) / np.linalg.norm(x2 - x3)
    assert 12.0 < state_ratio < 20.0
    assert 12.0 < d1 / d2 < 40.0
    assert 12.0 < d2 / d3 < 40.0


def test_unforced_energy_drift_shrinks_sixteenfold_when_nonlinear() -> None:
    """With a fast-spinning arm the O(dt⁴) energy error dominates: halving dt divides the
    drift by 2⁴ = 16 (the same scenario is checked on the Rust core in test_core_physics)."""
    p = RobotParams()
    x0 = np.array([0.0, 0.0, 0.3, -0.4, 0.2, -0.1, 0.5, 8.0])
    _, d1 = _unforced_run(p, x0, 0.002, 1.0)
    _, d2 = _unforced_run(p, x0, 0.001, 1.0)
    assert d1 < 1e-8
    assert 14.0 < d1 / d2 < 18.0, d1 / d2


def test_rk4_exact_for_cubic_in_time() -> None:
    z1 = ref.rk4(lambda t, _z: np.array([3 * t**2 + 2 * t + 1]), 0.5, np.array([0.0]), 0.3)
    exact = (0.8**3 + 0.8**2 + 0.8) - (0.5**3 + 0.5**2 + 0.5)
    assert abs(z1[0] - exact) < 1e-15


# ============================================================================ plan consistency

PLAN = dict(start=(0.5, 0.5, 0.3), goal=(1.5, 1.2, 1.1), t0=0.2, t1=2.2)


def test_feedforward_reproduces_planned_accelerations() -> None:
    """(4.1) inputs fed to the forward dynamics give back the plan's second derivatives."""
    p = RobotParams()
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    times = np.linspace(0.0, 2.4, 97)
    flats = traj.eval(times, order=4)
    ff = ref.feedforward(p, flats)
    th = ref.theta_d(p, flats)
    assert np.ptp(flats[:, 0, 2]) > 0.7  # theta2 does move
    for i in range(times.size):
        f = flats[i]
        q = np.array([f[0, 0], f[0, 1], th[i, 0], f[0, 2]])
        qd = np.array([f[1, 0], f[1, 1], th[i, 1], f[1, 2]])
        qdd = ref.forward_dynamics(p, q, qd, ff[i, 1:])
        assert_close(qdd[[0, 1, 3]], f[2], rtol=1e-10)
        assert_close(qdd[2], th[i, 2], rtol=1e-10)
        assert_close(ff[i, 0], th[i, 0])
        # Independently: the sympy forward dynamics and feedforward.
        ff_sym = sm.feedforward(p.as_tuple(), f)
        assert_close(ff[i], ff_sym)
        assert_close(sm.forward_dynamics(p.as_tuple(), q, qd, ff_sym[1:])[[0, 1, 3]], f[2])
    # Trajectory.feedforward (ppr_rs.flatness) agrees with the reference.
    fw = traj.feedforward(p, times)
    assert_close(np.stack([fw.theta, fw.F1, fw.F2, fw.T], axis=-1), ff)
    assert_close(fw.phi, flats[:, 0, 2] - ff[:, 0])


def test_extension_inverse_is_second_derivative_of_feedforward() -> None:
    """(4.3) F1'', F2'' are the time derivatives of (4.1)'s F1, F2 (central differences)."""
    p = RobotParams(3.0, 0.8, 0.5, 0.4, 3.0)
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    h = 1e-3
    for t in np.linspace(0.4, 2.0, 9):
        f_m, f_0, f_p = (ref.feedforward(p, traj.eval(tt, order=4)) for tt in (t - h, t, t + h))
        fd = (f_p - 2 * f_0 + f_m) / h**2
        ext = ref.extension_inverse(p, traj.eval(t, order=4))
        np.testing.assert_allclose(ext[:2], fd[1:3], rtol=1e-5, atol=1e-5)
        assert_close(ext[2], f_0[3])


# ============================================================================ closed-loop behaviour


def test_exact_tracking_from_matched_initial_conditions() -> None:
    """Both controllers track the plan with no error (up to RK4 error) from a matched start."""
    p = RobotParams()
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    x0 = (0.5, 0.5, 0.3, 0.3, 0.0, 0.0, 0.0, 0.0)  # at rest on the plan's start, phi = 0
    for ctrl in (PassivityController(p, traj), FlatnessController(p, traj)):
        res = ref.simulate(ctrl, x0=x0, t_final=2.6, dt=0.01)
        assert res.ok
        assert np.max(np.abs(res.q - res.q_ref)) < 1e-6
        # The input matches the open-loop flatness feedforward along the plan.
        ff = traj.feedforward(p, res.t)
        np.testing.assert_allclose(res.u, np.stack([ff.F1, ff.F2, ff.T], axis=-1), atol=1e-4)


def test_flatness_error_obeys_the_designed_linear_dynamics() -> None:
    """With the corrected v, each flat error solves p(d/dt) e = 0 (poles -2, -2, -2, -2).

    Starting at rest off the plan's (resting) start, e(0) = e0 and e'(0) = e''(0) = e'''(0) = 0,
    so e(t) = e0 exp(-2t) (1 + 2t + (2t)²/2 + (2t)³/6), whatever the plan does later.
    """
    p = RobotParams()
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    ctrl = FlatnessController(p, traj, poles=(-2, -2, -2, -2))
    res = ref.simulate(ctrl, x0=(0.4, 0.4, 0.6, 0.6, 0, 0, 0, 0), t_final=3.0, dt=0.01)
    assert res.ok
    tt = res.t
    shape = np.exp(-2 * tt) * (1 + 2 * tt + 2 * tt**2 + (4.0 / 3.0) * tt**3)
    e0 = np.array([0.4 - 0.5, 0.4 - 0.5, 0.6 - 0.3])
    np.testing.assert_allclose(res.flat_error, shape[:, None] * e0[None, :], atol=1e-7)


# ============================================================================ simulation semantics


def test_simulate_shapes_time_grid_and_records() -> None:
    p = RobotParams()
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    ctrl = PassivityController(p, traj)
    dt, every = 0.01, 3
    res = ref.simulate(ctrl, t_final=0.5, dt=dt, record_every=every)
    n = 50 // every + 1
    assert isinstance(res, SimResult)
    assert res.status == "ok" and res.t_diverged is None
    assert res.t.shape == (n,) and res.q.shape == (n, 4) and res.qdot.shape == (n, 4)
    assert res.u.shape == (n, 3) and res.q_ref.shape == (n, 4)
    assert res.extension is None
    np.testing.assert_array_equal(res.t, np.arange(n) * dt * every)
    assert res.dt == dt and res.record_every == every
    np.testing.assert_array_equal(res.x[0], PAPER_X0)
    for i in range(n):
        u, q_ref = ref.pbc_control(ctrl, (i * every) * dt, res.x[i])
        np.testing.assert_array_equal(res.u[i], u)
        np.testing.assert_array_equal(res.q_ref[i], q_ref)
    # The recorded states are those of the step-by-step RK4 recursion.
    z = res.x[0]
    for k in range(every):
        z = ref.rk4_step(ctrl, p, k * dt, z, dt)
    np.testing.assert_array_equal(res.x[1], z)


def test_simulate_flatness_records_extension_and_uses_plant() -> None:
    p = RobotParams()
    plant = RobotParams(M=6.0, K=2.5)
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    ext0 = (0.1, -0.2, 0.3, 0.0)
    ctrl = FlatnessController(p, traj, extension0=ext0)
    dt = 0.02
    res = ref.simulate(ctrl, t_final=0.2, dt=dt, plant=plant)
    assert res.ok and len(res) == 11
    assert res.extension is not None and res.extension.shape == (11, 4)
    np.testing.assert_array_equal(res.extension[0], ext0)
    np.testing.assert_array_equal(res.u[0], [ext0[0], ext0[2], res.u[0, 2]])
    z = np.concatenate([res.x[0], ext0])
    z = ref.rk4_step(ctrl, plant, 0.0, z, dt)
    np.testing.assert_array_equal(np.concatenate([res.x[1], res.extension[1]]), z)
    # The plant matters: without mismatch the run differs.
    res_same = ref.simulate(ctrl, t_final=0.2, dt=dt)
    assert not np.allclose(res_same.q[-1], res.q[-1], rtol=0, atol=1e-9)


def test_simulate_steps_cover_t_final_not_a_multiple_of_dt() -> None:
    ctrl = PassivityController(RobotParams(), plan.rest_to_rest(**PLAN))  # type: ignore[arg-type]
    res = ref.simulate(ctrl, t_final=0.105, dt=0.01, record_every=2)
    assert res.meta["n_steps"] == 11
    np.testing.assert_array_equal(res.t, np.arange(6) * 0.01 * 2)


def test_simulate_rejects_bad_arguments() -> None:
    ctrl = PassivityController(RobotParams(), plan.rest_to_rest(**PLAN))  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        ref.simulate("pbc", t_final=0.1)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        ref.simulate(ctrl, t_final=0.1, dt=0.0)
    with pytest.raises(ValueError):
        ref.simulate(ctrl, x0=(0.0,) * 7, t_final=0.1)
    with pytest.raises(TypeError):
        ref.simulate(ctrl, t_final=0.1, record_every=1.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        ref.simulate(ctrl, t_final=0.1, plant=(5.0, 0.5, 0.4, 0.2, 2.0))  # type: ignore[arg-type]


def _unstable() -> PassivityController:
    """Stiff damping: the s-dynamics' pole near -kv/(M+m) = -364 1/s gives dt·λ = -3.6 at
    dt = 0.01, outside RK4's stability interval (-2.785, 0): |s| grows ~3x per step and the run
    leaves the default bound after a few steps (not at the first one)."""
    traj = plan.rest_to_rest(**PLAN)  # type: ignore[arg-type]
    return PassivityController(RobotParams(), traj, kv=(2000.0, 2000.0, 2.0))


@pytest.mark.parametrize("every", [1, 4])
def test_simulate_divergence_keeps_finite_prefix(every: int) -> None:
    dt = 0.01
    res = ref.simulate(_unstable(), t_final=2.0, dt=dt, record_every=every)
    assert res.status == "diverged" and not res.ok
    assert res.t_diverged is not None
    k_fail = round(res.t_diverged / dt)  # the failing step ends at k_fail * dt
    assert res.t_diverged == k_fail * dt
    assert 2 <= k_fail < 200
    n = (k_fail - 1) // every + 1  # records at steps 0, every, ... <= k_fail - 1
    assert len(res) == n
    np.testing.assert_array_equal(res.t, np.arange(n) * dt * every)
    for arr in (res.q, res.qdot, res.u, res.q_ref):
        assert arr.shape[0] == n and np.all(np.isfinite(arr))
    assert np.all(np.abs(res.x) <= 1e6)
    assert "t = " in res.message and ("bound" in res.message or "non-finite" in res.message)
    # Re-running to just before the failure reproduces the kept records and succeeds.
    ok = ref.simulate(_unstable(), t_final=(k_fail - 1) * dt, dt=dt, record_every=every)
    assert ok.ok and len(ok) == n
    np.testing.assert_array_equal(ok.q, res.q)
    np.testing.assert_array_equal(ok.u, res.u)


def test_simulate_strict_raises_with_partial_result() -> None:
    with pytest.raises(SimulationDiverged) as info:
        ref.simulate(_unstable(), t_final=2.0, dt=0.01, strict=True)
    partial = info.value.result
    assert isinstance(partial, SimResult) and partial.status == "diverged"
    assert np.all(np.isfinite(partial.q)) and len(partial) >= 1
    assert str(info.value) == partial.message


def test_simulate_state_bound_is_a_divergence_criterion() -> None:
    """A tight bound stops an otherwise healthy run as soon as |z| exceeds it."""
    ctrl = FlatnessController(RobotParams(), plan.rest_to_rest(**PLAN))  # type: ignore[arg-type]
    res = ref.simulate(ctrl, t_final=3.0, dt=0.01, state_bound=1.2)
    assert res.status == "diverged" and "bound" in res.message
    assert np.all(np.abs(res.x) <= 1.2) and np.all(np.abs(res.extension) <= 1.2)
    assert res.t_diverged is not None and res.t_diverged < 3.0


# ============================================================================ the paper's formulas


def _pbc_symbols() -> dict[str, Any]:
    """Named symbols of the PBC derivation (this function's locals), plus ``s`` = the model."""
    s = sm.symbolic()
    M, m, l, I, K = s["params"]  # noqa: E741
    xB, yB, th, th2 = s["q"]
    dx, dy, dth, dth2 = s["qdot"]
    xd, yd, thd, th2d = s["q_d"]
    dxd, dyd, dthd, dth2d = s["qdot_d"]
    ddxd, ddyd, ddthd, ddth2d = s["qddot_d"]
    lx, ly, lth, lth2 = s["lam"]
    kvx, kvy, kvth = s["kv"]
    return dict(locals())


def _zero(expr: sp.Expr) -> bool:
    return sp.simplify(sp.expand(expr)) == 0


def test_errata_33_pbc_components() -> None:
    """(3.3): the damping terms and the theta2 lambda term of F2 are misprinted."""
    v = _pbc_symbols()
    M, m, l, I, K = v["M"], v["m"], v["l"], v["I"], v["K"]  # noqa: E741
    sn, cs = sp.sin(v["th2"]), sp.cos(v["th2"])
    ml, a = m * l, M + m
    law = v["s"]["pbc_Q"]
    xi4 = v["dth2d"] - v["lth2"] * (v["th2"] - v["th2d"])
    xi4_dot = v["ddth2d"] - v["lth2"] * (v["dth2"] - v["dth2d"])
    # ---- as printed
    f1_paper = (
        a * (v["ddxd"] - v["lx"] * (v["dx"] - v["dxd"]))
        - ml * sn * xi4_dot
        - ml * v["dth2"] * cs * xi4
        - v["kvx"] * (v["dx"] - v["lx"] * (v["xB"] - v["xd"]))
    )
    f2_paper = (
        a * (v["ddyd"] - v["ly"] * (v["dy"] - v["dyd"]))
        + ml * cs * (v["ddth2d"] - v["lth2"] * (v["th2"] - v["th2d"]))
        - ml * v["dth2"] * sn * xi4
        - v["kvy"] * (v["dy"] - v["ly"] * (v["yB"] - v["yd"]))
    )
    t_paper = (
        I * (v["ddthd"] - v["lth"] * (v["dth"] - v["dthd"]))
        + K * (v["th"] - v["th2"])
        - v["kvth"] * (v["dth"] - v["lth"] * (v["th"] - v["thd"]))
    )
    # ---- corrected: the damping acts on s = (q̇ - q̇_d) + Λ (q - q_d); F2 uses ξ̇4
    s1 = v["dx"] - v["dxd"] + v["lx"] * (v["xB"] - v["xd"])
    s2 = v["dy"] - v["dyd"] + v["ly"] * (v["yB"] - v["yd"])
    s3 = v["dth"] - v["dthd"] + v["lth"] * (v["th"] - v["thd"])
    f1_fix = f1_paper + v["kvx"] * (v["dx"] - v["lx"] * (v["xB"] - v["xd"])) - v["kvx"] * s1
    f2_fix = (
        a * (v["ddyd"] - v["ly"] * (v["dy"] - v["dyd"]))
        + ml * cs * xi4_dot
        - ml * v["dth2"] * sn * xi4
        - v["kvy"] * s2
    )
    t_fix = t_paper + v["kvth"] * (v["dth"] - v["lth"] * (v["th"] - v["thd"])) - v["kvth"] * s3
    for printed, fixed, derived in (
        (f1_paper, f1_fix, law[0]),
        (f2_paper, f2_fix, law[1]),
        (t_paper, t_fix, law[2]),
    ):
        assert _zero(fixed - derived)
        assert not _zero(printed - derived)
    # Without damping, F1 and T are right as printed; F2 is still wrong (the lambda term).
    no_kv = {v["kvx"]: 0, v["kvy"]: 0, v["kvth"]: 0}
    assert _zero((f1_paper - law[0]).subs(no_kv))
    assert _zero((t_paper - law[2]).subs(no_kv))
    assert not _zero((f2_paper - law[1]).subs(no_kv))
    # The C-term is -m l θ̇2 cos θ2 · ξ4 (C multiplies ξ, only its θ2 entry), as printed.
    assert _zero((v["s"]["C"] * v["s"]["xi"])[0] + ml * v["dth2"] * cs * xi4)


def test_errata_34_constraint_and_theta_d() -> None:
    """The theta2 row of (3.2) and (3.4): lambda term and spring sign; (3.4) fixed gives (4.2)."""
    v = _pbc_symbols()
    m, l, K = v["m"], v["l"], v["K"]  # noqa: E741
    sn, cs = sp.sin(v["th2"]), sp.cos(v["th2"])
    ml = m * l
    law4 = v["s"]["pbc_Q"][3]
    ddx = v["ddxd"] - v["lx"] * (v["dx"] - v["dxd"])
    ddy = v["ddyd"] - v["ly"] * (v["dy"] - v["dyd"])
    printed = (
        -ml * sn * ddx
        + ml * cs * ddy
        + ml * l * (v["ddth2d"] - v["lth2"] * (v["th2"] - v["dth2d"]))
        + K * (v["th"] - v["th2"])
    )
    fixed = (
        -ml * sn * ddx
        + ml * cs * ddy
        + ml * l * (v["ddth2d"] - v["lth2"] * (v["dth2"] - v["dth2d"]))
        + K * (v["th2"] - v["th"])
    )
    assert _zero(fixed - law4)
    assert not _zero(printed - law4)
    # (3.4): the row evaluated on q = q_d, q̇ = q̇_d.
    on_ref = {
        v["xB"]: v["xd"],
        v["yB"]: v["yd"],
        v["th"]: v["thd"],
        v["th2"]: v["th2d"],
        v["dx"]: v["dxd"],
        v["dy"]: v["dyd"],
        v["dth"]: v["dthd"],
        v["dth2"]: v["dth2d"],
    }
    s2d, c2d = sp.sin(v["th2d"]), sp.cos(v["th2d"])
    p34 = (
        -ml * s2d * v["ddxd"]
        + ml * c2d * v["ddyd"]
        + ml * l * v["ddth2d"]
        + K * (v["thd"] - v["th2d"])
    )
    f34 = (
        -ml * s2d * v["ddxd"]
        + ml * c2d * v["ddyd"]
        + ml * l * v["ddth2d"]
        + K * (v["th2d"] - v["thd"])
    )
    assert _zero(f34 - law4.subs(on_ref))
    assert not _zero(p34 - law4.subs(on_ref))
    # Solving the corrected (3.4) for theta_d gives (4.2) = the derived theta; the printed one
    # gives theta2d minus the same correction.
    s = sm.symbolic()
    flat = s["flat"]
    to_flat = {
        v["th2d"]: flat[0, 2],
        v["ddxd"]: flat[2, 0],
        v["ddyd"]: flat[2, 1],
        v["ddth2d"]: flat[2, 2],
    }
    (theta_fix,) = sp.solve(f34, v["thd"])
    (theta_paper,) = sp.solve(p34, v["thd"])
    assert _zero(theta_fix.subs(to_flat) - s["theta"])
    assert not _zero(theta_paper.subs(to_flat) - s["theta"])


def _flat_symbols() -> tuple[dict[str, Any], Any]:
    s = sm.symbolic()
    M, m, l, I, K = s["params"]  # noqa: E741
    f = s["flat"]
    names = {}
    for k in range(5):
        names[f"x{k}"], names[f"y{k}"], names[f"w{k}"] = f[k, 0], f[k, 1], f[k, 2]
    names.update(M=M, m=m, l=l, I=I, K=K, sn=sp.sin(f[0, 2]), cs=sp.cos(f[0, 2]))
    return names, s


def test_errata_41_flatness_parametrisation() -> None:
    """(4.1): theta, F1, F2 as printed; T has first derivatives where second ones belong."""
    n, s = _flat_symbols()
    M, m, l, I, K, sn, cs = (n[k] for k in ("M", "m", "l", "I", "K", "sn", "cs"))  # noqa: E741
    ml = m * l
    x1, x2, x3, x4 = (n[f"x{k}"] for k in range(1, 5))
    y1, y2, y3, y4 = (n[f"y{k}"] for k in range(1, 5))
    w1, w2, w4 = n["w1"], n["w2"], n["w4"]
    theta = n["w0"] + (ml * l * w2 - ml * x2 * sn + ml * y2 * cs) / K
    f1 = (M + m) * x2 - ml * sn * w2 - ml * w1**2 * cs
    f2 = (M + m) * y2 + ml * cs * w2 - ml * w1**2 * sn
    assert _zero(theta - s["theta"]) and _zero(f1 - s["F1"]) and _zero(f2 - s["F2"])
    t_paper = (
        -ml * x2 * sn
        + ml * y2 * cs
        + (I + m * l**2) * w2
        + (m * l**2 * I / K) * w4
        + (ml * I / K) * (y4 - w1**2 * y1 - w2 * x2 - 2 * w1 * x3) * cs
        - (ml * I / K) * (x4 - w1**2 * x1 + w2 * y1 + 2 * w1 * y3) * sn
    )
    t_fix = t_paper.subs({x1: x2, y1: y2}, simultaneous=True)
    assert _zero(t_fix - s["T"])
    assert not _zero(t_paper - s["T"])
    # Each of the three substitutions is needed.
    for partial in ({x1: x2}, {y1: y2}):
        assert not _zero(t_paper.subs(partial) - s["T"])


def test_errata_43_dynamic_extension() -> None:
    """(4.3): 3(θ̇2)² should be 3(θ̈2)²; in T, θ̈2 multiplies ÿB and ẍB, not ẏB and ẋB."""
    n, s = _flat_symbols()
    M, m, l, I, K, sn, cs = (n[k] for k in ("M", "m", "l", "I", "K", "sn", "cs"))  # noqa: E741
    ml = m * l
    x1, x2, x3, x4 = (n[f"x{k}"] for k in range(1, 5))
    y1, y2, y3, y4 = (n[f"y{k}"] for k in range(1, 5))
    w1, w2, w3, w4 = (n[f"w{k}"] for k in range(1, 5))

    def f1dd(sq: sp.Expr) -> sp.Expr:
        return (
            (m + M) * x4
            - ml * (w4 - 6 * w1**2 * w2) * sn
            - ml * (4 * w1 * w3 + 3 * sq - w1**4) * cs
        )

    def f2dd(sq: sp.Expr) -> sp.Expr:
        return (
            (m + M) * y4
            - ml * (4 * w1 * w3 + 3 * sq - w1**4) * sn
            + ml * (w4 - 6 * w1**2 * w2) * cs
        )

    assert not _zero(f1dd(w1**2) - s["F1_ddot"]) and _zero(f1dd(w2**2) - s["F1_ddot"])
    assert not _zero(f2dd(w1**2) - s["F2_ddot"]) and _zero(f2dd(w2**2) - s["F2_ddot"])
    t_paper = (I + m * l**2) * w2 + (ml * I / K) * (
        l * w4
        - (x4 + (K / I - w1**2) * x2 + w2 * y1 + 2 * w1 * y3) * sn
        + (y4 + (K / I - w1**2) * y2 - w2 * x1 - 2 * w1 * x3) * cs
    )
    assert not _zero(t_paper - s["T"])
    assert _zero(t_paper.subs({x1: x2, y1: y2}, simultaneous=True) - s["T"])


def test_hand_derived_core_formulas_match_sympy() -> None:
    """The closed forms used by the Rust core agree with the Lagrangian derivation.

    Forward dynamics through the 3x3 block on (xB, yB, theta2) with a = M + m,
    f = (-ml sin θ2, ml cos θ2), b = ml² and right-hand side
    r = (F1 + ml cos θ2 θ̇2², F2 + ml sin θ2 θ̇2², K(θ - θ2)), θ̈ = (T - K(θ - θ2))/I; and the
    dynamic-extension inverse (4.3) as corrected in docs/errata.md.
    """
    s = sm.symbolic()
    M, m, l, I, K = s["params"]  # noqa: E741
    th, th2 = s["q"][2], s["q"][3]
    dth2 = s["qdot"][3]
    F1, F2, T = s["u"]
    ml, sn, cs = m * l, sp.sin(th2), sp.cos(th2)
    block = sp.Matrix([[M + m, 0, -ml * sn], [0, M + m, ml * cs], [-ml * sn, ml * cs, ml * l]])
    rhs = sp.Matrix([F1 + ml * cs * dth2**2, F2 + ml * sn * dth2**2, K * (th - th2)])
    acc = block.LUsolve(rhs)
    for got, i in zip(acc, (0, 1, 3), strict=True):
        assert _zero(sp.together(got - s["accel"][i]))
    assert _zero(s["accel"][2] - (T - K * (th - th2)) / I)

    n, _ = _flat_symbols()
    sn, cs = n["sn"], n["cs"]
    x2, x3, x4 = n["x2"], n["x3"], n["x4"]
    y2, y3, y4 = n["y2"], n["y3"], n["y4"]
    w1, w2, w3, w4 = n["w1"], n["w2"], n["w3"], n["w4"]
    a = M + m
    f1dd = a * x4 - ml * sn * (w4 - 6 * w1**2 * w2) - ml * cs * (4 * w1 * w3 + 3 * w2**2 - w1**4)
    f2dd = a * y4 + ml * cs * (w4 - 6 * w1**2 * w2) - ml * sn * (4 * w1 * w3 + 3 * w2**2 - w1**4)
    torque = (
        (I + ml * l) * w2
        - ml * sn * x2
        + ml * cs * y2
        + (ml * I / K)
        * (
            l * w4
            - sn * (x4 - w1**2 * x2 + w2 * y2 + 2 * w1 * y3)
            + cs * (y4 - w1**2 * y2 - w2 * x2 - 2 * w1 * x3)
        )
    )
    assert _zero(f1dd - s["F1_ddot"])
    assert _zero(f2dd - s["F2_ddot"])
    assert _zero(torque - s["T"])


def test_paper_scenario_has_no_arm_deflection() -> None:
    """Section 5: along the 45° line with θ2d = π/4, (4.2) gives θd = θ2d, i.e. φ = 0."""
    traj = plan.rest_to_rest(start=(0.5, 0.5, PI / 4), goal=(1.5, 1.5, PI / 4), t0=10.0, t1=30.0)
    fw = traj.feedforward(RobotParams(), np.linspace(9.0, 31.0, 441))
    assert np.max(np.abs(fw.phi)) < 1e-12
    assert np.max(np.abs(fw.T)) < 1e-12 and np.max(np.abs(fw.F1)) > 0.01


def test_errata_prop41_sign_of_v() -> None:
    """Proposition 4.1: v = y*^(4) - Σ β_k e^(k) (the negative of the printed p(d/dt)e - y^(4))."""
    e = sp.symbols("e0:5", real=True)  # e, e', e'', e''', e''''
    b = sp.symbols("b0:4", real=True)
    y4, yref4 = sp.symbols("y4 yref4", real=True)
    p_e = e[4] + sum(b[k] * e[k] for k in range(4))  # p(d/dt) e
    on_errors = {e[4]: y4 - yref4}
    v_paper = (p_e - y4).subs(on_errors)
    v_fix = yref4 - sum(b[k] * e[k] for k in range(4))
    assert sp.expand(v_fix + v_paper) == 0  # exactly the opposite sign
    # Closed loop y^(4) = v, i.e. e4 = v - yref4: the fix gives p(d/dt) e = 0 ...
    assert sp.expand((e[4] + sum(b[k] * e[k] for k in range(4))).subs(e[4], v_fix - yref4)) == 0
    # ... the printed law gives e'''' = Σ β_k e^(k) - 2 y*^(4): characteristic polynomial
    # s⁴ - b3 s³ - b2 s² - b1 s - b0, which has a positive real root for every Hurwitz set.
    rng = np.random.default_rng(1)
    for _ in range(50):
        poles = -rng.uniform(0.2, 5.0, 4)
        beta = beta_from_poles(poles)
        good = np.roots(np.concatenate([[1.0], beta[::-1]]))
        bad = np.roots(np.concatenate([[1.0], -beta[::-1]]))
        assert np.all(good.real < 0) and np.any(bad.real > 0)


def test_errata_prop41_proof_matrix() -> None:
    """The decoupling matrix of (4.3) is diag(1, 1, I/K) times the 3x3 block of D."""
    n, s = _flat_symbols()
    M, m, l, I, K, sn, cs = (n[k] for k in ("M", "m", "l", "I", "K", "sn", "cs"))  # noqa: E741
    f = s["flat"]
    outs = sp.Matrix([s["F1_ddot"], s["F2_ddot"], s["T"]])
    fourth = [f[4, 0], f[4, 1], f[4, 2]]
    jac = outs.jacobian(fourth)
    block = sp.Matrix(
        [[M + m, 0, -m * l * sn], [0, M + m, m * l * cs], [-m * l * sn, m * l * cs, m * l**2]]
    )
    assert (jac - sp.diag(1, 1, I / K) * block).applyfunc(sp.simplify) == sp.zeros(3, 3)
    assert (jac - block).applyfunc(sp.simplify) != sp.zeros(3, 3)
    # The block is D restricted to (xB, yB, theta2): non-singular, det = (M + m) M m l².
    d = s["D"]
    assert (d.extract([0, 1, 3], [0, 1, 3]) - block.subs(f[0, 2], s["q"][3])).applyfunc(
        sp.simplify
    ) == sp.zeros(3, 3)
    assert sp.simplify(block.det() - (M + m) * M * m * l**2) == 0
    # (4.3) is affine in the fourth derivatives, so substituting v leaves
    # jac·(y⁽⁴⁾ - v) = jac·p(d/dt)e.
    assert all(sp.diff(expr, x, 2) == 0 for expr in outs for x in fourth)


def test_errata_model_matrices_and_spring_sign() -> None:
    """D, C, 𝒦 of Section 2 agree with the derivation; V = ½K(θ - θ2)² = ½K φ², φ = θ2 - θ."""
    s = sm.symbolic()
    M, m, l, I, K = s["params"]  # noqa: E741
    th, th2 = s["q"][2], s["q"][3]
    dth2 = s["qdot"][3]
    f = sp.Matrix([-m * l * sp.sin(th2), m * l * sp.cos(th2)])
    d_paper = sp.Matrix(
        [
            [M + m, 0, 0, f[0]],
            [0, M + m, 0, f[1]],
            [0, 0, I, 0],
            [f[0], f[1], 0, m * l**2],
        ]
    )
    c_paper = sp.zeros(4, 4)
    c_paper[0, 3], c_paper[1, 3] = sp.diff(f[0], th2) * dth2, sp.diff(f[1], th2) * dth2
    k_paper = sp.Matrix([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, K, -K], [0, 0, -K, K]])
    assert (s["D"] - d_paper).applyfunc(sp.simplify) == sp.zeros(4, 4)
    assert (s["C"] - c_paper).applyfunc(sp.simplify) == sp.zeros(4, 4)
    assert s["K"] == k_paper
    phi = th2 - th
    assert sp.expand(s["V"] - K * phi**2 / 2) == 0


def test_trajectory_polynomial_section5() -> None:
    """Section 5's step: the printed form, the restored degree-10 form (``profile="paper"``, the
    default) and the least-degree symmetric step of degree 9 (``profile="symmetric"``)."""
    g = sp.Symbol("g")
    r = [252, 1050, 1800, 1575, 700, 126]
    printed = g**5 * sum(g ** (j - 1) for j in range(1, 7))
    assert printed.subs(g, 1) == 6  # not a unit step: the r_j and signs are missing
    restored = sp.expand(g**5 * sum((-1) ** (j + 1) * r[j - 1] * g ** (j - 1) for j in range(1, 7)))
    assert sp.Poly(restored, g).degree() == 10
    assert restored.subs(g, 0) == 0 and restored.subs(g, 1) == 1
    assert sp.expand(sp.diff(restored, g) - 1260 * g**4 * (1 - g) ** 5) == 0
    # Four vanishing derivatives at the start, five at the end.
    d = [sp.diff(restored, g, k) for k in range(1, 7)]
    assert [dk.subs(g, 0) == 0 for dk in d] == [True] * 4 + [False] * 2
    assert [dk.subs(g, 1) == 0 for dk in d] == [True] * 5 + [False]
    # ppr_rs.plan.PAPER_STEP is exactly the restored polynomial, and it is the default.
    assert np.array_equal(plan.PAPER_STEP, np.round(plan.PAPER_STEP))
    paper = sum(sp.Integer(round(c)) * g**j for j, c in enumerate(plan.PAPER_STEP))
    assert sp.expand(paper - restored) == 0
    assert plan.REST_STEP is plan.PAPER_STEP

    # The symmetric step (ppr_rs.plan.SYMMETRIC_STEP): degree 9, p' = 630 g⁴ (1 - g)⁴.
    assert np.array_equal(plan.SYMMETRIC_STEP, np.round(plan.SYMMETRIC_STEP))
    coeffs = [sp.Integer(round(c)) for c in plan.SYMMETRIC_STEP]
    project = sum(c * g**j for j, c in enumerate(coeffs))
    assert sp.expand(project - (126 * g**5 - 420 * g**6 + 540 * g**7 - 315 * g**8 + 70 * g**9)) == 0
    assert sp.expand(sp.diff(project, g) - 630 * g**4 * (1 - g) ** 4) == 0
    d = [sp.diff(project, g, k) for k in range(1, 6)]
    assert [dk.subs(g, 0) == 0 for dk in d] == [True] * 4 + [False]
    assert [dk.subs(g, 1) == 0 for dk in d] == [True] * 4 + [False]
    # It is the unique polynomial of degree <= 9 with p(0)=0, p(1)=1 and those 8 conditions.
    a = sp.symbols("a0:10")
    cand = sum(a[j] * g**j for j in range(10))
    conds = [cand.subs(g, 0), cand.subs(g, 1) - 1]
    conds += [sp.diff(cand, g, k).subs(g, pt) for k in range(1, 5) for pt in (0, 1)]
    sol = sp.solve(conds, a, dict=True)
    assert len(sol) == 1 and [sol[0][aj] for aj in a] == coeffs


_G = sp.Symbol("g")
SECTION5_STEPS = {
    "paper": 252 * _G**5 - 1050 * _G**6 + 1800 * _G**7 - 1575 * _G**8 + 700 * _G**9 - 126 * _G**10,
    "symmetric": 126 * _G**5 - 420 * _G**6 + 540 * _G**7 - 315 * _G**8 + 70 * _G**9,
}


@pytest.mark.parametrize("profile", ["default", "paper", "symmetric"])
def test_trajectory_polynomial_plan_eval_matches_sympy(profile: str) -> None:
    """Trajectory.eval's derivatives 0..4 follow x0 + (xf - x0) p((t - t0)/(t1 - t0)), for both
    steps (the default is the paper's)."""
    tt = sp.Symbol("t")
    step = SECTION5_STEPS["paper" if profile == "default" else profile]
    t0, t1, x0, xf = 10, 30, sp.Rational(1, 2), sp.Rational(3, 2)
    x_t = x0 + (xf - x0) * step.subs(_G, (tt - t0) / (t1 - t0))
    kw: dict[str, Any] = {} if profile == "default" else {"profile": profile}
    traj = plan.rest_to_rest(start=(0.5, 0.5, 0.7), goal=(1.5, 1.5, 0.7), t0=t0, t1=t1, **kw)
    for tv in (9.0, 10.0, 13.7, 20.0, 29.2, 30.0, 31.0):
        got = traj.eval(tv, order=4)[:, 0]
        if t0 <= tv <= t1:
            want = [float(sp.diff(x_t, tt, k).subs(tt, tv)) for k in range(5)]
        else:
            want = [0.5 if tv < t0 else 1.5, 0.0, 0.0, 0.0, 0.0]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
