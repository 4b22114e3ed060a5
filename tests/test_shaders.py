"""The shader library: registry, plain outputs against independent numpy formulas, Mitsuba's
checkerboard, parallax mappings, and smoothed renders against ground truth on the plane.

The numpy implementations below are written from the formulas in docs/shaders.md ("Shaders",
"Geometries and parallax mappings"), not from the library code; they evaluate in float64
on the float32 inputs. Points within float32 rounding of a discontinuity may land on the
other side, so at most 1% of the points may differ.
"""

from __future__ import annotations

import inspect
import math

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Array3f, Float

import mi_bandlimit as mb
from mi_bandlimit import shaders as S
from mi_bandlimit.shaders import _hash

N_POINTS = 400
TOL = 2e-4            # float32 arithmetic through ~100 ops, values of order 1
LIGHT = np.array([0.3, 0.8, 1.0]) / np.linalg.norm([0.3, 0.8, 1.0])


# ---- independent numpy formulas ----------------------------------------------------------------
def H(x):
    return (x > 0).astype(np.float64)


def fract(x):
    return x - np.floor(x)


def dot(a, b):
    return np.sum(a * b, axis=0)


def unit(a):
    return a / np.linalg.norm(a, axis=0)


def lambert_phong(n, light, view, p, gated=True):
    """LN = max(L.N, 0); spec = [LN > 0] max(R.V, 0)^p, R = 2 LN N - L."""
    LN = np.maximum(dot(light, n), 0.0)
    R = 2.0 * LN * n - light
    spec = np.maximum(dot(R, view), 0.0) ** p
    return LN, (np.where(LN > 0, spec, 0.0) if gated else spec)


def np_checkerboard(f):
    s, t = H(fract(f["u"] / 20) - 0.5), H(fract(f["v"] / 20) - 0.5)
    LN, sp = lambert_phong(f["n"], f["light"], f["view"], 50)
    return LN * (s * t + (1 - s) * (1 - t)) + sp


def _disc(u, v):
    gap, r0 = 5 / 3, 25 / 3
    xm, ym = fract(u / 20) * 20 - gap, fract(v / 20) * 20 - gap
    return np.hypot(xm - r0, ym - r0), r0


def np_circles(f):
    rho, r0 = _disc(f["u"], f["v"])
    LN = np.maximum(dot(f["light"], f["n"]), 0.0)
    return LN * (0.5 - 0.5 * np.sign(rho - r0))


def np_color_circles(f):
    u, v = f["u"], f["v"]
    rho, r0 = _disc(u, v)
    i, j = np.floor(u / 20), np.floor(v / 20)
    inside = 0.5 - 0.5 * np.sign(rho - r0 * (0.8 + 0.1 * np.sin(i + j) + 0.1 * np.cos(i - j)))
    col = np.stack([0.6 + 0.4 * np.sin(u / 10), 0 * u, 0.5 + 0.5 * np.cos(v / 10)])
    LN, sp = lambert_phong(f["n"], f["light"], f["view"], 25)
    return col * LN * inside + sp


def np_gabor(u, v, K=1.0, a=0.05, F0=0.05, omega0=0.0, impulses=64, period=256, salt=0):
    """Sparse Gabor convolution (Lagae et al. 2009) with the library's layout and hashing.

    Density: ``impulses`` per disc of radius r = sqrt(-ln 0.05 / pi) / a; cells of R / 2.5 with
    R = sqrt(2 ln 200 / alpha) (envelope 5e-3), a fixed round(density cell^2) impulses per
    cell; the 6 x 6 cells around the nearest lattice corner.
    """
    r = math.sqrt(-math.log(0.05) / math.pi) / a
    alpha = 2 * math.pi * a * a
    cell = math.sqrt(2 * math.log(200) / alpha) / 2.5
    n_cell = int(round(impulses / (math.pi * r * r) * cell * cell))
    bx, by = np.floor(u / cell + 0.5), np.floor(v / cell + 0.5)
    total = np.zeros_like(u)
    for dj in range(-3, 3):
        for di in range(-3, 3):
            cx, cy = bx + di, by + dj
            seed = _hash.cell_seed_np(cx, cy, period, salt)
            for j in range(n_cell):
                s = _hash.lowbias32_np((seed.astype(np.uint64) + j * 0x9E3779B9) & 0xFFFFFFFF)
                px = _hash.unit_np(_hash.lowbias32_np(s ^ np.uint32(0x68E31DA4)))
                py = _hash.unit_np(_hash.lowbias32_np(s ^ np.uint32(0xB5297A4D)))
                w = 2 * _hash.unit_np(s) - 1
                dx, dy = u - (cx + px) * cell, v - (cy + py) * cell
                g = K * np.exp(-math.pi * a * a * (dx * dx + dy * dy)) * np.cos(
                    2 * math.pi * F0 * (dx * math.cos(omega0) + dy * math.sin(omega0)))
                total += w * g
    # Lagae's variance: density (1/3) K^2 / (4 a^2) (1 + exp(-2 pi F0^2 / a^2)); output / (3 sigma)
    var = n_cell / cell ** 2 / 3 * K * K / (4 * a * a) * (1 + math.exp(-2 * math.pi * F0 * F0 / (a * a)))
    return total / (3 * math.sqrt(var))


def np_vnoise(u, v, seed=0.0, period=256, width=0.45):
    """Gaussian bumps of std-dev ``width`` on the integer lattice, uniform weights; / (2 sigma)."""
    ix, iy = np.floor(u), np.floor(v)
    total = np.zeros_like(u)
    salt = (int(seed) & 0xFFFF) + 0x5EED0000
    for dj in (-1, 0, 1, 2):
        for di in (-1, 0, 1, 2):
            cx, cy = ix + di, iy + dj
            s = _hash.lowbias32_np(_hash.cell_seed_np(cx, cy, period, salt))
            w = 2 * _hash.unit_np(s) - 1
            total += w * np.exp(-((u - cx) ** 2 + (v - cy) ** 2) / (2 * width * width))
    return total / (2 * math.sqrt(math.pi * width * width / 3))


def np_fbm(u, v, octaves):
    tot = norm = 0.0
    for k in range(octaves):
        tot = tot + 0.5 ** k * np_vnoise(u * 2 ** k, v * 2 ** k, seed=17.0 * k)
        norm += 0.5 ** k
    return tot / norm


def np_bricks(f):
    u, v = f["u"], f["v"]
    noise = 0.5 + 0.5 * np_gabor(u, v)
    light, dark, mortar = (np.array(c)[:, None] for c in ((0.49, 0.02, 0.11), (0.7, 0.02, 0.05),
                                                           (0.7, 0.7, 0.7)))
    brick = light * noise + dark * (1 - noise)
    odd = fract(v / 10) > 0.5
    x_in = np.where(odd, fract(u / 20), fract(u / 20 + 0.5)) * 20
    y_in = fract(v / 5) * 5
    is_mortar = (y_in <= 0.5) | (x_in <= 0.5)
    col = np.where(is_mortar, mortar, brick)
    LN, sp = lambert_phong(f["n"], f["light"], f["view"], 25)
    return col * LN + sp


PALETTE = np.array([(0, 0, 0), (1, 0, 0), (1, .27, 0), (1, .65, 0), (1, 1, 0), (1, 1, 1)], float)


def np_fire(f):
    x, y, t = f["u"], f["v"] + 55, f["t"]
    s1 = 2 * np.sin(0.005 * x * x + t) + y + 5 * t
    s = np.where(np.sin(x + 0.8 * np.sin(y)) > 0, s1, s1 + 1.5)
    k = np.floor(np.mod(s, 6)).astype(int) % 6
    fr = fract(s)
    col = PALETTE[k].T * (1 - fr) + PALETTE[(k + 1) % 6].T * fr
    LN, sp = lambert_phong(f["n"], f["light"], f["view"], 25)
    return col * LN + sp


def np_sin_quadratic(f):
    t = f["t"]
    a, b, c = 3 * np.cos(t) + .01, 3 * np.sin(t) + .01, 3 * np.sin(t) * np.cos(t) + .01
    x, y = f["u"], f["v"] + 55
    w = fract(0.2 * np.sin(x + y) + 0.003 * (a * x * x + b * y * y + c * x * y))
    col = np.stack([w, w, w + (1 - w)])
    LN, sp = lambert_phong(f["n"], f["light"], f["view"], 25)
    return col * LN + sp


def np_zigzag(f):
    a = f["u"] + 0.8 * np.sin(f["v"])
    m = H(np.sin(a))
    c1, c2 = np.ones(3)[:, None], np.array([.3, .3, 1])[:, None]
    diffuse = m * (c1 + (c2 - c1) * (0.5 + 0.5 * np.cos(a / 2)))
    LN, sp = lambert_phong(f["n"], f["light"], f["view"], 50, gated=False)
    return 0.8 * LN * diffuse + sp + 0.1


def np_checker(f, color0=(0.4,) * 3, color1=(0.2,) * 3):
    same = (fract(f["u"]) > 0.5) == (fract(f["v"]) > 0.5)
    return np.where(same, np.array(color0)[:, None], np.array(color1)[:, None])


def np_grid(f, spacing=1.0, width=0.05):
    lu = H(width - spacing * fract(f["u"] / spacing + 0.5 * width / spacing))
    lv = H(width - spacing * fract(f["v"] / spacing + 0.5 * width / spacing))
    lines = np.maximum(lu, lv)
    c0, c1 = np.array((0.85, 0.85, 0.8))[:, None], np.array((0.1, 0.1, 0.15))[:, None]
    return c0 + (c1 - c0) * lines


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


def np_rings(f):
    u, v = f["u"], f["v"]
    r = np.hypot(u, v) + 0.08 * np_fbm(3 * u, 3 * v, 4)
    w = fract(6 * r)
    c0, c1 = np.array((0.86, 0.62, 0.38))[:, None], np.array((0.45, 0.24, 0.09))[:, None]
    return c0 + (c1 - c0) * smoothstep(0.2, 1.0, w)


def np_marble(f):
    u, v = f["u"], f["v"]
    s = np.abs(np.sin(math.pi * 2.0 * (u + v) + 2.5 * np_fbm(3 * u, 3 * v, 5)))
    vein, base = np.array((0.25, 0.27, 0.32))[:, None], np.array((0.92, 0.9, 0.86))[:, None]
    return vein + (base - vein) * np.sqrt(s)


NUMPY = {"checkerboard": np_checkerboard, "circles": np_circles, "color_circles": np_color_circles,
         "bricks": np_bricks, "fire": np_fire, "sin_quadratic": np_sin_quadratic,
         "zigzag": np_zigzag, "checker": np_checker, "grid": np_grid, "rings": np_rings,
         "marble": np_marble}


def np_parallax(kind, f):
    """(u', v', n') of the mapping: tangent frame by Gram-Schmidt, offset-limited parallax."""
    u, v, n, view = f["u"], f["v"], f["n"], f["view"]
    T = unit(f["dpdu"] - dot(f["dpdu"], n) * n)
    B = unit(f["dpdv"] - dot(f["dpdv"], n) * n - dot(f["dpdv"], T) * T)
    if kind == "ripples":
        r = np.sqrt(u * u + v * v)
        th = 3 * r - 15 * f["t"]
        h, hu, hv = np.sin(th) / 3, np.cos(th) * u / r, np.cos(th) * v / r
    else:
        fu, fv = 2 * fract(u / 2) - 1, 2 * fract(v / 2) - 1
        h2 = 1 - fu * fu - fv * fv
        h = np.sqrt(np.maximum(h2, 1e-5))
        hu, hv = np.where(h2 > 0, -fu / h, 0), np.where(h2 > 0, -fv / h, 0)
    n2 = unit(n - hu * T - hv * B)
    return u + h * dot(view, T), v + h * dot(view, B), n2


# ---- random features ---------------------------------------------------------------------------
def features(seed=0, n=N_POINTS, scale=1.0, tilted=True):
    """Random features as float32-representable float64 numpy arrays (vectors: shape (3, n))."""
    rng = np.random.default_rng(seed)
    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    nn = np.stack([rng.normal(0, 0.3, n), rng.normal(0, 0.3, n), np.ones(n)]) if tilted else \
        np.stack([np.zeros(n), np.zeros(n), np.ones(n)])
    view = np.stack([rng.normal(0, 0.6, n), rng.normal(0, 0.6, n), np.abs(rng.normal(1, 0.3, n))])
    dpdu = np.stack([np.ones(n), rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)]) * 1.5
    dpdv = np.stack([rng.normal(0, 0.1, n), np.ones(n), rng.normal(0, 0.1, n)]) * 0.7
    return {"u": f32(rng.uniform(-150, 150, n) * scale), "v": f32(rng.uniform(-50, 300, n) * scale),
            "n": f32(unit(nn)), "view": f32(unit(view)), "light": f32(np.tile(LIGHT[:, None], n)),
            "t": f32(rng.uniform(0, 2, n)), "dpdu": f32(dpdu), "dpdv": f32(dpdv),
            "p": f32(rng.normal(0, 50, (3, n)))}


def to_drjit(f, names):
    out = []
    for name in names:
        x = f[name]
        out.append(Array3f(*[Float(c.astype(np.float32)) for c in x]) if x.ndim == 2 else
                   Float(x.astype(np.float32)))
    return out


def run_plain(fn, f):
    args = to_drjit(f, S.features_of(fn))
    out = fn(*args)
    arr = np.array(out, dtype=np.float64)
    return arr.reshape(3, -1) if arr.ndim == 2 else arr


def assert_close(got, want, what, tol=TOL, max_bad=0.01):
    got = np.broadcast_to(got, np.shape(want))
    assert np.all(np.isfinite(got)), f"{what}: non-finite output"
    err = np.abs(got - want)
    bad = err > tol * np.maximum(1.0, np.abs(want))
    bad_pts = bad.any(axis=0) if bad.ndim == 2 else bad
    assert bad_pts.mean() <= max_bad, (
        f"{what}: {bad_pts.sum()} of {bad_pts.size} points differ (max error {err.max():.3g})")


def texture_scale(name):
    """The unlit textures are in texture units (1 tile per unit): sample them over a few tiles."""
    return 0.02 if name in S.TEXTURE_NAMES else 1.0


# ---- registry ----------------------------------------------------------------------------------
def test_names_cover_the_paper_and_the_textures():
    assert S.PAPER_NAMES == ("checkerboard", "circles", "color_circles", "bricks", "fire",
                             "sin_quadratic", "zigzag")
    assert set(S.TEXTURE_NAMES) == {"checker", "grid", "rings", "marble"}
    assert S.NAMES == S.PAPER_NAMES + S.TEXTURE_NAMES
    assert S.PARALLAX == ("none", "ripples", "spheres")
    for name in S.NAMES:
        fn = S.get(name)
        assert fn.__doc__ and len(fn.__doc__.strip()) > 40, f"{name} needs a docstring"
        assert set(S.features_of(fn)) <= set(S.FEATURES)


def test_get_and_resolve_errors_name_what_is_allowed():
    with pytest.raises(ValueError, match="unknown shader 'brick'.*bricks.*marble"):
        S.get("brick")
    with pytest.raises(ValueError, match="unknown shader"):
        S.resolve("nosuch")
    with pytest.raises(ValueError, match="module 'no_such_module_xyz' does not import.*checkerboard"):
        S.resolve("no_such_module_xyz:fn")
    with pytest.raises(ValueError, match="has no attribute 'nosuch'"):
        S.resolve("mi_bandlimit.shaders.paper:nosuch")
    with pytest.raises(ValueError, match="not a function"):
        S.resolve("mi_bandlimit.shaders.paper:CELL")
    with pytest.raises(ValueError, match="package.module:function"):
        S.resolve(":bricks")


def test_resolve_module_function_and_callables():
    assert S.resolve("mi_bandlimit.shaders.paper:bricks") is S.get("bricks")
    assert S.resolve("bricks") is S.get("bricks")
    f = lambda u, v: u  # noqa: E731
    assert S.resolve(f) is f


def test_features_of_rejects_unknown_features():
    with pytest.raises(ValueError, match="unknown feature 'w'.*u, v, p, n, view"):
        S.features_of(lambda u, w: u)
    with pytest.raises(ValueError, match=r"\*args"):
        S.features_of(lambda *a: 0)
    assert S.shapes_for(S.get("bricks")) == {"n": 3, "light": 3, "view": 3}


@pytest.mark.parametrize("parallax", ["ripples", "spheres"])
def test_compose_signature(parallax):
    fn = S.compose(S.get("bricks"), parallax)
    sig = inspect.signature(fn)
    want = ["u", "v", "n", "view", "light", "dpdu", "dpdv"]
    want = [f for f in S.FEATURES if f in set(want) | ({"t"} if parallax == "ripples" else set())]
    assert [p.name for p in sig.parameters.values() if p.default is p.empty] == want
    assert {p.name: p.default for p in sig.parameters.values() if p.default is not p.empty} == {
        "brick_light": (0.49, 0.02, 0.11), "brick_dark": (0.7, 0.02, 0.05), "mortar": (0.7, 0.7, 0.7)}
    prog = mb.trace(fn, shapes=S.shapes_for(fn))
    assert "brick_light.x" in prog.uniforms and "dpdu.x" in prog.inputs
    assert S.compose(S.get("bricks"), "none") is S.get("bricks")
    with pytest.raises(ValueError, match="unknown parallax mapping 'waves'.*ripples, spheres"):
        S.compose(S.get("bricks"), "waves")


def test_compose_accepts_keywords_and_passes_uniforms():
    fn = S.compose(S.get("checker"), "spheres")
    f = features(3, n=64, scale=0.02)
    names = S.features_of(fn)
    args = dict(zip(names, to_drjit(f, names)))
    red = np.array(fn(**args, color0=(1.0, 0.0, 0.0)), dtype=np.float64).reshape(3, -1)
    u2, v2, _ = np_parallax("spheres", f)
    want = np_checker({"u": u2, "v": v2}, color0=(1.0, 0.0, 0.0))
    assert_close(red, want, "checker+spheres with color0 = red")


# ---- plain outputs vs numpy ---------------------------------------------------------------------
@pytest.mark.parametrize("name", S.NAMES)
def test_plain_matches_numpy(name):
    f = features(1, scale=texture_scale(name))
    assert_close(run_plain(S.get(name), f), NUMPY[name](f), name)


@pytest.mark.parametrize("parallax", ["ripples", "spheres"])
@pytest.mark.parametrize("name", ["checkerboard", "zigzag", "fire", "checker"])
def test_plain_parallax_matches_numpy(name, parallax):
    f = features(2, scale=texture_scale(name))
    fn = S.compose(S.get(name), parallax)
    u2, v2, n2 = np_parallax(parallax, f)
    mapped = {**f, "u": u2, "v": v2, "n": n2}
    assert_close(run_plain(fn, f), NUMPY[name](mapped), f"{name}+{parallax}")


def test_parallax_mapping_moves_uv_and_normal():
    f = features(4, n=256, tilted=False)
    for kind in ("ripples", "spheres"):
        u2, v2, n2 = np_parallax(kind, f)
        assert np.abs(u2 - f["u"]).max() > 0.05 and np.abs(n2 - f["n"]).max() > 0.1, kind
        assert np.allclose(np.linalg.norm(n2, axis=0), 1.0)


def test_noise_ops_match_numpy():
    f = features(5)
    for fn, ref in ((S.noise.gabor, np_gabor), (S.noise.vnoise, np_vnoise)):
        got = np.array(fn(Float(f["u"].astype(np.float32)), Float(f["v"].astype(np.float32))))
        want = ref(f["u"], f["v"])
        assert_close(got, want, fn.__name__, max_bad=0.005)
        assert 0.1 < np.std(want) < 0.6 and np.abs(want).max() < 2.0, "noise is not normalised"


def test_checker_matches_mitsuba_checkerboard():
    mi = pytest.importorskip("mitsuba")
    if mi.variant() is None:
        mi.set_variant("llvm_ad_rgb")
    rng = np.random.default_rng(7)
    uv = rng.uniform(-3, 3, (2, 500)).astype(np.float32)
    si = dr.zeros(mi.SurfaceInteraction3f, 500)
    si.uv = mi.Point2f(uv[0], uv[1])
    for c0, c1 in (((0.4,) * 3, (0.2,) * 3), ((0.9, 0.1, 0.3), (0.05, 0.6, 0.2))):
        ref = mi.load_dict({"type": "checkerboard",
                            "color0": {"type": "rgb", "value": list(c0)},
                            "color1": {"type": "rgb", "value": list(c1)}})
        want = np.array(ref.eval(si), dtype=np.float64).reshape(3, -1)
        kw = {} if c0 == (0.4,) * 3 else {"color0": c0, "color1": c1}
        got = np.array(S.get("checker")(Float(uv[0]), Float(uv[1]), **kw),
                       dtype=np.float64).reshape(3, -1)
        assert np.abs(got - want).max() < 1e-6, f"checker disagrees with Mitsuba for {c0}, {c1}"
        # and with its eval_1 the colours come out swapped (Mitsuba's own inconsistency)
        one = np.array(ref.eval_1(si), dtype=np.float64)
        if c0 == (0.4,) * 3:
            assert np.abs(one - got[0]).max() > 0.1


def test_every_shader_smooths_to_finite_bounded_values():
    """Random tilted normals and footprints in u, v, n and view (as on a curved surface); each
    shader once, through each mapping in turn (the plane renders below cover all pairs)."""
    rng = np.random.default_rng(8)
    for k, name in enumerate(S.NAMES):
        parallax = S.PARALLAX[k % 3]
        ff = features(6, n=128, scale=texture_scale(name))
        fn = S.compose(S.get(name), parallax)
        names = S.features_of(fn)
        g = mb.smooth(fn, shapes=S.shapes_for(fn))
        sig = []
        for nm in names:
            if nm in ("u", "v"):
                sig.append(Float(rng.uniform(0, 3, 128).astype(np.float32) * texture_scale(name)))
            elif nm in ("n", "view"):
                sig.append(tuple(Float(rng.uniform(0, 0.05, 128).astype(np.float32)) for _ in range(3)))
            else:
                sig.append(0.0 if S.FEATURES[nm] == 1 else (0.0, 0.0, 0.0))
        mean, var = g.stats(*to_drjit(ff, names), sigma=tuple(sig))
        m, v = np.array(mean), np.array(var)
        assert np.all(np.isfinite(m)) and np.all(np.isfinite(v)), f"{name}+{parallax}"
        assert np.all(v >= 0), f"{name}+{parallax}: negative variance"
        # the lit shaders are bounded by diffuse + specular (+ ambient): <= 2.1
        assert np.abs(m).max() <= 2.1, f"{name}+{parallax}: mean out of range {np.abs(m).max()}"


# ---- smoothed renders vs ground truth on the plane ------------------------------------------------
RENDER = {"width": 40, "height": 30}
GT_SPP = 128
TEXTURE_UV = 0.05     # the unlit textures at the paper's scale: one tile per 20 units


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    """plane.xml, with a to_uv scale inserted for the unlit textures (a copy in a temp dir)."""
    import os

    import mi_bandlimit.gallery as gallery
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes")
    src = os.path.join(root, "plane.xml")
    if not os.path.isfile(src):
        pytest.skip("scenes/plane.xml is not there")
    d = tmp_path_factory.mktemp("plane")
    return {"lit": src, "unlit": gallery.scaled_scene(src, TEXTURE_UV, str(d)), "cache": str(d)}


@pytest.mark.parametrize("parallax", S.PARALLAX)
@pytest.mark.parametrize("name", S.NAMES)
def test_smoothed_render_beats_plain(plane, name, parallax):
    from mi_bandlimit import measure
    scene = plane["unlit"] if name in S.TEXTURE_NAMES else plane["lit"]
    base = {"shader": name, "parallax": parallax, "time": 0.3, **RENDER}
    gt = measure.ground_truth(scene, base, spp=GT_SPP, cache_dir=plane["cache"])
    plain = measure.render(measure.load_scene(scene, {**base, **measure.NO_AA}))
    smooth = measure.render(measure.load_scene(scene, {**base, "rule": "gaussian"}))
    for img, what in ((gt, "ground truth"), (plain, "plain"), (smooth, "smoothed")):
        assert np.all(np.isfinite(img)), f"{name}+{parallax}: NaN/Inf in the {what} image"
    e_plain, e_smooth = measure.rms_error(plain, gt), measure.rms_error(smooth, gt)
    assert e_smooth < e_plain, f"{name}+{parallax}: smoothed {e_smooth:.4f} >= plain {e_plain:.4f}"


# ---- the gallery ---------------------------------------------------------------------------------
def test_gallery_writes_a_sheet(tmp_path, capsys):
    from mi_bandlimit import gallery
    out = tmp_path / "g.png"
    rc = gallery.main(["--shaders", "checkerboard,checker", "--spp", "4", "--width", "24",
                       "--height", "16", "--out", str(out), "--cache", str(tmp_path / "gt")])
    assert rc == 0 and out.stat().st_size > 1000
    text = capsys.readouterr().out
    assert "checkerboard" in text and "checker " in text and "smoothed" in text
    import matplotlib.image
    img = matplotlib.image.imread(str(out))
    assert img.shape[0] > 100 and img.shape[1] > 300


def test_gallery_rejects_bad_arguments(tmp_path, capsys):
    from mi_bandlimit import gallery
    assert gallery.main(["--shaders", "nosuch", "--out", str(tmp_path / "x.png")]) == 2
    assert "unknown shader(s) nosuch; built-in shaders: checkerboard" in capsys.readouterr().err
    assert gallery.main(["--parallax", "waves", "--out", str(tmp_path / "x.png")]) == 2
    assert "allowed: none, ripples, spheres" in capsys.readouterr().err
    assert gallery.main(["--spp", "0"]) == 2


def test_scaled_scene_inserts_to_uv_once(plane, tmp_path):
    from mi_bandlimit import gallery
    text = open(plane["unlit"]).read()
    assert text.count('name="to_uv"') == 1 and 'scale x="0.05"' in text
    with pytest.raises(ValueError, match="already sets to_uv"):
        gallery.scaled_scene(plane["unlit"], 0.5, str(tmp_path))
