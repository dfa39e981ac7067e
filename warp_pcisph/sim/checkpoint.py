"""Checkpoint files: the complete state of a run, to resume it bit for bit.

A checkpoint is a NumPy ``.npz`` archive (read with ``allow_pickle=False``) holding

- ``meta``: JSON text: a magic string, :data:`FORMAT_VERSION`, the library version, the
  clock (frame, time since that frame, step count, last frame emitted), the solver's carried
  scalars, the run statistics, the scene's fingerprint and what the caller adds (``extra``:
  the command line stores its output options there);
- ``scene``: the scene as built (a pickle of the dataclasses, read back by an unpickler
  that only accepts this library's classes and plain built-in types);
- ``state/<name>`` and ``solver/<name>``: every array of the state and every persistent
  solver array, in storage order.

It is written atomically (temp file in the same folder, fsync, ``os.replace``), so a
checkpoint on disk is always a whole one. What is saved and restored is decided by
:class:`~warp_pcisph.sim.simulation.Simulation` (``save_checkpoint`` / ``resume``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputError, OutputError
from ..sph.state import head
from ..version import __version__

MAGIC = "warp-pcisph checkpoint"
FORMAT_VERSION = 1
SUFFIX = ".checkpoint"
"""A run writing ``NAME.usd`` checkpoints to ``NAME.usd.checkpoint``."""

_SAFE_BUILTINS = {"tuple", "list", "dict", "set", "frozenset", "float", "int", "str", "bool", "complex", "object"}
_SAFE_NUMPY = {("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "_reconstruct"),
               ("numpy._core.multiarray", "_reconstruct")}
"""What a pickled numpy array needs (a mesh's points and triangles): an empty array of a dtype, then its bytes."""


class _SceneUnpickler(pickle.Unpickler):
    """Only this library's dataclasses (Scene, Box, the Configs, TriMesh, the motions), the ``Config`` of a
    solver registered in :data:`~warp_pcisph.solvers.METHODS` (its module already imported), plain built-in
    types and numpy arrays: a checkpoint cannot make the unpickler call anything else."""

    def find_class(self, module: str, name: str):
        registered = _registered_config(module, name)
        if registered is not None:
            return registered
        if module == "warp_pcisph" or module.startswith("warp_pcisph."):
            obj = super().find_class(module, name)
            if isinstance(obj, type) and dataclasses.is_dataclass(obj):
                return obj
            raise pickle.UnpicklingError(f"refusing to load {module}.{name}: not a dataclass of the scene")
        if (module == "builtins" and name in _SAFE_BUILTINS) \
                or (module == "copyreg" and name in ("_reconstructor", "__newobj__")) or (module, name) in _SAFE_NUMPY:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def _registered_config(module: str, name: str):
    """The registered solver's ``Config`` class that ``module``.``name`` names, if its module is loaded; else None."""
    import sys

    from ..solvers import METHODS

    obj = sys.modules.get(module)
    for part in name.split("."):
        obj = getattr(obj, part, None)
    return obj if obj is not None and any(obj is cls.Config for cls in METHODS.values()) else None


def fingerprint(scene) -> str:
    """A hash of what makes the physics of ``scene`` (every field but duration, description and limits, and the
    options of registered methods without a field of their own)."""
    d = dataclasses.asdict(scene)
    for key in ("duration", "description", "max_particles", "allow_escape"):
        d.pop(key, None)
    if d.get("surface_tension", {}).get("model") == "none":  # off: the fingerprint of a scene without the option
        d.pop("surface_tension")
    from ..solvers import METHODS

    for name in sorted(set(METHODS) - set(d)):  # made on first use: the same whether used yet or not
        d[name] = dataclasses.asdict(getattr(scene, name))
    return hashlib.sha256(repr(sorted(d.items())).encode()).hexdigest()


def check_storable(scene) -> None:
    """Refuse (:class:`InputError`) a scene a checkpoint cannot store: a motion that is a Python callable
    (a function, a lambda), not one of :mod:`warp_pcisph.geometry.motion`'s dataclasses. Its code is not data: the
    restricted unpickler would have to run it, and a lambda or a scene script's function cannot be pickled."""
    for key, motion in getattr(scene, "motions", {}).items():
        if not (dataclasses.is_dataclass(motion) and type(motion).__module__ == "warp_pcisph.geometry.motion"):
            raise InputError(f"{key}.motion: a checkpoint cannot store a Python callable ({motion!r}); "
                             f"give the obstacle one of warp_pcisph.geometry.motion's Oscillation, Sweep, Rocking, "
                             f"or run without checkpoints")


def write(path, arrays: dict[str, np.ndarray], meta: dict, scene) -> None:
    """Write a checkpoint atomically; raises :class:`OutputError` if it cannot be written, :class:`InputError`
    for a scene it cannot store (:func:`check_storable`)."""
    check_storable(scene)
    path = Path(path)
    meta = dict(meta, magic=MAGIC, format_version=FORMAT_VERSION, version=__version__, fingerprint=fingerprint(scene))
    payload = {"meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
               "scene": np.frombuffer(pickle.dumps(scene, protocol=4), dtype=np.uint8)}
    payload.update(arrays)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise OutputError.from_os_error(path, exc) from None


def read(path) -> tuple[dict[str, np.ndarray], dict, object]:
    """``(arrays, meta, scene)`` of a checkpoint.

    Raises:
        InputError: the file is missing, corrupt, of another format or library version.
    """
    path = Path(path)
    label = f"checkpoint: '{path}'"
    if not path.is_file():
        raise InputError(f"{label} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(bytes(data.pop("meta")).decode())
        scene_bytes = bytes(data.pop("scene"))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise InputError(f"{label} is not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("magic") != MAGIC:
        raise InputError(f"{label} is not a warp-pcisph checkpoint")
    if meta.get("format_version") != FORMAT_VERSION or meta.get("version") != __version__:
        raise InputError(f"{label} was written by warp-pcisph {meta.get('version')} "
                         f"(format {meta.get('format_version')}); this is {__version__} (format {FORMAT_VERSION}) "
                         f"and cannot resume it")
    try:
        scene = _SceneUnpickler(io.BytesIO(scene_bytes)).load()
    except Exception as exc:  # any unpickling failure is a corrupt file
        raise InputError(f"{label} holds an unreadable scene ({type(exc).__name__}: {exc})") from None
    try:
        same = fingerprint(scene) == meta.get("fingerprint")
    except TypeError:
        same = False
    if not same:
        raise InputError(f"{label} is corrupt: its scene does not match its fingerprint")
    return data, meta, scene


def restore_arrays(saved: dict, targets: dict, n: int, capacity: int) -> None:
    """Copy each saved array into its target (``name -> wp.array``; the first ``n`` rows of those with
    ``capacity`` rows); raise :class:`InputError` for one that is missing or of another shape or type."""
    for key, arr in targets.items():
        got = saved.get(key)
        if arr.shape[0] == capacity:
            arr = head(arr, n)
        want = arr.numpy()
        if got is None or got.shape != want.shape or got.dtype != want.dtype:
            raise InputError(f"checkpoint: '{key}' is missing or does not match the scene "
                             f"({None if got is None else got.shape} vs {want.shape})")
        arr.assign(got)


def particle_counts(meta: dict, fluid_count: int, emitters: int, capacity: int) -> tuple[int, int, list, int, object]:
    """(active, next_id, layers per emitter, emitted, held ranges) of a checkpoint's ``meta``, checked against
    the scene (its initial ``fluid_count``, its number of ``emitters``, its ``capacity``)."""
    counts = meta.get("particles", {"active": fluid_count, "next_id": fluid_count, "layers": [0] * emitters,
                                    "emitted": 0})
    try:
        n, next_id = int(counts["active"]), int(counts["next_id"])
        layers, emitted = [int(k) for k in counts["layers"]], int(counts["emitted"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"checkpoint: its particle counts are unreadable ({type(exc).__name__}: {exc})") from None
    if not 0 <= n <= capacity or len(layers) != emitters:
        raise InputError(f"checkpoint: {n} particles and {len(layers)} emitters do not fit the scene "
                         f"(capacity {capacity}, {emitters} emitters)")
    return n, next_id, layers, emitted, counts.get("held")
