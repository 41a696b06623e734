"""SimResult persistence (.npz with a JSON header) and the pandas view."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import ppr_rs
from ppr_rs.result import COLUMN_UNITS, SimResult
from ppr_rs.scenario import paper_scenario


@pytest.fixture(scope="module")
def runs() -> dict[str, SimResult]:
    return paper_scenario().run()


@pytest.mark.parametrize("label", ["pbc", "flatness"])
def test_save_load_round_trip(tmp_path: Path, runs: dict[str, SimResult], label: str) -> None:
    res = runs[label]
    path = res.save(tmp_path / f"{label}.npz")
    assert path.exists()
    back = SimResult.load(path)
    assert back == res
    assert back is not res
    for name in ("t", "q", "qdot", "u", "q_ref"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
        assert getattr(back, name).dtype == np.float64
    assert (back.extension is None) == (res.extension is None)
    assert back.meta["plant"] == ppr_rs.RobotParams()
    assert back.meta["scenario"] == res.meta["scenario"]
    assert back.dt == res.dt and back.record_every == res.record_every


def test_equality_detects_differences(runs: dict[str, SimResult]) -> None:
    res = runs["pbc"]
    copy = dataclasses.replace(res, q=res.q.copy())
    assert copy == res
    copy.q[5, 2] += 1e-15
    assert copy != res
    assert dataclasses.replace(res, meta={**res.meta, "x": 1}) != res
    assert runs["pbc"] != runs["flatness"]
    assert res != "not a result"


def test_suffix_is_added(tmp_path: Path, runs: dict[str, SimResult]) -> None:
    path = runs["pbc"].save(tmp_path / "run")
    assert path.name == "run.npz"
    assert SimResult.load(path) == runs["pbc"]


def test_meta_with_tuples_arrays_and_non_finite(tmp_path: Path, runs: dict[str, SimResult]) -> None:
    meta = {
        "tuple": (1, 2.5, "a"),
        "list": [1, [2, 3]],
        "array": np.arange(6, dtype=np.int32).reshape(2, 3),
        "floats": np.array([np.nan, np.inf, -1.0]),
        "nan": float("nan"),
        "none": None,
        "flag": True,
        "disturbance": ppr_rs.Disturbance(step=(0.1, 0.0, 0.0), step_time=3.0),
        "nested": {"params": ppr_rs.RobotParams(M=7.0)},
    }
    res = dataclasses.replace(runs["pbc"], meta=meta)
    back = SimResult.load(res.save(tmp_path / "m.npz"))
    assert back == res
    assert isinstance(back.meta["tuple"], tuple)
    assert back.meta["array"].dtype == np.int32
    assert back.meta["nested"]["params"] == ppr_rs.RobotParams(M=7.0)


def test_diverged_result_round_trip(tmp_path: Path) -> None:
    ctl = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
    res = ppr_rs.simulate(ctl, t_final=5.0, state_bound=0.55)
    assert res.status == "diverged" and res.t_diverged is not None
    back = SimResult.load(res.save(tmp_path / "d.npz"))
    assert back == res
    assert back.t_diverged == res.t_diverged


def test_unstorable_meta_names_the_key(tmp_path: Path, runs: dict[str, SimResult]) -> None:
    res = dataclasses.replace(runs["pbc"], meta={"outer": {"fn": print}})
    with pytest.raises(TypeError, match=r"outer\.fn"):
        res.save(tmp_path / "x.npz")


def test_load_rejects_foreign_files(tmp_path: Path) -> None:
    path = tmp_path / "other.npz"
    np.savez(path, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a ppr_rs SimResult"):
        SimResult.load(path)


@pytest.mark.parametrize("label", ["pbc", "flatness"])
def test_to_dataframe_columns_and_values(runs: dict[str, SimResult], label: str) -> None:
    res = runs[label]
    df = res.to_dataframe()
    expected = list(COLUMN_UNITS)
    if res.extension is None:
        expected = [c for c in expected if not c.startswith("ext_")]
    assert list(df.columns) == expected
    assert df.index.name == "t"
    assert len(df) == len(res)
    np.testing.assert_array_equal(df.index.to_numpy(), res.t)
    np.testing.assert_array_equal(df[["xB", "yB", "theta", "theta2"]].to_numpy(), res.q)
    np.testing.assert_array_equal(
        df[["xB_dot", "yB_dot", "theta_dot", "theta2_dot"]].to_numpy(), res.qdot
    )
    np.testing.assert_array_equal(df[["F1", "F2", "T"]].to_numpy(), res.u)
    np.testing.assert_array_equal(df["theta_ref"].to_numpy(), res.q_ref[:, 2])
    np.testing.assert_array_equal(df["phi"].to_numpy(), res.phi)
    if res.extension is not None:
        np.testing.assert_array_equal(df["ext_F1_dot"].to_numpy(), res.extension[:, 1])
    assert df.attrs["units"]["T"] == "N·m"
    assert df.attrs["units"]["t"] == "s"


def test_to_dataframe_with_units(runs: dict[str, SimResult]) -> None:
    df = runs["flatness"].to_dataframe(units=True)
    assert df.index.name == "t [s]"
    assert "xB [m]" in df.columns and "F1 [N]" in df.columns and "theta2_dot [rad/s]" in df.columns
