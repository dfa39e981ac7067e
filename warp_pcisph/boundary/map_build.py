"""The node quadrature of :mod:`warp_pcisph.boundary.maps`: Λ, ∇Λ and the moment Q of a closed triangle mesh.

Λ(x) = ∫_S W(|x − y|) dy over the solid S (Koschier & Bender 2017, "Density maps for improved
SPH boundary handling"; Bender et al. 2019, "Volume maps") is turned into integrals over the
mesh with the divergence theorem, so that no volume quadrature has to resolve the surface:

* Λ: with G(r) = ∫_0^r W t² dt, the field F(z) = z G(|z|)/|z|³ has ∇·F = W, and
  G(r) = G_h = 1/(4π) for r ≥ h, where F is the solid-angle field. Hence
  Λ(x) = [x ∈ S] + Σ_T ∫_T (G(r) − G_h) p_T / r³ dA, p_T = (y − x)·n_T the plane distance
  of triangle T (outward normal n_T); only triangles within h of x contribute.
* ∇Λ(x) = −∮ W(|x − y|) n dA (the gradient moved onto the surface).
* Q(x) = ∫_S max(ĝ·(y − x), 0) ∇_x W dy = −∮ max(ĝ·(y − x), 0) W n dA + ĝ ∫_{S ∩ H} W dy,
  H the half-space ĝ·(y − x) > 0; the last integral is the Λ formula over S ∩ H, whose cut
  through x carries no flux (z·n = 0 there) and whose solid angle at an inside x is 2π.

Each triangle (or its part in H, a polygon) is split into the sub-triangles (x', P, Q) of its
edges, x' = x + p n the foot point. In polar coordinates about x' the radial integrals are
closed-form (r² = p² + ρ², ρ dρ = r dr), from the antiderivatives κ (of (G − G_h)/r²) and μ
(of W r) below, and the angular integral becomes one along the edge, u ↦ atan(u/d_e). The part
of the edge beyond the support is the exact atan difference; inside it, Gauss–Legendre in
t = asinh(u/σ) (σ the distance from x to the edge's line), split at r = h/2 and r = h (where W
changes polynomial) and into pieces of at most :data:`T_STEP` in t. The 1/r part of κ, which
carries the solid-angle singularity, is integrated in a cancelled form, so the integrand is
smooth even for x a hair from an edge. A flat wall is exact (its edges lie beyond h: only the
closed-form term is left); the quadrature only works near edges and corners, where it agrees with a
brute-force ray quadrature to 1e-6 in Λ. Edges shared by two faces of one plane (a quad's diagonal,
a fan's spokes) cancel and are skipped.

[x ∈ S] is the winding-number sign (``wp.mesh_query_point_sign_winding_number``), checked against
the surface sum S = Λ − [x ∈ S], which lies in [0, 1] outside and in [−1, 0] inside: the
closest-face sign fails midway in walls thinner than 2 h. A node exactly on an edge line of the
mesh has no one-sided limit there; the grid is offset by a fraction of a cell to keep nodes off the
faces and edges of meshes with round coordinates.
"""

import numpy as np
import warp as wp

FAR = 1.0e6
"""|Φ| [m] reported where no node is stored."""
T_STEP = 2.0
"""Longest piece of an edge, in t = asinh(u/σ), that one Gauss-Legendre rule covers."""
NODES_PER_BLOCK = 729
"""Nodes of one block: 8³ cells with a one-node apron, 9³."""
GL_NODES = np.array([(-0.9061798459386640, 0.2369268850561891), (-0.5384693101056831, 0.4786286704993665),
                     (0.0, 0.5688888888888889), (0.5384693101056831, 0.4786286704993665),
                     (0.9061798459386640, 0.2369268850561891)], dtype=np.float32)
"""Five-point Gauss-Legendre rule on [-1, 1]: (node, weight)."""

INV_PI = 0.3183098861837907

@wp.func
def asinh(z: float) -> float:
    a = wp.abs(z)
    return wp.sign(z) * wp.log(a + wp.sqrt(a * a + 1.0))


@wp.func
def kappa_reg(q: float) -> float:
    """κ(q) − 1/(32 q), κ(q) = ∫_1^q (g(s) − 1/32)/s² ds, g(s) = ∫_0^s w(t) t² dt (w the unit-support spline shape)."""
    k = float(0.0)
    if q <= 0.5:
        q2 = q * q
        k = q2 * q2 * q / 5.0 - 0.3 * q2 * q2 + q2 / 6.0 - 0.0875
    elif q < 1.0:
        q2 = q * q
        k = 1.0 / (480.0 * q) + q2 / 3.0 - 0.5 * q2 * q + 0.3 * q2 * q2 - q2 * q2 * q / 15.0 - 0.1
    else:
        k = -1.0 / (32.0 * q)
    return k


@wp.func
def mu(q: float) -> float:
    """μ(q) = ∫_1^q w(s) s ds (zero for q ≥ 1)."""
    m = float(0.0)
    if q <= 0.5:
        q2 = q * q
        m = 1.2 * q2 * q2 * q - 1.5 * q2 * q2 + 0.5 * q2 - 0.0875
    elif q < 1.0:
        q2 = q * q
        m = q2 - 2.0 * q2 * q + 1.5 * q2 * q2 - 0.4 * q2 * q2 * q - 0.1
    return m


@wp.func
def edge_terms(pa: wp.vec3, pb: wp.vec3, xp: wp.vec3, n: wp.vec3, p: float, s: float, h: float,
               gl: wp.array(dtype=wp.vec2), shared: int) -> wp.vec3:
    """(Λ part, ∫ W dA [1/m], 0) of the sub-triangle (x', pa, pb) of a face with normal ``n``.

    ``p`` [m] is the face's plane distance (y − x)·n, ``s`` the sign used for p = 0, ``xp`` the foot point.
    The sub-triangle is signed (positive counter-clockwise about n). ``shared``: the edge is shared with a
    coplanar face, whose opposite term cancels this one; both are left out when the edge comes within h of x
    (then both faces are visited).
    """
    edge = pb - pa
    length = wp.length(edge)
    out = wp.vec3(0.0, 0.0, 0.0)
    if length <= 0.0:
        return out
    e = edge / length
    u0 = wp.dot(pa - xp, e)
    u1 = u0 + length
    de = wp.dot(wp.cross(pa - xp, e), n)
    ap = wp.abs(p)
    if wp.abs(de) <= 1.0e-6 * ap or de == 0.0:
        return out  # a sub-triangle of no area
    sig2 = p * p + de * de
    if shared == 1:
        uc = wp.where(u0 > 0.0, u0, wp.where(u1 < 0.0, u1, 0.0))
        if sig2 + uc * uc < 0.998 * h * h:
            return out
    sig = wp.sqrt(sig2)
    dphi_all = wp.atan(u1 / de) - wp.atan(u0 / de)
    qp = ap / h
    kp = kappa_reg(qp)
    mp = mu(qp)
    pkp = 8.0 * INV_PI * (s / 32.0 + p / h * kp)  # p K(|p|)
    dphi_in = float(0.0)
    il = float(0.0)
    im = float(0.0)
    if sig < h:
        uh = wp.sqrt(h * h - sig2)
        uhalf = float(0.0)
        if sig < 0.5 * h:
            uhalf = wp.sqrt(0.25 * h * h - sig2)
        for zone in range(3):
            a = -uh
            b = -uhalf
            if zone == 1:
                a = -uhalf
                b = uhalf
            elif zone == 2:
                a = uhalf
                b = uh
            a = wp.max(a, u0)
            b = wp.min(b, u1)
            if b > a:
                dphi_in += wp.atan(b / de) - wp.atan(a / de)
                ta = asinh(a / sig)
                tb = asinh(b / sig)
                pieces = wp.clamp(int(wp.ceil((tb - ta) / T_STEP)), 1, 24)
                dt = (tb - ta) / float(pieces)
                for piece in range(pieces):
                    tm = ta + (float(piece) + 0.5) * dt
                    for k in range(gl.shape[0]):
                        t = tm + 0.5 * dt * gl[k][0]
                        wt = 0.5 * dt * gl[k][1]
                        u = sig * wp.sinh(t)
                        r = sig * wp.cosh(t)
                        q = wp.min(r / h, 1.0)
                        lor = de * r / (de * de + u * u)  # dφ/dt
                        # the 1/r part of κ, cancelled against dφ/dt: -s d_e / (4π (r + |p|))
                        sing = 0.25 * INV_PI * s * de / (r + ap)
                        il += wt * (8.0 * INV_PI * p / h * (kappa_reg(q) - kp) * lor - sing)
                        im += wt * 8.0 * INV_PI / h * (mu(q) - mp) * lor
    dphi_out = dphi_all - dphi_in
    il -= pkp * dphi_out
    im -= 8.0 * INV_PI / h * mp * dphi_out
    return wp.vec3(il, im, 0.0)


@wp.func
def edge_moment(pa: wp.vec3, pb: wp.vec3, xp: wp.vec3, p: float, h: float, gl: wp.array(dtype=wp.vec2)) -> float:
    """∫ M(r) du [1] along the edge (pa, pb), M(r) = ∫_h^r W t dt, r the distance from x (at p from the plane)."""
    edge = pb - pa
    length = wp.length(edge)
    if length <= 0.0:
        return 0.0
    e = edge / length
    u0 = wp.dot(pa - xp, e)
    sig2 = p * p + wp.length_sq(pa - xp) - u0 * u0
    out = float(0.0)
    if sig2 < h * h:
        uh = wp.sqrt(h * h - sig2)
        uhalf = wp.sqrt(wp.max(0.25 * h * h - sig2, 0.0))
        for zone in range(4):
            a = -uh
            b = -uhalf
            if zone == 1:
                a = -uhalf
                b = 0.0
            elif zone == 2:
                a = 0.0
                b = uhalf
            elif zone == 3:
                a = uhalf
                b = uh
            a = wp.max(a, u0)
            b = wp.min(b, u0 + length)
            if b > a:
                for k in range(gl.shape[0]):
                    u = 0.5 * (a + b) + 0.5 * (b - a) * gl[k][0]
                    out += 0.5 * (b - a) * gl[k][1] * mu(wp.sqrt(sig2 + u * u) / h)
    return 8.0 * INV_PI / h * out


@wp.func
def polygon_terms(v0: wp.vec3, v1: wp.vec3, v2: wp.vec3, v3: wp.vec3, count: int, xp: wp.vec3, n: wp.vec3,
                  p: float, s: float, h: float, gl: wp.array(dtype=wp.vec2), gdir: wp.vec3,
                  with_moment: int, shared: int) -> wp.vec3:
    """(Λ part, ∫ W dA [1/m], ĝ·∫ (y − x') W dA [1] when ``with_moment``) of a convex polygon of 3 or 4 vertices
    (counter-clockwise about ``n``); bit k of ``shared``: edge k is shared with a coplanar face."""
    il = float(0.0)
    iw = float(0.0)
    mom = float(0.0)
    for k in range(count):
        a = v0
        b = v1
        if k == 1:
            a = v1
            b = v2
        elif k == 2:
            a = v2
            b = v3
            if count == 3:
                b = v0
        elif k == 3:
            a = v3
            b = v0
        t = edge_terms(a, b, xp, n, p, s, h, gl, (shared >> k) & 1)
        il += t[0]
        iw += t[1]
        edge = b - a
        if with_moment == 1 and wp.length(edge) > 0.0:
            mom += edge_moment(a, b, xp, p, h, gl) * wp.dot(gdir, wp.cross(wp.normalize(edge), n))  # ∮ M ν dl
    return wp.vec3(il, iw, mom)


@wp.func
def clip_point(a: wp.vec3, b: wp.vec3, da: float, db: float) -> wp.vec3:
    return a + (b - a) * (da / (da - db))


@wp.func
def half_space_terms(a: wp.vec3, b: wp.vec3, c: wp.vec3, x: wp.vec3, xp: wp.vec3, n: wp.vec3, p: float, s: float,
                     h: float, gl: wp.array(dtype=wp.vec2), gdir: wp.vec3) -> wp.vec3:
    """:func:`polygon_terms` of the part of triangle (a, b, c) in H = {y: ĝ·(y − x) > 0} (a triangle's clip by a
    plane: nothing, a triangle or a quadrilateral)."""
    da = wp.dot(gdir, a - x)
    db = wp.dot(gdir, b - x)
    dc = wp.dot(gdir, c - x)
    inside = int(da > 0.0) + int(db > 0.0) + int(dc > 0.0)
    out = wp.vec3(0.0, 0.0, 0.0)
    if inside == 3:
        out = polygon_terms(a, b, c, c, 3, xp, n, p, s, h, gl, gdir, 1, 0)
    elif inside > 0:
        # rotate so that the odd vertex out (the lone one in H, or the lone one outside) comes first
        p0 = a
        p1 = b
        p2 = c
        d0 = da
        d1 = db
        d2 = dc
        lone = (inside == 1) == (db > 0.0)
        if lone:
            p0 = b
            p1 = c
            p2 = a
            d0 = db
            d1 = dc
            d2 = da
        elif (inside == 1) == (dc > 0.0):
            p0 = c
            p1 = a
            p2 = b
            d0 = dc
            d1 = da
            d2 = db
        q01 = clip_point(p0, p1, d0, d1)
        q20 = clip_point(p2, p0, d2, d0)
        if inside == 1:
            out = polygon_terms(p0, q01, q20, q20, 3, xp, n, p, s, h, gl, gdir, 1, 0)
        else:
            out = polygon_terms(q01, p1, p2, q20, 4, xp, n, p, s, h, gl, gdir, 1, 0)
    return out


@wp.func
def node_integrals(mesh: wp.uint64, coplanar: wp.array(dtype=wp.int32), x: wp.vec3, inside: int, h: float,
                   gl: wp.array(dtype=wp.vec2), gdir: wp.vec3, with_moment: int) -> wp.mat33:
    """Rows: (Λ, ΛH, 0), ∇Λ, Q of the mesh's inside at ``x`` [m] (ΛH = ∫_{S∩H} W, only with ``with_moment``)."""
    lam = float(inside)
    lam_h = 0.5 * float(inside)
    lam_l = 0.5 * float(inside)
    grad = wp.vec3(0.0, 0.0, 0.0)
    qm = wp.vec3(0.0, 0.0, 0.0)
    ql = wp.vec3(0.0, 0.0, 0.0)
    s_default = wp.where(inside == 1, 1.0, -1.0)
    ext = wp.vec3(h, h, h)
    query = wp.mesh_query_aabb(mesh, x - ext, x + ext)
    f = int(0)
    while wp.mesh_query_aabb_next(query, f):
        a = wp.mesh_get_point(mesh, 3 * f)
        b = wp.mesh_get_point(mesh, 3 * f + 1)
        c = wp.mesh_get_point(mesh, 3 * f + 2)
        nn = wp.cross(b - a, c - a)
        if wp.length(nn) <= 0.0:
            continue
        n = wp.normalize(nn)
        p = wp.dot(a - x, n)
        if wp.abs(p) >= h:
            continue
        s = wp.where(p > 0.0, 1.0, wp.where(p < 0.0, -1.0, s_default))
        xp = x + p * n
        full = polygon_terms(a, b, c, c, 3, xp, n, p, s, h, gl, gdir, 0, coplanar[f])
        lam += full[0]
        grad -= n * full[1]
        if with_moment == 1:  # the half below x (along ĝ) and the half above, with −ĝ
            part = half_space_terms(a, b, c, x, xp, n, p, s, h, gl, gdir)
            lam_h += part[0]
            qm -= n * (wp.dot(gdir, n) * p * part[1] + part[2])
            low = half_space_terms(a, b, c, x, xp, n, p, s, h, gl, -gdir)
            lam_l += low[0]
            ql -= n * (wp.dot(gdir, n) * p * low[1] - low[2])
    if with_moment == 1:
        qm += gdir * (lam_h + lam_l) + ql  # Q(ĝ) over the lower half minus Q(−ĝ) over the upper
    return wp.mat33(lam, lam_h, 0.0, grad[0], grad[1], grad[2], qm[0], qm[1], qm[2])


@wp.kernel
def block_phi(mesh: wp.uint64, origin: wp.vec3, step: float, dims: wp.vec3i, out: wp.array(dtype=float)):
    """Signed distance [m] (negative inside the mesh) at the centre of every block."""
    tid = wp.tid()
    i = tid % dims[0]
    j = (tid // dims[0]) % dims[1]
    k = tid // (dims[0] * dims[1])
    x = origin + step * wp.vec3(float(i) + 0.5, float(j) + 0.5, float(k) + 0.5)
    d = float(FAR)
    q = wp.mesh_query_point_sign_winding_number(mesh, x, float(FAR))
    if q.result:
        d = q.sign * wp.length(x - wp.mesh_eval_position(mesh, q.face, q.u, q.v))
    out[tid] = d


@wp.kernel
def node_values(mesh: wp.uint64, coplanar: wp.array(dtype=wp.int32), blocks: wp.array(dtype=wp.vec3i), first: int,
                origin: wp.vec3, cell: float,
                h: float, gl: wp.array(dtype=wp.vec2), gdir: wp.vec3, with_moment: int, container: int,
                lam: wp.array(dtype=wp.vec4), phi: wp.array(dtype=wp.vec4), mom: wp.array(dtype=wp.vec3)):
    """(Λ, ∇Λ), (Φ, ∇Φ) and Q of the nodes of blocks ``first``...; Φ > 0 on the fluid side. ``coplanar``: per
    face, bit k set where edge k (vertex k to k + 1) is shared with a face in the same plane."""
    tid = wp.tid() + first * NODES_PER_BLOCK
    blk = blocks[tid // NODES_PER_BLOCK]
    loc = tid % NODES_PER_BLOCK
    ijk = wp.vec3(float(blk[0] * 8 + loc % 9), float(blk[1] * 8 + (loc // 9) % 9), float(blk[2] * 8 + loc // 81))
    x = origin + cell * ijk
    q = wp.mesh_query_point_sign_winding_number(mesh, x, float(FAR))
    inside = int(0)
    sgn = float(1.0)
    dist = float(FAR)
    gphi = wp.vec3(0.0, 0.0, 0.0)
    if q.result:
        cp = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
        dist = wp.length(x - cp)
        inside = int(q.sign < 0.0)
        sgn = wp.where(inside == 1, -1.0, 1.0)
        gphi = wp.mesh_eval_face_normal(mesh, q.face)
        if dist > 1.0e-7 * h:
            gphi = (x - cp) / dist
    r = node_integrals(mesh, coplanar, x, inside, h, gl, gdir, with_moment)
    # Λ = [x inside] + S with S in [0, 1] outside and [-1, 0] inside: a sign that contradicts S by more than 1/2 is
    # the sign test's error (a point midway in a wall thinner than h), not the integrals'
    excess = r[0, 0] - float(inside)
    fix = float(0.0)
    if inside == 0 and excess < -0.5:
        fix = 1.0
    elif inside == 1 and excess > 0.5:
        fix = -1.0
    if fix != 0.0:
        sgn = -sgn
    lam_in = r[0, 0] + fix
    sg = wp.where(container == 1, -1.0, 1.0)
    val = wp.where(container == 1, 1.0 - lam_in, lam_in)
    lam[tid] = wp.vec4(val, sg * r[1, 0], sg * r[1, 1], sg * r[1, 2])
    gphi = sgn * gphi
    if dist <= 1.0e-7 * h:
        gphi = gphi * sgn  # the face normal points out of the mesh whatever the sign
    phi[tid] = wp.vec4(sg * sgn * dist, sg * gphi[0], sg * gphi[1], sg * gphi[2])
    if with_moment == 1:
        qm = wp.vec3(r[2, 0], r[2, 1], r[2, 2]) + fix * gdir
        if container == 1:
            qm = gdir - qm  # over all space the moment is ĝ ∫ W = ĝ
        mom[tid] = qm
