"""The tracer, the program, the plain ops, the smoothing engine's plumbing and its bad-input errors."""

from __future__ import annotations

import json
import math

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import ops as o
from mi_bandlimit import primitives as P
from mi_bandlimit.smooth import _Interpreter

from conftest import Array3f, Float, expect1, stats  # noqa: E402


def _ops(program) -> list[str]:
    return [program.nodes[i].op for i in program.live]


# ---- tracing ---------------------------------------------------------------------------------------
def test_cse_shares_a_repeated_subexpression():
    def f(x, y):
        return o.sin(x * y) + (x * y) * o.cos(x * y)
    p = mb.trace(f)
    assert _ops(p).count("mul") == 2          # x*y once, (x*y)*cos(x*y) once
    xy = [i for i in p.live if p.nodes[i].op == "mul" and p.nodes[i].args == (0, 1)]
    assert len(xy) == 1
    users = [p.nodes[i].op for i in p.live if xy[0] in p.nodes[i].args]
    assert sorted(users) == ["cos", "mul", "sin"]
    # identical operands are rewritten to ops that know their full correlation
    q = mb.trace(lambda x: o.sin(x) * o.sin(x) + (o.cos(x) - o.cos(x)))
    assert _ops(q) == ["input", "sin", "pow"]


def test_constant_folding():
    p = mb.trace(lambda x: x + 2.0 * 3.0 + o.sin(0.5) * x)
    consts = [p.nodes[i].value for i in p.live if p.nodes[i].op == "const"]
    assert 6.0 in consts
    assert any(abs(c - math.sin(0.5)) < 1e-12 for c in consts)
    assert "sin" not in _ops(p)
    # algebraic identities: x * 1, x + 0, --x are no nodes at all
    q = mb.trace(lambda x: -(-(x * 1.0 + 0.0)))
    assert _ops(q) == ["input"]


def test_exact_nodes_carry_no_variance():
    def f(x, k=2.0):
        return x * o.sin(k) + o.cos(3.0 * k)
    p = mb.trace(f)
    exact = [i for i in p.live if not p.nodes[i].deps]
    assert {p.nodes[i].op for i in exact} >= {"uniform", "sin", "cos", "const"}
    sp = mb.smooth(f)
    it = _Interpreter(sp, [Float(0.3, 0.7)], [[Float(0.2, 0.2)]], None)
    it.run()
    for i in exact:                           # the variance of an exact node is the float 0.0
        assert it.rv[i].exact and isinstance(it.rv[i].var, float)
    for i in p.live:
        if p.nodes[i].deps:
            assert not it.rv[i].exact
    assert [c.id for c in p.approximable()] == [f"n{i}" for i in p.live
                                               if p.nodes[i].deps and not p.nodes[i].is_leaf]


def test_program_printing_and_inputs():
    def shade(u, n, gain=1.5, tint=(0.1, 0.2, 0.3)):
        return o.vec3(u * gain, o.dot(n, n), u * tint[2])
    p = mb.trace(shade, shapes={"n": 3})
    assert p.inputs == ["u", "n.x", "n.y", "n.z"]
    assert p.params == [("u", 1), ("n", 3)]
    assert p.uniforms == {"gain": 1.5, "tint.x": 0.1, "tint.y": 0.2, "tint.z": 0.3}
    assert len(p.outputs) == 3
    text = str(p)
    assert text.splitlines()[0].startswith("program shade(u, n.x, n.y, n.z) uniforms(gain")
    assert "input u" in text and "uniform gain" in text and "uniform tint.z" in text
    assert "mul(" in text and "return n" in text
    assert "# exact" in text                    # the uniforms are exact


def test_approximable_lists_only_varying_op_nodes():
    def f(x, y, k=0.5):
        return o.fract(x * 3.0) + o.sin(k) * y + o.exp(k)
    p = mb.trace(f)
    nodes = p.approximable()
    assert [c.op for c in nodes] == [p.nodes[int(c.id[1:])].op for c in nodes]
    assert all(p.nodes[int(c.id[1:])].deps for c in nodes)
    ops = [c.op for c in nodes]
    assert "fract" in ops and "sin" not in ops and "exp" not in ops
    by_op = {c.op: c for c in nodes}
    assert by_op["fract"].rules == mb.RULES and by_op["fract"].rhos == ("zero",)
    assert by_op["add"].rhos == mb.RHOS
    # stable ids: tracing again gives the same genome
    assert [(c.id, c.op, c.rules, c.rhos) for c in mb.trace(f).approximable()] == \
        [(c.id, c.op, c.rules, c.rhos) for c in nodes]


# ---- plain ops ----------------------------------------------------------------------------------------
PLAIN = [
    ("sin", o.sin, np.sin), ("cos", o.cos, np.cos), ("tan", o.tan, np.tan),
    ("asin", o.asin, lambda x: np.arcsin(np.clip(x, -1, 1))),
    ("acos", o.acos, lambda x: np.arccos(np.clip(x, -1, 1))),
    ("atan", o.atan, np.arctan), ("sinh", o.sinh, np.sinh), ("cosh", o.cosh, np.cosh),
    ("tanh", o.tanh, np.tanh), ("exp", o.exp, np.exp),
    ("log", o.log, lambda x: np.log(np.maximum(x, 1e-30))),
    ("sqrt", o.sqrt, lambda x: np.sqrt(np.maximum(x, 0))), ("abs", o.abs, np.abs),
    ("sign", o.sign, np.sign), ("floor", o.floor, np.floor), ("ceil", o.ceil, np.ceil),
    ("fract", o.fract, lambda x: x - np.floor(x)), ("heaviside", o.heaviside, lambda x: (x > 0) * 1.0),
    ("pow3", lambda x: o.pow(x, 3), lambda x: x ** 3),
    ("pow0.5", lambda x: o.pow(x, 0.5), lambda x: np.sqrt(np.maximum(x, 0))),
    ("mod", lambda x: o.mod(x, 0.7), lambda x: np.mod(x, 0.7)),
    ("min", lambda x: o.min(x, 0.2), lambda x: np.minimum(x, 0.2)),
    ("max", lambda x: o.max(x, 0.2), lambda x: np.maximum(x, 0.2)),
    ("clamp", lambda x: o.clamp(x, -0.5, 0.5), lambda x: np.clip(x, -0.5, 0.5)),
    ("mix", lambda x: o.mix(1.0, 3.0, x), lambda x: 1.0 + 2.0 * x),
    ("step", lambda x: o.step(0.3, x), lambda x: (x >= 0.3) * 1.0),
    ("smoothstep", lambda x: o.smoothstep(-1.0, 1.0, x),
     lambda x: (lambda t: t * t * (3 - 2 * t))(np.clip((x + 1) / 2, 0, 1))),
    ("less", lambda x: o.less(x, 0.3), lambda x: (x < 0.3) * 1.0),
    ("greater_equal", lambda x: o.greater_equal(x, 0.3), lambda x: (x >= 0.3) * 1.0),
    ("atan2", lambda x: o.atan2(x, -0.5), lambda x: np.arctan2(x, -0.5)),
]


@pytest.mark.parametrize("name, fn, ref", PLAIN, ids=[p[0] for p in PLAIN])
def test_plain_ops_match_numpy(name, fn, ref):
    x = np.linspace(-3.0, 3.0, 61).astype(np.float32)
    x = x[np.abs(x - 0.3) > 1e-3]                     # skip the step's edge itself
    if name == "mod":                                 # and float32 ties at multiples of 0.7
        x = x[np.abs(x / 0.7 - np.round(x / 0.7)) > 1e-4]
    got = np.array(fn(Float(x)), dtype=np.float64)
    want = ref(x.astype(np.float64))
    assert np.all(np.abs(got - want) <= 2e-6 * (1 + np.abs(want))), np.max(np.abs(got - want))
    # the same op traced and run through the smoothing engine with a sigma ARRAY of zeros (the
    # rules and their sigma-0 guards run; a Python 0.0 would make the input exact and skip them)
    # is the same function
    m, v = stats(fn, "gaussian", [x.astype(np.float64)], [np.zeros_like(x, dtype=np.float64)])
    np.testing.assert_array_equal(m, got)
    assert np.all(v == 0)


def test_vec3_ops_plain_and_traced():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 20)).astype(np.float32)
    b = rng.normal(size=(3, 20)).astype(np.float32)
    A, B = Array3f(*[Float(r) for r in a]), Array3f(*[Float(r) for r in b])
    np.testing.assert_allclose(np.array(o.dot(A, B)), np.sum(a * b, 0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.array(o.length(A)), np.linalg.norm(a, axis=0), rtol=1e-6)
    n = o.normalize(A)
    assert isinstance(n, Array3f)
    np.testing.assert_allclose(np.array(n), a / np.linalg.norm(a, axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.array(o.cross(A, B)), np.cross(a.T, b.T).T, rtol=1e-5, atol=1e-5)

    def shade(p, q):
        return o.vec3(o.dot(p, q), o.length(p), o.normalize(p)[2])
    g = mb.smooth(shade, shapes={"p": 3, "q": 3})
    assert g.inputs == ["p.x", "p.y", "p.z", "q.x", "q.y", "q.z"]
    mean, var = g.stats(A, B, sigma=(0.0, 0.0))
    assert isinstance(mean, Array3f)
    np.testing.assert_allclose(np.array(mean[0]), np.sum(a * b, 0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.array(mean[1]), np.linalg.norm(a, axis=0), rtol=1e-6)
    np.testing.assert_allclose(np.array(mean[2]), a[2] / np.linalg.norm(a, axis=0), rtol=1e-5,
                               atol=1e-6)
    # smoothed: E[p . q] = mu_p . mu_q exactly for independent p, q; E|p|^2 = |mu|^2 + 3 s^2
    # (p.x * p.x multiplies a value by itself: the affine rho sees the correlation 1)
    g2 = mb.smooth(lambda p, q: o.vec3(o.dot(p, q), o.dot(p, p), 0.0), shapes={"p": 3, "q": 3},
                   rho="affine")
    mean, var = g2.stats(A, B, sigma=(0.1, 0.2))
    np.testing.assert_allclose(np.array(mean[0]), np.sum(a * b, 0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.array(mean[1]), np.sum(a * a, 0) + 3 * 0.01, rtol=1e-5)


def test_colour_shader_is_smoothed_per_channel():
    def colour(u, v):
        return o.vec3(o.sin(u * 3.0), o.fract(u + v), o.heaviside(v - 0.2))
    channels = [lambda u, v: o.sin(u * 3.0), lambda u, v: o.fract(u + v),
                lambda u, v: o.heaviside(v - 0.2)]
    mu = [np.linspace(-1, 1, 30), np.linspace(0, 0.5, 30)]
    for rule in ("gaussian", "box", "dorn"):
        g = mb.smooth(colour, rule=rule)
        mean, var = g.stats(Float(mu[0]), Float(mu[1]), sigma=(0.1, 0.3))
        assert isinstance(mean, Array3f) and isinstance(var, Array3f)
        for c, fn in enumerate(channels):
            m1, v1 = stats(fn, rule, mu, [0.1, 0.3])
            np.testing.assert_allclose(np.array(mean[c]), m1, rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(np.array(var[c]), v1, rtol=1e-6, atol=1e-7)


SHADERS = {
    "stripes": (lambda u, v: o.step(0.5, o.fract(u + 0.3 * o.sin(v)))),
    "rings": (lambda u, v: o.sin(10.0 * o.sqrt(u * u + v * v)) * o.exp(-u)),
    "checker": (lambda u, v: o.abs(o.heaviside(o.fract(u) - 0.5) - o.heaviside(o.fract(v) - 0.5))),
    "spec": (lambda u, v: o.pow(o.max(o.cos(u) * o.sin(v), 0.0), 25)),
    "mixed": (lambda u, v: o.atan2(v, u) / (1.0 + o.log(1.0 + u * u)) + o.floor(3.0 * v) * 0.1
              + o.clamp(o.tan(u), -2.0, 2.0) + o.acos(o.clamp(v, -1.0, 1.0))),
}


@pytest.mark.parametrize("rule", ["none", "dorn", "gaussian", "box", "tent", "mc"])
@pytest.mark.parametrize("name", list(SHADERS))
def test_sigma_zero_is_exactly_the_plain_shader(name, rule):
    fn = SHADERS[name]
    rng = np.random.default_rng(7)
    u = rng.uniform(-2, 2, 200).astype(np.float32)
    v = rng.uniform(-2, 2, 200).astype(np.float32)
    plain = np.array(fn(Float(u), Float(v)), dtype=np.float64)
    m, var = stats(mb.smooth(fn, rule=rule, samples=4), None, [u, v], [0.0, 0.0])
    np.testing.assert_array_equal(m, plain)
    assert np.all(var == 0.0)
    # sigma given as an array of zeros (the traced-texture path) changes nothing
    m, var = stats(mb.smooth(fn, rule=rule, samples=4), None, [u, v],
                   [np.zeros_like(u), np.zeros_like(v)])
    np.testing.assert_array_equal(m, plain)
    assert np.all(var == 0.0)


def test_uniforms_are_editable_without_retracing():
    def f(x, k=2.0):
        return o.sin(k * x)
    g = mb.smooth(f)
    x = Float(np.linspace(0, 1, 5))
    m3 = np.array(g(x, sigma=0.1, uniforms={"k": 3.0}))
    m3_ref = np.array(mb.smooth(lambda x, k=3.0: o.sin(k * x))(x, sigma=0.1))
    np.testing.assert_allclose(m3, m3_ref, rtol=1e-6)
    assert np.max(np.abs(m3 - np.array(g(x, sigma=0.1)))) > 1e-2


# ---- per-node rules and choice files ---------------------------------------------------------------
def _shader(u, v):
    return o.fract(u * 4.0) * o.sin(v) + o.heaviside(u - v)


def test_per_node_rules_and_default():
    p = mb.trace(_shader)
    ids = {c.op: c.id for c in p.approximable()}
    g = mb.smooth(_shader, rule={ids["fract"]: "box", ids["heaviside"]: "tent"}, default="dorn")
    by_id = {f"n{i}": c for i, c in g.choices.items()}
    assert by_id[ids["fract"]].rule == "box" and by_id[ids["heaviside"]].rule == "tent"
    assert by_id[ids["sin"]].rule == "dorn" and by_id[ids["add"]].rule == "dorn"
    # a node's rule changes the output; the single-op case equals the all-box program
    mu = [np.linspace(0, 1, 20), np.linspace(-1, 1, 20)]
    out = stats(g, None, mu, [0.05, 0.2])[0]
    assert np.max(np.abs(out - stats(_shader, "dorn", mu, [0.05, 0.2])[0])) > 1e-4
    one = mb.smooth(o.fract, rule={"n1": "box"}, default="gaussian")
    np.testing.assert_array_equal(stats(one, None, [mu[0]], [0.3])[0],
                                  stats(o.fract, "box", [mu[0]], [0.3])[0])
    # rho and samples per node
    g2 = mb.smooth(_shader, rule={ids["add"]: "mc"}, rho={ids["add"]: "affine"},
                   samples={ids["add"]: 16})
    c = {f"n{i}": c for i, c in g2.choices.items()}[ids["add"]]
    assert (c.rule, c.rho, c.samples) == ("mc", "affine", 16)


def test_choice_file_round_trip(tmp_path):
    p = mb.trace(_shader)
    ids = {c.op: c.id for c in p.approximable()}
    g = mb.smooth(_shader, rule={ids["fract"]: "tent", ids["mul"]: "mc", ids["sin"]: "none"},
                  rho={ids["add"]: "affine"}, samples={ids["mul"]: 4}, default="box")
    path = tmp_path / "choices.json"
    g.save(path)
    data = json.loads(path.read_text())
    assert data["default"]["rule"] == "box"
    assert data["nodes"][ids["fract"]]["rule"] == "tent"
    assert data["nodes"][ids["mul"]] == {"rule": "mc", "rho": "zero", "samples": 4}
    assert data["nodes"][ids["add"]] == {"rule": "box", "rho": "affine", "samples": 8}
    assert data["fingerprint"] == p.fingerprint()
    mu = [np.linspace(0, 1, 25), np.linspace(-1, 1, 25)]
    want = stats(g, None, mu, [0.05, 0.2])
    for again in (mb.smooth(_shader, choices=str(path)), mb.smooth(_shader, choices=data),
                  mb.smooth(_shader, rule=str(path))):
        got = stats(again, None, mu, [0.05, 0.2])
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        assert again.choice_dict()["nodes"] == g.choice_dict()["nodes"]


def test_program_fingerprint_is_structural():
    def other(u, v):
        return o.fract(u * 5.0) * o.sin(v) + o.heaviside(u - v)

    def with_uniform(u, v, k=2.0):
        return o.fract(u * k)
    a, b = mb.trace(_shader), mb.trace(_shader)
    assert a.fingerprint() == b.fingerprint() and len(a.fingerprint()) == 16
    assert mb.trace(other).fingerprint() != a.fingerprint()           # a constant differs
    assert mb.trace(lambda v, u: _shader(u, v)).fingerprint() != a.fingerprint()   # input order
    # uniforms' values change without a re-trace: they are not part of the fingerprint
    u1 = mb.trace(with_uniform)
    u2 = mb.trace(lambda u, v, k=3.0: o.fract(u * k))
    assert u1.fingerprint() == u2.fingerprint()


def test_choice_file_for_another_program_is_refused(tmp_path):
    def other(u, v):
        return o.fract(u * 5.0) * o.sin(v) + o.heaviside(u - v)
    path = tmp_path / "choices.json"
    mb.smooth(_shader, rule="box").save(path)
    with pytest.raises(ValueError, match="tuned for a different program: shader '_shader' "
                                         "fingerprint [0-9a-f]{16} vs [0-9a-f]{16}"):
        mb.smooth(other, choices=str(path))
    data = json.loads(path.read_text())
    with pytest.raises(ValueError, match="different program"):
        mb.smooth(other, choices=data)
    # a file from before fingerprints: accepted, with a warning
    del data["fingerprint"]
    path.write_text(json.dumps(data))
    with pytest.warns(UserWarning, match="no program fingerprint"):
        g = mb.smooth(_shader, choices=str(path))
    assert {c.rule for c in g.choices.values()} == {"box"}


# ---- second-order accuracy (supplement section 13) ----------------------------------------------------
@pytest.mark.parametrize("name, fn, f, rho, lo, hi", [
    ("exp(sin x)", lambda x: o.exp(o.sin(x)), lambda x: np.exp(np.sin(x)), "zero", 0.03, 0.2),
    ("sin(3 sin x)", lambda x: o.sin(3.0 * o.sin(x)), lambda x: np.sin(3 * np.sin(x)), "zero", 0.03, 0.2),
    # x^2 and x are correlated operands of +: fourth order needs the affine rho
    ("sin(x^2 + x)", lambda x: o.sin(x * x + x), lambda x: np.sin(x * x + x), "affine", 0.015, 0.1),
])
def test_gaussian_rule_error_shrinks_like_sigma_to_the_fourth(name, fn, f, rho, lo, hi):
    """The all-Gaussian mean of a smooth composition is exact to O(sigma^2): the error is
    O(sigma^4). The log-log slope of the worst error over mu in [0.2, 1.2] is measured over a
    sigma range whose smallest errors stay above float32 noise (~1e-7)."""
    sig = np.geomspace(lo, hi, 6).astype(np.float32).astype(np.float64)
    mus = np.linspace(0.2, 1.2, 6).astype(np.float32).astype(np.float64)
    M, S = np.meshgrid(mus, sig, indexing="ij")
    m, _ = stats(mb.smooth(fn, rule="gaussian", rho=rho), None, [M.ravel()], [S.ravel()])
    ref = np.array([expect1(f, a, b, "gaussian")[0] for a, b in zip(M.ravel(), S.ravel())])
    err = np.abs(m - ref).reshape(M.shape).max(0)
    slope = np.polyfit(np.log(sig), np.log(err), 1)[0]
    assert slope > 3.5, f"{name}: error ~ sigma^{slope:.2f} ({err})"


# ---- bad input --------------------------------------------------------------------------------------
def _f(x, y):
    return o.sin(x) * y


def test_unknown_rule_rho_node_and_samples():
    with pytest.raises(ValueError, match=r"unknown rule 'gauss'.*allowed: none, dorn, gaussian"):
        mb.smooth(_f, rule="gauss")
    with pytest.raises(ValueError, match=r"unknown rule 'boxx'.*node n2"):
        mb.smooth(_f, rule={"n2": "boxx"})
    with pytest.raises(ValueError, match=r"unknown rho rule 'full'"):
        mb.smooth(_f, rho="full")
    with pytest.raises(ValueError, match=r"unknown node id.*'n99'.*approximable nodes: n2, n3"):
        mb.smooth(_f, rule={"n99": "box"})
    with pytest.raises(ValueError, match=r"mc sample count 64.*2\.\.32"):
        mb.smooth(_f, rule="mc", samples=64)
    with pytest.raises(ValueError, match=r"unknown choice field.*'rules'"):
        mb.smooth(_f, choices={"default": {"rules": "box"}})
    with pytest.raises(FileNotFoundError, match=r"choice file .*nope\.json"):
        mb.smooth(_f, choices="/nonexistent/nope.json")


def test_bad_sigmas_and_means():
    g = mb.smooth(_f)
    x = Float(0.1, 0.2)
    with pytest.raises(ValueError, match=r"2 input\(s\) \(x, y\); got 1 sigma"):
        g(x, x, sigma=(0.1,))
    with pytest.raises(ValueError, match=r"got 3 sigma"):
        g(x, x, sigma=(0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match=r"sigma of input 'y' must be finite and >= 0, got -0.5"):
        g(x, x, sigma=(0.1, -0.5))
    with pytest.raises(ValueError, match=r"sigma of input 'x' has negative or NaN entries"):
        g(x, x, sigma=(Float(0.1, -0.1), 0.1))
    with pytest.raises(ValueError, match=r"sigma of input 'x' must be finite"):
        g(x, x, sigma=(math.inf, 0.1))
    with pytest.raises(TypeError, match=r"takes 2 input\(s\) \(x, y\), got 1"):
        g(x, sigma=(0.1, 0.1))
    with pytest.raises(ValueError, match=r"cov must be 2 x 2"):
        g(x, x, cov=((0.1,),))
    with pytest.raises(TypeError, match=r"sigma= or cov=, not both"):
        g(x, x, sigma=(0.1, 0.1), cov=((1, 0), (0, 1)))
    with pytest.raises(ValueError, match=r"unknown uniform\(s\) \['k'\]"):
        g(x, x, sigma=(0.1, 0.1), uniforms={"k": 1.0})


def test_unknown_op_and_untraceable_shaders():
    with pytest.raises(KeyError, match=r"unknown op 'nope'; known ops: .*sin"):
        P.get("nope")

    def branchy(x):
        if x > 0.5:
            return o.sin(x)
        return x
    with pytest.raises(mb.TraceError, match=r"branched on a traced value.*select"):
        mb.trace(branchy)
    with pytest.raises(mb.TraceError, match=r"branched on a traced value"):
        mb.smooth(lambda x: o.sin(x) if x else x)
    with pytest.raises(mb.TraceError, match=r"cannot be converted to a Python float"):
        mb.trace(lambda x: math.sin(x))
    with pytest.raises(mb.TraceError, match=r"width must be 1 or 3"):
        mb.trace(lambda n: n, shapes={"n": 2})
    with pytest.raises(mb.TraceError, match=r"shapes names unknown inputs \['m'\]"):
        mb.trace(lambda n: n, shapes={"m": 3})
    with pytest.raises(mb.TraceError, match=r"returns a scalar or 3 channels, not 2"):
        mb.trace(lambda x: (x, x))


def test_dr_values_are_not_silently_baked_into_a_trace():
    """A Dr.Jit array used inside a traced shader must be an input, not a hidden constant."""
    table = Float(1.0, 2.0)
    with pytest.raises(mb.TraceError, match=r"cannot use a .* inside a traced shader"):
        mb.trace(lambda x: x + table)
    assert dr.width(table) == 2
