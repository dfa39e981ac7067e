"""A picture of one frame of a run without Blender: ``warp-pcisph preview FILE.usd -o out.png``.

The frame's free-surface mesh (when the file has one) is ray cast together with the tank's walls and
the obstacles (:mod:`warp_pcisph.render.trace`, one ``wp.Mesh`` query per pixel, chunked over the CPU
cores); without a surface the particles are splatted as discs of their radius, coloured by speed
(viridis, the file's ``displayColor``) and depth-tested against the walls. The camera is the one
``warp-pcisph blender`` places: in front of the tank's open side (+z), raised 25° and turned 20°,
framing the tank. The image is written as an sRGB PNG (:mod:`warp_pcisph.render.png`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..export.cache import open_cache, read_geometry
from ..export.schema import OBSTACLES_PATH, SURFACE_PATH, TANK_PATH, pxr
from .png import write_png

FOAM_SPEED = (2.0, 4.0)
"""[m/s]: the surface is drawn whiter from the first speed on and as foam from the second."""


@dataclass
class Camera:
    """A pinhole camera [m]: position, unit forward/right/up vectors, vertical field of view [rad]."""

    origin: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    fov_y: float

    def rays(self, width: int, height: int) -> np.ndarray:
        """Unit directions through the pixel centres, row by row from the top, ``(H*W, 3)`` float32."""
        t = math.tan(self.fov_y / 2)
        xs = ((np.arange(width) + 0.5) / width * 2 - 1) * t * width / height
        ys = (1 - (np.arange(height) + 0.5) / height * 2) * t
        d = (self.forward[None, None] + xs[None, :, None] * self.right[None, None]
             + ys[:, None, None] * self.up[None, None])
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        return np.ascontiguousarray(d.reshape(-1, 3), dtype=np.float32)

    def project(self, x: np.ndarray, width: int, height: int):
        """Pixel coordinates (column, row) and distance along the view axis of points ``(N, 3)``."""
        rel = x - self.origin
        z = rel @ self.forward
        t = math.tan(self.fov_y / 2)
        zs = np.maximum(z, 1e-6)
        col = ((rel @ self.right) / zs / (t * width / height) + 1) / 2 * width - 0.5
        row = (1 - (rel @ self.up) / zs / t) / 2 * height - 0.5
        return col, row, z


def frame_camera(lo, hi, aspect: float, elevation_deg: float = 25.0, azimuth_deg: float = -20.0) -> Camera:
    """The camera that fits the box ``lo..hi`` (Y up; the open side at +z) into the view: on the box's
    bounding sphere's centre, from the direction (elevation, azimuth), 40 mm lens on a 36 mm sensor as
    Blender's default camera (horizontal fit)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
    fov_x = 2 * math.atan(18.0 / 40.0)
    fov_y = 2 * math.atan(math.tan(fov_x / 2) / aspect) if aspect >= 1 else fov_x
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    direction = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    dist = 1.05 * radius / math.sin(min(fov_x, fov_y) / 2)
    forward = -direction
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    return Camera(centre + dist * direction, forward, right, np.cross(right, forward), fov_y)


def _mesh_at(prim, k: float):
    """World points and triangles of a ``UsdGeom.Mesh`` at time code k (fans of its polygons)."""
    _, _, Usd, UsdGeom, _ = pxr()
    mesh = UsdGeom.Mesh(prim)
    pts = mesh.GetPointsAttr().Get(k)
    counts = mesh.GetFaceVertexCountsAttr().Get(k)
    idx = mesh.GetFaceVertexIndicesAttr().Get(k)
    if pts is None or counts is None or idx is None or len(pts) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)
    pts = np.asarray(pts, np.float64)
    m = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(k)), np.float64)
    pts = pts @ m[:3, :3] + m[3, :3]
    counts, idx = np.asarray(counts, np.int64), np.asarray(idx, np.int64)
    if np.all(counts == 3):
        return pts.astype(np.float32), idx.reshape(-1, 3).astype(np.int32)
    tris, start = [], 0
    for c in counts:
        tris += [(idx[start], idx[start + j], idx[start + j + 1]) for j in range(1, c - 1)]
        start += c
    return pts.astype(np.float32), np.asarray(tris, np.int32).reshape(-1, 3)


@dataclass
class FrameScene:
    """What the preview draws of one frame: triangle soups per kind and the particles."""

    index: int
    parts: list  # (points, triangles, kind, vertex normals or None, vertex speeds or None)
    positions: np.ndarray
    speed: np.ndarray
    radius: float
    lo: np.ndarray
    hi: np.ndarray
    speed_range: tuple[float, float]


def read_frame(path, frame: int | None = None) -> FrameScene:
    """The frame ``frame`` (default: the last one written) of a warp-pcisph USD file."""
    from .trace import KIND_OBSTACLE, KIND_WALL, KIND_WATER

    stage, fluid = open_cache(path)
    geometry = read_geometry(stage)
    last = int(stage.GetEndTimeCode())
    k = last if frame is None else int(frame)
    if not 0 <= k <= last:
        raise InputError(f"--frame: {frame!r} is not a frame of '{path}' (0..{last})")
    parts = []
    for prim in (stage.GetPrimAtPath(TANK_PATH + "/Walls"), stage.GetPrimAtPath("/World/Container")):
        if prim:
            parts.append((*_mesh_at(prim, k), KIND_WALL, None, None))
    obstacles = stage.GetPrimAtPath(OBSTACLES_PATH)
    for child in obstacles.GetChildren() if obstacles else []:
        parts.append((*_mesh_at(child, k), KIND_OBSTACLE, None, None))
    surface = stage.GetPrimAtPath(SURFACE_PATH)
    if surface:
        pts, tris = _mesh_at(surface, k)
        if len(tris):
            normals = np.asarray(surface.GetAttribute("normals").Get(k), np.float32).reshape(-1, 3)
            speed = surface.GetAttribute("primvars:speed").Get(k)
            speed = np.zeros(len(pts), np.float32) if speed is None else np.asarray(speed, np.float32)
            parts.append((pts, tris, KIND_WATER, normals, speed))
    pos_name = "points" if fluid.GetTypeName() == "Points" else "positions"
    x = fluid.GetAttribute(pos_name).Get(k)
    x = np.zeros((0, 3), np.float32) if x is None else np.asarray(x, np.float32).reshape(-1, 3)
    sp = fluid.GetAttribute("primvars:speed").Get(k)
    sp = np.zeros(len(x), np.float32) if sp is None else np.asarray(sp, np.float32)
    rng = fluid.GetAttribute("primvars:displayColor").GetCustomDataByKey("speedRange") or (0.0, 1.0)
    tank = geometry.tank
    r = float(geometry.particle_radius)
    lo, hi = np.asarray(tank.lo, np.float64), np.asarray(tank.hi, np.float64)
    if geometry_is_flat(lo, hi):
        lo, hi = lo - [0, 0, r], hi + [0, 0, r]
    return FrameScene(k, parts, x, sp, r, lo, hi, (float(rng[0]), float(rng[1])))


def geometry_is_flat(lo, hi) -> bool:
    return float(hi[2] - lo[2]) <= 0.0


def _scene_mesh(parts, device):
    """One ``wp.Mesh`` of every part, with per-face kinds, per-vertex normals and foam weights."""
    import warp as wp

    pts, tris, kinds, normals, foam, base = [], [], [], [], [], 0
    lo, hi = FOAM_SPEED
    for p, t, kind, n, sp in parts:
        if not len(t):
            continue
        pts.append(p)
        tris.append(t + base)
        kinds.append(np.full(len(t), kind, np.int32))
        normals.append(np.zeros_like(p) if n is None or len(n) != len(p) else n)
        foam.append(np.zeros(len(p), np.float32) if sp is None else np.clip((sp - lo) / (hi - lo), 0.0, 1.0) ** 2)
        base += len(p)
    if not pts:
        return None
    points = wp.array(np.concatenate(pts).astype(np.float32), dtype=wp.vec3, device=device)
    indices = wp.array(np.concatenate(tris).reshape(-1).astype(np.int32), dtype=wp.int32, device=device)
    mesh = wp.Mesh(points=points, indices=indices)
    return (mesh, wp.array(np.concatenate(kinds), dtype=wp.int32, device=device),
            wp.array(np.concatenate(normals).astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(np.concatenate(foam).astype(np.float32), dtype=wp.float32, device=device), indices, points)


def _splat(image, depth, scene: FrameScene, camera: Camera, width: int, height: int) -> None:
    """Particles as discs of their projected radius, nearest first, coloured by speed (linear viridis)."""
    from ..export.colormap import speed_colors

    if not len(scene.positions):
        return
    col, row, z = camera.project(scene.positions.astype(np.float64), width, height)
    px_per_m = height / (2 * math.tan(camera.fov_y / 2)) / np.maximum(z, 1e-6)
    rad = np.clip(scene.radius * px_per_m, 0.7, 12.0)
    colors = speed_colors(scene.speed, *scene.speed_range)
    reach = int(math.ceil(rad.max()))
    dy, dx = np.mgrid[-reach:reach + 1, -reach:reach + 1]
    dx, dy = dx.reshape(-1), dy.reshape(-1)
    ci, ri = np.round(col).astype(np.int64), np.round(row).astype(np.int64)
    keep = (z > 0)
    for ox, oy in zip(dx, dy):  # one vectorised pass per pixel offset of the disc
        c, r = ci + ox, ri + oy
        m = keep & (ox * ox + oy * oy <= rad * rad) & (c >= 0) & (c < width) & (r >= 0) & (r < height)
        if not m.any():
            continue
        flat = r[m] * width + c[m]
        zz = z[m]
        shade = np.sqrt(np.clip(1.0 - (ox * ox + oy * oy) / (rad[m] ** 2), 0.0, 1.0))[:, None]
        order = np.argsort(-zz, kind="stable")  # far first: the nearest write wins
        flat, zz, cc = flat[order], zz[order], (colors[m] * (0.35 + 0.65 * shade))[order]
        closer = zz < depth[flat]
        image[flat[closer]] = cc[closer]
        depth[flat[closer]] = zz[closer]


def render_preview(scene: FrameScene, width: int = 960, height: int = 540, threads: int | None = None):
    """The frame as an ``(H, W, 3)`` linear-RGB float image: the surface ray cast, or the particles splatted
    when the frame has no surface. ``threads``: CPU chunks (default: every core)."""
    import warp as wp

    from ..sph.launcher import Launcher, default_thread_count
    from .trace import KIND_WATER, trace_kernel

    wp.init()
    device = wp.get_device("cpu")
    camera = frame_camera(scene.lo, scene.hi, width / height)
    rays = camera.rays(width, height)
    n = width * height
    image = np.empty((n, 3), np.float32)
    depth = np.full(n, np.inf, np.float32)
    built = _scene_mesh(scene.parts, device)
    if built is not None:
        mesh, kinds, normals, foam, indices, _points = built
        color = wp.empty(n, dtype=wp.vec3, device=device)
        dist = wp.empty(n, dtype=wp.float32, device=device)
        light = wp.vec3(*(np.array([0.35, 0.85, 0.4]) / np.linalg.norm([0.35, 0.85, 0.4])))
        launcher = Launcher(device, threads or default_thread_count())
        try:
            launcher.launch(trace_kernel, n, [mesh.id, kinds, normals, foam, indices, wp.vec3(*camera.origin),
                                              wp.array(rays, dtype=wp.vec3, device=device), light,
                                              wp.vec3(0.0, 1.0, 0.0), color, dist])
        finally:
            launcher.close()
        image[:] = color.numpy()
        depth[:] = dist.numpy()
        has_water = any(kind == KIND_WATER and len(t) for _, t, kind, _, _ in scene.parts)
    else:
        has_water = False
        up = np.clip(0.5 + 0.5 * rays[:, 1], 0.0, 1.0)[:, None]
        image[:] = np.array([0.05, 0.05, 0.06]) * (1 - up) + np.array([0.20, 0.28, 0.40]) * up
    if not has_water:
        depth = np.where(np.isfinite(depth) & (depth < 1e29), depth * (rays @ camera.forward), np.inf)
        _splat(image, depth, scene, camera, width, height)
    return image.reshape(height, width, 3)


def preview(path, out, frame: int | None = None, width: int = 960, height: int = 540,
            threads: int | None = None) -> FrameScene:
    """Write a PNG of frame ``frame`` (default: the last) of the USD file ``path`` to ``out``; returns what was
    drawn."""
    if str(out).lower().endswith(".png") is False:
        raise InputError(f"-o: {os.fspath(out)!r} must end in .png")
    for name, v in (("--width", width), ("--height", height)):
        if not isinstance(v, int) or not 16 <= v <= 8192:
            raise InputError(f"{name}: {v!r} must be a whole number of pixels in 16..8192")
    scene = read_frame(path, frame)
    write_png(out, render_preview(scene, width, height, threads))
    return scene
