"""Marching cubes on the stored blocks: case codes, edge vertices, triangles.

Case tables: Lorensen & Cline (1987), as shipped in
:class:`warp.geometry.IsoSurfaceMarchingCubes` (its ``CUBE_CORNER_OFFSETS``,
``EDGE_TO_CORNERS``, ``CASE_TO_TRI_RANGE``, ``TRI_LOCAL_INDICES``). Each crossed grid edge
has one vertex, owned by the edge's lower node and shared by the four cells around it.
"""

from __future__ import annotations

import numpy as np
import warp as wp
import warp.geometry

from .field import _neighbor, _node_coords, _value

_MC = warp.geometry.IsoSurfaceMarchingCubes
_CORNERS = _MC.CUBE_CORNER_OFFSETS
# For each of the 12 cube edges: (dx, dy, dz, axis) of the grid edge it is, relative to the
# cell's minimum corner: the edge starts at that node and runs along +axis.
_EDGE_OWNER = []
for _a, _b in _MC.EDGE_TO_CORNERS:
    _ca, _cb = _CORNERS[_a], _CORNERS[_b]
    _lo = tuple(min(p, q) for p, q in zip(_ca, _cb))
    _axis = [i for i in range(3) if _ca[i] != _cb[i]][0]
    _EDGE_OWNER.append((*_lo, _axis))
_EDGE_OWNER = tuple(_EDGE_OWNER)
_CASE_TO_RANGE = np.asarray(_MC.CASE_TO_TRI_RANGE, dtype=np.int32)
_TRI_COUNT = ((_CASE_TO_RANGE[1:] - _CASE_TO_RANGE[:-1]) // 3).astype(np.int32)  # triangles per case


@wp.kernel
def _cell_codes(
    offset: int,
    blocks: wp.array(dtype=wp.vec3i),
    table: wp.array(dtype=wp.int32),
    bdims: wp.vec3i,
    phi: wp.array(dtype=wp.vec3),
    iso: float,
    codes: wp.array(dtype=wp.int32),
):
    """Marching-cubes case of the cell whose minimum corner is this node (bit c: corner c inside)."""
    n = wp.tid() + offset
    ijk = _node_coords(n, blocks)
    code = int(0)
    if phi[n][0] >= iso:
        code = 1
    if _value(_neighbor(n, ijk, 1, 0, 0, table, bdims), phi) >= iso:
        code = code | 2
    if _value(_neighbor(n, ijk, 1, 1, 0, table, bdims), phi) >= iso:
        code = code | 4
    if _value(_neighbor(n, ijk, 0, 1, 0, table, bdims), phi) >= iso:
        code = code | 8
    if _value(_neighbor(n, ijk, 0, 0, 1, table, bdims), phi) >= iso:
        code = code | 16
    if _value(_neighbor(n, ijk, 1, 0, 1, table, bdims), phi) >= iso:
        code = code | 32
    if _value(_neighbor(n, ijk, 1, 1, 1, table, bdims), phi) >= iso:
        code = code | 64
    if _value(_neighbor(n, ijk, 0, 1, 1, table, bdims), phi) >= iso:
        code = code | 128
    codes[n] = code


@wp.kernel
def _write_vertices(offset: int, active: wp.array(dtype=wp.int32), codes: wp.array(dtype=wp.int32),
                    vert_offsets: wp.array(dtype=wp.int32), blocks: wp.array(dtype=wp.vec3i),
                    table: wp.array(dtype=wp.int32), bdims: wp.vec3i, field: wp.array(dtype=wp.vec3), iso: float,
                    origin: wp.vec3, cell: float, edge_vertex: wp.array(dtype=wp.int32),
                    points: wp.array(dtype=wp.vec3), vspeed: wp.array(dtype=float), vfraction: wp.array(dtype=float)):
    """The vertices on this node's +x, +y, +z edges that cross the iso level."""
    a = wp.tid() + offset
    n = active[a]
    code = codes[n]
    ijk = _node_coords(n, blocks)
    fa = field[n]
    pa = origin + wp.vec3(float(ijk[0]), float(ijk[1]), float(ijk[2])) * cell
    out = vert_offsets[a]
    inside = code & 1
    # corners 1 (+x), 3 (+y), 4 (+z) of the cell
    for axis in range(3):
        bit = 2
        di = 1
        dj = 0
        dk = 0
        if axis == 1:
            bit = 8
            di = 0
            dj = 1
        elif axis == 2:
            bit = 16
            di = 0
            dk = 1
        vid = int(-1)
        if (int(code & bit != 0)) != inside:
            m = _neighbor(n, ijk, di, dj, dk, table, bdims)
            fb = wp.vec3(0.0)
            if m >= 0:
                fb = field[m]
            t = wp.clamp((iso - fa[0]) / (fb[0] - fa[0]), 0.0, 1.0)
            points[out] = pa + wp.vec3(float(di), float(dj), float(dk)) * (t * cell)
            f = fa + t * (fb - fa)
            spd = float(0.0)
            if f[0] > 0.0:
                spd = f[1] / f[0]
            vspeed[out] = spd
            vfraction[out] = f[2]
            vid = out
            out += 1
        edge_vertex[n * 3 + axis] = vid


@wp.kernel
def _write_triangles(offset: int, active: wp.array(dtype=wp.int32), codes: wp.array(dtype=wp.int32),
                     tri_offsets: wp.array(dtype=wp.int32), blocks: wp.array(dtype=wp.vec3i),
                     table: wp.array(dtype=wp.int32), bdims: wp.vec3i, case_to_range: wp.array(dtype=wp.int32),
                     tri_edges: wp.array(dtype=wp.int32), edge_owner: wp.array(dtype=wp.vec4i),
                     edge_vertex: wp.array(dtype=wp.int32), faces: wp.array(dtype=wp.int32)):
    a = wp.tid() + offset
    n = active[a]
    code = codes[n]
    ijk = _node_coords(n, blocks)
    start = case_to_range[code]
    end = case_to_range[code + 1]
    out = tri_offsets[a] * 3
    for t in range(start, end):
        e = edge_owner[tri_edges[t]]
        m = _neighbor(n, ijk, e[0], e[1], e[2], table, bdims)
        # the tables wind counter-clockwise around "outside" corners; ours are the inside
        # ones (positive field), so reverse each triangle to face out of the fluid
        u = t - start
        faces[out + u - u % 3 + 2 - u % 3] = edge_vertex[m * 3 + e[3]]
