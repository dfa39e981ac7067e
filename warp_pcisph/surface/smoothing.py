"""Vertex adjacency, weighted Laplacian / Taubin smoothing, volume restoration, normals."""

from __future__ import annotations

import warp as wp

SMOOTHING_FRACTION = (0.2, 0.3)
"""Smoothing weight ramps from 0 to 1 over this range of the fluid fraction sum_j s^3 W at a
vertex: ~0.19 on the surface of a lone particle, >= 0.3 where the surface bounds bulk fluid."""


@wp.kernel
def _count_incidence(faces: wp.array(dtype=wp.int32), degree: wp.array(dtype=wp.int32)):
    """Faces per vertex (one launch: atomic on CUDA, in order on the CPU)."""
    f = wp.tid()
    for c in range(3):
        v = faces[3 * f + c]
        wp.atomic_add(degree, v, 1)


@wp.kernel
def _fill_incidence(
    faces: wp.array(dtype=wp.int32),
    start: wp.array(dtype=wp.int32),
    cursor: wp.array(dtype=wp.int32),
    next_v: wp.array(dtype=wp.int32),
    prev_v: wp.array(dtype=wp.int32),
):
    """Per vertex, for each incident face, the face's next and previous corner.

    On a closed oriented manifold mesh the "next" corners are exactly the vertex's
    neighbours, each once.
    """
    f = wp.tid()
    for c in range(3):
        v = faces[3 * f + c]
        slot = start[v] + wp.atomic_add(cursor, v, 1)
        next_v[slot] = faces[3 * f + (c + 1) % 3]
        prev_v[slot] = faces[3 * f + (c + 2) % 3]


@wp.kernel
def _laplacian_step(
    offset: int,
    start: wp.array(dtype=wp.int32),
    degree: wp.array(dtype=wp.int32),
    next_v: wp.array(dtype=wp.int32),
    src: wp.array(dtype=wp.vec3),
    factor: float,
    weight: wp.array(dtype=float),
    dst: wp.array(dtype=wp.vec3),
):
    """dst = src + factor w_v (mean of the neighbours - src): the uniform ("umbrella") Laplacian."""
    v = wp.tid() + offset
    p = src[v]
    d = degree[v]
    acc = wp.vec3(0.0)
    s0 = start[v]
    for q in range(d):
        acc += src[next_v[s0 + q]]
    if d > 0:
        dst[v] = p + (factor * weight[v]) * (acc / float(d) - p)
    else:
        dst[v] = p


@wp.kernel
def _smoothing_weights(
    offset: int, fraction: wp.array(dtype=float), lo: float, hi: float, weight: wp.array(dtype=float)
):
    """1 where the surface bounds bulk fluid, falling to 0 around lone particles and small drops."""
    v = wp.tid() + offset
    weight[v] = wp.smoothstep(lo, hi, fraction[v])


@wp.kernel
def _volume_area(
    faces: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3), ref: wp.vec3, out: wp.array(dtype=wp.float64)
):
    """out[0] += signed volume, out[1] += area, in float64 (one launch; atomic on CUDA)."""
    f = wp.tid()
    a = points[faces[3 * f]] - ref
    b = points[faces[3 * f + 1]] - ref
    c = points[faces[3 * f + 2]] - ref
    wp.atomic_add(out, 0, wp.float64(wp.dot(a, wp.cross(b, c)) / 6.0))
    wp.atomic_add(out, 1, wp.float64(0.5 * wp.length(wp.cross(b - a, c - a))))


@wp.kernel
def _offset_along_normals(
    offset: int, normals: wp.array(dtype=wp.vec3), distance: float, points: wp.array(dtype=wp.vec3)
):
    v = wp.tid() + offset
    points[v] = points[v] + distance * normals[v]


@wp.kernel
def _vertex_normals(
    offset: int,
    start: wp.array(dtype=wp.int32),
    degree: wp.array(dtype=wp.int32),
    next_v: wp.array(dtype=wp.int32),
    prev_v: wp.array(dtype=wp.int32),
    points: wp.array(dtype=wp.vec3),
    normals: wp.array(dtype=wp.vec3),
):
    """Area-weighted mean of the incident faces' normals, normalised."""
    v = wp.tid() + offset
    p = points[v]
    acc = wp.vec3(0.0)
    s0 = start[v]
    for q in range(degree[v]):
        acc += wp.cross(points[next_v[s0 + q]] - p, points[prev_v[s0 + q]] - p)
    ln = wp.length(acc)
    if ln > 0.0:
        normals[v] = acc / ln
    else:
        normals[v] = wp.vec3(0.0, 1.0, 0.0)
