"""ppr_rs.tune: known optima, the first trial, common random numbers, resumption, Pareto sets
and bad input."""

from __future__ import annotations

import itertools
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

import ppr_rs  # noqa: E402
from ppr_rs import metrics, tune  # noqa: E402
from ppr_rs._tune_objectives import statistic  # noqa: E402
from ppr_rs.monte_carlo import relative_ranges  # noqa: E402
from ppr_rs.scenario import paper_scenario  # noqa: E402

CTRLS = paper_scenario().build_controllers()
PBC = CTRLS["pbc"]
FLAT = CTRLS["flatness"]
# A short manoeuvre keeps the tests quick: the plan moves from 10 to 30 s, so 14 s sees it start.
SHORT = {"t_final": 14.0, "dt": 2e-3}


def _params(study: Any) -> list[dict[str, float]]:
    return [t.params for t in study.trials]


def test_known_boundary_optimum_faster_poles_track_better() -> None:
    # Premise: on this range the rms error falls as the (common) pole moves left.
    rms = [
        ppr_rs.monte_carlo(FLAT.replace(poles=[-p] * 4), n=1, progress=False).metrics["rms_error"][
            0
        ]
        for p in (0.5, 1.0, 2.0, 3.0)
    ]
    assert all(a > b for a, b in itertools.pairwise(rms))
    res = tune.tune(FLAT, n_trials=56, space={"p": (0.5, 3.0)}, seed=1)
    corner = ppr_rs.monte_carlo(FLAT.replace(poles=[-3.0] * 4), n=1, progress=False)
    best = res.values["rms_error"]
    assert best >= corner.metrics["rms_error"][0] * (1 - 1e-9)  # nothing beats the corner
    assert best <= corner.metrics["rms_error"][0] * 1.05  # and the search gets close to it
    assert np.all(-res.gains["poles"].real >= 2.4)


def test_first_trial_is_the_controllers_own_gains() -> None:
    ctrl = PBC.replace(lam=[0.7, 0.8, 0.9, 1.1], kv=[5.0, 6.0, 1.5])
    res = tune.tune(ctrl, n_trials=9, **SHORT)
    first = res.study.trials[0]
    assert first.params == {
        "lam0": 0.7,
        "lam1": 0.8,
        "lam2": 0.9,
        "lam3": 1.1,
        "kv0": 5.0,
        "kv1": 6.0,
        "kv2": 1.5,
    }
    assert res.base["trial"] == 0 and res.base["controller"] == ctrl
    mc = ppr_rs.monte_carlo(ctrl, n=1, progress=False, **SHORT)
    assert res.base["values"]["rms_error"] == mc.metrics["rms_error"][0]
    assert res.values["rms_error"] <= res.base["values"]["rms_error"]


def test_base_gains_outside_the_default_range_widen_it() -> None:
    ctrl = PBC.replace(kv=[500.0, 10.0, 2.0])
    res = tune.tune(ctrl, n_trials=2, **SHORT)
    assert res.study.trials[0].params["kv0"] == 500.0


@pytest.mark.parametrize("ctrl", [PBC, FLAT], ids=["pbc", "flatness"])
def test_best_values_equal_a_fresh_monte_carlo_of_the_best_controller(ctrl: Any) -> None:
    plant = relative_ranges(ctrl.params, 0.2)
    objs = ("p95:rms_error", "max:effort_l2")
    res = tune.tune(ctrl, objectives=objs, n_trials=20, samples=3, plant=plant, seed=4, **SHORT)
    for entry in res.pareto:
        mc = ppr_rs.monte_carlo(
            entry["controller"], n=3, seed=4, plant=plant, progress=False, **SHORT
        )
        assert entry["values"]["p95:rms_error"] == statistic(mc.metrics["rms_error"], "p95")
        assert entry["values"]["max:effort_l2"] == float(np.max(mc.metrics["effort_l2"]))


def test_nominal_best_equals_simulate() -> None:
    res = tune.tune(PBC, objectives=("effort_l2",), n_trials=10, **SHORT)
    r = ppr_rs.simulate(res.controller, **SHORT)
    assert res.values["effort_l2"] == pytest.approx(metrics.compute(r)["effort_l2"], rel=1e-12)


def test_sampled_data_with_noise_uses_each_samples_own_stream() -> None:
    sensor = ppr_rs.Sensor(noise_q=(1e-3, 1e-3, 1e-3, 1e-3))
    kw = dict(SHORT, control_rate=100.0, sensor=sensor)
    res = tune.tune(PBC, n_trials=10, samples=2, plant={"M": (4.0, 6.0)}, seed=2, **kw)
    mc = ppr_rs.monte_carlo(
        res.controller, n=2, seed=2, plant={"M": (4.0, 6.0)}, progress=False, **kw
    )
    assert res.values["rms_error"] == float(np.mean(mc.metrics["rms_error"]))


def test_same_seed_same_trials_other_seed_other_trials() -> None:
    a = tune.tune(PBC, objectives=("rms_error", "effort_l2"), n_trials=20, seed=3, **SHORT)
    b = tune.tune(PBC, objectives=("rms_error", "effort_l2"), n_trials=20, seed=3, **SHORT)
    c = tune.tune(PBC, objectives=("rms_error", "effort_l2"), n_trials=20, seed=5, **SHORT)
    assert _params(a.study) == _params(b.study)
    assert [t.values for t in a.study.trials] == [t.values for t in b.study.trials]
    assert _params(a.study)[1:] != _params(c.study)[1:]


def test_sqlite_study_resumes_and_reloads(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'tune.db'}"
    first = tune.tune(PBC, n_trials=10, storage=url, study_name="s", **SHORT)
    stored = optuna.load_study(study_name="s", storage=url)
    assert len(stored.trials) == 10
    assert stored.best_value == first.values["rms_error"]
    before = _params(stored)
    again = tune.tune(PBC, n_trials=18, storage=url, study_name="s", **SHORT)
    assert again.n_trials == 18
    assert _params(again.study)[:10] == before
    assert again.values["rms_error"] <= first.values["rms_error"]
    assert sum(bool(t.user_attrs.get("base")) for t in again.study.trials) == 1
    done = tune.tune(PBC, n_trials=18, storage=url, study_name="s", threads=1, **SHORT)
    assert done.n_trials == 18  # nothing missing: nothing run (the thread count changes no score)
    with pytest.raises(ValueError, match="other settings"):
        tune.tune(PBC, objectives=("effort_l2",), n_trials=4, storage=url, study_name="s", **SHORT)


def _dominates(a: list[float], b: list[float]) -> bool:
    return all(x <= y for x, y in zip(a, b, strict=True)) and a != b


def test_pareto_points_are_non_dominated_and_feasible() -> None:
    keys = ("effort_l2", "rms_error")
    res = tune.tune(
        FLAT, objectives=keys, n_trials=32, constraints={"max:effort_peak": 2.0}, **SHORT
    )
    assert res.pareto
    feasible = [t for t in res.trials if t["feasible"]]
    assert len(feasible) < len(res.trials)  # the bound binds: some trials break it
    for p in res.pareto:
        assert p["feasible"] and p["constraints"][0] <= 0.0
        v = [p["values"][k] for k in keys]
        assert not any(_dominates([t["values"][k] for k in keys], v) for t in feasible)
        mc = ppr_rs.monte_carlo(p["controller"], n=1, progress=False, **SHORT)
        assert mc.metrics["effort_peak"][0] <= 2.0
    firsts = [p["values"]["effort_l2"] for p in res.pareto]
    assert firsts == sorted(firsts)
    assert res.controller == res.pareto[0]["controller"]


def test_ctrl_c_keeps_the_trials_done(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    real = tune.monte_carlo

    def flaky(*args: Any, **kwargs: Any) -> Any:
        calls["n"] += 1
        if calls["n"] == 3:  # the base, one population, then Ctrl-C
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tune, "monte_carlo", flaky)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = tune.tune(PBC, n_trials=40, population=4, **SHORT)
    assert res.interrupted and res.n_trials == 4
    assert any("interrupted" in str(x.message) for x in w)
    states = [t.state for t in res.study.trials]
    assert states.count(optuna.trial.TrialState.FAIL) == 4


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"space": {"lam": (2.0, 1.0)}}, ValueError, "empty or inverted"),
        ({"space": {"lam0": (1.0, 1.0)}}, ValueError, "empty or inverted"),
        ({"space": {"kv": (0.0, 1.0)}}, ValueError, "low > 0"),
        ({"space": {"kv": (1.0, float("inf"))}}, ValueError, "finite"),
        ({"space": {"gamma": (1.0, 2.0)}}, ValueError, "unknown name 'gamma'"),
        ({"space": {"lam": 3.0}}, TypeError, "space\\['lam'\\]"),
        ({"space": {"poles": "real"}}, ValueError, "FlatnessController"),
        ({"objectives": ("rms_eror",)}, ValueError, "unknown metric 'rms_eror'"),
        ({"objectives": ("p90:rms_error",)}, ValueError, "unknown statistic prefix 'p90'"),
        ({"objectives": ()}, ValueError, "objectives"),
        ({"objectives": ("rms_error", "mean:rms_error")}, ValueError, "twice"),
        ({"constraints": {"p95:nope": 1.0}}, ValueError, "unknown metric 'nope'"),
        ({"constraints": {"effort_peak": "x"}}, TypeError, "constraints"),
        ({"constraints": [("effort_peak", 1.0)]}, TypeError, "constraints"),
        ({"storage": "nosuchdb://x"}, ValueError, "storage"),
        ({"storage": 3}, TypeError, "storage"),
        ({"n_trials": 0}, ValueError, "n_trials"),
        ({"samples": -1}, ValueError, "samples"),
        ({"samples": 1.5}, TypeError, "samples"),
        ({"plant": {"M": (4.0, 6.0)}}, ValueError, "plant: samples=0"),
        ({"record_every": 5}, TypeError, "record_every"),
        ({"population": 0}, ValueError, "population"),
    ],
)
def test_bad_input_is_named(kwargs: dict[str, Any], exc: type, match: str) -> None:
    with pytest.raises(exc, match=match):
        tune.tune(PBC, n_trials=kwargs.pop("n_trials", 2), **kwargs, **SHORT)


def test_bad_storage_path_is_a_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="storage: cannot open"):
        tune.tune(PBC, n_trials=2, storage=f"sqlite:///{tmp_path}/no/such/dir/t.db", **SHORT)


def test_infeasible_constraints_say_so() -> None:
    with pytest.raises(tune.TuneInfeasible, match="no trial of 6 met the constraints") as ei:
        tune.tune(PBC, n_trials=6, constraints={"effort_l2": 1e-6}, **SHORT)
    assert len(ei.value.study.trials) == 6


def test_flatness_space_needs_poles_of_its_form() -> None:
    odd = FLAT.replace(poles=[-1.0, -2.0, -3.0, -4.0])
    with pytest.raises(ValueError, match="multiplicity"):
        tune.tune(odd, n_trials=2, **SHORT)
    pair = FLAT.replace(poles=[-1 + 1j, -1 - 1j, -1 + 1j, -1 - 1j])
    res = tune.tune(pair, n_trials=3, space={"poles": "pair"}, **SHORT)
    p = res.study.trials[0].params
    assert p["wn_xB"] == pytest.approx(np.sqrt(2.0)) and p["zeta_xB"] == pytest.approx(
        1 / np.sqrt(2.0)
    )


def test_wrong_controller_type() -> None:
    with pytest.raises(TypeError, match="ctrl"):
        tune.tune("pbc", n_trials=2)  # type: ignore[arg-type]
