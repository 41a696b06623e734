"""Controllers are immutable values: ``replace`` makes changed copies, the compiled core can never
go stale, pickling rebuilds them without it."""

from __future__ import annotations

import copy
import dataclasses
import pickle
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import plan
from ppr_rs.control import FlatnessController, PassivityController
from ppr_rs.sim import core_controller

P = ppr_rs.RobotParams()
TRAJ = plan.rest_to_rest(t0=0.2, t1=1.2)
T_FINAL = 1.5


def controllers() -> list[PassivityController | FlatnessController]:
    return [
        PassivityController(P, TRAJ, lam=(1, 2, 3, 4), kv=(5, 6, 7)),
        FlatnessController(P, TRAJ, poles=(-1 + 1j, -1 - 1j, -2, -3), extension0=(1, 2, 3, 4)),
        FlatnessController(P, TRAJ, beta=(16, 32, 24, 8)),
    ]


def public_attributes(ctrl: Any) -> list[str]:
    names = {n for n in dir(ctrl) if not n.startswith("_")}
    return sorted(n for n in names if not callable(getattr(type(ctrl), n, None)))


def bits(res: ppr_rs.SimResult) -> list[bytes]:
    return [np.asarray(a).tobytes() for a in (res.t, res.q, res.qdot, res.u, res.q_ref)]


def sim(ctrl: Any) -> ppr_rs.SimResult:
    return ppr_rs.simulate(ctrl, t_final=T_FINAL, dt=2e-3)


# --------------------------------------------------------------------------- immutability


@pytest.mark.parametrize("ctrl", controllers(), ids=["pbc", "flat-poles", "flat-beta"])
def test_assignment_and_deletion_raise_for_every_public_attribute(ctrl: Any) -> None:
    names = public_attributes(ctrl)
    want = {"kind", "params", "traj"} | (
        {"lam", "kv"} if ctrl.kind == "pbc" else {"poles", "beta", "extension0"}
    )
    assert set(names) == want
    before = repr(ctrl)
    for name in [*names, "something_new"]:
        with pytest.raises(AttributeError, match=r"immutable.*replace"):
            setattr(ctrl, name, getattr(ctrl, name, 1.0))
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(ctrl, name, None)
        if hasattr(ctrl, name):
            with pytest.raises(AttributeError, match="immutable"):
                delattr(ctrl, name)
    assert repr(ctrl) == before


@pytest.mark.parametrize("ctrl", controllers(), ids=["pbc", "flat-poles", "flat-beta"])
def test_gain_arrays_can_never_be_written(ctrl: Any) -> None:
    arrays = [getattr(ctrl, n) for n in public_attributes(ctrl)]
    arrays += [ctrl.traj.breaks, ctrl.traj.coeffs, ctrl.traj.start, ctrl.traj.goal]
    arrays = [a for a in arrays if isinstance(a, np.ndarray)]
    assert len(arrays) >= 6
    for a in arrays:
        with pytest.raises(ValueError, match="read-only"):
            a.reshape(-1)[0] = 1.0
        with pytest.raises(ValueError):  # not even by turning the flag back on
            a.setflags(write=True)


def test_the_old_mutation_pattern_fails_loudly() -> None:
    c = PassivityController(P, TRAJ)
    first = sim(c)
    with pytest.raises(AttributeError, match=r"replace\(kv=...\)"):
        c.kv = (50, 50, 10)  # type: ignore[misc]
    assert bits(sim(c)) == bits(first)
    assert bits(sim(c.replace(kv=(50, 50, 10)))) != bits(first)


# --------------------------------------------------------------------------- replace


def test_pbc_gain_sweep_via_replace_is_bitwise_fresh_controllers() -> None:
    base = PassivityController(P, TRAJ)
    sim(base)  # compile and keep the core on base first
    seen = set()
    for lam, kv in [
        ((1, 1, 1, 1), (10, 10, 2)),
        ((1, 1, 1, 1), (50, 50, 10)),
        ((2, 0.5, 3, 1), (10, 10, 2)),
        ((0.3, 0.3, 0.3, 0.3), (0, 0, 0)),
    ]:
        swept = base.replace(kv=kv).replace(lam=lam)
        fresh = PassivityController(P, TRAJ, lam=lam, kv=kv)
        assert swept == fresh
        got = bits(sim(swept))
        assert got == bits(sim(fresh))
        seen.add(got[1])
    assert len(seen) == 4  # every gain gave its own result


def test_flatness_gain_sweep_via_replace_is_bitwise_fresh_controllers() -> None:
    base = FlatnessController(P, TRAJ)
    sim(base)
    seen = set()
    sweep: list[dict[str, Any]] = [
        {"poles": (-2, -2, -2, -2)},
        {"poles": (-1 + 1j, -1 - 1j, -3, -4)},
        {"poles": [[-1, -2, -3, -4], [-2, -2, -2, -2], [-5, -1, -1, -1]]},
        {"beta": (1, 4, 6, 4)},
        {"beta": (16, 32, 24, 8), "extension0": (0.1, 0, -0.2, 0)},
    ]
    for change in sweep:
        swept = base.replace(**change)
        fresh = FlatnessController(P, TRAJ, **change)
        assert swept == fresh
        got = bits(sim(swept))
        assert got == bits(sim(fresh))
        seen.add(got[1])
    assert len(seen) == len(sweep)


def test_replace_params_and_traj_match_fresh_controllers() -> None:
    other_p = P.replace(m=0.7, K=3.0)
    other_t = plan.waypoints([(0.4, 0.4, 0.6), (1.0, 0.8, 1.0), (0.9, 1.2, 0.5)], [0.1, 0.7, 1.4])
    pbc = PassivityController(P, TRAJ, lam=(1, 2, 3, 4))
    flat = FlatnessController(P, TRAJ, poles=(-1, -2, -3, -4))
    sim(pbc), sim(flat)
    for new, fresh in [
        (pbc.replace(params=other_p), PassivityController(other_p, TRAJ, lam=(1, 2, 3, 4))),
        (pbc.replace(traj=other_t), PassivityController(P, other_t, lam=(1, 2, 3, 4))),
        (pbc.with_params(other_p), PassivityController(other_p, TRAJ, lam=(1, 2, 3, 4))),
        (flat.replace(params=other_p), FlatnessController(other_p, TRAJ, (-1, -2, -3, -4))),
        (flat.replace(traj=other_t), FlatnessController(P, other_t, (-1, -2, -3, -4))),
        (flat.with_params(other_p), FlatnessController(other_p, TRAJ, (-1, -2, -3, -4))),
    ]:
        assert new == fresh
        assert bits(sim(new)) == bits(sim(fresh))


def test_replace_poles_drops_beta_and_beta_drops_poles() -> None:
    by_beta = FlatnessController(P, TRAJ, beta=(1, 4, 6, 4))
    by_poles = by_beta.replace(poles=(-2, -2, -2, -2))
    assert by_poles.poles is not None
    np.testing.assert_array_equal(by_poles.beta, np.tile([16.0, 32.0, 24.0, 8.0], (3, 1)))
    back = by_poles.replace(beta=(1, 4, 6, 4))
    assert back.poles is None and back == by_beta
    # Changing something else keeps the way the gains were given.
    assert by_poles.replace(extension0=(1, 0, 0, 0)).poles is not None
    assert by_beta.replace(extension0=(1, 0, 0, 0)).poles is None
    with pytest.raises(ValueError, match="poles or beta"):
        by_beta.replace(poles=(-1, -1, -1, -1), beta=(1, 4, 6, 4))


def test_replace_returns_a_new_controller_and_leaves_the_original() -> None:
    c = PassivityController(P, TRAJ)
    core = core_controller(c)
    d = c.replace(kv=(1, 2, 3))
    assert d is not c and "_core_cache" not in d.__dict__
    assert c.kv.tolist() == [10.0, 10.0, 2.0] and d.kv.tolist() == [1.0, 2.0, 3.0]
    assert core_controller(c) is core
    assert core_controller(d) is not core
    assert c.replace() == c


BAD_REPLACE: list[tuple[int, dict[str, Any]]] = [
    (0, {"lam": (0, 1, 1, 1)}),
    (0, {"lam": "1 1 1 1"}),
    (0, {"lam": (1j, 1, 1, 1)}),
    (0, {"kv": (-1, 0, 0)}),
    (0, {"kv": (1, 2)}),
    (0, {"params": ppr_rs.RobotParams}),
    (0, {"traj": None}),
    (1, {"poles": (1, -1, -1, -1)}),
    (1, {"poles": (-1 + 1j, -1, -1, -1)}),
    (1, {"beta": (1, 1, 1, 1)}),
    (1, {"beta": (1j, 1, 1, 1)}),
    (1, {"extension0": (0, 0, 0)}),
    (1, {"extension0": (np.nan, 0, 0, 0)}),
    (1, {"params": None}),
]


@pytest.mark.parametrize(("which", "change"), BAD_REPLACE)
def test_replace_validates_like_the_constructor(which: int, change: dict[str, Any]) -> None:
    base = controllers()[which]
    fields: dict[str, Any] = {"params": base.params, "traj": base.traj}
    if isinstance(base, FlatnessController) and not ({"poles", "beta"} & set(change)):
        fields["poles"] = base.poles
    fields.update(change)
    with pytest.raises((TypeError, ValueError)) as from_ctor:
        type(base)(**fields)
    with pytest.raises(type(from_ctor.value)) as from_replace:
        base.replace(**change)
    assert str(from_replace.value) == str(from_ctor.value)
    assert next(iter(change)) in str(from_replace.value)


@pytest.mark.parametrize("which", [0, 1])
def test_replace_refuses_unknown_names_naming_them(which: int) -> None:
    base = controllers()[which]
    other = "beta" if which == 0 else "lam"
    with pytest.raises(TypeError) as exc:
        base.replace(gain=1.0, **{other: (1, 1, 1, 1)})
    assert "gain" in str(exc.value) and other in str(exc.value)
    with pytest.raises(TypeError, match="kind"):
        base.replace(kind="pbc")


# --------------------------------------------------------------------------- values, pickling


def test_repr_shows_the_gains_in_use() -> None:
    c = PassivityController(P, TRAJ).replace(kv=(50, 50, 10))
    assert "kv=[50.0, 50.0, 10.0]" in repr(c) and "lam=[1.0, 1.0, 1.0, 1.0]" in repr(c)
    f = FlatnessController(P, TRAJ, poles=(-1, -1, -1, -1)).replace(extension0=(1, 2, 3, 4))
    assert "poles=[[-1.0, -1.0, -1.0, -1.0]" in repr(f)
    assert "beta=[[1.0, 4.0, 6.0, 4.0]" in repr(f)
    assert "extension0=[1.0, 2.0, 3.0, 4.0]" in repr(f)
    assert "poles" not in repr(f.replace(beta=(1, 4, 6, 4)))


def test_value_equality_and_hash() -> None:
    a = PassivityController(P, plan.rest_to_rest(t0=0.2, t1=1.2), lam=(1, 2, 3, 4))
    b = PassivityController(ppr_rs.RobotParams(), TRAJ, lam=[1.0, 2.0, 3.0, 4.0])
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != a.replace(kv=(10, 10, 2.5))
    assert a != a.replace(traj=plan.rest_to_rest(t0=0.2, t1=1.2, profile="symmetric"))
    f = FlatnessController(P, TRAJ, beta=(16, 32, 24, 8))
    assert f == FlatnessController(P, TRAJ, beta=np.array([16.0, 32, 24, 8]))
    assert hash(f) == hash(f.replace())
    assert f != FlatnessController(P, TRAJ, beta=(16, 32, 24, 8), extension0=(1, 0, 0, 0))
    assert f != a and a != "pbc"


@pytest.mark.parametrize("ctrl", controllers(), ids=["pbc", "flat-poles", "flat-beta"])
def test_pickle_round_trip_drops_the_core_and_stays_immutable(ctrl: Any) -> None:
    first = sim(ctrl)
    assert "_core_cache" in ctrl.__dict__
    for clone in (
        pickle.loads(pickle.dumps(ctrl)),
        pickle.loads(pickle.dumps(ctrl, protocol=5)),
        copy.deepcopy(ctrl),
        copy.copy(ctrl),
    ):
        assert "_core_cache" not in clone.__dict__
        assert clone == ctrl and hash(clone) == hash(ctrl)
        assert type(clone) is type(ctrl)
        with pytest.raises(AttributeError, match="immutable"):
            clone.params = P
        for name in public_attributes(clone):
            v = getattr(clone, name)
            if isinstance(v, np.ndarray):
                with pytest.raises(ValueError):
                    v.setflags(write=True)
        assert bits(sim(clone)) == bits(first)


def _simulate_in_worker(ctrl: Any) -> list[bytes]:
    return bits(sim(ctrl))


def test_controllers_cross_process_boundaries_with_their_gains() -> None:
    """A process pool receives each controller rebuilt from its fields (never a stale core)."""
    from concurrent.futures import ProcessPoolExecutor

    base = PassivityController(P, TRAJ)
    sim(base)  # the parent's copy holds a compiled core
    sweep = [base, base.replace(kv=(50, 50, 10)), FlatnessController(P, TRAJ, (-1, -2, -3, -4))]
    with ProcessPoolExecutor(max_workers=1) as pool:
        remote = list(pool.map(_simulate_in_worker, sweep))
    assert remote == [bits(sim(c)) for c in sweep]
    assert remote[0] != remote[1]


def test_beta_from_poles_is_numpy_poly_bitwise() -> None:
    # The conversion repeats np.poly's convolutions without its checks: the same coefficients,
    # bit for bit, for real poles and conjugate pairs over several scales.
    rng = np.random.default_rng(7)
    for _ in range(2000):
        scale = 10.0 ** rng.uniform(-3, 3)
        re = -scale * rng.uniform(0.01, 1.0, 4)
        im = scale * rng.uniform(0.0, 1.0, 2) * rng.integers(0, 2, 2)
        poles = np.array(
            [re[0] + 1j * im[0], re[0] - 1j * im[0], re[1] + 1j * im[1], re[1] - 1j * im[1]]
        )
        if rng.integers(0, 2):
            poles = re.astype(complex)
        want = np.real(np.poly(poles))[::-1][:4]
        got = ppr_rs.control.beta_from_poles(poles)
        assert got.tobytes() == np.ascontiguousarray(want).tobytes(), poles
