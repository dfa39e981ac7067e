"""``warp-pcisph blender`` and ``render``: a .blend, or frames and videos, made by Blender from a run's USD.

Blender runs in a child process (:mod:`warp_pcisph.render.blender_scene` as its script): the ``bpy``
module of the optional ``blender`` extra (``pip install 'warp-pcisph[blender]'``) in this interpreter,
else a ``blender`` executable on the PATH (``blender --background --python``). bpy bundles its own
OpenUSD, which must not share a process with usd-core.
"""

from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import shutil
import subprocess
import sys

from ..errors import InputError, OutputError

SCRIPT = pathlib.Path(__file__).with_name("blender_scene.py")
VIDEO_SUFFIXES = (".mp4",)
IMAGE_SUFFIXES = (".png",)


def blender_command() -> list[str]:
    """The command that runs a Python script inside Blender; InputError naming the extra when there is none."""
    if importlib.util.find_spec("bpy") is not None:
        return [sys.executable, str(SCRIPT)]
    exe = shutil.which("blender")
    if exe:
        return [exe, "--background", "--factory-startup", "--python", str(SCRIPT), "--"]
    raise InputError("blender: needs Blender: pip install 'warp-pcisph[blender]' (the bpy module) or a 'blender' "
                     "executable on the PATH; 'warp-pcisph preview' makes a PNG without it")


def stage_times(path) -> tuple[float, int]:
    """The file's frame rate and last frame (``timeCodesPerSecond``, ``endTimeCode``)."""
    from ..export.cache import open_cache

    stage, _ = open_cache(path)
    return float(stage.GetTimeCodesPerSecond()), int(stage.GetEndTimeCode())


def guide_names(path) -> list[str]:
    """Names of the file's guide-purpose geometry (the Points twin, the tank's outline): imported with the
    importer's *Guide* option for their data, hidden from the render."""
    from ..export.cache import open_cache
    from ..export.schema import pxr

    _, _, _, UsdGeom, _ = pxr()
    stage, _ = open_cache(path)
    return sorted({p.GetName() for p in stage.Traverse()
                   if p.IsA(UsdGeom.Gprim) and UsdGeom.Imageable(p).ComputePurpose() == UsdGeom.Tokens.guide})


def parse_frames(text: str | None, last: int) -> tuple[int, int]:
    """``a:b`` (inclusive), ``a`` or None (every frame) as a pair of frame indices within 0..last."""
    if text is None:
        return 0, last
    try:
        parts = [int(p) for p in str(text).split(":")]
    except ValueError:
        parts = []
    if len(parts) == 1:
        parts *= 2
    if len(parts) != 2 or not 0 <= parts[0] <= parts[1] <= last:
        raise InputError(f"--frames: {text!r} must be A:B or A with 0 <= A <= B <= {last} (the file's frames)")
    return parts[0], parts[1]


def run_blender(usd, *, blend=None, render: dict | None = None, timeout: float | None = None) -> dict:
    """Run :mod:`blender_scene` on ``usd`` in the 'ready' mode; returns the JSON it printed."""
    fps, last = stage_times(usd)
    cfg = {"usd": str(pathlib.Path(usd).resolve()), "mode": "ready", "fps": fps, "frames": [0, last],
           "hide": guide_names(usd),
           "blend": str(pathlib.Path(blend).resolve()) if blend else None, "render": render}
    cmd = blender_command() + [json.dumps(cfg)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise OutputError(f"blender: no result after {timeout:g} s") from None
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("JSON ")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or proc.stdout.strip().splitlines() or ["no output"])[-1]
        raise OutputError(f"blender: failed on '{usd}' (exit {proc.returncode}): {tail}")
    return json.loads(lines[-1][5:])


def check_output(out, suffixes, flag: str) -> pathlib.Path:
    """An output path with one of ``suffixes`` in a folder that exists."""
    p = pathlib.Path(os.fspath(out))
    if p.suffix.lower() not in suffixes:
        raise InputError(f"{flag}: {os.fspath(out)!r} must end in {' or '.join(suffixes)}")
    if not p.parent.resolve().is_dir():
        raise InputError(f"{flag}: folder '{p.parent}' does not exist")
    return p


def render_spec(out: pathlib.Path, frames: tuple[int, int], width: int, height: int, samples: int) -> dict:
    """What :mod:`blender_scene` renders: a PNG of one frame, PNGs ``NAME.####.png`` of several, or an MP4."""
    path = str(out.resolve())
    if out.suffix.lower() == ".png" and frames[1] > frames[0]:
        path = str(out.resolve().with_suffix("")) + ".####.png"
    return {"path": path, "frames": list(frames), "width": width, "height": height, "samples": samples}
