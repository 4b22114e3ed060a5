"""The parallax mappings in the protocol benchmark, and smoothed renders through them."""

from __future__ import annotations

import json

import pytest

from mi_bandlimit import protocol


def test_protocol_parallax_option_at_a_tiny_size(tmp_path, capsys):
    pytest.importorskip("mitsuba")
    out_json, md = tmp_path / "p.json", tmp_path / "B.md"
    common = ["--shaders", "zigzag", "--width", "24", "--height", "16", "--gt-spp", "16",
              "--reference-samples", "16", "--ss", "1,4", "--repeats", "1", "--no-progress",
              "--cache", str(tmp_path / "cache")]
    assert protocol.main(common + ["--parallax", "ripples", "--json", str(out_json), "--write", str(md)]) == 0
    text = capsys.readouterr().out
    saved = json.loads(out_json.read_text())
    assert saved["parallax"] == "ripples"
    (res,) = saved["results"]
    assert res["parallax"] == "ripples" and "**zigzag** (parallax ripples)" in text
    plain, gauss = res["rows"][0], res["rows"][2]
    assert gauss["method"] == "all-gaussian" and gauss["error"] < plain["error"]
    assert res["split"]["rule_error"] > 0
    recorded = md.read_text()
    assert "parallax ripples, 24x16" in recorded and "(24x16, parallax ripples)" in recorded
    # the mapping changes the image: its own ground truth, and other errors than without it
    assert protocol.main(common + ["--json", str(tmp_path / "none.json")]) == 0
    none = json.loads((tmp_path / "none.json").read_text())["results"][0]
    assert none["parallax"] == "none" and "**zigzag**\n" in capsys.readouterr().out
    assert none["rows"][0]["error"] != pytest.approx(plain["error"], rel=1e-3)
    assert len(list((tmp_path / "cache").glob("gt-*.npy"))) == 2
    # the tables again from the JSON keep the mapping
    assert protocol.main(["--report", str(out_json)]) == 0
    assert "**zigzag** (parallax ripples)" in capsys.readouterr().out


def test_protocol_refuses_an_unknown_mapping(capsys):
    with pytest.raises(SystemExit) as e:
        protocol.main(["--parallax", "bumps"])
    assert e.value.code == 2
    assert "ripples" in capsys.readouterr().err


@pytest.mark.parametrize("mapping", ["ripples", "spheres"])
def test_never_worse_than_no_aa(mapping, tmp_path):
    """All-gaussian below the plain shader's error for the seven paper shaders, small image."""
    pytest.importorskip("mitsuba")
    from mi_bandlimit import measure, scenes, timing
    from mi_bandlimit.shaders import PAPER_NAMES

    timing._mi()
    plane = scenes.path("plane")
    for shader in PAPER_NAMES:
        p = {"shader": shader, "parallax": mapping, "width": "48", "height": "32"}
        gt = measure.ground_truth(plane, p, spp=64, cache_dir=str(tmp_path))
        errors = {}
        for label, extra in (("no AA", {}), ("gaussian", {"rule": "gaussian"})):
            scene = measure.load_scene(plane, {**p, **measure.NO_AA, **extra, "spp": "1"})
            errors[label] = measure.rms_error(measure.render(scene, spp=1), gt)
        assert errors["gaussian"] < 0.6 * errors["no AA"], (shader, errors)
