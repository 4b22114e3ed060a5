"""The scene-target tables (``python -m mi_bandlimit.scenes.targets``) on made-up protocol outputs."""

from __future__ import annotations

import json

from mi_bandlimit.scenes import targets


def _result(shader, plain, gauss, ss, rule=0.01, footprint=0.002):
    return {"shader": shader, "rows": [{"method": "no AA", "error": plain}, {"method": "all-none", "error": plain},
                                       {"method": "all-gaussian", "error": gauss, "time": 2.0, "ops": 5000}],
            "ss": [{"spp": n, "error": e} for n, e in zip((1, 2, 4, 8, 16), ss)],
            "split": {"rule_error": rule, "footprint_error": footprint, "noise": 0.001}}


def _write(tmp_path, name, argv, parallax, results):
    path = tmp_path / name
    path.write_text(json.dumps({"argv": argv, "parallax": parallax, "results": results}))
    return str(path)


def test_eyelevel_checks_ss4_and_no_aa(tmp_path):
    ss = (0.05, 0.04, 0.02, 0.015, 0.01)
    path = _write(tmp_path, "e.json", ["--scene", "eyelevel"], "none",
                  [_result("checkerboard", 0.08, 0.015, ss), _result("fire", 0.06, 0.07, ss)])
    run = targets.load(path)
    assert run["scene"] == "eyelevel"
    text = "\n".join(targets.table(run))
    assert "| checkerboard | 0.0800 | 0.0150 (0.19x) | 0.0200 | 0.0150 | 0.0100 | 0.0100 | 0.0020 | 0.0010 | 2.00x, 5000 | PASS | PASS |" in text
    assert "| fire | 0.0600 | 0.0700 (1.17x) |" in text and text.count("| MISS") == 2
    assert "- <= SS 4: 1 of 2 PASS (MISS: fire)" in text and "- <= no AA: 1 of 2 PASS (MISS: fire)" in text
    assert "median SS 8" not in text


def test_parallax_compares_medians_with_ss8(tmp_path):
    results = [_result(s, 0.2, g, (0.1, 0.07, 0.05, e8, 0.02)) for s, g, e8 in
               (("a", 0.03, 0.04), ("b", 0.05, 0.04), ("c", 0.035, 0.036))]
    run = targets.load(_write(tmp_path, "p.json", ["--parallax", "ripples"], "ripples", results))
    assert run["scene"] == "plane"
    text = "\n".join(targets.table(run))
    assert "**plane, parallax ripples**" in text and "<= no AA" not in text
    assert "- median all-gaussian 0.0350 vs median SS 8 0.0400 (median ratio 0.97x; target <=): PASS" in text


def test_grazing_shader_checks_the_footprint_error(tmp_path):
    res = _result("_plugin_shaders:wave", 0.15, 0.01, (0.1, 0.07, 0.05, 0.03, 0.016), footprint=0.003)
    text = "\n".join(targets.table(targets.load(_write(tmp_path, "g.json", ["--scene", "plane.xml"], "none", [res]))))
    assert "footprint <= SS 16" in text and "- footprint <= SS 16: 1 of 1 PASS" in text
    assert targets.main([]) == 2


def test_counts_a_run_did_not_measure_show_as_dashes(tmp_path):
    res = _result("zigzag", 0.09, 0.01, (0.05, 0.04, 0.02, 0.015, 0.01))
    res["ss"] = [s for s in res["ss"] if s["spp"] in (4, 16)]
    text = "\n".join(targets.table(targets.load(_write(tmp_path, "s.json", ["--scene", "sphere"], "none", [res]))))
    assert "| zigzag | 0.0900 | 0.0100 (0.11x) | 0.0200 | - | 0.0100 |" in text and "nan" not in text


def test_a_jittered_run_says_so_in_its_title(tmp_path):
    res = _result("circles", 0.26, 0.25, (0.2, 0.15, 0.1, 0.08, 0.06))
    lit = targets.table(targets.load(_write(tmp_path, "l.json", ["--scene", "lit", "--jittered"], "none", [res])))
    assert lit[0] == "**lit, 1-spp methods jittered**" and "- <= no AA: 1 of 1 PASS" in lit
    plain = targets.table(targets.load(_write(tmp_path, "m.json", ["--scene", "lit"], "none", [res])))
    assert plain[0] == "**lit**"
