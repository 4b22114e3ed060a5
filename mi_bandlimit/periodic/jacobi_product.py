"""Perturbed-phase regions beyond one region's own phase (:mod:`.jacobi`), Gaussian.

* Products w f(z) g(z) of two functions of one phase z times a node w independent of z's
  inputs (zigzag's colour, m (1 - 0.7 k)): q = f g is fitted as a periodic function of the
  slower phase, E = E w E q, E[(w q)^2] = E w^2 E q^2.
* Regions of one phase at integer multiples (zigzag's m = H(sin a) of a / 2 pi beside the
  product's a / 4 pi): a region of x_a = N x + o (N integer, the same sinusoid scaled) is
  refitted as h(N x + o), a periodic function of the slowest phase x, so that all of them are
  one group of :func:`.jacobi.group_moments` (one branch, one local form, shared boundary CDFs).
"""

from __future__ import annotations

import numpy as np

from ..ir import Program
from . import fit, series
from .regions import MAX_MULTIPLE, affine_of, one_phase_region, phase_labels

MERGED_TERM_BUDGET = 160    # series terms per region of a merged phase (twice one region's budget:
                            # the merged regions' (k, n) terms share their attenuations)


def _split(program: Program, i: int, labels: dict):
    """(scalar node or None, phase node) with node i = scalar * phase, the phase node a function
    of one phase (label), the scalar independent of its inputs; None otherwise."""
    lab = labels.get(i)
    if isinstance(lab, tuple):
        return None, i
    n = program.nodes[i]
    if n.op != "mul":
        return None
    for a, b in (n.args, n.args[::-1]):
        la = labels.get(a)
        if isinstance(la, tuple) and not isinstance(labels.get(b), tuple) and labels.get(b) != "const" \
                and not (program.nodes[b].deps & program.nodes[la[0]].deps):
            return b, a
    return None


def find_products(program: Program) -> list:
    """(root, scalar node or None, factor nodes) of every mul node w f g: f, g functions of
    one phase z (their product is one more function of z), w independent of z's inputs."""
    labels, leaves = phase_labels(program)
    out = []
    for i in program.live:
        n = program.nodes[i]
        if n.op != "mul" or isinstance(labels.get(i), tuple) or labels.get(i) == "const":
            continue
        parts = [_split(program, a, labels) for a in n.args]
        if any(p is None for p in parts):
            continue
        (w1, f1), (w2, f2) = parts
        if (w1 is not None and w2 is not None) or labels[f1][0] != labels[f2][0]:
            continue
        out.append((i, w1 if w1 is not None else w2,
                    (one_phase_region(program, f1, labels, leaves), one_phase_region(program, f2, labels, leaves))))
    return out


def build_product(program: Program, factors):
    """The fit of q(x) = prod_j h_j(x_j), x = f z the slowest factor's phase, x_j = r_j x + o_j."""
    maps = []
    for r in factors:
        alpha, beta, z = affine_of(program, r.arg)
        maps.append((r.scale * alpha, r.scale * beta, z))
    if len({m[2] for m in maps}) != 1:
        return None
    f = min(abs(m[0]) for m in maps)
    ratios = [m[0] / f for m in maps]
    if any(abs(q - round(q)) > 1e-9 or abs(q) > MAX_MULTIPLE for q in ratios):
        return None
    from .jacobi import _with_terms, perturbed
    ph = perturbed(program, maps[0][2], f)
    if ph is None:
        return None
    pf = _fit_of(program, [(r, ratio, off) for r, ratio, (_, off, _) in zip(factors, ratios, maps)])
    return None if pf is None else _with_terms(ph, pf)


def _fit_of(program: Program, parts) -> "series.PeriodicFit | None":
    """The fit of q(x) = prod_j h_j(r_j x + o_j) (``parts``: (region, r_j, o_j), r_j integers),
    a periodic function of x (None: too many pieces)."""
    hs = [fit.evaluator(program, r)[0] for r, _, _ in parts]

    def q(x):
        out = np.ones(len(x))
        for h, (_, ratio, off) in zip(hs, parts):
            out = out * h(np.mod(ratio * x + off, 1.0))
        return out
    edges = {0.0, 1.0}
    for r, ratio, off in parts:
        bps = fit.breakpoints(program, r)
        for j in range(int(abs(round(ratio))) + 1):
            edges.update(((b + j - off) / ratio) % 1.0 for b in [0.0, *bps])
    edges = sorted(edges)
    edges = [e for k, e in enumerate(edges) if k == 0 or e - edges[k - 1] > 1e-9]
    if edges[-1] != 1.0:
        edges.append(1.0)
    try:
        return series.build_function(q, edges)
    except fit.FitError:
        return None


def _multiple(fast, slow) -> int | None:
    """N with fast = N slow + offset (the same Y, g, d, no uniform terms; X and b scaled by
    an integer N >= 2), or None."""
    if (fast.y, fast.g, fast.d) != (slow.y, slow.g, slow.d) or fast.uniform_terms or slow.uniform_terms:
        return None
    if [j for j, _ in fast.xs] != [j for j, _ in slow.xs] or slow.b == 0.0:
        return None
    n = fast.b / slow.b
    if round(n) < 2 or round(n) > MAX_MULTIPLE or abs(n - round(n)) > 1e-9:
        return None
    if any(abs(wf - round(n) * ws) > 1e-9 * abs(wf) for (_, wf), (_, ws) in zip(fast.xs, slow.xs)):
        return None
    return int(round(n))


def aligned(program: Program, region, jf, others: list):
    """``jf`` of ``region`` refitted onto the slowest phase among ``others`` (JacobiFits) of which
    its phase is an integer multiple N (module docstring), its switch now jf.switch / N (the
    same spread in its own periods); ``jf`` itself where there is none."""
    from .jacobi import JacobiFit
    best = None
    for other in others:
        n = _multiple(jf.phase, other.phase)
        if n is not None and (best is None or n > best[0]):
            best = (n, other)
    if best is None:
        return jf
    n, slow = best
    pf = _fit_of(program, [(region, n, jf.phase.c - n * slow.phase.c)])
    return jf if pf is None else JacobiFit(slow.phase, pf, [], 0, 0, jf.switch / n)


def at_switch(jf, switch: float):
    """``jf`` with its series terms for ``switch`` (None: more than :data:`MERGED_TERM_BUDGET`)."""
    from .jacobi import JacobiFit, _terms
    if switch == jf.switch and jf.terms:
        return jf
    terms = _terms(jf.fit.coef, jf.fit.coef_sq, jf.phase.b, switch)
    if len(terms) > MERGED_TERM_BUDGET:
        return None
    return JacobiFit(jf.phase, jf.fit, terms, max((t[0] for t in terms), default=0),
                     max((abs(t[1]) for t in terms), default=0), switch)


def one_phase(program: Program, entries: list) -> list:
    """``entries`` ((root, members, jf, scalar, region or None)) with the regions of integer
    multiples of another's phase refitted onto it (:func:`aligned`), every region of such a
    phase at the smallest switch among them; an entry keeps its own fit where a refit or the
    common switch would need more than the term budget."""
    fits = [e[2] for e in entries]
    moved = [aligned(program, e[4], e[2], fits) if e[4] is not None else e[2] for e in entries]
    switch: dict = {}
    for jf, new in zip(fits, moved):
        if new is not jf:
            key = (new.phase.xs, new.phase.y, new.phase.g)
            switch[key] = min(switch.get(key, new.switch), new.switch)
    out = []
    for e, jf, new in zip(entries, fits, moved):
        key = (new.phase.xs, new.phase.y, new.phase.g)
        fitted = at_switch(new, min(switch[key], new.switch)) if key in switch else new
        out.append((e[0], e[1], fitted if fitted is not None else jf, e[3]))
    return out
