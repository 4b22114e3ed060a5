"""The paper run (``experiments --paper``): the 63-configuration grid with per-geometry budgets,
its compact results kept under version control, a resume from a copy of them on a machine
without caches, and the report of a partial run. At tiny settings (48 x 32 px, population 4,
op-count time)."""

from __future__ import annotations

import json
import shutil

import pytest

import mi_bandlimit  # noqa: F401  (sets up LLVM before drjit)
from mi_bandlimit.tuning import checkpoint
from mi_bandlimit.tuning.experiments import grid as E
from mi_bandlimit.tuning.experiments import report as R


def test_paper_grid_is_63_configurations_on_plane_sphere_saddle():
    cfgs = E.paper_grid()
    assert len(cfgs) == 63 and len(set(cfgs)) == 63
    assert {c.geometry for c in cfgs} == {"plane", "sphere", "saddle"}        # the paper's hyperboloid is the saddle
    for g in ("plane", "sphere", "saddle"):
        mine = [c for c in cfgs if c.geometry == g]
        assert len(mine) == 21 and {c.parallax for c in mine} == set(E.PARALLAX)
    order = E.groups(cfgs)
    assert [s for s, _ in order] == list(E.PAPER_SHADERS)
    first = order[0][1]
    assert all(isinstance(x, E.Config) for x in first[:9]) and all(isinstance(x, tuple) for x in first[9:])
    assert len(first) == 9 + 6                                    # its 9 configurations, then its 6 transfers


def test_paper_settings_give_each_geometry_its_budget():
    s = E.settings_from(E.parser().parse_args(["--paper"]))
    assert (s.width, s.height, s.gt_spp, s.reference_samples, s.compact) == (480, 320, 1024, 1024, True)
    assert s.budget("plane") == E.FULL and s.budget("sphere") == E.SHORT and s.budget("saddle") == E.SHORT
    plane, sphere = s.key_for(E.Config("bricks", "plane")), s.key_for(E.Config("bricks", "sphere"))
    assert (plane["population"], plane["generations"]) == E.FULL
    assert (sphere["population"], sphere["generations"]) == E.SHORT
    s2 = E.settings_from(E.parser().parse_args(["--paper", "--width", "48", "--curved-generations", "2"]))
    assert s2.width == 48 and s2.budget("saddle") == (E.SHORT[0], 2)
    plain = E.settings_from(E.parser().parse_args(["--short"]))
    assert plain.curved is None and plain.budget("sphere") == E.SHORT and not plain.compact
    with pytest.raises(E.UsageError, match="--curved-population must be at least 2"):
        E.Settings(curved=(1, 3)).check()


def test_compressed_json_round_trip_and_replaces_the_plain_file(tmp_path):
    p = tmp_path / "frontier.json"
    checkpoint.write_json(p, {"a": [1, 2.5, None]})
    assert checkpoint.json_path(p) == p
    written = checkpoint.write_json(p, {"a": [1, 2.5, float("inf")]}, compress=True)
    assert written.name == "frontier.json.gz" and not p.exists()
    assert checkpoint.read_json(p) == {"a": [1, 2.5, None]}
    with pytest.raises(FileNotFoundError, match="nor missing.json.gz"):
        checkpoint.read_json(tmp_path / "missing.json")


TINY = ["--paper", "--only", "checkerboard", "--geometries", "plane,sphere", "--parallax", "none",
        "--width", "48", "--height", "32", "--gt-spp", "16", "--population", "4", "--generations", "2",
        "--curved-population", "4", "--curved-generations", "1", "--time-measure", "ops",
        "--reference-samples", "16", "--no-images", "--quiet"]


def _settings():
    return E.settings_from(E.parser().parse_args(TINY))


def test_paper_run_resumes_from_a_copy_without_caches_and_reports_partially(tmp_path):
    out, cache = tmp_path / "paper", tmp_path / "cache"
    assert E.main(TINY + ["--out", str(out), "--cache", str(cache)]) == 0
    rows = {n: json.loads((out / "runs" / n / "summary.json").read_text())
            for n in ("checkerboard-plane-none", "checkerboard-sphere-none")}
    gens = {}
    for name, row in rows.items():
        assert row["status"] == "ok", row.get("message")
        ck = checkpoint.load(out / "runs" / name)
        gens[name] = len(ck["search"]["populations"])
        assert row["tuning"]["evaluations"] == len(ck["search"]["records"])
        assert row["tuning"]["compile_s"] > 0 and row["wall_s"] > 0
        assert row["run"]["host"] and row["run"]["cores"] >= 1 and "commit" in row["run"]
        assert row["dorn2015"]["error"] > 0 and row["equal_time_2015"] is not None
        assert 0 < row["split"]["rule_error"] < 1 and 0 < row["split"]["footprint_error"] < 1
        assert (out / "runs" / name / "checkpoint.json.gz").exists()
        assert (out / "runs" / name / "frontier.json.gz").exists()
    assert gens == {"checkerboard-plane-none": 2, "checkerboard-sphere-none": 1}     # per-geometry budgets
    assert rows["checkerboard-plane-none"]["settings"]["generations"] == 2
    assert rows["checkerboard-sphere-none"]["settings"]["generations"] == 1
    # the committed folder: compact, no images, no ground truth
    files = [p for p in out.rglob("*") if p.is_file()]
    assert not [p for p in files if p.suffix in (".png", ".npy", ".tmp")]
    assert sum(p.stat().st_size for p in files) < 200_000
    assert (out / ".gitignore").read_text().strip().endswith("*.tmp")
    meta = json.loads((out / "run.json").read_text())
    assert meta["groups"]["checkerboard"]["done"] is True
    # the transfer re-rendered the plane's frontier on the sphere with the sphere's own baselines
    tr = checkpoint.read_json(out / "transfer" / "checkerboard-plane-to-sphere" / "frontier.json")
    own = checkpoint.read_json(out / "runs" / "checkerboard-sphere-none" / "frontier.json")
    assert tr["baselines"]["supersample"] == own["baselines"]["supersample"]

    # a new machine: the folder copied, no cache. Nothing is tuned or rendered again.
    copy, cache2 = tmp_path / "copy", tmp_path / "cache2"
    shutil.copytree(out, copy)
    before = {p.relative_to(copy): p.read_bytes() for p in copy.rglob("*") if p.is_file() and p.name != "run.json"}
    configs = E.paper_grid(["checkerboard"], ["plane", "sphere"], ["none"])
    res = E.run_grid(configs, _settings(), copy, cache=cache2, progress=False, images=False)
    assert res["skipped"] == 4 and res["failed"] == 0
    assert not cache2.exists() or not list(cache2.rglob("truth-*.npy"))
    assert {p.relative_to(copy): p.read_bytes() for p in copy.rglob("*") if p.is_file() and p.name != "run.json"} == before

    # interrupted after the sphere's tuning, before its summary: its search is not run again
    (copy / "runs" / "checkerboard-sphere-none" / "summary.json").unlink()
    records = len(checkpoint.load(copy / "runs" / "checkerboard-sphere-none")["search"]["records"])
    res = E.run_grid(configs, _settings(), copy, cache=cache2, progress=False, images=False)
    assert res["skipped"] == 3 and res["failed"] == 0
    sessions = json.loads((copy / "run.json").read_text())["sessions"]
    assert len(sessions) == 3 and all(x["finished"] and x["host"] for x in sessions)
    again = json.loads((copy / "runs" / "checkerboard-sphere-none" / "summary.json").read_text())
    assert again["tuning"]["evaluations"] == records == rows["checkerboard-sphere-none"]["tuning"]["evaluations"]
    assert again["best_2x"] == rows["checkerboard-sphere-none"]["best_2x"]

    # the report of a partial run: the plan names a configuration that has not finished
    meta = json.loads((copy / "run.json").read_text())
    meta["configs"].append("checkerboard-saddle-none")
    (copy / "run.json").write_text(json.dumps(meta))
    docs = tmp_path / "docs"
    md = R.build(copy, docs, stability=tmp_path / "none", flicker=tmp_path / "none").read_text()
    assert "Planned but not finished (1; **a partial run**" in md and "`checkerboard-saddle-none`" in md
    assert "2 are finished in this run (1 of the 21 planar ones)" in md
    assert "## The targets" in md and ("MISS" in md or "PASS" in md)
    assert "*\"Typically significantly less error than Dorn et al.\"*" in md
    assert "`bricks-plane-none` is not in this run" in md
    plane = rows["checkerboard-plane-none"]
    line = next(l for l in md.splitlines() if l.startswith("| `checkerboard-plane-none` | 0."))
    assert f"{plane['dorn2015']['error']:.4f}" in line and f"{plane['gaussian']['error']:.4f}" in line
    assert f"| `checkerboard-plane-none` | {plane['split']['error']:.4f} | {plane['split']['rule_error']:.4f} |" in md
    for img in ("results_chart_checkerboard.png", "results_gallery.png"):
        assert (docs / img).exists() and f"]({img})" in md
    cells = None
    for l in md.splitlines():
        if l.startswith("|"):
            n = l.count("|")
            cells = n if cells is None else cells
            assert n == cells, l
        else:
            cells = None

    # a group is done only when every planned configuration of its shader is (run.json's plan
    # spans invocations: the mappings may run after the shader's configurations without one)
    res = E.run_grid(configs, _settings(), copy, cache=cache2, progress=False, images=False)
    assert res["skipped"] == 4 and res["failed"] == 0
    group = json.loads((copy / "run.json").read_text())["groups"]["checkerboard"]
    assert group["done"] is False and group["missing"] == ["checkerboard-saddle-none"]


def test_why_lines_split_the_targets_by_mapping():
    """The report's "why" table: medians per parallax mapping, the rule error over SS 16's error
    read from each row (a mapping whose rules miss shows a ratio near 1, one without near 0)."""
    from mi_bandlimit.tuning.experiments.report_claims import why_lines

    def row(name, parallax, rule, speedup):
        return {"name": name, "status": "ok", "config": {"parallax": parallax}, "no_aa_error": 0.1,
                "gaussian": {"error": rule, "time": 2.0}, "best_2x": {"error": rule, "time": 1.5},
                "split": {"rule_error": rule, "footprint_error": 0.002},
                "equal_error": {"speedup": speedup, "mark": ""},
                "equal_time_2015": {"ratio": 0.5},
                "supersampling": [{"spp": 16, "error": 0.02}]}
    rows = [row("a-plane-none", "none", 0.002, 40.0), row("b-plane-none", "none", 0.004, 20.0),
            row("a-plane-spheres", "spheres", 0.02, 1.5)]
    lines = why_lines(rows)
    assert len(lines) == 4 and lines[2].startswith("| none | 2 | 30.00 |")
    assert lines[2].split(" | ")[6] == "0.15" and lines[3].split(" | ")[6] == "1.00"     # rule / SS 16
    assert lines[3].split(" | ")[7] == "0.10" and why_lines([]) == []                     # footprint / SS 16
