"""``warp-pcisph run``: a scene (or a checkpoint) to USD, with statistics, progress and checkpoints."""

from __future__ import annotations

import json
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from ..errors import EXIT_DIVERGED, EXIT_OK, InputError, OutputError, SimulationDiverged
from ..util import inputs
from . import signals
from .surface import fps_note, reconstructor, run_surface_arguments, surface_settings

# flags that change the scene or its outputs: a resumed run takes them from its checkpoint
SCENE_FLAGS = ("spacing", "fps", "method", "boundary", "eta", "error", "dt", "max_particles", "out", "stats", "set")
SCENE_SWITCHES = ("no_out", "usd_boundary", "usd_points", "allow_escape", "no_points_twin", "surface",
                  "surface_cell", "surface_iso", "surface_smoothing")


@dataclass
class Outputs:
    """Where a run writes, and how (what a checkpoint remembers to resume into the same files)."""

    out: Path | None
    stats: Path | None
    checkpoint: Path | None
    checkpoint_every: int
    usd_boundary: bool
    usd_points: bool
    run_id: str
    points_twin: bool = True
    surface: dict | None = None
    """Reconstruction settings of the surface mesh (``cell``, ``iso``, ``smoothing``), or None for none."""

    def extra(self, stats_offset: int | None) -> dict:
        return {"out": str(self.out) if self.out else None, "stats": str(self.stats) if self.stats else None,
                "stats_offset": stats_offset, "checkpoint_every": self.checkpoint_every,
                "usd_boundary": self.usd_boundary, "usd_points": self.usd_points, "run_id": self.run_id,
                "points_twin": self.points_twin, "surface": self.surface}


def _scene_from_args(args):
    from ..sim.options import set_setting
    from ..sim.scripts import load_scene

    scene = load_scene(args.scene or "dam_break")
    scene.check_configs()  # the overrides below write into them
    for flag, field in (("spacing", "spacing"), ("duration", "duration"), ("fps", "fps"), ("method", "method"),
                        ("max_particles", "max_particles")):
        if getattr(args, flag) is not None:
            setattr(scene, field, getattr(args, flag))
    if args.boundary is not None:
        scene.boundary.model = args.boundary
    if args.eta is not None:
        scene.pcisph.eta = args.eta
    if args.error is not None:
        scene.pcisph.error = args.error
    if args.dt is not None:
        scene.time.dt = args.dt
    if args.allow_escape:
        scene.allow_escape = True
    for key, value in args.set or ():
        set_setting(scene, key, value)
    scene.validate()
    return scene


def _outputs(args, scene_name: str) -> Outputs:
    from ..export.usd import check_output_path
    from ..sim.checkpoint import SUFFIX

    out = None
    if args.no_out:
        if args.out is not None:
            raise InputError("--out: cannot be combined with --no-out")
    else:
        out = check_output_path(args.out if args.out is not None else f"{scene_name}.usd")
    every = args.checkpoint_every or 0
    if every and out is None:
        raise InputError("--checkpoint-every: needs a USD output to resume into (drop --no-out)")
    ckpt = out.with_name(out.name + SUFFIX) if every else None
    stats = inputs.writable_file("--stats", args.stats) if args.stats is not None else None
    if stats is not None and out is not None:
        from ..export.schema import frames_dir_for
        from ..util.filelock import lock_path

        taken = {out.resolve(): "--out", lock_path(out).resolve(): "the output's lock file"}
        if ckpt is not None:
            taken[ckpt.resolve()] = "the checkpoint"
        clash = taken.get(stats.resolve())
        if clash or stats.resolve().parent == frames_dir_for(out).resolve():
            raise InputError(f"--stats: '{stats}' is {clash or 'inside the frames folder of --out'}; "
                             f"give it its own file name")
    return Outputs(out, stats, ckpt, every, bool(args.usd_boundary), bool(args.usd_points), uuid.uuid4().hex,
                   points_twin=not args.no_points_twin, surface=surface_settings(args))


class _Progress:
    """tqdm bar over simulated time; silent when not on a terminal or with --quiet."""

    def __init__(self, start: float, total: float, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=round(total, 6), initial=round(start, 6), unit="s", unit_scale=False,
                            bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}{postfix}]")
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
            self.bar.set_postfix_str(f"{rate:.1f} steps/s, it {rec.iterations}, "
                                     f"comp {rec.density_error_max * 100:.2f} %", refresh=False)
            self._last, self._steps = now, 0
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _StatsFile:
    """The ``--stats`` JSON-lines file; a failed write becomes :class:`OutputError`."""

    def __init__(self, path: Path, offset: int | None):
        self.path = path
        try:
            if offset is None:
                self.f = open(path, "w", encoding="utf-8")
            else:  # resuming: drop the lines of steps after the checkpoint, which run again
                self.f = open(path, "r+", encoding="utf-8")
                self.f.truncate(offset)
                self.f.seek(offset)
        except OSError as exc:
            raise OutputError.from_os_error(path, exc) from None

    def write(self, rec) -> None:
        try:
            self.f.write(json.dumps(rec.to_dict()) + "\n")
            if rec.frame >= 0:
                self.f.flush()
        except OSError as exc:
            raise OutputError.from_os_error(self.path, exc) from None

    def tell(self) -> int:
        try:
            self.f.flush()
            return self.f.tell()
        except OSError as exc:
            raise OutputError.from_os_error(self.path, exc) from None

    def close(self) -> None:
        try:
            self.f.close()
        except OSError:
            pass  # reported already by the write that failed


def cmd_run(args) -> int:
    if args.resume is not None:
        return _resume(args)
    scene = _scene_from_args(args)
    if args.settings:
        from ..sim.options import settings

        for key, value in settings(scene).items():
            print(f"{key} = {','.join(f'{v:g}' for v in value) if isinstance(value, tuple) else value}")
        return EXIT_OK
    outputs = _outputs(args, scene.name)
    if outputs.checkpoint is not None:
        from ..sim.checkpoint import check_storable

        check_storable(scene)
    signals.check()
    sim = scene.build(device=args.device, threads=args.threads)
    return _drive(sim, args, outputs, append_until=None, stats_offset=None, duration=None)


def _resume(args) -> int:
    from ..sim import checkpoint
    from ..sim.simulation import Simulation

    for flag in SCENE_FLAGS + SCENE_SWITCHES:
        if getattr(args, flag, None) not in (None, False):
            raise InputError(f"--{flag.replace('_', '-')}: cannot be combined with --resume "
                             f"(the checkpoint holds the scene and its outputs)")
    sim = Simulation.resume(args.resume, device=args.device, threads=args.threads, duration=args.duration)
    try:
        meta = sim.checkpoint_meta
        if args.scene is not None:
            from ..sim.scripts import load_scene

            if checkpoint.fingerprint(load_scene(args.scene)) != meta["fingerprint"]:
                raise InputError(f"scene: {args.scene!r} is not the scene checkpoint '{args.resume}' was written from")
        x = meta.get("extra") or {}
        if not x.get("out") or not x.get("run_id"):
            raise InputError(f"checkpoint: '{args.resume}' was not written by 'warp-pcisph run --checkpoint-every'")
        out = Path(x["out"])
        every = args.checkpoint_every if args.checkpoint_every is not None else int(x.get("checkpoint_every") or 0)
        outputs = Outputs(out, Path(x["stats"]) if x.get("stats") else None,
                          out.with_name(out.name + checkpoint.SUFFIX) if every else None,
                          every, bool(x.get("usd_boundary")), bool(x.get("usd_points")), str(x["run_id"]),
                          points_twin=bool(x.get("points_twin", True)), surface=x.get("surface"))
    except BaseException:
        sim.close()
        raise
    return _drive(sim, args, outputs, append_until=int(meta["emitted"]), stats_offset=x.get("stats_offset"),
                  duration=None)


def _open_outputs(sim, o: Outputs, append_until, stats_offset):
    """The exporter and the stats file, registered as callbacks (in this order: frames, then checkpoints)."""
    exporter = stats = None
    try:
        if o.out is not None:
            from ..export.usd import UsdExporter

            surface = None
            if o.surface is not None:
                surface = reconstructor(sim.model.spacing, o.surface["cell"], o.surface["iso"], o.surface["smoothing"],
                                        sim.launcher.threads, str(sim.device))
            exporter = UsdExporter(o.out, sim.geometry, boundary_particles=o.usd_boundary, points=o.usd_points,
                                   points_twin=o.points_twin, surface=surface, run_id=o.run_id,
                                   append_until=append_until)
            sim.add_frame_callback(exporter.write_frame)
        if o.stats is not None:
            stats = _StatsFile(o.stats, stats_offset if append_until is not None else None)
            sim.add_step_callback(stats.write)
    except BaseException:
        if exporter is not None:
            exporter.close()
        raise
    return exporter, stats


def _save_checkpoint(sim, o: Outputs, stats) -> None:
    sim.save_checkpoint(o.checkpoint, extra=o.extra(stats.tell() if stats is not None else None))


def _drive(sim, args, o: Outputs, append_until, stats_offset, duration) -> int:
    """Run ``sim`` to its end, writing the outputs; every way out closes them and reports in one line."""
    exporter = stats = None
    end = sim.scene.frame_count / sim.fps - 1.0 / sim.fps if duration is None else duration
    progress = _Progress(sim.time, end, enabled=not args.quiet and sys.stderr.isatty())
    status = EXIT_OK
    try:
        signals.check()
        exporter, stats = _open_outputs(sim, o, append_until, stats_offset)
        if o.checkpoint is not None:
            start = sim.frame

            def on_frame(frame):
                if frame.index > start and frame.index % o.checkpoint_every == 0:
                    _save_checkpoint(sim, o, stats)

            sim.add_frame_callback(on_frame)
        sim.add_step_callback(progress.update)
        sim.add_step_callback(lambda rec: signals.check())
        t_run = time.perf_counter()
        summary = sim.run(duration)
        t_run = time.perf_counter() - t_run
        signals.check()  # one that came during the last step still ends the run as interrupted
        if o.checkpoint is not None:  # the end of this run: it can be extended with --resume --duration
            _save_checkpoint(sim, o, stats)
        progress.close()
        print(summary.line())
    except (SimulationDiverged, OutputError, signals.Interrupted) as exc:
        progress.close()
        kept = f"; {exporter.frames_written} frames kept in {o.out}" if exporter is not None else ""
        if isinstance(exc, signals.Interrupted):
            status = exc.exit_code
            saved = ""
            if o.checkpoint is not None and exporter is not None:
                try:
                    _save_checkpoint(sim, o, stats)
                    saved = f"; checkpoint {o.checkpoint} (resume with: warp-pcisph run --resume {o.checkpoint})"
                except OutputError as err:
                    saved = f"; {err}"
            print(f"warp-pcisph: interrupted at t = {sim.time:.4f} s (step {sim.step_count}){kept}{saved}",
                  file=sys.stderr)
        else:
            status = EXIT_DIVERGED if isinstance(exc, SimulationDiverged) else exc.exit_code
            print(f"warp-pcisph: error: {exc}{kept}", file=sys.stderr)
    finally:
        if exporter is not None:
            exporter.close()
        if stats is not None:
            stats.close()
        sim.close()
    if status == EXIT_OK and exporter is not None:
        if exporter.surface is not None and exporter.frames_written:
            per = exporter.surface_seconds / exporter.frames_written
            share = exporter.surface_seconds / max(t_run, 1e-9)
            print(f"surface: {per * 1e3:.0f} ms per frame, {exporter.surface_seconds:.1f} s of the run's "
                  f"{t_run:.1f} s ({share:.0%})")
        print(f"wrote {o.out} ({exporter.frames_written} frames at {fps_note(sim.fps)})")
        if getattr(args, "preview", None) is not None and exporter.frames_written:
            from .render import run_preview

            run_preview(args.preview, o.out)
    return status


def run_arguments(r) -> None:
    """The flags of ``run`` (added to its sub-parser)."""
    from ..sim.options import parse_assignment
    from ..boundary import MODELS as BOUNDARY_MODELS
    from ..solvers import METHODS

    r.add_argument("scene", nargs="?", default=None,
                   help="built-in scene name or path to a scene script (default: dam_break)")
    r.add_argument("--spacing", type=inputs.positive_float_arg, help="particle spacing [m]")
    r.add_argument("--duration", type=inputs.positive_float_arg,
                   help="simulated time [s] (with --resume: the new end time)")
    r.add_argument("--fps", type=inputs.positive_float_arg, help="output frames per second")
    r.add_argument("--method", choices=list(METHODS), help="pressure solver")
    r.add_argument("--boundary", choices=list(BOUNDARY_MODELS),
                   help="boundary model: particles (sampled walls) or implicit (exact integrals over the solid)")
    r.add_argument("--eta", type=inputs.positive_float_arg,
                   help="PCISPH density error threshold (fraction, 0.01 = 1 %%)")
    r.add_argument("--error", choices=["max", "mean"], help="PCISPH stopping rule: max or mean compression")
    r.add_argument("--dt", type=inputs.positive_float_arg, help="fixed time step [s] (default: adaptive CFL)")
    r.add_argument("--set", action="append", type=parse_assignment, metavar="KEY=VALUE",
                   help="set any scene setting by its dotted name, e.g. pcisph.eta=0.005 or settle.duration=0 "
                        "(repeatable; --settings lists them)")
    r.add_argument("--settings", action="store_true",
                   help="print every setting of the scene (after the flags above) and exit")
    r.add_argument("--stats", metavar="FILE.jsonl", help="write one JSON object per time step")
    r.add_argument("--out", metavar="FILE.usd", help="USD output (.usd/.usdc binary, .usda text); default SCENE.usd")
    r.add_argument("--no-out", action="store_true", help="write no USD file")
    r.add_argument("--usd-boundary", action="store_true", help="also export the boundary particles")
    r.add_argument("--usd-points", action="store_true", help="export UsdGeom.Points instead of a PointInstancer")
    run_surface_arguments(r)
    r.add_argument("--device", default="cpu", help="Warp device (default: cpu)")
    r.add_argument("--threads", type=inputs.threads_arg,
                   help=f"CPU worker threads (default: all cores; at most {inputs.max_threads()})")
    r.add_argument("--max-particles", type=inputs.positive_int_arg,
                   help="refuse scenes with more particles (default 10,000,000)")
    r.add_argument("--allow-escape", action="store_true",
                   help="keep running when fluid leaves the tank (default: stop, exit 3)")
    r.add_argument("--checkpoint-every", type=inputs.positive_int_arg, metavar="K",
                   help="write OUT.checkpoint every K frames and on SIGINT/SIGTERM")
    r.add_argument("--resume", metavar="FILE.checkpoint", help="continue the run of a checkpoint, appending to its USD")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--preview", nargs="?", const="", metavar="FILE.png",
                   help="after the run, a PNG of its last frame (default: the USD's name with .png)")


__all__ = ["cmd_run", "run_arguments", "Outputs"]
