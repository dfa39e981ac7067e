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

import importlib
import importlib.util
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError
from .frame import Box, Vec3

METHODS = ("pcisph", "wcsph")
ERROR_NORMS = ("max", "mean")


@dataclass
class PCISPHConfig:
    """Options of the PCISPH pressure solver (Solenthaler & Pajarola 2009)."""

    eta: float = 0.01
    """Density error threshold η: the iteration stops once the compression (ρ*-ρ0)/ρ0 is <= η [1]."""
    error: str = "max"
    """Which compression is held below η: ``"max"`` over fluid particles (the paper's rule) or ``"mean"``."""
    min_iterations: int = 3
    """Iterations run even when the error is already below η."""
    max_iterations: int = 100
    """Iteration cap; a step that reaches it is counted and reported as unconverged."""
    min_relaxation: float = 0.25
    """When the error grows from one iteration to the next, the update p += δ ρ_err is
    halved for the rest of the step, down to this factor [1]. 1 disables it (the paper's loop)."""


@dataclass
class WCSPHConfig:
    """Options of the weakly compressible baseline (Becker & Teschner 2007), Tait equation of state."""

    stiffness: float = 1000.0
    """k in p = (k ρ0 / γ)((ρ/ρ0)^γ - 1) [m^2/s^2]; k is the squared speed of sound c0^2."""
    gamma: float = 7.0
    """Exponent γ of the Tait equation [1]."""


@dataclass
class TimeStepConfig:
    """Time step rule. Steps are shortened so that every frame time k/fps is hit exactly.

    Adaptive steps take the smallest of ``dt_max``, the CFL bound λ s / v_max, the viscous
    bound C s² / ν and, for PCISPH, the pressure bound of
    :meth:`~warp_pcisph.solvers.SolverPCISPH.max_dt`, which depends on the depth of the water.
    """

    dt: float | None = None
    """Fixed time step [s]; ``None`` picks Δt by the CFL rule each step."""
    cfl: float = 0.4
    """λ in Δt <= λ s / v_max (for WCSPH v_max includes the speed of sound) [1]."""
    dt_max: float = 0.005
    """Largest adaptive step [s]."""
    pressure_factor: float = 0.7
    """Safety factor on the PCISPH pressure bound (see the class docstring) [1]. At 1 the
    minimum iterations leave exactly η at the bottom of a column at rest; wall-dominated
    flows (a dam break in a slab 4 particles deep, 60 layers tall) then stalled in 5 of 899
    steps, at 0.7 in none."""
    viscous_factor: float = 0.25
    """C in the bound Δt <= C s² / ν of the explicit viscosity term [1] (s: particle
    spacing; Morris et al. 1997 give 0.125 h²/ν for their kernel). Above it, single
    particles start a period-2 oscillation of the viscous acceleration that grows until
    they are kicked out of the flow. Measured: a tank at rest with ν = 0.2 m²/s is stable at
    0.35 and blows up at 0.4 (12 m/s); a 0.2 m dam-break column at s = 2.5 mm, ν = 0.01,
    kicked particles to 5.6 m/s at 0.38 and stayed below 2.1 m/s at 0.25 and 0.3."""
    retries: int = 3
    """Adaptive steps only: a step whose PCISPH iteration reaches ``max_iterations`` is halved
    and solved again, up to this many times (0: keep the unconverged result). A jet slamming
    into the tank's lid at 9 m/s otherwise left one step at 3.5 % compression that shot a
    particle out at 26 m/s."""
    dt_min: float = 1e-6
    """Smallest adaptive step [s]; needing less means the run diverged."""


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
    viscosity: float = 0.01
    """Kinematic viscosity ν of the Morris viscosity term [m^2/s].

    The default 0.01 m^2/s is SPlisHSPlasH's default ("Standard" viscosity 0.01) used in
    the reference dam break; it damps the particle noise of a tank at rest within about a
    second. Water's 1e-6 m^2/s is far below what this resolution resolves."""
    gravity: Vec3 = (0.0, -9.81, 0.0)
    """[m/s^2]."""
    method: str = "pcisph"
    """Pressure solver: ``"pcisph"`` or ``"wcsph"``."""
    pcisph: PCISPHConfig = field(default_factory=PCISPHConfig)
    wcsph: WCSPHConfig = field(default_factory=WCSPHConfig)
    time: TimeStepConfig = field(default_factory=TimeStepConfig)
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
        self.tank = Box(_vec3("tank.lo", lo), _vec3("tank.hi", hi))
        return self

    def add_fluid_block(self, lo: Vec3, hi: Vec3) -> "Scene":
        """A box of water [m], filled on a cubic lattice of the spacing."""
        self.fluid_blocks.append(Box(_vec3("fluid_block.lo", lo), _vec3("fluid_block.hi", hi)))
        return self

    def add_obstacle_box(self, lo: Vec3, hi: Vec3) -> "Scene":
        """A static solid box inside the tank [m]."""
        self.obstacles.append(Box(_vec3("obstacle.lo", lo), _vec3("obstacle.hi", hi)))
        return self

    # -- derived ------------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        """Frames written, the initial one included: floor(duration * fps) + 1."""
        return int(math.floor(self.duration * self.fps + 1e-9)) + 1

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field and its value."""
        _positive("spacing", self.spacing)
        _positive("rest_density", self.rest_density)
        _finite("viscosity", self.viscosity)
        if self.viscosity < 0:
            raise InputError(f"viscosity: must be >= 0, got {self.viscosity!r}")
        _vec3("gravity", self.gravity)
        if self.method not in METHODS:
            raise InputError(f"method: expected one of {', '.join(METHODS)}, got {self.method!r}")
        c = self.pcisph
        _positive("pcisph.eta", c.eta)
        if c.eta >= 1.0:
            raise InputError(f"pcisph.eta: must be < 1 (a fraction, 0.01 = 1 %), got {c.eta!r}")
        if c.error not in ERROR_NORMS:
            raise InputError(f"pcisph.error: expected one of {', '.join(ERROR_NORMS)}, got {c.error!r}")
        if not isinstance(c.min_iterations, int) or c.min_iterations < 1:
            raise InputError(f"pcisph.min_iterations: must be an integer >= 1, got {c.min_iterations!r}")
        if not isinstance(c.max_iterations, int) or c.max_iterations < c.min_iterations:
            raise InputError(f"pcisph.max_iterations: must be an integer >= min_iterations, got {c.max_iterations!r}")
        _positive("wcsph.stiffness", self.wcsph.stiffness)
        _positive("wcsph.gamma", self.wcsph.gamma)
        t = self.time
        if t.dt is not None:
            _positive("time.dt", t.dt)
        _positive("time.cfl", t.cfl)
        _positive("time.dt_max", t.dt_max)
        _positive("time.dt_min", t.dt_min)
        _positive("time.pressure_factor", t.pressure_factor)
        _positive("time.viscous_factor", t.viscous_factor)
        if not isinstance(t.retries, int) or t.retries < 0:
            raise InputError(f"time.retries: must be an integer >= 0, got {t.retries!r}")
        _positive("duration", self.duration)
        _positive("fps", self.fps)
        if self.duration * self.fps < 1.0 - 1e-9:
            raise InputError(f"duration: shorter than one frame at fps {self.fps!r}, got {self.duration!r}")
        if not isinstance(self.reorder_interval, int) or self.reorder_interval < 0:
            raise InputError(f"reorder_interval: must be an integer >= 0, got {self.reorder_interval!r}")

        if self.tank is None:
            raise InputError("tank: not set (call scene.set_tank(lo, hi))")
        _box("tank", self.tank)
        if min(self.tank.size) < 2 * self.spacing:
            raise InputError(f"tank: every side must be at least 2 spacings ({2 * self.spacing} m), got size {self.tank.size}")
        if not self.fluid_blocks:
            raise InputError("fluid_blocks: the scene has no fluid (call scene.add_fluid_block(lo, hi))")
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

        Args:
            device: Warp device name (``"cpu"``, ``"cuda:0"``); ``None`` for Warp's default.
            threads: CPU worker threads (default: every core); 1 is the serial path.
        """
        from .simulation import Simulation

        self.validate()
        return Simulation(self, device=device, threads=threads)


# -- validation helpers -------------------------------------------------------------------
def _finite(name: str, value) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(f):
        raise InputError(f"{name}: must be finite, got {value!r}")
    return f


def _positive(name: str, value) -> float:
    f = _finite(name, value)
    if f <= 0:
        raise InputError(f"{name}: must be > 0, got {value!r}")
    return f


def _vec3(name: str, value) -> Vec3:
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
    if len(items) != 3:
        raise InputError(f"{name}: expected 3 numbers, got {value!r}")
    return tuple(_finite(f"{name}[{i}]", v) for i, v in enumerate(items))  # type: ignore[return-value]


def _box(name: str, b: Box) -> None:
    _vec3(f"{name}.lo", b.lo)
    _vec3(f"{name}.hi", b.hi)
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
