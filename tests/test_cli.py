"""``python -m mi_bandlimit``: the subcommand table, ``render`` and ``compare``."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PLANE = os.path.join(ROOT, "scenes", "plane.xml")
sys.path.insert(0, HERE)

mi.set_variant("llvm_ad_rgb")
import mi_bandlimit  # noqa: E402,F401
from mi_bandlimit import cli  # noqa: E402

SMALL = ["--width", "24", "--height", "16", "-D", "shader=_plugin_shaders:stripes"]


def test_help_lists_the_commands(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "render" in out and "compare" in out
    has_gallery = os.path.exists(os.path.join(ROOT, "mi_bandlimit", "gallery.py"))
    assert ("gallery" in out) == has_gallery
    assert cli.main([]) == 2


def test_unknown_command(capsys):
    assert cli.main(["rendr"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'rendr'" in err and "render" in err


def test_commands_are_a_table(capsys):
    cli.add_command("echo-test", "_plugin_shaders:cli_echo", "echo (test)")
    try:
        assert cli.main(["echo-test", "a", "b"]) == 3
        assert "echo a b" in capsys.readouterr().out
        cli.main(["--help"])
        assert "echo-test" in capsys.readouterr().out
    finally:
        del cli.COMMANDS["echo-test"]
    cli.add_command("missing-test", "no_such_module_abc:main", "hidden")
    try:
        cli.main(["--help"])
        assert "missing-test" not in capsys.readouterr().out
        assert cli.main(["missing-test"]) == 2
    finally:
        del cli.COMMANDS["missing-test"]


@pytest.mark.parametrize("ext", [".png", ".exr", ".npy"])
def test_render_writes_an_image(tmp_path, ext, capsys):
    out = tmp_path / f"img{ext}"
    assert cli.main(["render", PLANE, *SMALL, "--out", str(out)]) == 0
    assert out.exists()
    assert "wrote" in capsys.readouterr().out
    if ext == ".npy":
        img = np.load(out)
        assert img.shape == (16, 24, 3) and np.isfinite(img).all()
    elif ext == ".png":
        import matplotlib.pyplot as plt

        img = plt.imread(out)
        assert img.shape[:2] == (16, 24)
    else:
        assert tuple(mi.Bitmap(str(out)).size()) == (24, 16)


def test_render_spp_and_defines(tmp_path):
    a, b = tmp_path / "a.npy", tmp_path / "b.npy"
    assert cli.main(["render", PLANE, *SMALL, "-D", "rule=none", "--out", str(a)]) == 0
    assert cli.main(["render", PLANE, *SMALL, "-D", "rule=none", "-D", "rfilter=gaussian",
                     "-D", "jitter=true", "--spp", "16", "--out", str(b)]) == 0
    plain, ss = np.load(a), np.load(b)
    assert set(np.unique(plain)) <= {0.0, 1.0}            # hard stripes, no AA
    assert len(np.unique(ss)) > 10                       # supersampled: grey levels


@pytest.mark.parametrize("args, expect, code", [
    (["-D", "shader=no_such_shader"], "property 'shader'", 1),
    (["-D", "rule=gauss"], "property 'rule' = 'gauss'", 1),
    (["-D", "parallax=wave"], "property 'parallax'", 1),
    (["-D", "time=noon"], "could not parse", 1),
    (["-D", "nokey"], "-D expects key=value", 2),
    (["-D", "unused_param=3"], "unused_param", 1),
    (["--out", "x.jpg"], "use .png, .exr or .npy", 2),
])
def test_render_bad_input_is_one_clear_line(args, expect, code, capsys, tmp_path):
    argv = ["render", PLANE, "--width", "24", "--height", "16"]
    if not any(a.startswith("shader=") for a in args):
        argv += ["-D", "shader=_plugin_shaders:stripes"]
    argv += args
    if "--out" not in args:
        argv += ["--out", str(tmp_path / "x.png")]
    assert cli.main(argv) == code
    err = capsys.readouterr().err
    assert expect in err, err
    assert "Traceback" not in err and err.count("\n") <= 2


def test_render_missing_scene(capsys):
    assert cli.main(["render", "no/such/scene.xml"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_compare_table_json_and_grid(tmp_path, capsys):
    grid, table = tmp_path / "grid.png", tmp_path / "table.json"
    argv = ["compare", PLANE, *SMALL, "--gt-spp", "64", "--ss", "4", "--repeats", "1",
            "--out", str(grid), "--json", str(table), "--cache", str(tmp_path / "cache")]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    for label in ("no AA", "Dorn", "Gaussian", "SS 4", "RMS error"):
        assert label in out
    rows = {r["method"]: r for r in json.loads(table.read_text())["results"]}
    assert set(rows) == {"no AA", "Dorn", "Gaussian", "SS 4"}
    assert rows["Gaussian"]["error"] < rows["no AA"]["error"]
    assert rows["SS 4"]["spp"] == 4
    assert all(r["time_ms"] > 0 for r in rows.values())
    assert grid.exists() and grid.stat().st_size > 1000
    assert len(list((tmp_path / "cache").glob("gt-*.npy"))) == 1
    # second run: ground truth from the cache; --out a folder
    folder = tmp_path / "demo"
    argv[argv.index("--out") + 1] = str(folder)
    argv.remove("--json")
    argv.remove(str(table))
    assert cli.main(argv) == 0
    assert (folder / "compare.png").exists() and (folder / "compare.json").exists()


def test_python_dash_m(tmp_path):
    out = tmp_path / "m.npy"
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([ROOT, HERE, os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, "-m", "mi_bandlimit", "render", PLANE, *SMALL,
                          "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    assert np.load(out).shape == (16, 24, 3)
    res = subprocess.run([sys.executable, "-m", "mi_bandlimit", "render", PLANE, "-D",
                          "shader=nope", "--out", str(out)], capture_output=True, text=True,
                         env=env, timeout=300)
    assert res.returncode == 1 and "Traceback" not in res.stderr and "'shader'" in res.stderr
