"""The tracer's rewrite rules, kept apart from the builder (tinygrad's pattern matcher, in miniature).

Each rule is ``rule(builder, op, operand nodes, operand ids, params) -> node id | None``:
:meth:`mi_bandlimit.ir.Builder.apply` tries them in order before it appends a node, and a rule
that matches returns the node that replaces it (built through the same builder, so its own
operands are rewritten too). The rules are algebraic identities (``x * 1``, ``--x``, ...) and
the square-wave patterns H(alpha fract(y) + beta) that the smoothing rules know exactly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:      # pragma: no cover
    from .ir import Builder, Node


def _is_const(n: "Node", v: float) -> bool:
    return n.op == "const" and n.value == v


def _affine_steps(nodes, i: int, coefficient) -> tuple[list, int]:
    """The walk from node i inward through ``neg`` and add / sub / mul / div by a node that
    ``coefficient(node)`` accepts while the other operand is not one: the steps (op, coefficient
    node id), outermost first (``sub_left``: c - x; add and mul by a left coefficient are add and
    mul; no division by a constant 0), and the node reached."""
    steps = []
    while True:
        n = nodes[i]
        if n.op == "neg":
            steps.append(("neg", None))
            i = n.args[0]
            continue
        if n.op in ("add", "sub", "mul", "div"):
            x, w = n.args
            if coefficient(nodes[w]) and not coefficient(nodes[x]) and not (
                    n.op == "div" and _is_const(nodes[w], 0.0)):
                steps.append((n.op, w))
                i = x
                continue
            if n.op != "div" and coefficient(nodes[x]) and not coefficient(nodes[w]):
                steps.append(("sub_left" if n.op == "sub" else n.op, x))
                i = w
                continue
        return steps, i


def _affine_of(b: "Builder", i: int):
    """(alpha, beta, base) with node i = alpha * base + beta through constant scalings and shifts
    (:func:`_affine_steps` by constants; the builder or a program: only ``nodes`` is read)."""
    steps, base = _affine_steps(b.nodes, i, lambda n: n.op == "const")
    alpha, beta = 1.0, 0.0
    for op, w in steps:                                    # x_outer = alpha x + beta, x = op(x_inner, c)
        c = b.nodes[w].value if w is not None else 0.0
        if op == "neg":
            alpha = -alpha
        elif op in ("add", "sub"):
            beta = beta + alpha * (c if op == "add" else -c)
        elif op == "sub_left":
            alpha, beta = -alpha, beta + alpha * c
        elif op == "mul":
            alpha = alpha * c
        else:                                              # div by c
            alpha = alpha / c
    return alpha, beta, base


def _exact_affine_of(b: "Builder", i: int):
    """(steps, base) of :func:`_affine_steps` by nodes that depend on no varying input (uniforms
    and constants), the walk only reading nodes: the caller builds A and B
    (:func:`_build_exact`) once it wants them; None where node i itself is exact."""
    if not b.nodes[i].deps:
        return None
    return _affine_steps(b.nodes, i, lambda n: not n.deps)


def _build_exact(b: "Builder", steps) -> tuple[int, int]:
    """Nodes A and B of :func:`_exact_affine_of`'s walk: node i = A base + B (the same fold as
    :func:`_affine_of`'s, on nodes)."""
    A, B = b.const(1.0), b.const(0.0)
    for op, w in steps:                                    # x_outer = A x + B, x = op(x_inner, w)
        if op == "neg":
            A = b.apply("neg", (A,))
        elif op in ("add", "sub"):
            B = b.apply(op, (B, b.apply("mul", (A, w))))
        elif op == "sub_left":
            B, A = b.apply("add", (B, b.apply("mul", (A, w)))), b.apply("neg", (A,))
        elif op == "mul":
            A = b.apply("mul", (A, w))
        else:                                              # div by w
            A = b.apply("div", (A, w))
    return A, B


def _square_wave_of_exact(b: "Builder", A: int, B: int, y: int) -> int:
    """H(A fract(y) + B) for exact A, B (a uniform threshold, e.g. a line width): with
    c = clamp(-B / A, 0, 1), [fract(y) < c] = floor(y) - floor(y - c) for every y, so the
    square wave is 1 - that (A > 0) or that (A < 0), and H(B) where A = 0: floor's rules smooth
    its mean exactly for any c, the threshold stays a Dr.Jit value (no recompile when it
    changes; gradients reach it). Its variance, where a consumer reads one, comes from the
    difference of two floors, not from m (1 - m)."""
    zero = b.apply("sub", (b.const(1.0), b.apply("heaviside", (b.apply("abs", (A,)),))))   # [A == 0]
    c = b.apply("clamp", (b.apply("div", (b.apply("neg", (B,)), b.apply("add", (A, zero)))),), (0.0, 1.0))
    below = b.apply("sub", (b.apply("floor", (y,)), b.apply("floor", (b.apply("sub", (y, c)),))))
    wave = b.apply("select", (b.apply("heaviside", (A,)), b.apply("sub", (b.const(1.0), below)), below))
    return b.apply("select", (zero, b.apply("heaviside", (B,)), wave))


def _heaviside_of_pattern(b: "Builder", op: str, n, a, p):
    """H(alpha fract(y) + beta) = [fract(y) > -beta/alpha] (alpha > 0) or [fract(y) < -beta/alpha]:
    one periodic square wave, smoothed exactly, instead of a step of fract's Gaussian model
    (which fails at fract's wrap-around); with alpha, beta read from uniforms, the same wave
    from two floors (:func:`_square_wave_of_exact`); H(alpha select(c, x, y) + beta) distributes
    over the branches (c is 0/1) so each branch can match."""
    if op != "heaviside":
        return None
    alpha, beta, base = _affine_of(b, a[0])
    if alpha == 0.0:
        return None
    node = b.nodes[base]
    if node.op == "fract":
        return b.apply("fract_step", (node.args[0],), (-beta / alpha, 1.0 if alpha > 0 else 0.0))
    walk = _exact_affine_of(b, a[0])
    if walk is not None and walk[0] and b.nodes[walk[1]].op == "fract":
        A, B = _build_exact(b, walk[0])
        return _square_wave_of_exact(b, A, B, b.nodes[walk[1]].args[0])
    if node.op == "select":
        c, x, y = node.args
        hx = b.apply("heaviside", (b.apply("add", (b.apply("mul", (b.const(alpha), x)), b.const(beta))),))
        hy = b.apply("heaviside", (b.apply("add", (b.apply("mul", (b.const(alpha), y)), b.const(beta))),))
        return b.apply("select", (c, hx, hy))
    return None


REWRITES: list[Callable[..., int | None]] = [
    _heaviside_of_pattern,
    # x + 0 = x, 0 + x = x, x - 0 = x
    lambda b, op, n, a, p: a[0] if op in ("add", "sub") and _is_const(n[1], 0.0) else None,
    lambda b, op, n, a, p: a[1] if op == "add" and _is_const(n[0], 0.0) else None,
    # x * 1 = x, 1 * x = x, x / 1 = x
    lambda b, op, n, a, p: a[0] if op in ("mul", "div") and _is_const(n[1], 1.0) else None,
    lambda b, op, n, a, p: a[1] if op == "mul" and _is_const(n[0], 1.0) else None,
    # x * 0 = 0 (shader values are finite)
    lambda b, op, n, a, p: b.const(0.0) if op == "mul" and (_is_const(n[0], 0.0) or _is_const(n[1], 0.0)) else None,
    # x * x = x^2, x + x = 2 x, x - x = 0: identical operands are fully correlated,
    # which the pow / scaling rules know exactly whatever rho rule a node gets
    lambda b, op, n, a, p: b.apply("pow", (a[0],), (2.0,)) if op == "mul" and a[0] == a[1] else None,
    lambda b, op, n, a, p: b.apply("mul", (b.const(2.0), a[0])) if op == "add" and a[0] == a[1] else None,
    lambda b, op, n, a, p: b.const(0.0) if op == "sub" and a[0] == a[1] else None,
    # x^a * x = x^(a+1) for integer powers (keeps the correlation of x^n * x)
    lambda b, op, n, a, p: (b.apply("pow", (n[0].args[0],), (n[0].params[0] + 1.0,))
                            if op == "mul" and n[0].op == "pow" and n[0].args[0] == a[1]
                            and float(n[0].params[0]).is_integer() and n[0].params[0] > 0 else None),
    # --x = x
    lambda b, op, n, a, p: n[0].args[0] if op == "neg" and n[0].op == "neg" else None,
    # x ** 1 = x
    lambda b, op, n, a, p: a[0] if op == "pow" and p == (1.0,) else None,
]
