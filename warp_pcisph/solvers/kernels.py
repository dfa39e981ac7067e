"""Warp kernels shared by the SPH solvers: density over the step's lists, non-pressure and
pressure accelerations, integration and the step's tallies.

Every per-particle kernel follows :mod:`warp_pcisph.parallel`'s convention: its first two
arguments are ``offset`` and ``chunk``; it handles particle ``i = wp.tid() + offset`` and
writes reductions only to row ``chunk`` of its ``partial`` array. Parameters after the
``# outputs`` comment are written. Neighbours come as one
:class:`~warp_pcisph.neighbors.NeighborLists` struct.

Accelerations are stored instead of forces (every fluid particle has the same mass m),
so ``a = F / m``. Kernels of one method only (the PCISPH pressure update, the Tait
equation) live with that method's solver.
"""

from __future__ import annotations

import warp as wp

from ..mesh_escape import MeshTally, mesh_escaped
from ..moving_boundary import MovingTally, moving_escaped
from ..neighbors import NeighborLists
from ..sph_kernels import cubic_w_n

# columns of the compression reduction (pressure solvers)
ERR_MAX = 0  # largest compression (rho/rho0 - 1, clamped >= 0)
ERR_SUM = 1  # sum of compression over fluid particles

# columns of the step tally (integrate, tally_state)
TALLY_VMAX = 0  # largest speed after integration [m/s]
TALLY_ESCAPED = 1  # particles outside the tank's boundary layer or inside an obstacle core (boxes and meshes)
TALLY_NONFINITE = 2  # particles with a NaN/inf position or velocity
TALLY_TOP = 3  # largest height x . up of a fluid particle [m]
TALLY_NEG_BOTTOM = 4  # minus the smallest height [m]
TALLY_REMOVED = 5  # particles whose centre is inside a sink (removed after the step)
TALLY_COLUMNS = 6


@wp.func
def density_at(i: int, x: wp.array(dtype=wp.vec3), nl: NeighborLists, mass: float, rho0: float, h: float):
    """rho_i at positions ``x`` over the step's neighbour lists [kg/m^3] (fluid plus boundary).

    ``x`` are predicted positions: the boundary is taken at the step's end (``nl.boundary_x_pred``,
    the start positions unless obstacles move).
    """
    xi = x[i]
    s = cubic_w_n(0.0, h, nl.w_norm)
    for k in range(nl.fluid_count[i]):
        j = nl.fluid[i * nl.fluid_slots + k]
        s += cubic_w_n(wp.length(xi - x[j]), h, nl.w_norm)
    sb = float(0.0)
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * nl.boundary_slots + k]
        sb += nl.boundary_psi[b] * cubic_w_n(wp.length(xi - nl.boundary_x_pred[b]), h, nl.w_norm)
    return mass * s + rho0 * sb


@wp.func
def diagonal_scale(i: int, xi: wp.vec3, sf: wp.vec3, s2: float, nl: NeighborLists, rho0: float, wall_gain: float, diag_factor: float):
    """min(1, 1 / (2 δ A_ii)) from the fluid sums sf = Σ_j m ∇W_ij, s2 = Σ_j |m ∇W_ij|² and the boundary.

    A_ii = -∂ρ*_i/∂p_i = (Δt²/ρ0²) (D_i · G_i + s2), D_i = sf + Σ_b ρ0 ψ_b ∇W_ib (how x_i moves
    ρ_i), G_i = sf + κ Σ_b ρ0 ψ_b ∇W_ib (how p_i moves x_i); ``diag_factor`` = 2 δΔt².
    """
    sb = wp.vec3(0.0, 0.0, 0.0)
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        sb += (xi - nl.boundary_x[b]) * (nl.boundary_grad[i * bslots + k] * nl.boundary_psi[b] * rho0)
    a = diag_factor * (wp.dot(sf + sb, sf + wall_gain * sb) + s2) / (rho0 * rho0)
    return 1.0 / wp.max(a, 1.0)


@wp.func
def moving_friction(i: int, xi: wp.vec3, vi: wp.vec3, nl: NeighborLists, moving_first: int, boundary_v: wp.array(dtype=wp.vec3),
                    nu: float, alpha_ch: float, eps: float):
    """The viscosity and artificial viscosity of moving boundary neighbours b >= ``moving_first`` [m/s^2].

    The fluid terms of :func:`compute_nonpressure_accel` with a boundary particle as the neighbour
    (Akinci et al. 2012, boundary friction eq. 11-13: a boundary particle stands for the fluid mass
    ρ0 ψ_b; Band et al. 2018 treat boundary samples as neighbours carrying the wall's velocity):
    Morris 2 ν Σ_b ψ_b u_ib (x_ib · ∇W_ib) / (|x_ib|² + 0.01 h²) (m/ρ_j → ψ_b) and Monaghan's
    Σ_b ψ_b α c h min(u_ib · x_ib, 0) ∇W_ib / (|x_ib|² + 0.01 h²) (m/ρ0 → ψ_b), u_ib = v_i - v_b.
    """
    av = wp.vec3(0.0, 0.0, 0.0)
    aa = wp.vec3(0.0, 0.0, 0.0)
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        if b >= moving_first:
            d = xi - nl.boundary_x[b]
            r2 = wp.dot(d, d)
            u = vi - boundary_v[b - moving_first]
            q = nl.boundary_grad[i * bslots + k] * nl.boundary_psi[b] / (r2 + eps)
            av += u * (r2 * q)
            aa += d * (q * wp.min(wp.dot(u, d), 0.0))
    return av * (2.0 * nu) + aa * alpha_ch


@wp.kernel
def compute_nonpressure_accel(
    offset: int,
    chunk: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    rho: wp.array(dtype=wp.float32),
    nl: NeighborLists,
    gravity: wp.vec3,
    nu: float,
    alpha_ch: float,
    mass: float,
    rho0: float,
    h: float,
    dt: float,
    diag_factor: float,
    wall_gain: float,
    moving_first: int,
    boundary_v: wp.array(dtype=wp.vec3),
    # outputs
    a_nonp: wp.array(dtype=wp.vec3),
    x_pred: wp.array(dtype=wp.vec3),
    diag_scale: wp.array(dtype=wp.float32),
):
    """Gravity, viscosity and artificial viscosity; then x* = x + dt (v + dt a) (the first PCISPH iterate).

    Viscosity (J. P. Morris et al., J. Comput. Phys. 136, 1997):
    a_i = 2 nu sum_j (m/rho_j) u_ij (x_ij . grad W_ij) / (|x_ij|^2 + 0.01 h^2).
    Artificial viscosity (J. J. Monaghan, Annu. Rev. Astron. Astrophys. 30, 1992), only for
    approaching pairs (u_ij . x_ij < 0): a_i = -sum_j m Pi_ij grad W_ij with
    Pi_ij = -alpha c h (u_ij . x_ij) / ((|x_ij|^2 + 0.01 h^2) rho0) (rho0 for Monaghan's mean
    density, as in the pressure force); ``alpha_ch`` = alpha c h [m^2/s].

    With ``moving_first`` >= 0 the boundary particles from that index on (moving obstacles) add
    both terms with u_ib = v_i - v_b (:func:`moving_friction`); static walls add none (free slip).

    With ``diag_factor`` = 2 δΔt² > 0 it also writes PCISPH's per-particle scale
    (:func:`~warp_pcisph.solvers.pcisph.diagonal_scale`) from the same loop over the lists.
    """
    i = wp.tid() + offset
    xi = x[i]
    vi = v[i]
    eps = 0.01 * h * h
    av = wp.vec3(0.0, 0.0, 0.0)
    aa = wp.vec3(0.0, 0.0, 0.0)
    sf = wp.vec3(0.0, 0.0, 0.0)
    s2 = float(0.0)
    slots = nl.fluid_slots
    for k in range(nl.fluid_count[i]):
        j = nl.fluid[i * slots + k]
        d = xi - x[j]
        r2 = wp.dot(d, d)
        u = vi - v[j]
        g = nl.fluid_grad[i * slots + k]
        q = g / (r2 + eps)
        # x_ij . grad W_ij = r^2 g_ij
        av += u * (r2 * q / rho[j])
        aa += d * (q * wp.min(wp.dot(u, d), 0.0))
        gw = d * (g * mass)
        sf += gw
        s2 += wp.dot(gw, gw)
    a = gravity + av * (2.0 * nu * mass) + aa * (alpha_ch * mass / rho0)
    if moving_first >= 0:
        a += moving_friction(i, xi, vi, nl, moving_first, boundary_v, nu, alpha_ch, eps)
    a_nonp[i] = a
    x_pred[i] = xi + dt * (vi + dt * a)
    if diag_factor > 0.0:
        diag_scale[i] = diagonal_scale(i, xi, sf, s2, nl, rho0, wall_gain, diag_factor)


@wp.kernel
def compute_pressure_accel(
    offset: int,
    chunk: int,
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    rho: wp.array(dtype=wp.float32),
    p: wp.array(dtype=wp.float32),
    a_nonp: wp.array(dtype=wp.vec3),
    nl: NeighborLists,
    mass: float,
    rho0: float,
    rest_density_force: int,
    wall_gain: float,
    wall_gravity: wp.vec3,
    dt: float,
    # outputs
    a_p: wp.array(dtype=wp.vec3),
    x_pred: wp.array(dtype=wp.vec3),
):
    """a_i = -sum_j m (p_i/rho_i^2 + p_j/rho_j^2) grad W_ij - κ sum_b rho0 psi_b ((p_i + p_b)/2) / rho_i^2 grad W_ib.

    With ``rest_density_force`` != 0 every rho in the denominators is rho0 (SPlisHSPlasH's
    PCISPH, and what PCISPH's δ assumes). The boundary particle's pressure is
    p_b = max(p_i - rho0 wall_gravity . (x_i - x_b), 0): the fluid's pressure extrapolated
    hydrostatically (Adami et al. 2012) for ``wall_gravity`` = g, mirrored (p_b = p_i, Akinci
    et al. 2012, eq. 10) for ``wall_gravity`` = 0. κ = ``wall_gain`` makes a flat wall balance
    uniform pressure (:func:`warp_pcisph.boundary.wall_pressure_gain`).
    Then predicts x* = x + dt (v + dt (a_nonp + a_p)).
    Gradients are evaluated at the positions at the start of the step.
    """
    i = wp.tid() + offset
    xi = x[i]
    ri = rho[i]
    if rest_density_force != 0:
        ri = rho0
    inv_ri2 = 1.0 / (ri * ri)
    pp = p[i]
    pi = pp * inv_ri2
    a = wp.vec3(0.0, 0.0, 0.0)
    slots = nl.fluid_slots
    for k in range(nl.fluid_count[i]):
        j = nl.fluid[i * slots + k]
        pj = p[j] * inv_ri2
        if rest_density_force == 0:
            rj = rho[j]
            pj = p[j] / (rj * rj)
        a -= (xi - x[j]) * (nl.fluid_grad[i * slots + k] * mass * (pi + pj))
    ab = wp.vec3(0.0, 0.0, 0.0)
    bslots = nl.boundary_slots
    for k in range(nl.boundary_count[i]):
        b = nl.boundary[i * bslots + k]
        d = xi - nl.boundary_x[b]
        pb = wp.max(pp - rho0 * wp.dot(wall_gravity, d), 0.0)
        ab += d * (nl.boundary_grad[i * bslots + k] * nl.boundary_psi[b] * (0.5 * (pp + pb)))
    a -= ab * (wall_gain * rho0 * inv_ri2)
    a_p[i] = a
    x_pred[i] = xi + dt * (v[i] + dt * (a_nonp[i] + a))


@wp.func
def in_sink(xi: wp.vec3, sink_lo: wp.array(dtype=wp.vec3), sink_hi: wp.array(dtype=wp.vec3)):
    """Whether ``xi`` is strictly inside one of the sink boxes."""
    inside = int(0)
    for k in range(sink_lo.shape[0]):
        a = sink_lo[k]
        b = sink_hi[k]
        if xi[0] > a[0] and xi[1] > a[1] and xi[2] > a[2] and xi[0] < b[0] and xi[1] < b[1] and xi[2] < b[2]:
            inside = 1
    return inside != 0


@wp.func
def tally_particle(
    i: int,
    chunk: int,
    xi: wp.vec3,
    vi: wp.vec3,
    lo: wp.vec3,
    hi: wp.vec3,
    up: wp.vec3,
    obst_lo: wp.array(dtype=wp.vec3),
    obst_hi: wp.array(dtype=wp.vec3),
    meshes: MeshTally,
    moving: MovingTally,
    sink_lo: wp.array(dtype=wp.vec3),
    sink_hi: wp.array(dtype=wp.vec3),
    keep: wp.array(dtype=wp.int32),
    partial: wp.array2d(dtype=wp.float32),
):
    """Adds one particle to the step tally: speed, height along ``up``, escape, non-finite values.

    With sinks, ``keep[i]`` is set to 0 for a particle inside one (it is counted as removed
    and nothing else) and to 1 otherwise.

    A particle has escaped when its centre is outside ``[lo, hi]`` (the box through the
    tank's boundary-particle layer) or inside the core ``[obst_lo, obst_hi]`` of an obstacle,
    or deeper than the layer inside an obstacle mesh or outside the container mesh
    (:func:`~warp_pcisph.mesh_escape.mesh_escaped`), or inside a moving obstacle where it is
    at the tallied time (:func:`~warp_pcisph.moving_boundary.moving_escaped`).
    """
    if sink_lo.shape[0] > 0:
        if in_sink(xi, sink_lo, sink_hi):
            keep[i] = 0
            wp.atomic_add(partial, chunk, TALLY_REMOVED, 1.0)
            return
        keep[i] = 1
    s = wp.length(vi)
    if wp.isfinite(s) and wp.isfinite(xi[0]) and wp.isfinite(xi[1]) and wp.isfinite(xi[2]):
        wp.atomic_max(partial, chunk, TALLY_VMAX, s)
        height = wp.dot(xi, up)
        wp.atomic_max(partial, chunk, TALLY_TOP, height)
        wp.atomic_max(partial, chunk, TALLY_NEG_BOTTOM, -height)
        out = xi[0] < lo[0] or xi[1] < lo[1] or xi[2] < lo[2] or xi[0] > hi[0] or xi[1] > hi[1] or xi[2] > hi[2]
        for k in range(obst_lo.shape[0]):
            a = obst_lo[k]
            b = obst_hi[k]
            if xi[0] > a[0] and xi[1] > a[1] and xi[2] > a[2] and xi[0] < b[0] and xi[1] < b[1] and xi[2] < b[2]:
                out = True
        if not out and meshes.ids.shape[0] > 0:
            out = mesh_escaped(xi, meshes)
        if not out and (moving.box_lo.shape[0] > 0 or moving.mesh_xf.shape[0] > 0):
            out = moving_escaped(xi, moving)
        if out:
            wp.atomic_add(partial, chunk, TALLY_ESCAPED, 1.0)
    else:
        wp.atomic_add(partial, chunk, TALLY_NONFINITE, 1.0)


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
    meshes: MeshTally,
    moving: MovingTally,
    sink_lo: wp.array(dtype=wp.vec3),
    sink_hi: wp.array(dtype=wp.vec3),
    # outputs
    x: wp.array(dtype=wp.vec3),
    v: wp.array(dtype=wp.vec3),
    keep: wp.array(dtype=wp.int32),
    partial: wp.array2d(dtype=wp.float32),
):
    """Symplectic Euler: v += dt a, x += dt v; then :func:`tally_particle`."""
    i = wp.tid() + offset
    vi = v[i] + dt * (a_nonp[i] + a_p[i])
    xi = x[i] + dt * vi
    v[i] = vi
    x[i] = xi
    tally_particle(i, chunk, xi, vi, lo, hi, up, obst_lo, obst_hi, meshes, moving, sink_lo, sink_hi, keep, partial)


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
    meshes: MeshTally,
    moving: MovingTally,
    sink_lo: wp.array(dtype=wp.vec3),
    sink_hi: wp.array(dtype=wp.vec3),
    # outputs
    keep: wp.array(dtype=wp.int32),
    partial: wp.array2d(dtype=wp.float32),
):
    """The tally of :func:`integrate` without moving anything (for the initial state)."""
    i = wp.tid() + offset
    tally_particle(i, chunk, x[i], v[i], lo, hi, up, obst_lo, obst_hi, meshes, moving, sink_lo, sink_hi, keep, partial)


@wp.kernel
def pressure_field(
    offset: int,
    chunk: int,
    x: wp.array(dtype=wp.vec3),
    p: wp.array(dtype=wp.float32),
    nl: NeighborLists,
    h: float,
    planar: int,
    # outputs
    out: wp.array(dtype=wp.float32),
):
    """The pressure field at each particle [Pa]: a first-order moving-least-squares fit of the
    particle pressures over the kernel support (Dilts 1999; as Colagrossi & Landrini 2003
    reinitialise density), ``max(c_0, 0)`` of min Σ_j W_ij (p_j - c_0 - c · (x_j - x_i))², self
    included. It reproduces a linear field exactly, at walls and at the free surface too, where a
    Shepard average leans toward the side with neighbours. A neighbourhood that does not span the
    space (a spray particle, det below 1 % of an isotropic one's) gets the Shepard average.
    ``planar`` != 0: 2D (no z row).
    """
    i = wp.tid() + offset
    xi = x[i]
    w0 = cubic_w_n(0.0, h, nl.w_norm)
    m = wp.outer(wp.vec4(1.0, 0.0, 0.0, 0.0), wp.vec4(w0, 0.0, 0.0, 0.0))
    b = wp.vec4(w0 * p[i], 0.0, 0.0, 0.0)
    for k in range(nl.fluid_count[i]):
        j = nl.fluid[i * nl.fluid_slots + k]
        d = (x[j] - xi) / h
        w = cubic_w_n(wp.length(d) * h, h, nl.w_norm)
        q = wp.vec4(1.0, d[0], d[1], d[2])
        m += wp.outer(q, q * w)
        b += q * (w * p[j])
    shepard = b[0] / m[0, 0]
    if planar != 0:
        m[3, 3] = 0.5 * (m[1, 1] + m[2, 2])  # z never varies: a neutral row (the isotropic value)
    g = (m[1, 1] + m[2, 2] + m[3, 3]) / 3.0
    val = shepard
    if wp.determinant(m) > 0.01 * m[0, 0] * g * g * g:
        c = wp.inverse(m) * b
        val = c[0]
    out[i] = wp.max(val, 0.0)
