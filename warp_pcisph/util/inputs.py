"""Validators for input where it enters (scene fields, flags, output paths).

Each raises :class:`~warp_pcisph.errors.InputError` with a message that names the field
and the value, e.g. ``spacing: must be > 0, got -1``. The command line's argparse types
(:func:`arg_type`) wrap the same functions, so a flag and the scene field it sets give the
same rule.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from ..errors import InputError


def finite(name: str, value) -> float:
    """``value`` as a finite float (a string or a bool is not a number here)."""
    if isinstance(value, (str, bytes, bool)):
        raise InputError(f"{name}: expected a number, got {value!r}")
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(f):
        raise InputError(f"{name}: must be finite, got {value!r}")
    return f


def positive(name: str, value) -> float:
    """``value`` as a finite float > 0."""
    f = finite(name, value)
    if f <= 0:
        raise InputError(f"{name}: must be > 0, got {value!r}")
    return f


def integer(name: str, value, minimum: int | None = None) -> int:
    """``value`` as an int (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{name}: must be an integer{'' if minimum is None else f' >= {minimum}'}, got {value!r}")
    if minimum is not None and value < minimum:
        raise InputError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return value


def vec3(name: str, value) -> tuple[float, float, float]:
    """``value`` as three finite floats."""
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
    if len(items) != 3:
        raise InputError(f"{name}: expected 3 numbers, got {value!r}")
    return tuple(finite(f"{name}[{i}]", v) for i, v in enumerate(items))  # type: ignore[return-value]


def point(name: str, value, dim: int) -> tuple[float, float, float]:
    """A point or vector of a ``dim``-dimensional scene as three floats.

    3D: three numbers. 2D: two numbers (x, y), or three with z = 0; z is returned as 0.
    """
    if dim == 3:
        return vec3(name, value)
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{name}: expected 2 numbers (x, y) in a 2D scene, got {value!r}") from None
    if len(items) == 2:
        x, y = (finite(f"{name}[{i}]", v) for i, v in enumerate(items))
        return (x, y, 0.0)
    if len(items) == 3:
        x, y, z = (finite(f"{name}[{i}]", v) for i, v in enumerate(items))
        if z != 0.0:
            raise InputError(f"{name}: a 2D scene lies in the z = 0 plane, got z = {z!r} in {value!r}")
        return (x, y, 0.0)
    raise InputError(f"{name}: expected 2 numbers (x, y) in a 2D scene, got {value!r}")


def choice(name: str, value, options) -> str:
    """``value`` if it is one of ``options``."""
    if value not in options:
        raise InputError(f"{name}: expected one of {', '.join(options)}, got {value!r}")
    return value


def _has_control_characters(text: str) -> bool:
    return any(ord(c) < 32 or ord(c) == 127 for c in text)


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - platform dependent
        return 255


def writable_file(name: str, path, suffixes: tuple[str, ...] | None = None, reserve: int = 0) -> Path:
    """An absolute path whose folder exists and is writable and that is not a folder itself.

    ``suffixes`` (lower case, with the dot) restricts the extension. ``reserve`` is how many
    bytes the writer adds to the file name for its own files (temporary files, a frame
    folder, a lock), so that a name too long for them is refused here, before anything is
    written. Names with control characters (a newline) are refused.
    """
    try:
        p = Path(os.fspath(path))
    except TypeError:
        raise InputError(f"{name}: {path!r} is not a file path") from None
    if str(path) == "" or p.name == "":
        raise InputError(f"{name}: '{path}' is not a file path")
    if _has_control_characters(str(path)):
        raise InputError(f"{name}: {str(path)!r} contains a control character (newline, tab, ...)")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(f"{name}: '{p}' has extension '{p.suffix}', expected one of {', '.join(suffixes)}")
    p = p.absolute()
    folder = p.parent
    if not folder.exists():
        for parent in folder.parents:  # a path below a regular file (e.g. /etc/hostname/x.usd)
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"{name}: folder '{folder}' does not exist ('{parent}' is a file)")
                break
        raise InputError(f"{name}: folder '{folder}' does not exist")
    if not folder.is_dir():
        raise InputError(f"{name}: folder '{folder}' is not a folder (it is a file), cannot write '{p.name}'")
    if p.is_dir():
        raise InputError(f"{name}: '{p}' is a folder, expected a file name")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{name}: folder '{folder}' is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise InputError(f"{name}: file '{p}' exists and is not writable")
    limit = _name_max(folder) - reserve
    if len(p.name.encode(errors="surrogateescape")) > limit:
        raise InputError(f"{name}: file name is {len(p.name.encode(errors='surrogateescape'))} bytes long, "
                         f"at most {limit} allowed (the folder allows {limit + reserve}, the writer adds up to "
                         f"{reserve} for its own files)")
    return p


def probe_write(name: str, folder: Path) -> Path:
    """Create and remove a file in ``folder``: catches what permission bits do not show (a
    read-only mount, a full disk, root on a read-only folder) before a long run.

    Raises :class:`~warp_pcisph.errors.OutputError` naming the folder and the OS error.
    """
    import tempfile

    from ..errors import OutputError

    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".warp-pcisph-probe-"):
            pass
    except OSError as exc:
        raise OutputError(folder, f"[Errno {exc.errno}] {exc.strerror}" if exc.strerror else str(exc)) from None
    return folder


def writable_dir(name: str, path) -> Path:
    """A folder that exists and is writable, or can be created in a writable parent."""
    if str(path) == "" or _has_control_characters(str(path)):
        raise InputError(f"{name}: {str(path)!r} is not a folder path")
    p = Path(os.fspath(path)).absolute()
    if p.exists():
        if not p.is_dir():
            raise InputError(f"{name}: '{p}' exists and is not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise InputError(f"{name}: folder '{p}' is not writable")
        return p
    if not p.parent.is_dir():
        raise InputError(f"{name}: parent folder '{p.parent}' does not exist")
    if not os.access(p.parent, os.W_OK | os.X_OK):
        raise InputError(f"{name}: parent folder '{p.parent}' is not writable")
    return p


MAX_THREADS_PER_CORE = 4


def max_threads() -> int:
    """The most worker threads accepted: 4 x the machine's cores (more only slows a run down)."""
    return MAX_THREADS_PER_CORE * (os.cpu_count() or 1)


def threads(name: str, value) -> int:
    """A worker thread count: an integer in [1, :func:`max_threads`]."""
    integer(name, value, minimum=1)
    if value > max_threads():
        raise InputError(f"{name}: at most {max_threads()} ({MAX_THREADS_PER_CORE} x the {os.cpu_count() or 1} cores), "
                         f"got {value!r}")
    return value


def plain_name(name: str, value) -> str:
    """A name usable as a file name in the current folder: a non-empty string without
    path separators or control characters, not ``.`` or ``..``, not starting with ``-``."""
    if not isinstance(value, str):
        raise InputError(f"{name}: expected a string, got {value!r}")
    if (value in ("", ".", "..") or "/" in value or "\\" in value or "\0" in value or _has_control_characters(value)
            or value.startswith("-")):
        raise InputError(f"{name}: must be a plain file name (no '/', '\\', control characters; not '', '.', '..'), "
                         f"got {value!r}")
    return value


def positive_float_arg(text: str) -> float:
    """argparse ``type=``: a finite number > 0 (argparse puts the flag's name in front)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def positive_int_arg(text: str, minimum: int = 1) -> int:
    """argparse ``type=``: an integer >= ``minimum`` (1)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text!r}")
    return v


def non_negative_int_arg(text: str) -> int:
    """argparse ``type=``: an integer >= 0."""
    return positive_int_arg(text, minimum=0)


def threads_arg(text: str) -> int:
    """argparse ``type=``: a thread count in [1, :func:`max_threads`]."""
    v = positive_int_arg(text)
    if v > max_threads():
        raise argparse.ArgumentTypeError(f"at most {max_threads()} ({MAX_THREADS_PER_CORE} x the "
                                         f"{os.cpu_count() or 1} cores), got {text!r}")
    return v

