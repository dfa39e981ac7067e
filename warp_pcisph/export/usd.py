"""Streaming USD exporter for SPH runs.

Layout on disk (see ``docs/usd_layout.md``)::

    NAME.usd                      root layer, rewritten atomically after every frame
    NAME.usd.frames/manifest.usda value-clip manifest: the animated attributes and their types
    NAME.usd.frames/boundary.usdc boundary particles (only with ``boundary_particles=True``)
    NAME.usd.frames/frame.000123.usdc   one crate layer per frame: that frame's time samples only
    .NAME.usd.lock                while a writer is open: its exclusive lock (see filelock)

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
import time

import numpy as np

from ..errors import InputError, OutputError
from ..util.filelock import OutputLock
from ..util.frame import Frame, SceneGeometry
from . import files, layers
from .colormap import VIRIDIS, speed_colors
from .files import NAME_RESERVE, check_output_path
from .schema import (BOUNDARY_LAYER_NAME, BOUNDARY_PATH, FLUID_PATH, FLUID_POINTS_PATH, FRAME_TEMPLATE, MANIFEST_NAME,
                     SURFACE_PATH, WORLD_PATH, frame_file_name, frames_dir_for, pxr)
from .static import (WATER_COLOR, WATER_OPACITY, bind_material, boundary_layer, define_meshes, define_obstacles,
                     define_tank, vec3f_list, water_material)

__all__ = ["UsdExporter", "check_output_path", "speed_colors", "VIRIDIS", "NAME_RESERVE"]

GRAVITY = 9.81  # [m/s^2], only for the default speed range of the colour map
PRIMVAR_DOCS = {"pressure": "pressure field [Pa]: a first-order moving-least-squares fit of the particles' solver "
                            "pressures over the kernel support"}


def _describe(attr, name: str, units: str) -> None:
    """A particle primvar's units (customData) and, where it needs one, its documentation."""
    attr.SetCustomDataByKey("units", units)
    if name in PRIMVAR_DOCS:
        attr.SetDocumentation(PRIMVAR_DOCS[name])


class UsdExporter:
    """Write a run to a USD stage, one frame at a time.

    Args:
        path: root file, ``.usd``/``.usdc`` (binary crate) or ``.usda`` (text). Frame layers
            go to the folder ``<name>.frames`` beside it (``x.usd.frames``) and are always crate.
        geometry: the scene's static description.
        boundary_particles: also write the boundary particles (static) at ``/World/Boundary``.
        points: write ``UsdGeom.Points`` (with widths) instead of ``UsdGeom.PointInstancer``.
        speed_range: ``(vmin, vmax)`` [m/s] of the displayColor colour map; default
            ``(0, sqrt(2 g H))`` with H the tank height (free-fall speed over the tank).
        points_twin: beside the PointInstancer, a ``UsdGeom.Points`` prim
            ``/World/FluidPoints`` with the same per-frame arrays (the instancer becomes a
            ``proxy``; the twin's purpose is ``render``, or ``guide`` when a surface is written,
            so that renderers draw the surface, not beads). Blender reads per-point attributes
            only from Points. Ignored with ``points=True``.
        surface: a :class:`~warp_pcisph.surface.SurfaceReconstructor`; every frame then also
            gets the free-surface mesh ``/World/FluidSurface``.
        run_id: stored in the root (``customLayerData["runId"]``).
        append_until: resume: reopen the output of the same ``run_id``, keep frames 0..append_until.

    The constructor validates the path, locks it (a second writer gets :class:`InputError`
    naming the first one's pid), then writes an empty but valid stage (static geometry, no
    frames; or the kept ones). After every :meth:`write_frame` the root file is a valid stage
    holding all frames written so far. A failed write raises :class:`~warp_pcisph.errors.OutputError`.
    """

    def __init__(self, path: str | os.PathLike, geometry: SceneGeometry, *, boundary_particles: bool = False,
                 points: bool = False, speed_range: tuple[float, float] | None = None, points_twin: bool = True,
                 surface=None, run_id: str | None = None, append_until: int | None = None):
        self.path = check_output_path(path)
        self._lock = OutputLock(self.path)
        try:
            self._start(geometry, points, boundary_particles, speed_range, points_twin, surface, run_id, append_until)
        except BaseException:
            self._lock.release()
            raise

    def _start(self, geometry, points, boundary_particles, speed_range, points_twin, surface, run_id,
               append_until) -> None:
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
        self.points_twin = bool(points_twin) and not self.points
        self.surface = surface
        self.surface_seconds = 0.0  # wall time spent reconstructing surfaces
        self._prims = layers.animated_prims(self.points, self.points_twin, surface is not None)
        if speed_range is None:
            height = max(float(geometry.tank.hi[1] - geometry.tank.lo[1]), r)
            speed_range = (0.0, math.sqrt(2.0 * GRAVITY * height))
        vmin, vmax = (float(speed_range[0]), float(speed_range[1]))
        if not (math.isfinite(vmin) and math.isfinite(vmax) and vmax > vmin):
            raise InputError(f"speed_range: {speed_range!r} must be two finite numbers with max > min")
        self.speed_range = (vmin, vmax)
        self._binary_root = self.path.suffix.lower() != ".usda"
        self.run_id = run_id
        self.frames_dir = frames_dir_for(self.path)
        self._rel_dir = "./" + self.frames_dir.name
        self._frames: list[int] = []  # index (= time code) of each finished frame
        self._uniform = True  # finished frame indices are evenly spaced (clip template)
        self._closed = False
        if append_until is not None:
            found = files.read_root_data(self.path).get("runId")
            if run_id is None or found != run_id:
                raise InputError(f"--out: cannot resume into '{self.path}': it was written by another run "
                                 f"(run id {found!r}, expected {run_id!r})")
            self._frames = files.existing_frames(self.path, self.frames_dir, int(append_until))
        if self.frames_dir.exists() and not self.frames_dir.is_dir():
            raise InputError(f"--out: '{self.frames_dir}' (frame folder) exists and is not a folder")
        created = not self.frames_dir.exists()
        try:
            self.frames_dir.mkdir(exist_ok=True)
            self._atomic_export(layers.manifest_layer(self._prims), self.frames_dir / MANIFEST_NAME, "usda")
            if self.boundary_particles:
                self._atomic_export(boundary_layer(self.geometry, self.points), self.frames_dir / BOUNDARY_LAYER_NAME,
                                    "usdc")
            self._root = self._build_root_layer()
            self._clip_specs = [(path, self._root.GetPrimAtPath(Sdf.Path(path))) for path, _ in self._prims]
            self._write_root(self._frames, True)
        except OSError as exc:
            files.remove_created(self.frames_dir, created)
            raise OutputError.from_os_error(self.frames_dir, exc) from None
        except BaseException:
            files.remove_created(self.frames_dir, created)
            raise
        # only now that the new root is on disk: the earlier run's frame layers go
        files.clean_stale_files(self.path, self.frames_dir, append_until)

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
        """Finalise: rewrite the root from the frames completed so far and release the lock. Idempotent.

        If that rewrite fails (a full disk), the root on disk is the one of the last finished
        frame, which is just as complete; the error is not raised again.
        """
        if self._closed:
            return
        self._closed = True
        f = self._frames
        try:
            self._write_root(f, all(b - a == f[1] - f[0] for a, b in zip(f, f[1:])))
        except OutputError:
            pass
        finally:
            self._root = None
            self._clip_specs = []
            self._lock.release()
            if self.surface is not None and hasattr(self.surface, "close"):
                self.surface.close()

    def __enter__(self) -> UsdExporter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _frame_name(index: int) -> str:
        return frame_file_name(index)

    def _atomic_export(self, layer, final: pathlib.Path, fmt: str) -> None:
        files.atomic_export(layer, final, fmt)

    def _set_layer_times(self, layer, start: float, end: float) -> None:
        layer.startTimeCode = start
        layer.endTimeCode = end
        layer.timeCodesPerSecond = self.fps
        layer.framesPerSecond = self.fps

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
        if self.points_twin:
            self._define_twin(stage)
        if self.surface is not None:
            self._define_surface(stage)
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
        if self.run_id is not None:
            layer.customLayerData = dict(layer.customLayerData, runId=str(self.run_id))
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
            _describe(pv.CreatePrimvar(name, T.FloatArray, UsdGeom.Tokens.vertex).GetAttr(), name, units)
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

    def _define_twin(self, stage) -> None:
        """The Points twin of the instancer, the instancer as its proxy; purpose ``render`` without a surface,
        ``guide`` with one (the surface is then what renders; importers that take guides still get the points)."""
        _, Sdf, _, UsdGeom, Vt = pxr()
        r = float(self.geometry.particle_radius)
        twin = UsdGeom.Points.Define(stage, FLUID_POINTS_PATH)
        twin.CreatePointsAttr()
        twin.CreateWidthsAttr().Set(Vt.FloatArray([2.0 * r]))
        twin.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        twin.CreateVelocitiesAttr().SetCustomDataByKey("units", "m/s")
        twin.CreateIdsAttr()
        twin.CreateExtentAttr()
        pv = UsdGeom.PrimvarsAPI(twin)
        for name, units in (("density", "kg/m^3"), ("pressure", "Pa"), ("speed", "m/s")):
            _describe(pv.CreatePrimvar(name, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).GetAttr(), name,
                      units)
        pv.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex)
        if self.surface is None:
            twin.CreatePurposeAttr().Set(UsdGeom.Tokens.render)
            twin.CreateProxyPrimRel().SetTargets([Sdf.Path(FLUID_PATH)])
        else:
            twin.CreatePurposeAttr().Set(UsdGeom.Tokens.guide)
        UsdGeom.Imageable(stage.GetPrimAtPath(FLUID_PATH)).CreatePurposeAttr().Set(UsdGeom.Tokens.proxy)
        twin.GetPrim().SetCustomDataByKey("twinOf", FLUID_PATH)

    def _define_surface(self, stage) -> None:
        """The surface mesh: declarations, a constant water colour and a material; values per frame."""
        _, Sdf, _, UsdGeom, Vt = pxr()
        mesh = UsdGeom.Mesh.Define(stage, SURFACE_PATH)
        mesh.CreatePointsAttr()
        mesh.CreateFaceVertexCountsAttr()
        mesh.CreateFaceVertexIndicesAttr()
        mesh.CreateExtentAttr()
        mesh.CreateNormalsAttr()
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        mesh.CreateSubdivisionSchemeAttr().Set(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr().Set(UsdGeom.Tokens.rightHanded)
        mesh.CreateDisplayColorAttr().Set(vec3f_list([WATER_COLOR]))
        mesh.CreateDisplayOpacityAttr().Set(Vt.FloatArray([WATER_OPACITY]))
        speed = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("speed", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        speed.GetAttr().SetCustomDataByKey("units", "m/s")
        rec = self.surface
        mesh.GetPrim().SetCustomData({
            "reconstruction": "colour field + marching cubes (warp_pcisph.surface)",
            "cellSize": float(getattr(rec, "cell", 0.0)),
            "isoLevel": float(getattr(rec, "iso", 0.0)),
            "smoothingIterations": int(getattr(rec, "smoothing", 0)),
        })
        bind_material(mesh, water_material(stage))

    def _surface_particles(self, frame: Frame):
        """Positions and velocities the surface is made of: finite, and inside the tank padded
        by two spacings (an escaped particle far away would stretch the block table)."""
        x = np.asarray(frame.positions, dtype=np.float32).reshape(-1, 3)
        v = np.asarray(frame.velocities, dtype=np.float32).reshape(-1, 3)
        pad = 4.0 * float(self.geometry.particle_radius)
        lo = np.asarray(self.geometry.tank.lo, dtype=np.float32) - pad
        hi = np.asarray(self.geometry.tank.hi, dtype=np.float32) + pad
        keep = np.isfinite(x).all(axis=1) & (x >= lo).all(axis=1) & (x <= hi).all(axis=1)
        return (x, v) if keep.all() else (x[keep], v[keep])

    def _write_root(self, frames: list[int], uniform: bool) -> None:
        """Rewrite the root (temp file + os.replace) with clips covering ``frames``."""
        layer = self._root
        if layer is None:
            return
        layer.endTimeCode = float(frames[-1]) if frames else 0.0
        for path, spec in self._clip_specs:
            clips = layers.clip_info(self._rel_dir, path, MANIFEST_NAME, FRAME_TEMPLATE, frames, uniform,
                                     self._frame_name)
            if clips is not None:
                spec.SetInfo("clips", {"default": clips})
            elif spec.HasInfo("clips"):
                spec.ClearInfo("clips")
        data = dict(layer.customLayerData)
        data["framesWritten"] = len(frames)
        layer.customLayerData = data
        self._atomic_export(layer, self.path, "usdc" if self._binary_root else "usda")

    def _write_frame_layer(self, frame: Frame, index: int, final: pathlib.Path) -> None:
        tank = (self.geometry.tank.lo, self.geometry.tank.hi)
        n, fluid = layers.particle_values(frame, self.speed_range, float(self.geometry.particle_radius), tank)
        values = {FLUID_PATH: fluid, FLUID_POINTS_PATH: fluid}
        data = {"particleCount": n}
        if self.surface is not None:
            t = time.perf_counter()
            mesh = self.surface.reconstruct(*self._surface_particles(frame))
            self.surface_seconds += time.perf_counter() - t
            values[SURFACE_PATH] = layers.surface_values(mesh, tank)
            data["surfaceTriangles"] = mesh.triangle_count
        layer = layers.frame_layer(index, frame.time, self._prims, values, data)
        self._set_layer_times(layer, float(index), float(index))
        self._atomic_export(layer, final, "usdc")
