"""The cohesion-and-curvature surface tension of N. Akinci, G. Akinci, M. Teschner, "Versatile surface
tension and adhesion for SPH fluids", ACM Trans. Graph. 32(6), 2013 (``surface_tension.model = "akinci2013"``).

For fluid neighbours j of i, with K_ij = 2 ρ0 / (ρ_i + ρ_j) (the symmetrisation that strengthens the
force where the surface's particles lack neighbours):

    a_i = −γ Σ_j K_ij ( m C(r_ij) x_ij / r_ij + (n_i − n_j) ),   n_i = h Σ_j (m/ρ_j) ∇W_ij,

C the paper's cohesion spline (32/(π h⁹)) ((h−r)³ r³ for h/2 < r ≤ h, 2 (h−r)³ r³ − h⁶/64 for
0 < r ≤ h/2). Both terms are antisymmetric in i and j, so the force conserves momentum.

γ from σ: the cohesion is a pair force, whose surface tension for a uniform liquid with a sharp
surface is the Kirkwood–Buff result (J. G. Kirkwood, F. P. Buff, J. Chem. Phys. 17, 1949) in its energy
form, σ = −(n0²/2) ∫∫ φ over pairs on either side of a plane, φ(r) = −∫_r^h f the pair potential of
the force f = γ m² C. With n0 m = ρ0 this is σ = γ ρ0² h^(d−1) λ_d (:func:`cohesion_lambda`,
λ_2 = 0.00391, λ_3 = 0.00298; in 3D this is Kirkwood & Buff's (π/8) ∫ r⁴ C dr), so
γ = σ / (ρ0² h^(d−1) λ_d). The curvature term is left out of this mapping. A pair cohesion also
holds an internal pressure in the liquid (the surface layer's net inward pull, of order 10 σ / h), so
the pressure inside a drop is that plus the Laplace pressure, not the Laplace pressure alone
(docs/theory.md, "Surface tension", measures both).
"""

import functools
import math

import numpy as np
import warp as wp

from ..sph.neighbors import NeighborLists

_trapezoid = getattr(np, "trapezoid", None) or np.trapz  # NumPy 2 renamed trapz; NumPy 1.x has only trapz


@functools.cache
def cohesion_lambda(dim: int) -> float:
    """λ_d of σ = γ ρ0² h^(d−1) λ_d for Akinci's cohesion spline with h = 1 (module doc) [1]."""
    r = np.linspace(0.0, 1.0, 4001)
    c = np.where(r > 0.5, (1 - r) ** 3 * r**3, 2 * (1 - r) ** 3 * r**3 - 1.0 / 64.0) * 32.0 / math.pi
    # φ(r) = −∫_r^1 C: cumulative from the outer end
    seg = 0.5 * (c[1:] + c[:-1]) * np.diff(r)
    phi = -np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
    zeta = r
    if dim == 3:  # Φ(ζ) = 2π ∫_ζ^1 φ(r) r dr
        g = phi * r
        cum = np.concatenate([np.cumsum((0.5 * (g[1:] + g[:-1]) * np.diff(r))[::-1])[::-1], [0.0]])
        big_phi = 2.0 * math.pi * cum
    else:  # Φ(ζ) = 2 ∫_0^∞ φ(sqrt(t² + ζ²)) dt
        t = np.linspace(0.0, 1.0, 2001)
        rr = np.sqrt(t[None, :] ** 2 + zeta[:, None] ** 2)
        vals = np.interp(rr, r, phi, right=0.0)
        big_phi = 2.0 * _trapezoid(vals, t, axis=1)
    return float(-0.5 * _trapezoid(zeta * big_phi, zeta))


def gamma_from_sigma(sigma: float, rest_density: float, h: float, dim: int) -> float:
    """Akinci's γ for a surface tension σ [N/m] (module doc): σ / (ρ0² h^(d−1) λ_d)."""
    return sigma / (rest_density**2 * h ** (dim - 1) * cohesion_lambda(dim))


@wp.kernel
def akinci_normals(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), rho: wp.array(dtype=wp.float32),
                   nl: NeighborLists, mass: float,
                   # outputs
                   normal: wp.array(dtype=wp.vec4)):
    """(n_i, ρ_i) with n_i = h Σ_j (m/ρ_j) ∇W_ij [1] (ρ_i [kg/m^3] beside it: the force pass reads one vector per
    neighbour)."""
    i = wp.tid() + offset
    xi = x[i]
    n = wp.vec3(0.0, 0.0, 0.0)
    slots = nl.fluid_slots
    for k in range(nl.fluid_count[i]):
        j = nl.fluid[i * slots + k]
        n += (xi - x[j]) * (nl.fluid_grad[i * slots + k] / rho[j])
    n = n * (mass * nl.h)
    normal[i] = wp.vec4(n[0], n[1], n[2], rho[i])


@wp.kernel
def akinci_force(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), normal: wp.array(dtype=wp.vec4),
                 nl: NeighborLists, mass: float, rho0: float, gamma: float, dt: float,
                 # outputs
                 a_nonp: wp.array(dtype=wp.vec3), x_pred: wp.array(dtype=wp.vec3)):
    """a_i = −γ Σ_j K_ij (m C(r) x_ij / r + n_i − n_j) (module doc); added to a_nonp, dt² a_i to x_pred.

    C(r) is the cohesion spline of the module doc, its constants hoisted out of the loop."""
    i = wp.tid() + offset
    xi = x[i]
    pi = normal[i]
    ni = wp.vec3(pi[0], pi[1], pi[2])
    h = nl.h
    h3 = h * h * h
    half_h = 0.5 * h
    tail = h3 * h3 / 64.0
    m_norm = mass * 32.0 / (3.14159265358979 * h3 * h3 * h3)
    a = wp.vec3(0.0, 0.0, 0.0)
    slots = nl.fluid_slots
    for k in range(nl.fluid_count[i]):
        j = nl.fluid[i * slots + k]
        d = xi - x[j]
        r = wp.length(d)
        pj = normal[j]
        term = ni - wp.vec3(pj[0], pj[1], pj[2])
        if r > 1.0e-9 * h and r <= h:
            w = h - r
            c = w * w * w * r * r * r
            if r <= half_h:
                c = 2.0 * c - tail
            term += d * (m_norm * c / r)
        a -= term * (2.0 * rho0 / (pi[3] + pj[3]))
    a = a * gamma
    a_nonp[i] = a_nonp[i] + a
    x_pred[i] = x_pred[i] + a * (dt * dt)
