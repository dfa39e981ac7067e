"""Command line: ``warp-pcisph run | scenes | info | surface | pack | export | preview | blender | render |
validate | bench``.

Exit codes are listed in :mod:`warp_pcisph.errors`.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ..errors import EXIT_FAIL, EXIT_OK, EXIT_SIGINT, InputError, OutputError, WarpPcisphError
from . import signals


class _ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a bad flag as one line and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise InputError(message)


def build_parser() -> argparse.ArgumentParser:
    from .run import run_arguments

    p = _ArgumentParser(prog="warp-pcisph", description="PCISPH liquids in NVIDIA Warp, written to USD.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_ArgumentParser)

    r = sub.add_parser("run", help="run a scene and write it to USD")
    run_arguments(r)

    sub.add_parser("scenes", help="list the built-in scenes")

    i = sub.add_parser("info", help="summarise a USD file written by warp-pcisph "
                                    "(exit 1 if frames are missing or unreadable)")
    i.add_argument("file", help="the .usd/.usda/.usdc file")

    from .surface import add_parsers as add_surface_parsers

    add_surface_parsers(sub)

    from .render import add_parsers as add_render_parsers

    add_render_parsers(sub)

    from ..validation import add_arguments as add_validation_arguments

    v = sub.add_parser("validate", help="compare with experiments and exact solutions; writes a report and plots")
    add_validation_arguments(v)

    from .bench import add_arguments as add_bench_arguments

    b = sub.add_parser("bench", help="benchmarks: tables and JSON (dam break, WCSPH, scaling, SPlisHSPlasH)")
    add_bench_arguments(b)
    return p


def cmd_run(args) -> int:
    from .run import cmd_run as run

    return run(args)


def cmd_scenes(args) -> int:
    from ..sim.scripts import builtin_scenes

    names = builtin_scenes()
    width = max(len(n) for n in names)
    for name, desc in names.items():
        print(f"{name:<{width}}  {desc}")
    return EXIT_OK


def cmd_info(args) -> int:
    from ..export.info import describe, format_description

    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"file: {args.file!r} does not exist")
    d = describe(path)
    print(format_description(d))
    return EXIT_FAIL if d.get("problems") else EXIT_OK


def cmd_surface(args) -> int:
    from .surface import cmd_surface as surface

    return surface(args)


def cmd_pack(args) -> int:
    from .surface import cmd_pack as pack

    return pack(args)


def cmd_validate(args) -> int:
    from ..validation import run_validation

    return run_validation(args)


def cmd_bench(args) -> int:
    from .bench import run_bench

    return run_bench(args)


def cmd_export(args) -> int:
    from .surface import cmd_export as export

    return export(args)


def cmd_preview(args) -> int:
    from .render import cmd_preview as preview

    return preview(args)


def cmd_blender(args) -> int:
    from .render import cmd_blender as blender

    return blender(args)


def cmd_render(args) -> int:
    from .render import cmd_render as render

    return render(args)


COMMANDS = {"run": cmd_run, "scenes": cmd_scenes, "info": cmd_info, "surface": cmd_surface, "pack": cmd_pack,
            "export": cmd_export, "preview": cmd_preview, "blender": cmd_blender, "render": cmd_render,
            "validate": cmd_validate, "bench": cmd_bench}


def _init_warp_quietly() -> None:
    """wp.init() without its banner, module-load lines or the native 'no CUDA driver' warning.

    The warning is printed by Warp's native library straight to file descriptor 2, so it is
    caught there and replayed only if initialisation fails. WARP_PCISPH_VERBOSE=1 keeps it all.
    """
    import os

    import warp as wp

    from ..util.quiet import captured_fd2

    if os.environ.get("WARP_PCISPH_VERBOSE", "") in ("", "0"):
        wp.config.log_level = 40
    with captured_fd2():
        wp.init()


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warp-pcisph: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """The program. Signals are noted from the first line on (see :mod:`.signals`)."""
    signals.install()
    old_warning = warnings.showwarning
    warnings.showwarning = _one_line_warning  # one line on stderr, no source location
    try:
        args = build_parser().parse_args(argv)
        signals.check()
        if args.command in ("run", "surface", "preview", "validate", "bench"):
            _init_warp_quietly()
        if args.command in ("validate", "bench"):
            signals.arm()  # no checkpoint to write: stop at once
        signals.check()
        return COMMANDS[args.command](args)
    except WarpPcisphError as exc:
        print(f"warp-pcisph: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except signals.Interrupted as exc:
        print("warp-pcisph: interrupted", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("warp-pcisph: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except OSError as exc:  # a write that no command converted: still one line
        err = OutputError.from_os_error(getattr(exc, "filename", None) or "?", exc)
        print(f"warp-pcisph: error: {err}", file=sys.stderr)
        return err.exit_code
    finally:
        signals.restore()
        warnings.showwarning = old_warning


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
