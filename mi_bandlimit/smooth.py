"""Smoothing a traced program: the interpreter that propagates (mean, variance).

``smooth(fn, rule=...)`` traces ``fn`` once and returns a
:class:`SmoothedProgram`. Evaluating it walks the program's nodes in
topological order and emits Dr.Jit operations for every node: the whole
smoothed shader becomes one Dr.Jit computation (one kernel inside a texture),
never a per-pixel Python loop.

Inputs are Gaussian with covariance ``Sigma = F F^T``: ``sigma=`` gives a
diagonal F, ``cov=`` a full matrix (factored per lane by Cholesky), and
``factor=`` F itself (the texture passes ``sigma_pixel * J``, J the
screen-space Jacobian of the features). Inputs with sigma 0 carry no variance
and generate no variance code.

For every op node the chosen rule gives (mean, var); the engine around it

* returns the plain op exactly where every operand's variance is 0,
* limits sigma to half the distance to a singularity (section 4.4),
* computes the operands' covariance from the node's rho rule: ``zero``;
  ``affine``, rho = (g_a . g_b) / (|g_a| |g_b|) with g = F^T grad (the
  gradients of the operands with respect to the inputs, propagated
  symbolically on the DAG from each op's partials; supplement eqs. 15-16
  generalised to a full covariance); ``sampled``, a constant per node
  estimated by :meth:`SmoothedProgram.calibrate` (eq. 14),
* clamps the mean into the op's range, saturates |mean| <= 1e9 and
  var <= 1e18, and replaces a NaN by the plain value, so no rule returns a
  non-finite number for finite input.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from typing import Any, Callable, Sequence

import drjit as dr

from . import primitives as P
from .ir import Program, trace
from .kernels import KERNELS
from .rules import (KERNEL_RULES, MC_SAMPLES, RHOS, RULES, choices_for, dorn_std, has_rule,
                    kernel_rule, std)
from .rv import RV

BIG = 1e9

# Ops whose rules are exact at sigma 0 and NaN-free for operands within +-BIG: the
# engine skips their NaN and sigma-0 guards (it only saturates their range).
LINEAR = frozenset({"neg", "add", "sub", "mul"})


@dataclass(frozen=True)
class Choice:
    """The rule of one node: smoothing rule, correlation rule, Monte Carlo sample count."""

    rule: str = "gaussian"
    rho: str = "zero"
    samples: int = 8

    def validate(self, where: str = "") -> "Choice":
        if self.rule not in RULES:
            raise ValueError(f"unknown rule {self.rule!r}{where}; allowed: {', '.join(RULES)}")
        if self.rho not in RHOS:
            raise ValueError(f"unknown rho rule {self.rho!r}{where}; allowed: {', '.join(RHOS)}")
        if not isinstance(self.samples, int) or not 2 <= self.samples <= 32:
            raise ValueError(f"mc sample count {self.samples!r}{where} must be an integer in 2..32 "
                             f"(the tuner uses {MC_SAMPLES})")
        return self

    @staticmethod
    def of(x: Any, base: "Choice | None" = None) -> "Choice":
        base = base or Choice()
        if isinstance(x, Choice):
            return x
        if isinstance(x, str):
            return Choice(x, base.rho, base.samples)
        if isinstance(x, dict):
            unknown = set(x) - {"rule", "rho", "samples", "rho_value"}
            if unknown:
                raise ValueError(f"unknown choice field(s) {sorted(unknown)}; allowed: rule, rho, samples")
            return Choice(x.get("rule", base.rule), x.get("rho", base.rho),
                          int(x.get("samples", base.samples)))
        raise TypeError(f"a rule choice is a rule name, a dict or a Choice, not {type(x).__name__}")


def _load_choices(choices: Any) -> dict:
    if isinstance(choices, (str, os.PathLike)):
        path = os.fspath(choices)
        if not os.path.exists(path):
            raise FileNotFoundError(f"choice file {path!r} does not exist")
        with open(path) as f:
            try:
                return json.load(f)
            except json.JSONDecodeError as e:
                raise ValueError(f"choice file {path!r} is not valid JSON: {e}") from None
    if isinstance(choices, dict):
        return choices
    raise TypeError(f"choices must be a dict or a JSON file path, not {type(choices).__name__}")


def smooth(fn: Callable | Program, rule: str | dict = "gaussian", default: str = "gaussian",
           rho: str | dict = "zero", samples: int | dict = 8, shapes: dict[str, int] | None = None,
           choices: dict | str | os.PathLike | None = None) -> "SmoothedProgram":
    """Trace ``fn`` and return its smoothed version.

    Args:
        fn: a shader function of ``mi_bandlimit.ops`` (or a traced Program).
        rule: one rule for every node (``none | dorn | gaussian | box | tent | mc``),
            a dict ``{node_id: rule}``, or a path to a choice file.
        default: the rule of nodes a dict does not name.
        rho: correlation rule for binary ops (``zero | affine | sampled``), or a dict.
        samples: Monte Carlo sample count (2..32), or a dict.
        shapes: widths of vector inputs, e.g. ``{"n": 3}``.
        choices: a choice file (path or dict): ``{"default": {...}, "nodes": {id: {...}}}``.

    Raises:
        ValueError: an unknown rule, rho or node id, or an op without the chosen rule.
    """
    program = trace(fn, shapes=shapes)
    if isinstance(rule, (os.PathLike,)) or (isinstance(rule, str) and rule.endswith(".json")):
        choices, rule = rule, default
    base = Choice(default if isinstance(rule, dict) else rule,
                  rho if isinstance(rho, str) else "zero",
                  samples if isinstance(samples, int) else 8)
    per_node: dict[str, Choice] = {}
    rho_values: dict[str, float] = {}
    if choices is not None:
        data = _load_choices(choices)
        unknown = set(data) - {"default", "nodes", "shader", "parallax", "meta"}
        if unknown:
            raise ValueError(f"choice file has unknown key(s) {sorted(unknown)}; "
                             "expected 'default' and 'nodes'")
        base = Choice.of(data.get("default", {}), base)
        for nid, c in data.get("nodes", {}).items():
            per_node[nid] = Choice.of(c, base)
            if isinstance(c, dict) and "rho_value" in c:
                rho_values[nid] = float(c["rho_value"])
    else:
        for name, table in (("rule", rule), ("rho", rho), ("samples", samples)):
            if isinstance(table, dict):
                for nid, val in table.items():
                    c = per_node.get(nid, base)
                    per_node[nid] = Choice(**{**asdict(c), name: val})
    base.validate(" (default)")
    return SmoothedProgram(program, base, per_node, rho_values)


class SmoothedProgram:
    """A program with one rule per node; call it to get the band-limited shader."""

    def __init__(self, program: Program, default: Choice, per_node: dict[str, Choice],
                 rho_values: dict[str, float] | None = None) -> None:
        self.program = program
        self.default = default
        approx = {c.id: c for c in program.approximable()}
        unknown = set(per_node) - set(approx)
        if unknown:
            raise ValueError(f"unknown node id(s) {sorted(unknown)} for shader {program.name!r}; "
                             f"approximable nodes: {', '.join(approx) or 'none'}")
        self.choices: dict[int, Choice] = {}
        for nid, info in approx.items():
            c = per_node.get(nid, default).validate(f" at node {nid}")
            if not has_rule(info.op, c.rule):
                rules, _ = choices_for(info.op)
                raise ValueError(f"op {info.op!r} (node {nid}) has no {c.rule!r} rule; "
                                 f"it has: {', '.join(rules)}")
            if c.rho not in info.rhos:
                c = Choice(c.rule, "zero", c.samples)
            self.choices[int(nid[1:])] = c
        self.rho_values = {int(k[1:]): v for k, v in (rho_values or {}).items()}

    # ---- public API -----------------------------------------------------------------------------
    @property
    def inputs(self) -> list[str]:
        return self.program.inputs

    def choice_dict(self) -> dict:
        """The rule choices as a choice-file dict (what ``smooth(choices=...)`` takes)."""
        nodes = {}
        for i, c in self.choices.items():
            d = asdict(c)
            if i in self.rho_values:
                d["rho_value"] = self.rho_values[i]
            nodes[f"n{i}"] = d
        return {"shader": self.program.name, "default": asdict(self.default), "nodes": nodes}

    def save(self, path: str | os.PathLike) -> None:
        """Write the choice file."""
        with open(path, "w") as f:
            json.dump(self.choice_dict(), f, indent=1)

    def __call__(self, *means, sigma=None, cov=None, uniforms=None):
        """The smoothed shader's mean for inputs ``means`` with per-input ``sigma`` or ``cov``.

        Checking that Dr.Jit sigma arrays are >= 0 evaluates them (a sync); inside a
        texture or any symbolic computation use :meth:`evaluate`, which checks nothing.
        """
        return self.stats(*means, sigma=sigma, cov=cov, uniforms=uniforms)[0]

    def stats(self, *means, sigma=None, cov=None, uniforms=None):
        """(mean, variance) of the shader's output (3-vectors for a colour shader)."""
        flat, factor = self._inputs(means, sigma, cov)
        out = self.evaluate(flat, factor, uniforms)
        return _pack([m for m, _ in out]), _pack([v for _, v in out])

    def evaluate(self, means: Sequence, factor: Sequence | None = None,
                 uniforms: dict | None = None) -> list[tuple[Any, Any]]:
        """(mean, var) per output channel.

        Args:
            means: one value per flattened input (``program.inputs``).
            factor: per input a row of k values (or None: exact) with Sigma = F F^T.
            uniforms: shader constants by name (defaults from the signature).
        """
        return _Interpreter(self, means, factor, uniforms).run()

    def needs_calibration(self) -> list[str]:
        """Ids of the ``sampled``-rho nodes that have no calibrated rho yet."""
        return [f"n{i}" for i, c in self.choices.items() if c.rho == "sampled" and i not in self.rho_values]

    def calibrate(self, *means, sigma=None, cov=None, uniforms=None, samples: int = 16) -> dict:
        """Estimate the constant rho of every ``sampled`` node (supplement eq. 14).

        ``means`` (with ``sigma`` or ``cov``) are input points drawn from the scene:
        see :meth:`calibrate_flat`.
        """
        flat, factor = self._inputs(means, sigma, cov)
        return self.calibrate_flat(flat, factor, uniforms, samples)

    def calibrate_flat(self, means: Sequence, factor: Sequence, uniforms: dict | None = None,
                       samples: int = 16, seed: int = 12345) -> dict:
        """Estimate each ``sampled`` node's rho from points of the scene's input distribution.

        For every given input point (one per lane: e.g. the features of a texture's
        lookups) ``samples`` perturbations x = mu + F z, z ~ N(0, I), are run through
        the plain program; per point the sample correlation of the node's two
        operands (eq. 14) is computed, and the node's constant rho is their mean over
        the points whose operands vary. Returns {node id: rho}; the values are kept
        in the program (and written to its choice file by :meth:`save`).
        """
        import numpy as np
        targets = [i for i, c in self.choices.items() if c.rho == "sampled"]
        if not targets:
            return {}
        if samples < 2:
            raise ValueError(f"calibrate needs at least 2 samples per point, got {samples}")
        k = max((len(r) for r in factor if r is not None), default=0)
        Float = _float_type(means, factor)
        width = max([dr.width(m) for m in means if dr.is_array_v(m)] + [1])
        rng = np.random.default_rng(seed)
        vals: dict[int, list] = {i: [] for i in targets}
        for _ in range(samples):
            z = [Float(rng.standard_normal(width).astype(np.float32)) for _ in range(k)]
            x = [m if row is None else m + sum(r * zj for r, zj in zip(row, z))
                 for m, row in zip(means, factor)]
            nodes = plain_values(self.program, x, uniforms)
            for i in targets:
                a, b = self.program.nodes[i].args[:2]
                va = np.array(nodes[a], dtype=np.float64).ravel() * np.ones(width)
                vb = np.array(nodes[b], dtype=np.float64).ravel() * np.ones(width)
                vals[i].append((va, vb))
        for i in targets:
            A = np.stack([v[0] for v in vals[i]])
            B = np.stack([v[1] for v in vals[i]])
            A = A - A.mean(0)
            B = B - B.mean(0)
            den = np.sqrt((A * A).sum(0) * (B * B).sum(0))
            ok = den > 1e-20
            rho = float(np.mean((A * B).sum(0)[ok] / den[ok])) if ok.any() else 0.0
            self.rho_values[i] = rho if math.isfinite(rho) else 0.0
        return {f"n{i}": self.rho_values[i] for i in targets}

    # ---- input handling -----------------------------------------------------------------------------
    def _inputs(self, means, sigma, cov):
        prog = self.program
        if len(means) != len(prog.params):
            raise TypeError(f"shader {prog.name!r} takes {len(prog.params)} input(s) "
                            f"({', '.join(n for n, _ in prog.params)}), got {len(means)}")
        flat = []
        for (name, width), m in zip(prog.params, means):
            if width == 1:
                flat.append(m)
            else:
                try:
                    flat.extend([m[0], m[1], m[2]])
                except Exception:
                    raise TypeError(f"input {name!r} is a 3-vector; got {type(m).__name__}") from None
        n = len(flat)
        if sigma is not None and cov is not None:
            raise TypeError("give sigma= or cov=, not both")
        if cov is not None:
            if len(cov) != n or any(len(r) != n for r in cov):
                raise ValueError(f"cov must be {n} x {n} (inputs {', '.join(prog.inputs)})")
            return flat, _cholesky(cov)
        if sigma is None:
            return flat, [None] * n
        if not isinstance(sigma, (list, tuple)):
            sigma = (sigma,)
        if len(sigma) != len(prog.params):
            raise ValueError(f"shader {prog.name!r} has {len(prog.params)} input(s) "
                             f"({', '.join(nm for nm, _ in prog.params)}); got {len(sigma)} sigma(s)")
        sig_flat = []
        for (name, width), s in zip(prog.params, sigma):
            comps = [s] if width == 1 else (list(s) if isinstance(s, (list, tuple)) else [s] * 3)
            for c in comps:
                _check_sigma(name, c)
                sig_flat.append(c)
        factor = []
        for i, s in enumerate(sig_flat):
            if s is None or (isinstance(s, (int, float)) and s == 0):
                factor.append(None)
            else:
                factor.append([s if j == i else 0.0 for j in range(n)])
        return flat, factor


def _check_sigma(name, s):
    if s is None:
        return
    if isinstance(s, (int, float)):
        if not math.isfinite(s) or s < 0:
            raise ValueError(f"sigma of input {name!r} must be finite and >= 0, got {s}")
        return
    try:
        bad = dr.any(~(s >= 0)) if dr.is_array_v(s) else False
    except Exception:
        return   # inside a symbolic computation: cannot check
    if bad:
        raise ValueError(f"sigma of input {name!r} has negative or NaN entries")


def _cholesky(cov):
    """Lower-triangular L with L L^T = cov, per lane; PSD-safe (negative pivots -> 0)."""
    n = len(cov)
    L = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = cov[i][j]
            for kk in range(j):
                s = s - L[i][kk] * L[j][kk]
            if i == j:
                L[i][i] = dr.sqrt(dr.maximum(s, 0.0)) if not isinstance(s, (int, float)) else math.sqrt(max(s, 0.0))
            else:
                d = L[j][j]
                if isinstance(d, (int, float)) and d == 0.0:
                    L[i][j] = 0.0
                else:
                    L[i][j] = dr.select(d > 1e-30, s / dr.maximum(d, 1e-30), 0.0) \
                        if not isinstance(d, (int, float)) else s / d
    rows = []
    for i in range(n):
        row = L[i]
        if all(isinstance(x, (int, float)) and x == 0.0 for x in row):
            rows.append(None)
        else:
            rows.append(row)
    return rows


def _float_type(means, factor=None):
    for x in list(means) + [v for r in (factor or []) if r for v in r]:
        if dr.is_array_v(x):
            return dr.float32_array_t(type(x)) if hasattr(dr, "float32_array_t") else type(x)
    from drjit.llvm.ad import Float
    return Float


def _pack(channels):
    if len(channels) == 1:
        return channels[0]
    for c in channels:
        if dr.is_array_v(c):
            import sys
            mod = sys.modules[type(c).__module__]
            return mod.Array3f(*channels)
    return tuple(channels)


def plain_values(program: Program, inputs: Sequence, uniforms: dict | None = None) -> dict[int, Any]:
    """Every live node's plain value (the aliased program), by node index."""
    uniforms = {**program.uniforms, **(uniforms or {})}
    idx = {name: i for i, name in enumerate(program.inputs)}
    vals: dict[int, Any] = {}
    for i in program.live:
        n = program.nodes[i]
        if n.op == "input":
            vals[i] = inputs[idx[n.name]]
        elif n.op == "uniform":
            vals[i] = uniforms[n.name]
        elif n.op == "const":
            vals[i] = n.value
        else:
            vals[i] = P.get(n.op).plain(*[vals[a] for a in n.args], *n.params)
    return vals


# ---- the interpreter -----------------------------------------------------------------------------
def _is_zero(x) -> bool:
    return isinstance(x, (int, float)) and x == 0.0


def _hash(x):
    """A 32-bit integer hash (lowbias32) on UInt32 arrays."""
    x = x ^ (x >> 16)
    x = x * 0x7FEB352D
    x = x ^ (x >> 15)
    x = x * 0x846CA68B
    return x ^ (x >> 16)


class _Interpreter:
    """One evaluation of a SmoothedProgram (emits Dr.Jit ops; no per-pixel Python)."""

    def __init__(self, sp: SmoothedProgram, means, factor, uniforms) -> None:
        self.sp = sp
        self.prog = sp.program
        n = len(self.prog.inputs)
        if len(means) != n:
            raise TypeError(f"shader {self.prog.name!r} needs {n} input means "
                            f"({', '.join(self.prog.inputs)}), got {len(means)}")
        factor = list(factor) if factor is not None else [None] * n
        if len(factor) != n:
            raise ValueError(f"factor needs one row per input ({n}), got {len(factor)}")
        self.means = list(means)
        self.factor = factor
        self.k = max((len(r) for r in factor if r is not None), default=0)
        self.Float = _float_type(self.means, factor)
        unknown = set(uniforms or {}) - set(self.prog.uniforms)
        if unknown:
            raise ValueError(f"unknown uniform(s) {sorted(unknown)} for shader {self.prog.name!r}; "
                             f"it has: {', '.join(self.prog.uniforms) or 'none'}")
        self.uniforms = {**self.prog.uniforms, **(uniforms or {})}
        self.rv: dict[int, RV] = {}
        self.grads: dict[int, list | None] = {}
        self._seed = None
        self._input_index = {name: k for k, name in enumerate(self.prog.inputs)}

    def row(self, name: str):
        """The factor row (F^T e_input) of program input ``name``; None for an exact input."""
        return self.factor[self._input_index[name]]

    # affine gradients g = F^T grad, propagated from the op partials (lazily) --------------------
    def grad(self, i: int):
        if i in self.grads:
            return self.grads[i]
        node = self.prog.nodes[i]
        if node.op == "input":
            g = self.row(node.name)
        elif node.is_leaf or not node.deps:
            g = None
        else:
            args = [self.rv[a] for a in node.args]
            parts = P.get(node.op).deriv([a.mean for a in args], [a.var for a in args], node.params)
            g = None
            for a, d in zip(node.args, parts):
                ga = self.grad(a)
                if ga is None or _is_zero(d):
                    continue
                contrib = [d * x for x in ga]
                g = contrib if g is None else [x + y for x, y in zip(g, contrib)]
        self.grads[i] = g
        return g

    def covariance(self, i: int, node, choice: Choice, a: RV, b: RV):
        if a.exact or b.exact:
            return 0.0
        na_, nb_ = (self.prog.nodes[j] for j in node.args[:2])
        if na_.op == "input" and nb_.op == "input":
            # two program inputs: their covariance is known exactly, (F F^T)_ab, whatever the rule
            ra, rb = self.row(na_.name), self.row(nb_.name)
            return sum(x * y for x, y in zip(ra, rb))
        if choice.rho == "zero":
            return 0.0
        sab = std(a.var) * std(b.var)
        if choice.rho == "sampled":
            if i not in self.sp.rho_values:
                raise RuntimeError(f"node n{i} uses rho='sampled' but the program is not "
                                   "calibrated: call calibrate(...) or give rho_value in the choice file")
            return self.sp.rho_values[i] * sab
        ga, gb = self.grad(node.args[0]), self.grad(node.args[1])
        if ga is None or gb is None:
            return 0.0
        dot = sum(x * y for x, y in zip(ga, gb))
        na = sum(x * x for x in ga)
        nb = sum(y * y for y in gb)
        rho = dr.clip(dot * dr.rsqrt(dr.maximum(na * nb, 1e-38)), -1.0, 1.0)
        # snap rounding-level deviations from +-1 (fully correlated operands)
        rho = dr.select(dr.abs(rho) > 1.0 - 1e-6, dr.sign(rho), rho)
        rho = dr.select(na * nb > 1e-38, rho, 0.0)
        return rho * sab

    # Monte Carlo ---------------------------------------------------------------------------------
    def seed(self):
        if self._seed is None:
            UInt32 = dr.uint32_array_t(self.Float)
            s = UInt32(0x9E3779B9)
            for m in self.means:
                if dr.is_array_v(m):
                    s = _hash(s ^ dr.reinterpret_array(UInt32, self.Float(m)))
            self._seed = s
        return self._seed

    def normal(self, i: int, sample: int, operand: int):
        UInt32 = dr.uint32_array_t(self.Float)
        base = self.seed() ^ UInt32((i * 7919 + sample * 104729 + operand * 15485863) & 0xFFFFFFFF)
        h1 = _hash(base)
        h2 = _hash(h1 ^ 0x68E31DA4)
        u1 = (self.Float(h1 >> 8) + 0.5) * (1.0 / 16777216.0)
        u2 = self.Float(h2 >> 8) * (1.0 / 16777216.0)
        return dr.sqrt(-2.0 * dr.log(u1)) * dr.cos(2.0 * math.pi * u2)

    def mc(self, i, node, prim, args, cov, n):
        if prim.name in LINEAR and sum(not a.exact for a in args) == 1:
            # affine in its one varying operand: the moments are exact, and sampling them would
            # only add noise (and could leave the range of the value it scales, e.g. mod's fract)
            return kernel_rule(node.op, "gaussian")(KERNELS["gaussian"], args, cov, node.params)
        zs = [[self.normal(i, s, j) for j in range(len(args))] for s in range(n)]
        sds = [std(a.var) for a in args]
        rho = 0.0
        if len(args) == 2 and not _is_zero(cov):
            rho = dr.clip(cov / dr.maximum(sds[0] * sds[1], 1e-30), -1.0, 1.0)
        total = 0.0
        total2 = 0.0
        for z in zs:
            xs = []
            for j, a in enumerate(args):
                if a.exact:
                    xs.append(a.mean)
                    continue
                zj = z[j]
                if j == 1 and not _is_zero(rho):
                    zj = rho * z[0] + dr.sqrt(dr.maximum(1.0 - rho * rho, 0.0)) * z[1]
                xs.append(a.mean + sds[j] * zj)
            f = prim.plain(*xs, *node.params)
            total = total + f
            total2 = total2 + f * f
        mean = total / n
        var = dr.maximum((total2 - n * mean * mean) / (n - 1), 0.0)
        return mean, var

    # one node ------------------------------------------------------------------------------------
    def node(self, i: int) -> RV:
        node = self.prog.nodes[i]
        if node.op == "input":
            row = self.row(node.name)
            var = 0.0 if row is None else sum(x * x for x in row)
            return RV(self.means[self._input_index[node.name]], var)
        if node.op == "uniform":
            return RV(self.uniforms[node.name], 0.0)
        if node.op == "const":
            return RV(node.value, 0.0)
        prim = P.get(node.op)
        args = [self.rv[a] for a in node.args]
        plain = prim.plain(*[a.mean for a in args], *node.params)
        if all(a.exact for a in args):
            return RV(plain, 0.0)
        choice = self.sp.choices[i]
        # section 4.4: limit sigma near singularities
        if prim.singular is not None and choice.rule != "none":
            j = prim.singular_arg
            a = args[j]
            if not a.exact:
                d = prim.singular(a.mean, *node.params)
                kname = "gaussian" if choice.rule == "dorn" else choice.rule   # dorn's mean is the Gaussian rule
                reach = KERNELS[kname].reach if kname in KERNELS else 3.0
                smax = 0.5 * d * (math.sqrt(3.0) / reach)
                args = list(args)
                args[j] = RV(a.mean, dr.minimum(a.var, smax * smax))
        cov = self.covariance(i, node, choice, args[0], args[1]) if prim.correlated else 0.0
        if choice.rule in KERNEL_RULES:
            mean, var = kernel_rule(node.op, choice.rule)(KERNELS[choice.rule], args, cov, node.params)
        elif choice.rule == "mc":
            mean, var = self.mc(i, node, prim, args, cov, choice.samples)
        else:   # none / dorn
            if choice.rule == "dorn":
                mean, _ = kernel_rule(node.op, "gaussian")(KERNELS["gaussian"], args, cov, node.params)
            else:
                mean = plain
            s = dorn_std(node.op, [a.mean for a in args], [std(a.var) for a in args])
            var = s * s
        return self.finish(prim, args, plain, mean, var, choice.rule)

    def finish(self, prim, args, plain, mean, var, rule) -> RV:
        F = self.Float
        mean = F(mean) if not dr.is_array_v(mean) else mean
        var = F(var) if not dr.is_array_v(var) else var
        if prim.name in LINEAR and rule in KERNEL_RULES:
            return RV(dr.clip(mean, -BIG, BIG), dr.minimum(var, BIG * BIG))
        plain = dr.clip(plain, -BIG, BIG)      # x^8 at 1e6, 1/0^2: the plain op may overflow
        if prim.bounds is not None:
            lo, hi = prim.bounds
            mean = dr.clip(mean, lo, hi)
            var = dr.minimum(var, (0.5 * (hi - lo)) ** 2)
        mean = dr.select(dr.isnan(mean), plain, dr.clip(mean, -BIG, BIG))
        # a NaN variance comes from inf - inf (overflowing squares): saturate it
        var = dr.select(dr.isnan(var), BIG * BIG, dr.clip(var, 0.0, BIG * BIG))
        zero = None
        for a in args:
            if not a.exact:
                z = a.var == 0.0
                zero = z if zero is None else zero & z
        if zero is not None:
            mean = dr.select(zero, plain, mean)
            var = dr.select(zero, 0.0, var)
        return RV(mean, var)

    def run(self) -> list[tuple[Any, Any]]:
        for i in self.prog.live:
            self.rv[i] = self.node(i)
        out = []
        for o in self.prog.outputs:
            r = self.rv[o]
            mean = r.mean if dr.is_array_v(r.mean) else self.Float(r.mean)
            out.append((mean, r.var))
        return out
