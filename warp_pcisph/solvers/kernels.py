"""Warp kernels shared by the SPH solvers: density over the step's lists, non-pressure and
pressure accelerations, integration with the step tally, and the frames' pressure field.

The kernels that see the boundary are made for one boundary model class at a time
(:func:`boundary_kernels`): they take its data struct and call its Warp functions
(:class:`~warp_pcisph.boundary.base.Boundary`), so a new boundary model needs no edit here.
They are made once per class (``functools.cache``) and each compiles into a module of its
own, so a second model in the same process does not recompile the first one's kernels.

Every per-particle kernel follows :mod:`warp_pcisph.sph.launcher`'s convention: its first two
arguments are ``offset`` and ``chunk``; it handles particle ``i = wp.tid() + offset`` and
writes reductions only to row ``chunk`` of its ``partial`` array. Parameters after the
``# outputs`` comment are written. Neighbours come as one
:class:`~warp_pcisph.sph.neighbors.NeighborLists` struct.

Accelerations are stored instead of forces (every fluid particle has the same mass m),
so ``a = F / m``. Kernels of one method only (the PCISPH pressure update, the Tait
equation) live with that method's solver.
"""

import functools
from types import SimpleNamespace

import warp as wp

from ..boundary.tally import StepTally, tally_particle
from ..sph.kernels import cubic_w_n
from ..sph.neighbors import NeighborLists

# columns of the compression reduction (pressure solvers)
ERR_MAX = 0  # largest compression (rho/rho0 - 1, clamped >= 0)
ERR_SUM = 1  # sum of compression over fluid particles


@functools.cache
def boundary_kernels(boundary_cls) -> SimpleNamespace:
    """The boundary-dependent pieces for one boundary model class: ``density_at`` (a Warp function),
    ``pressure_accel`` (a kernel) and :func:`nonpressure_kernel` without a per-particle hook."""
    Data = boundary_cls.Data
    b_density = boundary_cls.density
    b_pressure = boundary_cls.pressure_accel

    @wp.func
    def density_at(i: int, x: wp.array(dtype=wp.vec3), nl: NeighborLists, bd: Data, mass: float, rho0: float):
        """rho_i at positions ``x`` over the step's neighbour lists [kg/m^3]: m Σ_j W_ij (self included)
        plus the boundary's part at the step's end (``x`` are predicted positions)."""
        xi = x[i]
        s = cubic_w_n(0.0, nl.h, nl.w_norm)
        for k in range(nl.fluid_count[i]):
            j = nl.fluid[i * nl.fluid_slots + k]
            s += cubic_w_n(wp.length(xi - x[j]), nl.h, nl.w_norm)
        return mass * s + b_density(i, xi, rho0, nl, bd)

    @wp.kernel(module="unique")
    def compute_pressure_accel(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                               rho: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32),
                               a_nonp: wp.array(dtype=wp.vec3), nl: NeighborLists, bd: Data, mass: float, rho0: float,
                               rest_density_force: int, dt: float,
                               # outputs
                               a_p: wp.array(dtype=wp.vec3), x_pred: wp.array(dtype=wp.vec3)):
        """a_i = -Σ_j m (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij minus the boundary's pressure acceleration; then
        x* = x + dt (v + dt (a_nonp + a_p)).

        With ``rest_density_force`` != 0 every ρ in the denominators is ρ0 (SPlisHSPlasH's PCISPH,
        and what PCISPH's δ assumes). Gradients are evaluated at the positions at the start of the step.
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
        a -= b_pressure(i, xi, pp, inv_ri2, rho0, nl, bd)
        a_p[i] = a
        x_pred[i] = xi + dt * (v[i] + dt * (a_nonp[i] + a))

    return SimpleNamespace(density_at=density_at, pressure_accel=compute_pressure_accel,
                           nonpressure=nonpressure_kernel(boundary_cls, None))


@functools.cache
def nonpressure_kernel(boundary_cls, hook=None) -> wp.Kernel:
    """The non-pressure pass for one boundary model class, with an optional per-particle ``hook``.

    Gravity, viscosity and artificial viscosity; then x* = x + dt (v + dt a) (the first PCISPH iterate).

    Viscosity (J. P. Morris et al., J. Comput. Phys. 136, 1997):
    a_i = 2 ν Σ_j (m/ρ_j) u_ij (x_ij · ∇W_ij) / (|x_ij|² + 0.01 h²).
    Artificial viscosity (J. J. Monaghan, Annu. Rev. Astron. Astrophys. 30, 1992), only for
    approaching pairs (u_ij · x_ij < 0): a_i = -Σ_j m Π_ij ∇W_ij with
    Π_ij = -α c h (u_ij · x_ij) / ((|x_ij|² + 0.01 h²) ρ0) (ρ0 for Monaghan's mean density, as in the
    pressure force); ``alpha_ch`` = α c h [m^2/s]. The boundary adds its friction.

    ``hook(i, xi, sf, s2, nl, bd, rho0, factor) -> float``: a Warp function of the fluid sums
    sf = Σ_j m ∇W_ij and s2 = Σ_j |m ∇W_ij|² that the same loop gathers; with ``factor`` > 0 the
    kernel writes its value to ``hook_out[i]`` (PCISPH's per-particle diagonal). Without a hook,
    ``factor`` and ``hook_out`` are not read.
    """
    Data = boundary_cls.Data
    b_friction = boundary_cls.friction
    has_hook = hook is not None
    fn = hook if has_hook else _no_hook

    @wp.kernel(module="unique")
    def compute_nonpressure_accel(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                                  rho: wp.array(dtype=wp.float32), nl: NeighborLists, bd: Data, gravity: wp.vec3,
                                  nu: float, alpha_ch: float, mass: float, rho0: float, dt: float, factor: float,
                                  # outputs
                                  a_nonp: wp.array(dtype=wp.vec3), x_pred: wp.array(dtype=wp.vec3),
                                  hook_out: wp.array(dtype=wp.float32)):
        i = wp.tid() + offset
        xi = x[i]
        vi = v[i]
        h = nl.h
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
            if wp.static(has_hook):
                gw = d * (g * mass)
                sf += gw
                s2 += wp.dot(gw, gw)
        a = gravity + av * (2.0 * nu * mass) + aa * (alpha_ch * mass / rho0)
        a += b_friction(i, xi, vi, nu, alpha_ch, eps, nl, bd)
        a_nonp[i] = a
        x_pred[i] = xi + dt * (vi + dt * a)
        if wp.static(has_hook):
            if factor > 0.0:
                hook_out[i] = fn(i, xi, sf, s2, nl, bd, rho0, factor)

    return compute_nonpressure_accel


@wp.func
def _no_hook(i: int, xi: wp.vec3, sf: wp.vec3, s2: float, nl: NeighborLists, bd: wp.int32, rho0: float, factor: float):
    return 0.0


@wp.kernel
def integrate(offset: int, chunk: int, a_nonp: wp.array(dtype=wp.vec3), a_p: wp.array(dtype=wp.vec3), dt: float,
              t: StepTally,
              # outputs
              x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), keep: wp.array(dtype=wp.int32),
              partial: wp.array2d(dtype=wp.float32)):
    """Symplectic Euler: v += dt a, x += dt v; then the step tally
    (:func:`~warp_pcisph.boundary.tally.tally_particle`)."""
    i = wp.tid() + offset
    vi = v[i] + dt * (a_nonp[i] + a_p[i])
    xi = x[i] + dt * vi
    v[i] = vi
    x[i] = xi
    tally_particle(i, chunk, xi, vi, t, keep, partial)


@wp.kernel
def pressure_field(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), p: wp.array(dtype=wp.float32),
                   nl: NeighborLists, planar: int,
                   # outputs
                   out: wp.array(dtype=wp.float32)):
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
    h = nl.h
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
