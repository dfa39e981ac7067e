"""The reconstructed mesh and the checks run on it (numpy only)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SurfaceMesh:
    """A triangle mesh of the fluid surface.

    Attributes:
        points: vertex positions [m], shape (nv, 3), float32.
        face_vertex_indices: triangles, shape (m, 3), int32, counter-clockwise seen from
            outside the fluid (right-handed, normals point out).
        normals: unit vertex normals pointing out of the fluid, shape (nv, 3), float32.
        speed: |v| interpolated from the particles [m/s], shape (nv,), float32 (zeros
            when no velocities were given).
    """

    points: np.ndarray
    face_vertex_indices: np.ndarray
    normals: np.ndarray
    speed: np.ndarray

    @property
    def vertex_count(self) -> int:
        return int(self.points.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.face_vertex_indices.shape[0])

    def volume(self) -> float:
        """Enclosed volume [m^3] (divergence theorem; exact for a closed mesh)."""
        return mesh_volume(self.points, self.face_vertex_indices)

    def is_closed(self) -> bool:
        """Every edge is shared by exactly two triangles."""
        return boundary_edge_count(self.face_vertex_indices) == 0


def mesh_volume(points: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume [m^3] enclosed by a triangle mesh (positive for outward winding)."""
    p = np.asarray(points, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 0.0
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def boundary_edge_count(faces: np.ndarray) -> int:
    """Number of undirected edges not shared by exactly two triangles (0 for a closed manifold mesh)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 0
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    key = e[:, 0] * (int(e.max()) + 1) + e[:, 1]
    _, counts = np.unique(key, return_counts=True)
    return int(np.count_nonzero(counts != 2))


def empty_mesh() -> SurfaceMesh:
    return SurfaceMesh(
        points=np.zeros((0, 3), dtype=np.float32),
        face_vertex_indices=np.zeros((0, 3), dtype=np.int32),
        normals=np.zeros((0, 3), dtype=np.float32),
        speed=np.zeros(0, dtype=np.float32),
    )
