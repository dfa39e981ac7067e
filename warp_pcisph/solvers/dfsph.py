"""DFSPH: Divergence-Free SPH.

J. Bender, D. Koschier, "Divergence-Free Smoothed Particle Hydrodynamics", SCA 2015, and
"Divergence-Free SPH for Incompressible and Viscous Fluids", IEEE TVCG 23(3), 2017
(Algorithms 1-3). Per step, after the one neighbour search: the density ρ_i and the factor
α_i; the divergence-free solve, which makes Dρ/Dt = 0 and changes v; the non-pressure
accelerations; the constant-density solve, which makes the predicted density
ρ*_i = ρ_i + Δt Dρ_i/Dt equal to ρ0; then x += Δt v. Both solves are Jacobi iterations with
the exact diagonal (the factor), warm-started from the previous step.

Written with pressures instead of the paper's stiffness κ_i = p_i / ρ_i, so that the force is
the library's pressure force a_i = −Σ_j m (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij minus the boundary's
(:class:`~warp_pcisph.boundary.base.Boundary`), and the density solve's pressure is the
physical one (``state.p``, exported in frames). A pressure change δp_i changes the predicted
density by −Δt² δp_i A_i / ρ_i² with A_i = (Σ_j m ∇W_ij + D_b)·(Σ_j m ∇W_ij + G_b) + Σ_j |m ∇W_ij|²
and the boundary's (D_b, G_b) (``density_gradients``); so each iteration sets
p_i ← p_i + f_i max(e_i, 0) / Δt² with the factor f_i = ρ_i² / A_i [m²] (the paper's α_i ρ_i)
and the error e_i: ρ*_i − ρ0 for the density solve, Δt Dρ_i/Dt for the divergence solve.
As in SPlisHSPlasH, an iteration only adds pressure where the fluid is compressed: with the exact
diagonal, an update that also took pressure back (a projected Jacobi iteration) oscillated with
period 2 and grew (measured: a 0.4 m tank at Δt = 5 ms reached 10^13 Pa at the fourth step);
the warm start's fraction below 1 is what lets a pressure fall from one step to the next.
Dρ_i/Dt = m Σ_j (v_i − v_j)·∇W_ij plus the boundary's ``density_rate``, with the
velocities that the current pressures give.

As in SPlisHSPlasH (``TimeStepDFSPH``): the divergence solve leaves particles with fewer than
20 neighbours (7 in 2D; fluid and boundary samples) alone; its error is the mean of
Δt max(Dρ/Dt, 0)/ρ0 over the particles; each warm start is a fraction of the previous step's
pressure, stored independently of Δt (the density solve's p [Pa], the divergence solve's
p^v Δt [Pa s]). The boundary's pressure term in the divergence solve is its push at p^v minus
its push at zero pressure (a hydrostatic wall pressure pushes at zero fluid pressure; the
divergence solve's pressure is a correction, not a pressure that a wall holds).
"""
import dataclasses
import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace

import warp as wp

from ..errors import InputError
from ..sph.launcher import Launcher
from ..sph.neighbors import NeighborLists
from ..sph.state import Field
from ..util import inputs
from . import kernels as K
from .base import SolverBase
from .pcisph import scale_pressure

ERROR_NORMS = ("max", "mean")
PREDICTIONS = ("rate", "summation")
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
                    rho: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32), a_base: wp.array(dtype=wp.vec3),
                    nl: NeighborLists, bd: Data, mass: float, rho0: float, dt: float, wall_increment: int,
                    # outputs
                    a_p: wp.array(dtype=wp.vec3), v_pred: wp.array(dtype=wp.vec3), x_pred: wp.array(dtype=wp.vec3)):
        """a_i = −Σ_j m (p_i/ρ_i² + p_j/ρ_j²) ∇W_ij minus the boundary's push (with ``wall_increment`` != 0 less
        its push at p_i = 0); v*_i = v_i + Δt (``a_base`` + a_i), x*_i = x_i + Δt v*_i."""
        i = wp.tid() + offset
        xi = x[i]
        ri = rho[i]
        inv_ri2 = 1.0 / (ri * ri)
        pp = p[i]
        pi = pp * inv_ri2
        a = wp.vec3(0.0, 0.0, 0.0)
        slots = nl.fluid_slots
        for k in range(nl.fluid_count[i]):
            j = nl.fluid[i * slots + k]
            rj = rho[j]
            a -= (xi - x[j]) * (nl.fluid_grad[i * slots + k] * mass * (pi + p[j] / (rj * rj)))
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
                     p_out: wp.array(dtype=wp.float32), partial: wp.array2d(dtype=wp.float32)):
        """The error e_i of ``mode`` (:data:`MODES`) at the velocities v*; p_out = p_in + f_i max(e_i, 0)/Δt²;
        reduces the compression max(e_i/ρ0, 0) of the particles with f_i > 0."""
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
        p_out[i] = p_in[i] + f * rho0 * c / (dt * dt)
        wp.atomic_max(partial, chunk, K.ERR_MAX, c)
        wp.atomic_add(partial, chunk, K.ERR_SUM, c)

    return dfsph_update


@wp.kernel
def warm_start(offset: int, chunk: int, stored: wp.array(dtype=wp.float32), scale: float,
               factor: wp.array(dtype=wp.float32),
               # outputs
               p: wp.array(dtype=wp.float32)):
    """p = ``scale`` × the stored value where the factor is > 0, else 0."""
    i = wp.tid() + offset
    w = float(0.0)
    if factor[i] > 0.0:
        w = scale * stored[i]
    p[i] = w


class SolverDFSPH(SolverBase):
    """DFSPH pressure solver (see the module doc).

    Args:
        model: the built :class:`~warp_pcisph.sim.model.Model`.
        boundary: the scene's :class:`~warp_pcisph.boundary.base.Boundary`.
        launcher: chunked launcher.
        config: thresholds, iteration bounds and warm starts (:class:`SolverDFSPH.Config`).
        pressure_factor: ``time.pressure_factor`` (DFSPH has no pressure bound on the step; unused).

    Attributes:
        factor: f_i = ρ_i² / A_i of the step's positions [m²] (the paper's α_i ρ_i).
        factor_div: f_i, or 0 where the divergence solve leaves the particle alone.
        divergence_iterations: iterations of the last divergence solve.
        divergence_unconverged: divergence solves that stopped at their iteration cap.
    """

    name = "dfsph"
    state_fields = (Field("p_div", "float32", "the divergence solve's pressure times its step, p^v Δt [Pa s] "
                          "(its warm start)"),)
    bound_field = "dfsph"
    bound_text = "the solver's pressure bound (none for DFSPH)"

    @dataclass
    class Config:
        """Options of the DFSPH pressure solver (``Scene.dfsph``)."""

        eta: float = 0.01
        """Density error threshold of the constant-density solve: it stops once the predicted
        compression (ρ*−ρ0)/ρ0 is <= η [1] (SPlisHSPlasH: ``maxError``, in percent)."""
        error: str = "max"
        """Which compression is held below η: ``"max"`` over the particles or ``"mean"`` (SPlisHSPlasH's)."""
        min_iterations: int = 2
        """Constant-density iterations run even when the error is already below η (SPlisHSPlasH: 2)."""
        max_iterations: int = 100
        """Constant-density iteration cap; a step that reaches it is counted and reported as unconverged."""
        prediction: str = "summation"
        """The constant-density solve's predicted density: ``"summation"``, the density summed at
        x* = x + Δt v* over the step's lists with the boundary at the step's end (as PCISPH predicts it), or
        ``"rate"``, the paper's (and SPlisHSPlasH's) linear ρ_i + Δt Dρ_i/Dt. Measured on the dam break at
        0.04 m (0.5 s, CFL 0.4): the largest true compression at the next step's start was 1.10 % with
        ``"summation"`` and 11.6 % with ``"rate"`` (3.3 % at CFL 0.2), where the front hits the far wall
        and the linear prediction reported 0.7-0.9 %."""
        divergence: bool = True
        """Run the divergence-free solve (SPlisHSPlasH: ``enableDivergenceSolver``)."""
        eta_divergence: float = 0.001
        """Divergence error threshold: the mean of Δt max(Dρ/Dt, 0)/ρ0 over the particles [1]
        (SPlisHSPlasH: ``maxErrorV`` = 0.1 %)."""
        min_iterations_divergence: int = 1
        """Divergence iterations run even when the error is already below ``eta_divergence``."""
        max_iterations_divergence: int = 100
        """Divergence iteration cap (a solve that reaches it is counted in ``divergence_unconverged``)."""
        warm_start: float = 0.5
        """The constant-density solve starts from this fraction of the previous step's pressure [1]
        (SPlisHSPlasH: 0.5; 0: from p = 0)."""
        warm_start_divergence: float = 0.5
        """The divergence solve starts from this fraction of the previous step's p^v Δt, over Δt [1]
        (SPlisHSPlasH: 0.5)."""

        def validate(self) -> None:
            """Raise :class:`InputError` naming the first bad field (prefixed ``dfsph.``)."""
            for name in ("eta", "eta_divergence"):
                value = inputs.positive(f"dfsph.{name}", getattr(self, name))
                if value >= 1.0:
                    raise InputError(f"dfsph.{name}: must be < 1 (a fraction, 0.01 = 1 %), got {value!r}")
            inputs.choice("dfsph.error", self.error, ERROR_NORMS)
            inputs.choice("dfsph.prediction", self.prediction, PREDICTIONS)
            for suffix, low in (("", 1), ("_divergence", 0)):
                lo, hi = f"min_iterations{suffix}", f"max_iterations{suffix}"
                first = inputs.integer(f"dfsph.{lo}", getattr(self, lo), minimum=low)
                cap = getattr(self, hi)
                if isinstance(cap, bool) or not isinstance(cap, int) or cap < max(first, 1):
                    raise InputError(f"dfsph.{hi}: must be an integer >= max(dfsph.{lo}, 1), got {cap!r}")
            if not isinstance(self.divergence, bool):
                raise InputError(f"dfsph.divergence: expected True or False, got {self.divergence!r}")
            for name in ("warm_start", "warm_start_divergence"):
                w = inputs.finite(f"dfsph.{name}", getattr(self, name))
                if not 0.0 <= w < 1.0:  # at 1 a pressure could never fall (the iterations only add to it)
                    raise InputError(f"dfsph.{name}: must be in [0, 1), got {w!r}")

    def __init__(self, model, boundary, launcher: Launcher, config: "SolverDFSPH.Config | None" = None,
                 pressure_factor: float = 1.0):
        super().__init__(model, boundary, launcher, pressure_factor)
        self.config = config or SolverDFSPH.Config()
        d, n = model.device, model.capacity
        self.k = dfsph_kernels(type(boundary))
        self.factor = wp.zeros(n, dtype=wp.float32, device=d)
        self.factor_div = wp.zeros(n, dtype=wp.float32, device=d)
        self.v_pred = wp.zeros(n, dtype=wp.vec3, device=d)
        self._no_accel = wp.zeros(n, dtype=wp.vec3, device=d)
        self._p_alt = wp.zeros(n, dtype=wp.float32, device=d)
        self._p_prev = wp.zeros(n, dtype=wp.float32, device=d)
        self._pv = wp.zeros(n, dtype=wp.float32, device=d)
        self._pv_alt = wp.zeros(n, dtype=wp.float32, device=d)
        self._prev_version = -1
        self._div_version = -1
        self._a_eps = 1e-6 * (model.rest_density / model.h) ** 2
        self.divergence_iterations = 0
        self.divergence_unconverged = 0
        # the artificial viscosity's speed of sound: PCISPH's rule, 10 sqrt(2 g H0), so both methods model one fluid
        self._set_sound_speed(10.0 * math.sqrt(2.0 * self.gravity_norm * model.initial_height))

    def _after_density(self, state) -> None:
        """The factors of the new positions."""
        m = self.model
        self.launcher.launch(self.k.factor, state.particle_count,
                             [state.x, state.rho, self.neighbors.lists, self.boundary.data, m.mass, m.rest_density,
                              self._a_eps, MIN_NEIGHBORS[m.dim], self.factor, self.factor_div])

    def _accel(self, state, p, a_base, dt: float, wall_increment: int) -> None:
        m = self.model
        self.launcher.launch(self.k.accel, state.particle_count,
                             [state.x, state.v, state.rho, p, a_base, self.neighbors.lists, self.boundary.data, m.mass,
                              m.rest_density, dt, wall_increment, self.a_p, self.v_pred, self.x_pred])

    def _iterate(self, state, dt: float, p, p_alt, factor, a_base, mode: str, limits) -> tuple:
        """Jacobi iterations from the pressure in ``p`` until the error is within ``limits`` = (η, norm, min, max).

        Returns (iterations, converged, max error, mean error, the final pressure's array); :attr:`a_p` and
        :attr:`v_pred` hold what the final pressure gives.
        """
        m = self.model
        eta, norm, first, cap = limits
        increment = 1 if mode == "divergence" else 0
        self._accel(state, p, a_base, dt, increment)
        p_in, p_out = p, p_alt
        iterations = 0
        while True:
            self.err_partial.zero_()
            self.launcher.launch(self.k.update, state.particle_count,
                                 [state.x, self.v_pred, self.x_pred, state.rho, self.neighbors.lists,
                                  self.boundary.data, m.mass, m.rest_density, dt, MODES[mode], factor, p_in, p_out,
                                  self.err_partial])
            err_max, err_mean = self._read_errors(state.particle_count)
            self._accel(state, p_out, a_base, dt, increment)
            iterations += 1
            p_in, p_out = p_out, p_in
            converged = iterations >= first and (err_max if norm == "max" else err_mean) <= eta
            if converged or iterations >= cap:
                return iterations, converged, err_max, err_mean, p_in

    def _divergence_solve(self, state, dt: float) -> None:
        """Make Dρ/Dt = 0 at the start of the step: v += Δt a(p^v); p^v Δt into ``state.p_div``."""
        c = self.config
        n = state.particle_count
        self.divergence_iterations = 0
        if not c.divergence or n == 0:
            return
        self.launcher.launch(warm_start, n, [state.p_div, c.warm_start_divergence / dt, self.factor_div, self._pv])
        limits = (c.eta_divergence, "mean", c.min_iterations_divergence, c.max_iterations_divergence)
        iterations, converged, _, _, final = self._iterate(state, dt, self._pv, self._pv_alt, self.factor_div,
                                                           self._no_accel, "divergence", limits)
        self.divergence_iterations = iterations
        self.divergence_unconverged += 0 if converged else 1
        wp.copy(state.v, self.v_pred, count=n)
        self.launcher.launch(scale_pressure, n, [final, dt, state.p_div])

    def _nonpressure(self, state, dt: float) -> None:
        """The divergence solve once per step (a halved retry keeps its velocities), then the non-pressure pass."""
        if self._div_version != state.version:
            self._divergence_solve(state, dt)
            self._div_version = state.version
        super()._nonpressure(state, dt)

    def _pressure_solve(self, state, dt: float):
        c = self.config
        if self._prev_version != state.version:  # a new step (a halved retry restarts from the same pressure)
            wp.copy(self._p_prev, state.p)
            self._prev_version = state.version
        self.launcher.launch(warm_start, state.particle_count, [self._p_prev, c.warm_start, self.factor, state.p])
        limits = (c.eta, c.error, c.min_iterations, c.max_iterations)
        iterations, converged, err_max, err_mean, final = self._iterate(state, dt, state.p, self._p_alt, self.factor,
                                                                        self.a_nonp, c.prediction, limits)
        if final is not state.p:
            wp.copy(state.p, final)
        return iterations, converged, err_max, err_mean

    def step(self, state, control, dt: float, reorder: bool = False, retries: int = 0):
        """:meth:`SolverBase.step <warp_pcisph.solvers.base.SolverBase.step>`, with the divergence iterations."""
        stats = super().step(state, control, dt, reorder=reorder, retries=retries)
        return dataclasses.replace(stats, divergence_iterations=self.divergence_iterations)

    unconverged_limit = (10.0, 0.05)
    """An unconverged step whose compression (by the stopping norm) exceeds max(10 η, 5 %) ends the run."""

    def step_problem(self, stats) -> str | None:
        """A converged step above η, or an unconverged one above :attr:`unconverged_limit` (by the stopping norm)."""
        c = self.config
        err = stats.density_error_mean if c.error == "mean" else stats.density_error_max
        factor, floor = self.unconverged_limit
        limit = c.eta * (1.0 + 1e-6) if stats.converged else max(factor * c.eta, floor)
        if err <= limit:
            return None
        what = "converged step" if stats.converged else f"unconverged step ({stats.iterations} iterations)"
        return f"a {what} reports compression {err * 100:.3g} % ({c.error}) above {limit * 100:.3g} % (dfsph.eta)"
