"""Model (what never changes during a run) and State (what each step changes)."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..boundary.mesh_sampling import MeshBoundary, signed_distances, wp_mesh
from ..boundary.moving import body_motions
from ..boundary.sampling import fill_box, obstacle_layer_box, tank_layer_box
from ..errors import InputError
from ..geometry.motion import pose
from ..sph.state import CORE_FIELDS, State
from ..util.frame import Box, ObstacleMotion, SceneGeometry
from .emitters import emitted_total, emitter_height, layer_offsets


def grid_dims(lo, hi, cell: float, cap: int = 128, dim: int = 3) -> tuple[int, int, int]:
    """Hash grid dimensions covering [lo, hi] with cells of width ``cell``, capped per axis (z = 1 in 2D)."""
    caps = (cap, cap, cap) if dim == 3 else (1024, 1024, 1)
    return tuple(int(min(c, max(1, math.ceil((hi[d] - lo[d]) / cell) + 1))) for d, c in enumerate(caps))  # type: ignore[return-value]


def _check_emitters_in_meshes(emitters, container, obstacles, s: float, dim: int, device) -> None:
    """Every emitter's particles at least s/2 inside the container mesh and outside the closed obstacle meshes."""
    for k, em in enumerate(emitters):
        pts = np.asarray(em.center) + layer_offsets(em, s, dim)
        if container is not None and (signed_distances(wp_mesh(container, device), pts, True, device)
                                      > -0.5 * s * (1 - 1e-6)).any():
            raise InputError(f"emitters[{k}].center: the emitter at {em.center} (radius {em.radius:g} m) is not inside "
                             f"the container mesh (its particles must be at least s/2 inside)")
        for m in obstacles:
            if m.closed and (signed_distances(wp_mesh(m, device), pts, True, device) < 0.5 * s * (1 - 1e-6)).any():
                raise InputError(f"emitters[{k}].center: the emitter at {em.center} (radius {em.radius:g} m) overlaps "
                                 f"the obstacle mesh {m.name!r}")


def _vec3_array(points, device) -> wp.array:
    return wp.array(points, dtype=wp.vec3, device=device) if len(points) else wp.zeros(0, dtype=wp.vec3, device=device)


def _sampled(field: str, motion, center, fps: float, frames: int, dim: int) -> ObstacleMotion:
    poses = [pose(f"{field}.motion", motion, k / fps, dim) for k in range(frames)]
    return ObstacleMotion(field, np.array(center, dtype=np.float64), np.array([p[0] for p in poses]),
                          np.array([p[1] for p in poses]))


class Model:
    """Constants and static arrays of a built scene, on one Warp device.

    Built from a validated :class:`~warp_pcisph.sim.scene.Scene`; it copies what it needs and
    keeps no reference to the scene.

    Attributes:
        name: the scene's name.
        dim: 3, or 2 for a 2D run (particles in the z = 0 plane, a slice of unit depth).
        spacing: particle spacing s [m]; particle radius s/2.
        h: support radius 2 s [m].
        mass: fluid particle mass ρ0 s^dim [kg] (2D: per metre of depth).
        rest_density: ρ0 [kg/m^3].
        gravity: [m/s^2], as a tuple; ``gravity_wp`` the same as a ``wp.vec3``.
        viscosity: kinematic viscosity ν [m^2/s].
        artificial_viscosity: α of the artificial viscosity [1].
        tank, obstacles: the scene's boxes [m] (with a container mesh, ``tank`` is its bounding box).
        obstacle_meshes, container_mesh: the scene's placed meshes
            (:class:`~warp_pcisph.geometry.meshes.TriMesh`; ``container_mesh`` is ``None`` with a box tank).
        mesh_tally: the escape data of the closed meshes
            (:class:`~warp_pcisph.boundary.escape.MeshTally`, empty without meshes).
        fluid_count: the initial fluid particles.
        capacity: the length of every per-particle array: ``fluid_count`` plus what the
            emitters add over the run (:func:`~warp_pcisph.sim.emitters.emitted_total`); equal to
            ``fluid_count`` without emitters.
        emitters: the scene's :class:`~warp_pcisph.sim.emitters.Emitter` s.
        sink_lo / sink_hi: per sink, its box [m] (2D: z from -s to s); a fluid particle
            whose centre ends a step inside one is removed.
        initial_positions: fluid particle centres at t = 0 [m], shape (fluid_count, 3).
        meshes: the scene's meshes on the device (:class:`~warp_pcisph.boundary.mesh_sampling.MeshBoundary`:
            their samples, fills and escape data).
        motions: ``(field, motion, center)`` of each moving obstacle, boxes then meshes
            (:func:`~warp_pcisph.boundary.moving.body_motions`).
        up: the unit vector against gravity (heights are x · up); gravity_norm: |g| [m/s^2].
        initial_height: extent of the initial fluid along -gravity, plus one spacing [m].
        escape_lo / escape_hi: a fluid particle outside this box (through the tank's
            boundary layer) has left the tank [m].
        obstacle_core_lo / obstacle_core_hi: per static obstacle box, the box through its boundary
            layer; a fluid particle inside one has entered the obstacle [m].
    """

    def __init__(self, scene, device):
        self.device = device
        self.name = str(scene.name)
        self.dim = dim = int(scene.dim)
        s = float(scene.spacing)
        self.spacing = s
        self.h = 2.0 * s
        self.rest_density = float(scene.rest_density)
        self.mass = self.rest_density * s**dim
        self.gravity = tuple(float(g) for g in scene.gravity)
        self.gravity_wp = wp.vec3(*self.gravity)
        self.viscosity = float(scene.viscosity)
        self.artificial_viscosity = float(scene.artificial_viscosity)
        self.obstacles: tuple[Box, ...] = tuple(scene.obstacles)
        meshes = self._meshes(scene, device)

        fluid = np.concatenate([fill_box(b, s, dim) for b in scene.fluid_blocks] + [np.zeros((0, 3), np.float32)],
                               axis=0)
        emitters = tuple(getattr(scene, "emitters", ()))
        if ((self.obstacle_meshes or self.container_mesh is not None or getattr(scene, "fluid_meshes", ()))
                and (len(fluid) or not emitters)):
            fluid = meshes.fluid(fluid)
        _check_emitters_in_meshes(emitters, self.container_mesh, self.obstacle_meshes, s, dim, device)
        self.initial_positions = fluid
        self.fluid_count = int(fluid.shape[0])
        self.capacity = self.fluid_count + (emitted_total(scene) if emitters else 0)
        self.emitters = emitters
        sinks = tuple(getattr(scene, "sinks", ()))
        zlo, zhi = ((-s, s) if dim == 2 else (None, None))
        self.sink_lo = _vec3_array([(b.lo[0], b.lo[1], b.lo[2] if zlo is None else zlo) for b in sinks], device)
        self.sink_hi = _vec3_array([(b.hi[0], b.hi[1], b.hi[2] if zhi is None else zhi) for b in sinks], device)

        motions = getattr(scene, "motions", {})
        static = tuple(ob for k, ob in enumerate(self.obstacles) if f"obstacles[{k}]" not in motions)
        self.motions = body_motions(scene)
        layer = tank_layer_box(self.tank, s, dim)
        if self.container_mesh is not None:  # the mesh test decides; this box only has to hold the layer
            layer = Box(*meshes.outer_box(self.tank.lo, self.tank.hi))
        self.escape_lo, self.escape_hi = layer.lo, layer.hi
        if dim == 2:  # a particle can only leave the plane through NaN, which is tallied as non-finite
            self.escape_lo, self.escape_hi = (*layer.lo[:2], -s), (*layer.hi[:2], s)
        self.domain_lo = tuple(v - self.h for v in layer.lo)
        self.domain_hi = tuple(v + self.h for v in layer.hi)
        self.grid_dims = grid_dims(self.domain_lo, self.domain_hi, self.h, dim=dim)

        cores = [obstacle_layer_box(ob, s, dim) for ob in static]
        # in 2D a core's z extent is 0; the tally's strict inside test needs the plane inside it (as for sinks)
        self.obstacle_core_lo = _vec3_array([(*c.lo[:2], c.lo[2] if zlo is None else zlo) for c in cores], device)
        self.obstacle_core_hi = _vec3_array([(*c.hi[:2], c.hi[2] if zhi is None else zhi) for c in cores], device)

        g = np.asarray(self.gravity, dtype=np.float64)
        self.gravity_norm = float(np.linalg.norm(g))
        self.up = up = -g / self.gravity_norm if self.gravity_norm > 0 else np.array([0.0, 1.0, 0.0])
        heights = fluid.astype(np.float64) @ up
        self.initial_height = float(heights.max() - heights.min()) + s if len(heights) else s
        if emitters:  # the fall of the emitted water sets the speeds as the initial column's height does
            self.initial_height = max(self.initial_height, emitter_height(scene, up) + s)

    def _meshes(self, scene, device) -> MeshBoundary:
        """The scene's meshes (none in 2D or in a box-only scene) and the tank box they imply."""
        self.obstacle_meshes = tuple(getattr(scene, "obstacle_meshes", ()))
        self.container_mesh = getattr(scene, "container_mesh", None)
        c = self.container_mesh
        self.tank: Box = scene.tank if c is None else Box(c.lo, c.hi)
        moving = {k for k in range(len(self.obstacle_meshes))
                  if f"obstacle_meshes[{k}]" in getattr(scene, "motions", {})}
        self.meshes = MeshBoundary(self.obstacle_meshes, c, getattr(scene, "fluid_meshes", ()), self.spacing, device,
                                   moving)
        self.mesh_tally = self.meshes.tally
        return self.meshes

    @property
    def particle_radius(self) -> float:
        """Half the spacing [m]."""
        return 0.5 * self.spacing

    def geometry(self, fps: float, frames: int = 1, boundary_positions=None) -> SceneGeometry:
        """The description exporters need, moving obstacles sampled at ``frames`` frame times k / ``fps``;
        ``boundary_positions``: the boundary model's static particles [m]
        (:meth:`~warp_pcisph.boundary.base.Boundary.export_points`)."""
        return SceneGeometry(
            name=self.name,
            dim=self.dim,
            tank=self.tank,
            obstacles=self.obstacles,
            particle_radius=self.particle_radius,
            boundary_positions=np.zeros((0, 3), np.float32) if boundary_positions is None else boundary_positions,
            fps=float(fps),
            obstacle_meshes=self.obstacle_meshes,
            container_mesh=self.container_mesh,
            motions=tuple(_sampled(f, mo, c, fps, frames, self.dim) for f, mo, c in self.motions),
        )

    def state(self, fields=()) -> State:
        """A new state at rest at the sampled initial positions, ids 0..n-1, arrays of :attr:`capacity` rows,
        with the core fields and ``fields`` (:class:`~warp_pcisph.sph.state.Field` s a solver adds)."""
        return State.allocate(self.capacity, CORE_FIELDS + tuple(fields), self.device, self.initial_positions,
                              self.rest_density, self.fluid_count)
