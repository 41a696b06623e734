"""Front arithmetic of the comparison on synthetic fronts with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppr_rs.claims import FAILS, HOLDS, INCONCLUSIVE
from ppr_rs.compare_fronts import (
    dominance_counts,
    envelope_intervals,
    front_summary,
    least_effort_at,
    non_dominated,
    pareto_arrays,
    ratio_curve,
    ratio_summary,
)
from ppr_rs.compare_verdicts import compare_pair, effort_claim, matched

# PBC: effort 4, 2, 1 at errors 1, 2, 4; flatness: effort 6, 3, 1.5 at errors 0.5, 1, 3.
PBC = ([4.0, 2.0, 1.0], [1.0, 2.0, 4.0])
FLAT = ([6.0, 3.0, 1.5], [0.5, 1.0, 3.0])


def test_non_dominated_drops_dominated_and_non_finite_points() -> None:
    e = [1.0, 2.0, 2.0, 3.0, 1.0, np.inf, 0.5]
    p = [3.0, 2.0, 2.0, 2.5, 3.0, 0.1, np.nan]
    keep = non_dominated(e, p)
    # (3, 2.5) is dominated by (2, 2); identical points are both kept; non-finite ones dropped.
    assert keep.tolist() == [True, True, True, False, True, False, False]


def test_pareto_arrays_sorted_by_performance() -> None:
    e, p, idx = pareto_arrays([1.0, 5.0, 3.0, 4.0], [9.0, 1.0, 2.0, 3.0])
    assert p.tolist() == [1.0, 2.0, 9.0]
    assert e.tolist() == [5.0, 3.0, 1.0]
    assert idx.tolist() == [1, 2, 0]


def test_least_effort_at_reads_the_front_as_a_step_function() -> None:
    assert least_effort_at(*PBC, 3.0) == (2.0, 1)  # between points: the point at error 2
    assert least_effort_at(*PBC, 2.0) == (2.0, 1)  # exactly at a point
    assert least_effort_at(*PBC, 100.0) == (1.0, 2)
    assert least_effort_at(*PBC, 0.99) is None  # better than the front's best: out of range
    assert least_effort_at([], [], 1.0) is None


def test_matched_performance_known_answer() -> None:
    m = matched({"pbc": PBC, "flatness": FLAT}, {"pbc": (2.5, 1.8), "flatness": None})
    best = m["best_pbc"]
    assert best["target"] == 1.0
    assert best["pbc"]["effort"] == 4.0
    assert best["flatness"]["effort"] == 3.0  # the flatness point at error 1
    assert best["ratio"] == pytest.approx(0.75)
    rev = m["best_flatness"]
    assert rev["target"] == 0.5
    assert rev["flatness"]["effort"] == 6.0
    assert rev["pbc"] is None and rev["ratio"] is None
    assert "out of its range" in rev["reason"] and "PBC" in rev["reason"]
    d = m["default_pbc"]  # at error 1.8: PBC least effort 4 (error 1), flatness 3 (error 1)
    assert d["target"] == 1.8 and d["ratio"] == pytest.approx(0.75)
    assert m["default_flatness"]["target"] is None and m["default_flatness"]["ratio"] is None


def test_matched_with_an_empty_front_is_inconclusive() -> None:
    m = matched({"pbc": PBC, "flatness": ([], [])})
    assert m["best_flatness"]["target"] is None
    assert "empty" in m["best_flatness"]["reason"]
    assert m["best_pbc"]["ratio"] is None and "empty" in m["best_pbc"]["reason"]
    claim = effort_claim(m)
    assert claim["verdict"] == INCONCLUSIVE and "empty" in claim["reason"]
    assert compare_pair({"pbc": PBC, "flatness": ([], [])})["answer"] == "inconclusive"


def test_effort_claim_verdicts() -> None:
    def claim(r1: float | None, r2: float | None) -> str:
        m = {
            "best_pbc": {"ratio": r1, "reason": "" if r1 else "x"},
            "best_flatness": {"ratio": r2, "reason": "" if r2 else "y"},
        }
        return str(effort_claim(m)["verdict"])

    assert claim(2.0, 1.8) == HOLDS
    assert claim(0.7, 0.9) == FAILS
    assert claim(0.7, None) == FAILS
    assert claim(2.0, None) == INCONCLUSIVE  # one ratio alone cannot confirm the claim
    assert claim(2.0, 0.9) == INCONCLUSIVE
    assert claim(None, None) == INCONCLUSIVE


def test_envelope_intervals_known_answer() -> None:
    env = envelope_intervals({"pbc": PBC, "flatness": FLAT})
    # Both reach errors >= 1; only flatness reaches [0.5, 1).
    assert env["common_from"] == 1.0
    assert env["only"] == {"name": "flatness", "from": 0.5, "to": 1.0}
    # E_pbc: 4 on [1,2), 2 on [2,4), 1 from 4; E_flat: 3 on [1,3), 1.5 from 3.
    assert env["intervals"] == [
        {"from": 1.0, "to": 2.0, "lower": "flatness"},
        {"from": 2.0, "to": 3.0, "lower": "pbc"},
        {"from": 3.0, "to": 4.0, "lower": "flatness"},
        {"from": 4.0, "to": None, "lower": "pbc"},
    ]
    assert env["lower_everywhere"] is None and env["shares_scale"] == "log"
    sh = env["shares"]
    assert sh["flatness"] == pytest.approx((math.log(2) + math.log(4 / 3)) / math.log(4))
    assert sh["pbc"] == pytest.approx(math.log(1.5) / math.log(4))
    assert compare_pair({"pbc": PBC, "flatness": FLAT})["answer"] == "mixed"


def test_envelope_one_front_lower_everywhere() -> None:
    better = ([3.0, 1.5, 0.5], [1.0, 2.0, 4.0])  # half PBC's effort at every error
    env = envelope_intervals({"pbc": PBC, "flatness": better})
    assert env["lower_everywhere"] == "flatness" and env["only"] is None
    assert compare_pair({"pbc": PBC, "flatness": better})["answer"] == "flatness"
    same = envelope_intervals({"pbc": PBC, "flatness": PBC})
    assert same["lower_everywhere"] == "tie"
    # PBC lower everywhere both reach, but flatness alone reaches lower errors: mixed.
    reach = ([9.0, 8.0, 4.0, 2.0], [0.1, 1.0, 2.0, 4.0])
    assert envelope_intervals({"pbc": PBC, "flatness": reach})["lower_everywhere"] == "pbc"
    assert compare_pair({"pbc": PBC, "flatness": reach})["answer"] == "mixed"


def test_dominance_counts_known_answer() -> None:
    d = dominance_counts({"pbc": PBC, "flatness": FLAT})
    # PBC (4, 1) is dominated by flatness (3, 1); PBC (2, 2) and (1, 4) by none.
    # Flatness (1.5, 3) is dominated by PBC? No: PBC (1, 4) has a larger error; (2, 2) more
    # effort. No flatness point is dominated.
    assert d == {"pbc": {"points": 3, "dominated": 1}, "flatness": {"points": 3, "dominated": 0}}


def test_ratio_curve_known_answer() -> None:
    x, r = ratio_curve(FLAT, PBC)
    assert x.tolist() == [1.0, 2.0, 3.0, 4.0]
    assert r.tolist() == pytest.approx([3 / 4, 3 / 2, 1.5 / 2, 1.5 / 1])
    x0, r0 = ratio_curve(FLAT, ([], []))
    assert x0.size == 0 and r0.size == 0


def test_front_summary() -> None:
    assert front_summary([], []) == {"points": 0, "effort": None, "perf": None}
    s = front_summary(*PBC)
    assert s == {"points": 3, "effort": [1.0, 4.0], "perf": [1.0, 4.0]}


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match="same length"):
        non_dominated([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="exactly two"):
        envelope_intervals({"pbc": PBC})


def test_ratio_summary_weights_by_log_width() -> None:
    # Ratios 3/4 on [1, 2), 3/2 on [2, 3), 3/4 on [3, 4): widths log 2, log 1.5, log 4/3.
    rs = ratio_summary(*ratio_curve(FLAT, PBC))
    assert rs is not None
    assert rs["min"] == pytest.approx(0.75) and rs["max"] == pytest.approx(1.5)
    # Below 1 on log(2) + log(4/3) = log(8/3) of log(4): more than half, so the median is 3/4.
    assert rs["below_one"] == pytest.approx(math.log(8 / 3) / math.log(4))
    assert rs["median"] == pytest.approx(0.75)
    banded = ratio_summary(*ratio_curve(FLAT, PBC), band=(1.0, 2.0))
    assert banded is not None
    assert banded["in_band"] == pytest.approx(math.log(1.5) / math.log(4))
    assert ratio_summary([], []) is None
    assert ratio_summary([2.0], [1.25]) == {
        "min": 1.25,
        "max": 1.25,
        "median": 1.25,
        "below_one": 0.0,
    }
    c = compare_pair({"pbc": PBC, "flatness": FLAT})
    # In the claim's band [1.5, 2.5] on [2, 3) only.
    assert c["ratio"] == {**rs, "in_band": pytest.approx(math.log(1.5) / math.log(4))}
