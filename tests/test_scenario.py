"""Scenario files: schema, validation with one-line messages naming the key, round trips."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import ppr_rs
from ppr_rs import _core
from ppr_rs.scenario import (
    STATE_NAMES,
    FlatnessSpec,
    PassivitySpec,
    Scenario,
    ScenarioError,
    WaypointsPlan,
    load_scenario,
    matched_state,
    paper_scenario,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))

MINIMAL = """
[plan]
kind = "rest_to_rest"
start = [0.5, 0.5, 0.7853981633974483]
goal = [1.5, 1.5, 0.7853981633974483]
t0 = 10.0
t1 = 30.0

[controllers.pbc]
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_examples_exist() -> None:
    names = {p.stem for p in EXAMPLES}
    assert {"paper", "turning_arm", "waypoint_tour"} <= names


def test_paper_file_is_the_paper_scenario() -> None:
    assert load_scenario(ROOT / "examples" / "paper.toml") == paper_scenario()


def test_paper_scenario_uses_the_api_defaults() -> None:
    s = paper_scenario()
    assert s.params == ppr_rs.RobotParams()
    assert s.plant is None
    assert s.x0 == ppr_rs.PAPER_X0
    assert (s.t_final, s.dt, s.record_every) == (40.0, 1e-3, 1)
    traj = s.trajectory()
    ref = ppr_rs.plan.rest_to_rest()
    np.testing.assert_array_equal(traj.breaks, ref.breaks)
    np.testing.assert_array_equal(traj.coeffs, ref.coeffs)
    ctrls = s.build_controllers()
    pbc = ppr_rs.PassivityController(ppr_rs.RobotParams(), ref)
    flat = ppr_rs.FlatnessController(ppr_rs.RobotParams(), ref)
    np.testing.assert_array_equal(ctrls["pbc"].gains(), pbc.gains())
    np.testing.assert_array_equal(ctrls["flatness"].gains(), flat.gains())


def test_paper_run_equals_direct_api_calls() -> None:
    results = paper_scenario().run()
    p, traj = ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest()
    for label, ctl in (
        ("pbc", ppr_rs.PassivityController(p, traj)),
        ("flatness", ppr_rs.FlatnessController(p, traj)),
    ):
        direct = ppr_rs.simulate(ctl)
        got = results[label]
        np.testing.assert_array_equal(got.q, direct.q)
        np.testing.assert_array_equal(got.u, direct.u)
        np.testing.assert_array_equal(got.q_ref, direct.q_ref)
        assert got.meta["controller"] == label
        assert Scenario.from_dict(got.meta["scenario"]) == paper_scenario()


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_examples_load_and_round_trip(path: Path) -> None:
    s = load_scenario(path)
    assert s.source == str(path)
    again = Scenario.from_dict(s.to_dict())
    assert again == s
    assert len(s.controllers) >= 1


def test_turning_arm_moves_theta2_and_tour_has_waypoints() -> None:
    arm = load_scenario(ROOT / "examples" / "turning_arm.toml")
    assert arm.plan.kind == "rest_to_rest"
    assert arm.plan.start[2] != arm.plan.goal[2]  # type: ignore[union-attr]
    tour = load_scenario(ROOT / "examples" / "waypoint_tour.toml")
    assert isinstance(tour.plan, WaypointsPlan)
    assert len(tour.plan.points) >= 3


def test_minimal_file_takes_the_defaults(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, MINIMAL))
    assert s.name == "s"  # the file stem
    assert s.controllers == (PassivitySpec(),)
    assert s.x0 == ppr_rs.PAPER_X0
    assert s.params == ppr_rs.RobotParams()


def test_plant_overrides_only_named_fields(tmp_path: Path) -> None:
    text = MINIMAL + "\n[params]\nM = 6.0\n\n[plant]\nK = 1.5\n"
    s = load_scenario(_write(tmp_path, text))
    assert s.params == ppr_rs.RobotParams(M=6.0)
    assert s.plant == ppr_rs.RobotParams(M=6.0, K=1.5)
    res = s.run()["pbc"]
    assert res.meta["plant"] == ppr_rs.RobotParams(M=6.0, K=1.5)
    assert s.to_dict()["plant"] == {"K": 1.5}


def test_x0_table_and_matched(tmp_path: Path) -> None:
    # A partial table: the names not given keep the paper's initial state PAPER_X0.
    s = load_scenario(_write(tmp_path, "x0 = { xB = 0.3, theta2_dot = 0.2 }\n" + MINIMAL))
    assert ppr_rs.PAPER_X0 == (0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0)
    assert s.x0 == (0.3, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.2)
    empty = load_scenario(_write(tmp_path, "x0 = {}\n" + MINIMAL))
    assert empty.x0 == ppr_rs.PAPER_X0
    every = dict(zip(STATE_NAMES, (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8), strict=True))
    full = load_scenario(
        _write(
            tmp_path, "x0 = {" + ", ".join(f"{k} = {v}" for k, v in every.items()) + "}\n" + MINIMAL
        )
    )
    assert full.x0 == tuple(every.values())
    with pytest.raises(ScenarioError, match="unknown key") as info:
        load_scenario(_write(tmp_path, "x0 = { xBdot = 0.1 }\n" + MINIMAL))
    assert info.value.key == "x0.xBdot"
    m = load_scenario(_write(tmp_path, 'x0 = "matched"\n' + MINIMAL))
    np.testing.assert_allclose(
        m.initial_state(), [0.5, 0.5, math.pi / 4, math.pi / 4, 0, 0, 0, 0], atol=1e-15
    )


def test_disturbance_and_limits(tmp_path: Path) -> None:
    text = MINIMAL + (
        "\n[disturbance]\nstep = [0.1, 0.0, 0.0]\nstep_time = 5.0\nsin_amp = 0.01\n"
        "\n[limits]\nF1 = 0.01\nT = 1.0\n"
    )
    s = load_scenario(_write(tmp_path, text))
    assert s.disturbance == ppr_rs.Disturbance(step=(0.1, 0.0, 0.0), step_time=5.0, sin_amp=0.01)
    assert s.limits is not None
    peaks = s.feedforward().peaks()
    assert s.limits.check(peaks) == {"F1": peaks["F1"] > 0.01, "T": peaks["T"] > 1.0}
    undisturbed = dataclasses.replace(s, disturbance=None).run()["pbc"]
    disturbed = s.run()["pbc"]
    assert not np.array_equal(disturbed.q, undisturbed.q)


def test_complex_poles_and_beta_rows(tmp_path: Path) -> None:
    text = MINIMAL.replace("[controllers.pbc]", "") + (
        '[controllers.fast]\nkind = "flatness"\npoles = ["-1+1j", "-1-1j", -3, -3]\n'
        '[controllers.rows]\nkind = "flatness"\n'
        "beta = [[16, 32, 24, 8], [1, 4, 6, 4], [81, 108, 54, 12]]\n"
    )
    s = load_scenario(_write(tmp_path, text))
    assert [c.kind for c in s.controllers] == ["flatness", "flatness"]
    ctrls = s.build_controllers()
    want = ppr_rs.beta_from_poles([-1 + 1j, -1 - 1j, -3, -3])
    np.testing.assert_allclose(ctrls["fast"].beta, np.tile(want, (3, 1)))  # type: ignore[union-attr]
    np.testing.assert_array_equal(
        ctrls["rows"].beta,  # type: ignore[union-attr]
        [[16, 32, 24, 8], [1, 4, 6, 4], [81, 108, 54, 12]],
    )
    assert Scenario.from_dict(s.to_dict()) == s
    assert isinstance(s.controllers[0], FlatnessSpec)


# ---------------------------------------------------------------------- bad files
BAD: list[tuple[str, str, str]] = [
    # (id, document, key named in the error)
    ("missing_goal", MINIMAL.replace("goal = [1.5, 1.5, 0.7853981633974483]\n", ""), "plan.goal"),
    ("missing_plan", "[controllers.pbc]\n", "plan"),
    ("missing_controllers", MINIMAL.replace("[controllers.pbc]", ""), "controllers"),
    ("wrong_type_dt", 'dt = "fast"\n' + MINIMAL, "dt"),
    ("bool_as_number", "t_final = true\n" + MINIMAL, "t_final"),
    ("unknown_top_key", "tfinal = 40.0\n" + MINIMAL, "tfinal"),
    ("unknown_param", MINIMAL + "\n[params]\nmass = 5.0\n", "params.mass"),
    ("unknown_gain", MINIMAL + "kp = [1, 2, 3]\n", "controllers.pbc.kp"),
    ("non_finite_dt", "dt = inf\n" + MINIMAL, "dt"),
    ("nan_in_x0", "x0 = [0.4, nan, 0.6, 0.6, 0, 0, 0, 0]\n" + MINIMAL, "x0[1]"),
    ("negative_mass", MINIMAL + "\n[params]\nM = -1.0\n", "params.M"),
    ("zero_plant_spring", MINIMAL + "\n[plant]\nK = 0.0\n", "plant.K"),
    ("x0_length", "x0 = [0.4, 0.4]\n" + MINIMAL, "x0"),
    ("x0_unknown_name", "x0 = { xb = 0.4 }\n" + MINIMAL, "x0.xb"),
    ("x0_bad_string", 'x0 = "paper"\n' + MINIMAL, "x0"),
    ("plan_kind", MINIMAL.replace('"rest_to_rest"', '"spline"'), "plan.kind"),
    ("t1_before_t0", MINIMAL.replace("t1 = 30.0", "t1 = 5.0"), "plan.t1"),
    ("negative_lam", MINIMAL + "lam = [1, 1, -1, 1]\n", "controllers.pbc.lam[2]"),
    ("negative_kv", MINIMAL + "kv = [10, -10, 2]\n", "controllers.pbc.kv[1]"),
    (
        "unstable_poles",
        MINIMAL + "[controllers.flatness]\npoles = [-2, -2, -2, 1]\n",
        "controllers.flatness.poles",
    ),
    (
        "poles_and_beta",
        MINIMAL + "[controllers.flatness]\npoles = [-2, -2, -2, -2]\nbeta = [16, 32, 24, 8]\n",
        "controllers.flatness.beta",
    ),
    ("unknown_kind", MINIMAL + '[controllers.mine]\nkind = "lqr"\n', "controllers.mine.kind"),
    ("kind_required", MINIMAL + "[controllers.mine]\n", "controllers.mine.kind"),
    ("reserved_label", MINIMAL + '[controllers.claims]\nkind = "pbc"\n', "controllers.claims"),
    ("disturbance_field", MINIMAL + "\n[disturbance]\nramp = 1.0\n", "disturbance.ramp"),
    ("limit_negative", MINIMAL + "\n[limits]\nT = -1.0\n", "limits.T"),
    ("record_every_zero", "record_every = 0\n" + MINIMAL, "record_every"),
    (
        "waypoint_times",
        MINIMAL.replace(
            'kind = "rest_to_rest"\nstart = [0.5, 0.5, 0.7853981633974483]\n'
            "goal = [1.5, 1.5, 0.7853981633974483]\nt0 = 10.0\nt1 = 30.0",
            'kind = "waypoints"\npoints = [[0, 0, 0], [1, 0, 0], [1, 1, 0]]\ntimes = [0, 5, 5]',
        ),
        "plan.times[2]",
    ),
]


@pytest.mark.parametrize(("doc", "key"), [(d, k) for _, d, k in BAD], ids=[i for i, _, _ in BAD])
def test_bad_documents_name_the_key(tmp_path: Path, doc: str, key: str) -> None:
    path = _write(tmp_path, doc)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.key == key
    msg = str(err)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}: ")
    assert isinstance(err, ValueError)
    # The process stays usable: a good document still loads afterwards.
    assert load_scenario(_write(tmp_path, MINIMAL, "good.toml")).labels == ("pbc",)


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="invalid TOML") as info:
        load_scenario(_write(tmp_path, "dt = = 1\n"))
    assert "\n" not in str(info.value)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "absent.toml")


def test_from_dict_rejects_non_table() -> None:
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict({"plan": [1, 2]})
    assert info.value.key == "plan"


# ---------------------------------------------------------------------- matched state
@pytest.mark.parametrize("t", [0.0, 12.5, 17.0, 24.0, 31.0])
def test_matched_state_theta_agrees_with_core(t: float) -> None:
    params = ppr_rs.RobotParams(M=4.0, m=0.7, l=0.5, I=0.3, K=1.7)
    traj = ppr_rs.plan.rest_to_rest(start=(0.1, -0.2, 0.3), goal=(1.2, 0.9, 1.4))
    x = matched_state(traj, params, t)
    d = traj.eval(t, order=4)
    theta = np.asarray(_core.theta_d(params.as_array(), np.ascontiguousarray(d)))
    np.testing.assert_allclose(x[[0, 1, 3]], d[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(x[[4, 5, 7]], d[1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(x[2], theta[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x[6], theta[1], rtol=1e-10, atol=1e-12)


def test_matched_start_tracks_exactly(tmp_path: Path) -> None:
    # The plan is in mid-motion at t = 0 (t0 < 0), so the matched state has non-zero rates,
    # theta_dot included; the PBC from this state stays on the plan up to integration error.
    text = 'x0 = "matched"\nt_final = 25.0\n' + MINIMAL.replace(
        "goal = [1.5, 1.5, 0.7853981633974483]", "goal = [1.0, 1.2, 1.5]"
    ).replace("t0 = 10.0", "t0 = -5.0").replace("t1 = 30.0", "t1 = 15.0")
    s = load_scenario(_write(tmp_path, text))
    x0 = s.initial_state()
    assert np.all(np.abs(x0[4:]) > 1e-3)
    res = s.run()["pbc"]
    assert res.ok
    assert float(np.max(np.abs(res.q - res.q_ref))) < 1e-8
    # A start off the plan is visibly not tracked exactly: the check can fail.
    off = dataclasses.replace(
        s, x0=tuple(float(v) for v in x0 + np.array([0, 0, 0, 0, 0, 0, 0.01, 0]))
    )
    assert float(np.max(np.abs(off.run()["pbc"].flat_error))) > 1e-5


# ---------------------------------------------------------------------- the paper's scenario
def test_is_paper_recognises_the_paper_settings_only(tmp_path: Path) -> None:
    paper = paper_scenario()
    assert paper.is_paper()
    assert load_scenario(ROOT / "examples" / "paper.toml").is_paper()
    # What does not change a run does not matter: name, labels, order, limits, a single one of
    # the two controllers, an explicit plant equal to the model, beta instead of the poles.
    text = (ROOT / "examples" / "paper.toml").read_text(encoding="utf-8")
    same = [
        text.replace('name = "paper"', 'name = "mine"'),
        text.replace("[controllers.pbc]", '[controllers.passive]\nkind = "pbc"'),
        text + "\n[limits]\nF1 = 1.0\n",
        text + "\n[plant]\nM = 5.0\n",
        text.replace("poles = [-2.0, -2.0, -2.0, -2.0]", "beta = [16.0, 32.0, 24.0, 8.0]"),
    ]
    for i, t in enumerate(same):
        assert load_scenario(_write(tmp_path, t, f"same{i}.toml")).is_paper(), i
    assert dataclasses.replace(paper, controllers=paper.controllers[::-1]).is_paper()
    assert dataclasses.replace(paper, controllers=paper.controllers[:1]).is_paper()
    # Anything that changes a run makes it a different scenario.
    different = [
        text.replace("t_final = 40.0", "t_final = 41.0"),
        text.replace("dt = 1e-3", "dt = 2e-3"),
        text.replace("x0 = [0.4,", "x0 = [0.41,"),
        text.replace("K = 2.0", "K = 2.5"),
        text + "\n[plant]\nM = 5.5\n",
        text.replace("t1 = 30.0", "t1 = 31.0"),
        text.replace("kv = [10.0, 10.0, 2.0]", "kv = [10.0, 10.0, 3.0]"),
        text.replace("poles = [-2.0, -2.0, -2.0, -2.0]", "poles = [-2.0, -2.0, -2.0, -3.0]"),
        text + "\n[disturbance]\nconstant = 0.01\n",
        text.replace("dt = 1e-3", "dt = 1e-3\nrecord_every = 2"),
        text + '\n[controllers.pbc2]\nkind = "pbc"\n',
    ]
    for i, t in enumerate(different):
        assert not load_scenario(_write(tmp_path, t, f"diff{i}.toml")).is_paper(), i
    for path in EXAMPLES:
        assert load_scenario(path).is_paper() == (path.stem == "paper"), path.stem


# ---------------------------------------------------------------------- pathological files
PATHOLOGICAL = {
    "deep_array": ("x0 = " + "[" * 5000 + "]" * 5000 + "\n", "", "nested too deeply"),
    "deep_inline": ("x0 = " + "{a=" * 3000 + "1" + "}" * 3000 + "\n", "", "nested too deeply"),
    "huge_int": ("t_final = 1" + "0" * 400 + "\n" + MINIMAL, "t_final", "too large"),
    "huge_int_param": ("[params]\nM = 1" + "0" * 400 + "\n" + MINIMAL, "params.M", "too large"),
    "huge_record_every": ("record_every = 1" + "0" * 400 + "\n" + MINIMAL, "record_every", ""),
    "huge_float": ("dt = 1e400\n" + MINIMAL, "dt", "finite"),
    "huge_poles": (
        MINIMAL + "[controllers.flatness]\npoles = [-1e300, -1e300, -1e300, -1e300]\n",
        "controllers.flatness.poles",
        "overflow",
    ),
    "zero_pole": (
        MINIMAL + "[controllers.flatness]\npoles = [0, -2, -2, -2]\n",
        "controllers.flatness.poles",
        "negative real part",
    ),
}


@pytest.mark.parametrize("case", sorted(PATHOLOGICAL))
def test_pathological_documents_are_scenario_errors(tmp_path: Path, case: str) -> None:
    text, key, words = PATHOLOGICAL[case]
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert info.value.key == key and "\n" not in msg and len(msg) < 400, msg
    assert msg.startswith(f"{path}: ") and words in msg


def test_unreadable_inputs_are_scenario_errors(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)
    binary = tmp_path / "b.toml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ScenarioError, match="not a text file"):
        load_scenario(binary)
    latin = tmp_path / "l.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match="not UTF-8"):
        load_scenario(latin)
