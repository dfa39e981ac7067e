"""``warp-pcisph preview``, ``blender`` and ``render``, and ``run --preview``."""

from __future__ import annotations

import time
from pathlib import Path

from ..errors import EXIT_OK, InputError
from ..util import inputs


def _size_arguments(p, width: int, height: int) -> None:
    p.add_argument("--width", type=inputs.positive_int_arg, default=width, help=f"pixels (default {width})")
    p.add_argument("--height", type=inputs.positive_int_arg, default=height, help=f"pixels (default {height})")


def add_parsers(sub) -> None:
    """The three sub-commands' parsers."""
    p = sub.add_parser("preview", help="a PNG of one frame of a USD file, drawn on the CPU (no Blender needed)")
    p.add_argument("file", help="the .usd/.usda/.usdc file")
    p.add_argument("-o", "--out", metavar="FILE.png", help="the image (default: FILE.png beside the USD)")
    p.add_argument("--frame", type=inputs.non_negative_int_arg, help="frame index (default: the last)")
    _size_arguments(p, 960, 540)
    b = sub.add_parser("blender", help="a ready .blend of a USD file: import, fps, frame range, camera, light, "
                                       "water material, points hidden (needs the 'blender' extra)")
    b.add_argument("file", help="the .usd/.usda/.usdc file")
    b.add_argument("-o", "--out", metavar="FILE.blend", help="the .blend (default: FILE.blend beside the USD)")
    r = sub.add_parser("render", help="render frames of a USD file with Blender (Cycles) to a PNG or an MP4 "
                                      "(needs the 'blender' extra)")
    r.add_argument("file", help="the .usd/.usda/.usdc file")
    r.add_argument("-o", "--out", required=True, metavar="OUT.png|OUT.mp4",
                   help="a PNG (one frame; several: OUT.####.png) or an H.264 MP4 at the file's fps")
    r.add_argument("--frames", metavar="A:B", help="frames A..B inclusive, or one frame A (default: every frame; "
                                                   "the last for a PNG)")
    r.add_argument("--samples", type=inputs.positive_int_arg, default=32, help="Cycles samples per pixel (32)")
    _size_arguments(r, 960, 540)


def _usd(args) -> Path:
    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"file: {args.file!r} does not exist")
    return path


def cmd_preview(args) -> int:
    from ..render.preview import preview

    path = _usd(args)
    out = Path(args.out) if args.out else path.with_suffix(".png")
    t = time.perf_counter()
    scene = preview(path, out, args.frame, args.width, args.height)
    print(f"wrote {out} (frame {scene.index}, {len(scene.positions)} particles, {args.width}x{args.height}, "
          f"{time.perf_counter() - t:.2f} s)")
    return EXIT_OK


def run_preview(target: str, usd: Path) -> None:
    """``run --preview [FILE.png]``: a preview of the last frame written (default: the USD's name with .png)."""
    from ..render.preview import preview

    out = Path(target) if target else usd.with_suffix(".png")
    preview(usd, out)
    print(f"preview: {out}")


def cmd_blender(args) -> int:
    from ..render.blender import check_output, run_blender

    path = _usd(args)
    out = check_output(args.out or path.with_suffix(".blend"), (".blend",), "-o")
    got = run_blender(path, blend=out)
    print(f"wrote {out} ({got['fps']:g} fps, frames {got['frame_start']}..{got['frame_end']}; "
          f"points hidden: {', '.join(got.get('hidden', [])) or 'none'})")
    return EXIT_OK


def cmd_render(args) -> int:
    from ..render.blender import IMAGE_SUFFIXES, VIDEO_SUFFIXES, check_output, parse_frames, render_spec, run_blender
    from ..render.blender import stage_times

    path = _usd(args)
    out = check_output(args.out, IMAGE_SUFFIXES + VIDEO_SUFFIXES, "-o")
    _, last = stage_times(path)
    frames = parse_frames(args.frames, last)
    if args.frames is None and out.suffix.lower() in IMAGE_SUFFIXES:
        frames = (last, last)
    t = time.perf_counter()
    spec = render_spec(out, frames, args.width, args.height, args.samples)
    got = run_blender(path, render=spec)
    n = frames[1] - frames[0] + 1
    shown = out if "#" not in spec["path"] else out.with_name(out.stem + ".####" + out.suffix)
    print(f"wrote {shown} (frames {frames[0]}..{frames[1]}: {n} at {got['fps']:g} fps, {args.width}x{args.height}, "
          f"{args.samples} samples, {time.perf_counter() - t:.1f} s)")
    return EXIT_OK
