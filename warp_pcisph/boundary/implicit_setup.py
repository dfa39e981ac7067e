"""Host-side set-up of the implicit boundary: the static meshes as one soup, their density map and ``wp.Mesh``, and
the boxes the integrals run over."""

import numpy as np
import warp as wp

from .map_host import MeshMap, build_mesh_map


def static_meshes(model):
    """(points, triangles, fluid inside) of the model's static meshes as one soup of closed surfaces: the container,
    or the obstacles; ``None`` without meshes."""
    if model.container_mesh is not None:
        meshes, inside = [model.container_mesh], True
    elif model.obstacle_meshes:
        meshes, inside = list(model.obstacle_meshes), False
    else:
        return None
    pts, tris, base = [], [], 0
    for mesh in meshes:
        pts.append(np.asarray(mesh.points, float))
        tris.append(np.asarray(mesh.triangles, np.int64) + base)
        base += len(mesh.points)
    return np.concatenate(pts), np.concatenate(tris), inside


def mesh_map(model, support: float, device, gravity_dir=None):
    """The density map of the model's static meshes (:func:`static_meshes`) for the wall kernel (support [m]) on
    nodes s/3 apart (the maps' gradient meets 0.5 % from s/3 on); ``None`` without meshes. Cached on disk by the
    maps module."""
    soup = static_meshes(model)
    if soup is None:
        return None
    pts, tris, inside = soup
    return build_mesh_map(pts, tris, support, model.spacing / 3.0, inside, device, gravity_dir=gravity_dir)


def mesh_soup(model, device) -> "wp.Mesh | None":
    """The static meshes as one ``wp.Mesh`` for exact inside tests (``None`` without meshes)."""
    soup = static_meshes(model)
    if soup is None:
        return None
    pts, tris, _ = soup
    return wp.Mesh(points=wp.array(pts.astype(np.float32), dtype=wp.vec3, device=device),
                   indices=wp.array(tris.astype(np.int32).reshape(-1), dtype=wp.int32, device=device))


def no_mesh(device) -> MeshMap:
    """A placeholder map (``has_mesh`` = 0: never read)."""
    m = MeshMap()
    m.origin, m.cell, m.h, m.dims = wp.vec3(0.0, 0.0, 0.0), 1.0, 1.0, wp.vec3i(1, 1, 1)
    m.table = wp.full(1, -1, dtype=wp.int32, device=device)
    m.lam = wp.zeros(1, dtype=wp.vec4, device=device)
    m.phi = wp.zeros(1, dtype=wp.vec4, device=device)
    m.mom = wp.zeros(1, dtype=wp.vec3, device=device)
    m.has_mom, m.outside, m.gdir = 0, 0, wp.vec3(0.0, -1.0, 0.0)
    return m


def integration_boxes(boxes, offset: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The boxes the integrals run over [m]: a container's ``(lo, hi, 0)`` grown by the wall offset, a solid's
    ``(lo, hi, 1)`` shrunk by it, or by a quarter of its thickness where that is less (a plate thinner than
    4 δ keeps half its thickness instead of vanishing)."""
    lo, hi = [], []
    for a, b, kind in boxes:
        a, b = np.asarray(a, float), np.asarray(b, float)
        grow = np.array([offset if k < dim else 0.0 for k in range(3)])
        if kind != 0:
            grow = -np.minimum(grow, 0.25 * (b - a))
        lo.append(a - grow)
        hi.append(b + grow)
    return np.array(lo), np.array(hi)
