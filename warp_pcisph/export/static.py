"""The static prims of a stage: tank walls, obstacles, boundary particles."""

from __future__ import annotations

import re

import numpy as np

from ..util.frame import Box, SceneGeometry
from .colormap import srgb_to_linear
from .schema import CONTAINER_PATH, LOOKS_PATH, OBSTACLES_PATH, TANK_PATH, pxr

# displayColor values are linear; the designs were picked as sRGB
WALL_COLOR = tuple(map(float, srgb_to_linear((0.95, 0.95, 0.96))))
WALL_OPACITY = 0.08
"""Clear glass: a nearly transparent, smooth (roughness 0.05), IOR 1.5 wall that does not haze the water behind it."""
OUTLINE_COLOR = tuple(map(float, srgb_to_linear((0.6, 0.6, 0.65))))
OBSTACLE_COLOR = tuple(map(float, srgb_to_linear((0.75, 0.45, 0.25))))
BOUNDARY_COLOR = tuple(map(float, srgb_to_linear((0.55, 0.55, 0.6))))
WATER_COLOR = tuple(map(float, srgb_to_linear((0.15, 0.38, 0.49))))
"""A dark blue-green: what an opacity-blended surface adds over what is behind it (water absorbs red first)."""
WATER_OPACITY = 0.35
WATER_ROUGHNESS = 0.02
WATER_IOR = 1.33
"""UsdPreviewSurface has no transmission: the water material is a smooth (roughness 0.02), IOR 1.33 dielectric
at opacity 0.35. Blender's importer (5.0) maps opacity to the Principled BSDF's Alpha, ior to IOR, roughness to
Roughness (and nothing to Transmission); ``warp-pcisph blender`` turns it into full transmission."""
GLASS_ROUGHNESS = 0.05
GLASS_IOR = 1.5
# the walls a renderer sees: floor, back (-z) and both ends (-x, +x); front (+z) and top stay open
WALL_FACES = ("-y", "-x", "+x", "-z")


def display_box(box: Box, geometry: SceneGeometry) -> Box:
    """The box as drawn: in 2D the flat box gets a depth of one particle diameter (z = ±radius)."""
    if geometry.dim == 3:
        return box
    r = float(geometry.particle_radius)
    return Box((box.lo[0], box.lo[1], -r), (box.hi[0], box.hi[1], r))


def vec3f_list(pts):
    Gf, _, _, _, Vt = pxr()
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, p)) for p in pts])


def box_mesh_arrays(box: Box, faces: tuple[str, ...], inward: bool):
    """Quad faces of an axis-aligned box: points, faceVertexCounts, faceVertexIndices.

    ``faces`` picks from ``-x +x -y +y -z +z``; winding is counter-clockwise seen from the
    side the normal points to (outwards, or into the box when ``inward``).
    """
    (x0, y0, z0), (x1, y1, z1) = box.lo, box.hi
    corners = [
        (x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
        (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1),
    ]  # fmt: skip
    # outward-facing, counter-clockwise (right-handed) quads
    quads = {
        "-x": (0, 4, 7, 3),
        "+x": (1, 2, 6, 5),
        "-y": (0, 1, 5, 4),
        "+y": (3, 7, 6, 2),
        "-z": (0, 3, 2, 1),
        "+z": (4, 5, 6, 7),
    }
    indices: list[int] = []
    for f in faces:
        q = quads[f]
        indices.extend(reversed(q) if inward else q)
    return corners, [4] * len(faces), indices


def define_box_mesh(stage, path: str, box: Box, faces: tuple[str, ...], inward: bool, color):
    _, _, _, UsdGeom, Vt = pxr()
    mesh = UsdGeom.Mesh.Define(stage, path)
    pts, counts, idx = box_mesh_arrays(box, faces, inward=inward)
    mesh.CreatePointsAttr().Set(vec3f_list(pts))
    mesh.CreateFaceVertexCountsAttr().Set(Vt.IntArray(counts))
    mesh.CreateFaceVertexIndicesAttr().Set(Vt.IntArray(idx))
    mesh.CreateExtentAttr().Set(vec3f_list([box.lo, box.hi]))
    mesh.CreateSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)
    mesh.CreateDisplayColorAttr().Set(vec3f_list([color]))
    return mesh

def define_material(stage, name: str, color, opacity: float = 1.0, roughness: float = 0.5, ior: float = 1.5):
    """A UsdPreviewSurface material at /World/Looks/NAME (Blender turns it into a Principled BSDF)."""
    from pxr import Sdf, UsdShade  # noqa: PLC0415

    Gf = pxr()[0]
    material = UsdShade.Material.Define(stage, f"{LOOKS_PATH}/{name}")
    shader = UsdShade.Shader.Define(stage, f"{LOOKS_PATH}/{name}/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*color))
    shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(roughness))
    shader.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(float(ior))
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return material


def wall_material(stage):
    """The clear-glass material of the tank's walls and of a container mesh (``/World/Looks/Wall``)."""
    return define_material(stage, "Wall", WALL_COLOR, opacity=WALL_OPACITY, roughness=GLASS_ROUGHNESS, ior=GLASS_IOR)


def water_material(stage):
    """The water material of the free surface (``/World/Looks/Water``)."""
    return define_material(stage, "Water", WATER_COLOR, opacity=WATER_OPACITY, roughness=WATER_ROUGHNESS,
                           ior=WATER_IOR)


def mesh_prim_names(meshes) -> list[str]:
    """Prim names of obstacle meshes from their scene names: made valid USD identifiers
    (``Tf.MakeValidIdentifier``: a character that may not be in one becomes ``_``, a leading digit too) and
    unique (``name``, ``name_1``, ...), never one of the box obstacles' ``Obstacle_NN``; an empty name becomes
    ``Mesh_NN``."""
    from pxr import Tf  # noqa: PLC0415

    used: set[str] = set()
    out = []
    for i, mesh in enumerate(meshes):
        base = Tf.MakeValidIdentifier(str(mesh.name)) if str(mesh.name).strip() else f"Mesh_{i:02d}"
        if re.fullmatch(r"Obstacle_\d+", base):
            base = f"Mesh_{base}"
        name, k = base, 0
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        out.append(name)
    return out


def bind_material(prim, material) -> None:
    from pxr import UsdShade  # noqa: PLC0415

    UsdShade.MaterialBindingAPI.Apply(prim.GetPrim()).Bind(material)


def define_tank(stage, geometry: SceneGeometry) -> None:
    """The floor, the back wall (-z) and both end walls (-x, +x) as a visible, inward-facing
    mesh with a translucent material that leaves the front and the top open for a camera;
    the whole tank (5 faces, open top) as a guide-purpose mesh for viewers that show guides.
    In 2D the tank is drawn one particle diameter deep (:func:`display_box`)."""
    Gf, _, _, UsdGeom, Vt = pxr()
    tank = display_box(geometry.tank, geometry)
    tank_xf = UsdGeom.Xform.Define(stage, TANK_PATH)
    walls = define_box_mesh(stage, TANK_PATH + "/Walls", tank, WALL_FACES, True, WALL_COLOR)
    walls.CreateDisplayOpacityAttr().Set(Vt.FloatArray([WALL_OPACITY]))
    bind_material(walls, wall_material(stage))
    outline = define_box_mesh(stage, TANK_PATH + "/Outline", tank, ("-y", "+x", "-x", "+z", "-z"), True, OUTLINE_COLOR)
    outline.CreatePurposeAttr().Set(UsdGeom.Tokens.guide)
    tank_xf.GetPrim().SetCustomDataByKey("box", {"lo": Gf.Vec3d(*tank.lo), "hi": Gf.Vec3d(*tank.hi)})



def define_obstacles(stage, geometry: SceneGeometry) -> None:
    """Closed, outward-facing, opaque boxes with a material; a moving one animated (:func:`animate`)."""
    _, _, _, UsdGeom, Vt = pxr()
    UsdGeom.Xform.Define(stage, OBSTACLES_PATH)
    obstacles = [display_box(b, geometry) for b in geometry.obstacles]
    material = (define_material(stage, "Obstacle", OBSTACLE_COLOR, roughness=0.6)
                if obstacles or geometry.obstacle_meshes else None)
    motions = {m.target: m for m in geometry.motions}
    for i, box in enumerate(obstacles):
        motion = motions.get(f"obstacles[{i}]")
        if motion is not None:  # points about the centre; the transform puts them in place
            c = tuple(float(v) for v in motion.center)
            box = Box(tuple(a - b for a, b in zip(box.lo, c)), tuple(a - b for a, b in zip(box.hi, c)))
        m = define_box_mesh(stage, f"{OBSTACLES_PATH}/Obstacle_{i:02d}", box, ("-x", "+x", "-y", "+y", "-z", "+z"),
                            False, OBSTACLE_COLOR)
        m.CreateDisplayOpacityAttr().Set(Vt.FloatArray([1.0]))
        bind_material(m, material)
        if motion is not None:
            animate(m, motion)


def animate(prim, motion) -> None:
    """Time samples of a moving obstacle's transform at every frame k (time code k): ``xformOp:translate``
    = c + T_k and ``xformOp:orient`` = q_k, on points given about the centre c (so that world = c + R (p - c) + T).
    customData ``motion``: the scene field it moves and c."""
    Gf = pxr()[0]
    t_op = prim.AddTranslateOp()
    r_op = prim.AddOrientOp()
    c = np.asarray(motion.center, dtype=np.float64)
    for k, (tr, q) in enumerate(zip(motion.translations, motion.rotations)):
        t_op.Set(Gf.Vec3d(*(c + tr).tolist()), float(k))
        r_op.Set(Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])), float(k))
    prim.GetPrim().SetCustomDataByKey("motion", {"target": str(motion.target), "center": Gf.Vec3d(*c.tolist())})


def define_triangle_mesh(stage, path: str, mesh, color, opacity: float | None = None, motion=None):
    """A placed :class:`~warp_pcisph.geometry.meshes.TriMesh` as a ``UsdGeom.Mesh`` [m] (its name and source in
    customData), animated with ``motion`` (:func:`animate`; then its points are about the motion's centre)."""
    _, _, _, UsdGeom, Vt = pxr()
    prim = UsdGeom.Mesh.Define(stage, path)
    pts = np.ascontiguousarray(mesh.points - (0.0 if motion is None else np.asarray(motion.center)), dtype=np.float32)
    prim.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    prim.CreateFaceVertexCountsAttr().Set(Vt.IntArray([3] * len(mesh.triangles)))
    prim.CreateFaceVertexIndicesAttr().Set(
        Vt.IntArray.FromNumpy(np.ascontiguousarray(mesh.triangles, dtype=np.int32).reshape(-1)))
    prim.CreateExtentAttr().Set(vec3f_list([pts.min(axis=0), pts.max(axis=0)]))
    prim.CreateSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)
    prim.CreateDisplayColorAttr().Set(vec3f_list([color]))
    if opacity is not None:
        prim.CreateDisplayOpacityAttr().Set(Vt.FloatArray([opacity]))
        prim.CreateDoubleSidedAttr().Set(True)
    prim.GetPrim().SetCustomDataByKey("name", str(mesh.name))
    prim.GetPrim().SetCustomDataByKey("source", str(mesh.source))
    if motion is not None:
        animate(prim, motion)
    return prim


def define_meshes(stage, geometry: SceneGeometry) -> None:
    """Obstacle meshes under ``/World/Obstacles/NAME`` (:func:`mesh_prim_names`) and the container mesh at
    ``/World/Container``, with the materials of the box obstacles and walls."""
    if geometry.obstacle_meshes:
        material = define_material(stage, "Obstacle", OBSTACLE_COLOR, roughness=0.6)
        motions = {m.target: m for m in geometry.motions}
        names = mesh_prim_names(geometry.obstacle_meshes)
        for i, mesh in enumerate(geometry.obstacle_meshes):
            prim = define_triangle_mesh(stage, f"{OBSTACLES_PATH}/{names[i]}", mesh, OBSTACLE_COLOR, opacity=1.0,
                                        motion=motions.get(f"obstacle_meshes[{i}]"))
            bind_material(prim, material)
    if geometry.container_mesh is not None:
        prim = define_triangle_mesh(stage, CONTAINER_PATH, geometry.container_mesh, WALL_COLOR, opacity=WALL_OPACITY)
        bind_material(prim, wall_material(stage))


def boundary_layer(geometry: SceneGeometry, points: bool):
    """Static boundary particles in their own crate layer (the root references it); returns the layer."""
    Gf, Sdf, Usd, UsdGeom, Vt = pxr()
    bp = np.ascontiguousarray(np.asarray(geometry.boundary_positions, dtype=np.float32).reshape(-1, 3))
    r = float(geometry.particle_radius)
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    stage = Usd.Stage.Open(layer)
    stage.SetMetadata("metersPerUnit", 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    grey = Vt.Vec3fArray([Gf.Vec3f(*BOUNDARY_COLOR)])
    if points:
        prim = UsdGeom.Points.Define(stage, "/Boundary")
        prim.CreatePointsAttr().Set(Vt.Vec3fArray.FromNumpy(bp))
        prim.CreateWidthsAttr().Set(Vt.FloatArray([2.0 * r]))
        prim.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    else:
        prim = UsdGeom.PointInstancer.Define(stage, "/Boundary")
        sphere = UsdGeom.Sphere.Define(stage, "/Boundary/Prototypes/Sphere")
        sphere.CreateRadiusAttr().Set(r)
        sphere.CreateExtentAttr().Set(Vt.Vec3fArray([Gf.Vec3f(-r, -r, -r), Gf.Vec3f(r, r, r)]))
        prim.CreatePrototypesRel().SetTargets([sphere.GetPath()])
        prim.CreatePositionsAttr().Set(Vt.Vec3fArray.FromNumpy(bp))
        prim.CreateProtoIndicesAttr().Set(Vt.IntArray.FromNumpy(np.zeros(len(bp), dtype=np.int32)))
        prim.CreateIdsAttr().Set(Vt.Int64Array.FromNumpy(np.arange(len(bp), dtype=np.int64)))
    UsdGeom.PrimvarsAPI(prim).CreatePrimvar(
        "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.constant
    ).Set(grey)
    if len(bp):
        lo, hi = bp.min(axis=0) - r, bp.max(axis=0) + r
    else:
        lo = hi = np.zeros(3, dtype=np.float32)
    prim.CreateExtentAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    stage.SetDefaultPrim(prim.GetPrim())
    del stage
    return layer

