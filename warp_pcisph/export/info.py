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
from .schema import BOUNDARY_PATH, FLUID_PATH, FLUID_POINTS_PATH, SURFACE_PATH, pxr

__all__ = ["describe", "format_description"]


def describe(path) -> dict:
    """Summarise a stage written by :class:`~warp_pcisph.export.usd.UsdExporter` (or any stage with a point prim).

    Returns a dict with: ``path``, ``up_axis``, ``meters_per_unit``, ``fps``,
    ``time_codes_per_second``, ``start_time_code``, ``end_time_code``, ``time_range_s``,
    ``frames``, ``frame_indices`` (first/last), ``fluid`` (prim path and type),
    ``particles`` (``min``/``max`` per frame), ``attributes`` (name -> type and
    interpolation), ``bbox`` (``min``/``max`` of particle centres over all frames, or
    None), ``static_prims``, ``moving_prims`` (moving obstacles: ``path``, ``target``, ``samples``,
    ``min``/``max`` of the centre [m]), ``disk`` (``root_file``, ``root_bytes``, ``clip_files``,
    ``clip_bytes``, ``other_files``, ``total_bytes``).
    """
    p = pathlib.Path(os.fspath(path))
    stage = _open_stage(p)
    root = stage.GetRootLayer()
    fluid = _find_fluid(stage)
    d = _stage_summary(stage, p)
    scan = _FrameScan()
    if fluid is not None:
        d["fluid"] = {"path": str(fluid.GetPath()), "type": str(fluid.GetTypeName())}
        d["attributes"] = _attributes(fluid)
        _scan_frames(fluid, root, scan)
    else:
        d["fluid"] = None
        d["attributes"] = {}
    d.update(scan.summary(d["time_codes_per_second"] or 1.0))
    d["disk"] = _disk_summary(p, root, scan)
    d["surface"] = _surface_summary(stage)
    d["points_twin"] = FLUID_POINTS_PATH if stage.GetPrimAtPath(FLUID_POINTS_PATH) else None
    d["problems"] = _problems(root, scan)
    return d


def _surface_summary(stage) -> dict | None:
    """The free-surface mesh: frames that have one and their triangle counts (from each frame layer's metadata)."""
    _, Sdf, Usd, _, _ = pxr()
    prim = stage.GetPrimAtPath(SURFACE_PATH)
    if not prim:
        return None
    clips = Usd.ClipsAPI(prim)
    assets = list(clips.ComputeClipAssetPaths() or []) if "default" in (clips.GetClips() or {}) else []
    counts = []
    for asset in assets:
        fpath = asset.resolvedPath or stage.GetRootLayer().ComputeAbsolutePath(asset.path)
        try:  # a damaged layer is reported by the frame scan; here it only has no count
            layer = Sdf.Layer.FindOrOpen(fpath) if os.path.isfile(fpath) else None
        except Exception:
            layer = None
        if layer is not None and "surfaceTriangles" in layer.customLayerData:
            counts.append(int(layer.customLayerData["surfaceTriangles"]))
        del layer
    data = dict(prim.GetCustomData())
    return {
        "path": SURFACE_PATH,
        "frames": len(counts),
        "triangles": {"min": min(counts), "max": max(counts)} if counts else {"min": 0, "max": 0},
        "cell_m": data.get("cellSize"),
        "iso": data.get("isoLevel"),
    }


def _problems(root, scan: "_FrameScan") -> list[str]:
    """What makes the output not whole: missing or unreadable frame layers, a missing manifest,
    fewer frames than the root says were written."""
    out = list(scan.problems)
    written = dict(root.customLayerData).get("framesWritten")
    if isinstance(written, int) and written != len(scan.frames):
        out.append(f"the root says {written} frames were written, {len(scan.frames)} are readable")
    return out


def _open_stage(p: pathlib.Path):
    _, Sdf, Usd, _, _ = pxr()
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
    return stage


def _is_point_prim(prim) -> bool:
    _, _, _, UsdGeom, _ = pxr()
    return prim.IsA(UsdGeom.PointInstancer) or prim.IsA(UsdGeom.Points)


def _find_fluid(stage):
    """The prim at FLUID_PATH, or else the first point prim of the stage, or None."""
    fluid = stage.GetPrimAtPath(FLUID_PATH)
    if fluid and _is_point_prim(fluid):
        return fluid
    return next((prim for prim in stage.Traverse() if _is_point_prim(prim)), None)


def _stage_summary(stage, p: pathlib.Path) -> dict:
    _, _, _, UsdGeom, _ = pxr()
    return {
        "path": str(p.absolute()),
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "fps": float(stage.GetFramesPerSecond()),
        "time_codes_per_second": float(stage.GetTimeCodesPerSecond()),
        "start_time_code": float(stage.GetStartTimeCode()),
        "end_time_code": float(stage.GetEndTimeCode()),
        "default_prim": str(stage.GetDefaultPrim().GetPath()) if stage.GetDefaultPrim() else None,
        "scene": dict(stage.GetRootLayer().customLayerData).get("scene"),
        "dimension": int(dict(stage.GetRootLayer().customLayerData).get("dimension", 3)),
        "static_prims": [
            str(x.GetPath())
            for x in stage.Traverse()
            if ((x.IsA(UsdGeom.Mesh) and str(x.GetPath()) != SURFACE_PATH) or str(x.GetPath()) == BOUNDARY_PATH)
            and not x.GetCustomDataByKey("motion")
        ],
        "moving_prims": [_moving(x) for x in stage.Traverse() if x.GetCustomDataByKey("motion")],
    }


def _moving(prim) -> dict:
    """A moving obstacle's prim: its scene field, transform samples and the range of its centre [m]."""
    _, _, Usd, UsdGeom, _ = pxr()
    xf = UsdGeom.Xformable(prim)
    times = sorted({t for op in xf.GetOrderedXformOps() for t in op.GetTimeSamples()})
    centres = np.asarray([np.asarray(xf.ComputeLocalToWorldTransform(Usd.TimeCode(t)))[3, :3]
                          for t in times]).reshape(-1, 3)
    return {"path": str(prim.GetPath()), "target": str(prim.GetCustomDataByKey("motion").get("target", "")),
            "samples": len(times), "min": centres.min(axis=0).tolist() if len(times) else None,
            "max": centres.max(axis=0).tolist() if len(times) else None}


def _attributes(fluid) -> dict:
    _, _, _, UsdGeom, _ = pxr()
    attributes = {}
    for a in fluid.GetAuthoredAttributes():
        entry = {"type": str(a.GetTypeName())}
        pv = UsdGeom.Primvar(a)
        if pv:
            entry["interpolation"] = str(pv.GetInterpolation())
        attributes[a.GetName()] = entry
    return attributes


class _FrameScan:
    """Frame indices, particle counts and bounds collected one frame at a time."""

    def __init__(self):
        self.frames: list[int] = []
        self.counts: list[int] = []
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)
        self.clip_files: list[pathlib.Path] = []
        self.other_files: list[pathlib.Path] = []
        self.problems: list[str] = []

    def add(self, index: int, positions) -> None:
        arr = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
        self.frames.append(index)
        self.counts.append(arr.shape[0])
        if arr.shape[0]:
            self.lo = np.minimum(self.lo, arr.min(axis=0))
            self.hi = np.maximum(self.hi, arr.max(axis=0))

    def summary(self, tcps: float) -> dict:
        f, c = self.frames, self.counts
        return {
            "frames": len(f),
            "frame_indices": {"first": f[0], "last": f[-1]} if f else None,
            "time_range_s": {"start": f[0] / tcps, "end": f[-1] / tcps} if f else {"start": 0.0, "end": 0.0},
            "particles": {"min": min(c), "max": max(c)} if c else {"min": 0, "max": 0},
            "bbox": ({"min": [float(x) for x in self.lo], "max": [float(x) for x in self.hi]}
                     if np.all(np.isfinite(self.lo)) else None),
        }


def _scan_frames(fluid, root, scan: _FrameScan) -> None:
    """Every frame's positions: from the value clips (one clip layer open at a time) or local samples."""
    _, Sdf, Usd, UsdGeom, _ = pxr()
    pos_name = "points" if fluid.IsA(UsdGeom.Points) else "positions"
    clips = Usd.ClipsAPI(fluid)
    has_clips = "default" in (clips.GetClips() or {})
    assets = _clip_files(clips, root) if has_clips else []  # explicit lists or a template
    clip_attr_path = (Sdf.Path(clips.GetClipPrimPath() or str(fluid.GetPath())).AppendProperty(pos_name)
                      if has_clips else None)
    manifest = clips.GetClipManifestAssetPath() if has_clips else None
    if manifest and manifest.path:
        mp = pathlib.Path(root.ComputeAbsolutePath(manifest.path))
        if mp.is_file():
            scan.other_files.append(mp)
        else:
            scan.problems.append(f"the value-clip manifest '{mp}' is missing: USD reads no frame data")
    if not assets:
        attr = fluid.GetAttribute(pos_name)
        samples = list(attr.GetTimeSamples()) if attr else []
        if not samples and attr and attr.HasValue():
            samples = [Usd.TimeCode.Default()]
        for t in samples:
            scan.add(0 if isinstance(t, Usd.TimeCode) else int(round(t)), attr.Get(t))
        return
    for fpath in assets:
        scan.clip_files.append(fpath)
        layer = _open_clip(fpath, scan)
        if layer is None:
            continue
        # our clips map clip time k to stage time k (identity clip times)
        samples = layer.ListTimeSamplesForPath(clip_attr_path)
        if not samples:
            scan.problems.append(f"frame layer '{fpath.name}' holds no positions")
        for t in samples:
            scan.add(int(round(t)), layer.QueryTimeSample(clip_attr_path, t))
        del layer


def _clip_files(clips, root) -> list[pathlib.Path]:
    """Every clip layer the metadata names, existing or not (USD itself skips missing template files)."""
    import re

    template = clips.GetClipTemplateAssetPath()
    if template:
        start, end = clips.GetClipTemplateStartTime(), clips.GetClipTemplateEndTime()
        stride = clips.GetClipTemplateStride() or 1.0
        m = re.search(r"#+", template)
        if m and end >= start and (end - start) / stride < 1e7:
            width = len(m.group(0))
            count = int(round((end - start) / stride)) + 1
            names = [template[: m.start()] + f"{int(round(start + k * stride)):0{width}d}" + template[m.end():]
                     for k in range(count)]
            return [pathlib.Path(root.ComputeAbsolutePath(n)) for n in names]
    return [pathlib.Path(a.resolvedPath or root.ComputeAbsolutePath(a.path)) for a in (clips.GetClipAssetPaths() or [])]


def _open_clip(fpath: pathlib.Path, scan: "_FrameScan"):
    """The frame layer at ``fpath``, or None (noted as a problem) when it is missing or unreadable."""
    _, Sdf, _, _, _ = pxr()
    if not fpath.is_file():
        scan.problems.append(f"frame layer '{fpath.name}' is missing ({fpath.parent})")
        return None
    try:
        layer = Sdf.Layer.Find(str(fpath))
        if layer is not None:
            layer.Reload()  # only re-reads if the file changed
        else:
            layer = Sdf.Layer.FindOrOpen(str(fpath))
    except Exception as exc:  # pxr raises Tf.ErrorException for a truncated or garbage layer
        msg = (str(exc).strip().splitlines() or [type(exc).__name__])[-1].rsplit(" : ", 1)[-1].strip(" '")
        scan.problems.append(f"frame layer '{fpath.name}' is unreadable ({msg})")
        return None
    if layer is None:
        scan.problems.append(f"frame layer '{fpath.name}' is unreadable")
    return layer


def _disk_summary(p: pathlib.Path, root, scan: _FrameScan) -> dict:
    other_files = list(scan.other_files)
    for dep in root.GetCompositionAssetDependencies():
        fp = pathlib.Path(root.ComputeAbsolutePath(dep))
        if fp.is_file():
            other_files.append(fp)
    root_bytes = p.stat().st_size
    clip_bytes = sum(f.stat().st_size for f in scan.clip_files if f.is_file())
    other_bytes = sum(f.stat().st_size for f in other_files)
    return {
        "root_file": str(p.absolute()),
        "root_bytes": root_bytes,
        "clip_files": len(scan.clip_files),
        "clip_files_missing": sum(1 for f in scan.clip_files if not f.is_file()),
        "clip_bytes": clip_bytes,
        "other_files": [str(f) for f in other_files],
        "total_bytes": root_bytes + clip_bytes + other_bytes,
    }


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
        + (", 2D (particles in the z = 0 plane)" if d.get("dimension") == 2 else ", 3D")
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
            "  bbox         min ({:.4g}, {:.4g}, {:.4g}) max ({:.4g}, {:.4g}, {:.4g}) m over all frames"
            .format(*lo, *hi)
        )
    sf = d.get("surface")
    if sf:
        tri = sf["triangles"]
        lines.append(
            f"  surface      {sf['path']} (Mesh), {sf['frames']} frames, "
            + (f"{tri['min']}" if tri["min"] == tri["max"] else f"{tri['min']}..{tri['max']}")
            + " triangles per frame"
            + (f", cell {sf['cell_m']:g} m, iso {sf['iso']:g}" if sf.get("cell_m") else "")
        )
    if d.get("points_twin"):
        lines.append(f"  twin         {d['points_twin']} (Points, purpose render: what Blender imports, "
                     f"with the attributes)")
    if d["static_prims"]:
        lines.append("  static       " + ", ".join(d["static_prims"]))
    for m in d.get("moving_prims", []):
        rng = "" if m["min"] is None else ", centre " + " ".join(
            f"{a}" + (f" {lo:.3g}" if abs(hi - lo) < 1e-9 else f" {lo:.3g}..{hi:.3g}")
            for a, lo, hi in zip("xyz", m["min"], m["max"])) + " m"
        lines.append(f"  moving       {m['path']} ({m['target']}): {m['samples']} transform samples{rng}")
    dk = d["disk"]
    missing = f", {dk['clip_files_missing']} missing" if dk["clip_files_missing"] else ""
    lines.append(
        f"  disk         root {_fmt_bytes(dk['root_bytes'])} + {dk['clip_files']} frame files"
        f" {_fmt_bytes(dk['clip_bytes'])}{missing} + {len(dk['other_files'])} other;"
        f" total {_fmt_bytes(dk['total_bytes'])}"
    )
    problems = d.get("problems") or []
    for text in problems[:10]:
        lines.append(f"  DAMAGED      {text}")
    if len(problems) > 10:
        lines.append(f"  DAMAGED      ... and {len(problems) - 10} more")
    if problems:
        lines.append(f"  status       NOT WHOLE: {len(problems)} problems; only the readable frames are counted above")
    return "\n".join(lines)
