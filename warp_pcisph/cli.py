"""Command line: ``warp-pcisph run | scenes | info | surface | pack | validate | bench``.

Exit codes are listed in :mod:`warp_pcisph.errors`.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
import warnings
from pathlib import Path

from . import inputs
from .errors import EXIT_DIVERGED, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM, InputError, SimulationDiverged


class _ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a bad flag as one line and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise InputError(message)


class _Terminated(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    from .solvers import METHODS

    p = _ArgumentParser(prog="warp-pcisph", description="PCISPH liquids in NVIDIA Warp, written to USD.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)

    r = sub.add_parser("run", help="run a scene and write it to USD")
    r.add_argument("scene", nargs="?", default="dam_break", help="built-in scene name or path to a scene script (default: dam_break)")
    r.add_argument("--spacing", type=inputs.positive_float_arg, help="particle spacing [m]")
    r.add_argument("--duration", type=inputs.positive_float_arg, help="simulated time [s]")
    r.add_argument("--fps", type=inputs.positive_float_arg, help="output frames per second")
    r.add_argument("--method", choices=list(METHODS), help="pressure solver")
    r.add_argument("--eta", type=inputs.positive_float_arg, help="PCISPH density error threshold (fraction, 0.01 = 1 %%)")
    r.add_argument("--error", choices=["max", "mean"], help="PCISPH stopping rule: max or mean compression")
    r.add_argument("--dt", type=inputs.positive_float_arg, help="fixed time step [s] (default: adaptive CFL)")
    r.add_argument("--stats", metavar="FILE.jsonl", help="write one JSON object per time step")
    r.add_argument("--out", metavar="FILE.usd", help="USD output (.usd/.usdc binary, .usda text); default SCENE.usd")
    r.add_argument("--no-out", action="store_true", help="write no USD file")
    r.add_argument("--usd-boundary", action="store_true", help="also export the boundary particles")
    r.add_argument("--usd-points", action="store_true", help="export UsdGeom.Points instead of a PointInstancer")
    r.add_argument("--no-points-twin", action="store_true",
                   help="no UsdGeom.Points twin of the PointInstancer (the twin carries the attributes into Blender)")
    _add_surface_arguments(r, "--surface-")
    r.add_argument("--surface", action=argparse.BooleanOptionalAction, default=True,
                   help="write the free-surface mesh of every frame (default: on; ~15 %% of the simulation time "
                        "on the default scene, ~2.5x the file size)")
    r.add_argument("--device", default="cpu", help="Warp device (default: cpu)")
    r.add_argument("--threads", type=inputs.positive_int_arg, help="CPU worker threads (default: all cores)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")

    sub.add_parser("scenes", help="list the built-in scenes")

    i = sub.add_parser("info", help="summarise a USD file written by warp-pcisph")
    i.add_argument("file", help="the .usd/.usda/.usdc file")

    m = sub.add_parser("surface", help="mesh the free surface of every frame of a particle cache into a new USD")
    m.add_argument("file", help="a .usd/.usda/.usdc file written by warp-pcisph run")
    m.add_argument("--out", metavar="NEW.usd", help="output (default FILE_surface.usd beside FILE)")
    _add_surface_arguments(m, "--")
    m.add_argument("--threads", type=inputs.positive_int_arg, help="CPU worker threads (default: all cores)")
    m.add_argument("--quiet", action="store_true", help="no per-frame lines")

    k = sub.add_parser("pack", help="one self-contained file with every frame (usdz, or a flattened .usdc)")
    k.add_argument("file", help="a .usd/.usda/.usdc file written by warp-pcisph")
    k.add_argument("out", nargs="?", metavar="OUT.usdz", help="output .usdz (default FILE.usdz) or .usdc/.usd")

    from .validation import add_arguments as add_validation_arguments

    v = sub.add_parser("validate", help="compare with experiments and exact solutions; writes a report and plots")
    add_validation_arguments(v)

    from .bench import add_arguments as add_bench_arguments

    b = sub.add_parser("bench", help="benchmarks: tables and JSON (dam break, WCSPH, scaling, SPlisHSPlasH)")
    add_bench_arguments(b)
    return p


def _non_negative_int_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def _add_surface_arguments(p, prefix: str) -> None:
    p.add_argument(f"{prefix}cell", type=inputs.positive_float_arg, default=0.5, metavar="F",
                   help="surface: marching-cubes cell [particle spacings] (default 0.5)")
    p.add_argument(f"{prefix}iso", type=inputs.positive_float_arg, default=0.6, metavar="F",
                   help="surface: iso level of the colour field, 1 = inside (default 0.6)")
    p.add_argument(f"{prefix}smoothing", type=_non_negative_int_arg, default=10, metavar="N",
                   help="surface: smoothing iterations (default 10)")


def _reconstructor(spacing: float, cell: float, iso: float, smoothing: int, threads, device: str = "cpu"):
    from .parallel import default_thread_count
    from .surface import SurfaceReconstructor

    try:
        return SurfaceReconstructor(spacing, cell=cell, iso=iso, smoothing=smoothing,
                                    threads=threads or default_thread_count(), device=device)
    except ValueError as exc:
        raise InputError(f"surface: {exc}") from None


def _fps_note(fps: float) -> str:
    return (f"{fps:g} fps: set Blender's frame rate to {fps:g} (Output Properties > Format > Frame Rate), "
            "it keeps its own 24 otherwise")


# -- run ------------------------------------------------------------------------------------
def _scene_from_args(args):
    from .scene import load_scene

    scene = load_scene(args.scene)
    if args.spacing is not None:
        scene.spacing = args.spacing
    if args.duration is not None:
        scene.duration = args.duration
    if args.fps is not None:
        scene.fps = args.fps
    if args.method is not None:
        scene.method = args.method
    if args.eta is not None:
        scene.pcisph.eta = args.eta
    if args.error is not None:
        scene.pcisph.error = args.error
    if args.dt is not None:
        scene.time.dt = args.dt
    scene.validate()
    return scene


class _Progress:
    """tqdm bar over simulated time; silent when not on a terminal or with --quiet."""

    def __init__(self, total: float, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=round(total, 6), unit="s", unit_scale=False, bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}{postfix}]")
        self._last = time.perf_counter()
        self._steps = 0

    def update(self, rec) -> None:
        if self.bar is None:
            return
        self._steps += 1
        self.bar.n = round(rec.t, 6)
        now = time.perf_counter()
        if now - self._last > 0.25:
            rate = self._steps / (now - self._last)
            self.bar.set_postfix_str(f"{rate:.1f} steps/s, it {rec.iterations}, comp {rec.density_error_max * 100:.2f} %", refresh=False)
            self._last, self._steps = now, 0
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_run(args) -> int:
    scene = _scene_from_args(args)
    out_path = None
    if not args.no_out:
        from .export.usd import check_output_path

        out_path = check_output_path(args.out if args.out else f"{scene.name}.usd")
    elif args.out:
        raise InputError("--out: cannot be combined with --no-out")
    stats_path = inputs.writable_file("--stats", args.stats) if args.stats else None

    sim = scene.build(device=args.device, threads=args.threads)
    exporter = None
    stats_file = None
    progress = _Progress(scene.frame_count / scene.fps - 1.0 / scene.fps, enabled=not args.quiet and sys.stderr.isatty())
    status = EXIT_OK

    def on_term(signum, frame):
        raise _Terminated()

    old_term = signal.signal(signal.SIGTERM, on_term)
    try:
        if out_path is not None:
            from .export.usd import UsdExporter

            surface = None
            if args.surface:
                surface = _reconstructor(scene.spacing, args.surface_cell, args.surface_iso, args.surface_smoothing,
                                         args.threads, args.device)
            exporter = UsdExporter(out_path, sim.geometry, boundary_particles=args.usd_boundary, points=args.usd_points,
                                   points_twin=not args.no_points_twin, surface=surface)
            sim.add_frame_callback(exporter.write_frame)
        if stats_path is not None:
            stats_file = open(stats_path, "w", encoding="utf-8")

            def write_stats(rec):
                stats_file.write(json.dumps(rec.to_dict()) + "\n")
                if rec.frame >= 0:
                    stats_file.flush()

            sim.add_step_callback(write_stats)
        sim.add_step_callback(progress.update)
        t_run = time.perf_counter()
        summary = sim.run()
        t_run = time.perf_counter() - t_run
        progress.close()
        print(summary.line())
    except SimulationDiverged as exc:
        progress.close()
        kept = f"; {exporter.frames_written} frames kept in {out_path}" if exporter is not None else ""
        print(f"warp-pcisph: error: {exc}{kept}", file=sys.stderr)
        status = EXIT_DIVERGED
    except (KeyboardInterrupt, _Terminated) as exc:
        progress.close()
        status = EXIT_SIGINT if isinstance(exc, KeyboardInterrupt) else EXIT_SIGTERM
        kept = f"; {exporter.frames_written} frames kept in {out_path}" if exporter is not None else ""
        print(f"warp-pcisph: interrupted at t = {sim.time:.4f} s (step {sim.step_count}){kept}", file=sys.stderr)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if exporter is not None:
            exporter.close()
        if stats_file is not None:
            stats_file.close()
        sim.close()
    if status == EXIT_OK and out_path is not None:
        if exporter.surface is not None and exporter.frames_written:
            per = exporter.surface_seconds / exporter.frames_written
            share = exporter.surface_seconds / max(t_run, 1e-9)
            print(f"surface: {per * 1e3:.0f} ms per frame, {exporter.surface_seconds:.1f} s of the run's {t_run:.1f} s ({share:.0%})")
        print(f"wrote {out_path} ({exporter.frames_written} frames at {_fps_note(scene.fps)})")
    return status


def cmd_scenes(args) -> int:
    from .scene import builtin_scenes

    names = builtin_scenes()
    width = max(len(n) for n in names)
    for name, desc in names.items():
        print(f"{name:<{width}}  {desc}")
    return EXIT_OK


def cmd_info(args) -> int:
    from .export.info import describe, format_description

    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"file: {args.file!r} does not exist")
    print(format_description(describe(path)))
    return EXIT_OK


def cmd_surface(args) -> int:
    from .export.cache import mesh_cache, open_cache, read_geometry

    src = Path(args.file)
    stage, _ = open_cache(src)
    spacing = 2.0 * read_geometry(stage).particle_radius
    del stage
    out = Path(args.out) if args.out else src.with_name(src.stem + "_surface" + (src.suffix or ".usd"))
    rec = _reconstructor(spacing, args.cell, args.iso, args.smoothing, args.threads)

    def report(frame, ex):
        if not args.quiet:
            print(f"frame {frame.index}: {frame.particle_count} particles, {rec.last_stats['triangles']} triangles")

    t = time.perf_counter()
    frames = mesh_cache(src, out, rec, progress=report)
    wall = time.perf_counter() - t
    print(f"wrote {out} ({frames} frames with surface meshes, {wall / max(frames, 1) * 1e3:.0f} ms per frame)")
    return EXIT_OK


def cmd_pack(args) -> int:
    from .export.cache import pack

    out = pack(args.file, args.out)
    print(f"wrote {out} ({out.stat().st_size / 2**20:.1f} MiB, self-contained)")
    return EXIT_OK


def cmd_validate(args) -> int:
    from .validation import run_validation

    return run_validation(args)


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(args)


COMMANDS = {"run": cmd_run, "scenes": cmd_scenes, "info": cmd_info, "surface": cmd_surface, "pack": cmd_pack,
            "validate": cmd_validate, "bench": cmd_bench}


def _init_warp_quietly() -> None:
    """wp.init() without its banner, module-load lines or the native 'no CUDA driver' warning.

    The warning is printed by Warp's native library straight to file descriptor 2, so it is
    caught there and replayed only if initialisation fails. WARP_PCISPH_VERBOSE=1 keeps it all.
    """
    import tempfile

    import warp as wp

    if os.environ.get("WARP_PCISPH_VERBOSE", "") not in ("", "0"):
        wp.init()
        return
    wp.config.log_level = 40
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as buf:
        os.dup2(buf.fileno(), 2)
        try:
            wp.init()
        except BaseException:
            os.dup2(saved, 2)
            buf.seek(0)
            sys.stderr.write(buf.read().decode(errors="replace"))
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warp-pcisph: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    warnings.showwarning = _one_line_warning  # one line on stderr, no source location
    try:
        args = build_parser().parse_args(argv)
        if args.command in ("run", "surface", "validate", "bench"):
            _init_warp_quietly()
        return COMMANDS[args.command](args)
    except InputError as exc:
        print(f"warp-pcisph: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("warp-pcisph: interrupted", file=sys.stderr)
        return EXIT_SIGINT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
