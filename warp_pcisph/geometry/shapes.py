"""Procedural closed triangle meshes (outward-facing) for scenes and tests, and an OBJ writer.

Each returns ``(points, triangles)``: float64 (n, 3) [m] and int32 (m, 3), usable as a mesh
source of :class:`~warp_pcisph.sim.scene.Scene` (``scene.add_obstacle_mesh(box_mesh(...))``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def box_mesh(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The box [lo, hi] [m] as 12 triangles."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    pts = np.array([(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
                    (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)], dtype=np.float64)  # fmt: skip
    quads = [(0, 4, 7, 3), (1, 2, 6, 5), (0, 1, 5, 4), (3, 7, 6, 2), (0, 3, 2, 1), (4, 5, 6, 7)]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return pts, np.asarray(tris, dtype=np.int32)


def cylinder_mesh(center, radius: float, height: float, segments: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along y: bottom disc centred at ``center`` [m], ``radius`` and ``height`` [m]."""
    cx, cy, cz = center
    ang = 2.0 * math.pi * np.arange(segments) / segments
    ring = np.stack([cx + radius * np.cos(ang), np.zeros(segments), cz + radius * np.sin(ang)], axis=1)
    bottom, top = ring + (0.0, cy, 0.0), ring + (0.0, cy + height, 0.0)
    pts = np.concatenate([bottom, top, [(cx, cy, cz), (cx, cy + height, cz)]])
    cb, ct = 2 * segments, 2 * segments + 1
    tris = []
    for k in range(segments):
        j = (k + 1) % segments
        tris += [(k, segments + k, j), (j, segments + k, segments + j)]  # side
        tris += [(cb, k, j), (ct, segments + j, segments + k)]  # caps
    return pts, np.asarray(tris, dtype=np.int32)


def drinking_glass_mesh(center, radius: float, height: float, wall: float, base: float,
                        segments: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """An open-topped cup along y as one closed solid [m]: bottom disc centred at ``center``, outer ``radius`` and
    ``height``, side walls ``wall`` thick (inner radius ``radius - wall``) and a base ``base`` thick; the rim is the
    annulus joining the inner and outer walls at the top."""
    if not (0.0 < wall < radius and 0.0 < base < height):
        raise ValueError(f"drinking_glass_mesh: need 0 < wall < radius and 0 < base < height, got wall = {wall!r}, "
                         f"radius = {radius!r}, base = {base!r}, height = {height!r}")
    cx, cy, cz = center
    ang = 2.0 * math.pi * np.arange(segments) / segments
    unit = np.stack([np.cos(ang), np.zeros(segments), np.sin(ang)], axis=1)
    inner = radius - wall
    rings = [unit * radius + (cx, cy, cz), unit * radius + (cx, cy + height, cz),
             unit * inner + (cx, cy + height, cz), unit * inner + (cx, cy + base, cz)]
    pts = np.concatenate(rings + [[(cx, cy, cz), (cx, cy + base, cz)]])
    ob, ot, it, ib = (r * segments for r in range(4))
    cb, cf = 4 * segments, 4 * segments + 1
    tris = []
    for k in range(segments):
        j = (k + 1) % segments
        tris += [(ob + k, ot + k, ob + j), (ob + j, ot + k, ot + j)]  # outer wall, facing out
        tris += [(ot + k, it + k, ot + j), (ot + j, it + k, it + j)]  # rim, facing up
        tris += [(it + k, ib + k, it + j), (it + j, ib + k, ib + j)]  # inner wall, facing the axis
        tris += [(cb, ob + k, ob + j), (cf, ib + j, ib + k)]  # bottom (down) and inner floor (up)
    return pts, np.asarray(tris, dtype=np.int32)


def wedge_mesh(x0: float, x1: float, height: float, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """A triangular prism on the floor y = 0: a ramp rising from x0 to a vertical face at x1 (``height``), z0..z1
    [m]."""
    pts = np.array([(x0, 0, z0), (x1, 0, z0), (x1, height, z0), (x0, 0, z1), (x1, 0, z1), (x1, height, z1)],
                   dtype=np.float64)
    tris = [(0, 2, 1), (3, 4, 5), (0, 1, 4), (0, 4, 3), (1, 2, 5), (1, 5, 4), (0, 3, 5), (0, 5, 2)]
    return pts, np.asarray(tris, dtype=np.int32)


def sphere_mesh(center, radius: float, rings: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere [m] with ``rings`` latitude bands and 2 ``rings`` longitude segments."""
    m = 2 * rings
    pts = [(0.0, 1.0, 0.0), (0.0, -1.0, 0.0)]
    for i in range(1, rings):
        th = math.pi * i / rings
        pts += [(math.sin(th) * math.cos(2 * math.pi * j / m), math.cos(th),
                 math.sin(th) * math.sin(2 * math.pi * j / m)) for j in range(m)]
    tris = []
    for j in range(m):
        jn = (j + 1) % m
        tris.append((0, 2 + jn, 2 + j))
        last = 2 + (rings - 2) * m
        tris.append((1, last + j, last + jn))
    for i in range(rings - 2):
        for j in range(m):
            a, b = 2 + i * m + j, 2 + i * m + (j + 1) % m
            tris += [(a, b, a + m), (b, b + m, a + m)]
    p = np.asarray(pts, dtype=np.float64) * radius + np.asarray(center, dtype=np.float64)
    return p, np.asarray(tris, dtype=np.int32)


def write_obj(path, points, triangles, comment: str = "") -> Path:
    """Write a triangle mesh as a Wavefront OBJ file; returns the path."""
    path = Path(path)
    lines = [f"# {c}" for c in comment.splitlines()]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(points, dtype=np.float64)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(triangles, dtype=np.int64)]
    path.write_text("\n".join(lines) + "\n")
    return path
