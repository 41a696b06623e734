"""``monte_carlo`` initial states: the rates' names, partial mappings, ``x0="matched"``."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

import ppr_rs
from ppr_rs.flatness import matched_state
from ppr_rs.metrics import compute
from ppr_rs.monte_carlo import X0_NAMES, sample_inputs

NOMINAL = ppr_rs.RobotParams()
TRAJ = ppr_rs.plan.rest_to_rest(start=(0.5, 0.5, 0.3), goal=(0.9, 0.7, 0.9), t0=0.0, t1=1.5)
PBC = ppr_rs.PassivityController(NOMINAL, TRAJ)
FLAT = ppr_rs.FlatnessController(NOMINAL, TRAJ)
RATES = ("xB_dot", "yB_dot", "theta_dot", "theta2_dot")
OLD = {"xBdot": "xB_dot", "yBdot": "yB_dot", "thetadot": "theta_dot", "theta2dot": "theta2_dot"}


def test_names_are_the_shared_vocabulary() -> None:
    assert X0_NAMES == ("xB", "yB", "theta", "theta2", *RATES)


@pytest.mark.parametrize("name", RATES)
def test_new_rate_names_are_sampled(name: str) -> None:
    _, x0, _ = sample_inputs(PBC, 50, seed=1, x0={name: (-0.5, 0.5)})
    j = X0_NAMES.index(name)
    assert np.all((x0[:, j] >= -0.5) & (x0[:, j] < 0.5)) and np.ptp(x0[:, j]) > 0.1


@pytest.mark.parametrize(("old", "new"), sorted(OLD.items()))
def test_old_rate_names_are_refused_with_the_new_one(old: str, new: str) -> None:
    with pytest.raises(ValueError, match=rf"^x0: '{old}' is now spelled '{new}'"):
        ppr_rs.monte_carlo(PBC, n=2, t_final=0.1, x0={old: (0.0, 0.1)}, progress=False)


def test_partial_mapping_keeps_the_paper_values_elsewhere() -> None:
    _, x0, _ = sample_inputs(PBC, 20, seed=3, x0={"xB": (0.0, 1.0), "theta2_dot": 0.25})
    paper = np.array(ppr_rs.PAPER_X0)
    for j, name in enumerate(X0_NAMES):
        if name == "xB":
            assert np.ptp(x0[:, j]) > 0.2
        elif name == "theta2_dot":
            assert np.all(x0[:, j] == 0.25)
        else:
            assert np.all(x0[:, j] == paper[j]), name


def test_rate_streams_keep_their_former_keys() -> None:
    # Renaming a quantity must not change what a seed draws for it: the stream of "theta_dot"
    # is still the one keyed "x0.thetadot" (the algorithm documented in ppr_rs.monte_carlo).
    seed, n = 11, 8
    digest = hashlib.blake2b(b"x0.thetadot", digest_size=8).digest()
    key = (0x5050_525F_4D43, int.from_bytes(digest, "little"))
    ss = np.random.SeedSequence(seed, spawn_key=key)
    want = np.random.Generator(np.random.PCG64(ss)).uniform(-1.0, 1.0, n)
    _, x0, _ = sample_inputs(PBC, n, seed=seed, x0={"theta_dot": (-1.0, 1.0)})
    np.testing.assert_array_equal(x0[:, 6], want)


@pytest.mark.parametrize("ctrl", [PBC, FLAT], ids=["pbc", "flatness"])
def test_matched_starts_on_the_plan(
    ctrl: ppr_rs.PassivityController | ppr_rs.FlatnessController,
) -> None:
    mc = ppr_rs.monte_carlo(ctrl, n=3, x0="matched", t_final=2.0, progress=False)
    want = matched_state(ctrl.traj, ctrl.params, 0.0)
    np.testing.assert_array_equal(mc.x0, np.tile(want, (3, 1)))
    assert not mc.diverged.any()
    res = ppr_rs.simulate(ctrl, x0=want, t_final=2.0)
    assert mc.metrics["max_error"][0] == pytest.approx(compute(res)["max_error"], rel=1e-12)
    if ctrl is FLAT:
        assert mc.metrics["max_error"].max() < 1e-8  # exact tracking from the matched state


def test_matched_with_sampled_plants() -> None:
    mc = ppr_rs.monte_carlo(
        FLAT, n=4, x0="matched", plant={"K": (1.5, 2.5)}, t_final=1.0, progress=False
    )
    np.testing.assert_array_equal(mc.x0[0], matched_state(TRAJ, NOMINAL, 0.0))
    assert np.all(mc.x0 == mc.x0[0])


@pytest.mark.parametrize("bad", ["Matched", "paper", "", "matched "])
def test_other_strings_are_refused(bad: str) -> None:
    with pytest.raises(TypeError, match="x0"):
        ppr_rs.monte_carlo(PBC, n=2, t_final=0.1, x0=bad, progress=False)


def test_dataframe_uses_the_same_names() -> None:
    pytest.importorskip("pandas")
    mc = ppr_rs.monte_carlo(PBC, n=3, t_final=0.1, x0={"theta_dot": (0, 0.1)}, progress=False)
    df = mc.to_dataframe()
    for name in X0_NAMES:
        assert f"x0_{name}" in df
    for old in OLD:
        assert f"x0_{old}" not in df
    np.testing.assert_array_equal(df["x0_theta_dot"].to_numpy(), mc.x0[:, 6])
    assert math.isfinite(float(df["rms_error"].iloc[0]))
