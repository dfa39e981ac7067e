"""Plain-data views of a simulation that exporters and callbacks consume.

Nothing here touches Warp: a :class:`Frame` holds host (numpy) copies, so an
exporter can be written and tested against arrays alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``[lo, hi]`` [m]."""

    lo: Vec3
    hi: Vec3

    @property
    def size(self) -> Vec3:
        """Edge lengths [m]."""
        return (self.hi[0] - self.lo[0], self.hi[1] - self.lo[1], self.hi[2] - self.lo[2])


@dataclass(frozen=True)
class ObstacleMotion:
    """A moving obstacle's prescribed motion at the frame times (what an exporter animates).

    Attributes:
        target: the obstacle's scene field, ``"obstacles[k]"`` (a box of ``SceneGeometry.obstacles``)
            or ``"obstacle_meshes[k]"``.
        center: c, the point it turns about [m], shape (3,).
        translations: T at frame k (time k / fps) [m], shape (frames, 3).
        rotations: the unit quaternion (x, y, z, w) at frame k, shape (frames, 4); a point X0 of the
            obstacle as placed is at c + R(q_k) (X0 - c) + T_k (:mod:`warp_pcisph.geometry.motion`).
    """

    target: str
    center: np.ndarray
    translations: np.ndarray
    rotations: np.ndarray


@dataclass(frozen=True)
class SceneGeometry:
    """Static description of a built scene, for exporters.

    Attributes:
        name: scene name.
        dim: 3, or 2 for a 2D run (every z is 0; boxes have lo.z = hi.z = 0).
        tank: the tank's inner box [m]; fluid lives inside it.
        obstacles: solid boxes inside the tank [m].
        particle_radius: half the particle spacing [m].
        boundary_positions: the static boundary particles' centres [m], shape (m, 3), float32
            (a moving obstacle's move with it and are not among them).
        fps: frames per second of the run [1/s].
        obstacle_meshes: placed obstacle meshes (:class:`~warp_pcisph.geometry.meshes.TriMesh`: ``name``,
            ``points`` [m], ``triangles``).
        container_mesh: the mesh that holds the water instead of the tank's walls, or ``None``
            (then ``tank`` is its bounding box).
        motions: the moving obstacles (:class:`ObstacleMotion`); empty in a static scene.
    """

    name: str
    tank: Box
    obstacles: tuple[Box, ...]
    particle_radius: float
    boundary_positions: np.ndarray
    fps: float
    dim: int = 3
    obstacle_meshes: tuple = ()
    container_mesh: object = None
    motions: tuple = ()


@dataclass(frozen=True)
class Frame:
    """One output frame: the fluid state at time ``index / fps``.

    All arrays are host copies in **particle id order** (row ``i`` is the particle
    whose stable id is ``ids[i]``), so they can be kept after the callback returns.

    Attributes:
        index: frame number k (0 is the initial state).
        time: simulated time k / fps [s].
        positions: particle centres [m], shape (n, 3), float32.
        velocities: [m/s], shape (n, 3), float32.
        density: [kg/m^3], shape (n,), float32.
        pressure: the pressure field at the particles [Pa], shape (n,), float32: a first-order
            moving-least-squares fit of the particle pressures over each neighbourhood
            (:meth:`~warp_pcisph.solvers.base.SolverBase.pressure_field`); what the USD's
            ``pressure`` primvar holds.
        ids: stable particle ids, shape (n,), int32, unique.
        particle_pressure: each particle's own pressure from the solver [Pa] (``Simulation.pressure()``),
            or ``None`` (a frame read back from a USD file).
    """

    index: int
    time: float
    positions: np.ndarray
    velocities: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    ids: np.ndarray
    particle_pressure: np.ndarray | None = None

    @property
    def particle_count(self) -> int:
        return int(self.positions.shape[0])
