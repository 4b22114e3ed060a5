"""A tiny IR for shader programs, and the tracer that builds it.

Grammar (a program is a list of nodes in topological order)::

    program := node* ; outputs = [node_id, ...]
    node    := input  name                 -- a varying feature (u, v, t, ...)
             | uniform name                -- a shader constant: exact, editable
             | const  value                -- a folded Python float
             | op(node_id, ...; params)    -- a primitive from primitives.PRIMITIVES

Tracing runs the user's ordinary Dr.Jit function on :class:`Tracer` values
(autodidax's staging interpreter): each op appends a node. Nodes are
hash-consed, so common subexpressions are one node; an op whose operands are
all constants is folded with the same plain function the shader would run; a
few algebraic identities (``x * 1``, ``x + 0``, ``--x``) are applied by a rule
table kept apart from the builder (:data:`mi_bandlimit.rewrites.REWRITES`).

Every node knows the inputs it depends on (``deps``). Nodes that depend on no
varying input are *exact*: the smoother gives them no variance code.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from . import primitives as P
from .rewrites import REWRITES
from .signature import parameters


@dataclass(frozen=True)
class Node:
    """One IR node. ``op`` is 'input', 'uniform', 'const' or a primitive name."""

    op: str
    args: tuple[int, ...] = ()
    params: tuple = ()
    name: str | None = None          # input / uniform name
    value: float | None = None       # const value
    deps: frozenset = frozenset()    # names of varying inputs this node depends on

    @property
    def is_leaf(self) -> bool:
        return self.op in ("input", "uniform", "const")


class TraceError(TypeError):
    """A shader did something that cannot be traced (a Python branch on a traced value...)."""


class Builder:
    """Appends hash-consed nodes; the state of one trace."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self._index: dict[tuple, int] = {}

    def _add(self, node: Node) -> int:
        key = (node.op, node.args, node.params, node.name, node.value)
        if key in self._index:
            return self._index[key]
        self.nodes.append(node)
        self._index[key] = len(self.nodes) - 1
        return len(self.nodes) - 1

    def const(self, value: float) -> int:
        value = float(value)
        if not math.isfinite(value):
            raise TraceError(f"shader constant {value} is not finite")
        return self._add(Node("const", value=value))

    def leaf(self, kind: str, name: str) -> int:
        deps = frozenset([name]) if kind == "input" else frozenset()
        return self._add(Node(kind, name=name, deps=deps))

    def apply(self, op: str, args: Sequence[int], params: tuple = ()) -> int:
        prim = P.get(op)
        if len(args) != prim.arity:
            raise TraceError(f"op {op!r} takes {prim.arity} operands, got {len(args)}")
        args = tuple(args)
        nodes = [self.nodes[a] for a in args]
        if all(n.op == "const" for n in nodes):             # constant folding
            value = prim.plain(*[n.value for n in nodes], *params)
            return self.const(float(value))
        for rewrite in REWRITES:
            out = rewrite(self, op, nodes, args, params)
            if out is not None:
                return out
        deps = frozenset().union(*[n.deps for n in nodes])
        return self._add(Node(op, args, tuple(params), deps=deps))


class Tracer:
    """A traced scalar: a node of the program being built. Supports Python operators."""

    __slots__ = ("builder", "id")
    __array_priority__ = 1000

    def __init__(self, builder: Builder, node_id: int) -> None:
        self.builder = builder
        self.id = node_id

    # arithmetic -------------------------------------------------------------------------
    def _bin(self, op: str, other: Any, reverse: bool = False):
        from . import ops
        return ops.apply(op, (other, self) if reverse else (self, other))

    def __add__(self, o): return self._bin("add", o)
    def __radd__(self, o): return self._bin("add", o, True)
    def __sub__(self, o): return self._bin("sub", o)
    def __rsub__(self, o): return self._bin("sub", o, True)
    def __mul__(self, o): return self._bin("mul", o)
    def __rmul__(self, o): return self._bin("mul", o, True)
    def __truediv__(self, o): return self._bin("div", o)
    def __rtruediv__(self, o): return self._bin("div", o, True)

    def __neg__(self):
        from . import ops
        return ops.apply("neg", (self,))

    def __pos__(self):
        return self

    def __abs__(self):
        from . import ops
        return ops.abs(self)

    def __pow__(self, p):
        from . import ops
        return ops.pow(self, p)

    def __mod__(self, b):
        from . import ops
        return ops.mod(self, b)

    def __rmod__(self, a):
        from . import ops
        return ops.mod(a, self)

    def __lt__(self, o):
        from . import ops
        return ops.less(self, o)

    def __le__(self, o):
        from . import ops
        return ops.less_equal(self, o)

    def __gt__(self, o):
        from . import ops
        return ops.greater(self, o)

    def __ge__(self, o):
        from . import ops
        return ops.greater_equal(self, o)

    def __bool__(self):
        raise TraceError(
            "a shader branched on a traced value (Python if/while/and/or on it). "
            "Use mi_bandlimit.ops.select(cond, a, b) instead.")

    def __float__(self):
        raise TraceError("a traced value cannot be converted to a Python float")

    def __repr__(self) -> str:
        return f"Tracer(n{self.id})"


@dataclass(frozen=True)
class NodeChoices:
    """The rules one approximable node may take (one gene of the tuner's genome)."""

    id: str
    op: str
    rules: tuple[str, ...]
    rhos: tuple[str, ...]


class Program:
    """A traced shader: nodes in topological order plus its outputs.

    Attributes:
        nodes: the node list; node ``i`` has the stable id ``f"n{i}"``.
        inputs: names of the varying inputs, flattened (a 3-vector input ``n``
            is ``n.x, n.y, n.z``), in the order means are passed.
        params: the shader function's positional parameters with their widths
            (1 or 3), which group the flattened inputs.
        uniforms: shader constants (parameters with defaults) and their defaults.
        outputs: node indices of the output channels (1 or 3).
    """

    def __init__(self, name: str, nodes: list[Node], inputs: list[str],
                 params: list[tuple[str, int]], uniforms: dict[str, float],
                 outputs: list[int]) -> None:
        self.name = name
        self.nodes = nodes
        self.inputs = inputs
        self.params = params
        self.uniforms = uniforms
        self.outputs = outputs
        self._live = self._live_nodes()

    def _live_nodes(self) -> list[int]:
        live = set()
        stack = list(self.outputs)
        while stack:
            i = stack.pop()
            if i in live:
                continue
            live.add(i)
            stack.extend(self.nodes[i].args)
        return sorted(live)

    @property
    def live(self) -> list[int]:
        """Indices of the nodes the outputs need, in topological order."""
        return self._live

    def consumers(self) -> dict[int, list[int]]:
        """Per live node, the live nodes that read it (in topological order)."""
        out: dict[int, list[int]] = {i: [] for i in self.live}
        for i in self.live:
            for a in self.nodes[i].args:
                out[a].append(i)
        return out

    def ancestors(self, root: int, follow, stop=frozenset()) -> set[int]:
        """``root`` and the nodes reached from it through arguments ``a`` with ``follow(a)``
        true; a node in ``stop`` is included but its arguments are not walked."""
        seen, stack = set(), [root]
        while stack:
            i = stack.pop()
            if i in seen:
                continue
            seen.add(i)
            if i not in stop:
                stack.extend(a for a in self.nodes[i].args if follow(a))
        return seen

    def approximable(self) -> list[NodeChoices]:
        """Every op node that depends on a varying input, with the rules it may take.

        This is the genome of the tuner: one gene per entry, in this order.
        """
        from .rules import choices_for
        out = []
        for i in self.live:
            n = self.nodes[i]
            if n.is_leaf or not n.deps:
                continue
            rules, rhos = choices_for(n.op)
            out.append(NodeChoices(f"n{i}", n.op, rules, rhos))
        return out

    def fingerprint(self) -> str:
        """A stable hash of the program's structure (16 hex digits).

        Covers every live node's index, op, operands, params, leaf name and constant,
        the inputs, the uniforms' names and the outputs: what a choice file's node ids
        refer to. Independent of Python object identity and of uniform values.
        """
        rows = [(i, n.op, n.args, tuple(repr(p) for p in n.params), n.name,
                 None if n.value is None else repr(n.value)) for i, n in
                ((i, self.nodes[i]) for i in self.live)]
        text = repr((rows, tuple(self.inputs), tuple(self.params), tuple(sorted(self.uniforms)),
                     tuple(self.outputs)))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def plain_values(self, inputs: Sequence, uniforms: dict | None = None) -> dict[int, Any]:
        """Every live node's plain (aliased) value, by node index."""
        uniforms = {**self.uniforms, **(uniforms or {})}
        idx = {name: i for i, name in enumerate(self.inputs)}
        vals: dict[int, Any] = {}
        for i in self.live:
            n = self.nodes[i]
            if n.op == "input":
                vals[i] = inputs[idx[n.name]]
            elif n.op == "uniform":
                vals[i] = uniforms[n.name]
            elif n.op == "const":
                vals[i] = n.value
            else:
                vals[i] = P.get(n.op).plain(*[vals[a] for a in n.args], *n.params)
        return vals

    def __len__(self) -> int:
        return len(self.live)

    def __str__(self) -> str:
        lines = [f"program {self.name}({', '.join(self.inputs)})"
                 + (f" uniforms({', '.join(self.uniforms)})" if self.uniforms else "")]
        for i in self.live:
            n = self.nodes[i]
            if n.op == "const":
                rhs = repr(n.value)
            elif n.op in ("input", "uniform"):
                rhs = f"{n.op} {n.name}"
            else:
                args = ", ".join(f"n{a}" for a in n.args)
                params = "; " + ", ".join(map(repr, n.params)) if n.params else ""
                rhs = f"{n.op}({args}{params})"
            exact = "" if n.deps or n.op == "input" else "   # exact"
            lines.append(f"  n{i} = {rhs}{exact}")
        lines.append("  return " + ", ".join(f"n{o}" for o in self.outputs))
        return "\n".join(lines)


def _flatten_output(out: Any, builder: Builder) -> list[int]:
    from .ops import Vec3
    if isinstance(out, Vec3):
        out = [out.x, out.y, out.z]
    if isinstance(out, (list, tuple)):
        if len(out) not in (1, 3):
            raise TraceError(f"a shader returns a scalar or 3 channels, not {len(out)}")
        return [_as_node(o, builder) for o in out]
    return [_as_node(out, builder)]


def _as_node(x: Any, builder: Builder) -> int:
    if isinstance(x, Tracer):
        return x.id
    if isinstance(x, (int, float)):
        return builder.const(float(x))
    raise TraceError(
        f"shader returned {type(x).__name__}; return a traced value, a number or a 3-vector "
        "(mi_bandlimit.ops.vec3). Dr.Jit functions must be the mi_bandlimit.ops versions.")


def trace(fn: Callable, shapes: dict[str, int] | None = None, name: str | None = None) -> Program:
    """Trace ``fn`` into a :class:`Program`.

    Positional parameters without defaults are the varying inputs (scalars, or
    3-vectors where ``shapes[name] == 3``); parameters with a default are
    uniforms (exact shader constants, a float or a 3-tuple), editable at run
    time without re-tracing.
    """
    from .ops import Vec3
    if isinstance(fn, Program):
        return fn
    if not callable(fn):
        raise TypeError(f"trace() needs a shader function, got {type(fn).__name__}")
    shapes = dict(shapes or {})
    try:
        signature = parameters(fn)
    except ValueError as e:
        raise TraceError(str(e)) from None
    builder = Builder()
    args, inputs, params, uniforms = [], [], [], {}
    for prm in signature:
        pname = prm.name
        if prm.kind == "input":
            width = shapes.pop(pname, 1)
            if width == 1:
                inputs.append(pname)
                args.append(Tracer(builder, builder.leaf("input", pname)))
            elif width == 3:
                names = [f"{pname}.{c}" for c in "xyz"]
                inputs.extend(names)
                args.append(Vec3(*[Tracer(builder, builder.leaf("input", n)) for n in names]))
            else:
                raise TraceError(f"input {pname!r}: width must be 1 or 3, got {width}")
            params.append((pname, width))
        elif prm.kind == "uniform" and isinstance(prm.default, float):
            uniforms[pname] = prm.default
            args.append(Tracer(builder, builder.leaf("uniform", pname)))
        elif prm.kind == "uniform":
            comps = []
            for c, val in zip("xyz", prm.default):
                uniforms[f"{pname}.{c}"] = val
                comps.append(Tracer(builder, builder.leaf("uniform", f"{pname}.{c}")))
            args.append(Vec3(*comps))
        else:
            # any other default (a string, a flag) is passed through as a Python value
            args.append(prm.default)
    if shapes:
        raise TraceError(f"shapes names unknown inputs {sorted(shapes)}; inputs are {inputs}")
    out = fn(*args)
    outputs = _flatten_output(out, builder)
    return Program(name or getattr(fn, "__name__", "shader"), builder.nodes, inputs, params,
                   uniforms, outputs)
