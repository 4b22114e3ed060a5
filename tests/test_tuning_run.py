"""The tuning driver (output folder, resume, transfer, CLI errors) with a render-free fitness.

The fitness here evaluates the real smoothed program (mb.smooth with the tuner's choice
dicts) on a small screen-space grid whose uv mapping and Jacobian are analytic; time is the
kernel op count relative to the plain shader's, so runs are deterministic.
"""

from __future__ import annotations

import json
import math

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit import ops as o
from mi_bandlimit.tuning import checkpoint, run
from mi_bandlimit.tuning.search import SearchConfig, is_dominated

W, H = 16, 12


def checker(u, v):
    s = o.step(0.5, o.fract(u * 0.25))
    t = o.step(0.5, o.fract(v * 0.25))
    return s * t + (1.0 - s) * (1.0 - t)


class GridFitness:
    """Checkerboard on a receding plane: u = 3 x (1 + y/3), v = y^2 / 2 (pixel units)."""

    def __init__(self, stretch: float = 1.0, fail_rule: str | None = None) -> None:
        self.stretch, self.fail_rule = stretch, fail_rule
        self._truth = None

    def config(self) -> dict:
        return {"shader": "checker", "geometry": f"grid{self.stretch}", "parallax": "none",
                "width": W, "height": H}

    def program(self):
        return mb.trace(checker)

    def _uv(self, dx=0.0, dy=0.0):
        i = np.arange(W * H)
        x, y = (i % W) + 0.5 + dx, (i // W) + 0.5 + dy
        s = self.stretch
        return 3 * s * x * (1 + y / 3), s * y * y / 2, (x, y)

    def _ops(self, fn):
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        dr.kernel_history()
        out = fn()
        dr.eval(out)
        dr.sync_thread()
        ops = sum(k.get("operation_count", 0) for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT)
        return np.array(out, dtype=np.float64), max(ops, 1)

    def _plain(self):
        u, v, _ = self._uv()
        return self._ops(lambda: checker(Float(u), Float(v)))

    def truth(self):
        if self._truth is None:
            rng = np.random.default_rng(0)
            acc = np.zeros(W * H)
            for _ in range(256):
                dx, dy = rng.normal(0, 0.5, 2)
                u, v, _ = self._uv(dx, dy)
                acc += np.array(checker(Float(u), Float(v)), dtype=np.float64)
            self._truth = (acc / 256).reshape(H, W)
        return self._truth

    def _smoothed(self, choices):
        if self.fail_rule and any(c["rule"] == self.fail_rule for c in [choices["default"], *choices["nodes"].values()]):
            raise RuntimeError(f"{self.fail_rule} fails here")
        g = mb.smooth(checker, choices=choices)
        u, v, (x, y) = self._uv()
        s = self.stretch
        fu = [Float(0.5 * 3 * s * (1 + y / 3)), Float(0.5 * s * x)]
        fv = [Float(0.0 * x), Float(0.5 * s * y)]
        return self._ops(lambda: g.evaluate([Float(u), Float(v)], [fu, fv])[0][0])

    def _score(self, img, ops):
        plain_ops = self._plain()[1]
        err = float(np.sqrt(np.mean((np.clip(img.reshape(H, W), 0, 1) - np.clip(self.truth(), 0, 1)) ** 2)))
        return {"time": ops / plain_ops, "error": err, "ops": ops, "compile_s": 0.01}

    def __call__(self, choices):
        return self._score(*self._smoothed(choices))

    def baseline(self, name, spp=1):
        if name == "plain":
            return self._score(*self._plain())
        rng = np.random.default_rng(spp)
        acc = np.zeros(W * H)
        for _ in range(spp):
            dx, dy = rng.normal(0, 0.5, 2)
            u, v, _ = self._uv(dx, dy)
            acc += np.array(checker(Float(u), Float(v)), dtype=np.float64)
        return {**self._score(acc / spp, 1), "time": float(spp)}

    def image(self, spec):
        if "choices" in spec:
            return self._smoothed(spec["choices"])[0].reshape(H, W)
        if "spp" in spec:
            return self.truth()
        return self._plain()[0].reshape(H, W)


CFG = dict(population=6, generations=2, seed=1)
KW = dict(progress=False, samples=(2, 4))     # few mc sample counts: small kernels, fast compiles


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    res = run.tune(GridFitness(), out, SearchConfig(**CFG), **KW)
    return out, res


def test_outputs(tuned):
    out, res = tuned
    for f in ("checkpoint.json", "frontier.json", "chart.png", "chart_cost.png", "images.png"):
        assert (out / f).stat().st_size > 0, f
    b = res["baselines"]
    assert {"plain", "dorn", "gaussian", "box", "supersample"} <= set(b)
    assert [p["spp"] for p in b["supersample"]] == [2, 4, 8, 16, 32, 64]
    assert all(b[k]["status"] == "ok" for k in ("plain", "dorn", "gaussian", "box"))
    # every frontier point is non-dominated among everything evaluated
    ck = checkpoint.load(out)
    pts = [(r["time"], r["error"]) for r in ck["search"]["records"] if r["status"] == "ok"]
    front = res["frontier"]
    assert front
    for p in front:
        assert not is_dominated((p["time"], p["error"]), pts)
        choice = json.loads((out / p["choices_file"]).read_text())
        assert choice["default"] and "nodes" in choice
    # the smoothed frontier beats no antialiasing somewhere
    assert min(p["error"] for p in front) < b["plain"]["error"]


def test_choice_file_reproduces_recorded_error(tuned):
    out, res = tuned
    fit = GridFitness()
    for p in res["frontier"][:3]:
        mb.smooth(checker, choices=str(out / p["choices_file"]))     # loads as a user loads it
        r = fit(json.loads((out / p["choices_file"]).read_text()))
        assert r["error"] == pytest.approx(p["error"], rel=1e-5, abs=1e-7)


def test_resume_equals_running_through(tuned, tmp_path):
    out, res = tuned
    run.tune(GridFitness(), tmp_path, SearchConfig(**CFG), **KW, images=False, max_generations=1)
    assert len(checkpoint.load(tmp_path)["search"]["populations"]) == 1
    with pytest.raises(run.UsageError, match="--resume"):
        run.tune(GridFitness(), tmp_path, SearchConfig(**CFG), **KW)
    res2 = run.tune(GridFitness(), tmp_path, SearchConfig(**CFG), resume=True, **KW, images=False)
    a = checkpoint.load(out)["search"]
    b = checkpoint.load(tmp_path)["search"]
    assert [r["genome"] for r in a["records"]] == [r["genome"] for r in b["records"]]
    assert a["populations"] == b["populations"]
    assert [p["choices"] for p in res["frontier"]] == [p["choices"] for p in res2["frontier"]]


def test_other_configuration_refused(tuned):
    out, _ = tuned
    with pytest.raises(checkpoint.CheckpointMismatch, match="geometry: checkpoint 'grid1.0', requested 'grid2.0'"):
        run.tune(GridFitness(stretch=2.0), out, SearchConfig(**CFG), resume=True, **KW)
    with pytest.raises(checkpoint.CheckpointMismatch, match="seed"):
        run.tune(GridFitness(), out, SearchConfig(**{**CFG, "seed": 2}), resume=True, **KW)


def test_failing_candidates_logged(tmp_path):
    res = run.tune(GridFitness(fail_rule="tent"), tmp_path, SearchConfig(**CFG), **KW, images=False)
    assert res["failed"] >= 1
    lines = (tmp_path / "failures.log").read_text().splitlines()
    assert lines and "tent fails here" in json.loads(lines[0])["message"]


def test_transfer_and_compare(tuned, tmp_path):
    out, _ = tuned
    res = run.transfer(GridFitness(stretch=2.0), out, tmp_path / "t", against=out, images=False)
    pts = [p for p in res["frontier"] if p["status"] == "ok"]
    assert pts and all(math.isfinite(p["error"]) for p in pts)
    assert (tmp_path / "t" / "chart.png").exists() and "against" in res
    assert any(p["non_dominated"] for p in pts)
    path = run.compare([out, out], ["short", "full"], tmp_path / "cmp.png")
    assert path.exists()
    with pytest.raises(run.UsageError, match="no frontier.json"):
        run.load_run(tmp_path / "nothing")


class RetimedFitness(GridFitness):
    """A fitness whose reported times differ from the search's: timed again, a program takes
    1 + 10 x its op ratio (as a second, more careful measurement may disagree with the first)."""

    def retime(self, choices):
        r = self(choices)
        return {**r, "time": 1.0 + 10.0 * r["time"], "pairs": 5}


def test_frontier_and_baselines_report_retimed_times(tmp_path):
    fit = RetimedFitness()
    res = run.tune(fit, tmp_path, SearchConfig(**CFG), **KW, images=False)
    front = res["frontier"]
    assert front
    for p in front:          # the reported time is the re-timing; the search's figure is kept
        assert p["retimed"] and p["pairs"] == 5
        assert p["time"] == pytest.approx(1.0 + 10.0 * p["search_time"])
    assert [p["time"] for p in front] == sorted(p["time"] for p in front)
    objs = [(p["time"], p["error"]) for p in front]
    assert all(p["non_dominated"] == (not is_dominated((p["time"], p["error"]), objs)) for p in front)
    under = [p["error"] for p in front if p["time"] <= 2.0]
    assert res["best_error_at_2x"] == (min(under) if under else None)
    # uniform baselines are timed the reported way too
    g = res["baselines"]["gaussian"]
    assert g["time"] == pytest.approx(fit.retime(g["choices"])["time"])
    # the re-timing is kept in the checkpoint: a resumed or redrawn run does not time again
    recs = checkpoint.load(tmp_path)["search"]["records"]
    assert sum("retimed" in r["info"] for r in recs) == len(front)
