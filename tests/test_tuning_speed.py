"""What makes the tuner fast without changing what it finds: canonical genomes, equal programs
timed once, and a per-scene cost model that times for real only candidates near the frontier."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mi_bandlimit.tuning import costmodel
from mi_bandlimit.tuning.costmodel import CostModel, TimingPolicy
from mi_bandlimit.tuning.search import GeneticSearch, SearchConfig, SearchSpace, distinct
from test_tuning_search import Synthetic, fake_program


# ---- canonical genomes and memoisation --------------------------------------------------------
def test_rho_of_a_none_gene_is_canonical():
    space = SearchSpace.from_program(fake_program())
    i = next(k for k, g in enumerate(space.genes) if "affine" in g.rhos)
    assert space.canonical(i, "none", "affine", 8) == ("none", "zero", 8)
    assert space.canonical(i, "gaussian", "affine", 8) == ("gaussian", "affine", 8)


def test_rho_does_not_change_a_none_node():
    """The canonicalisation's premise: rule `none` never reads the covariance."""
    import mi_bandlimit as mb
    dr = pytest.importorskip("drjit")
    from drjit.llvm import Float

    def f(u, v):
        return mb.ops.sin(u * v * 7.0) * (u + v)

    u, v = Float(np.linspace(0.1, 0.9, 17)), Float(np.linspace(0.3, 0.2, 17))
    factor = [[0.05, 0.02], [0.01, 0.04]]
    outs = []
    for rho in ("zero", "affine"):
        p = mb.smooth(f, rule="none", rho=rho)
        outs.append([(np.array(m), np.array(s)) for m, s in p.evaluate([u, v], factor, {})])
    for (m0, s0), (m1, s1) in zip(*outs):
        assert np.array_equal(m0, m1) and np.array_equal(s0, s1)


class Counting(Synthetic):
    """The synthetic fitness, counting how often each choice dict is evaluated."""

    def __init__(self, space, **kw):
        super().__init__(space, **kw)
        self.seen: dict[str, int] = {}

    def __call__(self, choices, *policy):
        key = json.dumps(choices, sort_keys=True)
        self.seen[key] = self.seen.get(key, 0) + 1
        return super().__call__(choices)


def test_each_genome_is_evaluated_once():
    space = SearchSpace.from_program(fake_program())
    fit = Counting(space)
    s = GeneticSearch(space, fit, SearchConfig(population=10, generations=6, seed=3)).run()
    assert len(s.records) > 10 and set(fit.seen.values()) == {1}
    assert len(fit.seen) == len(s.records)


# ---- the cost model -----------------------------------------------------------------------------
def test_cost_model_fit_predicts_monotonically_and_knows_when_unsure():
    rng = np.random.default_rng(0)
    x = np.linspace(1.0, 8.0, 12)
    t = (0.7 + 0.3 * x) * np.exp(rng.normal(0, 0.02, len(x)))
    m = CostModel.fit(zip(x, t))
    assert m.slope > 0 and m.spread < 0.05 and m.n == 12
    grid = np.linspace(1.0, 8.0, 50)
    assert np.all(np.diff([m.predict(g) for g in grid]) > 0)
    assert m.sure(4.0) and not m.sure(8.0 * costmodel.EXTRAPOLATE * 1.01)   # no far extrapolation
    assert not CostModel.fit(list(zip(x, t))[:costmodel.MIN_POINTS - 1]).sure(4.0)   # too few points
    noisy = CostModel.fit(zip(x, t * np.exp(rng.normal(0, 1.0, len(x)))))
    assert not noisy.sure(4.0)                                                  # too much spread
    assert CostModel.fit([(2.0, 1.0), (2.0, 1.5)]) is None                      # nothing to fit


def test_policy_times_candidates_near_the_frontier():
    m = CostModel.fit([(x, 0.5 + 0.5 * x) for x in (1, 2, 3, 4, 5, 6, 7)])
    front = ((1.0, 0.10), (2.0, 0.05), (4.0, 0.01))
    p = TimingPolicy(m, front)
    assert p.predicted_time(5.0, 0.2) == pytest.approx(3.0)      # dominated by (2.0, 0.05) even if faster
    assert p.predicted_time(5.0, 0.005) is None                  # lower error than any: time it
    assert p.predicted_time(1.1, 0.09) is None                   # within the margin of (1.0, 0.10)
    assert TimingPolicy(None, front).predicted_time(5.0, 0.2) is None    # no model yet
    assert TimingPolicy(m, ()).predicted_time(5.0, 0.2) is None          # no frontier yet


class Linear(Synthetic):
    """The synthetic fitness behind the cost-model protocol: time exactly linear in ops."""

    takes_timing_policy = True

    def __init__(self, space):
        super().__init__(space)
        self.timed = 0

    def __call__(self, choices, policy=None):
        r = super().__call__(choices)
        r["ops_ratio"] = r["ops"] / 10.0
        t = policy.predicted_time(r["ops_ratio"], r["error"]) if policy is not None else None
        if t is None:
            self.timed += 1
            r["time_source"] = "measured"
        else:
            r.update(time=t, time_source="model")
        return r


def test_search_with_cost_model_times_less_and_finds_the_same_frontier():
    """With a time the model predicts exactly, the search sees the same objectives as timing
    everything: the same records, the same frontier, fewer candidates timed for real."""
    space = SearchSpace.from_program(fake_program())
    runs = []
    for cost_model in (False, True):
        fit = Linear(space)
        cfg = SearchConfig(population=10, generations=8, seed=1, cost_model=cost_model)
        runs.append((GeneticSearch(space, fit, cfg).run(), fit))
    (a, fa), (b, fb) = runs
    assert [r.genome for r in a.records] == [r.genome for r in b.records]
    for ra, rb in zip(a.records, b.records):
        assert rb.time == pytest.approx(ra.time) and rb.error == ra.error
    assert [r.genome for r in a.frontier()] == [r.genome for r in b.frontier()]
    assert fa.timed == len(a.records) and fb.timed < 0.8 * len(b.records)
    assert all(r.info["time_source"] == "measured" for r in b.frontier())


# ---- on renders -----------------------------------------------------------------------------
mi = pytest.importorskip("mitsuba")
from mi_bandlimit.tuning import checkpoint, run  # noqa: E402
from mi_bandlimit.tuning.fitness import Problem, RenderFitness  # noqa: E402

def uniform(rule, samples=8):
    return {"default": {"rule": rule, "rho": "zero", "samples": samples}, "nodes": {}}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return RenderFitness(Problem("checker", "plane", "none", width=96, height=64, gt_spp=16, repeats=2),
                         cache=tmp_path_factory.mktemp("speed"))


def test_equal_program_is_timed_once(small):
    first = small(uniform("box"))
    again = small(uniform("box"))
    assert first["time_source"] == "measured" and again["time_source"] == "memo"
    assert again["time"] == first["time"] and again["error"] == first["error"]
    # a report asks for more pairs than the search measured with: timed again for real
    assert small.retime(uniform("box"))["time_source"] == "measured"


def test_cost_model_on_a_small_scene(small):
    """Fitted on real timings, the model orders programs as their op counts do; the fitness
    falls back to real timing wherever the policy is unsure or the candidate may be on the frontier."""
    rows = [small(uniform(r, s)) for r, s in (("none", 8), ("box", 8), ("tent", 8), ("dorn", 8),
                                                ("gaussian", 8), ("mc", 2), ("mc", 4), ("mc", 8))]
    assert all(r["time_source"] in ("measured", "memo") for r in rows)
    m = CostModel.fit((r["ops_ratio"], r["time"]) for r in rows)
    by_ops = sorted(rows, key=lambda r: r["ops"])
    trusted = [r for r in by_ops if m.sure(r["ops_ratio"])]
    # trusted only where it orders the programs as their op counts (a loaded machine's timings
    # may be too noisy for any fit: then the model is trusted nowhere and everything is timed)
    pred = [m.predict(r["ops_ratio"]) for r in trusted]
    assert all(b >= a for a, b in zip(pred, pred[1:]))
    if trusted:
        assert m.slope > 0 and m.spread <= costmodel.MAX_SPREAD
    else:
        ideal = ((1e-3, 0.0),)
        assert all(TimingPolicy(m, ideal).predicted_time(r["ops_ratio"], r["error"]) is None for r in rows)
    sure = CostModel(0.5, 0.5, 0.0, 99, 0.01, 1000.0)       # given, not fitted: the policy's part
    unsure = CostModel(0.5, 0.5, 0.0, 1, 0.01, 1000.0)
    space = SearchSpace.from_program(small.program())
    base = space.uniform("gaussian")

    def unseen(k):                   # gaussian everywhere but gene k: a program not timed yet
        return space.to_choices(base[:k] + (space.canonical(k, "none", "zero", 8),) + base[k + 1:])

    ideal = ((1e-3, 0.0),)           # dominates every candidate
    # real timing (of this program, or of an equal one timed before: the same kernels)
    assert small(unseen(0), TimingPolicy(unsure, ideal))["time_source"] in ("measured", "memo")
    r = small(unseen(1), TimingPolicy(sure, ideal))
    assert r["time_source"] == "model" and r["time"] == pytest.approx(sure.predict(r["ops_ratio"]))
    best = min(rows, key=lambda r: r["error"])
    worse = ((best["time"] * 10, best["error"] * 10),)
    assert small(unseen(2), TimingPolicy(sure, worse))["time_source"] in ("measured", "memo")   # may be on the frontier


def test_short_render_tuning_returns_a_retimed_frontier(tmp_path):
    fit = RenderFitness(Problem("checker", "plane", "none", width=32, height=24, gt_spp=16, repeats=1),
                        cache=tmp_path / "cache")
    res = run.tune(fit, tmp_path / "run", SearchConfig(population=8, generations=3, seed=0),
                   progress=False, images=False, samples=(2, 4))
    recs = checkpoint.load(tmp_path / "run")["search"]["records"]
    assert res["generations"] == 3 and len(recs) >= 8 and res["frontier"]
    by_genome = {json.dumps(r["genome"]): r for r in recs}
    assert len(by_genome) == len(recs)
    for p in res["frontier"]:
        assert p["retimed"] and p["pairs"] >= 5 and math.isfinite(p["time"]) and p["time"] > 0
        assert p["time_source"] in ("measured", "memo")     # never the model's guess


def test_calibration_rays_are_traced_once_per_problem(small):
    """Candidates differ only in their texture: the camera hits behind the 'sampled' rho
    calibration are cached, and calibrating on the cached hits gives what a fresh trace gives."""
    st = small._st()                                        # sets the variant
    from mi_bandlimit.plugins.bandlimited import calibrate_scene
    sampled = {"default": {"rule": "gaussian", "rho": "sampled", "samples": 8}, "nodes": {}}
    first = small(sampled)["rho_values"]
    assert first and len(st.hits) == 1
    cached = next(iter(st.hits.values()))
    mixed = {"default": {"rule": "box", "rho": "sampled", "samples": 8}, "nodes": {}}
    small(mixed)
    assert len(st.hits) == 1 and next(iter(st.hits.values())) is cached
    from mi_bandlimit.tuning.fitness import SCENES
    scene = mi.load_file(str(SCENES / "plane.xml"), shader="checker", rule=str(small.choice_file(sampled)),
                         width="96", height="64")
    fresh = calibrate_scene(scene)                          # traced again
    assert {k: v for r in fresh.values() for k, v in r.items()} == pytest.approx(first, abs=1e-6)


def test_equal_programs_are_one_frontier_point():
    """Genomes that compile to one program get one time (memo): frontier.json lists it once."""
    space = SearchSpace.from_program(fake_program())

    def same_for_first_gene(choices):          # the first gene changes nothing
        first = space.genes[0].id
        nodes = {k: v for k, v in choices["nodes"].items() if k != first}
        return Synthetic(space)({"default": choices["default"], "nodes": nodes})

    s = GeneticSearch(space, same_for_first_gene, SearchConfig(population=10, generations=4, seed=2)).run()
    listed = distinct(s.frontier())
    keys = [(r.time, r.error, r.info.get("ops")) for r in listed]
    assert listed and len(keys) == len(set(keys)) and set(keys) == {(r.time, r.error, r.info.get("ops"))
                                                                    for r in s.frontier()}
    groups = {}
    for r in s.records:
        groups.setdefault((r.time, r.error), []).append(r)
    assert any(len(g) > 1 for g in groups.values())      # equal programs were evaluated
