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
import math
from dataclasses import dataclass, field

from ..boundary import MODELS as BOUNDARY_MODELS
from ..boundary.mesh_sampling import SAMPLES_PER_S2
from ..boundary.sampling import BoundaryConfig, fill_count, obstacle_layer_box, surface_sample_count, tank_layer_box
from ..errors import InputError
from ..geometry.meshes import TriMesh, check_scene_meshes, place_mesh
from ..geometry.motion import attach, check_scene_motions, motion_arg, usd_motion_arg
from ..solvers import METHODS, SolverDFSPH, SolverPCISPH, SolverWCSPH
from ..solvers.surface_tension import SurfaceTensionConfig
from ..util import inputs
from ..util.frame import Box, Vec3
from ..util.sizes import BASE_BYTES, BYTES_PER_BOUNDARY, BYTES_PER_FLUID, available_memory
from ..util.sizes import approx as _approx
from ..util.sizes import gib as _gib
from .settle import SettleConfig
from .simulation import Simulation
from .emitters import Emitter, check_sources, emitted_total, make_emitter
from .boxes import box_inside, box_text, boxes_overlap, check_box
from .timestep import TimeStepConfig


@dataclass
class Scene:
    """A fluid scene: a closed box tank (or a container mesh), fluid blocks and meshes, box and
    mesh obstacles, material and solver.

    All lengths in metres, times in seconds, y up.
    """

    name: str = "scene"
    """Scene name (output file names derive from it)."""
    dim: int = 3
    """3, or 2 for a 2D scene: boxes, gravity and points take (x, y) (or (x, y, 0)); particles
    lie in the z = 0 plane, mass ρ0 s² per metre of depth, the 2D cubic spline. Set it in the
    constructor, before adding geometry: ``Scene(dim=2, ...)``."""
    description: str = ""
    """One line shown by ``warp-pcisph scenes``."""
    spacing: float = 0.02
    """Particle spacing s [m]; particle radius s/2, support radius h = 2 s, mass m = ρ0 s^3."""
    rest_density: float = 1000.0
    """ρ0 [kg/m^3]."""
    viscosity: float = 1e-6
    """Kinematic viscosity ν of the Morris viscosity term [m^2/s]; the default is water's
    (20 °C). SPlisHSPlasH's "Standard" viscosity, 0.01 m^2/s, is 10^4 x water's: a calibration of
    the surge front, not water (docs/validation.md)."""
    artificial_viscosity: float = 0.1
    """α of Monaghan's artificial viscosity (Monaghan 1992), on approaching pairs only [1]:
    Π_ij = −α c h (u_ij·x_ij) / ((r_ij² + 0.01 h²) ρ0) (ρ0 in place of Monaghan's mean
    density), with c the method's speed of sound (PCISPH: 10 sqrt(2 g H0), 10x the
    free-fall speed of the initial fluid height H0, Monaghan's rule for a weakly compressible
    fluid held to 1 %; WCSPH: sqrt(k)). It acts like a viscosity α c h / 10 that vanishes
    with the spacing; 0 turns it off. Measured (docs/validation.md): without it the water at
    rest and the dam break are unstable at water's ν."""
    gravity: Vec3 = (0.0, -9.81, 0.0)
    """[m/s^2]."""
    method: str = "pcisph"
    """Pressure solver, a key of :data:`warp_pcisph.solvers.METHODS` (``"pcisph"``, ``"wcsph"``, ``"dfsph"``).
    The scene field of the same name holds that solver's options."""
    pcisph: SolverPCISPH.Config = field(default_factory=SolverPCISPH.Config)
    """Options of :class:`~warp_pcisph.solvers.SolverPCISPH`."""
    wcsph: SolverWCSPH.Config = field(default_factory=SolverWCSPH.Config)
    """Options of :class:`~warp_pcisph.solvers.SolverWCSPH`."""
    dfsph: SolverDFSPH.Config = field(default_factory=SolverDFSPH.Config)
    """Options of :class:`~warp_pcisph.solvers.SolverDFSPH`."""
    boundary: BoundaryConfig = field(default_factory=BoundaryConfig)
    """How walls and obstacles act on the fluid (:class:`~warp_pcisph.boundary.sampling.BoundaryConfig`)."""
    surface_tension: SurfaceTensionConfig = field(default_factory=SurfaceTensionConfig)
    """Surface tension (:class:`~warp_pcisph.solvers.surface_tension.SurfaceTensionConfig`)."""
    time: TimeStepConfig = field(default_factory=TimeStepConfig)
    """Time step rule (:class:`~warp_pcisph.sim.timestep.TimeStepConfig`)."""
    settle: SettleConfig = field(default_factory=SettleConfig)
    """Settling into the solver's equilibrium before t = 0 (:class:`~warp_pcisph.sim.settle.SettleConfig`)."""
    duration: float = 1.0
    """Simulated time [s]."""
    fps: float = 30.0
    """Output frames per simulated second [1/s]."""
    reorder_interval: int = 1
    """Re-sort particle arrays by hash-grid cell every this many steps (0: never)."""
    allow_escape: bool = False
    """Keep running when fluid particles leave the tank or enter an obstacle (by default the
    run stops as diverged: :class:`~warp_pcisph.errors.SimulationDiverged`, exit 3)."""
    max_particles: int = 10_000_000
    """Refuse to build a scene with more fluid + boundary particles than this (an estimate from
    the geometry, made before anything is allocated; about 1 KiB per fluid particle)."""
    tank: Box | None = None
    fluid_blocks: list[Box] = field(default_factory=list)
    obstacles: list[Box] = field(default_factory=list)
    obstacle_meshes: list[TriMesh] = field(default_factory=list)
    container_mesh: TriMesh | None = None
    fluid_meshes: list[TriMesh] = field(default_factory=list)
    emitters: list[Emitter] = field(default_factory=list)
    sinks: list[Box] = field(default_factory=list)
    motions: dict = field(default_factory=dict)
    """Motions by obstacle field name (``"obstacles[0]"``), set by ``motion=`` (:mod:`warp_pcisph.geometry.motion`)."""

    # -- geometry -----------------------------------------------------------------------
    def set_tank(self, lo: Vec3, hi: Vec3) -> "Scene":
        """The closed box tank's inner walls [m] (2D: a rectangle). Boundary particles line every wall."""
        self.tank = self._box_arg("tank", lo, hi)
        return self

    def add_fluid_block(self, lo: Vec3, hi: Vec3) -> "Scene":
        """A box (2D: rectangle) of water [m], filled on a cubic (square) lattice of the spacing."""
        self.fluid_blocks.append(self._box_arg("fluid_block", lo, hi))
        return self

    def add_obstacle_box(self, lo: Vec3, hi: Vec3, *, motion=None) -> "Scene":
        """A solid box (2D: rectangle) inside the tank [m], static or moved by ``motion``: a callable
        ``motion(t [s]) -> (translation [m], quaternion (x, y, z, w))`` about its centre, the identity at
        t = 0 (:mod:`warp_pcisph.geometry.motion`: the convention; ``Oscillation``, ``Sweep``, ``Rocking``)."""
        field, box = f"obstacles[{len(self.obstacles)}]", self._box_arg("obstacle", lo, hi)
        attach(self.motions, field, motion_arg(f"{field}.motion", motion, self._dim()))
        self.obstacles.append(box)
        return self

    def add_obstacle_mesh(self, source, *, translate=(0.0, 0.0, 0.0), rotate_deg=(0.0, 0.0, 0.0), scale=1.0, name=None,
                          motion=None) -> "Scene":
        """A solid triangle mesh the water flows around (3D only), static or moved by ``motion``.

        Args:
            source: a ``.obj``, ``.stl`` or USD file (``.usd``/``.usda``/``.usdc``: its first
                ``UsdGeom.Mesh``, or ``"file.usd:/Prim/Path"``, in world space and metres), or a
                ``(points [m], triangles)`` pair of arrays. A closed mesh gets an inside (a
                particle in it counts as escaped); an open one is a sheet sampled on its surface.
            translate: offset [m], applied last.
            rotate_deg: rotations about x, then y, then z [degrees], applied after ``scale``.
            scale: a factor [1] or three per-axis factors, each > 0, applied first (about the origin).
            name: a label (default: the file's stem).
            motion: as :meth:`add_obstacle_box`'s, about the centre of the mesh's bounding box; or
                ``"usd"`` for a USD source: the prim's animated transform (time codes to seconds by
                the stage's timeCodesPerSecond; :func:`warp_pcisph.geometry.motion.read_usd_motion`).
        """
        field = f"obstacle_meshes[{len(self.obstacle_meshes)}]"
        mesh = place_mesh(self, field, source, translate, rotate_deg, scale, name)
        attach(self.motions, field, usd_motion_arg(f"{field}.motion", motion, source, translate, rotate_deg, scale))
        self.obstacle_meshes.append(mesh)
        return self

    def set_container_mesh(self, source, *, translate=(0.0, 0.0, 0.0), rotate_deg=(0.0, 0.0, 0.0), scale=1.0,
                           name=None) -> "Scene":
        """A closed triangle mesh that holds the water inside it, instead of :meth:`set_tank` (3D only).

        Arguments as :meth:`add_obstacle_mesh`; the mesh must be closed (watertight). Fluid
        blocks and fluid meshes are clipped to its inside (particle centres at least s/2 in).
        """
        self.container_mesh = place_mesh(self, "container_mesh", source, translate, rotate_deg, scale, name,
                                         closed=True)
        return self

    def add_fluid_mesh(self, source, *, translate=(0.0, 0.0, 0.0), rotate_deg=(0.0, 0.0, 0.0), scale=1.0,
                       name=None) -> "Scene":
        """Water filling the inside of a closed triangle mesh, on a lattice of the spacing (3D only).

        Arguments as :meth:`add_obstacle_mesh`. Particle centres are the points of the lattice
        lo + (k + 1/2) s of the mesh's bounding box that lie inside the mesh (so the water's mass
        is ρ0 times the mesh's volume, up to the lattice); where fills overlap, the earlier keeps its particles.
        """
        self.fluid_meshes.append(place_mesh(self, f"fluid_meshes[{len(self.fluid_meshes)}]", source, translate,
                                            rotate_deg, scale, name, closed=True))
        return self

    def add_emitter(self, center, direction, radius, speed, *, start=0.0, stop=None, shape="circle") -> "Scene":
        """Water entering through a disc (``"circle"``) or a square, on the lattice of the spacing
        (:mod:`warp_pcisph.sim.sources`).

        Args:
            center: the disc's centre [m], inside the tank (its particles at least s/2 from the walls).
            direction: the direction the water flows out along (any length > 0; the disc is normal to it).
            radius: the disc's radius, or half the square's side [m], at least one spacing
                (2D: the emitter is a segment of half-length ``radius``).
            speed: the water's speed along ``direction`` [m/s], > 0; it adds speed x area / s^3
                particles per second (2D: speed x length / s^2).
            start, stop: emit while start <= t < stop [s] (``stop=None``: until the end of the run).
            shape: ``"circle"`` or ``"square"``.
        """
        self.emitters.append(make_emitter(f"emitters[{len(self.emitters)}]", self._dim(), center, direction, radius,
                                          speed, start, stop, shape))
        return self

    def add_sink(self, lo: Vec3, hi: Vec3) -> "Scene":
        """An outflow box [m] inside the tank, every side at least one spacing: a fluid particle whose centre ends a
        step in it is removed."""
        self.sinks.append(self._box_arg(f"sinks[{len(self.sinks)}]", lo, hi))
        return self

    def _box_arg(self, name: str, lo, hi) -> Box:
        d = self._dim()
        return Box(inputs.point(f"{name}.lo", lo, d), inputs.point(f"{name}.hi", hi, d))

    def _dim(self) -> int:
        if isinstance(self.dim, bool) or self.dim not in (2, 3):
            raise InputError(f"dim: expected 2 or 3, got {self.dim!r}")
        return self.dim

    # -- derived ------------------------------------------------------------------------
    @property
    def frame_count(self) -> int:
        """Frames written, the initial one included: floor(duration * fps) + 1."""
        return int(math.floor(self.duration * self.fps + 1e-9)) + 1

    def solver_config(self):
        """The options of the selected method: ``scene.<method>`` (a field for the built-in methods,
        the registered method's default ``Config`` on first use for any other)."""
        return getattr(self, self.method)

    def __getattr__(self, name: str):
        """``scene.<method>`` for a registered method without a field of its own: its ``Config``, made
        on first use and kept with the scene (so a new solver needs no edit here)."""
        if name.startswith("_") or name not in METHODS:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        configs = self.__dict__.setdefault("_method_configs", {})
        if name not in configs:
            configs[name] = METHODS[name].Config()
        return configs[name]

    def estimate(self) -> dict:
        """Particle counts and memory of the built scene, from the geometry alone (nothing is allocated).

        Returns ``{"fluid": n, "boundary": m, "bytes": b, "emitted": e}`` (``fluid`` includes the ``e``
        particles the emitters add over the duration); call after :meth:`validate`'s geometry checks.
        Exact for boxes; for meshes an approximation (measured within 50 % for a fill clipped by a
        container, within 20 % for mesh walls), enough to refuse a scene that cannot fit.
        """
        s = float(self.spacing)
        d = self.dim
        fluid = sum(fill_count(b, s, d) for b in self.fluid_blocks) + emitted_total(self)
        boundary = surface_sample_count(tank_layer_box(self.tank, s, d), s, d) if self.tank is not None else 0
        boundary += sum(surface_sample_count(obstacle_layer_box(ob, s, d), s, d) for ob in self.obstacles)
        # meshes: a lattice fill of the volume, SAMPLES_PER_S2 surface samples per s^2 of area
        fluid += sum(int(math.ceil(m.volume() / s**3)) for m in self.fluid_meshes)
        shells = [*self.obstacle_meshes, *([self.container_mesh] if self.container_mesh is not None else [])]
        boundary += sum(int(math.ceil(SAMPLES_PER_S2 * m.area() / s**2)) for m in shells)
        return {"fluid": fluid, "boundary": boundary,
                "bytes": BASE_BYTES + fluid * BYTES_PER_FLUID + boundary * BYTES_PER_BOUNDARY,
                "emitted": emitted_total(self)}

    def check_configs(self) -> None:
        """The solver options and the time-step rule are of the right types (before they are edited)."""
        for name, cls in METHODS.items():
            cfg = getattr(self, name, None)
            if not isinstance(cfg, cls.Config):
                raise InputError(f"{name}: expected a {cls.__name__}.Config, got {cfg!r}")
        if not isinstance(self.time, TimeStepConfig):
            raise InputError(f"time: expected a TimeStepConfig, got {self.time!r}")
        if not isinstance(self.settle, SettleConfig):
            raise InputError(f"settle: expected a SettleConfig, got {self.settle!r}")
        if not isinstance(self.surface_tension, SurfaceTensionConfig):
            raise InputError(f"surface_tension: expected a SurfaceTensionConfig, got {self.surface_tension!r}")

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field and its value."""
        inputs.plain_name("name", self.name)
        if not isinstance(self.description, str):
            raise InputError(f"description: expected a string, got {self.description!r}")
        self._validate_material()
        inputs.choice("method", self.method, tuple(METHODS))
        self.check_configs()
        for name in METHODS:
            getattr(self, name).validate()
        self.time.validate()
        self.settle.validate()
        self.surface_tension.validate()
        inputs.positive("duration", self.duration)
        inputs.positive("fps", self.fps)
        if self.duration * self.fps < 1.0 - 1e-9:
            raise InputError(f"duration: shorter than one frame at fps {self.fps!r}, got {self.duration!r}")
        inputs.integer("reorder_interval", self.reorder_interval, minimum=0)
        inputs.integer("max_particles", self.max_particles, minimum=1)
        if not isinstance(self.allow_escape, bool):
            raise InputError(f"allow_escape: expected True or False, got {self.allow_escape!r}")
        self._validate_geometry()
        est = self.estimate()
        if est["emitted"] and est["fluid"] + est["boundary"] > self.max_particles:
            raise InputError(f"max_particles: the emitters add {est['emitted']} particles over {self.duration:g} s, "
                             f"which with {est['fluid'] - est['emitted']} initial fluid + {est['boundary']} boundary "
                             f"particles exceeds max_particles = {self.max_particles} (raise it with "
                             f"scene.max_particles or --max-particles, or shorten the emission)")
        if est["fluid"] + est["boundary"] > self.max_particles:
            raise InputError(f"spacing: {self.spacing!r} m gives about {_approx(est['fluid'])} fluid + "
                             f"{_approx(est['boundary'])} boundary particles "
                             f"(~{_gib(est['bytes'])} of memory), above max_particles = {self.max_particles} "
                             f"(raise it with scene.max_particles or --max-particles)")

    def check_memory(self) -> None:
        """Refuse a scene whose estimated memory exceeds what the machine has available."""
        est = self.estimate()
        avail = available_memory()
        if avail is not None and est["bytes"] > avail:
            raise InputError(f"spacing: {self.spacing!r} m gives about {_approx(est['fluid'])} fluid + "
                             f"{_approx(est['boundary'])} boundary particles, which need ~{_gib(est['bytes'])} of "
                             f"memory; {_gib(avail)} is available")

    def _validate_material(self) -> None:
        self._dim()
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
        inputs.choice("boundary.model", self.boundary.model, tuple(BOUNDARY_MODELS))
        self.gravity = inputs.point("gravity", self.gravity, self.dim)

    def _validate_geometry(self) -> None:
        d = self.dim
        if self.tank is None and self.container_mesh is None:
            raise InputError("tank: not set (call scene.set_tank(lo, hi) or scene.set_container_mesh(source))")
        if self.tank is not None and self.container_mesh is not None:
            raise InputError("container_mesh: the scene has both a tank and a container mesh (set one of them)")
        if self.tank is not None:
            check_box("tank", self.tank, d)  # before the mesh checks read its corners
        check_scene_meshes(self)
        tank = self.tank if self.container_mesh is None else Box(self.container_mesh.lo, self.container_mesh.hi)
        check_box("tank", tank, d)
        if min(tank.size[:d]) < 2 * self.spacing:
            raise InputError(f"tank: every side must be at least 2 spacings ({2 * self.spacing} m), "
                             f"got size {tank.size[:d]}")
        if not isinstance(self.fluid_blocks, list) or not (self.fluid_blocks or self.fluid_meshes or self.emitters):
            raise InputError("fluid_blocks: the scene has no fluid (call scene.add_fluid_block(lo, hi), "
                             "scene.add_fluid_mesh(source) or scene.add_emitter(...))")
        if not isinstance(self.obstacles, list):
            raise InputError(f"obstacles: expected a list of boxes (use scene.add_obstacle_box), "
                             f"got {self.obstacles!r}")
        eps = 1e-9
        for k, b in enumerate(self.fluid_blocks):
            name = f"fluid_blocks[{k}]"
            check_box(name, b, d)
            if not box_inside(b, tank, eps, d):
                raise InputError(f"{name}: {box_text(b)} is not inside the tank {box_text(tank)}")
            if min(b.size[:d]) < self.spacing * (1 - 1e-6):
                raise InputError(f"{name}: every side must be at least one spacing ({self.spacing} m), "
                                 f"got size {b.size[:d]}")
            for m, other in enumerate(self.fluid_blocks[:k]):
                if boxes_overlap(b, other, eps, d):
                    raise InputError(f"{name}: {box_text(b)} overlaps fluid_blocks[{m}] {box_text(other)}")
        for k, ob in enumerate(self.obstacles):
            name = f"obstacles[{k}]"
            check_box(name, ob, d)
            if not box_inside(ob, tank, eps, d):
                raise InputError(f"{name}: {box_text(ob)} is not inside the tank {box_text(tank)}")
            for m, b in enumerate(self.fluid_blocks):
                if boxes_overlap(ob, b, eps, d):
                    raise InputError(f"{name}: {box_text(ob)} overlaps fluid_blocks[{m}] {box_text(b)}")
        check_scene_motions(self)
        check_sources(self, tank)

    def build(self, device: str | None = "cpu", threads: int | None = None):
        """Validate, sample particles and return a ready :class:`~warp_pcisph.sim.simulation.Simulation`.

        The simulation works on a copy: later edits to this scene do not reach it.

        Args:
            device: Warp device name (``"cpu"``, ``"cuda:0"``); ``None`` for Warp's default.
            threads: CPU worker threads (default: every core); 1 is the serial path.
        """
        self.validate()
        self.check_memory()
        return Simulation(copy.deepcopy(self), device=device, threads=threads)
