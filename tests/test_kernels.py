"""Kernels as objects: a kernel added in one line gets every op's rule, checked by convolution.

The added kernel is a trapezoid, the convolution of two boxes of half-widths 1.5 and
sqrt(0.75) (unit variance): piecewise linear with four knots, E[W^4] = 2.25 (box 1.8, tent
2.4, Gaussian 3), so no existing kernel's maths can pass for it. Its rules are looked up
through the table (``rules.kernel_rule(op, "trapezoid")``) and run by a small interpreter
that follows the engine's contract (sigma limited near singularities, results clipped to the
op's bounds) on every one-op case of tests/test_rules.py, against float64 convolution with
the trapezoid's own density (:mod:`mi_bandlimit.oracle`).
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import primitives as P
from mi_bandlimit.kernels import KERNELS, BoxSpline, register_kernel
from mi_bandlimit.rules import kernel_rule
from mi_bandlimit.rv import RV
from mi_bandlimit.smooth import BIG

from conftest import Float, expect1, expect2, grid, record  # noqa: E402
from test_rules import BINARY, EXACT, UNARY, _errors  # noqa: E402

TRAPEZOID_WIDTHS = (1.5, math.sqrt(0.75))


@pytest.fixture(scope="module")
def trapezoid():
    k = register_kernel(BoxSpline("trapezoid", TRAPEZOID_WIDTHS, nodes_per_piece=5))
    yield k
    KERNELS.pop("trapezoid", None)


def test_trapezoid_is_a_new_kernel(trapezoid):
    m4 = trapezoid.moment(4)
    assert trapezoid.moment(2) == pytest.approx(1.0, abs=1e-12)
    assert m4 == pytest.approx(2.25, abs=1e-12)
    for other in ("gaussian", "box", "tent"):
        assert abs(KERNELS[other].moment(4) - m4) > 0.1
    assert len(trapezoid.knots) == 4 and trapezoid.order == 2
    w = np.linspace(-3, 3, 2001)
    assert np.sum(trapezoid.pdf_numpy(w)) * (w[1] - w[0]) == pytest.approx(1.0, abs=1e-6)


def test_register_kernel_rejects_bad_input(trapezoid):
    with pytest.raises(ValueError, match="already registered"):
        register_kernel(BoxSpline("trapezoid", (math.sqrt(3.0),)))
    with pytest.raises(ValueError, match="unit variance"):
        BoxSpline("wide", (2.0,))
    with pytest.raises(TypeError, match="expected a Kernel"):
        register_kernel("box")


@pytest.mark.parametrize("name", ["gaussian", "box", "tent", "trapezoid"])
def test_kernel_methods_against_numerical_integrals(name, trapezoid):
    """charfn, mgf, partial moments up to degree 6 and the quadrature nodes vs float64 integrals."""
    k = KERNELS[name]
    lo, hi = k.support
    w = np.linspace(lo, hi, 400001)
    dw = w[1] - w[0]
    pdf = k.pdf_numpy(w)

    def integral(g):
        v = g * pdf
        return float(np.sum(v[1:] + v[:-1]) * 0.5 * dw)
    for t in (0.3, 1.7, 4.0):
        assert float(k.charfn(Float(t))[0]) == pytest.approx(integral(np.cos(t * w)), abs=2e-6)
        assert float(k.mgf(Float(t))[0]) == pytest.approx(integral(np.exp(t * w)), rel=2e-5)
    for a in (-2.0, -0.4, 0.0, 1.1, 3.0):
        got = k.cdf_moments(Float(a), 6)
        for j in range(7):
            want = expect1(lambda x: np.where(x < a, x ** j, 0.0), 0.0, 1.0, k, [a])[0]
            assert float(got[j][0] if dr.is_array_v(got[j]) else got[j]) == pytest.approx(want, abs=3e-6)
    nodes, weights = np.array(k.quad_nodes), np.array(k.quad_weights)
    for j in range(0, 9, 2):
        assert float(np.sum(weights * nodes ** j)) == pytest.approx(k.moment(j), rel=1e-9)


def _run(prog, kernel, means: list, sigmas: list):
    """Evaluate a traced program with ``kernel``'s table rules, as the engine does."""
    rv: dict[int, RV] = {}
    for i in prog.live:
        node = prog.nodes[i]
        if node.op == "input":
            j = prog.inputs.index(node.name)
            rv[i] = RV(Float(means[j]), Float(sigmas[j]) ** 2)
            continue
        if node.op == "const":
            rv[i] = RV(node.value, 0.0)
            continue
        prim = P.get(node.op)
        args = [rv[a] for a in node.args]
        plain = prim.plain(*[a.mean for a in args], *node.params)
        if all(a.exact for a in args):
            rv[i] = RV(plain, 0.0)
            continue
        if prim.singular is not None and not args[prim.singular_arg].exact:
            a = args[prim.singular_arg]
            smax = 0.5 * prim.singular(a.mean, *node.params) * math.sqrt(3.0) / kernel.reach
            args[prim.singular_arg] = RV(a.mean, dr.minimum(a.var, smax * smax))
        rule = kernel_rule(node.op, kernel.name)
        assert rule is not None, f"op {node.op!r} has no rule for the new kernel"
        mean, var = rule(kernel, args, 0.0, node.params)
        mean, var = Float(mean) + 0.0 * plain, Float(var) + 0.0 * plain
        if prim.bounds is not None:
            mean = dr.clip(mean, *prim.bounds)
            var = dr.minimum(var, (0.5 * (prim.bounds[1] - prim.bounds[0])) ** 2)
        zero = None
        for a in args:
            if not a.exact:
                z = a.var == 0.0
                zero = z if zero is None else zero & z
        plain = dr.clip(plain, -BIG, BIG)
        mean = dr.select(dr.isnan(mean), plain, dr.clip(mean, -BIG, BIG))
        var = dr.select(dr.isnan(var), BIG * BIG, dr.clip(var, 0.0, BIG * BIG))
        rv[i] = RV(dr.select(zero, plain, mean), dr.select(zero, 0.0, var))
    out = rv[prog.outputs[0]]
    return np.array(out.mean, dtype=np.float64), np.array(out.var, dtype=np.float64)


def _tol(case):
    if case.tol is None:
        return EXACT
    return tuple(max(case.tol["box"][i], case.tol["tent"][i]) for i in range(2))


@pytest.mark.parametrize("case", UNARY, ids=lambda c: c.id)
def test_new_kernel_unary_against_convolution(case, trapezoid):
    mu, s = grid(case.mus, case.sigmas)
    got_m, got_v = _run(mb.trace(case.shader), trapezoid, [mu], [s])
    s_eff = s if case.dist is None else np.minimum(s, 0.5 * case.dist(mu) * math.sqrt(3.0) / trapezoid.reach)
    ref = np.array([expect1(case.f, mu[i], s_eff[i], trapezoid,
                            case.breaks(mu[i], s_eff[i]) if case.breaks else ())
                    for i in range(len(mu))])
    em, ev = _errors(got_m, got_v, ref[:, 0], ref[:, 1], case.floor)
    tol = _tol(case)
    i, j = int(np.argmax(em)), int(np.argmax(ev))
    record(f"{case.id} [trapezoid]", float(em[i]), float(ev[j]))
    assert em[i] <= tol[0], f"{case.id}: mean error {em[i]:.3g} at mu={mu[i]:.4g} sigma={s[i]:.3g}"
    assert ev[j] <= tol[1], f"{case.id}: variance error {ev[j]:.3g} at mu={mu[j]:.4g} sigma={s[j]:.3g}"


@pytest.mark.parametrize("case", BINARY, ids=lambda c: c.id)
def test_new_kernel_binary_against_convolution(case, trapezoid):
    pts = [(m1, s1, m2, s2) for (m1, m2) in case.mus for (s1, s2) in case.sigmas]
    m1, s1, m2, s2 = (np.array([p[i] for p in pts], dtype=np.float32).astype(np.float64)
                      for i in range(4))
    got_m, got_v = _run(mb.trace(case.shader), trapezoid, [m1, m2], [s1, s2])
    ref = np.array([expect2(case.f, m1[i], s1[i], m2[i], s2[i], trapezoid, case.breaks2)
                    for i in range(len(pts))])
    em, ev = _errors(got_m, got_v, ref[:, 0], ref[:, 1], case.floor)
    tol = _tol(case)
    record(f"{case.id} [trapezoid]", float(np.max(em)), float(np.max(ev)))
    assert np.max(em) <= tol[0] and np.max(ev) <= tol[1], (case.id, np.max(em), np.max(ev))


def test_every_core_op_has_a_rule_for_the_new_kernel(trapezoid):
    missing = [op for op in sorted(P.PRIMITIVES) if kernel_rule(op, "trapezoid") is None]
    assert missing == []


def test_a_kernel_of_another_form_lacks_only_the_per_form_rules():
    """Entries written per kernel form (by_form) serve no kernel of an unknown form; every
    kernel-generic entry does. The by_form ops are the explicit list of form-specific rules."""
    from mi_bandlimit.kernels import GaussianKernel

    class OtherForm(GaussianKernel):
        exact_form = "other"

    register_kernel(OtherForm("other-form"))
    try:
        lacking = sorted(op for op in P.PRIMITIVES if kernel_rule(op, "other-form") is None)
        assert lacking == sorted(op for op in ("atan", "floor", "tanh", "cospow") if op in P.PRIMITIVES)
        assert kernel_rule("sin", "other-form") is kernel_rule("sin", "gaussian")
    finally:
        KERNELS.pop("other-form", None)


# ---- periodic regions: smoothed as one function of the phase under the new kernel too -------
PERIODIC_SIGMAS = (1e-3, 0.01, 0.05, 0.15, 0.2, 0.22, 0.3, 0.6, 1.0, 3.0, 10.0)


@pytest.mark.parametrize("name", ["triangle", "smoothstep", "mod_square"])
def test_new_kernel_periodic_region_against_convolution(name, trapezoid):
    """The region rule (local quadrature on the trapezoid's density pieces below the switch
    sigma 1/2 / half-width ~ 0.21, repeated integration at its four knots above) vs float64
    convolution with the trapezoid's density."""
    from test_periodic import TABLE
    f, fnp, bb, period = TABLE[name]
    sp = mb.smooth(f, rule="trapezoid")
    assert len(sp.plan.regions) == 1 and sp.program.outputs[0] in sp.plan.regions
    mu, s = grid(np.linspace(0.0, 1.0, 21), PERIODIC_SIGMAS)
    m, v = sp.stats(Float(mu), sigma=Float(s))
    m, v = np.array(m, dtype=np.float64), np.array(v, dtype=np.float64)
    for i in range(len(mu)):
        reach = 3.0 * s[i] + 2.0
        br = [(k + b) * period for k in range(int((mu[i] - reach) / period) - 1,
                                              int((mu[i] + reach) / period) + 2) for b in bb]
        e1, e2 = expect1(fnp, float(mu[i]), float(s[i]), trapezoid, br)
        assert abs(m[i] - e1) < 1e-5, (name, mu[i], s[i], m[i], e1)
        assert abs(v[i] - (e2 - e1 * e1)) < 1e-5, (name, mu[i], s[i], v[i], e2 - e1 * e1)


# ---- the derivative of the normal CDF ----------------------------------------------------------
@pytest.mark.parametrize("w0", [-1.0, 0.0, 1e-7, 1.0])
def test_normal_cdf_forward_derivative_is_the_normal_pdf(w0):
    """d Phi / dw = phi everywhere, also at w = 0 where |w| has derivative 0; values unchanged."""
    from mi_bandlimit.kernels import normal_pdf_cdf
    want_pdf = math.exp(-0.5 * w0 * w0) / math.sqrt(2.0 * math.pi)
    w = Float(w0)
    dr.enable_grad(w)
    _, Phi = normal_pdf_cdf(w)
    dr.forward(w)
    assert float(dr.grad(Phi)[0]) == pytest.approx(want_pdf, rel=1e-6)
    _, Phi_plain = normal_pdf_cdf(Float(w0))
    assert float(Phi[0]) == float(Phi_plain[0])
    assert float(Phi[0]) == pytest.approx(0.5 * math.erfc(-w0 / math.sqrt(2.0)), abs=2e-7)


def test_a_mean_on_a_step_gets_the_density_as_gradient():
    """d/dmu E[step(0.5, X)] = phi((mu - 0.5) / sigma) / sigma, also with mu exactly on the step."""
    from mi_bandlimit import ops as o
    sp = mb.smooth(lambda x: o.step(0.5, x))
    mu = Float([0.5, 0.5, 0.3])
    sig = np.array([0.1, 0.01, 0.1])
    dr.enable_grad(mu)
    m, _ = sp.stats(mu, sigma=Float(sig))
    dr.backward(dr.sum(m))
    z = (np.array([0.5, 0.5, 0.3]) - 0.5) / sig
    want = np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi) / sig
    assert np.allclose(np.array(dr.grad(mu)), want, rtol=1e-5)
