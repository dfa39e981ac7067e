"""Streaming USD exporter for SPH runs.

Layout on disk (see ``docs/usd_layout.md``)::

    NAME.usd                  root layer, rewritten atomically after every frame
    NAME.frames/manifest.usda value-clip manifest: the animated attributes and their types
    NAME.frames/boundary.usdc boundary particles (only with ``boundary_particles=True``)
    NAME.frames/frame.000123.usdc   one crate layer per frame: that frame's time samples only

The root layer holds the stage metadata, the static geometry (tank, obstacles, the
fluid prim with its prototype and attribute declarations) and value-clip metadata on
``/World/Fluid`` that covers exactly the frame layers finished so far: a clip template
(``frame.######.usdc`` from the first to the last finished frame, constant size however
many frames) while frame indices are evenly spaced, else explicit clip lists. Each frame layer
is saved completely (temp file + ``os.replace``) before the root that references it is
rewritten (again temp file + ``os.replace``), so a run that is interrupted or killed at
any point leaves a root file that opens and holds every frame completed before.

The writer keeps no frame layer alive after ``write_frame`` returns: memory does not
grow with the number of frames (the writer remembers one int per frame; the root stays
a few KiB with a clip template).
"""

from __future__ import annotations

import math
import os
import pathlib

import numpy as np

from .. import inputs
from ..errors import InputError
from ..frame import Frame, SceneGeometry
from .colormap import VIRIDIS, speed_colors
from .schema import BOUNDARY_LAYER_NAME, BOUNDARY_PATH, FLUID_PATH, FRAME_FILE_RE, FRAME_TEMPLATE, FRAMES_SUFFIX
from .schema import MANIFEST_NAME, SUFFIXES, WORLD_PATH, frame_file_name, pxr
from .static import boundary_layer, define_meshes, define_obstacles, define_tank, vec3f_list

__all__ = ["UsdExporter", "check_output_path", "speed_colors", "VIRIDIS"]

GRAVITY = 9.81  # [m/s^2], only for the default speed range of the colour map


def check_output_path(path) -> pathlib.Path:
    """Validate an output path for :class:`UsdExporter`; returns it as an absolute path.

    Raises:
        InputError: the extension is not .usd/.usdc/.usda, the folder is missing, is not a
            folder, or is not writable, or the path itself is a folder.
    """
    return inputs.writable_file("--out", path, SUFFIXES)


class UsdExporter:
    """Write a run to a USD stage, one frame at a time.

    Args:
        path: root file, ``.usd``/``.usdc`` (binary crate) or ``.usda`` (text). Frame layers
            go to the folder ``<stem>.frames`` beside it and are always crate.
        geometry: the scene's static description.
        boundary_particles: also write the boundary particles (static) at ``/World/Boundary``.
        points: write ``UsdGeom.Points`` (with widths) instead of ``UsdGeom.PointInstancer``.
        speed_range: ``(vmin, vmax)`` [m/s] of the displayColor colour map; default
            ``(0, sqrt(2 g H))`` with H the tank height (free-fall speed over the tank).

    The constructor validates the path, then writes an empty but valid stage (static
    geometry, no frames). After every :meth:`write_frame` the root file is a valid stage
    holding all frames written so far.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        geometry: SceneGeometry,
        *,
        boundary_particles: bool = False,
        points: bool = False,
        speed_range: tuple[float, float] | None = None,
    ):
        self.path = check_output_path(path)
        Gf, Sdf, Usd, UsdGeom, Vt = pxr()
        fps = float(geometry.fps)
        if not math.isfinite(fps) or fps <= 0:
            raise InputError(f"fps: {geometry.fps!r} must be a positive number")
        r = float(geometry.particle_radius)
        if not math.isfinite(r) or r <= 0:
            raise InputError(f"particle_radius: {geometry.particle_radius!r} must be a positive number")
        self.geometry = geometry
        self.fps = fps
        self.points = bool(points)
        self.boundary_particles = bool(boundary_particles)
        if speed_range is None:
            height = max(float(geometry.tank.hi[1] - geometry.tank.lo[1]), r)
            speed_range = (0.0, math.sqrt(2.0 * GRAVITY * height))
        vmin, vmax = (float(speed_range[0]), float(speed_range[1]))
        if not (math.isfinite(vmin) and math.isfinite(vmax) and vmax > vmin):
            raise InputError(f"speed_range: {speed_range!r} must be two finite numbers with max > min")
        self.speed_range = (vmin, vmax)
        self._binary_root = self.path.suffix.lower() != ".usda"

        self.frames_dir = self.path.with_name(self.path.stem + FRAMES_SUFFIX)
        if self.frames_dir.exists() and not self.frames_dir.is_dir():
            raise InputError(f"--out: '{self.frames_dir}' (frame folder) exists and is not a folder")
        self.frames_dir.mkdir(exist_ok=True)
        self._rel_dir = "./" + self.frames_dir.name
        self._clean_stale_files()

        self._frames: list[int] = []  # index (= time code) of each finished frame
        self._uniform = True  # finished frame indices are evenly spaced (clip template)
        self._closed = False
        self._fluid_attr_paths = {}
        self._write_manifest()
        if self.boundary_particles:
            self._atomic_export(boundary_layer(self.geometry, self.points), self.frames_dir / BOUNDARY_LAYER_NAME, "usdc")
        self._root = self._build_root_layer()
        self._fluid_spec = self._root.GetPrimAtPath(Sdf.Path(FLUID_PATH))
        self._write_root(self._frames, True)

    # ------------------------------------------------------------------ public API
    @property
    def frames_written(self) -> int:
        """Number of frames the root file on disk references."""
        return len(self._frames)

    @property
    def last_frame_index(self) -> int | None:
        return self._frames[-1] if self._frames else None

    def write_frame(self, frame: Frame) -> None:
        """Write one frame; on return the root file holds it (and all earlier ones)."""
        if self._closed:
            raise RuntimeError("UsdExporter.write_frame called after close()")
        index = int(frame.index)
        if index < 0:
            raise ValueError(f"frame.index: {index} must be >= 0")
        frames = self._frames
        if frames and index <= frames[-1]:
            raise ValueError(f"frame.index: {index} must be greater than the last frame written ({frames[-1]})")
        self._write_frame_layer(frame, index, self.frames_dir / self._frame_name(index))
        uniform = self._uniform and (len(frames) < 2 or index - frames[-1] == frames[1] - frames[0])
        self._write_root(frames + [index], uniform)
        # commit point: the root on disk now references this frame
        frames.append(index)
        self._uniform = uniform

    def close(self) -> None:
        """Finalise: rewrite the root from the frames completed so far. Idempotent."""
        if self._closed:
            return
        self._closed = True
        f = self._frames
        self._write_root(f, all(b - a == f[1] - f[0] for a, b in zip(f, f[1:])))
        self._root = None
        self._fluid_spec = None

    def __enter__(self) -> UsdExporter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _frame_name(index: int) -> str:
        return frame_file_name(index)

    def _clean_stale_files(self) -> None:
        """Remove frame layers and temp files of an earlier run with the same name."""
        for f in self.frames_dir.iterdir():
            if FRAME_FILE_RE.match(f.name) or f.name.startswith(".tmp-"):
                try:
                    f.unlink()
                except OSError:
                    pass
        prefix = f".{self.path.name}.tmp-"
        for f in self.path.parent.iterdir():
            if f.name.startswith(prefix):
                try:
                    f.unlink()
                except OSError:
                    pass

    def _animated_attrs(self):
        """(name, Sdf type, interpolation or None, units) of the per-frame attributes."""
        _, Sdf, _, _, _ = pxr()
        T = Sdf.ValueTypeNames
        pos = "points" if self.points else "positions"
        attrs = [
            (pos, T.Point3fArray, None),
            ("velocities", T.Vector3fArray, None),
            ("ids", T.Int64Array, None),
            ("extent", T.Float3Array, None),
        ]
        if not self.points:
            attrs.append(("protoIndices", T.IntArray, None))
        attrs += [
            ("primvars:density", T.FloatArray, "vertex"),
            ("primvars:pressure", T.FloatArray, "vertex"),
            ("primvars:speed", T.FloatArray, "vertex"),
            ("primvars:displayColor", T.Color3fArray, "vertex"),
        ]
        return attrs

    def _atomic_export(self, layer, final: pathlib.Path, fmt: str) -> None:
        tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}{final.suffix}")
        try:
            if not layer.Export(str(tmp), args={"format": fmt} if final.suffix == ".usd" else {}):
                raise OSError(f"could not write USD layer '{tmp}'")
            os.replace(tmp, final)
        except BaseException:
            try:
                tmp.unlink()
            except OSError:
                pass
            raise

    def _set_layer_times(self, layer, start: float, end: float) -> None:
        layer.startTimeCode = start
        layer.endTimeCode = end
        layer.timeCodesPerSecond = self.fps
        layer.framesPerSecond = self.fps

    def _write_manifest(self) -> None:
        _, Sdf, _, _, _ = pxr()
        layer = Sdf.Layer.CreateAnonymous(".usda")
        layer.comment = "value-clip manifest of /World/Fluid: the attributes the frame layers animate"
        world = Sdf.PrimSpec(layer, "World", Sdf.SpecifierOver)
        fluid = Sdf.PrimSpec(world, "Fluid", Sdf.SpecifierOver)
        for name, tname, _ in self._animated_attrs():
            Sdf.AttributeSpec(fluid, name, tname)
        self._atomic_export(layer, self.frames_dir / MANIFEST_NAME, "usda")

    def _build_root_layer(self):
        """The root layer: stage metadata, tank, obstacles, the fluid prim's declarations."""
        _, Sdf, Usd, _, _ = pxr()
        # own the layer (a stage's GetRootLayer() is only a weak handle)
        layer = Sdf.Layer.CreateAnonymous(".usdc" if self._binary_root else ".usda")
        stage = Usd.Stage.Open(layer)
        self._define_stage(stage, layer)
        if self.geometry.container_mesh is None:  # a container mesh replaces the tank's walls
            define_tank(stage, self.geometry)
        define_obstacles(stage, self.geometry)
        define_meshes(stage, self.geometry)
        self._define_fluid(stage)
        # Detach: a live stage would try to open clip layers whenever the clip
        # metadata changes; later edits go through Sdf on the layer only.
        del stage
        if self.boundary_particles:
            # authored through Sdf: an anonymous stage cannot resolve the relative path
            name = BOUNDARY_PATH.rsplit("/", 1)[1]
            spec = Sdf.PrimSpec(layer.GetPrimAtPath(Sdf.Path(WORLD_PATH)), name, Sdf.SpecifierDef)
            spec.referenceList.Prepend(Sdf.Reference(f"{self._rel_dir}/{BOUNDARY_LAYER_NAME}"))
        return layer

    def _define_stage(self, stage, layer) -> None:
        _, _, Usd, UsdGeom, _ = pxr()
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(self.fps)
        stage.SetFramesPerSecond(self.fps)
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(0.0)
        layer.customLayerData = {
            "generator": "warp-pcisph",
            "scene": str(self.geometry.name),
            "dimension": int(self.geometry.dim),
            "particleRadius": float(self.geometry.particle_radius),
            "layout": "value clips: one crate layer per frame in " + self._rel_dir,
        }
        world = UsdGeom.Xform.Define(stage, WORLD_PATH)
        stage.SetDefaultPrim(world.GetPrim())
        Usd.ModelAPI(world.GetPrim()).SetKind("assembly")

    def _define_fluid(self, stage) -> None:
        """Attribute declarations (types, interpolation, units) only; values come from the value clips."""
        Gf, Sdf, _, UsdGeom, Vt = pxr()
        r = float(self.geometry.particle_radius)
        T = Sdf.ValueTypeNames
        if self.points:
            fluid = UsdGeom.Points.Define(stage, FLUID_PATH)
            fluid.CreatePointsAttr()
            fluid.CreateWidthsAttr().Set(Vt.FloatArray([2.0 * r]))
            fluid.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        else:
            fluid = UsdGeom.PointInstancer.Define(stage, FLUID_PATH)
            UsdGeom.Scope.Define(stage, FLUID_PATH + "/Prototypes")
            sphere = UsdGeom.Sphere.Define(stage, FLUID_PATH + "/Prototypes/Sphere")
            sphere.CreateRadiusAttr().Set(r)
            sphere.CreateExtentAttr().Set(vec3f_list([(-r, -r, -r), (r, r, r)]))
            fluid.CreatePrototypesRel().SetTargets([sphere.GetPath()])
            fluid.CreatePositionsAttr()
            fluid.CreateProtoIndicesAttr()
        fluid.CreateVelocitiesAttr().SetCustomDataByKey("units", "m/s")
        fluid.CreateIdsAttr()
        fluid.CreateExtentAttr()
        pv = UsdGeom.PrimvarsAPI(fluid)
        for name, units in (("density", "kg/m^3"), ("pressure", "Pa"), ("speed", "m/s")):
            pv.CreatePrimvar(name, T.FloatArray, UsdGeom.Tokens.vertex).GetAttr().SetCustomDataByKey("units", units)
        color = pv.CreatePrimvar("displayColor", T.Color3fArray, UsdGeom.Tokens.vertex).GetAttr()
        color.SetCustomData(
            {
                "colormap": "viridis",
                "colorBy": "primvars:speed",
                "speedRange": Gf.Vec2d(*self.speed_range),
                "units": "m/s",
            }
        )
        fluid.GetPrim().SetCustomDataByKey("particleRadius", r)

    def _write_root(self, frames: list[int], uniform: bool) -> None:
        """Rewrite the root (temp file + os.replace) with clips covering ``frames``."""
        _, Sdf, _, _, Vt = pxr()
        layer, spec = self._root, self._fluid_spec
        if layer is None:
            return
        layer.endTimeCode = float(frames[-1]) if frames else 0.0
        clips = {
            "primPath": FLUID_PATH,
            "manifestAssetPath": Sdf.AssetPath(f"{self._rel_dir}/{MANIFEST_NAME}"),
        }
        if not frames:
            clips = None
        elif uniform:
            # O(1) in the number of frames; USD skips template files that do not exist,
            # and end = the last finished frame, so nothing unfinished is ever referenced.
            stride = float(frames[1] - frames[0]) if len(frames) > 1 else 1.0
            clips.update(
                templateAssetPath=f"{self._rel_dir}/{FRAME_TEMPLATE}",
                templateStartTime=float(frames[0]),
                templateEndTime=float(frames[-1]),
                templateStride=stride,
            )
        else:
            k = np.asarray(frames, dtype=np.float64)
            clips.update(
                assetPaths=Sdf.AssetPathArray([f"{self._rel_dir}/{self._frame_name(i)}" for i in frames]),
                active=Vt.Vec2dArray.FromNumpy(np.stack([k, np.arange(len(k), dtype=np.float64)], axis=1)),
                times=Vt.Vec2dArray.FromNumpy(np.stack([k, k], axis=1)),
            )
        if clips is not None:
            spec.SetInfo("clips", {"default": clips})
        elif spec.HasInfo("clips"):
            spec.ClearInfo("clips")
        data = dict(layer.customLayerData)
        data["framesWritten"] = len(frames)
        layer.customLayerData = data
        self._atomic_export(layer, self.path, "usdc" if self._binary_root else "usda")

    def _write_frame_layer(self, frame: Frame, index: int, final: pathlib.Path) -> None:
        Gf, Sdf, _, _, Vt = pxr()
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
        colors = speed_colors(speed, *self.speed_range)
        r = float(self.geometry.particle_radius)
        if n:  # per column: much faster than a strided reduction over axis 0
            lo = [float(pos[:, c].min()) - r for c in range(3)]
            hi = [float(pos[:, c].max()) + r for c in range(3)]
        else:
            lo, hi = self.geometry.tank.lo, self.geometry.tank.hi
        extent = Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])

        values = {
            ("points" if self.points else "positions"): Vt.Vec3fArray.FromNumpy(pos),
            "velocities": Vt.Vec3fArray.FromNumpy(vel),
            "ids": Vt.Int64Array.FromNumpy(ids),
            "extent": extent,
            "protoIndices": None if self.points else Vt.IntArray.FromNumpy(np.zeros(n, dtype=np.int32)),
            "primvars:density": Vt.FloatArray.FromNumpy(dens),
            "primvars:pressure": Vt.FloatArray.FromNumpy(pres),
            "primvars:speed": Vt.FloatArray.FromNumpy(speed),
            "primvars:displayColor": Vt.Vec3fArray.FromNumpy(colors),
        }
        layer = Sdf.Layer.CreateAnonymous(".usdc")
        self._set_layer_times(layer, float(index), float(index))
        layer.customLayerData = {"frame": index, "time": float(frame.time), "particleCount": n}
        world = Sdf.PrimSpec(layer, "World", Sdf.SpecifierOver)
        fluid = Sdf.PrimSpec(world, "Fluid", Sdf.SpecifierOver)
        t = float(index)
        for name, tname, _ in self._animated_attrs():
            attr = Sdf.AttributeSpec(fluid, name, tname)
            layer.SetTimeSample(attr.path, t, values[name])
        self._atomic_export(layer, final, "usdc")
