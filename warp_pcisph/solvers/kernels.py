"""Warp kernels shared by the SPH solvers.

Every per-particle kernel follows :mod:`warp_pcisph.parallel`'s convention: its first two
arguments are ``offset`` and ``chunk``; it handles particle ``i = wp.tid() + offset`` and
writes reductions only to row ``chunk`` of its ``partial`` array. Parameters after the
``# outputs`` comment are written.

Neighbour lists have a fixed number of slots per particle: particle i's fluid neighbours
are ``nbr_f[i * max_f + k]`` for ``k < cnt_f[i]`` (self excluded) and its boundary
neighbours ``nbr_b[i * max_b + k]`` for ``k < cnt_b[i]``. The list is built once per step
from ``wp.HashGrid`` queries and reused by every loop of the step, including all PCISPH
iterations (list loops run about 6x faster than repeated hash-grid queries).

Accelerations are stored instead of forces (every fluid particle has the same mass m),
so ``a = F / m``.
"""

from __future__ import annotations

import warp as wp

from ..sph_kernels import cubic_grad_factor, cubic_w

# columns of the per-chunk reduction arrays
NBR_MAX_FLUID = 0
NBR_MAX_BOUNDARY = 1

ERR_MAX = 0  # largest compression (rho*/rho0 - 1, clamped >= 0)
ERR_SUM = 1  # sum of compression over fluid particles

INT_VMAX = 0  # largest speed after integration [m/s]
INT_ESCAPED = 1  # particles outside the tank's boundary layer
INT_NONFINITE = 2  # particles with a NaN/inf position or velocity
INT_TOP = 3  # largest height x . up of a fluid particle [m]
INT_NEG_BOTTOM = 4  # minus the smallest height [m]


@wp.kernel
def build_neighbor_lists(
    offset: int,
    chunk: int,
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    fluid_count: int,
    psi_b: wp.array(dtype=wp.float32),
    h: float,
    mass: float,
    rho0: float,
    max_f: int,
    max_b: int,
    # outputs
    nbr_f: wp.array(dtype=wp.int32),
    gf_f: wp.array(dtype=wp.float32),
    cnt_f: wp.array(dtype=wp.int32),
    nbr_b: wp.array(dtype=wp.int32),
    gf_b: wp.array(dtype=wp.float32),
    cnt_b: wp.array(dtype=wp.int32),
    rho: wp.array(dtype=wp.float32),
    partial: wp.array2d(dtype=wp.float32),
):
    """One hash-grid query over fluid and boundary points (``points`` = fluid then boundary).

    Writes both neighbour lists with each pair's gradient factor (grad W_ij = x_ij g_ij at the
    step's positions, reused by every force loop of the step) and the density
    rho_i = m W(0) + sum_j m W_ij + rho0 sum_b psi_b W_ib (Akinci et al. 2012) [kg/m^3].
    """
    i = wp.tid() + offset
    xi = points[i]
    h2 = h * h
    n = int(0)
    nb = int(0)
    wf = cubic_w(0.0, h)
    wb = float(0.0)
    query = wp.hash_grid_query(grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(query, j):
        if j != i:
            d = xi - points[j]
            r2 = wp.dot(d, d)
            if r2 < h2:
                r = wp.sqrt(r2)
                if j < fluid_count:
                    if n < max_f:
                        nbr_f[i * max_f + n] = j
                        gf_f[i * max_f + n] = cubic_grad_factor(r, h)
                    n += 1
                    wf += cubic_w(r, h)
                else:
                    b = j - fluid_count
                    if nb < max_b:
                        nbr_b[i * max_b + nb] = b
                        gf_b[i * max_b + nb] = cubic_grad_factor(r, h)
                    nb += 1
                    wb += psi_b[b] * cubic_w(r, h)
    cnt_f[i] = wp.min(n, max_f)
    cnt_b[i] = wp.min(nb, max_b)
    rho[i] = mass * wf + rho0 * wb
    wp.atomic_max(partial, chunk, NBR_MAX_FLUID, float(n))
    wp.atomic_max(partial, chunk, NBR_MAX_BOUNDARY, float(nb))


@wp.func
def density_at(
    i: int,
    x: wp.array(dtype=wp.vec3),
    nbr_f: wp.array(dtype=wp.int32),
    cnt_f: wp.array(dtype=wp.int32),
    max_f: int,
    xb: wp.array(dtype=wp.vec3),
    psi_b: wp.array(dtype=wp.float32),
    nbr_b: wp.array(dtype=wp.int32),
    cnt_b: wp.array(dtype=wp.int32),
    max_b: int,
    mass: float,
    rho0: float,
    h: float,
):
    """rho_i at positions ``x`` over the step's neighbour lists [kg/m^3] (see :func:`build_neighbor_lists`)."""
    xi = x[i]
    s = cubic_w(0.0, h)
    for k in range(cnt_f[i]):
        j = nbr_f[i * max_f + k]
        s += cubic_w(wp.length(xi - x[j]), h)
    sb = float(0.0)
    for k in range(cnt_b[i]):
        b = nbr_b[i * max_b + k]
        sb += psi_b[b] * cubic_w(wp.length(xi - xb[b]), h)
    return mass * s + rho0 * sb


@wp.kernel
def tait_pressure(
    offset: int,
    chunk: int,
    rho: wp.array(dtype=wp.float32),
    rho0: float,
    tait_b: float,
    gamma: float,
    # outputs
    p: wp.array(dtype=wp.float32),
    partial: wp.array2d(dtype=wp.float32),
):
    """WCSPH: the Tait equation p = B ((rho/rho0)^gamma - 1), B = k rho0 / gamma, clamped >= 0."""
    i = wp.tid() + offset
    r = rho[i]
    p[i] = wp.max(tait_b * (wp.pow(r / rho0, gamma) - 1.0), 0.0)
    c = wp.max(r / rho0 - 1.0, 0.0)
    wp.atomic_max(partial, chunk, ERR_MAX, c)
    wp.atomic_add(partial, chunk, ERR_SUM, c)


@wp.kernel
def compute_nonpressure_accel(
    offset: int,
    chunk: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    rho: wp.array(dtype=wp.float32),
    nbr_f: wp.array(dtype=wp.int32),
    gf_f: wp.array(dtype=wp.float32),
    cnt_f: wp.array(dtype=wp.int32),
    max_f: int,
    gravity: wp.vec3,
    nu: float,
    mass: float,
    h: float,
    dt: float,
    # outputs
    a_nonp: wp.array(dtype=wp.vec3),
    x_pred: wp.array(dtype=wp.vec3),
):
    """Gravity plus viscosity a_i = 2 nu sum_j (m/rho_j) u_ij (x_ij . grad W_ij) / (|x_ij|^2 + 0.01 h^2).

    Also predicts x* = x + dt (v + dt a) with zero pressure (the first PCISPH iterate).
    The viscosity term follows J. P. Morris et al., J. Comput. Phys. 136 (1997).
    """
    i = wp.tid() + offset
    xi = x[i]
    vi = v[i]
    eps = 0.01 * h * h
    av = wp.vec3(0.0, 0.0, 0.0)
    for k in range(cnt_f[i]):
        j = nbr_f[i * max_f + k]
        d = xi - x[j]
        r2 = wp.dot(d, d)
        # x_ij . grad W_ij = r^2 g_ij
        av += (vi - v[j]) * (r2 * gf_f[i * max_f + k] / (rho[j] * (r2 + eps)))
    a = gravity + av * (2.0 * nu * mass)
    a_nonp[i] = a
    x_pred[i] = xi + dt * (vi + dt * a)


@wp.kernel
def update_pressure_pcisph(
    offset: int,
    chunk: int,
    x_pred: wp.array(dtype=wp.vec3),
    nbr_f: wp.array(dtype=wp.int32),
    cnt_f: wp.array(dtype=wp.int32),
    max_f: int,
    xb: wp.array(dtype=wp.vec3),
    psi_b: wp.array(dtype=wp.float32),
    nbr_b: wp.array(dtype=wp.int32),
    cnt_b: wp.array(dtype=wp.int32),
    max_b: int,
    mass: float,
    rho0: float,
    h: float,
    delta: float,
    p_in: wp.array(dtype=wp.float32),
    # outputs
    rho_pred: wp.array(dtype=wp.float32),
    p: wp.array(dtype=wp.float32),
    partial: wp.array2d(dtype=wp.float32),
):
    """PCISPH correction: rho* at x*, p = p_in + delta (rho* - rho0) clamped >= 0; reduces the compression."""
    i = wp.tid() + offset
    r = density_at(i, x_pred, nbr_f, cnt_f, max_f, xb, psi_b, nbr_b, cnt_b, max_b, mass, rho0, h)
    rho_pred[i] = r
    err = r - rho0
    p[i] = wp.max(p_in[i] + delta * err, 0.0)
    c = wp.max(err / rho0, 0.0)
    wp.atomic_max(partial, chunk, ERR_MAX, c)
    wp.atomic_add(partial, chunk, ERR_SUM, c)


@wp.kernel
def compute_pressure_accel(
    offset: int,
    chunk: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    rho: wp.array(dtype=wp.float32),
    p: wp.array(dtype=wp.float32),
    a_nonp: wp.array(dtype=wp.vec3),
    nbr_f: wp.array(dtype=wp.int32),
    gf_f: wp.array(dtype=wp.float32),
    cnt_f: wp.array(dtype=wp.int32),
    max_f: int,
    xb: wp.array(dtype=wp.vec3),
    psi_b: wp.array(dtype=wp.float32),
    nbr_b: wp.array(dtype=wp.int32),
    gf_b: wp.array(dtype=wp.float32),
    cnt_b: wp.array(dtype=wp.int32),
    max_b: int,
    mass: float,
    rho0: float,
    wall_gain: float,
    dt: float,
    # outputs
    a_p: wp.array(dtype=wp.vec3),
    x_pred: wp.array(dtype=wp.vec3),
):
    """a_i = -sum_j m (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij - κ sum_b rho0 psi_b (p_i/rho_i^2) grad W_ib.

    The boundary term mirrors the fluid particle's pressure onto the boundary particle
    (Akinci et al. 2012, eq. 10), scaled by κ = ``wall_gain`` so that a flat wall balances
    uniform pressure (:func:`warp_pcisph.boundary.wall_pressure_gain`).
    Then predicts x* = x + dt (v + dt (a_nonp + a_p)).
    Gradients are evaluated at the positions at the start of the step.
    """
    i = wp.tid() + offset
    xi = x[i]
    ri = rho[i]
    pi = p[i] / (ri * ri)
    a = wp.vec3(0.0, 0.0, 0.0)
    for k in range(cnt_f[i]):
        j = nbr_f[i * max_f + k]
        rj = rho[j]
        a -= (xi - x[j]) * (gf_f[i * max_f + k] * mass * (pi + p[j] / (rj * rj)))
    if pi > 0.0:
        ab = wp.vec3(0.0, 0.0, 0.0)
        for k in range(cnt_b[i]):
            b = nbr_b[i * max_b + k]
            ab += (xi - xb[b]) * (gf_b[i * max_b + k] * psi_b[b])
        a -= ab * (wall_gain * rho0 * pi)
    a_p[i] = a
    x_pred[i] = xi + dt * (v[i] + dt * (a_nonp[i] + a))


@wp.func
def tally_particle(
    chunk: int,
    xi: wp.vec3,
    vi: wp.vec3,
    lo: wp.vec3,
    hi: wp.vec3,
    up: wp.vec3,
    obst_lo: wp.array(dtype=wp.vec3),
    obst_hi: wp.array(dtype=wp.vec3),
    partial: wp.array2d(dtype=wp.float32),
):
    """Adds one particle to the step statistics: speed, height along ``up``, escape, non-finite values.

    A particle has escaped when its centre is outside ``[lo, hi]`` (the box through the
    tank's boundary-particle layer) or inside the core ``[obst_lo, obst_hi]`` of an obstacle.
    """
    s = wp.length(vi)
    if wp.isfinite(s) and wp.isfinite(xi[0]) and wp.isfinite(xi[1]) and wp.isfinite(xi[2]):
        wp.atomic_max(partial, chunk, INT_VMAX, s)
        height = wp.dot(xi, up)
        wp.atomic_max(partial, chunk, INT_TOP, height)
        wp.atomic_max(partial, chunk, INT_NEG_BOTTOM, -height)
        out = xi[0] < lo[0] or xi[1] < lo[1] or xi[2] < lo[2] or xi[0] > hi[0] or xi[1] > hi[1] or xi[2] > hi[2]
        for k in range(obst_lo.shape[0]):
            a = obst_lo[k]
            b = obst_hi[k]
            if xi[0] > a[0] and xi[1] > a[1] and xi[2] > a[2] and xi[0] < b[0] and xi[1] < b[1] and xi[2] < b[2]:
                out = True
        if out:
            wp.atomic_add(partial, chunk, INT_ESCAPED, 1.0)
    else:
        wp.atomic_add(partial, chunk, INT_NONFINITE, 1.0)


@wp.kernel
def integrate(
    offset: int,
    chunk: int,
    a_nonp: wp.array(dtype=wp.vec3),
    a_p: wp.array(dtype=wp.vec3),
    dt: float,
    lo: wp.vec3,
    hi: wp.vec3,
    up: wp.vec3,
    obst_lo: wp.array(dtype=wp.vec3),
    obst_hi: wp.array(dtype=wp.vec3),
    # outputs
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    partial: wp.array2d(dtype=wp.float32),
):
    """Symplectic Euler: v += dt a, x += dt v; then :func:`tally_particle`."""
    i = wp.tid() + offset
    vi = v[i] + dt * (a_nonp[i] + a_p[i])
    xi = x[i] + dt * vi
    v[i] = vi
    x[i] = xi
    tally_particle(chunk, xi, vi, lo, hi, up, obst_lo, obst_hi, partial)


@wp.kernel
def tally_state(
    offset: int,
    chunk: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    lo: wp.vec3,
    hi: wp.vec3,
    up: wp.vec3,
    obst_lo: wp.array(dtype=wp.vec3),
    obst_hi: wp.array(dtype=wp.vec3),
    # outputs
    partial: wp.array2d(dtype=wp.float32),
):
    """The statistics of :func:`integrate` without moving anything (for the initial state)."""
    i = wp.tid() + offset
    tally_particle(chunk, x[i], v[i], lo, hi, up, obst_lo, obst_hi, partial)


@wp.kernel
def reorder_by_cell(
    offset: int,
    chunk: int,
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    ids: wp.array(dtype=wp.int32),
    # outputs
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    ids_out: wp.array(dtype=wp.int32),
):
    """Gather particles into the hash grid's cell order, carrying the stable id."""
    i = wp.tid() + offset
    src = wp.hash_grid_point_id(grid, i)
    x_out[i] = x[src]
    v_out[i] = v[src]
    ids_out[i] = ids[src]


@wp.kernel
def compute_boundary_volume(
    grid: wp.uint64,
    xb: wp.array(dtype=wp.vec3),
    h: float,
    # outputs
    psi_b: wp.array(dtype=wp.float32),
):
    """psi_b = 1 / sum_k W_bk over boundary neighbours, self included (Akinci et al. 2012) [m^3]."""
    b = wp.tid()
    xi = xb[b]
    s = float(0.0)
    query = wp.hash_grid_query(grid, xi, h)
    k = int(0)
    while wp.hash_grid_query_next(query, k):
        s += cubic_w(wp.length(xi - xb[k]), h)
    psi_b[b] = 1.0 / s
