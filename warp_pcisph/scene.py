"""Scenes: the declarative description of a simulation, validated where input enters.

A scene script (see ``scenes/``) defines ``make_scene() -> Scene``::

    from warp_pcisph import Scene

    def make_scene() -> Scene:
        scene = Scene(name="dam_break", spacing=0.02, duration=2.0, fps=30)
        scene.set_tank((0, 0, 0), (1.6, 0.67, 0.6))
        scene.add_fluid_block((0, 0, 0), (0.6, 0.6, 0.6))
        return scene

Geometry is given in metres and does not depend on the spacing, so ``spacing`` can be
changed (e.g. from the command line) without touching the script.
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from . import inputs
from .boundary import BoundaryConfig
from .errors import InputError
from .frame import Box, Vec3
from .solvers import METHODS, SolverPCISPH, SolverWCSPH
from .simulation import Simulation
from .timestep import TimeStepConfig


@dataclass
class Scene:
    """A fluid scene: a closed box tank, fluid blocks, box obstacles, material and solver.

    All lengths in metres, times in seconds, y up.
    """

    name: str = "scene"
    """Scene name (output file names derive from it)."""
    description: str = ""
    """One line shown by ``warp-pcisph scenes``."""
    spacing: float = 0.02
    """Particle spacing s [m]; particle radius s/2, support radius h = 2 s, mass m = ρ0 s^3."""
    rest_density: float = 1000.0
    """ρ0 [kg/m^3]."""
    viscosity: float = 1e-6
    """Kinematic viscosity ν of the Morris viscosity term [m^2/s]; the default is water's
    (20 °C). Until issue 10 it was 0.01 m^2/s (SPlisHSPlasH's "Standard" viscosity), 10^4 x
    water's, a calibration of the surge front (docs/validation.md)."""
    artificial_viscosity: float = 0.1
    """α of Monaghan's artificial viscosity (Monaghan 1992), on approaching pairs only [1]:
    Π_ij = −α c h (u_ij·x_ij) / ((|x_ij|² + 0.01 h²) ρ0) (ρ0 in place of Monaghan's mean
    density), with c the method's speed of sound (PCISPH: 10 sqrt(2 |g| H0), 10x the
    free-fall speed of the initial fluid height H0, Monaghan's rule for a weakly compressible
    fluid held to 1 %; WCSPH: sqrt(k)). It acts like a viscosity α c h / 10 that vanishes
    with the spacing; 0 turns it off. Measured (docs/validation.md): without it the water at
    rest and the dam break are unstable at water's ν."""
    gravity: Vec3 = (0.0, -9.81, 0.0)
    """[m/s^2]."""
    method: str = "pcisph"
    """Pressure solver, a key of :data:`warp_pcisph.solvers.METHODS` (``"pcisph"``, ``"wcsph"``).
    The scene field of the same name holds that solver's options."""
    pcisph: SolverPCISPH.Config = field(default_factory=SolverPCISPH.Config)
    """Options of :class:`~warp_pcisph.solvers.SolverPCISPH`."""
    wcsph: SolverWCSPH.Config = field(default_factory=SolverWCSPH.Config)
    """Options of :class:`~warp_pcisph.solvers.SolverWCSPH`."""
    boundary: BoundaryConfig = field(default_factory=BoundaryConfig)
    """How walls and obstacles act on the fluid (:class:`~warp_pcisph.boundary.BoundaryConfig`)."""
    time: TimeStepConfig = field(default_factory=TimeStepConfig)
    """Time step rule (:class:`~warp_pcisph.timestep.TimeStepConfig`)."""
    duration: float = 1.0
    """Simulated time [s]."""
    fps: float = 30.0
    """Output frames per simulated second [1/s]."""
    reorder_interval: int = 1
    """Re-sort particle arrays by hash-grid cell every this many steps (0: never)."""
    tank: Box | None = None
    fluid_blocks: list[Box] = field(default_factory=list)
    obstacles: list[Box] = field(default_factory=list)

    # -- geometry -----------------------------------------------------------------------
    def set_tank(self, lo: Vec3, hi: Vec3) -> "Scene":
        """The closed box tank's inner walls [m]. Boundary particles line all six walls."""
        self.tank = Box(inputs.vec3("tank.lo", lo), inputs.vec3("tank.hi", hi))
        return self

    def add_fluid_block(self, lo: Vec3, hi: Vec3) -> "Scene":
        """A box of water [m], filled on a cubic lattice of the spacing."""
        self.fluid_blocks.append(Box(inputs.vec3("fluid_block.lo", lo), inputs.vec3("fluid_block.hi", hi)))
        return self

    def add_obstacle_box(self, lo: Vec3, hi: Vec3) -> "Scene":
        """A static solid box inside the tank [m]."""
        self.obstacles.append(Box(inputs.vec3("obstacle.lo", lo), inputs.vec3("obstacle.hi", hi)))
        return self

    # -- derived ------------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        """Frames written, the initial one included: floor(duration * fps) + 1."""
        return int(math.floor(self.duration * self.fps + 1e-9)) + 1

    def solver_config(self):
        """The options of the selected method: the scene field named after it."""
        return getattr(self, self.method)

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field and its value."""
        self._validate_material()
        inputs.choice("method", self.method, tuple(METHODS))
        for name, cls in METHODS.items():
            cfg = getattr(self, name, None)
            if not isinstance(cfg, cls.Config):
                raise InputError(f"{name}: expected a {cls.__name__}.Config, got {cfg!r}")
            cfg.validate()
        if not isinstance(self.time, TimeStepConfig):
            raise InputError(f"time: expected a TimeStepConfig, got {self.time!r}")
        self.time.validate()
        inputs.positive("duration", self.duration)
        inputs.positive("fps", self.fps)
        if self.duration * self.fps < 1.0 - 1e-9:
            raise InputError(f"duration: shorter than one frame at fps {self.fps!r}, got {self.duration!r}")
        inputs.integer("reorder_interval", self.reorder_interval, minimum=0)
        self._validate_geometry()

    def _validate_material(self) -> None:
        inputs.positive("spacing", self.spacing)
        inputs.positive("rest_density", self.rest_density)
        inputs.finite("viscosity", self.viscosity)
        if self.viscosity < 0:
            raise InputError(f"viscosity: must be >= 0, got {self.viscosity!r}")
        inputs.finite("artificial_viscosity", self.artificial_viscosity)
        if self.artificial_viscosity < 0:
            raise InputError(f"artificial_viscosity: must be >= 0, got {self.artificial_viscosity!r}")
        if not isinstance(self.boundary, BoundaryConfig):
            raise InputError(f"boundary: expected a BoundaryConfig, got {self.boundary!r}")
        self.boundary.validate()
        inputs.vec3("gravity", self.gravity)

    def _validate_geometry(self) -> None:
        if self.tank is None:
            raise InputError("tank: not set (call scene.set_tank(lo, hi))")
        _box("tank", self.tank)
        if min(self.tank.size) < 2 * self.spacing:
            raise InputError(f"tank: every side must be at least 2 spacings ({2 * self.spacing} m), got size {self.tank.size}")
        if not isinstance(self.fluid_blocks, list) or not self.fluid_blocks:
            raise InputError("fluid_blocks: the scene has no fluid (call scene.add_fluid_block(lo, hi))")
        if not isinstance(self.obstacles, list):
            raise InputError(f"obstacles: expected a list of boxes (use scene.add_obstacle_box), got {self.obstacles!r}")
        eps = 1e-9
        for k, b in enumerate(self.fluid_blocks):
            name = f"fluid_blocks[{k}]"
            _box(name, b)
            if not _inside(b, self.tank, eps):
                raise InputError(f"{name}: {_fmt(b)} is not inside the tank {_fmt(self.tank)}")
            if min(b.size) < self.spacing * (1 - 1e-6):
                raise InputError(f"{name}: every side must be at least one spacing ({self.spacing} m), got size {b.size}")
            for m, other in enumerate(self.fluid_blocks[:k]):
                if _overlap(b, other, eps):
                    raise InputError(f"{name}: {_fmt(b)} overlaps fluid_blocks[{m}] {_fmt(other)}")
        for k, ob in enumerate(self.obstacles):
            name = f"obstacles[{k}]"
            _box(name, ob)
            if not _inside(ob, self.tank, eps):
                raise InputError(f"{name}: {_fmt(ob)} is not inside the tank {_fmt(self.tank)}")
            for m, b in enumerate(self.fluid_blocks):
                if _overlap(ob, b, eps):
                    raise InputError(f"{name}: {_fmt(ob)} overlaps fluid_blocks[{m}] {_fmt(b)}")

    def build(self, device: str | None = "cpu", threads: int | None = None):
        """Validate, sample particles and return a ready :class:`~warp_pcisph.simulation.Simulation`.

        The simulation works on a copy: later edits to this scene do not reach it.

        Args:
            device: Warp device name (``"cpu"``, ``"cuda:0"``); ``None`` for Warp's default.
            threads: CPU worker threads (default: every core); 1 is the serial path.
        """
        self.validate()
        return Simulation(copy.deepcopy(self), device=device, threads=threads)


# -- validation helpers -------------------------------------------------------------------
def _box(name: str, b: Box) -> None:
    if not isinstance(b, Box):
        raise InputError(f"{name}: expected a Box (use the scene's set_/add_ methods), got {b!r}")
    inputs.vec3(f"{name}.lo", b.lo)
    inputs.vec3(f"{name}.hi", b.hi)
    for d in range(3):
        if not b.hi[d] > b.lo[d]:
            raise InputError(f"{name}: hi must exceed lo on every axis, got {_fmt(b)}")


def _inside(inner: Box, outer: Box, eps: float) -> bool:
    return all(inner.lo[d] >= outer.lo[d] - eps and inner.hi[d] <= outer.hi[d] + eps for d in range(3))


def _overlap(a: Box, b: Box, eps: float) -> bool:
    return all(min(a.hi[d], b.hi[d]) - max(a.lo[d], b.lo[d]) > eps for d in range(3))


def _fmt(b: Box) -> str:
    def f(v):
        return "(" + ", ".join(f"{x:g}" for x in v) + ")"

    return f"[{f(b.lo)}, {f(b.hi)}]"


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
    return Path(__file__).resolve().parent.parent / "scenes"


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
    finally:
        sys.modules.pop(mod_name, None)
    return module


def builtin_scenes() -> dict[str, str]:
    """Built-in scene names and their one-line descriptions."""
    folder = builtin_dir()
    return {p.stem: _first_doc_line(_exec_script(p, p.stem)) for p in sorted(folder.glob("*.py")) if not p.name.startswith("_")}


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
    if not isinstance(scene, Scene):
        raise InputError(f"scene: {text!r} make_scene() returned {type(scene).__name__}, not a Scene")
    if not scene.description:
        scene.description = _first_doc_line(module)
    if scene.name == "scene":
        scene.name = path.stem
    return scene
