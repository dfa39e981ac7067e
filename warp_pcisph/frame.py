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
class SceneGeometry:
    """Static description of a built scene, for exporters.

    Attributes:
        name: scene name.
        dim: 3, or 2 for a 2D run (every z is 0; boxes have lo.z = hi.z = 0).
        tank: the tank's inner box [m]; fluid lives inside it.
        obstacles: solid boxes inside the tank [m].
        particle_radius: half the particle spacing [m].
        boundary_positions: boundary particle centres [m], shape (boundary_count, 3), float32.
        fps: frames per second of the run [1/s].
        obstacle_meshes: placed obstacle meshes (:class:`~warp_pcisph.meshes.TriMesh`: ``name``,
            ``points`` [m], ``triangles``).
        container_mesh: the mesh that holds the water instead of the tank's walls, or ``None``
            (then ``tank`` is its bounding box).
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
        pressure: [Pa], shape (n,), float32.
        ids: stable particle ids, shape (n,), int32, unique.
    """

    index: int
    time: float
    positions: np.ndarray
    velocities: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    ids: np.ndarray

    @property
    def particle_count(self) -> int:
        return int(self.positions.shape[0])
