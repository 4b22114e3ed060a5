"""Regenerate the meshes of the paper's geometries (``scenes/meshes/*.ply``).

    python scenes/make_meshes.py [--out scenes/meshes] [--check]

Every mesh is written with trimesh as a binary PLY with vertex normals and
texture coordinates (vertex ``s, t``; Mitsuba's PLY loader keeps uv as written).
The uv are in the units of the reference shaders (docs/shaders.md, "Geometries"), so a
shader sees the same u, v as in the paper:

=============== ======================================= ==================================
mesh            surface                                 uv
=============== ======================================= ==================================
plane.ply       z = 0                                   u = x, v = y
sphere.ply      |p| = 175                               u = atan2(Nx, Nz) 320/pi,
                                                        v = acos(Ny) 320/pi
saddle.ply      y = (z^2 - x^2) / 900 (the reference's  u = x / 10, v = z / 10
                "hyperboloid1")
hyperboloid.ply x^2 + z^2 - y^2 = 100^2, |y| <= 250      u = atan2(x, z) 320/pi,
                (a true hyperboloid of one sheet)       v = (y / 100) 320/pi
=============== ======================================= ==================================

The plane and the saddle are seen up to the horizon, so their grids are graded
(``x = L sinh(k s) / sinh(k)``): fine near the camera, coarse far away, large
enough that no camera ray of the scenes misses them. uv are linear in the
vertex positions on plane and saddle, so they are exact on the mesh; on sphere
and hyperboloid they are exact at the vertices and interpolated between.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

SPHERE_RADIUS = 175.0
SADDLE_SCALE = 900.0          # y = (z^2 - x^2) / SADDLE_SCALE
UV_PER_RADIAN = 320.0 / math.pi
HYPERBOLOID_A = 100.0         # waist radius
HYPERBOLOID_H = 250.0         # half height


def graded(n_segments: int, half_extent: float, k: float) -> np.ndarray:
    """n_segments + 1 coordinates in [-L, L], dense at 0: L sinh(k s) / sinh(k)."""
    s = np.linspace(-1.0, 1.0, n_segments + 1)
    return half_extent * np.sinh(k * s) / math.sinh(k)


def grid_faces(n_rows: int, n_cols: int) -> np.ndarray:
    """Two triangles per cell of a (n_rows x n_cols) vertex grid, row-major indices."""
    i, j = np.meshgrid(np.arange(n_rows - 1), np.arange(n_cols - 1), indexing="ij")
    a = (i * n_cols + j).ravel()
    b, c, d = a + 1, a + n_cols, a + n_cols + 1
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])


def orient(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Flip faces whose winding disagrees with the vertex normals; drop degenerate faces."""
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    fn = np.cross(v1 - v0, v2 - v0)
    area = np.linalg.norm(fn, axis=1)
    faces = faces[area > 1e-9 * max(area.max(), 1e-30)]
    fn = fn[area > 1e-9 * max(area.max(), 1e-30)]
    avg_n = normals[faces].sum(axis=1)
    flip = np.einsum("ij,ij->i", fn, avg_n) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces


def plane(n: int = 40, half_extent: float = 20000.0):
    """z = 0 with u = x, v = y (the reference's plane)."""
    x = graded(n, half_extent, 4.0)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    N = np.tile([0.0, 0.0, 1.0], (len(V), 1))
    UV = V[:, :2].copy()
    return V, orient(V, grid_faces(n + 1, n + 1), N), N, UV


def sphere(n_phi: int = 192, n_theta: int = 96, radius: float = SPHERE_RADIUS):
    """Lat-long sphere; the u seam (atan2 = +-pi) is at the back (-z), away from the camera."""
    phi = np.linspace(-math.pi, math.pi, n_phi + 1)
    theta = np.linspace(0.0, math.pi, n_theta + 1)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    # pole rows: give each pole vertex the u of its segment centre (the fan's triangle)
    P = P.copy()
    half = 0.5 * (phi[1] - phi[0])
    P[0, :-1] += half
    P[-1, :-1] += half
    N = np.stack([np.sin(T) * np.sin(P), np.cos(T), np.sin(T) * np.cos(P)], -1).reshape(-1, 3)
    N[: n_phi + 1] = [0.0, 1.0, 0.0]
    N[-(n_phi + 1):] = [0.0, -1.0, 0.0]
    V = radius * N
    UV = np.stack([P.ravel(), T.ravel()], 1) * UV_PER_RADIAN
    return V, orient(V, grid_faces(n_theta + 1, n_phi + 1), N), N, UV


def saddle(n: int = 160, half_extent: float = 30000.0):
    """y = (z^2 - x^2) / 900 with u = x / 10, v = z / 10 (the reference's 'hyperboloid1')."""
    x = graded(n, half_extent, 6.0)
    X, Z = np.meshgrid(x, x, indexing="ij")
    X, Z = X.ravel(), Z.ravel()
    V = np.stack([X, (Z * Z - X * X) / SADDLE_SCALE, Z], 1)
    N = np.stack([2.0 * X / SADDLE_SCALE, np.ones_like(X), -2.0 * Z / SADDLE_SCALE], 1)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    UV = np.stack([X / 10.0, Z / 10.0], 1)
    return V, orient(V, grid_faces(n + 1, n + 1), N), N, UV


def hyperboloid(n_phi: int = 192, n_y: int = 64, a: float = HYPERBOLOID_A, h: float = HYPERBOLOID_H):
    """x^2 + z^2 - y^2 = a^2 for |y| <= h; u = atan2(x, z) 320/pi, v = (y / a) 320/pi."""
    phi = np.linspace(-math.pi, math.pi, n_phi + 1)
    y = np.linspace(-h, h, n_y + 1)
    Y, P = np.meshgrid(y, phi, indexing="ij")
    Y, P = Y.ravel(), P.ravel()
    r = np.sqrt(a * a + Y * Y)
    V = np.stack([r * np.sin(P), Y, r * np.cos(P)], 1)
    N = np.stack([V[:, 0], -Y, V[:, 2]], 1)        # gradient of x^2 + z^2 - y^2: outward
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    UV = np.stack([P, Y / a], 1) * UV_PER_RADIAN
    return V, orient(V, grid_faces(n_y + 1, n_phi + 1), N), N, UV


MESHES = {"plane": plane, "sphere": sphere, "saddle": saddle, "hyperboloid": hyperboloid}


def write(name: str, out_dir: str) -> str:
    """Build mesh ``name`` and write it to ``out_dir/name.ply``; returns the path."""
    import trimesh

    V, F, N, UV = MESHES[name]()
    mesh = trimesh.Trimesh(vertices=V, faces=F, vertex_normals=N,
                           visual=trimesh.visual.TextureVisuals(uv=UV), process=False)
    path = os.path.join(out_dir, f"{name}.ply")
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=True)
    with open(path, "wb") as f:
        f.write(data)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "meshes"))
    ap.add_argument("names", nargs="*", default=list(MESHES), help=f"meshes to build: {', '.join(MESHES)}")
    args = ap.parse_args(argv)
    bad = [n for n in args.names if n not in MESHES]
    if bad:
        print(f"unknown mesh {bad[0]!r}; choose from {', '.join(MESHES)}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    for name in args.names:
        path = write(name, args.out)
        print(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
