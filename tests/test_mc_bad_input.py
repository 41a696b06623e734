"""Every ``monte_carlo`` argument against the usual bad values: strings, complex numbers,
booleans, None, huge ints, classes and wrong shapes each give a ValueError or TypeError whose
message names the argument, before anything runs; odd but valid values are accepted."""

from __future__ import annotations

import concurrent.futures as cf
import math
import re
from typing import Any

import numpy as np
import pytest

import ppr_rs

CTRL = ppr_rs.PassivityController(ppr_rs.RobotParams(), ppr_rs.plan.rest_to_rest())
HUGE = 2**64
N = 4
BASE: dict[str, Any] = {"n": N, "t_final": 0.05, "progress": False}

# (argument, bad value, exception); the message must name the argument.
BAD: list[tuple[str, Any, type[Exception]]] = []


def bad(arg: str, exc: type[Exception], *values: Any) -> None:
    BAD.extend((arg, v, exc) for v in values)


KINDS = ("1", 1j, None, float)  # a string, a complex number, None, a class
bad("controller", TypeError, "pbc", 1j, True, None, HUGE, ppr_rs.PassivityController)
bad("n", TypeError, *KINDS, True, 4.0, np.float64(4.0), [4])
bad("n", ValueError, 0, -1, HUGE, 10**9)
bad("seed", TypeError, "1", 1j, True, float, 1.5, [1])
bad("seed", ValueError, -1)
bad("plant", TypeError, "abc", 1j, True, ppr_rs.RobotParams, np.ones(5, complex))
bad("plant", TypeError, np.ones(5, bool), ["1", 2, 3, 4, 5], [[1, 2], [3]])
bad("plant", (TypeError, ValueError), HUGE)  # type: ignore[arg-type]
bad("plant", ValueError, np.ones(4), np.ones((N, 4)), np.ones((N + 1, 5)), np.ones((N, 5, 1)))
bad("plant", ValueError, [1, 2, 3, 4, 10**400], [1, 2, 3, 4, -1], [1, 2, 3, 4, math.inf])
bad("plant", TypeError, {"M": 1j}, {"M": "5"}, {"M": True}, {"M": None}, {"M": float})
bad("plant", TypeError, {"M": np.ones(N, complex)}, {"M": (1j, 2.0)}, {1: (4.0, 5.0)})
bad("plant", ValueError, {"M": 10**400}, {"M": (1.0, 2.0, 3.0)}, {"M": np.ones(N + 1)})
bad("plant", ValueError, {"M": (4.0, 10**400)}, {"M": -1.0}, {"Mass": 5.0})
bad("x0", TypeError, "abc", 1j, True, None, tuple, np.zeros(8, complex), ["0"] * 8)
bad("x0", (TypeError, ValueError), HUGE)  # type: ignore[arg-type]
bad("x0", ValueError, np.zeros(7), np.zeros((N, 9)), np.zeros((N + 1, 8)), [0.0] * 7 + [10**400])
bad("x0", ValueError, [math.nan] * 8, {"thetadot": 0.1}, {"xb": 0.1})
bad("x0", TypeError, {"theta_dot": 1j}, {"xB": "0.5"}, {"xB": None}, {"xB": (0.1, "x")})
bad("disturbance", TypeError, "abc", 1j, True, ppr_rs.Disturbance, np.zeros(18, complex))
bad("disturbance", (TypeError, ValueError), HUGE)  # type: ignore[arg-type]
bad("disturbance", ValueError, np.zeros(17), np.zeros((N, 19)), {"step_X": 1.0})
bad("disturbance", TypeError, {"step_T": 1j}, {"step_T": "1"})
for arg in ("t_final", "dt"):
    bad(arg, TypeError, *KINDS, True, [1.0], np.ones(2))
    bad(arg, ValueError, 0.0, -1.0, math.nan, math.inf, 10**400)
bad("t_final", ValueError, HUGE)
bad("dt", ValueError, HUGE, 1e300)  # no step at all
bad("threads", TypeError, "1", 1j, float, True, 2.0)
bad("threads", ValueError, 0, -1, HUGE, 10**6)
bad("executor", TypeError, "x", 1j, True, HUGE, cf.ThreadPoolExecutor, object())
bad("chunk_size", TypeError, *KINDS[:2], True, 4.0, int)
bad("chunk_size", ValueError, 0, -4)
bad("record_every", TypeError, *KINDS[:2], True, 4.0, int)
bad("record_every", ValueError, 0, -1)
bad("progress", TypeError, "yes", 1j, 1, 0, HUGE, bool, np.array([True]))
bad("state_bound", TypeError, *KINDS, True)
bad("state_bound", ValueError, 0.0, -1.0, math.nan, 10**400)


def label(v: Any) -> str:
    text = v.__name__ if isinstance(v, type) else repr(v)
    return text if len(text) < 30 else text[:27] + "..."


@pytest.mark.parametrize(
    ("arg", "value", "exc"),
    BAD,
    ids=[f"{a}={label(v)}" for a, v, _ in BAD],
)
def test_bad_argument_is_named(
    arg: str, value: Any, exc: type[Exception], monkeypatch: pytest.MonkeyPatch
) -> None:
    def must_not_run(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the run started")

    try:
        from ppr_rs import _mc_running
    except ImportError:  # pragma: no cover - a layout without the runner module
        pass
    else:
        monkeypatch.setattr(_mc_running, "run_job", must_not_run)
    kwargs = dict(BASE)
    if arg == "controller":
        with pytest.raises(exc, match=r"\bcontroller\b"):
            ppr_rs.monte_carlo(value, **kwargs)
        return
    kwargs[arg] = value
    with pytest.raises(exc) as info:
        ppr_rs.monte_carlo(CTRL, **kwargs)
    msg = str(info.value)
    assert re.search(rf"(^|\W){arg}(\W|$)", msg), msg
    assert "could not convert" not in msg and "setting an array element" not in msg, msg


GOOD: list[tuple[str, Any]] = [
    ("n", np.int32(3)),
    ("seed", HUGE),
    ("seed", None),
    ("seed", np.random.SeedSequence(5)),
    ("seed", np.uint64(7)),
    ("plant", None),
    ("plant", [5, 0.5, 0.4, 0.2, 2]),
    ("plant", {"M": np.int64(5)}),
    ("x0", {"xB": 0}),
    ("x0", "matched"),
    ("t_final", np.float32(0.05)),
    ("dt", 1e-3),
    ("threads", None),
    ("threads", np.int8(2)),
    ("chunk_size", HUGE),
    ("record_every", HUGE),
    ("record_every", 1),
    ("progress", None),
    ("progress", np.bool_(False)),
    ("state_bound", math.inf),
    ("state_bound", HUGE),
]


@pytest.mark.parametrize(("arg", "value"), GOOD, ids=[f"{a}={label(v)}" for a, v in GOOD])
def test_odd_but_valid_values_are_accepted(arg: str, value: Any) -> None:
    mc = ppr_rs.monte_carlo(CTRL, **{**BASE, arg: value})
    assert not mc.diverged.any()
    if arg == "record_every":
        assert mc.trajectories is not None
        n_rec = 1 if value == HUGE else 51
        assert mc.trajectories.q.shape == (mc.n, n_rec, 4)
        assert np.all(np.isfinite(mc.trajectories.q))


def test_absurd_n_is_refused_before_any_allocation() -> None:
    with pytest.raises(ValueError, match=r"^n must be <= 100,000,000"):
        ppr_rs.monte_carlo(CTRL, n=10**12, progress=False)
    with pytest.raises(ValueError, match=r"^n must be"):
        ppr_rs.monte_carlo(CTRL, n=HUGE)
    with pytest.raises(ValueError, match="record_every"):
        ppr_rs.monte_carlo(CTRL, n=10**7, t_final=1.0, record_every=1, progress=False)


def test_process_usable_after_every_bad_argument() -> None:
    for arg, value, exc in BAD[::7]:
        with pytest.raises(exc):
            if arg == "controller":
                ppr_rs.monte_carlo(value, **BASE)
            else:
                ppr_rs.monte_carlo(CTRL, **{**BASE, arg: value})
    mc = ppr_rs.monte_carlo(CTRL, n=3, t_final=0.1, progress=False)
    assert mc.metrics["rms_error"].shape == (3,) and not mc.diverged.any()
