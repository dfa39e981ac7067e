"""Warp functions of the implicit boundary: exact kernel integrals over boxes from the orthant tables.

A body is an axis-aligned box in its own frame (the scene's frame at t = 0); the tank is a
container (the solid is outside its box), an obstacle a solid box. For a point y in the body's
frame the integral over the box of any tabulated integrand is the signed sum over the box's
corners of the orthant integral F(c − y) (:mod:`warp_pcisph.boundary.implicit_tables`), read
from a table on [−h, h]^dim by trilinear interpolation (2D: bilinear, the table's z size 1).
"""

import warp as wp

from .map_host import MeshMap
from .maps import map_lambda, map_moment, map_phi


@wp.struct
class ImplicitData:
    """The implicit boundary as the solver kernels see it.

    Tables (:func:`~warp_pcisph.boundary.implicit_tables.orthant_tables`) on ``n`` (``G``) and ``nm`` (``M``) nodes
    per axis over
    [−h, h], ``h`` the wall kernel's support h_w [m]: ``G`` = (F[w], ∇_a F[w]),
    ``M`` = (F[y_k ∇w], F[y · ∇w / (|y|² + ε)]) for the gravity axis k; ``line`` = (F, ∂F/∂a_1) of ``G`` along its
    first axis with the others at −h (the same nodes: a particle near one face only reads it).

    Bodies b (boxes in their frame [m]): ``box_lo``/``box_hi`` the integration box (the tank's grown, an
    obstacle's shrunk by the wall offset), ``face_lo``/``face_hi`` the surface, ``kind`` 0 container
    (solid outside), 1 solid; ``xf0`` / ``xf1`` world to body at the step's start and end, ``fwd1`` body
    to world at the end; ``dynamic`` 1 for a moving body (its friction and no hydrostatic moment).

    ``mesh``: the density map of the scene's static meshes (:mod:`warp_pcisph.boundary.maps`, built for the wall
    kernel), read when ``has_mesh`` is 1, at the point ``mesh_offset`` = δ [m] farther from its surface; ``mesh_id``
    the same meshes as one ``wp.Mesh`` (``mesh_container`` 1: the fluid is inside it), asked for the exact surface
    where the map's Φ is below ``mesh_near`` [m].

    Per fluid particle, written with the density at the step's start: ``grad`` ρ0 ∇Λ [kg/m^4] and
    ``moment`` γ_h ρ0 Q [kg/m^2/s^2] (the hydrostatic first moment with its gain, static bodies only); ``projected[0]``
    counts the particles put back on a surface since the start.
    """

    G: wp.array3d(dtype=wp.vec4)
    line: wp.array(dtype=wp.vec2)
    M: wp.array3d(dtype=wp.vec4)
    h: float
    n: int
    nm: int
    planar: int
    box_lo: wp.array(dtype=wp.vec3)
    box_hi: wp.array(dtype=wp.vec3)
    face_lo: wp.array(dtype=wp.vec3)
    face_hi: wp.array(dtype=wp.vec3)
    kind: wp.array(dtype=wp.int32)
    dynamic: wp.array(dtype=wp.int32)
    xf0: wp.array(dtype=wp.transform)
    xf1: wp.array(dtype=wp.transform)
    fwd1: wp.array(dtype=wp.transform)
    inv_dt: float
    scale: float
    gain: float
    gain_h: float
    hydro: int
    gaxis: int
    gsign: float
    gmag: float
    slip: int
    mesh: MeshMap
    has_mesh: int
    mesh_offset: float
    mesh_id: wp.uint64
    mesh_container: int
    mesh_near: float
    grad: wp.array(dtype=wp.vec3)
    moment: wp.array(dtype=wp.vec3)
    projected: wp.array(dtype=wp.int32)


@wp.func
def table_at(tab: wp.array3d(dtype=wp.vec4), a: wp.vec3, h: float, n: int, planar: int):
    """Trilinear (2D: bilinear) value of ``tab`` at orthant corner ``a`` [m], each component clamped to [−h, h]."""
    scale = float(n - 1) / (2.0 * h)
    u = (wp.clamp(a[0], -h, h) + h) * scale
    v = (wp.clamp(a[1], -h, h) + h) * scale
    i = wp.min(int(u), n - 2)
    j = wp.min(int(v), n - 2)
    fu = u - float(i)
    fv = v - float(j)
    if planar != 0:
        return ((tab[i, j, 0] * (1.0 - fu) + tab[i + 1, j, 0] * fu) * (1.0 - fv)
                + (tab[i, j + 1, 0] * (1.0 - fu) + tab[i + 1, j + 1, 0] * fu) * fv)
    w = (wp.clamp(a[2], -h, h) + h) * scale
    k = wp.min(int(w), n - 2)
    fw = w - float(k)
    lo = ((tab[i, j, k] * (1.0 - fu) + tab[i + 1, j, k] * fu) * (1.0 - fv)
          + (tab[i, j + 1, k] * (1.0 - fu) + tab[i + 1, j + 1, k] * fu) * fv)
    hi = ((tab[i, j, k + 1] * (1.0 - fu) + tab[i + 1, j, k + 1] * fu) * (1.0 - fv)
          + (tab[i, j + 1, k + 1] * (1.0 - fu) + tab[i + 1, j + 1, k + 1] * fu) * fv)
    return lo * (1.0 - fw) + hi * fw


@wp.func
def line_at(bd: ImplicitData, a: float):
    """(F, ∂F/∂a) of one face: the orthant integral with every other axis at −h, linear in ``a`` [m] (clamped)."""
    h = bd.h
    n = bd.n
    u = (wp.clamp(a, -h, h) + h) * (float(n - 1) / (2.0 * h))
    i = wp.min(int(u), n - 2)
    f = u - float(i)
    return bd.line[i] * (1.0 - f) + bd.line[i + 1] * f


@wp.func
def box_integral(tab: wp.array3d(dtype=wp.vec4), lo: wp.vec3, hi: wp.vec3, h: float, n: int, planar: int):
    """∫ over the box [lo, hi] (relative to the point, [m]) of the tabulated integrand: Σ_c ± F(c)."""
    out = wp.vec4(0.0, 0.0, 0.0, 0.0)
    axes = 3 - planar
    for k in range(axes):
        if hi[k] <= -h or lo[k] >= h or hi[k] <= lo[k]:
            return out
    corners = 8
    if planar != 0:
        corners = 4
    for c in range(corners):
        a = wp.vec3(-h, -h, -h)
        sgn = float(1.0)
        keep = bool(True)
        for k in range(axes):
            v = lo[k]
            if (c >> k) & 1 == 1:
                v = hi[k]
                sgn = -sgn
            if v >= h:
                keep = False
            a[k] = wp.max(v, -h)
        if keep:
            out += table_at(tab, a, h, n, planar) * sgn
    return out


@wp.func
def body_lambda(bd: ImplicitData, b: int, y: wp.vec3):
    """(Λ, ∇Λ) of body ``b`` at ``y`` in its frame: the kernel's share of the solid [1] and its gradient [1/m]."""
    h = bd.h
    lo = bd.box_lo[b] - y
    hi = bd.box_hi[b] - y
    solid = bd.kind[b] != 0
    if not solid:  # a container: no face in reach, or one (the line table), or more (the orthant table)
        near = int(0)
        axis = int(0)
        upper = bool(False)
        for k in range(3 - bd.planar):
            if lo[k] > -h:
                near += 1
                axis = k
                upper = False
            if hi[k] < h:
                near += 1
                axis = k
                upper = True
        if near == 0:
            return wp.vec4(0.0, 0.0, 0.0, 0.0)
        if near == 1:
            out = wp.vec4(0.0, 0.0, 0.0, 0.0)
            if upper:  # Λ = F(hi_k − y_k) along the axis; dΛ/dy_k = −F'
                f = line_at(bd, hi[axis])
                out[0] = f[0]
                out[1 + axis] = -f[1]
            else:  # Λ = 1 − F(lo_k − y_k); dΛ/dy_k = F'
                f = line_at(bd, lo[axis])
                out[0] = 1.0 - f[0]
                out[1 + axis] = f[1]
            return out
    r = box_integral(bd.G, lo, hi, h, bd.n, bd.planar)
    out = wp.vec4(r[0], -r[1], -r[2], -r[3])  # d/dy F(c − y) = −∂F/∂a
    if not solid:
        out = wp.vec4(1.0 - r[0], r[1], r[2], r[3])
    return out


@wp.func
def body_moment(bd: ImplicitData, b: int, y: wp.vec3):
    """Q/|g| of body ``b`` at ``y``: ∫_solid ĝ·(z − y) ∇_y W(y − z) dz [1] (ĝ = g/|g|, along axis ``gaxis``)."""
    lo = bd.box_lo[b] - y
    hi = bd.box_hi[b] - y
    r = box_integral(bd.M, lo, hi, bd.h, bd.nm, bd.planar)
    q = wp.vec3(r[0], r[1], r[2])
    if bd.kind[b] == 0:
        far = wp.vec3(2.0 * bd.h, 2.0 * bd.h, 2.0 * bd.h)
        f = box_integral(bd.M, -far, far, bd.h, bd.nm, bd.planar)
        q = wp.vec3(f[0], f[1], f[2]) - q
    q = q * (-bd.gsign)  # g·(z − y) = σ |g| u_k, ∇_y W(y − z) = −∇w(u)
    return q


@wp.func
def body_viscous(bd: ImplicitData, b: int, y: wp.vec3):
    """∫_solid (y − z)·∇_y W(y − z) / (|y − z|² + ε) dz of body ``b`` at ``y`` [1/m^2] (≤ 0)."""
    lo = bd.box_lo[b] - y
    hi = bd.box_hi[b] - y
    v = box_integral(bd.M, lo, hi, bd.h, bd.nm, bd.planar)[3]
    if bd.kind[b] == 0:
        far = wp.vec3(2.0 * bd.h, 2.0 * bd.h, 2.0 * bd.h)
        v = box_integral(bd.M, -far, far, bd.h, bd.nm, bd.planar)[3] - v
    return v


@wp.func
def box_push(bd: ImplicitData, b: int, y0: wp.vec3, y: wp.vec3):
    """Where a centre that moved from ``y0`` to ``y`` in a step (body frame) must be: ``y`` itself when it stayed on
    the fluid side of body ``b``'s surface; else a container's box clamps it in, and a solid returns the point where
    the path entered it (so that a thin plate is not crossed within a step), or its nearest face when the path
    started inside."""
    lo = bd.face_lo[b]
    hi = bd.face_hi[b]
    axes = 3 - bd.planar
    out = wp.vec3(y[0], y[1], y[2])
    if bd.kind[b] == 0:
        for k in range(axes):
            out[k] = wp.clamp(y[k], lo[k], hi[k])
        return out
    d = y - y0
    t_in = float(0.0)
    t_out = float(1.0)
    for k in range(axes):  # the slab test of the segment y0 + t d, t in [0, 1]
        if wp.abs(d[k]) < 1.0e-12:
            if y0[k] <= lo[k] or y0[k] >= hi[k]:
                return out
        else:
            a = (lo[k] - y0[k]) / d[k]
            c = (hi[k] - y0[k]) / d[k]
            t_in = wp.max(t_in, wp.min(a, c))
            t_out = wp.min(t_out, wp.max(a, c))
    if t_in >= t_out:
        return out  # the path missed the solid
    if t_in > 0.0:
        return y0 + d * t_in
    best = float(1.0e30)  # the path started inside: the nearest face
    axis = int(0)
    side = float(0.0)
    for k in range(axes):
        if y[k] - lo[k] < best:
            best = y[k] - lo[k]
            axis = k
            side = lo[k]
        if hi[k] - y[k] < best:
            best = hi[k] - y[k]
            axis = k
            side = hi[k]
    out[axis] = side
    return out


@wp.func
def mesh_point(bd: ImplicitData, x: wp.vec3):
    """Where the static meshes' map is read for a particle at ``x`` [m]: δ farther from the surface along ∇Φ (the
    integration surface δ behind the mesh's, as a box's is)."""
    n = map_phi(bd.mesh, x)
    return x + wp.vec3(n[1], n[2], n[3]) * bd.mesh_offset


@wp.func
def mesh_lambda(bd: ImplicitData, x: wp.vec3):
    """(Λ, ∇Λ) of the static meshes at ``x`` [m] (read at :func:`mesh_point`)."""
    return map_lambda(bd.mesh, mesh_point(bd, x))


@wp.func
def mesh_moment(bd: ImplicitData, x: wp.vec3):
    """Q/|g| of the static meshes at ``x`` [m] (read at :func:`mesh_point`; zero for a map built without gravity)."""
    return map_moment(bd.mesh, mesh_point(bd, x))


@wp.func
def _mesh_solid(bd: ImplicitData, x: wp.vec3):
    """(1 if ``x`` is in the meshes' solid else 0, the closest surface point) by an exact query of the meshes."""
    q = wp.mesh_query_point_sign_winding_number(bd.mesh_id, x, 2.0 * bd.mesh_near)
    if not q.result:
        return 0, x
    inside = q.sign < 0.0
    solid = int(inside)
    if bd.mesh_container != 0:
        solid = 1 - solid
    return solid, wp.mesh_eval_position(bd.mesh_id, q.face, q.u, q.v)


@wp.func
def mesh_push(bd: ImplicitData, x0: wp.vec3, x: wp.vec3):
    """Where a centre that moved from ``x0`` to ``x`` must be with respect to the static meshes: ``x`` when it and the
    step's midpoint are on the fluid side; else the closest point of the surface, or ``x0`` when only the midpoint was
    in the solid (the step crossed a thin wall). The map's Φ picks the particles near a surface; the mesh itself
    decides."""
    xm = 0.5 * (x0 + x)
    if map_phi(bd.mesh, x)[0] > bd.mesh_near and map_phi(bd.mesh, xm)[0] > bd.mesh_near:
        return x
    solid, cp = _mesh_solid(bd, x)
    if solid == 1:
        return cp
    solid_m, cm = _mesh_solid(bd, xm)
    if solid_m == 1:
        return x0
    return x
