"""The texture footprint at a camera hit: the features, their values and screen-space Jacobians.

This module holds only the footprint; the integrators (:mod:`.integrators`) call
:func:`camera_hit`, the texture (:mod:`.bandlimited`) calls :func:`features`. It imports
neither of them.

Where the footprint lives in a ``SurfaceInteraction3f``
--------------------------------------------------------
:func:`camera_hit` stores *screen-space* derivatives, x and y being film pixels:

=============== ================================================================
field           meaning after :func:`camera_hit`
=============== ================================================================
``si.duv_dx``   d uv / dx (Mitsuba's own meaning)
``si.duv_dy``   d uv / dy
``si.dn_du``    **d n / dx** of the shading normal (not Mitsuba's dn/du)
``si.dn_dv``    **d n / dy** (not Mitsuba's dn/dv)
=============== ================================================================

Only :func:`screen_partials` reads them back: swapping the source of the footprint
(e.g. Mitsuba's ray cones, ``si.footprint``, once a release ships them) is that one
function.

How it is computed (only what the shaders read)
-----------------------------------------------
*uv* -- closed-form ray differentials transferred to the tangent plane (Igehy 1999,
"Tracing Ray Differentials"), a true first derivative: with hit distance t, geometric
normal n and ray offsets (do, dd) = (o_x - o, d_x - d)::

    dp = do + t dd - d (n . (do + t dd)) / (n . d)
    dp = dp_du du + dp_dv dv               (the 2x2 solve of Mitsuba's compute_uv_partials)

solved in one step by Cramer's rule (:func:`_tangent_plane_uv_partials`).

*n* -- only when a shader reads ``n`` and some shape's normal varies (:func:`constant_normal`:
a mesh with face normals, or whose vertex normals are all equal, e.g. the paper's plane, has
dn/dx = 0; then the partials stay literal zeros and :func:`features` gives ``n`` no Jacobian,
so the program treats it as an exact input and emits no variance code for it): the chain rule through the shape's own normal
partials (RayFlags.dNSdUV), dn/dx = dn/dq dq/dx. Mitsuba's analytic shapes give them
w.r.t. uv (q = uv); a mesh w.r.t. its barycentrics (q = b), with dq/dx = M^-1 duv/dx and
M = d uv / d b, whose columns are uv(b + e_k) - uv(b) (exact: uv is affine in b on a
triangle).

The other features follow in :func:`features` by the chain rule::

    dp/dx    = dp/du du/dx + dp/dv dv/dx          (the tangent plane; d/dy alike)
    dview/dx = -(I - view view^T) dp/dx / t       (a pinhole camera: do/dx = 0)
    d(u', v')/dx = A duv/dx                       (to_uv = A uv + b)

Second order (:func:`gaussian_footprint`, ``footprint_order = 2``)
------------------------------------------------------------------
Through a pinhole onto the tangent plane, 1/z (z the depth along the camera axis f) and
uv/z are affine in the pixel offset o = (x, y), so uv is projective in o; with g the
gradient (d/dx, d/dy) of u, v or p (p is affine in uv on the plane)::

    feature(o) = feature + g . o / (1 - tau . o),      tau_a = (dp/da . f) / z  (= z_a / z)
    H = g tau^T + tau g^T                              (its second derivatives)

Moments under the pixel kernel o ~ N(0, s^2 I), to order s^4 (expanding
1/(1 - w) = 1 + w + w^2 + ..., w = tau . o; the cubic term's covariance with the linear
one is of the same order as (s^4/2) tr(H_i H_j) and is kept)::

    mean_i  += (s^2/2) tr H_i = s^2 g_i . tau
    Sigma_ij = s^2 (1 + 3 s^2 |tau|^2) g_i . g_j + 5 s^4 (g_i . tau)(g_j . tau)

a factor of three columns ``[c g_x, c g_y, sqrt(5) s^2 g . tau]``,
``c = s sqrt(1 + 3 s^2 |tau|^2)``. The other features (n, view) keep their first-order
rows (and a zero third column). H is exact on a plane (a mesh triangle); the surface's
curvature across triangles is not in it.
"""

from __future__ import annotations

from typing import Iterable

import drjit as dr
import mitsuba as mi
import numpy as np

from mi_bandlimit.signature import EXACT_FEATURES, FEATURES

VARIANT = mi.variant()   # the variant this module was built for

VECTOR_FEATURES = frozenset(f for f, width in FEATURES.items() if width == 3)
IDENTITY = ((1.0, 0.0), (0.0, 1.0))
# dNSdUV: the shape's shading-normal partials (not in RayFlags.All), for the normal's footprint
RAY_FLAGS = mi.RayFlags.All | mi.RayFlags.dNSdUV
# which screen-space partials each varying feature's Jacobian is built from
PARTIALS_OF = {"u": "uv", "v": "uv", "p": "uv", "view": "uv", "n": "n"}


def partials_for(features: Iterable[str]) -> frozenset:
    """The partials (``"uv"``, ``"n"``) that the Jacobians of ``features`` need."""
    return frozenset(PARTIALS_OF[f] for f in features if f in PARTIALS_OF)


_CONSTANT_NORMAL: dict = {}     # (id(shape), normals buffer variable) -> constant_normal(shape)


def constant_normal(shape: mi.Shape) -> bool:
    """True when ``shape``'s shading normal has no screen-space derivative: a mesh with face
    normals (each triangle flat: Mitsuba's dN/dUV is 0) or whose vertex normals are all equal
    (a plane). False for anything else (analytic shapes included: not inspected).

    The vertex normals are read back once per buffer (cached by its Dr.Jit variable, which a
    ``mi.traverse`` update replaces)."""
    if not shape.is_mesh():
        return False
    if not shape.has_vertex_normals():
        return True
    buf = shape.vertex_normals_buffer()
    key = (id(shape), buf.index, dr.width(buf))
    hit = _CONSTANT_NORMAL.get(key)
    if hit is None:
        n = np.asarray(buf, dtype=np.float32).reshape(-1, 3)
        hit = bool((n == n[:1]).all())
        if len(_CONSTANT_NORMAL) > 1024:
            _CONSTANT_NORMAL.clear()
        _CONSTANT_NORMAL[key] = hit
    return hit


def _same(a, b) -> bool:
    """True when ``a`` and ``b`` are the same Dr.Jit variables (e.g. a pinhole's o_x and o)."""
    return all(x.index == y.index for x, y in zip(a, b))


def _tangent_plane_uv_partials(si: mi.SurfaceInteraction3f, ray: mi.RayDifferential3f, pinhole: bool):
    """(duv/dx, duv/dy): the ray differentials transferred to the tangent plane (Igehy 1999).

    The linearised hit ``o + do + (t + dt)(d + dd) = p + dp_du du + dp_dv dv`` gives, to
    first order, ``dp_du du + dp_dv dv - d dt = do + t dd =: q``; dotting with
    ``c_u = dp_dv x d`` and ``c_v = d x dp_du`` (Cramer's rule) leaves
    ``du = q.c_u / D, dv = q.c_v / D`` with ``D = dp_du . (dp_dv x d)``: the same as the
    transfer ``dp = q - d (n.q)/(n.d)`` followed by the 2x2 solve of
    ``dp = dp_du du + dp_dv dv`` (n ~ dp_du x dp_dv), in fewer operations.
    """
    d = ray.d
    c_u, c_v = dr.cross(si.dp_dv, d), dr.cross(d, si.dp_du)
    den = dr.dot(si.dp_du, c_u)
    k = dr.select(den != 0.0, dr.rcp(den), 0.0)
    if pinhole:      # do = 0: fold t into the weights
        k = k * si.t
    w_u, w_v = c_u * k, c_v * k

    def duv(do, dd):
        q = dd if pinhole else do + si.t * dd
        return mi.Vector2f(dr.dot(w_u, q), dr.dot(w_v, q))

    return duv(ray.o_x - ray.o, ray.d_x - ray.d), duv(ray.o_y - ray.o, ray.d_y - ray.d)


def _shape_normal_partials(pi, ray, si: mi.SurfaceInteraction3f, duv_dx, duv_dy, active):
    """(dn/dx, dn/dy) of the shading normal from the shape's own normal partials.

    ``si.dn_du, si.dn_dv`` (RayFlags.dNSdUV) are derivatives w.r.t. the shape's primitive
    parameters: uv for Mitsuba's analytic shapes, the barycentrics (b1, b2) for meshes.
    For a mesh, M = d uv / d(b1, b2) has the columns uv(b + e_k) - uv(b) (two more uv
    lookups on the same triangle, exact since uv is affine in b there), and
    d(b1, b2)/dx = M^-1 duv/dx.
    """
    mesh = pi.shape.is_mesh() & active
    # uv is affine in the barycentrics on a triangle: M's columns are exact differences
    uv = si.uv
    cols = []
    for step in ((1.0, 0.0), (0.0, 1.0)):
        q = mi.PreliminaryIntersection3f(pi)
        q.prim_uv = pi.prim_uv + mi.Point2f(*step)
        cols.append(q.compute_surface_interaction(mi.Ray3f(ray), mi.RayFlags.UV, mesh).uv - uv)
    (m00, m10), (m01, m11) = (cols[0].x, cols[0].y), (cols[1].x, cols[1].y)
    det = m00 * m11 - m01 * m10
    inv = dr.select(mesh & (det != 0.0), dr.rcp(det), 0.0)

    def bary(d):   # M^-1 d on mesh lanes, d elsewhere
        return dr.select(mesh, mi.Vector2f(m11 * d.x - m01 * d.y, m00 * d.y - m10 * d.x) * inv, d)

    db_dx, db_dy = bary(duv_dx), bary(duv_dy)
    return (si.dn_du * db_dx.x + si.dn_dv * db_dx.y, si.dn_du * db_dy.x + si.dn_dv * db_dy.y)


def camera_hit(scene: mi.Scene, ray: mi.RayDifferential3f, active: mi.Bool,
               features: Iterable[str] = tuple(FEATURES)) -> mi.SurfaceInteraction3f:
    """Intersect a camera ray and store the footprint that ``features`` need (module docstring).

    Without ray differentials the interaction has no footprint (literal-zero uv
    partials: the texture then runs its plain shader).
    """
    active = mi.Bool(active)
    need = partials_for(features)
    if "n" in need and all(constant_normal(shape) for shape in scene.shapes()):
        need = need - {"n"}            # dn/dx = 0 everywhere: literal zeros below
    pi = scene.ray_intersect_preliminary(ray, True, active)
    si = pi.compute_surface_interaction(ray, RAY_FLAGS if "n" in need else mi.RayFlags.All, active)
    if not getattr(ray, "has_differentials", False) or not need:
        return si
    pinhole = _same(ray.o_x, ray.o) and _same(ray.o_y, ray.o)
    valid = active & si.is_valid()
    duv_dx, duv_dy = _tangent_plane_uv_partials(si, ray, pinhole)
    ok = valid & dr.all(dr.isfinite(duv_dx) & dr.isfinite(duv_dy))
    si.duv_dx = dr.select(ok, duv_dx, 0.0)
    si.duv_dy = dr.select(ok, duv_dy, 0.0)
    if "n" in need:
        dn_dx, dn_dy = _shape_normal_partials(pi, ray, si, si.duv_dx, si.duv_dy, ok)
        ok &= dr.all(dr.isfinite(dn_dx) & dr.isfinite(dn_dy))
        si.dn_du = dr.select(ok, dn_dx, 0.0)     # d n / dx (see the module docstring)
        si.dn_dv = dr.select(ok, dn_dy, 0.0)     # d n / dy
    else:
        si.dn_du = si.dn_dv = mi.Vector3f(0.0)
    return si


def random_camera_hits(scene: mi.Scene, points: int, seed: int = 0,
                       features: Iterable[str] = tuple(FEATURES)) -> mi.SurfaceInteraction3f:
    """The valid hits of ``points`` camera rays through uniformly random pixels of the first
    sensor, with the footprint ``features`` need (:func:`camera_hit`): a sample of the
    lookups a 1-spp render makes, for calibration and diagnostics."""
    import numpy as np

    sensor = scene.sensors()[0]
    rng = np.random.default_rng(seed)
    px = mi.Point2f(mi.Float(rng.random(points).astype(np.float32)),
                    mi.Float(rng.random(points).astype(np.float32)))
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, px, mi.Point2f(0.5, 0.5))
    ray.scale_differential(1.0)
    si = camera_hit(scene, ray, mi.Bool(True), features)
    valid = np.array(si.is_valid())
    if not valid.any():
        raise ValueError("no camera ray hits a surface")
    si = dr.gather(type(si), si, mi.UInt32(np.nonzero(valid)[0].astype(np.uint32)))
    dr.eval(si)
    return si


def _is_literal_zero(x) -> bool:
    """True when ``x`` is a Dr.Jit literal 0 (the uv partials nobody computed)."""
    try:
        return x.state == dr.VarState.Literal and float(x[0]) == 0.0
    except Exception:
        return False


def has_footprint(si: mi.SurfaceInteraction3f) -> bool:
    """False when nobody filled the uv partials (a built-in integrator, a deeper bounce)."""
    return not all(_is_literal_zero(c) for c in (si.duv_dx.x, si.duv_dx.y, si.duv_dy.x, si.duv_dy.y))


def screen_partials(si: mi.SurfaceInteraction3f):
    """(duv/dx, duv/dy, dn/dx, dn/dy) at ``si``: the one place that reads the footprint's source."""
    return si.duv_dx, si.duv_dy, si.dn_du, si.dn_dv


def depth_rate(si: mi.SurfaceInteraction3f, forward):
    """(tau_x, tau_y) = (dz/dx, dz/dy) / z at a pinhole camera hit, z = (p - eye) . forward.

    ``forward`` is the camera's unit optical axis; z = t (d . f) with d = -wi (world).
    Zero where the hit has no footprint or z is not positive (module docstring).
    """
    duv_dx, duv_dy = si.duv_dx, si.duv_dy
    f = mi.Vector3f(forward)
    d = -si.to_world(si.wi)
    z = si.t * dr.dot(d, f)
    inv_z = dr.select(z > 0, dr.rcp(z), 0.0)
    inv_z = dr.select(dr.isfinite(inv_z), inv_z, 0.0)
    du, dv = dr.dot(si.dp_du, f), dr.dot(si.dp_dv, f)
    return ((du * duv_dx.x + dv * duv_dx.y) * inv_z, (du * duv_dy.x + dv * duv_dy.y) * inv_z)


SECOND_ORDER_FEATURES = frozenset({"u", "v", "p"})   # those of the projective form H = g tau^T + tau g^T
FOOTPRINT_ORDERS = (1, 2)
SQRT5 = 5.0 ** 0.5


def gaussian_footprint(values: dict, jac: dict, sigma, tau=None) -> tuple[dict, dict]:
    """(means, factor rows) of the features' Gaussian over the pixel kernel N(0, sigma^2 I).

    First order (``tau`` None): means = values, rows ``(sigma d/dx, sigma d/dy)``.
    Second order (``tau`` = :func:`depth_rate`): u, v and p shifted and given three
    columns, the others a zero third column (module docstring). An exact input's rows
    are None.
    """
    means, rows = {}, {}
    if tau is not None:
        tx, ty = tau
        s2 = sigma * sigma
        c = sigma * dr.sqrt(1.0 + 3.0 * s2 * (tx * tx + ty * ty))
    for f, v in values.items():
        r = jac.get(f)
        if r is None:
            means[f], rows[f] = v, None
        elif tau is None:
            means[f], rows[f] = v, [(sigma * gx, sigma * gy) for gx, gy in r]
        elif f in SECOND_ORDER_FEATURES:
            gt = [gx * tx + gy * ty for gx, gy in r]
            means[f] = [m + s2 * g for m, g in zip(v, gt)]
            rows[f] = [(c * gx, c * gy, SQRT5 * s2 * g) for (gx, gy), g in zip(r, gt)]
        else:
            means[f], rows[f] = v, [(sigma * gx, sigma * gy, 0.0) for gx, gy in r]
    return means, rows


def features(si: mi.SurfaceInteraction3f, names: Iterable[str], A=IDENTITY, b=(0.0, 0.0),
             time=None, light=None, with_jacobian: bool = True):
    """The shader inputs ``names`` at ``si`` and (optionally) their screen-space Jacobians.

    Returns ``(values, jacobian)``: ``values[name]`` is a list of 1 or 3 Floats;
    ``jacobian[name]`` a list (per component) of ``(d/dx, d/dy)`` pairs, or None for an
    exact input (and for ``n`` where its partials are literal zeros: :func:`constant_normal`). ``A, b`` is the to_uv transform (``uv' = A uv + b``); ``time`` and
    ``light`` are the exact inputs ``t`` and ``light``. Chain rule: module docstring.
    """
    names = set(names)
    values: dict[str, list] = {}
    jac: dict[str, list | None] = {}
    (a00, a01), (a10, a11) = A
    if with_jacobian:
        duv_dx, duv_dy, dn_dx, dn_dy = screen_partials(si)
        dudx, dvdx, dudy, dvdy = duv_dx.x, duv_dx.y, duv_dy.x, duv_dy.y
    if names & {"u", "v"}:
        if A == IDENTITY and tuple(b) == (0.0, 0.0):
            values["u"], values["v"] = [si.uv.x], [si.uv.y]
            if with_jacobian:
                jac["u"], jac["v"] = [(dudx, dudy)], [(dvdx, dvdy)]
        else:
            values["u"] = [a00 * si.uv.x + a01 * si.uv.y + b[0]]
            values["v"] = [a10 * si.uv.x + a11 * si.uv.y + b[1]]
            if with_jacobian:
                jac["u"] = [(a00 * dudx + a01 * dvdx, a00 * dudy + a01 * dvdy)]
                jac["v"] = [(a10 * dudx + a11 * dvdx, a10 * dudy + a11 * dvdy)]
    if with_jacobian and names & {"p", "view"}:
        dp_dx = si.dp_du * dudx + si.dp_dv * dvdx
        dp_dy = si.dp_du * dudy + si.dp_dv * dvdy
    if "p" in names:
        values["p"] = [si.p.x, si.p.y, si.p.z]
        if with_jacobian:
            jac["p"] = [(dp_dx[i], dp_dy[i]) for i in range(3)]
    if names & {"view", "n"}:
        view = si.to_world(si.wi)
    if "view" in names:
        values["view"] = [view.x, view.y, view.z]
        if with_jacobian:
            inv_t = dr.select(si.t > 0, dr.rcp(si.t), 0.0)
            inv_t = dr.select(dr.isfinite(inv_t), inv_t, 0.0)
            gx = -(dp_dx - view * dr.dot(view, dp_dx)) * inv_t
            gy = -(dp_dy - view * dr.dot(view, dp_dy)) * inv_t
            jac["view"] = [(gx[i], gy[i]) for i in range(3)]
    if "n" in names:
        n = si.sh_frame.n
        s = dr.select(dr.dot(n, view) < 0, -1.0, 1.0)    # face the viewer
        values["n"] = [s * n.x, s * n.y, s * n.z]
        if with_jacobian:      # literal-zero partials (constant_normal): n is exact here
            constant = all(_is_literal_zero(c) for d in (dn_dx, dn_dy) for c in (d.x, d.y, d.z))
            jac["n"] = None if constant else [(s * dn_dx[i], s * dn_dy[i]) for i in range(3)]
    if names & {"dpdu", "dpdv"}:
        det = a00 * a11 - a01 * a10                      # tangents of uv' = A uv + b
        i00, i01, i10, i11 = a11 / det, -a01 / det, -a10 / det, a00 / det
        tu = si.dp_du * i00 + si.dp_dv * i10
        tv = si.dp_du * i01 + si.dp_dv * i11
        values["dpdu"] = [tu.x, tu.y, tu.z]
        values["dpdv"] = [tv.x, tv.y, tv.z]
        jac["dpdu"] = jac["dpdv"] = None
    if "light" in names:
        values["light"] = [light.x, light.y, light.z]
        jac["light"] = None
    if "t" in names:
        values["t"] = [time]
        jac["t"] = None
    return values, jac


__all__ = ["FEATURES", "EXACT_FEATURES", "VECTOR_FEATURES", "IDENTITY", "FOOTPRINT_ORDERS",
           "partials_for", "constant_normal", "camera_hit", "has_footprint", "screen_partials", "depth_rate",
           "gaussian_footprint", "features"]
