"""The implicit boundary: walls and obstacles as exact kernel integrals over the solid, no boundary particles.

The founding report's "better neighbour approximation instead of virtual boundary particles", after
the density maps of Koschier & Bender (SCA 2017) and the volume maps of Bender, Kugelstadt, Weiler &
Koschier (IEEE TVCG 26(7), 2020): a solid's share of fluid particle i's density is ρ0 c Λ(x_i),

    Λ(x) = ∫_solid W_w(|x − y|) dy,

the fluid mass the solid would hold within the wall kernel's support, and its pressure acts along ∇Λ.
W_w is the fluid's cubic spline with a support h_w of its own; the scale c, h_w and how far the
integration surface lies behind each face (δ) are fitted in code to a lattice filling a box tank
(:func:`~warp_pcisph.boundary.implicit_tables.wall_constants`: the first layer's density and density
gradient and a corner's density; 3D δ = 0.019 s, c = 1.067, h_w = 1.71 s). For boxes (the tank, static
and moving obstacle boxes) Λ, ∇Λ and the moments below are exact integrals read from orthant tables
independent of the geometry (:mod:`warp_pcisph.boundary.implicit_tables`,
:mod:`warp_pcisph.boundary.implicit_funcs`): edges, corners and plates need no corner factors. Static meshes
are read from their density map (:mod:`warp_pcisph.boundary.maps`), δ off the surface along ∇Φ.

The :class:`~warp_pcisph.boundary.base.Boundary` functions for fluid particle i:

- density: ρ0 c Σ_bodies Λ(x_i) with each moving body at the step's end pose (the density that PCISPH
  predicts sees the boundary where the step leaves it);
- density gradients: (ρ0 c ∇Λ, γ ρ0 c ∇Λ) at the step's start positions and poses, fixed for the step
  (computed once per step with the density, :meth:`ImplicitBoundary.add_density`), so that the per-particle
  diagonal A_ii of PCISPH includes the wall;
- pressure: (ρ0 c/ρ_i²) (γ p_i ∇Λ + ½ γ_h ρ0 Q), the continuum form of the particle model's
  ρ0 Σ_b ψ_b ((p_i + p_b)/2) ∇W_ib with the hydrostatic boundary pressure p_b = p_i + ρ0 g·(y − x_i)
  (Adami, Hu & Adams 2012): Q = ∫_solid g·(y − x) ∇_x W_w dy, for static bodies; a body that Q would pull
  the particle toward (a lid above it, where the particle model's p_b >= 0 clamps) gets none, as do all
  with ``Scene.boundary.pressure = "mirror"`` or gravity off an axis. γ = 2 (the missing neighbours'
  symmetric term at p_j = p_i, once the gradient matches) and γ_h (3D 2.47) make the first layer balance
  uniform pressure and, on a floor, feel the bulk's hydrostatic gradient;
- friction: a moving body's (and with ``Scene.boundary.slip = "no-slip"`` every wall's) viscosity
  2 ν_w (v_i − v_b(x_i)) c ∫_solid (x − y)·∇W_w / (|x − y|² + 0.01 h_w²) dy, Morris et al. (1997) with the
  solid as the neighbour, ν_w = ν + α c_s h / 10 (the artificial viscosity's equivalent, Monaghan 2005).

No particle is moved inside the pressure iteration: after the integration a centre that ended beyond a
surface, or whose step's path crossed a solid, is put back on the surface and its velocity into it removed
(:meth:`ImplicitBoundary.after_integrate`), and counted (:meth:`ImplicitBoundary.projections`).
"""

import numpy as np
import warp as wp

from ..errors import InputError
from ..sph.neighbors import NeighborLists
from .base import Boundary
from .implicit_funcs import (ImplicitData, body_lambda, body_moment, body_viscous, box_push, mesh_lambda,
                             mesh_moment, mesh_push)
from .implicit_setup import integration_boxes, mesh_map, mesh_soup, no_mesh
from .implicit_tables import orthant_tables, wall_constants
from ..geometry.motion import pose, transform
from .moving import moving_bodies, moving_tally, world_to_body


@wp.func
def implicit_density(i: int, xi: wp.vec3, rho0: float, nl: NeighborLists, bd: ImplicitData):
    """ρ0 Σ_b Λ_b(x_i) with the bodies at the step's end pose [kg/m^3]."""
    s = float(0.0)
    for b in range(bd.kind.shape[0]):
        s += body_lambda(bd, b, wp.transform_point(bd.xf1[b], xi))[0]
    if bd.has_mesh != 0:
        s += mesh_lambda(bd, xi)[0]
    return rho0 * bd.scale * s


@wp.func
def implicit_density_gradients(i: int, xi: wp.vec3, rho0: float, nl: NeighborLists, bd: ImplicitData):
    """(ρ0 ∇Λ, γ ρ0 ∇Λ) at the step's start [kg/m^4] (the step's cached value)."""
    g = bd.grad[i]
    return g, g * bd.gain


@wp.func
def implicit_pressure_accel(i: int, xi: wp.vec3, pp: float, inv_ri2: float, rho0: float, nl: NeighborLists,
                            bd: ImplicitData):
    """(1/ρ_i²) (γ p_i ρ0 ∇Λ + ½ ρ0 (γ_h ρ0 Q)) [m/s^2]; the solver subtracts it."""
    return (bd.grad[i] * (bd.gain * pp) + bd.moment[i] * (0.5 * rho0)) * inv_ri2


@wp.func
def _body_velocity(bd: ImplicitData, b: int, x: wp.vec3):
    """Velocity of body ``b``'s material point at ``x`` over the step [m/s] (zero for a static body)."""
    if bd.dynamic[b] == 0:
        return wp.vec3(0.0, 0.0, 0.0)
    x1 = wp.transform_point(bd.fwd1[b], wp.transform_point(bd.xf0[b], x))
    return (x1 - x) * bd.inv_dt


@wp.func
def implicit_friction(i: int, xi: wp.vec3, vi: wp.vec3, nu: float, alpha_ch: float, eps: float, nl: NeighborLists,
                      bd: ImplicitData):
    """2 ν_w Σ_b (v_i − v_b) ∫_b (x − y)·∇W/(|x − y|² + ε) over moving bodies (every body with no-slip) [m/s^2]."""
    a = wp.vec3(0.0, 0.0, 0.0)
    nu_w = nu + 0.1 * alpha_ch
    for b in range(bd.kind.shape[0]):
        if bd.dynamic[b] != 0 or bd.slip != 0:
            v = body_viscous(bd, b, wp.transform_point(bd.xf0[b], xi)) * bd.scale
            if v != 0.0:
                a += (vi - _body_velocity(bd, b, xi)) * (2.0 * nu_w * v)
    return a


@wp.func
def pushing(q: wp.vec3, grad: wp.vec3):
    """A body's hydrostatic moment ``q``, or zero where it would pull the particle toward the body (``grad`` = ∇Λ
    points into it): the raised pressure below a particle pushes it up, and a body above it (a lid) gets the mirrored
    pressure instead, as the particle model's p_b >= 0 gives there."""
    if wp.dot(q, grad) >= -0.05 * wp.length(q) * wp.length(grad):
        return q
    return wp.vec3(0.0, 0.0, 0.0)


@wp.func
def implicit_density_rate(i: int, xi: wp.vec3, vi: wp.vec3, rho0: float, nl: NeighborLists, bd: ImplicitData):
    """The walls' part of Dρ_i/Dt, ρ0 c Σ_b (v_i − v_b)·∇Λ_b [kg/m^3/s] (the step's ∇Λ; v_b of moving bodies)."""
    s = wp.dot(vi, bd.grad[i])
    for b in range(bd.kind.shape[0]):
        if bd.dynamic[b] != 0:
            xf = bd.xf0[b]
            r = body_lambda(bd, b, wp.transform_point(xf, xi))
            if r[0] != 0.0:
                g = wp.quat_rotate_inv(wp.transform_get_rotation(xf), wp.vec3(r[1], r[2], r[3]))
                s -= wp.dot(_body_velocity(bd, b, xi), g) * (rho0 * bd.scale)
    return s


@wp.kernel
def implicit_start(offset: int, chunk: int, x: wp.array(dtype=wp.vec3), rho0: float, bd: ImplicitData,
                   # outputs
                   rho: wp.array(dtype=wp.float32), grad: wp.array(dtype=wp.vec3), moment: wp.array(dtype=wp.vec3)):
    """At the step's start: ρ_i += ρ0 Σ Λ, and the step's ρ0 ∇Λ and ρ0 Q (world frame) per particle."""
    i = wp.tid() + offset
    xi = x[i]
    lam = float(0.0)
    g = wp.vec3(0.0, 0.0, 0.0)
    q = wp.vec3(0.0, 0.0, 0.0)
    for b in range(bd.kind.shape[0]):
        xf = bd.xf0[b]
        y = wp.transform_point(xf, xi)
        r = body_lambda(bd, b, y)
        if r[0] != 0.0:
            lam += r[0]
            gb = wp.vec3(r[1], r[2], r[3])
            g += wp.quat_rotate_inv(wp.transform_get_rotation(xf), gb)
            if bd.hydro != 0 and bd.dynamic[b] == 0:
                q += pushing(body_moment(bd, b, y), gb)
    if bd.has_mesh != 0:
        r = mesh_lambda(bd, xi)
        lam += r[0]
        gb = wp.vec3(r[1], r[2], r[3])
        g += gb
        if bd.hydro != 0:
            q += pushing(mesh_moment(bd, xi), gb)
    c = rho0 * bd.scale
    rho[i] = rho[i] + c * lam
    grad[i] = g * c
    moment[i] = q * (c * bd.gmag * bd.gain_h)


@wp.kernel
def implicit_project(offset: int, chunk: int, bd: ImplicitData, dt: float,
                     # outputs
                     x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    """After the integration: a centre that ended beyond a surface or whose step's path crossed one (at the step's
    end pose) goes back onto it, its velocity into the surface (relative to the body) is removed, and
    ``bd.projected`` counts it. The step's start is x − Δt v (symplectic Euler)."""
    i = wp.tid() + offset
    xi = x[i]
    x0 = xi - v[i] * dt
    for b in range(bd.kind.shape[0]):
        xf = bd.xf1[b]
        y = wp.transform_point(xf, xi)
        y1 = box_push(bd, b, wp.transform_point(xf, x0), y)
        d = y1 - y
        if wp.dot(d, d) > 0.0:
            back = wp.transform_inverse(xf)
            x1 = wp.transform_point(back, y1)
            n = wp.normalize(x1 - xi)
            vb = _body_velocity(bd, b, xi)
            u = wp.dot(v[i] - vb, n)
            if u < 0.0:
                v[i] = v[i] - n * u
            xi = x1
            x[i] = x1
            wp.atomic_add(bd.projected, 0, 1)
    if bd.has_mesh != 0:
        x1 = mesh_push(bd, x0, xi)
        d = x1 - xi
        if wp.dot(d, d) > 0.0:
            n = wp.normalize(d)
            u = wp.dot(v[i], n)
            if u < 0.0:
                v[i] = v[i] - n * u
            x[i] = x1
            wp.atomic_add(bd.projected, 0, 1)


class ImplicitBoundary(Boundary):
    """Walls and obstacles as exact kernel integrals over the solid (see the module doc).

    The tank is a container box; each obstacle box is a solid body, static or moving (its integrals in the body
    frame: the scene's frame at t = 0, placed by its motion). Static meshes, one container or obstacles in a box
    tank, act through one density map (:mod:`warp_pcisph.boundary.maps`); moving meshes, or a container mesh with
    obstacle meshes, are refused with :class:`~warp_pcisph.errors.InputError` at build.

    Attributes:
        bodies: the moving obstacles (:class:`~warp_pcisph.boundary.moving.MovingBody`).
    """

    name = "implicit"
    Data = ImplicitData
    density = implicit_density
    density_gradients = implicit_density_gradients
    pressure_accel = implicit_pressure_accel
    friction = implicit_friction
    density_rate = implicit_density_rate
    supports_moving = True
    has_samples = False

    def __init__(self, model, scene):
        m, dev, s, dim = model, model.device, model.spacing, model.dim
        motions = getattr(scene, "motions", {})
        moving_meshes = [k for k in range(len(m.obstacle_meshes)) if f"obstacle_meshes[{k}]" in motions]
        if moving_meshes or (m.obstacle_meshes and m.container_mesh is not None):
            raise InputError("boundary.model: 'implicit' supports static meshes, either one container or obstacles "
                             "in a box tank; the scene has " + ("moving meshes" if moving_meshes else "both")
                             + " (use boundary.model = 'particles')")
        bodies = moving_bodies(scene, s, dim, m.meshes, 0)
        super().__init__(model, scene, moving_tally(bodies, [], dev))
        self.bodies = bodies
        self.constants = wall = wall_constants(s, m.h, dim)
        """The wall's constants (:class:`~warp_pcisph.boundary.implicit_tables.WallConstants`)."""
        g = np.asarray(m.gravity, float)
        axis = int(np.argmax(np.abs(g)))
        on_axis = m.gravity_norm > 0 and np.count_nonzero(g) == 1
        tabs = orthant_tables(wall.support, dim, axis)
        shape = tabs["G"].shape[:dim] + ((1,) if dim == 2 else ())
        shape_m = tabs["T"].shape[:dim] + ((1,) if dim == 2 else ())
        boxes = [(m.tank, 0, -1)] if m.container_mesh is None else []
        boxes += [(ob, 1, k) for k, ob in enumerate(m.obstacles)]
        moving = {b.field: j for j, b in enumerate(bodies)}
        self._moving_index = [moving.get(f"obstacles[{k}]", -1) if k >= 0 else -1 for _, _, k in boxes]
        lo, hi = integration_boxes([(b.lo, b.hi, kind) for b, kind, _ in boxes], wall.offset, dim)
        d = ImplicitData()
        d.G = wp.array(tabs["G"].reshape(shape + (4,)), dtype=wp.vec4, device=dev)
        line = tabs["G"][(slice(None),) + (0,) * (dim - 1)][:, :2]
        d.line = wp.array(np.ascontiguousarray(line, np.float32), dtype=wp.vec2, device=dev)
        d.M = wp.array(np.concatenate([tabs["T"], tabs["V"][..., None]], axis=-1).reshape(shape_m + (4,)),
                       dtype=wp.vec4, device=dev)
        d.h, d.planar = float(wall.support), int(dim == 2)
        d.n, d.nm = int(tabs["G"].shape[0]), int(tabs["T"].shape[0])
        vec = lambda a: wp.array(np.asarray(a, np.float32), dtype=wp.vec3, device=dev)  # noqa: E731
        d.box_lo, d.box_hi = vec(lo), vec(hi)
        d.face_lo = vec([b.lo for b, _, _ in boxes])
        d.face_hi = vec([b.hi for b, _, _ in boxes])
        d.kind = wp.array(np.array([k for _, k, _ in boxes], np.int32), dtype=wp.int32, device=dev)
        d.dynamic = wp.array(np.array([int(j >= 0) for j in self._moving_index], np.int32), dtype=wp.int32,
                             device=dev)
        ident = [wp.transform_identity()] * len(boxes)
        d.xf0 = wp.array(ident, dtype=wp.transform, device=dev)
        d.xf1 = wp.array(ident, dtype=wp.transform, device=dev)
        d.fwd1 = wp.array(ident, dtype=wp.transform, device=dev)
        d.inv_dt = 0.0
        d.scale, d.gain, d.gain_h = float(wall.scale), float(wall.gain), float(wall.gain_h)
        d.hydro = int(on_axis and scene.boundary.pressure == "hydrostatic")
        d.gaxis, d.gsign, d.gmag = axis, float(np.sign(g[axis]) or -1.0), float(m.gravity_norm)
        d.slip = int(getattr(scene.boundary, "slip", "free") == "no-slip")
        self.mesh_map = mesh_map(m, wall.support, dev, g / m.gravity_norm if d.hydro else None)
        """The static meshes' :class:`~warp_pcisph.boundary.map_host.DensityMap` (``None`` without meshes)."""
        d.mesh = self.mesh_map.data if self.mesh_map is not None else no_mesh(dev)
        d.has_mesh, d.mesh_offset = int(self.mesh_map is not None), float(wall.offset)
        self._wp_mesh = mesh_soup(m, dev)
        d.mesh_id = self._wp_mesh.id if self._wp_mesh is not None else wp.uint64(0)
        d.mesh_container, d.mesh_near = int(m.container_mesh is not None), 0.5 * s
        d.grad = wp.zeros(m.capacity, dtype=wp.vec3, device=dev)
        d.moment = wp.zeros(m.capacity, dtype=wp.vec3, device=dev)
        d.projected = wp.zeros(1, dtype=wp.int32, device=dev)
        self.data = d
        n = len(boxes)
        self._stage = [np.array([np.array(wp.transform_identity(), np.float32)] * n) for _ in range(3)]
        self._moving_rows = np.array([k for k, j in enumerate(self._moving_index) if j >= 0], np.int64)
        self._stage_tally = np.zeros((len(self._moving_rows), 7), np.float32)
        self._time_end = 0.0

    # -- per step ---------------------------------------------------------------------------
    def add_density(self, state, lists: NeighborLists, launcher) -> None:
        """ρ_i += ρ0 Σ Λ at the step's start, and the step's fixed ∇Λ and hydrostatic moment per particle."""
        d = self.data
        launcher.launch(implicit_start, state.particle_count,
                        [state.x, self.model.rest_density, d, state.rho, d.grad, d.moment])

    def after_integrate(self, state, launcher, dt: float) -> None:
        """Put centres that ended beyond a surface, or crossed one, back on it (tallied in :meth:`projections`)."""
        launcher.launch(implicit_project, state.particle_count, [self.data, float(dt), state.x, state.v])

    def projections(self) -> int:
        """How many times a particle's centre was put back on a surface since the start (a host read)."""
        return int(self.data.projected.numpy()[0])

    @property
    def moving(self) -> bool:
        return bool(self.bodies)

    def _poses(self, t: float, which: tuple[int, ...]) -> None:
        """World-to-body (and body-to-world) transforms of the moving bodies at ``t`` into ``which`` stages."""
        for k, j in enumerate(self._moving_index):
            if j < 0:
                continue
            b = self.bodies[j]
            tr, q = pose(f"{b.field}.motion", b.motion, t, self.model.dim)
            inv = world_to_body(b.center, tr, q)
            fwd = np.concatenate([transform(np.zeros((1, 3)), b.center, tr, q)[0], q])  # p = c + T − R c
            for w in which:
                self._stage[w][k] = inv if w < 2 else fwd

    def _upload(self, which) -> None:
        d = self.data
        for w in which:
            (d.xf0, d.xf1, d.fwd1)[w].assign(self._stage[w])

    def _tally_at(self) -> None:
        """The escape test's world-to-body transforms of the moving boxes, at the end-pose stage."""
        np.take(self._stage[1], self._moving_rows, axis=0, out=self._stage_tally)
        self.tally.moving.box_xf.assign(self._stage_tally)

    def place(self, t: float) -> None:
        if self.bodies:
            self._poses(t, (0, 1, 2))
            self._upload((0, 1, 2))
            self._tally_at()
        self.time = float(t)

    def predict(self, t_end: float, dt: float) -> None:
        if self.bodies:
            self._poses(t_end, (1, 2))
            self._upload((1, 2))
            self._tally_at()
            self.data.inv_dt = 1.0 / dt
            self._time_end = float(t_end)

    def commit(self) -> None:
        if self.bodies:
            wp.copy(self.data.xf0, self.data.xf1)  # the step's end pose is the next step's start
            self.time = self._time_end
