"""The report's measures and verdicts follow the numbers and the stated thresholds."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ppr_rs import metrics
from ppr_rs._format import fmt
from ppr_rs.report import (
    EFFORT_L2_UNIT,
    INCONCLUSIVE,
    METRIC_UNITS,
    Thresholds,
    build_report,
    check_claims,
    controller_summary,
    overshoots,
    render_markdown,
    settling_time,
)
from ppr_rs.scenario import load_scenario, paper_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_settling_time_of_an_exponential() -> None:
    t = np.linspace(0.0, 10.0, 100_001)
    e = np.exp(-t)
    ts = settling_time(t, e, 0.02)
    assert ts is not None
    assert abs(ts - math.log(50.0)) <= 1e-4 + 1e-12
    assert settling_time(t, e, 2.0) == 0.0
    assert settling_time(t, np.ones_like(t), 0.5) is None


def test_overshoots_count_half_cycles_and_ignore_chatter() -> None:
    t = np.linspace(0.0, 10.0, 10_001)
    e = np.cos(2 * np.pi * t)  # 20 zero crossings in 10 s
    assert overshoots(e, 0.1) == 20
    chatter = 1e-14 * np.sign(np.sin(1000 * t))
    assert overshoots(chatter, 1e-4) == 0
    assert overshoots(np.exp(-t), 0.1) == 0


def _summary(**kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "status": "ok",
        "t_end": 40.0,
        "rms_error": 0.01,
        "max_error": 0.2,
        "final_error": 1e-3,
        "effort_l2": 1.0,
        "effort_peak": 1.0,
        "settling_time_xB": 4.0,
        "settling_time_yB": 4.0,
        "settling_time_theta2": 30.0,
        "settling_band_theta2": 0.004,
        "overshoots_theta2": 20,
        "rms_error_theta2": 0.02,
    }
    base.update(kw)
    return base


def _verdicts(pbc: dict[str, Any], flat: dict[str, Any]) -> dict[str, str]:
    claims = check_claims({"p": pbc, "f": flat}, {"p": "pbc", "f": "flatness"})
    return {c["id"]: c["verdict"] for c in claims}


def test_effort_claim_follows_the_ratio_band() -> None:
    lo, hi = Thresholds().effort_ratio_band
    for ratio, want in (
        (0.8, "does not hold"),
        (lo, "holds"),
        (1.9, "holds"),
        (hi + 0.1, "does not hold"),
    ):
        v = _verdicts(
            _summary(), _summary(effort_l2=ratio, settling_time_theta2=5.0, overshoots_theta2=0)
        )
        assert v["flatness_effort_twice"] == want, ratio


def test_tracking_claim_follows_the_tolerance() -> None:
    tol = Thresholds().track_tol
    assert _verdicts(_summary(final_error=0.5 * tol), _summary())["pbc_tracking"] == "holds"
    assert _verdicts(_summary(final_error=2 * tol), _summary())["pbc_tracking"] == "does not hold"
    assert _verdicts(_summary(status="diverged"), _summary())["pbc_tracking"] == "does not hold"


def test_damping_and_transient_claims() -> None:
    flat = _summary(settling_time_theta2=5.0, overshoots_theta2=0)
    v = _verdicts(_summary(), flat)
    assert v["pbc_theta2_poorly_damped"] == "holds"
    assert v["flatness_better_theta2"] == "holds"
    # A well-damped PBC theta2: few overshoots, settles with the base.
    calm = _summary(overshoots_theta2=1, settling_time_theta2=5.0)
    v = _verdicts(calm, flat)
    assert v["pbc_theta2_poorly_damped"] == "does not hold"
    assert v["flatness_better_theta2"] == "does not hold"
    # A PBC theta2 that never settles is slow; a flatness theta2 that never settles is not better.
    v = _verdicts(_summary(settling_time_theta2=None), _summary(settling_time_theta2=None))
    assert v["pbc_theta2_poorly_damped"] == "holds"
    assert v["flatness_better_theta2"] == "does not hold"


def test_claims_need_their_controllers() -> None:
    claims = check_claims({"p": _summary()}, {"p": "pbc"})
    verdicts = {c["id"]: c["verdict"] for c in claims}
    assert verdicts["flatness_better_theta2"] == "not checked"
    assert verdicts["flatness_effort_twice"] == "not checked"
    assert verdicts["pbc_tracking"] == "holds"


@pytest.fixture(scope="module")
def paper_report() -> dict[str, Any]:
    s = paper_scenario()
    return build_report(s, s.run())


def test_paper_report_metrics_are_the_api_metrics(paper_report: dict[str, Any]) -> None:
    results = paper_scenario().run()
    for label, res in results.items():
        ref = metrics.compute(res)
        for key in (
            "rms_error",
            "max_error",
            "final_error",
            "effort_l2",
            "effort_peak",
            "max_deflection",
        ):
            assert paper_report[label][key] == ref[key]
        summ = controller_summary(res)
        assert paper_report[label]["settling_time_theta2"] == summ["settling_time_theta2"]
        assert paper_report[label]["peak_T"] == float(np.max(np.abs(res.u[:, 2])))
    ratio = paper_report["flatness"]["effort_l2"] / paper_report["pbc"]["effort_l2"]
    assert paper_report["comparison"]["effort_ratio_flatness_pbc"] == ratio
    lo, hi = Thresholds().effort_ratio_band
    effort = next(c for c in paper_report["claims"] if c["id"] == "flatness_effort_twice")
    assert effort["verdict"] == ("holds" if lo <= ratio <= hi else "does not hold")
    assert f"ratio {fmt(ratio)}" in effort["evidence"]


def test_report_is_strict_json(paper_report: dict[str, Any]) -> None:
    text = json.dumps(paper_report, allow_nan=False)
    assert json.loads(text) == paper_report
    assert paper_report["pbc"]["t_diverged"] is None  # NaN becomes null


def test_markdown_states_setup_and_verdicts(paper_report: dict[str, Any]) -> None:
    md = render_markdown(paper_report)
    assert "gives no numerical parameters" in md
    for c in paper_report["claims"]:
        assert f"**{c['verdict'].upper()}** — {c['claim']}" in md
    assert "dt = 0.001 s" in md and "t_final = 40 s" in md
    assert "Λ = diag(1, 1, 1, 1)" in md and "Kv = diag(10, 10, 2)" in md
    assert "(0.4, 0.4, 0.6, 0.6, 0, 0, 0, 0)" in md
    assert "| M | base mass [kg] | 5 | 5 |" in md
    assert "error poles (-2, -2, -2, -2) for each of xB, yB, theta2 [1/s]" in md


def test_thresholds_change_verdicts() -> None:
    s = paper_scenario()
    results = s.run()
    ratio = (
        metrics.compute(results["flatness"])["effort_l2"]
        / metrics.compute(results["pbc"])["effort_l2"]
    )
    assert isinstance(ratio, float)
    band = Thresholds(effort_ratio_band=(0.5 * ratio, 2.0 * ratio))
    rep = build_report(s, results, thresholds=band)
    effort = next(c for c in rep["claims"] if c["id"] == "flatness_effort_twice")
    assert effort["verdict"] == "holds"
    assert rep["thresholds"]["effort_ratio_band"] == [0.5 * ratio, 2.0 * ratio]
    assert dataclasses.asdict(band)["track_tol"] == rep["thresholds"]["track_tol"]


# ---------------------------------------------------------------------- honest verdicts
def test_a_failed_precondition_is_inconclusive_with_the_reason() -> None:
    flat = _summary(settling_time_theta2=5.0, overshoots_theta2=0)
    # theta2 oscillates, but xB never settles: the slowdown against xB, yB cannot be measured.
    claims = check_claims(
        {"p": _summary(settling_time_xB=None), "f": flat}, {"p": "pbc", "f": "flatness"}
    )
    c = next(c for c in claims if c["id"] == "pbc_theta2_poorly_damped")
    assert c["verdict"] == INCONCLUSIVE
    assert "xB does not settle" in c["reason"] and "20 overshoots" in c["evidence"]
    both = check_claims({"p": _summary(settling_time_xB=None, settling_time_yB=None)}, {"p": "pbc"})
    assert "xB and yB do not settle" in both[1]["reason"]
    # Verdicts that could be reached carry no reason.
    assert all(c["reason"] == "" for c in claims if c["verdict"] in ("holds", "does not hold"))


def test_a_diverged_run_makes_the_comparisons_inconclusive() -> None:
    v = _verdicts(_summary(status="diverged", message="left the bound"), _summary())
    assert v["pbc_tracking"] == "does not hold"  # reaching t_final is part of that criterion
    for cid in ("pbc_theta2_poorly_damped", "flatness_better_theta2", "flatness_effort_twice"):
        assert v[cid] == INCONCLUSIVE, cid
    claims = check_claims(
        {"p": _summary(), "f": _summary(status="diverged")}, {"p": "pbc", "f": "flatness"}
    )
    effort = next(c for c in claims if c["id"] == "flatness_effort_twice")
    assert effort["verdict"] == INCONCLUSIVE and "flatness run diverged" in effort["reason"]


@pytest.fixture(scope="module")
def disturbed() -> tuple[Any, Any]:
    s = load_scenario(ROOT / "examples" / "disturbed_pbc.toml")
    return s, s.run()


def test_disturbed_example_is_not_the_paper_and_has_no_claims_by_default(
    disturbed: tuple[Any, Any],
) -> None:
    s, results = disturbed
    rep = build_report(s, results)
    assert rep["paper_scenario"] is False
    assert rep["claims"] == [] and rep["claims_checked_on"] is None
    assert all(v == [] for v in rep["summary"].values())
    md = render_markdown(rep)
    assert "not checked on this different scenario" in md
    assert "HOLDS" not in md and "DOES NOT HOLD" not in md


def test_disturbed_example_claims_on_request_are_labelled_and_honest(
    disturbed: tuple[Any, Any],
) -> None:
    s, results = disturbed
    rep = build_report(s, results, claims=True)
    verdicts = {c["id"]: c["verdict"] for c in rep["claims"]}
    # theta2 overshoots many times, but xB and yB never settle under the disturbance: the
    # criterion cannot be applied, which is not evidence against the claim.
    assert rep["pbc"]["overshoots_theta2"] >= 3
    assert rep["pbc"]["settling_time_xB"] is None
    assert verdicts["pbc_theta2_poorly_damped"] == INCONCLUSIVE
    assert verdicts["flatness_better_theta2"] == "not checked"
    assert all(c["checked_on"] == "a different scenario" for c in rep["claims"])
    assert rep["claims_checked_on"] == "a different scenario"
    assert rep["summary"][INCONCLUSIVE] == ["pbc_theta2_poorly_damped"]
    md = render_markdown(rep)
    assert "## The paper's claims, checked on a different scenario" in md
    assert "**INCONCLUSIVE**" in md and "Why inconclusive: xB and yB do not settle" in md
    assert build_report(s, results, claims=False)["claims"] == []


def test_paper_claims_are_checked_on_the_paper_scenario(paper_report: dict[str, Any]) -> None:
    assert paper_report["paper_scenario"] is True
    assert paper_report["claims_checked_on"] == "the paper's scenario"
    assert [c["id"] for c in paper_report["claims"]] == [
        "pbc_tracking",
        "pbc_theta2_poorly_damped",
        "flatness_better_theta2",
        "flatness_effort_twice",
    ]
    md = render_markdown(paper_report)
    assert "## The paper's claims, checked\n" in md and "different scenario" not in md


def test_markdown_numbers_use_the_one_format(paper_report: dict[str, Any]) -> None:
    md = render_markdown(paper_report)
    # The plan needs no torque: its peak is round-off and prints as 0.
    assert paper_report["feedforward"]["peaks"]["T"] < 1e-12
    assert "|T| = 0 N·m" in md
    for lab in ("pbc", "flatness"):
        for key in ("rms_error", "effort_l2", "effort_peak"):
            assert fmt(paper_report[lab][key]) in md
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and ln.count("|") >= 4]
    table = [ln for ln in rows if ln.split("|")[1].strip() in METRIC_UNITS]
    assert len(table) == len(METRIC_UNITS)
    for ln in table:
        assert ln.split("|")[2].strip(), ln  # every row states its unit
    assert f"| effort_l2 | {EFFORT_L2_UNIT} |" in md
    assert not re.search(r"\d\.\d{7,}", md.split("## Results")[1].split("Thresholds")[0])
