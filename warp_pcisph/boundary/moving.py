"""Moving obstacles' boundary particles: placed each step from their prescribed motion, with velocities.

Each step [t0, t1] of the solver (:meth:`MovingBoundary.predict`, then :meth:`MovingBoundary.commit`):

- at the step's start the moving bodies' boundary particles are at X(t0) (the previous step's
  commit, or :meth:`MovingBoundary.place` at the start and on resume), and the neighbour search
  hashes them there with the fluid;
- ``predict(t1, dt)``: X(t1) = c + R(q(t1)) (X0 - c) + T(t1) on the host
  (:func:`~warp_pcisph.geometry.motion.transform`), the velocity v_b = (X(t1) - X(t0)) / Δt (a finite difference over
  the step, so that x_b + Δt v_b = X(t1): the PCISPH density prediction sees the boundary where the step leaves
  it), and the escape test's world-to-body transforms at t1;
- ``commit()`` after integration: the particles move to X(t1) in the boundary positions, which
  the neighbour search copies into its point array at its next update (``NeighborSearch.moving``).

Host to device: the moving particles' positions (twice) and velocities, a few thousand vec3 per
step, from preallocated host buffers into preallocated device arrays (no allocation per step).
Static boundary particles never move; a scene without moving obstacles has no
:class:`MovingBoundary`.

ψ_b (:func:`rigid_volumes`): computed once, per rigid set: the static boundary among itself, each
moving body among its own particles (as SPlisHSPlasH computes Akinci volumes per boundary
model), so moving changes no volume. Computed over the whole boundary instead, the volumes of
the tank's particles under the paddle scene's paddle would change by up to 48 % as it slides
away (the paddle's own by 0.35 %); the price is that where a body touches a wall, both count
in full (docs/architecture.md, "Moving obstacles", has the numbers).

Boundary particles of moving bodies come after every static one (``AkinciBoundary.moving_first``), body
after body, so that the kernels tell them apart by index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..geometry.motion import body_center, box_corners, pose, quat_matrix, transform
from .escape import MeshTally, mesh_escaped_one, mesh_tally
from .sampling import boundary_volumes, obstacle_layer_box, sample_box_surface, sample_rect_outline


@dataclass
class MovingBody:
    """One moving obstacle of a built scene.

    Attributes:
        field: its scene field name (``"obstacles[0]"``, ``"obstacle_meshes[1]"``).
        motion: the callable ``motion(t) -> (translation, quaternion)``.
        center: c, the point it turns about [m] (:func:`~warp_pcisph.geometry.motion.body_center`).
        rest: its boundary particles at t = 0 [m], (m, 3) float32.
        first: index of its first boundary particle in the model's boundary arrays.
        core: ``(lo, hi)`` of a box body's core (the box through its layer) [m], or ``None`` for a mesh.
        mesh: index of a closed mesh body's escape entry in :attr:`MovingTally.meshes`, or -1.
    """

    field: str
    motion: object
    center: np.ndarray
    rest: np.ndarray
    first: int
    core: tuple | None = None
    mesh: int = -1

    @property
    def count(self) -> int:
        return int(self.rest.shape[0])


@wp.struct
class MovingTally:
    """What the escape test needs of the moving bodies: box cores in the body frame (``box_lo``, ``box_hi``),
    closed meshes in the body frame (``meshes``), and each one's world-to-body transform at the tallied time."""

    box_lo: wp.array(dtype=wp.vec3)
    box_hi: wp.array(dtype=wp.vec3)
    box_xf: wp.array(dtype=wp.transform)
    meshes: MeshTally
    mesh_xf: wp.array(dtype=wp.transform)


@wp.func
def moving_escaped(x: wp.vec3, mv: MovingTally) -> bool:
    """True when ``x`` is inside the core of a moving box or deeper than the layer inside a moving closed mesh."""
    out = bool(False)
    for k in range(mv.box_lo.shape[0]):
        y = wp.transform_point(mv.box_xf[k], x)
        a = mv.box_lo[k]
        b = mv.box_hi[k]
        if y[0] > a[0] and y[1] > a[1] and y[2] > a[2] and y[0] < b[0] and y[1] < b[1] and y[2] < b[2]:
            out = True
    for k in range(mv.mesh_xf.shape[0]):
        if mesh_escaped_one(wp.transform_point(mv.mesh_xf[k], x), mv.meshes, k):
            out = True
    return out


def moving_tally(bodies, mesh_entries, device) -> MovingTally:
    """A :class:`MovingTally` of ``bodies`` (empty arrays without moving bodies), at rest (identity transforms)."""
    mv = MovingTally()
    boxes = [b for b in bodies if b.core is not None]
    mv.box_lo = (wp.array([b.core[0] for b in boxes], dtype=wp.vec3, device=device) if boxes
                 else wp.zeros(0, dtype=wp.vec3, device=device))
    mv.box_hi = (wp.array([b.core[1] for b in boxes], dtype=wp.vec3, device=device) if boxes
                 else wp.zeros(0, dtype=wp.vec3, device=device))
    mv.box_xf = wp.array([wp.transform_identity()] * len(boxes), dtype=wp.transform, device=device)
    mv.meshes = mesh_tally(mesh_entries, device)
    mv.mesh_xf = wp.array([wp.transform_identity()] * len(mesh_entries), dtype=wp.transform, device=device)
    return mv


def _moving_obstacles(scene):
    """(is_box, index, obstacle, field, motion, center) of each moving obstacle, boxes then meshes."""
    motions = getattr(scene, "motions", {})
    for prefix, items in (("obstacles", scene.obstacles), ("obstacle_meshes", scene.obstacle_meshes)):
        for k, ob in enumerate(items):
            key = f"{prefix}[{k}]"
            if key in motions:
                box = prefix == "obstacles"
                yield box, k, ob, key, motions[key], body_center(box_corners(ob.lo, ob.hi) if box else ob.points)


def body_motions(scene) -> list[tuple[str, object, np.ndarray]]:
    """``(field, motion, center)`` of the scene's moving obstacles, boxes then meshes (the order of
    :func:`moving_bodies`)."""
    return [(key, motion, center) for _, _, _, key, motion, center in _moving_obstacles(scene)]


def moving_bodies(scene, spacing: float, dim: int, meshes, first: int) -> list[MovingBody]:
    """The scene's moving obstacles, boxes then meshes, their boundary particles numbered from ``first``.

    A box is sampled as a static one (:func:`~warp_pcisph.boundary.sampling.sample_box_surface` of its
    layer box); its core in 2D spans z = ±s (a 2D particle lies at z = 0). A mesh's samples and
    escape entry are those ``meshes`` (:class:`~warp_pcisph.boundary.mesh_sampling.MeshBoundary`) kept aside.
    """
    bodies: list[MovingBody] = []
    entries = sorted(meshes.moving_entries)
    for box, k, ob, key, motion, center in _moving_obstacles(scene):
        if box:
            core = obstacle_layer_box(ob, spacing, dim)
            rest = (sample_box_surface if dim == 3 else sample_rect_outline)(core.lo, core.hi, spacing)
            lo, hi = list(core.lo), list(core.hi)
            if dim == 2:
                lo[2], hi[2] = -spacing, spacing
            bodies.append(MovingBody(key, motion, center, rest, first, (tuple(lo), tuple(hi))))
        else:
            rest = meshes.moving_samples[k]
            bodies.append(MovingBody(key, motion, center, rest, first, None, entries.index(k) if k in entries else -1))
        first += len(rest)
    return bodies


def rigid_volumes(bx: np.ndarray, first: int, bodies, grid_dims, h: float, device, dim: int) -> wp.array:
    """Akinci volumes ψ_b [m^dim] of the boundary ``bx``: the static particles (``bx[:first]``) among
    themselves, each moving body's among its own (:func:`~warp_pcisph.boundary.sampling.boundary_volumes`)."""
    sets = [bx[:first]] + [b.rest for b in bodies]
    parts = [boundary_volumes(wp.array(np.asarray(x, dtype=np.float32).reshape(-1, 3), dtype=wp.vec3, device=device),
                              grid_dims, h, device, dim) for x in sets]
    return wp.array(np.concatenate([p.numpy() for p in parts]).astype(np.float32), dtype=wp.float32, device=device)


def world_to_body(center: np.ndarray, tr: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(p, q') of the transform y = R(q)^T (x - c - T) + c as 7 float64 numbers (Warp's transform layout)."""
    r = quat_matrix(q)
    p = center - r.T @ (center + tr)
    return np.concatenate([p, [-q[0], -q[1], -q[2], q[3]]])


class MovingBoundary:
    """The per-step placement of the moving bodies' boundary particles (see the module doc).

    Args:
        bodies: the moving bodies (:func:`moving_bodies`), their samples numbered from ``first``.
        dim: 2 or 3.
        x: every boundary sample's centre [m] (the moving ones are rewritten in place).
        first: the first moving sample.
        tally: the escape test's :class:`MovingTally` (its transforms follow the bodies).

    Attributes:
        v: v_b of the moving samples [m/s] (index b - ``first``), over the step being solved.
        x_pred: every boundary sample at the step's end [m] (static ones as ``x``).
    """

    def __init__(self, bodies, dim: int, device, x: wp.array, first: int, tally: MovingTally):
        self.bodies = bodies
        self.dim = dim
        self.device = d = device
        self.first = first
        self.count = m = x.shape[0] - first
        self.boundary_x = x
        self.tally = tally
        self.v = wp.zeros(m, dtype=wp.vec3, device=d)
        self.x_pred = wp.clone(x)
        pinned = d.is_cuda
        self._stage_x = wp.zeros(m, dtype=wp.vec3, device="cpu", pinned=pinned)
        self._stage_v = wp.zeros(m, dtype=wp.vec3, device="cpu", pinned=pinned)
        n_box = sum(b.core is not None for b in self.bodies)
        self._stage_box = wp.zeros(n_box, dtype=wp.transform, device="cpu", pinned=pinned)
        self._stage_mesh = wp.zeros(self.tally.mesh_xf.shape[0], dtype=wp.transform, device="cpu", pinned=pinned)
        self._x0 = np.concatenate([b.rest for b in self.bodies]).astype(np.float64)
        self._x1 = self._x0.copy()
        self.time = 0.0

    def _poses(self, t: float):
        return [pose(f"{b.field}.motion", b.motion, t, self.dim) for b in self.bodies]

    def _positions(self, poses, out: np.ndarray) -> None:
        for b, (tr, q) in zip(self.bodies, poses):
            lo = b.first - self.first
            out[lo : lo + b.count] = transform(b.rest, b.center, tr, q)

    def _tally_at(self, poses) -> None:
        boxes = self._stage_box.numpy()
        meshes = self._stage_mesh.numpy()
        k = 0
        for b, (tr, q) in zip(self.bodies, poses):
            xf = world_to_body(b.center, tr, q)
            if b.core is not None:
                boxes[k] = xf
                k += 1
            elif b.mesh >= 0:
                meshes[b.mesh] = xf
        wp.copy(self.tally.box_xf, self._stage_box)
        wp.copy(self.tally.mesh_xf, self._stage_mesh)

    def place(self, t: float) -> None:
        """Put the moving particles at X(t), at rest (a start or a resume at time ``t`` [s])."""
        poses = self._poses(t)
        self._positions(poses, self._x0)
        self._x1[:] = self._x0
        self._tally_at(poses)
        self._stage_v.numpy()[:] = 0.0
        wp.copy(self.v, self._stage_v)
        self._upload_x(self._x0, (self.boundary_x, self.x_pred))
        self.time = float(t)

    def predict(self, t1: float, dt: float) -> None:
        """The step to ``t1`` [s] of length ``dt`` [s]: X(t1) into ``x_pred``, v_b, the escape transforms at t1."""
        poses = self._poses(t1)
        self._positions(poses, self._x1)
        self._tally_at(poses)
        np.divide(self._x1 - self._x0, dt, out=self._stage_v.numpy(), casting="same_kind")
        wp.copy(self.v, self._stage_v)
        self._upload_x(self._x1, (self.x_pred,))
        self._t1 = float(t1)

    def commit(self) -> None:
        """After integration: the moving particles move to X(t1) (the neighbour search's next update hashes them
        there)."""
        self._x0, self._x1 = self._x1, self._x0
        wp.copy(self.boundary_x, self.x_pred, dest_offset=self.first, src_offset=self.first, count=self.count)
        self.time = self._t1

    def _upload_x(self, x: np.ndarray, targets) -> None:
        self._stage_x.numpy()[:] = x
        for a in targets:
            wp.copy(a, self._stage_x, dest_offset=self.first, count=self.count)
