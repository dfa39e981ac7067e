"""What the USD writer and reader agree on: prim paths, file names, the pxr import.

:mod:`warp_pcisph.export.usd` (writer) and :mod:`warp_pcisph.export.info` (reader) both
import this module and nothing of each other. ``docs/usd_layout.md`` describes the layout.
"""

from __future__ import annotations

import re

WORLD_PATH = "/World"
FLUID_PATH = "/World/Fluid"
FLUID_POINTS_PATH = "/World/FluidPoints"
"""UsdGeom.Points twin of the PointInstancer (purpose render; the instancer is its proxy)."""
SURFACE_PATH = "/World/FluidSurface"
"""UsdGeom.Mesh of the free surface, one per frame (``--surface``)."""
LOOKS_PATH = "/World/Looks"
BOUNDARY_PATH = "/World/Boundary"
TANK_PATH = "/World/Tank"
OBSTACLES_PATH = "/World/Obstacles"
CONTAINER_PATH = "/World/Container"

SUFFIXES = (".usd", ".usdc", ".usda")
"""Extensions of a root file: ``.usd``/``.usdc`` binary crate, ``.usda`` text."""
FRAMES_SUFFIX = ".frames"
"""The frame layers of ``NAME.usd`` live in the folder ``NAME.usd.frames`` beside it (the full
file name, so that ``x.usd``, ``x.usdc`` and ``x.usda`` never share a folder)."""
MANIFEST_NAME = "manifest.usda"
BOUNDARY_LAYER_NAME = "boundary.usdc"
FRAME_FILE_RE = re.compile(r"^frame\.\d+\.usdc$")
FRAME_TEMPLATE = "frame.######.usdc"
"""USD clip templates need basename.###.ext."""


def frames_dir_for(path):
    """The frames folder of root file ``path`` (a ``pathlib.Path``)."""
    return path.with_name(path.name + FRAMES_SUFFIX)


def frame_file_name(index: int) -> str:
    """File name of frame ``index``'s layer inside the frames folder."""
    return f"frame.{index:06d}.usdc"


def pxr():
    """``(Gf, Sdf, Usd, UsdGeom, Vt)``, imported on first use (usd-core is heavy to import)."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: PLC0415
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("USD export needs the 'usd-core' package (pip install usd-core)") from e
    return Gf, Sdf, Usd, UsdGeom, Vt
