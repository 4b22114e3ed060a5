"""The built wheel, installed into a fresh virtual environment, works from another folder.

Builds the wheel from a copy of the checkout (``pip wheel --no-deps``: pip provides the
``[build-system]`` requirements, the runtime dependencies are not downloaded), installs it with
``--no-deps`` into a new ``python -m venv``, then points that environment at this one's
site-packages for the dependencies (a ``.pth`` file listing them: the paths are added, the
``.pth`` files inside them -- this environment's editable install among them -- are not run).
From a temporary folder it renders bundled scenes (a plane and a mesh) and runs a short tuning
through the console script. Deselect with ``-m "not wheel"``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import mi_bandlimit  # noqa: F401  (mi_bandlimit._llvm sets DRJIT_LIBLLVM_PATH, passed on below)

pytestmark = pytest.mark.wheel

ROOT = Path(__file__).resolve().parent.parent
#: what the wheel is built from (the rest of the checkout is not packaged)
SOURCES = ("pyproject.toml", "README.md", "mi_bandlimit", "plugins", "tuning", "scenes")


def _env() -> dict:
    """This environment without PYTHONPATH (the checkout must not leak into the install)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    if os.environ.get("DRJIT_LIBLLVM_PATH"):       # the libLLVM mi_bandlimit._llvm chose here
        env["DRJIT_LIBLLVM_PATH"] = os.environ["DRJIT_LIBLLVM_PATH"]
    return env


def _run(cmd: list, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    res = subprocess.run([str(c) for c in cmd], cwd=cwd, env=_env(), capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0, f"{cmd} failed ({res.returncode}):\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "results", ".cache")
    for name in SOURCES:
        p = ROOT / name
        (shutil.copytree(p, src / name, ignore=skip) if p.is_dir() else shutil.copy2(p, src / name))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", src, "-w", tmp / "dist"], cwd=tmp)
    wheel = next((tmp / "dist").glob("mi_bandlimit-*.whl"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
         cwd=tmp)
    # the dependencies: this environment's site-packages, added after the install so that pip
    # never sees this environment's (editable) mi_bandlimit
    purelib = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp).stdout
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(purelib.strip()) / "_dependencies.pth").write_text("\n".join(deps) + "\n")
    work = tmp / "work"
    work.mkdir()
    return {"wheel": wheel, "venv": venv, "python": python, "work": work}


def test_wheel_holds_the_subpackages_scenes_and_meshes(installed):
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    # every package of the source tree, under the name pyproject's package-dir gives it
    mapped = {"mi_bandlimit": "mi_bandlimit", "plugins": "mi_bandlimit/plugins",
              "tuning": "mi_bandlimit/tuning", "scenes": "mi_bandlimit/scenes"}
    packages = [f"{target}/{init.parent.relative_to(ROOT / folder)}".removesuffix("/.")
                for folder, target in mapped.items() for init in (ROOT / folder).rglob("__init__.py")]
    assert "mi_bandlimit/tuning/experiments" in packages
    for pkg in packages:
        assert f"{pkg}/__init__.py" in names, f"{pkg} is missing from the wheel: list it in pyproject.toml"
    scenes = sorted(p.name for p in (ROOT / "scenes").glob("*.xml"))
    meshes = sorted(p.name for p in (ROOT / "scenes" / "meshes").glob("*.ply"))
    assert scenes and meshes
    for s in scenes:
        assert f"mi_bandlimit/scenes/{s}" in names, s
    for m in meshes:
        assert f"mi_bandlimit/scenes/meshes/{m}" in names, m
    assert not any(n.startswith(("tuning/", "plugins/", "scenes/")) for n in names)   # no top-level packages


RENDER = """
import json, sys
import mitsuba as mi
mi.set_variant("llvm_ad_rgb")
import numpy as np
import mi_bandlimit
from mi_bandlimit import scenes
out = {"module": mi_bandlimit.__file__, "names": list(scenes.names())}
for name in ("plane", "saddle"):
    scene = mi.load_file(scenes.path(name), shader="checkerboard", rule="gaussian", width="16", height="12")
    img = np.array(mi.render(scene, spp=1))
    out[name] = [list(img.shape), bool(np.isfinite(img).all()), float(img.std())]
print(json.dumps(out))
"""


def test_installed_package_renders_bundled_scenes(installed):
    res = _run([installed["python"], "-c", RENDER], cwd=installed["work"])
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert Path(out["module"]).resolve().is_relative_to(installed["venv"].resolve()), out["module"]
    assert {"plane", "sphere", "saddle"} <= set(out["names"])
    for name in ("plane", "saddle"):                    # saddle: a mesh scene (meshes/saddle.ply)
        shape, finite, std = out[name]
        assert shape == [12, 16, 3] and finite and std > 0, (name, out[name])


def test_console_script_runs_a_short_tuning(installed):
    work = installed["work"]
    tune = installed["venv"] / "bin" / "mi-bandlimit-tune"
    _run([tune, "tune", "--shader", "checker", "--geometry", "plane", "--out", "run", "--width", "16",
          "--height", "12", "--gt-spp", "16", "--population", "4", "--generations", "1",
          "--time-measure", "ops", "--quiet", "--no-images"], cwd=work)
    res = json.loads((work / "run" / "frontier.json").read_text())
    assert res["generations"] == 1 and res["frontier"] and res["failed"] == 0
    assert res["baselines"]["plain"]["status"] == "ok"
    assert list((work / "results" / ".cache").glob("truth-*.npy"))    # an install caches under the cwd
    # the module form is the same command
    help_text = _run([installed["python"], "-m", "mi_bandlimit.tuning", "--help"], cwd=work).stdout
    assert "tune" in help_text and "transfer" in help_text
