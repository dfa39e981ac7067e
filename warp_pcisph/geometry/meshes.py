"""Triangle meshes for scene geometry: reading, placing, checking (plain numpy, no Warp).

A scene takes a mesh from a file (``.obj``, ``.stl`` ASCII or binary, ``.usd``/``.usda``/
``.usdc``: the first ``UsdGeom.Mesh`` with faces, or ``file.usd:/Prim/Path`` for one prim, with its
world transform and the stage's ``metersPerUnit`` applied) or from a ``(points, triangles)``
pair of arrays, then scales, rotates and translates it (:func:`place`). Everything that can
be wrong with a mesh raises :class:`~warp_pcisph.errors.InputError` naming the field.

The readers are small on purpose: OBJ and STL need a few dozen lines, less than a
dependency (``trimesh``/``meshio``) would cost; USD goes through usd-core, which the
exporter needs anyway. Polygons are fan-triangulated; vertices with identical coordinates are
welded (STL never shares corners; other files split vertices at normal or UV seams).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..util import inputs

MESH_SUFFIXES = (".obj", ".stl", ".usd", ".usda", ".usdc")


@dataclass(frozen=True)
class TriMesh:
    """A placed triangle mesh in scene coordinates [m].

    Attributes:
        name: a label (the scene's name for it, or the file's stem).
        points: vertex positions [m], shape (n, 3), float64.
        triangles: vertex indices, shape (m, 3), int32; outward-facing (counter-clockwise seen
            from outside) once :func:`orient` has run on a closed mesh.
        closed: every edge is shared by exactly two triangles with opposite directions
            (watertight and consistently oriented), so inside and outside are defined.
        source: where it came from, for messages.
    """

    name: str
    points: np.ndarray
    triangles: np.ndarray
    closed: bool
    source: str = ""

    @property
    def lo(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.points.min(axis=0))  # type: ignore[return-value]

    @property
    def hi(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.points.max(axis=0))  # type: ignore[return-value]

    def area(self) -> float:
        """Surface area [m^2] (about area / s^2 boundary particles at spacing s)."""
        a, b, c = (self.points[self.triangles[:, k]] for k in range(3))
        return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())

    def volume(self) -> float:
        """Signed enclosed volume [m^3] (> 0 for an outward-facing closed mesh; a fill holds about volume / s^3
        particles)."""
        a, b, c = (self.points[self.triangles[:, k]] for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


# -- reading --------------------------------------------------------------------------------
def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (``v``) and faces (``f``, fan-triangulated; ``a/b/c`` and negative indices) of an OBJ file."""
    pts: list[list[float]] = []
    tris: list[tuple[int, int, int]] = []
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            pts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            idx = [i - 1 if i > 0 else len(pts) + i for i in idx]
            tris.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    return np.asarray(pts, dtype=np.float64).reshape(-1, 3), np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of an ASCII or binary STL file, with identical corners welded into shared vertices."""
    data = path.read_bytes()
    corners = None
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * count:  # binary: the size is exact
            rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                                count=count, offset=84)
            corners = rec["v"].astype(np.float64).reshape(-1, 3)
    if corners is None:
        text = data.decode("ascii", errors="replace").split()
        corners = np.asarray([[float(x) for x in text[k + 1 : k + 4]] for k, w in enumerate(text) if w == "vertex"],
                             dtype=np.float64).reshape(-1, 3)
    pts, inverse = np.unique(corners, axis=0, return_inverse=True)
    return pts, inverse.reshape(-1, 3).astype(np.int64)


def find_usd_mesh(stage, prim_path: str | None, path, field: str):
    """The prim at ``prim_path`` (it must be a ``UsdGeom.Mesh``), or the stage's first mesh with faces."""
    from pxr import UsdGeom  # noqa: PLC0415

    if stage is None:
        raise InputError(f"{field}: '{path}' is not a USD file that opens")
    if prim_path:
        prim = stage.GetPrimAtPath(prim_path) if prim_path.startswith("/") else None
        if prim is None or not prim.IsValid():
            raise InputError(f"{field}: prim {prim_path!r} does not exist in '{path}'")
        if not prim.IsA(UsdGeom.Mesh):
            raise InputError(f"{field}: prim {prim_path!r} in '{path}' is a {prim.GetTypeName() or 'typeless prim'}, "
                             f"not a Mesh")
    else:
        prim = next((p for p in stage.Traverse()
                     if p.IsA(UsdGeom.Mesh) and UsdGeom.Mesh(p).GetFaceVertexCountsAttr().Get()), None)
        if prim is None:
            raise InputError(f"{field}: '{path}' holds no UsdGeom.Mesh with faces")
    return prim


def read_usd(path: Path, prim_path: str | None, field: str) -> tuple[np.ndarray, np.ndarray]:
    """One ``UsdGeom.Mesh`` of a USD file (the first one with faces, or the prim at ``prim_path``) in world
    space, scaled to metres by the stage's ``metersPerUnit`` (USD's fallback, when unauthored, is centimetres)."""
    try:
        from pxr import Usd, UsdGeom  # noqa: PLC0415
    except ImportError:  # pragma: no cover - usd-core is a dependency
        raise InputError(f"{field}: reading USD meshes needs the 'usd-core' package") from None
    stage = Usd.Stage.Open(str(path))
    prim = find_usd_mesh(stage, prim_path, path, field)
    mesh = UsdGeom.Mesh(prim)
    when = Usd.TimeCode.EarliestTime()  # the default value, or the first time sample of an animated mesh
    pts = np.asarray(mesh.GetPointsAttr().Get(when) or [], dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(when) or [], dtype=np.int64)
    idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(when) or [], dtype=np.int64)
    tris = []
    start = 0
    for c in counts:  # fan triangulation
        tris.extend((idx[start], idx[start + k], idx[start + k + 1]) for k in range(1, int(c) - 1))
        start += int(c)
    xf = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(when), dtype=np.float64)
    world = np.c_[pts, np.ones(len(pts))] @ xf  # USD matrices act on row vectors
    scale = float(UsdGeom.GetStageMetersPerUnit(stage))
    return world[:, :3] * scale, np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def split_source(text: str) -> tuple[str, str | None]:
    """``'file.usd:/Prim/Path'`` -> ``('file.usd', '/Prim/Path')``; anything else -> ``(text, None)``."""
    for suffix in (".usda", ".usdc", ".usd"):
        key = suffix + ":"
        if key in text.lower():
            k = text.lower().rindex(key) + len(suffix)
            return text[:k], text[k + 1 :]
    return text, None


def load(field: str, source) -> tuple[np.ndarray, np.ndarray, str]:
    """``(points, triangles, label)`` of a mesh source: a file path (see the module doc) or ``(points, triangles)``."""
    if isinstance(source, (str, Path)):
        text, prim = split_source(str(source))
        path = Path(text)
        suffix = path.suffix.lower()
        if suffix not in MESH_SUFFIXES:
            raise InputError(f"{field}: {str(source)!r} is not a mesh file "
                             f"(expected one of {', '.join(MESH_SUFFIXES)})")
        if not path.is_file():
            raise InputError(f"{field}: file {text!r} does not exist")
        try:
            if suffix == ".obj":
                pts, tris = read_obj(path)
            elif suffix == ".stl":
                pts, tris = read_stl(path)
            else:
                pts, tris = read_usd(path, prim, field)
        except InputError:
            raise
        except Exception as exc:  # a malformed file
            raise InputError(f"{field}: could not read {text!r}: {type(exc).__name__}: {exc}") from None
        return pts, tris, path.stem
    try:
        pts, tris = source
        pts = np.asarray(pts, dtype=np.float64)
        tris = np.asarray(tris)
    except (TypeError, ValueError):
        raise InputError(f"{field}: expected a mesh file path or a (points, triangles) pair, "
                         f"got {type(source).__name__}") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{field}: points must have shape (n, 3), got {pts.shape}")
    if tris.ndim != 2 or tris.shape[1] != 3 or (tris.size and not np.issubdtype(tris.dtype, np.integer)):
        raise InputError(f"{field}: triangles must be integers of shape (m, 3), got {tris.dtype} {tris.shape}")
    return pts, tris.astype(np.int64), "mesh"


# -- placing and checking ---------------------------------------------------------------------
def rotation_matrix(rotate_deg) -> np.ndarray:
    """Rotation about x, then y, then z (fixed axes) by the given angles [degrees]."""
    rx, ry, rz = (math.radians(a) for a in rotate_deg)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return mz @ my @ mx


def _scale_arg(field: str, scale) -> np.ndarray:
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        scale = (scale, scale, scale)
    sv = np.asarray(inputs.vec3(f"{field}.scale", scale), dtype=np.float64)
    if not (sv > 0).all():
        raise InputError(f"{field}.scale: every factor must be > 0 (a zero or negative scale is degenerate or "
                         f"mirrors), got {tuple(float(v) for v in sv)}")
    return sv


def edge_counts(triangles: np.ndarray) -> tuple[int, int]:
    """(boundary or non-manifold edges, edges traversed twice in the same direction) of a triangle list."""
    t = np.asarray(triangles, dtype=np.int64)
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bad_count = int((cnt != 2).sum())
    fwd = directed[:, 0] < directed[:, 1]
    sums = np.bincount(inv.reshape(-1), weights=np.where(fwd, 1.0, -1.0), minlength=len(cnt))
    flipped = int(((cnt == 2) & (sums != 0)).sum())
    return bad_count, flipped


def place(field: str, source, translate=(0.0, 0.0, 0.0), rotate_deg=(0.0, 0.0, 0.0), scale=1.0, name=None) -> TriMesh:
    """Load ``source``, scale it (about the origin), rotate it (:func:`rotation_matrix`), translate it [m].

    Closed meshes are turned outward-facing (their triangles flipped if the enclosed volume
    is negative). Raises :class:`InputError` naming ``field`` for a bad source or argument.
    """
    t = np.asarray(inputs.vec3(f"{field}.translate", translate), dtype=np.float64)
    r = inputs.vec3(f"{field}.rotate_deg", rotate_deg)
    sv = _scale_arg(field, scale)
    if name is not None and not isinstance(name, str):
        raise InputError(f"{field}.name: expected a string, got {name!r}")
    pts, tris, label = load(field, source)
    if len(tris) == 0:
        raise InputError(f"{field}: the mesh has no triangles")
    if not np.isfinite(pts).all():
        k = int(np.argwhere(~np.isfinite(pts).all(axis=1))[0, 0])
        raise InputError(f"{field}: vertex {k} is not finite: {tuple(float(v) for v in pts[k])}")
    if tris.min() < 0 or tris.max() >= len(pts):
        raise InputError(f"{field}: a triangle refers to vertex "
                         f"{int(tris.max() if tris.max() >= len(pts) else tris.min())}, "
                         f"but the mesh has {len(pts)} vertices")
    pts, inverse = np.unique(pts, axis=0, return_inverse=True)  # weld copies of a vertex (split normals, UV seams)
    tris = inverse.reshape(-1)[tris]
    pts = (pts * sv) @ rotation_matrix(r).T + t
    area = 0.5 * np.linalg.norm(np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]]), axis=1)
    if not area.sum() > 0:
        raise InputError(f"{field}: the mesh has zero area after scaling (scale {tuple(float(v) for v in sv)})")
    tris = tris[area > 0]
    open_edges, flipped = edge_counts(tris)
    mesh = TriMesh(name or label, pts, tris.astype(np.int32), open_edges == 0 and flipped == 0,
                   str(source) if isinstance(source, (str, Path)) else "arrays")
    if mesh.closed and mesh.volume() < 0:
        mesh = TriMesh(mesh.name, pts, np.ascontiguousarray(mesh.triangles[:, ::-1]), True, mesh.source)
    return mesh


def require_closed(field: str, mesh: TriMesh) -> None:
    """Refuse a mesh without a well-defined inside (what holds or fills water needs one)."""
    if not mesh.closed:
        open_edges, flipped = edge_counts(mesh.triangles)
        raise InputError(
            f"{field}: mesh {mesh.name!r} is not closed ({open_edges} edges not shared by exactly two triangles, "
            f"{flipped} with inconsistent winding); containers and fluid fills need a watertight mesh"
        )


# -- scene hooks ---------------------------------------------------------------------------------
def place_mesh(scene, field: str, source, translate, rotate_deg, scale, name, closed: bool = False) -> TriMesh:
    """A scene's ``add_*_mesh`` argument check: 3D only, placed, closed where ``closed``."""
    if getattr(scene, "dim", 3) != 3:
        raise InputError(f"{field}: meshes are 3D only, but this scene has dim = {scene.dim!r}")
    mesh = place(field, source, translate, rotate_deg, scale, name)
    if closed:
        require_closed(field, mesh)
    return mesh


def _fmt_box(lo, hi) -> str:
    return "[(" + ", ".join(f"{v:g}" for v in lo) + "), (" + ", ".join(f"{v:g}" for v in hi) + ")]"


def check_scene_meshes(scene) -> None:
    """``Scene.validate``'s mesh part: 3D, meshes of the right kind, each inside the tank (or the container's box)."""
    obstacles, container, fluids = scene.obstacle_meshes, scene.container_mesh, scene.fluid_meshes
    if not isinstance(obstacles, list) or not isinstance(fluids, list):
        raise InputError("obstacle_meshes: expected lists of meshes (use scene.add_obstacle_mesh / add_fluid_mesh)")
    named = ([(f"obstacle_meshes[{k}]", m) for k, m in enumerate(obstacles)]
             + [(f"fluid_meshes[{k}]", m) for k, m in enumerate(fluids)])
    if container is not None:
        named.append(("container_mesh", container))
    if named and scene.dim != 3:
        raise InputError(f"{named[0][0]}: meshes are 3D only, but this scene has dim = {scene.dim!r}")
    for field, mesh in named:
        if not isinstance(mesh, TriMesh):
            raise InputError(f"{field}: expected a mesh placed by the scene's add_/set_ methods, "
                             f"got {type(mesh).__name__}")
        if not field.startswith("obstacle"):
            require_closed(field, mesh)
    lo, hi = ((container.lo, container.hi) if container is not None
              else (scene.tank.lo, scene.tank.hi) if scene.tank is not None else (None, None))
    if lo is None:
        return
    for field, mesh in named[: len(named) - (container is not None)]:
        eps = 1e-6 * max(1.0, *(abs(v) for v in lo + hi))
        if any(mesh.lo[d] < lo[d] - eps or mesh.hi[d] > hi[d] + eps for d in range(3)):
            where = "the container mesh's box" if container is not None else "the tank"
            raise InputError(f"{field}: mesh {mesh.name!r} with bounds {_fmt_box(mesh.lo, mesh.hi)} is not inside "
                             f"{where} {_fmt_box(lo, hi)}")
