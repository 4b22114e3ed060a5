"""The genetic search with a synthetic fitness (fast, deterministic, no rendering)."""

from __future__ import annotations

import json
import math
import random
from types import SimpleNamespace

import numpy as np
import pytest

from mi_bandlimit.tuning import checkpoint
from mi_bandlimit.tuning.search import (GeneticSearch, SearchConfig, SearchSpace, is_dominated,
                           mutate, pareto_ranks, two_point_crossover)

ALL_RULES = ("none", "dorn", "gaussian", "box", "tent", "mc")


def fake_program():
    """A 9-node program: two inputs, 7 approximable op nodes; node n6 allows no tent/box."""
    N = SimpleNamespace
    nodes = [N(op="input", args=()), N(op="input", args=()),          # n0 u, n1 v
             N(op="mul", args=(0, 1)), N(op="sin", args=(2,)), N(op="fract", args=(0,)),
             N(op="add", args=(3, 4)), N(op="floor", args=(5,)), N(op="mul", args=(6, 3)),
             N(op="step", args=(7,))]
    genes = []
    for i, n in enumerate(nodes[2:], start=2):
        rules = ALL_RULES if n.op != "floor" else ("none", "dorn", "gaussian", "mc")
        rhos = ("zero", "affine") if n.op in ("mul", "add") else ("zero",)
        genes.append(SimpleNamespace(id=f"n{i}", op=n.op, rules=rules, rhos=rhos))
    return SimpleNamespace(nodes=nodes, approximable=lambda: genes)


COST = {"none": 0.0, "dorn": 0.2, "gaussian": 0.6, "box": 0.7, "tent": 0.9, "mc": 0.0}
ERR = {"none": 1.0, "dorn": 0.7, "gaussian": 0.15, "box": 0.3, "tent": 0.25}


class Synthetic:
    """time = 1 + per-node costs; error = weighted per-node errors. Optionally fails."""

    def __init__(self, space: SearchSpace, fail_rule: str | None = None, nan_rule: str | None = None,
                 interrupt_after: int | None = None) -> None:
        self.ids = [g.id for g in space.genes]
        self.fail_rule, self.nan_rule = fail_rule, nan_rule
        self.interrupt_after, self.calls = interrupt_after, 0

    def __call__(self, choices: dict) -> dict:
        self.calls += 1
        if self.interrupt_after is not None and self.calls > self.interrupt_after:
            raise KeyboardInterrupt("simulated kill")
        t, e = 1.0, 0.0
        for k, nid in enumerate(self.ids):
            c = choices["nodes"].get(nid, choices["default"])
            r = c["rule"]
            if r == self.fail_rule and k == 3:
                raise RuntimeError("synthetic render failure")
            if r == self.nan_rule and k == 2:
                return {"time": 1.0, "error": float("nan")}
            t += COST[r] + (0.05 * c["samples"] if r == "mc" else 0) + (0.1 if c["rho"] == "affine" else 0)
            err = (1 / math.sqrt(c["samples"])) if r == "mc" else ERR[r]
            e += (1 + (k * 7) % 3) * err * (0.8 if c["rho"] == "affine" else 1.0)
        return {"time": t, "error": e / 10, "ops": 10 * t}


@pytest.fixture
def space():
    return SearchSpace.from_program(fake_program())


def test_space_layout(space):
    assert len(space) == 7
    # subtree of n8 (step) contains every gene; subtree of n4 (fract of u) only itself
    ids = [g.id for g in space.genes]
    assert sorted(space.subtrees[ids.index("n8")]) == list(range(7))
    assert space.subtrees[ids.index("n4")] == (ids.index("n4"),)
    assert set(space.subtrees[ids.index("n5")]) == {ids.index(i) for i in ("n2", "n3", "n4", "n5")}
    init = space.initial()
    # none/gaussian/dorn/box/tent + mc x5; this fake's nodes allow no dorn2015, so its all-same
    # individual falls back to all-gaussian, a duplicate, and is dropped
    assert len(init) == len(set(init)) == 5 + 5
    floor = ids.index("n6")
    box = space.uniform("box")
    assert box[floor][0] == "gaussian" and box[0][0] == "box"    # per-node fallback
    assert {g[2] for g in space.uniform("mc", samples=16)} == {16}
    assert {g[2] for g in space.uniform("dorn")} == {8}            # samples canonical off mc


def test_choices_roundtrip(space):
    rng = random.Random(1)
    for _ in range(50):
        g = tuple(space.random_gene(i, rng) for i in range(len(space)))
        ch = space.to_choices(g)
        assert set(ch) == {"default", "nodes"}
        assert space.from_choices(json.loads(json.dumps(ch))) == g
    with pytest.raises(ValueError, match="n99"):
        space.from_choices({"default": {"rule": "dorn"}, "nodes": {"n99": {"rule": "dorn"}}})


def test_operators(space):
    rng = random.Random(0)
    a, b = space.uniform("none"), space.uniform("gaussian")
    kids = {two_point_crossover(a, b, rng) for _ in range(100)}
    for k in kids:   # a[:i] + b[i:j] + a[j:]: the b-part is one contiguous run
        s = "".join("b" if x == b[i] and x != a[i] else "a" for i, x in enumerate(k))
        assert s.count("ab") <= 1 and s.count("ba") <= 1
    assert len(kids) > 5
    for _ in range(200):
        m = mutate(a, space, rng)
        assert len(m) == len(a)
        space.validate(m)          # every mutated gene is allowed at its node


def test_pareto_ranks_match_bruteforce():
    rng = np.random.default_rng(3)
    F = rng.random((60, 2))
    F[5] = F[6]                     # a tie: neither dominates
    F[7] = [np.inf, np.inf]         # a failed candidate ranks last
    r = pareto_ranks(F)
    ok = [i for i in range(60) if i != 7]
    for i in ok:
        assert (r[i] == 0) == (not is_dominated(F[i], [F[j] for j in ok if j != i]))
    assert r[7] == 60 and r[5] == r[6]


def run_search(space, fitness, gens=3, pop=8, seed=0, **kw):
    s = GeneticSearch(space, fitness, SearchConfig(population=pop, generations=gens, seed=seed), **kw)
    return s.run()


def test_search_frontier_and_no_duplicates(space):
    s = run_search(space, Synthetic(space), gens=4)
    genomes = [r.genome for r in s.records]
    assert len(genomes) == len(set(genomes))
    assert len(s.populations) == 4
    e, c, ic, m = s.config.counts()
    assert (e, c, ic, m) == (2, 2, 2, 2)
    assert len(s.populations[0]) == 10 and all(len(p) == 8 for p in s.populations[1:])
    front = s.frontier()
    pts = [r.objectives for r in s.records]
    assert front and all(not is_dominated(f.objectives, pts) for f in front)
    # every non-frontier record is dominated by a frontier one
    fo = [f.objectives for f in front]
    assert all(is_dominated(r.objectives, fo) for r in s.records if r not in front)
    # the search improves on the initial population's frontier
    first = [s.records[i] for i in s.populations[0]]
    assert min(r.error for r in s.records) <= min(r.error for r in first)


def test_same_seed_same_genomes_and_resume(space, tmp_path):
    a = run_search(space, Synthetic(space), gens=4, seed=7)
    b = run_search(space, Synthetic(space), gens=4, seed=7)
    c = run_search(space, Synthetic(space), gens=4, seed=8)
    ga = [r.genome for r in a.records]
    assert ga == [r.genome for r in b.records]
    assert ga != [r.genome for r in c.records]
    # interrupted in generation 3 (a kill), then resumed from the checkpoint
    cfg = {"problem": "synthetic"}
    saves = []

    def save(s):
        checkpoint.save(tmp_path, cfg, s.state())
        saves.append(s.generation)

    n_first_two = len(a.populations[0]) + len(a.populations[1]) - 2  # minus the 2 elites
    k = GeneticSearch(space, Synthetic(space, interrupt_after=n_first_two + 3),
                      SearchConfig(population=8, generations=4, seed=7), on_generation=save)
    with pytest.raises(KeyboardInterrupt):
        k.run()
    assert saves == [1, 2]
    data = checkpoint.load(tmp_path)
    checkpoint.check_config(data["config"], cfg, tmp_path)
    r = GeneticSearch(space, Synthetic(space), SearchConfig(population=8, generations=4, seed=7))
    r.load_state(data["search"])
    assert r.generation == 2
    r.run()
    assert [x.genome for x in r.records] == ga
    assert [x.objectives for x in r.records] == [x.objectives for x in a.records]
    assert r.populations == a.populations


def test_failures_are_scored_and_search_continues(space, caplog):
    with caplog.at_level("WARNING", logger="tuning"):
        s = run_search(space, Synthetic(space, fail_rule="tent", nan_rule="box"), gens=3)
    failed = [r for r in s.records if r.status == "failed"]
    assert failed and len(s.populations) == 3
    msgs = " ".join(r.info["message"] for r in failed)
    assert "synthetic render failure" in msgs and "non-finite" in msgs
    assert "candidate failed" in caplog.text
    assert all(r.status == "ok" for r in s.frontier())


def test_checkpoint_mismatch_message(tmp_path):
    checkpoint.save(tmp_path, {"shader": "bricks", "geometry": "plane"}, {"records": [], "populations": []})
    data = checkpoint.load(tmp_path)
    with pytest.raises(checkpoint.CheckpointMismatch, match="geometry: checkpoint 'plane', requested 'sphere'"):
        checkpoint.check_config(data["config"], {"shader": "bricks", "geometry": "sphere"}, tmp_path)
    (tmp_path / checkpoint.NAME).write_text("{not json")
    with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
        checkpoint.load(tmp_path)


def test_minutes_budget_stops(space):
    s = GeneticSearch(space, Synthetic(space), SearchConfig(population=8, generations=50, minutes=1e-9))
    s.run()
    assert s.generation == 1 and s.stopped == "minutes"


def test_dask_executor_gives_same_result(space):
    distributed = pytest.importorskip("distributed")
    ref = run_search(space, Synthetic(space), gens=2, seed=3)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        s = run_search(space, Synthetic(space), gens=2, seed=3, executor=client.get_executor())
    assert [r.genome for r in s.records] == [r.genome for r in ref.records]
    assert [r.objectives for r in s.records] == [r.objectives for r in ref.records]
