"""What one frame layer holds, prim by prim: attribute lists, values, clip metadata.

Three prims can be animated by the per-frame layers, each with its own value-clip set
(same template, ``primPath`` = the prim itself, one manifest for all):

* ``/World/Fluid``: the PointInstancer (or, with ``points=True``, the Points) of the fluid;
* ``/World/FluidPoints``: a UsdGeom.Points twin of the PointInstancer with the same arrays
  (crate stores an array that is written twice once, so it costs almost nothing on disk);
  the instancer is its ``proxy`` (viewers that draw proxies, usdview and Houdini's viewport,
  show the instanced spheres); the twin is ``render`` without a surface (Blender imports it:
  the point cloud, with density, pressure, speed, velocity and colour) and ``guide`` with one,
  so that a renderer draws the water's surface instead of beads;
* ``/World/FluidSurface``: the free-surface mesh (``--surface``).
"""

from __future__ import annotations

import numpy as np

from ..util.frame import Frame
from .colormap import speed_colors
from .schema import FLUID_PATH, FLUID_POINTS_PATH, SURFACE_PATH, pxr

PARTICLE_PRIMVARS = ("primvars:density", "primvars:pressure", "primvars:speed", "primvars:displayColor")


def particle_attrs(points: bool) -> list[tuple[str, str]]:
    """(name, Sdf value type name) of a particle prim's per-frame attributes."""
    attrs = [("points" if points else "positions", "Point3fArray"), ("velocities", "Vector3fArray"),
             ("ids", "Int64Array"), ("extent", "Float3Array")]
    if not points:
        attrs.append(("protoIndices", "IntArray"))
    return attrs + [("primvars:density", "FloatArray"), ("primvars:pressure", "FloatArray"),
                    ("primvars:speed", "FloatArray"), ("primvars:displayColor", "Color3fArray")]


SURFACE_ATTRS = [
    ("points", "Point3fArray"),
    ("faceVertexCounts", "IntArray"),
    ("faceVertexIndices", "IntArray"),
    ("normals", "Normal3fArray"),
    ("primvars:speed", "FloatArray"),
    ("extent", "Float3Array"),
]


def animated_prims(points: bool, twin: bool, surface: bool) -> list[tuple[str, list[tuple[str, str]]]]:
    """(prim path, attributes) of every prim the frame layers animate."""
    prims = [(FLUID_PATH, particle_attrs(points))]
    if twin and not points:
        prims.append((FLUID_POINTS_PATH, particle_attrs(True)))
    if surface:
        prims.append((SURFACE_PATH, SURFACE_ATTRS))
    return prims


def _extent(points: np.ndarray, pad: float, fallback):
    Gf, _, _, _, Vt = pxr()
    if len(points):  # per column: much faster than a strided reduction over axis 0
        lo = [float(points[:, c].min()) - pad for c in range(3)]
        hi = [float(points[:, c].max()) + pad for c in range(3)]
    else:
        lo, hi = fallback
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def particle_values(frame: Frame, speed_range, radius: float, fallback_extent) -> tuple[int, dict]:
    """Checked arrays of one frame as Vt values, keyed by attribute name (both spellings of the positions)."""
    _, _, _, _, Vt = pxr()
    pos = np.ascontiguousarray(frame.positions, dtype=np.float32)
    n = pos.shape[0] if pos.ndim == 2 else -1
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"frame.positions: shape {frame.positions.shape} must be (n, 3)")
    vel = np.ascontiguousarray(frame.velocities, dtype=np.float32)
    if vel.shape != (n, 3):
        raise ValueError(f"frame.velocities: shape {vel.shape} must be ({n}, 3)")
    ids = np.ascontiguousarray(frame.ids, dtype=np.int64).reshape(-1)
    dens = np.ascontiguousarray(frame.density, dtype=np.float32).reshape(-1)
    pres = np.ascontiguousarray(frame.pressure, dtype=np.float32).reshape(-1)
    for fname, arr in (("ids", ids), ("density", dens), ("pressure", pres)):
        if arr.shape[0] != n:
            raise ValueError(f"frame.{fname}: length {arr.shape[0]} must be {n}")
    speed = np.sqrt(np.einsum("ij,ij->i", vel, vel)).astype(np.float32)
    positions = Vt.Vec3fArray.FromNumpy(pos)
    return n, {
        "positions": positions,
        "points": positions,
        "velocities": Vt.Vec3fArray.FromNumpy(vel),
        "ids": Vt.Int64Array.FromNumpy(ids),
        "extent": _extent(pos, radius, fallback_extent),
        "protoIndices": Vt.IntArray.FromNumpy(np.zeros(n, dtype=np.int32)),
        "primvars:density": Vt.FloatArray.FromNumpy(dens),
        "primvars:pressure": Vt.FloatArray.FromNumpy(pres),
        "primvars:speed": Vt.FloatArray.FromNumpy(speed),
        "primvars:displayColor": Vt.Vec3fArray.FromNumpy(speed_colors(speed, *speed_range)),
    }


def surface_values(mesh, fallback_extent) -> dict:
    """A :class:`~warp_pcisph.surface.SurfaceMesh` as Vt values."""
    _, _, _, _, Vt = pxr()
    faces = np.ascontiguousarray(mesh.face_vertex_indices, dtype=np.int32).reshape(-1)
    pts = np.ascontiguousarray(mesh.points, dtype=np.float32)
    return {
        "points": Vt.Vec3fArray.FromNumpy(pts),
        "faceVertexCounts": Vt.IntArray.FromNumpy(np.full(faces.size // 3, 3, dtype=np.int32)),
        "faceVertexIndices": Vt.IntArray.FromNumpy(faces),
        "normals": Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(mesh.normals, dtype=np.float32)),
        "primvars:speed": Vt.FloatArray.FromNumpy(np.ascontiguousarray(mesh.speed, dtype=np.float32)),
        "extent": _extent(pts, 0.0, fallback_extent),
    }


def manifest_layer(prims):
    """The value-clip manifest: every animated attribute of every animated prim, types only."""
    _, Sdf, _, _, _ = pxr()
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.comment = "value-clip manifest: the attributes the frame layers animate"
    world = Sdf.PrimSpec(layer, "World", Sdf.SpecifierOver)
    for path, attrs in prims:
        spec = Sdf.PrimSpec(world, path.rsplit("/", 1)[1], Sdf.SpecifierOver)
        for name, tname in attrs:
            Sdf.AttributeSpec(spec, name, getattr(Sdf.ValueTypeNames, tname))
    return layer


def frame_layer(index: int, time: float, prims, values: dict, data: dict):
    """One frame's crate layer: a time sample at time code ``index`` for every animated attribute.

    ``values`` maps a prim path to its attribute values.
    """
    _, Sdf, _, _, _ = pxr()
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    layer.customLayerData = dict(data, frame=index, time=float(time))
    world = Sdf.PrimSpec(layer, "World", Sdf.SpecifierOver)
    t = float(index)
    for path, attrs in prims:
        spec = Sdf.PrimSpec(world, path.rsplit("/", 1)[1], Sdf.SpecifierOver)
        vals = values[path]
        for name, tname in attrs:
            attr = Sdf.AttributeSpec(spec, name, getattr(Sdf.ValueTypeNames, tname))
            layer.SetTimeSample(attr.path, t, vals[name])
    return layer


def clip_info(rel_dir: str, prim_path: str, manifest: str, template: str, frames: list[int], uniform: bool,
              frame_name) -> dict | None:
    """Value-clip metadata for ``prim_path`` covering exactly ``frames`` (None for no frames).

    A clip template while the frames are evenly spaced (constant size however long the
    run; USD skips template files that do not exist, and the end is the last finished
    frame, so nothing unfinished is referenced), else explicit lists.
    """
    _, Sdf, _, _, Vt = pxr()
    if not frames:
        return None
    clips = {"primPath": prim_path, "manifestAssetPath": Sdf.AssetPath(f"{rel_dir}/{manifest}")}
    if uniform:
        clips.update(
            templateAssetPath=f"{rel_dir}/{template}",
            templateStartTime=float(frames[0]),
            templateEndTime=float(frames[-1]),
            templateStride=float(frames[1] - frames[0]) if len(frames) > 1 else 1.0,
        )
    else:
        k = np.asarray(frames, dtype=np.float64)
        clips.update(
            assetPaths=Sdf.AssetPathArray([f"{rel_dir}/{frame_name(i)}" for i in frames]),
            active=Vt.Vec2dArray.FromNumpy(np.stack([k, np.arange(len(k), dtype=np.float64)], axis=1)),
            times=Vt.Vec2dArray.FromNumpy(np.stack([k, k], axis=1)),
        )
    return clips
