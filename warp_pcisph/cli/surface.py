"""The surface flags of ``run``, and the ``surface``, ``pack`` and ``export`` commands."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import EXIT_OK, InputError
from ..util import inputs

SURFACE_DEFAULTS = {"cell": 0.5, "iso": 0.6, "smoothing": 10}
"""Reconstruction defaults (see :class:`~warp_pcisph.surface.SurfaceReconstructor`)."""


def add_surface_arguments(p, prefix: str, defaults: bool = True) -> None:
    """``{prefix}cell``, ``{prefix}iso``, ``{prefix}smoothing``; without ``defaults`` they stay None when not given."""
    d = SURFACE_DEFAULTS if defaults else {}
    p.add_argument(f"{prefix}cell", type=inputs.positive_float_arg, default=d.get("cell"), metavar="F",
                   help="surface: marching-cubes cell [particle spacings] (default 0.5)")
    p.add_argument(f"{prefix}iso", type=inputs.positive_float_arg, default=d.get("iso"), metavar="F",
                   help="surface: iso level of the colour field, 1 = inside (default 0.6)")
    p.add_argument(f"{prefix}smoothing", type=inputs.non_negative_int_arg, default=d.get("smoothing"), metavar="N",
                   help="surface: smoothing iterations (default 10)")


def run_surface_arguments(r) -> None:
    """The output flags of ``run`` about the surface mesh and the Points twin."""
    r.add_argument("--no-points-twin", action="store_true",
                   help="no UsdGeom.Points twin of the PointInstancer (the twin carries the attributes into Blender)")
    add_surface_arguments(r, "--surface-", defaults=False)
    r.add_argument("--surface", action=argparse.BooleanOptionalAction, default=None,
                   help="write the free-surface mesh of every frame (default: on; the run's last lines say what it "
                        "cost; ~2.5x the file size)")


def surface_settings(args) -> dict | None:
    """``{"cell", "iso", "smoothing"}`` of ``run``'s flags, or None with ``--no-surface``."""
    if args.surface is False:
        return None
    return {k: (getattr(args, f"surface_{k}") if getattr(args, f"surface_{k}") is not None else v)
            for k, v in SURFACE_DEFAULTS.items()}


def reconstructor(spacing: float, cell: float, iso: float, smoothing: int, threads, device: str = "cpu"):
    """A :class:`~warp_pcisph.surface.SurfaceReconstructor`; a bad parameter is an :class:`InputError`."""
    from ..sph.launcher import default_thread_count
    from ..surface import SurfaceReconstructor

    try:
        return SurfaceReconstructor(spacing, cell=cell, iso=iso, smoothing=smoothing,
                                    threads=threads or default_thread_count(), device=device)
    except ValueError as exc:
        raise InputError(f"surface: {exc}") from None


def fps_note(fps: float) -> str:
    """The reminder on the run's last line: Blender plays at its own 24 fps unless told."""
    return (f"{fps:g} fps: Blender's importer keeps its own 24; set it to {fps:g} (Output Properties > Format > "
            "Frame Rate) or make a .blend with `warp-pcisph blender FILE.usd`")


def add_parsers(sub) -> None:
    """The ``surface`` and ``pack`` sub-commands."""
    m = sub.add_parser("surface", help="mesh the free surface of every frame of a particle cache into a new USD")
    m.add_argument("file", help="a .usd/.usda/.usdc file written by warp-pcisph run")
    m.add_argument("--out", metavar="NEW.usd", help="output (default FILE_surface.usd beside FILE)")
    add_surface_arguments(m, "--")
    m.add_argument("--threads", type=inputs.threads_arg,
                   help=f"CPU worker threads (default: all cores; at most {inputs.max_threads()})")
    m.add_argument("--quiet", action="store_true", help="no per-frame lines")

    k = sub.add_parser("pack", help="one self-contained file with every frame (usdz, or a flattened .usdc)")
    k.add_argument("file", help="a .usd/.usda/.usdc file written by warp-pcisph")
    k.add_argument("out", nargs="?", metavar="OUT.usdz", help="output .usdz (default FILE.usdz) or .usdc/.usd")

    e = sub.add_parser("export", help="the run in other formats: --vtk DIR writes VTK files for ParaView "
                                      "(particles and surface per frame, .pvd time series)")
    e.add_argument("file", help="a .usd/.usda/.usdc file written by warp-pcisph")
    e.add_argument("--vtk", required=True, metavar="DIR", help="folder for the .vtu files and .pvd series")


def cmd_surface(args) -> int:
    from ..export.cache import mesh_cache, open_cache, read_geometry

    src = Path(args.file)
    stage, _ = open_cache(src)
    spacing = 2.0 * read_geometry(stage).particle_radius
    del stage
    out = Path(args.out) if args.out else src.with_name(src.stem + "_surface" + (src.suffix or ".usd"))
    rec = reconstructor(spacing, args.cell, args.iso, args.smoothing, args.threads)

    def report(frame, ex):
        if not args.quiet:
            print(f"frame {frame.index}: {frame.particle_count} particles, {rec.last_stats['triangles']} triangles")

    t = time.perf_counter()
    frames = mesh_cache(src, out, rec, progress=report)
    wall = time.perf_counter() - t
    print(f"wrote {out} ({frames} frames with surface meshes, {wall / max(frames, 1) * 1e3:.0f} ms per frame)")
    return EXIT_OK


def cmd_export(args) -> int:
    from ..export.vtk import export_vtk

    t = time.perf_counter()
    got = export_vtk(args.file, args.vtk)
    surface = f" and {got['surface']}" if got["surface"] else ""
    print(f"wrote {got['particles']}{surface} ({got['frames']} frames, {time.perf_counter() - t:.1f} s)")
    return EXIT_OK


def cmd_pack(args) -> int:
    from ..export.cache import pack

    out = pack(args.file, args.out)
    print(f"wrote {out} ({out.stat().st_size / 2**20:.1f} MiB, self-contained)")
    return EXIT_OK
