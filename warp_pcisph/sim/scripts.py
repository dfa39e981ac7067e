"""Scene scripts: the built-in scenes and loading a scene from a script file.

A scene script (see ``scenes/``) defines ``make_scene() -> Scene`` (or a module-level
``scene``); the first line of its module docstring is its description.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from ..errors import InputError
from .scene import Scene

# -- loading scene scripts ------------------------------------------------------------------
BUILTIN_PACKAGE = "warp_pcisph.scenes"


def builtin_dir() -> Path:
    """The folder of the built-in scene scripts.

    Installed, it is the package ``warp_pcisph.scenes`` (pyproject maps the repository's
    ``scenes/`` onto it); run from a source checkout, it is ``scenes/`` beside the package.
    """
    try:
        spec = importlib.util.find_spec(BUILTIN_PACKAGE)
    except ModuleNotFoundError:
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    return Path(__file__).resolve().parents[2] / "scenes"  # warp_pcisph/sim/scripts.py -> the checkout


def _first_doc_line(module) -> str:
    doc = (module.__doc__ or "").strip().splitlines()
    return doc[0] if doc else ""


def _exec_script(path: Path, label: str):
    """Run a scene script as a fresh module; its errors become :class:`InputError`."""
    mod_name = f"_warp_pcisph_scene_{abs(hash(str(path.resolve())))}"
    try:
        spec = importlib.util.spec_from_file_location(mod_name, path)
        if spec is None or spec.loader is None:
            raise InputError(f"scene: {label!r} is not a Python script")
        module = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = module
        spec.loader.exec_module(module)
    except InputError:
        raise
    except Exception as exc:  # the script's own error, reported as bad input
        raise InputError(f"scene: {label!r} failed to load: {type(exc).__name__}: {exc}") from None
    except SystemExit as exc:  # the script must not decide the program's exit code
        raise InputError(f"scene: {label!r} failed to load: it called sys.exit({exc.code!r})") from None
    finally:
        sys.modules.pop(mod_name, None)
    return module


def builtin_scenes() -> dict[str, str]:
    """Built-in scene names and their one-line descriptions."""
    folder = builtin_dir()
    return {p.stem: _first_doc_line(_exec_script(p, p.stem)) for p in sorted(folder.glob("*.py"))
            if not p.name.startswith("_")}


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a scene by built-in name (``"dam_break"``) or from a script path.

    The script must define ``make_scene() -> Scene`` (or a module-level ``scene``).
    Raises :class:`InputError` for an unknown name, a missing file or a script that fails.
    """
    text = str(name_or_path)
    path = Path(text)
    if text.endswith(".py") or path.exists() or "/" in text:
        if not path.is_file():
            raise InputError(f"scene: file {text!r} does not exist")
    else:
        path = builtin_dir() / f"{text}.py"
        if text.startswith("_") or not path.is_file():
            names = ", ".join(builtin_scenes())
            raise InputError(f"scene: unknown scene {text!r} (built-in: {names}; or give a path to a .py script)")
    module = _exec_script(path, text)
    try:
        if hasattr(module, "make_scene"):
            scene = module.make_scene()
        elif hasattr(module, "scene"):
            scene = module.scene
        else:
            raise InputError(f"scene: {text!r} defines neither make_scene() nor scene")
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"scene: {text!r} make_scene() failed: {type(exc).__name__}: {exc}") from None
    except SystemExit as exc:
        raise InputError(f"scene: {text!r} make_scene() failed: it called sys.exit({exc.code!r})") from None
    if not isinstance(scene, Scene):
        raise InputError(f"scene: {text!r} make_scene() returned {type(scene).__name__}, not a Scene")
    if not scene.description:
        scene.description = _first_doc_line(module)
    if scene.name == "scene":
        scene.name = path.stem
    return scene
