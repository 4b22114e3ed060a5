"""Evaluating a smoothed program leaves no Dr.Jit array in a reference cycle.

An array that only a cycle keeps alive (a recursive closure over a dict of arrays, say) is freed
by Python's cyclic garbage collector at some later moment; when that moment falls inside the
recording of a frozen render, Dr.Jit aborts the process (it did, in the flicker study's tests).
So the rules' and regions' trace-time code must free what it makes by reference counting alone.
"""

from __future__ import annotations

import gc
import inspect

import drjit as dr
import pytest
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit import shaders as S
from mi_bandlimit.signature import FEATURES


def _shapes(name: str) -> dict[str, int]:
    params = inspect.signature(S.resolve(name)).parameters
    return {k: w for k, w in FEATURES.items() if w == 3 and k in params}


def _holds_array(obj, depth: int = 3) -> bool:
    """Whether an object the collector found unreachable holds a Dr.Jit array (through
    dicts, sequences and closure cells, ``depth`` levels; a dict of arrays alone is not
    tracked by the collector, so the cell or frame that holds it is what it finds)."""
    if dr.is_jit_v(obj):
        return True
    if depth == 0:
        return False
    if isinstance(obj, dict):
        items = list(obj.values())
    elif isinstance(obj, (list, tuple, set, frozenset)):
        items = list(obj)
    elif type(obj).__name__ == "cell":
        try:
            items = [obj.cell_contents]
        except ValueError:
            return False
    else:
        return False
    return any(_holds_array(x, depth - 1) for x in items)


def _arrays_in_cycles(run) -> list:
    """The unreachable containers holding Dr.Jit arrays that ``run()`` leaves behind."""
    gc.collect()
    gc.disable()
    try:
        run()
        gc.set_debug(gc.DEBUG_SAVEALL)
        gc.collect()
        return [type(o).__name__ for o in gc.garbage if _holds_array(o)]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()


def test_the_check_finds_an_array_in_a_cycle():
    def leak():
        box: dict = {"x": Float([1.0, 2.0])}

        def again(k: int):
            return box["x"] if k == 0 else again(k - 1)
        again(2)
    assert _arrays_in_cycles(leak)


@pytest.mark.parametrize("name", S.NAMES)
def test_evaluation_leaves_no_array_in_a_cycle(name):
    sp = mb.smooth(S.resolve(name), rule="gaussian", shapes=_shapes(name))
    n = len(sp.program.inputs)

    def run():
        means = [Float([0.3 + 0.1 * k, 0.7 + 0.1 * k]) for k in range(n)]
        factor = [[Float([0.05, 0.3]) if j == k else 0.0 for j in range(n)] for k in range(n)]
        out = sp.evaluate(means, factor, None)
        dr.eval([m for m, _ in out])
    assert _arrays_in_cycles(run) == [], name
