"""Tests of the digital-hardware sweeps of the robustness study (rate, noise, limits)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ppr_rs
from ppr_rs import robustness as rb
from ppr_rs import robustness_figures, robustness_hardware
from ppr_rs.monte_carlo import relative_ranges, sample_inputs
from ppr_rs.study import paired_success, success_rate

pytest.importorskip("matplotlib")

HW = ("rate", "noise", "limits")
FIGURES = ("sweep_rate.png", "sweep_noise.png", "sweep_limits.png")
TITLES = {
    "rate": "### Control rate",
    "noise": "### Encoder noise (differenced velocities)",
    "limits": "### Force and torque limits",
}


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweeps") / "out"
    argv = ["--out", str(out), "--quick", "--threads", "2", "--sweeps", "rate,noise,limits"]
    assert rb.main(argv) == 0
    return out


@pytest.fixture(scope="module")
def study() -> dict[str, Any]:
    cfg = rb.QUICK.replace(sweeps=HW, hw_n=6, threads=2, limit_factors=(2.0, 0.01))
    return {"cfg": cfg, **rb.run_study(cfg, log=lambda s: None)}


def _report(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "report.json").read_text())
    return data


def test_quick_run_writes_three_figures_and_sections(quick: Path) -> None:
    for name in FIGURES:
        assert (quick / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # only the hardware sweeps were asked for: no figure of the other sweeps
    assert not any((quick / name).exists() for name in rb.CLASSIC_FIGURES)
    assert sorted(p.name for p in quick.iterdir() if not p.name.startswith(".")) == sorted(
        rb.output_files(rb.QUICK.replace(sweeps=HW))
    )
    md = (quick / "report.md").read_text()
    assert "## Digital hardware" in md and "### Thresholds" in md
    for sweep in HW:
        assert TITLES[sweep] in md
        assert f"]({robustness_hardware.SWEEP_INFO[sweep]['figure']})" in md
    data = _report(quick)
    assert data["conditions"] == []
    assert set(data["hardware_sweeps"]) == {*HW, "baseline", "limit_peaks", "limit_base"}
    thresholds = [f for f in data["findings"] if f["aspect"] == "threshold"]
    assert [f["sweep"] for f in thresholds] == list(HW)
    for f in thresholds:
        assert f["text"] in md
    for name in ("lowest rate", "highest noise", "tightest limit"):
        assert name in md


def _md_success(md: str, title: str) -> list[tuple[str, float, float]]:
    """(label, success PBC, success flatness) from a sweep's table in report.md."""
    section = md.split(title, 1)[1].split("\n### ", 1)[0].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 9 and cells[1].endswith("%") and not cells[0].startswith("-"):
            rows.append((cells[0], float(cells[1][:-2]) / 100, float(cells[2][:-2]) / 100))
    return rows


def test_thresholds_match_the_success_tables(quick: Path) -> None:
    data = _report(quick)
    md = (quick / "report.md").read_text()
    cfg = rb.QUICK
    expected_levels = {
        "rate": sorted(cfg.rates, reverse=True),
        "noise": sorted(cfg.noise_levels),
        "limits": sorted(cfg.limit_factors, reverse=True),
    }
    for sweep in HW:
        d = data["hardware_sweeps"][sweep]
        rows = d["rows"]
        assert [r["level"] for r in rows] == expected_levels[sweep]  # easiest first
        table = _md_success(md, TITLES[sweep])
        assert [t[0] for t in table] == [r["label"] for r in rows]
        for k, col in (("pbc", 1), ("flatness", 2)):
            succ = [r["controllers"][k]["success_rate"] for r in rows]
            assert [t[col] for t in table] == pytest.approx(succ, abs=5e-3)
            # recomputed: the last level up to which every success rate is >= 95 %
            idx = -1
            for i, s in enumerate(succ):
                if s < 0.95:
                    break
                idx = i
            t = d["thresholds"][k]
            assert t["index"] == idx
            base = data["hardware_sweeps"]["baseline"][k]["success_rate"]
            rel = -1
            for i, s in enumerate(succ):
                if s < 0.95 * base:
                    break
                rel = i
            assert t["relative"]["index"] == rel
            assert t["relative"]["baseline_success_rate"] == base
            assert t["level"] == (rows[idx]["level"] if idx >= 0 else None)
            if idx >= 0:
                assert t["paired_rms_error"] == rows[idx]["paired_rms_error"]
                assert t["paired_success"] == rows[idx]["paired_success"]
                assert rows[idx]["label"] in next(
                    f["text"] for f in data["findings"] if f.get("sweep") == sweep
                )


def test_threshold_stops_at_the_first_shortfall() -> None:
    assert robustness_hardware.threshold([1.0, 0.96, 0.9, 1.0]) == 1
    assert robustness_hardware.threshold([1.0, 1.0]) == 1
    assert robustness_hardware.threshold([0.94, 1.0]) == -1
    assert robustness_hardware.threshold([0.95]) == 0
    assert robustness_hardware.threshold([float("nan"), 1.0]) == -1


def test_common_random_numbers(study: dict[str, Any]) -> None:
    cfg = study["cfg"]
    cells = study["hardware_cells"]
    sweeps = ["baseline"] + ["rate"] * 3 + ["noise"] * 2 + ["limits"] * 2
    assert [c.sweep for c in cells] == sweeps
    ctrls = study["controllers"]
    plants, x0s, _ = sample_inputs(
        ctrls["pbc"],
        cfg.hw_n,
        cfg.seed,
        relative_ranges(cfg.scenario.plant_params, 0.1),
        rb.x0_spec(cfg),
    )
    nominal = cfg.scenario.plant_params.as_array()
    ratio = plants / nominal
    assert np.all((ratio >= 0.9) & (ratio <= 1.1)) and np.ptp(ratio, axis=0).min() > 0.01
    for c in cells:
        for k in ("pbc", "flatness"):
            np.testing.assert_array_equal(c.runs[k].plant, plants)
            np.testing.assert_array_equal(c.runs[k].x0, x0s)
            assert c.runs[k].seed == cfg.seed
    # the same sensor and the same delay for both controllers in each cell
    for c in cells:
        if c.sweep != "limits":
            assert c.settings["pbc"] == c.settings["flatness"]


def test_both_controllers_read_the_same_noise(study: dict[str, Any]) -> None:
    """In the noise sweep both controllers draw each sample's noise from the same stream; a
    re-run of a sample on its own, from that stream, gives the reported metrics."""
    cfg = study["cfg"]
    noise = [c for c in study["hardware_cells"] if c.sweep == "noise"]
    seeds = {c.runs[k].noise_seed for c in noise for k in ("pbc", "flatness")}
    assert len(seeds) == 1
    for c in noise:
        for k, ctrl in study["controllers"].items():
            mc = c.runs[k]
            for i in (0, cfg.hw_n - 1):
                kw = mc.sample_kwargs(i)
                assert kw["noise_sample"] == i and kw["sensor"].noise_q == (c.level,) * 4
                assert kw["sensor"].velocity == "difference"
                res = ppr_rs.simulate(ctrl, t_final=mc.t_final, dt=mc.dt, **kw)
                got = ppr_rs.metrics.compute(res)["rms_error"]
                assert got == pytest.approx(mc.metrics["rms_error"][i], rel=1e-12, abs=0)
                # another sample's stream gives another result: the check can tell them apart
                kw["noise_sample"] = i + 1
                res = ppr_rs.simulate(ctrl, t_final=mc.t_final, dt=mc.dt, **kw)
                other = ppr_rs.metrics.compute(res)["rms_error"]
                assert abs(other - got) > 1e-9 * got


def test_limits_are_factors_of_each_controllers_peaks(study: dict[str, Any]) -> None:
    cfg = study["cfg"]
    peaks = study["data"]["hardware_sweeps"]["limit_peaks"]
    for k, ctrl in study["controllers"].items():
        res = ppr_rs.simulate(ctrl, x0=cfg.scenario.initial_state(), t_final=cfg.t_final, dt=cfg.dt)
        assert peaks[k] == pytest.approx(np.max(np.abs(res.u), axis=0).tolist(), rel=1e-12)
    for c in (c for c in study["hardware_cells"] if c.sweep == "limits"):
        for k in ("pbc", "flatness"):
            limit = c.settings[k]["actuator"]["limit"]
            assert limit == pytest.approx([c.level * max(p, 1e-6) for p in peaks[k]])
    common = rb.QUICK.replace(limit_reference="common")
    base = robustness_hardware._limit_base(common, peaks)
    assert (
        base["pbc"]
        == base["flatness"]
        == [max(peaks["pbc"][j], peaks["flatness"][j]) for j in range(3)]
    )


def test_a_very_tight_limit_fails_where_twice_the_peak_succeeds(study: dict[str, Any]) -> None:
    cfg = study["cfg"]
    lim = {c.level: c for c in study["hardware_cells"] if c.sweep == "limits"}
    for k in ("pbc", "flatness"):
        loose = success_rate(lim[2.0].runs[k], cfg.success_tol)
        tight = success_rate(lim[0.01].runs[k], cfg.success_tol)
        assert tight == 0.0 < loose, k  # 1 % of the peak cannot move the robot 1.4 m
        assert np.all(
            lim[0.01].runs[k].metrics["rms_error"] > lim[2.0].runs[k].metrics["rms_error"]
        )


def test_paired_success_difference(study: dict[str, Any]) -> None:
    cfg = study["cfg"]
    for c in study["hardware_cells"]:
        a, b = c.runs["pbc"], c.runs["flatness"]
        ok_a = ~a.diverged & (np.nan_to_num(a.metrics["final_error"], nan=np.inf) <= 1e-2)
        ok_b = ~b.diverged & (np.nan_to_num(b.metrics["final_error"], nan=np.inf) <= 1e-2)
        ps = paired_success(a, b, cfg.success_tol, np.random.default_rng(1), 300)
        assert ps["diff"] == pytest.approx(np.mean(ok_b) - np.mean(ok_a))
        assert ps["only_a"] == int(np.sum(ok_a & ~ok_b))
        assert ps["only_b"] == int(np.sum(ok_b & ~ok_a))
        lo, hi = ps["ci"]
        assert lo <= ps["diff"] <= hi
        if ps["only_a"] == ps["only_b"] == 0:
            assert lo == hi == 0.0


def _strip_run_fields(v: Any) -> Any:
    """report.json without what describes the run rather than the results."""
    if isinstance(v, dict):
        return {
            k: _strip_run_fields(x) for k, x in v.items() if k not in ("generated", "wall_time_s")
        }
    if isinstance(v, list):
        return [_strip_run_fields(x) for x in v]
    return v


def _tiny(out: Path, seed: int) -> dict[str, Any]:
    argv = [
        "--out",
        str(out),
        "--quick",
        "--threads",
        "2",
        "--sweeps",
        "rate,noise,limits",
        "--sweep-samples",
        "4",
        "--rates",
        "100,20",
        "--noise-levels",
        "0,1e-3",
        "--seed",
        str(seed),
    ]
    assert rb.main(argv) == 0
    return _strip_run_fields(_report(out))  # type: ignore[no-any-return]


def test_same_seed_same_report(tmp_path: Path) -> None:
    first = _tiny(tmp_path / "a", 5)
    again = _tiny(tmp_path / "b", 5)
    assert json.dumps(first, sort_keys=True) == json.dumps(again, sort_keys=True)
    other = _tiny(tmp_path / "c", 6)
    assert other["hardware_sweeps"] != first["hardware_sweeps"]
    # report.md too, past its first lines (the command with its --out, the date, the time)
    md_a = (tmp_path / "a" / "report.md").read_text()
    md_b = (tmp_path / "b" / "report.md").read_text()
    assert md_a.split("## Setup", 1)[1] == md_b.split("## Setup", 1)[1]


def test_figures_have_units_log_axes_and_both_controllers(study: dict[str, Any]) -> None:
    figs = robustness_figures.hardware_figures(study["hardware_cells"], study["cfg"])
    assert sorted(figs) == sorted(FIGURES)
    units = {"sweep_rate.png": "[Hz]", "sweep_noise.png": "[rad", "sweep_limits.png": "peak [–]"}
    for name, fig in figs.items():
        ax_s, ax_e = fig.axes[:2]
        for ax in (ax_s, ax_e):
            assert ax.get_xscale() == "log" and units[name] in ax.get_xlabel(), name
        assert "[%]" in ax_s.get_ylabel() and "[m, rad]" in ax_e.get_ylabel()
        assert ax_e.get_yscale() == "log"
        gids = {ln.get_gid() for ax in (ax_s, ax_e) for ln in ax.lines}
        for k in ("pbc", "flatness"):
            assert {f"success_{k}", f"p50_{k}", f"p95_{k}"} <= gids, name
    # a noise level of 0 is drawn at the left edge and labelled 0
    cells = [c for c in study["hardware_cells"] if c.sweep == "noise"]
    zero = robustness_hardware.HardwareCell("noise", 0.0, "σ = 0", cells[0].settings, cells[0].runs)
    fig = robustness_figures.hardware_figures([zero, *cells], study["cfg"])["sweep_noise.png"]
    labels = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    assert labels[0] == "0"
    x = np.asarray(fig.axes[0].lines[0].get_xdata(), dtype=float)
    assert 0 < x[0] < min(c.level for c in cells)


def test_success_values_in_the_figure_are_the_reported_ones(study: dict[str, Any]) -> None:
    figs = robustness_figures.hardware_figures(study["hardware_cells"], study["cfg"])
    d = study["data"]["hardware_sweeps"]["limits"]
    ax = figs["sweep_limits.png"].axes[0]
    line = next(ln for ln in ax.lines if ln.get_gid() == "success_flatness")
    by_level = {r["level"]: 100 * r["controllers"]["flatness"]["success_rate"] for r in d["rows"]}
    assert dict(
        zip(
            np.asarray(line.get_xdata()).tolist(),
            np.asarray(line.get_ydata()).tolist(),
            strict=True,
        )
    ) == pytest.approx(by_level)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sweeps", "rate,speed"], "sweeps"),
        (["--rates", "0,100"], "--rates"),
        (["--rates", "300"], "rates"),
        (["--noise-levels", "-1e-3"], "--noise-levels"),
        (["--limit-factors", "nan"], "--limit-factors"),
        (["--limit-reference", "mine"], "--limit-reference"),
        (["--sweep-samples", "0"], "--sweep-samples"),
    ],
)
def test_bad_sweep_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    out = tmp_path / "out"
    assert rb.main(["--out", str(out), "--quick", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


def test_config_validation_names_the_field() -> None:
    cfg = rb.StudyConfig()
    for bad, field in (
        ({"hw_n": 0}, "hw_n"),
        ({"hw_uncertainty": 1.0}, "hw_uncertainty"),
        ({"rates": ()}, "rates"),
        ({"rates": (100.0, 100.0)}, "rates"),
        ({"rates": (300.0,)}, "rates"),
        ({"noise_levels": (-1e-3,)}, r"noise_levels\[0\]"),
        ({"limit_factors": (0.0,)}, r"limit_factors\[0\]"),
        ({"limit_reference": "mine"}, "limit_reference"),
        ({"noise_rate": 300.0}, "noise_rate"),
        ({"rate_delay": -1}, "rate_delay"),
        ({"sweeps": ("rate", "speed")}, "sweeps"),
        ({"sweeps": ()}, "sweeps"),
    ):
        with pytest.raises((TypeError, ValueError), match=field):
            cfg.replace(**bad)
    # rates the step cannot realise are left out of the sweep (and the report says so)
    mixed = cfg.replace(rates=(1000.0, 300.0, 20.0))
    assert robustness_hardware.usable_rates(mixed) == (1000.0, 20.0)
    assert mixed.n_hardware_cells == 2 + len(cfg.noise_levels) + len(cfg.limit_factors)


def test_samples_option_sets_the_sweep_samples_unless_given() -> None:
    parser = rb.build_parser()
    cfg = rb.config_from_args(parser.parse_args(["--out", "x", "--samples", "7"]))
    assert cfg.n == 7 and cfg.hw_n == 7
    cfg = rb.config_from_args(
        parser.parse_args(["--out", "x", "--samples", "7", "--sweep-samples", "3"])
    )
    assert cfg.n == 7 and cfg.hw_n == 3
    cfg = rb.config_from_args(parser.parse_args(["--out", "x", "--sweeps", "limits,rate"]))
    assert cfg.sweeps == ("rate", "limits") and cfg.active_sweeps == ("rate", "limits")
    assert rb.config_from_args(parser.parse_args(["--out", "x"])).hw_n == rb.StudyConfig().hw_n


def test_output_files_follow_the_sweeps() -> None:
    every = rb.output_files(rb.StudyConfig())
    assert every == rb.OUTPUT_FILES and set(FIGURES) <= set(every)
    classic = rb.output_files(rb.StudyConfig(sweeps=("uncertainty",)))
    assert not set(FIGURES) & set(classic) and set(rb.CLASSIC_FIGURES) <= set(classic)
    one = rb.output_files(rb.StudyConfig(sweeps=("noise",)))
    assert one == ("report.md", "report.json", "sweep_noise.png")
