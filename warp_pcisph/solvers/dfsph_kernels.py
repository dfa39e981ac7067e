"""DFSPH's Warp kernels (:mod:`warp_pcisph.solvers.dfsph`): the factor, the pressure acceleration with the
prediction v*, x*, the pressure update of both solves and the warm start.

The kernels that see the boundary are made once per boundary model class (``functools.cache``), each a
module of its own, and call only the boundary interface's functions
(:class:`~warp_pcisph.boundary.base.Boundary`), so every boundary model works with DFSPH. Every kernel
follows :mod:`warp_pcisph.sph.launcher`'s (``offset``, ``chunk``, ...) convention; parameters after the
``# outputs`` comment are written.
"""
import functools
from types import SimpleNamespace

import numpy as np
import warp as wp

from ..sph.kernels import cubic_grad_w_np
from ..sph.neighbors import NeighborLists
from . import kernels as K
from .pcisph import prototype_neighbors

MODES = {"divergence": 0, "rate": 1, "summation": 2}
"""What the update kernel's error e_i is: Δt Dρ/Dt (divergence), ρ_i + Δt Dρ/Dt − ρ0 (the paper's predicted density)
or the density summed at x* minus ρ0."""
MIN_NEIGHBORS = {3: 20, 2: 7}
"""Fewest neighbours (fluid + boundary samples) of a particle the divergence solve corrects, by dimension."""


@functools.cache
def dfsph_kernels(boundary_cls) -> SimpleNamespace:
    """DFSPH's kernels for one boundary model class: ``factor``, ``accel`` and ``update`` (:func:`update_kernel`)."""
    Data = boundary_cls.Data
    gradients = boundary_cls.density_gradients
    b_pressure = boundary_cls.pressure_accel

    @wp.kernel(module="unique")
    def dfsph_factor(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), rho: wp.array(dtype=wp.float32),
                     nl: NeighborLists, bd: Data, mass: float, rho0: float, a_eps: float, min_neighbors: int,
                     # outputs
                     factor: wp.array(dtype=wp.float32), factor_div: wp.array(dtype=wp.float32)):
        """f_i = ρ_i² / A_i [m²] (0 where A_i <= ``a_eps``); ``factor_div`` is f_i, or 0 for a particle with
        fewer than ``min_neighbors`` neighbours."""
        i = wp.tid() + offset
        xi = x[i]
        sf = wp.vec3(0.0, 0.0, 0.0)
        s2 = float(0.0)
        slots = nl.fluid_slots
        for k in range(nl.fluid_count[i]):
            gw = (xi - x[nl.fluid[i * slots + k]]) * (nl.fluid_grad[i * slots + k] * mass)
            sf += gw
            s2 += wp.dot(gw, gw)
        db, gb = gradients(i, xi, rho0, nl, bd)
        a = wp.dot(sf + db, sf + gb) + s2
        f = float(0.0)
        if a > a_eps:
            f = rho[i] * rho[i] / a
        factor[i] = f
        if nl.fluid_count[i] + nl.boundary_count[i] < min_neighbors:
            f = 0.0
        factor_div[i] = f

    @wp.kernel(module="unique")
    def dfsph_accel(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                    rho: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32), pr2: wp.array(dtype=wp.float32),
                    a_base: wp.array(dtype=wp.vec3), nl: NeighborLists, bd: Data, mass: float, rho0: float, dt: float,
                    wall_increment: int,
                    # outputs
                    a_p: wp.array(dtype=wp.vec3), v_pred: wp.array(dtype=wp.vec3), x_pred: wp.array(dtype=wp.vec3)):
        """a_i = −Σ_j m (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij minus the boundary's push (with ``wall_increment`` != 0 less
        its push at p_i = 0); v*_i = v_i + Δt (``a_base`` + a_i), x*_i = x_i + Δt v*_i. ``pr2`` holds p/ρ²."""
        i = wp.tid() + offset
        xi = x[i]
        ri = rho[i]
        inv_ri2 = 1.0 / (ri * ri)
        pp = p[i]
        pi = pr2[i]
        a = wp.vec3(0.0, 0.0, 0.0)
        slots = nl.fluid_slots
        for k in range(nl.fluid_count[i]):
            j = nl.fluid[i * slots + k]
            a -= (xi - x[j]) * (nl.fluid_grad[i * slots + k] * mass * (pi + pr2[j]))
        a -= b_pressure(i, xi, pp, inv_ri2, rho0, nl, bd)
        if wall_increment != 0:
            a += b_pressure(i, xi, 0.0, inv_ri2, rho0, nl, bd)
        a_p[i] = a
        vp = v[i] + dt * (a_base[i] + a)
        v_pred[i] = vp
        x_pred[i] = xi + dt * vp

    return SimpleNamespace(factor=dfsph_factor, accel=dfsph_accel, update=update_kernel(boundary_cls))


@functools.cache
def update_kernel(boundary_cls) -> wp.Kernel:
    """The pressure update of both solves for one boundary model class."""
    Data = boundary_cls.Data
    b_rate = boundary_cls.density_rate
    density_at = K.boundary_kernels(boundary_cls).density_at

    @wp.kernel(module="unique")
    def dfsph_update(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), v_pred: wp.array(dtype=wp.vec3),
                     x_pred: wp.array(dtype=wp.vec3), rho: wp.array(dtype=wp.float32), nl: NeighborLists, bd: Data,
                     mass: float, rho0: float, dt: float, mode: int, factor: wp.array(dtype=wp.float32),
                     p_in: wp.array(dtype=wp.float32),
                     # outputs
                     p_out: wp.array(dtype=wp.float32), pr2: wp.array(dtype=wp.float32),
                     partial: wp.array2d(dtype=wp.float32)):
        """The error e_i of ``mode`` (:data:`MODES`) at the velocities v*; p_out = p_in + f_i max(e_i, 0)/Δt²;
        reduces the compression max(e_i/ρ0, 0) of the particles with f_i > 0; ``pr2`` = p_out/ρ²."""
        i = wp.tid() + offset
        xi = x[i]
        e = float(0.0)
        if mode == 2:  # the density at x* = x + Δt v*, the boundary at the step's end
            e = density_at(i, x_pred, nl, bd, mass, rho0) - rho0
        else:
            vi = v_pred[i]
            s = float(0.0)
            slots = nl.fluid_slots
            for k in range(nl.fluid_count[i]):
                j = nl.fluid[i * slots + k]
                s += wp.dot(vi - v_pred[j], xi - x[j]) * nl.fluid_grad[i * slots + k]
            e = dt * (mass * s + b_rate(i, xi, vi, rho0, nl, bd))
            if mode == 1:
                e += rho[i] - rho0
        f = factor[i]
        c = float(0.0)
        if f > 0.0:
            c = wp.max(e / rho0, 0.0)
        pn = p_in[i] + f * rho0 * c / (dt * dt)
        p_out[i] = pn
        pr2[i] = pn / (rho[i] * rho[i])
        wp.atomic_max(partial, chunk, K.ERR_MAX, c)
        wp.atomic_add(partial, chunk, K.ERR_SUM, c)

    return dfsph_update


def prototype_factor(spacing: float, h: float, mass: float, rest_density: float, dim: int = 3) -> float:
    """f = ρ0² / Σ_j |m ∇W_ij|² [m²] of a particle inside a full lattice of ``spacing`` (there Σ_j m ∇W_ij = 0)."""
    grads = mass * cubic_grad_w_np(prototype_neighbors(spacing, h, dim), h)
    return rest_density**2 / float(np.einsum("ij,ij->", grads, grads))


@wp.kernel
def warm_start(offset: int, chunk: int, stored: wp.array(dtype=wp.float32), scale: float, cap: float,
               factor: wp.array(dtype=wp.float32), rho: wp.array(dtype=wp.float32),
               # outputs
               p: wp.array(dtype=wp.float32), pr2: wp.array(dtype=wp.float32)):
    """p = min(``scale`` × the stored value, ``cap``) where the factor is > 0, else 0; ``pr2`` = p/ρ²."""
    i = wp.tid() + offset
    w = float(0.0)
    if factor[i] > 0.0:
        w = wp.min(scale * stored[i], cap)
    p[i] = w
    pr2[i] = w / (rho[i] * rho[i])


@wp.kernel
def add_scaled(offset: int, chunk: int, a: wp.array(dtype=wp.float32), b: wp.array(dtype=wp.float32), scale: float,
               # outputs
               out: wp.array(dtype=wp.float32)):
    """out = a + ``scale`` b."""
    i = wp.tid() + offset
    out[i] = a[i] + scale * b[i]
