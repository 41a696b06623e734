"""Two implementations, one truth: the Rust core against the pure-Python reference and against
the sympy derivation from the Lagrangian, at random parameters, states, plans and gains."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import ppr_rs
from ppr_rs import _core
from ppr_rs import reference as ref
from ppr_rs.sim import core_controller

import sympy_model as sm
from strategies import finite, flat_derivs, plans, q_states, rates, robot_params, vec

FloatArray = np.ndarray


def close(a: FloatArray, b: FloatArray, rtol: float) -> None:
    """Relative agreement, with the scale of ``b`` as floor for entries near zero."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale)


# --------------------------------------------------------------------------- model


@given(robot_params(), q_states(), rates(), vec(3, -5.0, 5.0))
def test_model_matches_reference_and_sympy(
    p: ppr_rs.RobotParams, q: FloatArray, qd: FloatArray, u: FloatArray
) -> None:
    pt = p.as_tuple()
    for rust, py, sym in (
        (ppr_rs.mass_matrix(p, q), ref.mass_matrix(p, q), sm.D(pt, q)),
        (ppr_rs.coriolis(p, q, qd), ref.coriolis(p, q, qd), sm.C(pt, q, qd)),
        (ppr_rs.stiffness_matrix(p), ref.stiffness_matrix(p), sm.K_matrix(pt)),
        (
            ppr_rs.forward_dynamics(p, q, qd, u),
            ref.forward_dynamics(p, q, qd, u),
            sm.forward_dynamics(pt, q, qd, u),
        ),
    ):
        close(rust, sym, 1e-12)
        close(rust, py, 1e-12)
    e_rust = ppr_rs.energy(p, q, qd)
    close(np.array(e_rust), np.array(sm.energy(pt, q, qd)), 1e-12)
    close(np.array(e_rust), np.array(ref.energy(p, np.concatenate([q, qd]))), 1e-12)


@given(robot_params(), q_states(), rates())
def test_rust_ddot_minus_two_c_is_skew(
    p: ppr_rs.RobotParams, q: FloatArray, qd: FloatArray
) -> None:
    n = sm.Ddot(p.as_tuple(), q, qd) - 2.0 * ppr_rs.coriolis(p, q, qd)
    close(n + n.T, np.zeros((4, 4)), 1e-12)


# --------------------------------------------------------------------------- flatness maps


@given(robot_params(), flat_derivs(), q_states(), rates(), vec(4, -3.0, 3.0))
def test_flatness_maps_match_reference_and_sympy(
    p: ppr_rs.RobotParams, flat: FloatArray, q: FloatArray, qd: FloatArray, ext: FloatArray
) -> None:
    pa, pt = p.as_array(), p.as_tuple()
    close(_core.theta_d(pa, flat), sm.theta_d(pt, flat), 1e-12)
    close(_core.theta_d(pa, flat), ref.theta_d(p, flat), 1e-12)
    close(_core.extension_inverse(pa, flat), sm.extension_inverse(pt, flat), 1e-12)
    close(_core.extension_inverse(pa, flat), ref.extension_inverse(p, flat), 1e-12)
    ff = _core.feedforward(pa, flat[None])[0]
    close(ff, sm.feedforward(pt, flat), 1e-12)
    close(ff, ref.feedforward(p, flat), 1e-12)
    x = np.concatenate([q, qd])
    close(_core.flat_from_state(pa, x, ext), sm.flat_from_state(pt, x, ext), 1e-12)
    close(_core.flat_from_state(pa, x, ext), ref.flat_from_state(p, x, ext), 1e-12)


@given(plans(), st.lists(finite(-1.0, 5.0), min_size=1, max_size=20))
def test_plan_evaluation_in_rust_matches_python(traj: ppr_rs.Trajectory, ts: list[float]) -> None:
    t = np.array([*ts, traj.t0, traj.t1, traj.t0 - 1.0, traj.t1 + 1.0])
    rust = _core.trajectory_eval(traj.breaks, traj.coeffs, traj.start, traj.goal, t)
    close(rust, traj.eval(t, order=4), 1e-12)


# --------------------------------------------------------------------------- control laws


@st.composite
def pbc_controllers(draw: st.DrawFn) -> ppr_rs.PassivityController:
    return ppr_rs.PassivityController(
        draw(robot_params()),
        draw(plans()),
        lam=draw(vec(4, 0.1, 5.0)),
        kv=draw(vec(3, 0.0, 20.0)),
    )


@st.composite
def flatness_controllers(draw: st.DrawFn) -> ppr_rs.FlatnessController:
    poles = -np.array([draw(vec(4, 0.5, 4.0)) for _ in range(3)])
    if draw(st.booleans()):
        # A complex-conjugate pair in each row.
        poles = poles.astype(complex)
        im = draw(finite(0.1, 2.0))
        poles[:, 0] = poles[:, 1] + 1j * im
        poles[:, 1] = np.conj(poles[:, 0])
    return ppr_rs.FlatnessController(
        draw(robot_params()),
        draw(plans()),
        poles=poles,
        extension0=draw(vec(4, -1.0, 1.0)),
    )


@given(pbc_controllers(), finite(-1.0, 5.0), q_states(), rates())
def test_pbc_law_matches_reference_and_sympy(
    ctrl: ppr_rs.PassivityController, t: float, q: FloatArray, qd: FloatArray
) -> None:
    x = np.concatenate([q, qd])
    u, ext_dot, q_ref = core_controller(ctrl).control(t, x)
    u_ref, q_ref_ref = ref.pbc_control(ctrl, t, x)
    close(u, u_ref, 1e-12)
    close(q_ref, q_ref_ref, 1e-12)
    assert np.all(ext_dot == 0.0)
    # Against the symbolic (3.2), its 4th component included.
    qd_, qdd_, qddd_ = ref.desired_q(ctrl.params, ctrl.traj.eval(t, 4))
    sym = sm.pbc_law(ctrl.params.as_tuple(), ctrl.lam, ctrl.kv, q, qd, qd_, qdd_, qddd_)
    big_q, _s = core_controller(ctrl).pbc_full_law(t, q, qd)
    close(big_q, sym, 1e-12)


@given(flatness_controllers(), finite(-1.0, 5.0), q_states(), rates(), vec(4, -3.0, 3.0))
def test_flatness_law_matches_reference_and_linearises(
    ctrl: ppr_rs.FlatnessController, t: float, q: FloatArray, qd: FloatArray, ext: FloatArray
) -> None:
    z = np.concatenate([q, qd, ext])
    u, ext_dot, q_ref = core_controller(ctrl).control(t, z)
    u_r, ext_dot_r, q_ref_r = ref.flatness_control(ctrl, t, np.concatenate([q, qd]), ext)
    close(u, u_r, 1e-12)
    close(ext_dot, ext_dot_r, 1e-12)
    close(q_ref, q_ref_r, 1e-12)
    # The law makes the flat outputs' 4th derivatives (from the Lagrangian) equal to v.
    p = ctrl.params.as_tuple()
    y = sm.flat_from_state(p, np.concatenate([q, qd]), ext)
    star = ctrl.traj.eval(t, 4)
    v = star[4] - sum(ctrl.beta[:, k] * (y[k] - star[k]) for k in range(4))
    y4 = sm.flat_fourth_from_state(p, np.concatenate([q, qd]), ext, ext_dot[1], ext_dot[3], u[2])
    close(y4, v, 1e-9)


@given(
    st.one_of(pbc_controllers(), flatness_controllers()),
    st.one_of(st.none(), robot_params()),
    finite(-1.0, 5.0),
    q_states(),
    rates(),
    vec(4, -2.0, 2.0),
    finite(1e-4, 0.05),
)
def test_one_rk4_step_matches_reference(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController,
    plant: ppr_rs.RobotParams | None,
    t: float,
    q: FloatArray,
    qd: FloatArray,
    ext: FloatArray,
    dt: float,
) -> None:
    plant_p = ctrl.params if plant is None else plant
    z = np.concatenate([q, qd] if ctrl.kind == "pbc" else [q, qd, ext])
    rust = core_controller(ctrl).rk4_step(plant_p.as_array(), t, z, dt)
    close(rust, ref.rk4_step(ctrl, plant_p, t, z, dt), 1e-12)


# --------------------------------------------------------------------------- closed loops


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[object, ...]:
    ctrl = draw(st.one_of(pbc_controllers(), flatness_controllers()))
    start = ctrl.traj.eval(0.0, 0)[0]
    x0 = np.concatenate([start[[0, 1, 2, 2]] + draw(vec(4, -0.2, 0.2)), draw(vec(4, -0.5, 0.5))])
    plant = None
    if draw(st.booleans()):
        scale = draw(vec(5, 0.7, 1.3))
        plant = ppr_rs.RobotParams.from_array(ctrl.params.as_array() * scale)
    return ctrl, x0, plant


@settings(max_examples=12)
@given(scenarios())
def test_two_second_closed_loops_match_reference(scenario: tuple[object, ...]) -> None:
    ctrl, x0, plant = scenario
    kwargs = {"x0": x0, "t_final": 2.0, "dt": 5e-3, "plant": plant, "state_bound": 1e3}
    rust = ppr_rs.simulate(ctrl, **kwargs)  # type: ignore[arg-type]
    py = ref.simulate(ctrl, **kwargs)  # type: ignore[arg-type]
    assert rust.status == py.status
    assert rust.t_diverged == py.t_diverged
    np.testing.assert_array_equal(rust.t, py.t)
    for name in ("q", "qdot", "u", "q_ref"):
        close(getattr(rust, name), getattr(py, name), 1e-9)
    if rust.extension is not None:
        assert py.extension is not None
        close(rust.extension, py.extension, 1e-9)


@st.composite
def disturbances(draw: st.DrawFn) -> ppr_rs.Disturbance:
    return ppr_rs.Disturbance(
        constant=draw(vec(3, -0.3, 0.3)),
        step=draw(vec(3, -0.5, 0.5)),
        step_time=draw(vec(3, 0.0, 2.0)),
        sin_amp=draw(vec(3, 0.0, 0.3)),
        sin_freq=draw(vec(3, 0.0, 10.0)),
        sin_phase=draw(vec(3, -3.0, 3.0)),
    )


@settings(max_examples=8)
@given(scenarios(), disturbances())
def test_disturbed_closed_loops_match_reference(
    scenario: tuple[object, ...], dist: ppr_rs.Disturbance
) -> None:
    ctrl, x0, plant = scenario
    kwargs = {"x0": x0, "t_final": 2.0, "dt": 5e-3, "plant": plant, "state_bound": 1e3}
    rust = ppr_rs.simulate(ctrl, disturbance=dist, **kwargs)  # type: ignore[arg-type]
    py = ref.simulate(ctrl, disturbance=dist, **kwargs)  # type: ignore[arg-type]
    assert rust.status == py.status
    for name in ("q", "qdot", "u"):
        close(getattr(rust, name), getattr(py, name), 1e-9)
    # The disturbance really acted: the undisturbed run differs.
    calm = ppr_rs.simulate(ctrl, **kwargs)  # type: ignore[arg-type]
    if dist.active and rust.status == "ok" and calm.status == "ok":
        assert not np.array_equal(calm.q, rust.q)


@given(
    st.one_of(pbc_controllers(), flatness_controllers()),
    finite(-1.0, 5.0),
    q_states(),
    rates(),
    vec(4, -2.0, 2.0),
    disturbances(),
)
def test_disturbed_rk4_step_matches_reference(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController,
    t: float,
    q: FloatArray,
    qd: FloatArray,
    ext: FloatArray,
    dist: ppr_rs.Disturbance,
) -> None:
    z = np.concatenate([q, qd] if ctrl.kind == "pbc" else [q, qd, ext])
    p = ctrl.params
    rust = core_controller(ctrl).rk4_step(p.as_array(), t, z, 1e-2, dist.as_array())
    close(rust, ref.rk4_step(ctrl, p, t, z, 1e-2, dist), 1e-12)
