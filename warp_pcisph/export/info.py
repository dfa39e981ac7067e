"""Read-back summary of a stage written by :class:`warp_pcisph.export.usd.UsdExporter`.

``describe(path)`` returns plain data (JSON-serialisable); ``format_description`` turns it
into the text ``warp-pcisph info FILE.usd`` prints. Frame layers are opened one at a time
and released, so describing a long run needs no more memory than one frame.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

from ..errors import InputError

__all__ = ["describe", "format_description", "WORLD_PATH", "FLUID_PATH", "BOUNDARY_PATH"]

WORLD_PATH = "/World"
FLUID_PATH = "/World/Fluid"
BOUNDARY_PATH = "/World/Boundary"


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: PLC0415
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("USD export needs the 'usd-core' package (pip install usd-core)") from e
    return Gf, Sdf, Usd, UsdGeom, Vt



def describe(path) -> dict:
    """Summarise a stage written by :class:`UsdExporter` (or any stage with a point prim).

    Returns a dict with: ``path``, ``up_axis``, ``meters_per_unit``, ``fps``,
    ``time_codes_per_second``, ``start_time_code``, ``end_time_code``, ``time_range_s``,
    ``frames``, ``frame_indices`` (first/last), ``fluid`` (prim path and type),
    ``particles`` (``min``/``max`` per frame), ``attributes`` (name -> type and
    interpolation), ``bbox`` (``min``/``max`` of particle centres over all frames, or
    None), ``static_prims``, ``disk`` (``root_file``, ``root_bytes``, ``clip_files``,
    ``clip_bytes``, ``other_files``, ``total_bytes``).
    """
    _, Sdf, Usd, UsdGeom, _ = _pxr()
    p = pathlib.Path(os.fspath(path))
    if not p.is_file():
        raise InputError(f"file: '{p}' does not exist or is not a file")
    # A layer already open in this process (e.g. by a stage someone still holds) would be
    # reused as it was: reload it so the summary reflects the file on disk now.
    cached = Sdf.Layer.Find(str(p))
    if cached is not None:
        cached.Reload(True)
    try:
        stage = Usd.Stage.Open(str(p))
    except Exception as e:  # pxr raises Tf.ErrorException for unreadable files
        raise InputError(f"file: '{p}' is not a readable USD stage ({str(e).strip().splitlines()[-1]})") from None
    if stage is None:
        raise InputError(f"file: '{p}' is not a USD stage")
    root = stage.GetRootLayer()
    fluid = stage.GetPrimAtPath(FLUID_PATH)
    if not fluid or not (fluid.IsA(UsdGeom.PointInstancer) or fluid.IsA(UsdGeom.Points)):
        fluid = None
        for prim in stage.Traverse():
            if prim.IsA(UsdGeom.PointInstancer) or prim.IsA(UsdGeom.Points):
                fluid = prim
                break
    d: dict = {
        "path": str(p.absolute()),
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "fps": float(stage.GetFramesPerSecond()),
        "time_codes_per_second": float(stage.GetTimeCodesPerSecond()),
        "start_time_code": float(stage.GetStartTimeCode()),
        "end_time_code": float(stage.GetEndTimeCode()),
        "default_prim": str(stage.GetDefaultPrim().GetPath()) if stage.GetDefaultPrim() else None,
        "scene": dict(root.customLayerData).get("scene"),
        "static_prims": [
            str(x.GetPath()) for x in stage.Traverse() if x.IsA(UsdGeom.Mesh) or str(x.GetPath()) == BOUNDARY_PATH
        ],
    }
    frames: list[int] = []
    counts: list[int] = []
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    attributes: dict = {}
    clip_files: list[pathlib.Path] = []
    other_files: list[pathlib.Path] = []
    if fluid is not None:
        is_points = fluid.IsA(UsdGeom.Points)
        pos_name = "points" if is_points else "positions"
        d["fluid"] = {"path": str(fluid.GetPath()), "type": str(fluid.GetTypeName())}
        for a in fluid.GetAuthoredAttributes():
            entry = {"type": str(a.GetTypeName())}
            pv = UsdGeom.Primvar(a)
            if pv:
                entry["interpolation"] = str(pv.GetInterpolation())
            attributes[a.GetName()] = entry
        clips = Usd.ClipsAPI(fluid)
        has_clips = "default" in (clips.GetClips() or {})
        # explicit clip lists or expanded from a template
        assets = list(clips.ComputeClipAssetPaths() or []) if has_clips else []
        if assets:
            clip_prim = clips.GetClipPrimPath() or str(fluid.GetPath())
            clip_attr_path = Sdf.Path(clip_prim).AppendProperty(pos_name)
            manifest = clips.GetClipManifestAssetPath()
            if manifest and manifest.path:
                mp = pathlib.Path(root.ComputeAbsolutePath(manifest.path))
                if mp.is_file():
                    other_files.append(mp)
            for asset in assets:
                fpath = pathlib.Path(asset.resolvedPath or root.ComputeAbsolutePath(asset.path))
                clip_files.append(fpath)
                # one layer open at a time: nothing accumulates over frames
                layer = Sdf.Layer.Find(str(fpath))
                if layer is not None:
                    layer.Reload()  # only re-reads if the file changed
                else:
                    layer = Sdf.Layer.FindOrOpen(str(fpath))
                if layer is None:
                    continue
                # our clips map clip time k to stage time k (identity clip times)
                for t in layer.ListTimeSamplesForPath(clip_attr_path):
                    arr = np.asarray(layer.QueryTimeSample(clip_attr_path, t), dtype=np.float32).reshape(-1, 3)
                    frames.append(int(round(t)))
                    counts.append(arr.shape[0])
                    if arr.shape[0]:
                        lo = np.minimum(lo, arr.min(axis=0))
                        hi = np.maximum(hi, arr.max(axis=0))
                del layer
        else:
            attr = fluid.GetAttribute(pos_name)
            samples = list(attr.GetTimeSamples()) if attr else []
            if not samples and attr and attr.HasValue():
                samples = [Usd.TimeCode.Default()]
            for t in samples:
                arr = np.asarray(attr.Get(t), dtype=np.float32).reshape(-1, 3)
                frames.append(0 if isinstance(t, Usd.TimeCode) else int(round(t)))
                counts.append(arr.shape[0])
                if arr.shape[0]:
                    lo = np.minimum(lo, arr.min(axis=0))
                    hi = np.maximum(hi, arr.max(axis=0))
    else:
        d["fluid"] = None
    tcps = d["time_codes_per_second"] or 1.0
    d["frames"] = len(frames)
    d["frame_indices"] = {"first": frames[0], "last": frames[-1]} if frames else None
    d["time_range_s"] = (
        {"start": frames[0] / tcps, "end": frames[-1] / tcps} if frames else {"start": 0.0, "end": 0.0}
    )
    d["particles"] = {"min": min(counts), "max": max(counts)} if counts else {"min": 0, "max": 0}
    d["attributes"] = attributes
    d["bbox"] = (
        {"min": [float(x) for x in lo], "max": [float(x) for x in hi]} if np.all(np.isfinite(lo)) else None
    )
    for dep in root.GetCompositionAssetDependencies():
        fp = pathlib.Path(root.ComputeAbsolutePath(dep))
        if fp.is_file():
            other_files.append(fp)
    root_bytes = p.stat().st_size
    clip_bytes = sum(f.stat().st_size for f in clip_files if f.is_file())
    other_bytes = sum(f.stat().st_size for f in other_files)
    d["disk"] = {
        "root_file": str(p.absolute()),
        "root_bytes": root_bytes,
        "clip_files": len(clip_files),
        "clip_files_missing": sum(1 for f in clip_files if not f.is_file()),
        "clip_bytes": clip_bytes,
        "other_files": [str(f) for f in other_files],
        "total_bytes": root_bytes + clip_bytes + other_bytes,
    }
    return d


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n:.1f} GiB"  # pragma: no cover


def format_description(d: dict) -> str:
    """Human-readable text of :func:`describe`'s dict (``warp-pcisph info FILE.usd``)."""
    lines = [f"{d['path']}"]
    if d.get("scene"):
        lines.append(f"  scene        {d['scene']}")
    lines.append(
        f"  stage        upAxis {d['up_axis']}, metersPerUnit {d['meters_per_unit']:g}, "
        f"defaultPrim {d['default_prim']}"
    )
    tr = d["time_range_s"]
    fi = d["frame_indices"]
    frames_txt = f"{d['frames']} frames"
    if fi:
        frames_txt += f" (index {fi['first']}..{fi['last']})"
    lines.append(
        f"  frames       {frames_txt} at {d['fps']:g} fps, "
        f"t = {tr['start']:.4g} .. {tr['end']:.4g} s "
        f"(time codes {d['start_time_code']:g}..{d['end_time_code']:g}, {d['time_codes_per_second']:g}/s)"
    )
    fl = d.get("fluid")
    if fl:
        pc = d["particles"]
        same = pc["min"] == pc["max"]
        lines.append(
            f"  fluid        {fl['path']} ({fl['type']}), "
            + (f"{pc['min']} particles per frame" if same else f"{pc['min']}..{pc['max']} particles per frame")
        )
    else:
        lines.append("  fluid        none found")
    if d["attributes"]:
        parts = []
        for name, a in d["attributes"].items():
            s = f"{name} ({a['type']}"
            if "interpolation" in a:
                s += f", {a['interpolation']}"
            parts.append(s + ")")
        lines.append("  attributes   " + ", ".join(parts))
    if d["bbox"]:
        lo, hi = d["bbox"]["min"], d["bbox"]["max"]
        lines.append(
            "  bbox         min ({:.4g}, {:.4g}, {:.4g}) max ({:.4g}, {:.4g}, {:.4g}) m over all frames".format(*lo, *hi)
        )
    if d["static_prims"]:
        lines.append("  static       " + ", ".join(d["static_prims"]))
    dk = d["disk"]
    missing = f", {dk['clip_files_missing']} missing" if dk["clip_files_missing"] else ""
    lines.append(
        f"  disk         root {_fmt_bytes(dk['root_bytes'])} + {dk['clip_files']} frame files"
        f" {_fmt_bytes(dk['clip_bytes'])}{missing} + {len(dk['other_files'])} other;"
        f" total {_fmt_bytes(dk['total_bytes'])}"
    )
    return "\n".join(lines)
