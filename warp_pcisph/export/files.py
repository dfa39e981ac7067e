"""The writer's file handling: atomic layer export, stale files, the frames folder on resume.

Every failure to write becomes an :class:`~warp_pcisph.errors.OutputError` naming the path
and the operating system's reason (the command line exits 4 with it).
"""

from __future__ import annotations

import os
import pathlib
import shutil

from ..errors import InputError, OutputError
from ..util import inputs
from .schema import FRAME_FILE_RE, SUFFIXES, frame_file_name, frames_dir_for, pxr

__all__ = ["atomic_export", "check_output_path", "clean_stale_files", "existing_frames", "frames_dir_for",
           "read_root_data", "remove_created"]


def check_output_path(path) -> pathlib.Path:
    """Validate an output path for :class:`UsdExporter`; returns it as an absolute path.

    Raises:
        InputError: the extension is not .usd/.usdc/.usda, the folder is missing, is not a
            folder, or is not writable, the path itself is a folder, or the name has a
            control character or leaves no room for the writer's own names (temp files,
            ``.frames``, ``.lock``, ``.checkpoint``: :data:`NAME_RESERVE` bytes).
    """
    return inputs.writable_file("--out", path, SUFFIXES, reserve=NAME_RESERVE)


NAME_RESERVE = 32
"""Bytes the writer and the command line add to a root file's name (the longest:
``.NAME.checkpoint.tmp-PID``)."""


def _reason(final: pathlib.Path, exc: BaseException | None) -> str:
    """Why pxr could not write (it does not say which OS error): a probe write in the same folder
    usually shows it (a full disk, a file-size limit, a read-only mount); else pxr's own message."""
    probe = final.with_name(f".{final.name}.probe-{os.getpid()}")
    try:
        with open(probe, "wb") as f:
            f.write(b"\0" * (1 << 20))
            f.flush()
            os.fsync(f.fileno())
    except OSError as err:
        return f"[Errno {err.errno}] {err.strerror}" if err.strerror else str(err)
    finally:
        try:
            probe.unlink()
        except OSError:
            pass
    text = str(exc).strip() if exc is not None else ""
    return text.splitlines()[-1].rsplit(" : ", 1)[-1].strip(" '") if text else "USD could not write the layer"


def atomic_export(layer, final: pathlib.Path, fmt: str) -> None:
    """Save ``layer`` to ``final`` through a temp file and ``os.replace``: ``final`` is whole or untouched."""
    tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}{final.suffix}")
    try:
        try:
            ok = layer.Export(str(tmp), args={"format": fmt} if final.suffix == ".usd" else {})
        except OSError:
            raise
        except Exception as exc:  # pxr raises Tf.ErrorException (a RuntimeError) when it cannot write
            raise OutputError(final, _reason(final, exc)) from None
        if not ok:
            raise OutputError(final, _reason(final, None))
        try:
            os.replace(tmp, final)
        except OSError as exc:
            raise OutputError.from_os_error(final, exc) from None
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def clean_stale_files(path: pathlib.Path, frames_dir: pathlib.Path, keep_until: int | None = None) -> None:
    """Remove frame layers (all, or those after frame ``keep_until``) and temp files of an earlier run."""
    for f in frames_dir.iterdir():
        stale = f.name.startswith(".tmp-") or (f.name.startswith(".") and ".tmp-" in f.name)
        if FRAME_FILE_RE.match(f.name):
            stale = keep_until is None or int(f.name.split(".")[1]) > keep_until
        if stale:
            try:
                f.unlink()
            except OSError:
                pass
    prefix = f".{path.name}.tmp-"
    for f in path.parent.iterdir():
        if f.name.startswith(prefix):
            try:
                f.unlink()
            except OSError:
                pass


def existing_frames(path: pathlib.Path, frames_dir: pathlib.Path, last: int) -> list[int]:
    """Frames 0..``last`` of an output to append to; every one must be on disk (else :class:`InputError`)."""
    if not path.is_file() or not frames_dir.is_dir():
        raise InputError(f"--out: cannot resume into '{path}': it or its frame folder '{frames_dir}' is missing")
    missing = [k for k in range(last + 1) if not (frames_dir / frame_file_name(k)).is_file()]
    if missing:
        raise InputError(f"--out: cannot resume into '{path}': {len(missing)} of its frames 0..{last} are missing "
                         f"(first: {frame_file_name(missing[0])})")
    return list(range(last + 1))


def read_root_data(path: pathlib.Path) -> dict:
    """customLayerData of an existing root file, read without entering pxr's layer cache ({} if unreadable)."""
    _, Sdf, _, _, _ = pxr()
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except Exception:  # an unreadable root
        return {}
    return dict(layer.customLayerData) if layer is not None else {}


def remove_created(frames_dir: pathlib.Path, created: bool) -> None:
    """After a failed start: remove the frames folder if this writer created it."""
    if created:
        shutil.rmtree(frames_dir, ignore_errors=True)
