"""mi_bandlimit.blame: per-node rule error against the exact smoothed mean."""

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit import blame


def _square_plus_one(x):
    y = x * 3.0
    return y * y + 1.0


def _lookups(n=512, sigma=0.3):
    rng = np.random.default_rng(1)
    return [Float(rng.uniform(-1, 1, n).astype(np.float32))], [[Float(np.full(n, sigma, np.float32))]]


def test_the_node_that_loses_accuracy_is_named_first():
    # rule none: 3x is exact (linear), (3x)^2 at the mean misses 9 sigma^2, +1 inherits the miss
    sp = mb.smooth(_square_plus_one, rule="none")
    means, factor = _lookups()
    rows = blame.node_errors(sp, means, factor, samples=256)
    top = rows[0]
    prog = sp.program
    y = prog.nodes[top.node].args[0]
    assert top.op in ("mul", "pow") and prog.nodes[y].op == "mul"       # (3x)^2, not 3x nor +1
    assert top.introduced > 3 * top.noise
    by_node = {r.node: r for r in rows}
    assert by_node[y].error < 3 * by_node[y].noise + 1e-3        # 3x: exact under none
    downstream = [r for r in rows if top.node in prog.nodes[r.node].args]
    assert downstream and all(r.introduced < 3 * r.noise + 1e-3 for r in downstream)
    assert all(r.op not in ("input", "const") for r in rows)


def test_an_exact_rule_has_no_blame():
    sp = mb.smooth(_square_plus_one, rule="gaussian")
    means, factor = _lookups()
    rows = blame.node_errors(sp, means, factor, samples=256)
    assert rows and all(r.error < 3 * r.noise + 2e-3 for r in rows)


def test_bad_sample_count_is_refused():
    sp = mb.smooth(_square_plus_one)
    means, factor = _lookups(8)
    with pytest.raises(ValueError, match="samples must be >= 16"):
        blame.node_errors(sp, means, factor, samples=4)


def test_scene_blame_command(capsys):
    from mi_bandlimit import scenes
    rc = blame.main([str(scenes.path("plane")), "-D", "shader=checkerboard", "--width", "32",
                     "--height", "24", "--points", "256", "--samples", "32", "--top", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "introduced" in out and "checkerboard" in out
    assert len([ln for ln in out.splitlines() if ln[:1] == "n" and ln[1:2].isdigit()]) == 3
