"""Simulation: drives time steps and frames, collects statistics, calls callbacks."""

from __future__ import annotations

import math
import time as _time
import warnings
from typing import Callable

import numpy as np
import warp as wp

from .. import boundary as boundaries
from ..errors import InputError, SimulationDiverged
from ..solvers import METHODS, Control, surface_tension
from ..sph.launcher import Launcher, default_thread_count
from ..util import inputs
from ..util.frame import Frame, SceneGeometry
from ..util.quiet import captured_fd2
from ..util.stats import RunStats, RunSummary, StepRecord, StepStats
from . import checkpoint
from .model import Model
from .settle import settle as settle_run
from .sources import Sources
from .timestep import check_first_dt, dt_bounds, smallest_bound, viscous_dt

FrameCallback = Callable[[Frame], None]
StepCallback = Callable[[StepRecord], None]


class Simulation:
    """A built scene with its state, solver and clock.

    Time advances in steps that land exactly on the frame times k / fps; a frame's time is
    kept as the integer k plus the time since that frame, so it never drifts.

    Args:
        scene: a validated :class:`~warp_pcisph.sim.scene.Scene`, owned by the simulation
            (:meth:`Scene.build <warp_pcisph.sim.scene.Scene.build>` passes a copy).
        device: Warp device (``"cpu"``, ``"cuda:0"``, or ``None`` for Warp's default).
        threads: CPU worker threads (default every core; ignored on CUDA).
        settle: run the scene's ``settle`` phase (:mod:`warp_pcisph.sim.settle`) before t = 0
            (:meth:`resume` passes False: the checkpoint holds the settled state).
    """

    divergence_compression = 0.5
    """A step whose compression exceeds this (50 %) stops the run as diverged [1]."""
    check_results = True
    """Stop on escaped particles and on the solver's step problems (see :meth:`check_step`).
    The validation sets it False on its runs: it measures those as metrics instead."""

    def __init__(self, scene, device: str | None = "cpu", threads: int | None = None, settle: bool = True):
        wp.init()
        try:
            with captured_fd2(replay_on_error=False):  # Warp's native lines about a missing driver
                self.device = wp.get_device(device)
        except (RuntimeError, ValueError, KeyError) as exc:
            raise InputError(f"device: {device!r} is not available ({exc})") from None
        if threads is not None:
            inputs.threads("threads", threads)
        self.scene = scene
        self.fps = float(scene.fps)
        self.launcher = Launcher(self.device, threads or default_thread_count())
        with wp.ScopedDevice(self.device):
            self.model = Model(scene, self.device)
            self.boundary = boundaries.build(self.model, scene)
            solver_cls = METHODS[scene.method]
            self.state = self.model.state(solver_cls.state_fields)
            self.sources = Sources(self.model.emitters, self.model.spacing, self.model.dim, self.model.rest_density,
                                   self.device, self.model.grid_dims)
            self.solver = solver_cls(self.model, self.boundary, self.launcher, scene.solver_config(),
                                     pressure_factor=float(scene.time.pressure_factor))
            self.solver.set_surface_tension(surface_tension.build(self.model, self.launcher, scene.surface_tension))
            self.solver.prepare(self.state)
            self.max_speed, self.fluid_height, escaped, _ = self.solver.tally(self.state)
        t = scene.time
        if t.dt is not None and t.dt > self.viscous_dt():
            warnings.warn(f"time.dt = {t.dt:g} s is above the explicit-viscosity bound {t.viscous_factor:g} s^2/nu = "
                          f"{self.viscous_dt():.3g} s; particles may oscillate and be kicked out of the flow",
                          RuntimeWarning, stacklevel=2)
        self.frame = 0
        self._since_frame = 0.0
        self.step_count = 0
        self.frame_callbacks: list[FrameCallback] = []
        self.step_callbacks: list[StepCallback] = []
        self._emitted = -1
        self._escaped_at_start = escaped
        self.stats = RunStats(escaped_at_start=escaped)
        if t.dt is None:
            self._check_first_dt()
        with wp.ScopedDevice(self.device):
            self.settle_steps = settle_run(self) if settle else 0
            """Steps of the settling phase before t = 0 (not counted in :attr:`stats`)."""

    # -- callbacks -------------------------------------------------------------------------
    def add_frame_callback(self, fn: FrameCallback) -> None:
        """Call ``fn(frame)`` at every frame time (frame 0 = the initial state)."""
        self.frame_callbacks.append(fn)

    def add_step_callback(self, fn: StepCallback) -> None:
        """Call ``fn(record)`` after every step."""
        self.step_callbacks.append(fn)

    # -- clock -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.frame / self.fps + self._since_frame

    @property
    def end_frame(self) -> int:
        """Index of the last frame of the scene's duration."""
        return self.scene.frame_count - 1

    @property
    def geometry(self) -> SceneGeometry:
        """What exporters need of the scene (tank, obstacles, meshes, boundary particles, motions per frame)."""
        return self.model.geometry(self.fps, self.scene.frame_count, self.boundary.export_points())

    def viscous_dt(self) -> float:
        """Stability bound of the explicit viscosity, ``time.viscous_factor`` s² / ν [s] (inf for ν = 0).

        ν includes the artificial viscosity's equivalent α c h / 10 (``solver.effective_viscosity``).
        """
        return viscous_dt(self.scene.time, self.model.spacing, self.solver.effective_viscosity())

    def dt_bounds(self) -> dict[str, float]:
        """Each bound on the next step by name [s] (:func:`~warp_pcisph.sim.timestep.dt_bounds`), from the last tally's
        speed and height."""
        speed = max(self.max_speed, self.sources.max_speed)  # an emitter's new particles move at its speed
        return dt_bounds(self.scene.time, spacing=self.model.spacing, viscosity=self.solver.effective_viscosity(),
                         signal_speed=self.solver.signal_speed(speed),
                         solver_bound=self.solver.max_dt(self.fluid_height), capillary=self.solver.capillary_dt())

    def _check_first_dt(self) -> None:
        """A step below ``dt_min`` before anything moved is bad input, not a divergence: name the bound."""
        check_first_dt(self.dt_bounds(), self.scene.time, self.solver.bound_field, self.solver.bound_text,
                       self.model.viscosity, self.solver.effective_viscosity(), self.model.spacing)

    def _target_dt(self) -> float:
        cfg = self.scene.time
        if cfg.dt is not None:
            return float(cfg.dt)
        dt, why = smallest_bound(self.dt_bounds(), cfg, self.solver.bound_text)
        if why:
            raise SimulationDiverged(f"{why} (largest speed {self.max_speed:.3g} m/s)", self.step_count, self.time)
        return dt

    # -- stepping --------------------------------------------------------------------------
    def step(self) -> StepRecord:
        """One time step; lands exactly on the next frame time when it is within reach."""
        if self._emitted < self.frame:
            self._emit_frame()
        t0 = _time.perf_counter()
        if self.sources.emitters:
            with wp.ScopedDevice(self.device):
                self.sources.emit(self.state, self.time, self.launcher)
                self.sources.hold(self.state, self.time, self.launcher)
        remaining = 1.0 / self.fps - self._since_frame
        n = max(1, math.ceil(remaining / self._target_dt() - 1e-6))
        dt = remaining / n
        reorder = self.scene.reorder_interval > 0 and self.step_count % self.scene.reorder_interval == 0
        t_start = self.time
        retries = self.scene.time.retries if self.scene.time.dt is None else 0
        frame, since, fps = self.frame, self._since_frame, self.fps

        def clock(dt_try: float, halvings: int) -> float:  # the time after the step, as the clock below will hold it
            return (frame + 1) / fps if n == 1 and halvings == 0 else frame / fps + (since + dt_try)

        stats = self.advance(dt, Control(end_time=clock), reorder=reorder, retries=retries)
        self.step_count += 1
        self.check_step(stats, t_start)
        self.max_speed = stats.max_speed
        self.fluid_height = stats.fluid_height
        landed = n == 1 and stats.halvings == 0
        if landed:
            self.frame += 1
            self._since_frame = 0.0
        else:
            self._since_frame += stats.dt
        wall = _time.perf_counter() - t0
        self.stats.add(stats, wall)
        rec = StepRecord(self.step_count, self.time, self.frame if landed else -1, wall, self.state.particle_count,
                         stats)
        for fn in self.step_callbacks:
            fn(rec)
        if landed:
            self._emit_frame()
        return rec

    def advance(self, dt: float, control: Control | None, reorder: bool = False, retries: int = 0) -> StepStats:
        """One solver step of ``dt`` [s] (or less: ``retries`` halvings) without the clock: the solver's
        step, then the moving bodies committed where it left them and the particles it left in a sink
        removed. :meth:`step` and the settling run call it; ``control``: where the boundary is at the
        step's end (``None``: moving bodies hold still)."""
        with wp.ScopedDevice(self.device):
            stats: StepStats = self.solver.step(self.state, control, dt, reorder=reorder, retries=retries)
            self.boundary.commit()
            if stats.removed:  # particles in a sink: the survivors move together (in order), the count drops
                self.state.compact(self.solver.keep, stats.removed, self.launcher, self.solver.neighbors.head)
        return stats

    def check_step(self, stats: StepStats, t_start: float) -> None:
        """The run's rule for wrong results; each ends the run with :class:`SimulationDiverged` (exit 3):

        - a NaN/inf position or velocity;
        - a compression above :attr:`divergence_compression` (50 %);
        - a fluid particle that left the tank or entered an obstacle (more escaped than at the
          start), unless the scene's ``allow_escape`` is set;
        - what the solver's :meth:`~warp_pcisph.solvers.base.SolverBase.step_problem` reports
          (PCISPH: a converged step above η, or an unconverged one above 10 η).
        """
        if stats.nonfinite:
            raise SimulationDiverged(f"{stats.nonfinite} particles have NaN/inf positions or velocities",
                                     self.step_count, t_start)
        if stats.density_error_max > self.divergence_compression:
            raise SimulationDiverged(f"compression {stats.density_error_max * 100:.1f} % exceeds "
                                     f"{self.divergence_compression * 100:.0f} %", self.step_count, t_start)
        if not self.check_results:
            return
        if stats.escaped > self._escaped_at_start and not getattr(self.scene, "allow_escape", False):
            raise SimulationDiverged(f"{stats.escaped - self._escaped_at_start} fluid particles left the tank or "
                                     f"entered an obstacle (allow it with scene.allow_escape / --allow-escape)",
                                     self.step_count, t_start)
        problem = self.solver.step_problem(stats)
        if problem:
            raise SimulationDiverged(problem, self.step_count, t_start)

    def run(self, duration: float | None = None) -> RunSummary:
        """Advance to ``duration`` [s] (default the scene's), emitting every frame on the way.

        ``duration`` is rounded down to a whole number of frames.
        """
        if duration is None:
            last = self.end_frame
        else:
            if (isinstance(duration, bool) or not isinstance(duration, (int, float))
                    or not (duration >= 0 and math.isfinite(duration))):
                raise InputError(f"duration: must be >= 0 and finite, got {duration!r}")
            last = int(math.floor(duration * self.fps + 1e-9))
        if self._emitted < self.frame:
            self._emit_frame()
        while self.frame < last:
            self.step()
        return self.summary()

    def summary(self) -> RunSummary:
        """Totals of every step so far."""
        return self.stats.summary(fluid_particles=self.state.particle_count, boundary_particles=self.boundary.count,
                                  frames=self._emitted + 1, simulated_time=self.time, emitted=self.sources.emitted)

    # -- reading the state -------------------------------------------------------------------
    def _refresh(self) -> None:
        with wp.ScopedDevice(self.device):
            self.solver.prepare(self.state)

    def _by_id(self, a: np.ndarray) -> np.ndarray:
        """A host copy of the present rows of a storage-order array, in increasing id order
        (row i is particle id i while no particle has been removed)."""
        n = self.state.particle_count
        ids = self.state.ids.numpy()[:n]
        if n == self.state.next_id:  # ids are 0..n-1: scatter
            out = np.empty_like(a[:n])
            out[ids] = a[:n]
            return out
        return a[:n][np.argsort(ids, kind="stable")]

    def ids(self) -> np.ndarray:
        """The present particles' ids in increasing order, shape (n,), int32: the rows of :meth:`positions` and the
        others."""
        n = self.state.particle_count
        if n == self.state.next_id:
            return np.arange(n, dtype=np.int32)
        return np.sort(self.state.ids.numpy()[:n])

    @property
    def particle_count(self) -> int:
        """Fluid particles present."""
        return self.state.particle_count

    def positions(self) -> np.ndarray:
        """Particle positions [m], shape (n, 3), in id order (:meth:`ids`; row i = id i without sinks)."""
        return self._by_id(self.state.x.numpy())

    def velocities(self) -> np.ndarray:
        """Particle velocities [m/s], shape (n, 3), in id order (:meth:`ids`)."""
        return self._by_id(self.state.v.numpy())

    def density(self) -> np.ndarray:
        """SPH density at the current positions [kg/m^3], shape (n,), in id order (:meth:`ids`)."""
        self._refresh()
        return self._by_id(self.state.rho.numpy())

    def pressure(self) -> np.ndarray:
        """Each particle's pressure from the last pressure solve [Pa], shape (n,), in id order (:meth:`ids`).

        PCISPH: the pressure that acted during the last step (0 before the first step).
        WCSPH: the Tait pressure of the current density. Frames also carry the fitted field (:attr:`Frame.pressure`).
        """
        self._refresh()
        return self._by_id(self.state.p.numpy())

    def storage_ids(self) -> np.ndarray:
        """Stable id of each present storage slot (the solver's cell-sorted order), shape (n,)."""
        return self.state.ids.numpy()[: self.state.particle_count].copy()

    def frame_data(self) -> Frame:
        """A :class:`Frame` of the current state (arrays in id order)."""
        self._refresh()
        s = self.state
        return Frame(index=self.frame, time=self.frame / self.fps, positions=self._by_id(s.x.numpy()),
                     velocities=self._by_id(s.v.numpy()), density=self._by_id(s.rho.numpy()),
                     pressure=self._by_id(self.solver.pressure_field(s).numpy()), ids=self.ids(),
                     particle_pressure=self._by_id(s.p.numpy()))

    def _emit_frame(self) -> None:
        self._emitted = self.frame
        if not self.frame_callbacks:
            return
        frame = self.frame_data()
        for fn in self.frame_callbacks:
            fn(frame)

    # -- checkpoints -----------------------------------------------------------------------------
    def save_checkpoint(self, path, extra: dict | None = None) -> None:
        """Write the complete state of the run to ``path`` (atomically), to continue it with :meth:`resume`.

        ``extra``: JSON-serialisable data stored with it (the command line keeps its output options there).
        Raises :class:`~warp_pcisph.errors.OutputError` when the file cannot be written.
        """
        meta = {
            "frame": self.frame, "since_frame": self._since_frame, "step_count": self.step_count,
            "emitted": self._emitted, "max_speed": self.max_speed, "fluid_height": self.fluid_height,
            "escaped_at_start": self._escaped_at_start, "stats": dict(vars(self.stats)),
            "threads": self.launcher.threads, "extra": extra or {},
            "solver": {k: getattr(self.solver, k) for k in self.solver.checkpoint_scalars},
            "particles": {"active": self.state.active, "next_id": self.state.next_id,
                          "layers": list(self.sources.layers), "emitted": self.sources.emitted,
                          "held": self.sources.held_ranges()},
        }
        n, cap = self.state.particle_count, self.model.capacity
        arrays = {k: (a.numpy()[:n] if a.shape[0] == cap else a.numpy())
                  for k, a in self.state.checkpoint_arrays().items()}
        checkpoint.write(path, arrays, meta, self.scene)

    @classmethod
    def resume(cls, path, device: str | None = "cpu", threads: int | None = None,
               duration: float | None = None) -> "Simulation":
        """A simulation continuing from a checkpoint of :meth:`save_checkpoint`; its steps are bit-identical
        to those of the run that wrote it. ``duration`` [s] replaces the scene's (e.g. to run longer).

        Raises :class:`InputError` for a missing or corrupt checkpoint or one of another version.
        """
        arrays, meta, scene = checkpoint.read(path)
        if duration is not None:
            scene.duration = inputs.positive("duration", duration)
        scene.validate()
        sim = cls(scene, device=device, threads=threads or meta.get("threads"), settle=False)
        sim.checkpoint_meta = meta
        try:
            sim._restore(arrays, meta)
        except BaseException:
            sim.close()
            raise
        return sim

    def _restore(self, arrays: dict, meta: dict) -> None:
        cap = self.model.capacity
        n, next_id, layers, emitted, held = checkpoint.particle_counts(meta, self.model.fluid_count,
                                                                       len(self.sources.layers), cap)
        checkpoint.restore_arrays(arrays, self.state.checkpoint_arrays(), n, cap)
        self.state.active, self.state.next_id = n, next_id
        self.sources.layers[:], self.sources.emitted = layers, emitted
        self.sources.set_held_ranges(held)
        try:
            self.frame, self._since_frame, self.step_count = (int(meta["frame"]), float(meta["since_frame"]),
                                                              int(meta["step_count"]))
            self._emitted, self._escaped_at_start = int(meta["emitted"]), int(meta["escaped_at_start"])
            self.max_speed, self.fluid_height = float(meta["max_speed"]), float(meta["fluid_height"])
            vars(self.stats).update(meta["stats"])
            for k in self.solver.checkpoint_scalars:
                setattr(self.solver, k, type(getattr(self.solver, k))(meta["solver"][k]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"checkpoint: its clock or statistics are unreadable "
                             f"({type(exc).__name__}: {exc})") from None
        with wp.ScopedDevice(self.device):
            self.boundary.place(self.time)  # a moving obstacle's place is a function of time
        self.state.version += 1  # neighbour lists and density follow the restored positions

    def close(self) -> None:
        """Stop the worker threads."""
        self.launcher.close()
