"""Gradients through every smoothing rule: Dr.Jit AD against finite differences.

For every primitive of :data:`mi_bandlimit.primitives.PRIMITIVES` (the core's and those the
shader modules register) and every rule of :data:`mi_bandlimit.rules.ALL_RULES` it has (the baseline ``dorn2015`` too), a one-op
shader ``op(a x + b, y, z)`` (``a``, ``b`` uniforms, x, y, z varying inputs with sigma > 0) is
smoothed with the public API, and the derivative of the smoothed mean

* w.r.t. the input means (not for ``mc``: its sample seed hashes the input means) and
* w.r.t. the uniform ``a`` (it scales both the mean and the sigma of the op's argument)

from one ``dr.backward`` (lanes are independent, so d sum / d lane = d mean_lane / d lane)
must equal central finite differences of the same smoothed program, evaluated in the same
launch. Points include means within sigma of the singularities of log, sqrt, pow, div, tan,
asin and acos, where sigma is limited (Yang & Barnes 2018, sec. 4.4) and the limit itself
depends on the mean. Correlated binary ops are also checked with ``rho='affine'`` on operands
that share an input.

Where the rule is an exact convolution (``tests/test_rules.py``'s cases without a tolerance),
the derivatives are also checked against central differences of the float64 convolution
oracle (``conftest.expect1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
import mi_bandlimit.shaders  # noqa: F401  (registers the shader library's ops: noise, cospow)
from mi_bandlimit import ops as o
from mi_bandlimit import primitives as P
from mi_bandlimit.kernels import KERNELS
from mi_bandlimit.rules import ALL_RULES, has_rule

from conftest import KERNEL_NAMES, Float, expect1  # noqa: E402
from test_rules import UNARY, Unary  # noqa: E402  (the float64 oracles of the exact rules)

A0, B0 = 1.3, 0.2                 # the uniforms: argument 0 of the op is a x + b
SIGMAS = (0.02, 0.3, 1.0)         # sigma of x; y and z get 0.7 of it
STEP = 0.005                      # finite-difference step, in units of the local length scale
GENERIC = (-0.83, 0.41, 1.37)     # argument means away from every op's special points
GENERIC2 = (0.57, -1.12, 0.23)    # the same for the second and third argument

# Per op: params and the means of each argument (of the op's argument, not of x), chosen
# near the op's singularities and jumps. An op not listed takes no params and GENERIC points.
PARAMS: dict[str, list[tuple]] = {
    "pow": [(2.0,), (5.0,), (0.5,), (1.5,), (-0.5,), (-1.0,), (-2.0,)],
    "clamp": [(-0.3, 0.8)], "smoothstep": [(-0.3, 0.8)],
    "fract_step": [(0.3, True), (0.8, False)],
    "cospow": [(8.0,), (60.0,)],
    "gabor": [(1.0, 0.05, 0.05, 0.0, 64.0, 256.0, 0.0)],
    "vnoise": [(256.0, 0.0)],
}
POS = (0.05, 0.3, 2.5)                        # log, sqrt, fractional powers: 0.05 is near 0
POINTS: dict[str, tuple[tuple, ...]] = {
    "log": (POS,), "sqrt": (POS,),
    "tan": ((-1.2, 0.4, math.pi / 2 - 0.05),),
    "asin": ((-0.95, 0.4, 0.8),), "acos": ((-0.95, 0.4, 0.8),),
    "div": (GENERIC, (0.05, -0.7, 2.0)),
    "atan2": (GENERIC, (-0.7, 0.5, 1.1)),
    "select": ((0.3, 0.55, 0.7), GENERIC, (0.6, -1.1, 0.2)),
    "fract": ((-3.3, 0.1, 0.93, 7.37),), "floor": ((-3.3, 0.1, 0.93, 7.37),),
    "fract_step": ((-3.3, 0.1, 0.93, 7.37),),
    "heaviside": ((-0.3, 0.02, 0.9),), "sign": ((-0.3, 0.02, 0.9),), "abs": ((-0.3, 0.02, 0.9),),
    "gabor": ((3.1, 17.4), (-5.2, 9.9)), "vnoise": ((0.3, 2.7), (-1.6, 0.45)),
    "cospow": ((0.2, 0.9, 0.99),),
}


def _points(op: str, params: tuple) -> tuple[tuple, ...]:
    if op == "pow" and not float(params[0]).is_integer() or op == "pow" and params[0] < 0:
        return (POS if params[0] % 1 else (-0.7, 0.05, 1.4),)
    pts = POINTS.get(op, ())
    arity = P.get(op).arity
    return tuple(pts[j] if j < len(pts) else GENERIC if j == 0 else GENERIC2 for j in range(arity))


def _shader(op: str, params: tuple, arity: int, correlated: bool):
    """op(a x + b, y [+ x / 2], z) with uniforms a, b."""
    def args(x, a, b, rest):
        rest = list(rest)
        if correlated:
            rest[0] = rest[0] + 0.5 * x
        return (a * x + b, *rest)
    if arity == 1:
        def f1(x, a=A0, b=B0):
            return o.apply(op, (a * x + b,), params)
        return f1
    if arity == 2:
        def f2(x, y, a=A0, b=B0):
            return o.apply(op, args(x, a, b, (y,)), params)
        return f2
    if arity == 3:
        def f3(x, y, z, a=A0, b=B0):
            return o.apply(op, args(x, a, b, (y, z)), params)
        return f3
    raise ValueError(f"no gradient-check shader for op {op!r} of arity {arity}")


@dataclass(frozen=True)
class Case:
    op: str
    params: tuple
    rule: str
    rho: str = "zero"
    region: Callable | None = None    # a function of one phase (a periodic region), else op

    @property
    def id(self) -> str:
        if self.region is not None:
            return f"{self.op}[{self.rule}]"
        p = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in self.params[:2])
        return f"{self.op}{'(' + p + ')' if p else ''}[{self.rule}{'' if self.rho == 'zero' else ',' + self.rho}]"


def _cases() -> list[Case]:
    out = []
    for op in sorted(P.PRIMITIVES):
        prim = P.PRIMITIVES[op]
        for params in PARAMS.get(op, [()]):
            for rule in ALL_RULES:
                if not has_rule(op, rule):
                    continue
                out.append(Case(op, params, rule))
                if prim.correlated and prim.arity == 2 and rule == "gaussian":
                    out.append(Case(op, params, rule, "affine"))
    return out


CASES = _cases()


def test_every_op_with_params_has_a_case():
    """A new op with params needs its params here (the test builds its shader from them)."""
    missing = [op for op, p in P.PRIMITIVES.items() if p.params and op not in PARAMS]
    assert not missing, f"add PARAMS entries for {missing}"


def _length_scale(op: str, params: tuple, arg_means: np.ndarray, arg_sigma: np.ndarray, j: int):
    """min(sigma, distance to the op's singularity) of argument j: the scale of the FD step."""
    prim = P.get(op)
    scale = arg_sigma.copy()
    if prim.singular is not None and prim.singular_arg == j:
        d = np.array(prim.singular(Float(arg_means.astype(np.float32)), *params), dtype=np.float64)
        scale = np.minimum(scale, np.maximum(d, 1e-3))
    return scale


def _grad_check(case: Case):
    op, params = case.op, case.params
    corr = case.rho == "affine"
    if case.region is not None:
        pts, n = (REGION_POINTS,), 1
        shader = (lambda fn: lambda x, a=A0, b=B0: fn(a * x + b))(case.region)
    else:
        pts, n = _points(op, params), P.get(op).arity
        shader = _shader(op, params, n, corr)
    # base lanes: every combination of point index and sigma (the args' points zipped)
    k = max(len(p) for p in pts)
    m_arg = np.array([[p[i % len(p)] for p in pts] for i in range(k) for _ in SIGMAS])   # (N, n)
    sig = np.array([s for _ in range(k) for s in SIGMAS])
    sigmas = [sig] + [0.7 * sig] * (n - 1)
    mu = m_arg.copy()
    mu[:, 0] = (m_arg[:, 0] - B0) / A0
    if corr:
        mu[:, 1] = m_arg[:, 1] - 0.5 * mu[:, 0]
    N = len(sig)
    # FD steps: a fraction of the argument's length scale (sigma, or the singular distance)
    arg_sig = [A0 * sig] + [0.7 * sig] * (n - 1)
    scales = [arg_sig[0]] if case.region is not None else [
        _length_scale(op, params, m_arg[:, j], arg_sig[j], j) for j in range(n)]
    if case.rule in ("none", "mc", "dorn2015"):   # plain-op values: the op's length scale, not sigma
        scales = [np.minimum(sc, 0.01) for sc in scales]
    h_in = [STEP * scales[0] / A0] + [STEP * scales[j] for j in range(1, n)]
    if corr:                     # x moves argument 1 too (by x / 2)
        h_in[0] = np.minimum(h_in[0], STEP * scales[1] / 0.5)
    h_a = STEP * scales[0] / (np.abs(mu[:, 0]) + sig)
    # lanes: base, then (+h, -h, +h/2, -h/2) for each input and for a
    groups = [(None, 0.0)]
    for var in list(range(n)) + ["a"]:
        for f in (1.0, -1.0, 0.5, -0.5):
            groups.append((var, f))
    means = [np.concatenate([mu[:, j] + (f * h_in[j] if var == j else 0.0) for var, f in groups])
             for j in range(n)]
    a_lanes = np.concatenate([A0 + (f * h_a if var == "a" else np.zeros(N)) for var, f in groups])
    sig_lanes = [np.tile(s, len(groups)) for s in sigmas]
    g = mb.smooth(shader, rule=case.rule, rho=case.rho)
    xs = [Float(m.astype(np.float32)) for m in means]
    a = Float(a_lanes.astype(np.float32))
    dr.enable_grad(*xs, a)
    mean, _ = g.stats(*xs, sigma=tuple(Float(s.astype(np.float32)) for s in sig_lanes),
                      uniforms={"a": a, "b": Float(B0)})
    # lanes are independent: grad of lane i = d mean_i / d lane i (none / mc of a step: no path)
    dr.backward(dr.sum(mean), flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
    vals = np.array(mean, dtype=np.float64).reshape(len(groups), N)
    grads = {j: np.array(dr.grad(xs[j]), dtype=np.float64)[:N] for j in range(n)}
    grads["a"] = np.array(dr.grad(a), dtype=np.float64)[:N]
    fails = []
    wrt = ["a"] if case.rule == "mc" else list(range(n)) + ["a"]
    for var in wrt:
        gi = 1 + 4 * (list(range(n)) + ["a"]).index(var)
        # divide by the steps as float32 applied them
        lanes = np.asarray(means[var] if var != "a" else a_lanes, dtype=np.float32).astype(np.float64)
        x32 = lambda r: lanes[r * N:(r + 1) * N]
        fd = (vals[gi] - vals[gi + 1]) / (x32(gi) - x32(gi + 1))
        fd2 = (vals[gi + 2] - vals[gi + 3]) / (x32(gi + 2) - x32(gi + 3))
        ad = grads[var]
        length = scales[0] if var in (0, "a") else scales[var]
        if var == "a":
            length = length / (np.abs(mu[:, 0]) + sig)
        # FD truncation ~ STEP^2 |f'''| l^3 and rounding ~ eps |f| / (STEP l): both below 1e-3 |f| / l
        tol = 2e-2 * np.abs(fd) + 2e-3 * (1.0 + np.abs(vals[0])) / length
        smooth_lane = np.abs(fd - fd2) <= tol      # no jump (an mc sample, a plain step) inside
        # mc / none: a sample or the mean crossing a jump; a box-smoothed region with jumps:
        # its derivative jumps where a box edge crosses one (both are properties, not bugs)
        if case.rule in ("mc", "none") or (case.region is not None and case.rule == "box"):
            assert smooth_lane.mean() >= 0.5, f"{case.id}: d/d{var}: FD inconsistent on most lanes"
        else:
            assert smooth_lane.all(), \
                f"{case.id}: d/d{var}: the smoothed mean is not smooth: FD(h) {fd[~smooth_lane]} " \
                f"vs FD(h/2) {fd2[~smooth_lane]} at {m_arg[~smooth_lane].tolist()}"
        bad = smooth_lane & ~(np.abs(ad - fd) <= tol)
        bad |= ~np.isfinite(ad)
        if bad.any():
            i = int(np.argmax(bad))
            fails.append(f"d/d{'x' if var == 0 else var}: AD {ad[i]:.6g} vs FD {fd[i]:.6g} at arg "
                         f"means {m_arg[i].tolist()}, sigma_x {sig[i]:g} ({int(bad.sum())} lanes)")
    assert not fails, f"{case.id}: " + "; ".join(fails)


# Known gradient bugs, outside this test's files (strict xfails: remove the entry once fixed).
KNOWN_BUGS: dict = {}


def _param(case: Case):
    reason = KNOWN_BUGS.get((case.op, case.rule))
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(case, id=case.id, marks=marks)


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_gradient_matches_finite_differences(case: Case):
    _grad_check(case)


# ---- against the float64 convolution oracle, where the rule is exact --------------------------
EXACT_CASES = [c for c in UNARY if c.tol is None]


def _off_the_jumps(case: Unary) -> np.ndarray:
    """The case's means, those exactly on a jump moved by 0.013 (test_mean_on_a_jump covers those)."""
    mus = np.array(case.mus[:5], dtype=np.float64)
    if case.breaks:
        on = np.array([any(abs(m - b) < 1e-6 for b in case.breaks(m, 0.1)) for m in mus])
        mus = np.where(on, mus + 0.013, mus)
    return mus.astype(np.float32).astype(np.float64)


def _oracle(case: Unary, kernel: str, m: float, s: float) -> float:
    """E[f(m + s W)] in float64 (conftest.expect1)."""
    breaks = case.breaks(m, s) if case.breaks else ()
    return expect1(case.f, m, s, kernel, breaks)[0]


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("case", EXACT_CASES, ids=lambda c: c.id)
def test_gradient_matches_the_convolution_oracle(case: Unary, kernel: str):
    """d/dx and d/da of E[f(a X + b)], X ~ N(mu, s^2) (the kernel's law): the oracle's
    derivatives by central differences in float64, d/dmu = a E_m, d/da = mu E_m + s E_s."""
    mus = _off_the_jumps(case)
    pos = [sa for sa in case.sigmas if sa > 0]
    sigmas = sorted({pos[0], pos[len(pos) // 2]})              # of the op's argument
    pts = [(float(m), float(sa) / A0) for m in mus for sa in sigmas]
    mu = np.array([(m - B0) / A0 for m, _ in pts], dtype=np.float32)
    sx = np.array([sx for _, sx in pts], dtype=np.float32)
    g = mb.smooth(lambda x, a=A0, b=B0: case.shader(a * x + b), rule=kernel)
    x, a = Float(mu), Float(np.full(len(mu), A0, dtype=np.float32))
    dr.enable_grad(x, a)
    mean, _ = g.stats(x, sigma=Float(sx), uniforms={"a": a, "b": Float(B0)})
    dr.backward(dr.sum(mean), flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
    ad_x, ad_a = np.array(dr.grad(x), dtype=np.float64), np.array(dr.grad(a), dtype=np.float64)
    a32, b32 = float(np.float32(A0)), float(np.float32(B0))
    for i in range(len(pts)):
        mu_i, s_i = float(mu[i]), float(sx[i])
        m, s = a32 * mu_i + b32, a32 * s_i
        h = 1e-4 * s
        e_m = (_oracle(case, kernel, m + h, s) - _oracle(case, kernel, m - h, s)) / (2 * h)
        e_s = (_oracle(case, kernel, m, s + h) - _oracle(case, kernel, m, s - h)) / (2 * h)
        ref_x, ref_a = a32 * e_m, mu_i * e_m + s_i * e_s
        e0, e2 = expect1(case.f, m, s, kernel, case.breaks(m, s) if case.breaks else ())
        scale = max(math.sqrt(max(e2, 0.0)), case.floor) / s     # value scale / length scale
        for name, got, ref in (("x", ad_x[i], ref_x), ("a", ad_a[i], ref_a)):
            assert abs(got - ref) <= 2e-3 * abs(ref) + 1e-3 * scale, \
                f"{case.id} [{kernel}]: d/d{name} {got:.7g}, oracle {ref:.7g} at arg mean {m:.4g}, " \
                f"sigma {s:.3g}"



@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_mean_on_a_jump(kernel: str):
    """d/dmu of smoothed heaviside, sign, fract, floor and a square wave at a mean exactly on
    their jump equals the float64 oracle's (the kernel's density there, times the jump)."""
    shaders = {"heaviside": (o.heaviside, 0.0, -1.0), "sign": (o.sign, 0.0, -2.0),
               "fract": (o.fract, 2.0, 1.0), "floor": (o.floor, -1.0, -1.0),
               "step(.3,fract)": (lambda x: o.step(0.3, o.fract(x)), 0.3, -1.0)}
    s = 0.05
    density = {"gaussian": 1 / math.sqrt(2 * math.pi), "box": 1 / (2 * math.sqrt(3)),
               "tent": 1 / math.sqrt(6)}[kernel] / s
    for name, (shader, edge, jump_down) in shaders.items():
        g = mb.smooth(shader, rule=kernel)
        x = Float(edge)
        dr.enable_grad(x)
        mean, _ = g.stats(x, sigma=s)
        dr.backward(mean, flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
        slope = 1.0 if name == "fract" else 0.0            # the smooth part of the derivative
        want = slope - jump_down * density                  # d/dmu E = f' + (jump up) k(0) / s
        got = float(np.array(dr.grad(x))[0])
        assert abs(got - want) <= 1e-3 * abs(want), f"{name} [{kernel}]: d/dmu {got:.6g}, want {want:.6g}"


# ---- periodic regions (sub-programs of one phase smoothed as one function) ---------------------
REGION_POINTS = (-1.37, 0.11, 0.46, 0.83, 2.29)


def _region_cases() -> list[Case]:
    from test_periodic import TABLE
    return [Case(f"region:{name}", (), k, region=fn) for name, (fn, *_r) in TABLE.items()
            for k in KERNEL_NAMES]


@pytest.mark.parametrize("case", _region_cases(), ids=lambda c: c.id)
def test_gradient_through_a_periodic_region(case: Case):
    """fn(a x + b) for the periodic-region table functions: the region is found (its coefficients
    are fixed on the host; a and b move its phase and width) and AD matches FD."""
    from mi_bandlimit.periodic import find_regions
    assert find_regions(mb.trace(lambda x, a=A0, b=B0: case.region(a * x + b))), case.id
    _grad_check(case)


# the safe plain ops clamp into the domain; outside it d/dx must be 0, not 0 * inf = NaN
OUTSIDE = [("sqrt", (), -0.5), ("log", (), -0.5), ("pow", (0.5,), -0.5), ("pow", (-0.5,), -0.5),
           ("asin", (), 1.5), ("acos", (), -1.5), ("div", (), 0.0)]

@pytest.mark.parametrize("op,params,x", [
    pytest.param(op, p, x, id=f"{op}{p or ''}") for op, p, x in OUTSIDE])
def test_plain_shader_gradient_is_finite_outside_the_domain(op, params, x):
    """The plain shader (what a render runs with rule none or without a footprint) and the
    smoothed one under rule none, at a point outside the op's domain: the gradient w.r.t. the
    input and a uniform is finite."""
    n = P.get(op).arity
    shader = _shader(op, params, n, False)
    g = mb.smooth(shader, rule="none")
    pts = [(x - B0) / A0] + [x] * (n - 1)   # div: the divisor (argument 1) at 0
    if op == "div":
        pts = [GENERIC[0], 0.0]
    xs = [Float([v, v]) for v in pts]      # two lanes: width-1 literals fold the zero weights away
    a = Float([A0, A0])
    dr.enable_grad(*xs, a)
    mean, _ = g.stats(*xs, sigma=tuple([0.1] * n), uniforms={"a": a})
    dr.backward(dr.sum(mean + shader(*xs, a=a)), flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
    grads = [float(np.array(dr.grad(v))[0]) for v in (*xs, a)]
    assert all(math.isfinite(v) for v in grads), f"{op}{params}: gradients {grads} at {pts}"
