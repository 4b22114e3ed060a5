"""Polynomial expansion of a node in input nodes: degree <= 2, plus sinusoids of affine functions
of them (the phase of :mod:`.quadratic`), with coefficients that may read uniforms and exact
inputs (atoms)."""

from __future__ import annotations

from ..ir import Program


def _mul_coef(a: dict, b: dict) -> dict:
    out: dict = {}       # {atoms: const} products
    for ua, ca in a.items():
        for ub, cb in b.items():
            key = tuple(sorted(ua + ub))
            out[key] = out.get(key, 0.0) + ca * cb
    return out


def _add_poly(p: dict, q: dict, sign: float) -> dict:
    out = {k: dict(v) for k, v in p.items()}
    for key, coef in q.items():
        acc = out.setdefault(key, {})
        for u, c in coef.items():
            acc[u] = acc.get(u, 0.0) + sign * c
    return out


def is_trig(key: tuple) -> bool:
    return bool(key) and key[0] == "sin"


def _mul_poly(p: dict, q: dict) -> dict | None:
    out: dict = {}
    for kp, cp in p.items():
        for kq, cq in q.items():
            if is_trig(kp) or is_trig(kq):
                (kt, _), (ko, co) = ((kp, cp), (kq, cq)) if is_trig(kp) else ((kq, cq), (kp, cp))
                if ko != () or set(co) != {()}:
                    return None      # a sinusoid times anything but a constant
                key = kt
            else:
                key = tuple(sorted(kp + kq))
                if len(key) > 2:
                    return None
            out = _add_poly(out, {key: _mul_coef(cp, cq)}, 1.0)
    return out


def expand(program: Program, i: int, names: frozenset, memo: dict, nodes: set) -> dict | None:
    """Node i as {monomial: coef}: monomials are tuples of the input nodes whose names are
    ``names`` (degree <= 2) or ("sin", node) for a sinusoid of an affine function of them;
    coefs {atoms: const}, atoms the nodes that read none of ``names`` (uniforms, the time)."""
    if i in memo:
        return memo[i]
    n = program.nodes[i]
    out: dict | None = None
    if n.op == "const":
        out = {(): {(): float(n.value)}}
    elif not (n.deps & names):
        out = {(): {(i,): 1.0}}
    elif n.is_leaf:
        out = {(i,): {(): 1.0}}
    elif n.op in ("add", "sub", "neg", "mul", "div", "pow", "sin", "cos"):
        args = [expand(program, a, names, memo, nodes) for a in n.args]
        if all(a is not None for a in args):
            if n.op in ("add", "sub"):
                out = _add_poly(args[0], args[1], 1.0 if n.op == "add" else -1.0)
            elif n.op == "neg":
                out = _add_poly({}, args[0], -1.0)
            elif n.op == "mul":
                out = _mul_poly(args[0], args[1])
            elif n.op == "div":
                den = args[1]
                if set(den) == {()} and set(den[()]) == {()} and den[()][()] != 0.0:
                    out = _mul_poly(args[0], {(): {(): 1.0 / den[()][()]}})
            elif n.op == "pow" and n.params and n.params[0] in (1.0, 2.0):
                out = args[0] if n.params[0] == 1.0 else _mul_poly(args[0], args[0])
            else:
                out = _trig(n.op, args[0], i)
        if out is not None:
            nodes.add(i)
    memo[i] = out
    return out


def _trig(op: str, arg: dict, i: int) -> dict | None:
    """sin / cos of an affine function of inputs with constant coefficients, as a monomial."""
    if any(len(k) > 1 or is_trig(k) for k in arg) or any(
            set(c) != {()} for c in arg.values()):
        return None
    if not any(arg.keys() - {()}):
        return None
    return {("sin", i): {(): 1.0}}
