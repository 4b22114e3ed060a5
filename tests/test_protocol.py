"""``python -m mi_bandlimit.protocol``: the equal-error speed-up logic and the table at a tiny size."""

from __future__ import annotations

import json
import math

import pytest

from mi_bandlimit import protocol

# a supersampling curve whose error halves for every 4x samples and whose time is the sample count
POWER_LAW = [(0.2 / math.sqrt(n), float(n)) for n in (1, 2, 4, 8, 16, 32, 64)]


def test_equal_error_time_interpolates_log_log():
    # on a power law, log-log interpolation is exact between any two points
    for n in (1.5, 3.0, 6.0, 12.0, 48.0):
        t, mark = protocol.equal_error_time(0.2 / math.sqrt(n), POWER_LAW)
        assert mark == "" and t == pytest.approx(n, rel=1e-9)
    t, mark = protocol.equal_error_time(0.2 / math.sqrt(64), POWER_LAW)
    assert mark == "" and t == pytest.approx(64.0)


def test_no_extrapolation_beyond_the_curve():
    t, mark = protocol.equal_error_time(0.2 / math.sqrt(1000), POWER_LAW)   # better than 64 spp
    assert (t, mark) == (64.0, ">=")
    t, mark = protocol.equal_error_time(0.5, POWER_LAW)                      # worse than 1 spp
    assert (t, mark) == (1.0, "<=")


def test_speedup_and_its_marks():
    s, mark = protocol.equal_error_speedup(0.2 / math.sqrt(16), 2.0, POWER_LAW)
    assert mark == "" and s == pytest.approx(8.0)
    s, mark = protocol.equal_error_speedup(1e-4, 2.0, POWER_LAW)
    assert mark == ">=" and s == pytest.approx(32.0)
    lines = protocol.shader_table({"shader": "x", "ss": [], "split": None, "rows": [
        {"method": "all-gaussian", "error": 1e-4, "rel_error": 0.1, "time": 2.0, "ops": 10,
         "speedup": s, "speedup_mark": mark}]})
    assert ">=32.00x" in "\n".join(lines)


def test_noisy_curve_uses_the_first_bracketing_pair():
    curve = [(0.2, 1.0), (0.1, 4.0), (0.12, 16.0), (0.05, 64.0)]   # 16 spp measured worse than 4
    t, mark = protocol.equal_error_time(0.15, curve)
    assert mark == "" and 1.0 < t < 4.0
    t, _ = protocol.equal_error_time(0.08, curve)
    w = (math.log(0.08) - math.log(0.12)) / (math.log(0.05) - math.log(0.12))
    assert t == pytest.approx(math.exp(math.log(16.0) + w * (math.log(64.0) - math.log(16.0))))


def test_bad_curves_are_refused():
    with pytest.raises(ValueError, match="empty"):
        protocol.equal_error_time(0.1, [])
    with pytest.raises(ValueError, match="> 0"):
        protocol.equal_error_time(0.1, [(0.0, 1.0)])
    with pytest.raises(ValueError, match="time must be > 0"):
        protocol.equal_error_speedup(0.1, 0.0, POWER_LAW)


def test_error_split_is_two_rms_errors():
    import numpy as np

    gt = np.zeros((4, 4, 3))
    ref = np.full((4, 4, 3), 0.1)
    img = np.full((4, 4, 3), 0.4)
    split = protocol.error_split(img, ref, gt)
    assert split["rule_error"] == pytest.approx(0.3) and split["footprint_error"] == pytest.approx(0.1)


def test_tuned_choice_picks_the_best_at_2x(tmp_path):
    run = tmp_path / "zigzag-plane-none"
    run.mkdir()
    frontier = [{"time": 1.2, "error": 0.05, "choices_file": "choices/000.json"},
                {"time": 1.9, "error": 0.03, "choices_file": "choices/001.json"},
                {"time": 3.0, "error": 0.01, "choices_file": "choices/002.json"}]
    (run / "frontier.json").write_text(json.dumps({"config": {"shader": "zigzag", "parallax": "none"},
                                                   "frontier": frontier}))
    (run / "choices").mkdir()
    for p in frontier:
        (run / p["choices_file"]).write_text("{}")
    got = protocol.tuned_choice(str(tmp_path), "zigzag")
    assert got["error"] == 0.03 and got["path"].endswith("choices/001.json")
    assert protocol.tuned_choice(str(tmp_path), "bricks") is None


def test_tuned_choice_reads_a_compact_run(tmp_path):
    import gzip

    run = tmp_path / "circles-plane-none"
    (run / "choices").mkdir(parents=True)
    frontier = [{"time": 1.5, "error": 0.02, "choices_file": "choices/003.json"},
                {"time": 1.8, "error": 0.01, "choices_file": "choices/004.json"}]
    (run / "frontier.json.gz").write_bytes(gzip.compress(json.dumps(
        {"config": {"shader": "circles", "parallax": "none"}, "frontier": frontier}).encode()))
    assert protocol.tuned_choice(str(tmp_path), "circles") is None      # its choice file is not kept
    (run / "choices" / "004.json").write_text("{}")
    got = protocol.tuned_choice(str(tmp_path), "circles")
    assert got["error"] == 0.01 and got["path"].endswith("choices/004.json")


def test_summary_verdicts():
    def res(shader, g, n):
        return {"shader": shader, "rows": [{"method": "all-gaussian", "time": g, "speedup": 3.0,
                                            "speedup_mark": ">="}, {"method": "all-none", "time": n}]}

    lines = protocol.summary_lines([res("a", 1.2, 1.0), res("b", 1.4, 1.02), res("c", 2.5, 1.2)])
    text = "\n".join(lines)
    assert "median 1.40x (target <= 1.5x): PASS" in text
    assert "largest 2.50x (c; target every one <= 2.0x): MISS" in text
    assert "all-none / no AA time, median 1.02x" in text and "1.05x): PASS" in text
    assert "median 3.00x over 3 shaders (3 of them lower bounds" in text and ">= 10x): MISS" in text


def test_accuracy_verdicts():
    rows = [{"method": "all-gaussian", "time": 1.0, "error": 0.02, "rel_error": 0.4}]
    ss = [{"spp": 4, "error": 0.05}, {"spp": 16, "error": 0.03}]
    split = {"rule_error": 0.012, "footprint_error": 0.01}
    text = "\n".join(protocol.summary_lines([{"shader": "zigzag", "rows": rows, "ss": ss, "split": split},
                                             {"shader": "fire", "rows": rows, "ss": ss, "split": None}]))
    assert "zigzag: all-gaussian error 0.0200 vs SS 16 0.0300 (target <=): PASS" in text
    assert "zigzag: rule error 0.0120 = 0.40x SS 16's error (target <= 0.3x): MISS" in text
    assert "fire: all-gaussian error 0.400x no AA (target <= 0.5x): PASS" in text
    assert "fire: rule error" not in text and "fire: all-gaussian error 0.0200" not in text


def test_protocol_table_at_a_tiny_size(tmp_path, capsys):
    pytest.importorskip("mitsuba")
    out_json, md = tmp_path / "p.json", tmp_path / "B.md"
    argv = ["--shaders", "checkerboard,zigzag", "--width", "32", "--height", "24", "--gt-spp", "16",
            "--reference-samples", "16", "--ss", "1,2,4", "--repeats", "1", "--no-progress",
            "--cache", str(tmp_path / "cache"), "--json", str(out_json), "--write", str(md)]
    assert protocol.main(argv) == 0
    text = capsys.readouterr().out
    data = json.loads(out_json.read_text())["results"]
    assert [r["shader"] for r in data] == ["checkerboard", "zigzag"]
    for res in data:
        methods = [r["method"] for r in res["rows"]]
        assert methods == ["no AA", "all-none", "all-gaussian", "all-box", "all-dorn", "all-dorn2015"]
        plain, none, gauss = res["rows"][0], res["rows"][1], res["rows"][2]
        assert none["error"] == pytest.approx(plain["error"], rel=1e-4)   # the same plain ops
        assert gauss["error"] < plain["error"] and gauss["ops"] > none["ops"] > 0
        assert gauss["speedup_mark"] in ("", ">=", "<=") and gauss["speedup"] > 0
        assert [s["spp"] for s in res["ss"]] == [1, 2, 4]
        assert res["ss"][2]["error"] < res["ss"][0]["error"]
        sp = res["split"]
        assert sp["rule_error"] > 0 and sp["footprint_error"] > 0 and sp["noise"] > 0
        assert f"**{res['shader']}**" in text
    assert "| method | RMS error | error / no AA | time / no AA | kernel ops | equal-error speed-up |" in text
    assert "| supersampling spp | 1 | 2 | 4 |" in text and "Error split of all-gaussian" in text
    assert "median" in text and ("PASS" in text or "MISS" in text)
    recorded = md.read_text()
    assert "## Protocol benchmark" in recorded and "Command: `python -m mi_bandlimit.protocol" in recorded
    assert "cores" in recorded and "| all-dorn2015 |" in recorded
    # the ground truth is cached: a second shader list finds it
    assert len(list((tmp_path / "cache").glob("gt-*.npy"))) == 2
    # the tables again from the JSON, measuring nothing
    assert protocol.main(["--report", str(out_json)]) == 0
    assert capsys.readouterr().out.strip() == text.strip().rsplit("\nrecorded in", 1)[0].strip()


def test_compare_prints_the_error_split(tmp_path, capsys):
    pytest.importorskip("mitsuba")
    import os

    from mi_bandlimit import cli

    plane = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes", "plane.xml")
    argv = ["compare", plane, "-D", "shader=zigzag", "--width", "24", "--height", "16", "--gt-spp", "16",
            "--ss", "4", "--repeats", "1", "--reference-samples", "16", "--cache", str(tmp_path / "c"),
            "--out", str(tmp_path / "g.png"), "--json", str(tmp_path / "c.json")]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "rule err" in out and "fp err" in out and "Monte Carlo noise" in out
    rows = {r["method"]: r for r in json.loads((tmp_path / "c.json").read_text())["results"]}
    assert "rule_error" in rows["Gaussian"] and "rule_error" in rows["Dorn"]
    assert "rule_error" not in rows["no AA"] and "rule_error" not in rows["SS 4"]
    assert rows["Gaussian"]["footprint_error"] == rows["Dorn"]["footprint_error"] > 0
    assert cli.main(["compare", plane, "--reference-samples", "-1"]) == 2


def test_scene_parameters_pass_parallax_only_to_scenes_that_read_it():
    from mi_bandlimit import scenes

    assert protocol.scene_parameters(scenes.path("plane"), "ripples", 48, 32) == {
        "parallax": "ripples", "width": "48", "height": "32"}
    assert protocol.scene_parameters(scenes.path("lit"), "none", 48, 32) == {"width": "48", "height": "32"}
    with pytest.raises(SystemExit, match="--parallax ripples needs a scene with a \\$parallax parameter"):
        protocol.scene_parameters(scenes.path("lit"), "ripples", 48, 32)


def test_every_bundled_scene_loads_with_the_protocol_parameters():
    pytest.importorskip("mitsuba")
    from mi_bandlimit import measure, scenes

    for name in scenes.names():
        params = {**protocol.scene_parameters(scenes.path(name), "none", 8, 6), "shader": "zigzag"}
        for extra in (measure.NO_AA, {**measure.NO_AA, "rule": "gaussian"}, measure.SUPERSAMPLING):
            scene = measure.load_scene(scenes.path(name), {**params, **extra, "spp": "1"})
            assert tuple(scene.sensors()[0].film().size()) == (8, 6), name


def test_shaders_may_be_built_in_or_importable_functions():
    protocol.check_shaders(["checkerboard", "_plugin_shaders:wave"])    # tests/ is on the path
    with pytest.raises(SystemExit, match=r"unknown shader\(s\) \['brick'\]; allowed: checkerboard"):
        protocol.check_shaders(["brick"])
    with pytest.raises(SystemExit, match="_plugin_shaders:nosuch .*has no attribute 'nosuch'"):
        protocol.check_shaders(["_plugin_shaders:nosuch"])
    with pytest.raises(SystemExit, match="unknown shader"):
        protocol.check_shaders([])


def test_methods_subset_on_the_lit_scene(tmp_path):
    """``--methods`` keeps no AA and the listed rules; lit.xml (no ``$parallax``) runs."""
    pytest.importorskip("mitsuba")
    out_json = tmp_path / "lit.json"
    argv = ["--scene", "lit", "--shaders", "zigzag", "--methods", "gaussian", "--width", "16", "--height", "12",
            "--gt-spp", "16", "--reference-samples", "4", "--ss", "4", "--repeats", "1", "--no-progress",
            "--cache", str(tmp_path / "cache"), "--json", str(out_json)]
    assert protocol.main(argv) == 0
    res = json.loads(out_json.read_text())["results"][0]
    assert [r["method"] for r in res["rows"]] == ["no AA", "all-gaussian"]
    assert res["rows"][1]["ops"] > res["rows"][0]["ops"] > 0 and [s["spp"] for s in res["ss"]] == [4]
    assert res["split"]["footprint_error"] > 0
    for bad in ("box", "gaussian,nope"):
        with pytest.raises(SystemExit, match="--methods takes rules among none, gaussian"):
            protocol.main(argv[:4] + ["--methods", bad] + argv[6:])


def test_jittered_one_sample_makes_the_lit_scenes_lighting_noise():
    """At the pixel centre every dimension of lit.xml's 1-spp sample is its stratum's centre: the
    light samples too, so two seeds render the same image (a fixed lighting bias). ``--jittered``
    makes it noise, and sets every 1-spp method alike."""
    mi = pytest.importorskip("mitsuba")
    import numpy as np

    from mi_bandlimit import measure
    base = {"width": "12", "height": "8", "shader": "circles", "spp": "1"}

    def two_seeds(jittered):
        scene = measure.load_scene(protocol._scene_path("lit"), {**base, **protocol.one_sample(jittered)})
        return [np.array(mi.render(scene, spp=1, seed=s)) for s in (1, 2)]

    a, b = two_seeds(False)
    assert np.array_equal(a, b)
    a, b = two_seeds(True)
    assert np.abs(a - b).max() > 1e-3
    rows = protocol.method_rows("circles", "none.json", rules=("gaussian",), jittered=True)
    assert [r[1]["jitter"] for r in rows] == ["true", "true"] and rows[1][1]["rule"] == "gaussian"


def test_tuned_choice_finds_an_experiments_runs_folder(tmp_path):
    run = tmp_path / "runs" / "zigzag-plane-none"
    (run / "choices").mkdir(parents=True)
    (run / "choices" / "001.json").write_text("{}")
    (run / "frontier.json").write_text(json.dumps({"config": {"shader": "zigzag"}, "frontier": [
        {"time": 1.2, "error": 0.03, "choices_file": "choices/001.json"}]}))
    got = protocol.tuned_choice(str(tmp_path), "zigzag")
    assert got["error"] == 0.03 and got["path"].endswith("001.json")
    assert protocol.tuned_choice(str(tmp_path), "zigzag", "ripples") is None
