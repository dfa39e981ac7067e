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
from .errors import InputError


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


def writable_file(name: str, path, suffixes: tuple[str, ...] | None = None) -> Path:
    """An absolute path whose folder exists and is writable and that is not a folder itself.

    ``suffixes`` (lower case, with the dot) restricts the extension.
    """
    try:
        p = Path(os.fspath(path))
    except TypeError:
        raise InputError(f"{name}: {path!r} is not a file path") from None
    if str(path) == "" or p.name == "":
        raise InputError(f"{name}: '{path}' is not a file path")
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
    return p


def writable_dir(name: str, path) -> Path:
    """A folder that exists and is writable, or can be created in a writable parent."""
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


def positive_float_arg(text: str) -> float:
    """argparse ``type=``: a finite number > 0 (argparse puts the flag's name in front)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def positive_int_arg(text: str) -> int:
    """argparse ``type=``: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v
