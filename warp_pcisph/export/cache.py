"""Working on a finished particle cache: read its frames back, mesh it, pack it into one file.

* :func:`read_frames` yields :class:`~warp_pcisph.util.frame.Frame` objects from a stage written
  by :class:`~warp_pcisph.export.usd.UsdExporter`, opening one frame layer at a time.
* :func:`mesh_cache` writes a new stage with the particles and the free-surface mesh of
  every frame (``warp-pcisph surface``).
* :func:`pack` writes one self-contained file (``warp-pcisph pack``): a flattened crate
  layer (``.usdc``/``.usd``) or a ``.usdz`` package holding one.
"""

from __future__ import annotations

import os
import pathlib
import tempfile
from collections.abc import Iterator

import numpy as np

from ..errors import InputError
from ..util import inputs
from ..util.frame import Box, Frame, SceneGeometry
from .schema import BOUNDARY_PATH, FLUID_PATH, OBSTACLES_PATH, SUFFIXES, TANK_PATH, pxr


def open_cache(path):
    """The stage and its fluid prim; InputError when the file is not one of ours."""
    _, _, Usd, UsdGeom, _ = pxr()
    p = pathlib.Path(os.fspath(path))
    if not p.is_file():
        raise InputError(f"file: '{p}' does not exist or is not a file")
    try:
        stage = Usd.Stage.Open(str(p))
    except Exception as e:  # pxr raises Tf.ErrorException for unreadable files
        raise InputError(f"file: '{p}' is not a readable USD stage ({str(e).strip().splitlines()[-1]})") from None
    fluid = stage.GetPrimAtPath(FLUID_PATH) if stage else None
    if not fluid or not (fluid.IsA(UsdGeom.PointInstancer) or fluid.IsA(UsdGeom.Points)):
        raise InputError(f"file: '{p}' has no particle prim at {FLUID_PATH} (not written by warp-pcisph)")
    return stage, fluid


def read_geometry(stage) -> SceneGeometry:
    """The static scene description recorded in the stage (tank box, obstacles, radius, fps)."""
    _, _, _, UsdGeom, _ = pxr()
    data = dict(stage.GetRootLayer().customLayerData)
    radius = float(data.get("particleRadius", 0.0)) or float(
        stage.GetPrimAtPath(FLUID_PATH).GetCustomDataByKey("particleRadius") or 0.0
    )
    if radius <= 0:
        raise InputError("file: no particle radius recorded (customLayerData particleRadius)")
    box = stage.GetPrimAtPath(TANK_PATH).GetCustomDataByKey("box") if stage.GetPrimAtPath(TANK_PATH) else None
    if box:
        tank = Box(tuple(map(float, box["lo"])), tuple(map(float, box["hi"])))
    else:
        tank = Box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    obstacles = []
    parent = stage.GetPrimAtPath(OBSTACLES_PATH)
    for child in parent.GetChildren() if parent else []:
        ext = UsdGeom.Mesh(child).GetExtentAttr().Get() if child.IsA(UsdGeom.Mesh) else None
        if ext is not None and len(ext) == 2:
            c = np.asarray((child.GetCustomDataByKey("motion") or {}).get("center", (0.0, 0.0, 0.0)),
                           dtype=np.float64)  # moving: about c
            obstacles.append(Box(tuple(map(float, np.asarray(ext[0]) + c)), tuple(map(float, np.asarray(ext[1]) + c))))
    boundary = np.zeros((0, 3), dtype=np.float32)
    bprim = stage.GetPrimAtPath(BOUNDARY_PATH)
    if bprim:
        attr = bprim.GetAttribute("points" if bprim.IsA(UsdGeom.Points) else "positions")
        if attr and attr.HasValue():
            boundary = np.asarray(attr.Get(), dtype=np.float32).reshape(-1, 3)
    return SceneGeometry(
        name=str(data.get("scene", pathlib.Path(stage.GetRootLayer().realPath).stem)),
        tank=tank,
        obstacles=tuple(obstacles),
        particle_radius=radius,
        boundary_positions=boundary,
        fps=float(stage.GetTimeCodesPerSecond()),
    )


def _frame_from(get, index: int, tcps: float, pos_name: str) -> Frame:
    pos = np.asarray(get(pos_name), dtype=np.float32).reshape(-1, 3)
    n = len(pos)

    def arr(name, shape, dtype, default=0.0):
        v = get(name)
        return (np.asarray(v, dtype=dtype).reshape(shape) if v is not None and len(v) == n
                else np.full(shape, default, dtype))

    ids = get("ids")
    return Frame(
        index=index,
        time=index / tcps,
        positions=pos,
        velocities=arr("velocities", (n, 3), np.float32),
        density=arr("primvars:density", (n,), np.float32),
        pressure=arr("primvars:pressure", (n,), np.float32),
        ids=np.asarray(ids, dtype=np.int32) if ids is not None and len(ids) == n else np.arange(n, dtype=np.int32),
    )


def read_frames(stage, fluid) -> Iterator[Frame]:
    """Every frame of the cache in order; with value clips one frame layer is open at a time."""
    _, Sdf, Usd, UsdGeom, _ = pxr()
    pos_name = "points" if fluid.IsA(UsdGeom.Points) else "positions"
    tcps = float(stage.GetTimeCodesPerSecond()) or 1.0
    clips = Usd.ClipsAPI(fluid)
    assets = list(clips.ComputeClipAssetPaths() or []) if "default" in (clips.GetClips() or {}) else []
    root = stage.GetRootLayer()
    if not assets:
        attr = fluid.GetAttribute(pos_name)
        for t in attr.GetTimeSamples() if attr else []:
            yield _frame_from(lambda name, t=t: fluid.GetAttribute(name).Get(t) if fluid.GetAttribute(name) else None,
                              int(round(t)), tcps, pos_name)
        return
    prim_path = Sdf.Path(clips.GetClipPrimPath() or str(fluid.GetPath()))
    for asset in assets:
        fpath = asset.resolvedPath or root.ComputeAbsolutePath(asset.path)
        layer = Sdf.Layer.FindOrOpen(str(fpath)) if os.path.isfile(fpath) else None
        if layer is None:
            continue
        for t in layer.ListTimeSamplesForPath(prim_path.AppendProperty(pos_name)):
            def get(name, t=t, layer=layer):
                path = prim_path.AppendProperty(name)
                return layer.QueryTimeSample(path, t) if layer.GetAttributeAtPath(path) else None

            yield _frame_from(get, int(round(t)), tcps, pos_name)
        del layer


def mesh_cache(src, out, reconstructor, *, points_twin: bool = True, progress=None) -> int:
    """Write ``out``: the particles of ``src`` plus the free surface of every frame; returns frames written."""
    from .usd import UsdExporter

    stage, fluid = open_cache(src)
    _, _, _, UsdGeom, _ = pxr()
    out_path = inputs.writable_file("--out", out, SUFFIXES)
    if out_path.resolve() == pathlib.Path(os.fspath(src)).resolve():
        raise InputError(f"--out: '{out_path}' is the input file; choose another name")
    geometry = read_geometry(stage)
    with UsdExporter(out_path, geometry, points=fluid.IsA(UsdGeom.Points), points_twin=points_twin,
                     boundary_particles=bool(len(geometry.boundary_positions)), surface=reconstructor) as ex:
        for frame in read_frames(stage, fluid):
            ex.write_frame(frame)
            if progress is not None:
                progress(frame, ex)
        return ex.frames_written


def pack(src, out=None) -> pathlib.Path:
    """One self-contained file with every frame: ``.usdz`` (default) or a flattened ``.usdc``/``.usd``."""
    stage, _ = open_cache(src)
    src = pathlib.Path(os.fspath(src))
    out = pathlib.Path(os.fspath(out)) if out else src.with_suffix(".usdz")
    out = inputs.writable_file("OUT", out, (".usdz", ".usdc", ".usd"))
    if out.resolve() == src.resolve():
        raise InputError(f"OUT: '{out}' is the input file; choose another name")
    flat = stage.Flatten()  # value clips are baked into time samples: every frame in one layer
    if out.suffix.lower() != ".usdz":
        if not flat.Export(str(out), args={"format": "usdc"}):
            raise OSError(f"could not write '{out}'")
        return out
    from pxr import Sdf, UsdUtils  # noqa: PLC0415

    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".pack-") as tmp:
        inner = pathlib.Path(tmp) / (out.stem + ".usdc")
        if not flat.Export(str(inner)):
            raise OSError(f"could not write '{inner}'")
        del flat
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(out)):
            raise OSError(f"could not write '{out}'")
    return out
