"""The experiment grid (tuning/experiments.py), its report (tuning/report.py) and the flicker
measures (tuning/flicker.py): pure helpers on synthetic data, then a two-configuration
miniature of the grid (24 x 16 px, population 4, 1 generation, op-count time) that is resumed
and turned into a report."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

import mi_bandlimit  # noqa: F401  (sets up LLVM before drjit)
from mi_bandlimit.tuning.experiments import flicker as F
from mi_bandlimit.tuning.experiments import grid as E
from mi_bandlimit.tuning.experiments import report as R
from mi_bandlimit.tuning.experiments import summary as ES
from mi_bandlimit.tuning.experiments.report_tables import PAPER_PROTOCOL, protocol_label
from mi_bandlimit.tuning.run import UsageError


# ---------------------------------------------------------------------------------------
# the grid
# ---------------------------------------------------------------------------------------
def test_default_grid_is_21_planar_and_7_per_other_geometry():
    cfgs = E.grid()
    assert len(cfgs) == 42 and len(set(cfgs)) == 42
    planar = [c for c in cfgs if c.geometry == "plane"]
    assert len(planar) == 21 and {c.parallax for c in planar} == set(E.PARALLAX)
    assert {c.shader for c in cfgs} == set(E.PAPER_SHADERS)
    assert all(c.parallax == "none" for c in cfgs if c.geometry != "plane")
    small = E.grid(["bricks", "checkerboard"], ["plane"])
    assert [c.name for c in small] == ["bricks-plane-none", "checkerboard-plane-none", "bricks-plane-ripples",
                                       "checkerboard-plane-ripples", "bricks-plane-spheres",
                                       "checkerboard-plane-spheres"]
    assert len(E.grid(["zigzag"], ["sphere", "saddle"], ["none", "ripples"])) == 4


def test_bad_names_are_refused_with_what_is_allowed():
    with pytest.raises(UsageError, match="unknown shader 'brick'.*allowed: .*bricks"):
        E._split("bricks,brick", ("bricks", "zigzag"), "shader")
    assert E.main(["--only", "nope", "--list"]) == 2
    assert E.main(["--geometries", "torus", "--list"]) == 2
    with pytest.raises(UsageError, match="--width must be an integer"):
        E.Settings(width=2).check()


def test_transfer_pairs_need_both_geometries_tuned():
    cfgs = [E.Config("bricks", "plane"), E.Config("bricks", "sphere"), E.Config("bricks", "hyperboloid"),
            E.Config("zigzag", "plane"), E.Config("bricks", "plane", "ripples")]
    pairs = E.transfer_pairs(cfgs)
    assert ("bricks", "plane", "sphere") in pairs and ("bricks", "sphere", "plane") in pairs
    assert ("bricks", "plane", "hyperboloid") in pairs
    assert not any(a == "hyperboloid" for _, a, _ in pairs)       # not a transfer source
    assert not any(s == "zigzag" for s, _, _ in pairs)


# ---------------------------------------------------------------------------------------
# summary measures
# ---------------------------------------------------------------------------------------
def _curve(c=0.3, slope=-0.5, spps=(1, 2, 4, 8, 16, 32, 64)):
    return [{"spp": n, "error": c * n ** slope, "time": float(n)} for n in spps]


def test_spp_for_error_interpolates_and_extrapolates_in_log_log():
    curve = _curve()
    r = ES.spp_for_error(curve, 0.3 / 4)                  # error 0.3 n^-1/2: n = 16 exactly
    assert r["spp"] == pytest.approx(16.0) and r["time"] == pytest.approx(16.0) and not r["extrapolated"]
    r = ES.spp_for_error(curve, 0.3 / math.sqrt(5.0))     # between measured points
    assert r["spp"] == pytest.approx(5.0) and r["time"] == pytest.approx(5.0)
    r = ES.spp_for_error(curve, 0.3 / 16)                 # past 64 spp: n = 256
    assert r["spp"] == pytest.approx(256.0) and r["extrapolated"] and r["time"] == pytest.approx(256.0)
    assert ES.spp_for_error(curve, 1.0)["spp"] == 1.0     # already reached without supersampling
    flat = [{"spp": n, "error": 0.1, "time": float(n)} for n in (1, 2, 4)]
    assert ES.spp_for_error(flat, 0.05) is None           # a curve that does not fall: no estimate
    noisy = _curve()
    noisy[3]["error"] = 0.5                              # a noisy point above the envelope is ignored
    assert ES.spp_for_error(noisy, 0.3 / 4)["spp"] == pytest.approx(16.0)


def test_ss_error_at_time():
    curve = _curve()
    assert ES.ss_error_at_time(curve, 4.0) == pytest.approx(0.15)
    assert ES.ss_error_at_time(curve, 3.0) == pytest.approx(0.3 / math.sqrt(3.0))
    assert ES.ss_error_at_time(curve, 100.0) is None


def test_summarize_a_synthetic_run():
    front = [{"time": 0.9, "error": 0.2, "ops": 10, "compile_s": 0.1, "choices": {"default": {"rule": "none"}}},
             {"time": 1.8, "error": 0.05, "ops": 20, "compile_s": 0.2,
              "choices": {"default": {"rule": "gaussian"}, "nodes": {"n3": {"rule": "dorn"}}}},
             {"time": 3.5, "error": 0.02, "ops": 40, "compile_s": 0.4, "choices": {"default": {"rule": "box"}}}]
    base = {"plain": {"error": 0.3, "time": 1.0, "ops": 8, "status": "ok"},
            "dorn": {"error": 0.1, "time": 2.5, "status": "ok"},
            "gaussian": {"error": 0.04, "time": 3.0, "status": "ok"},
            "box": {"status": "failed", "time": None, "error": None},
            "supersample": [{"spp": n, "error": 0.3 * n ** -0.5, "time": float(n), "status": "ok"}
                            for n in (2, 4, 8, 16, 32, 64)]}
    res = {"frontier": front, "baselines": base, "generations": 1, "evaluations": 3,
           "config": {"genome": [["n1", "fract"], ["n2", "mul"], ["n3", "sub"]]}}
    records = [{"status": "ok", "time": 1.0, "genome": [["none", "zero", 8]] * 3},
               {"status": "ok", "time": 3.0, "genome": [["dorn", "zero", 8]] * 3},
               {"status": "ok", "time": 2.0, "genome": [["dorn", "zero", 8]] * 3}]
    row = ES.summarize(res, E.Config("bricks", "plane"), E.Settings(), records)
    assert row["timing_check"] == {"dorn": {"baseline": 2.5, "search": 3.0, "ratio": 1.2}}  # the first match
    assert row["no_aa_error"] == 0.3 and row["dorn"] == {"error": 0.1, "time": 2.5}
    assert row["best_1x"]["error"] == 0.2 and row["best_2x"]["error"] == 0.05 and row["best_4x"]["error"] == 0.02
    assert row["box"] is None
    ee = row["equal_error"]                      # 0.3 n^-1/2 = 0.05 -> n = 36, time 36, ours 1.8
    assert ee["ss_spp"] == pytest.approx(36.0) and ee["speedup"] == pytest.approx(20.0)
    assert row["equal_time"]["ratio"] == pytest.approx(0.5)   # best within Dorn's 2.5x: 0.05 / 0.1
    assert row["chosen"]["ops"] == 20 and row["chosen"]["rules"] == {"dorn": 1, "gaussian": 2}
    assert row["ss_error_at_2x"] == pytest.approx(0.3 / math.sqrt(2))


def test_protocol_label():
    label, mini = protocol_label({"width": 24, "height": 16, "population": 4, "generations": 1, "gt_spp": 16,
                                    "time_measure": "ops"})
    assert mini and "width 24 (paper: 480)" in label and "ground truth 16 spp" in label
    label, mini = protocol_label(dict(PAPER_PROTOCOL))
    assert not mini and label == "the paper's protocol"


# ---------------------------------------------------------------------------------------
# flicker measures
# ---------------------------------------------------------------------------------------
def test_flicker_measures():
    rng = np.random.default_rng(0)
    still = np.full((5, 4, 6, 3), 0.4)
    assert F.flicker(still) == 0.0
    moving = np.stack([np.full((4, 6, 3), 0.1 * k) for k in range(5)])
    assert F.flicker(moving) == pytest.approx(0.1)
    assert F.excess_flicker(moving, moving) == 0.0
    assert F.excess_flicker(still, moving) == pytest.approx(0.1)     # missing the motion is excess too
    noisy = moving + 0.05 * rng.standard_normal(moving.shape)
    assert F.excess_flicker(noisy, moving) > 0.05
    assert F.mean_error(moving + 0.05, moving) == pytest.approx(0.05)   # values stay within [0, 1]
    assert F.mean_error(moving + 2.0, moving) == pytest.approx(np.mean(1.0 - 0.1 * np.arange(5)))  # clamped
    with pytest.raises(ValueError, match="at least 2 frames"):
        F.flicker(still[:1])
    with pytest.raises(ValueError, match="differ in shape"):
        F.excess_flicker(still, still[:3])
    with pytest.raises(ValueError, match="frames must be >= 2"):
        F.FlickerSettings(frames=1).check()


def test_report_reads_a_runs_own_studies(tmp_path):
    """A run folder that keeps stability/stability.json (the paper run commits its studies) is
    where the report reads them; without one, results/<study> (the studies' default output)."""
    from mi_bandlimit.tuning.paths import RESULTS
    assert R.study_folder(tmp_path, "stability") == RESULTS / "stability"
    (tmp_path / "stability").mkdir()
    (tmp_path / "stability" / "stability.json").write_text("{}")
    assert R.study_folder(tmp_path, "stability") == tmp_path / "stability"
    assert R.study_folder(tmp_path, "flicker") == RESULTS / "flicker"


def test_flicker_tuned_program_keeps_its_calibrated_rho(tmp_path):
    """The tuned program of the flicker study is the frontier point at <= 2x with the calibrated
    rho of its 'sampled' nodes (without it the texture refuses to render the program)."""
    run = tmp_path / "runs" / "fire-plane-none"
    run.mkdir(parents=True)
    sampled = {"default": {"rule": "gaussian"}, "nodes": {"n59": {"rule": "gaussian", "rho": "sampled"}}}
    frontier = [{"time": 1.5, "error": 0.03, "choices": sampled, "rho_values": {"n59": 0.25}},
                {"time": 3.0, "error": 0.01, "choices": {"default": {"rule": "gaussian"}}}]
    (run / "frontier.json").write_text(json.dumps({"frontier": frontier, "config": {"width": 8, "height": 8}}))
    choices, source = F.tuned_choices(tmp_path, "fire", "none")
    assert choices["nodes"]["n59"] == {"rule": "gaussian", "rho": "sampled", "rho_value": 0.25}
    assert "0.0300 @ 1.50x" in source
    assert F.tuned_choices(tmp_path, "fire", "ripples")[0] is None


def test_flicker_study_in_miniature(tmp_path):
    s = F.FlickerSettings(frames=3, width=16, height=12, gt_spp=16, ss_spp=4, timing_width=32, timing_height=24)
    data = F.run([("sin_quadratic", "none")], s, results=tmp_path / "none", out=tmp_path / "fl",
                 docs=tmp_path / "docs", progress=False)
    st = data["configs"][0]
    assert st["tuned_source"].startswith("all-gaussian")
    assert set(st["methods"]) == set(F.METHODS)
    for m in F.METHODS:
        r = st["methods"][m]
        assert all(math.isfinite(r[k]) and r[k] >= 0 for k in ("flicker", "excess", "error"))
        assert math.isfinite(r["time"]) and r["time"] > 0          # relative to no AA, interleaved
        assert len(r["per_pair"]) == 2
    assert st["truth"]["flicker"] > 0              # the shader moves
    assert st["methods"]["no AA"]["excess"] > st["methods"]["tuned"]["excess"]
    assert (tmp_path / "docs" / "flicker.png").exists()
    md = F.table_markdown(data)
    assert md.count("\n") == 2 + len(F.METHODS)


# ---------------------------------------------------------------------------------------
# the miniature grid and its report
# ---------------------------------------------------------------------------------------
MINI = ["--only", "checkerboard", "--geometries", "plane,sphere", "--parallax", "none", "--width", "24",
        "--height", "16", "--population", "4", "--generations", "1", "--gt-spp", "16", "--time-measure", "ops",
        "--no-images", "--quiet"]


def test_miniature_grid_resumes_and_reports(tmp_path):
    out, cache = tmp_path / "exp", tmp_path / "cache"
    args = MINI + ["--out", str(out), "--cache", str(cache)]
    assert E.main(args) == 0
    rows = {p.parent.name: json.loads(p.read_text()) for p in (out / "runs").glob("*/summary.json")}
    assert set(rows) == {"checkerboard-plane-none", "checkerboard-sphere-none"}
    for name, row in rows.items():
        assert row["status"] == "ok", row.get("message")
        assert 0 < row["no_aa_error"] < 1
        assert row["dorn"]["error"] < row["no_aa_error"]           # Dorn everywhere antialiases a checkerboard
        assert row["chosen"]["ops"] > 0 and row["settings"]["width"] == 24
        assert (out / "runs" / name / "frontier.json").exists()
        assert [p["spp"] for p in row["supersampling"]] == [1, 2, 4, 8, 16, 32, 64]
    tr = sorted(p.parent.name for p in (out / "transfer").glob("*/summary.json"))
    assert tr == ["checkerboard-plane-to-sphere", "checkerboard-sphere-to-plane"]
    before = {p: p.stat().st_mtime_ns for p in out.rglob("summary.json")}

    # resumable: everything is skipped, nothing rewritten
    from mi_bandlimit.tuning.experiments.grid import Settings, grid, run_grid
    settings = Settings(width=24, height=16, population=4, generations=1, gt_spp=16, time_measure="ops")
    res = run_grid(grid(["checkerboard"], ["plane", "sphere"], ["none"]), settings, out, cache=cache,
                   progress=False, images=False)
    assert res["skipped"] == 4 and res["failed"] == 0
    assert {p: p.stat().st_mtime_ns for p in out.rglob("summary.json")} == before

    # other settings into the same folder: refused with a clear message
    assert E.main([a if a != "24" else "32" for a in args]) == 2

    # the report
    docs = tmp_path / "docs"
    md_path = R.build(out, docs, stability=tmp_path / "none", flicker=tmp_path / "none")
    md = md_path.read_text()
    assert "**Miniature run.**" in md and "width 24 (paper: 480)" in md
    for name, row in rows.items():
        line = next(l for l in md.splitlines() if l.startswith(f"| `{name}` |"))
        assert f"{row['no_aa_error']:.4f}" in line and f"{row['dorn']['error']:.4f}" in line
    assert "## Medians over the planar configurations" in md and "1 of the paper's 21" in md
    plane = rows["checkerboard-plane-none"]
    assert re.search(rf"\| no AA error \| {plane['no_aa_error']:.4f} \| 1 \|", md)
    assert "**quoted**: paper, arXiv version, Fig. 1 | 0.117 | 0.095 | 0.021" in md
    assert "| `bricks-plane-none` | measured here | not run" in md
    assert md.count("| checkerboard | plane -> sphere |") == 1 and "sphere -> plane" in md
    assert "python -m mi_bandlimit.tuning stability" in md and "python -m mi_bandlimit.tuning flicker" in md    # parts not run
    for img in ("results_errors.png", "results_ratios.png", "results_transfer.png", "results_chart_checkerboard.png"):
        assert (docs / img).exists() and f"]({img})" in md
    # every table row has as many cells as its header
    cells = None
    for l in md.splitlines():
        if l.startswith("|"):
            n = l.count("|")
            if cells is None:
                cells = n
            assert n == cells, l
        else:
            cells = None
