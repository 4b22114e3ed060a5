"""The tuner on real renders: a tiny run (32x24, population 6, 2 generations) through the
``bandlimited`` texture and the project's plane scene."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

from mi_bandlimit.tuning import checkpoint, cli, run  # noqa: E402
from mi_bandlimit.tuning.fitness import SCENES, Problem, ProblemError, RenderFitness, rms_error  # noqa: E402
from mi_bandlimit.tuning.search import SearchConfig, is_dominated  # noqa: E402

SIZE = dict(width=32, height=24, gt_spp=64)
CFG = dict(population=6, generations=2, seed=0)
KW = dict(progress=False, samples=(2, 4))


def fitness(cache, **kw):
    return RenderFitness(Problem("checker", "plane", "none", time_measure="ops", **{**SIZE, **kw}), cache=cache)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    out = root / "run"
    res = run.tune(fitness(root / "cache"), out, SearchConfig(**CFG), **KW)
    return root, out, res


def test_tiny_run_frontier_and_baselines(tiny):
    root, out, res = tiny
    recs = checkpoint.load(out)["search"]["records"]
    pts = [(r["time"], r["error"]) for r in recs if r["status"] == "ok"]
    assert len(recs) >= 6 + 4 and res["generations"] == 2
    assert res["frontier"]
    for p in res["frontier"]:
        assert not is_dominated((p["time"], p["error"]), pts)
    b = res["baselines"]
    for k in ("plain", "dorn", "gaussian", "box"):
        assert b[k]["status"] == "ok" and b[k]["error"] > 0, k
    # ops: the plain baseline renders the reference kernel itself, op for op
    assert b["plain"]["time_measured"] == 1.0 and b["plain"]["ops"] > 0
    ss = b["supersample"]
    assert [p["spp"] for p in ss] == [2, 4, 8, 16, 32, 64] and all(p["status"] == "ok" for p in ss)
    assert ss[-1]["error"] < ss[0]["error"] < b["plain"]["error"]     # supersampling converges
    assert min(p["error"] for p in res["frontier"]) < 0.5 * b["plain"]["error"]
    # every frontier program was timed again after the search (ops: exactly the search's figure)
    assert all(p["retimed"] and p["time"] == p["search_time"] for p in res["frontier"])
    for f in ("chart.png", "chart_cost.png", "images.png", "frontier.json"):
        assert (out / f).stat().st_size > 0


def test_choice_file_renders_to_recorded_error(tiny):
    root, out, res = tiny
    truth = fitness(root / "cache").truth()
    for p in res["frontier"]:
        path = out / p["choices_file"]
        scene = mi.load_file(str(SCENES / "plane.xml"), shader="checker", rule=str(path),
                             width=str(SIZE["width"]), height=str(SIZE["height"]))
        img = np.array(mi.render(scene, spp=1))
        assert rms_error(img, truth) == pytest.approx(p["error"], rel=1e-6, abs=1e-9)
        # the texture's `choices` property takes the same file
        tex = mi.load_dict({"type": "bandlimited", "shader": "checker", "choices": str(path)})
        want = json.loads(path.read_text())
        got = tex.program.choice_dict()
        for nid, c in got["nodes"].items():
            w = want["nodes"].get(nid, want["default"])
            assert (c["rule"], c["samples"] if c["rule"] == "mc" else 0) == \
                   (w["rule"], w["samples"] if w["rule"] == "mc" else 0), nid


def test_same_seed_same_genomes_and_resume(tiny, tmp_path):
    root, out, _ = tiny
    part = tmp_path / "part"
    run.tune(fitness(root / "cache"), part, SearchConfig(**CFG), **KW, images=False, max_generations=1)
    first = checkpoint.load(part)["search"]
    assert len(first["populations"]) == 1
    run.tune(fitness(root / "cache"), part, SearchConfig(**CFG), **KW, images=False, resume=True)
    a, b = checkpoint.load(out)["search"], checkpoint.load(part)["search"]
    assert b["records"][:len(first["records"])] == first["records"]          # nothing lost
    assert [r["genome"] for r in a["records"]] == [r["genome"] for r in b["records"]]
    assert [(r["time"], r["error"]) for r in a["records"]] == [(r["time"], r["error"]) for r in b["records"]]
    assert a["populations"] == b["populations"]


def test_dask_executor(tiny):
    distributed = pytest.importorskip("distributed")
    root, out, _ = tiny
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        ex = client.get_executor()
        fit = fitness(root / "cache")
        res = ex.submit(fit, {"default": {"rule": "box", "rho": "zero", "samples": 8}, "nodes": {}}).result()
    ref = checkpoint.load(out)["baselines"]["box"]
    assert res["error"] == pytest.approx(ref["error"], rel=1e-6), (res, ref)
    assert res["ops"] == ref["ops"], (res, ref)


def test_render_time_measure(tmp_path):
    fit = RenderFitness(Problem("checker", "plane", "none", repeats=2, **SIZE), cache=tmp_path)
    plain = fit.baseline("plain")
    gaussian = {"default": {"rule": "gaussian", "rho": "zero", "samples": 8}, "nodes": {}}
    g = fit(gaussian)
    for r in (plain, g):
        assert math.isfinite(r["time"]) and r["time"] > 0 and r["plain_ms"] > 0 and r["render_ms"] > 0
    # the plain render timed against itself, interleaved: 1 up to noise (wide margin: a loaded CI)
    assert 1 / 3 < plain["time_measured"] < 3
    assert g["ops"] > plain["ops"] and g["compile_s"] >= 0
    # the search times with `repeats` pairs; reported times (baselines, re-timing) with >= 5
    again = fit.retime(gaussian)
    assert (g["pairs"], plain["pairs"], again["pairs"]) == (2, 5, 5)
    assert again["error"] == g["error"] and again["ops"] == g["ops"]
    # an all-`none` program costs about what the plain shader costs (wide margin: a loaded CI)
    none = fit.retime({"default": {"rule": "none", "rho": "zero", "samples": 8}, "nodes": {}})
    assert none["time"] < 3.0 and none["error"] == pytest.approx(plain["error"], abs=1e-6)


def test_supersampling_timing_is_the_faster_protocol(tmp_path):
    """Supersampling at N spp is timed as the faster of one N-spp render and N accumulated 1-spp
    renders, interleaved with plain; 16x the samples is slower than plain by a wide margin."""
    fit = RenderFitness(Problem("checker", "plane", "none", width=120, height=80, gt_spp=16, repeats=2),
                        cache=tmp_path)
    ss = fit.baseline("supersample", 16)
    assert ss["time"] == min(ss["one_render"], ss["accumulated"]) and ss["pairs"] == 5
    assert ss["how"] == ("one render" if ss["one_render"] <= ss["accumulated"] else "accumulated 1-spp renders")
    assert ss["time"] > 2.0, ss


def test_failing_candidate_raises_clearly(tiny):
    root, _, _ = tiny
    with pytest.raises(RuntimeError, match="n999"):
        fitness(root / "cache")({"default": {"rule": "gaussian"}, "nodes": {"n999": {"rule": "dorn"}}})


@pytest.mark.parametrize("argv, msg", [
    (["--shader", "nope"], "unknown shader 'nope'; allowed: checkerboard"),
    (["--shader", "checker", "--geometry", "torus"], "unknown geometry 'torus'; allowed: plane, sphere, saddle, hyperboloid"),
    (["--shader", "checker", "--parallax", "waves"], "unknown parallax 'waves'; allowed: none, ripples, spheres"),
])
def test_cli_bad_input(argv, msg, tmp_path, capsys):
    args = ["tune", "--geometry", "plane", "--out", str(tmp_path / "o"), "--quiet", *argv]
    assert cli.main(args) == 2
    assert msg in capsys.readouterr().err


def test_cli_refuses_other_configuration(tiny, capsys):
    root, out, _ = tiny
    args = ["tune", "--shader", "checker", "--geometry", "sphere", "--out", str(out), "--resume", "--quiet",
            "--width", "32", "--height", "24", "--gt-spp", "64", "--cache", str(root / "cache")]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "another tuning configuration" in err and "geometry: checkpoint 'plane', requested 'sphere'" in err


def test_problem_errors():
    with pytest.raises(ProblemError, match="width must be an integer"):
        Problem("checker", width=2).check()
    with pytest.raises(ProblemError, match="time_measure"):
        Problem("checker", time_measure="wall").check()


def test_cli_scheduler_and_report(tiny, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    root, _, _ = tiny
    out = tmp_path / "dask"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        args = ["tune", "--shader", "checker", "--geometry", "plane", "--out", str(out), "--quiet",
                "--population", "6", "--generations", "1", "--width", "32", "--height", "24",
                "--gt-spp", "64", "--time-measure", "ops", "--no-images", "--cache", str(root / "cache"),
                "--scheduler", cluster.scheduler_address]
        assert cli.main(args) == 0
    res = json.loads((out / "frontier.json").read_text())
    assert res["generations"] == 1 and res["frontier"] and res["failed"] == 0
    (out / "chart.png").unlink()
    assert cli.main(["report", str(out), "--no-images"]) == 0
    assert (out / "chart.png").exists()
    assert cli.main(["tune", "--shader", "checker", "--geometry", "plane", "--out", str(out), "--quiet",
                     "--population", "6", "--generations", "1", "--width", "32", "--height", "24",
                     "--gt-spp", "64", "--time-measure", "ops", "--cache", str(root / "cache")]) == 2
    assert "--resume" in capsys.readouterr().err


def test_cli_transfer_to_sphere(tiny, tmp_path, capsys):
    root, out, res = tiny
    dst = tmp_path / "to-sphere"
    args = ["transfer", "--from", str(out), "--geometry", "sphere", "--out", str(dst), "--quiet",
            "--no-images", "--cache", str(root / "cache")]
    assert cli.main(args) == 0
    t = json.loads((dst / "frontier.json").read_text())
    assert t["config"]["geometry"] == "sphere" and t["config"]["width"] == SIZE["width"]
    assert t["config"]["time_measure"] == "ops"                     # kept from the source run
    assert len(t["frontier"]) == len(res["frontier"])
    assert all(p["status"] == "ok" and p["error"] > 0 for p in t["frontier"])
    assert (dst / "chart.png").exists() and (dst / t["frontier"][0]["choices_file"]).exists()
    assert cli.main(["transfer", "--from", str(tmp_path / "none"), "--geometry", "sphere",
                     "--out", str(dst)]) == 2
    assert "no frontier.json" in capsys.readouterr().err


def test_sampled_rho_genes_are_calibrated_and_written(tiny):
    """A program with 'sampled' rho genes is calibrated on the scene; its choice file carries the
    constants (rho_value) and renders, without calibration, to the error the tuner recorded."""
    root, out, _ = tiny
    fit = fitness(root / "cache")
    choices = {"default": {"rule": "gaussian", "rho": "sampled", "samples": 2}, "nodes": {}}
    r = fit(choices)
    assert r["rho_values"] and all(-1.0 <= v <= 1.0 for v in r["rho_values"].values())
    path = root / "sampled.json"
    path.write_text(json.dumps(run.with_rho_values(choices, r["rho_values"])))
    scene = mi.load_file(str(SCENES / "plane.xml"), shader="checker", rule=str(path),
                         width=str(SIZE["width"]), height=str(SIZE["height"]))
    img = np.array(mi.render(scene, spp=1))
    assert rms_error(img, fit.truth()) == pytest.approx(r["error"], rel=1e-5, abs=1e-7)


def test_images_of_sampled_programs_render(tiny):
    """images.png renders frontier programs from their genome alone: sampled genes must be
    calibrated there too (a whole configuration failed on it once)."""
    root, _, _ = tiny
    fit = fitness(root / "cache")
    img = fit.image({"choices": {"default": {"rule": "gaussian", "rho": "sampled", "samples": 2}, "nodes": {}}})
    assert img.shape[:2] == (SIZE["height"], SIZE["width"]) and np.all(np.isfinite(img))
